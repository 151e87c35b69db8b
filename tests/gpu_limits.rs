//! Every size the API accepts runs on the GPU with the CPU's answer, and every size beyond the
//! documented limits is the same typed error on both backends: at the limits themselves, not
//! only on small cases.
#![cfg(feature = "gpu")]

mod common;

use aerograsp::compute::gpu::epipolar_ssd::GpuEpipolarSsd;
use aerograsp::compute::gpu::shi_tomasi::GpuShiTomasi;
use aerograsp::compute::gpu::voxelize::GpuVoxelize;
use aerograsp::compute::gpu::GpuLimits;
use aerograsp::fallback::epipolar_ssd::{self as ssd, SsdParams, SsdPoint};
use aerograsp::fallback::icp_nn::MAX_POINTS as ICP_MAX_POINTS;
use aerograsp::fallback::voxelize::MAX_POINTS;
use aerograsp::stages::corners::{self, CornerParams};
use aerograsp::stages::icp;
use aerograsp::{Backend, Engine, Error};
use common::gen::{self, Rng};

/// A cloud of `n` points spread over 2 x 2 x 1 m, many sharing voxels.
fn cloud(n: usize, seed: u64) -> Vec<[f32; 3]> {
    let mut rng = Rng(seed);
    let mut u = || (rng.next() >> 40) as f32 / (1u64 << 24) as f32;
    (0..n).map(|_| [2.0 * u(), 2.0 * u(), u()]).collect()
}

#[test]
fn voxelize_at_the_point_limit_equals_the_cpu_and_beyond_is_refused_by_both() {
    let Some(ctx) = common::gpu() else { return };
    let pts = cloud(MAX_POINTS as usize, 1);
    let cpu = aerograsp::fallback::voxelize::voxelize(&pts, 0.004).unwrap();
    let gpu = GpuVoxelize::new(&ctx)
        .unwrap()
        .voxelize(&pts, 0.004)
        .unwrap();
    assert!(cpu.len() > 1_000_000, "{}", cpu.len());
    assert_eq!(gpu, cpu);

    let mut over = pts;
    over.push([0.0; 3]);
    let mut engines = [Backend::Cpu, Backend::Gpu].map(|b| Engine::new(b).unwrap());
    for e in &mut engines {
        let err = e.voxelize(&over, 0.004).unwrap_err().to_string();
        assert!(
            err.contains("4194305") && err.contains("0..=4194304"),
            "{err}"
        );
    }
}

#[test]
fn corners_of_a_4096_square_image_equal_the_cpu_and_larger_than_the_limit_is_refused() {
    let Some(_) = common::gpu() else { return };
    let img = gen::image(4096, 4096, 3, 0);
    let p = CornerParams {
        max_corners: 0,
        ..Default::default()
    };
    let mut cpu = Engine::new(Backend::Cpu).unwrap();
    let mut gpu = Engine::new(Backend::Gpu).unwrap();
    let a = corners::detect(&mut cpu, &img, None, &p).unwrap();
    let b = corners::detect(&mut gpu, &img, None, &p).unwrap();
    assert!(a.len() > 100_000, "{}", a.len());
    assert_eq!(a, b);

    // One row past 2^25 pixels, and one column past 16384.
    for (w, h) in [(8192, 4097), (16385, 2)] {
        let big = aerograsp::fallback::GrayImage::zeros(w, h);
        for e in [&mut cpu, &mut gpu] {
            let err = corners::detect(e, &big, None, &p).unwrap_err().to_string();
            assert!(
                err.contains("33554432") || err.contains("16384"),
                "{w}x{h}: {err}"
            );
        }
    }
}

#[test]
fn matcher_splits_more_points_than_one_dispatch_holds() {
    let Some(ctx) = common::gpu() else { return };
    let (w, h) = (1500u32, 60u32);
    let (left, right) = gen::pair(w, h, 5, 40, 3);
    let mut rng = Rng(9);
    // More points than the 65535 workgroups of one dispatch dimension.
    let points: Vec<SsdPoint> = (0..70_000)
        .map(|_| SsdPoint {
            x: rng.range(0, w as i64) as u32,
            y: rng.range(0, h as i64) as u32,
        })
        .collect();
    let kp = SsdParams {
        width: w,
        height: h,
        half: 0,
        num_points: points.len() as u32,
        min_disparity: 0,
        max_disparity: 3,
        max_ssd: u32::MAX - 1,
        uniqueness: 0,
        lr_check: 1,
        lr_tolerance: 0,
        _pad: [0; 2],
    };
    let mut cpu = Vec::new();
    ssd::epipolar_ssd(&kp, left.data(), right.data(), &points, &mut cpu).unwrap();
    let mut g = GpuEpipolarSsd::new(&ctx).unwrap();
    assert_eq!(g.match_raw(&left, &right, &points, &kp).unwrap(), &cpu[..]);
    assert!(cpu.iter().filter(|m| m.status == ssd::STATUS_OK).count() > 1000);

    // 1025 disparities are refused by both backends.
    let over = SsdParams {
        max_disparity: 1024,
        ..kp
    };
    let e_cpu = ssd::epipolar_ssd(&over, left.data(), right.data(), &points, &mut cpu)
        .unwrap_err()
        .to_string();
    let e_gpu = g
        .match_raw(&left, &right, &points, &over)
        .unwrap_err()
        .to_string();
    assert_eq!(e_cpu, e_gpu);
    assert!(
        e_cpu.contains("1025") && e_cpu.contains("1..=1024"),
        "{e_cpu}"
    );
}

#[test]
fn icp_on_empty_clouds_is_rejected_alike_and_too_many_points_are_refused() {
    let Some(_) = common::gpu() else { return };
    let params = aerograsp::stages::icp::IcpParams::default();
    let init = nalgebra::Matrix4::identity();
    let some = cloud(50, 2);
    let mut results = Vec::new();
    for b in [Backend::Cpu, Backend::Gpu] {
        let mut e = Engine::new(b).unwrap();
        for (src, map) in [
            (&[][..], &some[..]),
            (&some[..], &[][..]),
            (&[][..], &[][..]),
        ] {
            let r = icp::align(&mut e, src, map, &init, &params).unwrap();
            assert!(r.rejected.is_some(), "{b}: {r:?}");
            assert!(!r.converged);
            results.push(r);
        }
    }
    assert_eq!(results[..3], results[3..]);
    let over = vec![[0.0f32; 3]; ICP_MAX_POINTS + 1];
    for b in [Backend::Cpu, Backend::Gpu] {
        let mut e = Engine::new(b).unwrap();
        for (src, map) in [(&over[..], &some[..]), (&some[..], &over[..])] {
            let err = icp::align(&mut e, src, map, &init, &params)
                .unwrap_err()
                .to_string();
            assert!(err.contains("4194305"), "{err}");
        }
    }
}

#[test]
fn a_plan_beyond_the_limits_is_one_typed_line_naming_kernel_limit_and_size() {
    let Some(ctx) = common::gpu() else { return };
    let tiny = ctx.with_limits(GpuLimits {
        max_binding: 4096,
        max_buffer: 4096,
        max_groups: 65535,
    });
    let img = gen::image(300, 20, 1, 0);
    let p = CornerParams::default()
        .kernel_params(300, 20, false)
        .unwrap();
    let err = GpuShiTomasi::new(&tiny)
        .unwrap()
        .candidates(&p, img.data(), None)
        .unwrap_err();
    assert!(
        matches!(
            err,
            Error::GpuLimit {
                kernel: "shi_tomasi",
                ..
            }
        ),
        "{err:?}"
    );
    let msg = err.to_string();
    assert!(!msg.contains('\n'), "{msg}");
    for needle in [
        "shi_tomasi",
        "image",
        "max_storage_buffer_binding_size",
        "6000",
        "4096",
    ] {
        assert!(msg.contains(needle), "'{needle}' not in '{msg}'");
    }
}

fn refs(c: &[Vec<[i32; 3]>]) -> Vec<&[[i32; 3]]> {
    c.iter().map(Vec::as_slice).collect()
}

#[test]
fn tcvf_limits_are_the_same_on_both_backends() {
    let Some(_) = common::gpu() else { return };
    // A grid of 2^25 cells (fine alone) in a history of 33 clouds: too many clouds; in 32
    // clouds: 2^30 bits, exactly the limit, so one more cell is refused.
    let corner = |x: i32| vec![[0, 0, 0], [x, 1023, 1023]];
    let at_limit: Vec<Vec<[i32; 3]>> = (0..32).map(|_| corner(31)).collect();
    let over_bits: Vec<Vec<[i32; 3]>> = (0..32).map(|_| corner(32)).collect();
    let over_clouds: Vec<Vec<[i32; 3]>> = (0..33).map(|_| corner(1)).collect();
    for b in [Backend::Cpu, Backend::Gpu] {
        let mut e = Engine::new(b).unwrap();
        assert_eq!(
            e.tcvf(&refs(&at_limit)).unwrap(),
            vec![[0, 0, 0], [31, 1023, 1023]]
        );
        let err = e.tcvf(&refs(&over_bits)).unwrap_err().to_string();
        assert!(err.contains("2^30"), "{b}: {err}");
        let err = e.tcvf(&refs(&over_clouds)).unwrap_err().to_string();
        assert!(err.contains("1..=32"), "{b}: {err}");
    }
}
