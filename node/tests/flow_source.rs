//! `flow_source` in the pipeline: internal flow computed from the previous camera frame
//! (zero on a stream's first frame and after a reset), bad frames counted and not used as
//! the previous frame, and `auto` switching between the topic and internal both ways.

use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::image::{self, FlowImage, RgbImage};
use scenefilter_msgs::sensor_msgs::Image;
use scenefilter_msgs::std_msgs::Header;
use scenefilter_node::params::CommandLine;
use scenefilter_node::pipeline::{load_model, FlowUse, Pipeline, PipelineConfig, Wants};

const W: u32 = 64;
const H: u32 = 32;
/// Pixels the scene moves right per frame.
const SHIFT: f32 = 2.0;

fn pipeline(extra: &[&str]) -> Pipeline {
    let mut args = vec![
        "--random-weights",
        "--input-width",
        "64",
        "--input-height",
        "32",
    ];
    args.extend_from_slice(extra);
    let cl = CommandLine::parse(args).unwrap();
    let (model, _) = load_model(&cl.node_params().unwrap()).unwrap();
    Pipeline::new(
        model,
        PipelineConfig::from_params(&cl.node_params().unwrap()),
    )
}

fn stamp(ms: i64) -> Time {
    Time::from_nanos(1_700_000_000_000_000_000 + ms * 1_000_000).unwrap()
}

fn texture(x: f32, y: f32) -> f32 {
    let v = 128.0
        + 50.0 * (0.35 * x + 0.1 * y).sin()
        + 40.0 * (0.21 * y - 0.13 * x).cos()
        + 25.0 * (0.5 * x).sin() * (0.45 * y).cos();
    v.clamp(0.0, 255.0)
}

/// Frame `i` (stamp i * 100 ms): the texture moved `i * SHIFT` px right.
fn camera(i: i64, w: u32, h: u32) -> Image {
    let dx = i as f32 * SHIFT * w as f32 / W as f32;
    let rgb = RgbImage::from_fn(w, h, |x, y| {
        let v = texture(x as f32 - dx, y as f32) as u8;
        image::Rgb([v, v.wrapping_add(20), 255 - v])
    });
    image::from_rgb8(Header::new(stamp(i * 100), "cam"), &rgb).unwrap()
}

fn flow(i: i64, value: f32) -> Image {
    let buf = FlowImage::from_fn(W, H, |_, _| image::LumaA([value, 0.0]));
    image::from_flow(Header::new(stamp(i * 100), "cam"), &buf).unwrap()
}

/// Mean u of a planar flow over the interior.
fn mean_u(p: &scenefilter_data::FlowField) -> f32 {
    let (mut s, mut n) = (0f32, 0);
    for y in 6..p.height - 6 {
        for x in 6..p.width - 6 {
            s += p.u(y, x);
            n += 1;
        }
    }
    s / n as f32
}

#[test]
fn internal_flow_from_the_previous_frame() {
    let mut p = pipeline(&["--flow-source", "internal"]);
    let first = p.process(&camera(0, W, H), None, Wants::ALL).unwrap();
    assert_eq!(first.flow, FlowUse::Zero, "no previous frame");
    for i in 1..4 {
        // A flow message is ignored with flow_source internal.
        let out = p
            .process(&camera(i, W, H), Some(&flow(i, 9.0)), Wants::ALL)
            .unwrap();
        assert_eq!(out.flow, FlowUse::Internal);
        let u = mean_u(out.flow_used.as_ref().unwrap());
        assert!(
            (u - SHIFT).abs() < 0.3,
            "frame {i}: mean u {u}, the scene moved {SHIFT}"
        );
    }
    let c = p.counters();
    assert_eq!(c.flow_sources.get("internal"), Some(&3));
    assert_eq!(c.flow_sources.get("zero"), Some(&1));
    assert_eq!(c.last_flow_source, Some("internal"));
}

#[test]
fn bad_frames_are_counted_and_resets_start_without_a_previous_frame() {
    let mut p = pipeline(&["--flow-source", "internal"]);
    p.process(&camera(0, W, H), None, Wants::ALL).unwrap();
    // Another encoding: a counted rejection, and not the next frame's previous frame.
    let mut bad = camera(1, W, H);
    bad.encoding = "mono16".into();
    assert_eq!(
        p.process(&bad, None, Wants::ALL).unwrap_err().cause(),
        "camera_encoding"
    );
    let out = p.process(&camera(2, W, H), None, Wants::ALL).unwrap();
    assert_eq!(out.flow, FlowUse::Internal);
    let u = mean_u(out.flow_used.as_ref().unwrap());
    assert!(
        (u - 2.0 * SHIFT).abs() < 0.5,
        "from frame 0 to 2: mean u {u}"
    );
    // Another size: the state resets, and the first frame after it runs on zero flow.
    let out = p
        .process(&camera(3, 2 * W, 2 * H), None, Wants::ALL)
        .unwrap();
    assert_eq!(out.reset.map(|r| r.as_str()), Some("size_change"));
    assert_eq!(out.flow, FlowUse::Zero);
    let out = p
        .process(&camera(4, 2 * W, 2 * H), None, Wants::ALL)
        .unwrap();
    assert_eq!(out.flow, FlowUse::Internal);
    let c = p.counters();
    assert_eq!(c.rejected.get("camera_encoding"), Some(&1));
    assert_eq!(c.resets.get("size_change"), Some(&1));
    assert_eq!(c.processed, 4);
}

#[test]
fn auto_switches_between_topic_and_internal_both_ways() {
    let mut p = pipeline(&[]); // auto is the default
    let sources: Vec<FlowUse> = [true, true, false, false, true, false]
        .iter()
        .enumerate()
        .map(|(i, &with_flow)| {
            let i = i as i64;
            let f = with_flow.then(|| flow(i, 1.0));
            p.process(&camera(i, W, H), f.as_ref(), Wants::ALL)
                .unwrap()
                .flow
        })
        .collect();
    use FlowUse::{Given, Internal};
    assert_eq!(
        sources,
        vec![Given, Given, Internal, Internal, Given, Internal]
    );
    // An unusable flow message: counted, and internal flow stands in.
    let mut rgb_as_flow = camera(6, W, H);
    rgb_as_flow.header.stamp = stamp(600);
    let out = p
        .process(&camera(6, W, H), Some(&rgb_as_flow), Wants::ALL)
        .unwrap();
    assert_eq!(out.flow, Internal);
    let c = p.counters();
    assert_eq!(c.rejected.get("flow_encoding"), Some(&1));
    assert_eq!(c.flow_sources.get("topic"), Some(&3));
    assert_eq!(c.flow_sources.get("internal"), Some(&4));

    // flow_source topic: as before, no flow means zero flow.
    let mut t = pipeline(&["--flow-source", "topic"]);
    t.process(&camera(0, W, H), None, Wants::ALL).unwrap();
    assert_eq!(
        t.process(&camera(1, W, H), None, Wants::ALL).unwrap().flow,
        FlowUse::Zero
    );
}
