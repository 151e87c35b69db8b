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

/// Widths of the edges of one 1-D profile `p` (`len` samples read by `at`), summed, and their
/// number.
fn profile_widths(len: usize, at: impl Fn(usize) -> i32) -> (u64, u64) {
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
        // A local maximum of the step along the profile (ties to the first).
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

/// Marziliano's edge width of `img` per axis, over every second row and column.
pub fn edge_width(img: &GrayImage) -> EdgeWidth {
    widths(row_sums(img), column_sums(img))
}

/// The summed edge widths and the edge count over every second row.
fn row_sums(img: &GrayImage) -> (u64, u64) {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let d = img.data();
    let (mut sum, mut n) = (0u64, 0u64);
    for y in (0..h).step_by(2) {
        let row = &d[y * w..(y + 1) * w];
        let (s, k) = profile_widths(w, |x| i32::from(row[x]));
        sum += s;
        n += k;
    }
    (sum, n)
}

/// The summed edge widths and the edge count over every second column, read from a transposed
/// copy of those columns (a column walk through the image touches a cache line per pixel).
fn column_sums(img: &GrayImage) -> (u64, u64) {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let d = img.data();
    let cols = w.div_ceil(2);
    let mut t = vec![0u8; cols * h];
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
        let (s, k) = profile_widths(h, |y| i32::from(col[y]));
        sum += s;
        n += k;
    }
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
}

impl BlurCheck {
    /// A check with `threshold` (>= 1) over the median of the last `window` sharp frames.
    pub fn new(threshold: f64, window: usize) -> Self {
        Self {
            threshold,
            window: window.max(1),
            recent: VecDeque::with_capacity(window.max(1)),
        }
    }

    /// Measures `img` and decides. Frames with too few edges to measure are not blurry (a
    /// uniform scene cannot be judged) and do not enter the reference.
    pub fn check(&mut self, img: &GrayImage) -> BlurReport {
        let width = edge_width(img);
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

    /// The columns walked in place, as before the transposed copy.
    fn column_sums_in_place(img: &GrayImage) -> (u64, u64) {
        let (w, h) = (img.width() as usize, img.height() as usize);
        let d = img.data();
        (0..w)
            .step_by(2)
            .map(|x| profile_widths(h, |y| i32::from(d[y * w + x])))
            .fold((0, 0), |a, b| (a.0 + b.0, a.1 + b.1))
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
            let (a, b) = (
                edge_width(&img),
                widths(row_sums(&img), column_sums_in_place(&img)),
            );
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
