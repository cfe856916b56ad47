//! Property tests: every message type survives CDR encode -> decode unchanged, and every
//! image encoding survives buffer -> `Image` -> CDR -> `Image` -> buffer, whatever the row
//! padding and byte order.

use proptest::collection::vec;
use proptest::prelude::*;

use scenefilter_msgs::builtin_interfaces::{Duration, Time};
use scenefilter_msgs::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use scenefilter_msgs::geometry_msgs::*;
use scenefilter_msgs::image::{self, BufferRef, DecodedImage, EncodeOptions, Encoding};
use scenefilter_msgs::nav_msgs::{Odometry, Path};
use scenefilter_msgs::rosgraph_msgs::Clock;
use scenefilter_msgs::sensor_msgs::{CameraInfo, Image, RegionOfInterest};
use scenefilter_msgs::std_msgs::Header;
use scenefilter_msgs::tf2_msgs::TFMessage;
use scenefilter_msgs::{from_cdr, to_cdr, RosMessage};

fn roundtrip<T: RosMessage + PartialEq + std::fmt::Debug>(msg: &T) {
    let bytes = to_cdr(msg).unwrap();
    let back: T = from_cdr(&bytes).unwrap();
    assert_eq!(&back, msg);
}

fn f64s() -> impl Strategy<Value = f64> {
    // Any finite or infinite value; NaN is excluded only because NaN != NaN.
    any::<f64>().prop_filter("not NaN", |v| !v.is_nan())
}

prop_compose! {
    fn time()(sec in any::<i32>(), nanosec in 0u32..1_000_000_000) -> Time { Time { sec, nanosec } }
}
prop_compose! {
    fn header()(stamp in time(), frame_id in "[a-z_/]{0,24}") -> Header { Header { stamp, frame_id } }
}
prop_compose! {
    fn vector3()(x in f64s(), y in f64s(), z in f64s()) -> Vector3 { Vector3 { x, y, z } }
}
prop_compose! {
    fn quaternion()(x in f64s(), y in f64s(), z in f64s(), w in f64s()) -> Quaternion { Quaternion { x, y, z, w } }
}
prop_compose! {
    fn pose()(p in vector3(), orientation in quaternion()) -> Pose {
        Pose { position: Point { x: p.x, y: p.y, z: p.z }, orientation }
    }
}
prop_compose! {
    fn covariance()(v in vec(f64s(), 36)) -> Covariance { v.try_into().unwrap() }
}
prop_compose! {
    fn pose_stamped()(header in header(), pose in pose()) -> PoseStamped { PoseStamped { header, pose } }
}
prop_compose! {
    fn transform_stamped()(header in header(), child in "[a-z_]{0,12}", t in vector3(), r in quaternion())
        -> TransformStamped {
        TransformStamped { header, child_frame_id: child, transform: Transform { translation: t, rotation: r } }
    }
}
prop_compose! {
    fn odometry()(header in header(), child in "[a-z_]{0,12}", pose in pose(), pc in covariance(),
                  linear in vector3(), angular in vector3(), tc in covariance()) -> Odometry {
        Odometry {
            header,
            child_frame_id: child,
            pose: PoseWithCovariance { pose, covariance: pc },
            twist: TwistWithCovariance { twist: Twist { linear, angular }, covariance: tc },
        }
    }
}
prop_compose! {
    fn camera_info()(header in header(), height in any::<u32>(), width in any::<u32>(),
                     model in "[a-z_]{0,16}", d in vec(f64s(), 0..8), k in vec(f64s(), 9), r in vec(f64s(), 9),
                     p in vec(f64s(), 12), bx in any::<u32>(), by in any::<u32>(),
                     roi in (any::<u32>(), any::<u32>(), any::<u32>(), any::<u32>(), any::<bool>())) -> CameraInfo {
        CameraInfo {
            header, height, width, distortion_model: model, d,
            k: k.try_into().unwrap(), r: r.try_into().unwrap(), p: p.try_into().unwrap(),
            binning_x: bx, binning_y: by,
            roi: RegionOfInterest { x_offset: roi.0, y_offset: roi.1, height: roi.2, width: roi.3, do_rectify: roi.4 },
        }
    }
}
prop_compose! {
    fn raw_image()(header in header(), height in any::<u32>(), width in any::<u32>(), encoding in "[a-zA-Z0-9]{0,8}",
                   is_bigendian in any::<u8>(), step in any::<u32>(), data in vec(any::<u8>(), 0..64)) -> Image {
        Image { header, height, width, encoding, is_bigendian, step, data }
    }
}
prop_compose! {
    fn diagnostics()(header in header(),
                     status in vec((0u8..4, ".{0,12}", ".{0,12}", ".{0,8}", vec((".{0,8}", ".{0,8}"), 0..4)), 0..4))
        -> DiagnosticArray {
        DiagnosticArray {
            header,
            status: status.into_iter().map(|(level, name, message, hardware_id, kv)| DiagnosticStatus {
                level, name, message, hardware_id,
                values: kv.into_iter().map(|(key, value)| KeyValue { key, value }).collect(),
            }).collect(),
        }
    }
}

proptest! {
    #[test]
    fn time_and_duration(t in time(), d in time()) {
        roundtrip(&t);
        roundtrip(&Duration { sec: d.sec, nanosec: d.nanosec });
        roundtrip(&Clock { clock: t });
        prop_assert_eq!(Time::from_nanos(t.to_nanos()).unwrap(), t);
    }

    #[test]
    fn header_roundtrips(h in header()) { roundtrip(&h); }

    #[test]
    fn geometry(v in vector3(), q in quaternion(), p in pose(), c in covariance(), ps in pose_stamped(),
                ts in transform_stamped()) {
        roundtrip(&v);
        roundtrip(&q);
        roundtrip(&Point { x: v.x, y: v.y, z: v.z });
        roundtrip(&p);
        roundtrip(&ps);
        roundtrip(&PoseWithCovariance { pose: p, covariance: c });
        let tw = Twist { linear: v, angular: v };
        roundtrip(&tw);
        roundtrip(&TwistWithCovariance { twist: tw, covariance: c });
        roundtrip(&ts.transform);
        roundtrip(&ts);
    }

    #[test]
    fn nav_and_tf(o in odometry(), poses in vec(pose_stamped(), 0..5), tfs in vec(transform_stamped(), 0..5),
                  h in header()) {
        roundtrip(&o);
        roundtrip(&Path { header: h, poses });
        roundtrip(&TFMessage { transforms: tfs });
    }

    #[test]
    fn sensor(ci in camera_info(), img in raw_image()) {
        roundtrip(&ci);
        roundtrip(&ci.roi);
        roundtrip(&img);
    }

    #[test]
    fn diagnostic(d in diagnostics()) {
        roundtrip(&d);
        for s in &d.status { roundtrip(s); for kv in &s.values { roundtrip(kv); } }
    }

    #[test]
    fn every_image_encoding(enc_index in 0usize..9, width in 1u32..9, height in 1u32..7, align in 1usize..9,
                            big_endian in any::<bool>(), seed in vec(any::<u8>(), 1..16)) {
        let enc = Encoding::ALL[enc_index];
        let n = (width * height) as usize;
        let byte = |i: usize| seed[i % seed.len()].wrapping_add(i as u8);
        let buf = match enc {
            Encoding::Rgb8 | Encoding::Bgr8 => DecodedImage::Rgb8(
                image::RgbImage::from_fn(width, height, |x, y| image::Rgb([byte((x + y * width) as usize), byte(x as usize * 7), byte(y as usize * 13)]))),
            Encoding::Rgba8 | Encoding::Bgra8 => DecodedImage::Rgba8(
                image::RgbaImage::from_fn(width, height, |x, y| image::Rgba([byte(x as usize), 1, byte(y as usize), 200]))),
            Encoding::Mono8 => DecodedImage::Mono8(image::GrayImage::from_fn(width, height, |x, y| image::Luma([byte((x * y) as usize)]))),
            Encoding::Mono16 | Encoding::U16C1 => DecodedImage::Mono16(image::Mono16Image::from_fn(width, height, |x, y| image::Luma([(byte(x as usize) as u16) << 8 | byte(y as usize) as u16]))),
            Encoding::F32C1 => DecodedImage::Float1(image::Float1Image::from_fn(width, height, |x, y| image::Luma([x as f32 * 0.5 - y as f32 * 1e3 + byte(0) as f32]))),
            Encoding::F32C2 => DecodedImage::Flow(image::FlowImage::from_fn(width, height, |x, y| image::LumaA([x as f32 - 3.25, -(y as f32) * 0.125]))),
        };
        let opts = EncodeOptions { encoding: enc, row_alignment: align, big_endian };
        let msg = image::encode(Header::default(), buf.as_buffer(), opts).unwrap();
        prop_assert_eq!(msg.encoding.as_str(), enc.as_str());
        prop_assert!(msg.step as usize >= width as usize * enc.bytes_per_pixel());
        prop_assert_eq!(msg.step as usize % align, 0);
        prop_assert_eq!(msg.data.len(), msg.step as usize * height as usize);
        let wire: Image = from_cdr(&to_cdr(&msg).unwrap()).unwrap();
        let back = image::decode(&wire).unwrap();
        prop_assert_eq!(back, buf);
        prop_assert_eq!(n, (width * height) as usize);
    }
}

fn valid_rgb8() -> Image {
    let rgb = image::RgbImage::from_pixel(4, 3, image::Rgb([1, 2, 3]));
    image::from_rgb8(Header::default(), &rgb).unwrap()
}

#[test]
fn bgr8_is_swapped_to_rgb() {
    let mut msg = valid_rgb8();
    msg.encoding = "bgr8".into();
    assert_eq!(image::to_rgb8(&msg).unwrap().get_pixel(0, 0).0, [3, 2, 1]);
    let rgb = image::RgbImage::from_pixel(2, 2, image::Rgb([10, 20, 30]));
    let bgr = image::encode(
        Header::default(),
        BufferRef::Rgb8(&rgb),
        EncodeOptions::new(Encoding::Bgr8),
    )
    .unwrap();
    assert_eq!(&bgr.data[..3], &[30, 20, 10]);
}

#[test]
fn big_endian_floats_are_read_as_big_endian() {
    let mut msg = Image {
        header: Header::default(),
        height: 1,
        width: 1,
        encoding: "32FC1".into(),
        is_bigendian: 1,
        step: 4,
        data: 2.5f32.to_be_bytes().to_vec(),
    };
    assert_eq!(image::to_float1(&msg).unwrap().get_pixel(0, 0).0, [2.5]);
    msg.is_bigendian = 0;
    assert_ne!(image::to_float1(&msg).unwrap().get_pixel(0, 0).0, [2.5]);
}

#[test]
fn rejects_unknown_encoding() {
    let mut msg = valid_rgb8();
    msg.encoding = "yuv422".into();
    let err = image::decode(&msg).unwrap_err();
    assert_eq!(err, image::ImageError::UnknownEncoding("yuv422".into()));
    assert!(err.to_string().contains("encoding"), "{err}");
}

#[test]
fn rejects_data_length_that_does_not_match_step_times_height() {
    let mut msg = valid_rgb8();
    msg.data.pop();
    let err = image::decode(&msg).unwrap_err();
    assert!(
        matches!(
            err,
            image::ImageError::DataLength {
                actual: 35,
                expected: 36,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().starts_with("data:"), "{err}");
    msg.data.extend([0, 0]);
    assert!(matches!(
        image::decode(&msg),
        Err(image::ImageError::DataLength { .. })
    ));
}

#[test]
fn rejects_step_below_width_times_pixel_size() {
    let mut msg = valid_rgb8();
    msg.step = 11;
    msg.data.truncate(33);
    let err = image::decode(&msg).unwrap_err();
    assert!(
        matches!(
            err,
            image::ImageError::StepTooSmall {
                step: 11,
                width: 4,
                bytes_per_pixel: 3
            }
        ),
        "{err}"
    );
    assert!(err.to_string().starts_with("step:"), "{err}");
}

#[test]
fn rejects_zero_sizes() {
    for (w, h) in [(0, 3), (4, 0), (0, 0)] {
        let mut msg = valid_rgb8();
        msg.width = w;
        msg.height = h;
        msg.step = w * 3;
        msg.data = vec![0; (w * 3 * h) as usize];
        assert!(
            matches!(image::decode(&msg), Err(image::ImageError::Empty { .. })),
            "{w}x{h}"
        );
    }
}

#[test]
fn rejects_absurd_sizes_without_allocating() {
    let mut msg = valid_rgb8();
    msg.width = image::MAX_SIDE + 1;
    msg.step = msg.width * 3;
    let err = image::decode(&msg).unwrap_err();
    assert!(matches!(err, image::ImageError::TooLarge { .. }), "{err}");
    msg.width = 4;
    msg.height = u32::MAX;
    assert!(matches!(
        image::decode(&msg),
        Err(image::ImageError::TooLarge { .. })
    ));
}

#[test]
fn rejects_bad_endianness_flag_and_wrong_kind() {
    let mut msg = valid_rgb8();
    msg.is_bigendian = 2;
    assert!(matches!(
        image::decode(&msg),
        Err(image::ImageError::Endianness(2))
    ));
    assert!(matches!(
        image::to_flow(&valid_rgb8()),
        Err(image::ImageError::Mismatch { .. })
    ));
    let rgb = image::RgbImage::new(2, 2);
    let err = image::encode(
        Header::default(),
        BufferRef::Rgb8(&rgb),
        EncodeOptions::new(Encoding::F32C1),
    )
    .unwrap_err();
    assert!(matches!(err, image::ImageError::Mismatch { .. }));
    let empty = image::RgbImage::new(0, 2);
    assert!(image::from_rgb8(Header::default(), &empty).is_err());
}
