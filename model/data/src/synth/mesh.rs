//! Geometry: triangles with a material ([`Material`]: class, colour, texture, object) and the
//! meshes built of them (boxes, prisms, tree crowns).

use nalgebra::Vector3;

/// How a surface is textured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Tex {
    Plain,
    /// The road ribbon: attributes are (s, d).
    Road,
    Sidewalk,
    Terrain,
    Building,
    Wall,
    Fence,
    Foliage,
}

#[derive(Debug, Clone, Copy)]
pub(super) struct Material {
    pub(super) class: u8,
    pub(super) color: [f32; 3],
    pub(super) tex: Tex,
    /// Index of the moving object + 1, 0 when static.
    pub(super) object: u16,
}

#[derive(Debug, Clone, Copy)]
pub(super) struct Tri {
    pub(super) v: [Vector3<f64>; 3],
    pub(super) attr: [[f32; 2]; 3],
    pub(super) material: u32,
}

#[derive(Default)]
pub(super) struct Mesh {
    pub(super) tris: Vec<Tri>,
}

impl Mesh {
    pub(super) fn tri(&mut self, a: Vector3<f64>, b: Vector3<f64>, c: Vector3<f64>, material: u32) {
        self.tris.push(Tri {
            v: [a, b, c],
            attr: [[0.0; 2]; 3],
            material,
        });
    }

    pub(super) fn quad(
        &mut self,
        a: Vector3<f64>,
        b: Vector3<f64>,
        c: Vector3<f64>,
        d: Vector3<f64>,
        material: u32,
    ) {
        self.tri(a, b, c, material);
        self.tri(a, c, d, material);
    }

    /// A box standing on `base` (centre of its bottom face), `yaw` about z.
    pub(super) fn cuboid(
        &mut self,
        base: Vector3<f64>,
        yaw: f64,
        length: f64,
        width: f64,
        height: f64,
        material: u32,
    ) {
        let (s, c) = yaw.sin_cos();
        let fwd = Vector3::new(c, s, 0.0) * (length / 2.0);
        let left = Vector3::new(-s, c, 0.0) * (width / 2.0);
        let up = Vector3::new(0.0, 0.0, height);
        let b = [
            base + fwd + left,
            base - fwd + left,
            base - fwd - left,
            base + fwd - left,
        ];
        let t = b.map(|p| p + up);
        self.quad(b[0], b[1], b[2], b[3], material);
        self.quad(t[0], t[1], t[2], t[3], material);
        for i in 0..4 {
            let j = (i + 1) % 4;
            self.quad(b[i], b[j], t[j], t[i], material);
        }
    }

    /// A vertical prism (pole, trunk) with `sides` faces.
    pub(super) fn prism(
        &mut self,
        base: Vector3<f64>,
        radius: f64,
        height: f64,
        sides: usize,
        material: u32,
    ) {
        let ring = |z: f64| -> Vec<Vector3<f64>> {
            (0..sides)
                .map(|k| {
                    let a = k as f64 / sides as f64 * std::f64::consts::TAU;
                    base + Vector3::new(radius * a.cos(), radius * a.sin(), z)
                })
                .collect()
        };
        let (lo, hi) = (ring(0.0), ring(height));
        for k in 0..sides {
            let j = (k + 1) % sides;
            self.quad(lo[k], lo[j], hi[j], hi[k], material);
        }
        for k in 1..sides - 1 {
            self.tri(hi[0], hi[k], hi[k + 1], material);
        }
    }

    /// An octahedron crown (trees, bushes) centred at `c`.
    pub(super) fn crown(&mut self, c: Vector3<f64>, rx: f64, rz: f64, material: u32) {
        let pts = [
            c + Vector3::new(rx, 0.0, 0.0),
            c + Vector3::new(0.0, rx, 0.0),
            c + Vector3::new(-rx, 0.0, 0.0),
            c + Vector3::new(0.0, -rx, 0.0),
        ];
        let top = c + Vector3::new(0.0, 0.0, rz);
        let bottom = c - Vector3::new(0.0, 0.0, rz * 0.6);
        for k in 0..4 {
            let j = (k + 1) % 4;
            self.tri(pts[k], pts[j], top, material);
            self.tri(pts[k], pts[j], bottom, material);
        }
    }
}
