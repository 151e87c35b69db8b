//! Training views (paper Section 2.8: the classifier was trained on images of each object on a
//! plain background from many viewpoints): one object of the scene alone on a plain floor,
//! seen by the rig's left camera from a given direction and distance, with the mask of the
//! pixels that see it.

use nalgebra::{Matrix3, Vector3};

use aerograsp::fallback::GrayImage;
use aerograsp::{Error, Result};

use super::render::{self, Pose, RenderOptions};
use super::texture::{Texture, Wrap};
use super::world::{Floor, Tiled, World};
use super::Simulator;

/// Where a training view is taken from, about the object's centre.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewPoint {
    /// Direction of the camera seen from the object, radians about world z (0: from +x).
    pub azimuth: f64,
    /// Angle of the camera above the floor's plane, radians, in `(0, π/2]`.
    pub elevation: f64,
    /// Distance from the object's centre, metres, in `[0.2, 20]` (beyond, the depth's `f32`
    /// precision no longer tells the object from the floor).
    pub distance: f64,
    /// Grey level of the plain floor, `0..=1` of full scale.
    pub background: f64,
    /// Standard deviation of the sensor noise, grey levels.
    pub noise_sigma: f64,
    /// Seed of the noise.
    pub noise_seed: u64,
    /// Standard deviation of a Gaussian focus blur, pixels, in `[0, 10]`.
    pub focus_sigma_px: f64,
}

/// One training view.
#[derive(Clone, Debug)]
pub struct ObjectView {
    /// The left camera's image.
    pub image: GrayImage,
    /// 255 where a pixel's centre sees the object, 0 elsewhere.
    pub mask: GrayImage,
    /// Pixels in the mask.
    pub pixels: usize,
}

/// The farthest training view, metres.
const MAX_DISTANCE_M: f64 = 20.0;

impl ObjectView {
    /// The convex hull of the mask's pixels: the patch that the pipeline's reprojected points
    /// would outline ([`mask_hull`]).
    pub fn hull(&self) -> Vec<[f64; 2]> {
        mask_hull(&self.mask)
    }
}

/// The convex hull (counter-clockwise, pixel centres) of a mask's non-zero pixels.
pub fn mask_hull(mask: &GrayImage) -> Vec<[f64; 2]> {
    let w = mask.width() as usize;
    let pts: Vec<[f64; 2]> = mask
        .data()
        .iter()
        .enumerate()
        .filter(|(_, &m)| m != 0)
        .map(|(i, _)| [(i % w) as f64, (i / w) as f64])
        .collect();
    aerograsp::geometry::polygon::convex_hull(&pts)
}

/// Height above the floor from which a surface counts as the object's, metres.
const ON_OBJECT_M: f64 = 0.002;

impl Simulator {
    /// Renders object `index` (`0..16`, its id minus 1) alone on a plain floor from `view`,
    /// with the left camera's intrinsics, a global shutter and no motion blur.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for an index past the last object or a view outside the
    /// ranges of [`ViewPoint`]'s fields.
    pub fn object_view(&self, index: usize, view: &ViewPoint) -> Result<ObjectView> {
        let object = self.world.objects.get(index).ok_or_else(|| {
            Error::param(
                "object",
                format!("index {index}, the scene has {}", self.world.objects.len()),
            )
        })?;
        let v = view;
        if !(v.elevation > 0.0 && v.elevation <= std::f64::consts::FRAC_PI_2 + 1e-12) {
            return Err(Error::param(
                "elevation",
                format!("must be in (0, π/2], got {}", v.elevation),
            ));
        }
        if !(0.2..=MAX_DISTANCE_M).contains(&v.distance) {
            return Err(Error::param(
                "distance",
                format!("must be in [0.2, {MAX_DISTANCE_M}] m, got {}", v.distance),
            ));
        }
        if !v.azimuth.is_finite() {
            return Err(Error::param("azimuth", "must be finite"));
        }
        if !(0.0..=1.0).contains(&v.background) {
            return Err(Error::param(
                "background",
                format!("must be in [0, 1], got {}", v.background),
            ));
        }
        if !(0.0..=10.0).contains(&v.focus_sigma_px) {
            return Err(Error::param(
                "focus_sigma_px",
                format!("must be in [0, 10], got {}", v.focus_sigma_px),
            ));
        }
        if !(v.noise_sigma.is_finite() && v.noise_sigma >= 0.0) {
            return Err(Error::param(
                "noise_sigma",
                format!("must be finite and >= 0, got {}", v.noise_sigma),
            ));
        }
        let floor = Floor::Tiled(Tiled {
            tex: Texture::new(1, 1, vec![v.background as f32], Wrap::Repeat, Wrap::Repeat),
            texel_m: 1.0,
            gain: 1.0,
            bias: 0.0,
        });
        let world = World {
            floor,
            objects: vec![object.clone()],
        };
        let c = object.centre;
        let (se, ce) = v.elevation.sin_cos();
        let o = c + Vector3::new(ce * v.azimuth.cos(), ce * v.azimuth.sin(), se) * v.distance;
        let z = (c - o).normalize();
        // Straight down: any heading will do; keep the image's x along world y.
        let x = if z.cross(&Vector3::z()).norm() < 1e-9 {
            Vector3::new(0.0, -1.0, 0.0)
        } else {
            z.cross(&Vector3::z()).normalize()
        };
        let y = z.cross(&x);
        let pose = Pose {
            r: Matrix3::from_columns(&[x, y, z]),
            o,
        };
        let k = self.intrinsics(0);
        let options = RenderOptions {
            noise_sigma: v.noise_sigma,
            noise_seed: v.noise_seed,
            focus_sigma_px: v.focus_sigma_px,
            ..RenderOptions::ideal()
        };
        let data = render::render(&world, &k, 0.0, &options, self.spec.gain, &|_| pose);
        let depth = render::depth(&world, &k, &pose);
        let (mask, pixels) = height_mask(&depth, &k, &pose);
        let (w, h) = (k.width as u32, k.height as u32);
        Ok(ObjectView {
            image: GrayImage::new(w, h, data)?,
            mask: GrayImage::new(w, h, mask)?,
            pixels,
        })
    }
}

impl Simulator {
    /// Per object (in id order), the mask of the pixels of camera `cam` at `t` (global
    /// shutter) that see it, and how many do; objects out of view have an empty mask (no
    /// pixels, a 0 x 0 image).
    pub fn object_masks(&self, cam: usize, t: f64) -> Vec<(GrayImage, usize)> {
        let k = self.intrinsics(cam);
        let pose = self.camera_pose_parts(cam, t);
        let all = render::depth(&self.world, &k, &pose);
        let (_, above) = height_mask(&all, &k, &pose);
        if above == 0 {
            return vec![(GrayImage::zeros(0, 0), 0); self.world.objects.len()];
        }
        // One world for each object alone, the floor cloned once.
        let mut alone = World {
            floor: self.world.floor.clone(),
            objects: Vec::with_capacity(1),
        };
        self.world
            .objects
            .iter()
            .map(|o| {
                alone.objects.clear();
                alone.objects.push(o.clone());
                let d = render::depth(&alone, &k, &pose);
                let (own, _) = height_mask(&d, &k, &pose);
                let mut n = 0;
                let data: Vec<u8> = own
                    .iter()
                    .zip(d.iter().zip(&all))
                    .map(|(&m, (&a, &b))| {
                        let mine = m != 0 && (a - b).abs() <= 1e-4 * a.abs().max(1e-3);
                        n += usize::from(mine);
                        if mine {
                            255
                        } else {
                            0
                        }
                    })
                    .collect();
                if n == 0 {
                    return (GrayImage::zeros(0, 0), 0);
                }
                let img = GrayImage::new(k.width as u32, k.height as u32, data)
                    .unwrap_or_else(|_| GrayImage::zeros(0, 0));
                (img, n)
            })
            .collect()
    }
}

/// 255 where the surface at a pixel's depth stands more than [`ON_OBJECT_M`] above the floor;
/// and how many pixels do.
fn height_mask(depth: &[f32], k: &render::Intrinsics, pose: &Pose) -> (Vec<u8>, usize) {
    let mut mask = vec![0u8; k.width * k.height];
    let mut pixels = 0;
    for (i, (m, d)) in mask.iter_mut().zip(depth).enumerate() {
        let (u, w) = ((i % k.width) as f64, (i / k.width) as f64);
        let ray = pose.r * Vector3::new((u - k.cx) / k.fx, (w - k.cy) / k.fy, 1.0);
        let height = pose.o.z + f64::from(*d) * ray.z;
        if d.is_finite() && height > ON_OBJECT_M {
            *m = 255;
            pixels += 1;
        }
    }
    (mask, pixels)
}
