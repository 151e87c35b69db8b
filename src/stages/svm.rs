//! A support vector machine with an RBF kernel and probability outputs (paper Section 2.8):
//! the classifier that labels a candidate's word histogram.
//!
//! The method is libsvm's (Chang and Lin), written here from its papers:
//!
//! * **Training** of each two-class C-SVC by sequential minimal optimisation with Fan, Chen and
//!   Lin's second-order working-set selection (JMLR 2005), stopping when the largest violation
//!   of the optimality conditions is below [`SvmParams::tolerance`];
//! * **multi-class** by one-against-one: a machine for every pair of classes;
//! * **probabilities** per pair by Platt's sigmoid fitted, with Lin, Lin and Weng's Newton
//!   method (Machine Learning 2007), to decision values from a seeded
//!   [`SvmParams::probability_folds`]-fold cross-validation, then coupled into one
//!   distribution over all classes by Wu, Lin and Weng's second method (JMLR 2004).
//!
//! Why not a crate: on the same samples (`tests/data/svm/crate_comparison`, one run, this
//! machine), 17 classes of 60 word histograms of 200 words, this module trained in 0.28 s,
//! probabilities included, with held-out accuracy 0.725; smartcore 0.4.10's `MultiClassSVC`
//! took 15.1 s for 0.724 with no probabilities (and unwraps inside its fit), linfa-svm 0.8.1
//! one-against-all with Platt sigmoids 4.6 s for 0.722 with no coupled class distribution.
//! Neither offers libsvm's coupled probabilities, both bring ndarray-based stacks outside the
//! project's packages. The decision values equal libsvm's within 3.6e-7
//! (`tests/svm_libsvm.rs`).
//!
//! Exactness: arithmetic is `f64` in fixed orders, the folds come from SplitMix64 of
//! [`SvmParams::seed`], and every tie (working-set choice, predicted class) goes to the lowest
//! index, so the same samples and parameters give the same model bit for bit.

use crate::fallback::rng::SplitMix64;
use crate::{Error, Result};

/// The most samples one two-class problem may have: its kernel matrix is kept whole
/// (`n² · 8` bytes, 288 MB at this limit).
pub const MAX_PAIR_SAMPLES: usize = 6000;

/// The smallest cost `C`: below it every machine is the prior alone.
pub const MIN_C: f64 = 1e-6;

/// The RBF widths accepted: outside, every kernel value is 0 or 1 (for samples of unit scale,
/// as histograms are) and the machines say nothing.
pub const GAMMA_RANGE: std::ops::RangeInclusive<f64> = 1e-9..=1e9;

/// The largest cost `C`: beyond it a pair of identical samples with opposite labels makes the
/// optimiser's steps so large that it stalls.
pub const MAX_C: f64 = 1e6;

/// The smallest stopping tolerance: below it the optimality gap may never close in `f64`.
pub const MIN_TOLERANCE: f64 = 1e-9;

/// Parameters of [`Svm::train`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SvmParams {
    /// Cost of a margin violation, in `[`[`MIN_C`]`, `[`MAX_C`]`]`.
    pub c: f64,
    /// RBF width: `K(x, y) = exp(-gamma |x - y|²)`, in [`GAMMA_RANGE`].
    pub gamma: f64,
    /// Stopping tolerance of the optimiser (libsvm's `eps`, 1e-3 there), at least
    /// [`MIN_TOLERANCE`].
    pub tolerance: f64,
    /// Folds of the cross-validation whose decision values fit the sigmoids, at least 2.
    pub probability_folds: usize,
    /// Seed of the folds.
    pub seed: u64,
}

impl Default for SvmParams {
    fn default() -> Self {
        Self {
            c: 10.0,
            gamma: 1.0,
            tolerance: 1e-3,
            probability_folds: 5,
            seed: 0,
        }
    }
}

impl SvmParams {
    /// Checks the ranges of the fields' docs.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming the field out of range.
    pub fn validate(&self) -> Result<()> {
        if !(MIN_C..=MAX_C).contains(&self.c) {
            return Err(Error::param(
                "c",
                format!("must be in [{MIN_C}, {MAX_C}], got {}", self.c),
            ));
        }
        if !GAMMA_RANGE.contains(&self.gamma) {
            return Err(Error::param(
                "gamma",
                format!(
                    "must be in [{}, {}], got {}",
                    GAMMA_RANGE.start(),
                    GAMMA_RANGE.end(),
                    self.gamma
                ),
            ));
        }
        if !(self.tolerance.is_finite() && self.tolerance >= MIN_TOLERANCE) {
            return Err(Error::param(
                "tolerance",
                format!(
                    "must be finite and >= {MIN_TOLERANCE}, got {}",
                    self.tolerance
                ),
            ));
        }
        if self.probability_folds < 2 {
            return Err(Error::param(
                "probability_folds",
                format!("must be at least 2, got {}", self.probability_folds),
            ));
        }
        Ok(())
    }
}

/// The machine of one pair of classes `(first, second)`: `f(x) = Σ coef_i K(sv_i, x) - rho`,
/// positive for `first`; `P(first | x) = 1 / (1 + exp(a f(x) + b))`.
#[derive(Clone, Debug, PartialEq)]
pub struct PairMachine {
    /// Index of the class that a positive decision value means.
    pub first: usize,
    /// Index of the other class.
    pub second: usize,
    /// `(support vector index, coefficient)`, coefficient `= y_i alpha_i`.
    pub terms: Vec<(usize, f64)>,
    /// Offset of the decision function.
    pub rho: f64,
    /// Sigmoid slope (negative when larger decision values mean `first`).
    pub a: f64,
    /// Sigmoid offset.
    pub b: f64,
}

/// A trained multi-class SVM.
#[derive(Clone, Debug, PartialEq)]
pub struct Svm {
    classes: usize,
    dim: usize,
    gamma: f64,
    support: Vec<Vec<f32>>,
    pairs: Vec<PairMachine>,
}

/// Squared Euclidean distance in `f64`, summed in index order.
fn dist2(a: &[f32], b: &[f32]) -> f64 {
    let mut s = 0.0f64;
    for (x, y) in a.iter().zip(b) {
        let d = f64::from(*x) - f64::from(*y);
        s += d * d;
    }
    s
}

fn rbf(gamma: f64, a: &[f32], b: &[f32]) -> f64 {
    (-gamma * dist2(a, b)).exp()
}

/// The solution of one two-class problem: `alpha_i y_i` per sample and `rho`, and whether the
/// optimality gap closed within the iteration limit.
struct Binary {
    coef: Vec<f64>,
    rho: f64,
    converged: bool,
}

/// SMO with second-order working-set selection on a precomputed kernel matrix `k` (`n × n`,
/// row-major); `y` is `+1` / `-1`.
fn solve(k: &[f64], y: &[f64], c: f64, tolerance: f64) -> Binary {
    const TAU: f64 = 1e-12;
    let n = y.len();
    let mut alpha = vec![0.0f64; n];
    // Gradient of 0.5 a'Qa - e'a, Q_ij = y_i y_j K_ij, at a = 0.
    let mut grad = vec![-1.0f64; n];
    let q = |i: usize, j: usize| y[i] * y[j] * k[i * n + j];
    let up = |a: f64, yi: f64| (yi > 0.0 && a < c) || (yi < 0.0 && a > 0.0);
    let low = |a: f64, yi: f64| (yi > 0.0 && a > 0.0) || (yi < 0.0 && a < c);
    let max_iter = 10_000_000usize.min(100 * n.max(1) * n.max(1)).max(10_000);
    let mut converged = false;
    for _ in 0..max_iter {
        // i: the largest -y_i G_i over I_up.
        let mut gmax = f64::NEG_INFINITY;
        let mut i_sel = usize::MAX;
        for t in 0..n {
            if up(alpha[t], y[t]) {
                let v = -y[t] * grad[t];
                if v > gmax {
                    gmax = v;
                    i_sel = t;
                }
            }
        }
        // j: among I_low with -y_j G_j < gmax, the largest decrease of the objective.
        let mut gmin = f64::INFINITY;
        let mut best = f64::INFINITY;
        let mut j_sel = usize::MAX;
        for t in 0..n {
            if low(alpha[t], y[t]) {
                let v = -y[t] * grad[t];
                gmin = gmin.min(v);
                if i_sel != usize::MAX && v < gmax {
                    let b = gmax - v;
                    let mut a = k[i_sel * n + i_sel] + k[t * n + t] - 2.0 * k[i_sel * n + t];
                    if a <= 0.0 {
                        a = TAU;
                    }
                    let obj = -(b * b) / a;
                    if obj < best {
                        best = obj;
                        j_sel = t;
                    }
                }
            }
        }
        if i_sel == usize::MAX || j_sel == usize::MAX || gmax - gmin < tolerance {
            converged = true;
            break;
        }
        let (i, j) = (i_sel, j_sel);
        let (old_i, old_j) = (alpha[i], alpha[j]);
        let mut quad = k[i * n + i] + k[j * n + j] - 2.0 * k[i * n + j];
        if quad <= 0.0 {
            quad = TAU;
        }
        // The two-variable sub-problem along y_i d_i + y_j d_j = 0, clipped to the box.
        if y[i] != y[j] {
            let delta = (-grad[i] - grad[j]) / quad;
            let diff = alpha[i] - alpha[j];
            alpha[i] += delta;
            alpha[j] += delta;
            if diff > 0.0 && alpha[j] < 0.0 {
                alpha[j] = 0.0;
                alpha[i] = diff;
            } else if diff <= 0.0 && alpha[i] < 0.0 {
                alpha[i] = 0.0;
                alpha[j] = -diff;
            }
            if diff > 0.0 && alpha[i] > c {
                alpha[i] = c;
                alpha[j] = c - diff;
            } else if diff <= 0.0 && alpha[j] > c {
                alpha[j] = c;
                alpha[i] = c + diff;
            }
        } else {
            let delta = (grad[i] - grad[j]) / quad;
            let sum = alpha[i] + alpha[j];
            alpha[i] -= delta;
            alpha[j] += delta;
            if sum > c && alpha[i] > c {
                alpha[i] = c;
                alpha[j] = sum - c;
            } else if sum <= c && alpha[j] < 0.0 {
                alpha[j] = 0.0;
                alpha[i] = sum;
            }
            if sum > c && alpha[j] > c {
                alpha[j] = c;
                alpha[i] = sum - c;
            } else if sum <= c && alpha[i] < 0.0 {
                alpha[i] = 0.0;
                alpha[j] = sum;
            }
        }
        let (di, dj) = (alpha[i] - old_i, alpha[j] - old_j);
        for (t, g) in grad.iter_mut().enumerate() {
            *g += q(t, i) * di + q(t, j) * dj;
        }
    }
    // rho: the mean of y_i G_i over free variables, else the middle of the feasible range.
    let (mut ub, mut lb, mut sum, mut free) = (f64::INFINITY, f64::NEG_INFINITY, 0.0, 0usize);
    for t in 0..n {
        let yg = y[t] * grad[t];
        if alpha[t] >= c {
            if y[t] < 0.0 {
                ub = ub.min(yg);
            } else {
                lb = lb.max(yg);
            }
        } else if alpha[t] <= 0.0 {
            if y[t] > 0.0 {
                ub = ub.min(yg);
            } else {
                lb = lb.max(yg);
            }
        } else {
            free += 1;
            sum += yg;
        }
    }
    let rho = if free > 0 {
        sum / free as f64
    } else if ub.is_finite() && lb.is_finite() {
        (ub + lb) / 2.0
    } else if ub.is_finite() {
        ub
    } else if lb.is_finite() {
        lb
    } else {
        0.0
    };
    Binary {
        coef: alpha.iter().zip(y).map(|(a, yi)| a * yi).collect(),
        rho,
        converged,
    }
}

/// Platt's sigmoid `1 / (1 + exp(a f + b))` fitted to decision values `f` with labels `y`
/// (`+1` / `-1`) by Lin, Lin and Weng's Newton method with backtracking.
fn sigmoid_fit(f: &[f64], y: &[f64]) -> (f64, f64) {
    let prior1 = y.iter().filter(|v| **v > 0.0).count() as f64;
    let prior0 = f.len() as f64 - prior1;
    let (max_iter, min_step, sigma, eps) = (100, 1e-10, 1e-12, 1e-5);
    let hi = (prior1 + 1.0) / (prior1 + 2.0);
    let lo = 1.0 / (prior0 + 2.0);
    let t: Vec<f64> = y.iter().map(|v| if *v > 0.0 { hi } else { lo }).collect();
    let mut a = 0.0f64;
    let mut b = ((prior0 + 1.0) / (prior1 + 1.0)).ln();
    let objective = |a: f64, b: f64| -> f64 {
        let mut fval = 0.0;
        for (fi, ti) in f.iter().zip(&t) {
            let z = fi * a + b;
            fval += if z >= 0.0 {
                ti * z + (-z).exp().ln_1p()
            } else {
                (ti - 1.0) * z + z.exp().ln_1p()
            };
        }
        fval
    };
    let mut fval = objective(a, b);
    for _ in 0..max_iter {
        let (mut h11, mut h22, mut h21, mut g1, mut g2) = (sigma, sigma, 0.0, 0.0, 0.0);
        for (fi, ti) in f.iter().zip(&t) {
            let z = fi * a + b;
            let (p, q) = if z >= 0.0 {
                let e = (-z).exp();
                (e / (1.0 + e), 1.0 / (1.0 + e))
            } else {
                let e = z.exp();
                (1.0 / (1.0 + e), e / (1.0 + e))
            };
            let d2 = p * q;
            h11 += fi * fi * d2;
            h22 += d2;
            h21 += fi * d2;
            let d1 = ti - p;
            g1 += fi * d1;
            g2 += d1;
        }
        if g1.abs() < eps && g2.abs() < eps {
            break;
        }
        let det = h11 * h22 - h21 * h21;
        let da = -(h22 * g1 - h21 * g2) / det;
        let db = -(-h21 * g1 + h11 * g2) / det;
        let gd = g1 * da + g2 * db;
        let mut step = 1.0;
        while step >= min_step {
            let (na, nb) = (a + step * da, b + step * db);
            let nf = objective(na, nb);
            if nf < fval + 1e-4 * step * gd {
                a = na;
                b = nb;
                fval = nf;
                break;
            }
            step /= 2.0;
        }
        if step < min_step {
            break;
        }
    }
    (a, b)
}

/// Wu, Lin and Weng's second coupling method: the class distribution `p` from pairwise
/// probabilities `r[i][j] = P(i | i or j)`.
fn couple(r: &[Vec<f64>]) -> Vec<f64> {
    let k = r.len();
    let mut p = vec![1.0 / k as f64; k];
    let mut q = vec![vec![0.0f64; k]; k];
    for t in 0..k {
        for j in 0..k {
            if j == t {
                continue;
            }
            q[t][t] += r[j][t] * r[j][t];
            q[t][j] = -r[j][t] * r[t][j];
        }
    }
    let max_iter = 100.max(k);
    let eps = 0.005 / k as f64;
    let mut qp = vec![0.0f64; k];
    for _ in 0..max_iter {
        let mut pqp = 0.0;
        for t in 0..k {
            qp[t] = (0..k).map(|j| q[t][j] * p[j]).sum();
            pqp += p[t] * qp[t];
        }
        let max_err = (0..k).map(|t| (qp[t] - pqp).abs()).fold(0.0, f64::max);
        if max_err < eps {
            break;
        }
        for t in 0..k {
            let diff = (-qp[t] + pqp) / q[t][t];
            p[t] += diff;
            pqp = (pqp + diff * (diff * q[t][t] + 2.0 * qp[t])) / (1.0 + diff) / (1.0 + diff);
            for j in 0..k {
                qp[j] = (qp[j] + diff * q[t][j]) / (1.0 + diff);
                p[j] /= 1.0 + diff;
            }
        }
    }
    p
}

fn kernel_matrix(gamma: f64, x: &[&[f32]]) -> Vec<f64> {
    let n = x.len();
    let mut k = vec![0.0f64; n * n];
    for i in 0..n {
        k[i * n + i] = 1.0;
        for j in 0..i {
            let v = rbf(gamma, x[i], x[j]);
            k[i * n + j] = v;
            k[j * n + i] = v;
        }
    }
    k
}

/// Decision values of a cross-validation on one two-class problem (`k` its kernel matrix).
fn cross_validated(
    k: &[f64],
    y: &[f64],
    p: &SvmParams,
    rng: &mut SplitMix64,
) -> std::result::Result<Vec<f64>, ()> {
    let n = y.len();
    let mut perm: Vec<usize> = (0..n).collect();
    for i in 0..n {
        let j = i + rng.below((n - i) as u64) as usize;
        perm.swap(i, j);
    }
    let folds = p.probability_folds.min(n);
    let mut dec = vec![0.0f64; n];
    for f in 0..folds {
        let (begin, end) = (f * n / folds, (f + 1) * n / folds);
        let train: Vec<usize> = perm[..begin].iter().chain(&perm[end..]).copied().collect();
        let test = &perm[begin..end];
        let pos = train.iter().filter(|&&t| y[t] > 0.0).count();
        if pos == 0 || pos == train.len() {
            // One class only in the training folds: its decision is certain.
            let v = if pos == 0 { -1.0 } else { 1.0 };
            for &t in test {
                dec[t] = v;
            }
            continue;
        }
        let m = train.len();
        let mut sub = vec![0.0f64; m * m];
        for (a, &ia) in train.iter().enumerate() {
            for (b, &ib) in train.iter().enumerate() {
                sub[a * m + b] = k[ia * n + ib];
            }
        }
        let ys: Vec<f64> = train.iter().map(|&t| y[t]).collect();
        let sol = solve(&sub, &ys, p.c, p.tolerance);
        if !sol.converged {
            return Err(());
        }
        for &t in test {
            let mut s = 0.0;
            for (a, &ia) in train.iter().enumerate() {
                s += sol.coef[a] * k[t * n + ia];
            }
            dec[t] = s - sol.rho;
        }
    }
    Ok(dec)
}

impl Svm {
    /// Trains on `samples` (all of one length, finite) with class indices `labels`
    /// (`0..classes`, every class present at least once, at least two classes).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] for invalid parameters, no samples, a sample of another
    /// length or with a non-finite value, a label outside `0..classes`, a class without
    /// samples, fewer than two classes, or a pair of classes with more than
    /// [`MAX_PAIR_SAMPLES`] samples.
    pub fn train(
        samples: &[Vec<f32>],
        labels: &[usize],
        classes: usize,
        p: &SvmParams,
    ) -> Result<Self> {
        p.validate()?;
        if classes < 2 {
            return Err(Error::param(
                "classes",
                format!("need at least 2, got {classes}"),
            ));
        }
        if samples.len() != labels.len() {
            return Err(Error::param(
                "labels",
                format!("{} labels for {} samples", labels.len(), samples.len()),
            ));
        }
        let dim = samples.first().map_or(0, Vec::len);
        if dim == 0 {
            return Err(Error::param(
                "samples",
                "need at least one non-empty sample",
            ));
        }
        for (i, s) in samples.iter().enumerate() {
            if s.len() != dim {
                return Err(Error::param(
                    "samples",
                    format!("sample {i} has {} values, sample 0 has {dim}", s.len()),
                ));
            }
            if s.iter().any(|v| !v.is_finite()) {
                return Err(Error::param(
                    "samples",
                    format!("sample {i} has a non-finite value"),
                ));
            }
        }
        if classes > samples.len() {
            return Err(Error::param(
                "classes",
                format!(
                    "{classes} classes need at least as many samples, got {}",
                    samples.len()
                ),
            ));
        }
        let mut members: Vec<Vec<usize>> = vec![Vec::new(); classes];
        for (i, &l) in labels.iter().enumerate() {
            if l >= classes {
                return Err(Error::param(
                    "labels",
                    format!("label {l} of sample {i} is not below {classes}"),
                ));
            }
            members[l].push(i);
        }
        if let Some(c) = members.iter().position(Vec::is_empty) {
            return Err(Error::param("labels", format!("class {c} has no sample")));
        }
        for a in 0..classes {
            for b in a + 1..classes {
                let n = members[a].len() + members[b].len();
                if n > MAX_PAIR_SAMPLES {
                    return Err(Error::param(
                        "samples",
                        format!(
                            "classes {a} and {b} have {n} samples together, at most \
                             {MAX_PAIR_SAMPLES} are supported"
                        ),
                    ));
                }
            }
        }
        let mut rng = SplitMix64(p.seed);
        let mut sv_of_sample: Vec<Option<usize>> = vec![None; samples.len()];
        let mut support: Vec<Vec<f32>> = Vec::new();
        let mut pairs = Vec::new();
        for a in 0..classes {
            for b in a + 1..classes {
                let idx: Vec<usize> = members[a].iter().chain(&members[b]).copied().collect();
                let x: Vec<&[f32]> = idx.iter().map(|&i| samples[i].as_slice()).collect();
                let y: Vec<f64> = idx
                    .iter()
                    .map(|&i| if labels[i] == a { 1.0 } else { -1.0 })
                    .collect();
                let k = kernel_matrix(p.gamma, &x);
                let stalled = || {
                    Error::param(
                        "tolerance",
                        format!(
                            "the optimiser did not reach tolerance {} for classes {a} and {b}; \
                             raise it or lower c",
                            p.tolerance
                        ),
                    )
                };
                let dec = cross_validated(&k, &y, p, &mut rng).map_err(|()| stalled())?;
                let (mut sa, mut sb) = sigmoid_fit(&dec, &y);
                if sa > 0.0 {
                    // The held-out decisions contradict the machine (one sample of a class,
                    // say, held out against the other class alone): a sigmoid rising with the
                    // other class would invert every probability. Use the plain logistic of
                    // the decision value, shifted by the pair's prior.
                    let first = y.iter().filter(|v| **v > 0.0).count() as f64;
                    let second = y.len() as f64 - first;
                    (sa, sb) = (-1.0, ((second + 1.0) / (first + 1.0)).ln());
                }
                let sol = solve(&k, &y, p.c, p.tolerance);
                if !sol.converged {
                    return Err(stalled());
                }
                let mut terms = Vec::new();
                for (t, &coef) in sol.coef.iter().enumerate() {
                    if coef != 0.0 {
                        let i = idx[t];
                        let sv = *sv_of_sample[i].get_or_insert_with(|| {
                            support.push(samples[i].clone());
                            support.len() - 1
                        });
                        terms.push((sv, coef));
                    }
                }
                pairs.push(PairMachine {
                    first: a,
                    second: b,
                    terms,
                    rho: sol.rho,
                    a: sa,
                    b: sb,
                });
            }
        }
        Ok(Self {
            classes,
            dim,
            gamma: p.gamma,
            support,
            pairs,
        })
    }

    /// A model from its parts (a model file's).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] when the parts do not fit together: fewer than two classes,
    /// a gamma that is not finite and positive, support vectors of another length than `dim`
    /// or with non-finite values, not one machine per pair of classes in the order
    /// `(0,1), (0,2), …, (1,2), …`, a term naming a missing support vector, or a non-finite
    /// coefficient.
    pub fn from_parts(
        classes: usize,
        dim: usize,
        gamma: f64,
        support: Vec<Vec<f32>>,
        pairs: Vec<PairMachine>,
    ) -> Result<Self> {
        if classes < 2 {
            return Err(Error::param(
                "classes",
                format!("need at least 2, got {classes}"),
            ));
        }
        if dim == 0 {
            return Err(Error::param("dim", "must be at least 1"));
        }
        if !GAMMA_RANGE.contains(&gamma) {
            return Err(Error::param(
                "gamma",
                format!(
                    "must be in [{}, {}], got {gamma}",
                    GAMMA_RANGE.start(),
                    GAMMA_RANGE.end()
                ),
            ));
        }
        for (i, s) in support.iter().enumerate() {
            if s.len() != dim || s.iter().any(|v| !v.is_finite()) {
                return Err(Error::param(
                    "support",
                    format!("support vector {i} is not {dim} finite values"),
                ));
            }
        }
        let needed = classes.checked_mul(classes - 1).map(|n| n / 2);
        if needed != Some(pairs.len()) {
            return Err(Error::param(
                "pairs",
                format!(
                    "{classes} classes need {} machines, got {}",
                    needed.map_or_else(|| "too many".to_string(), |n| n.to_string()),
                    pairs.len()
                ),
            ));
        }
        let mut expected = Vec::with_capacity(pairs.len());
        for a in 0..classes {
            for b in a + 1..classes {
                expected.push((a, b));
            }
        }
        for (m, (pm, &(a, b))) in pairs.iter().zip(&expected).enumerate() {
            if (pm.first, pm.second) != (a, b) {
                return Err(Error::param(
                    "pairs",
                    format!(
                        "machine {m} is for classes ({}, {}), expected ({a}, {b})",
                        pm.first, pm.second
                    ),
                ));
            }
            if !(pm.rho.is_finite() && pm.a.is_finite() && pm.b.is_finite()) {
                return Err(Error::param(
                    "pairs",
                    format!("machine {m} has a non-finite value"),
                ));
            }
            for &(sv, coef) in &pm.terms {
                if sv >= support.len() || !coef.is_finite() {
                    return Err(Error::param(
                        "pairs",
                        format!("machine {m} has a bad term ({sv}, {coef})"),
                    ));
                }
            }
        }
        Ok(Self {
            classes,
            dim,
            gamma,
            support,
            pairs,
        })
    }

    /// Number of classes.
    pub fn classes(&self) -> usize {
        self.classes
    }

    /// Length of a sample.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The RBF width.
    pub fn gamma(&self) -> f64 {
        self.gamma
    }

    /// The support vectors, shared by the machines.
    pub fn support(&self) -> &[Vec<f32>] {
        &self.support
    }

    /// The machines, one per pair of classes in the order `(0,1), (0,2), …, (1,2), …`.
    pub fn pairs(&self) -> &[PairMachine] {
        &self.pairs
    }

    /// The decision value of each machine for `x`, in the order of [`Svm::pairs`]: positive for
    /// the pair's `first` class.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] when `x` is not [`Svm::dim`] finite values.
    pub fn decision_values(&self, x: &[f32]) -> Result<Vec<f64>> {
        if x.len() != self.dim {
            return Err(Error::param(
                "sample",
                format!("has {} values, the model takes {}", x.len(), self.dim),
            ));
        }
        if x.iter().any(|v| !v.is_finite()) {
            return Err(Error::param("sample", "has a non-finite value"));
        }
        let kx: Vec<f64> = self.support.iter().map(|s| rbf(self.gamma, s, x)).collect();
        let dec: Vec<f64> = self
            .pairs
            .iter()
            .map(|pm| pm.terms.iter().map(|&(sv, c)| c * kx[sv]).sum::<f64>() - pm.rho)
            .collect();
        if let Some(m) = dec.iter().position(|v| !v.is_finite()) {
            return Err(Error::param(
                "model",
                format!("machine {m}'s decision value is not finite (its coefficients overflow)"),
            ));
        }
        Ok(dec)
    }

    /// The probability of each class for `x`.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] when `x` is not [`Svm::dim`] finite values.
    pub fn probabilities(&self, x: &[f32]) -> Result<Vec<f64>> {
        const MIN_P: f64 = 1e-7;
        let dec = self.decision_values(x)?;
        let mut r = vec![vec![0.0f64; self.classes]; self.classes];
        for (pm, f) in self.pairs.iter().zip(dec) {
            let z = f * pm.a + pm.b;
            let p = if z >= 0.0 {
                (-z).exp() / (1.0 + (-z).exp())
            } else {
                1.0 / (1.0 + z.exp())
            };
            let p = p.clamp(MIN_P, 1.0 - MIN_P);
            r[pm.first][pm.second] = p;
            r[pm.second][pm.first] = 1.0 - p;
        }
        Ok(couple(&r))
    }

    /// The most probable class (ties to the lowest index) and its probability.
    ///
    /// # Errors
    /// As [`Svm::probabilities`].
    pub fn predict(&self, x: &[f32]) -> Result<(usize, f64)> {
        let p = self.probabilities(x)?;
        Ok(argmax(&p))
    }
}

/// The index of the largest value (ties to the lowest index) and the value. NaN never wins;
/// an empty or all-NaN slice gives `(0, -inf)`.
pub fn argmax(p: &[f64]) -> (usize, f64) {
    let mut best = (0, f64::NEG_INFINITY);
    for (i, &v) in p.iter().enumerate() {
        if v > best.1 {
            best = (i, v);
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two Gaussian blobs per class on a ring, seeded.
    fn blobs(classes: usize, per: usize, seed: u64, spread: f32) -> (Vec<Vec<f32>>, Vec<usize>) {
        let mut rng = SplitMix64(seed);
        let mut x = Vec::new();
        let mut y = Vec::new();
        for c in 0..classes {
            let ang = c as f32 * std::f32::consts::TAU / classes as f32;
            for _ in 0..per {
                let dx = (rng.unit() - 0.5) * spread;
                let dy = (rng.unit() - 0.5) * spread;
                x.push(vec![ang.cos() + dx, ang.sin() + dy]);
                y.push(c);
            }
        }
        (x, y)
    }

    #[test]
    fn separable_classes_are_learned_and_probabilities_sum_to_one() {
        let (x, y) = blobs(4, 30, 1, 0.6);
        let svm = Svm::train(&x, &y, 4, &SvmParams::default()).unwrap();
        let (xt, yt) = blobs(4, 30, 2, 0.6);
        let mut right = 0;
        for (s, &l) in xt.iter().zip(&yt) {
            let p = svm.probabilities(s).unwrap();
            assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-6, "{p:?}");
            let (c, conf) = argmax(&p);
            assert!(conf > 0.25);
            right += usize::from(c == l);
        }
        assert!(right >= 118, "{right} of 120 held-out samples right");
    }

    #[test]
    fn overlapping_classes_give_uncertain_probabilities() {
        let (x, y) = blobs(2, 40, 3, 0.6);
        let svm = Svm::train(&x, &y, 2, &SvmParams::default()).unwrap();
        // Halfway between the two blobs (at (1,0) and (-1,0)) neither class is sure.
        let p = svm.probabilities(&[0.0, 0.0]).unwrap();
        assert!((0.2..0.8).contains(&p[0]), "{p:?}");
        // At a blob's centre its class is.
        let p = svm.probabilities(&[1.0, 0.0]).unwrap();
        assert!(p[0] > 0.9, "{p:?}");
        let p = svm.probabilities(&[-1.0, 0.0]).unwrap();
        assert!(p[1] > 0.9, "{p:?}");
    }

    #[test]
    fn the_solver_meets_the_optimality_conditions() {
        // XOR: not linearly separable, the RBF machine separates it.
        let x: Vec<Vec<f32>> = vec![
            vec![0.0, 0.0],
            vec![1.0, 1.0],
            vec![0.0, 1.0],
            vec![1.0, 0.0],
        ];
        let y = vec![1.0, 1.0, -1.0, -1.0];
        let xs: Vec<&[f32]> = x.iter().map(Vec::as_slice).collect();
        let k = kernel_matrix(2.0, &xs);
        let c = 100.0;
        let sol = solve(&k, &y, c, 1e-6);
        let sum: f64 = sol.coef.iter().sum();
        assert!(sum.abs() < 1e-9, "y'alpha = {sum}");
        for i in 0..4 {
            let f: f64 = (0..4).map(|j| sol.coef[j] * k[i * 4 + j]).sum::<f64>() - sol.rho;
            let alpha = sol.coef[i] * y[i];
            assert!((-1e-12..=c + 1e-12).contains(&alpha));
            // Free support vectors sit on the margin: y f = 1.
            if alpha > 1e-9 && alpha < c - 1e-9 {
                assert!(
                    (y[i] * f - 1.0).abs() < 1e-4,
                    "sample {i}: y f = {}",
                    y[i] * f
                );
            } else {
                assert!(y[i] * f >= 1.0 - 1e-4, "sample {i}: y f = {}", y[i] * f);
            }
        }
    }

    #[test]
    fn one_seed_gives_one_model() {
        let (x, y) = blobs(3, 25, 4, 1.2);
        let p = SvmParams {
            seed: 9,
            ..SvmParams::default()
        };
        let a = Svm::train(&x, &y, 3, &p).unwrap();
        let b = Svm::train(&x, &y, 3, &p).unwrap();
        assert_eq!(a, b);
        let c = Svm::train(&x, &y, 3, &SvmParams { seed: 10, ..p }).unwrap();
        // Other folds, other sigmoids; the machines themselves are the same.
        assert_ne!(a.pairs()[0].a, c.pairs()[0].a);
        assert_eq!(a.pairs()[0].terms, c.pairs()[0].terms);
    }

    #[test]
    fn coupling_recovers_a_consistent_distribution() {
        let truth = [0.5, 0.3, 0.2];
        let r: Vec<Vec<f64>> = (0..3)
            .map(|i| {
                (0..3)
                    .map(|j| {
                        if i == j {
                            0.0
                        } else {
                            truth[i] / (truth[i] + truth[j])
                        }
                    })
                    .collect()
            })
            .collect();
        let p = couple(&r);
        for (a, b) in p.iter().zip(&truth) {
            assert!((a - b).abs() < 1e-3, "{p:?}");
        }
    }

    #[test]
    fn bad_input_is_an_error() {
        let (x, y) = blobs(2, 5, 5, 0.5);
        let p = SvmParams::default();
        assert!(Svm::train(&x, &y, 1, &p).is_err());
        assert!(Svm::train(&x, &y, 3, &p).is_err(), "class 2 has no sample");
        assert!(Svm::train(&x, &y[1..], 2, &p).is_err());
        assert!(Svm::train(&[], &[], 2, &p).is_err());
        let mut bad = x.clone();
        bad[3] = vec![f32::NAN, 0.0];
        assert!(Svm::train(&bad, &y, 2, &p).is_err());
        bad[3] = vec![0.0];
        assert!(Svm::train(&bad, &y, 2, &p).is_err());
        let mut yl = y.clone();
        yl[0] = 7;
        assert!(Svm::train(&x, &yl, 2, &p).is_err());
        for q in [
            SvmParams { c: 0.0, ..p },
            SvmParams {
                c: f64::INFINITY,
                ..p
            },
            SvmParams { gamma: -1.0, ..p },
            SvmParams {
                gamma: f64::NAN,
                ..p
            },
            SvmParams {
                tolerance: 0.0,
                ..p
            },
            SvmParams {
                probability_folds: 1,
                ..p
            },
        ] {
            assert!(Svm::train(&x, &y, 2, &q).is_err(), "{q:?}");
        }
        for q in [
            SvmParams {
                c: MAX_C * 2.0,
                ..p
            },
            SvmParams {
                tolerance: MIN_TOLERANCE / 2.0,
                ..p
            },
        ] {
            assert!(Svm::train(&x, &y, 2, &q).is_err(), "{q:?}");
        }
        assert!(Svm::train(&x, &y, usize::MAX, &p).is_err());
        assert!(Svm::from_parts(usize::MAX, 1, 1.0, vec![], vec![]).is_err());
        assert!(Svm::from_parts(200_000, 1, 1.0, vec![], vec![]).is_err());
        let svm = Svm::train(&x, &y, 2, &p).unwrap();
        assert!(svm.probabilities(&[0.0]).is_err());
        // Coefficients whose sum overflows: an error, not a uniform distribution.
        let inf = PairMachine {
            first: 0,
            second: 1,
            terms: vec![(0, 1e308), (0, 1e308)],
            rho: 0.0,
            a: 0.0,
            b: 0.0,
        };
        let m = Svm::from_parts(2, 1, 1.0, vec![vec![0.0]], vec![inf]).unwrap();
        assert!(m.probabilities(&[0.0]).is_err());
        assert!(svm.probabilities(&[0.0, f32::INFINITY]).is_err());
        // Parts that do not fit.
        type Edit<'a> = &'a dyn Fn(&mut Vec<PairMachine>, &mut Vec<Vec<f32>>);
        let parts = |f: Edit| {
            let mut pairs = svm.pairs().to_vec();
            let mut sv = svm.support().to_vec();
            f(&mut pairs, &mut sv);
            Svm::from_parts(2, 2, 1.0, sv, pairs)
        };
        assert!(parts(&|_, _| {}).is_ok());
        assert!(parts(&|p, _| p[0].terms.push((999, 1.0))).is_err());
        assert!(parts(&|p, _| p[0].rho = f64::NAN).is_err());
        assert!(parts(&|p, _| p[0].second = 0).is_err());
        assert!(parts(&|p, _| p.clear()).is_err());
        assert!(parts(&|_, s| s[0].push(1.0)).is_err());
        assert!(Svm::from_parts(2, 2, 0.0, svm.support().to_vec(), svm.pairs().to_vec()).is_err());
    }

    #[test]
    fn a_single_sample_per_class_trains() {
        let x = vec![vec![0.0f32, 0.0], vec![1.0, 1.0]];
        let svm = Svm::train(&x, &[0, 1], 2, &SvmParams::default()).unwrap();
        let p0 = svm.probabilities(&[0.0, 0.0]).unwrap();
        let p1 = svm.probabilities(&[1.0, 1.0]).unwrap();
        assert!(p0[0] > p1[0], "{p0:?} {p1:?}");
    }
}
