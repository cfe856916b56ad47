//! The generator: its sequences read back exactly through the reader, its flow is
//! consistent with its images, and it is deterministic for a seed.

use scenefilter_data::carla::{self, ExtrinsicsConvention, DEPTH_RESOLUTION_M};
use scenefilter_data::synth::{self, SynthConfig, SynthSequence};

fn small(frames: usize, height: usize, width: usize) -> SynthConfig {
    SynthConfig {
        width,
        height,
        frames,
        ..SynthConfig::default()
    }
}

#[test]
fn generated_sequence_reads_back_exactly() {
    let cfg = small(4, 64, 128);
    let seq = synth::generate_sequence(3, 7, 42, &cfg);
    let tmp = tempfile::tempdir().unwrap();
    let dir = synth::write_sequence(&seq, tmp.path(), &cfg).unwrap();
    assert!(dir.ends_with("Town03/seq_0007"));
    let listed = carla::list_sequences(tmp.path(), &[3], &[]).unwrap();
    assert_eq!(listed.len(), 1);
    assert_eq!(listed[0].num_frames, 4);
    let back = carla::read_sequence(&dir, None).unwrap();
    assert!(back.intrinsics_from_meta);
    assert_eq!(back.intrinsics, seq.intrinsics);
    for (t, (g, r)) in seq.frames.iter().zip(&back.frames).enumerate() {
        assert_eq!(g.rgb, r.rgb, "frame {t} rgb");
        assert_eq!(&g.class_ids, r.class_ids.as_raw(), "frame {t} class ids");
        assert_eq!(g.flow, r.flow, "frame {t} flow (float32 files are exact)");
        let worst = g
            .depth
            .data
            .iter()
            .zip(&r.depth.data)
            .map(|(a, b)| ((a - b).abs() as f64) / DEPTH_RESOLUTION_M.max(*a as f64 * 1e-7))
            .fold(0.0, f64::max);
        assert!(
            worst <= 1.0,
            "frame {t}: depth error {worst} encoding steps"
        );
        let valid = synth::read_flow_valid(&dir, t).unwrap().unwrap();
        assert_eq!(
            valid
                .as_raw()
                .iter()
                .map(|&v| (v > 0) as u8)
                .collect::<Vec<_>>(),
            g.flow_valid
        );
    }
    // Poses: the reader's REP-103 odom trajectory is the generator's own camera motion.
    let odom = carla::odom_poses(&back.extrinsics, ExtrinsicsConvention::CameraToWorld);
    let anchor = seq.frames[0].camera_to_world.inverse();
    for (t, f) in seq.frames.iter().enumerate() {
        let want = anchor * f.camera_to_world;
        let diff = (want.to_homogeneous() - odom[t].to_homogeneous()).norm();
        assert!(diff < 1e-9, "frame {t} pose differs by {diff}");
    }
    // The camera drives forward: x grows in the odom frame.
    assert!(odom[3].translation.vector.x > 1.0, "{:?}", odom[3]);
    // Many classes appear.
    let mut seen = [false; 22];
    seq.frames
        .iter()
        .flat_map(|f| &f.class_ids)
        .for_each(|&c| seen[c as usize] = true);
    assert!(seen.iter().filter(|&&s| s).count() >= 7, "{seen:?}");
}

fn bilinear(img: &image::RgbImage, x: f64, y: f64, c: usize) -> Option<f64> {
    // Continuous coordinates with pixel centres at i + 0.5.
    let (fx, fy) = (x - 0.5, y - 0.5);
    if fx < 0.0 || fy < 0.0 || fx > (img.width() - 1) as f64 || fy > (img.height() - 1) as f64 {
        return None;
    }
    let (x0, y0) = (fx.floor() as u32, fy.floor() as u32);
    let (x1, y1) = (
        (x0 + 1).min(img.width() - 1),
        (y0 + 1).min(img.height() - 1),
    );
    let (wx, wy) = (fx - x0 as f64, fy - y0 as f64);
    let p = |x: u32, y: u32| img.get_pixel(x, y)[c] as f64;
    let top = p(x0, y0) * (1.0 - wx) + p(x1, y0) * wx;
    let bottom = p(x0, y1) * (1.0 - wx) + p(x1, y1) * wx;
    Some(top * (1.0 - wy) + bottom * wy)
}

/// Whether pixel (x, y) and its 8 neighbours are one surface: same class, depth within 3 %.
fn interior(f: &synth::SynthFrame, x: usize, y: usize) -> bool {
    let (w, h) = (f.depth.width, f.depth.height);
    if x == 0 || y == 0 || x + 1 >= w || y + 1 >= h {
        return false;
    }
    let i = y * w + x;
    (y - 1..=y + 1).all(|yy| {
        (x - 1..=x + 1).all(|xx| {
            let j = yy * w + xx;
            f.class_ids[j] == f.class_ids[i]
                && (f.depth.data[j] - f.depth.data[i]).abs() <= 0.03 * f.depth.data[i]
        })
    })
}

/// Mean and 95th percentile of |I_t(p) - I_{t-1}(p - flow(p))| over static, non-occluded
/// pixels (values 0..255), with `scale` applied to the flow (0 = no motion compensation);
/// `interior_only` leaves out pixels on a class or depth edge.
fn warp_error(seq: &SynthSequence, scale: f32, interior_only: bool) -> (f64, f64, usize) {
    let mut errs = Vec::new();
    for t in 1..seq.frames.len() {
        let (prev, cur) = (&seq.frames[t - 1], &seq.frames[t]);
        let (w, h) = (cur.rgb.width() as usize, cur.rgb.height() as usize);
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                if cur.flow_valid[i] == 0
                    || cur.moving[i] != 0
                    || (interior_only && !interior(cur, x, y))
                {
                    continue;
                }
                let sx = x as f64 + 0.5 - (scale * cur.flow.u(y, x)) as f64;
                let sy = y as f64 + 0.5 - (scale * cur.flow.v(y, x)) as f64;
                let mut e = 0.0;
                let mut ok = true;
                for c in 0..3 {
                    match bilinear(&prev.rgb, sx, sy, c) {
                        Some(v) => {
                            e += (v - cur.rgb.get_pixel(x as u32, y as u32)[c] as f64).abs() / 3.0
                        }
                        None => ok = false,
                    }
                }
                if ok {
                    errs.push(e);
                }
            }
        }
    }
    errs.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    (mean, errs[errs.len() * 95 / 100], errs.len())
}

#[test]
fn flow_warps_previous_frame_onto_current() {
    // Camera noise, vignetting, glare and a wet road's mirror change a pixel's colour
    // although its surface stays put; off here, where colours are warped frame to frame.
    let cfg = SynthConfig {
        camera_effects: false,
        ..small(4, 128, 256)
    };
    for (town, index) in [(1, 0), (4, 1), (10, 2)] {
        let seq = synth::generate_sequence(town, index, 9, &cfg);
        let n = 128 * 256;
        let valid = seq.frames[1..]
            .iter()
            .map(|f| f.flow_valid.iter().filter(|&&v| v > 0).count())
            .sum::<usize>();
        assert!(
            valid as f64 > 0.8 * (3 * n) as f64,
            "town {town}: only {valid} of {} pixels valid",
            3 * n
        );
        let (mean, p95, count) = warp_error(&seq, 1.0, false);
        let (mean0, p95_0, _) = warp_error(&seq, 0.0, false);
        let (mean_i, p95_i, count_i) = warp_error(&seq, 1.0, true);
        println!("town {town}: warp error over {count} static non-occluded pixels: mean {mean:.2}, p95 {p95:.2} (0..255); without flow: mean {mean0:.2}, p95 {p95_0:.2}; off edges ({count_i} px): mean {mean_i:.2}, p95 {p95_i:.2}");
        // Measured (128x256, 3 frame pairs, towns 1/4/10): all static non-occluded pixels
        // mean 2.5-4.3, p95 12-24 (edges of thin poles, window and line edges dominate); off
        // class/depth edges mean 1.3-3.9, p95 5.5-22 (town 10, glass towers at dusk: glazed
        // facades mirror the sky, view-dependent, and tall facades alias their windows);
        // class agreement 98.9-99.1 %.
        assert!(mean < 5.5, "town {town}: mean warp error {mean}");
        assert!(p95 < 30.0, "town {town}: p95 warp error {p95}");
        assert!(
            mean_i < 5.0,
            "town {town}: mean warp error off edges {mean_i}"
        );
        assert!(
            p95_i < 28.0,
            "town {town}: p95 warp error off edges {p95_i}"
        );
        // Sharper than any bound: the true flow warps better than the same flow 15 % too
        // short or too long, whatever the scene's textures and mirrors add to the error.
        for wrong in [0.85, 1.15] {
            let (mean_w, _, _) = warp_error(&seq, wrong, false);
            println!("town {town}: flow x{wrong}: mean warp error {mean_w:.2}");
            assert!(
                mean_w > mean,
                "town {town}: flow x{wrong} warps better ({mean_w}) than the flow ({mean})"
            );
        }
        // Zero flow against the flow, measured: town 1 24.5 against 3.4, town 4 7.3 against 3.6,
        // town 10 9.2 against 4.6 (slow sequences; town 10's large street trees and mirroring
        // glass keep the flow's own error up).
        assert!(
            mean0 > 1.8 * mean,
            "town {town}: flow must explain the motion ({mean0} vs {mean})"
        );
        // Class ids carried by the flow (nearest pixel) agree with the previous frame's.
        let (mut agree, mut total) = (0usize, 0usize);
        for t in 1..seq.frames.len() {
            let (prev, cur) = (&seq.frames[t - 1], &seq.frames[t]);
            for y in 0..128 {
                for x in 0..256 {
                    let i = y * 256 + x;
                    if cur.flow_valid[i] == 0 || cur.moving[i] != 0 {
                        continue;
                    }
                    let sx = (x as f32 + 0.5 - cur.flow.u(y, x)).floor();
                    let sy = (y as f32 + 0.5 - cur.flow.v(y, x)).floor();
                    if sx < 0.0 || sy < 0.0 || sx >= 256.0 || sy >= 128.0 {
                        continue;
                    }
                    total += 1;
                    agree += (prev.class_ids[sy as usize * 256 + sx as usize] == cur.class_ids[i])
                        as usize;
                }
            }
        }
        let share = agree as f64 / total as f64;
        println!(
            "town {town}: class ids agree through the flow on {:.2} % of {total} pixels",
            100.0 * share
        );
        assert!(share > 0.98, "town {town}: {share}");
    }
}

#[test]
fn generation_is_deterministic_for_a_seed() {
    let cfg = small(2, 32, 64);
    let a = synth::generate_sequence(5, 3, 11, &cfg);
    let b = synth::generate_sequence(5, 3, 11, &cfg);
    let c = synth::generate_sequence(5, 3, 12, &cfg);
    for (fa, fb) in a.frames.iter().zip(&b.frames) {
        assert_eq!(fa.rgb, fb.rgb);
        assert_eq!(fa.flow, fb.flow);
        assert_eq!(fa.depth, fb.depth);
        assert_eq!(fa.class_ids, fb.class_ids);
    }
    assert_eq!(a.extrinsics_carla, b.extrinsics_carla);
    assert_ne!(
        a.frames[0].rgb, c.frames[0].rgb,
        "another seed gives another scene"
    );
}

#[test]
fn contact_sheet_has_four_columns() {
    let cfg = small(3, 32, 64);
    let seq = synth::generate_sequence(2, 0, 1, &cfg);
    let tmp = tempfile::tempdir().unwrap();
    let dir = synth::write_sequence(&seq, tmp.path(), &cfg).unwrap();
    let back = carla::read_sequence(&dir, None).unwrap();
    let sheet = synth::contact_sheet(&back, 2, 64);
    assert_eq!(
        (sheet.width(), sheet.height()),
        (4 * 64 + 3 * 2, 2 * 32 + 2)
    );
    // The segmentation tile is drawn in the CARLA palette.
    let id = back.frames[0].class_ids.get_pixel(10, 5)[0];
    assert_eq!(
        sheet.get_pixel(64 + 2 + 10, 5).0,
        scenefilter_data::palette::class_color(id)
    );
}

#[test]
fn twenty_frame_sequences_turn_and_vary_in_look() {
    // 2 sequences of each training town at a small size: the routes' opening manoeuvres
    // and the per-sequence looks do not depend on the image size.
    let cfg = small(20, 24, 48);
    let mut trajectories = Vec::new();
    let mut times = std::collections::BTreeSet::new();
    let mut manoeuvres = std::collections::BTreeSet::new();
    for town in [1, 3, 4, 5, 6, 7] {
        for index in 0..3 {
            let seq = synth::generate_sequence(town, index, 2027, &cfg);
            times.insert(format!("{:?}", seq.style.time));
            manoeuvres.insert(format!("{:?}", seq.manoeuvre));
            let world: Vec<_> = seq.frames.iter().map(|f| f.camera_to_world).collect();
            let anchor = world[0].inverse();
            trajectories.push(world.iter().map(|p| anchor * p).collect::<Vec<_>>());
        }
    }
    let stats = synth::RotationStats::of_trajectories(&trajectories, cfg.fps);
    println!("{stats:?}, times {times:?}, manoeuvres {manoeuvres:?}");
    // Predicting no rotation must be a poor predictor: a generator whose 20-frame
    // sequences barely turn gives an RMS of about 0.003 degrees per step.
    assert!(stats.rms_deg > 0.5, "{stats:?}");
    // 7 of these 18 sequences turn by more than 10 degrees (measured; 10 of 18 before the
    // roadside drew more of the seeded stream): a third or more must.
    assert!(stats.turning_share > 0.3, "{stats:?}");
    assert!(
        stats.turning_share < 0.95,
        "some sequences must drive straight: {stats:?}"
    );
    // A car in a town: at most ~40 degrees/s of yaw, ~4 degrees per step at 10 fps.
    assert!(stats.p90_deg < 4.5, "{stats:?}");
    assert_eq!(manoeuvres.len(), 3, "{manoeuvres:?}");
    // The times of day vary, the test town's dusk included, among the training towns.
    assert!(times.len() >= 4 && times.contains("Dusk"), "{times:?}");
}

#[test]
fn heldout_style_is_deterministic_and_keeps_the_layout() {
    let cfg = small(2, 32, 64);
    let held = SynthConfig {
        style: synth::StyleFamily::Heldout,
        ..cfg.clone()
    };
    let a = synth::generate_sequence(10, 1, 5, &held);
    let b = synth::generate_sequence(10, 1, 5, &held);
    let c = synth::generate_sequence(10, 1, 5, &cfg);
    assert_eq!(a.frames[1].rgb, b.frames[1].rgb);
    assert_eq!(a.style.family, synth::StyleFamily::Heldout);
    // The same road, plots and traffic: the same poses and labels (but for road markings
    // the two looks share), another look.
    assert_eq!(a.extrinsics_carla, c.extrinsics_carla);
    let same = a.frames[0]
        .class_ids
        .iter()
        .zip(&c.frames[0].class_ids)
        .filter(|(x, y)| x == y)
        .count();
    assert!(same as f64 > 0.97 * (32 * 64) as f64, "{same}");
    assert_ne!(a.frames[0].rgb, c.frames[0].rgb);
}

/// Mean colour and mean chroma (max - min channel) of the pixels of class `class`.
fn class_colour(seqs: &[SynthSequence], class: u8) -> ([f64; 3], f64, usize) {
    let (mut sum, mut chroma, mut n) = ([0f64; 3], 0f64, 0usize);
    for s in seqs {
        for f in &s.frames {
            for (i, p) in f.rgb.pixels().enumerate() {
                if f.class_ids[i] == class {
                    for c in 0..3 {
                        sum[c] += p[c] as f64;
                    }
                    let (mx, mn) = (p.0.iter().max().unwrap(), p.0.iter().min().unwrap());
                    chroma += (mx - mn) as f64;
                    n += 1;
                }
            }
        }
    }
    let k = n.max(1) as f64;
    (sum.map(|v| v / k), chroma / k, n)
}

#[test]
fn heldout_palette_differs_from_training_looks() {
    use scenefilter_data::palette::ids;
    let cfg = small(1, 48, 96);
    let held = SynthConfig {
        style: synth::StyleFamily::Heldout,
        ..cfg.clone()
    };
    let gen = |c: &SynthConfig| -> Vec<SynthSequence> {
        (0..8)
            .map(|i| synth::generate_sequence(1 + i % 7, i, 77, c))
            .collect()
    };
    let (train, test) = (gen(&cfg), gen(&held));
    // Vegetation: green in training (G the largest channel), autumn held out (R above G).
    let (veg_t, _, n_t) = class_colour(&train, ids::VEGETATION);
    let (veg_h, _, n_h) = class_colour(&test, ids::VEGETATION);
    println!("vegetation: training {veg_t:?} ({n_t} px), held out {veg_h:?} ({n_h} px)");
    assert!(n_t > 100 && n_h > 100);
    assert!(veg_t[1] > veg_t[0], "{veg_t:?}");
    assert!(veg_h[0] > veg_h[1] + 10.0, "{veg_h:?}");
    // Buildings: more saturated facades held out.
    let (_, chroma_t, _) = class_colour(&train, ids::BUILDING);
    let (_, chroma_h, _) = class_colour(&test, ids::BUILDING);
    println!("building chroma: training {chroma_t:.1}, held out {chroma_h:.1}");
    assert!(chroma_h > 1.5 * chroma_t, "{chroma_t} vs {chroma_h}");
    // Sidewalks: red bricks held out.
    let (walk_h, _, _) = class_colour(&test, ids::SIDEWALK);
    assert!(walk_h[0] > walk_h[2] + 15.0, "{walk_h:?}");
}

#[test]
fn labels_agree_with_depth_and_motion() {
    use scenefilter_data::carla::DEPTH_FAR_PLANE_M;
    use scenefilter_data::palette::ids;
    let cfg = small(3, 48, 96);
    let mut bonnets = 0;
    for index in 0..8 {
        let seq = synth::generate_sequence(1 + index % 7, index, 31, &cfg);
        for f in &seq.frames {
            for (i, &c) in f.class_ids.iter().enumerate() {
                let far = f.depth.data[i] >= DEPTH_FAR_PLANE_M;
                assert_eq!(c == ids::SKY, far, "sky exactly where nothing is hit ({i})");
                if f.moving[i] != 0 {
                    assert!(
                        c == ids::VEHICLES || c == ids::PEDESTRIAN,
                        "only vehicles and people move by themselves, not class {c}"
                    );
                }
            }
        }
        if seq.style.bonnet.is_some() {
            // The bonnet: Vehicles at the bottom centre, near, and it moves with the camera.
            bonnets += 1;
            let f = &seq.frames[2];
            let i = 47 * 96 + 48;
            assert_eq!(f.class_ids[i], ids::VEHICLES);
            assert!(f.depth.data[i] < 4.0, "{}", f.depth.data[i]);
            let (u, v) = (f.flow.u(47, 48), f.flow.v(47, 48));
            assert!(u.hypot(v) < 0.005, "bonnet flow {u} {v}");
        }
    }
    println!("{bonnets} of 8 sequences show the bonnet");
}

#[test]
fn class_shares_of_a_small_town_are_near_carla() {
    use scenefilter_data::palette::ids;
    let cfg = small(2, 64, 128);
    let mut shares = synth::ClassShares::default();
    for index in 0..14 {
        let town = [1, 2, 3, 4, 5, 6, 7][index as usize % 7];
        let seq = synth::generate_sequence(town, index, 2026, &cfg);
        for f in &seq.frames {
            shares.add(&f.class_ids);
        }
    }
    println!("{}", shares.table());
    // Wide bounds around CARLA's shares (synth::CARLA_SHARES): a generator that draws no
    // vegetation, or no walls, fences, static or other props, fails.
    let bounds = [
        (ids::BUILDING, 0.15, 0.50),
        (ids::ROAD, 0.15, 0.45),
        (ids::VEGETATION, 0.06, 0.30),
        (ids::SKY, 0.02, 0.25),
        (ids::SIDEWALK, 0.02, 0.14),
        (ids::ROAD_LINE, 0.005, 0.06),
        (ids::POLE, 0.004, 0.04),
        (ids::OTHER, 0.002, 0.06),
        (ids::FENCE, 0.002, 0.04),
        (ids::WALL, 0.002, 0.04),
        (ids::STATIC, 0.002, 0.04),
    ];
    for (class, lo, hi) in bounds {
        let s = shares.share(class);
        assert!(
            (lo..=hi).contains(&s),
            "class {class}: share {s:.4} outside {lo}..{hi}"
        );
    }
}
