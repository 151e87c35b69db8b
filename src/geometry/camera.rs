//! The raw camera model: pinhole with radial-tangential distortion and a pose in the body frame.

use nalgebra::{Matrix3, Matrix4, Vector3};

/// A raw (unrectified) pinhole camera with radial-tangential (Brown-Conrady, OpenCV's 4
/// coefficient) distortion, and its pose in a body frame, as an EuRoC `sensor.yaml` gives them.
///
/// A point `(X, Y, Z)` in the camera (sensor) frame (x right, y down, z forward, metres) is seen
/// at pixel `(fx xd + cx, fy yd + cy)`, where `x = X/Z`, `y = Y/Z`, `r² = x² + y²` and
/// `xd = x (1 + k1 r² + k2 r⁴) + 2 p1 x y + p2 (r² + 2x²)`,
/// `yd = y (1 + k1 r² + k2 r⁴) + p1 (r² + 2y²) + 2 p2 x y`.
#[derive(Clone, Debug, PartialEq)]
pub struct PinholeCamera {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Horizontal focal length, pixels.
    pub fx: f64,
    /// Vertical focal length, pixels.
    pub fy: f64,
    /// Principal point column, pixels.
    pub cx: f64,
    /// Principal point row, pixels.
    pub cy: f64,
    /// Distortion coefficients `[k1, k2, p1, p2]` (radial-tangential, OpenCV order), unitless.
    pub distortion: [f64; 4],
    /// Pose of the sensor in the body frame: maps sensor coordinates to body coordinates,
    /// `p_body = T_BS * p_sensor` (EuRoC's `T_BS`), translation in metres.
    pub t_bs: Matrix4<f64>,
}

impl PinholeCamera {
    /// The camera matrix `[fx 0 cx; 0 fy cy; 0 0 1]` (pixels).
    pub fn camera_matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// Applies the distortion model to normalised image coordinates `(x, y) = (X/Z, Y/Z)` and
    /// returns the distorted normalised coordinates.
    pub fn distort(&self, x: f64, y: f64) -> [f64; 2] {
        let [k1, k2, p1, p2] = self.distortion;
        let r2 = x * x + y * y;
        let radial = 1.0 + (k1 + k2 * r2) * r2;
        [
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        ]
    }

    /// The raw (distorted) pixel at which the point `p` (camera frame, metres) is seen, or `None`
    /// when it is not in front of the camera (`Z <= 0`).
    pub fn project(&self, p: &Vector3<f64>) -> Option<[f64; 2]> {
        if p.z.is_nan() || p.z <= 0.0 {
            return None;
        }
        let [xd, yd] = self.distort(p.x / p.z, p.y / p.z);
        Some([self.fx * xd + self.cx, self.fy * yd + self.cy])
    }

    /// Normalised undistorted coordinates of raw pixel `(u, v)`, by OpenCV's fixed-point
    /// iteration (`undistortPoints` with its default 5 iterations).
    pub(crate) fn undistort_pixel(&self, u: f64, v: f64) -> [f64; 2] {
        let [k1, k2, p1, p2] = self.distortion;
        let x0 = (u - self.cx) / self.fx;
        let y0 = (v - self.cy) / self.fy;
        let (mut x, mut y) = (x0, y0);
        for _ in 0..5 {
            let r2 = x * x + y * y;
            let icdist = 1.0 / (1.0 + (k2 * r2 + k1) * r2);
            if icdist < 0.0 {
                return [x0, y0];
            }
            let dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
            let dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
            x = (x0 - dx) * icdist;
            y = (y0 - dy) * icdist;
        }
        [x, y]
    }

    /// The rotation and translation of `t_bs` (sensor to body).
    pub(crate) fn pose(&self) -> (Matrix3<f64>, Vector3<f64>) {
        let r = self.t_bs.fixed_view::<3, 3>(0, 0).into_owned();
        let t = self.t_bs.fixed_view::<3, 1>(0, 3).into_owned();
        (r, t)
    }
}
