//! Surface textures: what a point of a surface looks like before light. The road (worn
//! asphalt, tyre tracks, lane lines dashed and solid, zebra crossings, stop lines, side-road
//! markings, manholes, puddles when wet), sidewalk slabs, terrain, building facades (storeys,
//! framed windows, brick or glass curtain walls, shop fronts with doors and sign bands, lit
//! windows at night), walls, fences, foliage and plain grain. The held-out family
//! (`texture_seed != 0`) draws cobbles, herringbone bricks and ribbon windows instead.

use nalgebra::Vector3;

use super::color::rgb;
use super::mesh::{Material, Tex};
use super::noise::{hash3, noise2, smooth_band};
use super::route::LANE_WIDTH;
use super::scene::{Scene, SIDE_HALF};
use crate::palette::ids;

/// A surface point before light.
pub(super) struct Surface {
    pub(super) color: [f32; 3],
    pub(super) class: u8,
    /// How much of the sky the surface mirrors (wet road, puddles, glass).
    pub(super) mirror: f32,
    /// Light of its own (lit windows).
    pub(super) emit: [f32; 3],
}

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [0, 1, 2].map(|c| a[c] + (b[c] - a[c]) * t)
}

fn scale(c: [f32; 3], k: f32) -> [f32; 3] {
    c.map(|v| v * k)
}

/// Texture of material `m` at `world` (surface `normal`, ground attributes `attr`).
pub(super) fn surface(
    scene: &Scene,
    m: &Material,
    world: &Vector3<f64>,
    normal: &Vector3<f64>,
    attr: [f32; 2],
) -> Surface {
    let seed = scene.noise_seed;
    let mut out = Surface {
        color: m.color,
        class: m.class,
        mirror: 0.0,
        emit: [0.0; 3],
    };
    let tangent = Vector3::new(-normal.y, normal.x, 0.0);
    let along = if tangent.norm() > 0.3 {
        world.dot(&tangent.normalize())
    } else {
        world.x + world.y
    };
    let k = match m.tex {
        Tex::Plain => 1.0,
        Tex::Road => return road(scene, m, world, attr),
        Tex::Sidewalk => sidewalk(scene, world, attr),
        Tex::Terrain => {
            0.72 + 0.3 * noise2(world.x * 0.25, world.y * 0.25, seed ^ 11)
                + 0.18 * noise2(world.x * 1.7, world.y * 1.7, seed ^ 13)
        }
        Tex::Building if normal.z.abs() < 0.5 => return facade(scene, m, world, along),
        Tex::Building => 0.7 + 0.1 * noise2(world.x * 0.5, world.y * 0.5, seed ^ 23),
        Tex::Wall => {
            let row = ((world.z + 100.0) / 0.25).floor();
            let brick = smooth_band((along + row * 0.4).rem_euclid(0.8), 0.03, 0.77, 0.03)
                * smooth_band((world.z + 100.0).rem_euclid(0.25), 0.02, 0.23, 0.02);
            0.78 + 0.2 * brick + 0.06 * noise2(along * 0.9, world.z * 0.9, seed ^ 29)
        }
        Tex::Fence => 0.65 + 0.35 * smooth_band(along.rem_euclid(0.3), 0.04, 0.26, 0.03),
        Tex::Foliage => {
            let (a, b) = (world.x + 0.6 * world.z, world.y - 0.6 * world.z);
            let clump = noise2(a * 1.6, b * 1.6, seed ^ 19);
            let leaf = noise2(a * 6.0, b * 6.0, seed ^ 37);
            // Sunny clumps turn yellower, deep ones darker.
            out.color = mix(
                m.color,
                [m.color[0] * 1.3, m.color[1] * 1.15, m.color[2] * 0.7],
                clump * 0.5,
            );
            0.5 + 0.45 * clump + 0.25 * leaf
        }
        Tex::Grain => {
            0.88 + 0.14 * noise2(world.x * 3.0 + world.z, world.y * 3.0 - world.z, seed ^ 41)
        }
        Tex::Glass => {
            out.mirror = 0.5;
            1.0
        }
    };
    out.color = scale(out.color, k);
    out
}

fn road(scene: &Scene, m: &Material, world: &Vector3<f64>, attr: [f32; 2]) -> Surface {
    let st = &scene.style;
    let seed = scene.noise_seed;
    let (s, d) = (attr[0] as f64, attr[1] as f64);
    let rh = scene.road_half;
    let lanes = st.lanes_per_side as f64;
    let mut k = 0.9
        + 0.1 * noise2(world.x * 1.5, world.y * 1.5, seed)
        + 0.06 * noise2(world.x * 0.2, world.y * 0.2, seed ^ 7);
    // Patches of newer or older asphalt, and darker tyre tracks in the driving lanes.
    let patch = noise2(world.x * 0.12, world.y * 0.12, seed ^ 21);
    if patch > 0.68 {
        k *= 0.86;
    } else if patch < 0.2 {
        k *= 1.07;
    }
    let in_lane = d.abs().rem_euclid(LANE_WIDTH);
    if d.abs() < lanes * LANE_WIDTH
        && ((in_lane - 0.85).abs() < 0.35 || (in_lane - 2.65).abs() < 0.35)
    {
        k *= 0.94;
    }
    if st.texture_seed != 0 {
        // Cobbles: 0.25 x 0.18 m stones with dark joints.
        let row = (s / 0.18).floor();
        let stone = smooth_band((d + row * 0.12).rem_euclid(0.25), 0.02, 0.23, 0.02)
            * smooth_band(s.rem_euclid(0.18), 0.02, 0.16, 0.02);
        let shade = hash3((d / 0.25).floor() as i64, row as i64, 3, st.texture_seed);
        k *= 0.7 + 0.2 * stone + 0.15 * shade;
    }
    let mut color = scale(m.color, k);
    let mut class = ids::ROAD;
    if let Some(line) = road_marking(scene, s, d) {
        color = scale(line, 0.95 + 0.05 * k);
        class = ids::ROAD_LINE;
    } else if manhole(seed, s, d, rh) {
        // Cast iron with a grid of ribs.
        let ribs = ((s * 9.0).sin() * (d * 9.0).sin() > 0.0) as u8 as f32;
        color = scale(m.color, 0.5 + 0.15 * ribs);
    }
    let mut mirror = 0.0;
    if st.wet > 0.0 {
        color = scale(color, 1.0 - 0.35 * st.wet);
        mirror = 0.12 * st.wet;
        let puddle = noise2(world.x * 0.35, world.y * 0.35, seed ^ 31);
        if puddle > 0.78 - 0.25 * st.wet {
            mirror = 0.75 * st.wet;
            color = scale(color, 0.6);
        }
    }
    Surface {
        color,
        class,
        mirror,
        emit: [0.0; 3],
    }
}

/// The colour of the marking at road coordinates (s, d), if any.
fn road_marking(scene: &Scene, s: f64, d: f64) -> Option<[f32; 3]> {
    let st = &scene.style;
    let white = rgb(230, 230, 225);
    let rh = scene.road_half;
    let lanes = st.lanes_per_side as f64;
    let half_w = 0.08;
    if let Some(c) = scene.crossing_near(s, 6.0) {
        let u = (s - c).abs();
        if d.abs() > rh + 0.01 {
            // The side road: a dashed centre line and a crossing at its mouth.
            if u < SIDE_HALF - 0.5 {
                if (d.abs() - rh - 2.5).abs() < 1.5 && (s - c + 100.0).rem_euclid(1.0) < 0.5 {
                    return Some(white);
                }
                if (s - c).abs() < half_w
                    && (d.abs() / 3.0).rem_euclid(2.0) < 1.0
                    && d.abs() > rh + 5.0
                {
                    return Some(white);
                }
            }
            return None;
        }
        if u < SIDE_HALF {
            return None;
        }
        if u > SIDE_HALF + 1.0 && u < SIDE_HALF + 4.0 && d.abs() < rh - 0.3 {
            return ((d + 100.0).rem_euclid(1.0) < 0.5).then_some(white);
        }
        let approach = if s < c { d < 0.0 } else { d > 0.0 };
        if u > SIDE_HALF + 4.5 && u < SIDE_HALF + 4.9 && approach && d.abs() < lanes * LANE_WIDTH {
            return Some(white);
        }
    }
    if d.abs() < half_w * if st.yellow_center { 2.5 } else { 1.0 } {
        if st.yellow_center {
            if (d.abs() - 0.12).abs() < half_w {
                return Some(rgb(220, 180, 40));
            }
        } else if (s / 3.0).rem_euclid(2.0) < 1.0 {
            return Some(white);
        }
    }
    for k_lane in 1..(lanes as usize) {
        let off = k_lane as f64 * LANE_WIDTH;
        if (d.abs() - off).abs() < half_w && (s / 3.0).rem_euclid(2.0) < 1.0 {
            return Some(white);
        }
    }
    // The solid edge line (or the parking lane's line).
    let edge = if st.parking {
        lanes * LANE_WIDTH
    } else {
        lanes * LANE_WIDTH - 0.1
    };
    ((d.abs() - edge).abs() < half_w * 1.2).then_some(white)
}

/// A manhole cover (radius 0.35 m) somewhere in each 18 m of road.
fn manhole(seed: u32, s: f64, d: f64, rh: f64) -> bool {
    let cell = (s / 18.0).floor();
    let cs = cell * 18.0 + 2.0 + 14.0 * hash3(cell as i64, 1, 0, seed ^ 43) as f64;
    let cd = (hash3(cell as i64, 2, 0, seed ^ 43) as f64 - 0.5) * 1.4 * rh;
    (s - cs).powi(2) + (d - cd).powi(2) < 0.35 * 0.35
}

fn sidewalk(scene: &Scene, world: &Vector3<f64>, attr: [f32; 2]) -> f32 {
    let (s, d) = (attr[0] as f64, attr[1] as f64);
    let seed = scene.noise_seed;
    let grain = 0.93 + 0.1 * noise2(world.x * 0.8, world.y * 0.8, seed ^ 3);
    let wet = 1.0 - 0.25 * scene.style.wet;
    if scene.style.texture_seed != 0 {
        // Herringbone bricks: 0.2 x 0.1 m, the orientation alternating in 0.4 m cells.
        let (a, b) = (
            (s + d) * std::f64::consts::FRAC_1_SQRT_2,
            (s - d) * std::f64::consts::FRAC_1_SQRT_2,
        );
        let flip = ((a / 0.4).floor() + (b / 0.4).floor()).rem_euclid(2.0) < 1.0;
        let (x, y) = if flip { (a, b) } else { (b, a) };
        let brick = smooth_band(x.rem_euclid(0.2), 0.015, 0.185, 0.015)
            * smooth_band(y.rem_euclid(0.1), 0.012, 0.088, 0.012);
        return (0.72 + 0.28 * brick) * grain * wet;
    }
    let grout = 1.0
        - 0.25
            * (1.0
                - smooth_band(s.rem_euclid(1.5), 0.06, 1.44, 0.05)
                    * smooth_band(d.abs().rem_euclid(1.5), 0.06, 1.44, 0.05));
    grout * grain * wet
}

/// A building's wall: storeys of framed windows (plaster, brick or a glass curtain wall; the
/// held-out family: ribbon windows), a shop front with doors and a sign band on the ground
/// floor of shops, a dark plinth.
fn facade(scene: &Scene, m: &Material, world: &Vector3<f64>, along: f64) -> Surface {
    let st = &scene.style;
    let seed = scene.noise_seed;
    let [ground, storey, bay, variant] = m.params;
    let (storey, bay) = (storey as f64, bay as f64);
    let kind = variant as u32 % 4;
    let shop = variant as u32 >= 4;
    let z = world.z - ground as f64;
    let level = (z / storey).floor();
    let fz = z - level * storey;
    let col = (along / bay).floor();
    let fa = along - col * bay;
    let cell = hash3(col as i64, level as i64, 5, seed);
    let mut wall = scale(
        m.color,
        0.95 + 0.08 * noise2(along * 0.7, z * 0.7, seed ^ 17),
    );
    if kind == 1 {
        let row = ((z + 100.0) / 0.22).floor();
        let brick = smooth_band((along + row * 0.35).rem_euclid(0.7), 0.03, 0.67, 0.03)
            * smooth_band((z + 100.0).rem_euclid(0.22), 0.02, 0.2, 0.02);
        wall = scale(wall, 0.8 + 0.2 * brick);
    }
    let glass_at = |sky: f32| {
        let g = scale(st.glass, 0.85 + 0.3 * cell);
        (g, sky)
    };
    let mut out = Surface {
        color: wall,
        class: ids::BUILDING,
        mirror: 0.0,
        emit: [0.0; 3],
    };
    if z < 0.3 {
        out.color = scale(wall, 0.6);
        return out;
    }
    let ground_floor = storey * 1.25;
    if shop && z < ground_floor {
        let sign_band = smooth_band(z, ground_floor - 0.75, ground_floor - 0.15, 0.03);
        let door = col.rem_euclid(3.0) < 1.0 && smooth_band(fa, 0.3 * bay, 0.7 * bay, 0.03) > 0.5;
        if sign_band > 0.5 {
            let hue = hash3(col as i64 / 3, 0, 9, seed);
            out.color = mix(rgb(170, 40, 40), rgb(40, 80, 160), hue);
        } else if door && z < 2.3 {
            out.color = rgb(70, 50, 35);
        } else if z > 0.45
            && z < ground_floor - 0.8
            && smooth_band(fa, 0.12, bay - 0.12, 0.03) > 0.5
        {
            let (g, mirror) = glass_at(0.35);
            out.color = g;
            out.mirror = mirror;
            if st.lit_windows > 0.0 {
                out.emit = [0.9, 0.75, 0.5];
            }
        }
        return out;
    }
    let window = match kind {
        2 => {
            // Curtain wall: glass with mullions and floor slabs.
            smooth_band(fz, 0.35, storey - 0.05, 0.03)
                * smooth_band(fa.rem_euclid(bay / 2.0), 0.05, bay / 2.0 - 0.05, 0.02)
        }
        3 => {
            smooth_band(fz, 1.0, storey - 0.6, 0.04)
                * smooth_band(along.rem_euclid(1.5), 0.08, 1.42, 0.03)
        }
        _ => {
            let w = if kind == 1 { 0.3 } else { 0.22 };
            let win = smooth_band(fz, 0.9, storey - 0.45, 0.04)
                * smooth_band(fa, w * bay, (1.0 - w) * bay, 0.04);
            let frame = smooth_band(fz, 0.82, storey - 0.37, 0.03)
                * smooth_band(fa, w * bay - 0.08, (1.0 - w) * bay + 0.08, 0.03);
            // Frames lighter than the wall, a cornice line at each floor.
            if frame > 0.5 && win < 0.5 {
                out.color = mix(wall, [0.85, 0.85, 0.82], 0.6);
            }
            if fz < 0.12 {
                out.color = scale(wall, 1.12);
            }
            win
        }
    };
    if window > 0.5 {
        let (g, mirror) = glass_at(if kind == 2 { 0.55 } else { 0.35 });
        out.color = mix(out.color, g, window);
        out.mirror = mirror * window;
        if hash3(col as i64, level as i64, 11, seed) < st.lit_windows {
            out.emit = [0.85, 0.7, 0.45];
        }
    }
    out
}
