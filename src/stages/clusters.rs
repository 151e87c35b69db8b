//! Euclidean cluster extraction (paper Section 2.6, candidate objects; Rusu's thesis), with the
//! semantics of PCL's `pcl::EuclideanClusterExtraction`.
//!
//! A cluster grows from a seed by adding every point closer than the tolerance to any point
//! already in it, so clusters are the connected components of the "closer than tolerance" graph;
//! they do not depend on the order in which points are visited.

use std::collections::VecDeque;

use super::search::KdTree;
use crate::geometry::PointCloud;
use crate::{Error, Result};

/// Parameters of [`euclidean_clusters`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClusterParams {
    /// Affiliation distance: two points belong to the same cluster when a chain of points links
    /// them with every step shorter than this (PCL's `setClusterTolerance`), in the cloud's units
    /// (metres in the pipeline). Default 0.035, the paper's Appendix A "Cluster Affil. Max. Dist.".
    pub tolerance: f64,
    /// Smallest cluster kept, in points (PCL's `setMinClusterSize`). Default 15.
    pub min_size: usize,
    /// Largest cluster kept, in points (PCL's `setMaxClusterSize`): larger clusters are dropped
    /// whole, not split. Default 5000.
    pub max_size: usize,
}

impl Default for ClusterParams {
    fn default() -> Self {
        Self {
            tolerance: 0.035,
            min_size: 15,
            max_size: 5000,
        }
    }
}

/// Extracts Euclidean clusters from `cloud`; each cluster is a list of point indices, ascending.
///
/// PCL semantics: seeds are taken in index order; a cluster grows by radius searches around
/// each of its points, and a neighbour joins when its squared distance is strictly below
/// `tolerance²` (FLANN's radius result set, which PCL's `KdTreeFLANN::radiusSearch` uses, tests
/// `dist < radius`; distances here are computed in `f64` rather than `f32`); clusters with fewer
/// than `min_size` or more than `max_size` points are dropped. The order is deterministic:
/// clusters by size descending (as PCL sorts them), ties broken by the smallest point index
/// (PCL leaves tie order unspecified). Points with a non-finite coordinate belong to no cluster.
///
/// # Errors
/// [`Error::InvalidParameter`] when `tolerance` is not finite and positive (`tolerance`) or
/// `min_size > max_size` (`min_size`).
pub fn euclidean_clusters(cloud: &PointCloud, p: &ClusterParams) -> Result<Vec<Vec<usize>>> {
    if !(p.tolerance.is_finite() && p.tolerance > 0.0) {
        return Err(Error::param(
            "tolerance",
            format!("must be finite and > 0, got {}", p.tolerance),
        ));
    }
    if p.min_size > p.max_size {
        return Err(Error::param(
            "min_size",
            format!("min_size {} exceeds max_size {}", p.min_size, p.max_size),
        ));
    }
    let tree = KdTree::new(&cloud.points);
    let r2 = p.tolerance * p.tolerance;
    let mut processed: Vec<bool> = cloud
        .points
        .iter()
        .map(|q| !q.iter().all(|c| c.is_finite()))
        .collect();
    let mut clusters = Vec::new();
    let mut queue = VecDeque::new();
    for seed in 0..cloud.len() {
        if processed[seed] {
            continue;
        }
        processed[seed] = true;
        queue.clear();
        queue.push_back(seed);
        let mut members = vec![seed];
        while let Some(i) = queue.pop_front() {
            tree.radius_visit(cloud.points[i], r2, true, |j, _| {
                if !processed[j] {
                    processed[j] = true;
                    queue.push_back(j);
                    members.push(j);
                }
            });
        }
        if (p.min_size..=p.max_size).contains(&members.len()) {
            members.sort_unstable();
            clusters.push(members);
        }
    }
    // Seeds ascend, so each cluster's first index is its smallest and clusters already ascend by
    // it; a stable sort by size descending then breaks ties by smallest index.
    clusters.sort_by_key(|c| std::cmp::Reverse(c.len()));
    Ok(clusters)
}

/// Mean position of the points of `cloud` at `indices`, in `f64`, in the cloud's units.
/// Out-of-range indices are ignored; `[NaN; 3]` when no index is valid.
pub fn centroid(cloud: &PointCloud, indices: &[usize]) -> [f64; 3] {
    let mut s = [0.0f64; 3];
    let mut n = 0usize;
    for p in indices.iter().filter_map(|&i| cloud.points.get(i)) {
        for a in 0..3 {
            s[a] += f64::from(p[a]);
        }
        n += 1;
    }
    if n == 0 {
        return [f64::NAN; 3];
    }
    s.map(|v| v / n as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(start: [f32; 3], step: f32, n: usize) -> Vec<[f32; 3]> {
        (0..n)
            .map(|i| [start[0] + i as f32 * step, start[1], start[2]])
            .collect()
    }

    #[test]
    fn chains_merge_gaps_split_and_order_is_by_size() {
        let mut pts = line([0.0, 0.0, 0.0], 0.03, 20); // one chain, steps < 0.035
        pts.extend(line([0.0, 1.0, 0.0], 0.03, 30)); // bigger chain
        pts.extend(line([0.0, 2.0, 0.0], 0.03, 20)); // same size as the first
        pts.extend(line([0.0, 3.0, 0.0], 0.04, 20)); // steps > tolerance: singletons
        let cloud = PointCloud::new(pts);
        let c = euclidean_clusters(&cloud, &ClusterParams::default()).unwrap();
        assert_eq!(c.len(), 3);
        assert_eq!(c[0], (20..50).collect::<Vec<_>>());
        assert_eq!(c[1], (0..20).collect::<Vec<_>>());
        assert_eq!(c[2], (50..70).collect::<Vec<_>>());
        let small = ClusterParams {
            min_size: 1,
            max_size: 25,
            ..ClusterParams::default()
        };
        let c = euclidean_clusters(&cloud, &small).unwrap();
        assert_eq!(c.len(), 2 + 20);
        assert!(c[2..].iter().all(|k| k.len() == 1));
        assert_eq!(c[2], vec![70]);
    }

    #[test]
    fn tolerance_is_strict() {
        // Steps of exactly 0.5 (exact in binary): not linked at tolerance 0.5, linked above.
        let cloud = PointCloud::new(line([0.0; 3], 0.5, 4));
        let p = ClusterParams {
            tolerance: 0.5,
            min_size: 1,
            max_size: 10,
        };
        assert_eq!(euclidean_clusters(&cloud, &p).unwrap().len(), 4);
        let p = ClusterParams {
            tolerance: 0.5000001,
            ..p
        };
        assert_eq!(
            euclidean_clusters(&cloud, &p).unwrap(),
            vec![vec![0, 1, 2, 3]]
        );
    }

    #[test]
    fn bad_params_error_and_centroid() {
        let cloud = PointCloud::new(line([1.0, 2.0, 3.0], 1.0, 3));
        let p = ClusterParams {
            tolerance: 0.0,
            ..ClusterParams::default()
        };
        assert!(euclidean_clusters(&cloud, &p).is_err());
        let p = ClusterParams {
            min_size: 10,
            max_size: 5,
            ..ClusterParams::default()
        };
        assert!(euclidean_clusters(&cloud, &p).is_err());
        assert_eq!(centroid(&cloud, &[0, 1, 2, 7]), [2.0, 2.0, 3.0]);
        assert!(centroid(&cloud, &[]).iter().all(|v| v.is_nan()));
    }
}
