//! Helpers shared by the integration tests.
#![allow(
    dead_code,
    reason = "each test binary uses a different subset (an expect would fail in the binaries that use all of it)"
)]

use std::path::PathBuf;

use aerograsp::fallback::GrayImage;

/// Path of a file under the workspace's tests/data (this module is shared by the test suites
/// of every package of the workspace).
pub fn data(rel: &str) -> PathBuf {
    let mut dir = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    while !dir.join("tests/data").is_dir() && dir.pop() {}
    dir.join("tests/data").join(rel)
}

/// The scratch folder `TMP/{prefix}-{pid}` of this test process, created. The first call of a
/// process removes the folders `{prefix}-{pid}` and `{prefix}-{pid}-*` of earlier runs whose
/// process is gone, so runs leave at most their own behind, while the tests of one binary still
/// share what they cache there. (Where `/proc` is missing, nothing is removed.)
pub fn scratch(prefix: &str) -> PathBuf {
    static SWEPT: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());
    let me = std::process::id();
    let tmp = std::env::temp_dir();
    let mut swept = SWEPT.lock().unwrap_or_else(|e| e.into_inner());
    if !swept.iter().any(|p| p == prefix) && std::path::Path::new("/proc/self").exists() {
        swept.push(prefix.to_string());
        let head = format!("{prefix}-");
        for entry in std::fs::read_dir(&tmp).into_iter().flatten().flatten() {
            let name = entry.file_name();
            let Some(rest) = name.to_str().and_then(|n| n.strip_prefix(&head)) else {
                continue;
            };
            let Ok(pid) = rest.split('-').next().unwrap_or("").parse::<u32>() else {
                continue;
            };
            let alive = std::path::Path::new("/proc").join(pid.to_string()).exists();
            if pid != me && !alive && entry.file_type().is_ok_and(|t| t.is_dir()) {
                let _ = std::fs::remove_dir_all(entry.path());
            }
        }
    }
    drop(swept);
    let d = tmp.join(format!("{prefix}-{me}"));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Loads a grey test image.
pub fn gray(rel: &str) -> GrayImage {
    aerograsp::formats::image::load_gray(&data(rel)).unwrap()
}

/// Reads an `x,y` CSV with a header.
pub fn read_xy(rel: &str) -> Vec<(i64, i64)> {
    let text = std::fs::read_to_string(data(rel)).unwrap();
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let mut it = l.split(',').map(|v| v.trim().parse::<f64>().unwrap());
            (
                it.next().unwrap().round() as i64,
                it.next().unwrap().round() as i64,
            )
        })
        .collect()
}

pub mod gen;

/// The GPU context for parity tests. With `AEROGRASP_REQUIRE_GPU=1` (set by `.ci/run`) a missing
/// adapter fails the test; otherwise the test says so on stderr and returns `None`.
#[cfg(feature = "gpu")]
pub fn gpu() -> Option<aerograsp::compute::gpu::GpuContext> {
    static CTX: std::sync::OnceLock<Result<aerograsp::compute::gpu::GpuContext, String>> =
        std::sync::OnceLock::new();
    let ctx = CTX
        .get_or_init(|| aerograsp::compute::gpu::GpuContext::new(false).map_err(|e| e.to_string()));
    match ctx.clone() {
        Ok(ctx) => Some(ctx),
        Err(e) => {
            let required = std::env::var("AEROGRASP_REQUIRE_GPU").is_ok_and(|v| v == "1");
            assert!(!required, "AEROGRASP_REQUIRE_GPU=1 but no GPU adapter: {e}");
            eprintln!("no GPU adapter ({e}); GPU parity not checked (set AEROGRASP_REQUIRE_GPU=1 to fail)");
            None
        }
    }
}

/// x, y, z of the vertices of an ASCII PLY (test helper; the library reader is `cloud::io`).
pub fn ply_xyz(rel: &str) -> Vec<[f32; 3]> {
    let text = std::fs::read_to_string(data(rel)).unwrap();
    let mut lines = text.lines();
    let mut n = 0usize;
    for l in lines.by_ref() {
        if let Some(v) = l.strip_prefix("element vertex ") {
            n = v.trim().parse().unwrap();
        }
        if l.trim() == "end_header" {
            break;
        }
    }
    lines
        .take(n)
        .map(|l| {
            let v: Vec<f32> = l
                .split_whitespace()
                .take(3)
                .map(|x| x.parse().unwrap())
                .collect();
            [v[0], v[1], v[2]]
        })
        .collect()
}

/// A rigid transform: rotation of `deg` degrees about `axis`, then translation `t`.
pub fn rigid(axis: [f64; 3], deg: f64, t: [f64; 3]) -> nalgebra::Matrix4<f64> {
    let axis = nalgebra::Unit::new_normalize(nalgebra::Vector3::new(axis[0], axis[1], axis[2]));
    let r = nalgebra::Rotation3::from_axis_angle(&axis, deg.to_radians());
    let mut m = r.to_homogeneous();
    m[(0, 3)] = t[0];
    m[(1, 3)] = t[1];
    m[(2, 3)] = t[2];
    m
}

/// `t · p` for every point.
pub fn apply(t: &nalgebra::Matrix4<f64>, pts: &[[f32; 3]]) -> Vec<[f32; 3]> {
    pts.iter()
        .map(|p| {
            let q = t.transform_point(&nalgebra::Point3::new(
                p[0] as f64,
                p[1] as f64,
                p[2] as f64,
            ));
            [q.x as f32, q.y as f32, q.z as f32]
        })
        .collect()
}
