//! SIFT descriptors (Lowe 2004) at given keypoints, with the semantics of OpenCV's
//! `SIFT::compute` for keypoints of octave 0 (paper Section 2.8: the candidates' Shi–Tomasi
//! corners are described by SIFT for the Bag of Words).
//!
//! The pieces, as OpenCV 4.x computes them for a keypoint of octave 0 and layer 0:
//! - **The image**: the 8-bit grey image as `f32`, blurred by a Gaussian of
//!   `sqrt(1.6² − 0.5²)` px (the scale-space base: σ 1.6 over an assumed camera blur of 0.5),
//!   kernel side `round(8σ + 1) | 1`, reflect-101 borders.
//! - **The orientation** (OpenCV's detector, which `compute` does not run): a 36-bin histogram
//!   of the gradient directions within `round(4.5 s)` px, `s` = half the keypoint size,
//!   weighted by the gradient magnitude and a Gaussian of σ `1.5 s`, smoothed by
//!   `[1 4 6 4 1] / 16`; the highest bin, refined by a parabola through it and its neighbours.
//!   Only the highest peak is kept (Lowe also makes a keypoint of every peak within 80 % of it).
//! - **The descriptor**: 4x4 cells of `3 s` px, rotated to the orientation, 8 orientation bins
//!   each; every pixel within the rotated window adds its gradient magnitude, weighted by a
//!   Gaussian of half the window, trilinearly into cells and bins; the 128 values are
//!   normalised, clipped at 0.2 of the norm and normalised again to a norm of 512 (OpenCV's
//!   `float` descriptors).
//!
//! Gradients are central differences, `dy` upwards (`I(y − 1) − I(y + 1)`); angles are in
//! degrees counter-clockwise in that frame, as OpenCV's internal orientation (OpenCV's
//! `KeyPoint::angle` is `360 − angle`). Differences from OpenCV: exact `atan2` and `exp`
//! where OpenCV uses its fast approximations (about 0.01° of gradient angle), and sums in a
//! different order; `tests/sift_opencv.rs` states the distance this leaves.

use crate::{Error, Result};
use aerograsp_fallback::image::GrayImage;

/// Length of a descriptor: 4x4 cells of 8 orientation bins.
pub const DESCRIPTOR_LEN: usize = 128;
/// Cells per side of the descriptor window.
const CELLS: usize = 4;
/// Orientation bins of a cell.
const BINS: usize = 8;
/// A cell's side in units of the keypoint's scale (OpenCV's `SIFT_DESCR_SCL_FCTR`).
const CELL_SCALE: f32 = 3.0;
/// Values above this fraction of the descriptor's norm are clipped (`SIFT_DESCR_MAG_THR`).
const CLIP: f32 = 0.2;
/// The descriptor's final norm (`SIFT_INT_DESCR_FCTR`).
const NORM: f32 = 512.0;
/// Bins of the orientation histogram (`SIFT_ORI_HIST_BINS`).
const ORI_BINS: usize = 36;
/// Gaussian σ of the orientation window in units of the scale (`SIFT_ORI_SIG_FCTR`).
const ORI_SIGMA: f32 = 1.5;
/// Radius of the orientation window in units of the scale (`SIFT_ORI_RADIUS`).
const ORI_RADIUS: f32 = 3.0 * ORI_SIGMA;
/// The scale-space base's σ and the blur assumed in the camera's image (`SIFT_INIT_SIGMA`).
const BASE_SIGMA: f32 = 1.6;
const CAMERA_SIGMA: f32 = 0.5;

/// A keypoint to describe: position in pixels, size (diameter) in pixels, orientation in
/// degrees (counter-clockwise with `y` up; see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Keypoint {
    /// Column, pixels.
    pub x: f32,
    /// Row, pixels.
    pub y: f32,
    /// Diameter, pixels; the descriptor's cells are `1.5 * size` px wide.
    pub size: f32,
    /// Orientation, degrees in `[0, 360)`.
    pub angle: f32,
}

/// The image SIFT samples: the grey image as `f32`, blurred to the scale-space base, with the
/// gradient's magnitude and direction of every inner pixel computed once (the windows of a
/// patch's keypoints overlap many times over; the same `f32` operations as per sample).
#[derive(Clone, Debug)]
pub struct SiftImage {
    width: usize,
    height: usize,
    data: Vec<f32>,
    /// `sqrt(dx² + dy²)` per pixel (0 on the border, where no gradient is taken).
    magnitude: Vec<f32>,
    /// [`degrees`]`(dy, dx)` per pixel.
    direction: Vec<f32>,
}

impl SiftImage {
    /// Blurs `image` to the scale-space base (σ `sqrt(1.6² − 0.5²)`, as OpenCV's SIFT without
    /// upsampling).
    pub fn new(image: &GrayImage) -> Self {
        let (width, height) = (image.width() as usize, image.height() as usize);
        let src: Vec<f32> = image.data().iter().map(|&v| f32::from(v)).collect();
        let sigma = (BASE_SIGMA * BASE_SIGMA - CAMERA_SIGMA * CAMERA_SIGMA)
            .max(0.01)
            .sqrt();
        let kernel = gaussian_kernel(sigma);
        let data = blur(&src, width, height, &kernel);
        let mut img = Self {
            width,
            height,
            data,
            magnitude: vec![0.0; width * height],
            direction: vec![0.0; width * height],
        };
        for y in 1..height.saturating_sub(1) {
            for x in 1..width.saturating_sub(1) {
                let (dx, dy) = img.gradient(x, y);
                img.magnitude[y * width + x] = (dx * dx + dy * dy).sqrt();
                img.direction[y * width + x] = degrees(dy, dx);
            }
        }
        img
    }

    /// Width, pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height, pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// The blurred value at a pixel.
    fn at(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// `(dx, dy)` at an inner pixel, `dy` upwards.
    fn gradient(&self, x: usize, y: usize) -> (f32, f32) {
        (
            self.at(x + 1, y) - self.at(x - 1, y),
            self.at(x, y - 1) - self.at(x, y + 1),
        )
    }

    /// The gradient's magnitude and [`degrees`] direction at an inner pixel.
    fn polar(&self, x: usize, y: usize) -> (f32, f32) {
        let i = y * self.width + x;
        (self.magnitude[i], self.direction[i])
    }

    /// Whether `(x, y)` has four neighbours (gradients are taken there only).
    fn inner(&self, x: i64, y: i64) -> bool {
        x > 0 && y > 0 && x < self.width as i64 - 1 && y < self.height as i64 - 1
    }
}

/// The dominant gradient orientation around `(x, y)` for a keypoint of diameter `size`,
/// degrees in `[0, 360)`; `None` when no gradient is seen (a flat patch, or a keypoint
/// outside the image).
///
/// # Errors
/// [`Error::InvalidParameter`] when `size` is outside [`SIZE_RANGE`] or the position is not
/// finite.
pub fn orientation(img: &SiftImage, x: f32, y: f32, size: f32) -> Result<Option<f32>> {
    orientation_in(img, &OrientationWindow::new(img, size)?, x, y)
}

/// The Gaussian weights of [`orientation`]'s window for keypoints of one size in one image,
/// computed once for all of them (a patch's keypoints share the size): the same `exp` of the
/// same values as per keypoint.
#[derive(Clone, Debug)]
pub struct OrientationWindow {
    radius: i64,
    exp_scale: f32,
    /// `exp((i² + j²) · exp_scale)` at row `i`, column `j` of the window, row by row; empty
    /// for a window of more than [`MAX_TABLE`] samples (a huge keypoint in a huge image),
    /// whose weights are computed per sample instead.
    weights: Vec<f32>,
}

/// The most samples an [`OrientationWindow`] keeps a weight table for (4 MiB).
const MAX_TABLE: usize = 1 << 20;

impl OrientationWindow {
    /// The window of keypoints of diameter `size` in `img`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] when `size` is outside [`SIZE_RANGE`].
    pub fn new(img: &SiftImage, size: f32) -> Result<Self> {
        check_size(size)?;
        let scale = 0.5 * size;
        let radius = round_half_even(ORI_RADIUS * scale).min(diagonal(img));
        let sigma = ORI_SIGMA * scale;
        let exp_scale = -1.0 / (2.0 * sigma * sigma);
        let side = (2 * radius + 1) as usize;
        let weights = if side.saturating_mul(side) <= MAX_TABLE {
            (-radius..=radius)
                .flat_map(|i| (-radius..=radius).map(move |j| weight(i, j, exp_scale)))
                .collect()
        } else {
            Vec::new()
        };
        Ok(Self {
            radius,
            exp_scale,
            weights,
        })
    }

    /// The weight at row `i`, column `j` (each within the radius).
    fn at(&self, i: i64, j: i64) -> f32 {
        let side = 2 * self.radius + 1;
        self.weights
            .get(((i + self.radius) * side + j + self.radius) as usize)
            .copied()
            .unwrap_or_else(|| weight(i, j, self.exp_scale))
    }
}

/// The Gaussian weight of [`orientation`] at row `i`, column `j` of the window.
fn weight(i: i64, j: i64, exp_scale: f32) -> f32 {
    ((i * i + j * j) as f32 * exp_scale).exp()
}

/// [`orientation`] with the weights of `window` (made for the keypoint's size in `img`).
///
/// # Errors
/// [`Error::InvalidParameter`] when the position is not finite.
pub fn orientation_in(
    img: &SiftImage,
    window: &OrientationWindow,
    x: f32,
    y: f32,
) -> Result<Option<f32>> {
    check_position(x, y)?;
    let radius = window.radius;
    let (px, py) = (round_half_even(x), round_half_even(y));
    // Two bins of wrap-around on each side for the smoothing.
    let mut raw = [0.0f32; ORI_BINS + 4];
    let mut any = false;
    for i in -radius..=radius {
        for j in -radius..=radius {
            let (cx, cy) = (px.saturating_add(j), py.saturating_add(i));
            if !img.inner(cx, cy) {
                continue;
            }
            let (mag, direction) = img.polar(cx as usize, cy as usize);
            let w = window.at(i, j);
            if mag > 0.0 {
                any = true;
            }
            let mut bin = round_half_even(ORI_BINS as f32 / 360.0 * direction);
            if bin >= ORI_BINS as i64 {
                bin -= ORI_BINS as i64;
            }
            if bin < 0 {
                bin += ORI_BINS as i64;
            }
            raw[bin as usize + 2] += w * mag;
        }
    }
    if !any {
        return Ok(None);
    }
    let n = ORI_BINS;
    raw[1] = raw[n + 1];
    raw[0] = raw[n];
    raw[n + 2] = raw[2];
    raw[n + 3] = raw[3];
    let mut hist = [0.0f32; ORI_BINS];
    for (i, h) in hist.iter_mut().enumerate() {
        let k = i + 2;
        *h = (raw[k - 2] + raw[k + 2]) * (1.0 / 16.0)
            + (raw[k - 1] + raw[k + 1]) * (4.0 / 16.0)
            + raw[k] * (6.0 / 16.0);
    }
    // The highest bin, the lowest index on a tie.
    let mut best = 0;
    for (i, &h) in hist.iter().enumerate() {
        if h > hist[best] {
            best = i;
        }
    }
    let (l, r) = (hist[(best + n - 1) % n], hist[(best + 1) % n]);
    let c = hist[best];
    let denom = l - 2.0 * c + r;
    let offset = if denom < 0.0 {
        0.5 * (l - r) / denom
    } else {
        0.0
    };
    let mut bin = best as f32 + offset;
    if bin < 0.0 {
        bin += n as f32;
    } else if bin >= n as f32 {
        bin -= n as f32;
    }
    let angle = 360.0 / n as f32 * bin;
    Ok(Some(if angle >= 360.0 { 0.0 } else { angle }))
}

/// The SIFT descriptor of `kp` in `img`: 128 values of norm 512 (0 everywhere when no
/// gradient falls in the window).
///
/// # Errors
/// [`Error::InvalidParameter`] when the keypoint's size is outside [`SIZE_RANGE`] or its
/// position or angle is not finite.
pub fn describe(img: &SiftImage, kp: &Keypoint) -> Result<[f32; DESCRIPTOR_LEN]> {
    describe_columns(img, kp, window_columns)
}

/// [`describe`] visiting the columns `columns(i, cos, sin, d, radius)` of each row `i` of the
/// window (the samples outside the cells are skipped by the test per sample wherever they
/// are visited, so any superset of [`window_columns`]' columns gives the same bits; the tests
/// visit them all).
fn describe_columns(
    img: &SiftImage,
    kp: &Keypoint,
    columns: impl Fn(i64, f64, f64, f64, i64) -> (i64, i64),
) -> Result<[f32; DESCRIPTOR_LEN]> {
    check_keypoint(kp.x, kp.y, kp.size)?;
    if !kp.angle.is_finite() {
        return Err(Error::param(
            "angle",
            format!("must be finite, got {}", kp.angle),
        ));
    }
    let d = CELLS as f32;
    let scale = 0.5 * kp.size;
    let (px, py) = (round_half_even(kp.x), round_half_even(kp.y));
    // Any finite angle, brought into [0, 360) (a bin index is computed from it).
    let ori = kp.angle.rem_euclid(360.0);
    let ori = if ori >= 360.0 { 0.0 } else { ori };
    let (sin_t, cos_t) = ori.to_radians().sin_cos();
    let bins_per_deg = BINS as f32 / 360.0;
    let exp_scale = -1.0 / (d * d * 0.5);
    let hist_width = CELL_SCALE * scale;
    let radius =
        round_half_even(hist_width * std::f32::consts::SQRT_2 * (d + 1.0) * 0.5).min(diagonal(img));
    let (cos_t, sin_t) = (cos_t / hist_width, sin_t / hist_width);
    // Cells and bins with a margin of one on each side, bins wrapping (folded at the end).
    let (side, nb) = (CELLS + 2, BINS + 2);
    let mut hist = [0.0f32; (CELLS + 2) * (CELLS + 2) * (BINS + 2)];
    let (ct, st) = (f64::from(cos_t), f64::from(sin_t));
    for i in -radius..=radius {
        let (j0, j1) = columns(i, ct, st, f64::from(d), radius);
        for j in j0..=j1 {
            let (jf, if_) = (j as f32, i as f32);
            let c_rot = jf * cos_t - if_ * sin_t;
            let r_rot = jf * sin_t + if_ * cos_t;
            let rbin = r_rot + d / 2.0 - 0.5;
            let cbin = c_rot + d / 2.0 - 0.5;
            let (cx, cy) = (px.saturating_add(j), py.saturating_add(i));
            if !(rbin > -1.0 && rbin < d && cbin > -1.0 && cbin < d && img.inner(cx, cy)) {
                continue;
            }
            let (magnitude, direction) = img.polar(cx as usize, cy as usize);
            let w = ((c_rot * c_rot + r_rot * r_rot) * exp_scale).exp();
            let mag = magnitude * w;
            let obin = (direction - ori) * bins_per_deg;
            let (r0, c0, o0) = (floor_small(rbin), floor_small(cbin), floor_small(obin));
            let (fr, fc, fo) = (rbin - r0, cbin - c0, obin - o0);
            let mut o0 = o0 as i64;
            if o0 < 0 {
                o0 += BINS as i64;
            }
            if o0 >= BINS as i64 {
                o0 -= BINS as i64;
            }
            // Trilinear: rows r0, r0 + 1; columns c0, c0 + 1; bins o0, o0 + 1.
            let (r0, c0, o0) = (
                (r0 as i64 + 1) as usize,
                (c0 as i64 + 1) as usize,
                o0 as usize,
            );
            let v_r1 = mag * fr;
            let v_r0 = mag - v_r1;
            for (dr, vr) in [(0, v_r0), (1, v_r1)] {
                let v_c1 = vr * fc;
                let v_c0 = vr - v_c1;
                for (dc, vc) in [(0, v_c0), (1, v_c1)] {
                    let v_o1 = vc * fo;
                    let v_o0 = vc - v_o1;
                    let idx = ((r0 + dr) * side + c0 + dc) * nb + o0;
                    hist[idx] += v_o0;
                    hist[idx + 1] += v_o1;
                }
            }
        }
    }
    // Fold the wrapped bins, keep the inner cells.
    let mut out = [0.0f32; DESCRIPTOR_LEN];
    for i in 0..CELLS {
        for j in 0..CELLS {
            let idx = ((i + 1) * side + j + 1) * nb;
            hist[idx] += hist[idx + BINS];
            hist[idx + 1] += hist[idx + BINS + 1];
            for k in 0..BINS {
                out[(i * CELLS + j) * BINS + k] = hist[idx + k];
            }
        }
    }
    // Normalise, clip, normalise to 512.
    let norm = out.iter().map(|v| v * v).sum::<f32>().sqrt();
    let thr = norm * CLIP;
    let mut norm2 = 0.0f32;
    for v in out.iter_mut() {
        *v = v.min(thr);
        norm2 += *v * *v;
    }
    let f = NORM / norm2.sqrt().max(f32::EPSILON);
    for v in out.iter_mut() {
        *v *= f;
    }
    Ok(out)
}

/// The columns `j` of row `i` of [`describe`]'s window whose rotated position
/// `(j·cos − i·sin, j·sin + i·cos)` (`cos`, `sin` already over the cell width) can fall inside
/// the cells, `|·| < d / 2 + 1/2`: the two strips' bounds in `f64`, widened by two columns
/// against the `f32` rounding of the test that `describe` still makes per sample (its
/// values are below 4 in magnitude, so that test errs by under 1e-6, a thousandth of a column
/// where a strip's slope is at least 1e-3; a flatter strip bounds nothing). Within
/// `-radius..=radius`; empty (`j0 > j1`) when no column can.
fn window_columns(i: i64, ct: f64, st: f64, d: f64, radius: i64) -> (i64, i64) {
    let half = d / 2.0 + 0.5;
    let (mut lo, mut hi) = (-radius as f64, radius as f64);
    let i = i as f64;
    // j·ct − i·st and j·sin + i·cos within ±half.
    for (slope, offset) in [(ct, -i * st), (st, i * ct)] {
        if slope.abs() >= 1e-3 {
            let (a, b) = ((-half - offset) / slope, (half - offset) / slope);
            lo = lo.max(a.min(b).floor() - 2.0);
            hi = hi.min(a.max(b).ceil() + 2.0);
        }
    }
    (lo as i64, hi as i64)
}

/// The sizes a keypoint may have, pixels: below, the Gaussian weights underflow; above, no
/// image has room for the window.
pub const SIZE_RANGE: std::ops::RangeInclusive<f32> = 0.1..=100_000.0;

fn check_keypoint(x: f32, y: f32, size: f32) -> Result<()> {
    check_size(size)?;
    check_position(x, y)
}

fn check_size(size: f32) -> Result<()> {
    if !SIZE_RANGE.contains(&size) {
        return Err(Error::param(
            "size",
            format!(
                "must be in {}..={} pixels, got {size}",
                SIZE_RANGE.start(),
                SIZE_RANGE.end()
            ),
        ));
    }
    Ok(())
}

fn check_position(x: f32, y: f32) -> Result<()> {
    if !(x.is_finite() && y.is_finite()) {
        return Err(Error::param(
            "position",
            format!("must be finite, got ({x}, {y})"),
        ));
    }
    Ok(())
}

/// The image's diagonal, pixels: no window needs a larger radius.
fn diagonal(img: &SiftImage) -> i64 {
    ((img.width as f64).hypot(img.height as f64)) as i64
}

/// `v.floor()` for `|v| < 2^31` without the library call that `floor` is on processors before
/// SSE4.1 (the baseline x86-64 target): the truncation, one less where it rounded up. Equal
/// to `floor` but for the sign of a zero (`-0.0` gives `0.0`), which no sum here can tell.
fn floor_small(v: f32) -> f32 {
    let t = v as i32 as f32;
    if t > v {
        t - 1.0
    } else {
        t
    }
}

/// OpenCV's `cvRound`: to the nearest integer, halves to even (the processor's default
/// rounding), saturating far out.
fn round_half_even(v: f32) -> i64 {
    v.round_ties_even() as i64
}

/// The direction of `(dx, dy)`, degrees in `[0, 360)`.
fn degrees(dy: f32, dx: f32) -> f32 {
    let a = dy.atan2(dx).to_degrees();
    if a < 0.0 {
        let b = a + 360.0;
        if b >= 360.0 {
            0.0
        } else {
            b
        }
    } else {
        a
    }
}

/// OpenCV's Gaussian kernel for `GaussianBlur` on `f32` images: side `round(8σ + 1) | 1`, the
/// weights computed in `f64`, stored as `f32` and normalised to sum 1.
fn gaussian_kernel(sigma: f32) -> Vec<f32> {
    let n = ((f64::from(sigma) * 8.0 + 1.0).round() as usize) | 1;
    let s = f64::from(sigma);
    let scale2 = -0.5 / (s * s);
    let half = (n as f64 - 1.0) * 0.5;
    let raw: Vec<f32> = (0..n)
        .map(|i| {
            let x = i as f64 - half;
            (scale2 * x * x).exp() as f32
        })
        .collect();
    let sum: f64 = raw.iter().map(|&v| f64::from(v)).sum();
    raw.iter()
        .map(|&v| (f64::from(v) * (1.0 / sum)) as f32)
        .collect()
}

/// Reflect-101 index (`gfedcb|abcdefgh|gfedcba`), for a side of at least one pixel.
fn reflect101(i: i64, n: usize) -> usize {
    let n = n as i64;
    if n == 1 {
        return 0;
    }
    let period = 2 * (n - 1);
    let mut k = i.rem_euclid(period);
    if k >= n {
        k = period - k;
    }
    k as usize
}

/// Separable convolution (rows, then columns) with reflect-101 borders: each output the sum
/// `0 + k₀·v₀ + k₁·v₁ + …` in the order of the taps, as [`blur_reference`] adds it. The taps
/// go across a whole row at a time (each pixel's sum in the same order, so the same bits),
/// which the compiler vectorises; only the border columns reflect per pixel.
fn blur(src: &[f32], w: usize, h: usize, kernel: &[f32]) -> Vec<f32> {
    if src.is_empty() || w == 0 {
        return Vec::new();
    }
    let half = kernel.len() / 2;
    let mut tmp = vec![0.0f32; src.len()];
    // Columns whose taps all fall inside the row: half..w - half.
    let inner = if w > 2 * half { half..w - half } else { 0..0 };
    for (row, out) in src.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
        let m = inner.len();
        if m > 0 {
            let acc = &mut out[inner.clone()];
            for (k, &kv) in kernel.iter().enumerate() {
                for (a, &v) in acc.iter_mut().zip(&row[k..k + m]) {
                    *a += kv * v;
                }
            }
        }
        for x in (0..w).filter(|x| !inner.contains(x)) {
            let mut s = 0.0f32;
            for (k, &kv) in kernel.iter().enumerate() {
                s += kv * row[reflect101(x as i64 + k as i64 - half as i64, w)];
            }
            out[x] = s;
        }
    }
    let mut out = vec![0.0f32; src.len()];
    for (y, acc) in out.chunks_exact_mut(w).enumerate() {
        for (k, &kv) in kernel.iter().enumerate() {
            let r = reflect101(y as i64 + k as i64 - half as i64, h);
            for (a, &v) in acc.iter_mut().zip(&tmp[r * w..(r + 1) * w]) {
                *a += kv * v;
            }
        }
    }
    out
}

/// [`blur`] pixel by pixel, the reference it is tested against.
#[cfg(test)]
fn blur_reference(src: &[f32], w: usize, h: usize, kernel: &[f32]) -> Vec<f32> {
    let half = (kernel.len() / 2) as i64;
    let mut tmp = vec![0.0f32; src.len()];
    for y in 0..h {
        let row = &src[y * w..(y + 1) * w];
        for x in 0..w {
            let mut s = 0.0f32;
            for (k, &kv) in kernel.iter().enumerate() {
                s += kv * row[reflect101(x as i64 + k as i64 - half, w)];
            }
            tmp[y * w + x] = s;
        }
    }
    let mut out = vec![0.0f32; src.len()];
    for y in 0..h {
        for x in 0..w {
            let mut s = 0.0f32;
            for (k, &kv) in kernel.iter().enumerate() {
                s += kv * tmp[reflect101(y as i64 + k as i64 - half, h) * w + x];
            }
            out[y * w + x] = s;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_window_columns_describe_as_the_whole_window() {
        let mut rng = crate::fallback::rng::SplitMix64(5);
        let data: Vec<u8> = (0..96 * 80).map(|_| rng.below(256) as u8).collect();
        let img = SiftImage::new(&GrayImage::new(96, 80, data).unwrap());
        let all = |_: i64, _: f64, _: f64, _: f64, r: i64| (-r, r);
        // Angles on and a hair off the axes and the diagonals, and random ones; sizes from
        // tiny to wider than the image; positions inside, on the border and outside.
        let mut angles = vec![
            0.0f32, 1e-4, 45.0, 89.9999, 90.0, 90.0001, 180.0, 270.0, 359.9999,
        ];
        angles.extend((0..40).map(|_| rng.unit() * 360.0));
        for (t, &angle) in angles.iter().enumerate() {
            for size in [0.5f32, 3.0, 8.0, 8.5, 20.0, 200.0] {
                let (x, y) = match t % 4 {
                    0 => (48.0, 40.0),
                    1 => (rng.unit() * 96.0, rng.unit() * 80.0),
                    2 => (0.0, 79.0),
                    _ => (-5.0, 100.0),
                };
                let kp = Keypoint { x, y, size, angle };
                let (a, b) = (
                    describe(&img, &kp).unwrap(),
                    describe_columns(&img, &kp, all).unwrap(),
                );
                for k in 0..DESCRIPTOR_LEN {
                    assert_eq!(a[k].to_bits(), b[k].to_bits(), "{kp:?}, value {k}");
                }
            }
        }
    }

    #[test]
    fn the_cached_gradients_are_the_per_sample_ones() {
        let mut rng = crate::fallback::rng::SplitMix64(5);
        for (w, h) in [(1, 1), (1, 7), (7, 1), (2, 2), (3, 3), (40, 23)] {
            let data: Vec<u8> = (0..w * h).map(|_| (rng.next() % 256) as u8).collect();
            let img = SiftImage::new(&GrayImage::new(w, h, data).unwrap());
            let mut inner = 0;
            for y in 0..h as usize {
                for x in 0..w as usize {
                    if !img.inner(x as i64, y as i64) {
                        continue;
                    }
                    inner += 1;
                    let (dx, dy) = img.gradient(x, y);
                    let (m, d) = img.polar(x, y);
                    assert_eq!(m.to_bits(), (dx * dx + dy * dy).sqrt().to_bits());
                    assert_eq!(d.to_bits(), degrees(dy, dx).to_bits());
                }
            }
            assert_eq!(
                inner,
                (w as usize).saturating_sub(2) * (h as usize).saturating_sub(2)
            );
        }
    }

    #[test]
    fn the_row_sweep_blurs_bit_for_bit_as_the_reference() {
        let mut rng = crate::fallback::rng::SplitMix64(7);
        let kernel = gaussian_kernel(
            (BASE_SIGMA * BASE_SIGMA - CAMERA_SIGMA * CAMERA_SIGMA)
                .max(0.01)
                .sqrt(),
        );
        // Shapes narrower and shorter than the kernel (13 taps), at it and far beyond it.
        for (w, h) in [
            (1, 1),
            (1, 9),
            (9, 1),
            (5, 7),
            (12, 12),
            (13, 13),
            (14, 3),
            (97, 61),
        ] {
            let src: Vec<f32> = (0..w * h).map(|_| rng.below(256) as f32).collect();
            for k in [&kernel[..], &[1.0][..], &[0.25, 0.5, 0.25][..]] {
                let (a, b) = (blur(&src, w, h, k), blur_reference(&src, w, h, k));
                assert_eq!(a.len(), b.len());
                for (i, (x, y)) in a.iter().zip(&b).enumerate() {
                    assert_eq!(
                        x.to_bits(),
                        y.to_bits(),
                        "{w}x{h}, {} taps, pixel {i}",
                        k.len()
                    );
                }
            }
        }
        assert!(blur(&[], 0, 0, &kernel).is_empty());
    }

    #[test]
    fn floor_small_is_floor() {
        let mut rng = crate::fallback::rng::SplitMix64(3);
        let mut values = vec![
            0.0f32,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            3.999_999_8,
            -8.000_001,
            1e-30,
            -1e-30,
        ];
        values.extend((0..100_000).map(|_| (rng.unit() - 0.5) * 40.0));
        values.extend((0..1000).map(|i| i as f32 * 0.25 - 100.0));
        for v in values {
            // Equal as numbers (a zero's sign aside).
            assert_eq!(floor_small(v), v.floor(), "{v}");
        }
    }

    #[test]
    fn reflect101_mirrors_without_repeating_the_edge() {
        let idx: Vec<usize> = (-3..8).map(|i| reflect101(i, 5)).collect();
        assert_eq!(idx, vec![3, 2, 1, 0, 1, 2, 3, 4, 3, 2, 1]);
        assert_eq!(reflect101(-7, 1), 0);
    }

    #[test]
    fn the_kernel_is_opencvs_size_and_sums_to_one() {
        let k = gaussian_kernel(1.519_868_4);
        assert_eq!(k.len(), 13);
        let s: f32 = k.iter().sum();
        assert!((s - 1.0).abs() < 1e-6, "{s}");
        assert_eq!(k[0], k[12]);
        assert!(k[6] > k[5] && k[5] > k[4]);
    }

    #[test]
    fn bad_keypoints_are_typed_errors_and_flat_patches_have_no_orientation() {
        let img = SiftImage::new(&GrayImage::zeros(32, 32));
        assert!(orientation(&img, 16.0, 16.0, 0.0).is_err());
        assert!(orientation(&img, f32::NAN, 16.0, 4.0).is_err());
        assert!(orientation(&img, 16.0, 16.0, f32::INFINITY).is_err());
        assert!(orientation(&img, 16.0, 16.0, 0.09).is_err());
        assert!(orientation(&img, 16.0, 16.0, 100_001.0).is_err());
        assert!(orientation(&img, 16.0, 16.0, 0.1).is_ok());
        assert_eq!(orientation(&img, 16.0, 16.0, 4.0).unwrap(), None);
        let kp = Keypoint {
            x: 16.0,
            y: 16.0,
            size: 4.0,
            angle: f32::NAN,
        };
        assert!(describe(&img, &kp).is_err());
        // A flat patch: no gradient, the zero descriptor (no division by zero).
        let d = describe(&img, &Keypoint { angle: 0.0, ..kp }).unwrap();
        assert!(d.iter().all(|&v| v == 0.0));
        // Far outside the image: nothing to sample, no panic.
        let far = Keypoint {
            x: -1e9,
            y: 1e9,
            size: 1e5,
            angle: 10.0,
        };
        assert!(describe(&img, &far).unwrap().iter().all(|&v| v == 0.0));
        // Angles out of [0, 360) are the same directions.
        let ramp: Vec<u8> = (0..32 * 32).map(|i| ((i % 32) * 7) as u8).collect();
        let ramp = SiftImage::new(&GrayImage::new(32, 32, ramp).unwrap());
        let at = |angle: f32| {
            describe(
                &ramp,
                &Keypoint {
                    x: 16.0,
                    y: 16.0,
                    size: 4.0,
                    angle,
                },
            )
            .unwrap()
        };
        let base = at(30.0);
        for a in [390.0, -330.0, 30.0 + 360.0 * 1000.0] {
            let d = at(a);
            let diff = base
                .iter()
                .zip(&d)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f32::max);
            assert!(diff < 0.5, "{a}: {diff}");
        }
        for a in [1e30, -1e30, f32::MAX, -1e-40] {
            at(a);
        }
        assert_eq!(orientation(&img, -1e9, 1e9, 1e5).unwrap(), None);
        // Found by `cargo fuzz run stages`: a position near f32::MAX overflowed the pixel
        // index (a panic with overflow checks).
        assert_eq!(orientation(&img, f32::MAX, -f32::MAX, 4.0).unwrap(), None);
        let huge = Keypoint {
            x: f32::MAX,
            y: -f32::MAX,
            size: 4.0,
            angle: 0.0,
        };
        assert!(describe(&img, &huge).unwrap().iter().all(|&v| v == 0.0));
    }

    #[test]
    fn a_ramp_points_along_its_gradient() {
        // Brighter to the right: gradient angle 0°; brighter upwards: 90°.
        let right: Vec<u8> = (0..64 * 64).map(|i| ((i % 64) * 3) as u8).collect();
        let up: Vec<u8> = (0..64 * 64).map(|i| (255 - (i / 64) * 3) as u8).collect();
        for (data, want) in [(right, 0.0f32), (up, 90.0)] {
            let img = SiftImage::new(&GrayImage::new(64, 64, data).unwrap());
            let a = orientation(&img, 32.0, 32.0, 6.0).unwrap().unwrap();
            let diff = (a - want).rem_euclid(360.0);
            assert!(diff.min(360.0 - diff) < 1.0, "{a} against {want}");
            let d = describe(
                &img,
                &Keypoint {
                    x: 32.0,
                    y: 32.0,
                    size: 6.0,
                    angle: a,
                },
            )
            .unwrap();
            let norm = d.iter().map(|v| v * v).sum::<f32>().sqrt();
            assert!((norm - NORM).abs() < 0.1, "{norm}");
            // Relative to its own orientation every cell sees bin 0 (or its wrap-around, 7).
            for cell in d.chunks(BINS) {
                let top = cell.iter().cloned().fold(0.0f32, f32::max);
                assert!(cell[0] == top || cell[7] == top, "{cell:?}");
            }
        }
    }
}
