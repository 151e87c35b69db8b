//! Floor detection and learning (paper Section 2.4 and Fig. 4).
//!
//! The floor's shape is known (a plane): RANSAC finds it in the map, its normal within a
//! tolerance of gravity. Its appearance is learned as a Gaussian mixture (as the paper cites)
//! over two features per pixel: the mean grey level and the mean gradient magnitude of the 9x9
//! window around it. Floor pixels are where the floor plane's map points project into the left image,
//! object pixels where the other map points do. The model is kept when it accepts 95 % of the
//! floor pixels while rejecting at least the configured fraction of the object pixels.
//!
//! The pipeline then tells the paper's three cases apart by itself:
//! 1. **uniform**: the floor carries less than the configured fraction of the map's points (few
//!    features on it): nothing to mask;
//! 2. **learnable**: a textured floor whose model passes the check: masked in the left image
//!    before corner detection;
//! 3. **unlearnable**: a textured floor whose model fails: removed in 3D only.
//!
//! In every case the floor plane's points are left out of the candidate search.

use serde::Serialize;

use crate::fallback::GrayImage;
use crate::stages::plane::signed_distance;

/// The paper's floor cases, and the state before the decision.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FloorCase {
    /// Not decided yet: no floor plane found, or too few pixels to learn from.
    Undecided,
    /// Case 1: few features on the floor.
    Uniform,
    /// Case 2: a textured floor whose appearance was learned; masked in the images.
    Learnable,
    /// Case 3: a textured floor that cannot be learned; removed in 3D only.
    Unlearnable,
}

/// Half-side of the feature window: 9x9 pixels.
const HALF: i64 = 4;

/// The two features of pixel (x, y): the mean grey level and the mean gradient magnitude
/// (`|gx| + |gy|`, central differences) over the 9x9 window around it (clamped at the border).
/// A stationary texture such as gravel has a steady mean and a high, steady gradient energy;
/// an object's print has smooth areas between its edges, so even at its corners the window's
/// gradient energy and mean differ from the floor's.
pub fn features(img: &GrayImage, x: u32, y: u32) -> [f64; 2] {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let at =
        |x: i64, y: i64| f64::from(img.get(x.clamp(0, w - 1) as u32, y.clamp(0, h - 1) as u32));
    let (mut s, mut g) = (0.0, 0.0);
    for dy in -HALF..=HALF {
        for dx in -HALF..=HALF {
            let (xx, yy) = (i64::from(x) + dx, i64::from(y) + dy);
            s += at(xx, yy);
            g += 0.5
                * ((at(xx + 1, yy) - at(xx - 1, yy)).abs()
                    + (at(xx, yy + 1) - at(xx, yy - 1)).abs());
        }
    }
    let n = ((2 * HALF + 1) * (2 * HALF + 1)) as f64;
    [s / n, g / n]
}

/// The window sums behind [`features`] for every pixel at once: integral images of the grey
/// level and of the gradient magnitude over the image replicated beyond its border (as
/// [`features`] clamps), so that [`WindowSums::features`] equals [`features`] bit for bit: both
/// sums are integers (the gradient's halves are taken after the sum), and a window's sum is
/// below 2^32, so the integrals may wrap. Built once per image; a lookup is four reads per sum.
#[derive(Clone, Debug)]
pub struct WindowSums {
    /// Width of an integral row: the padded width plus one.
    stride: usize,
    grey: Vec<u32>,
    grad: Vec<u32>,
}

impl WindowSums {
    /// The integrals of `img` (empty for an empty image).
    pub fn new(img: &GrayImage) -> WindowSums {
        let (w, h) = (i64::from(img.width()), i64::from(img.height()));
        if w == 0 || h == 0 {
            return WindowSums {
                stride: 1,
                grey: vec![0],
                grad: vec![0],
            };
        }
        // Window pixels reach HALF beyond the image on every side, their central differences
        // one more: a copy of the image replicated PAD pixels beyond its border (what the
        // clamped reads of `features` see).
        const PAD: i64 = HALF + 1;
        let (dw, dh) = ((w + 2 * HALF) as usize, (h + 2 * HALF) as usize);
        let pw = (w + 2 * PAD) as usize;
        let data = img.data();
        let mut padded = vec![0u8; pw * (h + 2 * PAD) as usize];
        for (j, out) in padded.chunks_exact_mut(pw).enumerate() {
            let y = (j as i64 - PAD).clamp(0, h - 1) as usize;
            let row = &data[y * w as usize..(y + 1) * w as usize];
            for (i, o) in out.iter_mut().enumerate() {
                *o = row[(i as i64 - PAD).clamp(0, w - 1) as usize];
            }
        }
        let stride = dw + 1;
        let mut grey = vec![0u32; stride * (dh + 1)];
        let mut grad = vec![0u32; stride * (dh + 1)];
        for j in 0..dh {
            // Padded row of window row j (image row j − HALF), and its neighbours.
            let c = (j + 1) * pw;
            let (up, mid, down) = (
                &padded[c - pw..c],
                &padded[c..c + pw],
                &padded[c + pw..c + 2 * pw],
            );
            let (mut rs, mut rg) = (0u32, 0u32);
            for i in 0..dw {
                // Padded column of window column i.
                let x = i + 1;
                rs = rs.wrapping_add(u32::from(mid[x]));
                let g =
                    u32::from(mid[x + 1].abs_diff(mid[x - 1])) + u32::from(down[x].abs_diff(up[x]));
                rg = rg.wrapping_add(g);
                let k = (j + 1) * stride + i + 1;
                grey[k] = grey[k - stride].wrapping_add(rs);
                grad[k] = grad[k - stride].wrapping_add(rg);
            }
        }
        WindowSums { stride, grey, grad }
    }

    /// [`features`] of pixel (x, y) of the image these sums were built from.
    pub fn features(&self, x: u32, y: u32) -> [f64; 2] {
        let side = (2 * HALF + 1) as usize;
        let (x0, y0) = (x as usize, y as usize);
        let (x1, y1) = (x0 + side, y0 + side);
        let s = self.stride;
        let sum = |t: &[u32]| {
            t[y1 * s + x1]
                .wrapping_sub(t[y0 * s + x1])
                .wrapping_sub(t[y1 * s + x0])
                .wrapping_add(t[y0 * s + x0])
        };
        let n = (side * side) as f64;
        [
            f64::from(sum(&self.grey)) / n,
            0.5 * f64::from(sum(&self.grad)) / n,
        ]
    }
}

/// [`features`] of each pixel of `pixels` (inside `img`): through [`WindowSums`] when there are
/// enough of them to pay for its integral images (more than one per 160 pixels of the image:
/// a lookup costs some 80 times less than a window), else one window each. The same values
/// either way ([`WindowSums::features`] equals [`features`]).
pub fn features_of(img: &GrayImage, pixels: &[(u32, u32)]) -> Vec<[f64; 2]> {
    let area = img.width() as usize * img.height() as usize;
    if pixels.len() * 160 > area {
        let sums = WindowSums::new(img);
        pixels.iter().map(|&(x, y)| sums.features(x, y)).collect()
    } else {
        pixels.iter().map(|&(x, y)| features(img, x, y)).collect()
    }
}

/// Side of the mask's grid cells, pixels: [`FloorModel::mask`] decides one cell at a time from
/// the features of its centre pixel `(4 gx + 2, 4 gy + 2)` (clamped to the image).
pub const GRID: u32 = 4;

/// Buffers of [`grid_features`], kept by the caller so that a stream of frames allocates once.
#[derive(Clone, Debug, Default)]
pub struct GridScratch {
    /// Ring of the window rows: grey levels and gradient magnitudes over the padded columns.
    ring: Vec<u16>,
    /// Vertical window sums over the padded columns: grey, then gradient.
    sums: Vec<u32>,
    /// The clamped image rows above, at and below the window row being added, padded.
    rows: Vec<u8>,
    /// The features of the grid's cells, row-major.
    features: Vec<[f64; 2]>,
}

/// [`features`] of every grid cell's centre pixel (see [`GRID`]), row-major over the
/// `ceil(w/4) x ceil(h/4)` cells, into `s.features`; equal to them bit for bit (the same
/// integer window sums: tested).
///
/// The image is swept once, row by row: each window row's grey levels and gradient magnitudes
/// over the columns the windows reach (the image replicated beyond its border, as [`features`]
/// clamps) enter a ring of 9 rows and slide the vertical 9-row sums of every column (loops over
/// the row the vector unit runs); at the centre row of a grid row, each cell sums its 9 columns.
/// What it costs does not depend on the number of cells read, unlike the integral images of
/// [`WindowSums`], which serve arbitrary pixels.
pub fn grid_features<'a>(img: &GrayImage, s: &'a mut GridScratch) -> &'a [[f64; 2]] {
    let (w, h) = (img.width() as i64, img.height() as i64);
    s.features.clear();
    if w == 0 || h == 0 {
        return &s.features;
    }
    let (gw, gh) = (img.width().div_ceil(GRID), img.height().div_ceil(GRID));
    let side = (2 * HALF + 1) as usize;
    // Window columns x - HALF ..= x + HALF of every cell: padded columns -HALF .. w + HALF; the
    // gradient's central differences read one more on either side.
    let pw = (w + 2 * HALF) as usize;
    let rw = pw + 2;
    let data = img.data();
    s.ring.clear();
    s.ring.resize(2 * side * pw, 0);
    s.sums.clear();
    s.sums.resize(2 * pw, 0);
    s.rows.resize(3 * rw, 0);
    // Image row y clamped, replicated over padded columns -HALF - 1 .. w + HALF + 1.
    let fill = |out: &mut [u8], y: i64| {
        let y = y.clamp(0, h - 1) as usize;
        let row = &data[y * w as usize..(y + 1) * w as usize];
        let edge = (HALF + 1) as usize;
        out[..edge].fill(row[0]);
        out[edge..edge + w as usize].copy_from_slice(row);
        out[edge + w as usize..].fill(row[w as usize - 1]);
    };
    // Window row r: grey and gradient into ring slot r mod 9, the sums slid by them.
    let enter = |s: &mut GridScratch, r: i64, first: bool| {
        let (up, rest) = s.rows.split_at_mut(rw);
        let (mid, down) = rest.split_at_mut(rw);
        fill(up, r - 1);
        fill(mid, r);
        fill(down, r + 1);
        let slot = (r + HALF).rem_euclid(side as i64) as usize;
        let (grey, grad) = s.ring[2 * slot * pw..2 * (slot + 1) * pw].split_at_mut(pw);
        let (sg, sd) = s.sums.split_at_mut(pw);
        window_row(up, mid, down, grey, grad, sg, sd, first);
    };
    for r in -HALF..=HALF {
        enter(s, r, true);
    }
    let mut centre = 0i64;
    for gy in 0..i64::from(gh) {
        let y = (gy * i64::from(GRID) + 2).min(h - 1);
        while centre < y {
            centre += 1;
            enter(s, centre + HALF, false);
        }
        let n = (side * side) as f64;
        let (sg, sd) = s.sums.split_at(pw);
        for gx in 0..i64::from(gw) {
            // Padded column of window column x - HALF is x.
            let x = (gx * i64::from(GRID) + 2).min(w - 1) as usize;
            let grey: u32 = sg[x..x + side].iter().sum();
            let grad: u32 = sd[x..x + side].iter().sum();
            s.features
                .push([f64::from(grey) / n, 0.5 * f64::from(grad) / n]);
        }
    }
    &s.features
}

/// One window row over the padded columns from the padded image rows above, at and below it:
/// `grey = mid[x]`, `grad = |mid[x+1] − mid[x−1]| + |down[x] − up[x]|`, into the ring slot, and
/// the vertical sums slid by them (`+= new`, and `−= old` unless `first`). Compiled also for
/// AVX-512 and AVX2.
#[allow(clippy::too_many_arguments)]
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512dq+avx512vl+avx512bw+avx2+fma",
    "x86_64+avx2+fma"
))]
fn window_row(
    up: &[u8],
    mid: &[u8],
    down: &[u8],
    grey: &mut [u16],
    grad: &mut [u16],
    sum_grey: &mut [u32],
    sum_grad: &mut [u32],
    first: bool,
) {
    let n = grey.len();
    let (l, c, r) = (&mid[..n], &mid[1..n + 1], &mid[2..n + 2]);
    let (u, d) = (&up[1..n + 1], &down[1..n + 1]);
    for i in 0..n {
        let g = u16::from(c[i]);
        let m = u16::from(r[i].abs_diff(l[i])) + u16::from(d[i].abs_diff(u[i]));
        if first {
            sum_grey[i] += u32::from(g);
            sum_grad[i] += u32::from(m);
        } else {
            sum_grey[i] = sum_grey[i] + u32::from(g) - u32::from(grey[i]);
            sum_grad[i] = sum_grad[i] + u32::from(m) - u32::from(grad[i]);
        }
        grey[i] = g;
        grad[i] = m;
    }
}

/// A mixture of Gaussians with diagonal covariances over 2-D features.
#[derive(Clone, Debug, PartialEq)]
pub struct Gmm {
    weights: Vec<f64>,
    means: Vec<[f64; 2]>,
    vars: Vec<[f64; 2]>,
    /// Per component `ln(weight / (2π √(v0 v1)))`, set once the fit ends.
    log_scale: Vec<f64>,
}

const MIN_VAR: f64 = 4.0;

/// `ln 1e-300`, where [`Gmm::log_likelihood`] clamps.
const LOG_FLOOR: f64 = -690.7755278982137;

/// Margin of [`FloorModel::is_floor`]'s bounds, nats: far above the rounding of the computed
/// log-likelihood (at most about `1e-8` where subnormal terms are dropped from a sum of at
/// least `1e-300`, some `1e-13` elsewhere).
const BOUND_MARGIN: f64 = 1e-6;

impl Gmm {
    /// Fits `k` components to `data` by EM (30 iterations) from a deterministic start: the means
    /// at evenly spaced quantiles of the grey level. `None` for fewer than `4k` samples.
    pub fn fit(data: &[[f64; 2]], k: usize) -> Option<Gmm> {
        let n = data.len();
        if k == 0 || n < 4 * k {
            return None;
        }
        let mut sorted: Vec<[f64; 2]> = data.to_vec();
        sorted.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
        let mut g = Gmm {
            weights: vec![1.0 / k as f64; k],
            means: (0..k).map(|j| sorted[(2 * j + 1) * n / (2 * k)]).collect(),
            vars: vec![[100.0, 100.0]; k],
            log_scale: Vec::new(),
        };
        let mut resp = vec![0.0; n * k];
        let mut l = vec![0.0; k];
        for _ in 0..30 {
            // `density` with its normaliser hoisted out of the samples: the same values.
            let norm: Vec<f64> = g.vars.iter().map(|v| g.normaliser(v)).collect();
            for (i, x) in data.iter().enumerate() {
                for (j, lj) in l.iter_mut().enumerate() {
                    *lj = g.weights[j] * ((-0.5 * g.mahalanobis(j, x)).exp() / norm[j]);
                }
                let s: f64 = l.iter().sum::<f64>().max(1e-300);
                for j in 0..k {
                    resp[i * k + j] = l[j] / s;
                }
            }
            for j in 0..k {
                let nj: f64 = (0..n).map(|i| resp[i * k + j]).sum();
                if nj < 1e-9 {
                    continue;
                }
                let mut m = [0.0; 2];
                for (i, x) in data.iter().enumerate() {
                    for d in 0..2 {
                        m[d] += resp[i * k + j] * x[d];
                    }
                }
                m = m.map(|v| v / nj);
                let mut v = [0.0; 2];
                for (i, x) in data.iter().enumerate() {
                    for d in 0..2 {
                        v[d] += resp[i * k + j] * (x[d] - m[d]).powi(2);
                    }
                }
                g.means[j] = m;
                g.vars[j] = v.map(|s| (s / nj).max(MIN_VAR));
                g.weights[j] = nj / n as f64;
            }
        }
        g.log_scale = (0..k)
            .map(|j| g.weights[j].ln() - g.normaliser(&g.vars[j]).ln())
            .collect();
        Some(g)
    }

    /// The squared Mahalanobis distance of `x` from component `j`.
    fn mahalanobis(&self, j: usize, x: &[f64; 2]) -> f64 {
        let (m, v) = (self.means[j], self.vars[j]);
        (x[0] - m[0]).powi(2) / v[0] + (x[1] - m[1]).powi(2) / v[1]
    }

    /// The normaliser `2π √(v0 v1)` of a component with variances `v`.
    fn normaliser(&self, v: &[f64; 2]) -> f64 {
        2.0 * std::f64::consts::PI * (v[0] * v[1]).sqrt()
    }

    fn density(&self, j: usize, x: &[f64; 2]) -> f64 {
        (-0.5 * self.mahalanobis(j, x)).exp() / self.normaliser(&self.vars[j])
    }

    /// `ln(weight_j · density_j(x))` in the log domain (no `exp`, no underflow).
    fn log_density_weighted(&self, j: usize, x: &[f64; 2]) -> f64 {
        self.log_scale[j] - 0.5 * self.mahalanobis(j, x)
    }

    /// `ln k`: the log-likelihood is at most this above its largest component's.
    fn log_components(&self) -> f64 {
        (self.weights.len() as f64).ln()
    }

    /// Log-likelihood of `x`.
    pub fn log_likelihood(&self, x: &[f64; 2]) -> f64 {
        let p: f64 = (0..self.weights.len())
            .map(|j| self.weights[j] * self.density(j, x))
            .sum();
        p.max(1e-300).ln()
    }
}

/// A learned floor appearance: the mixture and the log-likelihood above which a pixel is floor.
#[derive(Clone, Debug, PartialEq)]
pub struct FloorModel {
    gmm: Gmm,
    threshold: f64,
}

/// The outcome of learning: a model, or why there is none.
#[derive(Clone, Debug, PartialEq)]
pub enum Learned {
    /// The model accepts the floor and rejects this fraction of the object pixels.
    Model(FloorModel, f64),
    /// It rejects only this fraction of the object pixels: the floor cannot be learned.
    Unlearnable(f64),
    /// Too few floor or object pixels to decide.
    TooFewPixels,
}

impl FloorModel {
    /// Fits the model to the features of floor pixels: a mixture of `k` Gaussians, and the
    /// log-likelihood threshold that accepts 95 % of them. `None` for fewer than 200 pixels.
    pub fn fit(floor: &[[f64; 2]], k: usize) -> Option<FloorModel> {
        if floor.len() < 200 {
            return None;
        }
        let gmm = Gmm::fit(floor, k)?;
        let mut ll: Vec<f64> = floor.iter().map(|x| gmm.log_likelihood(x)).collect();
        ll.sort_by(f64::total_cmp);
        let threshold = ll[ll.len() / 20];
        Some(FloorModel { gmm, threshold })
    }

    /// The fraction of `pixels` the model rejects as not floor (0 for none).
    pub fn rejection(&self, pixels: &[[f64; 2]]) -> f64 {
        if pixels.is_empty() {
            return 0.0;
        }
        pixels.iter().filter(|x| !self.is_floor(x)).count() as f64 / pixels.len() as f64
    }

    /// Learns from the features of floor and object pixels: keeps the model when it accepts
    /// 95 % of the floor and rejects at least `min_rejection` of the objects.
    pub fn learn(
        floor: &[[f64; 2]],
        objects: &[[f64; 2]],
        k: usize,
        min_rejection: f64,
    ) -> Learned {
        if objects.len() < 50 {
            return Learned::TooFewPixels;
        }
        let Some(model) = FloorModel::fit(floor, k) else {
            return Learned::TooFewPixels;
        };
        let rejected = model.rejection(objects);
        if rejected >= min_rejection {
            Learned::Model(model, rejected)
        } else {
            Learned::Unlearnable(rejected)
        }
    }

    /// True when the pixel's features look like the floor: `log_likelihood(f) >= threshold`.
    ///
    /// Most pixels are decided without an `exp`: the largest component's log-density `m` bounds
    /// the mixture's log-likelihood, `m <= ll <= m + ln k` (both clamped at `ln 1e-300` as
    /// [`Gmm::log_likelihood`] is), and only a pixel whose bounds straddle the threshold, with a
    /// margin of [`BOUND_MARGIN`] for rounding, computes `ll` itself. The same decisions as
    /// computing it always (tested).
    pub fn is_floor(&self, f: &[f64; 2]) -> bool {
        let g = &self.gmm;
        let m = (0..g.log_scale.len())
            .map(|j| g.log_density_weighted(j, f))
            .fold(f64::NEG_INFINITY, f64::max);
        let clamp = LOG_FLOOR;
        let (lower, upper) = (m.max(clamp), (m + g.log_components()).max(clamp));
        if lower - BOUND_MARGIN >= self.threshold {
            true
        } else if upper + BOUND_MARGIN < self.threshold {
            false
        } else {
            g.log_likelihood(f) >= self.threshold
        }
    }

    /// The mask of `img` for corner detection: 0 on the floor, 255 elsewhere, decided on a
    /// 4-pixel grid, cleaned by a 3x3 majority vote and widened by 8 pixels around everything
    /// that is not floor (object borders keep their corners).
    pub fn mask(&self, img: &GrayImage) -> GrayImage {
        self.mask_with(img, &mut GridScratch::default())
    }

    /// [`FloorModel::mask`] with reusable buffers.
    pub fn mask_with(&self, img: &GrayImage, scratch: &mut GridScratch) -> GrayImage {
        let (w, h) = (img.width(), img.height());
        if w == 0 || h == 0 {
            return GrayImage::zeros(w, h);
        }
        let (gw, gh) = (w.div_ceil(GRID), h.div_ceil(GRID));
        let keep: Vec<bool> = grid_features(img, scratch)
            .iter()
            .map(|f| !self.is_floor(f))
            .collect();
        // A 3x3 majority removes the scattered floor cells the model misses (5 % by design),
        // which the widening would otherwise spread over the whole image.
        let (gwi, ghi) = (gw as i64, gh as i64);
        let cell = |v: &[bool], x: i64, y: i64| {
            x >= 0 && y >= 0 && x < gwi && y < ghi && v[(y * gwi + x) as usize]
        };
        let solid: Vec<bool> = (0..ghi)
            .flat_map(|gy| (0..gwi).map(move |gx| (gx, gy)))
            .map(|(gx, gy)| {
                let n = (-1..=1)
                    .flat_map(|dy| (-1..=1).map(move |dx| (dx, dy)))
                    .filter(|&(dx, dy)| cell(&keep, gx + dx, gy + dy))
                    .count();
                n >= 5
            })
            .collect();
        // Widen by two grid cells.
        let mut wide = vec![false; keep.len()];
        for gy in 0..ghi {
            for gx in 0..gwi {
                if solid[(gy * gwi + gx) as usize] {
                    for y in (gy - 2).max(0)..(gy + 3).min(ghi) {
                        for x in (gx - 2).max(0)..(gx + 3).min(gwi) {
                            wide[(y * gwi + x) as usize] = true;
                        }
                    }
                }
            }
        }
        // Each image row repeats its grid row's cells, GRID pixels each.
        let mut out = GrayImage::zeros(w, h);
        let side = GRID as usize;
        for (y, row) in out.data_mut().chunks_exact_mut(w as usize).enumerate() {
            let cells = &wide[(y / side) * gw as usize..(y / side + 1) * gw as usize];
            for (px, &on) in row.chunks_mut(side).zip(cells) {
                if on {
                    px.fill(255);
                }
            }
        }
        out
    }
}

/// The floor planes found so far, the latest last: the floor in use and the layers of floor
/// mapped before a drift of the trajectory was corrected. Once the floor is masked in the image
/// its points stop entering the map, and such a layer, never refreshed, would keep every later
/// plane from being the floor (something below it) and the first plane in use for good.
#[derive(Clone, Debug, Default)]
pub struct FloorPlanes {
    planes: Vec<([f64; 3], f64)>,
}

impl FloorPlanes {
    /// Planes remembered at most; the oldest goes first.
    pub const MAX: usize = 8;

    /// The floor in use, if one was found.
    pub fn current(&self) -> Option<([f64; 3], f64)> {
        self.planes.last().copied()
    }

    /// Whether `plane` (`normal`, `d`), holding `inliers` of the `map`'s points, is the floor:
    /// it holds at least `min_fraction` of the map, and at most `max_below` of the map lies
    /// more than `2 threshold` below it, not counting the points within `threshold` of a
    /// floor plane found before (a plane through the tops of objects of one height has the
    /// floor below it).
    pub fn is_floor(
        &self,
        map: &[[f32; 3]],
        plane: ([f64; 3], f64),
        inliers: usize,
        threshold: f64,
        min_fraction: f64,
        max_below: f64,
    ) -> bool {
        if map.is_empty() {
            return false;
        }
        let on_earlier = |q: &[f32; 3]| {
            self.planes
                .iter()
                .any(|&(n, d)| signed_distance(n, d, *q).abs() <= threshold)
        };
        let below = map
            .iter()
            .filter(|q| signed_distance(plane.0, plane.1, **q) < -2.0 * threshold && !on_earlier(q))
            .count() as f64
            / map.len() as f64;
        inliers as f64 / map.len() as f64 >= min_fraction && below <= max_below
    }

    /// Makes `plane` the floor in use; a remembered plane within `threshold` of it (in offset)
    /// is replaced by it.
    pub fn push(&mut self, plane: ([f64; 3], f64), threshold: f64) {
        self.planes
            .retain(|&(_, d)| (d - plane.1).abs() > threshold);
        if self.planes.len() == Self::MAX {
            self.planes.remove(0);
        }
        self.planes.push(plane);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A map whose floor moved up 8 cm (a drift corrected): the floor it holds now is refused
    /// while the old layer below it is unexplained, and accepted once the old layer is a floor
    /// plane found before; a plane through object tops stays refused either way.
    #[test]
    fn a_layer_of_floor_left_by_a_drift_does_not_hold_the_plane() {
        let grid = |z: f32, n: usize, x0: f32| -> Vec<[f32; 3]> {
            (0..n)
                .map(|i| [x0 + (i % 40) as f32 * 0.01, (i / 40) as f32 * 0.01, z])
                .collect()
        };
        let up = [0.0, 0.0, 1.0];
        // Floor now at z = 0 (1200 points), the old layer at z = −0.08 (200), objects: tops at
        // z = 0.1 (400 points) over short objects whose points reach down to z = 0.03 (150).
        let mut map = grid(0.0, 1200, 0.0);
        map.extend(grid(-0.08, 200, 1.0));
        map.extend(grid(0.1, 400, 2.0));
        map.extend(grid(0.03, 150, 3.0));
        let (floor, old, tops) = ((up, 0.0), (up, 0.08), (up, -0.1));
        let mut planes = FloorPlanes::default();
        let accept = |planes: &FloorPlanes, plane, inliers| {
            planes.is_floor(&map, plane, inliers, 0.01, 0.4, 0.05)
        };
        assert!(
            !accept(&planes, floor, 1200),
            "200 of 1950 below, unexplained"
        );
        planes.push(old, 0.01);
        assert_eq!(planes.current(), Some(old));
        assert!(accept(&planes, floor, 1200));
        planes.push(floor, 0.01);
        assert_eq!(planes.current(), Some(floor));
        // The tops hold enough of this map; below them, the floor and the old layer are on
        // planes found before, but the short objects are not (150 of 1950).
        assert!(!accept(&planes, tops, 1200));
        // Too little of the map on the plane.
        assert!(!accept(&planes, floor, 700));
        assert!(!planes.is_floor(&[], floor, 0, 0.01, 0.4, 0.05));
    }

    /// A plane within the threshold of a remembered one replaces it; at most `MAX` are kept,
    /// the oldest dropped first.
    #[test]
    fn floor_planes_replace_close_ones_and_keep_the_latest() {
        let up = [0.0, 0.0, 1.0];
        let mut planes = FloorPlanes::default();
        planes.push((up, 0.0), 0.01);
        planes.push((up, 0.005), 0.01);
        assert_eq!(planes.planes, vec![(up, 0.005)]);
        for k in 1..=10 {
            planes.push((up, 0.1 * f64::from(k)), 0.01);
        }
        assert_eq!(planes.planes.len(), FloorPlanes::MAX);
        assert_eq!(planes.planes[0], (up, 0.1 * 3.0));
        assert_eq!(planes.current(), Some((up, 0.1 * 10.0)));
    }

    /// A gravel-like texture is learned against flat, bright objects; a floor that looks like
    /// the objects is not.
    #[test]
    fn texture_is_learnable_and_lookalikes_are_not() {
        let mut seed = 5u64;
        let mut r = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 40) as f64 / (1u64 << 24) as f64
        };
        let floor: Vec<[f64; 2]> = (0..1000)
            .map(|_| [80.0 + 40.0 * r(), 20.0 + 10.0 * r()])
            .collect();
        let objects: Vec<[f64; 2]> = (0..200).map(|_| [200.0 + 20.0 * r(), 3.0 * r()]).collect();
        match FloorModel::learn(&floor, &objects, 3, 0.5) {
            Learned::Model(m, rejected) => {
                assert!(rejected > 0.95, "{rejected}");
                assert!(m.is_floor(&[100.0, 25.0]) && !m.is_floor(&[210.0, 1.0]));
            }
            other => panic!("{other:?}"),
        }
        let lookalike: Vec<[f64; 2]> = floor[..200].to_vec();
        assert!(matches!(
            FloorModel::learn(&floor, &lookalike, 3, 0.5),
            Learned::Unlearnable(_)
        ));
        assert_eq!(
            FloorModel::learn(&floor[..10], &objects, 3, 0.5),
            Learned::TooFewPixels
        );
    }

    #[test]
    fn window_sums_give_the_features_of_every_pixel_exactly() {
        // Random and extreme bytes, images from 1x1 to wider than the window, every pixel
        // (the border's clamping included).
        let mut rng = crate::fallback::rng::SplitMix64(11);
        let mut byte = || {
            let seed = rng.next();
            match seed % 5 {
                0 => 0u8,
                1 => 255,
                _ => (seed >> 32) as u8,
            }
        };
        for (w, h) in [(1, 1), (2, 7), (9, 9), (13, 5), (40, 31), (64, 48)] {
            let mut img = GrayImage::zeros(w, h);
            img.data_mut().iter_mut().for_each(|p| *p = byte());
            let sums = WindowSums::new(&img);
            for y in 0..h {
                for x in 0..w {
                    assert_eq!(
                        sums.features(x, y),
                        features(&img, x, y),
                        "{w}x{h} at ({x}, {y})"
                    );
                }
            }
        }
    }

    #[test]
    fn grid_features_equal_the_features_of_the_cell_centres() {
        let mut rng = crate::fallback::rng::SplitMix64(21);
        let mut scratch = GridScratch::default();
        for (w, h) in [
            (1, 1),
            (1, 13),
            (13, 1),
            (2, 2),
            (3, 9),
            (9, 3),
            (10, 11),
            (37, 29),
            (64, 48),
            (130, 7),
        ] {
            let mut img = GrayImage::zeros(w, h);
            for p in img.data_mut() {
                let v = rng.next();
                *p = match v % 4 {
                    0 => 0,
                    1 => 255,
                    _ => (v >> 32) as u8,
                };
            }
            let got = grid_features(&img, &mut scratch).to_vec();
            let (gw, gh) = (w.div_ceil(GRID), h.div_ceil(GRID));
            let want: Vec<[f64; 2]> = (0..gh)
                .flat_map(|gy| (0..gw).map(move |gx| (gx, gy)))
                .map(|(gx, gy)| {
                    features(&img, (gx * GRID + 2).min(w - 1), (gy * GRID + 2).min(h - 1))
                })
                .collect();
            assert_eq!(got, want, "{w}x{h}");
        }
    }

    /// The mask as it was built before the grid sweep and the bounds: every cell's
    /// log-likelihood computed, from the integral images.
    fn reference_mask(m: &FloorModel, img: &GrayImage) -> GrayImage {
        let (w, h) = (img.width(), img.height());
        let (gw, gh) = (w.div_ceil(4) as i64, h.div_ceil(4) as i64);
        let sums = WindowSums::new(img);
        let keep: Vec<bool> = (0..gh)
            .flat_map(|gy| (0..gw).map(move |gx| (gx, gy)))
            .map(|(gx, gy)| {
                let f = sums.features(
                    ((gx * 4 + 2) as u32).min(w - 1),
                    ((gy * 4 + 2) as u32).min(h - 1),
                );
                m.gmm.log_likelihood(&f) < m.threshold
            })
            .collect();
        let at = |v: &[bool], x: i64, y: i64| {
            x >= 0 && y >= 0 && x < gw && y < gh && v[(y * gw + x) as usize]
        };
        let solid: Vec<bool> = (0..gh * gw)
            .map(|i| {
                let (gx, gy) = (i % gw, i / gw);
                (-1..=1)
                    .flat_map(|dy| (-1..=1).map(move |dx| (dx, dy)))
                    .filter(|&(dx, dy)| at(&keep, gx + dx, gy + dy))
                    .count()
                    >= 5
            })
            .collect();
        let mut out = GrayImage::zeros(w, h);
        for y in 0..h as i64 {
            for x in 0..w as i64 {
                let (gx, gy) = (x / 4, y / 4);
                let near = (-2..=2).any(|dy| (-2..=2).any(|dx| at(&solid, gx + dx, gy + dy)));
                if near {
                    out.data_mut()[(y * w as i64 + x) as usize] = 255;
                }
            }
        }
        out
    }

    #[test]
    fn the_bounded_floor_test_and_the_mask_equal_the_direct_ones() {
        assert_eq!(LOG_FLOOR, 1e-300f64.ln());
        // Gravel with a smooth object and a bright print on it; the floor model learns from
        // features of gravel pixels, with 1 to 5 components.
        let mut rng = crate::fallback::rng::SplitMix64(8);
        let (w, h) = (97u32, 61u32);
        let mut img = GrayImage::zeros(w, h);
        let object = |x: u32, y: u32| (30..60).contains(&x) && (20..45).contains(&y);
        for (i, p) in img.data_mut().iter_mut().enumerate() {
            let (x, y) = (i as u32 % w, i as u32 / w);
            *p = if object(x, y) {
                200 + (x % 3) as u8
            } else if x > 75 {
                ((x / 5 + y / 5) % 2) as u8 * 250
            } else {
                60 + (rng.next() % 70) as u8
            };
        }
        let floor: Vec<[f64; 2]> = (0..600)
            .map(|_| loop {
                let (x, y) = ((rng.next() % 70) as u32, (rng.next() % 61) as u32);
                if !(25..65).contains(&x) || !(15..50).contains(&y) {
                    break features(&img, x, y);
                }
            })
            .collect();
        let mut scratch = GridScratch::default();
        let (mut bounded, mut total) = (0, 0);
        for k in 1..=5 {
            let m = FloorModel::fit(&floor, k).expect("enough floor pixels");
            // Every feature value on a grid over the range, the thresholds' neighbourhood
            // included, and far outside it (underflowing densities).
            for a in 0..=120 {
                for b in 0..=60 {
                    let f = [f64::from(a) * 2.2 - 5.0, f64::from(b) * 1.9 - 3.0];
                    let direct = m.gmm.log_likelihood(&f) >= m.threshold;
                    assert_eq!(m.is_floor(&f), direct, "k {k} {f:?}");
                    let g = &m.gmm;
                    let top = (0..k)
                        .map(|j| g.log_density_weighted(j, &f))
                        .fold(f64::NEG_INFINITY, f64::max);
                    bounded += usize::from(
                        top.max(LOG_FLOOR) - BOUND_MARGIN >= m.threshold
                            || (top + g.log_components()).max(LOG_FLOOR) + BOUND_MARGIN
                                < m.threshold,
                    );
                    total += 1;
                }
            }
            for f in [[1e6, 1e6], [-1e6, 0.0], [0.0, 1e300]] {
                assert_eq!(m.is_floor(&f), m.gmm.log_likelihood(&f) >= m.threshold);
            }
            let mask = m.mask_with(&img, &mut scratch);
            assert_eq!(mask, reference_mask(&m, &img), "k {k}");
            // The gravel is masked, the object and the print are kept.
            let (zeros, kept) = mask.data().iter().fold((0, 0), |(z, o), &v| match v {
                0 => (z + 1, o),
                255 => (z, o + 1),
                _ => (z, o),
            });
            assert!(
                zeros > 500 && kept > 1500 && zeros + kept == w * h,
                "k {k}: {zeros} {kept}"
            );
            assert_eq!(m.mask(&img), reference_mask(&m, &img), "k {k}");
        }
        // Most values are decided by the bounds alone.
        assert!(bounded * 10 > total * 8, "{bounded} of {total}");
    }

    #[test]
    fn features_of_many_or_few_pixels_are_the_features() {
        let mut rng = crate::fallback::rng::SplitMix64(4);
        let (w, h) = (50u32, 40u32);
        let mut img = GrayImage::zeros(w, h);
        img.data_mut()
            .iter_mut()
            .for_each(|p| *p = rng.next() as u8);
        // 5 pixels take the windows, 100 the integral images (2000 / 160 = 12.5).
        for n in [0usize, 5, 12, 13, 100] {
            let at: Vec<(u32, u32)> = (0..n)
                .map(|_| ((rng.next() % 50) as u32, (rng.next() % 40) as u32))
                .collect();
            let want: Vec<[f64; 2]> = at.iter().map(|&(x, y)| features(&img, x, y)).collect();
            assert_eq!(features_of(&img, &at), want, "{n}");
        }
    }

    #[test]
    fn features_are_level_and_contrast() {
        let mut img = GrayImage::zeros(9, 9);
        img.data_mut().iter_mut().for_each(|p| *p = 100);
        assert_eq!(features(&img, 4, 4), [100.0, 0.0]);
        img.data_mut()[4 * 9 + 4] = 200;
        // One bright pixel in 81: the mean rises by 100/81; its four neighbours each see a
        // central difference of 100 (half of it counted), 200/81 on average.
        let f = features(&img, 4, 4);
        assert!((f[0] - (8000.0 + 200.0) / 81.0).abs() < 1e-12, "{f:?}");
        assert!((f[1] - 200.0 / 81.0).abs() < 1e-12, "{f:?}");
        // The window of the corner pixel reaches (4, 4), its far corner: the mean holds it once,
        // and of the gradients only those at (3, 4) and (4, 3) see it (50 each).
        let g = features(&img, 0, 0);
        assert!((g[0] - 8200.0 / 81.0).abs() < 1e-12, "{g:?}");
        assert!((g[1] - 100.0 / 81.0).abs() < 1e-12, "{g:?}");
    }
}
