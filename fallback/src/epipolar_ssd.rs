//! Epipolar SSD template matching on a rectified pair, in exact integer arithmetic.
//!
//! Twin of `shaders/epipolar_ssd.wgsl`. For each left point, a square template of side
//! `2·half + 1` is compared with the right image along the same row at every disparity `d` of
//! the range (right x = left x − d). The cost is the integer sum of squared differences. The best
//! disparity is the lowest cost, ties to the lower disparity; the second best is the lowest cost
//! at least two disparities away from the best (the immediate neighbours of a true match are
//! always similar). The match is rejected when
//! - the template leaves either image for every disparity (`STATUS_OUT_OF_IMAGE`),
//! - the best cost exceeds `max_ssd` (`STATUS_SCORE`), i.e. the normalised score
//!   `SSD / (N² · 255²)` exceeds the paper's *max template score*,
//! - `second · 100 <= best · (100 + uniqueness)` (`STATUS_AMBIGUOUS`), as StereoBM's
//!   uniqueness ratio, or
//! - with `lr_check`, matching the right template back into the left image gives a disparity more
//!   than `lr_tolerance` away (`STATUS_LEFT_RIGHT`).
//!
//! The costs at `d − 1` and `d + 1` are returned so that the host fits a parabola for sub-pixel
//! disparity from integers, identically for both backends ([`subpixel_offset`]).
//!
//! The work is four steps, which the shader's one entry point `match_points` runs in one
//! workgroup per point (functions of the same names there):
//! 1. [`costs_forward`]: the cost row, one cost per disparity, of the left template against the
//!    right image;
//! 2. [`select_forward`]: the best disparity, its neighbours, the second best, and the score
//!    and uniqueness tests;
//! 3. [`costs_backward`]: for a match pending the left–right check, the cost row of the right
//!    template against the left image;
//! 4. [`select_backward`]: the disparity found from the right, and the left–right decision.
//!
//! In the shader the template and the cost row sit in workgroup memory, the row's entries are
//! spread over the workgroup's 64 invocations (invocation `i` computes entries `i`, `i + 64`,
//! …), and [`best_of`] and the second best of [`neighbours`] are tree reductions over the
//! workgroup, each invocation's lowest `(cost, disparity)` compared with ties to the lower
//! disparity: the same integers as the serial scans here.
//!
//! Why the work is spread so: a software adapter caps the loop iterations of one invocation.
//! lavapipe (Mesa's llvmpipe) shares one counter of 65535 iterations between all loops of a
//! shader invocation and silently leaves every loop once it runs out
//! (`LP_MAX_TGSI_LOOP_ITERATIONS` in gallivm). A kernel whose invocation looped over
//! disparities × template² therefore returned cut-short searches at large ranges. Here an
//! invocation computes at most `1024 / 64 = 16` costs of at most `(2·half + 1)² = 225` steps
//! per direction (7,200 steps in all, plus a few hundred for the template and the
//! reductions), whatever the parameters.
use crate::KernelError;

/// Accepted match.
pub const STATUS_OK: u32 = 0;
/// The template does not fit in the left image, or no disparity keeps it inside the right one.
pub const STATUS_OUT_OF_IMAGE: u32 = 1;
/// The best cost is above `max_ssd`.
pub const STATUS_SCORE: u32 = 2;
/// The second-best cost is too close to the best.
pub const STATUS_AMBIGUOUS: u32 = 3;
/// The left–right consistency check failed.
pub const STATUS_LEFT_RIGHT: u32 = 4;
/// Internal: the forward search passed and the left–right check is still to run (steps 3 and
/// 4). Never part of a returned result.
pub const STATUS_PENDING: u32 = 5;
/// Largest number of disparities searched (`max_disparity − min_disparity + 1`): 0..=1023. It
/// bounds the work of one GPU invocation (at most 16 entries of a cost row of 1024, spread
/// over a workgroup of 64) and the cost row in workgroup memory (4 KiB).
pub const MAX_DISPARITIES: u32 = 1024;
/// Cost reported for a disparity outside the searched range.
pub const NO_COST: u32 = u32::MAX;
/// Largest template half size: side 15 (the paper's range is 7–15), so that an SSD stays below
/// `225 · 255² < 2^24` and `best · (100 + uniqueness) <= best · 200` below `2^32`.
pub const MAX_HALF: u32 = 7;
/// Largest uniqueness percentage.
pub const MAX_UNIQUENESS: u32 = 100;

/// Per-dispatch parameters. Kept in sync with `SsdParams` in `shaders/epipolar_ssd.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct SsdParams {
    /// Width of both images, pixels.
    pub width: u32,
    /// Height of both images, pixels.
    pub height: u32,
    /// Template half size: the template is `(2·half + 1)²` pixels.
    pub half: u32,
    /// Number of points.
    pub num_points: u32,
    /// Smallest disparity searched, pixels (may be negative).
    pub min_disparity: i32,
    /// Largest disparity searched, pixels, inclusive.
    pub max_disparity: i32,
    /// Largest accepted SSD (integer).
    pub max_ssd: u32,
    /// Uniqueness margin in percent, 0..=100.
    pub uniqueness: u32,
    /// 1 to run the left–right consistency check.
    pub lr_check: u32,
    /// Largest accepted |d_lr − d|, pixels.
    pub lr_tolerance: u32,
    /// Padding to a 16-byte multiple.
    pub _pad: [u32; 2],
}

impl SsdParams {
    /// Checks the ranges the integer arithmetic is proven for.
    pub fn validate(&self) -> Result<(), KernelError> {
        let range = |name, value: i64, ok: bool, range| {
            if ok {
                Ok(())
            } else {
                Err(KernelError::OutOfRange { name, value, range })
            }
        };
        crate::image::check_size(self.width, self.height)?;
        range(
            "half",
            self.half.into(),
            self.half <= MAX_HALF,
            "0..=7 (template side <= 15)",
        )?;
        range(
            "min_disparity",
            self.min_disparity.into(),
            self.min_disparity > -16384 && self.min_disparity < 16384,
            "-16383..=16383",
        )?;
        let span = i64::from(self.max_disparity) - i64::from(self.min_disparity) + 1;
        range(
            "disparities",
            span,
            (1..=i64::from(MAX_DISPARITIES)).contains(&span),
            "1..=1024 (max_disparity - min_disparity + 1)",
        )?;
        range(
            "uniqueness",
            self.uniqueness.into(),
            self.uniqueness <= MAX_UNIQUENESS,
            "0..=100",
        )
    }
}

/// A point to match: pixel coordinates in the left image. Same layout as the shader's `vec2<u32>`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct SsdPoint {
    /// Column.
    pub x: u32,
    /// Row.
    pub y: u32,
}

/// The matcher's integer result for one point. Kept in sync with `SsdMatch` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct SsdMatch {
    /// Best disparity, pixels.
    pub disparity: i32,
    /// One of the `STATUS_*` constants.
    pub status: u32,
    /// SSD at the best disparity.
    pub cost: u32,
    /// SSD at `disparity − 1`, or [`NO_COST`] outside the searched range.
    pub cost_prev: u32,
    /// SSD at `disparity + 1`, or [`NO_COST`].
    pub cost_next: u32,
    /// Lowest SSD at least two disparities from the best, or [`NO_COST`].
    pub second: u32,
    /// Disparity found by matching back from the right image (equals `disparity` without the check).
    pub lr_disparity: i32,
    /// Padding.
    pub _pad: u32,
}

/// Number of disparities in the searched range: the length of one point's cost row.
#[inline]
pub fn num_disparities(p: &SsdParams) -> usize {
    (i64::from(p.max_disparity) - i64::from(p.min_disparity) + 1) as usize
}

/// SSD between the template of `a` centred at (xa, y) and the template of `b` at (xb, y).
/// Both must lie inside their images. Same sum as the shader's double loop, row by row.
#[inline]
pub fn ssd(p: &SsdParams, a: &[u8], b: &[u8], xa: i32, xb: i32, y: i32) -> u32 {
    let h = p.half as i32;
    let w = p.width as usize;
    let n = 2 * h as usize + 1;
    let mut sum = 0u32;
    for dy in -h..=h {
        let row = (y + dy) as usize * w;
        let ra = &a[row + (xa - h) as usize..][..n];
        let rb = &b[row + (xb - h) as usize..][..n];
        sum += ra
            .iter()
            .zip(rb)
            .map(|(&u, &v)| {
                let d = u as i32 - v as i32;
                (d * d) as u32
            })
            .sum::<u32>();
    }
    sum
}

/// The disparities `d` of the range for which the template at `x − sign·d` stays inside
/// `[0, width)`, as an inclusive range `(lo, hi)`; empty when `lo > hi`.
#[inline]
pub fn valid_range(p: &SsdParams, x: i32, sign: i32) -> (i32, i32) {
    let h = p.half as i32;
    let w = p.width as i32;
    // Template column range [x - sign*d - h, x - sign*d + h] inside [0, w - 1].
    if sign > 0 {
        (
            p.min_disparity.max(x + h - (w - 1)),
            p.max_disparity.min(x - h),
        )
    } else {
        (
            p.min_disparity.max(h - x),
            p.max_disparity.min(w - 1 - h - x),
        )
    }
}

/// True when the template around `pt` lies inside the left image.
#[inline]
pub fn template_fits(p: &SsdParams, pt: SsdPoint) -> bool {
    let h = p.half;
    pt.x >= h && pt.y >= h && pt.x + h < p.width && pt.y + h < p.height
}

/// The cost row of one template: `row[j]` is the SSD of the template of `a` at (x, y) against
/// `b` at `x − sign·d` with `d = min_disparity + j`, or [`NO_COST`] where that template leaves
/// the image. The shader computes each entry in its own invocation.
#[inline]
pub fn cost_row(p: &SsdParams, a: &[u8], b: &[u8], x: i32, y: i32, sign: i32, row: &mut [u32]) {
    let (lo, hi) = valid_range(p, x, sign);
    for (j, c) in row.iter_mut().enumerate() {
        let d = p.min_disparity + j as i32;
        *c = if d < lo || d > hi {
            NO_COST
        } else {
            ssd(p, a, b, x, x - sign * d, y)
        };
    }
}

/// [`cost_row`]'s entries, equal to it, computed template pixel by template pixel across all
/// the disparities at once: for one pixel of the template of `a`, the pixels of `b` that it
/// meets at consecutive disparities are consecutive in memory, so the innermost loop is a
/// plain sweep over two arrays that the compiler vectorises. The sums are the same integers
/// in another order (exact: at most `225 · 255² < 2^24`). The CPU backend's steps 1 and 3.
/// Compiled also for AVX2 and SSE4.1, picked at run time by the CPU's features (the same
/// integers on every path).
#[multiversion::multiversion(targets("x86_64+avx2", "x86_64+sse4.1"))]
pub fn cost_row_swept(
    p: &SsdParams,
    a: &[u8],
    b: &[u8],
    x: i32,
    y: i32,
    sign: i32,
    row: &mut [u32],
) {
    row.fill(NO_COST);
    let (lo, hi) = valid_range(p, x, sign);
    if lo > hi {
        return;
    }
    let acc = &mut row[(lo - p.min_disparity) as usize..=(hi - p.min_disparity) as usize];
    acc.fill(0);
    let h = p.half as i32;
    let w = p.width as usize;
    let len = acc.len();
    for dy in -h..=h {
        let r = (y + dy) as usize * w;
        for dx in -h..=h {
            let u = i32::from(a[r + (x + dx) as usize]);
            // Forward (sign 1) the pixel of `b` for disparity d is x + dx − d: ascending from
            // d = hi, so the sweep fills `acc` backwards and it is reversed below; backward
            // (sign −1) it is x + dx + d, ascending from d = lo.
            let start = if sign > 0 { x + dx - hi } else { x + dx + lo };
            let seg = &b[r + start as usize..][..len];
            for (c, &v) in acc.iter_mut().zip(seg) {
                let d = u - i32::from(v);
                *c += (d * d) as u32;
            }
        }
    }
    if sign > 0 {
        acc.reverse();
    }
}

/// Lowest cost of `row` over the disparities `lo..=hi`, ties to the lower disparity:
/// `(best d, best cost)`.
#[inline]
pub fn best_of(p: &SsdParams, row: &[u32], lo: i32, hi: i32) -> (i32, u32) {
    let mut best_d = lo;
    let mut best = NO_COST;
    for d in lo..=hi {
        let c = row[(d - p.min_disparity) as usize];
        if c < best {
            best = c;
            best_d = d;
        }
    }
    (best_d, best)
}

/// Costs at `best_d − 1` and `best_d + 1`, and the lowest cost at least two disparities away
/// from `best_d`, over `lo..=hi` (each [`NO_COST`] when there is none).
#[inline]
pub fn neighbours(p: &SsdParams, row: &[u32], lo: i32, hi: i32, best_d: i32) -> [u32; 3] {
    let (mut prev, mut next, mut second) = (NO_COST, NO_COST, NO_COST);
    for d in lo..=hi {
        let c = row[(d - p.min_disparity) as usize];
        if d == best_d - 1 {
            prev = c;
        } else if d == best_d + 1 {
            next = c;
        } else if d != best_d {
            second = second.min(c);
        }
    }
    [prev, next, second]
}

/// The result before any search: the template does not fit.
pub const OUT_OF_IMAGE: SsdMatch = SsdMatch {
    disparity: 0,
    status: STATUS_OUT_OF_IMAGE,
    cost: NO_COST,
    cost_prev: NO_COST,
    cost_next: NO_COST,
    second: NO_COST,
    lr_disparity: 0,
    _pad: 0,
};

/// Step 1 (`costs_forward`): the cost row of the left template at `pt` against the right image,
/// all [`NO_COST`] when the template does not fit the left image.
pub fn costs_forward(p: &SsdParams, left: &[u8], right: &[u8], pt: SsdPoint, row: &mut [u32]) {
    if template_fits(p, pt) {
        cost_row_swept(p, left, right, pt.x as i32, pt.y as i32, 1, row);
    } else {
        row.fill(NO_COST);
    }
}

/// Step 2 (`select_forward`): best disparity, neighbours and second best from the forward cost
/// row, and the score and uniqueness tests. With the left–right check on, a match that passes
/// them is [`STATUS_PENDING`] for steps 3 and 4.
pub fn select_forward(p: &SsdParams, pt: SsdPoint, row: &[u32]) -> SsdMatch {
    let mut m = OUT_OF_IMAGE;
    if !template_fits(p, pt) {
        return m;
    }
    let (lo, hi) = valid_range(p, pt.x as i32, 1);
    if lo > hi {
        return m;
    }
    (m.disparity, m.cost) = best_of(p, row, lo, hi);
    [m.cost_prev, m.cost_next, m.second] = neighbours(p, row, lo, hi, m.disparity);
    m.lr_disparity = m.disparity;
    m.status = if m.cost > p.max_ssd {
        STATUS_SCORE
    } else if m.second != NO_COST && m.second * 100 <= m.cost * (100 + p.uniqueness) {
        STATUS_AMBIGUOUS
    } else if p.lr_check != 0 {
        STATUS_PENDING
    } else {
        STATUS_OK
    };
    m
}

/// Step 3 (`costs_backward`): for a pending match, the cost row of the right template at
/// `xr = x − disparity` against the left image at `xr + d'`; all [`NO_COST`] otherwise.
pub fn costs_backward(
    p: &SsdParams,
    left: &[u8],
    right: &[u8],
    pt: SsdPoint,
    m: &SsdMatch,
    row: &mut [u32],
) {
    if m.status == STATUS_PENDING {
        cost_row_swept(
            p,
            right,
            left,
            pt.x as i32 - m.disparity,
            pt.y as i32,
            -1,
            row,
        );
    } else {
        row.fill(NO_COST);
    }
}

/// Step 4 (`select_backward`): the disparity found from the right image, and the left–right
/// decision for a pending match.
pub fn select_backward(p: &SsdParams, pt: SsdPoint, m: &mut SsdMatch, row: &[u32]) {
    if m.status != STATUS_PENDING {
        return;
    }
    let (lo, hi) = valid_range(p, pt.x as i32 - m.disparity, -1);
    if lo > hi {
        m.status = STATUS_LEFT_RIGHT;
        return;
    }
    m.lr_disparity = best_of(p, row, lo, hi).0;
    m.status = if m.lr_disparity.abs_diff(m.disparity) > p.lr_tolerance {
        STATUS_LEFT_RIGHT
    } else {
        STATUS_OK
    };
}

/// Matches one point: the four steps in order. `row` is scratch space.
pub fn match_point(
    p: &SsdParams,
    left: &[u8],
    right: &[u8],
    pt: SsdPoint,
    row: &mut Vec<u32>,
) -> SsdMatch {
    row.resize(num_disparities(p), NO_COST);
    costs_forward(p, left, right, pt, row);
    let mut m = select_forward(p, pt, row);
    if m.status == STATUS_PENDING {
        costs_backward(p, left, right, pt, &m, row);
        select_backward(p, pt, &mut m, row);
    }
    m
}

/// Matches every point of `points` (CPU backend); `out` receives one result per point.
pub fn epipolar_ssd(
    p: &SsdParams,
    left: &[u8],
    right: &[u8],
    points: &[SsdPoint],
    out: &mut Vec<SsdMatch>,
) -> Result<(), KernelError> {
    p.validate()?;
    let n = p.width as usize * p.height as usize;
    for (what, got) in [("left image", left.len()), ("right image", right.len())] {
        if got != n {
            return Err(KernelError::BadLength {
                what,
                expected: n,
                got,
            });
        }
    }
    if points.len() != p.num_points as usize {
        return Err(KernelError::BadLength {
            what: "points",
            expected: p.num_points as usize,
            got: points.len(),
        });
    }
    out.clear();
    let mut row = Vec::new();
    out.extend(
        points
            .iter()
            .map(|&pt| match_point(p, left, right, pt, &mut row)),
    );
    Ok(())
}

/// Sub-pixel offset in (−0.5, 0.5) of the parabola through the costs at `d − 1`, `d`, `d + 1`;
/// 0 when a neighbour is missing or the costs are not convex. The caller adds it to `d`.
pub fn subpixel_offset(m: &SsdMatch) -> f64 {
    if m.cost_prev == NO_COST || m.cost_next == NO_COST {
        return 0.0;
    }
    let (a, b, c) = (
        i64::from(m.cost_prev),
        i64::from(m.cost),
        i64::from(m.cost_next),
    );
    let denom = a - 2 * b + c;
    if denom <= 0 {
        return 0.0;
    }
    ((a - c) as f64 / (2 * denom) as f64).clamp(-0.5, 0.5)
}

/// Largest SSD for a normalised score: `floor(score · N² · 255²)` for a template of `N²` pixels,
/// saturating.
pub fn max_ssd_for_score(score: f64, half: u32) -> u32 {
    let n = f64::from(2 * half + 1);
    let v = (score * n * n * 255.0 * 255.0).floor();
    if v.is_nan() || v < 0.0 {
        0
    } else if v >= f64::from(u32::MAX) {
        u32::MAX - 1
    } else {
        v as u32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_swept_cost_row_equals_the_reference_over_the_parameter_space() {
        // Every template size, disparity ranges from one value to the limit (negative ones
        // too), both directions, every column of a row (the borders cut the range), images of
        // extreme and random bytes.
        let mut rng = crate::rng::SplitMix64(0x2545_f491_4f6c_dd1d);
        let mut byte = || {
            let state = rng.next();
            match state % 7 {
                0 => 0,
                1 => 255,
                _ => (state >> 24) as u8,
            }
        };
        for (w, h, min_d, max_d) in [
            (40u32, 17u32, 0i32, 20i32),
            (64, 16, -30, 30),
            (640, 15, 50, 300),
            (1100, 15, 0, 1023),
            (50, 15, 7, 7),
            (30, 15, -5, 40),
        ] {
            let a: Vec<u8> = (0..w * h).map(|_| byte()).collect();
            let b: Vec<u8> = (0..w * h).map(|_| byte()).collect();
            for half in 0..=MAX_HALF {
                if 2 * half + 1 > h {
                    continue;
                }
                let p = SsdParams {
                    half,
                    min_disparity: min_d,
                    max_disparity: max_d,
                    ..params(w, h)
                };
                let n = num_disparities(&p);
                let (mut reference, mut swept) = (vec![0; n], vec![0; n]);
                let y = half as i32 + (h as i32 - 2 * half as i32 - 1) / 2;
                let step = if w > 200 { 7 } else { 1 };
                for x in (half as i32..w as i32 - half as i32).step_by(step) {
                    for sign in [1, -1] {
                        cost_row(&p, &a, &b, x, y, sign, &mut reference);
                        cost_row_swept(&p, &a, &b, x, y, sign, &mut swept);
                        assert_eq!(
                            swept, reference,
                            "w {w} half {half} d {min_d}..={max_d} x {x} sign {sign}"
                        );
                    }
                }
            }
        }
    }

    fn params(w: u32, h: u32) -> SsdParams {
        SsdParams {
            width: w,
            height: h,
            half: 2,
            num_points: 0,
            min_disparity: 0,
            max_disparity: 20,
            max_ssd: u32::MAX - 1,
            uniqueness: 10,
            lr_check: 1,
            lr_tolerance: 1,
            _pad: [0; 2],
        }
    }

    /// A pseudo-random texture: a right image that is the left shifted by `shift`.
    fn pair(w: u32, h: u32, shift: i32) -> (Vec<u8>, Vec<u8>) {
        let tex = |x: i32, y: i32| ((x * 7919 + y * 104729) as u32).wrapping_mul(2654435761) >> 24;
        let mut l = vec![0u8; (w * h) as usize];
        let mut r = l.clone();
        for y in 0..h as i32 {
            for x in 0..w as i32 {
                l[(y * w as i32 + x) as usize] = tex(x, y) as u8;
                r[(y * w as i32 + x) as usize] = tex(x + shift, y) as u8;
            }
        }
        (l, r)
    }

    #[test]
    fn finds_a_known_shift() {
        let (l, r) = pair(64, 16, 9);
        let p = params(64, 16);
        let m = match_point(&p, &l, &r, SsdPoint { x: 40, y: 8 }, &mut Vec::new());
        assert_eq!(m.status, STATUS_OK, "{m:?}");
        assert_eq!(m.disparity, 9);
        assert_eq!(m.cost, 0);
        assert_eq!(m.lr_disparity, 9);
    }

    #[test]
    fn border_points_are_out_of_image() {
        let (l, r) = pair(64, 16, 3);
        let p = params(64, 16);
        assert_eq!(
            match_point(&p, &l, &r, SsdPoint { x: 1, y: 8 }, &mut Vec::new()).status,
            STATUS_OUT_OF_IMAGE
        );
        assert_eq!(
            match_point(&p, &l, &r, SsdPoint { x: 30, y: 15 }, &mut Vec::new()).status,
            STATUS_OUT_OF_IMAGE
        );
    }

    #[test]
    fn flat_images_are_ambiguous() {
        let l = vec![100u8; 64 * 16];
        let p = params(64, 16);
        assert_eq!(
            match_point(&p, &l, &l, SsdPoint { x: 40, y: 8 }, &mut Vec::new()).status,
            STATUS_AMBIGUOUS
        );
    }

    #[test]
    fn parabola_offset() {
        let m = SsdMatch {
            disparity: 5,
            status: 0,
            cost: 10,
            cost_prev: 30,
            cost_next: 30,
            second: 100,
            lr_disparity: 5,
            _pad: 0,
        };
        assert_eq!(subpixel_offset(&m), 0.0);
        let m2 = SsdMatch { cost_prev: 50, ..m };
        assert!(subpixel_offset(&m2) > 0.0);
    }

    use crate::rng::SplitMix64 as Rng;

    /// The SSD of the template of `a` at (xa, y) against `b` at (xb, y), or `None` when either
    /// template leaves its image: a plain double loop.
    fn naive_ssd(p: &SsdParams, a: &[u8], b: &[u8], xa: i64, xb: i64, y: i64) -> Option<u64> {
        let (w, h, r) = (p.width as i64, p.height as i64, p.half as i64);
        let inside = |x: i64, y: i64| x >= 0 && y >= 0 && x < w && y < h;
        let mut sum = 0u64;
        for dy in -r..=r {
            for dx in -r..=r {
                if !inside(xa + dx, y + dy) || !inside(xb + dx, y + dy) {
                    return None;
                }
                let u = a[((y + dy) * w + xa + dx) as usize] as i64;
                let v = b[((y + dy) * w + xb + dx) as usize] as i64;
                sum += ((u - v) * (u - v)) as u64;
            }
        }
        Some(sum)
    }

    /// The lowest cost, ties to the lower disparity, of a brute-force search.
    fn naive_best(costs: &[(i64, u64)]) -> Option<(i64, u64)> {
        let mut best: Option<(i64, u64)> = None;
        for &(d, c) in costs {
            if best.is_none_or(|b| c < b.1) {
                best = Some((d, c));
            }
        }
        best
    }

    /// The whole matcher written as plainly as possible, from the module docs.
    fn naive_match(p: &SsdParams, left: &[u8], right: &[u8], pt: SsdPoint) -> SsdMatch {
        let (x, y) = (pt.x as i64, pt.y as i64);
        let mut m = OUT_OF_IMAGE;
        let mut costs = Vec::new();
        for d in p.min_disparity as i64..=p.max_disparity as i64 {
            if let Some(c) = naive_ssd(p, left, right, x, x - d, y) {
                costs.push((d, c));
            }
        }
        let Some((best_d, best)) = naive_best(&costs) else {
            return m;
        };
        let cost_at = |d: i64| {
            costs
                .iter()
                .find(|c| c.0 == d)
                .map_or(NO_COST, |c| c.1 as u32)
        };
        m.disparity = best_d as i32;
        m.cost = best as u32;
        m.cost_prev = cost_at(best_d - 1);
        m.cost_next = cost_at(best_d + 1);
        m.second = costs
            .iter()
            .filter(|c| (c.0 - best_d).abs() >= 2)
            .map(|c| c.1 as u32)
            .min()
            .unwrap_or(NO_COST);
        m.lr_disparity = m.disparity;
        if best > u64::from(p.max_ssd) {
            m.status = STATUS_SCORE;
            return m;
        }
        if m.second != NO_COST
            && u64::from(m.second) * 100 <= best * (100 + u64::from(p.uniqueness))
        {
            m.status = STATUS_AMBIGUOUS;
            return m;
        }
        if p.lr_check == 0 {
            m.status = STATUS_OK;
            return m;
        }
        let xr = x - best_d;
        let mut back = Vec::new();
        for d in p.min_disparity as i64..=p.max_disparity as i64 {
            if let Some(c) = naive_ssd(p, right, left, xr, xr + d, y) {
                back.push((d, c));
            }
        }
        let (lr, _) = naive_best(&back).expect("d = best_d fits");
        m.lr_disparity = lr as i32;
        m.status = if (lr - best_d).abs() > i64::from(p.lr_tolerance) {
            STATUS_LEFT_RIGHT
        } else {
            STATUS_OK
        };
        m
    }

    #[test]
    fn matcher_equals_the_brute_force_reference() {
        let mut rng = Rng(0x5eed);
        let mut statuses = [0usize; 5];
        let mut out = Vec::new();
        for case in 0..400 {
            let w = 3 + rng.below(40) as u32;
            let h = 1 + rng.below(12) as u32;
            let half = rng.below(4) as u32;
            let min_disparity = rng.below(16) as i32 - 8;
            let span = 1 + rng.below(if case % 4 == 0 { 3 } else { 30 }) as i32;
            // Few grey levels make ties between disparities and equal costs common.
            let levels = [2, 3, 4, 256][case % 4];
            let left: Vec<u8> = (0..w * h).map(|_| rng.below(levels) as u8).collect();
            let shift = rng.below(12) as usize;
            let right: Vec<u8> = (0..(w * h) as usize)
                .map(|i| {
                    if rng.below(8) == 0 {
                        rng.below(levels) as u8
                    } else {
                        left[(i + shift).min(left.len() - 1)]
                    }
                })
                .collect();
            let points: Vec<SsdPoint> = (0..12)
                .map(|_| SsdPoint {
                    x: rng.below(u64::from(w)) as u32,
                    y: rng.below(u64::from(h)) as u32,
                })
                .collect();
            let mut p = SsdParams {
                width: w,
                height: h,
                half,
                num_points: points.len() as u32,
                min_disparity,
                max_disparity: min_disparity + span - 1,
                max_ssd: u32::MAX - 1,
                uniqueness: [0, 10, 100, rng.below(101) as u32][case % 4],
                lr_check: (case % 3 != 0) as u32,
                lr_tolerance: rng.below(3) as u32,
                _pad: [0; 2],
            };
            // A max_ssd at, just below or above an actual best cost, to test `>`.
            let probe = naive_match(&p, &left, &right, points[0]);
            if probe.cost != NO_COST {
                p.max_ssd = (i64::from(probe.cost) + rng.below(3) as i64 - 1).max(0) as u32;
            }
            epipolar_ssd(&p, &left, &right, &points, &mut out).unwrap();
            assert_eq!(out.len(), points.len());
            for (pt, got) in points.iter().zip(&out) {
                let want = naive_match(&p, &left, &right, *pt);
                assert_eq!(*got, want, "case {case} {p:?} {pt:?}");
                statuses[got.status as usize] += 1;
            }
        }
        // Every status is exercised.
        assert!(statuses.iter().all(|&n| n > 20), "{statuses:?}");
    }

    #[test]
    fn equal_costs_take_the_lower_disparity() {
        // A flat row: every disparity costs 0; the best is the lowest, the second exists.
        let p = SsdParams {
            uniqueness: 0,
            lr_check: 0,
            min_disparity: -3,
            max_disparity: 4,
            ..params(32, 5)
        };
        let img = vec![9u8; 32 * 5];
        let m = match_point(&p, &img, &img, SsdPoint { x: 15, y: 2 }, &mut Vec::new());
        assert_eq!(m.disparity, -3);
        assert_eq!(
            (m.cost, m.cost_prev, m.cost_next, m.second),
            (0, NO_COST, 0, 0)
        );
        assert_eq!(m.status, STATUS_AMBIGUOUS);
        let row = [5, 3, 7, 3, 3, 9, 1, 1];
        assert_eq!(best_of(&p, &row, -3, 4), (3, 1));
        assert_eq!(best_of(&p, &row, -3, 2), (-2, 3));
        assert_eq!(best_of(&p, &row, -1, 2), (0, 3));
        assert_eq!(best_of(&p, &row, 2, 2), (2, 9));
        assert_eq!(neighbours(&p, &row, -3, 4, 0), [7, 3, 1]);
        assert_eq!(neighbours(&p, &row, -3, 4, -3), [NO_COST, 3, 1]);
        assert_eq!(neighbours(&p, &row, -3, 4, 4), [1, NO_COST, 3]);
        assert_eq!(neighbours(&p, &row, 0, 1, 0), [NO_COST, 3, NO_COST]);
        assert_eq!(neighbours(&p, &row, -1, 1, 0), [7, 3, NO_COST]);
    }

    /// A forward cost row over disparities 0..row.len() for a point whose template fits
    /// everywhere: select_forward's decisions alone.
    fn select(row: &[u32], max_ssd: u32, uniqueness: u32, lr_check: u32) -> SsdMatch {
        let p = SsdParams {
            width: 100,
            height: 9,
            half: 1,
            min_disparity: 0,
            max_disparity: row.len() as i32 - 1,
            max_ssd,
            uniqueness,
            lr_check,
            ..params(100, 9)
        };
        select_forward(&p, SsdPoint { x: 50, y: 4 }, row)
    }

    #[test]
    fn select_forward_score_and_uniqueness_limits() {
        let m = select(&[50, 20, 10, 30, 40], 10, 100, 0);
        assert_eq!(
            m,
            SsdMatch {
                disparity: 2,
                status: STATUS_OK,
                cost: 10,
                cost_prev: 20,
                cost_next: 30,
                second: 40,
                lr_disparity: 2,
                _pad: 0
            }
        );
        // Score: cost 10 is accepted at max_ssd 10, refused at 9.
        assert_eq!(select(&[50, 20, 10, 30, 50], 10, 0, 0).status, STATUS_OK);
        assert_eq!(select(&[50, 20, 10, 30, 50], 9, 0, 0).status, STATUS_SCORE);
        // Uniqueness: second · 100 <= cost · (100 + u) is ambiguous; equality included.
        assert_eq!(
            select(&[50, 20, 10, 30, 11], 99, 10, 0).status,
            STATUS_AMBIGUOUS
        );
        assert_eq!(select(&[50, 20, 10, 30, 12], 99, 10, 0).status, STATUS_OK);
        assert_eq!(
            select(&[50, 20, 10, 30, 20], 99, 100, 0).status,
            STATUS_AMBIGUOUS
        );
        assert_eq!(select(&[50, 20, 10, 30, 21], 99, 100, 0).status, STATUS_OK);
        assert_eq!(
            select(&[10, 20, 10, 30, 21], 99, 0, 0).status,
            STATUS_AMBIGUOUS
        );
        assert_eq!(select(&[11, 20, 10, 30, 21], 99, 0, 0).status, STATUS_OK);
        // Neighbours do not count as second best.
        assert_eq!(select(&[90, 10, 10, 90, 90], 99, 0, 0).status, STATUS_OK);
        // No second best at all (three disparities, best in the middle): accepted.
        let m = select(&[7, 5, 7], 99, 100, 0);
        assert_eq!((m.status, m.second), (STATUS_OK, NO_COST));
        // A cost of 0 with a second best of 0 is ambiguous.
        assert_eq!(select(&[0, 5, 5, 0], 99, 0, 0).status, STATUS_AMBIGUOUS);
        // With the left-right check on, a passing match is pending.
        assert_eq!(
            select(&[50, 20, 10, 30, 50], 10, 0, 1).status,
            STATUS_PENDING
        );
        assert_eq!(select(&[50, 20, 10, 30, 50], 9, 0, 1).status, STATUS_SCORE);
    }

    #[test]
    fn select_forward_out_of_image() {
        let p = SsdParams {
            min_disparity: 5,
            max_disparity: 9,
            ..params(20, 9)
        };
        let row = [0u32; 5];
        // Fits the left image, but x - d - half < 0 for every d.
        for x in [2, 3, 4, 5, 6] {
            assert_eq!(
                select_forward(&p, SsdPoint { x, y: 4 }, &row),
                OUT_OF_IMAGE,
                "{x}"
            );
        }
        // x = 7: only d = 5 fits.
        let m = select_forward(&p, SsdPoint { x: 7, y: 4 }, &row);
        assert_eq!((m.disparity, m.status), (5, STATUS_PENDING));
        // The left template leaves the image.
        assert!(template_fits(&p, SsdPoint { x: 2, y: 2 }));
        assert!(template_fits(&p, SsdPoint { x: 17, y: 6 }));
        assert!(!template_fits(&p, SsdPoint { x: 18, y: 6 }));
        assert!(!template_fits(&p, SsdPoint { x: 17, y: 7 }));
        assert!(!template_fits(&p, SsdPoint { x: 1, y: 2 }));
        assert!(!template_fits(&p, SsdPoint { x: 2, y: 1 }));
        assert_eq!(
            select_forward(&p, SsdPoint { x: 18, y: 4 }, &row),
            OUT_OF_IMAGE
        );
        let mut r = vec![1u32; 5];
        costs_forward(&p, &[0; 180], &[0; 180], SsdPoint { x: 1, y: 4 }, &mut r);
        assert_eq!(r, vec![NO_COST; 5]);
    }

    #[test]
    fn valid_range_is_where_the_template_fits() {
        let p = SsdParams {
            min_disparity: -10,
            max_disparity: 10,
            ..params(20, 9)
        };
        // Forward: x - d in [2, 17].
        assert_eq!(valid_range(&p, 5, 1), (-10, 3));
        assert_eq!(valid_range(&p, 15, 1), (-2, 10));
        // Backward: x + d in [2, 17].
        assert_eq!(valid_range(&p, 5, -1), (-3, 10));
        assert_eq!(valid_range(&p, 15, -1), (-10, 2));
        assert_eq!(num_disparities(&p), 21);
        let p = SsdParams {
            min_disparity: -3,
            max_disparity: -3,
            ..p
        };
        assert_eq!(num_disparities(&p), 1);
    }

    #[test]
    fn select_backward_decisions() {
        let p = SsdParams {
            min_disparity: 0,
            max_disparity: 4,
            lr_tolerance: 1,
            ..params(40, 9)
        };
        let pt = SsdPoint { x: 20, y: 4 };
        let pending = SsdMatch {
            disparity: 2,
            status: STATUS_PENDING,
            ..OUT_OF_IMAGE
        };
        let run = |row: &[u32], m: SsdMatch, p: &SsdParams| {
            let mut m = m;
            select_backward(p, pt, &mut m, row);
            m
        };
        let m = run(&[9, 9, 9, 3, 9], pending, &p);
        assert_eq!((m.status, m.lr_disparity), (STATUS_OK, 3));
        let m = run(&[9, 9, 9, 9, 3], pending, &p);
        assert_eq!((m.status, m.lr_disparity), (STATUS_LEFT_RIGHT, 4));
        let m = run(&[3, 9, 9, 9, 9], pending, &p);
        assert_eq!((m.status, m.lr_disparity), (STATUS_LEFT_RIGHT, 0));
        let m = run(&[9, 3, 9, 9, 9], pending, &p);
        assert_eq!((m.status, m.lr_disparity), (STATUS_OK, 1));
        let strict = SsdParams {
            lr_tolerance: 0,
            ..p
        };
        let m = run(&[9, 3, 9, 9, 9], pending, &strict);
        assert_eq!((m.status, m.lr_disparity), (STATUS_LEFT_RIGHT, 1));
        let m = run(&[9, 9, 3, 9, 9], pending, &strict);
        assert_eq!((m.status, m.lr_disparity), (STATUS_OK, 2));
        // Not pending: untouched.
        for status in [
            STATUS_OK,
            STATUS_SCORE,
            STATUS_AMBIGUOUS,
            STATUS_OUT_OF_IMAGE,
        ] {
            let m = SsdMatch { status, ..pending };
            assert_eq!(run(&[0, 0, 0, 0, 0], m, &p), m);
        }
        // A right template that fits nowhere in the left image fails the check.
        let far = SsdMatch {
            disparity: 30,
            ..pending
        };
        let m = run(&[0, 0, 0, 0, 0], far, &p);
        assert_eq!((m.status, m.lr_disparity), (STATUS_LEFT_RIGHT, 0));
        // costs_backward leaves a match that is not pending without costs.
        let mut row = vec![0u32; 5];
        let img = vec![1u8; 40 * 9];
        costs_backward(
            &p,
            &img,
            &img,
            pt,
            &SsdMatch {
                status: STATUS_OK,
                ..pending
            },
            &mut row,
        );
        assert_eq!(row, vec![NO_COST; 5]);
        costs_backward(&p, &img, &img, pt, &pending, &mut row);
        assert_eq!(row, vec![0; 5]);
    }

    #[test]
    fn validate_limits() {
        let ok = SsdParams {
            min_disparity: 0,
            max_disparity: 0,
            ..params(64, 16)
        };
        assert_eq!(ok.validate(), Ok(()));
        let range_err = |p: SsdParams| match p.validate() {
            Err(KernelError::OutOfRange { name, value, .. }) => (name, value),
            other => panic!("{other:?} for {p:?}"),
        };
        assert_eq!(SsdParams { half: 7, ..ok }.validate(), Ok(()));
        assert_eq!(range_err(SsdParams { half: 8, ..ok }), ("half", 8));
        assert_eq!(
            SsdParams {
                uniqueness: 100,
                ..ok
            }
            .validate(),
            Ok(())
        );
        assert_eq!(
            range_err(SsdParams {
                uniqueness: 101,
                ..ok
            }),
            ("uniqueness", 101)
        );
        for d in [-16383, 16383] {
            let p = SsdParams {
                min_disparity: d,
                max_disparity: d,
                ..ok
            };
            assert_eq!(p.validate(), Ok(()), "{d}");
        }
        for d in [-16384, 16384, i32::MIN, i32::MAX] {
            let p = SsdParams {
                min_disparity: d,
                max_disparity: d,
                ..ok
            };
            assert_eq!(range_err(p), ("min_disparity", i64::from(d)));
        }
        let span = |min: i32, max: i32| SsdParams {
            min_disparity: min,
            max_disparity: max,
            ..ok
        };
        assert_eq!(span(-5, 1018).validate(), Ok(()));
        assert_eq!(range_err(span(-5, 1019)), ("disparities", 1025));
        assert_eq!(range_err(span(-5, -6)), ("disparities", 0));
        assert_eq!(range_err(span(16383, -16383)), ("disparities", -32765));
        assert_eq!(range_err(span(0, i32::MAX)), ("disparities", 1 << 31));
        assert_eq!(range_err(SsdParams { width: 0, ..ok }), ("width", 0));
        assert_eq!(
            range_err(SsdParams {
                height: 16385,
                ..ok
            }),
            ("height", 16385)
        );
    }

    #[test]
    fn epipolar_ssd_checks_lengths() {
        let p = SsdParams {
            num_points: 2,
            ..params(8, 5)
        };
        let img = vec![0u8; 40];
        let pts = [SsdPoint { x: 3, y: 2 }; 2];
        let mut out = vec![OUT_OF_IMAGE; 5];
        let bad = |what, expected, got| {
            Err(KernelError::BadLength {
                what,
                expected,
                got,
            })
        };
        assert_eq!(
            epipolar_ssd(&p, &img[..31], &img, &pts, &mut out),
            bad("left image", 40, 31)
        );
        assert_eq!(
            epipolar_ssd(&p, &img, &img[..30], &pts, &mut out),
            bad("right image", 40, 30)
        );
        assert_eq!(
            epipolar_ssd(&p, &img, &img, &pts[..1], &mut out),
            bad("points", 2, 1)
        );
        assert_eq!(out.len(), 5);
        assert!(epipolar_ssd(&SsdParams { half: 9, ..p }, &img, &img, &pts, &mut out).is_err());
        assert_eq!(epipolar_ssd(&p, &img, &img, &pts, &mut out), Ok(()));
        assert_eq!(out.len(), 2);
        // (3, 2) fits the template (half 2) and disparities 0..=1 keep it in the right image.
        assert_eq!(out[0].status, STATUS_OK);
        assert_eq!(out[0], naive_match(&p, &img, &img, pts[0]));
    }

    #[test]
    fn subpixel_offset_values() {
        let m = SsdMatch {
            disparity: 5,
            status: STATUS_OK,
            cost: 10,
            cost_prev: 30,
            cost_next: 50,
            second: 100,
            lr_disparity: 5,
            _pad: 0,
        };
        // (a - c) / (2 (a - 2b + c)) = -20 / 120.
        assert_eq!(subpixel_offset(&m), -20.0 / 120.0);
        assert_eq!(
            subpixel_offset(&SsdMatch {
                cost_prev: 50,
                cost_next: 30,
                ..m
            }),
            20.0 / 120.0
        );
        assert_eq!(
            subpixel_offset(&SsdMatch {
                cost_prev: 100,
                cost: 0,
                cost_next: 0,
                ..m
            }),
            0.5
        );
        // Clamped: the costs are not those of a minimum.
        assert_eq!(
            subpixel_offset(&SsdMatch {
                cost_prev: 100,
                cost: 10,
                cost_next: 0,
                ..m
            }),
            0.5
        );
        assert_eq!(
            subpixel_offset(&SsdMatch {
                cost_prev: 0,
                cost: 10,
                cost_next: 100,
                ..m
            }),
            -0.5
        );
        // Flat or concave: 0.
        assert_eq!(
            subpixel_offset(&SsdMatch {
                cost_prev: 10,
                cost_next: 10,
                ..m
            }),
            0.0
        );
        assert_eq!(
            subpixel_offset(&SsdMatch {
                cost_prev: 4,
                cost: 10,
                cost_next: 6,
                ..m
            }),
            0.0
        );
        assert_eq!(
            subpixel_offset(&SsdMatch {
                cost_prev: 3,
                cost: 10,
                cost_next: 6,
                ..m
            }),
            0.0
        );
        // A missing neighbour: 0.
        assert_eq!(
            subpixel_offset(&SsdMatch {
                cost_prev: NO_COST,
                ..m
            }),
            0.0
        );
        assert_eq!(
            subpixel_offset(&SsdMatch {
                cost_next: NO_COST,
                ..m
            }),
            0.0
        );
        // Large costs stay exact in i64.
        let big = SsdMatch {
            cost_prev: NO_COST - 1,
            cost: 0,
            cost_next: NO_COST - 3,
            ..m
        };
        let (a, c) = (f64::from(NO_COST - 1), f64::from(NO_COST - 3));
        assert_eq!(subpixel_offset(&big), (a - c) / (2.0 * (a + c)));
    }

    #[test]
    fn max_ssd_for_score_values() {
        // 0.01 · 11² · 255² = 78680.25
        assert_eq!(max_ssd_for_score(0.01, 5), 78680);
        assert_eq!(max_ssd_for_score(1.0, 0), 65025);
        assert_eq!(max_ssd_for_score(1.0, 7), 225 * 65025);
        assert_eq!(max_ssd_for_score(0.0, 3), 0);
        assert_eq!(max_ssd_for_score(-0.5, 3), 0);
        assert_eq!(max_ssd_for_score(f64::NAN, 3), 0);
        assert_eq!(max_ssd_for_score(f64::INFINITY, 3), u32::MAX - 1);
        assert_eq!(max_ssd_for_score(1e9, 7), u32::MAX - 1);
        // floor(score · 65025) = 2^32 - 1 exactly saturates too; 2^32 - 2 does not.
        assert_eq!(max_ssd_for_score(4294967295.5 / 65025.0, 0), u32::MAX - 1);
        assert_eq!(max_ssd_for_score(4294967294.5 / 65025.0, 0), u32::MAX - 1);
        assert_eq!(max_ssd_for_score(4294967293.5 / 65025.0, 0), u32::MAX - 2);
        assert_eq!(max_ssd_for_score(100.5 / 65025.0, 0), 100);
    }

    #[test]
    fn ssd_sums_the_whole_template() {
        let p = SsdParams {
            half: 1,
            ..params(5, 4)
        };
        #[rustfmt::skip]
        let a = [
            0, 1, 2, 3, 4,
            5, 6, 7, 8, 9,
            10, 11, 12, 13, 14,
            15, 16, 17, 18, 19u8,
        ];
        let b = [0u8; 20];
        // Template at (2, 1): rows 0..=2, columns 1..=3.
        let want: u32 = [1, 2, 3, 6, 7, 8, 11, 12, 13].iter().map(|v| v * v).sum();
        assert_eq!(ssd(&p, &a, &b, 2, 2, 1), want);
        let want: u32 = [6, 7, 8, 11, 12, 13, 16, 17, 18]
            .iter()
            .map(|v| v * v)
            .sum();
        assert_eq!(ssd(&p, &b, &a, 1, 2, 2), want);
        assert_eq!(ssd(&p, &a, &a, 1, 3, 2), 9 * 4);
    }
}
