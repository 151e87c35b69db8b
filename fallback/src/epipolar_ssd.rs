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
#![allow(
    clippy::needless_range_loop,
    reason = "keeps the code easily comparable to shaders/epipolar_ssd.wgsl"
)]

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
        range(
            "width",
            self.width.into(),
            (1..=16384).contains(&self.width),
            "1..=16384",
        )?;
        range(
            "height",
            self.height.into(),
            (1..=16384).contains(&self.height),
            "1..=16384",
        )?;
        range(
            "half",
            self.half.into(),
            self.half <= MAX_HALF,
            "0..=7 (template side <= 15)",
        )?;
        range(
            "max_disparity",
            self.max_disparity.into(),
            self.max_disparity >= self.min_disparity
                && self.min_disparity > -16384
                && self.max_disparity < 16384,
            "min_disparity..16384",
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

/// Best and second-best search of the template of `a` at (x, y) against `b` at `x − sign·d`:
/// returns (best d, best cost, cost at d − 1, cost at d + 1, second best), or `None` when no
/// disparity fits. `costs` is scratch space.
///
/// The shader runs two passes over the range (best, then neighbours and second best) to avoid a
/// per-disparity array; the CPU keeps the costs of the first pass instead. The results are the
/// same: the second pass recomputes the identical integer costs.
pub fn search(
    p: &SsdParams,
    a: &[u8],
    b: &[u8],
    x: i32,
    y: i32,
    sign: i32,
    costs: &mut Vec<u32>,
) -> Option<[u32; 5]> {
    let (lo, hi) = valid_range(p, x, sign);
    if lo > hi {
        return None;
    }
    costs.clear();
    costs.extend((lo..=hi).map(|d| ssd(p, a, b, x, x - sign * d, y)));
    let mut best_d = lo;
    let mut best = NO_COST;
    for (i, &c) in costs.iter().enumerate() {
        if c < best {
            best = c;
            best_d = lo + i as i32;
        }
    }
    let mut prev = NO_COST;
    let mut next = NO_COST;
    let mut second = NO_COST;
    for (i, &c) in costs.iter().enumerate() {
        let d = lo + i as i32;
        if d == best_d - 1 {
            prev = c;
        } else if d == best_d + 1 {
            next = c;
        } else if d != best_d {
            second = second.min(c);
        }
    }
    Some([best_d as u32, best, prev, next, second])
}

/// Matches one point; the body of the shader's `main`.
pub fn match_point(
    p: &SsdParams,
    left: &[u8],
    right: &[u8],
    pt: SsdPoint,
    costs: &mut Vec<u32>,
) -> SsdMatch {
    let mut m = SsdMatch {
        disparity: 0,
        status: STATUS_OUT_OF_IMAGE,
        cost: NO_COST,
        cost_prev: NO_COST,
        cost_next: NO_COST,
        second: NO_COST,
        lr_disparity: 0,
        _pad: 0,
    };
    let h = p.half;
    if pt.x < h || pt.y < h || pt.x + h >= p.width || pt.y + h >= p.height {
        return m;
    }
    let (x, y) = (pt.x as i32, pt.y as i32);
    let Some(r) = search(p, left, right, x, y, 1, costs) else {
        return m;
    };
    m.disparity = r[0] as i32;
    m.cost = r[1];
    m.cost_prev = r[2];
    m.cost_next = r[3];
    m.second = r[4];
    m.lr_disparity = m.disparity;
    if m.cost > p.max_ssd {
        m.status = STATUS_SCORE;
        return m;
    }
    if m.second != NO_COST && m.second * 100 <= m.cost * (100 + p.uniqueness) {
        m.status = STATUS_AMBIGUOUS;
        return m;
    }
    if p.lr_check != 0 {
        // The right template at xr = x - d, searched in the left image at xr + d'.
        let xr = x - m.disparity;
        match search(p, right, left, xr, y, -1, costs) {
            Some(back) => {
                m.lr_disparity = back[0] as i32;
                if m.lr_disparity.abs_diff(m.disparity) > p.lr_tolerance {
                    m.status = STATUS_LEFT_RIGHT;
                    return m;
                }
            }
            None => {
                m.status = STATUS_LEFT_RIGHT;
                return m;
            }
        }
    }
    m.status = STATUS_OK;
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
    let mut costs = Vec::new();
    out.extend(
        points
            .iter()
            .map(|&pt| match_point(p, left, right, pt, &mut costs)),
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
}
