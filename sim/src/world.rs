//! The static world: the floor plane `z = 0` and the objects standing on it, with ray casting
//! and shading. World frame: z up, metres.

use nalgebra::Vector3;

use super::prints::{Design, Shape};
use super::rng::{hash2, SplitMix64};
use super::texture::{fast_log2, Photo, Texture, Wrap};

/// Direction towards the light (unit, world frame): high, from `+x`, `-y`.
pub(crate) const LIGHT: [f64; 3] = [0.357_328_937, -0.255_234_955, 0.898_427_041];
/// Ambient part of the shading.
const AMBIENT: f32 = 0.38;
/// Diffuse (Lambert) part of the shading.
const DIFFUSE: f32 = 0.62;

fn light() -> Vector3<f64> {
    Vector3::from(LIGHT)
}

/// A floor texture tiled over the plane.
#[derive(Clone, Debug)]
pub(crate) struct Tiled {
    pub tex: Texture,
    /// Metres per texel of the finest level.
    pub texel_m: f32,
    pub gain: f32,
    pub bias: f32,
}

/// One patch of the patchwork floor: a texture at its own scale, rotation and tone.
#[derive(Clone, Copy, Debug)]
struct Patch {
    seed: [f64; 2],
    tex: usize,
    /// `cos`, `sin` of the rotation of the texture.
    rot: [f32; 2],
    /// Metres per texel.
    texel_m: f32,
    offset: [f32; 2],
    gain: f32,
    bias: f32,
}

/// A Voronoi patchwork of textures: a jittered grid of `n` x `n` cells of `pitch` metres,
/// repeated periodically.
#[derive(Clone, Debug)]
pub(crate) struct Patchwork {
    textures: Vec<Texture>,
    widths: Vec<f32>,
    patches: Vec<Patch>,
    n: usize,
    pitch: f64,
    /// A `LOOKUP` x `LOOKUP` grid over one period: the patch that owns all of a grid cell, or
    /// `u16::MAX` where the cell straddles a border and needs the full search.
    lookup: Vec<u16>,
}

/// Lookup grid cells per patch cell along each axis.
const LOOKUP_PER_CELL: usize = 8;

/// The floor's appearance.
#[derive(Clone, Debug)]
pub(crate) enum Floor {
    Tiled(Tiled),
    Patchwork(Patchwork),
}

impl Patchwork {
    /// A patchwork of `textures` (each with its range of texel sizes, metres) in cells of
    /// `pitch` metres, each patch's albedo mapped to `bias + gain * a` with `gain` and `bias`
    /// drawn from `tone = [gain_lo, gain_hi, bias_lo, bias_hi]`.
    pub fn new(
        textures: Vec<(Texture, [f32; 2])>,
        pitch: f64,
        tone: [f64; 4],
        rng: &mut SplitMix64,
    ) -> Patchwork {
        let n = 32;
        let widths = textures.iter().map(|(t, _)| t.width() as f32).collect();
        let mut patches = Vec::with_capacity(n * n);
        for j in 0..n {
            for i in 0..n {
                let tex = rng.below(textures.len());
                let [lo, hi] = textures.get(tex).map_or([0.001, 0.001], |(_, r)| *r);
                let angle = rng.range(0.0, std::f64::consts::TAU) as f32;
                patches.push(Patch {
                    // Jitter within 0.2..0.8 keeps every point's nearest seed in its 3x3 cells.
                    seed: [
                        (i as f64 + rng.range(0.2, 0.8)) * pitch,
                        (j as f64 + rng.range(0.2, 0.8)) * pitch,
                    ],
                    tex,
                    rot: [angle.cos(), angle.sin()],
                    texel_m: if hi > lo {
                        rng.range(f64::from(lo), f64::from(hi)) as f32
                    } else {
                        lo
                    },
                    offset: [rng.uniform() as f32, rng.uniform() as f32],
                    gain: rng.range(tone[0], tone[1]) as f32,
                    bias: rng.range(tone[2], tone[3]) as f32,
                });
            }
        }
        let mut p = Patchwork {
            textures: textures.into_iter().map(|(t, _)| t).collect(),
            widths,
            patches,
            n,
            pitch,
            lookup: Vec::new(),
        };
        let g = n * LOOKUP_PER_CELL;
        let cell = pitch / LOOKUP_PER_CELL as f64;
        // A point of a grid cell is within `reach` of its centre: the owner cannot change
        // inside the cell when the two nearest seeds' distances differ by more than 2 reach.
        let reach = cell * std::f64::consts::FRAC_1_SQRT_2 * 1.001;
        let mut lookup = vec![u16::MAX; g * g];
        for gy in 0..g {
            for gx in 0..g {
                let x = (gx as f64 + 0.5) * cell;
                let y = (gy as f64 + 0.5) * cell;
                let (best, d1, d2) = p.nearest_two(x, y);
                if d2.sqrt() - d1.sqrt() > 2.0 * reach {
                    if let Ok(b) = u16::try_from(best) {
                        lookup[gy * g + gx] = b;
                    }
                }
            }
        }
        p.lookup = lookup;
        p
    }

    /// The cell whose seed is nearest to `(x, y)` and the two smallest squared distances.
    fn nearest_two(&self, x: f64, y: f64) -> (usize, f64, f64) {
        let (ci, cj) = ((x / self.pitch).floor(), (y / self.pitch).floor());
        let (mut d1, mut d2, mut best) = (f64::INFINITY, f64::INFINITY, 0);
        for dj in -1..=1 {
            for di in -1..=1 {
                let (idx, sx, sy) = self.seed_near(ci + f64::from(di), cj + f64::from(dj));
                let d = (x - sx).powi(2) + (y - sy).powi(2);
                if d < d1 {
                    d2 = d1;
                    d1 = d;
                    best = idx;
                } else if d < d2 {
                    d2 = d;
                }
            }
        }
        (best, d1, d2)
    }

    /// Index and seed position of the periodic copy of grid cell `(gi, gj)`.
    #[inline]
    fn seed_near(&self, gi: f64, gj: f64) -> (usize, f64, f64) {
        let n = self.n as i64;
        let wi = (gi as i64).rem_euclid(n);
        let wj = (gj as i64).rem_euclid(n);
        let idx = (wj * n + wi) as usize;
        let seed = self.patches.get(idx).map_or([0.0, 0.0], |p| p.seed);
        (
            idx,
            seed[0] + (gi - wi as f64) * self.pitch,
            seed[1] + (gj - wj as f64) * self.pitch,
        )
    }

    fn albedo(&self, x: f64, y: f64, footprint: f32) -> f32 {
        let period = self.n as f64 * self.pitch;
        let g = self.n * LOOKUP_PER_CELL;
        let xm = x - period * (x / period).floor();
        let ym = y - period * (y / period).floor();
        let cell = self.pitch / LOOKUP_PER_CELL as f64;
        let gx = ((xm / cell) as usize).min(g - 1);
        let gy = ((ym / cell) as usize).min(g - 1);
        let owner = self.lookup.get(gy * g + gx).copied().unwrap_or(u16::MAX);
        if owner != u16::MAX {
            if let Some(p) = self.patches.get(usize::from(owner)) {
                let wrap = |d: f64| {
                    if d > period / 2.0 {
                        d - period
                    } else if d < -period / 2.0 {
                        d + period
                    } else {
                        d
                    }
                };
                return self.patch_albedo(p, wrap(xm - p.seed[0]), wrap(ym - p.seed[1]), footprint);
            }
        }
        self.albedo_search(x, y, footprint)
    }

    fn albedo_search(&self, x: f64, y: f64, footprint: f32) -> f32 {
        let (ci, cj) = ((x / self.pitch).floor(), (y / self.pitch).floor());
        let mut best = f64::INFINITY;
        let mut found = None;
        for dj in -1..=1 {
            for di in -1..=1 {
                let (idx, sx, sy) = self.seed_near(ci + f64::from(di), cj + f64::from(dj));
                let d = (x - sx).powi(2) + (y - sy).powi(2);
                if d < best {
                    best = d;
                    found = Some((idx, x - sx, y - sy));
                }
            }
        }
        match found.and_then(|(i, dx, dy)| self.patches.get(i).map(|p| (p, dx, dy))) {
            Some((p, dx, dy)) => self.patch_albedo(p, dx, dy, footprint),
            None => 0.5,
        }
    }

    /// Albedo of patch `p` at `(dx, dy)` metres from its seed.
    #[inline]
    fn patch_albedo(&self, p: &Patch, dx: f64, dy: f64, footprint: f32) -> f32 {
        let (Some(tex), Some(&w)) = (self.textures.get(p.tex), self.widths.get(p.tex)) else {
            return 0.5;
        };
        let (dx, dy) = (dx as f32, dy as f32);
        let lx = p.rot[0] * dx - p.rot[1] * dy;
        let ly = p.rot[1] * dx + p.rot[0] * dy;
        let scale = 1.0 / (p.texel_m * w);
        let lod = fast_log2(footprint / p.texel_m);
        let a = tex.sample(lx * scale + p.offset[0], ly * scale + p.offset[1], lod);
        (p.bias + p.gain * a).clamp(0.02, 0.98)
    }
}

impl Floor {
    /// Albedo at floor point `(x, y)` seen with a pixel footprint of `footprint` metres.
    #[inline]
    pub fn albedo(&self, x: f64, y: f64, footprint: f32) -> f32 {
        match self {
            Floor::Tiled(t) => {
                let s = 1.0 / (t.texel_m * t.tex.width() as f32);
                let lod = fast_log2(footprint / t.texel_m);
                let a = t.tex.sample(x as f32 * s, y as f32 * s, lod);
                (t.bias + t.gain * a).clamp(0.0, 1.0)
            }
            Floor::Patchwork(p) => p.albedo(x, y, footprint),
        }
    }
}

/// A uniform white floor with faint large stains: very few features (the *Laboratory* floor).
pub(crate) fn white_floor(rng: &mut SplitMix64) -> Tiled {
    let n = 256;
    let mut data = vec![0.0f32; n * n];
    // Smooth value noise: a few octaves of bilinearly interpolated random grids.
    for (octave, amp) in [(4usize, 0.025f32), (8, 0.012), (16, 0.006)] {
        let g: Vec<f32> = (0..octave * octave)
            .map(|_| rng.range(-1.0, 1.0) as f32)
            .collect();
        for y in 0..n {
            for x in 0..n {
                let fx = x as f32 / n as f32 * octave as f32;
                let fy = y as f32 / n as f32 * octave as f32;
                let (x0, y0) = (fx.floor() as usize, fy.floor() as usize);
                let (tx, ty) = (fx - x0 as f32, fy - y0 as f32);
                let (tx, ty) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
                let at = |i: usize, j: usize| {
                    g.get((j % octave) * octave + (i % octave))
                        .copied()
                        .unwrap_or(0.0)
                };
                let top = at(x0, y0) + (at(x0 + 1, y0) - at(x0, y0)) * tx;
                let bot = at(x0, y0 + 1) + (at(x0 + 1, y0 + 1) - at(x0, y0 + 1)) * tx;
                data[y * n + x] += amp * (top + (bot - top) * ty);
            }
        }
    }
    let base = 0.86;
    data.iter_mut().for_each(|v| *v += base);
    Tiled {
        tex: Texture::new(n, n, data, Wrap::Repeat, Wrap::Repeat),
        texel_m: 0.01,
        gain: 1.0,
        bias: 0.0,
    }
}

/// A photo tiled over the floor with mirrored repeats, `texel_m` metres per pixel.
pub(crate) fn photo_floor(photo: &Photo, texel_m: f32, gain: f32, bias: f32) -> Tiled {
    let w = super::texture::pow2_floor(photo.w).clamp(16, 2048);
    let h = super::texture::pow2_floor(photo.h).clamp(16, 2048);
    // Keep texel_m for the original width: the resampled texture spans the same metres.
    let span = texel_m * photo.w as f32;
    let tex = Texture::from_photo(photo, w, h, Wrap::Mirror);
    // Anisotropic resampling (w/h differing from the photo's aspect) is accepted: the floor only
    // needs the photo's statistics.
    Tiled {
        texel_m: span / w as f32,
        tex,
        gain,
        bias,
    }
}

/// An object that the rays of an image row may hit, between columns `lo` and `hi` (pixels).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Candidate {
    pub index: u16,
    pub lo: f32,
    pub hi: f32,
}

/// What a ray hits first.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Hit {
    /// Ray parameter: the depth along the camera z axis when the ray direction has camera z 1.
    pub t: f64,
    /// Shaded radiance, `[0, ~1]`.
    pub radiance: f32,
}

/// A textured face of an object.
#[derive(Clone, Debug)]
struct Face {
    tex: Texture,
    /// Metres per texel (geometric mean of both axes).
    texel_m: f32,
}

/// The shadow an object casts on the floor.
#[derive(Clone, Debug)]
enum Shadow {
    /// Convex polygon, counter-clockwise.
    Polygon(Vec<[f64; 2]>),
    /// Capsule: points within `radius` of the segment `a`–`b`.
    Capsule {
        a: [f64; 2],
        b: [f64; 2],
        radius: f64,
    },
}

/// An object placed in the world.
#[derive(Clone, Debug)]
pub(crate) struct Object {
    pub name: &'static str,
    pub category: &'static str,
    pub shape: Shape,
    /// Centre of the object, world frame, metres (z = half its height).
    pub centre: Vector3<f64>,
    /// Rotation about world z, radians (object x axis at `(cos, sin, 0)`).
    pub yaw: f64,
    cos: f64,
    sin: f64,
    /// Radius of the bounding sphere about `centre`, metres.
    pub bound: f64,
    faces: Vec<Face>,
    shadow: Shadow,
    shadow_centre: [f64; 2],
    shadow_bound: f64,
}

fn convex_hull(mut pts: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut lower: Vec<[f64; 2]> = Vec::new();
    for &p in &pts {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], p) <= 0.0 {
            lower.pop();
        }
        lower.push(p);
    }
    let mut upper: Vec<[f64; 2]> = Vec::new();
    for &p in pts.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], p) <= 0.0 {
            upper.pop();
        }
        upper.push(p);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

impl Object {
    /// Places `design` with its centre above `(x, y)` and rotated by `yaw` about z.
    pub fn new(design: Design, x: f64, y: f64, yaw: f64) -> Object {
        let size = design.shape.size();
        let centre = Vector3::new(x, y, size[2] / 2.0);
        let (sin, cos) = yaw.sin_cos();
        let bound = 0.5 * (size[0].powi(2) + size[1].powi(2) + size[2].powi(2)).sqrt();
        let l = light();
        let project = |p: Vector3<f64>| [p.x - p.z / l.z * l.x, p.y - p.z / l.z * l.y];
        let shadow = match design.shape {
            Shape::Cuboid { size } => {
                let mut pts = Vec::with_capacity(8);
                for k in 0..8 {
                    let sx = if k & 1 == 0 { -0.5 } else { 0.5 } * size[0];
                    let sy = if k & 2 == 0 { -0.5 } else { 0.5 } * size[1];
                    let sz = if k & 4 == 0 { 0.0 } else { size[2] };
                    let p = Vector3::new(x + cos * sx - sin * sy, y + sin * sx + cos * sy, sz);
                    pts.push(project(p));
                }
                Shadow::Polygon(convex_hull(pts))
            }
            Shape::Cylinder { radius, height } => Shadow::Capsule {
                a: [x, y],
                b: project(Vector3::new(x, y, height)),
                radius,
            },
        };
        let top = project(Vector3::new(x, y, size[2]));
        let shadow_centre = [(x + top[0]) / 2.0, (y + top[1]) / 2.0];
        let shadow_bound = ((top[0] - x).powi(2) + (top[1] - y).powi(2)).sqrt() / 2.0
            + 0.5 * (size[0].powi(2) + size[1].powi(2)).sqrt();
        let face_m: Vec<f64> = match design.shape {
            Shape::Cuboid { size } => vec![
                size[1] * size[2],
                size[1] * size[2],
                size[0] * size[2],
                size[0] * size[2],
                size[0] * size[1],
            ],
            Shape::Cylinder { radius, height } => vec![std::f64::consts::TAU * radius * height],
        };
        let faces = design
            .faces
            .into_iter()
            .zip(face_m)
            .map(|(c, area)| {
                let texel_m = (area / (c.w * c.h) as f64).sqrt() as f32;
                let wrap_u = if matches!(design.shape, Shape::Cylinder { .. }) {
                    Wrap::Repeat
                } else {
                    Wrap::Clamp
                };
                Face {
                    tex: c.into_texture(wrap_u, Wrap::Clamp),
                    texel_m,
                }
            })
            .collect();
        Object {
            name: design.name,
            category: design.category,
            shape: design.shape,
            centre,
            yaw,
            cos,
            sin,
            bound,
            faces,
            shadow,
            shadow_centre,
            shadow_bound,
        }
    }

    /// Whether the plane through `o` with unit normal `n` comes within the bounding circle of
    /// this object's shadow (on the floor).
    #[inline]
    pub fn shadow_touches_plane(&self, n: &Vector3<f64>, o: &Vector3<f64>) -> bool {
        let c = Vector3::new(self.shadow_centre[0], self.shadow_centre[1], 0.0);
        n.dot(&(c - o)).abs() <= self.shadow_bound
    }

    /// Whether the floor point `(x, y)` is in this object's shadow.
    #[inline]
    fn shadows(&self, x: f64, y: f64) -> bool {
        let dx = x - self.shadow_centre[0];
        let dy = y - self.shadow_centre[1];
        if dx * dx + dy * dy > self.shadow_bound * self.shadow_bound {
            return false;
        }
        match &self.shadow {
            Shadow::Polygon(poly) => {
                let n = poly.len();
                (0..n).all(|i| {
                    let (Some(a), Some(b)) = (poly.get(i), poly.get((i + 1) % n)) else {
                        return false;
                    };
                    (b[0] - a[0]) * (y - a[1]) - (b[1] - a[1]) * (x - a[0]) >= 0.0
                })
            }
            Shadow::Capsule { a, b, radius } => {
                let (abx, aby) = (b[0] - a[0], b[1] - a[1]);
                let (apx, apy) = (x - a[0], y - a[1]);
                let len2 = abx * abx + aby * aby;
                let s = if len2 > 0.0 {
                    ((apx * abx + apy * aby) / len2).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let (qx, qy) = (apx - s * abx, apy - s * aby);
                qx * qx + qy * qy <= radius * radius
            }
        }
    }

    /// The first intersection of the ray `o + t d` (`t > 0`) with this object: `(t, normal in
    /// the object frame, albedo)` where the albedo is looked up with a pixel footprint of
    /// `pixel_angle * t * |d|` metres across the ray.
    #[inline]
    fn intersect(
        &self,
        o: &Vector3<f64>,
        d: &Vector3<f64>,
        pixel_angle: f64,
    ) -> Option<(f64, Vector3<f64>, f32)> {
        // Into the object frame.
        let (px, py, pz) = (
            o.x - self.centre.x,
            o.y - self.centre.y,
            o.z - self.centre.z,
        );
        let (c, s) = (self.cos, self.sin);
        let ol = Vector3::new(c * px + s * py, -s * px + c * py, pz);
        let dl = Vector3::new(c * d.x + s * d.y, -s * d.x + c * d.y, d.z);
        match self.shape {
            Shape::Cuboid { size } => {
                let half = [size[0] / 2.0, size[1] / 2.0, size[2] / 2.0];
                let mut t_near = f64::NEG_INFINITY;
                let mut t_far = f64::INFINITY;
                let mut axis = 0usize;
                let mut positive = false;
                for a in 0..3 {
                    let (oa, da, h) = (ol[a], dl[a], half[a]);
                    if da.abs() < 1e-15 {
                        if oa.abs() > h {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / da;
                    let t1 = (-h - oa) * inv;
                    let t2 = (h - oa) * inv;
                    let (lo, hi, pos) = if t1 < t2 {
                        (t1, t2, false)
                    } else {
                        (t2, t1, true)
                    };
                    if lo > t_near {
                        t_near = lo;
                        axis = a;
                        positive = pos;
                    }
                    t_far = t_far.min(hi);
                }
                if t_near > t_far || t_near <= 1e-9 {
                    return None;
                }
                let p = ol + dl * t_near;
                let mut n = Vector3::zeros();
                n[axis] = if positive { 1.0 } else { -1.0 };
                let (face, u, v) = match (axis, positive) {
                    (0, true) => (0, (half[1] + p.y) / size[1], (half[2] - p.z) / size[2]),
                    (0, false) => (1, (half[1] - p.y) / size[1], (half[2] - p.z) / size[2]),
                    (1, true) => (2, (half[0] - p.x) / size[0], (half[2] - p.z) / size[2]),
                    (1, false) => (3, (half[0] + p.x) / size[0], (half[2] - p.z) / size[2]),
                    (2, true) => (4, (half[0] + p.x) / size[0], (half[1] - p.y) / size[1]),
                    _ => return Some((t_near, n, 0.1)),
                };
                let cos_i = (dl[axis].abs() / dl.norm()).max(0.05);
                let albedo = self.face_albedo(face, u, v, pixel_angle * t_near * dl.norm(), cos_i);
                Some((t_near, n, albedo))
            }
            Shape::Cylinder { radius, height } => {
                let half_h = height / 2.0;
                let mut best: Option<(f64, Vector3<f64>, f32)> = None;
                let a = dl.x * dl.x + dl.y * dl.y;
                if a > 1e-18 {
                    let b = ol.x * dl.x + ol.y * dl.y;
                    let cc = ol.x * ol.x + ol.y * ol.y - radius * radius;
                    let disc = b * b - a * cc;
                    if disc >= 0.0 {
                        let t = (-b - disc.sqrt()) / a;
                        let z = ol.z + t * dl.z;
                        if t > 1e-9 && z.abs() <= half_h {
                            let px = ol.x + t * dl.x;
                            let py = ol.y + t * dl.y;
                            let n = Vector3::new(px / radius, py / radius, 0.0);
                            let u = py.atan2(px) / std::f64::consts::TAU + 0.5;
                            let v = (half_h - z) / height;
                            let cos_i = (n.dot(&dl).abs() / dl.norm()).max(0.05);
                            let albedo =
                                self.face_albedo(0, u, v, pixel_angle * t * dl.norm(), cos_i);
                            best = Some((t, n, albedo));
                        }
                    }
                }
                if dl.z < 0.0 {
                    let t = (half_h - ol.z) / dl.z;
                    let px = ol.x + t * dl.x;
                    let py = ol.y + t * dl.y;
                    let r2 = (px * px + py * py) / (radius * radius);
                    if t > 1e-9 && r2 <= 1.0 && best.is_none_or(|(tb, _, _)| t < tb) {
                        best = Some((
                            t,
                            Vector3::new(0.0, 0.0, 1.0),
                            lid_albedo(r2, px, py, radius),
                        ));
                    }
                }
                best
            }
        }
    }

    #[inline]
    fn face_albedo(&self, face: usize, u: f64, v: f64, footprint: f64, cos_i: f64) -> f32 {
        let Some(f) = self.faces.get(face) else {
            return 0.5;
        };
        let fp = (footprint / cos_i.sqrt()) as f32;
        let lod = fast_log2(fp / f.texel_m);
        f.tex.sample(u as f32, v as f32, lod)
    }

    /// Rotates a vector from the object frame to the world frame.
    #[inline]
    fn to_world(&self, n: &Vector3<f64>) -> Vector3<f64> {
        Vector3::new(
            self.cos * n.x - self.sin * n.y,
            self.sin * n.x + self.cos * n.y,
            n.z,
        )
    }
}

/// A can lid: aluminium with a rim ring and a tab.
fn lid_albedo(r2: f64, x: f64, y: f64, radius: f64) -> f32 {
    let r = r2.sqrt();
    if r > 0.86 {
        0.78
    } else if r > 0.8 {
        0.45
    } else if (x / radius - 0.35).abs() < 0.22 && (y / radius).abs() < 0.12 {
        0.55
    } else {
        0.68
    }
}

/// The scene: floor and objects.
#[derive(Clone, Debug)]
pub(crate) struct World {
    pub floor: Floor,
    pub objects: Vec<Object>,
}

impl World {
    /// Places the designs at random, not overlapping: centres at least `min_spacing` metres
    /// apart (plus the objects' sizes beyond 0.15 m), inside `[-half, half]²`.
    pub fn place(
        floor: Floor,
        designs: Vec<Design>,
        half: f64,
        min_spacing: f64,
        rng: &mut SplitMix64,
    ) -> World {
        let radius = |d: &Design| {
            let s = d.shape.size();
            0.5 * (s[0] * s[0] + s[1] * s[1]).sqrt()
        };
        let radii: Vec<f64> = designs.iter().map(radius).collect();
        // Random sequential placement; a run that jams starts over (the area grows a little
        // after many failed runs, so that this always ends).
        let mut spots: Vec<(f64, f64)> = Vec::with_capacity(designs.len());
        for round in 0..1000usize {
            let h = half * (1.0 + (round / 100) as f64 * 0.05);
            spots.clear();
            for (i, &r) in radii.iter().enumerate() {
                let found = (0..2000).find_map(|_| {
                    let x = rng.range(-h, h);
                    let y = rng.range(-h, h);
                    let free = spots.iter().zip(&radii).all(|(&(ox, oy), &or)| {
                        let need = min_spacing.max(r + or + 0.08);
                        (ox - x).powi(2) + (oy - y).powi(2) >= need * need
                    });
                    free.then_some((x, y))
                });
                match found {
                    Some(p) => spots.push(p),
                    None => break,
                }
                debug_assert_eq!(spots.len(), i + 1);
            }
            if spots.len() == radii.len() {
                break;
            }
        }
        while spots.len() < radii.len() {
            // Not reached in practice: park what did not fit on a far row.
            let k = spots.len() as f64;
            spots.push((-half + k * min_spacing, half + 1.0));
        }
        let objects = designs
            .into_iter()
            .zip(spots)
            .map(|(design, (x, y))| {
                let yaw = rng.range(-std::f64::consts::PI, std::f64::consts::PI);
                Object::new(design, x, y, yaw)
            })
            .collect();
        World { floor, objects }
    }

    /// Casts the ray `o + t d` of image column `column` against the `candidates` whose column
    /// range holds it and the floor, which only the objects in `shadow_candidates` may shade.
    /// `pixel_angle` is the angular size of a pixel (1 / focal, radians). Without `shade` only
    /// `t` is computed.
    #[inline]
    #[expect(
        clippy::too_many_arguments,
        reason = "the renderer's inner loop passes the ray, its column, both candidate lists, the pixel angle and the shading switch per call"
    )]
    pub fn cast(
        &self,
        o: &Vector3<f64>,
        d: &Vector3<f64>,
        column: f32,
        candidates: &[Candidate],
        shadow_candidates: &[u16],
        pixel_angle: f64,
        shade: bool,
    ) -> Option<Hit> {
        let mut best: Option<(f64, usize, Vector3<f64>, f32)> = None;
        for c in candidates {
            if column < c.lo || column > c.hi {
                continue;
            }
            let i = c.index;
            let Some(obj) = self.objects.get(usize::from(i)) else {
                continue;
            };
            if let Some((t, n, a)) = obj.intersect(o, d, pixel_angle) {
                if best.is_none_or(|b| t < b.0) {
                    best = Some((t, usize::from(i), n, a));
                }
            }
        }
        let floor_t = if d.z < 0.0 { -o.z / d.z } else { f64::INFINITY };
        if let Some((t, i, n, albedo)) = best {
            if t < floor_t {
                if !shade {
                    return Some(Hit { t, radiance: 0.0 });
                }
                let nw = self.objects.get(i).map_or(n, |obj| obj.to_world(&n));
                let l = light();
                let lambert = nw.dot(&l).max(0.0) as f32;
                return Some(Hit {
                    t,
                    radiance: albedo * (AMBIENT + DIFFUSE * lambert),
                });
            }
        }
        if !floor_t.is_finite() || floor_t <= 0.0 {
            return None;
        }
        if !shade {
            return Some(Hit {
                t: floor_t,
                radiance: 0.0,
            });
        }
        let x = o.x + floor_t * d.x;
        let y = o.y + floor_t * d.y;
        let dn = d.norm();
        let cos_i = (d.z.abs() / dn).max(0.05);
        let footprint = (pixel_angle * floor_t * dn / cos_i.sqrt()) as f32;
        let albedo = self.floor.albedo(x, y, footprint);
        let lit = !shadow_candidates.iter().any(|&i| {
            self.objects
                .get(usize::from(i))
                .is_some_and(|obj| obj.shadows(x, y))
        });
        let l = light();
        let lambert = if lit { l.z as f32 } else { 0.0 };
        Some(Hit {
            t: floor_t,
            radiance: albedo * (AMBIENT + DIFFUSE * lambert),
        })
    }
}

/// Per-pixel noise: a deterministic function of the seed, the image and the pixel.
#[inline]
pub(crate) fn pixel_noise(seed: u64, image: u64, index: u64) -> f32 {
    super::rng::normal_from_bits(hash2(
        seed ^ image.wrapping_mul(0x2545_f491_4f6c_dd1d),
        index,
    ))
}
