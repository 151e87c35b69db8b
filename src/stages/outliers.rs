//! Statistical outlier removal (paper Section 2.4, spatial filtering step 1, after Rusu et al.),
//! with the semantics of PCL's `pcl::StatisticalOutlierRemoval`.
//!
//! For every point, its mean distance to its `mean_k` nearest neighbours (the point itself not
//! counted) is computed; over all points these mean distances have a mean `mu` and a sample
//! standard deviation `sigma`; a point is kept when its mean distance is `<= mu + std_dev_mul *
//! sigma`.

use super::search::KdTree;
use crate::geometry::PointCloud;
use crate::{Error, Result};

/// Parameters of [`remove_outliers`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OutlierParams {
    /// Number of neighbours whose distances are averaged for each point (PCL's `setMeanK`).
    /// Must be at least 1. Default 20; the paper's Appendix A ("Outlier Mean K") uses 10–20.
    pub mean_k: usize,
    /// Multiplier of the standard deviation of the mean distances (PCL's `setStddevMulThresh`),
    /// dimensionless, may be negative. Default 2.0, the CLI's default. The paper's Appendix A
    /// ("Outlier Std Dev") lists 0.05–0.1 for this multiplier: a much harsher filter that
    /// drops every point noticeably sparser than average.
    pub std_dev_mul: f64,
}

impl Default for OutlierParams {
    fn default() -> Self {
        Self {
            mean_k: 20,
            std_dev_mul: 2.0,
        }
    }
}

/// Removes statistical outliers from `cloud`; returns the kept points (in cloud order) and their
/// indices in `cloud` (ascending).
///
/// PCL semantics, point by point:
/// * each point's `mean_k + 1` nearest neighbours are searched and the first result (the
///   nearest, which is the point itself or a duplicate of it, both at distance 0) is skipped, as
///   PCL does; the point's mean distance is the mean of the Euclidean (not squared) distances of
///   the other `mean_k`, in the cloud's units;
/// * the threshold is `mean + std_dev_mul * stddev` of these mean distances over all points,
///   with the sample standard deviation (divided by n − 1);
/// * points whose mean distance is `<= threshold` are kept (PCL removes those `>` it).
///
/// Differences from PCL: distances and statistics are computed in `f64` (PCL stores squared
/// neighbour distances and mean distances as `f32`), so a point lying within about 1e-7
/// (relative) of the threshold may be classified differently. Points with a non-finite
/// coordinate are removed and do not enter the statistics (PCL gives them mean distance 0 and
/// keeps them).
///
/// # Errors
/// [`Error::InvalidParameter`] when `mean_k` is 0, `std_dev_mul` is not finite, or the cloud has
/// fewer than `mean_k + 1` finite points (PCL errors too: each point needs `mean_k` neighbours
/// besides itself).
pub fn remove_outliers(cloud: &PointCloud, p: &OutlierParams) -> Result<(PointCloud, Vec<usize>)> {
    if !p.std_dev_mul.is_finite() {
        return Err(Error::param(
            "std_dev_mul",
            format!("must be finite, got {}", p.std_dev_mul),
        ));
    }
    let kept = OutlierStats::new(cloud, p.mean_k)?.kept(p.std_dev_mul);
    Ok((cloud.select(&kept), kept))
}

/// The statistics of [`remove_outliers`] (each point's mean neighbour distance, their mean and
/// sample standard deviation), computed once so that several multipliers can be applied to one
/// cloud: the neighbour search, the costly part, runs once.
#[derive(Clone, Debug, PartialEq)]
pub struct OutlierStats {
    /// Mean distance to the `mean_k` nearest neighbours, per point (`None`: a non-finite point).
    mean_dist: Vec<Option<f64>>,
    /// Mean of the mean distances.
    mean: f64,
    /// Their sample standard deviation.
    std_dev: f64,
}

impl OutlierStats {
    /// The statistics of `cloud` over `mean_k` neighbours, as [`remove_outliers`] computes them.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] when `mean_k` is 0 or the cloud has fewer than `mean_k + 1`
    /// finite points.
    pub fn new(cloud: &PointCloud, mean_k: usize) -> Result<Self> {
        if mean_k == 0 {
            return Err(Error::param("mean_k", "must be at least 1"));
        }
        let tree = KdTree::new(&cloud.points);
        let n = tree.len();
        // `n <= mean_k`, not `n < mean_k + 1`: `mean_k` may be `usize::MAX`.
        if n <= mean_k {
            return Err(Error::param(
                "mean_k",
                format!(
                    "the cloud has {n} finite points; outlier removal with mean_k = {mean_k} \
                     needs at least {}",
                    mean_k as u128 + 1
                ),
            ));
        }

        // First pass: mean neighbour distance per finite point (None for non-finite points).
        let mut mean_dist: Vec<Option<f64>> = vec![None; cloud.len()];
        let mut nn = Vec::with_capacity(mean_k + 1);
        for (i, &pt) in cloud.points.iter().enumerate() {
            if !pt.iter().all(|c| c.is_finite()) {
                continue;
            }
            tree.knn(pt, mean_k + 1, &mut nn);
            // Skip result 0, the nearest, as PCL does (it is the point itself or a duplicate).
            let sum: f64 = nn.iter().skip(1).map(|&(_, d2)| d2.sqrt()).sum();
            mean_dist[i] = Some(sum / mean_k as f64);
        }

        // Mean and sample standard deviation, two-pass for accuracy.
        let count = n as f64;
        let mean = mean_dist.iter().flatten().sum::<f64>() / count;
        let var = mean_dist
            .iter()
            .flatten()
            .map(|d| (d - mean) * (d - mean))
            .sum::<f64>()
            / (count - 1.0);
        Ok(Self {
            mean_dist,
            mean,
            std_dev: var.sqrt(),
        })
    }

    /// The indices (ascending) of the points kept with multiplier `std_dev_mul`: those whose
    /// mean distance is `<= mean + std_dev_mul * std_dev`. A larger multiplier keeps a superset.
    /// `std_dev_mul` should be finite ([`remove_outliers`] refuses any other).
    pub fn kept(&self, std_dev_mul: f64) -> Vec<usize> {
        let threshold = self.mean + std_dev_mul * self.std_dev;
        self.mean_dist
            .iter()
            .enumerate()
            .filter_map(|(i, d)| d.filter(|&d| d <= threshold).map(|_| i))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid(n: usize, step: f32) -> Vec<[f32; 3]> {
        let mut v = Vec::new();
        for x in 0..n {
            for y in 0..n {
                v.push([x as f32 * step, y as f32 * step, 0.0]);
            }
        }
        v
    }

    #[test]
    fn far_point_is_removed_grid_is_kept() {
        let mut pts = grid(10, 0.01);
        pts.insert(37, [5.0, 5.0, 5.0]);
        let cloud = PointCloud::new(pts);
        let (out, kept) = remove_outliers(&cloud, &OutlierParams::default()).unwrap();
        assert_eq!(kept.len(), 100);
        assert!(!kept.contains(&37));
        assert_eq!(out.len(), 100);
        assert!(kept.windows(2).all(|w| w[0] < w[1]));
    }

    /// Found by `cargo fuzz run stages`: `mean_k = usize::MAX` overflowed `mean_k + 1` in the
    /// size check (a panic with overflow checks, a wrong pass without).
    #[test]
    fn fuzz_huge_mean_k_is_a_typed_error() {
        let cloud = PointCloud::new(grid(3, 1.0));
        for mean_k in [usize::MAX, usize::MAX - 1, 9] {
            let p = OutlierParams {
                mean_k,
                std_dev_mul: 1.0,
            };
            match remove_outliers(&cloud, &p) {
                Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, "mean_k"),
                other => panic!("mean_k = {mean_k}: {other:?}"),
            }
        }
    }

    #[test]
    fn too_small_cloud_and_bad_params_error() {
        let cloud = PointCloud::new(grid(2, 1.0));
        let p = OutlierParams {
            mean_k: 4,
            std_dev_mul: 1.0,
        };
        assert!(remove_outliers(&cloud, &p).is_err());
        let p = OutlierParams {
            mean_k: 3,
            std_dev_mul: 1.0,
        };
        assert!(remove_outliers(&cloud, &p).is_ok());
        let p = OutlierParams {
            mean_k: 0,
            std_dev_mul: 1.0,
        };
        assert!(remove_outliers(&cloud, &p).is_err());
        let p = OutlierParams {
            mean_k: 1,
            std_dev_mul: f64::NAN,
        };
        assert!(remove_outliers(&cloud, &p).is_err());
    }

    #[test]
    fn stats_once_give_what_remove_outliers_gives_for_each_multiplier() {
        // A grid with a sparse fringe: the multipliers keep different sets.
        let mut pts = grid(8, 0.01);
        for k in 0..12 {
            pts.push([
                0.1 + 0.013 * k as f32,
                0.02 * (k % 3) as f32,
                0.004 * k as f32,
            ]);
        }
        let cloud = PointCloud::new(pts);
        let stats = OutlierStats::new(&cloud, 6).unwrap();
        let mut previous: Option<Vec<usize>> = None;
        let mut sizes = Vec::new();
        for mul in [-1.0, 0.0, 0.1, 0.5, 1.0, 2.0, 5.0] {
            let kept = stats.kept(mul);
            let p = OutlierParams {
                mean_k: 6,
                std_dev_mul: mul,
            };
            assert_eq!(
                remove_outliers(&cloud, &p).unwrap().1,
                kept,
                "multiplier {mul}"
            );
            if let Some(prev) = &previous {
                assert!(prev.iter().all(|i| kept.contains(i)), "multiplier {mul}");
            }
            sizes.push(kept.len());
            previous = Some(kept);
        }
        // The multipliers do select differently here.
        assert!(sizes.first() < sizes.last(), "{sizes:?}");
        assert!(OutlierStats::new(&cloud, 0).is_err());
        assert!(OutlierStats::new(&PointCloud::new(grid(2, 1.0)), 4).is_err());
    }

    #[test]
    fn non_finite_points_are_dropped() {
        let mut pts = grid(6, 0.1);
        pts.push([f32::NAN, 0.0, 0.0]);
        let cloud = PointCloud::new(pts);
        let (_, kept) = remove_outliers(&cloud, &OutlierParams::default()).unwrap();
        assert!(!kept.contains(&36));
    }

    #[test]
    fn duplicates_do_not_change_the_distances_pcl_skips() {
        // A point duplicated: skipping the nearest (a distance-0 twin) or the point itself gives
        // the same mean distance, so each twin sees the other at distance 0.
        let mut pts = grid(5, 1.0);
        pts.push(pts[12]);
        let cloud = PointCloud::new(pts);
        let p = OutlierParams {
            mean_k: 1,
            std_dev_mul: 0.0,
        };
        let (_, kept) = remove_outliers(&cloud, &p).unwrap();
        // Points 12 and 25 have mean distance 0 (their twin); all others 1.0; mean > 0, so the
        // twins are kept and the others are above mean + 0 * sigma.
        assert_eq!(kept, vec![12, 25]);
    }
}
