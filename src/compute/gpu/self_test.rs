//! The known-answer self-test that every GPU must pass before an [`crate::Engine`] uses it: each
//! kernel runs once on a small built-in input that reaches its large-range paths, and its whole
//! output is compared with its CPU twin's. A driver that computes a different answer is refused
//! with [`Error::SelfTest`], naming the kernel.
//!
//! The inputs reach the paths where drivers were seen to go wrong: the matcher's full disparity
//! range (0..=1023) with the largest template and the left–right check, a correspondence search
//! resumed over many rounds, a voxel table in two halves, every remap corner case, and the fit's median select and sums. Their
//! coordinates are chosen so that no float rounding, fused or not, can change an answer: the
//! test fails only on a wrong answer.
//!
//! `AEROGRASP_SELF_TEST_FAULT=KERNEL` makes the named kernel's comparison fail on purpose, so
//! that a deployment can check how it handles a refused GPU.

use crate::compute::gpu::epipolar_ssd::GpuEpipolarSsd;
use crate::compute::gpu::icp_fit::GpuIcpFit;
use crate::compute::gpu::icp_nn::GpuIcpNn;
use crate::compute::gpu::rectify::GpuRectify;
use crate::compute::gpu::shi_tomasi::GpuShiTomasi;
use crate::compute::gpu::tcvf::GpuTcvf;
use crate::compute::gpu::voxelize::GpuVoxelize;
use crate::compute::gpu::GpuContext;
use crate::fallback::epipolar_ssd::{self as es, SsdParams, SsdPoint};
use crate::fallback::icp_fit::{self as fit, IcpFitParams};
use crate::fallback::icp_nn::{self as nn, MapGrid};
use crate::fallback::rectify::{self as remap, RemapParams};
use crate::fallback::shi_tomasi::{self as st, ShiTomasiParams, ShiTomasiScratch};
use crate::fallback::{tcvf, voxelize as vx, GrayImage};
use crate::{Error, Result};

/// Environment variable naming a kernel whose self-test is made to fail (for testing a
/// deployment's fallback).
pub const FAULT_ENV: &str = "AEROGRASP_SELF_TEST_FAULT";

use crate::fallback::rng::SplitMix64 as Rng;

fn noise(w: u32, h: u32, seed: u64) -> GrayImage {
    let mut rng = Rng(seed);
    let mut img = GrayImage::zeros(w, h);
    img.data_mut()
        .iter_mut()
        .for_each(|p| *p = rng.next() as u8);
    img
}

/// Compares one kernel's outputs; the fault knob turns a match into a mismatch.
fn compare<T: PartialEq>(adapter: &str, kernel: &'static str, gpu: &T, cpu: &T) -> Result<()> {
    let fault = std::env::var(FAULT_ENV).is_ok_and(|v| v.trim() == kernel);
    if gpu == cpu && !fault {
        return Ok(());
    }
    Err(Error::SelfTest {
        adapter: adapter.to_string(),
        kernel,
        detail: if fault {
            format!("failure forced by {FAULT_ENV}")
        } else {
            "outputs differ on the built-in input".to_string()
        },
    })
}

/// The matcher over the whole disparity range with the largest template and the left–right
/// check: a 1100 x 15 pair whose right image is the left shifted by 700 px, plus points near
/// the borders.
fn epipolar_ssd(ctx: &GpuContext, k: &mut GpuEpipolarSsd) -> Result<()> {
    let (w, h) = (1100u32, 15u32);
    let shift = 700i64;
    let left = noise(w, h, 7);
    let mut right = GrayImage::zeros(w, h);
    for y in 0..h {
        for x in 0..w {
            let sx = (i64::from(x) + shift).min(i64::from(w) - 1) as u32;
            right.data_mut()[(y * w + x) as usize] = left.get(sx, y);
        }
    }
    let points: Vec<SsdPoint> = [7, 300, 760, 1092]
        .iter()
        .map(|&x| SsdPoint { x, y: 7 })
        .collect();
    let p = SsdParams {
        width: w,
        height: h,
        half: es::MAX_HALF,
        num_points: points.len() as u32,
        min_disparity: 0,
        max_disparity: es::MAX_DISPARITIES as i32 - 1,
        max_ssd: u32::MAX - 1,
        uniqueness: 10,
        lr_check: 1,
        lr_tolerance: 1,
        _pad: [0; 2],
    };
    let mut cpu = Vec::new();
    es::epipolar_ssd(&p, left.data(), right.data(), &points, &mut cpu)?;
    let gpu = k.match_raw(&left, &right, &points, &p)?.to_vec();
    compare(&ctx.adapter_name(), "epipolar_ssd", &gpu, &cpu)
}

fn shi_tomasi(ctx: &GpuContext, k: &mut GpuShiTomasi) -> Result<()> {
    let (w, h) = (61u32, 37u32);
    let img = noise(w, h, 11);
    let mask = noise(w, h, 12);
    let p = ShiTomasiParams {
        width: w,
        height: h,
        block_size: 7,
        quality_fp: 1 << 18,
        roi_x0: 2,
        roi_y0: 1,
        roi_x1: w - 3,
        roi_y1: h,
        use_mask: 1,
        max_candidates: w * h,
        band_y0: 0,
        band_y1: h,
        cov_y0: 0,
        cov_y1: h,
        scores_y0: 0,
        _pad: 0,
    };
    let mut scratch = ShiTomasiScratch::default();
    let cpu_max = st::candidates(&p, img.data(), mask.data(), &mut scratch)?;
    let mut cpu = scratch.candidates().to_vec();
    let (gpu_max, mut gpu) = k.candidates(&p, img.data(), Some(mask.data()))?;
    cpu.sort_unstable_by_key(|c| c.index);
    gpu.sort_unstable_by_key(|c| c.index);
    compare(
        &ctx.adapter_name(),
        "shi_tomasi",
        &(gpu_max, gpu),
        &(cpu_max, cpu),
    )
}

fn voxelize(ctx: &GpuContext, k: &mut GpuVoxelize) -> Result<()> {
    let mut rng = Rng(3);
    // Points on a 1/64 grid: exact in f32, so the quantisation has no rounding to disagree on.
    let points: Vec<[f32; 3]> = (0..700)
        .map(|_| [0, 1, 2].map(|_| (rng.below(640) as f32 - 320.0) / 64.0))
        .collect();
    let cpu = vx::voxelize(&points, 0.25)?;
    let gpu = k.voxelize(&points, 0.25)?;
    compare(&ctx.adapter_name(), "voxelize", &gpu, &cpu)
}

fn tcvf(ctx: &GpuContext, k: &mut GpuTcvf) -> Result<()> {
    let mut rng = Rng(5);
    let clouds: Vec<Vec<[i32; 3]>> = (0..4)
        .map(|_| {
            let mut c: Vec<[i32; 3]> = (0..300)
                .map(|_| [0, 1, 2].map(|_| rng.below(12) as i32 - 6))
                .collect();
            c.sort_unstable();
            c.dedup();
            c
        })
        .collect();
    let refs: Vec<&[[i32; 3]]> = clouds.iter().map(Vec::as_slice).collect();
    let cpu = tcvf::tcvf(&refs)?;
    let gpu = k.tcvf(&refs)?;
    compare(&ctx.adapter_name(), "tcvf", &gpu, &cpu)
}

/// Map and source points on a 1/8 grid with an identity transform: every product and sum is
/// exact in f32, so fused multiply-adds cannot change a distance. Points far from the map make
/// searches run through every shell, and a budget of 40 steps makes them resume over rounds.
/// Then `icp_fit` on the same search, with the median rejection and plane flags on every
/// third map point: on the 1/8 grid with power-of-two scales every term is exact as well.
fn icp_nn(ctx: &GpuContext, k: &mut GpuIcpNn, f: &mut GpuIcpFit) -> Result<()> {
    let mut rng = Rng(9);
    let mut grid_point = |spread: u64| [0, 1, 2].map(|_| rng.below(spread) as f32 / 8.0);
    let map: Vec<[f32; 3]> = (0..400).map(|_| grid_point(16)).collect();
    let mut source: Vec<[f32; 3]> = (0..40).map(|_| grid_point(18)).collect();
    source.extend((0..8).map(|i| [2.5 + i as f32 / 8.0, 1.0, -0.5]));
    let max = 0.3f32;
    let grid = MapGrid::new(&map, max)?;
    let identity = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ];
    let p = nn::IcpNnParams {
        budget: 40,
        ..grid.params(identity, source.len(), max)
    };
    let mut cpu = Vec::new();
    nn::icp_nn(&p, &grid, &source, &mut cpu);
    let mut gpu = Vec::new();
    k.set_clouds(&grid, &source)?;
    k.correspondences(&p, &mut gpu)?;
    compare(&ctx.adapter_name(), "icp_nn", &gpu, &cpu)?;
    let on_plane: Vec<u32> = (0..map.len()).map(|j| u32::from(j % 3 == 0)).collect();
    let fp = IcpFitParams::new(identity, source.len(), Some(1.5));
    let want = fit::icp_fit(&fp, &source, &cpu, &map, &on_plane)?;
    f.set_map(k, &map, &on_plane)?;
    let got = f.iterate(k, &p, &fp)?;
    compare(&ctx.adapter_name(), "icp_fit", &got, &want)
}

fn rectify(ctx: &GpuContext) -> Result<()> {
    let p = RemapParams {
        src_width: 23,
        src_height: 17,
        dst_width: 19,
        dst_height: 13,
    };
    let src = noise(23, 17, 13);
    let mut rng = Rng(17);
    let map: Vec<i32> = (0..p.dst_width * p.dst_height)
        .flat_map(|i| {
            if i % 29 == 0 {
                [remap::REMAP_OUTSIDE; 2]
            } else {
                [
                    rng.below(27 * 32) as i32 - 64,
                    rng.below(21 * 32) as i32 - 64,
                ]
            }
        })
        .collect();
    let mut cpu = vec![0u8; (p.dst_width * p.dst_height) as usize];
    remap::rectify(&p, src.data(), &map, &mut cpu)?;
    let gpu = GpuRectify::new(ctx, &p, &map)?.rectify(&src)?;
    compare(&ctx.adapter_name(), "rectify", &gpu.data().to_vec(), &cpu)
}

/// The kernels an [`crate::Engine`] runs on a GPU, to be checked.
pub(crate) struct Kernels<'a> {
    pub(crate) corners: &'a mut GpuShiTomasi,
    pub(crate) matcher: &'a mut GpuEpipolarSsd,
    pub(crate) voxelize: &'a mut GpuVoxelize,
    pub(crate) tcvf: &'a mut GpuTcvf,
    pub(crate) icp_nn: &'a mut GpuIcpNn,
    pub(crate) icp_fit: &'a mut GpuIcpFit,
}

/// Runs every kernel's known-answer test; the first that differs from its CPU twin is the error.
pub(crate) fn run(ctx: &GpuContext, k: Kernels<'_>) -> Result<()> {
    shi_tomasi(ctx, k.corners)?;
    epipolar_ssd(ctx, k.matcher)?;
    rectify(ctx)?;
    voxelize(ctx, k.voxelize)?;
    tcvf(ctx, k.tcvf)?;
    icp_nn(ctx, k.icp_nn, k.icp_fit)
}
