//! Shi–Tomasi corner detection (paper Section 2.3): parameters, and [`detect`], which runs the
//! `shi_tomasi` kernel on the [`Engine`]'s backend and orders and spaces its candidates.

use crate::compute::Engine;
use crate::fallback::shi_tomasi::{self as st, ShiTomasiParams, QUALITY_SHIFT};
use crate::fallback::GrayImage;
use crate::{Error, Result};

pub use crate::fallback::shi_tomasi::Corner;

/// A rectangle of pixels: columns `x..x + width`, rows `y..y + height`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Roi {
    /// Left column.
    pub x: u32,
    /// Top row.
    pub y: u32,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

impl std::fmt::Display for Roi {
    /// `WxH at (x, y)`, as an error message names it.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}x{} at ({}, {})",
            self.width, self.height, self.x, self.y
        )
    }
}

/// Parameters of [`goodFeaturesToTrack`-like](https://docs.opencv.org/4.x/dd/d1a/group__imgproc__feature.html)
/// corner detection. Defaults are OpenCV's common choice and the `corners` command's.
#[derive(Clone, Debug, PartialEq)]
pub struct CornerParams {
    /// Keep at most this many corners, strongest first; 0 keeps all.
    pub max_corners: usize,
    /// Minimal accepted score as a fraction of the image's best score, in (0, 1].
    pub quality: f64,
    /// Minimal Euclidean distance between kept corners, pixels; below 1 disables the rule.
    pub min_distance: f64,
    /// Side of the window summing gradient products, pixels, 1..=31.
    pub block_size: u32,
    /// Only pixels inside this rectangle may become corners (the paper's camera ROI); `None` is
    /// the whole image. Gradients and windows still see the whole image.
    pub roi: Option<Roi>,
}

impl Default for CornerParams {
    fn default() -> Self {
        Self {
            max_corners: 2000,
            quality: 0.01,
            min_distance: 5.0,
            block_size: 5,
            roi: None,
        }
    }
}

/// Largest `min_distance`, pixels (far beyond any image side the kernels accept).
pub const MAX_MIN_DISTANCE: f64 = 1e6;

impl CornerParams {
    /// The kernel parameters for an image of `width` x `height`, validated.
    pub fn kernel_params(
        &self,
        width: u32,
        height: u32,
        use_mask: bool,
    ) -> Result<ShiTomasiParams> {
        if self.quality.is_nan() || self.quality <= 0.0 || self.quality > 1.0 {
            return Err(Error::param(
                "quality",
                format!("{} is not in (0, 1]", self.quality),
            ));
        }
        if !(self.min_distance >= 0.0 && self.min_distance <= MAX_MIN_DISTANCE) {
            return Err(Error::param(
                "min_distance",
                format!(
                    "{:?} is outside 0..={MAX_MIN_DISTANCE:?} pixels",
                    self.min_distance
                ),
            ));
        }
        if width == 0 || height == 0 {
            return Err(Error::param(
                "image",
                format!("the image is empty ({width}x{height})"),
            ));
        }
        if self.block_size == 0 || self.block_size > st::MAX_BLOCK_SIZE {
            return Err(Error::param(
                "block_size",
                format!("{} is not in 1..=31", self.block_size),
            ));
        }
        let roi = self.roi.unwrap_or(Roi {
            x: 0,
            y: 0,
            width,
            height,
        });
        let x1 = roi.x.saturating_add(roi.width).min(width);
        let y1 = roi.y.saturating_add(roi.height).min(height);
        if roi.x >= x1 || roi.y >= y1 {
            return Err(Error::param(
                "roi",
                format!("the region {roi} does not overlap the {width}x{height} image"),
            ));
        }
        let quality_fp = ((self.quality * f64::from(1u32 << QUALITY_SHIFT)).round() as u32).max(1);
        let p = ShiTomasiParams {
            width,
            height,
            block_size: self.block_size,
            quality_fp,
            roi_x0: roi.x,
            roi_y0: roi.y,
            roi_x1: x1,
            roi_y1: y1,
            use_mask: u32::from(use_mask),
            max_candidates: width.saturating_mul(height),
            band_y0: 0,
            band_y1: height,
            cov_y0: 0,
            cov_y1: height,
            scores_y0: 0,
            _pad: 0,
        };
        p.validate()?;
        Ok(p)
    }

    /// Converts an integer score to OpenCV's minimum eigenvalue for this block size
    /// (`cornerMinEigenVal` on 8-bit input): `score / 2 · (1 / (4 · block_size · 255))²`.
    pub fn eigenvalue(&self, score: u32) -> f64 {
        let s = 1.0 / (4.0 * f64::from(self.block_size) * 255.0);
        f64::from(score) * 0.5 * s * s
    }
}

fn check_mask(img: &GrayImage, mask: Option<&GrayImage>) -> Result<()> {
    if let Some(m) = mask {
        if (m.width(), m.height()) != (img.width(), img.height()) {
            return Err(Error::size_mismatch(
                (img.width(), img.height()),
                (m.width(), m.height()),
            ));
        }
    }
    Ok(())
}

/// Corners of `img`, strongest first (OpenCV's `goodFeaturesToTrack`). `mask`: non-zero pixels
/// may hold corners. The same list on every backend.
pub fn detect(
    engine: &mut Engine,
    img: &GrayImage,
    mask: Option<&GrayImage>,
    params: &CornerParams,
) -> Result<Vec<Corner>> {
    check_mask(img, mask)?;
    let p = params.kernel_params(img.width(), img.height(), mask.is_some())?;
    let (_, candidates) = engine.shi_tomasi(&p, img.data(), mask.map(GrayImage::data))?;
    Ok(st::order_and_space(
        img.width(),
        img.height(),
        candidates,
        params.min_distance,
        params.max_corners,
    ))
}
