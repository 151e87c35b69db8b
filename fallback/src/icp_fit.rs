//! The sums of one ICP iteration's fit, from the correspondences of [`crate::icp_nn`]: PCL's
//! median-distance rejection and the moments that the rigid, translation-only and
//! on-a-plane fits need, in integers, so that both backends give the same bits.
//!
//! The passes, as in `shaders/icp_fit.wgsl`:
//! 1. **The median** of the matched squared distances, as their `f32` bits (a squared distance
//!    is `>= +0`, so its bits order as the numbers): four rounds of a 256-bin `histogram` of one
//!    byte of the bits, among the distances whose higher bytes equal the prefix found so far,
//!    each followed by a `pick` of the bin that holds the wanted rank. The result is exactly
//!    the element of rank `found / 2` of the sorted distances (what `select_nth_unstable`
//!    gives). The rejection keeps a correspondence whose `d² <= median · factor²`.
//! 2. **The frame** of the sums, from the kept pairs themselves: `bounds` takes the box of
//!    their source points under the transform and their largest residual component (integer
//!    minima and maxima of order-preserving keys of the `f32` bits), and `frame` puts the
//!    reference point `c` at the box's centre and picks two powers of two, `scale_a` and
//!    `scale_r`, from the exponents of the box's half-width and of the largest residual. The
//!    sums are then relative to what this iteration matched: a map point that matches nothing
//!    (however far) and a correspondence distance far above the residuals cost no precision.
//! 3. **The sums** (`sums`): every kept correspondence adds its terms, each an `f32` below 1/4
//!    in magnitude rounded to a multiple of `2^-32` as an integer, to 64-bit integer sums
//!    ([`FitSums`]). Integer addition is associative, so the order of the additions (a
//!    workgroup's tree, a serial loop) cannot change a bit.
//! 4. **The total** (`total`): the workgroups' partial sums added up.
//!
//! The terms of a kept pair, `s'` the source point under the transform (the same `f32`
//! arithmetic as the search's, [`transform_point`]) and `m` its map point:
//! `v = (m − s') · scale_r` (the residual) and `u = (s' − c) · scale_a` (the point about `c`).
//! A value below the smallest normal `f32` counts as zero on both backends (a GPU may flush
//! it).
//!
//! Precision: a term's rounding is at most `2^-33` of its scale, so `2^-31` of the largest
//! kept residual (for the residual sums) or of the kept points' half-width (for the point
//! sums), whatever the map's extent and the correspondence distance.
use crate::icp_nn::{transform_point, NO_MATCH};
use crate::KernelError;

/// Number of sums in [`FitSums`].
pub const NUM_SUMS: usize = 27;
/// Terms are rounded to multiples of `1 / QUANTUM`.
pub const QUANTUM: f32 = (1u64 << 32) as f32;
/// Workgroup size of the point passes.
pub const GROUP: u32 = 64;
/// Bins of one `histogram` round (one byte of the bits).
pub const BINS: usize = 256;
/// Rounds of the median select (four bytes).
pub const ROUNDS: u32 = 4;
/// Words of the `bounds` pass: the box's low keys (3), its high keys (3), the largest
/// residual's bits, padding.
pub const BOUND_WORDS: usize = 8;

/// Indices into [`FitSums::sums`].
pub mod sum {
    /// Kept correspondences (a count, not scaled).
    pub const KEPT: usize = 0;
    /// `Σ v` over the kept pairs (3).
    pub const R: usize = 1;
    /// Kept pairs whose map point is off the plane (a count).
    pub const OFF: usize = 4;
    /// `Σ v` over those (3).
    pub const R_OFF: usize = 5;
    /// `Σ u` over the kept pairs (3).
    pub const A: usize = 8;
    /// `Σ u uᵀ`: xx, xy, xz, yy, yz, zz (6).
    pub const AA: usize = 11;
    /// `Σ u vᵀ`, row-major (9).
    pub const AR: usize = 17;
    /// Matched correspondences, kept or not (a count).
    pub const FOUND: usize = 26;
}

/// Per-call parameters. Kept in sync with `IcpFitParams` in `shaders/icp_fit.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct IcpFitParams {
    /// Rows of the 3x4 transform source → map (the search's).
    pub transform: [[f32; 4]; 3],
    /// `factor²` of the median rejection.
    pub factor2: f32,
    /// 1: reject beyond `median · factor²`; 0: keep every match.
    pub use_median: u32,
    /// Number of source points.
    pub num_source: u32,
    /// Padding.
    pub pad: u32,
}

impl IcpFitParams {
    /// The parameters of one call; `median_factor` as given (its square rounded to `f32`).
    pub fn new(transform: [[f32; 4]; 3], num_source: usize, median_factor: Option<f64>) -> Self {
        Self {
            transform,
            factor2: median_factor.map_or(0.0, |f| (f * f) as f32),
            use_median: u32::from(median_factor.is_some()),
            num_source: num_source as u32,
            pad: 0,
        }
    }
}

/// Where the median select stands, and the frame of the sums. Kept in sync with `FitState`
/// in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct FitState {
    /// Rounds done.
    pub round: u32,
    /// The bytes of the median's bits found so far, in place.
    pub prefix: u32,
    /// The wanted rank among the distances that share the prefix.
    pub rank: u32,
    /// Matched correspondences (counted in round 0).
    pub found: u32,
    /// The bits of the largest kept `d²` (`+inf` keeps all).
    pub keep: u32,
    /// The reference point `c` of the `u` terms: the kept source points' box centre.
    pub centre: [f32; 3],
    /// `scale_a`, a power of two: the kept points' half-width times it is below 1/4.
    pub scale_a: f32,
    /// `scale_r`, a power of two: the largest kept residual component times it is below 1/4.
    pub scale_r: f32,
    /// Padding.
    pub pad: [u32; 2],
}

impl FitState {
    /// The state before the first round: keep every match unless the rounds decide otherwise;
    /// the frame not yet set.
    pub const START: FitState = FitState {
        round: 0,
        prefix: 0,
        rank: 0,
        found: 0,
        keep: 0x7f80_0000,
        centre: [0.0; 3],
        scale_a: 1.0,
        scale_r: 1.0,
        pad: [0; 2],
    };
}

/// The 64-bit sums of one iteration ([`sum`] names them); each scaled sum is in units of
/// `1 / QUANTUM`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FitSums {
    /// The sums.
    pub sums: [i64; NUM_SUMS],
}

impl Default for FitSums {
    fn default() -> Self {
        Self {
            sums: [0; NUM_SUMS],
        }
    }
}

impl FitSums {
    /// From the shader's `(lo, hi)` words.
    pub fn from_words(w: &[u32]) -> Self {
        let mut s = Self::default();
        for (i, v) in s.sums.iter_mut().enumerate() {
            let (lo, hi) = (
                w.get(2 * i).copied().unwrap_or(0),
                w.get(2 * i + 1).copied().unwrap_or(0),
            );
            *v = ((u64::from(hi) << 32) | u64::from(lo)) as i64;
        }
        s
    }
}

/// Pass 1, one round: the histogram of byte `3 − round` of the matched distances' bits among
/// those whose higher bytes equal the prefix.
pub fn histogram(state: &FitState, matches: &[(u32, f32)], hist: &mut [u32; BINS]) {
    let shift = 24 - 8 * state.round;
    // The bits above this round's byte.
    let high = if state.round == 0 {
        0
    } else {
        u32::MAX << (shift + 8)
    };
    for &(j, d2) in matches {
        let bits = d2.to_bits();
        if j != NO_MATCH && (bits & high) == state.prefix {
            hist[((bits >> shift) & 0xff) as usize] += 1;
        }
    }
}

/// Pass 1, after each round: the bin holding the wanted rank joins the prefix; the histogram
/// is cleared for the next round; after the last round `keep = median · factor²`.
pub fn pick(p: &IcpFitParams, state: &mut FitState, hist: &mut [u32; BINS]) {
    if state.round == 0 {
        state.found = hist.iter().sum();
        state.rank = state.found / 2;
    }
    let shift = 24 - 8 * state.round;
    let mut below = 0u32;
    for (b, h) in hist.iter_mut().enumerate() {
        let n = *h;
        *h = 0;
        if state.found > 0 && below <= state.rank && state.rank < below + n {
            state.prefix |= (b as u32) << shift;
            state.rank -= below;
        }
        below += n;
    }
    state.round += 1;
    if state.round == ROUNDS && state.found > 0 {
        state.keep = (f32::from_bits(state.prefix) * p.factor2).to_bits();
    }
}

/// Pass 1 whole: the state after the four rounds (the start state when `use_median` is 0).
pub fn median(p: &IcpFitParams, matches: &[(u32, f32)]) -> FitState {
    let mut state = FitState::START;
    if p.use_median != 0 {
        let mut hist = [0u32; BINS];
        for _ in 0..ROUNDS {
            histogram(&state, matches, &mut hist);
            pick(p, &mut state, &mut hist);
        }
    }
    state
}

/// `x`, or zero below the smallest normal `f32` (what a GPU that flushes would see).
#[inline(always)]
pub fn flushed(x: f32) -> f32 {
    if x.abs() < f32::MIN_POSITIVE {
        0.0
    } else {
        x
    }
}

/// A key of `x`'s bits that orders as the numbers (negative numbers reversed below the
/// positive ones), for integer minima and maxima.
#[inline(always)]
pub fn order_key(x: f32) -> u32 {
    let b = x.to_bits();
    if b & 0x8000_0000 != 0 {
        !b
    } else {
        b | 0x8000_0000
    }
}

/// The number whose [`order_key`] is `k`.
#[inline]
pub fn from_order_key(k: u32) -> f32 {
    f32::from_bits(if k & 0x8000_0000 != 0 {
        k & 0x7fff_ffff
    } else {
        !k
    })
}

/// The `bounds` words before the pass: empty box, no residual.
pub const BOUNDS_START: [u32; BOUND_WORDS] = [u32::MAX, u32::MAX, u32::MAX, 0, 0, 0, 0, 0];

/// Whether source point `i` is a kept correspondence at `keep`.
#[inline(always)]
fn kept(matches: &[(u32, f32)], keep: f32, i: usize) -> Option<u32> {
    let (j, d2) = matches[i];
    (j != NO_MATCH && d2 <= keep).then_some(j)
}

/// Pass 2a, one point: its kept pair widens the box of the source points under the transform
/// and raises the largest residual component.
#[inline(always)]
pub fn bound(
    p: &IcpFitParams,
    keep: f32,
    source: &[[f32; 3]],
    matches: &[(u32, f32)],
    map: &[[f32; 3]],
    i: usize,
    bounds: &mut [u32; BOUND_WORDS],
) {
    let Some(j) = kept(matches, keep, i) else {
        return;
    };
    let s = transform_point(&p.transform, source[i]);
    let m = map[j as usize];
    let mut vmax = 0f32;
    for c in 0..3 {
        let k = order_key(flushed(s[c]));
        bounds[c] = bounds[c].min(k);
        bounds[3 + c] = bounds[3 + c].max(k);
        vmax = vmax.max(flushed((m[c] - s[c]).abs()));
    }
    bounds[6] = bounds[6].max(vmax.to_bits());
}

/// Pass 2a whole: the bounds of every source point's kept pair at `keep`.
pub fn bounds(
    p: &IcpFitParams,
    keep: f32,
    source: &[[f32; 3]],
    matches: &[(u32, f32)],
    map: &[[f32; 3]],
) -> [u32; BOUND_WORDS] {
    let mut b = BOUNDS_START;
    for i in 0..matches.len().min(source.len()) {
        bound(p, keep, source, matches, map, i, &mut b);
    }
    b
}

/// The largest power of two `2^k` with `x · 2^k < 1/4`, from `x`'s exponent alone (`x >= 0`):
/// 1 for zero and for values below the smallest normal.
#[inline]
pub fn quarter_scale(x: f32) -> f32 {
    let e = (x.to_bits() >> 23) & 0xff;
    if e == 0 {
        return 1.0;
    }
    // x < 2^(e - 126), so x · 2^(124 - e) < 1/4; biased exponent 251 - e.
    let biased = (251i32 - e as i32).clamp(1, 254) as u32;
    f32::from_bits(biased << 23)
}

/// Pass 2b: the frame from the bounds (the centre, `scale_a`, `scale_r`); the start frame when
/// nothing was kept.
pub fn frame(state: &mut FitState, bounds: &[u32; BOUND_WORDS]) {
    if bounds[0] > bounds[3] {
        state.centre = [0.0; 3];
        state.scale_a = 1.0;
        state.scale_r = 1.0;
        return;
    }
    let mut half = 0f32;
    for c in 0..3 {
        let (lo, hi) = (from_order_key(bounds[c]), from_order_key(bounds[3 + c]));
        let centre = 0.5 * lo + 0.5 * hi;
        state.centre[c] = centre;
        half = half.max(hi - centre).max(centre - lo);
    }
    state.scale_a = quarter_scale(half);
    state.scale_r = quarter_scale(f32::from_bits(bounds[6]));
}

/// `1.5 · 2^52`: added to an `f64` below `2^51` in magnitude, it rounds it to an integer
/// (ties to even), which then sits in the low bits of the sum's bits.
const ROUNDER: f64 = 6_755_399_441_055_744.0;

/// `x` rounded to a multiple of `1 / QUANTUM`, as that multiple; values below the smallest
/// normal `f32` count as zero. `x · QUANTUM` is the shader's `f32` product, rounded to the
/// nearest integer (ties to even) through `f64` without a branch or a saturating conversion,
/// so that loops over it vectorise; equal to `round_ties_even` for `|x| < 1/2`, which the
/// frame guarantees (every term is below 1/4).
#[inline(always)]
pub fn quantize(x: f32) -> i32 {
    ((f64::from(flushed(x) * QUANTUM) + ROUNDER).to_bits() as u32) as i32
}

/// The terms of source point `i` ([`sum`] names them): zero when unmatched; the count
/// [`sum::FOUND`] only when matched but rejected.
#[inline(always)]
pub fn terms(
    p: &IcpFitParams,
    state: &FitState,
    source: &[[f32; 3]],
    matches: &[(u32, f32)],
    map: &[[f32; 3]],
    on_plane: &[u32],
    i: usize,
) -> [i32; NUM_SUMS] {
    let mut t = [0i32; NUM_SUMS];
    if matches[i].0 == NO_MATCH {
        return t;
    }
    t[sum::FOUND] = 1;
    let Some(j) = kept(matches, f32::from_bits(state.keep), i) else {
        return t;
    };
    let s = transform_point(&p.transform, source[i]);
    let m = map[j as usize];
    let mut v = [0f32; 3];
    let mut u = [0f32; 3];
    for c in 0..3 {
        v[c] = (m[c] - s[c]) * state.scale_r;
        u[c] = (s[c] - state.centre[c]) * state.scale_a;
    }
    let off = on_plane[j as usize] == 0;
    t[sum::KEPT] = 1;
    t[sum::OFF] = i32::from(off);
    for c in 0..3 {
        t[sum::R + c] = quantize(v[c]);
        t[sum::R_OFF + c] = if off { t[sum::R + c] } else { 0 };
        t[sum::A + c] = quantize(u[c]);
        for d in 0..3 {
            t[sum::AR + 3 * c + d] = quantize(u[c] * v[d]);
        }
    }
    let mut k = sum::AA;
    for c in 0..3 {
        for d in c..3 {
            t[k] = quantize(u[c] * u[d]);
            k += 1;
        }
    }
    t
}

/// Passes 3 and 4: the sums of every source point's terms in the state's frame at its `keep`.
pub fn sums(
    p: &IcpFitParams,
    state: &FitState,
    source: &[[f32; 3]],
    matches: &[(u32, f32)],
    map: &[[f32; 3]],
    on_plane: &[u32],
) -> FitSums {
    let mut out = FitSums::default();
    for i in 0..matches.len().min(source.len()) {
        let t = terms(p, state, source, matches, map, on_plane, i);
        for (o, v) in out.sums.iter_mut().zip(t) {
            *o = o.wrapping_add(i64::from(v));
        }
    }
    out
}

/// The kept pairs in columns: first the source points under the transform (`u`) and their
/// residuals (`v`), then, once the frame is known, both scaled in place; with the plane
/// flags. The scratch of [`icp_fit_by_columns`], kept between calls so that an iteration
/// allocates nothing.
#[derive(Clone, Debug, Default)]
pub struct FitColumns {
    u: [Vec<f32>; 3],
    v: [Vec<f32>; 3],
    off: Vec<bool>,
}

/// `Σ quantize(x)` over a column, as 64-bit.
#[inline(always)]
fn column_sum(xs: &[f32]) -> i64 {
    xs.iter().map(|&x| i64::from(quantize(x))).sum()
}

/// `Σ quantize(a·b)` over two columns.
#[inline(always)]
fn product_sum(a: &[f32], b: &[f32]) -> i64 {
    a.iter()
        .zip(b)
        .map(|(&x, &y)| i64::from(quantize(x * y)))
        .sum()
}

/// Passes 2a and 3's gathering, for the CPU: each kept pair's source point under the
/// transform and its residual into the columns (one transform per pair), and the bounds
/// that [`bound`] gives, from those same values; returns the matched count and the bounds.
///
/// The pairs are compacted without a branch (every point is transformed and written at the
/// next free row, which advances only for a kept pair), and the bounds are then integer
/// minima and maxima over whole columns, which the compiler vectorises: the same words as
/// [`bound`]'s per-pair updates, since a minimum or maximum does not depend on the order
/// (the residual's over `f32::max` from zero, which skips a NaN as [`bound`]'s does).
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512dq+avx512vl+avx512bw+avx2+fma",
    "x86_64+avx2+fma"
))]
fn gather(
    p: &IcpFitParams,
    keep: f32,
    source: &[[f32; 3]],
    matches: &[(u32, f32)],
    map: &[[f32; 3]],
    on_plane: &[u32],
    cols: &mut FitColumns,
) -> (i64, [u32; BOUND_WORDS]) {
    let n = matches.len().min(source.len());
    let mut found = 0i64;
    for m in &matches[..n] {
        found += i64::from(m.0 != NO_MATCH);
    }
    let mut rows = 0;
    // Without a map nothing matched (`check` holds every match inside the map, and the plane
    // flags as long as it).
    if !map.is_empty() {
        for c in cols.u.iter_mut().chain(cols.v.iter_mut()) {
            c.resize(n, 0.0);
        }
        cols.off.resize(n, false);
        let [u0, u1, u2] = &mut cols.u;
        let [v0, v1, v2] = &mut cols.v;
        for (&(j, d2), &q) in matches[..n].iter().zip(source) {
            let is_kept = j != NO_MATCH && d2 <= keep;
            let j = if is_kept { j as usize } else { 0 };
            let s = transform_point(&p.transform, q);
            let m = map[j];
            u0[rows] = s[0];
            u1[rows] = s[1];
            u2[rows] = s[2];
            v0[rows] = m[0] - s[0];
            v1[rows] = m[1] - s[1];
            v2[rows] = m[2] - s[2];
            cols.off[rows] = on_plane[j] == 0;
            rows += usize::from(is_kept);
        }
    }
    for c in cols.u.iter_mut().chain(cols.v.iter_mut()) {
        c.truncate(rows);
    }
    cols.off.truncate(rows);
    // Plain loops: a closure or an iterator adapter would be a function of its own, compiled
    // without this function's target features and not inlined into it.
    let mut bounds = BOUNDS_START;
    let mut vmax = 0f32;
    for c in 0..3 {
        let (mut lo, mut hi) = (u32::MAX, 0u32);
        for &x in &cols.u[c] {
            let k = order_key(flushed(x));
            lo = lo.min(k);
            hi = hi.max(k);
        }
        bounds[c] = lo;
        bounds[3 + c] = hi;
        for &r in &cols.v[c] {
            vmax = vmax.max(flushed(r.abs()));
        }
    }
    bounds[6] = vmax.to_bits();
    (found, bounds)
}

/// [`sums`] by another schedule, for the CPU, on the gathered columns: `u` and `v` scaled in
/// place (the shader's `(s − c) · scale_a` and `(m − s) · scale_r`), then each sum one pass
/// over its columns, which the compiler vectorises. Integer sums do not depend on the order:
/// the same bits as [`sums`] (tested).
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512dq+avx512vl+avx512bw+avx2+fma",
    "x86_64+avx2+fma"
))]
fn sums_by_columns(state: &FitState, found: i64, cols: &mut FitColumns) -> FitSums {
    for c in 0..3 {
        for x in &mut cols.u[c] {
            *x = (*x - state.centre[c]) * state.scale_a;
        }
        for x in &mut cols.v[c] {
            *x *= state.scale_r;
        }
    }
    let mut out = FitSums::default();
    let t = &mut out.sums;
    t[sum::FOUND] = found;
    t[sum::KEPT] = cols.off.len() as i64;
    t[sum::OFF] = cols.off.iter().filter(|&&o| o).count() as i64;
    for c in 0..3 {
        t[sum::R + c] = column_sum(&cols.v[c]);
        t[sum::R_OFF + c] = cols.v[c]
            .iter()
            .zip(&cols.off)
            .map(|(&x, &o)| if o { i64::from(quantize(x)) } else { 0 })
            .sum();
        t[sum::A + c] = column_sum(&cols.u[c]);
        for d in 0..3 {
            t[sum::AR + 3 * c + d] = product_sum(&cols.u[c], &cols.v[d]);
        }
    }
    let mut k = sum::AA;
    for c in 0..3 {
        for d in c..3 {
            t[k] = product_sum(&cols.u[c], &cols.u[d]);
            k += 1;
        }
    }
    out
}

/// [`icp_fit`] for the CPU: the same sums and state, the pairs gathered once into columns.
///
/// # Errors
/// As [`icp_fit`].
pub fn icp_fit_by_columns(
    p: &IcpFitParams,
    source: &[[f32; 3]],
    matches: &[(u32, f32)],
    map: &[[f32; 3]],
    on_plane: &[u32],
    cols: &mut FitColumns,
) -> Result<(FitSums, FitState), KernelError> {
    check(source.len(), matches, map.len(), on_plane.len())?;
    let mut state = median(p, matches);
    let keep = f32::from_bits(state.keep);
    let (found, bounds) = gather(p, keep, source, matches, map, on_plane, cols);
    frame(&mut state, &bounds);
    Ok((sums_by_columns(&state, found, cols), state))
}

/// The whole kernel: the median select, the frame, then the sums; the sums with the state
/// (the median's and the frame's).
///
/// # Errors
/// [`KernelError::BadLength`] when `matches` and `source` differ in length, `on_plane` and `map`
/// do, or a match names a point beyond the map.
pub fn icp_fit(
    p: &IcpFitParams,
    source: &[[f32; 3]],
    matches: &[(u32, f32)],
    map: &[[f32; 3]],
    on_plane: &[u32],
) -> Result<(FitSums, FitState), KernelError> {
    check(source.len(), matches, map.len(), on_plane.len())?;
    let mut state = median(p, matches);
    let bounds = bounds(p, f32::from_bits(state.keep), source, matches, map);
    frame(&mut state, &bounds);
    Ok((sums(p, &state, source, matches, map, on_plane), state))
}

/// The lengths [`icp_fit`] needs.
pub fn check(
    num_source: usize,
    matches: &[(u32, f32)],
    num_map: usize,
    num_flags: usize,
) -> Result<(), KernelError> {
    if matches.len() != num_source {
        return Err(KernelError::BadLength {
            what: "icp_fit matches",
            expected: num_source,
            got: matches.len(),
        });
    }
    if num_flags != num_map {
        return Err(KernelError::BadLength {
            what: "icp_fit plane flags",
            expected: num_map,
            got: num_flags,
        });
    }
    if let Some(&(j, _)) = matches
        .iter()
        .find(|m| m.0 != NO_MATCH && m.0 as usize >= num_map)
    {
        return Err(KernelError::BadLength {
            what: "icp_fit map (a match names a point beyond it)",
            expected: j as usize + 1,
            got: num_map,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    const IDENTITY: [[f32; 4]; 3] = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ];

    fn cloud(rng: &mut SplitMix64, n: usize, span: f32) -> Vec<[f32; 3]> {
        (0..n)
            .map(|_| [0; 3].map(|_| (rng.unit() - 0.5) * span))
            .collect()
    }

    #[test]
    fn the_median_is_the_element_of_rank_half() {
        let mut rng = SplitMix64(7);
        for n in [0usize, 1, 2, 3, 4, 5, 10, 11, 100, 1001] {
            for factor in [1.0f32, 2.0, 0.5] {
                let matches: Vec<(u32, f32)> = (0..n)
                    .map(|i| {
                        // Some unmatched, some equal distances, some zero.
                        let d = match i % 7 {
                            0 => 0.0,
                            1 => 0.25,
                            _ => rng.unit() * 0.01,
                        };
                        (if i % 5 == 4 { NO_MATCH } else { i as u32 }, d)
                    })
                    .collect();
                let mut d: Vec<f32> = matches
                    .iter()
                    .filter(|m| m.0 != NO_MATCH)
                    .map(|m| m.1)
                    .collect();
                let p = IcpFitParams::new(IDENTITY, n, Some(f64::from(factor)));
                let st = median(&p, &matches);
                assert_eq!(st.found as usize, d.len());
                if d.is_empty() {
                    assert_eq!(f32::from_bits(st.keep), f32::INFINITY);
                } else {
                    let mid = d.len() / 2;
                    let want = *d.select_nth_unstable_by(mid, f32::total_cmp).1;
                    assert_eq!(st.prefix, want.to_bits(), "n {n}");
                    assert_eq!(f32::from_bits(st.keep), want * factor * factor);
                }
                let off = IcpFitParams::new(IDENTITY, n, None);
                assert_eq!(median(&off, &matches), FitState::START);
            }
        }
    }

    #[test]
    fn order_keys_order_as_the_numbers() {
        let xs = [
            f32::MIN,
            -1e30,
            -1.5,
            -f32::MIN_POSITIVE,
            -0.0,
            0.0,
            f32::MIN_POSITIVE,
            1e-20,
            1.0,
            3e38,
        ];
        for w in xs.windows(2) {
            assert!(order_key(w[0]) < order_key(w[1]), "{w:?}");
        }
        for x in xs {
            assert_eq!(from_order_key(order_key(x)).to_bits(), x.to_bits());
        }
    }

    #[test]
    fn quarter_scales_are_the_largest_powers_of_two_below_a_quarter() {
        for x in [
            f32::MIN_POSITIVE,
            1e-30,
            0.1,
            0.25,
            0.2500001,
            1.0,
            1.9999999,
            3.0,
            1e18,
            1e30,
        ] {
            let s = quarter_scale(x);
            assert!(s.is_normal() && s.to_bits() & 0x007f_ffff == 0, "{x}: {s}");
            let y = f64::from(x) * f64::from(s);
            assert!((0.125..0.25).contains(&y), "{x}: {s} gives {y}");
        }
        assert_eq!(quarter_scale(0.0), 1.0);
        assert_eq!(quarter_scale(1e-40), 1.0);
    }

    /// The f64 moments of the kept pairs about the state's centre, for comparison.
    fn f64_moments(
        source: &[[f32; 3]],
        map: &[[f32; 3]],
        matches: &[(u32, f32)],
        centre: [f32; 3],
    ) -> (i64, [f64; 3], [f64; 3], [f64; 9]) {
        let (mut kept, mut r, mut a, mut ar) = (0i64, [0f64; 3], [0f64; 3], [0f64; 9]);
        for (i, &(j, _)) in matches.iter().enumerate() {
            if j == NO_MATCH {
                continue;
            }
            let m = map[j as usize];
            kept += 1;
            for c in 0..3 {
                let v = f64::from(m[c]) - f64::from(source[i][c]);
                let u = f64::from(source[i][c]) - f64::from(centre[c]);
                r[c] += v;
                a[c] += u;
                for e in 0..3 {
                    let v = f64::from(m[e]) - f64::from(source[i][e]);
                    ar[3 * c + e] += u * v;
                }
            }
        }
        (kept, r, a, ar)
    }

    #[test]
    fn the_sums_are_the_terms_within_their_rounding() {
        let mut rng = SplitMix64(3);
        let map = cloud(&mut rng, 500, 4.0);
        let source: Vec<[f32; 3]> = map
            .iter()
            .map(|m| m.map(|v| v + (rng.unit() - 0.5) * 0.05))
            .collect();
        let on_plane: Vec<u32> = (0..map.len()).map(|j| u32::from(j % 3 == 0)).collect();
        let matches: Vec<(u32, f32)> = source
            .iter()
            .zip(&map)
            .enumerate()
            .map(|(i, (s, m))| match i % 9 {
                8 => (NO_MATCH, 0.0),
                _ => (i as u32, crate::icp_nn::dist2(*s, *m)),
            })
            .collect();
        let p = IcpFitParams::new(IDENTITY, source.len(), None);
        let (s, st) = icp_fit(&p, &source, &matches, &map, &on_plane).unwrap();
        let (kept, r, a, ar) = f64_moments(&source, &map, &matches, st.centre);
        let off = matches
            .iter()
            .filter(|m| m.0 != NO_MATCH && on_plane[m.0 as usize] == 0)
            .count() as i64;
        let q = f64::from(QUANTUM);
        assert_eq!(s.sums[sum::KEPT], kept);
        assert_eq!(s.sums[sum::FOUND], kept);
        assert_eq!(s.sums[sum::OFF], off);
        // The frame: the kept points' box (half-width about 2) and residuals (below 0.025).
        assert_eq!(st.scale_a, 1.0 / 16.0);
        assert_eq!(st.scale_r, 8.0);
        let n = kept as f64;
        let (sa, sr) = (f64::from(st.scale_a), f64::from(st.scale_r));
        for c in 0..3 {
            // Each term is off by at most half a quantum plus its f32 rounding.
            let got = s.sums[sum::R + c] as f64 / q / sr;
            assert!(
                (got - r[c]).abs() <= n * (0.5 / q / sr + 1e-9),
                "{got} {}",
                r[c]
            );
            let got = s.sums[sum::A + c] as f64 / q / sa;
            assert!(
                (got - a[c]).abs() <= n * (0.5 / q / sa + 1e-6),
                "{got} {}",
                a[c]
            );
            for e in 0..3 {
                let got = s.sums[sum::AR + 3 * c + e] as f64 / q / sa / sr;
                let want = ar[3 * c + e];
                assert!((got - want).abs() <= n * 1e-8, "{got} {want}");
            }
        }
    }

    /// The regression a review found: one far map point that matches nothing, or a
    /// correspondence distance far above the residuals, made the sums too coarse to fit.
    #[test]
    fn the_frame_follows_the_kept_pairs_not_the_map_or_the_distance() {
        let mut rng = SplitMix64(5);
        let base = cloud(&mut rng, 400, 0.15);
        let source: Vec<[f32; 3]> = base
            .iter()
            .map(|m| m.map(|v| v + (rng.unit() - 0.5) * 1e-6))
            .collect();
        let matches: Vec<(u32, f32)> = source
            .iter()
            .zip(&base)
            .enumerate()
            .map(|(i, (s, m))| (i as u32, crate::icp_nn::dist2(*s, *m)))
            .collect();
        let p = IcpFitParams::new(IDENTITY, source.len(), None);
        let plain = icp_fit(&p, &source, &matches, &base, &vec![0; base.len()]).unwrap();
        let mut far = base.clone();
        far.push([2500.0; 3]);
        let with_far = icp_fit(&p, &source, &matches, &far, &vec![0; far.len()]).unwrap();
        assert_eq!(plain, with_far);
        // The residuals (below 5e-7) are resolved to 2^-31 of themselves.
        assert_eq!(plain.1.scale_r, 2f32.powi(18));
        assert!(plain.0.sums[sum::R..sum::R + 3]
            .iter()
            .any(|v| v.abs() > 1 << 20));
    }

    #[test]
    fn the_order_of_the_points_does_not_change_a_bit() {
        let mut rng = SplitMix64(11);
        let map = cloud(&mut rng, 300, 2.0);
        let source = cloud(&mut rng, 300, 2.0);
        let on_plane = vec![0u32; map.len()];
        let matches: Vec<(u32, f32)> = (0..300)
            .map(|i| ((i * 7 % 300) as u32, rng.unit() * 0.01))
            .collect();
        let p = IcpFitParams::new(IDENTITY, 300, Some(2.0));
        let a = icp_fit(&p, &source, &matches, &map, &on_plane).unwrap();
        let (mut s2, mut m2): (Vec<_>, Vec<_>) = (source.clone(), matches.clone());
        s2.reverse();
        m2.reverse();
        assert_eq!(icp_fit(&p, &s2, &m2, &map, &on_plane).unwrap(), a);
    }

    #[test]
    fn every_term_is_within_a_quarter_at_any_scale() {
        for scale in [1e-17f32, 1e-3, 1.0, 1e3, 1e19] {
            let mut rng = SplitMix64(13);
            let map = cloud(&mut rng, 200, scale);
            let source: Vec<[f32; 3]> = map
                .iter()
                .map(|m| m.map(|v| v + (rng.unit() - 0.5) * scale * 0.1))
                .collect();
            let matches: Vec<(u32, f32)> = (0..200)
                .map(|i| (i as u32, crate::icp_nn::dist2(source[i], map[i])))
                .collect();
            let on_plane = vec![0u32; 200];
            let p = IcpFitParams::new(IDENTITY, 200, None);
            let (_, st) = icp_fit(&p, &source, &matches, &map, &on_plane).unwrap();
            for i in 0..200 {
                let t = terms(&p, &st, &source, &matches, &map, &on_plane, i);
                assert!(
                    t.iter().all(|v| v.unsigned_abs() <= 1 << 30),
                    "{scale}: {t:?}"
                );
                // Not all zero: the scales fit the data.
                assert!(t[sum::A..sum::A + 3]
                    .iter()
                    .any(|v| v.unsigned_abs() > 1 << 20));
            }
        }
    }

    #[test]
    fn quantize_rounds_half_to_even_as_the_shader() {
        let mut rng = SplitMix64(17);
        let q = QUANTUM;
        let mut xs: Vec<f32> = (0..100_000)
            .map(|_| (rng.unit() - 0.5) * 2f32.powi(-(rng.unit() * 40.0) as i32))
            .collect();
        // Ties at every scale, both signs, the flush boundary and the bound 1/2.
        for k in 0..30 {
            for t in [0.5f32, 1.5, 2.5, 1e3 + 0.5] {
                xs.push(t / q * 2f32.powi(k) / 2f32.powi(k));
                xs.push(-t / q);
            }
        }
        xs.extend([
            0.0,
            -0.0,
            1e-39,
            -1e-39,
            f32::MIN_POSITIVE,
            0.4999999,
            -0.4999999,
        ]);
        for x in xs {
            let want = (flushed(x) * q).round_ties_even() as i32;
            assert_eq!(quantize(x), want, "{x:e}");
        }
    }

    #[test]
    fn the_columns_give_the_sums_bit_for_bit() {
        let mut cols = FitColumns::default();
        for (seed, n, scale, median) in [
            (1u64, 0usize, 1.0f32, None),
            (2, 1, 1.0, Some(1.0)),
            (3, 500, 1e-17, None),
            (4, 2000, 3.0, Some(1.5)),
            (5, 3000, 1e19, Some(0.7)),
            (6, 777, 0.1, None),
        ] {
            let mut rng = SplitMix64(seed);
            let map = cloud(&mut rng, n.max(1), scale);
            let source: Vec<[f32; 3]> = map
                .iter()
                .take(n)
                .map(|m| m.map(|v| v + (rng.unit() - 0.5) * scale * 0.02))
                .collect();
            let matches: Vec<(u32, f32)> = (0..n)
                .map(|i| match i % 6 {
                    5 => (NO_MATCH, 0.0),
                    4 => (((i * 7) % map.len()) as u32, f32::NAN),
                    _ => (i as u32, crate::icp_nn::dist2(source[i], map[i])),
                })
                .collect();
            let on_plane: Vec<u32> = (0..map.len()).map(|j| u32::from(j % 3 == 1)).collect();
            // The identity, and a turn of 30 degrees about z with a shift.
            let (c, s) = (0.866_025_4f32, 0.5f32);
            let turn = [
                [c, -s, 0.0, 0.3 * scale],
                [s, c, 0.0, -0.1 * scale],
                [0.0, 0.0, 1.0, 0.02 * scale],
            ];
            for transform in [IDENTITY, turn] {
                let p = IcpFitParams::new(transform, n, median);
                let want = icp_fit(&p, &source, &matches, &map, &on_plane).unwrap();
                let got =
                    icp_fit_by_columns(&p, &source, &matches, &map, &on_plane, &mut cols).unwrap();
                assert_eq!(got, want, "seed {seed}");
            }
        }
        // No map: nothing matched, no pair kept (the scratch still holds the last call's).
        let p = IcpFitParams::new(IDENTITY, 2, None);
        let source = [[1.0f32, 2.0, 3.0]; 2];
        let matches = [(NO_MATCH, 0.0f32); 2];
        let want = icp_fit(&p, &source, &matches, &[], &[]).unwrap();
        let got = icp_fit_by_columns(&p, &source, &matches, &[], &[], &mut cols).unwrap();
        assert_eq!(got, want);
        assert_eq!(got.0.sums[sum::KEPT], 0);
    }

    #[test]
    fn sums_come_back_from_the_shaders_words() {
        let mut want = FitSums::default();
        for (k, v) in want.sums.iter_mut().enumerate() {
            *v = match k % 4 {
                0 => -1 - k as i64,
                1 => (1i64 << 40) + k as i64,
                2 => -(3i64 << 50),
                _ => k as i64,
            };
        }
        let words: Vec<u32> = want
            .sums
            .iter()
            .flat_map(|&v| [v as u64 as u32, ((v as u64) >> 32) as u32])
            .collect();
        assert_eq!(FitSums::from_words(&words), want);
        // Short input: the missing words are zero.
        assert_eq!(FitSums::from_words(&[]), FitSums::default());
    }

    #[test]
    fn subnormal_coordinates_bound_as_zero() {
        // A GPU may flush a subnormal result to zero: the bounds treat it as zero on both.
        let p = IcpFitParams::new(IDENTITY, 2, None);
        let map = [[1e-40f32, -1e-40, 0.0], [1.0, 1.0, 1.0]];
        let flushed_map = [[0.0f32; 3], [1.0, 1.0, 1.0]];
        let matches = [(0u32, 0.0f32), (1, 0.0)];
        let b = bounds(&p, f32::INFINITY, &map, &matches, &map);
        assert_eq!(
            b,
            bounds(&p, f32::INFINITY, &flushed_map, &matches, &flushed_map)
        );
        assert_eq!(from_order_key(b[0]), 0.0);
        assert_eq!(flushed(f32::MIN_POSITIVE), f32::MIN_POSITIVE);
        assert_eq!(flushed(-1e-40), 0.0);
    }

    #[test]
    fn the_frame_is_the_kept_points_box_centre_and_their_scales() {
        let source = [
            [-1.0f32, 0.0, 5.0],
            [3.0, 2.0, 5.0],
            [1.0, 1.0, 5.0],
            [50.0; 3],
        ];
        let map: Vec<[f32; 3]> = source.iter().map(|s| [s[0] + 0.01, s[1], s[2]]).collect();
        // The fourth pair is rejected (d² above keep): it must not widen the box.
        let matches = [(0u32, 1e-4f32), (1, 1e-4), (2, 1e-4), (3, 1.0)];
        let p = IcpFitParams::new(IDENTITY, 4, None);
        let mut st = FitState {
            keep: 0.5f32.to_bits(),
            ..FitState::START
        };
        frame(&mut st, &bounds(&p, 0.5, &source, &matches, &map));
        assert_eq!(st.centre, [1.0, 1.0, 5.0]);
        // Half-width 2: 2^-4; largest residual 0.01 (as f32 arithmetic gives it): 2^4.
        assert_eq!((st.scale_a, st.scale_r), (1.0 / 16.0, 16.0));
        // One kept pair: the box is its point, the scale for a zero width 1.
        let mut one = FitState::START;
        frame(
            &mut one,
            &bounds(&p, 0.5, &source[..1], &matches[..1], &map),
        );
        assert_eq!(one.centre, source[0]);
        assert_eq!(one.scale_a, 1.0);
        // None kept: the start frame.
        let mut none = FitState::START;
        frame(&mut none, &bounds(&p, 0.0, &source, &matches, &map));
        assert_eq!(none, FitState::START);
    }

    #[test]
    fn bad_lengths_are_errors() {
        let p = IcpFitParams::new(IDENTITY, 1, None);
        let one = [[0f32; 3]];
        assert!(icp_fit(&p, &one, &[], &one, &[0]).is_err());
        assert!(icp_fit(&p, &one, &[(0, 0.0)], &one, &[]).is_err());
        assert!(matches!(
            icp_fit(&p, &one, &[(1, 0.0)], &one, &[0]),
            Err(KernelError::BadLength {
                expected: 2,
                got: 1,
                ..
            })
        ));
        assert!(icp_fit(&p, &one, &[(NO_MATCH, 0.0)], &one, &[0]).is_ok());
        assert!(icp_fit(&p, &[], &[], &[], &[]).is_ok());
    }
}
