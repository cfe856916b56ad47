//! The running node's controls over loopback DDS (private network namespace), one
//! `perception_node` child on a small random network:
//! - image outputs nobody subscribes to are not built (`unsubscribed_image_skips` counts
//!   them, nothing is sent), and start as soon as a subscriber comes;
//! - `~/reset` (std_msgs/Empty) resets the recurrent state before the next frame;
//! - ROS parameter services: `~/set_parameters` changes `reset_gap` and `missing_flow` at
//!   run time with the effect seen on the next frames, `~/get_parameters` reads the new
//!   values back, and a read-only parameter is refused with a reason.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use ros2_client::rcl_interfaces::{
    GetParametersRequest, GetParametersResponse, SetParametersRequest, SetParametersResponse,
};
use ros2_client::{
    MessageTypeName, Name, Node, Parameter, ParameterValue, Publisher, ServiceMapping,
    ServiceTypeName,
};
use scenefilter_msgs::diagnostic_msgs::DiagnosticArray;
use scenefilter_msgs::nav_msgs::Odometry;
use scenefilter_msgs::sensor_msgs::Image;
use scenefilter_node::live::Empty;
use scenefilter_tests::graph::{
    camera, diag as count, flow, position as pos, publisher, record, reliable, speed, spin_node,
    stamp, subscribe, Outputs,
};
use scenefilter_tests::procs::{node_command, Proc};
use scenefilter_tests::{in_private_netns, loopback_context};

const DOMAIN: u16 = 81;
const W: u32 = 64;
const H: u32 = 32;

#[test]
fn reset_parameters_and_unsubscribed_outputs_over_dds() {
    if !in_private_netns("reset_parameters_and_unsubscribed_outputs_over_dds") {
        return;
    }
    let mut child = Proc::spawn(
        "perception_node",
        node_command(
            DOMAIN,
            &[
                "flow_timeout:=0.3",
                // missing_flow is what is tested: no internal flow standing in.
                "flow_source:=topic",
                "diagnostics_period:=0.3",
                "reset_gap:=5.0",
            ],
        ),
    );
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .worker_threads(2)
        .build()
        .unwrap();
    rt.block_on(exchange());
    let status = child.stop("TERM", Duration::from_secs(15));
    assert!(status.success(), "perception_node exited with {status}");
}

struct Player {
    node: Node,
    rx: Arc<Mutex<Outputs>>,
    cam: Publisher<Image>,
    flow: Publisher<Image>,
}

impl Player {
    /// Sends camera (and flow) for `ms` and waits for its odometry.
    async fn frame(&self, ms: i64, with_flow: bool) -> Odometry {
        if with_flow {
            self.flow.async_publish(flow(ms, W, H)).await.unwrap();
        }
        self.cam.async_publish(camera(ms, W, H)).await.unwrap();
        self.wait_odom(ms, Duration::from_secs(20))
            .await
            .unwrap_or_else(|| panic!("no odometry for stamp {ms} ms within 20 s"))
    }

    async fn wait_odom(&self, ms: i64, within: Duration) -> Option<Odometry> {
        let deadline = Instant::now() + within;
        loop {
            if let Some(o) = self
                .rx
                .lock()
                .unwrap()
                .odoms
                .iter()
                .find(|o| o.header.stamp == stamp(ms))
            {
                return Some(o.clone());
            }
            if Instant::now() > deadline {
                return None;
            }
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }

    /// The first diagnostics report, from now on, for which `pred` holds.
    async fn diagnostics_where(
        &self,
        what: &str,
        pred: impl Fn(&DiagnosticArray) -> bool,
    ) -> DiagnosticArray {
        let from = self.rx.lock().unwrap().diagnostics.len();
        let deadline = Instant::now() + Duration::from_secs(15);
        loop {
            if let Some(d) = self.rx.lock().unwrap().diagnostics[from..]
                .iter()
                .find(|d| pred(d))
            {
                return d.clone();
            }
            assert!(
                Instant::now() < deadline,
                "no diagnostics with {what} within 15 s"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}

async fn exchange() {
    let ctx = loopback_context(DOMAIN);
    let mut node = spin_node(&ctx, "/e2e", "controller");
    let rx = Arc::new(Mutex::new(Outputs::default()));
    // Only the state outputs at first: nobody subscribes to the images, but for a reliable
    // reader of the (best-effort) segmentation, which can never match its writer.
    record(&mut node, "/scenefilter/odom", &reliable(50), &rx, |r| {
        &mut r.odoms
    });
    subscribe::<Image>(
        &mut node,
        "/scenefilter/segmentation",
        &reliable(50),
        |_| {},
    );
    record(&mut node, "/diagnostics", &reliable(50), &rx, |r| {
        &mut r.diagnostics
    });
    let cam = publisher::<Image>(&mut node, "/camera/image_raw", &reliable(50));
    let flow_pub = publisher::<Image>(&mut node, "/camera/optical_flow", &reliable(50));
    let reset_t = node
        .create_topic(
            &Name::new("/scenefilter", "reset").unwrap(),
            MessageTypeName::new("std_msgs", "Empty"),
            &reliable(50),
        )
        .unwrap();
    let reset = node.create_publisher::<Empty>(&reset_t, None).unwrap();
    let service_qos = reliable(1);
    let set_params = node
        .create_client::<SetParametersRequest, SetParametersResponse>(
            ServiceMapping::Enhanced,
            &Name::new("/scenefilter", "set_parameters").unwrap(),
            &ServiceTypeName::new("rcl_interfaces", "SetParameters"),
            service_qos.clone(),
            service_qos.clone(),
        )
        .unwrap();
    let get_params = node
        .create_client::<GetParametersRequest, GetParametersResponse>(
            ServiceMapping::Enhanced,
            &Name::new("/scenefilter", "get_parameters").unwrap(),
            &ServiceTypeName::new("rcl_interfaces", "GetParameters"),
            service_qos.clone(),
            service_qos,
        )
        .unwrap();
    tokio::time::timeout(Duration::from_secs(60), async {
        cam.wait_for_subscription(&node).await;
        flow_pub.wait_for_subscription(&node).await;
        reset.wait_for_subscription(&node).await;
        set_params.wait_for_service(&node).await;
        get_params.wait_for_service(&node).await;
    })
    .await
    .expect("perception_node subscribed and offered its parameter services within 60 s");
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let p = Player {
        node,
        rx: rx.clone(),
        cam,
        flow: flow_pub,
    };

    // 1. Nobody listens to the images: none built, every one counted as skipped.
    let mut ms = 0;
    let mut odoms = Vec::new();
    for _ in 0..4 {
        odoms.push(p.frame(ms, true).await);
        ms += 100;
    }
    let d = p
        .diagnostics_where("4 frames out", |d| count(d, "frames_out") == 4)
        .await;
    assert_eq!(
        count(&d, "unsubscribed_image_skips"),
        16,
        "4 image outputs (segmentation, its colour, depth, flow) x 4 frames skipped (a reader \
         whose QoS cannot match is no reader)"
    );
    assert_eq!(
        count(&d, "unread_state_skips"),
        8,
        "pose and tf x 4 frames not published: nobody reads them (odom is read)"
    );
    assert!(speed(&odoms[3]) > 0.0, "the pose runs on every frame");

    // 2. A depth subscriber comes: depth is built and sent from then on, the others not.
    let mut node = p.node;
    Outputs::subscribe_image(&mut node, &rx, "/scenefilter/depth", 50);
    let p = Player { node, ..p };
    let first = ms;
    let mut consecutive = 0;
    for _ in 0..30 {
        p.frame(ms, true).await;
        tokio::time::sleep(Duration::from_millis(150)).await;
        let got = rx
            .lock()
            .unwrap()
            .images
            .get("/scenefilter/depth")
            .is_some_and(|v| v.iter().any(|i| i.header.stamp == stamp(ms)));
        ms += 100;
        consecutive = if got { consecutive + 1 } else { 0 };
        if consecutive == 3 {
            break;
        }
    }
    assert_eq!(consecutive, 3, "depth started after the subscription");
    tokio::time::sleep(Duration::from_millis(300)).await;
    let sent: Vec<i64> = (first..ms).step_by(100).collect();
    let with_depth: Vec<bool> = {
        let r = rx.lock().unwrap();
        let depth = &r.images["/scenefilter/depth"];
        sent.iter()
            .map(|&m| depth.iter().any(|i| i.header.stamp == stamp(m)))
            .collect()
    };
    let d_frames = with_depth.iter().filter(|w| **w).count() as u64;
    let first_depth = with_depth.iter().position(|w| *w).unwrap();
    assert!(
        with_depth[first_depth..].iter().all(|w| *w),
        "depth, once subscribed, comes for every frame: {with_depth:?}"
    );
    let frames = 4 + sent.len() as u64;
    let without = frames - d_frames;
    let d = p
        .diagnostics_where("the depth frames", |d| count(d, "frames_out") == frames)
        .await;
    assert_eq!(
        count(&d, "unsubscribed_image_skips"),
        4 * without + 3 * d_frames,
        "segmentation, its colour and the flow stay skipped while depth is built"
    );
    assert!(rx.lock().unwrap().images.len() == 1);

    // 3. ~/reset: the next frame starts a new stream (no motion from the previous one).
    let before = p.frame(ms, true).await;
    ms += 100;
    assert!(speed(&before) > 0.0);
    reset.async_publish(Empty::default()).await.unwrap();
    // The reset is a flag read before the next frame: give its delivery time.
    tokio::time::sleep(Duration::from_millis(700)).await;
    let after = p.frame(ms, true).await;
    ms += 100;
    assert_eq!(
        speed(&after),
        0.0,
        "no twist on the first frame after the reset"
    );
    assert_eq!(
        pos(&after),
        pos(&before),
        "identity motion across the reset"
    );
    let d = p
        .diagnostics_where("resets.requested", |d| count(d, "resets.requested") == 1)
        .await;
    assert_eq!(count(&d, "resets"), 1);
    let next = p.frame(ms, true).await;
    ms += 100;
    assert!(speed(&next) > 0.0, "the stream goes on after the reset");

    // 4. Parameters at run time. reset_gap below the frame period: every frame resets.
    let set = |name: &str, value: ParameterValue| SetParametersRequest {
        parameter: vec![Parameter {
            name: name.to_owned(),
            value,
        }
        .into()],
    };
    let r = set_params
        .async_call_service(set("reset_gap", ParameterValue::Double(0.05)))
        .await
        .expect("set_parameters answers");
    assert!(
        r.results[0].successful,
        "reset_gap refused: {}",
        r.results[0].reason
    );
    let got = get_params
        .async_call_service(GetParametersRequest {
            names: vec!["reset_gap".into(), "missing_flow".into()],
        })
        .await
        .expect("get_parameters answers");
    assert_eq!(
        ParameterValue::from(got.values[0].clone()),
        ParameterValue::Double(0.05)
    );
    assert_eq!(
        ParameterValue::from(got.values[1].clone()),
        ParameterValue::String("zero".into())
    );
    tokio::time::sleep(Duration::from_millis(200)).await;
    let gapped = p.frame(ms, true).await;
    ms += 100;
    assert_eq!(
        speed(&gapped),
        0.0,
        "a 0.1 s gap exceeds reset_gap 0.05: reset"
    );
    p.diagnostics_where("resets.gap", |d| count(d, "resets.gap") == 1)
        .await;
    let r = set_params
        .async_call_service(set("reset_gap", ParameterValue::Double(5.0)))
        .await
        .unwrap();
    assert!(r.results[0].successful);
    tokio::time::sleep(Duration::from_millis(200)).await;
    let o = p.frame(ms, true).await;
    ms += 100;
    assert!(
        speed(&o) > 0.0,
        "reset_gap back at 5 s: the stream carries on"
    );

    // missing_flow: zero runs a frame without flow; skip drops it.
    let zero_before = count(
        &p.diagnostics_where("a report", |_| true).await,
        "missing_flow_zero",
    );
    p.frame(ms, false).await;
    ms += 100;
    p.diagnostics_where("missing_flow_zero", |d| {
        count(d, "missing_flow_zero") == zero_before + 1
    })
    .await;
    let r = set_params
        .async_call_service(set("missing_flow", ParameterValue::String("skip".into())))
        .await
        .unwrap();
    assert!(r.results[0].successful, "{}", r.results[0].reason);
    tokio::time::sleep(Duration::from_millis(200)).await;
    p.cam.async_publish(camera(ms, W, H)).await.unwrap();
    assert!(
        p.wait_odom(ms, Duration::from_secs(2)).await.is_none(),
        "missing_flow skip: a frame without flow gives nothing"
    );
    p.diagnostics_where("dropped.missing_flow_skipped", |d| {
        count(d, "dropped.missing_flow_skipped") == 1
    })
    .await;
    ms += 100;
    p.frame(ms, true).await;

    // A parameter that cannot change while running, and an invalid value, are refused.
    let r = set_params
        .async_call_service(set("input_width", ParameterValue::Integer(128)))
        .await
        .unwrap();
    assert!(!r.results[0].successful);
    assert!(
        r.results[0].reason.contains("read-only"),
        "{}",
        r.results[0].reason
    );
    let r = set_params
        .async_call_service(set("missing_flow", ParameterValue::String("maybe".into())))
        .await
        .unwrap();
    assert!(!r.results[0].successful);
    assert!(
        r.results[0].reason.contains("missing_flow"),
        "{}",
        r.results[0].reason
    );
    let got = get_params
        .async_call_service(GetParametersRequest {
            names: vec!["missing_flow".into(), "input_width".into()],
        })
        .await
        .unwrap();
    assert_eq!(
        ParameterValue::from(got.values[0].clone()),
        ParameterValue::String("skip".into())
    );
    assert_eq!(
        ParameterValue::from(got.values[1].clone()),
        ParameterValue::Integer(64)
    );
}
