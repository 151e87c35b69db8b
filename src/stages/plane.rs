//! RANSAC plane detection (paper Section 2.4: the floor model is found in the map with RANSAC and
//! its points removed before candidate extraction), after PCL's `SACSegmentation` with
//! `SACMODEL_PLANE`, `SAC_RANSAC` and `setOptimizeCoefficients(true)`.
//!
//! Seeded and deterministic: the same cloud, parameters and seed give the same plane on every
//! machine. The random generator is SplitMix64 (`fallback::rng`).

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::fallback::rng::SplitMix64;
use crate::geometry::PointCloud;
use crate::{Error, Result};

/// Largest number of RANSAC iterations [`ransac_plane`] accepts (on the order of 10 s for a cloud
/// of 10^5 points; PCL's default is 10^4).
pub const MAX_ITERATIONS: usize = 1_000_000;

/// PCL's `SampleConsensus` probability, the pipeline's default (`floor.probability`).
pub const PCL_PROBABILITY: f64 = 0.99;

/// Points counted between two checks of whether a plane can still beat the best one.
const COUNT_CHUNK: usize = 1024;

/// Parameters of [`ransac_plane`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneParams {
    /// Inlier distance: a point is an inlier when its distance to the plane is `<= threshold`,
    /// in the cloud's units (metres in the pipeline), finite and > 0. Default 0.01.
    pub threshold: f64,
    /// Most RANSAC iterations (samples of three points, degenerate ones included),
    /// 1..=[`MAX_ITERATIONS`]. Default 1000.
    pub iterations: usize,
    /// PCL's adaptive stop: sampling ends once, with this probability, one sample of three
    /// inliers of the best plane so far has been drawn (after `k = ln(1 − p) / ln(1 − w³)`
    /// samples, `w` the best plane's inlier fraction), `iterations` being the bound; in
    /// (0, 1]. Default 1: never early, exactly `iterations` samples (the most thorough search,
    /// whose refit lands within 0.01° of PCL's plane on the real scan of the tests; PCL's own
    /// 0.99, [`PCL_PROBABILITY`], samples far less and lands within 0.03°). Seeded either
    /// way: the same input gives the same plane.
    pub probability: f64,
    /// Seed of the sampler. Default 1.
    pub seed: u64,
    /// When set, candidate planes whose unit normal makes an angle larger than
    /// [`PlaneParams::angle_tolerance_deg`] with both `expected_normal` and its opposite are
    /// rejected (PCL's `SACMODEL_PERPENDICULAR_PLANE` with `setAxis`/`setEpsAngle`). Any non-zero
    /// length; dimensionless. Default `None`.
    pub expected_normal: Option<[f64; 3]>,
    /// Angle tolerance for [`PlaneParams::expected_normal`], in degrees. Default 10.
    pub angle_tolerance_deg: f64,
}

impl Default for PlaneParams {
    fn default() -> Self {
        Self {
            threshold: 0.01,
            iterations: 1000,
            probability: 1.0,
            seed: 1,
            expected_normal: None,
            angle_tolerance_deg: 10.0,
        }
    }
}

/// A plane `normal · x + d = 0` and the indices of its inliers.
#[derive(Clone, Debug, PartialEq)]
pub struct PlaneModel {
    /// Unit normal (dimensionless). Canonical sign from [`ransac_plane`]: the component of
    /// largest magnitude is positive (ties go to the first of x, y, z).
    pub normal: [f64; 3],
    /// Offset, in the cloud's units: the signed distance from the origin to the plane is `-d`.
    pub d: f64,
    /// Indices of the cloud points within the threshold of the plane, ascending.
    pub inliers: Vec<usize>,
    /// Samples drawn (degenerate ones included): [`PlaneParams::iterations`], or fewer after
    /// the adaptive stop.
    pub samples: usize,
}

impl PlaneModel {
    /// Signed distance of `p` to the plane, positive on the side the normal points to, in the
    /// cloud's units.
    pub fn signed_distance(&self, p: [f32; 3]) -> f64 {
        signed_distance(self.normal, self.d, p)
    }

    /// The same plane with the normal (and `d`) negated if needed so that `normal · n >= 0`:
    /// e.g. `with_sign_of([0, 0, 1])` makes a floor normal point up in a z-up frame.
    pub fn with_sign_of(&self, n: [f64; 3]) -> PlaneModel {
        let dot = self.normal[0] * n[0] + self.normal[1] * n[1] + self.normal[2] * n[2];
        if dot < 0.0 {
            PlaneModel {
                normal: self.normal.map(|c| -c),
                d: -self.d,
                inliers: self.inliers.clone(),
                samples: self.samples,
            }
        } else {
            self.clone()
        }
    }
}

/// Uniform in `0..n` for `n >= 1` from SplitMix64 (Lemire's multiply-shift; bias below 2^-40
/// for the sizes of point clouds, and deterministic).
fn below(rng: &mut SplitMix64, n: usize) -> usize {
    ((u128::from(rng.next()) * n as u128) >> 64) as usize
}

/// Signed distance of `p` to the plane `n · x + d = 0` (`n` a unit normal).
pub fn signed_distance(n: [f64; 3], d: f64, p: [f32; 3]) -> f64 {
    n[0] * f64::from(p[0]) + n[1] * f64::from(p[1]) + n[2] * f64::from(p[2]) + d
}

fn to_v(p: [f32; 3]) -> Vector3<f64> {
    Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
}

/// The plane through three points, or `None` when they are (nearly) collinear: the sine of the
/// angle at `a` below 1e-6.
fn plane_through(a: [f32; 3], b: [f32; 3], c: [f32; 3]) -> Option<([f64; 3], f64)> {
    let (a, b, c) = (to_v(a), to_v(b), to_v(c));
    let u = b - a;
    let v = c - a;
    let n = u.cross(&v);
    let n2 = n.norm_squared();
    if !(n2.is_finite() && n2 > 1e-12 * u.norm_squared() * v.norm_squared()) {
        return None;
    }
    let n = n / n2.sqrt();
    Some(([n.x, n.y, n.z], -n.dot(&a)))
}

/// Flips `(n, d)` so that the component of `n` of largest magnitude is positive.
fn canonical(n: [f64; 3], d: f64) -> ([f64; 3], f64) {
    let mut k = 0;
    for a in 1..3 {
        if n[a].abs() > n[k].abs() {
            k = a;
        }
    }
    if n[k] < 0.0 {
        (n.map(|c| -c), -d)
    } else {
        (n, d)
    }
}

/// Least-squares plane through `idx` (PCA: normal = eigenvector of the smallest eigenvalue of the
/// covariance, as PCL's `optimizeModelCoefficients`), or `None` when degenerate.
fn fit_plane(points: &[[f32; 3]], idx: &[usize]) -> Option<([f64; 3], f64)> {
    if idx.len() < 3 {
        return None;
    }
    let mut c = Vector3::zeros();
    for &i in idx {
        c += to_v(points[i]);
    }
    c /= idx.len() as f64;
    let mut m = Matrix3::zeros();
    for &i in idx {
        let q = to_v(points[i]) - c;
        m += q * q.transpose();
    }
    let eig = SymmetricEigen::new(m);
    let mut k = 0;
    for a in 1..3 {
        if eig.eigenvalues[a] < eig.eigenvalues[k] {
            k = a;
        }
    }
    let n = eig.eigenvectors.column(k).into_owned();
    let len = n.norm();
    if !(len.is_finite() && len > 0.0) {
        return None;
    }
    let n = n / len;
    Some(([n.x, n.y, n.z], -n.dot(&c)))
}

fn validate(p: &PlaneParams) -> Result<Option<([f64; 3], f64)>> {
    if !(p.threshold.is_finite() && p.threshold > 0.0) {
        return Err(Error::param(
            "threshold",
            format!("must be finite and > 0, got {:?}", p.threshold),
        ));
    }
    if !(1..=MAX_ITERATIONS).contains(&p.iterations) {
        return Err(Error::param(
            "iterations",
            format!("{} is outside 1..={MAX_ITERATIONS}", p.iterations),
        ));
    }
    if !(p.probability > 0.0 && p.probability <= 1.0) {
        return Err(Error::param(
            "probability",
            format!("{} is outside (0, 1]", p.probability),
        ));
    }
    let Some(e) = p.expected_normal else {
        return Ok(None);
    };
    let len = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
    if !(len.is_finite() && len > 0.0) {
        return Err(Error::param(
            "expected_normal",
            format!("must be finite and non-zero, got {e:?}"),
        ));
    }
    if !(p.angle_tolerance_deg.is_finite() && p.angle_tolerance_deg >= 0.0) {
        return Err(Error::param(
            "angle_tolerance_deg",
            format!("must be finite and >= 0, got {}", p.angle_tolerance_deg),
        ));
    }
    let cos_tol = p.angle_tolerance_deg.min(90.0).to_radians().cos();
    Ok(Some((e.map(|c| c / len), cos_tol)))
}

fn within_angle(n: [f64; 3], axis: Option<([f64; 3], f64)>) -> bool {
    match axis {
        None => true,
        Some((e, cos_tol)) => (n[0] * e[0] + n[1] * e[1] + n[2] * e[2]).abs() >= cos_tol,
    }
}

/// Three distinct indices below `n` (at least 3), uniform over the ordered triples: the second
/// skips the first, the third skips both.
fn sample_triple(rng: &mut SplitMix64, n: usize) -> [usize; 3] {
    let i0 = below(rng, n);
    let mut i1 = below(rng, n - 1);
    if i1 >= i0 {
        i1 += 1;
    }
    let (lo, hi) = (i0.min(i1), i0.max(i1));
    let mut i2 = below(rng, n - 2);
    if i2 >= lo {
        i2 += 1;
    }
    if i2 >= hi {
        i2 += 1;
    }
    [i0, i1, i2]
}

/// Finds the plane with the most inliers in `cloud` by RANSAC, then refines it by least squares.
///
/// Each iteration samples three distinct points (uniformly, among the points with finite
/// coordinates), skips collinear samples and, with `p.expected_normal`, samples whose plane
/// is off by more than the angle tolerance; counts the points within `p.threshold`; and keeps
/// the plane with the most inliers (ties: the earlier iteration). Sampling stops after
/// `p.iterations` samples, or earlier by PCL's adaptive rule ([`PlaneParams::probability`]). The
/// winner is refitted to its inliers by PCA (as PCL with `setOptimizeCoefficients(true)`), the
/// refit kept unless it is degenerate or leaves the angle tolerance, and the inliers are
/// recounted with the final plane. The normal's sign is canonical (largest component positive);
/// use [`PlaneModel::with_sign_of`] to orient it.
///
/// # Errors
/// [`Error::InvalidParameter`] for a threshold that is not finite and > 0, iterations outside
/// 1..=[`MAX_ITERATIONS`], a probability outside (0, 1], a zero or non-finite expected normal or a bad angle tolerance (names
/// `threshold`, `iterations`, `expected_normal`, `angle_tolerance_deg`); for a threshold too small
/// for the cloud's coordinates to resolve (the plane found has fewer than three inliers, named
/// `threshold`); also (named `cloud`) when the cloud has fewer than three finite points or no
/// sample gave a valid plane (all collinear, or none within the angle tolerance).
pub fn ransac_plane(cloud: &PointCloud, p: &PlaneParams) -> Result<PlaneModel> {
    let axis = validate(p)?;
    let pts = &cloud.points;
    let finite: Vec<usize> = (0..pts.len())
        .filter(|&i| pts[i].iter().all(|c| c.is_finite()))
        .collect();
    let n = finite.len();
    if n < 3 {
        return Err(Error::param(
            "cloud",
            format!("a plane needs at least 3 finite points, the cloud has {n}"),
        ));
    }
    // The finite points, contiguous: the count below is the hot loop.
    let points: Vec<[f32; 3]> = finite.iter().map(|&i| pts[i]).collect();
    // Points within the threshold, or any number not above `beat` once the plane cannot have
    // more than `beat` (the rest could not lift it): exact for the comparison with the best.
    let count = |normal: [f64; 3], d: f64, beat: usize| -> usize {
        let mut c = 0;
        let mut left = points.len();
        for chunk in points.chunks(COUNT_CHUNK) {
            c += chunk
                .iter()
                .map(|&q| usize::from(signed_distance(normal, d, q).abs() <= p.threshold))
                .sum::<usize>();
            left -= chunk.len();
            if c + left <= beat {
                break;
            }
        }
        c
    };

    let log_miss = (1.0 - p.probability).ln();
    let mut needed = f64::INFINITY;
    let mut rng = SplitMix64(p.seed);
    let mut best: Option<([f64; 3], f64, usize)> = None;
    let mut samples = 0;
    while samples < p.iterations && (samples as f64) < needed {
        samples += 1;
        let [i0, i1, i2] = sample_triple(&mut rng, n);
        let Some((normal, d)) = plane_through(points[i0], points[i1], points[i2]) else {
            continue;
        };
        if !within_angle(normal, axis) {
            continue;
        }
        let beat = best.map_or(0, |b| b.2);
        let c = count(normal, d, beat);
        if best.is_none() || c > beat {
            best = Some((normal, d, c));
            // PCL's k, its probability of a sample with an outlier kept inside (0, 1).
            let w = c as f64 / n as f64;
            let miss = (1.0 - w * w * w).clamp(f64::EPSILON, 1.0 - f64::EPSILON);
            needed = log_miss / miss.ln();
        }
    }
    let Some((normal, d, _)) = best else {
        return Err(Error::param(
            "cloud",
            if axis.is_some() {
                "no sampled plane was non-degenerate and within the angle tolerance"
            } else {
                "no sampled plane was non-degenerate (collinear points?)"
            },
        ));
    };

    let inliers_of = |normal: [f64; 3], d: f64| -> Vec<usize> {
        finite
            .iter()
            .copied()
            .filter(|&i| signed_distance(normal, d, pts[i]).abs() <= p.threshold)
            .collect()
    };
    let first = inliers_of(normal, d);
    let (normal, d) = match fit_plane(pts, &first) {
        Some((rn, rd)) if within_angle(rn, axis) => (rn, rd),
        _ => (normal, d),
    };
    let (normal, d) = canonical(normal, d);
    let inliers = inliers_of(normal, d);
    if inliers.len() < 3 {
        // Not even three points on the plane fitted through them: the coordinates are too large
        // for the threshold to resolve.
        let far = finite
            .iter()
            .flat_map(|&i| pts[i])
            .fold(0.0f32, |m, v| m.max(v.abs()));
        return Err(Error::param(
            "threshold",
            format!(
                "the plane found has {} points within {:?} of it; the coordinates reach \
                 {far:e}, too large to resolve that distance",
                inliers.len(),
                p.threshold
            ),
        ));
    }
    Ok(PlaneModel {
        normal,
        d,
        inliers,
        samples,
    })
}

/// The points of `cloud` whose indices are not in `indices`, in cloud order. `indices` is
/// typically a sorted inlier list; any order, duplicates and out-of-range values are accepted.
pub fn remove_indices(cloud: &PointCloud, indices: &[usize]) -> PointCloud {
    let mut drop = vec![false; cloud.len()];
    for &i in indices {
        if let Some(f) = drop.get_mut(i) {
            *f = true;
        }
    }
    PointCloud::new(
        cloud
            .points
            .iter()
            .zip(&drop)
            .filter(|(_, &f)| !f)
            .map(|(&p, _)| p)
            .collect(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn with_sign_of_points_the_normal_to_the_given_side() {
        let p = PlaneModel {
            normal: [0.48, 0.6, -0.64],
            d: 0.5,
            inliers: vec![3, 1],
            samples: 7,
        };
        let flipped = [-0.48, -0.6, 0.64];
        // Each term of the dot product counts: -0.64 (z alone), +0.48 (x), +0.6 (y),
        // 0.48 + 0.6 - 1.28 < 0, 0.48 + 0.6 - 0.64 > 0.
        let up = p.with_sign_of([0.0, 0.0, 1.0]);
        assert_eq!(
            (up.normal, up.d, up.inliers.clone()),
            (flipped, -0.5, vec![3, 1])
        );
        assert_eq!(p.with_sign_of([1.0, 0.0, 0.0]), p);
        assert_eq!(p.with_sign_of([0.0, 1.0, 0.0]), p);
        assert_eq!(p.with_sign_of([1.0, 1.0, 2.0]).normal, flipped);
        assert_eq!(p.with_sign_of([1.0, 1.0, 1.0]), p);
        assert_eq!(
            p.with_sign_of([0.6, -0.48, 0.0]),
            p,
            "a dot product of 0 keeps the sign"
        );
        // The same points are on the same side, by the same distance, after the flip.
        let q = [1.0f32, 2.0, 3.0];
        assert!((up.signed_distance(q) + p.signed_distance(q)).abs() < 1e-12);
    }

    fn floor_and_wall() -> PointCloud {
        let mut pts = Vec::new();
        for i in 0..30 {
            for j in 0..30 {
                pts.push([i as f32 * 0.02, j as f32 * 0.02, 0.0]);
            }
        }
        for i in 0..20 {
            for k in 1..20 {
                pts.push([0.7, i as f32 * 0.02, k as f32 * 0.02]);
            }
        }
        PointCloud::new(pts)
    }

    #[test]
    fn finds_the_floor_then_the_wall_when_asked() {
        let cloud = floor_and_wall();
        let m = ransac_plane(&cloud, &PlaneParams::default()).unwrap();
        assert!((m.normal[2] - 1.0).abs() < 1e-9, "{:?}", m.normal);
        assert!(m.d.abs() < 1e-9);
        assert_eq!(m.inliers, (0..900).collect::<Vec<_>>());
        let p = PlaneParams {
            expected_normal: Some([-2.0, 0.0, 0.0]),
            ..PlaneParams::default()
        };
        let w = ransac_plane(&cloud, &p).unwrap();
        assert!((w.normal[0] - 1.0).abs() < 1e-9, "{:?}", w.normal);
        assert!((w.d + 0.7).abs() < 1e-6);
        assert_eq!(w.inliers.len(), 380);
        let flipped = w.with_sign_of([-1.0, 0.0, 0.0]);
        assert!(flipped.normal[0] < 0.0 && flipped.d > 0.0);
        assert!(flipped.signed_distance([0.0, 0.0, 0.0]) > 0.0);
    }

    /// The algorithm as documented, counting every point of every sample (no early end of a
    /// count), to check the chunked count with its early end against.
    fn reference(cloud: &PointCloud, p: &PlaneParams) -> Option<([f64; 3], f64, usize)> {
        let axis = validate(p).unwrap();
        let pts = &cloud.points;
        let count = |n: [f64; 3], d: f64| {
            pts.iter()
                .filter(|&&q| signed_distance(n, d, q).abs() <= p.threshold)
                .count()
        };
        let mut rng = SplitMix64(p.seed);
        let mut best: Option<([f64; 3], f64, usize)> = None;
        let mut k = f64::INFINITY;
        let mut samples = 0;
        while samples < p.iterations && (samples as f64) < k {
            samples += 1;
            let [a, b, c] = sample_triple(&mut rng, pts.len());
            let Some((n, d)) = plane_through(pts[a], pts[b], pts[c]) else {
                continue;
            };
            if !within_angle(n, axis) {
                continue;
            }
            let c = count(n, d);
            if best.is_none_or(|b| c > b.2) {
                best = Some((n, d, c));
                let w = c as f64 / pts.len() as f64;
                k = (1.0 - p.probability).ln()
                    / (1.0 - w.powi(3))
                        .clamp(f64::EPSILON, 1.0 - f64::EPSILON)
                        .ln();
            }
        }
        best.map(|(n, d, _)| (n, d, samples))
    }

    /// A tilted floor of `n` points with `outliers` points scattered above it.
    fn noisy_floor(n: usize, outliers: usize, seed: u64) -> PointCloud {
        let mut rng = SplitMix64(seed);
        let mut u = || (rng.next() >> 11) as f32 / (1u64 << 53) as f32;
        let mut pts = Vec::new();
        for _ in 0..n {
            let (x, y) = (u() * 4.0 - 2.0, u() * 4.0 - 2.0);
            pts.push([x, y, 0.1 * x - 0.05 * y + 0.004 * (u() - 0.5)]);
        }
        for _ in 0..outliers {
            pts.push([u() * 4.0 - 2.0, u() * 4.0 - 2.0, u() * 2.0]);
        }
        PointCloud::new(pts)
    }

    #[test]
    fn adaptive_stop_samples_few_planes_and_finds_the_fixed_counts_plane() {
        let cloud = floor_and_wall();
        let fixed = ransac_plane(&cloud, &PlaneParams::default()).unwrap();
        assert_eq!(fixed.samples, 1000);
        let pcl = PlaneParams {
            probability: PCL_PROBABILITY,
            ..PlaneParams::default()
        };
        let adaptive = ransac_plane(&cloud, &pcl).unwrap();
        // 900 of 1280 points on the floor: k = ln(0.01) / ln(1 - 0.703^3) = 10.9 samples
        // once the floor is the best plane.
        assert!(
            (11..=40).contains(&adaptive.samples),
            "{}",
            adaptive.samples
        );
        assert_eq!(adaptive.inliers, fixed.inliers);
        assert_eq!((adaptive.normal, adaptive.d), (fixed.normal, fixed.d));
        // A higher probability samples more.
        let sure = ransac_plane(
            &cloud,
            &PlaneParams {
                probability: 0.999999,
                ..pcl
            },
        )
        .unwrap();
        assert!(
            sure.samples > adaptive.samples && sure.samples < 1000,
            "{}",
            sure.samples
        );
        // The bound holds.
        let few = ransac_plane(
            &cloud,
            &PlaneParams {
                iterations: 3,
                ..pcl
            },
        )
        .unwrap();
        assert!(few.samples <= 3);
    }

    #[test]
    fn the_chunked_count_with_its_early_end_finds_the_reference_plane() {
        // Clouds of several count chunks, floors from a quarter to most of the points, every
        // probability regime; normal, offset and samples equal to the reference's.
        for (seed, (n, outliers)) in [(3000, 1000), (900, 2700), (5000, 200), (1500, 1500)]
            .into_iter()
            .enumerate()
        {
            let cloud = noisy_floor(n, outliers, seed as u64);
            for probability in [0.5, 0.99, 0.999999, 1.0] {
                for expected_normal in [None, Some([0.0, 0.0, 1.0])] {
                    let p = PlaneParams {
                        threshold: 0.01,
                        iterations: 300,
                        probability,
                        seed: 7 + seed as u64,
                        expected_normal,
                        angle_tolerance_deg: 10.0,
                    };
                    let (rn, rd, rs) = reference(&cloud, &p).unwrap();
                    // The plane before the refit: the refit of the same inliers.
                    let inliers: Vec<usize> = (0..cloud.len())
                        .filter(|&i| signed_distance(rn, rd, cloud.points[i]).abs() <= p.threshold)
                        .collect();
                    let m = ransac_plane(&cloud, &p).unwrap();
                    assert_eq!(m.samples, rs, "{n} {outliers} {probability}");
                    let axis = validate(&p).unwrap();
                    let refit = match fit_plane(&cloud.points, &inliers) {
                        Some((fn_, fd)) if within_angle(fn_, axis) => (fn_, fd),
                        _ => (rn, rd),
                    };
                    let (fn_, fd) = canonical(refit.0, refit.1);
                    assert_eq!((m.normal, m.d), (fn_, fd), "{n} {outliers} {probability}");
                    assert!(m.inliers.len() * 10 >= n * 9, "{} of {n}", m.inliers.len());
                }
            }
        }
    }

    #[test]
    fn degenerate_inputs_error() {
        let line = PointCloud::new((0..50).map(|i| [i as f32, 2.0 * i as f32, 0.0]).collect());
        assert!(ransac_plane(&line, &PlaneParams::default()).is_err());
        let two = PointCloud::new(vec![[0.0; 3], [1.0, 0.0, 0.0]]);
        assert!(ransac_plane(&two, &PlaneParams::default()).is_err());
        let cloud = floor_and_wall();
        let p = PlaneParams {
            expected_normal: Some([1.0, 1.0, 0.0]),
            angle_tolerance_deg: 5.0,
            ..PlaneParams::default()
        };
        assert!(ransac_plane(&cloud, &p).is_err());
        let p = PlaneParams {
            iterations: 0,
            ..PlaneParams::default()
        };
        assert!(ransac_plane(&cloud, &p).is_err());
        let p = PlaneParams {
            expected_normal: Some([0.0; 3]),
            ..PlaneParams::default()
        };
        assert!(ransac_plane(&cloud, &p).is_err());
        for probability in [0.0, -0.1, 1.0 + 1e-12, f64::NAN, f64::INFINITY] {
            let p = PlaneParams {
                probability,
                ..PlaneParams::default()
            };
            let e = ransac_plane(&cloud, &p).unwrap_err().to_string();
            assert!(e.contains("probability"), "{e}");
        }
    }

    #[test]
    fn sampler_draws_distinct_uniform_triples() {
        // Every ordered triple of distinct indices of 5 (60 of them) about equally often, and
        // never a repeated index.
        let mut rng = SplitMix64(3);
        let mut hist = std::collections::HashMap::new();
        for _ in 0..60_000 {
            let t = sample_triple(&mut rng, 5);
            assert!(t[0] != t[1] && t[1] != t[2] && t[0] != t[2], "{t:?}");
            assert!(t.iter().all(|&i| i < 5));
            *hist.entry(t).or_insert(0usize) += 1;
        }
        assert_eq!(hist.len(), 60);
        assert!(hist.values().all(|&h| (850..1150).contains(&h)), "{hist:?}");
        // The smallest cloud: the only triple of 3, in every order.
        let mut rng = SplitMix64(9);
        for _ in 0..100 {
            let mut t = sample_triple(&mut rng, 3);
            t.sort_unstable();
            assert_eq!(t, [0, 1, 2]);
        }
    }

    #[test]
    fn remove_indices_keeps_order() {
        let cloud = PointCloud::new((0..6).map(|i| [i as f32, 0.0, 0.0]).collect());
        let out = remove_indices(&cloud, &[1, 4, 4, 99]);
        assert_eq!(
            out.points.iter().map(|p| p[0]).collect::<Vec<_>>(),
            vec![0.0, 2.0, 3.0, 5.0]
        );
    }
}
