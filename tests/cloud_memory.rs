//! The cloud stages' memory budgets (README "Limits"), per input point beyond the input cloud,
//! on the CPU backend, measured with a counting global allocator on a cloud of a million points
//! (a floor, boxes and scattered noise, like an inspection flight's map but larger). Each stage
//! holds a spatial index and per-point bookkeeping, so its extra memory is a constant number of
//! bytes per point; a stage that copied its input a few more times, or kept a per-point list of
//! neighbours, would fail.

#[path = "common/counting_alloc.rs"]
mod counting_alloc;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

use aerograsp::geometry::PointCloud;
use aerograsp::stages::clusters::{euclidean_clusters, ClusterParams};
use aerograsp::stages::icp::{self, IcpParams};
use aerograsp::stages::outliers::{remove_outliers, OutlierParams};
use aerograsp::stages::plane::{ransac_plane, PlaneParams};
use aerograsp::{Backend, Engine};
use nalgebra::Matrix4;

use aerograsp::fallback::rng::SplitMix64 as Rng;

/// A 4 m x 4 m floor at z = 0 (70 %), 40 boxes standing on it (25 %), noise above (5 %).
fn scene(n: usize) -> Vec<[f32; 3]> {
    let mut rng = Rng(5);
    let mut pts = Vec::with_capacity(n);
    for i in 0..n {
        let r = i % 20;
        let p = if r < 14 {
            [
                4.0 * rng.unit() - 2.0,
                4.0 * rng.unit() - 2.0,
                0.002 * rng.unit(),
            ]
        } else if r < 19 {
            let b = (rng.next() % 40) as f32;
            let (cx, cy) = ((b % 8.0) * 0.5 - 1.75, (b / 8.0).floor() * 0.8 - 1.6);
            [
                cx + 0.1 * rng.unit(),
                cy + 0.1 * rng.unit(),
                0.02 + 0.15 * rng.unit(),
            ]
        } else {
            [
                4.0 * rng.unit() - 2.0,
                4.0 * rng.unit() - 2.0,
                2.0 * rng.unit(),
            ]
        };
        pts.push(p);
    }
    pts
}

/// Peak heap bytes per input point that `f` needs beyond what was live before it.
fn per_point<T>(n: usize, f: impl FnOnce() -> T) -> (f64, T) {
    let (extra, out) = counting_alloc::peak_during(f);
    (extra as f64 / n as f64, out)
}

/// Points of the test cloud (`AEROGRASP_MEMORY_POINTS` overrides it, for a measurement).
const N: usize = 250_000;

/// Every point in a voxel of its own, far from the others: the hash tables and the outputs at
/// their largest per point.
fn sparse(n: usize) -> Vec<[f32; 3]> {
    let mut rng = Rng(9);
    (0..n)
        .map(|_| [20.0 * rng.unit(), 20.0 * rng.unit(), 10.0 * rng.unit()])
        .collect()
}

/// The budgets of the README, bytes per input point beyond the input (ICP: per point of the
/// source and the map together), for clouds of 100,000 points or more.
const BUDGETS: [(&str, f64); 5] = [
    ("voxelize", 160.0),
    ("outliers", 96.0),
    ("plane", 48.0),
    ("clusters", 80.0),
    ("icp", 64.0),
];

/// Every stage once on `pts`: (stage, bytes per point, output size).
fn measure(pts: &[[f32; 3]]) -> Vec<(&'static str, f64, usize)> {
    let n = pts.len();
    let cloud = PointCloud::new(pts.to_vec());
    let mut engine = Engine::new(Backend::Cpu).unwrap();
    let mut rows = Vec::new();
    let (b, voxels) = per_point(n, || engine.voxelize(pts, 0.01).unwrap());
    rows.push(("voxelize", b, voxels.len()));
    drop(voxels);
    let (b, (kept, _)) = per_point(n, || {
        remove_outliers(&cloud, &OutlierParams::default()).unwrap()
    });
    rows.push(("outliers", b, kept.len()));
    drop(kept);
    let (b, plane) = per_point(n, || ransac_plane(&cloud, &PlaneParams::default()).unwrap());
    rows.push(("plane", b, plane.inliers.len()));
    drop(plane);
    let (b, clusters) = per_point(n, || {
        euclidean_clusters(
            &cloud,
            &ClusterParams {
                max_size: n,
                ..ClusterParams::default()
            },
        )
        .unwrap()
    });
    rows.push(("clusters", b, clusters.len()));
    drop(clusters);
    let mut init = Matrix4::identity();
    init[(0, 3)] = 0.02;
    let (b, r) = per_point(2 * n, || {
        icp::align(&mut engine, pts, pts, &init, &IcpParams::default()).unwrap()
    });
    rows.push(("icp", b, r.correspondences));
    rows
}

#[test]
fn cloud_stages_stay_within_their_bytes_per_point() {
    let n = std::env::var("AEROGRASP_MEMORY_POINTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(N);
    for (name, pts) in [("scene", scene(n)), ("sparse", sparse(n))] {
        let rows = measure(&pts);
        for ((what, b, out), (stage, budget)) in rows.iter().zip(BUDGETS) {
            assert_eq!(*what, stage);
            eprintln!("{name} {n}: {what} {b:.1} bytes per point (budget {budget}; {out} out)");
            assert!(*b <= budget, "{name}: {what} took {b:.1} bytes per point");
        }
    }
}
