//! Shi–Tomasi corners with the semantics of OpenCV's `goodFeaturesToTrack` (minimum-eigenvalue
//! detector, `useHarrisDetector = false`), in exact integer arithmetic.
//!
//! Twin of `shaders/shi_tomasi.wgsl`; the passes below are its entry points, in order:
//! 1. [`gradients`]: 3x3 Sobel (`BORDER_REFLECT_101`) and the products `Ix², Ix·Iy, Iy²`;
//! 2. [`box_vertical`]: un-normalised vertical box sum of `block_size` rows (reflect-101);
//! 3. [`box_horizontal_score`]: horizontal box sum, then the score `A + C - isqrt((A - C)² + 4B²)`,
//!    twice the minimum eigenvalue of the structure tensor `[[A, B], [B, C]]` rounded up to an
//!    integer, and the maximum score over the region of interest and the mask;
//! 4. [`select_candidates`]: candidates whose score exceeds `quality · max` and is not smaller than any of
//!    its 8 neighbours (OpenCV's threshold + 3x3 dilation test), away from the image border.
//!
//! The passes run band by band (rows `band_y0..band_y1`, see [`ShiTomasiParams`]): the GPU so
//! that a band's buffers fit one storage binding, the CPU reference ([`candidates_in_bands`]) so
//! that its buffers hold 32 rows, not the image. The CPU detector itself ([`candidates`]) fuses
//! the four passes into one sweep down the image (`shi_tomasi/rows.rs`), tested equal to the
//! bands. The host then orders the candidates strongest first and applies the greedy
//! `min_distance` rule ([`order_and_space`]); both backends share that step.
//!
//! Why integers: OpenCV computes the eigenvalue in `f32` with a `sqrt`, which a GPU may round
//! differently. Here the gradients and window sums are exact integers, `isqrt` is the exact floor
//! of the square root, and the quality threshold is a 64-bit integer comparison, so the corner
//! list does not depend on the device. The score differs from OpenCV's eigenvalue only by the
//! constant factor `2 / scale²` (scale = `1 / (4 · block_size · 255)`) and the rounding of the
//! square root, which only reorders near-ties.
#![expect(
    clippy::needless_range_loop,
    reason = "keeps the code easily comparable to shaders/shi_tomasi.wgsl"
)]

use crate::image::reflect101;
use crate::KernelError;

mod rows;
pub use rows::{f64_score_exact, score_f64};

/// Fixed-point scale of [`ShiTomasiParams::quality_fp`]: quality level · 2^24.
pub const QUALITY_SHIFT: u32 = 24;
/// Largest supported `block_size`: keeps `A + C < 2^31` for every window.
pub const MAX_BLOCK_SIZE: u32 = 31;

/// Per-dispatch parameters. Kept in sync with `ShiTomasiParams` in `shaders/shi_tomasi.wgsl`
/// (the naga layout test checks size and offsets).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct ShiTomasiParams {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Side of the square window summing the gradient products (OpenCV's `blockSize`), 1..=31.
    pub block_size: u32,
    /// Quality level in fixed point, `round(quality · 2^24)`.
    pub quality_fp: u32,
    /// Region of interest, inclusive left column.
    pub roi_x0: u32,
    /// Region of interest, inclusive top row.
    pub roi_y0: u32,
    /// Region of interest, exclusive right column.
    pub roi_x1: u32,
    /// Region of interest, exclusive bottom row.
    pub roi_y1: u32,
    /// 1 when the mask buffer is used (non-zero bytes are allowed), 0 to ignore it.
    pub use_mask: u32,
    /// Capacity of the candidate buffer.
    pub max_candidates: u32,
    /// First row of the band this dispatch works on (both backends split the image into bands
    /// of rows: the GPU so that a band's buffers fit one storage binding, the CPU so that they
    /// stay small, see [`candidates_in_bands`]).
    pub band_y0: u32,
    /// End row of the band, exclusive.
    pub band_y1: u32,
    /// First row held in the band's gradient buffer.
    pub cov_y0: u32,
    /// End row held in the band's gradient buffer, exclusive.
    pub cov_y1: u32,
    /// First row held in the score buffer (the GPU keeps the whole score map: 0; the CPU one
    /// band and the rows beside it).
    pub scores_y0: u32,
    /// Padding to a 16-byte multiple.
    pub _pad: u32,
}

impl ShiTomasiParams {
    /// Checks the ranges the integer arithmetic is proven for.
    pub fn validate(&self) -> Result<(), KernelError> {
        crate::image::check_size(self.width, self.height)?;
        if self.block_size == 0 || self.block_size > MAX_BLOCK_SIZE {
            return Err(KernelError::OutOfRange {
                name: "block_size",
                value: i64::from(self.block_size),
                range: "1..=31",
            });
        }
        if self.quality_fp == 0 || self.quality_fp > (1 << QUALITY_SHIFT) {
            return Err(KernelError::OutOfRange {
                name: "quality_fp",
                value: i64::from(self.quality_fp),
                range: "1..=2^24 (quality level in (0, 1])",
            });
        }
        let rows = |name: &'static str, a: u32, b: u32| {
            if a > b || b > self.height {
                return Err(KernelError::OutOfRange {
                    name,
                    value: i64::from(if a > b { a } else { b }),
                    range: "rows y0 <= y1 <= height",
                });
            }
            Ok(())
        };
        rows("band_y0..band_y1", self.band_y0, self.band_y1)?;
        rows("cov_y0..cov_y1", self.cov_y0, self.cov_y1)?;
        rows("scores_y0..band_y0", self.scores_y0, self.band_y0)?;
        Ok(())
    }

    /// Number of pixels.
    pub fn len(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// True for an empty image (never valid).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The rows `(first, end)` that the vertical windows of output rows `y0..y1` read, reflection at
/// the image border included: the gradient rows a band needs. Exact, not a bound.
pub fn cov_window(height: u32, block_size: u32, y0: u32, y1: u32) -> (u32, u32) {
    let (h, bs) = (height as i32, block_size as i32);
    let anchor = bs / 2;
    let (mut lo, mut hi) = (i32::MAX, i32::MIN);
    for y in y0 as i32..y1 as i32 {
        for k in 0..bs {
            let yy = reflect101(y - anchor + k, h);
            lo = lo.min(yy);
            hi = hi.max(yy);
        }
    }
    if lo > hi {
        return (y0, y0);
    }
    (lo as u32, hi as u32 + 1)
}

/// A candidate corner: its score and its pixel index `y * width + x`. Same layout as the
/// shader's `vec2<u32>`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Candidate {
    /// Integer score, see the module docs.
    pub score: u32,
    /// Pixel index `y * width + x`.
    pub index: u32,
}

/// Exact `floor(sqrt(d))` for `d < 2^62`, written as the shader computes it: the root is built
/// bit by bit, keeping a bit when its square still fits. Reference for [`isqrt`].
pub fn isqrt_bitwise(d: u64) -> u32 {
    let mut r: u32 = 0;
    let mut i: i32 = 31;
    while i >= 0 {
        let c = r | (1u32 << i as u32);
        if (c as u64) * (c as u64) <= d {
            r = c;
        }
        i -= 1;
    }
    r
}

/// Exact `floor(sqrt(d))` for `d < 2^62`: an `f64` estimate corrected to the exact integer root.
/// Equal to [`isqrt_bitwise`] (tested), and much faster on a CPU.
///
/// One correction step each way suffices: `d` rounds to `f64` with relative error `2^-53`, so the
/// estimate is within `2^31 · 2^-53 < 1e-6` of the true root and its floor is off by at most one.
#[inline]
pub fn isqrt(d: u64) -> u32 {
    // d < 2^62 converts through i64, which is cheaper than u64 -> f64 on x86.
    let mut r = ((d as i64) as f64).sqrt() as u64;
    if r * r > d {
        r -= 1;
    }
    if (r + 1) * (r + 1) <= d {
        r += 1;
    }
    r as u32
}

/// The integer score of the structure tensor `[[a, b], [b, c]]`: `a + c - isqrt((a - c)² + 4b²)`.
/// `a, c >= 0` and `a + c < 2^31`; `b² <= a·c` holds for window sums, so the result is `>= 0`.
#[inline]
pub fn score(a: i32, b: i32, c: i32) -> u32 {
    let amc = (a as i64 - c as i64).unsigned_abs();
    let b2 = (2 * b as i64).unsigned_abs();
    let d = amc * amc + b2 * b2;
    let s = (a as i64 + c as i64) - isqrt(d) as i64;
    s.max(0) as u32
}

/// True when `score` passes the quality threshold: `score > quality · max`, in 64-bit integers.
#[inline]
pub fn above_threshold(score: u32, max: u32, quality_fp: u32) -> bool {
    ((score as u64) << QUALITY_SHIFT) > (max as u64) * (quality_fp as u64)
}

fn check_len(what: &'static str, expected: usize, got: usize) -> Result<(), KernelError> {
    if expected != got {
        return Err(KernelError::BadLength {
            what,
            expected,
            got,
        });
    }
    Ok(())
}

/// Pass 1: Sobel gradients (`BORDER_REFLECT_101`) and their products for the rows
/// `cov_y0..cov_y1`, `cov[(y - cov_y0) · width + x] = [Ix², Ix·Iy, Iy², 0]`.
pub fn gradients(p: &ShiTomasiParams, img: &[u8], cov: &mut [[i32; 4]]) -> Result<(), KernelError> {
    p.validate()?;
    check_len("image", p.len(), img.len())?;
    let (w, h) = (p.width as usize, p.height as usize);
    let (c0, c1) = (p.cov_y0 as usize, p.cov_y1 as usize);
    check_len("cov", (c1 - c0) * w, cov.len())?;
    for y in c0..c1 {
        // The shader's per-pixel reflect101, hoisted: rows once per row, columns only at x = 0 and
        // x = w - 1 (the interior needs none).
        let ym = reflect101(y as i32 - 1, h as i32) as usize;
        let yp = reflect101(y as i32 + 1, h as i32) as usize;
        let r0 = &img[ym * w..ym * w + w];
        let r1 = &img[y * w..y * w + w];
        let r2 = &img[yp * w..yp * w + w];
        let out = &mut cov[(y - c0) * w..(y - c0) * w + w];
        let at = |x: usize, xm: usize, xp: usize| {
            let g = |r: &[u8], i: usize| r[i] as i32;
            let dx =
                (g(r0, xp) - g(r0, xm)) + 2 * (g(r1, xp) - g(r1, xm)) + (g(r2, xp) - g(r2, xm));
            let dy = (g(r2, xm) - g(r0, xm)) + 2 * (g(r2, x) - g(r0, x)) + (g(r2, xp) - g(r0, xp));
            [dx * dx, dx * dy, dy * dy, 0]
        };
        for x in 1..w.saturating_sub(1) {
            out[x] = at(x, x - 1, x + 1);
        }
        for x in [0, w - 1] {
            let xm = reflect101(x as i32 - 1, w as i32) as usize;
            let xp = reflect101(x as i32 + 1, w as i32) as usize;
            out[x] = at(x, xm, xp);
        }
    }
    Ok(())
}

/// Pass 2: vertical box sum over rows `y - block_size/2 .. y - block_size/2 + block_size`
/// (OpenCV's anchor), reflect-101 at the border, for the band's rows `band_y0..band_y1`:
/// `vsum[(y - band_y0) · width + x]`, read from the gradient rows `cov_y0..cov_y1`, which must
/// hold every row the windows reach ([`cov_window`]).
pub fn box_vertical(
    p: &ShiTomasiParams,
    cov: &[[i32; 4]],
    vsum: &mut [[i32; 4]],
) -> Result<(), KernelError> {
    p.validate()?;
    let (w, h, bs) = (p.width as usize, p.height as i32, p.block_size as i32);
    check_len("cov", (p.cov_y1 - p.cov_y0) as usize * w, cov.len())?;
    check_len("vsum", (p.band_y1 - p.band_y0) as usize * w, vsum.len())?;
    let (lo, hi) = cov_window(p.height, p.block_size, p.band_y0, p.band_y1);
    if p.band_y0 < p.band_y1 && (lo < p.cov_y0 || hi > p.cov_y1) {
        return Err(KernelError::OutOfRange {
            name: "cov_y0..cov_y1",
            value: i64::from(if lo < p.cov_y0 { p.cov_y0 } else { p.cov_y1 }),
            range: "the rows the band's windows reach (cov_window)",
        });
    }
    let anchor = bs / 2;
    let c0 = p.cov_y0 as i32;
    let row = |y: i32| (reflect101(y, h) - c0) as usize * w;
    // The shader sums `block_size` rows per pixel; integer sums are exact in any order, so the CPU
    // slides the window instead: add the row entering it, subtract the row leaving it.
    let mut acc = vec![[0i32; 4]; w];
    let (y0, y1) = (p.band_y0 as i32, p.band_y1 as i32);
    for y in y0..y1 {
        if y == y0 {
            acc.fill([0; 4]);
            for k in 0..bs {
                let r = row(y - anchor + k);
                add_row(&mut acc, &cov[r..r + w], 1);
            }
        } else {
            let (enter, leave) = (row(y - anchor + bs - 1), row(y - 1 - anchor));
            add_row(&mut acc, &cov[enter..enter + w], 1);
            add_row(&mut acc, &cov[leave..leave + w], -1);
        }
        let out = (y - y0) as usize * w;
        vsum[out..out + w].copy_from_slice(&acc);
    }
    Ok(())
}

/// `acc += sign · row`, element-wise (the fourth lane is 0 and stays 0; adding it keeps the loop
/// one SIMD operation per element).
#[inline]
fn add_row(acc: &mut [[i32; 4]], row: &[[i32; 4]], sign: i32) {
    for (a, r) in acc.iter_mut().zip(row) {
        for k in 0..4 {
            a[k] += sign * r[k];
        }
    }
}

/// True when pixel (x, y) may hold a corner: inside the region of interest and the mask.
#[inline]
pub fn allowed(p: &ShiTomasiParams, mask: &[u8], x: u32, y: u32) -> bool {
    let in_roi = x >= p.roi_x0 && x < p.roi_x1 && y >= p.roi_y0 && y < p.roi_y1;
    in_roi && (p.use_mask == 0 || mask[(y * p.width + x) as usize] != 0)
}

/// Checks that `scores` holds the rows `scores_y0..end`.
fn check_score_rows(p: &ShiTomasiParams, end: u32, scores: &[u32]) -> Result<(), KernelError> {
    let need = (end - p.scores_y0) as usize * p.width as usize;
    if scores.len() < need {
        return Err(KernelError::BadLength {
            what: "scores",
            expected: need,
            got: scores.len(),
        });
    }
    Ok(())
}

/// The [`score`] of each window sum into `out`: a loop of independent integer square roots,
/// compiled also for AVX-512 and AVX2 (picked at run time; the same integers on every path).
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512dq+avx512vl+avx512bw+avx2+fma",
    "x86_64+avx2+fma"
))]
fn scores_row(sums: &[[i32; 4]], out: &mut [u32]) {
    for (o, s) in out.iter_mut().zip(sums) {
        *o = score_branchless(s[0], s[1], s[2]);
    }
}

/// [`score`] without branches (the root's corrections as 0/1 terms), for the vector unit;
/// equal to it (tested).
#[inline]
pub fn score_branchless(a: i32, b: i32, c: i32) -> u32 {
    let amc = (i64::from(a) - i64::from(c)).unsigned_abs();
    let b2 = (2 * i64::from(b)).unsigned_abs();
    let d = amc * amc + b2 * b2;
    // d < 2^62: through i64 to f64, the root as i64 (in range), then corrected exactly.
    let mut r = ((d as i64) as f64).sqrt() as i64 as u64;
    r -= u64::from(r * r > d);
    r += u64::from((r + 1) * (r + 1) <= d);
    (i64::from(a) + i64::from(c) - r as i64).max(0) as u32
}

/// Largest window [`box_horizontal_score`] sums directly, one shifted pass per column of the
/// window; wider ones slide (add the entering column, subtract the leaving one). The same
/// integers either way.
const DIRECT_BOX_MAX: i32 = 9;

/// The sum of `row[start..start + len]`, reflect-101 at the row's ends (three lanes; the
/// fourth is 0).
fn reflected_window(row: &[[i32; 4]], start: i32, len: i32) -> [i32; 4] {
    let w = row.len() as i32;
    (start..start + len).fold([0; 4], |s, k| {
        let c = row[reflect101(k, w) as usize];
        [s[0] + c[0], s[1] + c[1], s[2] + c[2], 0]
    })
}

/// Pass 3: horizontal box sum of the band's `vsum`, the score per pixel, written to
/// `scores[(y - scores_y0) · width + x]` for the band's rows, and the maximum score over the
/// band's allowed pixels (returned; the shader keeps it in an atomic).
pub fn box_horizontal_score(
    p: &ShiTomasiParams,
    vsum: &[[i32; 4]],
    mask: &[u8],
    scores: &mut [u32],
) -> Result<u32, KernelError> {
    p.validate()?;
    let (w, bs) = (p.width as i32, p.block_size as i32);
    check_len(
        "vsum",
        (p.band_y1 - p.band_y0) as usize * w as usize,
        vsum.len(),
    )?;
    check_score_rows(p, p.band_y1, scores)?;
    if p.use_mask != 0 {
        check_len("mask", p.len(), mask.len())?;
    }
    let anchor = bs / 2;
    let mut max = 0u32;
    let mut sums = vec![[0i32; 4]; w as usize];
    for y in p.band_y0..p.band_y1 {
        let b = (y - p.band_y0) as usize * w as usize;
        let row = &vsum[b..b + w as usize];
        // The window sums along the row; the scores follow in a second loop whose iterations
        // are independent, so the square roots overlap.
        if bs <= DIRECT_BOX_MAX && w >= bs {
            // A small window: the pixels whose window lies inside the row sum `bs` shifted
            // copies of it, one pass each (independent iterations the vector unit runs), and
            // the few at the ends reflect.
            let inner = anchor as usize..(w - bs + anchor + 1) as usize;
            let n = inner.len();
            let first = &row[..n];
            if bs == 1 {
                sums[inner.clone()].copy_from_slice(first);
            } else {
                // The first two columns in one pass (a copy, then an add, would call memcpy);
                // all four lanes, one SIMD add (the fourth is 0 in both).
                for ((s, a), b) in sums[inner.clone()].iter_mut().zip(first).zip(&row[1..]) {
                    *s = [0, 1, 2, 3].map(|l| a[l] + b[l]);
                }
            }
            for k in 2..bs as usize {
                add_row(&mut sums[inner.clone()], &row[k..k + n], 1);
            }
            for x in (0..anchor).chain(w - bs + anchor + 1..w) {
                sums[x as usize] = reflected_window(row, x - anchor, bs);
            }
        } else {
            // Sliding, as in box_vertical: add the column entering the window, subtract the
            // one leaving it.
            let mut s = reflected_window(row, -anchor, bs);
            sums[0] = s;
            for x in 1..w {
                let (enter, leave) = (x - anchor + bs - 1, x - 1 - anchor);
                // Reflection only where the window crosses the row's ends.
                let (enter, leave) = if leave >= 0 && enter < w {
                    (enter as usize, leave as usize)
                } else {
                    (reflect101(enter, w) as usize, reflect101(leave, w) as usize)
                };
                let (e, l) = (row[enter], row[leave]);
                s = [
                    s[0] + e[0] - l[0],
                    s[1] + e[1] - l[1],
                    s[2] + e[2] - l[2],
                    0,
                ];
                sums[x as usize] = s;
            }
        }
        let o = (y - p.scores_y0) as usize * w as usize;
        let out = &mut scores[o..o + w as usize];
        scores_row(&sums, out);
        // The maximum over the row's allowed pixels: the ROI's columns of an ROI row, those
        // the mask allows among them (`allowed`, by ranges: without a mask a reduction the
        // vector unit does).
        if y >= p.roi_y0 && y < p.roi_y1 {
            let (x0, x1) = (p.roi_x0 as usize, (p.roi_x1 as usize).min(out.len()));
            if x0 < x1 {
                let part = &out[x0..x1];
                let m = if p.use_mask == 0 {
                    part.iter().copied().max().unwrap_or(0)
                } else {
                    let mrow = &mask[y as usize * w as usize + x0..y as usize * w as usize + x1];
                    part.iter()
                        .zip(mrow)
                        .map(|(&v, &k)| if k != 0 { v } else { 0 })
                        .max()
                        .unwrap_or(0)
                };
                max = max.max(m);
            }
        }
    }
    Ok(max)
}

/// Side of a tile of [`scores_tiled`]: the shader's `scores_tiled` workgroup is `TILE` x `TILE`.
pub const TILE: u32 = 16;
/// Largest `block_size` that [`scores_tiled`] takes: the shader keeps a tile's halo of
/// `(TILE + block_size - 1)²` gradient products in workgroup memory (11.5 KiB at this size).
pub const TILED_MAX_BLOCK: u32 = 9;
const HALO: usize = (TILE + TILED_MAX_BLOCK - 1) as usize;

/// 3x3 Sobel at pixel `(x, y)` of a `w` x `h` image (`BORDER_REFLECT_101`): `Ix², Ix·Iy, Iy²`,
/// as the shader's `gradient_products`.
fn gradient_products(img: &[u8], x: i32, y: i32, w: i32, h: i32) -> [i32; 3] {
    let px = |x: i32, y: i32| i32::from(img[y as usize * w as usize + x as usize]);
    let (ym, yp) = (reflect101(y - 1, h), reflect101(y + 1, h));
    let (xm, xp) = (reflect101(x - 1, w), reflect101(x + 1, w));
    let dx = (px(xp, ym) - px(xm, ym)) + 2 * (px(xp, y) - px(xm, y)) + (px(xp, yp) - px(xm, yp));
    let dy = (px(xm, yp) - px(xm, ym)) + 2 * (px(x, yp) - px(x, ym)) + (px(xp, yp) - px(xp, ym));
    [dx * dx, dx * dy, dy * dy]
}

/// Passes 1–3 fused, tile by tile, as the shader's `scores_tiled`: for each tile of
/// [`TILE`] x [`TILE`] pixels of the band's rows, the gradient products of the pixels its
/// windows read (the tile and `block_size - 1` more rows and columns, each axis reflected as
/// the passes reflect), their vertical sums, then each pixel's horizontal sum and score.
/// Writes the band's scores and returns their maximum over the allowed pixels: the same
/// integers as [`gradients`], [`box_vertical`] and [`box_horizontal_score`] (tested), since
/// every window reads the same reflected pixels and integer sums do not depend on the order.
/// `block_size` at most [`TILED_MAX_BLOCK`].
pub fn scores_tiled(
    p: &ShiTomasiParams,
    img: &[u8],
    mask: &[u8],
    scores: &mut [u32],
) -> Result<u32, KernelError> {
    p.validate()?;
    if p.block_size > TILED_MAX_BLOCK {
        return Err(KernelError::OutOfRange {
            name: "block_size",
            value: i64::from(p.block_size),
            range: "1..=9 (the tiled scores)",
        });
    }
    check_len("image", p.len(), img.len())?;
    check_score_rows(p, p.band_y1, scores)?;
    if p.use_mask != 0 {
        check_len("mask", p.len(), mask.len())?;
    }
    let (w, h) = (p.width as i32, p.height as i32);
    let bs = p.block_size as usize;
    let anchor = (bs / 2) as i32;
    let tile = TILE as usize;
    let span = tile + bs - 1;
    // The workgroup's memory: the halo's products, then its columns' vertical sums.
    let mut halo = [[0i32; 3]; HALO * HALO];
    let mut col = [[0i32; 3]; HALO * TILE as usize];
    let mut max = 0u32;
    for ty in 0..(p.band_y1 - p.band_y0).div_ceil(TILE) {
        for tx in 0..p.width.div_ceil(TILE) {
            let x0 = (tx * TILE) as i32;
            let y0 = (p.band_y0 + ty * TILE) as i32;
            // 1. Halo (hx, hy) is pixel (x0 - anchor + hx, y0 - anchor + hy), reflected.
            for i in 0..span * span {
                let (hx, hy) = (i % span, i / span);
                let x = reflect101(x0 - anchor + hx as i32, w);
                let y = reflect101(y0 - anchor + hy as i32, h);
                halo[hy * HALO + hx] = gradient_products(img, x, y, w, h);
            }
            // 2. Vertical sums: halo column hx, tile row r sums halo rows r..r + bs.
            for i in 0..span * tile {
                let (hx, r) = (i % span, i / span);
                let mut s = [0i32; 3];
                for k in 0..bs {
                    let c = halo[(r + k) * HALO + hx];
                    s = [s[0] + c[0], s[1] + c[1], s[2] + c[2]];
                }
                col[r * HALO + hx] = s;
            }
            // 3. Each pixel's horizontal sum and score.
            for ly in 0..tile {
                for lx in 0..tile {
                    let (x, y) = (x0 as u32 + lx as u32, y0 as u32 + ly as u32);
                    if x >= p.width || y >= p.band_y1 {
                        continue;
                    }
                    let mut s = [0i32; 3];
                    for k in 0..bs {
                        let c = col[ly * HALO + lx + k];
                        s = [s[0] + c[0], s[1] + c[1], s[2] + c[2]];
                    }
                    let v = score(s[0], s[1], s[2]);
                    scores[(y - p.scores_y0) as usize * w as usize + x as usize] = v;
                    if allowed(p, mask, x, y) {
                        max = max.max(v);
                    }
                }
            }
        }
    }
    Ok(max)
}

/// Pass 4: appends to `out` every allowed pixel of the band's rows, at least one pixel away from
/// the image border, whose score passes the quality threshold of `max` and is not below any of
/// its 8 neighbours. `scores` holds rows from `scores_y0` and must reach one row beyond the band
/// (or the image's last row). The CPU visits pixels in index order; the shader appends in any
/// order, which [`order_and_space`] makes irrelevant.
pub fn select_candidates(
    p: &ShiTomasiParams,
    scores: &[u32],
    mask: &[u8],
    max: u32,
    out: &mut Vec<Candidate>,
) -> Result<(), KernelError> {
    p.validate()?;
    let y0 = p.band_y0.max(1);
    let y1 = p.band_y1.min(p.height.saturating_sub(1));
    if y0 >= y1 {
        return Ok(());
    }
    if p.scores_y0 > y0 - 1 {
        return Err(KernelError::OutOfRange {
            name: "scores_y0",
            value: i64::from(p.scores_y0),
            range: "0..=band_y0 - 1 (the row above the band)",
        });
    }
    check_score_rows(p, y1 + 1, scores)?;
    if p.use_mask != 0 {
        check_len("mask", p.len(), mask.len())?;
    }
    let w = p.width as usize;
    // `score << 24 > max · quality_fp` holds exactly when `score > (max · quality_fp) >> 24`
    // (score is an integer), so the CPU compares with a precomputed threshold; the shader does
    // the 64-bit comparison itself.
    let threshold = ((max as u64 * p.quality_fp as u64) >> QUALITY_SHIFT) as u32;
    // "Not below any of its 8 neighbours" is "at least the largest of its 3x3 block": the
    // largest of three along each row first (a loop the compiler vectorises), then of three
    // such rows. The same test as the shader's eight comparisons.
    let row_max = |r: usize, out: &mut Vec<u32>| {
        let s = &scores[r * w..(r + 1) * w];
        out.clear();
        out.push(0);
        out.extend(s.windows(3).map(|t| t[0].max(t[1]).max(t[2])));
    };
    let (mut up, mut mid, mut down) = (Vec::new(), Vec::new(), Vec::new());
    let r0 = (y0 - 1 - p.scores_y0) as usize;
    row_max(r0, &mut mid);
    row_max(r0 + 1, &mut down);
    for y in y0..y1 {
        let r = (y - p.scores_y0) as usize;
        std::mem::swap(&mut up, &mut mid);
        std::mem::swap(&mut mid, &mut down);
        row_max(r + 1, &mut down);
        let row = r * w;
        for x in 1..p.width.saturating_sub(1) {
            let (i, k) = (row + x as usize, x as usize);
            let v = scores[i];
            if v <= threshold || v < up[k].max(mid[k]).max(down[k]) || !allowed(p, mask, x, y) {
                continue;
            }
            out.push(Candidate {
                score: v,
                index: y * p.width + x,
            });
        }
    }
    Ok(())
}

/// A detected corner, in pixels of the image it was detected in.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Corner {
    /// Column.
    pub x: u32,
    /// Row.
    pub y: u32,
    /// Integer score (see the module docs); equal on every backend.
    pub score: u32,
}

/// Orders candidates strongest first (ties: higher pixel index first, as OpenCV's comparator on
/// addresses), then keeps each one that is at least `min_distance` (Euclidean, pixels) from every
/// corner kept before it, until `max_corners` are kept (`0` = no limit). A `min_distance < 1`
/// keeps every candidate. Same rule as OpenCV's `goodFeaturesToTrack`.
///
/// Memory: the returned list, 4 bytes per kept corner and 4 bytes per grid cell; cells are at
/// least 2 x 2 pixels, so the grid takes at most 1 byte per pixel.
pub fn order_and_space(
    width: u32,
    height: u32,
    candidates: &mut [Candidate],
    min_distance: f64,
    max_corners: usize,
) -> Vec<Corner> {
    candidates.sort_unstable_by(|a, b| b.score.cmp(&a.score).then(b.index.cmp(&a.index)));
    let limit = if max_corners == 0 {
        usize::MAX
    } else {
        max_corners
    };
    let mut corners = Vec::with_capacity(candidates.len().min(limit));
    let at = |c: &Candidate| Corner {
        x: c.index % width,
        y: c.index / width,
        score: c.score,
    };
    // NaN counts as "below 1", like OpenCV's `minDistance >= 1` test failing.
    if min_distance.is_nan() || min_distance < 1.0 {
        corners.extend(candidates.iter().take(limit).map(at));
        return corners;
    }
    // Grid of square cells: a kept corner closer than min_distance differs from the new one by
    // at most ceil(min_distance) - 1 <= cell pixels per axis, so it lies in the same or a
    // neighbouring cell. OpenCV's cell is round(min_distance); any larger cell finds the same
    // corners, and at least 2 bounds the grid by a quarter of the pixels. Each cell holds a list
    // of kept corners linked through `next` (indices into `corners`; NONE ends a list).
    const NONE: u32 = u32::MAX;
    let cell = (min_distance.round() as u32).max(2);
    let gw = width.div_ceil(cell) as usize;
    let gh = height.div_ceil(cell) as usize;
    let mut head = vec![NONE; gw * gh];
    let mut next: Vec<u32> = Vec::with_capacity(corners.capacity());
    let md2 = min_distance * min_distance;
    for c in candidates.iter() {
        if corners.len() >= limit {
            break;
        }
        let k = at(c);
        let (cx, cy) = ((k.x / cell) as usize, (k.y / cell) as usize);
        let mut good = true;
        'search: for yy in cy.saturating_sub(1)..(cy + 2).min(gh) {
            for xx in cx.saturating_sub(1)..(cx + 2).min(gw) {
                let mut j = head[yy * gw + xx];
                while j != NONE {
                    let m: &Corner = &corners[j as usize];
                    let (dx, dy) = (
                        i64::from(k.x) - i64::from(m.x),
                        i64::from(k.y) - i64::from(m.y),
                    );
                    if ((dx * dx + dy * dy) as f64) < md2 {
                        good = false;
                        break 'search;
                    }
                    j = next[j as usize];
                }
            }
        }
        if good {
            let slot = &mut head[cy * gw + cx];
            next.push(*slot);
            *slot = corners.len() as u32;
            corners.push(k);
        }
    }
    corners
}

/// Rows per band of the CPU detector: its gradient, window-sum and score buffers hold one band
/// (plus the rows its windows reach), not the image.
pub const CPU_BAND_ROWS: u32 = 32;

/// Reusable buffers of the CPU detector, so that a stream of frames allocates once. They hold
/// a few rows (the row sweep) or one band of rows (the bands); only the candidate list grows
/// with the image.
#[derive(Default, Debug)]
pub struct ShiTomasiScratch {
    cov: Vec<[i32; 4]>,
    vsum: Vec<[i32; 4]>,
    scores: Vec<u32>,
    candidates: Vec<Candidate>,
    rows: rows::RowBuffers,
}

impl ShiTomasiScratch {
    /// The candidates of the last run, in index order.
    pub fn candidates(&self) -> &[Candidate] {
        &self.candidates
    }

    /// The candidates of the last run, for ordering in place ([`order_and_space`]).
    pub fn candidates_mut(&mut self) -> &mut [Candidate] {
        &mut self.candidates
    }
}

/// Runs the four passes and returns the maximum score; the candidates (in index order) are in
/// `scratch`. `mask` may be empty when `p.use_mask == 0`. The passes run fused, row by row
/// (`rows.rs`: one sweep down the image in a few rows of buffers); the result is that of the
/// pass-by-pass [`candidates_in_bands`], which reads like the shader (tested equal over every
/// block size, shape, region of interest and mask).
pub fn candidates(
    p: &ShiTomasiParams,
    img: &[u8],
    mask: &[u8],
    scratch: &mut ShiTomasiScratch,
) -> Result<u32, KernelError> {
    rows::candidates_rows(p, img, mask, scratch)
}

/// [`candidates`] with bands of `band_rows` rows (at least 1); the result does not depend on it.
///
/// Each band computes its gradients, window sums and scores for its rows and one row on either
/// side (the 3x3 maximum test reads them), then selects its candidates against the maximum found
/// so far. That maximum is at most the image's, so the band keeps a superset of its final
/// candidates; once every band is done the candidates below the final threshold are dropped.
/// Memory beyond the image: `band_rows + 2 + block_size` rows of 36 bytes per pixel, and 8 bytes
/// per candidate kept along the way (at most 8 bytes per pixel, reached only by an image whose
/// every pixel is a plateau maximum).
pub fn candidates_in_bands(
    p: &ShiTomasiParams,
    img: &[u8],
    mask: &[u8],
    scratch: &mut ShiTomasiScratch,
    band_rows: u32,
) -> Result<u32, KernelError> {
    p.validate()?;
    check_len("image", p.len(), img.len())?;
    if p.use_mask != 0 {
        check_len("mask", p.len(), mask.len())?;
    }
    let (w, h) = (p.width as usize, p.height);
    let band_rows = band_rows.max(1);
    scratch.candidates.clear();
    let mut max = 0u32;
    let mut y0 = 0u32;
    while y0 < h {
        let y1 = y0.saturating_add(band_rows).min(h);
        // Scores for the band and the rows just outside it.
        let (s0, s1) = (y0.saturating_sub(1), (y1 + 1).min(h));
        let (c0, c1) = cov_window(h, p.block_size, s0, s1);
        let sp = ShiTomasiParams {
            band_y0: s0,
            band_y1: s1,
            cov_y0: c0,
            cov_y1: c1,
            scores_y0: s0,
            ..*p
        };
        resize(&mut scratch.cov, (c1 - c0) as usize * w, [0; 4]);
        resize(&mut scratch.vsum, (s1 - s0) as usize * w, [0; 4]);
        resize(&mut scratch.scores, (s1 - s0) as usize * w, 0);
        gradients(&sp, img, &mut scratch.cov)?;
        box_vertical(&sp, &scratch.cov, &mut scratch.vsum)?;
        max = max.max(box_horizontal_score(
            &sp,
            &scratch.vsum,
            mask,
            &mut scratch.scores,
        )?);
        // Room for every pixel of the band, growing by at most what the rest of the image could
        // still add: the list never holds more than one slot per pixel.
        let c = &mut scratch.candidates;
        let band_px = (y1 - y0) as usize * w;
        if c.capacity() - c.len() < band_px {
            let rest = (h - y0) as usize * w;
            c.reserve_exact(c.len().max(band_px).min(rest));
        }
        let selp = ShiTomasiParams {
            band_y0: y0,
            band_y1: y1,
            ..sp
        };
        select_candidates(&selp, &scratch.scores, mask, max, c)?;
        y0 = y1;
    }
    scratch
        .candidates
        .retain(|c| above_threshold(c.score, max, p.quality_fp));
    // The shader drops candidates past the capacity in arrival order; both refuse instead.
    if scratch.candidates.len() > p.max_candidates as usize {
        return Err(KernelError::OutOfRange {
            name: "candidates",
            value: scratch.candidates.len() as i64,
            range: "0..=max_candidates",
        });
    }
    Ok(max)
}

/// The whole-image buffers of passes 1 to 3, as the GPU holds them for an image of one band.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ScoreMap {
    /// Gradient products per pixel, row-major.
    pub cov: Vec<[i32; 4]>,
    /// Vertical window sums per pixel.
    pub vsum: Vec<[i32; 4]>,
    /// Score per pixel.
    pub scores: Vec<u32>,
    /// Maximum score over the allowed pixels.
    pub max: u32,
}

/// Passes 1 to 3 on the whole image as one band: every intermediate buffer, for checks and
/// tools (detection itself, [`candidates`], keeps one band at a time). `p`'s band rows are
/// ignored.
pub fn score_map(p: &ShiTomasiParams, img: &[u8], mask: &[u8]) -> Result<ScoreMap, KernelError> {
    let whole = ShiTomasiParams {
        band_y0: 0,
        band_y1: p.height,
        cov_y0: 0,
        cov_y1: p.height,
        scores_y0: 0,
        ..*p
    };
    whole.validate()?;
    let mut m = ScoreMap {
        cov: vec![[0; 4]; whole.len()],
        vsum: vec![[0; 4]; whole.len()],
        scores: vec![0; whole.len()],
        max: 0,
    };
    gradients(&whole, img, &mut m.cov)?;
    box_vertical(&whole, &m.cov, &mut m.vsum)?;
    m.max = box_horizontal_score(&whole, &m.vsum, mask, &mut m.scores)?;
    Ok(m)
}

/// Sets `v`'s length to `n` without growing its capacity beyond `n` when it must grow.
fn resize<T: Clone>(v: &mut Vec<T>, n: usize, fill: T) {
    if n > v.capacity() {
        v.reserve_exact(n - v.len());
    }
    v.resize(n, fill);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shader's per-pixel formulation, written as plainly as possible.
    fn naive(p: &ShiTomasiParams, img: &[u8]) -> (Vec<[i32; 4]>, Vec<[i32; 4]>, Vec<u32>) {
        let (w, h, bs) = (p.width as i32, p.height as i32, p.block_size as i32);
        let px = |x: i32, y: i32| img[(reflect101(y, h) * w + reflect101(x, w)) as usize] as i32;
        let mut cov = vec![[0; 4]; p.len()];
        for y in 0..h {
            for x in 0..w {
                let dx = px(x + 1, y - 1) - px(x - 1, y - 1)
                    + 2 * (px(x + 1, y) - px(x - 1, y))
                    + px(x + 1, y + 1)
                    - px(x - 1, y + 1);
                let dy = px(x - 1, y + 1) - px(x - 1, y - 1)
                    + 2 * (px(x, y + 1) - px(x, y - 1))
                    + px(x + 1, y + 1)
                    - px(x + 1, y - 1);
                cov[(y * w + x) as usize] = [dx * dx, dx * dy, dy * dy, 0];
            }
        }
        let mut vs = vec![[0; 4]; p.len()];
        let mut sc = vec![0; p.len()];
        for y in 0..h {
            for x in 0..w {
                let mut v = [0; 4];
                for k in 0..bs {
                    let c = cov[(reflect101(y - bs / 2 + k, h) * w + x) as usize];
                    v = [v[0] + c[0], v[1] + c[1], v[2] + c[2], 0];
                }
                vs[(y * w + x) as usize] = v;
            }
        }
        for y in 0..h {
            for x in 0..w {
                let mut t = [0; 3];
                for k in 0..bs {
                    let c = vs[(y * w + reflect101(x - bs / 2 + k, w)) as usize];
                    t = [t[0] + c[0], t[1] + c[1], t[2] + c[2]];
                }
                sc[(y * w + x) as usize] = score(t[0], t[1], t[2]);
            }
        }
        (cov, vs, sc)
    }

    #[test]
    fn sliding_sums_equal_the_per_pixel_formulation() {
        let mut seed = 12345u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 33) as u32
        };
        for case in 0..200 {
            let (w, h) = (1 + next() % 40, 1 + next() % 30);
            let bs = if case % 10 == 0 { 31 } else { 1 + next() % 9 };
            let img: Vec<u8> = (0..w * h)
                .map(|_| {
                    if case % 3 == 0 {
                        (next() % 2 * 255) as u8
                    } else {
                        next() as u8
                    }
                })
                .collect();
            let p = ShiTomasiParams {
                block_size: bs,
                ..params(w, h, bs)
            };
            let (cov, vs, sc) = naive(&p, &img);
            // The passes on the whole image as one band (the GPU's layout).
            let m = score_map(&p, &img, &[]).unwrap();
            assert_eq!(m.cov, cov, "{w}x{h} bs {bs}");
            assert_eq!(m.vsum, vs, "{w}x{h} bs {bs}");
            assert_eq!(m.scores, sc, "{w}x{h} bs {bs}");
            assert_eq!(m.max, sc.iter().copied().max().unwrap_or(0));
            // One band of rows y0..y1 at a time, each with only the gradient rows its windows
            // reach, writing into a score buffer that starts at row s0.
            let y0 = next() % h;
            let y1 = y0 + 1 + next() % (h - y0);
            let s0 = next() % (y0 + 1);
            let (c0, c1) = cov_window(h, bs, y0, y1);
            let bp = ShiTomasiParams {
                band_y0: y0,
                band_y1: y1,
                cov_y0: c0,
                cov_y1: c1,
                scores_y0: s0,
                ..p
            };
            let (wu, n) = (w as usize, (y1 - y0) as usize * w as usize);
            let mut bc = vec![[0; 4]; (c1 - c0) as usize * wu];
            gradients(&bp, &img, &mut bc).unwrap();
            assert_eq!(bc[..], cov[c0 as usize * wu..c1 as usize * wu]);
            let mut bv = vec![[0; 4]; n];
            box_vertical(&bp, &bc, &mut bv).unwrap();
            assert_eq!(bv[..], vs[y0 as usize * wu..y1 as usize * wu]);
            let mut bs_ = vec![u32::MAX; (y1 - s0) as usize * wu];
            box_horizontal_score(&bp, &bv, &[], &mut bs_).unwrap();
            assert_eq!(
                bs_[(y0 - s0) as usize * wu..],
                sc[y0 as usize * wu..y1 as usize * wu]
            );
            // A gradient buffer that misses a row the windows reach is refused.
            if c1 - c0 > 1 {
                let short = ShiTomasiParams {
                    cov_y0: c0 + 1,
                    ..bp
                };
                assert!(box_vertical(&short, &bc[wu..], &mut bv).is_err());
            }
        }
    }

    #[test]
    fn the_tiled_scores_equal_the_passes() {
        let mut seed = 777u64;
        let mut next = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 33) as u32
        };
        // Shapes below, at and across the tile's side, 640x480 and one column or row; every
        // block size the tiles take; with and without a mask and a region of interest.
        let shapes = [
            (1, 1),
            (2, 3),
            (16, 16),
            (17, 15),
            (33, 47),
            (640, 480),
            (1, 40),
            (40, 1),
        ];
        for case in 0..120 {
            let (w, h) = match case % 3 {
                0 => shapes[case / 3 % shapes.len()],
                _ => (1 + next() % 70, 1 + next() % 50),
            };
            let bs = 1 + case as u32 % TILED_MAX_BLOCK;
            let img: Vec<u8> = (0..w * h)
                .map(|_| match case % 4 {
                    0 => (next() % 2 * 255) as u8,
                    1 => 255,
                    _ => next() as u8,
                })
                .collect();
            let mask: Vec<u8> = (0..w * h).map(|_| u8::from(next() % 3 != 0)).collect();
            let mut p = params(w, h, bs);
            if case % 5 == 1 {
                p.use_mask = 1;
                (p.roi_x0, p.roi_y0) = (next() % w, next() % h);
            }
            let m = score_map(&p, &img, &mask).unwrap();
            // The whole image as one band, then a band of rows into a buffer from row s0.
            let whole = ShiTomasiParams {
                band_y0: 0,
                band_y1: h,
                scores_y0: 0,
                ..p
            };
            let mut sc = vec![u32::MAX; (w * h) as usize];
            let max = scores_tiled(&whole, &img, &mask, &mut sc).unwrap();
            assert_eq!(sc, m.scores, "{w}x{h} bs {bs}");
            assert_eq!(max, m.max, "{w}x{h} bs {bs}");
            let y0 = next() % h;
            let y1 = y0 + 1 + next() % (h - y0);
            let s0 = next() % (y0 + 1);
            let band = ShiTomasiParams {
                band_y0: y0,
                band_y1: y1,
                scores_y0: s0,
                ..whole
            };
            let wu = w as usize;
            let mut bsc = vec![u32::MAX; (y1 - s0) as usize * wu];
            scores_tiled(&band, &img, &mask, &mut bsc).unwrap();
            assert_eq!(
                bsc[(y0 - s0) as usize * wu..],
                m.scores[y0 as usize * wu..y1 as usize * wu],
                "{w}x{h} bs {bs} rows {y0}..{y1}"
            );
            // Rows before the band are not written.
            assert!(bsc[..(y0 - s0) as usize * wu]
                .iter()
                .all(|&v| v == u32::MAX));
        }
        // Beyond the tiles' block sizes: refused, not computed with a halo too small.
        let p = params(20, 20, TILED_MAX_BLOCK + 1);
        let mut sc = vec![0; 400];
        assert!(scores_tiled(&p, &[0; 400], &[], &mut sc).is_err());
    }

    #[test]
    fn isqrt_exact_at_edges() {
        for d in [
            0u64,
            1,
            2,
            3,
            4,
            15,
            16,
            17,
            (1 << 62) - 1,
            (1 << 61) + 12345,
        ] {
            let r = isqrt(d) as u64;
            assert!(r * r <= d && (r + 1) * (r + 1) > d, "{d}");
            assert_eq!(isqrt(d), isqrt_bitwise(d), "{d}");
        }
    }

    #[test]
    fn isqrt_fast_equals_bitwise_reference_on_random_values() {
        let mut x = 7u64;
        for _ in 0..200_000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let d = x >> (2 + x % 40);
            assert_eq!(isqrt(d), isqrt_bitwise(d), "{d}");
        }
    }

    #[test]
    fn the_branchless_score_equals_the_score() {
        // Random window sums (b² <= a·c as for real windows, and beyond it), the extremes, and
        // tensors whose discriminant is a perfect square or one off it.
        let mut rng = crate::rng::SplitMix64(11);
        let mut next = || rng.next();
        let max = (1i32 << 30) - 1;
        let mut cases = vec![
            (0, 0, 0),
            (max, 0, max),
            (max, max, max),
            (max, -max, max),
            (0, 0, max),
        ];
        for _ in 0..200_000 {
            let a = (next() % (max as u64 + 1)) as i32 >> (next() % 31);
            let c = (next() % (max as u64 + 1)) as i32 >> (next() % 31);
            let bound = ((a as f64) * (c as f64)).sqrt() as i64;
            let b = (next() as i64 % (bound + 1)) as i32 * if next() % 2 == 0 { 1 } else { -1 };
            cases.push((a, b, c));
        }
        for k in 1..2000i32 {
            // (a − c)² + 4b² = (k²)² ± small: a − c = k², b = 0, 1.
            cases.push((k * k + 5, 0, 5));
            cases.push((k * k + 5, 1, 5));
        }
        for (a, b, c) in cases {
            assert_eq!(score_branchless(a, b, c), score(a, b, c), "{a} {b} {c}");
        }
        let sums: Vec<[i32; 4]> = (0..1000).map(|i| [i * 37, i - 500, i * 11, 0]).collect();
        let mut out = vec![0; 1000];
        scores_row(&sums, &mut out);
        for (o, s) in out.iter().zip(&sums) {
            assert_eq!(*o, score(s[0], s[1], s[2]));
        }
    }

    #[test]
    fn flat_image_has_no_corners() {
        let p = params(16, 12, 3);
        let img = vec![77u8; 16 * 12];
        let mut s = ShiTomasiScratch::default();
        let max = candidates(&p, &img, &[], &mut s).unwrap();
        assert_eq!(max, 0);
        assert!(s.candidates.is_empty());
    }

    /// Sets the pixels of columns `xs` and rows `ys` of a `w`-wide image to `v`.
    fn fill(img: &mut [u8], w: u32, xs: std::ops::Range<u32>, ys: std::ops::Range<u32>, v: u8) {
        for y in ys {
            for x in xs.clone() {
                img[(y * w + x) as usize] = v;
            }
        }
    }

    #[test]
    fn square_has_four_corners() {
        let (w, h) = (40u32, 40u32);
        let mut img = vec![0u8; (w * h) as usize];
        fill(&mut img, w, 10..30, 10..30, 200);
        let p = params(w, h, 3);
        let mut s = ShiTomasiScratch::default();
        candidates(&p, &img, &[], &mut s).unwrap();
        let corners = order_and_space(w, h, &mut s.candidates, 5.0, 4);
        assert_eq!(corners.len(), 4);
        for c in corners {
            let near = |v: u32| v.abs_diff(10) <= 1 || v.abs_diff(29) <= 1;
            assert!(near(c.x) && near(c.y), "{c:?}");
        }
    }

    #[test]
    fn min_distance_is_respected() {
        let mut cands: Vec<Candidate> = (0..100)
            .map(|i| Candidate {
                score: 1000 - i,
                index: i * 7,
            })
            .collect();
        let corners = order_and_space(50, 50, &mut cands, 6.5, 0);
        for (i, a) in corners.iter().enumerate() {
            for b in &corners[..i] {
                let d2 = (a.x as f64 - b.x as f64).powi(2) + (a.y as f64 - b.y as f64).powi(2);
                assert!(d2 >= 6.5 * 6.5);
            }
        }
        assert!(corners.len() > 5);
    }

    fn params(w: u32, h: u32, bs: u32) -> ShiTomasiParams {
        ShiTomasiParams {
            width: w,
            height: h,
            block_size: bs,
            quality_fp: (0.01 * (1u32 << QUALITY_SHIFT) as f64).round() as u32,
            roi_x0: 0,
            roi_y0: 0,
            roi_x1: w,
            roi_y1: h,
            use_mask: 0,
            max_candidates: w * h,
            band_y0: 0,
            band_y1: h,
            cov_y0: 0,
            cov_y1: h,
            scores_y0: 0,
            _pad: 0,
        }
    }

    /// Pass 4 as the shader writes it: each pixel compared with its eight neighbours. The
    /// reference of [`select_candidates`]'s 3x3 maximum.
    fn select_candidates_reference(
        p: &ShiTomasiParams,
        scores: &[u32],
        mask: &[u8],
        max: u32,
    ) -> Vec<Candidate> {
        let w = p.width as usize;
        let mut out = Vec::new();
        for y in p.band_y0.max(1)..p.band_y1.min(p.height - 1) {
            for x in 1..p.width - 1 {
                let i = (y - p.scores_y0) as usize * w + x as usize;
                let v = scores[i];
                if !above_threshold(v, max, p.quality_fp) || !allowed(p, mask, x, y) {
                    continue;
                }
                let mut is_max = true;
                for dy in [-1i64, 0, 1] {
                    for dx in [-1i64, 0, 1] {
                        let j = (i as i64 + dy * w as i64 + dx) as usize;
                        is_max &= scores[j] <= v;
                    }
                }
                if is_max {
                    out.push(Candidate {
                        score: v,
                        index: y * p.width + x,
                    });
                }
            }
        }
        out
    }

    #[test]
    fn the_3x3_maximum_selects_what_the_eight_comparisons_select() {
        // Scores from a handful of values (plateaus: equal neighbours everywhere), bands, a
        // region of interest and a mask; the whole candidate list equal.
        let mut rng = crate::rng::SplitMix64(21);
        let mut found = 0;
        for (w, h, levels) in [(3u32, 3u32, 2u64), (17, 11, 3), (40, 30, 5), (64, 20, 1000)] {
            let scores: Vec<u32> = (0..w * h).map(|_| (rng.next() % levels) as u32).collect();
            let mask: Vec<u8> = (0..w * h)
                .map(|_| u8::from(!rng.next().is_multiple_of(4)) * 255)
                .collect();
            let max = scores.iter().copied().max().unwrap_or(0);
            for (band, roi, use_mask) in [
                ((0, h), (0, 0, w, h), 0),
                ((1, h / 2 + 1), (1, 1, w - 1, h), 1),
                ((h / 3, h), (w / 3, 0, w, h - 1), 1),
            ] {
                let p = ShiTomasiParams {
                    band_y0: band.0,
                    band_y1: band.1,
                    roi_x0: roi.0,
                    roi_y0: roi.1,
                    roi_x1: roi.2,
                    roi_y1: roi.3,
                    use_mask,
                    ..params(w, h, 3)
                };
                let mut got = Vec::new();
                select_candidates(&p, &scores, &mask, max, &mut got).unwrap();
                let want = select_candidates_reference(&p, &scores, &mask, max);
                assert_eq!(got, want, "{w}x{h}, {levels} levels, band {band:?}");
                found += got.len();
            }
        }
        assert!(found > 100, "{found} candidates in all");
    }

    #[test]
    fn cov_window_is_the_rows_the_windows_read() {
        // Interior band: the band widened by the anchor above and block_size - 1 - anchor below.
        assert_eq!(cov_window(100, 5, 40, 60), (38, 62));
        assert_eq!(cov_window(100, 4, 40, 60), (38, 61));
        // At the borders reflection stays inside the image.
        assert_eq!(cov_window(100, 7, 0, 10), (0, 13));
        assert_eq!(cov_window(100, 7, 90, 100), (87, 100));
        // A window wider than the image reflects repeatedly: the whole image.
        assert_eq!(cov_window(3, 31, 0, 3), (0, 3));
        assert_eq!(cov_window(100, 1, 5, 5), (5, 5));
        // One row read: lo == hi.
        assert_eq!(cov_window(100, 1, 5, 6), (5, 6));
        assert_eq!(cov_window(1, 5, 0, 1), (0, 1));
    }

    use crate::rng::SplitMix64 as Rng;

    /// Pass 4 and the maximum of pass 3, as plainly as possible: every interior pixel inside the
    /// ROI and the mask whose score is above `quality · max` and not below its 8 neighbours.
    fn naive_select(p: &ShiTomasiParams, scores: &[u32], mask: &[u8]) -> (u32, Vec<Candidate>) {
        let (w, h) = (p.width as usize, p.height as usize);
        let ok = |x: usize, y: usize| {
            let roi = (p.roi_x0 as usize..p.roi_x1 as usize).contains(&x)
                && (p.roi_y0 as usize..p.roi_y1 as usize).contains(&y);
            roi && (p.use_mask == 0 || mask[y * w + x] > 0)
        };
        let mut max = 0;
        for y in 0..h {
            for x in 0..w {
                if ok(x, y) {
                    max = max.max(scores[y * w + x]);
                }
            }
        }
        let mut out = Vec::new();
        for y in 1..h.max(1) - 1 {
            for x in 1..w.max(1) - 1 {
                let v = scores[y * w + x];
                let passes = u128::from(v) * (1 << 24) > u128::from(max) * u128::from(p.quality_fp);
                let mut local_max = true;
                for yy in y - 1..=y + 1 {
                    for xx in x - 1..=x + 1 {
                        local_max &= scores[yy * w + xx] <= v;
                    }
                }
                if ok(x, y) && passes && local_max {
                    out.push(Candidate {
                        score: v,
                        index: (y * w + x) as u32,
                    });
                }
            }
        }
        (max, out)
    }

    #[test]
    fn select_candidates_equals_the_reference() {
        let mut rng = Rng(42);
        let mut found = 0;
        for case in 0..300 {
            let (w, h) = (1 + rng.below(20) as u32, 1 + rng.below(20) as u32);
            let levels = [2, 3, 5, 1000][case % 4];
            let halves: Vec<u32> = (0..w * h).map(|_| rng.below(levels) as u32).collect();
            let scores: Vec<u32> = halves.iter().map(|v| 2 * v).collect();
            let mask: Vec<u8> = (0..w * h).map(|_| (rng.below(3) != 0) as u8 * 7).collect();
            let x0 = rng.below(u64::from(w)) as u32;
            let y0 = rng.below(u64::from(h)) as u32;
            let mut p = ShiTomasiParams {
                roi_x0: x0,
                roi_y0: y0,
                roi_x1: x0 + 1 + rng.below(u64::from(w - x0)) as u32,
                roi_y1: y0 + 1 + rng.below(u64::from(h - y0)) as u32,
                use_mask: (case % 2) as u32,
                quality_fp: [1, 1 << 23, 1 << 24, 1 + rng.below(1 << 24) as u32][case % 4],
                ..params(w, h, 3)
            };
            if case % 5 == 0 {
                (p.roi_x0, p.roi_y0, p.roi_x1, p.roi_y1) = (0, 0, w, h);
            }
            let (max, want) = naive_select(&p, &scores, &mask);
            let mut got = Vec::new();
            select_candidates(&p, &scores, &mask, max, &mut got).unwrap();
            assert_eq!(got, want, "case {case} {p:?}");
            found += got.len();
            // The maximum as pass 3 computes it, from a vsum whose scores are `scores`:
            // block_size 1 and vsum = [v, 0, v] give score(v, 0, v) = 2v.
            let p1 = ShiTomasiParams { block_size: 1, ..p };
            let vsum: Vec<[i32; 4]> = halves.iter().map(|&v| [v as i32, 0, v as i32, 0]).collect();
            let mut sc = vec![0; p.len()];
            let got_max = box_horizontal_score(&p1, &vsum, &mask, &mut sc).unwrap();
            assert_eq!(sc, scores);
            assert_eq!(got_max, max, "case {case} {p:?}");
        }
        assert!(found > 300, "{found}");
    }

    #[test]
    fn candidates_equal_the_reference_on_images() {
        let mut rng = Rng(7);
        for case in 0..60 {
            let (w, h) = (3 + rng.below(30) as u32, 3 + rng.below(30) as u32);
            let bs = 1 + rng.below(7) as u32;
            let img: Vec<u8> = (0..w * h)
                .map(|_| {
                    if case % 2 == 0 {
                        rng.below(2) as u8 * 200
                    } else {
                        rng.next() as u8
                    }
                })
                .collect();
            let mask: Vec<u8> = (0..w * h).map(|_| (rng.below(4) != 0) as u8).collect();
            let p = ShiTomasiParams {
                use_mask: (case % 3 == 0) as u32,
                roi_x0: 1,
                roi_y1: h - 1,
                quality_fp: 1 + rng.below(1 << 22) as u32,
                ..params(w, h, bs)
            };
            let (_, _, sc) = naive(&p, &img);
            let (max, want) = naive_select(&p, &sc, &mask);
            let mut s = ShiTomasiScratch::default();
            assert_eq!(
                candidates(&p, &img, &mask, &mut s).unwrap(),
                max,
                "case {case}"
            );
            assert_eq!(s.candidates(), &want[..], "case {case}");
            // Any band height gives the same list (the running maximum only widens a band's
            // selection; the final threshold narrows it back).
            for rows in [1, 2, 3, 7, 1000] {
                let mut b = ShiTomasiScratch::default();
                let got = candidates_in_bands(&p, &img, &mask, &mut b, rows).unwrap();
                assert_eq!(got, max, "case {case} rows {rows}");
                assert_eq!(b.candidates(), &want[..], "case {case} rows {rows}");
            }
        }
    }

    #[test]
    fn bands_keep_candidates_when_the_maximum_comes_last() {
        // A faint corner on top and a strong one at the bottom: the top band selects against a
        // small running maximum, and the final threshold must then drop the faint corner.
        let (w, h) = (24u32, 40u32);
        let mut img = vec![0u8; (w * h) as usize];
        fill(&mut img, w, 4..10, 4..10, 3);
        fill(&mut img, w, 12..18, 28..34, 250);
        let p = ShiTomasiParams {
            quality_fp: 1 << 20,
            ..params(w, h, 3)
        };
        let (_, _, sc) = naive(&p, &img);
        let (max, want) = naive_select(&p, &sc, &[]);
        assert!(want.iter().all(|c| c.index / w >= 20), "{want:?}");
        assert!(!want.is_empty());
        let mut b = ShiTomasiScratch::default();
        assert_eq!(candidates_in_bands(&p, &img, &[], &mut b, 4).unwrap(), max);
        assert_eq!(b.candidates(), &want[..]);
    }

    #[test]
    fn candidate_capacity_is_enforced() {
        // A checkerboard of isolated peaks: 9 candidates on a 7x7 score map.
        let (w, h) = (7u32, 7u32);
        let scores: Vec<u32> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                (x % 2 == 1 && y % 2 == 1) as u32 * 10
            })
            .collect();
        let p = params(w, h, 3);
        let mut out = Vec::new();
        select_candidates(&p, &scores, &[], 10, &mut out).unwrap();
        assert_eq!(out.len(), 9);
        // The output is appended to.
        let mut more = vec![Candidate { score: 1, index: 1 }; 3];
        select_candidates(&p, &scores, &[], 10, &mut more).unwrap();
        assert_eq!(more.len(), 12);
        assert_eq!(more[3..], out[..]);
        // The whole detector refuses more candidates than max_candidates, after the final
        // threshold.
        let mut img = vec![0u8; 30 * 30];
        fill(&mut img, 30, 10..20, 10..20, 200);
        let p = params(30, 30, 3);
        let mut s = ShiTomasiScratch::default();
        candidates(&p, &img, &[], &mut s).unwrap();
        let n = s.candidates().len() as u32;
        assert!(n >= 4, "{n}");
        let exact = ShiTomasiParams {
            max_candidates: n,
            ..p
        };
        assert!(candidates(&exact, &img, &[], &mut s).is_ok());
        assert_eq!(
            candidates(
                &ShiTomasiParams {
                    max_candidates: n - 1,
                    ..p
                },
                &img,
                &[],
                &mut s
            ),
            Err(KernelError::OutOfRange {
                name: "candidates",
                value: i64::from(n),
                range: "0..=max_candidates"
            })
        );
    }

    #[test]
    fn band_rows_are_validated() {
        let ok = params(8, 8, 3);
        for (bad, name) in [
            (
                ShiTomasiParams {
                    band_y0: 5,
                    band_y1: 4,
                    ..ok
                },
                "band_y0..band_y1",
            ),
            (ShiTomasiParams { band_y1: 9, ..ok }, "band_y0..band_y1"),
            (
                ShiTomasiParams {
                    cov_y0: 3,
                    cov_y1: 2,
                    ..ok
                },
                "cov_y0..cov_y1",
            ),
            (ShiTomasiParams { cov_y1: 9, ..ok }, "cov_y0..cov_y1"),
            (ShiTomasiParams { scores_y0: 1, ..ok }, "scores_y0..band_y0"),
        ] {
            assert!(
                matches!(bad.validate(), Err(KernelError::OutOfRange { name: n, .. }) if n == name),
                "{bad:?}"
            );
        }
        // A score buffer must hold the row above the band for the 3x3 test.
        let band = ShiTomasiParams {
            band_y0: 3,
            band_y1: 5,
            scores_y0: 3,
            ..ok
        };
        assert!(matches!(
            select_candidates(&band, &[0; 64], &[], 0, &mut Vec::new()),
            Err(KernelError::OutOfRange {
                name: "scores_y0",
                ..
            })
        ));
        let band = ShiTomasiParams {
            scores_y0: 2,
            ..band
        };
        assert_eq!(
            select_candidates(&band, &[0; 3 * 8], &[], 0, &mut Vec::new()),
            Err(KernelError::BadLength {
                what: "scores",
                expected: 4 * 8,
                got: 3 * 8
            })
        );
        assert_eq!(
            select_candidates(&band, &[0; 4 * 8], &[], 0, &mut Vec::new()),
            Ok(())
        );
    }

    #[test]
    fn validate_limits() {
        let ok = params(8, 8, 3);
        assert_eq!(ok.validate(), Ok(()));
        let err = |p: ShiTomasiParams| match p.validate() {
            Err(KernelError::OutOfRange { name, value, .. }) => (name, value),
            other => panic!("{other:?}"),
        };
        for bs in [1, 31] {
            assert_eq!(
                ShiTomasiParams {
                    block_size: bs,
                    ..ok
                }
                .validate(),
                Ok(())
            );
        }
        assert_eq!(
            err(ShiTomasiParams {
                block_size: 0,
                ..ok
            }),
            ("block_size", 0)
        );
        assert_eq!(
            err(ShiTomasiParams {
                block_size: 32,
                ..ok
            }),
            ("block_size", 32)
        );
        for q in [1, 1 << 24] {
            assert_eq!(
                ShiTomasiParams {
                    quality_fp: q,
                    ..ok
                }
                .validate(),
                Ok(())
            );
        }
        assert_eq!(
            err(ShiTomasiParams {
                quality_fp: 0,
                ..ok
            }),
            ("quality_fp", 0)
        );
        assert_eq!(
            err(ShiTomasiParams {
                quality_fp: (1 << 24) + 1,
                ..ok
            }),
            ("quality_fp", (1 << 24) + 1)
        );
        assert_eq!(err(ShiTomasiParams { width: 0, ..ok }), ("width", 0));
        assert_eq!(ok.len(), 64);
        assert!(!ok.is_empty());
        assert_eq!(
            ShiTomasiParams {
                width: 3,
                height: 5,
                ..ok
            }
            .len(),
            15
        );
        assert!(ShiTomasiParams { height: 0, ..ok }.is_empty());
    }

    #[test]
    fn every_pass_validates_and_checks_lengths() {
        let p = params(4, 3, 3);
        let bad = ShiTomasiParams { block_size: 0, ..p };
        let img = vec![0u8; 12];
        let mut cov = vec![[0; 4]; 12];
        let mut vsum = vec![[0; 4]; 12];
        let mut scores = vec![0u32; 12];
        let mut out = Vec::new();
        fn len<T>(what: &'static str, expected: usize, got: usize) -> Result<T, KernelError> {
            Err(KernelError::BadLength {
                what,
                expected,
                got,
            })
        }
        assert!(gradients(&bad, &img, &mut cov).is_err());
        assert!(box_vertical(&bad, &cov, &mut vsum).is_err());
        assert!(box_horizontal_score(&bad, &vsum, &[], &mut scores).is_err());
        assert!(select_candidates(&bad, &scores, &[], 0, &mut out).is_err());
        assert!(candidates(&bad, &img, &[], &mut ShiTomasiScratch::default()).is_err());
        assert_eq!(gradients(&p, &img[..11], &mut cov), len("image", 12, 11));
        assert_eq!(gradients(&p, &img, &mut cov[..11]), len("cov", 12, 11));
        assert_eq!(box_vertical(&p, &cov[..11], &mut vsum), len("cov", 12, 11));
        assert_eq!(box_vertical(&p, &cov, &mut vsum[..10]), len("vsum", 12, 10));
        assert_eq!(
            box_horizontal_score(&p, &vsum[..11], &[], &mut scores),
            len("vsum", 12, 11)
        );
        assert_eq!(
            box_horizontal_score(&p, &vsum, &[], &mut scores[..11]),
            len("scores", 12, 11)
        );
        assert_eq!(
            select_candidates(&p, &scores[..11], &[], 0, &mut out),
            len("scores", 12, 11)
        );
        // The mask is only checked (and read) when it is used.
        let masked = ShiTomasiParams { use_mask: 1, ..p };
        assert_eq!(box_horizontal_score(&p, &vsum, &[], &mut scores), Ok(0));
        assert_eq!(select_candidates(&p, &scores, &[], 0, &mut out), Ok(()));
        assert_eq!(
            box_horizontal_score(&masked, &vsum, &[1; 11], &mut scores),
            len("mask", 12, 11)
        );
        assert_eq!(
            select_candidates(&masked, &scores, &[1; 13], 0, &mut out),
            len("mask", 12, 13)
        );
        assert_eq!(
            box_horizontal_score(&masked, &vsum, &[1; 12], &mut scores),
            Ok(0)
        );
        assert_eq!(
            select_candidates(&masked, &scores, &[1; 12], 0, &mut out),
            Ok(())
        );
        assert_eq!(gradients(&p, &img, &mut cov), Ok(()));
        assert_eq!(box_vertical(&p, &cov, &mut vsum), Ok(()));
    }

    #[test]
    fn allowed_roi_and_mask_edges() {
        let p = ShiTomasiParams {
            roi_x0: 2,
            roi_y0: 1,
            roi_x1: 5,
            roi_y1: 3,
            ..params(6, 4, 3)
        };
        let grid: Vec<bool> = (0..24).map(|i| allowed(&p, &[], i % 6, i / 6)).collect();
        let want: Vec<bool> = (0..24)
            .map(|i| (2..5).contains(&(i % 6)) && (1..3).contains(&(i / 6)))
            .collect();
        assert_eq!(grid, want);
        let mut mask = vec![1u8; 24];
        mask[6 + 3] = 0;
        let m = ShiTomasiParams { use_mask: 1, ..p };
        assert!(!allowed(&m, &mask, 3, 1));
        assert!(allowed(&m, &mask, 2, 1));
        assert!(allowed(&m, &mask, 4, 2));
        assert!(allowed(&p, &mask, 3, 1));
    }

    #[test]
    fn score_and_threshold_values() {
        // 15 - isqrt(5² + 6²) = 15 - 7.
        assert_eq!(score(10, 3, 5), 8);
        assert_eq!(score(5, 3, 10), 8);
        assert_eq!(score(5, -3, 10), 8);
        assert_eq!(score(4, 0, 4), 8);
        assert_eq!(score(9, 0, 4), 8);
        assert_eq!(score(4, 2, 1), 0);
        assert_eq!(score(0, 0, 0), 0);
        // b² > a·c (not a window sum): clamped to 0.
        assert_eq!(score(0, 5, 0), 0);
        assert_eq!(score(1, 100, 1), 0);
        // Largest window sums: a + c just below 2^31.
        let a = (1 << 30) - 1;
        assert_eq!(score(a, 0, a), 2 * a as u32);
        assert_eq!(score(a, a, a), 0);
        assert_eq!(score(a, 0, 0), 0);
        assert_eq!(score(a, -a / 2, a), a as u32 + 1);
        // above_threshold: score · 2^24 > max · quality_fp, strictly.
        assert!(!above_threshold(1, 2, 1 << 23));
        assert!(above_threshold(2, 2, 1 << 23));
        assert!(above_threshold(1, 2, (1 << 23) - 1));
        assert!(!above_threshold(0, 0, 1 << 24));
        assert!(above_threshold(1, 0, 1 << 24));
        assert!(!above_threshold(u32::MAX, u32::MAX, 1 << 24));
        assert!(above_threshold(u32::MAX, u32::MAX, (1 << 24) - 1));
        assert!(above_threshold(u32::MAX - 255, u32::MAX, (1 << 24) - 1));
        assert!(!above_threshold(u32::MAX - 256, u32::MAX, (1 << 24) - 1));
        // isqrt at every perfect square and its neighbours, in a range.
        for r in 0..3000u64 {
            assert_eq!(isqrt(r * r), r as u32);
            assert_eq!(isqrt_bitwise(r * r), r as u32);
            if r > 0 {
                assert_eq!(isqrt(r * r - 1), r as u32 - 1);
                assert_eq!(isqrt_bitwise(r * r - 1), r as u32 - 1);
            }
        }
        for r in [(1u64 << 31) - 1, 3_037_000_499 / 2, 1 << 30] {
            assert_eq!(isqrt(r * r), r as u32);
            assert_eq!(isqrt(r * r - 1), r as u32 - 1);
            assert_eq!(isqrt(r * r + 2 * r), r as u32);
            assert_eq!(isqrt_bitwise(r * r), r as u32);
            assert_eq!(isqrt_bitwise(r * r - 1), r as u32 - 1);
        }
    }

    /// order_and_space as plainly as possible: sort, then keep each corner at least
    /// `min_distance` from all kept ones.
    fn naive_order(width: u32, cands: &[Candidate], md: f64, max: usize) -> Vec<Corner> {
        let mut c = cands.to_vec();
        c.sort_by_key(|c| std::cmp::Reverse((c.score, c.index)));
        let mut kept: Vec<Corner> = Vec::new();
        for c in &c {
            if max > 0 && kept.len() == max {
                break;
            }
            let k = Corner {
                x: c.index % width,
                y: c.index / width,
                score: c.score,
            };
            let far = |o: &Corner| {
                let (dx, dy) = (
                    f64::from(k.x) - f64::from(o.x),
                    f64::from(k.y) - f64::from(o.y),
                );
                md.is_nan() || dx * dx + dy * dy >= md * md || md < 1.0
            };
            if kept.iter().all(far) {
                kept.push(k);
            }
        }
        kept
    }

    #[test]
    fn order_and_space_equals_the_reference() {
        let mut rng = Rng(99);
        for case in 0..400 {
            let (w, h) = (1 + rng.below(40) as u32, 1 + rng.below(40) as u32);
            let n = rng.below(u64::from(w * h).min(120) + 1) as usize;
            // Distinct indices, scores with many ties.
            let mut idx: Vec<u32> = (0..w * h).collect();
            for i in 0..n {
                let j = i + rng.below((idx.len() - i) as u64) as usize;
                idx.swap(i, j);
            }
            let cands: Vec<Candidate> = idx[..n]
                .iter()
                .map(|&index| Candidate {
                    score: rng.below([3, 10, 1000][case % 3]) as u32,
                    index,
                })
                .collect();
            let md = [
                0.0,
                0.99,
                1.0,
                1.5,
                2.0,
                2.49,
                2.5,
                3.0,
                4.7,
                f64::NAN,
                rng.below(200) as f64 / 10.0,
                -1.0,
            ][case % 12];
            let max = [0, 1, 3, 1000, rng.below(20) as usize][case % 5];
            let mut c = cands.clone();
            let got = order_and_space(w, h, &mut c, md, max);
            let want = naive_order(w, &cands, md, max);
            assert_eq!(got, want, "case {case} {w}x{h} md {md} max {max}");
        }
    }

    #[test]
    fn order_and_space_ties_and_limits() {
        let mut c = vec![
            Candidate { score: 5, index: 3 },
            Candidate { score: 9, index: 1 },
            Candidate { score: 5, index: 8 },
            Candidate { score: 5, index: 0 },
        ];
        let all = order_and_space(10, 1, &mut c, 0.0, 0);
        let order: Vec<u32> = all.iter().map(|k| k.x).collect();
        assert_eq!(order, vec![1, 8, 3, 0]);
        assert_eq!(
            all[0],
            Corner {
                x: 1,
                y: 0,
                score: 9
            }
        );
        assert_eq!(order_and_space(10, 1, &mut c, 0.5, 2).len(), 2);
        assert_eq!(order_and_space(10, 1, &mut c, f64::NAN, 3).len(), 3);
        // Distance exactly min_distance is kept; just under is not.
        let mut c = vec![
            Candidate { score: 9, index: 0 },
            Candidate { score: 8, index: 3 },
            Candidate {
                score: 7,
                index: 3 * 10 + 4,
            },
        ];
        let k = order_and_space(10, 10, &mut c, 3.0, 0);
        assert_eq!(k.len(), 3);
        let k = order_and_space(10, 10, &mut c, 3.01, 0);
        assert_eq!(
            k.iter().map(|k| (k.x, k.y)).collect::<Vec<_>>(),
            vec![(0, 0), (4, 3)]
        );
        let k = order_and_space(10, 10, &mut c, 5.0, 0);
        assert_eq!(k.len(), 2);
        let k = order_and_space(10, 10, &mut c, 5.01, 0);
        assert_eq!(k.len(), 1);
        // max_corners stops the greedy pass.
        let k = order_and_space(10, 10, &mut c, 1.0, 2);
        assert_eq!(k.len(), 2);
        assert_eq!(order_and_space(10, 10, &mut [], 3.0, 0), vec![]);
        // Below 1 (or NaN) every candidate is kept, even two at the same pixel; from 1 on, a
        // second candidate at a kept pixel is at distance 0 and dropped.
        let dup = [
            Candidate { score: 5, index: 3 },
            Candidate { score: 4, index: 3 },
        ];
        for md in [0.5, 0.999, 0.0, -1.0, f64::NAN] {
            assert_eq!(
                order_and_space(10, 1, &mut dup.clone(), md, 0).len(),
                2,
                "{md}"
            );
        }
        for md in [1.0, 1.5] {
            assert_eq!(
                order_and_space(10, 1, &mut dup.clone(), md, 0).len(),
                1,
                "{md}"
            );
        }
    }
}
