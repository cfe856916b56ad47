//! DIS on synthetic pairs with a known motion (shift, rotation, zoom): the end-point error
//! over the pixels that stay in view is bounded, far below zero flow's; and the typed
//! errors for inputs that do not fit.

use scenefilter_flow::{DisConfig, DisFlow, Flow, FlowError, Gray};

/// A smooth, aperiodic texture: sinusoids of several orientations and frequencies
/// (0.08..0.6 rad/px), evaluated analytically at any sub-pixel position.
fn texture(x: f32, y: f32) -> f32 {
    let mut v = 128.0;
    let mut s: u32 = 12345;
    for k in 0..14 {
        s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        let angle = (s >> 8) as f32 / (1u32 << 24) as f32 * std::f32::consts::TAU;
        s = s.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
        let phase = (s >> 8) as f32 / (1u32 << 24) as f32 * std::f32::consts::TAU;
        let freq = 0.08 + 0.04 * k as f32;
        let amp = 30.0 / (1.0 + 0.15 * k as f32);
        v += amp * ((angle.cos() * x + angle.sin() * y) * freq + phase).sin();
    }
    v
}

/// A pair where the point seen at p in the current frame was at `back(p)` in the previous
/// one; the exact flow is p - back(p).
fn pair(w: usize, h: usize, back: impl Fn(f32, f32) -> (f32, f32) + Sync) -> (Gray, Gray, Flow) {
    let prev = Gray::from_fn(w, h, texture);
    let cur = Gray::from_fn(w, h, |x, y| {
        let (qx, qy) = back(x, y);
        texture(qx, qy)
    });
    let mut exact = Flow::zeros(w, h);
    let n = w * h;
    for y in 0..h {
        for x in 0..w {
            let (qx, qy) = back(x as f32, y as f32);
            exact.data[y * w + x] = x as f32 - qx;
            exact.data[n + y * w + x] = y as f32 - qy;
        }
    }
    (prev, cur, exact)
}

/// Mean end-point error over pixels at least `margin` from the border.
fn epe(a: &Flow, b: &Flow, margin: usize) -> f32 {
    let (mut sum, mut count) = (0f64, 0usize);
    for y in margin..a.height - margin {
        for x in margin..a.width - margin {
            let (au, av) = a.at(x, y);
            let (bu, bv) = b.at(x, y);
            sum += ((au - bu).hypot(av - bv)) as f64;
            count += 1;
        }
    }
    (sum / count as f64) as f32
}

fn check(name: &str, back: impl Fn(f32, f32) -> (f32, f32) + Sync, bound: f32) {
    let (w, h) = (160, 96);
    let (prev, cur, exact) = pair(w, h, back);
    let zero = epe(&Flow::zeros(w, h), &exact, 12);
    for (preset, cfg) in [
        ("medium", DisConfig::medium()),
        ("fast", DisConfig::fast()),
        ("refined", DisConfig::refined()),
    ] {
        let flow = DisFlow::new(cfg).compute(&prev, &cur, None).unwrap();
        let e = epe(&flow, &exact, 12);
        eprintln!("{name} {preset}: EPE {e:.3} px (zero flow {zero:.3} px)");
        assert!(
            e < bound,
            "{name} {preset}: EPE {e} px over {bound} (zero flow {zero})"
        );
        assert!(
            e < 0.1 * zero,
            "{name} {preset}: EPE {e} px not far below zero flow's {zero}"
        );
    }
}

#[test]
fn shift() {
    check("shift", |x, y| (x - 3.4, y + 2.2), 0.15);
}

#[test]
fn rotation() {
    let (cx, cy) = (80.0, 48.0);
    let a = 4f32.to_radians();
    // back(p) = R(-a) (p - c) + c: the image turns by a about its centre.
    check(
        "rotation",
        move |x, y| {
            let (dx, dy) = (x - cx, y - cy);
            (
                cx + a.cos() * dx + a.sin() * dy,
                cy - a.sin() * dx + a.cos() * dy,
            )
        },
        0.25,
    );
}

#[test]
fn zoom() {
    let (cx, cy) = (80.0, 48.0);
    // Driving forward: the image grows by 6 % about its centre.
    check(
        "zoom",
        move |x, y| (cx + (x - cx) / 1.06, cy + (y - cy) / 1.06),
        0.25,
    );
}

#[test]
fn a_good_initial_guess_does_not_hurt_and_a_large_shift_needs_it_less() {
    let (w, h) = (160, 96);
    let (prev, cur, exact) = pair(w, h, |x, y| (x - 9.0, y - 1.0));
    let dis = DisFlow::new(DisConfig::medium());
    let plain = epe(&dis.compute(&prev, &cur, None).unwrap(), &exact, 16);
    // A guess 1.5 px off everywhere.
    let mut guess = exact.clone();
    guess.data.iter_mut().for_each(|v| *v += 1.5);
    let guided = epe(&dis.compute(&prev, &cur, Some(&guess)).unwrap(), &exact, 16);
    eprintln!("9 px shift: EPE {plain:.3} px alone, {guided:.3} px with a guess 1.5 px off");
    assert!(guided < 0.2, "{guided}");
    assert!(plain < 0.3, "{plain}");
}

#[test]
fn inputs_that_do_not_fit_are_typed_errors() {
    let a = Gray::from_fn(64, 48, texture);
    let b = Gray::from_fn(64, 40, texture);
    let dis = DisFlow::new(DisConfig::default());
    assert_eq!(
        dis.compute(&a, &b, None).unwrap_err(),
        FlowError::SizeMismatch {
            prev_width: 64,
            prev_height: 48,
            cur_width: 64,
            cur_height: 40
        }
    );
    let err = dis.compute(&a, &a, Some(&Flow::zeros(32, 24))).unwrap_err();
    assert!(
        matches!(
            err,
            FlowError::InitSize {
                found_width: 32,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("32x24"), "{err}");
    let err = Gray::new(4, 4, vec![0.0; 15]).unwrap_err();
    assert!(err.to_string().contains("15 values"), "{err}");
    let err = Gray::from_rgb8(&[0; 10], 2, 2).unwrap_err();
    assert!(matches!(err, FlowError::DataLength { .. }), "{err}");
    let empty = Gray::new(0, 0, vec![]).unwrap();
    assert!(matches!(
        dis.compute(&empty, &empty, None),
        Err(FlowError::Empty { .. })
    ));
    assert!(Flow::from_planar(3, 2, vec![0.0; 11]).is_err());
}

#[test]
fn identical_frames_give_zero_flow_and_tiny_frames_work() {
    let a = Gray::from_fn(64, 48, texture);
    let f = DisFlow::new(DisConfig::default())
        .compute(&a, &a, None)
        .unwrap();
    assert!(f.data.iter().all(|v| v.abs() < 1e-3));
    let t = Gray::from_fn(5, 3, texture);
    let f = DisFlow::new(DisConfig::default())
        .compute(&t, &t, None)
        .unwrap();
    assert_eq!((f.width, f.height, f.data.len()), (5, 3, 30));
    assert!(f.data.iter().all(|v| v.is_finite()));
}
