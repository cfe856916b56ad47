use nalgebra::Vector3;

use super::pictures::flow_color;
use super::render::{clip_near, CamTri, NEAR};
use super::style::town_style;

#[test]
fn towns_look_different() {
    let a = town_style(1);
    let b = town_style(10);
    assert_ne!(a.sky_top, b.sky_top);
    assert_ne!(a.time, b.time);
    assert_eq!(town_style(3), town_style(3));
}

#[test]
fn flow_wheel() {
    assert_eq!(flow_color(0.0, 0.0, 1.0), [255, 255, 255]);
    assert_eq!(flow_color(1.0, 0.0, 1.0), [255, 0, 0]);
}

#[test]
fn near_clipping_keeps_the_visible_part() {
    let t = CamTri {
        p: [
            Vector3::new(-1.0, 0.0, 0.0),
            Vector3::new(1.0, 1.0, 0.0),
            Vector3::new(1.0, -1.0, 0.0),
        ],
        attr: [[0.0; 2]; 3],
        index: 0,
    };
    let parts = clip_near(&t);
    assert_eq!(parts.len(), 2);
    assert!(parts
        .iter()
        .all(|(p, _)| p.iter().all(|q| q.x >= NEAR - 1e-12)));
}

#[test]
fn hsv_primaries_and_greys() {
    use super::color::hsv;
    let close = |a: [f32; 3], b: [f32; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-6);
    assert!(close(hsv(0.0, 1.0, 1.0), [1.0, 0.0, 0.0]));
    assert!(close(hsv(120.0, 1.0, 0.5), [0.0, 0.5, 0.0]));
    assert!(close(hsv(240.0, 1.0, 1.0), [0.0, 0.0, 1.0]));
    assert!(close(hsv(-60.0, 1.0, 1.0), [1.0, 0.0, 1.0]));
    assert!(close(hsv(77.0, 0.0, 0.3), [0.3, 0.3, 0.3]));
}
