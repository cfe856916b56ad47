//! Geometry: triangles with a material ([`Material`]: class, colour, texture, object) and the
//! meshes built of them (boxes, tapered hulls, prisms, irregular canopy blobs).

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
    /// Curb stones, posts and other plain surfaces with a little grain.
    Grain,
    /// Windows of vehicles and bus stops: dark, mirroring the sky.
    Glass,
}

#[derive(Debug, Clone, Copy)]
pub(super) struct Material {
    pub(super) class: u8,
    pub(super) color: [f32; 3],
    pub(super) tex: Tex,
    /// Index of the moving object + 1, 0 when static.
    pub(super) object: u16,
    /// Texture parameters (buildings: base height, storey height, bay width, variant).
    pub(super) params: [f32; 4],
    /// Whether the surface casts a shadow (the ground does not).
    pub(super) caster: bool,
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

    /// A hull standing on `base`, `yaw` about z: a bottom rectangle from `bottom[0]` to
    /// `bottom[1]` along its length and `bottom[2]` either side, a top rectangle `top`
    /// likewise, `height` above (car bodies and cabins, bus-stop roofs).
    pub(super) fn hull(
        &mut self,
        base: Vector3<f64>,
        yaw: f64,
        bottom: [f64; 3],
        top: [f64; 3],
        height: f64,
        material: u32,
    ) {
        let (s, c) = yaw.sin_cos();
        let at = |x: f64, y: f64, z: f64| base + Vector3::new(c * x - s * y, s * x + c * y, z);
        let b = [
            at(bottom[1], bottom[2], 0.0),
            at(bottom[0], bottom[2], 0.0),
            at(bottom[0], -bottom[2], 0.0),
            at(bottom[1], -bottom[2], 0.0),
        ];
        let t = [
            at(top[1], top[2], height),
            at(top[0], top[2], height),
            at(top[0], -top[2], height),
            at(top[1], -top[2], height),
        ];
        self.quad(b[0], b[1], b[2], b[3], material);
        self.quad(t[0], t[1], t[2], t[3], material);
        for i in 0..4 {
            let j = (i + 1) % 4;
            self.quad(b[i], b[j], t[j], t[i], material);
        }
    }

    /// An irregular blob (a tree canopy's lump, a bush): an icosahedron centred at `c` with
    /// radii `rx` (horizontal) and `rz`, each vertex pushed in or out by up to `rough` of
    /// its radius (seeded by `seed`).
    pub(super) fn blob(
        &mut self,
        c: Vector3<f64>,
        rx: f64,
        rz: f64,
        rough: f64,
        seed: u32,
        material: u32,
    ) {
        let t = (1.0 + 5f64.sqrt()) / 2.0;
        let raw = [
            [-1.0, t, 0.0],
            [1.0, t, 0.0],
            [-1.0, -t, 0.0],
            [1.0, -t, 0.0],
            [0.0, -1.0, t],
            [0.0, 1.0, t],
            [0.0, -1.0, -t],
            [0.0, 1.0, -t],
            [t, 0.0, -1.0],
            [t, 0.0, 1.0],
            [-t, 0.0, -1.0],
            [-t, 0.0, 1.0],
        ];
        let v: Vec<Vector3<f64>> = raw
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let n = Vector3::new(p[0], p[1], p[2]).normalize();
                let k =
                    1.0 + rough * (2.0 * super::noise::hash3(i as i64, 0, 7, seed) as f64 - 1.0);
                // The icosahedron's z axis is its y here: canopies are wider than tall.
                c + Vector3::new(n.x * rx, n.z * rx, n.y * rz) * k
            })
            .collect();
        const FACES: [[usize; 3]; 20] = [
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ];
        for f in FACES {
            self.tri(v[f[0]], v[f[1]], v[f[2]], material);
        }
    }
}
