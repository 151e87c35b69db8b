//! The blur check (paper Section 2.1 and Fig. 2): Marziliano et al.'s no-reference blur metric,
//! the mean width of the image's edges, per axis.
//!
//! An edge pixel is a local maximum of the intensity difference along a row (for the horizontal
//! axis) or a column (vertical axis) whose step is at least [`EDGE_STEP`] grey levels; its width
//! is the distance between the intensity extrema on either side, found by walking away from it
//! while the profile keeps rising (or falling). A blurred image has wider edges. Because a
//! scene's own edge width depends on its content, the pipeline compares each frame with the
//! median of the recent sharp frames ([`BlurCheck`]): a pair is blurry when its width exceeds
//! that median by the configured factor (Appendix A's blur threshold, 1.1–1.5).

use std::collections::VecDeque;

use crate::fallback::GrayImage;

/// Smallest intensity step `|I(x+1) − I(x−1)|` of an edge, grey levels.
pub const EDGE_STEP: i32 = 24;
/// Widths are capped here, pixels (a flat ramp is not an edge).
pub const MAX_WIDTH: u32 = 24;

/// Mean edge widths of an image, pixels.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct EdgeWidth {
    /// Along rows (vertical edges).
    pub horizontal: f64,
    /// Along columns (horizontal edges).
    pub vertical: f64,
    /// Edges measured in all.
    pub edges: usize,
}

impl EdgeWidth {
    /// The larger of the two axes: motion blur widens one axis, defocus both.
    pub fn worst(&self) -> f64 {
        self.horizontal.max(self.vertical)
    }
}

/// Buffers of the edge-width measurement, kept by [`BlurCheck`] so that a stream of frames
/// allocates once: one profile's absolute steps, edge flags and rise / fall flags, and the
/// transposed columns.
#[derive(Clone, Debug, Default)]
pub struct EdgeScratch {
    steps: Vec<i16>,
    flags: Vec<u8>,
    rise: Vec<u8>,
    fall: Vec<u8>,
    columns: Vec<u8>,
}

/// Zero bytes before and after the rise and fall flags, so that the runs counted eight flags at
/// a time stop at the profile's ends without a bounds test.
const GUARD: usize = 8;

/// Widths of the edges of one 1-D profile `p`, summed, and their number.
///
/// An edge is a sample `i` whose step `|p[i+1] − p[i−1]|` is at least [`EDGE_STEP`], at least
/// the step before it and more than the step after it (ties to the first; the steps beyond the
/// profile's ends count as 0). Its width is the distance between the intensity extrema on
/// either side: from `i` the profile keeps strictly rising (or falling) for some samples each
/// way, at most [`MAX_WIDTH`] each, and the width is their sum capped at [`MAX_WIDTH`]. The
/// steps, the test and the rise / fall flags run as loops over the whole profile (the vector
/// unit's work); then each edge counts its two runs of flags eight at a time.
fn profile_widths(p: &[u8], s: &mut EdgeScratch) -> (u64, u64) {
    let len = p.len();
    if len < 3 {
        return (0, 0);
    }
    s.steps.resize(len, 0);
    // Edge flags padded with zeros to whole words; rise / fall flags with guards either side.
    s.flags.clear();
    s.flags.resize(len.next_multiple_of(8), 0);
    for f in [&mut s.rise, &mut s.fall] {
        f.clear();
        f.resize(len + 2 * GUARD, 0);
    }
    edge_flags(
        p,
        &mut s.steps,
        &mut s.flags[..len],
        &mut s.rise[GUARD..GUARD + len - 1],
        &mut s.fall[GUARD..GUARD + len - 1],
    );
    let (mut sum, mut n) = (0u64, 0u64);
    for i in crate::fallback::image::set_flags(&s.flags) {
        let runs = if p[i + 1] > p[i - 1] {
            &s.rise
        } else {
            &s.fall
        };
        // Flag j is the step from sample j to j + 1 (at GUARD + j): the run ending at flag
        // i - 1 walks left, the one starting at flag i walks right.
        let left = run_down(runs, GUARD + i - 1);
        let right = run_up(runs, GUARD + i);
        sum += (left + right).min(MAX_WIDTH as usize) as u64;
        n += 1;
    }
    (sum, n)
}

/// `0x01` in every byte: a word of eight set flags.
const ONES: u64 = 0x0101_0101_0101_0101;

/// The number of consecutive set flags `f[j], f[j-1], …`, at most [`MAX_WIDTH`]; `f` holds
/// [`GUARD`] zeros before its first flag, so `j >= 7` always holds and a run stops there.
fn run_down(f: &[u8], j: usize) -> usize {
    let mut count = 0;
    let mut top = j;
    while count < MAX_WIDTH as usize {
        let mut word = [0u8; 8];
        word.copy_from_slice(&f[top - 7..=top]);
        // The highest byte is f[top]: leading bytes equal to 1.
        let ones = ((u64::from_le_bytes(word) ^ ONES).leading_zeros() / 8) as usize;
        count += ones;
        if ones < 8 {
            break;
        }
        top -= 8;
    }
    count.min(MAX_WIDTH as usize)
}

/// The number of consecutive set flags `f[j], f[j+1], …`, at most [`MAX_WIDTH`]; `f` holds
/// [`GUARD`] zeros after its last flag.
fn run_up(f: &[u8], j: usize) -> usize {
    let mut count = 0;
    let mut low = j;
    while count < MAX_WIDTH as usize {
        let mut word = [0u8; 8];
        word.copy_from_slice(&f[low..low + 8]);
        let ones = ((u64::from_le_bytes(word) ^ ONES).trailing_zeros() / 8) as usize;
        count += ones;
        if ones < 8 {
            break;
        }
        low += 8;
    }
    count.min(MAX_WIDTH as usize)
}

/// `steps[i] = |p[i+1] − p[i−1]|` inside the profile (0 at its two ends), `flags[i] = 1` where
/// `i` is an edge (see [`profile_widths`]), and per step from sample `j` to `j + 1`
/// `rise[j] = p[j+1] > p[j]`, `fall[j] = p[j+1] < p[j]`. Compiled also for AVX-512 and AVX2.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512dq+avx512vl+avx512bw+avx2+fma",
    "x86_64+avx2+fma"
))]
fn edge_flags(p: &[u8], steps: &mut [i16], flags: &mut [u8], rise: &mut [u8], fall: &mut [u8]) {
    let len = p.len();
    steps[0] = 0;
    steps[len - 1] = 0;
    for ((a, &l), &r) in steps[1..len - 1].iter_mut().zip(&p[..len - 2]).zip(&p[2..]) {
        *a = (i16::from(r) - i16::from(l)).abs();
    }
    flags[0] = 0;
    flags[len - 1] = 0;
    let (before, at, after) = (&steps[..len - 2], &steps[1..len - 1], &steps[2..]);
    for (((f, &b), &a), &c) in flags[1..len - 1].iter_mut().zip(before).zip(at).zip(after) {
        *f = u8::from((a >= EDGE_STEP as i16) & (a >= b) & (a > c));
    }
    for (((r, f), &a), &b) in rise.iter_mut().zip(fall.iter_mut()).zip(p).zip(&p[1..]) {
        *r = u8::from(b > a);
        *f = u8::from(b < a);
    }
}

/// Marziliano's edge width of `img` per axis, over every second row and column.
pub fn edge_width(img: &GrayImage) -> EdgeWidth {
    edge_width_with(img, &mut EdgeScratch::default())
}

/// [`edge_width`] with reusable buffers.
pub fn edge_width_with(img: &GrayImage, s: &mut EdgeScratch) -> EdgeWidth {
    widths(row_sums(img, s), column_sums(img, s))
}

/// The summed edge widths and the edge count over every second row.
fn row_sums(img: &GrayImage, s: &mut EdgeScratch) -> (u64, u64) {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let d = img.data();
    let (mut sum, mut n) = (0u64, 0u64);
    for y in (0..h).step_by(2) {
        let (a, k) = profile_widths(&d[y * w..(y + 1) * w], s);
        sum += a;
        n += k;
    }
    (sum, n)
}

/// The summed edge widths and the edge count over every second column, read from a transposed
/// copy of those columns (a column walk through the image touches a cache line per pixel).
fn column_sums(img: &GrayImage, s: &mut EdgeScratch) -> (u64, u64) {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let d = img.data();
    let cols = w.div_ceil(2);
    let mut t = std::mem::take(&mut s.columns);
    t.resize(cols * h, 0);
    const TILE: usize = 32;
    for y0 in (0..h).step_by(TILE) {
        for c0 in (0..cols).step_by(TILE) {
            for y in y0..(y0 + TILE).min(h) {
                let row = &d[y * w..(y + 1) * w];
                for c in c0..(c0 + TILE).min(cols) {
                    t[c * h + y] = row[2 * c];
                }
            }
        }
    }
    let (mut sum, mut n) = (0u64, 0u64);
    for col in t.chunks_exact(h.max(1)) {
        let (a, k) = profile_widths(col, s);
        sum += a;
        n += k;
    }
    s.columns = t;
    (sum, n)
}

/// The mean widths of the rows' and the columns' `(sum, count)`.
fn widths((hs, hn): (u64, u64), (vs, vn): (u64, u64)) -> EdgeWidth {
    let mean = |s: u64, n: u64| if n == 0 { 0.0 } else { s as f64 / n as f64 };
    EdgeWidth {
        horizontal: mean(hs, hn),
        vertical: mean(vs, vn),
        edges: (hn + vn) as usize,
    }
}

/// The outcome of the blur check for one frame.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct BlurReport {
    /// The frame's edge widths.
    pub width: EdgeWidth,
    /// Its worst width over the median of the recent sharp frames (1 while there is no
    /// reference yet).
    pub ratio: f64,
    /// Whether the frame is skipped by the vision stages.
    pub blurry: bool,
}

/// The blur check with its reference: the recent sharp frames' widths.
#[derive(Clone, Debug)]
pub struct BlurCheck {
    threshold: f64,
    window: usize,
    recent: VecDeque<f64>,
    scratch: EdgeScratch,
}

impl BlurCheck {
    /// A check with `threshold` (>= 1) over the median of the last `window` sharp frames.
    pub fn new(threshold: f64, window: usize) -> Self {
        Self {
            threshold,
            window: window.max(1),
            recent: VecDeque::with_capacity(window.max(1)),
            scratch: EdgeScratch::default(),
        }
    }

    /// Measures `img` and decides. Frames with too few edges to measure are not blurry (a
    /// uniform scene cannot be judged) and do not enter the reference.
    pub fn check(&mut self, img: &GrayImage) -> BlurReport {
        let width = edge_width_with(img, &mut self.scratch);
        let worst = width.worst();
        let mut sorted: Vec<f64> = self.recent.iter().copied().collect();
        sorted.sort_by(f64::total_cmp);
        let reference = sorted.get(sorted.len() / 2).copied();
        let ratio = match reference {
            Some(r) if r > 0.0 && self.recent.len() >= 3 => worst / r,
            _ => 1.0,
        };
        let blurry = ratio > self.threshold;
        if !blurry && width.edges >= 50 {
            if self.recent.len() == self.window {
                self.recent.pop_front();
            }
            self.recent.push_back(worst);
        }
        BlurReport {
            width,
            ratio,
            blurry,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step_image(edge_px: u32) -> GrayImage {
        // Vertical bars every 16 px with ramps `edge_px` wide.
        let (w, h) = (128u32, 32u32);
        let mut img = GrayImage::zeros(w, h);
        for y in 0..h {
            for x in 0..w {
                let phase = x % 32;
                let v = if phase < 16 {
                    (phase * 255 / edge_px.max(1)).min(255)
                } else {
                    255 - ((phase - 16) * 255 / edge_px.max(1)).min(255)
                };
                img.data_mut()[(y * w + x) as usize] = v as u8;
            }
        }
        img
    }

    /// The metric's per-sample formulation, as before the flag loops: reference for
    /// [`profile_widths`].
    fn reference_widths(len: usize, at: impl Fn(usize) -> i32) -> (u64, u64) {
        let (mut sum, mut n) = (0u64, 0u64);
        if len < 3 {
            return (0, 0);
        }
        let step = |i: usize| at(i + 1) - at(i - 1);
        for i in 1..len - 1 {
            let d = step(i);
            if d.abs() < EDGE_STEP {
                continue;
            }
            let prev = if i > 1 { step(i - 1).abs() } else { 0 };
            let next = if i + 2 < len { step(i + 1).abs() } else { 0 };
            if d.abs() < prev || d.abs() <= next {
                continue;
            }
            let rising = d > 0;
            let mono = |a: i32, b: i32| if rising { b >= a } else { b <= a };
            let mut lo = i;
            while lo > 0
                && i - lo < MAX_WIDTH as usize
                && mono(at(lo - 1), at(lo))
                && at(lo - 1) != at(lo)
            {
                lo -= 1;
            }
            let mut hi = i;
            while hi + 1 < len
                && hi - i < MAX_WIDTH as usize
                && mono(at(hi), at(hi + 1))
                && at(hi) != at(hi + 1)
            {
                hi += 1;
            }
            sum += (hi - lo).min(MAX_WIDTH as usize) as u64;
            n += 1;
        }
        (sum, n)
    }

    /// Rows and columns walked in place by the reference, as before the transposed copy.
    fn reference_edge_width(img: &GrayImage) -> EdgeWidth {
        let (w, h) = (img.width() as usize, img.height() as usize);
        let d = img.data();
        let rows = (0..h)
            .step_by(2)
            .map(|y| reference_widths(w, |x| i32::from(d[y * w + x])))
            .fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
        let cols = (0..w)
            .step_by(2)
            .map(|x| reference_widths(h, |y| i32::from(d[y * w + x])))
            .fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1));
        widths(rows, cols)
    }

    #[test]
    fn the_flag_loops_equal_the_per_sample_metric() {
        let mut rng = crate::fallback::rng::SplitMix64(9);
        let mut s = EdgeScratch::default();
        let (mut edges, mut ramp_widths, mut ramp_edges) = (0, 0, 0);
        for case in 0..3000 {
            let len = (rng.next() % 140) as usize;
            // Noise, steps, ramps and plateaus at every amplitude, ties included.
            let amp = 1 + rng.next() % 255;
            let mut v = (rng.next() % 256) as i64;
            let mut dir = 1i64;
            let p: Vec<u8> = (0..len)
                .map(|_| {
                    match case % 5 {
                        // Long strict ramps, steep at times (runs beyond the cap of 24).
                        4 => {
                            if rng.next().is_multiple_of(40) {
                                dir = -dir;
                            }
                            v += dir * (1 + (rng.next().is_multiple_of(2)) as i64 * 12);
                        }
                        0 => v = (rng.next() % 256) as i64,
                        1 => {
                            if rng.next().is_multiple_of(6) {
                                v = (rng.next() % 256) as i64
                            }
                        }
                        2 => v += (rng.next() % (2 * amp + 1)) as i64 - amp as i64,
                        _ => {
                            v += if rng.next().is_multiple_of(3) {
                                30
                            } else {
                                -12
                            }
                        }
                    }
                    v = v.clamp(0, 255);
                    v as u8
                })
                .collect();
            let want = reference_widths(len, |i| i32::from(p[i]));
            assert_eq!(profile_widths(&p, &mut s), want, "case {case} {p:?}");
            edges += want.1;
            if case % 5 == 4 {
                ramp_widths += want.0;
                ramp_edges += want.1;
            }
        }
        assert!(edges > 10_000, "{edges}");
        // The ramps' edges are wide: runs of more than eight flags, and the cap, are exercised.
        assert!(
            ramp_edges > 500 && ramp_widths > 12 * ramp_edges,
            "{ramp_widths} {ramp_edges}"
        );
    }

    #[test]
    fn the_transposed_columns_give_the_same_widths() {
        let mut rng = crate::fallback::rng::SplitMix64(3);
        for (w, h) in [
            (1, 1),
            (1, 9),
            (9, 1),
            (33, 17),
            (64, 65),
            (97, 40),
            (640, 48),
        ] {
            let mut img = GrayImage::zeros(w, h);
            // Smooth blobs and steps with noise: edges of many widths.
            for (i, p) in img.data_mut().iter_mut().enumerate() {
                let (x, y) = ((i as u32 % w) as f64, (i as u32 / w) as f64);
                let base = 128.0 + 100.0 * ((x / 7.0).sin() * (y / 5.0).cos());
                *p = (base + (rng.next() % 9) as f64) as u8;
            }
            let (a, b) = (edge_width(&img), reference_edge_width(&img));
            assert_eq!(a, b, "{w}x{h}");
            assert!(w < 33 || a.edges > 0, "{w}x{h}: no edges");
        }
    }

    #[test]
    fn wider_ramps_are_wider_edges() {
        let sharp = edge_width(&step_image(1));
        let soft = edge_width(&step_image(6));
        assert!(sharp.horizontal < 2.5, "{sharp:?}");
        assert!(soft.horizontal > 4.0, "{soft:?}");
        // Vertical bars have no horizontal edges.
        assert_eq!(sharp.vertical, 0.0);
    }

    #[test]
    fn the_check_compares_with_recent_sharp_frames() {
        let mut c = BlurCheck::new(1.3, 5);
        for _ in 0..4 {
            assert!(!c.check(&step_image(2)).blurry);
        }
        let r = c.check(&step_image(6));
        assert!(r.blurry && r.ratio > 1.3, "{r:?}");
        // A blurry frame does not become the reference.
        assert!(c.check(&step_image(6)).blurry);
        assert!(!c.check(&step_image(2)).blurry);
    }
}
