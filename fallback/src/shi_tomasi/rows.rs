//! The CPU detector row by row: the four passes of [`super`] fused into one sweep down the image,
//! with the same integers and the same candidates as the pass-by-pass
//! [`candidates_in_bands`](super::candidates_in_bands) (tested on every accepted block size,
//! image shape, region of interest and mask).
//!
//! Each image row is visited once. Its gradient products enter a ring of `block_size` rows
//! (three planes `Ix², Ix·Iy, Iy²`, no padding lane) and slide the vertical window sums (add the
//! row entering the window, subtract the one it replaces in the ring); the horizontal sums and
//! the scores of the row follow; the row above it is then selected against the 3x3 maximum of
//! the three score rows kept. Everything a row touches is `(block_size + 12) · width` words, in
//! the first-level cache for the paper's images, where the bands re-read their buffers through
//! the second level and compute their overlap twice.
//!
//! Reflection at the top and bottom borders: output row `y` sums the gradient rows
//! `reflect101(y - anchor + k)`, `k < block_size`. The sweep walks the *virtual* rows
//! `j = -anchor, …, height - anchor + block_size - 2` and computes the gradients of image row
//! `reflect101(j)` for each, so that every window is a plain run of `block_size` consecutive
//! virtual rows and slides without a special case (a few border rows are computed twice).

use super::{
    allowed, check_len, reflect101, resize, score_branchless, Candidate, ShiTomasiParams,
    ShiTomasiScratch, DIRECT_BOX_MAX, QUALITY_SHIFT,
};
use crate::KernelError;

/// Largest `|Ix|` or `|Iy|` of the 3x3 Sobel on 8-bit pixels.
const MAX_GRADIENT: u64 = 4 * 255;

/// True when every window sum of `block_size` satisfies `A + C < 2^26`, the range in which
/// [`score_f64`] is exact: `A + C <= block_size² · 2 · 1020²`. Holds up to `block_size = 5`,
/// the paper's and OpenCV's default.
pub fn f64_score_exact(block_size: u32) -> bool {
    let bs = u64::from(block_size);
    bs * bs * 2 * MAX_GRADIENT * MAX_GRADIENT < 1 << 26
}

/// [`score`](super::score) in `f64` arithmetic, exact when `a, c >= 0`, `b² <= a·c` and
/// `a + c < 2^26` (equal to it there: tested).
///
/// Why: `d = (a - c)² + 4b² <= (a + c)² < 2^52` is an exact `f64`, and the correctly rounded
/// root of an integer `d < 2^52` never rounds up to the next integer: below `n <= 2^26` the true
/// root of `d <= n² - 1` is more than `1 / (2n) >= 2^-27` short of `n`, at least one unit in the
/// last place of the doubles there. So the truncated root is `floor(sqrt(d))`, with no correction
/// step, in a loop of `f64` lanes the vector unit runs.
#[inline]
pub fn score_f64(a: i32, b: i32, c: i32) -> u32 {
    let (af, bf, cf) = (f64::from(a), f64::from(b), f64::from(c));
    let amc = af - cf;
    let d = amc * amc + 4.0 * bf * bf;
    let r = d.sqrt() as i32;
    (a + c - r).max(0) as u32
}

/// Rows the sweep keeps of scores and of their 3-wide maxima: the row being selected and the
/// rows above and below it.
const SCORE_RING: usize = 3;

/// The sweep's buffers, a few rows each (see the module docs).
#[derive(Default, Debug)]
pub(super) struct RowBuffers {
    /// Ring of `block_size` gradient rows, three planes of `width` each per row.
    grad: Vec<i32>,
    /// Vertical window sums, three planes.
    vsum: Vec<i32>,
    /// Horizontal window sums of the current row, three planes.
    hsum: Vec<i32>,
    /// The Sobel's column sums of the current row: `r0 + 2·r1 + r2` and `r2 - r0`.
    cols: Vec<i32>,
    /// Ring of score rows.
    scores: Vec<u32>,
    /// Ring of 3-wide maxima of the score rows.
    maxima: Vec<u32>,
    /// Per-column flags of the row being selected (1: candidate before the ROI and mask test).
    flags: Vec<u8>,
}

/// The row-by-row detector behind [`candidates`](super::candidates); same contract.
pub(super) fn candidates_rows(
    p: &ShiTomasiParams,
    img: &[u8],
    mask: &[u8],
    scratch: &mut ShiTomasiScratch,
) -> Result<u32, KernelError> {
    p.validate()?;
    check_len("image", p.len(), img.len())?;
    if p.use_mask != 0 {
        check_len("mask", p.len(), mask.len())?;
    }
    let (w, h) = (p.width as usize, p.height as i32);
    let bs = p.block_size as usize;
    let anchor = p.block_size as i32 / 2;
    let b = &mut scratch.rows;
    let fast_score = f64_score_exact(p.block_size);
    resize(&mut b.grad, bs * 3 * w, 0);
    resize(&mut b.vsum, 3 * w, 0);
    resize(&mut b.hsum, 3 * w, 0);
    resize(&mut b.cols, 2 * w, 0);
    resize(&mut b.scores, SCORE_RING * w, 0);
    resize(&mut b.maxima, SCORE_RING * w, 0);
    resize(&mut b.flags, w.next_multiple_of(8), 0);
    let cands = &mut scratch.candidates;
    cands.clear();
    b.vsum.fill(0);

    // Virtual row j's gradients into its ring slot, sliding the vertical sums.
    let enter = |b: &mut RowBuffers, j: i32, first: bool| {
        let r = reflect101(j, h);
        let row = |y: i32| {
            let y = reflect101(y, h) as usize;
            &img[y * w..y * w + w]
        };
        let slot = (j + anchor) as usize % bs;
        let g = &mut b.grad[slot * 3 * w..(slot + 1) * 3 * w];
        gradient_row(
            row(r - 1),
            row(r),
            row(r + 1),
            &mut b.cols,
            g,
            &mut b.vsum,
            first,
        );
    };
    let mut max = 0u32;
    let (roi_x0, roi_x1) = (p.roi_x0 as usize, (p.roi_x1 as usize).min(w));
    for y in 0..h {
        if y == 0 {
            for j in -anchor..-anchor + bs as i32 {
                enter(b, j, true);
            }
        } else {
            enter(b, y - anchor + bs as i32 - 1, false);
        }
        // Horizontal sums and scores of row y.
        let ring = y as usize % SCORE_RING;
        for plane in 0..3 {
            let (v, s) = (
                &b.vsum[plane * w..(plane + 1) * w],
                &mut b.hsum[plane * w..(plane + 1) * w],
            );
            horizontal_sum(v, s, bs as i32);
        }
        let out = &mut b.scores[ring * w..(ring + 1) * w];
        {
            let (xx, rest) = b.hsum.split_at(w);
            let (xy, yy) = rest.split_at(w);
            if fast_score {
                scores_row_f64(xx, xy, yy, out);
            } else {
                scores_row_i64(xx, xy, yy, out);
            }
        }
        // The maximum over the row's allowed pixels, as pass 3.
        if y as u32 >= p.roi_y0 && (y as u32) < p.roi_y1 && roi_x0 < roi_x1 {
            let part = &out[roi_x0..roi_x1];
            let m = if p.use_mask == 0 {
                part.iter().copied().max().unwrap_or(0)
            } else {
                let base = y as usize * w;
                part.iter()
                    .zip(&mask[base + roi_x0..base + roi_x1])
                    .map(|(&v, &k)| if k != 0 { v } else { 0 })
                    .max()
                    .unwrap_or(0)
            };
            max = max.max(m);
        }
        let mrow = &mut b.maxima[ring * w..(ring + 1) * w];
        row_maxima(out, mrow);
        // Row y - 1 has its rows above and below now; select it against the maximum so far
        // (at most the image's: a superset, narrowed at the end).
        if y >= 2 {
            select_row(p, b, mask, y - 1, max, cands);
        }
    }
    cands.retain(|c| super::above_threshold(c.score, max, p.quality_fp));
    if cands.len() > p.max_candidates as usize {
        return Err(KernelError::OutOfRange {
            name: "candidates",
            value: cands.len() as i64,
            range: "0..=max_candidates",
        });
    }
    Ok(max)
}

/// One gradient row from the image rows above, at and below it (`r0, r1, r2`): the products
/// `Ix², Ix·Iy, Iy²` into the three planes of `g`, and the vertical sums `v` slid by them
/// (`v += new`, and `v -= old` unless `first`: `g` held the row leaving the window).
///
/// The Sobel separated: column sums `c = r0 + 2·r1 + r2` and differences `e = r2 - r0`, then
/// `Ix = c[x+1] - c[x-1]` and `Iy = e[x-1] + 2·e[x] + e[x+1]` (the same integers as the 3x3
/// form of pass 1); reflect-101 at the two end columns.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512dq+avx512vl+avx512bw+avx2+fma",
    "x86_64+avx2+fma"
))]
fn gradient_row(
    r0: &[u8],
    r1: &[u8],
    r2: &[u8],
    cols: &mut [i32],
    g: &mut [i32],
    v: &mut [i32],
    first: bool,
) {
    let w = r1.len();
    let (c, e) = cols.split_at_mut(w);
    for ((((c, e), &a), &m), &z) in c.iter_mut().zip(e.iter_mut()).zip(r0).zip(r1).zip(r2) {
        let (a, m, z) = (i32::from(a), i32::from(m), i32::from(z));
        *c = a + 2 * m + z;
        *e = z - a;
    }
    let (gxx, rest) = g.split_at_mut(w);
    let (gxy, gyy) = rest.split_at_mut(w);
    let (vxx, rest) = v.split_at_mut(w);
    let (vxy, vyy) = rest.split_at_mut(w);
    let at = |x: usize, xm: usize, xp: usize| {
        let dx = c[xp] - c[xm];
        let dy = e[xm] + 2 * e[x] + e[xp];
        [dx * dx, dx * dy, dy * dy]
    };
    // The products: interior columns as one loop over shifted slices, the ends reflected.
    if w >= 3 {
        let n = w - 2;
        let (cl, cr) = (&c[..n], &c[2..]);
        let (el, em, er) = (&e[..n], &e[1..n + 1], &e[2..]);
        let (oxx, oxy, oyy) = (&mut gxx[1..n + 1], &mut gxy[1..n + 1], &mut gyy[1..n + 1]);
        let (vx, vm, vy) = (&mut vxx[1..n + 1], &mut vxy[1..n + 1], &mut vyy[1..n + 1]);
        for i in 0..n {
            let dx = cr[i] - cl[i];
            let dy = el[i] + 2 * em[i] + er[i];
            let (p, q, s) = (dx * dx, dx * dy, dy * dy);
            if first {
                vx[i] += p;
                vm[i] += q;
                vy[i] += s;
            } else {
                vx[i] += p - oxx[i];
                vm[i] += q - oxy[i];
                vy[i] += s - oyy[i];
            }
            oxx[i] = p;
            oxy[i] = q;
            oyy[i] = s;
        }
    }
    let ends: &[usize] = if w == 1 { &[0] } else { &[0, w - 1] };
    for &x in ends {
        let xm = reflect101(x as i32 - 1, w as i32) as usize;
        let xp = reflect101(x as i32 + 1, w as i32) as usize;
        let [p, q, s] = at(x, xm, xp);
        if first {
            vxx[x] += p;
            vxy[x] += q;
            vyy[x] += s;
        } else {
            vxx[x] += p - gxx[x];
            vxy[x] += q - gxy[x];
            vyy[x] += s - gyy[x];
        }
        gxx[x] = p;
        gxy[x] = q;
        gyy[x] = s;
    }
}

/// Horizontal window sums of one plane's row, reflect-101 at its ends: direct shifted adds for a
/// window of up to [`DIRECT_BOX_MAX`] columns, sliding beyond (as pass 3). Compiled also for
/// AVX-512 and AVX2.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512dq+avx512vl+avx512bw+avx2+fma",
    "x86_64+avx2+fma"
))]
fn horizontal_sum(row: &[i32], out: &mut [i32], bs: i32) {
    let w = row.len() as i32;
    let anchor = bs / 2;
    let reflected = |start: i32| -> i32 {
        (start..start + bs)
            .map(|k| row[reflect101(k, w) as usize])
            .sum()
    };
    if bs <= DIRECT_BOX_MAX && w >= bs {
        let inner = anchor as usize..(w - bs + anchor + 1) as usize;
        let n = inner.len();
        let o = &mut out[inner];
        if bs == 1 {
            o.copy_from_slice(&row[..n]);
        } else {
            // The first two columns in one pass (a copy and an add would call memcpy).
            for ((a, &l), &r) in o.iter_mut().zip(&row[..n]).zip(&row[1..n + 1]) {
                *a = l + r;
            }
        }
        for k in 2..bs as usize {
            for (a, &r) in o.iter_mut().zip(&row[k..k + n]) {
                *a += r;
            }
        }
        for x in (0..anchor).chain(w - bs + anchor + 1..w) {
            out[x as usize] = reflected(x - anchor);
        }
    } else {
        let mut s = reflected(-anchor);
        out[0] = s;
        for x in 1..w {
            let (enter, leave) = (x - anchor + bs - 1, x - 1 - anchor);
            s += row[reflect101(enter, w) as usize] - row[reflect101(leave, w) as usize];
            out[x as usize] = s;
        }
    }
}

/// [`score_f64`] of each window sum (planes `xx, xy, yy`), compiled also for AVX-512 and AVX2.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512dq+avx512vl+avx512bw+avx2+fma",
    "x86_64+avx2+fma"
))]
fn scores_row_f64(xx: &[i32], xy: &[i32], yy: &[i32], out: &mut [u32]) {
    for (((o, &a), &b), &c) in out.iter_mut().zip(xx).zip(xy).zip(yy) {
        *o = score_f64(a, b, c);
    }
}

/// [`score_branchless`] of each window sum, for block sizes beyond [`f64_score_exact`].
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512dq+avx512vl+avx512bw+avx2+fma",
    "x86_64+avx2+fma"
))]
fn scores_row_i64(xx: &[i32], xy: &[i32], yy: &[i32], out: &mut [u32]) {
    for (((o, &a), &b), &c) in out.iter_mut().zip(xx).zip(xy).zip(yy) {
        *o = score_branchless(a, b, c);
    }
}

/// `out[x] = max(s[x - 1], s[x], s[x + 1])` for the interior columns (the ends are never
/// selected; they get 0). Compiled also for AVX-512 and AVX2.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512dq+avx512vl+avx512bw+avx2+fma",
    "x86_64+avx2+fma"
))]
fn row_maxima(s: &[u32], out: &mut [u32]) {
    let w = s.len();
    if w < 3 {
        out.fill(0);
        return;
    }
    out[0] = 0;
    out[w - 1] = 0;
    let n = w - 2;
    for (((o, &a), &b), &c) in out[1..n + 1]
        .iter_mut()
        .zip(&s[..n])
        .zip(&s[1..n + 1])
        .zip(&s[2..])
    {
        *o = a.max(b).max(c);
    }
}

/// Pass 4 for row `y` (`1 <= y < height - 1`): appends its allowed pixels, away from the border
/// columns, whose score passes the quality threshold of `max` and is not below its 3x3 block's
/// maximum, in column order. The test runs as a flag per column (a loop the vector unit runs),
/// then the set flags are visited eight at a time.
fn select_row(
    p: &ShiTomasiParams,
    b: &mut RowBuffers,
    mask: &[u8],
    y: i32,
    max: u32,
    out: &mut Vec<Candidate>,
) {
    let (w, yu) = (p.width as usize, y as u32);
    if yu < p.roi_y0 || yu >= p.roi_y1 || w < 3 {
        return;
    }
    let x0 = (p.roi_x0 as usize).max(1);
    let x1 = (p.roi_x1 as usize).min(w - 1);
    if x0 >= x1 {
        return;
    }
    let threshold = ((u64::from(max) * u64::from(p.quality_fp)) >> QUALITY_SHIFT) as u32;
    let ring = |r: i32| (r as usize % SCORE_RING) * w;
    let (up, mid, down) = (ring(y - 1), ring(y), ring(y + 1));
    let s = &b.scores[mid + x0..mid + x1];
    let (mu, mm, md) = (
        &b.maxima[up + x0..up + x1],
        &b.maxima[mid + x0..mid + x1],
        &b.maxima[down + x0..down + x1],
    );
    let n = x1 - x0;
    // Flags padded with zeros to whole words, visited eight at a time.
    let flags = &mut b.flags[..n.next_multiple_of(8)];
    flags[n..].fill(0);
    flag_row(s, mu, mm, md, threshold, &mut flags[..n]);
    // Room for the row, growing by at most what the rest of the image could still add.
    if out.capacity() - out.len() < n {
        let rest = (p.height as usize - yu as usize) * w;
        out.reserve_exact(out.len().max(n).min(rest));
    }
    for i in crate::image::set_flags(flags) {
        let x = (x0 + i) as u32;
        if p.use_mask == 0 || allowed(p, mask, x, yu) {
            out.push(Candidate {
                score: s[i],
                index: yu * p.width + x,
            });
        }
    }
}

/// `f[x] = 1` where `s[x] > threshold` and `s[x]` is at least the largest of `a[x], m[x], d[x]`
/// (the 3-wide maxima of the rows above, at and below), else 0. Compiled also for AVX-512 and
/// AVX2.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512dq+avx512vl+avx512bw+avx2+fma",
    "x86_64+avx2+fma"
))]
fn flag_row(s: &[u32], a: &[u32], m: &[u32], d: &[u32], threshold: u32, f: &mut [u8]) {
    for ((((f, &v), &a), &m), &d) in f.iter_mut().zip(s).zip(a).zip(m).zip(d) {
        *f = u8::from((v > threshold) & (v >= a.max(m).max(d)));
    }
}

#[cfg(test)]
mod tests {
    use super::super::{candidates_in_bands, score};
    use super::*;

    #[test]
    fn the_f64_score_is_exact_where_it_is_used() {
        assert!(f64_score_exact(5) && !f64_score_exact(6) && f64_score_exact(1));
        // The largest window sums of block size 5 and values around perfect squares there.
        let top = (25 * 2 * MAX_GRADIENT * MAX_GRADIENT) as i64;
        assert!(top < 1 << 26);
        let mut cases = vec![(0, 0, 0), (1, 0, 0), (0, 0, 1), (1, 1, 1)];
        for n in [
            1i64,
            2,
            3,
            1000,
            4095,
            4096,
            1 << 20,
            (1 << 25) - 1,
            top / 2,
        ] {
            for a in [n * n % top, n, top - n, top / 2 + n] {
                for c in [0, a / 3, top - a - 1] {
                    if a < 0 || c < 0 || a + c >= 1 << 26 {
                        continue;
                    }
                    for bb in [0, (a * c).isqrt(), (a * c).isqrt() / 2, 1] {
                        if bb * bb <= a * c {
                            cases.push((a as i32, bb as i32, c as i32));
                            cases.push((a as i32, -bb as i32, c as i32));
                        }
                    }
                }
            }
        }
        // d = (a - c)² + 4b² right at and beside perfect squares m², for m up to 2^26.
        for m in [2i64, 3, 1 << 12, (1 << 25) + 1, (1 << 26) - 1] {
            for delta in [-1i64, 0, 1] {
                let t = m * m + delta;
                // (a - c)² = t with b = 0 when t is a square: a = isqrt(t), c = 0.
                let r = t.isqrt();
                if r * r == t && r < 1 << 26 {
                    cases.push((r as i32, 0, 0));
                }
                // b = (m - 1) / 2 ... a mixed case: a = c, 4b² = t needs t a multiple of 4.
                if t % 4 == 0 {
                    let bb = (t / 4).isqrt();
                    if 4 * bb * bb == t && 2 * bb < 1 << 26 {
                        cases.push((bb as i32, bb as i32, bb as i32));
                    }
                }
            }
        }
        let mut rng = crate::rng::SplitMix64(3);
        for _ in 0..200_000 {
            let a = (rng.next() % (top as u64)) as i64;
            let c = (rng.next() % (((1i64 << 26) - a) as u64)) as i64;
            let lim = (a * c).isqrt();
            let bb = (rng.next() % (lim as u64 + 1)) as i64;
            cases.push((a as i32, bb as i32, c as i32));
        }
        for (a, b, c) in cases {
            assert_eq!(score_f64(a, b, c), score(a, b, c), "{a} {b} {c}");
        }
    }

    /// Images that exercise every branch: noise, binary blocks, flat regions, plateaus.
    fn image(rng: &mut crate::rng::SplitMix64, w: u32, h: u32, kind: u64) -> Vec<u8> {
        (0..w * h)
            .map(|i| match kind % 4 {
                0 => rng.next() as u8,
                1 => (rng.next() % 2) as u8 * 255,
                2 => ((i % w / 3 + i / w / 3) % 2) as u8 * 200,
                _ => (rng.next() % 3) as u8,
            })
            .collect()
    }

    /// The sweep against the pass-by-pass bands over the whole accepted parameter space: every
    /// block size 1..=31, images from 1x1 up to wider and taller than the windows, regions of
    /// interest, masks, quality levels from the smallest to 1.
    #[test]
    fn the_row_sweep_equals_the_passes() {
        let mut rng = crate::rng::SplitMix64(11);
        let mut found = 0usize;
        for case in 0..700u64 {
            let bs = 1 + (case % 31) as u32;
            let (w, h) = match case % 7 {
                0 => (1 + (rng.next() % 4) as u32, 1 + (rng.next() % 4) as u32),
                1 => (1, 1 + (rng.next() % 40) as u32),
                2 => (1 + (rng.next() % 40) as u32, 1),
                3 => (bs + (rng.next() % 5) as u32, bs + (rng.next() % 5) as u32),
                _ => (2 + (rng.next() % 70) as u32, 2 + (rng.next() % 50) as u32),
            };
            let img = image(&mut rng, w, h, case / 7);
            let mask: Vec<u8> = (0..w * h)
                .map(|_| u8::from(!rng.next().is_multiple_of(4)))
                .collect();
            let quality_fp = match case % 5 {
                0 => 1,
                1 => 1 << QUALITY_SHIFT,
                _ => 1 + (rng.next() % (1 << 22)) as u32,
            };
            let roi = case % 3 == 0;
            let p = ShiTomasiParams {
                width: w,
                height: h,
                block_size: bs,
                quality_fp,
                roi_x0: if roi {
                    (rng.next() % u64::from(w)) as u32
                } else {
                    0
                },
                roi_y0: if roi {
                    (rng.next() % u64::from(h)) as u32
                } else {
                    0
                },
                roi_x1: if roi {
                    1 + (rng.next() % u64::from(w)) as u32
                } else {
                    w
                },
                roi_y1: if roi {
                    1 + (rng.next() % u64::from(h)) as u32
                } else {
                    h
                },
                use_mask: u32::from(case % 4 == 1),
                max_candidates: w * h,
                band_y0: 0,
                band_y1: h,
                cov_y0: 0,
                cov_y1: h,
                scores_y0: 0,
                _pad: 0,
            };
            let mut a = ShiTomasiScratch::default();
            let mut r = ShiTomasiScratch::default();
            let want = candidates_in_bands(&p, &img, &mask, &mut a, 32).unwrap();
            let got = candidates_rows(&p, &img, &mask, &mut r).unwrap();
            assert_eq!(got, want, "case {case} {p:?}");
            assert_eq!(r.candidates(), a.candidates(), "case {case} {p:?}");
            found += a.candidates().len();
        }
        assert!(found > 5000, "{found}");
    }

    /// The paper's image size and default block size, the extremes of the block size and both
    /// sides of the `f64` score's range, reusing one scratch across block sizes.
    #[test]
    fn the_row_sweep_equals_the_passes_at_full_size() {
        let mut rng = crate::rng::SplitMix64(5);
        let (w, h) = (640u32, 480u32);
        // Blocks of 16x16 pixels at random levels, with a little noise on top.
        let levels: Vec<u8> = (0..40 * 30).map(|_| rng.next() as u8).collect();
        let img: Vec<u8> = (0..w * h)
            .map(|i| {
                let (x, y) = (i % w, i / w);
                levels[(y / 16 * 40 + x / 16) as usize].saturating_add((rng.next() % 8) as u8)
            })
            .collect();
        let mut r = ShiTomasiScratch::default();
        for bs in [1, 3, 5, 6, 7, 31] {
            let p = ShiTomasiParams {
                width: w,
                height: h,
                block_size: bs,
                quality_fp: (0.01 * f64::from(1u32 << QUALITY_SHIFT)) as u32,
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
            };
            let mut a = ShiTomasiScratch::default();
            let want = candidates_in_bands(&p, &img, &[], &mut a, 32).unwrap();
            assert_eq!(
                candidates_rows(&p, &img, &[], &mut r).unwrap(),
                want,
                "bs {bs}"
            );
            assert_eq!(r.candidates(), a.candidates(), "bs {bs}");
            // A 1x1 window's tensor is singular: every score is 0 and nothing passes.
            assert!((a.candidates().len() > 100) == (bs > 1), "bs {bs}");
        }
    }
}
