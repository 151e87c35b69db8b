//! Which backend an `Engine` runs on, as the README describes `--backend` and
//! `AEROGRASP_BACKEND`.

mod common;

use aerograsp::{Backend, Engine};

#[test]
fn cpu_is_always_the_cpu() {
    let e = Engine::new(Backend::Cpu).unwrap();
    assert!(!e.is_gpu() && !e.is_software_gpu());
    assert_eq!(e.description(), "cpu");
    assert!(e.self_test_time().is_none() && e.warning().is_none());
}

/// `auto` takes a hardware GPU when there is one and never a software adapter such as lavapipe,
/// which is slower than the CPU port.
#[cfg(feature = "gpu")]
#[test]
fn auto_takes_hardware_only() {
    let hardware = aerograsp::compute::gpu::GpuContext::new(true).is_ok();
    let e = Engine::new(Backend::Auto).unwrap();
    assert_eq!(e.is_gpu(), hardware, "{}", e.description());
    assert!(!e.is_software_gpu(), "auto took {}", e.description());
    // Where the only adapter is a software one (CI), `gpu` takes it.
    if let (false, Some(ctx)) = (hardware, common::gpu()) {
        assert!(ctx.is_software());
        let g = Engine::new(Backend::Gpu).unwrap();
        assert!(g.is_gpu() && g.is_software_gpu());
        assert!(g.self_test_time().is_some());
    }
}

#[cfg(not(feature = "gpu"))]
#[test]
fn gpu_without_the_feature_is_an_error_that_says_so() {
    let err = Engine::new(Backend::Gpu).unwrap_err().to_string();
    assert!(err.contains("without the `gpu` feature"), "{err}");
    assert!(!Engine::new(Backend::Auto).unwrap().is_gpu());
}

#[test]
fn backend_names_parse_and_print() {
    for (text, b) in [
        ("auto", Backend::Auto),
        ("CPU", Backend::Cpu),
        (" gpu ", Backend::Gpu),
    ] {
        let parsed: Backend = text.parse().unwrap();
        assert_eq!(parsed, b);
        assert_eq!(parsed.to_string(), text.trim().to_lowercase());
    }
    let err = "vulkan".parse::<Backend>().unwrap_err().to_string();
    assert!(
        err.contains("'vulkan' is not one of auto, cpu, gpu"),
        "{err}"
    );
}

/// A lost GPU (simulated through the engine, as wgpu's device-lost callback marks it) fails
/// every later kernel call with a typed error that says so, never a wrong answer; the CPU has
/// nothing to lose.
#[test]
fn a_lost_gpu_fails_every_call_with_a_typed_error() {
    let img = common::gray("corners/gravel.png");
    let params = aerograsp::stages::corners::CornerParams::default();
    let mut cpu = Engine::new(Backend::Cpu).unwrap();
    assert!(!cpu.simulate_device_loss());
    assert!(aerograsp::stages::corners::detect(&mut cpu, &img, None, &params).is_ok());
    #[cfg(feature = "gpu")]
    if common::gpu().is_some() {
        let mut g = Engine::new(Backend::Gpu).unwrap();
        let before = aerograsp::stages::corners::detect(&mut g, &img, None, &params).unwrap();
        assert!(!before.is_empty());
        assert!(g.simulate_device_loss());
        for _ in 0..2 {
            match aerograsp::stages::corners::detect(&mut g, &img, None, &params) {
                Err(aerograsp::Error::Gpu(m)) => assert_eq!(m, "device lost (simulated)"),
                other => panic!("{other:?}"),
            }
        }
        match g.voxelize(&[[0.0, 0.0, 0.0]], 0.01) {
            Err(aerograsp::Error::Gpu(m)) => assert!(m.contains("device lost"), "{m}"),
            other => panic!("{other:?}"),
        }
    }
}

/// An engine error inside `LocalMap::integrate` (a GPU lost between frames, here) changes
/// nothing: integrating the same clouds on the CPU afterwards gives the map of a CPU run that
/// never saw the failed call.
#[test]
fn a_failed_integrate_leaves_the_map_as_it_was() {
    use aerograsp::stages::local_map::LocalMap;
    let cloud = |shift: f32| -> Vec<[f32; 3]> {
        (0..400)
            .map(|i| [(i % 20) as f32 * 0.01 + shift, (i / 20) as f32 * 0.01, 0.5])
            .collect()
    };
    let mut cpu = Engine::new(Backend::Cpu).unwrap();
    let mut want = LocalMap::new(0.01, 2).unwrap();
    for k in 0..4 {
        want.integrate(&mut cpu, &cloud(0.001 * k as f32)).unwrap();
    }
    #[cfg(feature = "gpu")]
    if common::gpu().is_some() {
        let mut g = Engine::new(Backend::Gpu).unwrap();
        let mut map = LocalMap::new(0.01, 2).unwrap();
        for k in 0..2 {
            map.integrate(&mut g, &cloud(0.001 * k as f32)).unwrap();
        }
        let (len, points) = (map.len(), map.points());
        g.simulate_device_loss();
        assert!(matches!(
            map.integrate(&mut g, &cloud(0.002)),
            Err(aerograsp::Error::Gpu(_))
        ));
        assert_eq!((map.len(), map.points()), (len, points));
        for k in 2..4 {
            map.integrate(&mut cpu, &cloud(0.001 * k as f32)).unwrap();
        }
        assert_eq!(map.points(), want.points());
    }
}

/// The CPU's matching split over threads gives the same results as on one, for the Middlebury
/// pair's corners at the CLI's default range and at a range near the limit; the thread count
/// is checked.
#[test]
fn threads_do_not_change_the_matches() {
    use aerograsp::stages::corners::{self, CornerParams};
    use aerograsp::stages::stereo::{points_of, MatchParams};
    let left = common::gray("corners/motorcycle_left.png");
    let right = common::gray("corners/motorcycle_right.png");
    let mut one = Engine::new(Backend::Cpu).unwrap();
    assert_eq!(one.threads(), 1);
    let found = corners::detect(&mut one, &left, None, &CornerParams::default()).unwrap();
    let points = points_of(&found);
    assert!(points.len() > 1000, "{}", points.len());
    for (lo, hi) in [(50, 300), (-200, 800)] {
        let kp = MatchParams {
            min_disparity: lo,
            max_disparity: hi,
            ..MatchParams::default()
        }
        .kernel_params(left.width(), left.height(), points.len())
        .unwrap();
        let reference = one
            .epipolar_ssd(&kp, &left, &right, &points)
            .unwrap()
            .to_vec();
        assert!(reference.iter().filter(|m| m.status == 0).count() > 100);
        for n in [2, 3, 7, 64, aerograsp::compute::engine::MAX_THREADS] {
            let mut e = Engine::new(Backend::Cpu).unwrap();
            e.set_threads(n).unwrap();
            assert_eq!(e.threads(), n);
            let got = e.epipolar_ssd(&kp, &left, &right, &points).unwrap();
            assert!(got == reference.as_slice(), "{n} threads, {lo}..={hi}");
            // Few points stay on one thread; a wrong count is still the kernel's error.
            let few = e.epipolar_ssd(
                &aerograsp::fallback::epipolar_ssd::SsdParams {
                    num_points: 5,
                    ..kp
                },
                &left,
                &right,
                &points[..5],
            );
            assert!(few.unwrap() == &reference[..5]);
            let bad = e.epipolar_ssd(&kp, &left, &right, &points[..points.len() - 1]);
            assert!(bad.is_err());
        }
    }
    let mut e = Engine::new(Backend::Cpu).unwrap();
    for bad in [0, aerograsp::compute::engine::MAX_THREADS + 1] {
        let err = e.set_threads(bad).unwrap_err().to_string();
        assert!(
            err.contains("threads") && err.contains(&bad.to_string()),
            "{err}"
        );
    }
    assert_eq!(e.threads(), 1);
}
