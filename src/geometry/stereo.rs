//! The geometry of a rectified stereo pair: what triangulation needs.
//!
//! Conventions: pixel coordinates have their origin at the centre of the top-left pixel, x to the
//! right, y down; camera frames have x right, y down, z forward (optical axis); lengths are in
//! metres unless a field says otherwise.

use nalgebra::{Matrix3, Vector3};

/// What triangulation of a rectified stereo pair needs.
///
/// Both images are `width` x `height` pixels, rows are epipolar lines (a point on row `y` of the
/// left image is on row `y` of the right one), both cameras have the same focal length `focal`
/// (pixels, fx = fy) and principal row `cy`; their principal columns may differ (Middlebury's
/// `doffs`). The disparity of a point is `d = x_left - x_right` in pixels, and its depth is
/// `Z = baseline * focal / (d + doffs)` with `doffs = cx_right - cx_left`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RectifiedStereo {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length of both rectified cameras, pixels (fx = fy).
    pub focal: f64,
    /// Principal point column of the left image, pixels.
    pub cx_left: f64,
    /// Principal point column of the right image, pixels.
    pub cx_right: f64,
    /// Principal point row of both images, pixels.
    pub cy: f64,
    /// Distance between the two optical centres, metres; the right camera sits at
    /// `(baseline, 0, 0)` in the left rectified camera frame.
    pub baseline: f64,
}

impl RectifiedStereo {
    /// Difference of the principal columns, `cx_right - cx_left`, pixels (Middlebury's `doffs`).
    pub fn doffs(&self) -> f64 {
        self.cx_right - self.cx_left
    }

    /// The camera matrix of the left rectified image (pixels).
    pub fn left_camera_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.focal,
            0.0,
            self.cx_left,
            0.0,
            self.focal,
            self.cy,
            0.0,
            0.0,
            1.0,
        )
    }

    /// The camera matrix of the right rectified image (pixels).
    pub fn right_camera_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(
            self.focal,
            0.0,
            self.cx_right,
            0.0,
            self.focal,
            self.cy,
            0.0,
            0.0,
            1.0,
        )
    }

    /// The 3D point seen at left pixel `(x, y)` with disparity `disparity` (`x_left - x_right`,
    /// pixels), as `[X, Y, Z]` in metres in the left rectified camera frame (x right, y down,
    /// z forward): `Z = baseline * focal / (d + doffs)`, `X = (x - cx_left) Z / focal`,
    /// `Y = (y - cy) Z / focal`.
    ///
    /// `None` when `d + doffs <= 0` (the point would be at or behind infinity) or is NaN.
    pub fn triangulate(&self, x: f64, y: f64, disparity: f64) -> Option<[f64; 3]> {
        let denom = disparity + self.doffs();
        if denom.is_nan() || denom <= 0.0 {
            return None;
        }
        let z = self.baseline * self.focal / denom;
        Some([
            (x - self.cx_left) * z / self.focal,
            (y - self.cy) * z / self.focal,
            z,
        ])
    }

    /// [`Self::triangulate`] for a right image taken while the rig moved: `motion` is where the
    /// right camera was at its capture relative to where it was when the left image was taken.
    /// The left ray through `(x, y)` is intersected (in the x–z plane) with the right ray through
    /// `(x - disparity, y)` from the moved camera (the right row is taken equal to the left one,
    /// as the matcher searched it, which leaves an error of second order in the motion). With
    /// [`RightMotion::NONE`] this is exactly [`Self::triangulate`]. `None` when the rays do not meet in front of the left camera.
    pub fn triangulate_moving(
        &self,
        x: f64,
        y: f64,
        disparity: f64,
        motion: &RightMotion,
    ) -> Option<[f64; 3]> {
        let f = self.focal;
        let l = Vector3::new((x - self.cx_left) / f, (y - self.cy) / f, 1.0);
        let r = motion.rotation
            * Vector3::new((x - disparity - self.cx_right) / f, (y - self.cy) / f, 1.0);
        let o = Vector3::new(self.baseline, 0.0, 0.0) + motion.translation;
        let denom = r.z * l.x - r.x;
        let t = (o.x - o.z * l.x) / denom;
        let s = o.z + t * r.z;
        if !(s.is_finite() && s > 0.0 && t.is_finite() && t > 0.0) {
            return None;
        }
        Some([l.x * s, l.y * s, s])
    }
}

/// Motion of the right camera between the left and the right capture of an unsynchronised
/// pair, in the left rectified camera frame at the left capture.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RightMotion {
    /// Rotation (camera at the left capture ← camera at the right capture).
    pub rotation: Matrix3<f64>,
    /// Displacement of the right camera's centre, metres.
    pub translation: Vector3<f64>,
}

impl RightMotion {
    /// No motion: a synchronised pair.
    pub const NONE: RightMotion = RightMotion {
        rotation: Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        translation: Vector3::new(0.0, 0.0, 0.0),
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triangulate_matches_definition() {
        let r = RectifiedStereo {
            width: 10,
            height: 10,
            focal: 100.0,
            cx_left: 5.0,
            cx_right: 7.0,
            cy: 4.0,
            baseline: 0.5,
        };
        let [x, y, z] = r.triangulate(15.0, 14.0, 8.0).unwrap();
        assert!((z - 5.0).abs() < 1e-12 && (x - 0.5).abs() < 1e-12 && (y - 0.5).abs() < 1e-12);
        assert_eq!(r.triangulate(1.0, 1.0, -2.0), None);
        assert_eq!(r.triangulate(1.0, 1.0, f64::NAN), None);
    }

    #[test]
    fn a_moved_right_camera_is_undone() {
        let r = RectifiedStereo {
            width: 640,
            height: 480,
            focal: 600.0,
            cx_left: 320.0,
            cx_right: 330.0,
            cy: 240.0,
            baseline: 0.2,
        };
        for (x, y, d) in [
            (100.0, 50.0, 80.0),
            (500.0, 400.0, 150.0),
            (320.0, 240.0, 60.5),
        ] {
            let a = r.triangulate(x, y, d).unwrap();
            let b = r.triangulate_moving(x, y, d, &RightMotion::NONE).unwrap();
            assert!((0..3).all(|k| (a[k] - b[k]).abs() < 1e-12), "{a:?} {b:?}");
        }
        // The right camera moved by (dx, dy, dz) and turned: project a known point into it and
        // recover the point from the left pixel and the disparity.
        let p = Vector3::new(0.3, -0.2, 1.5);
        let rot = nalgebra::Rotation3::from_euler_angles(0.004, -0.006, 0.002);
        let motion = RightMotion {
            rotation: *rot.matrix(),
            translation: Vector3::new(0.006, -0.002, 0.003),
        };
        let xl = r.focal * p.x / p.z + r.cx_left;
        let yl = r.focal * p.y / p.z + r.cy;
        // In the moved right camera: q = R^T (p - o).
        let q = rot.matrix().transpose()
            * (p - Vector3::new(r.baseline, 0.0, 0.0) - motion.translation);
        let xr = r.focal * q.x / q.z + r.cx_right;
        let got = r.triangulate_moving(xl, yl, xl - xr, &motion).unwrap();
        // The matcher only knows the left row; the right one differs by the vertical motion,
        // which leaves a second-order error (here 0.12 mm against 31 mm uncorrected).
        assert!((Vector3::from(got) - p).norm() < 2e-4, "{got:?}");
        let naive = r.triangulate(xl, yl, xl - xr).unwrap();
        assert!(
            (Vector3::from(naive) - p).norm() > 0.02,
            "the motion matters here"
        );
    }
}
