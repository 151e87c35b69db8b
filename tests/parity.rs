//! CPU ≡ GPU: every kernel's whole output, bit for bit, on random inputs and real images.
//!
//! Tolerance for float fields: none. Every value that the kernels produce is an integer; the
//! floats reported to users (sub-pixel disparity, normalised score, eigenvalue, X/Y/Z) are computed
//! on the host from those integers by the same code for both backends, so they are bit-identical
//! too, and the tests assert exact equality.
#![cfg(feature = "gpu")]

mod common;

use aerograsp::corners::{CornerParams, CpuShiTomasi, Roi};
use aerograsp::fallback::epipolar_ssd::{self as ssd, SsdParams, SsdPoint};
use aerograsp::fallback::rectify::{self as remap, RemapParams};
use aerograsp::fallback::shi_tomasi::{self as st, ShiTomasiScratch};
use aerograsp::gpu::epipolar_ssd::GpuEpipolarSsd;
use aerograsp::gpu::rectify::GpuRectify;
use aerograsp::gpu::shi_tomasi::GpuShiTomasi;
use aerograsp::{Backend, Engine};
use common::gen::{self, Rng};
use proptest::prelude::*;

fn sorted(mut v: Vec<st::Candidate>) -> Vec<st::Candidate> {
    v.sort_by_key(|c| (c.index, c.score));
    v
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 40, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn shi_tomasi_cpu_equals_gpu(
        w in 3u32..72, h in 3u32..56, seed in any::<u64>(), kind in 0u8..4,
        block in prop_oneof![1u32..8, Just(31u32)], quality in 0.001f64..0.6,
        min_distance in 0.0f64..9.0, max_corners in 0usize..60,
        use_mask in any::<bool>(), use_roi in any::<bool>(),
    ) {
        let Some(ctx) = common::gpu() else { return Ok(()); };
        let img = gen::image(w, h, seed, kind);
        let mask = use_mask.then(|| gen::mask(w, h, seed, 60));
        let mut rng = Rng(seed);
        let roi = use_roi.then(|| {
            let (x, y) = (rng.range(0, w as i64) as u32, rng.range(0, h as i64) as u32);
            Roi { x, y, width: rng.range(1, (w - x) as i64 + 1) as u32, height: rng.range(1, (h - y) as i64 + 1) as u32 }
        });
        let params = CornerParams { max_corners, quality, min_distance, block_size: block, roi };
        let kp = params.kernel_params(w, h, use_mask).unwrap();

        let mut scratch = ShiTomasiScratch::default();
        let mask_bytes = mask.as_ref().map(|m| m.data()).unwrap_or(&[]);
        let cpu_max = st::candidates(&kp, img.data(), mask_bytes, &mut scratch).unwrap();

        let mut g = GpuShiTomasi::new(&ctx).unwrap();
        let (gpu_max, gpu_cands) = g.candidates(&kp, img.data(), mask.as_ref().map(|m| m.data())).unwrap();

        // Intermediate buffers, whole.
        let mut cov = vec![[0i32; 4]; kp.len()];
        st::gradients(&kp, img.data(), &mut cov).unwrap();
        prop_assert_eq!(&g.read_gradients().unwrap(), &cov);
        let mut vsum = vec![[0i32; 4]; kp.len()];
        st::box_vertical(&kp, &cov, &mut vsum).unwrap();
        prop_assert_eq!(&g.read_window_sums().unwrap(), &vsum);
        prop_assert_eq!(&g.read_scores().unwrap(), &scratch.scores().to_vec());
        prop_assert_eq!(gpu_max, cpu_max);
        prop_assert_eq!(sorted(gpu_cands), sorted(scratch.candidates().to_vec()));

        // The final list, through the public detectors.
        let cpu = CpuShiTomasi::default().detect(&img, mask.as_ref(), &params).unwrap();
        let gpu = g.detect(&img, mask.as_ref(), &params).unwrap();
        prop_assert_eq!(gpu, cpu);
    }

    #[test]
    fn epipolar_ssd_cpu_equals_gpu(
        w in 8u32..96, h in 3u32..40, seed in any::<u64>(), half in 0u32..=7,
        min_d in -6i32..20, span in 0i32..40, max_ssd in prop_oneof![Just(u32::MAX - 1), 0u32..200_000],
        uniqueness in 0u32..=100, lr in any::<bool>(), lr_tolerance in 0u32..3, npts in 0usize..120,
        noise in 0i64..20,
    ) {
        let Some(ctx) = common::gpu() else { return Ok(()); };
        let (left, right) = gen::pair(w, h, seed, 24, noise);
        let mut rng = Rng(seed ^ 0xabc);
        // Points anywhere, including where the template leaves the image.
        let points: Vec<SsdPoint> = (0..npts)
            .map(|_| SsdPoint { x: rng.range(0, w as i64) as u32, y: rng.range(0, h as i64) as u32 })
            .collect();
        let kp = SsdParams {
            width: w, height: h, half, num_points: npts as u32, min_disparity: min_d,
            max_disparity: min_d + span, max_ssd, uniqueness, lr_check: u32::from(lr), lr_tolerance, _pad: [0; 2],
        };
        let mut cpu = Vec::new();
        ssd::epipolar_ssd(&kp, left.data(), right.data(), &points, &mut cpu).unwrap();
        let mut g = GpuEpipolarSsd::new(&ctx).unwrap();
        let gpu = g.match_raw(&left, &right, &points, &kp).unwrap().to_vec();
        prop_assert_eq!(gpu, cpu);
    }

    #[test]
    fn rectify_cpu_equals_gpu(
        sw in 1u32..60, sh in 1u32..40, dw in 1u32..60, dh in 1u32..40, seed in any::<u64>(), kind in 0u8..4,
    ) {
        let Some(ctx) = common::gpu() else { return Ok(()); };
        let src = gen::image(sw, sh, seed, kind);
        let p = RemapParams { src_width: sw, src_height: sh, dst_width: dw, dst_height: dh };
        let mut rng = Rng(seed);
        // Positions from 2 px outside to 2 px beyond the source, plus the "outside" sentinel.
        let map: Vec<i32> = (0..dw * dh)
            .flat_map(|_| {
                if rng.next().is_multiple_of(50) {
                    [remap::REMAP_OUTSIDE, remap::REMAP_OUTSIDE]
                } else {
                    [rng.range(-64, (sw as i64 + 2) * 32) as i32, rng.range(-64, (sh as i64 + 2) * 32) as i32]
                }
            })
            .collect();
        let mut cpu = vec![0u8; (dw * dh) as usize];
        remap::rectify(&p, src.data(), &map, &mut cpu).unwrap();
        let gpu = GpuRectify::new(&ctx, &p, &map).unwrap().rectify(&src).unwrap();
        prop_assert_eq!(gpu.data(), &cpu[..]);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn voxelize_cpu_equals_gpu(n in 0usize..4000, seed in any::<u64>(), leaf in 0.004f64..0.05, spread in 0.01f64..12.0, dup in 0u64..4) {
        let Some(ctx) = common::gpu() else { return Ok(()); };
        let mut rng = Rng(seed);
        let mut u = || (rng.next() >> 11) as f64 / (1u64 << 53) as f64;
        let mut pts: Vec<[f32; 3]> = Vec::with_capacity(n);
        for i in 0..n {
            if dup > 0 && i > 0 && (i as u64).is_multiple_of(dup + 1) {
                // Repeated points and points exactly on voxel boundaries.
                let prev = pts[i - 1];
                pts.push(if i % 2 == 0 { prev } else { [(leaf * (i % 7) as f64) as f32, prev[1], -(leaf as f32)] });
            } else {
                pts.push([((u() - 0.5) * spread) as f32, ((u() - 0.3) * spread) as f32, ((u() - 0.5) * spread * 0.4) as f32]);
            }
        }
        let cpu = aerograsp::fallback::voxelize::voxelize(&pts, leaf).unwrap();
        let mut g = aerograsp::gpu::voxelize::GpuVoxelize::new(&ctx).unwrap();
        let gpu = g.voxelize(&pts, leaf);
        match cpu {
            Ok(v) => prop_assert_eq!(gpu.unwrap(), v),
            Err(_) => prop_assert!(gpu.is_err()),
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 32, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn tcvf_cpu_equals_gpu(k in 1usize..5, n in 0usize..600, seed in any::<u64>(), extent in 2i32..40) {
        let Some(ctx) = common::gpu() else { return Ok(()); };
        let mut rng = Rng(seed);
        // Clouds drawn from one region so that many voxels are shared.
        let clouds: Vec<Vec<[i32; 3]>> = (0..k)
            .map(|j| {
                let m = n / (j + 1) + (rng.next() % 8) as usize;
                let mut c: Vec<[i32; 3]> = (0..m)
                    .map(|_| [rng.range(-(extent as i64), extent as i64) as i32, rng.range(0, extent as i64) as i32, rng.range(-3, 3) as i32 + j as i32 % 2])
                    .collect();
                c.sort_unstable();
                c.dedup();
                c
            })
            .collect();
        let refs: Vec<&[[i32; 3]]> = clouds.iter().map(|c| c.as_slice()).collect();
        let cpu = aerograsp::fallback::tcvf::tcvf(&refs).unwrap();
        let mut g = aerograsp::gpu::tcvf::GpuTcvf::new(&ctx).unwrap();
        prop_assert_eq!(g.tcvf(&refs).unwrap(), cpu.clone());
        // And the definition: in every cloud.
        for key in &cpu {
            prop_assert!(clouds.iter().all(|c| c.binary_search(key).is_ok()));
        }
        let expected = clouds[0].iter().filter(|key| clouds.iter().all(|c| c.binary_search(key).is_ok())).count();
        prop_assert_eq!(cpu.len(), expected);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, failure_persistence: None, ..ProptestConfig::default() })]

    /// Correspondences are decided by transformed `f32` coordinates, which a GPU that fuses
    /// multiply-adds may round differently. The property: every source point gets the same map
    /// index on both backends, or else both answers are near-ties — their distances from the
    /// CPU-transformed point differ by at most `NEAR_TIE` relative to the search radius², or one
    /// of them sits within that margin of the radius. On lavapipe the count of such cases is 0.
    #[test]
    fn icp_nn_cpu_equals_gpu_up_to_near_ties(n in 1usize..1500, m in 0usize..1500, seed in any::<u64>(), deg in 0.0f64..30.0, max in 0.01f32..0.3) {
        const NEAR_TIE: f64 = 1e-5;
        let Some(ctx) = common::gpu() else { return Ok(()); };
        let mut rng = Rng(seed);
        let mut u = || (rng.next() >> 40) as f32 / (1u64 << 24) as f32;
        let map: Vec<[f32; 3]> = (0..m).map(|_| [u(), u() * 0.7, u() * 0.3]).collect();
        // Some source points duplicate map points exactly (exact ties between duplicates).
        let source: Vec<[f32; 3]> = (0..n).map(|i| if i % 5 == 0 && m > 0 { map[i % m] } else { [u() * 1.2 - 0.1, u() * 0.8, u() * 0.4] }).collect();
        let t = common::rigid([1.0, 2.0, 0.5], deg, [0.01, -0.02, 0.005]);
        let grid = aerograsp::fallback::icp_nn::MapGrid::new(&map, max).unwrap();
        let kp = grid.params(aerograsp::icp::rows_f32(&t), source.len(), max);
        let mut cpu = Vec::new();
        aerograsp::fallback::icp_nn::icp_nn(&kp, &grid, &source, &mut cpu);
        let mut g = aerograsp::gpu::icp_nn::GpuIcpNn::new(&ctx).unwrap();
        g.set_clouds(&grid, &source).unwrap();
        let mut gpu = Vec::new();
        g.correspondences(&kp, &mut gpu).unwrap();
        let r2 = f64::from(max) * f64::from(max);
        let mut near_ties = 0;
        for (i, (a, b)) in cpu.iter().zip(&gpu).enumerate() {
            if a == b {
                continue;
            }
            let s = aerograsp::fallback::icp_nn::transform_point(&kp.transform, source[i]);
            let d = |j: u32| if j == u32::MAX { r2 } else { f64::from(aerograsp::fallback::icp_nn::dist2(s, map[j as usize])) };
            let (da, db) = (d(a.0), d(b.0));
            prop_assert!((da - db).abs() <= NEAR_TIE * r2 || (da - r2).abs() <= NEAR_TIE * r2 || (db - r2).abs() <= NEAR_TIE * r2,
                "point {i}: cpu {a:?} gpu {b:?}");
            near_ties += 1;
        }
        if near_ties > 0 {
            eprintln!("icp_nn: {near_ties} near-ties of {n} points");
        }
        // lavapipe does not fuse: there the outputs are identical.
        if ctx.is_software() {
            prop_assert_eq!(near_ties, 0);
        }
    }
}

/// Real 640x480 images and the full front end (corners, matching, triangulation) through the
/// public [`Engine`] on both backends: identical corner lists and identical match lists.
#[test]
fn real_images_engine_cpu_equals_gpu() {
    let Some(_) = common::gpu() else { return };
    let mut cpu = Engine::new(Backend::Cpu).unwrap();
    let mut gpu = Engine::new(Backend::Gpu).unwrap();
    assert!(gpu.is_gpu());
    for name in ["motorcycle_left", "gravel", "brick", "rocket"] {
        let img = common::gray(&format!("corners/{name}.png"));
        for p in [
            CornerParams::default(),
            CornerParams {
                block_size: 3,
                quality: 0.05,
                min_distance: 10.0,
                ..Default::default()
            },
        ] {
            let a = cpu.corners(&img, None, &p).unwrap();
            let b = gpu.corners(&img, None, &p).unwrap();
            assert_eq!(a, b, "{name}");
        }
    }
    let left = common::gray("motorcycle/im0.png");
    let right = common::gray("motorcycle/im1.png");
    let calib = aerograsp::calib::read_middlebury(&common::data("motorcycle/calib.txt")).unwrap();
    let corners = cpu.corners(&left, None, &CornerParams::default()).unwrap();
    let mp = aerograsp::stereo::MatchParams {
        min_disparity: 0,
        max_disparity: 70,
        ..Default::default()
    };
    let a = cpu
        .match_corners(&left, &right, &corners, &mp, &calib)
        .unwrap();
    let b = gpu
        .match_corners(&left, &right, &corners, &mp, &calib)
        .unwrap();
    assert!(a.len() > 500);
    assert_eq!(a, b);

    // Rectification of a raw pair with the EuRoC calibration's tables.
    let cal = aerograsp::calib::StereoCalibration::from_kalibr_pair(
        &common::data("euroc/cam0_sensor.yaml"),
        &common::data("euroc/cam1_sensor.yaml"),
    )
    .unwrap();
    let rect = cal.rectify().unwrap();
    let raw = |img: &aerograsp::fallback::GrayImage| {
        let mut out = aerograsp::fallback::GrayImage::zeros(752, 480);
        for y in 0..480u32 {
            for x in 0..752u32 {
                out.data_mut()[(y * 752 + x) as usize] = img.get(x.min(740), y);
            }
        }
        out
    };
    let (rl, rr) = (raw(&left), raw(&right));
    let a = cpu
        .rectifier(&rect)
        .unwrap()
        .rectify_pair(&rl, &rr)
        .unwrap();
    let b = gpu
        .rectifier(&rect)
        .unwrap()
        .rectify_pair(&rl, &rr)
        .unwrap();
    assert_eq!(a, b);
}

/// The whole ICP through the public [`Engine`] on both backends, on the real bunny: on a
/// software adapter (no fused multiply-add) the results are identical; on any GPU they agree
/// within 1e-6 (near-tie correspondences can only move the fit by rounding-level amounts).
#[test]
fn icp_engine_cpu_equals_gpu_on_real_cloud() {
    let Some(ctx) = common::gpu() else { return };
    let map = common::ply_xyz("clouds/bunny.ply");
    let truth = common::rigid([1.0, 2.0, 3.0], 10.0, [0.02, -0.01, 0.015]);
    let source = common::apply(&truth.try_inverse().unwrap(), &map);
    let params = aerograsp::icp::IcpParams {
        max_correspondence: 0.05,
        iterations: 50,
        epsilon: 1e-14,
        ..Default::default()
    };
    let init = nalgebra::Matrix4::identity();
    let a = Engine::new(Backend::Cpu)
        .unwrap()
        .icp(&source, &map, &init, &params)
        .unwrap();
    let b = Engine::new(Backend::Gpu)
        .unwrap()
        .icp(&source, &map, &init, &params)
        .unwrap();
    if ctx.is_software() {
        assert_eq!(a, b);
    } else {
        assert!((a.transform - b.transform).abs().max() < 1e-6);
    }
    assert!(a.converged);
}
