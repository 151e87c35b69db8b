//! Kernel benchmarks of the stereo front end at 640x480 on both backends.
//!
//! `cargo bench --bench stereo`. Each kernel runs through the [`Engine`] of each backend; GPU rows
//! appear when an adapter exists. GPU times include upload and readback, i.e. what a caller of
//! the engine waits for.

use std::path::Path;
use std::time::Duration;

use aerograsp::fallback::rectify::RemapParams;
use aerograsp::fallback::GrayImage;
use aerograsp::stages::corners::{self, CornerParams};
use aerograsp::stages::stereo::{points_of, MatchParams};
use aerograsp::{Backend, Engine};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};

fn load(rel: &str) -> GrayImage {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel);
    aerograsp::formats::image::load_gray(&p).unwrap_or_else(|e| panic!("{e}"))
}

/// One engine per backend: the CPU always, the GPU when an adapter exists (lavapipe counts: its
/// numbers measure a software rasteriser, not a GPU).
fn engines() -> Vec<(&'static str, Engine)> {
    let mut out = vec![(
        "cpu",
        Engine::new(Backend::Cpu).unwrap_or_else(|e| panic!("{e}")),
    )];
    match Engine::new(Backend::Gpu) {
        Ok(e) => {
            eprintln!("GPU: {}", e.description());
            out.push(("gpu", e));
        }
        Err(e) => eprintln!("no GPU, GPU rows skipped: {e}"),
    }
    out
}

fn shi_tomasi(c: &mut Criterion) {
    let img = load("corners/motorcycle_left.png");
    let params = CornerParams::default();
    let mut g = c.benchmark_group("shi_tomasi");
    for (name, mut e) in engines() {
        g.bench_function(BenchmarkId::new(name, "640x480"), |b| {
            b.iter(|| corners::detect(&mut e, &img, None, &params).map(|v| v.len()))
        });
        // The GPU's three score passes, against the fused tiles of the row above.
        if e.set_tiled_corners(false) {
            g.bench_function(BenchmarkId::new("gpu_passes", "640x480"), |b| {
                b.iter(|| corners::detect(&mut e, &img, None, &params).map(|v| v.len()))
            });
        }
    }
    g.finish();
}

fn epipolar_ssd(c: &mut Criterion) {
    let left = load("corners/motorcycle_left.png");
    let right = load("corners/motorcycle_right.png");
    let Ok(mut cpu) = Engine::new(Backend::Cpu) else {
        return;
    };
    let corners =
        corners::detect(&mut cpu, &left, None, &CornerParams::default()).unwrap_or_default();
    let points = points_of(&corners);
    let mut g = c.benchmark_group("epipolar_ssd");
    let mut engines = engines();
    // The Middlebury range (0..=70) and the CLI default (50..=300, the paper's range).
    for (lo, hi) in [(0, 70), (50, 300)] {
        let mp = MatchParams {
            min_disparity: lo,
            max_disparity: hi,
            ..MatchParams::default()
        };
        let Ok(kp) = mp.kernel_params(left.width(), left.height(), points.len()) else {
            return;
        };
        let id = format!("640x480/{}pts/{lo}..={hi}", points.len());
        for (name, e) in &mut engines {
            g.bench_function(BenchmarkId::new(*name, &id), |b| {
                b.iter(|| e.epipolar_ssd(&kp, &left, &right, &points).map(|v| v.len()))
            });
        }
    }
    g.finish();
}

fn rectify(c: &mut Criterion) {
    let img = load("corners/motorcycle_left.png");
    let (w, h) = (img.width(), img.height());
    let p = RemapParams {
        src_width: w,
        src_height: h,
        dst_width: w,
        dst_height: h,
    };
    // A rotation by 2 degrees about the centre with a 0.3 px shift: every pixel interpolates.
    let (s, co) = (0.035f64.sin(), 0.035f64.cos());
    let map: Vec<i32> = (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .flat_map(|(x, y)| {
            let (dx, dy) = (
                f64::from(x) - f64::from(w) / 2.0,
                f64::from(y) - f64::from(h) / 2.0,
            );
            let sx = co * dx - s * dy + f64::from(w) / 2.0 + 0.3;
            let sy = s * dx + co * dy + f64::from(h) / 2.0;
            [(sx * 32.0).round() as i32, (sy * 32.0).round() as i32]
        })
        .collect();
    let mut g = c.benchmark_group("rectify");
    for (name, e) in engines() {
        let Ok(table) = e.remap(&p, &map) else {
            continue;
        };
        g.bench_function(BenchmarkId::new(name, "640x480"), |b| {
            b.iter(|| table.apply(&img).map(|i| i.width()))
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(Duration::from_secs(3)).warm_up_time(Duration::from_secs(1));
    targets = shi_tomasi, epipolar_ssd, rectify
}
criterion_main!(benches);
