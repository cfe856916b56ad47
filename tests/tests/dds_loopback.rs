//! Two ros2-client participants in one process exchange `sensor_msgs/Image` and
//! `nav_msgs/Odometry` over loopback DDS: the type names and CDR layout of
//! scenefilter-msgs are accepted on the wire, and the values arrive intact.

use std::time::Duration;

use futures::StreamExt;
use ros2_client::{Name, NodeName, NodeOptions};
use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::image;
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::Image;
use scenefilter_msgs::std_msgs::Header;
use scenefilter_tests::graph::type_name;
use scenefilter_tests::{in_private_netns, loopback_context};

#[test]
fn image_and_odometry_over_loopback() {
    if !in_private_netns("image_and_odometry_over_loopback") {
        return;
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .worker_threads(2)
        .build()
        .unwrap();
    rt.block_on(exchange());
}

async fn exchange() {
    let qos = scenefilter_node::qos::reliable(10);

    let ctx_a = loopback_context(71);
    let ctx_b = loopback_context(71);
    let mut talker = ctx_a
        .new_node(
            NodeName::new("/sf_test", "talker").unwrap(),
            NodeOptions::new(),
        )
        .unwrap();
    let mut listener = ctx_b
        .new_node(
            NodeName::new("/sf_test", "listener").unwrap(),
            NodeOptions::new(),
        )
        .unwrap();
    tokio::spawn(talker.spinner().unwrap().spin());
    tokio::spawn(listener.spinner().unwrap().spin());

    let image_name = Name::new("/camera", "image_raw").unwrap();
    let odom_name = Name::new("/", "odom").unwrap();
    let img_topic_a = talker
        .create_topic(&image_name, type_name::<Image>(), &qos)
        .unwrap();
    let odom_topic_a = talker
        .create_topic(&odom_name, type_name::<Odometry>(), &qos)
        .unwrap();
    let img_topic_b = listener
        .create_topic(&image_name, type_name::<Image>(), &qos)
        .unwrap();
    let odom_topic_b = listener
        .create_topic(&odom_name, type_name::<Odometry>(), &qos)
        .unwrap();
    let img_pub = talker
        .create_publisher::<Image>(&img_topic_a, None)
        .unwrap();
    let odom_pub = talker
        .create_publisher::<Odometry>(&odom_topic_a, None)
        .unwrap();
    let img_sub = listener
        .create_subscription::<Image>(&img_topic_b, None)
        .unwrap();
    let odom_sub = listener
        .create_subscription::<Odometry>(&odom_topic_b, None)
        .unwrap();

    tokio::time::timeout(Duration::from_secs(20), async {
        img_pub.wait_for_subscription(&talker).await;
        odom_pub.wait_for_subscription(&talker).await;
    })
    .await
    .expect("discovery over loopback within 20 s");

    // A padded 60x48 rgb8 frame (180 bytes a row, step 192), so that step and data both travel.
    let rgb =
        image::RgbImage::from_fn(60, 48, |x, y| image::Rgb([x as u8, y as u8, (x * y) as u8]));
    let mut frame = image::encode(
        Header::new(
            Time {
                sec: 1_700_000_000,
                nanosec: 42,
            },
            "camera_optical_frame",
        ),
        image::BufferRef::Rgb8(&rgb),
        image::EncodeOptions {
            row_alignment: 16,
            ..image::EncodeOptions::new(image::Encoding::Rgb8)
        },
    )
    .unwrap();
    frame
        .data
        .iter_mut()
        .enumerate()
        .filter(|(i, _)| i % 192 >= 180)
        .for_each(|(_, b)| *b = 0);
    let pose = nalgebra::Isometry3::new(
        nalgebra::Vector3::new(1.0, -2.0, 0.5),
        nalgebra::Vector3::new(0.0, 0.0, 0.3),
    );
    let odom = Odometry::from_isometry(
        Header::new(
            Time {
                sec: 1_700_000_000,
                nanosec: 42,
            },
            "odom",
        ),
        "camera_link",
        &pose,
        nalgebra::Vector3::new(2.0, 0.0, 0.0),
        nalgebra::Vector3::new(0.0, 0.0, 0.1),
    );

    img_pub.async_publish(frame.clone()).await.unwrap();
    odom_pub.async_publish(odom.clone()).await.unwrap();

    let mut img_stream = Box::pin(img_sub.async_stream());
    let mut odom_stream = Box::pin(odom_sub.async_stream());
    let got_img = tokio::time::timeout(Duration::from_secs(10), img_stream.next())
        .await
        .expect("image within 10 s");
    let got_odom = tokio::time::timeout(Duration::from_secs(10), odom_stream.next())
        .await
        .expect("odom within 10 s");
    let (got_img, _) = got_img.unwrap().unwrap();
    let (got_odom, _) = got_odom.unwrap().unwrap();
    assert_eq!(got_img, frame);
    assert_eq!(got_img.step, 192, "row padding kept");
    assert_eq!(image::to_rgb8(&got_img).unwrap(), rgb);
    assert_eq!(got_odom, odom);
}
