//! The built-in data of `aerograsp demo`: the Middlebury 2014 "Motorcycle" pair at quarter size
//! with its calibration and ground-truth disparities (Scharstein et al., GCPR 2014; as shipped in
//! scikit-image's data folder). Embedded in the binary so that the demo needs no files.

use aerograsp::fallback::GrayImage;
use aerograsp::formats::middlebury::parse_middlebury;
use aerograsp::formats::pfm::{parse_pfm, FloatImage};
use aerograsp::geometry::RectifiedStereo;
use aerograsp::stages::stereo::{MatchParams, StereoMatch};
use aerograsp::Result;

/// Left image, PNG.
pub const LEFT_PNG: &[u8] = include_bytes!("../../tests/data/motorcycle/im0.png");
/// Right image, PNG.
pub const RIGHT_PNG: &[u8] = include_bytes!("../../tests/data/motorcycle/im1.png");
/// Middlebury calib.txt.
pub const CALIB_TXT: &str = include_str!("../../tests/data/motorcycle/calib.txt");
/// Ground-truth disparity of the left image, PFM.
pub const DISP0_PFM: &[u8] = include_bytes!("../../tests/data/motorcycle/disp0.pfm");

/// Decodes an embedded image to grey.
pub fn image(bytes: &[u8], name: &str) -> Result<GrayImage> {
    aerograsp::formats::image::decode_gray(bytes, std::path::Path::new(name))
}

/// The pair's calibration.
pub fn calibration() -> Result<RectifiedStereo> {
    parse_middlebury(std::path::Path::new("built-in calib.txt"), CALIB_TXT)
}

/// The ground-truth disparities.
pub fn ground_truth() -> Result<FloatImage> {
    parse_pfm(DISP0_PFM, std::path::Path::new("built-in disp0.pfm"))
}

/// Matching parameters for this pair: disparities 0..=70 (its calib.txt gives 7..60), a 7x7
/// template, a strict score and an exact left–right check. The accuracy test uses the same.
pub fn match_params() -> MatchParams {
    MatchParams {
        template: 7,
        min_disparity: 0,
        max_disparity: 70,
        max_score: 0.0015,
        uniqueness: 10,
        lr_check: true,
        lr_tolerance: 0,
        ..MatchParams::default()
    }
}

/// Agreement of matches with a ground-truth disparity map.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Accuracy {
    /// Matches where the ground truth is known.
    pub known: usize,
    /// Of those, matches within 1 px of it.
    pub within_1px: usize,
    /// Median absolute disparity error over the known ones, pixels.
    pub median_error: f64,
}

impl Accuracy {
    /// `within_1px / known`.
    pub fn fraction(&self) -> f64 {
        self.within_1px as f64 / self.known.max(1) as f64
    }
}

/// Compares matches with ground-truth disparities (`inf` = unknown).
pub fn score_against(matches: &[StereoMatch], gt: &FloatImage) -> Accuracy {
    let mut errors: Vec<f64> = matches
        .iter()
        .filter_map(|m| {
            let d = *gt.data.get((m.y * gt.width + m.x) as usize)?;
            d.is_finite().then(|| (m.disparity - f64::from(d)).abs())
        })
        .collect();
    errors.sort_by(f64::total_cmp);
    let within = errors.iter().filter(|&&e| e <= 1.0).count();
    let median = errors.get(errors.len() / 2).copied().unwrap_or(f64::NAN);
    Accuracy {
        known: errors.len(),
        within_1px: within,
        median_error: median,
    }
}
