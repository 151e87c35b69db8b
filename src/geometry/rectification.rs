//! Stereo rectification of two raw cameras (Bouguet's method, as OpenCV's `stereoRectify`) and
//! the fixed-point remap tables that produce the rectified images (`initUndistortRectifyMap`).

use aerograsp_fallback::rectify::{RemapParams, REMAP_FRAC_BITS, REMAP_OUTSIDE};
use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::geometry::{PinholeCamera, RectifiedStereo};
use crate::{Error, Result};

/// Two raw cameras whose poses are known in a common body frame.
#[derive(Clone, Debug, PartialEq)]
pub struct StereoCalibration {
    /// The left camera (the reference of the rectified pair).
    pub left: PinholeCamera,
    /// The right camera.
    pub right: PinholeCamera,
}

/// The result of [`StereoCalibration::rectify`]: the rectified pair and the tables that produce
/// it from the raw images.
#[derive(Clone, Debug, PartialEq)]
pub struct Rectification {
    /// The rectified pair: same size as the raw images, one camera matrix for both
    /// (`cx_left == cx_right`, so `doffs() == 0`), `baseline` in metres.
    pub rectified: RectifiedStereo,
    /// Remap table of the left camera for [`aerograsp_fallback::rectify::rectify`]: for each
    /// rectified pixel, row-major, the raw source position x then y in pixels with
    /// [`REMAP_FRAC_BITS`] fractional bits (rounded to nearest). Positions more than one pixel
    /// outside the raw image (or behind the camera) are stored as [`REMAP_OUTSIDE`] in both
    /// components; they sample 0 exactly like the true position would.
    pub left_map: Vec<i32>,
    /// Remap table of the right camera, laid out as `left_map`.
    pub right_map: Vec<i32>,
    /// Rotation from the raw left camera frame to the left rectified frame:
    /// `p_rect = r_left * p_raw` (OpenCV's `R1`).
    pub r_left: Matrix3<f64>,
    /// Rotation from the raw right camera frame to the right rectified frame (OpenCV's `R2`).
    pub r_right: Matrix3<f64>,
}

impl Rectification {
    /// The [`RemapParams`] for remapping a raw image of this pair with either table.
    pub fn remap_params(&self) -> RemapParams {
        let (w, h) = (self.rectified.width, self.rectified.height);
        RemapParams {
            src_width: w,
            src_height: h,
            dst_width: w,
            dst_height: h,
        }
    }
}

/// The rotation nearest to `m` (Frobenius norm), as OpenCV's `Rodrigues` takes it.
fn nearest_rotation(m: &Matrix3<f64>) -> Matrix3<f64> {
    let svd = m.svd(true, true);
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => {
            let r = u * v_t;
            if r.determinant() < 0.0 {
                let mut d = Matrix3::identity();
                d[(2, 2)] = -1.0;
                u * d * v_t
            } else {
                r
            }
        }
        _ => *m,
    }
}

/// Axis-angle vector of a rotation matrix.
fn rotation_vector(r: &Matrix3<f64>) -> Vector3<f64> {
    Rotation3::from_matrix_unchecked(nearest_rotation(r)).scaled_axis()
}

/// Rotation matrix of an axis-angle vector.
fn rotation_matrix(v: &Vector3<f64>) -> Matrix3<f64> {
    Rotation3::new(*v).into_inner()
}

/// Fixed-point source coordinate, or `None` when the position samples nothing.
fn to_fixed(v: f64, size: u32) -> Option<i32> {
    // At or beyond one pixel outside, every bilinear neighbour is outside: the result is 0
    // whatever the exact position, so a margin of two pixels loses nothing.
    if v.is_finite() && v >= -2.0 && v <= size as f64 + 1.0 {
        Some((v * (1u32 << REMAP_FRAC_BITS) as f64).round_ties_even() as i32)
    } else {
        None
    }
}

/// The remap table of `camera` for the rectified camera `k_new` rotated by `r` from the raw one.
fn remap_table(
    camera: &PinholeCamera,
    r: &Matrix3<f64>,
    k_new: &Matrix3<f64>,
    w: u32,
    h: u32,
) -> Vec<i32> {
    // Ray of rectified pixel (u, v) in the raw camera frame: R^T K_new^-1 (u, v, 1).
    let (f, cx, cy) = (k_new[(0, 0)], k_new[(0, 2)], k_new[(1, 2)]);
    let r_t = r.transpose();
    let mut map = Vec::with_capacity(2 * w as usize * h as usize);
    for v in 0..h {
        for u in 0..w {
            let ray = Vector3::new((u as f64 - cx) / f, (v as f64 - cy) / f, 1.0);
            let p = r_t * ray;
            let fixed = camera
                .project(&p)
                .and_then(|[x, y]| Some((to_fixed(x, camera.width)?, to_fixed(y, camera.height)?)));
            match fixed {
                Some((x, y)) => {
                    map.push(x);
                    map.push(y);
                }
                None => {
                    map.push(REMAP_OUTSIDE);
                    map.push(REMAP_OUTSIDE);
                }
            }
        }
    }
    map
}

/// OpenCV's `getUndistortRectangles`: the largest rectangle inside and the smallest rectangle
/// around the rectified image of the raw image, from a 9 x 9 grid of raw pixels. `(x0, y0, x1, y1)`.
fn undistort_rectangles(
    camera: &PinholeCamera,
    r: &Matrix3<f64>,
    k_new: &Matrix3<f64>,
) -> ([f64; 4], [f64; 4]) {
    const N: u32 = 9;
    let (w, h) = (camera.width as f64, camera.height as f64);
    let mut inner = [f64::MIN, f64::MIN, f64::MAX, f64::MAX];
    let mut outer = [f64::MAX, f64::MAX, f64::MIN, f64::MIN];
    let m = k_new * r;
    for gy in 0..N {
        for gx in 0..N {
            let u = gx as f64 * (w - 1.0) / (N - 1) as f64;
            let v = gy as f64 * (h - 1.0) / (N - 1) as f64;
            let [x, y] = camera.undistort_pixel(u, v);
            let q = m * Vector3::new(x, y, 1.0);
            let (px, py) = (q.x / q.z, q.y / q.z);
            outer = [
                outer[0].min(px),
                outer[1].min(py),
                outer[2].max(px),
                outer[3].max(py),
            ];
            if gx == 0 {
                inner[0] = inner[0].max(px);
            }
            if gx == N - 1 {
                inner[2] = inner[2].min(px);
            }
            if gy == 0 {
                inner[1] = inner[1].max(py);
            }
            if gy == N - 1 {
                inner[3] = inner[3].min(py);
            }
        }
    }
    (inner, outer)
}

impl StereoCalibration {
    /// Why `left` and `right` do not form a horizontal stereo pair (equal image sizes, distinct
    /// optical centres, the right camera to the right of the left one, i.e. positive x of the
    /// rectified left frame), or `None` when they do.
    pub fn geometry_problem(&self) -> Option<String> {
        let (l, r) = (&self.left, &self.right);
        if (l.width, l.height) != (r.width, r.height) {
            return Some(format!(
                "image sizes differ: {}x{} and {}x{}",
                l.width, l.height, r.width, r.height
            ));
        }
        let (rot, t) = self.right_from_left();
        if t.norm() <= 0.0 {
            return Some("the two cameras have the same optical centre".to_string());
        }
        // The baseline in the half-rotated frame, as rectification will see it.
        let t_avg = rotation_matrix(&(rotation_vector(&rot) * -0.5)) * t;
        if t_avg.x.abs() <= t_avg.y.abs() {
            return Some(format!(
                "the cameras are stacked vertically (baseline {:.4?} m in the left camera \
                     frame); only horizontal pairs are supported",
                t.as_slice()
            ));
        }
        if t_avg.x >= 0.0 {
            return Some(format!(
                "the right camera is to the left of the left camera (baseline {:.4?} m in \
                     the left camera frame); swap the two files",
                (-(rot.transpose() * t)).as_slice()
            ));
        }
        None
    }

    /// The transform from the left camera frame to the right one, `p_right = R p_left + t`
    /// (`t` in metres): `T_right_left = inverse(T_BS_right) * T_BS_left`. This is the `(R, T)`
    /// that OpenCV's `stereoRectify` takes.
    pub fn right_from_left(&self) -> (Matrix3<f64>, Vector3<f64>) {
        let (rl, tl) = self.left.pose();
        let (rr, tr) = self.right.pose();
        // The rigid inverse of T_BS_right in closed form: [Rrᵀ, -Rrᵀ tr].
        (rr.transpose() * rl, rr.transpose() * (tl - tr))
    }

    /// Rectifies the pair with [`Self::rectify_with_alpha`] and `alpha = 0`: the new focal length
    /// is chosen like OpenCV's `stereoRectify(..., CALIB_ZERO_DISPARITY, alpha = 0)`, zoomed so
    /// that every rectified pixel sees the inside of both raw images (no black border).
    pub fn rectify(&self) -> Result<Rectification> {
        self.rectify_with_alpha(0.0)
    }

    /// Bouguet's rectification as OpenCV's `stereoRectify` computes it with
    /// `CALIB_ZERO_DISPARITY` (OpenCV 4.x / 5.x; checked against `cv2.stereoRectify` 5.1):
    ///
    /// 1. the rotation between the cameras is split in half, each camera turned half way;
    /// 2. a common rotation then aligns the baseline with the x axis;
    /// 3. one camera matrix serves both rectified images, with equal `cx` and `cy` (so
    ///    `doffs = 0`): the focal length starts as the mean of the two `fy`; the principal point
    ///    centres the rectified image of the raw image corners (mean over both cameras);
    /// 4. `alpha` scales the focal length as OpenCV's free scaling parameter: `0` zooms in until
    ///    only valid pixels remain, `1` zooms out until every raw pixel is kept, values in
    ///    between interpolate, and a negative value (OpenCV's `-1`) keeps the mean `fy`.
    ///
    /// The rectified images have the size of the raw ones. The remap tables are then built as
    /// `initUndistortRectifyMap` does, in [`REMAP_FRAC_BITS`] fixed point (see
    /// [`Rectification::left_map`]).
    pub fn rectify_with_alpha(&self, alpha: f64) -> Result<Rectification> {
        if alpha.is_nan() || alpha > 1.0 {
            return Err(Error::param(
                "alpha",
                format!("{alpha} is not in [0, 1] or negative"),
            ));
        }
        let (l, rc) = (&self.left, &self.right);
        if (l.width, l.height) != (rc.width, rc.height) {
            return Err(Error::size_mismatch(
                (l.width, l.height),
                (rc.width, rc.height),
            ));
        }
        let (w, h) = (l.width, l.height);
        let (nx, ny) = (w as f64, h as f64);
        let (rot, t) = self.right_from_left();

        // 1. Half rotations.
        let r_half = rotation_matrix(&(rotation_vector(&rot) * -0.5));
        let t_avg = r_half * t;
        let nt = t_avg.norm();
        if nt.is_nan() || nt <= 0.0 {
            return Err(Error::param(
                "calib",
                "the two cameras have the same optical centre",
            ));
        }
        if t_avg.x.abs() <= t_avg.y.abs() {
            return Err(Error::param(
                "calib",
                "vertical stereo pairs are not supported",
            ));
        }
        // 2. Rotate the baseline onto the x axis.
        let c = t_avg.x;
        let uu = Vector3::new(c.signum(), 0.0, 0.0);
        let mut ww = t_avg.cross(&uu);
        let nw = ww.norm();
        if nw > 0.0 {
            ww *= (c.abs() / nt).min(1.0).acos() / nw;
        }
        let w_r = rotation_matrix(&ww);
        let r1 = w_r * r_half.transpose();
        let r2 = w_r * r_half;
        let t_new = r2 * t;
        if t_new.x >= 0.0 {
            return Err(Error::param(
                "calib",
                "the right camera is to the left of the left camera; swap them",
            ));
        }

        // 3. Common camera matrix. OpenCV computes the principal point from f32 points; the
        //    same roundings are applied here so that it agrees with cv2 to ~1e-12 px.
        let mut f_new = (l.fy + rc.fy) * 0.5;
        let mut cc = [[0.0f64; 2]; 2];
        for (k, (cam, r)) in [(l, &r1), (rc, &r2)].into_iter().enumerate() {
            let mut sum = [0.0f64; 2];
            for i in 0..4 {
                let u = ((i % 2) as f64 * (nx - 1.0)) as f32 as f64;
                let v = ((i / 2) as f64 * (ny - 1.0)) as f32 as f64;
                let [x, y] = cam.undistort_pixel(u, v);
                let p = r * Vector3::new(x as f32 as f64, y as f32 as f64, 1.0);
                sum[0] += (f_new * p.x / p.z) as f32 as f64;
                sum[1] += (f_new * p.y / p.z) as f32 as f64;
            }
            cc[k] = [
                (nx - 1.0) / 2.0 - sum[0] / 4.0,
                (ny - 1.0) / 2.0 - sum[1] / 4.0,
            ];
        }
        let cx = (cc[0][0] + cc[1][0]) * 0.5;
        let cy = (cc[0][1] + cc[1][1]) * 0.5;

        // 4. Free scaling.
        if alpha >= 0.0 {
            let k0 = Matrix3::new(f_new, 0.0, cx, 0.0, f_new, cy, 0.0, 0.0, 1.0);
            let mut s0 = f64::MIN;
            let mut s1 = f64::MAX;
            for (cam, r) in [(l, &r1), (rc, &r2)] {
                let (inner, outer) = undistort_rectangles(cam, r, &k0);
                let scale = |rect: [f64; 4]| {
                    [
                        cx / (cx - rect[0]),
                        cy / (cy - rect[1]),
                        (nx - 1.0 - cx) / (rect[2] - cx),
                        (ny - 1.0 - cy) / (rect[3] - cy),
                    ]
                };
                s0 = scale(inner).into_iter().fold(s0, f64::max);
                s1 = scale(outer).into_iter().fold(s1, f64::min);
            }
            let s = s0 * (1.0 - alpha) + s1 * alpha;
            if !s.is_finite() || s <= 0.0 {
                return Err(Error::param(
                    "calib",
                    format!("rectification scaling failed (s = {s}); the distortion is too strong"),
                ));
            }
            f_new *= s;
        }

        let k_new = Matrix3::new(f_new, 0.0, cx, 0.0, f_new, cy, 0.0, 0.0, 1.0);
        let left_map = remap_table(l, &r1, &k_new, w, h);
        let right_map = remap_table(rc, &r2, &k_new, w, h);
        Ok(Rectification {
            rectified: RectifiedStereo {
                width: w,
                height: h,
                focal: f_new,
                cx_left: cx,
                cx_right: cx,
                cy,
                baseline: -t_new.x,
            },
            left_map,
            right_map,
            r_left: r1,
            r_right: r2,
        })
    }
}
