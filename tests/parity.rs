//! CPU ≡ GPU: every kernel's whole output, bit for bit, on random inputs and real images.
//!
//! Every property is written once, as a function of an [`Engine`], and [`conform`] runs it on
//! each backend: the CPU, the GPU at its own limits, and the GPU planned against [`SMALL`]
//! limits (so that bands of rows, chunks of points and folded dispatches happen on small
//! inputs). A new kernel gets its parity test by one `conform(|e| e.new_kernel(...))` line in a
//! property with a generator.
//!
//! Tolerance for float fields: none. Every value that the kernels produce is an integer; the
//! floats reported to users (sub-pixel disparity, normalised score, eigenvalue, X/Y/Z) are computed
//! on the host from those integers by the same code for both backends, so they are bit-identical
//! too, and the tests assert exact equality. The one exception, `icp_nn`, is explained there.
#![cfg(feature = "gpu")]

mod common;

use std::cell::RefCell;
use std::fmt::Debug;

use aerograsp::compute::gpu::shi_tomasi::GpuShiTomasi;
use aerograsp::compute::gpu::GpuLimits;
use aerograsp::fallback::epipolar_ssd::{SsdParams, SsdPoint};
use aerograsp::fallback::rectify::{self as remap, RemapParams};
use aerograsp::fallback::shi_tomasi as st;
use aerograsp::stages::corners::{self, CornerParams, Roi};
use aerograsp::stages::rectify::Rectifier;
use aerograsp::stages::{icp, stereo};
use aerograsp::{Backend, Engine, Error};
use common::gen::{self, Rng};
use proptest::prelude::*;

fn sorted(mut v: Vec<st::Candidate>) -> Vec<st::Candidate> {
    v.sort_by_key(|c| (c.index, c.score));
    v
}

/// Cases per property: `PROPTEST_CASES` when set (the deep run in the README uses 10,000),
/// else `default`, the small number CI runs. Failures are persisted under
/// `proptest-regressions/` (commit them: they are replayed first), and `PROPTEST_RNG_SEED`
/// (which `.ci/run` sets and prints) replays a whole run.
fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn config(default: u32) -> ProptestConfig {
    ProptestConfig {
        cases: cases(default),
        ..ProptestConfig::default()
    }
}

/// Small planning limits that force every split path on small inputs: 48 KiB bindings and at
/// most 16 workgroups per dispatch dimension (a cost row of 1024 disparities needs 16).
const SMALL: GpuLimits = GpuLimits {
    max_binding: 48 << 10,
    max_buffer: 48 << 10,
    max_groups: 16,
};

/// The engines of one test thread: the CPU, and the GPU engines with their names.
struct Engines {
    cpu: Engine,
    gpus: Vec<(&'static str, Engine)>,
}

thread_local! {
    static ENGINES: RefCell<Option<Engines>> = const { RefCell::new(None) };
}

/// Runs `f` on this thread's engines (built once; without an adapter only the CPU, unless
/// `AEROGRASP_REQUIRE_GPU=1` makes that a failure, see `common::gpu`).
fn with_engines<T>(f: impl FnOnce(&mut Engines) -> T) -> T {
    ENGINES.with(|cell| {
        let mut cell = cell.borrow_mut();
        let engines = cell.get_or_insert_with(|| {
            let gpus = match common::gpu() {
                Some(ctx) => vec![
                    ("gpu", Engine::on_gpu(ctx.clone()).unwrap()),
                    (
                        "gpu, small limits",
                        Engine::on_gpu(ctx.with_limits(SMALL)).unwrap(),
                    ),
                ],
                None => Vec::new(),
            };
            Engines {
                cpu: Engine::new(Backend::Cpu).unwrap(),
                gpus,
            }
        });
        f(engines)
    })
}

/// The conformance helper: `kernel` on the CPU, then on every GPU engine, each of which must
/// give the same output or the same error. A GPU engine whose planning limits the input
/// exceeds ([`Error::GpuLimit`], only the small-limit engine) is skipped. Returns the CPU's
/// result.
fn conform<T: PartialEq + Debug>(
    kernel: impl Fn(&mut Engine) -> aerograsp::Result<T>,
) -> Result<Result<T, String>, TestCaseError> {
    with_engines(|e| {
        let cpu = kernel(&mut e.cpu).map_err(|err| err.to_string());
        for (name, gpu) in &mut e.gpus {
            match kernel(gpu) {
                Err(Error::GpuLimit { .. }) if *name != "gpu" => {}
                other => {
                    let other = other.map_err(|err| err.to_string());
                    prop_assert_eq!(&other, &cpu, "{}", name);
                }
            }
        }
        Ok(cpu)
    })
}

/// Disparity ranges `(min, max)` across the accepted space: small, the CLI default (50..=300),
/// the paper's Appendix A range at 640x480 (50..=300 with some slack), the limit 0..=1023, and
/// anything in between.
fn disparity_range() -> impl Strategy<Value = (i32, i32)> {
    prop_oneof![
        (-6i32..20, 0i32..40).prop_map(|(lo, span)| (lo, lo + span)),
        Just((50, 300)),
        (30i32..70, 200i32..330).prop_map(|(lo, hi)| (lo, hi)),
        Just((0, 1023)),
        (-40i32..200, 0i32..1024).prop_map(|(lo, span)| (lo, lo + span)),
    ]
}

/// Image widths from tiny to 2000 px, odd sizes included.
fn width() -> impl Strategy<Value = u32> {
    prop_oneof![8u32..96, 96u32..700, 700u32..=2000]
}

proptest! {
    #![proptest_config(config(40))]

    /// Candidates, maximum and the final corner list; tall narrow images split into bands of
    /// rows under the small limits.
    #[test]
    fn shi_tomasi_cpu_equals_gpu(
        (w, h) in prop_oneof![(1u32..3, 1u32..3), (3u32..72, 3u32..56), (72u32..=2000, 3u32..56), (3u32..40, 40u32..300)],
        seed in any::<u64>(), kind in 0u8..4,
        block in prop_oneof![1u32..8, 8u32..=31], quality in 0.001f64..0.6,
        min_distance in 0.0f64..9.0, max_corners in 0usize..60,
        use_mask in any::<bool>(), use_roi in any::<bool>(),
    ) {
        let img = gen::image(w, h, seed, kind);
        let mask = use_mask.then(|| gen::mask(w, h, seed, 60));
        let mut rng = Rng(seed);
        let roi = use_roi.then(|| {
            let (x, y) = (rng.range(0, w as i64) as u32, rng.range(0, h as i64) as u32);
            Roi { x, y, width: rng.range(1, (w - x) as i64 + 1) as u32, height: rng.range(1, (h - y) as i64 + 1) as u32 }
        });
        let params = CornerParams { max_corners, quality, min_distance, block_size: block, roi };
        let kp = params.kernel_params(w, h, use_mask).unwrap();
        let mask_bytes = mask.as_ref().map(|m| m.data());
        let (_, candidates) = conform(|e| e.shi_tomasi(&kp, img.data(), mask_bytes).map(|(max, c)| (max, sorted(c.to_vec()))))?.unwrap();
        let list = conform(|e| corners::detect(e, &img, mask.as_ref(), &params))?.unwrap();
        prop_assert!(list.len() <= candidates.len());
    }

    /// White box: the GPU's intermediate buffers (gradient products, window sums, scores) equal
    /// the CPU passes', whole, and the bands of a split image reassemble the same score map.
    #[test]
    fn shi_tomasi_intermediate_buffers_equal_the_cpu_passes(
        w in 1u32..40, h in 1u32..300, seed in any::<u64>(), kind in 0u8..4,
        block in prop_oneof![1u32..8, 8u32..=31], quality in 0.001f64..0.6, use_mask in any::<bool>(),
    ) {
        let Some(ctx) = common::gpu() else { return Ok(()); };
        let img = gen::image(w, h, seed, kind);
        let mask = use_mask.then(|| gen::mask(w, h, seed, 60));
        let params = CornerParams { max_corners: 0, quality, min_distance: 0.0, block_size: block, roi: None };
        let kp = params.kernel_params(w, h, use_mask).unwrap();
        let mask_bytes = mask.as_ref().map(|m| m.data());
        // The CPU passes on the whole image as one band.
        let st::ScoreMap { cov, vsum, scores, .. } = st::score_map(&kp, img.data(), mask_bytes.unwrap_or(&[])).unwrap();
        thread_local! {
            static KERNELS: RefCell<Option<(GpuShiTomasi, GpuShiTomasi)>> = const { RefCell::new(None) };
        }
        KERNELS.with(|k| -> Result<(), TestCaseError> {
            let mut k = k.borrow_mut();
            let (whole, small) = k.get_or_insert_with(|| (
                GpuShiTomasi::new(&ctx).unwrap(),
                GpuShiTomasi::new(&ctx.with_limits(SMALL)).unwrap(),
            ));
            // Block sizes up to 9 run tiled by default: the same scores, candidates and
            // maximum as the three passes, and no intermediate buffers to read.
            whole.set_tiled(true);
            let tiled = whole.candidates(&kp, img.data(), mask_bytes).unwrap();
            prop_assert_eq!(&whole.read_scores().unwrap(), &scores);
            prop_assert_eq!(whole.read_gradients().is_err(), block <= st::TILED_MAX_BLOCK);
            whole.set_tiled(false);
            let passes = whole.candidates(&kp, img.data(), mask_bytes).unwrap();
            prop_assert_eq!(tiled.0, passes.0);
            prop_assert_eq!(sorted(tiled.1), sorted(passes.1));
            prop_assert_eq!(whole.bands().len(), 1);
            prop_assert_eq!(&whole.read_gradients().unwrap(), &cov);
            prop_assert_eq!(&whole.read_window_sums().unwrap(), &vsum);
            prop_assert_eq!(&whole.read_scores().unwrap(), &scores);
            small.candidates(&kp, img.data(), mask_bytes).unwrap();
            // 48 KiB bindings hold at most 3072 / w rows of gradients.
            prop_assert!(small.bands().len() as u32 >= h / (3072 / w).max(1), "{:?}", small.bands());
            prop_assert_eq!(&small.read_scores().unwrap(), &scores);
            Ok(())
        })?;
    }

    #[test]
    fn epipolar_ssd_cpu_equals_gpu(
        w in width(), h in 1u32..40, seed in any::<u64>(), half in 0u32..=7,
        (min_d, max_d) in disparity_range(), max_ssd in prop_oneof![Just(u32::MAX - 1), 0u32..200_000, 0u32..3_000_000],
        uniqueness in 0u32..=100, lr in prop_oneof![3 => Just(true), 1 => Just(false)], lr_tolerance in 0u32..3,
        npts in 0usize..120, noise in 0i64..20,
    ) {
        let max_shift = if w > 300 { 320 } else { 24 };
        let (left, right) = gen::pair(w, h, seed, max_shift, noise);
        let mut rng = Rng(seed ^ 0xabc);
        // Points anywhere, including where the template leaves the image.
        let points: Vec<SsdPoint> = (0..npts)
            .map(|_| SsdPoint { x: rng.range(0, w as i64) as u32, y: rng.range(0, h as i64) as u32 })
            .collect();
        let kp = SsdParams {
            width: w, height: h, half, num_points: npts as u32, min_disparity: min_d,
            max_disparity: max_d, max_ssd, uniqueness, lr_check: u32::from(lr), lr_tolerance, _pad: [0; 2],
        };
        let cpu = conform(|e| e.epipolar_ssd(&kp, &left, &right, &points).map(<[_]>::to_vec))?;
        prop_assert_eq!(cpu.map(|m| m.len()), Ok(npts));
    }

    #[test]
    fn rectify_cpu_equals_gpu(
        sw in prop_oneof![1u32..60, 60u32..=2000], sh in 1u32..40, dw in prop_oneof![1u32..60, 60u32..=2000], dh in 1u32..40,
        seed in any::<u64>(), kind in 0u8..4,
    ) {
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
        let cpu = conform(|e| e.remap(&p, &map)?.apply(&src))?;
        prop_assert!(cpu.is_ok());
    }
}

proptest! {
    #![proptest_config(config(32))]

    #[test]
    fn voxelize_cpu_equals_gpu(n in prop_oneof![0usize..3, 0usize..4000], seed in any::<u64>(), leaf in 0.004f64..0.05, spread in 0.01f64..12.0, dup in 0u64..4) {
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
        // Refusals (a cloud too wide for the key) must be the same error on both backends.
        if let Ok(voxels) = conform(|e| e.voxelize(&pts, leaf))? {
            prop_assert_eq!(voxels.iter().map(|v| v.count as usize).sum::<usize>(), n);
        }
    }

    #[test]
    fn tcvf_cpu_equals_gpu(k in prop_oneof![1usize..5, 5usize..=32], n in 0usize..600, seed in any::<u64>(), extent in 2i32..40) {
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
        let cpu = conform(|e| e.tcvf(&refs))?.unwrap();
        // And the definition: in every cloud.
        for key in &cpu {
            prop_assert!(clouds.iter().all(|c| c.binary_search(key).is_ok()));
        }
        let expected = clouds[0].iter().filter(|key| clouds.iter().all(|c| c.binary_search(key).is_ok())).count();
        prop_assert_eq!(cpu.len(), expected);
    }
}

proptest! {
    #![proptest_config(config(24))]

    /// Correspondences are decided by transformed `f32` coordinates, which a GPU that fuses
    /// multiply-adds may round differently. The property: every source point gets the same map
    /// index on both backends, or else both answers are near-ties — their distances from the
    /// CPU-transformed point differ by at most `NEAR_TIE` relative to the search radius², or one
    /// of them sits within that margin of the radius. On lavapipe the count of such cases is 0.
    ///
    /// The budget of steps per dispatch varies from 1 (every search resumes over hundreds of
    /// dispatches) to the default; the small limits fold the dispatch into two dimensions.
    #[test]
    fn icp_nn_cpu_equals_gpu_up_to_near_ties(
        n in prop_oneof![0usize..3, 1usize..1500], m in prop_oneof![0usize..3, 0usize..1500], seed in any::<u64>(),
        deg in 0.0f64..30.0, max in 0.01f32..0.3,
        budget in prop_oneof![1u32..8, 8u32..200, Just(aerograsp::fallback::icp_nn::DEFAULT_BUDGET)],
    ) {
        const NEAR_TIE: f64 = 1e-5;
        let mut rng = Rng(seed);
        let mut u = || (rng.next() >> 40) as f32 / (1u64 << 24) as f32;
        let map: Vec<[f32; 3]> = (0..m).map(|_| [u(), u() * 0.7, u() * 0.3]).collect();
        // Some source points duplicate map points exactly (exact ties between duplicates).
        let source: Vec<[f32; 3]> = (0..n).map(|i| if i % 5 == 0 && m > 0 { map[i % m] } else { [u() * 1.2 - 0.1, u() * 0.8, u() * 0.4] }).collect();
        let t = common::rigid([1.0, 2.0, 0.5], deg, [0.01, -0.02, 0.005]);
        let grid = aerograsp::fallback::icp_nn::MapGrid::new(&map, max).unwrap();
        let kp = grid.params(aerograsp::geometry::rigid::rows_f32(&t), source.len(), max);
        // At most about 300 rounds of dispatches: a search takes up to one step per cell of its
        // shells and per map point.
        let shells = u64::from(2 * kp.max_shell + 1);
        let steps = shells * shells * shells + m as u64;
        let kp = aerograsp::fallback::icp_nn::IcpNnParams { budget: budget.max(steps.div_ceil(300) as u32), ..kp };
        let search = |e: &mut Engine| -> aerograsp::Result<Vec<(u32, f32)>> {
            let mut out = Vec::new();
            e.icp_nn(&grid, &source)?.correspondences(&kp, &mut out)?;
            Ok(out)
        };
        // The answer does not depend on the budget.
        let unbounded = aerograsp::fallback::icp_nn::IcpNnParams { budget: u32::MAX, ..kp };
        let mut cpu = Vec::new();
        aerograsp::fallback::icp_nn::icp_nn(&unbounded, &grid, &source, &mut cpu);
        let r2 = f64::from(max) * f64::from(max);
        with_engines(|e| -> Result<(), TestCaseError> {
            prop_assert_eq!(&search(&mut e.cpu).unwrap(), &cpu);
            for (name, g) in &mut e.gpus {
                let gpu = match search(g) {
                    Err(Error::GpuLimit { .. }) if *name != "gpu" => continue,
                    other => other.unwrap(),
                };
                prop_assert_eq!(gpu.len(), cpu.len());
                let mut near_ties = 0;
                for (i, (a, b)) in cpu.iter().zip(&gpu).enumerate() {
                    if a == b {
                        continue;
                    }
                    let s = aerograsp::fallback::icp_nn::transform_point(&kp.transform, source[i]);
                    let d = |j: u32| if j == u32::MAX { r2 } else { f64::from(aerograsp::fallback::icp_nn::dist2(s, map[j as usize])) };
                    let (da, db) = (d(a.0), d(b.0));
                    prop_assert!((da - db).abs() <= NEAR_TIE * r2 || (da - r2).abs() <= NEAR_TIE * r2 || (db - r2).abs() <= NEAR_TIE * r2,
                        "{name}, point {i}: cpu {a:?} gpu {b:?}");
                    near_ties += 1;
                }
                if near_ties > 0 {
                    eprintln!("icp_nn ({name}): {near_ties} near-ties of {n} points");
                }
                // lavapipe does not fuse: there the outputs are identical.
                if g.is_software_gpu() {
                    prop_assert_eq!(near_ties, 0);
                }
            }
            Ok(())
        })?;
    }
}

proptest! {
    #![proptest_config(config(40))]

    /// `icp_fit` (the search, the median select and the fixed-point sums) over the accepted
    /// space: empty and one-point clouds, thousands of points, the correspondence distance at
    /// its limits 1e-18 and 1e18 (the clouds scaled with it), the median rejection off, at 1 and
    /// in between, every share of map points on the plane, and a far map point that matches
    /// nothing. On a software adapter the sums
    /// and the median state are bit for bit the CPU's; on a GPU that fuses multiply-adds a
    /// near-tie correspondence may differ (see `icp_nn` above), so there the counts must agree
    /// within the points and the sums within a part in 1e4 of their largest value.
    #[test]
    fn icp_fit_cpu_equals_gpu(
        n in prop_oneof![0usize..3, 1usize..3000], m in prop_oneof![0usize..3, 1usize..3000],
        seed in any::<u64>(), deg in 0.0f64..30.0,
        scale in prop_oneof![Just(1e-17f64), 1e-3f64..1e3, Just(1e19)],
        median in prop_oneof![Just(None), Just(Some(1.0)), (0.5f64..4.0).prop_map(Some)],
        plane_every in 0usize..4, far in any::<bool>(),
    ) {
        use aerograsp::fallback::icp_fit::{sum, IcpFitParams};
        use aerograsp::fallback::icp_nn::MapGrid;
        let mut rng = Rng(seed);
        let mut u = || (rng.next() >> 40) as f32 / (1u64 << 24) as f32;
        let sc = scale as f32;
        let mut map: Vec<[f32; 3]> = (0..m).map(|_| [u() * sc, u() * 0.7 * sc, u() * 0.3 * sc]).collect();
        // A map point far from everything, matched by nothing (the frame must ignore it).
        if far {
            map.push([2500.0 * sc; 3]);
        }
        let m = map.len();
        // Some source points duplicate map points exactly; the rest are spread beyond the map.
        let source: Vec<[f32; 3]> = (0..n)
            .map(|i| if i % 5 == 0 && m > 0 { map[i % m] } else { [(u() * 1.2 - 0.1) * sc, u() * 0.8 * sc, u() * 0.4 * sc] })
            .collect();
        // plane_every 0: no point on the plane; k: every k-th.
        let on_plane: Vec<u32> = (0..m).map(|j| u32::from(plane_every > 0 && j % plane_every == 0)).collect();
        let max = (0.1 * scale) as f32;
        let t = common::rigid([1.0, 2.0, 0.5], deg, [0.01 * scale, -0.02 * scale, 0.005 * scale]);
        let rows = aerograsp::geometry::rigid::rows_f32(&t);
        let grid = MapGrid::new(&map, max).unwrap();
        let kp = grid.params(rows, n, max);
        let fp = IcpFitParams::new(rows, n, median);
        let run = |e: &mut Engine| e.icp_fit(&grid, &source, &map, &on_plane)?.fit(&kp, &fp);
        let cpu = with_engines(|e| run(&mut e.cpu)).unwrap();
        let (sums, state) = cpu;
        // The CPU's own account: the found count is the matches', the kept are at most that.
        prop_assert!(sums.sums[sum::KEPT] <= sums.sums[sum::FOUND] && sums.sums[sum::FOUND] <= n as i64);
        prop_assert_eq!(i64::from(state.found), if median.is_some() { sums.sums[sum::FOUND] } else { 0 });
        if median.is_none() {
            prop_assert_eq!(sums.sums[sum::KEPT], sums.sums[sum::FOUND]);
        }
        // Dense clouds that overlap: the property compares real sums, not zeros.
        if m >= 1000 && n >= 100 {
            prop_assert!(sums.sums[sum::KEPT] > 0 && sums.sums[sum::AA] > 0);
        }
        with_engines(|e| -> Result<(), TestCaseError> {
            for (name, g) in &mut e.gpus {
                let software = g.is_software_gpu();
                let gpu = match run(g) {
                    Err(Error::GpuLimit { .. }) if *name != "gpu" => continue,
                    other => other.unwrap(),
                };
                if software {
                    prop_assert_eq!(&gpu, &cpu, "{}", name);
                } else {
                    let big = cpu.0.sums.iter().map(|v| v.unsigned_abs()).max().unwrap_or(0) as f64;
                    for (k, (a, b)) in cpu.0.sums.iter().zip(&gpu.0.sums).enumerate() {
                        prop_assert!(((a - b) as f64).abs() <= 1e-4 * big + 1.0, "{name}: sum {k}: {a} {b}");
                    }
                }
            }
            Ok(())
        })?;
    }
}

/// `icp_fit` on 100,000 points (several workgroups' partial sums, many chunks on the small
/// limits): the GPU's sums are the CPU's, with and without the median rejection.
#[test]
fn icp_fit_on_a_large_cloud_cpu_equals_gpu() {
    use aerograsp::fallback::icp_fit::IcpFitParams;
    use aerograsp::fallback::icp_nn::MapGrid;
    let mut rng = Rng(5);
    let mut u = || (rng.next() >> 40) as f32 / (1u64 << 24) as f32;
    let map: Vec<[f32; 3]> = (0..100_000).map(|_| [u() * 4.0, u() * 3.0, u()]).collect();
    let source: Vec<[f32; 3]> = map
        .iter()
        .map(|p| p.map(|v| v + (u() - 0.5) * 0.02))
        .collect();
    let on_plane: Vec<u32> = (0..map.len()).map(|j| u32::from(j % 3 == 0)).collect();
    let max = 0.1f32;
    let rows = aerograsp::geometry::rigid::rows_f32(&common::rigid(
        [0.0, 0.0, 1.0],
        0.5,
        [0.01, 0.0, 0.0],
    ));
    let grid = MapGrid::new(&map, max).unwrap();
    for median in [None, Some(2.0)] {
        let kp = grid.params(rows, source.len(), max);
        let fp = IcpFitParams::new(rows, source.len(), median);
        let results = with_engines(|e| {
            let mut all = vec![(
                "cpu",
                true,
                e.cpu
                    .icp_fit(&grid, &source, &map, &on_plane)
                    .and_then(|mut f| f.fit(&kp, &fp)),
            )];
            for (name, g) in &mut e.gpus {
                let software = g.is_software_gpu();
                let r = g
                    .icp_fit(&grid, &source, &map, &on_plane)
                    .and_then(|mut f| f.fit(&kp, &fp));
                if *name == "gpu" || !matches!(r, Err(Error::GpuLimit { .. })) {
                    all.push((*name, software, r));
                }
            }
            all
        });
        let cpu = results[0].2.as_ref().unwrap();
        assert!(cpu.0.sums[aerograsp::fallback::icp_fit::sum::KEPT] > 90_000);
        for (name, software, r) in &results[1..] {
            let gpu = r.as_ref().unwrap();
            if *software {
                assert_eq!(gpu, cpu, "{name}, median {median:?}");
            } else {
                // Near-tie correspondences (fused multiply-adds): within a part in 1e4.
                let big = cpu
                    .0
                    .sums
                    .iter()
                    .map(|v| v.unsigned_abs())
                    .max()
                    .unwrap_or(0) as f64;
                for (a, b) in cpu.0.sums.iter().zip(&gpu.0.sums) {
                    assert!(
                        ((a - b) as f64).abs() <= 1e-4 * big + 1.0,
                        "{name}: {a} {b}"
                    );
                }
            }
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
            let a = corners::detect(&mut cpu, &img, None, &p).unwrap();
            let b = corners::detect(&mut gpu, &img, None, &p).unwrap();
            assert_eq!(a, b, "{name}");
        }
    }
    let left = common::gray("motorcycle/im0.png");
    let right = common::gray("motorcycle/im1.png");
    let calib =
        aerograsp::formats::middlebury::read_middlebury(&common::data("motorcycle/calib.txt"))
            .unwrap();
    let corners = corners::detect(&mut cpu, &left, None, &CornerParams::default()).unwrap();
    let mp = aerograsp::stages::stereo::MatchParams {
        min_disparity: 0,
        max_disparity: 70,
        ..Default::default()
    };
    let a = stereo::match_corners(&mut cpu, &left, &right, &corners, &mp, &calib).unwrap();
    let b = stereo::match_corners(&mut gpu, &left, &right, &corners, &mp, &calib).unwrap();
    assert!(a.len() > 500);
    assert_eq!(a, b);

    // Rectification of a raw pair with the EuRoC calibration's tables.
    let cal = aerograsp::formats::kalibr::read_kalibr_pair(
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
    let a = Rectifier::new(&cpu, &rect)
        .unwrap()
        .rectify_pair(&rl, &rr)
        .unwrap();
    let b = Rectifier::new(&gpu, &rect)
        .unwrap()
        .rectify_pair(&rl, &rr)
        .unwrap();
    assert_eq!(a, b);
}

/// The voxel key's extent edges on both backends: the largest accepted cloud keeps its far
/// corner voxel (whose packed key is one below the table's empty marker), one voxel more on any
/// axis is the same refusal.
#[test]
fn voxelize_extent_edges_cpu_equals_gpu() {
    let edges: [[f32; 3]; 5] = [
        [2047.5, 2047.5, 1022.5],
        [2048.5, 0.5, 0.5],
        [0.5, 2048.5, 0.5],
        [0.5, 0.5, 1023.5],
        [2047.5, 2047.5, 1023.5],
    ];
    for (i, far) in edges.iter().enumerate() {
        let pts = [[0.5f32; 3], *far];
        let cpu = conform(|e| e.voxelize(&pts, 1.0)).unwrap();
        match cpu {
            Ok(v) => {
                assert_eq!(i, 0, "{far:?} accepted");
                assert_eq!(v.len(), 2);
            }
            Err(e) => {
                assert!(i > 0, "{far:?}: {e}");
                assert!(e.contains("2048 x 2048 x 1023"), "{e}");
            }
        }
    }
}

/// The whole ICP through the public [`Engine`] on both backends, on the real bunny, in every
/// mode with the median rejection off and on: on a software adapter (no fused multiply-add) the
/// results are identical; on any GPU they agree within 1e-6 (near-tie correspondences can only
/// move the fit by rounding-level amounts).
#[test]
fn icp_engine_cpu_equals_gpu_on_real_cloud() {
    use aerograsp::stages::icp::IcpMode;
    let Some(ctx) = common::gpu() else { return };
    let map = common::ply_xyz("clouds/bunny.ply");
    let truth = common::rigid([1.0, 2.0, 3.0], 10.0, [0.02, -0.01, 0.015]);
    let source = common::apply(&truth.try_inverse().unwrap(), &map);
    let low = map
        .iter()
        .map(|p| f64::from(p[1]))
        .fold(f64::INFINITY, f64::min);
    let plane = IcpMode::TranslationOnPlane {
        normal: [0.0, 1.0, 0.0],
        offset: -low,
        band: 0.01,
    };
    let (mut cpu, mut gpu) = (
        Engine::new(Backend::Cpu).unwrap(),
        Engine::new(Backend::Gpu).unwrap(),
    );
    for mode in [IcpMode::Rigid, IcpMode::TranslationOnly, plane] {
        for median_factor in [None, Some(1.5)] {
            let params = aerograsp::stages::icp::IcpParams {
                max_correspondence: 0.05,
                iterations: 50,
                epsilon: 1e-14,
                rotation_epsilon: 1e-5,
                mode,
                median_factor,
                ..Default::default()
            };
            let init = nalgebra::Matrix4::identity();
            let a = icp::align(&mut cpu, &source, &map, &init, &params).unwrap();
            let b = icp::align(&mut gpu, &source, &map, &init, &params).unwrap();
            if ctx.is_software() {
                assert_eq!(a, b, "{mode:?} {median_factor:?}");
            } else {
                assert!((a.transform - b.transform).abs().max() < 1e-6);
            }
            assert!(a.iterations > 1 && a.correspondences > 0, "{mode:?}: {a:?}");
            if mode == IcpMode::Rigid {
                assert!(a.converged);
            }
        }
    }
}

/// Results larger than what comes back with a kernel's count (its first guess, then twice the
/// last count) are read back whole: a small call, then one with far more voxels and corner
/// candidates, then the small one again, each equal to the CPU's.
#[test]
fn results_beyond_the_first_readback_come_back_whole() {
    let Some(_) = common::gpu() else { return };
    // Voxels: 10 -> 20,000 (past the first guess of 4096 and twice 10) -> 10.
    let cloud = |n: usize| -> Vec<[f32; 3]> {
        (0..n)
            .map(|i| [(i % 200) as f32 + 0.5, (i / 200) as f32 + 0.5, 0.5])
            .collect()
    };
    for n in [10, 20_000, 10, 20_000] {
        let pts = cloud(n);
        let v = conform(|e| e.voxelize(&pts, 1.0)).unwrap().unwrap();
        assert_eq!(v.len(), n);
    }
    // Corner candidates: a flat image has none, noise has tens of thousands of local maxima.
    let mut rng = aerograsp::fallback::rng::SplitMix64(7);
    let noise = aerograsp::fallback::GrayImage::new(
        640,
        480,
        (0..640 * 480).map(|_| rng.below(256) as u8).collect(),
    )
    .unwrap();
    let flat = aerograsp::fallback::GrayImage::new(640, 480, vec![128; 640 * 480]).unwrap();
    let p = CornerParams {
        max_corners: 0,
        quality: 1e-6,
        min_distance: 0.0,
        ..Default::default()
    };
    let mut counts = Vec::new();
    for img in [&flat, &noise, &flat, &noise] {
        let c = conform(|e| corners::detect(e, img, None, &p))
            .unwrap()
            .unwrap();
        counts.push(c.len());
    }
    assert!(counts[0] == 0 && counts[1] > 10_000, "{counts:?}");
    assert_eq!(counts[1], counts[3]);
}
