//! The geometry of a rectified stereo pair: what triangulation needs.
//!
//! Conventions: pixel coordinates have their origin at the centre of the top-left pixel, x to the
//! right, y down; camera frames have x right, y down, z forward (optical axis); lengths are in
//! metres unless a field says otherwise.

use nalgebra::Matrix3;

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
}
