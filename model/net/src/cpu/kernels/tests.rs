//! The kernels against direct formulas: both conv paths against a direct convolution (split
//! inputs, odd sizes, folded BatchNorm), the weight and input gradients against finite sums,
//! the vectorisable exp and gates against std, the cell, pooling and resizing by hand.

use super::maps::{adaptive_avg_pool, max_pool_2x2, resize_bilinear};
use super::*;

fn exact_sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Direct 3x3 convolution, the reference.
fn reference_conv(conv: &Conv, x: &[f32], h: usize, w: usize) -> Vec<f32> {
    let mut out = vec![0.0; conv.cout * h * w];
    let p = conv.k as isize / 2;
    for o in 0..conv.cout {
        for y in 0..h {
            for xx in 0..w {
                let mut s = conv.bias[o];
                for c in 0..conv.cin {
                    for ky in 0..conv.k {
                        for kx in 0..conv.k {
                            let sy = y as isize + ky as isize - p;
                            let sx = xx as isize + kx as isize - p;
                            if sy < 0 || sx < 0 || sy >= h as isize || sx >= w as isize {
                                continue;
                            }
                            s += conv.weight[((o * conv.cin + c) * conv.k + ky) * conv.k + kx]
                                * x[(c * h + sy as usize) * w + sx as usize];
                        }
                    }
                }
                out[(o * h + y) * w + xx] = s;
            }
        }
    }
    out
}

fn pseudo_random(n: usize, seed: u32) -> Vec<f32> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s.wrapping_mul(1664525).wrapping_add(1013904223);
            (s >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        })
        .collect()
}

#[test]
fn banded_conv_matches_direct_conv_with_split_inputs() {
    for k in [1, 3] {
        let (cin, cout, h, w) = (5, 7, 9, 13);
        let conv = Conv::new(
            cout,
            cin,
            k,
            pseudo_random(cout * cin * k * k, 1),
            pseudo_random(cout, 2),
        );
        let x = pseudo_random(cin * h * w, 3);
        let expected = reference_conv(&conv, &x, h, w);
        let mut out = vec![0.0; cout * h * w];
        // Concatenation of a 2-channel and a 3-channel input.
        conv.forward(
            &[&x[..2 * h * w], &x[2 * h * w..]],
            h,
            w,
            Act::Identity,
            &mut out,
        );
        for (a, b) in out.iter().zip(&expected) {
            assert!((a - b).abs() < 1e-4, "k={k}: {a} vs {b}");
        }
        conv.forward(&[&x], h, w, Act::Relu, &mut out);
        for (a, b) in out.iter().zip(&expected) {
            assert!((a - b.max(0.0)).abs() < 1e-4);
        }
    }
}

#[test]
fn winograd_conv_matches_direct_conv_on_odd_sizes_and_split_inputs() {
    for (cin, cout, h, w) in [
        (16, 5, 9, 13),
        (24, 33, 8, 16),
        (20, 7, 1, 1),
        (17, 3, 2, 7),
    ] {
        let mut conv = Conv::new(
            cout,
            cin,
            3,
            pseudo_random(cout * cin * 9, 4),
            pseudo_random(cout, 5),
        );
        assert!(conv.winograd.is_some(), "{cin} input channels use Winograd");
        let x = pseudo_random(cin * h * w, 6);
        let expected = reference_conv(&conv, &x, h, w);
        let mut out = vec![f32::NAN; cout * h * w];
        let split = 7 * h * w;
        conv.forward(&[&x[..split], &x[split..]], h, w, Act::Identity, &mut out);
        for (i, (a, b)) in out.iter().zip(&expected).enumerate() {
            assert!((a - b).abs() < 1e-4, "{cin}x{h}x{w} at {i}: {a} vs {b}");
        }
        conv.forward(&[&x], h, w, Act::Relu, &mut out);
        for (a, b) in out.iter().zip(&expected) {
            assert!((a - b.max(0.0)).abs() < 1e-4);
        }
        // Folding a BatchNorm re-derives the Winograd filters from the new weights.
        let (two, half, zero, one) = (
            vec![2.0; cout],
            vec![0.5; cout],
            vec![0.0; cout],
            vec![1.0; cout],
        );
        conv.fold_batch_norm([&two, &half, &zero, &one], 0.0);
        let expected = reference_conv(&conv, &x, h, w);
        conv.forward(&[&x], h, w, Act::Identity, &mut out);
        for (a, b) in out.iter().zip(&expected) {
            assert!((a - b).abs() < 1e-4, "after folding: {a} vs {b}");
        }
    }
}

#[test]
fn exp_and_gates_match_std_to_float_precision() {
    // The clamp range, [-87, 88].
    for k in -1930..=1950 {
        let x = k as f32 * 0.045;
        let (e, want) = (exp_approx(x), x.exp());
        assert!(
            ((e - want) / want).abs() < 5e-7,
            "exp({x}) = {e}, not {want}"
        );
        assert!((sigmoid(x) - exact_sigmoid(x)).abs() < 1e-6, "sigmoid({x})");
        assert!((tanh(x) - x.tanh()).abs() < 1e-6, "tanh({x})");
    }
    assert!((exp_approx(-1e9) / (-87.0f32).exp() - 1.0).abs() < 5e-7);
    assert!(exp_approx(f32::INFINITY).is_finite());
    // The parallel cell update against the scalar formula.
    let plane = 3000;
    let gates = pseudo_random(4 * plane, 7)
        .iter()
        .map(|v| 8.0 * v)
        .collect::<Vec<_>>();
    let c_prev = pseudo_random(plane, 8);
    let (mut h, mut c) = (vec![0.0; plane], vec![0.0; plane]);
    let mut acts = gates.clone();
    lstm_cell(&mut acts, &c_prev, &mut c, &mut h);
    for p in 0..plane {
        let g = |k: usize| gates[k * plane + p];
        let cell = exact_sigmoid(g(1)) * c_prev[p] + exact_sigmoid(g(0)) * g(2).tanh();
        let hidden = exact_sigmoid(g(3)) * cell.tanh();
        assert!((c[p] - cell).abs() < 1e-5 && (h[p] - hidden).abs() < 1e-5);
    }
    // The cell's backward against central differences of the cell, per unit.
    let dh = pseudo_random(plane, 9);
    let mut dc = pseudo_random(plane, 10);
    let dc_next = dc.clone();
    let da = lstm_cell_backward(&acts, &c, &c_prev, &dh, &mut dc);
    for p in (0..plane).step_by(97) {
        let loss = |gates: &[f32]| {
            let g = |k: usize| gates[k * plane + p] as f64;
            let sig = |x: f64| 1.0 / (1.0 + (-x).exp());
            let cell = sig(g(1)) * c_prev[p] as f64 + sig(g(0)) * g(2).tanh();
            dh[p] as f64 * sig(g(3)) * cell.tanh() + dc_next[p] as f64 * cell
        };
        for k in 0..4 {
            let (mut up, mut down) = (gates.clone(), gates.clone());
            up[k * plane + p] += 1e-2;
            down[k * plane + p] -= 1e-2;
            let numeric = (loss(&up) - loss(&down)) / 2e-2;
            let got = da[k * plane + p] as f64;
            assert!(
                (got - numeric).abs() < 2e-3 * (1.0 + numeric.abs()),
                "gate {k} at {p}: {got} vs {numeric}"
            );
        }
    }
}

#[test]
fn pooling_by_hand() {
    let x = [1.0, 5.0, 2.0, 0.0, 3.0, 4.0, 8.0, 1.0];
    assert_eq!(max_pool_2x2(&x, 1, 2, 4), (vec![5.0, 8.0], vec![1, 2]));
    assert_eq!(adaptive_avg_pool(&x, 1, [2, 4], 1, false), vec![3.0]);
    assert_eq!(adaptive_avg_pool(&[8.0], 1, [2, 4], 1, true), vec![1.0; 8]);
    assert_eq!(
        resize_bilinear(&[0.0, 1.0], 1, [1, 2], [1, 4]),
        vec![0.0, 0.25, 0.75, 1.0]
    );
}

#[test]
fn weight_and_input_gradients_are_the_adjoints_of_the_conv() {
    // The conv is linear in its weights and in its input, so for any output gradient gy:
    // <gy, conv(x; W) - b> = <dW, W> and <gy, conv(x; W) - b> = <dx, x>.
    for (k, cin, cout, h, w) in [
        (3, 5, 7, 9, 13),
        (3, 20, 6, 8, 10),
        (3, 17, 5, 7, 9),
        (1, 6, 4, 5, 7),
    ] {
        let conv = Conv::new(
            cout,
            cin,
            k,
            pseudo_random(cout * cin * k * k, 11),
            pseudo_random(cout, 12),
        );
        let x = pseudo_random(cin * h * w, 13);
        let gy = pseudo_random(cout * h * w, 14);
        let y = conv.run(&[&x[..2 * h * w], &x[2 * h * w..]], h, w, Act::Identity);
        let dot = |a: &[f32], b: &[f32]| {
            a.iter()
                .zip(b)
                .map(|(&a, &b)| a as f64 * b as f64)
                .sum::<f64>()
        };
        let bias_part: f64 = (0..cout)
            .map(|o| {
                conv.bias[o] as f64
                    * gy[o * h * w..(o + 1) * h * w]
                        .iter()
                        .map(|&g| g as f64)
                        .sum::<f64>()
            })
            .sum();
        let lhs = dot(&gy, &y) - bias_part;
        let (mut dw, mut db) = (vec![0.0; conv.weight.len()], vec![0.0; cout]);
        conv.weight_grad(&[&x], h, w, &gy, &mut dw, Some(&mut db));
        assert!(
            (dot(&dw, &conv.weight) - lhs).abs() < 1e-4 * lhs.abs().max(1.0),
            "k={k} cin={cin}: weights"
        );
        assert!(
            (db.iter()
                .zip(&conv.bias)
                .map(|(&d, &b)| (d * b) as f64)
                .sum::<f64>()
                - bias_part)
                .abs()
                < 1e-4
        );
        let dx = conv.input_grad_conv(cin).run(&[&gy], h, w, Act::Identity);
        assert!(
            (dot(&dx, &x) - lhs).abs() < 1e-4 * lhs.abs().max(1.0),
            "k={k} cin={cin}: input"
        );
    }
}
