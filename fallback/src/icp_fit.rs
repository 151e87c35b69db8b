//! The sums of one ICP iteration's fit, from the correspondences of [`crate::icp_nn`]: PCL's
//! median-distance rejection and the moments that the rigid, translation-only and
//! on-a-plane fits need, in integers, so that both backends give the same bits.
//!
//! Three passes, as in `shaders/icp_fit.wgsl`:
//! 1. **The median** of the matched squared distances, as their `f32` bits (a squared distance
//!    is `>= +0`, so its bits order as the numbers): four rounds of a 256-bin `histogram` of one
//!    byte of the bits, among the distances whose higher bytes equal the prefix found so far,
//!    each followed by a `pick` of the bin that holds the wanted rank. The result is exactly
//!    the element of rank `found / 2` of the sorted distances (what `select_nth_unstable`
//!    gives). The rejection keeps a correspondence whose `d² <= median · factor²`.
//! 2. **The sums** (`sums`): every kept correspondence adds its terms, each an `f32` scaled by
//!    a power of two into `[-1/2, 1/2]` and rounded to a multiple of `2^-30` as an integer,
//!    to 64-bit integer sums ([`FitSums`]). Integer addition is associative, so the order of
//!    the additions (a workgroup's tree, a serial loop) cannot change a bit.
//! 3. **The total** (`total`): the workgroups' partial sums added up.
//!
//! The terms of a kept pair, `s'` the source point under the transform (the same `f32`
//! arithmetic as the search's, [`transform_point`]) and `m` its map point:
//! `v = (m − s') · scale_r` (the residual) and `u = (s' − c) · scale_a` (the point about the
//! reference `c`, the map's box centre). `scale_r` and `scale_a` are powers of two chosen by
//! [`FitScales::new`] so that `|v|, |u| <= 1/2` for any pair within the correspondence
//! distance of the map. A value below the smallest normal `f32` counts as zero on both
//! backends (a GPU may flush it).
//!
//! Precision: a term's rounding is at most `2^-31` of its scale: at a 0.1 m correspondence
//! distance a residual is resolved to 0.2 nm, and a point of a map 4 m wide to 2 nm.
use crate::icp_nn::{transform_point, NO_MATCH};
use crate::KernelError;

/// Number of sums in [`FitSums`].
pub const NUM_SUMS: usize = 27;
/// Terms are rounded to multiples of `1 / QUANTUM`.
pub const QUANTUM: f32 = (1u64 << 30) as f32;
/// Workgroup size of the `histogram` and `sums` passes.
pub const GROUP: u32 = 64;
/// Bins of one `histogram` round (one byte of the bits).
pub const BINS: usize = 256;
/// Rounds of the median select (four bytes).
pub const ROUNDS: u32 = 4;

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
    /// The reference point `c` of the `u` terms.
    pub centre: [f32; 3],
    /// `scale_a`, a power of two.
    pub scale_a: f32,
    /// `scale_r`, a power of two.
    pub scale_r: f32,
    /// `factor²` of the median rejection.
    pub factor2: f32,
    /// 1: reject beyond `median · factor²`; 0: keep every match.
    pub use_median: u32,
    /// Number of source points.
    pub num_source: u32,
}

/// Where the median select stands. Kept in sync with `MedianState` in the shader.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct MedianState {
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
    /// Padding.
    pub pad: [u32; 3],
}

impl MedianState {
    /// The state before the first round: keep every match unless the rounds decide otherwise.
    pub const START: MedianState = MedianState {
        round: 0,
        prefix: 0,
        rank: 0,
        found: 0,
        keep: 0x7f80_0000,
        pad: [0; 3],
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

/// The scales and reference point of an alignment (fixed while the map is).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FitScales {
    /// The reference point `c`: the map's box centre.
    pub centre: [f32; 3],
    /// `scale_a`: a power of two with `(half the box's widest side + max_dist) · scale_a <=
    /// 1/2`.
    pub scale_a: f32,
    /// `scale_r`: a power of two with `max_dist · scale_r <= 1/2`.
    pub scale_r: f32,
}

/// The largest power of two `2^k <= 1 / (2 x)` for `x > 0` (so `x · 2^k <= 1/2`).
fn scale_for(x: f64) -> Result<f32, KernelError> {
    let k = (0.5 / x).log2().floor();
    let s = (2f64).powi(k as i32);
    let s = if x * s > 0.5 { s / 2.0 } else { s };
    let f = s as f32;
    if !(x.is_finite() && x > 0.0 && f.is_normal() && f64::from(f) == s) {
        return Err(KernelError::InvalidValue {
            name: "icp_fit extent",
            value: format!("{x:?}"),
            range: "a positive extent whose scale 1/(2x) is a normal f32 power of two",
        });
    }
    Ok(f)
}

impl FitScales {
    /// Scales for a map within `lo..=hi` (finite) and correspondences up to `max_dist`.
    ///
    /// # Errors
    /// [`KernelError::InvalidValue`] when a scale is not a normal `f32` (extents beyond about
    /// `2^±125`).
    pub fn new(lo: [f32; 3], hi: [f32; 3], max_dist: f32) -> Result<Self, KernelError> {
        let max = f64::from(max_dist);
        let mut half = 0f64;
        let mut centre = [0f32; 3];
        for c in 0..3 {
            let (l, h) = (f64::from(lo[c]), f64::from(hi[c]));
            centre[c] = (0.5 * (l + h)) as f32;
            // The rounded centre may sit off the middle: the farther side counts.
            let m = f64::from(centre[c]);
            half = half.max(h - m).max(m - l);
        }
        // A pair's source point lies within max_dist (and the f32 rounding of its terms) of
        // its map point: a margin of 1/64 covers that rounding.
        Ok(Self {
            centre,
            scale_a: scale_for((half + max) * (1.0 + 1.0 / 64.0))?,
            scale_r: scale_for(max * (1.0 + 1.0 / 64.0))?,
        })
    }

    /// The parameters of one call; `median_factor` as given (its square rounded to `f32`).
    pub fn params(
        &self,
        transform: [[f32; 4]; 3],
        num_source: usize,
        median_factor: Option<f64>,
    ) -> IcpFitParams {
        IcpFitParams {
            transform,
            centre: self.centre,
            scale_a: self.scale_a,
            scale_r: self.scale_r,
            factor2: median_factor.map_or(0.0, |f| (f * f) as f32),
            use_median: u32::from(median_factor.is_some()),
            num_source: num_source as u32,
        }
    }
}

/// Pass 1, one round: the histogram of byte `3 − round` of the matched distances' bits among
/// those whose higher bytes equal the prefix.
pub fn histogram(state: &MedianState, matches: &[(u32, f32)], hist: &mut [u32; BINS]) {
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
pub fn pick(p: &IcpFitParams, state: &mut MedianState, hist: &mut [u32; BINS]) {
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
pub fn median(p: &IcpFitParams, matches: &[(u32, f32)]) -> MedianState {
    let mut state = MedianState::START;
    if p.use_median != 0 {
        let mut hist = [0u32; BINS];
        for _ in 0..ROUNDS {
            histogram(&state, matches, &mut hist);
            pick(p, &mut state, &mut hist);
        }
    }
    state
}

/// `x` rounded to a multiple of `1 / QUANTUM`, as that multiple; values below the smallest
/// normal `f32` count as zero.
#[inline]
pub fn quantize(x: f32) -> i32 {
    if x.abs() < f32::MIN_POSITIVE {
        return 0;
    }
    (x * QUANTUM).round_ties_even() as i32
}

/// The terms of source point `i` ([`sum`] names them): zero when unmatched; the count
/// [`sum::FOUND`] only when matched but rejected.
pub fn terms(
    p: &IcpFitParams,
    keep: f32,
    source: &[[f32; 3]],
    matches: &[(u32, f32)],
    map: &[[f32; 3]],
    on_plane: &[u32],
    i: usize,
) -> [i32; NUM_SUMS] {
    let mut t = [0i32; NUM_SUMS];
    let (j, d2) = matches[i];
    if j == NO_MATCH {
        return t;
    }
    t[sum::FOUND] = 1;
    if d2.is_nan() || d2 > keep {
        return t;
    }
    let s = transform_point(&p.transform, source[i]);
    let m = map[j as usize];
    let mut v = [0f32; 3];
    let mut u = [0f32; 3];
    for c in 0..3 {
        v[c] = (m[c] - s[c]) * p.scale_r;
        u[c] = (s[c] - p.centre[c]) * p.scale_a;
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

/// Passes 2 and 3: the sums of every source point's terms at `keep` (the median state's).
pub fn sums(
    p: &IcpFitParams,
    state: &MedianState,
    source: &[[f32; 3]],
    matches: &[(u32, f32)],
    map: &[[f32; 3]],
    on_plane: &[u32],
) -> FitSums {
    let keep = f32::from_bits(state.keep);
    let mut out = FitSums::default();
    for i in 0..matches.len().min(source.len()) {
        let t = terms(p, keep, source, matches, map, on_plane, i);
        for (o, v) in out.sums.iter_mut().zip(t) {
            *o = o.wrapping_add(i64::from(v));
        }
    }
    out
}

/// The whole kernel: the median select, then the sums.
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
) -> Result<FitSums, KernelError> {
    check(source.len(), matches, map.len(), on_plane.len())?;
    let state = median(p, matches);
    Ok(sums(p, &state, source, matches, map, on_plane))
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
                let p = FitScales::new([0.0; 3], [1.0; 3], 0.1).unwrap().params(
                    IDENTITY,
                    n,
                    Some(f64::from(factor)),
                );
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
                let off = p.params_without_median();
                assert_eq!(median(&off, &matches), MedianState::START);
            }
        }
    }

    impl IcpFitParams {
        fn params_without_median(&self) -> Self {
            Self {
                use_median: 0,
                factor2: 0.0,
                ..*self
            }
        }
    }

    #[test]
    fn the_sums_are_the_terms_within_their_rounding() {
        let mut rng = SplitMix64(3);
        let max = 0.1f32;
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
        let (lo, hi) = crate::icp_nn::bounds(&map);
        let sc = FitScales::new(lo, hi, max).unwrap();
        let p = sc.params(IDENTITY, source.len(), None);
        let s = icp_fit(&p, &source, &matches, &map, &on_plane).unwrap();
        // The same moments in f64.
        let (mut kept, mut off, mut r, mut a, mut ar) =
            (0i64, 0i64, [0f64; 3], [0f64; 3], [0f64; 9]);
        for (i, &(j, _)) in matches.iter().enumerate() {
            if j == NO_MATCH {
                continue;
            }
            kept += 1;
            off += i64::from(on_plane[j as usize] == 0);
            for c in 0..3 {
                let v = f64::from(map[i][c]) - f64::from(source[i][c]);
                let u = f64::from(source[i][c]) - f64::from(sc.centre[c]);
                r[c] += v;
                a[c] += u;
                for e in 0..3 {
                    let v = f64::from(map[i][e]) - f64::from(source[i][e]);
                    ar[3 * c + e] += u * v;
                }
            }
        }
        let q = f64::from(QUANTUM);
        assert_eq!(s.sums[sum::KEPT], kept);
        assert_eq!(s.sums[sum::FOUND], kept);
        assert_eq!(s.sums[sum::OFF], off);
        let n = kept as f64;
        let (sa, sr) = (f64::from(sc.scale_a), f64::from(sc.scale_r));
        for c in 0..3 {
            // Each term is off by at most half a quantum plus its f32 rounding.
            let got = s.sums[sum::R + c] as f64 / q / sr;
            assert!(
                (got - r[c]).abs() <= n * (0.5 / q / sr + 1e-7),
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
                assert!((got - want).abs() <= n * 1e-7, "{got} {want}");
            }
        }
        // Every term within 1/2: no term is clipped.
        for i in 0..source.len() {
            let t = terms(&p, f32::INFINITY, &source, &matches, &map, &on_plane, i);
            assert!(t.iter().all(|v| v.unsigned_abs() <= 1 << 29), "{t:?}");
        }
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
        let (lo, hi) = crate::icp_nn::bounds(&map);
        let p = FitScales::new(lo, hi, 0.1)
            .unwrap()
            .params(IDENTITY, 300, Some(2.0));
        let a = icp_fit(&p, &source, &matches, &map, &on_plane).unwrap();
        let (mut s2, mut m2): (Vec<_>, Vec<_>) = (source.clone(), matches.clone());
        s2.reverse();
        m2.reverse();
        assert_eq!(icp_fit(&p, &s2, &m2, &map, &on_plane).unwrap(), a);
    }

    #[test]
    fn scales_are_powers_of_two_that_bound_the_terms() {
        for (lo, hi, max) in [
            ([0.0f32; 3], [0.0f32; 3], 1e-18f32),
            ([-1e18; 3], [1e18; 3], 1e18),
            ([0.0; 3], [4.0, 1.0, 2.0], 0.1),
            ([5.0; 3], [5.0; 3], 0.05),
        ] {
            let s = FitScales::new(lo, hi, max).unwrap();
            for x in [s.scale_a, s.scale_r] {
                assert!(x.is_normal() && x.to_bits() & 0x007f_ffff == 0, "{x}");
            }
            assert!(f64::from(max) * f64::from(s.scale_r) <= 0.5);
            assert!(f64::from(max) * f64::from(s.scale_r) > 0.2);
        }
        assert!(FitScales::new([0.0; 3], [0.0; 3], 1e-40).is_err());
    }

    #[test]
    fn bad_lengths_are_errors() {
        let p = FitScales::new([0.0; 3], [1.0; 3], 0.1)
            .unwrap()
            .params(IDENTITY, 1, None);
        let one = [[0f32; 3]];
        assert!(icp_fit(&p, &one, &[], &one, &[0]).is_err());
        assert!(icp_fit(&p, &one, &[(0, 0.0)], &one, &[]).is_err());
        assert!(icp_fit(&p, &one, &[(1, 0.0)], &one, &[0]).is_err());
        assert!(icp_fit(&p, &one, &[(NO_MATCH, 0.0)], &one, &[0]).is_ok());
        assert!(icp_fit(&p, &[], &[], &[], &[]).is_ok());
    }
}
