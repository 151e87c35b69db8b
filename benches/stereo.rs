//! Kernel benchmarks of the stereo front end at 640x480 on both backends.
//!
//! `cargo bench --bench stereo`. GPU rows appear when an adapter exists (lavapipe counts: its
//! numbers measure a software rasteriser, not a GPU). GPU times include upload and readback, i.e.
//! what a caller of the pipeline object waits for.

use std::path::Path;
use std::time::Duration;
#[cfg(feature = "gpu")]
use std::time::Instant;

use aerograsp::corners::{CornerParams, CpuShiTomasi};
use aerograsp::fallback::rectify::{self as remap, RemapParams};
use aerograsp::fallback::GrayImage;
use aerograsp::stereo::{points_of, CpuMatcher, MatchParams};
use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};

fn load(rel: &str) -> GrayImage {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel);
    aerograsp::io::load_gray(&p).unwrap_or_else(|e| panic!("{e}"))
}

#[cfg(feature = "gpu")]
fn gpu() -> Option<aerograsp::gpu::GpuContext> {
    match aerograsp::gpu::GpuContext::new(false) {
        Ok(c) => {
            eprintln!("GPU adapter: {}", c.adapter_name());
            Some(c)
        }
        Err(e) => {
            eprintln!("no GPU adapter, GPU rows skipped: {e}");
            None
        }
    }
}

#[cfg(feature = "gpu")]
fn time_gpu(iters: u64, mut f: impl FnMut()) -> Duration {
    let t = Instant::now();
    for _ in 0..iters {
        f();
    }
    t.elapsed()
}

fn shi_tomasi(c: &mut Criterion) {
    let img = load("corners/motorcycle_left.png");
    let params = CornerParams::default();
    let mut g = c.benchmark_group("shi_tomasi");
    let mut cpu = CpuShiTomasi::default();
    g.bench_function(BenchmarkId::new("cpu", "640x480"), |b| {
        b.iter(|| cpu.detect(&img, None, &params).map(|v| v.len()))
    });
    #[cfg(feature = "gpu")]
    if let Some(ctx) = gpu() {
        if let Ok(mut k) = aerograsp::gpu::shi_tomasi::GpuShiTomasi::new(&ctx) {
            g.bench_function(BenchmarkId::new("gpu", "640x480"), |b| {
                b.iter_custom(|n| time_gpu(n, || drop(k.detect(&img, None, &params))))
            });
        }
    }
    g.finish();
}

fn epipolar_ssd(c: &mut Criterion) {
    let left = load("corners/motorcycle_left.png");
    let right = load("corners/motorcycle_right.png");
    let corners = CpuShiTomasi::default()
        .detect(&left, None, &CornerParams::default())
        .unwrap_or_default();
    let points = points_of(&corners);
    let mut g = c.benchmark_group("epipolar_ssd");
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
        let mut cpu = CpuMatcher::default();
        g.bench_function(BenchmarkId::new("cpu", &id), |b| {
            b.iter(|| cpu.match_raw(&left, &right, &points, &kp).map(|v| v.len()))
        });
        #[cfg(feature = "gpu")]
        if let Some(ctx) = gpu() {
            if let Ok(mut k) = aerograsp::gpu::epipolar_ssd::GpuEpipolarSsd::new(&ctx) {
                g.bench_function(BenchmarkId::new("gpu", &id), |b| {
                    b.iter_custom(|n| {
                        time_gpu(n, || drop(k.match_raw(&left, &right, &points, &kp)))
                    })
                });
            }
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
    let mut dst = vec![0u8; (w * h) as usize];
    g.bench_function(BenchmarkId::new("cpu", "640x480"), |b| {
        b.iter(|| remap::rectify(&p, img.data(), &map, &mut dst))
    });
    #[cfg(feature = "gpu")]
    if let Some(ctx) = gpu() {
        if let Ok(k) = aerograsp::gpu::rectify::GpuRectify::new(&ctx, &p, &map) {
            g.bench_function(BenchmarkId::new("gpu", "640x480"), |b| {
                b.iter_custom(|n| time_gpu(n, || drop(k.rectify(&img))))
            });
        }
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(Duration::from_secs(3)).warm_up_time(Duration::from_secs(1));
    targets = shi_tomasi, epipolar_ssd, rectify
}
criterion_main!(benches);
