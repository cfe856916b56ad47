//! The perception pipeline on a small random network: outputs, stamps and frame ids, the
//! trajectory, every reset rule, and the rejection or repair of bad input with counters.

use std::sync::atomic::Ordering;

use scenefilter_msgs::builtin_interfaces::Time;
use scenefilter_msgs::image::{self, BufferRef, EncodeOptions, Encoding, FlowImage, RgbImage};
use scenefilter_msgs::sensor_msgs::Image;
use scenefilter_msgs::std_msgs::Header;
use scenefilter_node::outputs::{self, Frames, OutputSet};
use scenefilter_node::params::{CommandLine, DepthEncoding, OutputSize};
use scenefilter_node::pipeline::{
    load_model, FlowUse, Pipeline, PipelineConfig, Reject, ResetCause, Wants,
};

const W: u32 = 64;
const H: u32 = 32;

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
    let params = cl.node_params().unwrap();
    let (model, _) = load_model(&params).unwrap();
    Pipeline::new(model, PipelineConfig::from_params(&params))
}

fn stamp(ms: i64) -> Time {
    Time::from_nanos(1_700_000_000_000_000_000 + ms * 1_000_000).unwrap()
}

fn camera(ms: i64, w: u32, h: u32, encoding: Encoding) -> Image {
    let rgb = RgbImage::from_fn(w, h, |x, y| {
        image::Rgb([
            (x * 4) as u8,
            (y * 8) as u8,
            ((x + y + ms as u32) * 3) as u8,
        ])
    });
    let header = Header::new(stamp(ms), "camera_optical_frame");
    match encoding {
        Encoding::Rgb8 => image::from_rgb8(header, &rgb).unwrap(),
        Encoding::Bgr8 => {
            let mut img = image::from_rgb8(header, &rgb).unwrap();
            img.encoding = "bgr8".into();
            img
        }
        Encoding::Rgba8 | Encoding::Bgra8 => {
            let rgba = image::RgbaImage::from_fn(w, h, |x, y| {
                let p = rgb.get_pixel(x, y).0;
                image::Rgba([p[0], p[1], p[2], 255])
            });
            let mut img = image::encode(
                header,
                BufferRef::Rgba8(&rgba),
                EncodeOptions::new(Encoding::Rgba8),
            )
            .unwrap();
            img.encoding = encoding.as_str().into();
            img
        }
        other => image::encode(header, BufferRef::Rgb8(&rgb), EncodeOptions::new(other)).unwrap(),
    }
}

fn flow(ms: i64, w: u32, h: u32, value: f32) -> Image {
    let buf = FlowImage::from_fn(w, h, |_, _| image::LumaA([value, -value * 0.5]));
    image::from_flow(Header::new(stamp(ms), "camera_optical_frame"), &buf).unwrap()
}

#[test]
fn outputs_carry_the_input_stamp_and_sizes() {
    let mut p = pipeline(&[]);
    let frames = Frames {
        odom: "odom".into(),
        camera: "camera_link".into(),
        depth_encoding: DepthEncoding::Metres32F,
    };
    let mut poses = Vec::new();
    for i in 0..4 {
        let ms = i * 100;
        let out = p
            .process(
                &camera(ms, W, H, Encoding::Rgb8),
                Some(&flow(ms, W, H, 1.5)),
                Wants::ALL,
            )
            .unwrap();
        assert_eq!(out.header.stamp, stamp(ms));
        assert_eq!(out.header.frame_id, "camera_optical_frame");
        assert_eq!(out.flow, FlowUse::Given);
        assert_eq!(out.frame_in_stream, i as u64 + 1);
        let msgs = outputs::build(&out, &frames, OutputSet::ALL).unwrap();
        let seg = msgs.segmentation.unwrap();
        assert_eq!(
            (seg.encoding.as_str(), seg.width, seg.height),
            ("mono8", W, H)
        );
        assert!(seg.data.iter().all(|&c| (c as usize) < 22));
        let color = msgs.segmentation_color.unwrap();
        assert_eq!(
            (color.encoding.as_str(), color.width, color.height),
            ("rgb8", W, H)
        );
        let depth = msgs.depth.unwrap();
        assert_eq!(
            (depth.encoding.as_str(), depth.width, depth.height),
            ("32FC1", W, H)
        );
        assert_eq!(msgs.pose.header.frame_id, "odom");
        assert_eq!(msgs.odom.child_frame_id, "camera_link");
        assert_eq!(msgs.tf.transforms[0].child_frame_id, "camera_link");
        assert_eq!(msgs.odom.header.stamp, stamp(ms));
        if i == 0 {
            assert_eq!(out.dt, 0.0);
            assert_eq!(msgs.odom.twist.twist.linear.x, 0.0);
        } else {
            assert!((out.dt - 0.1).abs() < 1e-9);
        }
        poses.push(out.pose);
    }
    assert_eq!(poses[0], nalgebra::Isometry3::identity());
    assert!(
        (poses[3].translation.vector - poses[0].translation.vector).norm() > 0.0,
        "the trajectory moves"
    );
    assert_eq!(p.counters().processed, 4);
    assert!(p.counters().rejected.is_empty());
}

#[test]
fn every_reset_rule() {
    let mut p = pipeline(&["--reset-gap", "0.5", "--reorder-window", "0.15"]);
    let run = |p: &mut Pipeline, ms: i64, w: u32, h: u32| {
        p.process(&camera(ms, w, h, Encoding::Rgb8), None, Wants::ALL)
            .map(|o| o.reset)
    };
    assert_eq!(run(&mut p, 0, W, H).unwrap(), None);
    assert_eq!(run(&mut p, 100, W, H).unwrap(), None);
    // Slightly back: out of order, rejected, state kept.
    assert!(matches!(
        p.process(&camera(0, W, H, Encoding::Rgb8), None, Wants::ALL),
        Err(Reject::OutOfOrder { .. })
    ));
    // Same stamp again: duplicate.
    assert!(matches!(
        p.process(&camera(100, W, H, Encoding::Rgb8), None, Wants::ALL),
        Err(Reject::DuplicateStamp { .. })
    ));
    assert_eq!(run(&mut p, 200, W, H).unwrap(), None);
    // Gap above reset_gap.
    assert_eq!(run(&mut p, 900, W, H).unwrap(), Some(ResetCause::Gap));
    // A looping bag: far back.
    let out = p
        .process(&camera(0, W, H, Encoding::Rgb8), None, Wants::ALL)
        .unwrap();
    assert_eq!(out.reset, Some(ResetCause::StampBackwards));
    assert_eq!(out.pose, nalgebra::Isometry3::identity());
    assert_eq!(out.frame_in_stream, 1);
    // Another resolution of the same aspect.
    assert_eq!(
        run(&mut p, 100, 128, 64).unwrap(),
        Some(ResetCause::SizeChange)
    );
    // On request.
    p.reset_handle().store(true, Ordering::Release);
    assert_eq!(
        run(&mut p, 200, 128, 64).unwrap(),
        Some(ResetCause::Requested)
    );
    assert_eq!(
        run(&mut p, 300, 128, 64).unwrap(),
        None,
        "the request is consumed"
    );
    let c = p.counters();
    for cause in ["gap", "stamp_backwards", "size_change", "requested"] {
        assert_eq!(c.resets.get(cause), Some(&1), "{cause}");
    }
    assert_eq!(c.rejected.get("out_of_order"), Some(&1));
    assert_eq!(c.rejected.get("duplicate_stamp"), Some(&1));
}

#[test]
fn bad_cameras_are_rejected_and_counted() {
    let mut p = pipeline(&["--max-input-pixels", "100000"]);
    let good = camera(0, W, H, Encoding::Rgb8);
    let mut wrong_encoding = good.clone();
    wrong_encoding.encoding = "32FC1".into();
    wrong_encoding.step = W * 4;
    wrong_encoding.data = vec![0; (W * H * 4) as usize];
    let mut unknown = good.clone();
    unknown.encoding = "yuv422_weird".into();
    let mut short = good.clone();
    short.data.truncate(short.data.len() - 1);
    let mut empty = good.clone();
    empty.width = 0;
    empty.height = 0;
    empty.data.clear();
    empty.step = 0;
    let mut huge = good.clone();
    huge.width = 100_000;
    huge.height = 100_000;
    let mut above_limit = good.clone();
    above_limit.width = 1000;
    above_limit.height = 1000;
    let cases = [
        (wrong_encoding, "camera_encoding"),
        (unknown, "camera_encoding"),
        (short, "camera_data_length"),
        (empty, "camera_empty"),
        (huge, "camera_too_large"),
        (above_limit, "camera_too_large"),
    ];
    for (img, cause) in &cases {
        let err = p.process(img, None, Wants::ALL).unwrap_err();
        assert_eq!(err.cause(), *cause, "{err}");
    }
    assert_eq!(p.counters().processed, 0);
    assert_eq!(p.counters().rejected_total(), cases.len() as u64);
    // Nothing was consumed: the first good frame is a stream start without reset.
    let out = p.process(&good, None, Wants::ALL).unwrap();
    assert_eq!(out.reset, None);
    assert_eq!(out.frame_in_stream, 1);
    // Other colour encodings are accepted.
    for (i, enc) in [Encoding::Bgr8, Encoding::Rgba8, Encoding::Bgra8]
        .into_iter()
        .enumerate()
    {
        p.process(&camera(100 * (i as i64 + 1), W, H, enc), None, Wants::ALL)
            .unwrap();
    }
}

#[test]
fn bad_flow_is_repaired_or_treated_as_missing() {
    // flow_source topic: an unusable flow means zero flow (auto would compute it).
    let mut p = pipeline(&["--flow-source", "topic"]);
    // A few NaN/inf values: zeroed and used.
    let mut nan_flow = flow(0, W, H, 1.0);
    for i in 0..10 {
        let off = i * 8 * 13;
        nan_flow.data[off..off + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    }
    nan_flow.data[4..8].copy_from_slice(&f32::INFINITY.to_le_bytes());
    let out = p
        .process(
            &camera(0, W, H, Encoding::Rgb8),
            Some(&nan_flow),
            Wants::ALL,
        )
        .unwrap();
    assert_eq!(out.flow, FlowUse::Given);
    assert_eq!(p.counters().repaired.get("flow_nonfinite_zeroed"), Some(&1));
    // All NaN: unusable, run with zero flow.
    let all_nan = image::from_flow(
        Header::new(stamp(100), ""),
        &FlowImage::from_fn(W, H, |_, _| image::LumaA([f32::NAN, f32::NAN])),
    )
    .unwrap();
    let out = p
        .process(
            &camera(100, W, H, Encoding::Rgb8),
            Some(&all_nan),
            Wants::ALL,
        )
        .unwrap();
    assert_eq!(out.flow, FlowUse::Zero);
    // Half resolution, same aspect: resized.
    let out = p
        .process(
            &camera(200, W, H, Encoding::Rgb8),
            Some(&flow(200, W / 2, H / 2, 1.0)),
            Wants::ALL,
        )
        .unwrap();
    assert_eq!(out.flow, FlowUse::Given);
    assert_eq!(p.counters().repaired.get("flow_resized"), Some(&1));
    // Another aspect: not used.
    let out = p
        .process(
            &camera(300, W, H, Encoding::Rgb8),
            Some(&flow(300, W, W, 1.0)),
            Wants::ALL,
        )
        .unwrap();
    assert_eq!(out.flow, FlowUse::Zero);
    // Wrong encoding.
    let rgb_as_flow = camera(400, W, H, Encoding::Rgb8);
    let out = p
        .process(
            &camera(400, W, H, Encoding::Rgb8),
            Some(&rgb_as_flow),
            Wants::ALL,
        )
        .unwrap();
    assert_eq!(out.flow, FlowUse::Zero);
    let c = p.counters();
    assert_eq!(c.rejected.get("flow_nonfinite"), Some(&1));
    assert_eq!(c.rejected.get("flow_size_mismatch"), Some(&1));
    assert_eq!(c.rejected.get("flow_encoding"), Some(&1));
    assert_eq!(c.processed, 5);

    // With missing_flow skip, an unusable flow drops the frame.
    let mut skip = pipeline(&["--missing-flow", "skip", "--flow-source", "topic"]);
    let err = skip
        .process(
            &camera(0, W, H, Encoding::Rgb8),
            Some(&rgb_as_flow),
            Wants::ALL,
        )
        .unwrap_err();
    assert_eq!(err.cause(), "flow_unusable_skipped");
    assert_eq!(skip.counters().processed, 0);
}

#[test]
fn input_resolution_outputs_and_skipped_images() {
    let mut p = pipeline(&["--output-size", "input"]);
    assert_eq!(p.config().output_size, OutputSize::Input);
    let out = p
        .process(&camera(0, 96, 48, Encoding::Rgb8), None, Wants::ALL)
        .unwrap();
    assert_eq!(out.class_ids.as_ref().unwrap().dimensions(), (96, 48));
    assert_eq!(out.depth.as_ref().unwrap().dimensions(), (96, 48));
    let none = Wants {
        class_ids: false,
        depth: false,
    };
    let out = p
        .process(&camera(100, 96, 48, Encoding::Rgb8), None, none)
        .unwrap();
    assert!(out.class_ids.is_none() && out.depth.is_none());
}

#[test]
fn missing_weights_name_the_way_out() {
    let cl = CommandLine::parse(["--weights", "/nonexistent/w.bpk"]).unwrap();
    let err = load_model(&cl.node_params().unwrap())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("/nonexistent/w.bpk") && err.contains("--random-weights"),
        "{err}"
    );
}

/// A pipeline on the shipped weights (their input size from their .train.json).
fn shipped(extra: &[&str]) -> Pipeline {
    let weights = scenefilter_node::params::shipped_weights();
    let mut args = vec!["--weights", weights.to_str().unwrap()];
    args.extend_from_slice(extra);
    let cl = CommandLine::parse(args).unwrap();
    let params = cl.node_params().unwrap();
    assert_eq!(
        Some((params.input_width, params.input_height)),
        scenefilter_node::params::trained_input_size(&weights)
    );
    let (model, _) = load_model(&params).unwrap();
    Pipeline::new(model, PipelineConfig::from_params(&params))
}

/// A moving scene: a textured pattern shifted by 3 px a frame, with that flow.
fn moving(ms: i64, w: u32, h: u32) -> (Image, Image) {
    let shift = (ms / 100) as u32 * 3;
    let rgb = RgbImage::from_fn(w, h, |x, y| {
        let u = x + shift;
        image::Rgb([
            ((u * 7) ^ (y * 3)) as u8,
            ((u / 4 + y * 2) * 9) as u8,
            if y > h / 2 { 90 } else { 200 },
        ])
    });
    let header = Header::new(stamp(ms), "camera_optical_frame");
    let flow = FlowImage::from_fn(w, h, |_, _| image::LumaA([-3.0, 0.0]));
    (
        image::from_rgb8(header.clone(), &rgb).unwrap(),
        image::from_flow(header, &flow).unwrap(),
    )
}

#[test]
fn fast_and_burn_inference_give_the_same_outputs() {
    use scenefilter_node::params::Inference;
    let mut fast = shipped(&[]);
    let mut burn = shipped(&["--inference", "burn"]);
    assert_eq!(fast.inference(), Inference::Fast, "fast is the default");
    assert_eq!(burn.inference(), Inference::Burn);
    for i in 0..4 {
        let (cam, fl) = moving(i * 100, 256, 128);
        let a = fast.process(&cam, Some(&fl), Wants::ALL).unwrap();
        let b = burn.process(&cam, Some(&fl), Wants::ALL).unwrap();
        let (pa, pb) = (a.pose.translation.vector, b.pose.translation.vector);
        assert!(
            (pa - pb).norm() < 1e-4 && a.pose.rotation.angle_to(&b.pose.rotation) < 1e-4,
            "frame {i}: pose {pa} vs {pb}"
        );
        let (da, db) = (a.depth.unwrap(), b.depth.unwrap());
        let worst = da
            .as_raw()
            .iter()
            .zip(db.as_raw())
            .map(|(x, y)| (x - y).abs() / y.abs().max(1e-3))
            .fold(0f32, f32::max);
        assert!(
            worst < 1e-3,
            "frame {i}: depth differs by {worst} (relative)"
        );
        let (ca, cb) = (a.class_ids.unwrap(), b.class_ids.unwrap());
        let same = ca
            .as_raw()
            .iter()
            .zip(cb.as_raw())
            .filter(|(x, y)| x == y)
            .count();
        // Arg-max ties within float tolerance may go either way on a pixel or two.
        assert!(
            same as f64 >= 0.999 * ca.as_raw().len() as f64,
            "frame {i}: class ids agree on {same} of {} pixels",
            ca.as_raw().len()
        );
    }
    assert!(fast.counters().processed == 4 && burn.counters().processed == 4);
}

#[test]
fn skipped_decoders_leave_the_pose_and_state_unchanged() {
    let mut all = shipped(&[]);
    let mut bare = shipped(&[]);
    let none = Wants {
        class_ids: false,
        depth: false,
    };
    let mut moved = 0.0;
    for i in 0..4 {
        let (cam, fl) = moving(i * 100, 192, 96);
        let a = all.process(&cam, Some(&fl), Wants::ALL).unwrap();
        let wants = if i % 2 == 0 {
            none
        } else {
            Wants {
                class_ids: true,
                depth: false,
            }
        };
        let b = bare.process(&cam, Some(&fl), wants).unwrap();
        assert!(b.depth.is_none());
        assert_eq!(b.class_ids.is_some(), wants.class_ids);
        if let (Some(x), Some(y)) = (&a.class_ids, &b.class_ids) {
            assert_eq!(x, y, "segmentation without the depth decoder");
        }
        assert_eq!(
            a.pose, b.pose,
            "frame {i}: the same trajectory without the decoders"
        );
        moved = a.pose.translation.vector.norm();
    }
    assert!(moved > 0.0, "the trajectory moves");
}
