//! Epipolar SSD matching of left corners in the right image, and triangulation (paper Section
//! 2.3): parameters, and [`match_corners`], which runs the `epipolar_ssd` kernel on the
//! [`Engine`]'s backend and finishes its integer results on the host, identically for both.

use crate::compute::Engine;
use crate::fallback::epipolar_ssd::{self as ssd, SsdMatch, SsdParams, SsdPoint};
use crate::fallback::GrayImage;
use crate::geometry::RectifiedStereo;
use crate::stages::corners::Corner;
use crate::{Error, Result};

/// Parameters of template matching along the epipolar line (paper Section 2.3 and Appendix A).
#[derive(Clone, Debug, PartialEq)]
pub struct MatchParams {
    /// Side of the square template, odd, 1..=15 pixels (paper: 7–15).
    pub template: u32,
    /// Smallest disparity searched, pixels (right x = left x − disparity).
    pub min_disparity: i32,
    /// Largest disparity searched, pixels, inclusive (paper: ~50–300 at 640x480).
    pub max_disparity: i32,
    /// Largest accepted normalised score `SSD / (N² · 255²)` (paper's *max template score*,
    /// 0.004–0.05).
    pub max_score: f64,
    /// Uniqueness margin in percent: the second-best cost (two or more disparities away) must
    /// exceed the best by more than this, 0..=100.
    pub uniqueness: u32,
    /// Match the right template back into the left image and require the same disparity.
    pub lr_check: bool,
    /// Largest accepted difference of the left–right check, pixels.
    pub lr_tolerance: u32,
    /// Nearest accepted depth, metres.
    pub min_depth: f64,
    /// Farthest accepted depth, metres.
    pub max_depth: f64,
}

impl Default for MatchParams {
    fn default() -> Self {
        Self {
            template: 11,
            min_disparity: 50,
            max_disparity: 300,
            max_score: 0.01,
            uniqueness: 10,
            lr_check: true,
            lr_tolerance: 1,
            min_depth: 0.0,
            max_depth: f64::INFINITY,
        }
    }
}

impl MatchParams {
    /// The kernel parameters for `num_points` points on a `width` x `height` pair, validated.
    pub fn kernel_params(&self, width: u32, height: u32, num_points: usize) -> Result<SsdParams> {
        if self.template.is_multiple_of(2) || self.template > 2 * ssd::MAX_HALF + 1 {
            return Err(Error::param(
                "template",
                format!("{} is not an odd size in 1..=15", self.template),
            ));
        }
        if self.max_score.is_nan() || self.max_score < 0.0 {
            return Err(Error::param(
                "max_score",
                format!("{} is not >= 0", self.max_score),
            ));
        }
        if self.min_depth.is_nan() || self.max_depth.is_nan() || self.min_depth > self.max_depth {
            return Err(Error::param(
                "depth range",
                format!("[{}, {}] is empty", self.min_depth, self.max_depth),
            ));
        }
        let num_points = u32::try_from(num_points)
            .map_err(|_| Error::param("points", format!("{num_points} points are too many")))?;
        let half = self.template / 2;
        let p = SsdParams {
            width,
            height,
            half,
            num_points,
            min_disparity: self.min_disparity,
            max_disparity: self.max_disparity,
            max_ssd: ssd::max_ssd_for_score(self.max_score, half),
            uniqueness: self.uniqueness,
            lr_check: u32::from(self.lr_check),
            lr_tolerance: self.lr_tolerance,
            _pad: [0; 2],
        };
        p.validate()?;
        Ok(p)
    }
}

/// A left corner matched in the right image and triangulated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoMatch {
    /// Column in the rectified left image, pixels.
    pub x: u32,
    /// Row in the rectified left image, pixels.
    pub y: u32,
    /// Disparity with the sub-pixel parabola offset, pixels.
    pub disparity: f64,
    /// Normalised SSD score `SSD / (N² · 255²)` of the best match (0 is perfect).
    pub score: f64,
    /// The point in the rectified left camera frame, metres (x right, y down, z forward).
    pub point: [f64; 3],
}

/// The kernels' corner list as kernel points.
pub fn points_of(corners: &[Corner]) -> Vec<SsdPoint> {
    corners
        .iter()
        .map(|c| SsdPoint { x: c.x, y: c.y })
        .collect()
}

/// Host-side end of matching, shared by both backends: keeps accepted matches, adds the sub-pixel
/// offset, normalises the score, triangulates, and drops points outside the depth range.
/// `raw[i]` belongs to `points[i]`.
pub fn finish(
    points: &[SsdPoint],
    raw: &[SsdMatch],
    kp: &SsdParams,
    params: &MatchParams,
    calib: &RectifiedStereo,
) -> Vec<StereoMatch> {
    let n = f64::from(2 * kp.half + 1);
    let norm = n * n * 255.0 * 255.0;
    points
        .iter()
        .zip(raw)
        .filter(|(_, m)| m.status == ssd::STATUS_OK)
        .filter_map(|(p, m)| {
            let disparity = f64::from(m.disparity) + ssd::subpixel_offset(m);
            let point = calib.triangulate(f64::from(p.x), f64::from(p.y), disparity)?;
            (point[2] >= params.min_depth && point[2] <= params.max_depth).then_some(StereoMatch {
                x: p.x,
                y: p.y,
                disparity,
                score: f64::from(m.cost) / norm,
                point,
            })
        })
        .collect()
}

/// Matches `corners` of the rectified left image in the rectified right image and triangulates
/// them with `calib`.
pub fn match_corners(
    engine: &mut Engine,
    left: &GrayImage,
    right: &GrayImage,
    corners: &[Corner],
    params: &MatchParams,
    calib: &RectifiedStereo,
) -> Result<Vec<StereoMatch>> {
    if (left.width(), left.height()) != (calib.width, calib.height) {
        return Err(Error::size_mismatch(
            (left.width(), left.height()),
            (calib.width, calib.height),
        ));
    }
    let points = points_of(corners);
    let kp = params.kernel_params(left.width(), left.height(), points.len())?;
    let raw = engine.epipolar_ssd(&kp, left, right, &points)?;
    Ok(finish(&points, raw, &kp, params, calib))
}
