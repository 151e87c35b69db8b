//! Benchmarks of the map-side stages at 20k and 200k points on both backends.
//!
//! `cargo bench --bench cloud`. The clouds are the real parasaurolophus scan (6,700 points, mm)
//! tiled 3x (20,100 points) and 6x5 (201,000 points), 250 mm / 280 mm apart and demeaned, exactly
//! as `tests/data/clouds/peer_timings.py` builds them for PCL, Open3D and small_gicp, so that the
//! numbers compare with `tests/data/clouds/peer_timings.txt`. Voxel leaf 5 mm; ICP: 30 iterations,
//! max correspondence 50 mm, true motion 2° about (1, 2, 3) plus (20, −10, 15) mm. GPU times include
//! uploads and readbacks.

use std::path::Path;
use std::time::Duration;

use aerograsp::geometry::PointCloud;
use aerograsp::stages::clusters as cluster;
use aerograsp::stages::icp::{self, IcpMode, IcpParams, Rejection};
use aerograsp::stages::{outliers, plane};
use aerograsp::{Backend, Engine};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use nalgebra::{Matrix4, Point3, Rotation3, Unit, Vector3};

fn tiled(copies: &[(f64, f64)]) -> Vec<[f32; 3]> {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/clouds/parasaurolophus_6700.ply");
    let base = aerograsp::formats::cloud::read_cloud(&path).unwrap_or_else(|e| panic!("{e}"));
    let pts: Vec<[f64; 3]> = copies
        .iter()
        .flat_map(|&(i, j)| {
            base.points.iter().map(move |p| {
                [
                    f64::from(p[0]) + 250.0 * i,
                    f64::from(p[1]) + 280.0 * j,
                    f64::from(p[2]),
                ]
            })
        })
        .collect();
    let n = pts.len() as f64;
    let mean = [0, 1, 2].map(|c| pts.iter().map(|p| p[c]).sum::<f64>() / n);
    pts.iter()
        .map(|p| [0, 1, 2].map(|c| (p[c] - mean[c]) as f32))
        .collect()
}

fn clouds() -> Vec<(&'static str, Vec<[f32; 3]>)> {
    let small: Vec<(f64, f64)> = (0..3).map(|i| (f64::from(i), 0.0)).collect();
    let big: Vec<(f64, f64)> = (0..5)
        .flat_map(|j| (0..6).map(move |i| (f64::from(i), f64::from(j))))
        .collect();
    vec![("20k", tiled(&small)), ("200k", tiled(&big))]
}

fn motion() -> Matrix4<f64> {
    let axis = Unit::new_normalize(Vector3::new(1.0, 2.0, 3.0));
    let mut t = Rotation3::from_axis_angle(&axis, 2f64.to_radians()).to_homogeneous();
    t[(0, 3)] = 20.0;
    t[(1, 3)] = -10.0;
    t[(2, 3)] = 15.0;
    t
}

fn engines() -> Vec<(&'static str, Engine)> {
    let mut v = vec![(
        "cpu",
        Engine::new(Backend::Cpu).unwrap_or_else(|e| panic!("{e}")),
    )];
    match Engine::new(Backend::Gpu) {
        Ok(e) => {
            eprintln!("GPU: {}", e.description());
            v.push(("gpu", e));
        }
        Err(e) => eprintln!("no GPU adapter, GPU rows skipped: {e}"),
    }
    v
}

fn voxelize(c: &mut Criterion) {
    let mut g = c.benchmark_group("voxelize");
    for (name, pts) in clouds() {
        for (backend, mut e) in engines() {
            g.bench_function(BenchmarkId::new(backend, format!("{name}/leaf5mm")), |b| {
                b.iter(|| e.voxelize(&pts, 5.0).map(|v| v.len()))
            });
        }
    }
    g.finish();
}

fn icp(c: &mut Criterion) {
    let mut g = c.benchmark_group("icp");
    g.sample_size(10);
    let params = IcpParams {
        max_correspondence: 50.0,
        iterations: 30,
        epsilon: 0.0,
        rotation_epsilon: 0.0,
        rejection: Rejection::NONE,
        mode: IcpMode::Rigid,
        median_factor: None,
    };
    for (name, map) in clouds() {
        let t = motion();
        let source: Vec<[f32; 3]> = map
            .iter()
            .map(|p| {
                let q = t.transform_point(&Point3::new(
                    f64::from(p[0]),
                    f64::from(p[1]),
                    f64::from(p[2]),
                ));
                [q.x as f32, q.y as f32, q.z as f32]
            })
            .collect();
        for (backend, mut e) in engines() {
            if name == "200k" && e.is_software_gpu() {
                eprintln!("icp/gpu/200k skipped on a software adapter (minutes per sample)");
                continue;
            }
            g.bench_function(BenchmarkId::new(backend, format!("{name}/30it")), |b| {
                b.iter(|| {
                    icp::align(&mut e, &source, &map, &Matrix4::identity(), &params)
                        .map(|r| r.iterations)
                })
            });
        }
    }
    g.finish();
}

fn tcvf(c: &mut Criterion) {
    let mut g = c.benchmark_group("tcvf");
    for (name, pts) in clouds() {
        let mut e = Engine::new(Backend::Cpu).unwrap_or_else(|e| panic!("{e}"));
        // Three aligned clouds: the same scan shifted by under a voxel, as consecutive frames.
        let history: Vec<Vec<[i32; 3]>> = [0.0f32, 1.7, 3.1]
            .iter()
            .map(|&s| {
                let moved: Vec<[f32; 3]> = pts.iter().map(|p| [p[0] + s, p[1] - s, p[2]]).collect();
                e.voxelize(&moved, 5.0)
                    .map(|v| v.iter().map(|x| x.key).collect())
                    .unwrap_or_default()
            })
            .collect();
        let refs: Vec<&[[i32; 3]]> = history.iter().map(|h| h.as_slice()).collect();
        for (backend, mut e) in engines() {
            g.bench_function(BenchmarkId::new(backend, format!("{name}/k3")), |b| {
                b.iter(|| e.tcvf(&refs).map(|v| v.len()))
            });
        }
    }
    g.finish();
}

fn cpu_stages(c: &mut Criterion) {
    let mut g = c.benchmark_group("cpu_stages");
    g.sample_size(10);
    for (name, pts) in clouds() {
        let cloud = PointCloud::new(pts);
        let sor = outliers::OutlierParams {
            mean_k: 20,
            std_dev_mul: 2.0,
        };
        g.bench_function(BenchmarkId::new("outliers/cpu", name), |b| {
            b.iter(|| outliers::remove_outliers(&cloud, &sor).map(|r| r.1.len()))
        });
        let pp = plane::PlaneParams {
            threshold: 5.0,
            probability: plane::PCL_PROBABILITY,
            ..plane::PlaneParams::default()
        };
        g.bench_function(BenchmarkId::new("plane_adaptive/cpu", name), |b| {
            b.iter(|| plane::ransac_plane(&cloud, &pp).map(|m| m.inliers.len()))
        });
        // The fixed count (the default).
        let pp = plane::PlaneParams {
            threshold: 5.0,
            ..plane::PlaneParams::default()
        };
        g.bench_function(BenchmarkId::new("plane/cpu", name), |b| {
            b.iter(|| plane::ransac_plane(&cloud, &pp).map(|m| m.inliers.len()))
        });
        let cp = cluster::ClusterParams {
            tolerance: 10.0,
            min_size: 15,
            max_size: 1_000_000,
        };
        g.bench_function(BenchmarkId::new("cluster/cpu", name), |b| {
            b.iter(|| cluster::euclidean_clusters(&cloud, &cp).map(|c| c.len()))
        });
    }
    g.finish();
}

/// Reading the 200k cloud from each file format (written once into a temporary folder).
fn read_formats(c: &mut Criterion) {
    use aerograsp::formats::cloud::{read_cloud, write_cloud};
    let cloud = PointCloud::new(clouds().swap_remove(1).1);
    let dir = std::env::temp_dir().join(format!("aerograsp-bench-io-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    let mut g = c.benchmark_group("read");
    for name in ["ascii.ply", "binary.ply", "ascii.pcd", "binary.pcd"] {
        let path = dir.join(name);
        if name == "ascii.ply" {
            aerograsp::formats::cloud::write_ply_ascii(&cloud, &path)
        } else if name == "ascii.pcd" {
            aerograsp::formats::cloud::write_pcd_ascii(&cloud, &path)
        } else {
            write_cloud(&cloud, &path)
        }
        .unwrap_or_else(|e| panic!("{e}"));
        let mb = std::fs::metadata(&path).map_or(0, |m| m.len()) as f64 / 1e6;
        eprintln!("{name}: {mb:.1} MB");
        g.bench_function(BenchmarkId::new("cpu", format!("200k/{name}")), |b| {
            b.iter(|| read_cloud(&path).map(|c| c.len()))
        });
    }
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10).measurement_time(Duration::from_secs(3)).warm_up_time(Duration::from_secs(1));
    targets = voxelize, tcvf, icp, cpu_stages, read_formats
}
criterion_main!(benches);
