//! The `Pipeline` API as a flight stack meets it: bad images and IMU samples are typed errors
//! (never a panic, never a silently wrong pose), a blurry pair only predicts, a pair whose
//! cameras are too far apart in time is skipped with its reason, and the pipeline keeps
//! working after an error.

mod common;

use aerograsp::fallback::GrayImage;
use aerograsp::formats::kalibr::read_kalibr_pair;
use aerograsp::pipeline::{Config, IcpOutcome, ImuSample, Pipeline};
use aerograsp::{Backend, Error};

fn pipeline_on(backend: Backend) -> Pipeline {
    let cal = read_kalibr_pair(
        &common::data("euroc/cam0_sensor.yaml"),
        &common::data("euroc/cam1_sensor.yaml"),
    )
    .unwrap();
    Pipeline::new(Config::default(), backend, &cal).unwrap()
}

fn pipeline() -> Pipeline {
    pipeline_on(Backend::Cpu)
}

fn imu(t_ns: i64, accel: [f64; 3]) -> ImuSample {
    ImuSample {
        t_ns,
        gyro: [0.0; 3],
        accel,
        orientation: Some([1.0, 0.0, 0.0, 0.0]),
    }
}

/// A textured 752x480 view (the EuRoC cameras' size).
fn view(shift: u32) -> GrayImage {
    let mut img = GrayImage::zeros(752, 480);
    let w = 752;
    for (i, p) in img.data_mut().iter_mut().enumerate() {
        let (x, y) = ((i % w) as u32 + shift, (i / w) as u32);
        *p = ((x / 7 * 31 + y / 5 * 17) % 251) as u8;
    }
    img
}

#[test]
fn bad_imu_samples_are_errors_and_the_filter_survives_them() {
    let mut p = pipeline();
    p.push_imu(imu(0, [0.0, 0.0, 9.81])).unwrap();
    for bad in [
        imu(1_000_000, [f64::NAN, 0.0, 9.81]),
        imu(1_000_000, [0.0, f64::INFINITY, 9.81]),
        imu(1_000_000, [1e300, 0.0, 9.81]),
        ImuSample {
            gyro: [1e9, 0.0, 0.0],
            ..imu(1_000_000, [0.0, 0.0, 9.81])
        },
        ImuSample {
            orientation: Some([0.0; 4]),
            gyro: [0.5, -0.2, 0.1],
            ..imu(1_000_000, [0.0, 0.0, 9.81])
        },
        ImuSample {
            orientation: Some([f64::NAN, 0.0, 0.0, 1.0]),
            ..imu(1_000_000, [0.0, 0.0, 9.81])
        },
    ] {
        let e = p.push_imu(bad).unwrap_err();
        assert!(matches!(e, Error::InvalidParameter { .. }), "{e}");
        assert!(e.to_string().contains("1000000 ns"), "{e}");
    }
    // A refused sample changes nothing: the same good samples give the same pose as in a
    // pipeline that never saw the bad ones.
    let mut clean = pipeline();
    clean.push_imu(imu(0, [0.0, 0.0, 9.81])).unwrap();
    for i in 1..=200 {
        p.push_imu(imu(i * 5_000_000, [0.1, 0.0, 9.81])).unwrap();
        clean
            .push_imu(imu(i * 5_000_000, [0.1, 0.0, 9.81]))
            .unwrap();
    }
    let a = p
        .push_stereo(&view(0), &view(0), 1_000_000_000, 1_000_000_000)
        .unwrap();
    let b = clean
        .push_stereo(&view(0), &view(0), 1_000_000_000, 1_000_000_000)
        .unwrap();
    assert_eq!(a.pose, b.pose);
    assert!(a.pose.position.iter().all(|v| v.is_finite()));
    // The next report lists the refused samples, in order, once.
    assert_eq!(a.faults.len(), 6, "{:?}", a.faults);
    assert!(
        a.faults
            .iter()
            .all(|f| f.starts_with("IMU sample refused: ") && f.contains("1000000 ns")),
        "{:?}",
        a.faults
    );
    assert!(a.faults[0].contains("non-finite"), "{}", a.faults[0]);
    assert!(b.faults.is_empty());
    let next = p
        .push_stereo(&view(0), &view(0), 1_100_000_000, 1_100_000_000)
        .unwrap();
    assert!(next.faults.is_empty(), "{:?}", next.faults);
    // A flood of refusals is listed within 16 lines, the last one counting the rest.
    for _ in 0..40 {
        assert!(p
            .push_imu(imu(2_000_000_000, [f64::NAN, 0.0, 0.0]))
            .is_err());
    }
    let flood = p
        .push_stereo(&view(0), &view(0), 1_200_000_000, 1_200_000_000)
        .unwrap();
    assert_eq!(flood.faults.len(), 16);
    assert_eq!(flood.faults[15], "and 25 more");
}

#[test]
fn images_of_the_wrong_size_are_errors_even_when_blurry() {
    let mut p = pipeline();
    let small = GrayImage::zeros(640, 480);
    for (l, r) in [(&small, &view(0)), (&view(0), &small), (&small, &small)] {
        let e = p.push_stereo(l, r, 0, 0).unwrap_err();
        assert!(matches!(e, Error::SizeMismatch { .. }), "{e}");
        assert!(e.to_string().contains("640x480"), "{e}");
    }
    // The pipeline goes on.
    assert!(p.push_stereo(&view(0), &view(3), 0, 0).is_ok());
}

/// A review found pairs before the first IMU sample integrating the filter from time 0 (a
/// trajectory 10^18 m long, with exit code 0): such a pair starts the clock, is skipped with
/// its reason, and the filter runs from there.
#[test]
fn pairs_before_the_first_imu_sample_are_skipped_and_start_the_clock() {
    let t0 = 1_600_000_000_000_000_000i64;
    let mut p = pipeline();
    for k in 0..2 {
        let t = t0 + k * 50_000_000;
        let r = p.push_stereo(&view(0), &view(3), t, t + 1_000_000).unwrap();
        match &r.icp {
            IcpOutcome::NotRun { reason } => assert!(reason.contains("no IMU sample"), "{reason}"),
            other => panic!("{other:?}"),
        }
        assert_eq!((r.corners, r.matches, r.cloud), (0, 0, 0));
        assert_eq!(r.pose.position, [0.0; 3]);
    }
    for k in 0..40 {
        p.push_imu(imu(t0 + 100_000_000 + k * 5_000_000, [0.0, 0.0, 9.81]))
            .unwrap();
    }
    let t = t0 + 300_000_000;
    let r = p.push_stereo(&view(0), &view(3), t, t).unwrap();
    assert!((r.t - 0.3).abs() < 1e-9, "{}", r.t);
    let moved = r.pose.position.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(moved < 0.05, "{:?}", r.pose.position);
    if let IcpOutcome::NotRun { reason } = &r.icp {
        assert!(!reason.contains("no IMU sample"), "{reason}");
    }
}

#[test]
fn a_pair_too_far_apart_in_time_is_skipped_with_its_reason() {
    let mut p = pipeline();
    p.push_imu(imu(0, [0.0, 0.0, 9.81])).unwrap();
    let max = Config::default().camera.max_stereo_offset_s;
    let offset = ((max + 0.01) * 1e9) as i64;
    let r = p.push_stereo(&view(0), &view(3), 0, offset).unwrap();
    match &r.icp {
        IcpOutcome::NotRun { reason } => assert!(reason.contains("stereo offset"), "{reason}"),
        other => panic!("{other:?}"),
    }
    assert_eq!((r.corners, r.matches, r.cloud), (0, 0, 0));
}

#[test]
fn out_of_order_samples_and_pairs_are_errors_that_change_nothing() {
    let mut p = pipeline();
    let mut clean = pipeline();
    for q in [&mut p, &mut clean] {
        q.push_imu(imu(0, [0.0, 0.0, 9.81])).unwrap();
        q.push_imu(imu(10_000_000, [0.2, 0.0, 9.81])).unwrap();
        // An equal time is taken (a second reading of the same instant).
        q.push_imu(imu(10_000_000, [0.2, 0.0, 9.81])).unwrap();
    }
    let e = p.push_imu(imu(5_000_000, [5.0, 5.0, 9.81])).unwrap_err();
    assert!(matches!(e, Error::InvalidParameter { .. }), "{e}");
    assert!(
        e.to_string().contains("5000000 ns") && e.to_string().contains("older"),
        "{e}"
    );
    let t = 50_000_000;
    let a = p.push_stereo(&view(0), &view(3), t, t).unwrap();
    let b = clean.push_stereo(&view(0), &view(3), t, t).unwrap();
    assert_eq!(a.pose, b.pose);
    // A pair at or before the previous one: refused, and the next pair comes out as in a
    // pipeline that never saw it.
    for old in [t, t - 1, 0] {
        let e = p.push_stereo(&view(0), &view(3), old, old).unwrap_err();
        assert!(e.to_string().contains("not after the previous pair"), "{e}");
    }
    // An IMU sample older than the last pair (late data) is still taken.
    for q in [&mut p, &mut clean] {
        q.push_imu(imu(40_000_000, [0.2, 0.0, 9.81])).unwrap();
        q.push_imu(imu(90_000_000, [0.2, 0.0, 9.81])).unwrap();
    }
    let t2 = 100_000_000;
    let a = p.push_stereo(&view(1), &view(4), t2, t2).unwrap();
    let b = clean.push_stereo(&view(1), &view(4), t2, t2).unwrap();
    assert_eq!((a.frame, a.pose.clone()), (b.frame, b.pose.clone()));
    assert_eq!(a.frame, 1);
}

/// A lost GPU is listed in the report of the frame it hit, after the refused inputs before it,
/// within the 16 lines (it takes the place of the last refusal when they are full); the next
/// frames run on the CPU.
#[cfg(feature = "gpu")]
#[test]
fn a_lost_gpu_is_listed_even_after_a_flood_of_refusals() {
    if common::gpu().is_none() {
        return;
    }
    let mut p = pipeline_on(Backend::Gpu);
    p.push_imu(imu(0, [0.0, 0.0, 9.81])).unwrap();
    let first = p
        .push_stereo(&view(0), &view(3), 10_000_000, 10_000_000)
        .unwrap();
    assert!(first.faults.is_empty());
    for _ in 0..40 {
        assert!(p.push_imu(imu(20_000_000, [f64::NAN, 0.0, 0.0])).is_err());
    }
    assert!(p.simulate_device_loss());
    let hit = p
        .push_stereo(&view(0), &view(3), 60_000_000, 60_000_000)
        .unwrap();
    assert!(!hit.blur.blurry);
    assert_eq!(hit.faults.len(), 16, "{:?}", hit.faults);
    assert!(hit.faults[..14]
        .iter()
        .all(|f| f.starts_with("IMU sample refused")));
    assert!(
        hit.faults[14].starts_with("GPU error: device lost (simulated)"),
        "{}",
        hit.faults[14]
    );
    assert_eq!(hit.faults[15], "and 26 more");
    assert_eq!(p.backend_description(), "cpu");
    let next = p
        .push_stereo(&view(0), &view(3), 110_000_000, 110_000_000)
        .unwrap();
    assert!(next.faults.is_empty(), "{:?}", next.faults);
}

/// Gyro readings ahead of the IMU: a bad reading or samples out of order are errors that keep
/// nothing; good ones (those not after the latest IMU sample ignored) are taken.
#[test]
fn gyro_ahead_refuses_bad_readings_and_disorder() {
    let mut p = pipeline();
    p.push_imu(imu(1_000_000, [0.0, 0.0, 9.81])).unwrap();
    let g = |t_ns: i64, gyro: [f64; 3]| ImuSample {
        t_ns,
        gyro,
        accel: [0.0, 0.0, 9.81],
        orientation: None,
    };
    for bad in [
        vec![g(2_000_000, [f64::NAN, 0.0, 0.0])],
        vec![g(2_000_000, [0.0, 1e9, 0.0])],
        vec![g(3_000_000, [0.1; 3]), g(2_000_000, [0.1; 3])],
        vec![g(500_000, [0.1; 3])],
    ] {
        assert!(
            matches!(p.push_gyro_ahead(&bad), Err(Error::InvalidParameter { .. })),
            "{bad:?}"
        );
    }
    p.push_gyro_ahead(&[g(1_000_000, [0.1; 3]), g(6_000_000, [0.1; 3])])
        .unwrap();
    p.push_gyro_ahead(&[]).unwrap();
    // The filter is where the IMU left it.
    p.push_imu(imu(6_000_000, [0.0, 0.0, 9.81])).unwrap();
}

#[test]
fn a_camera_pose_that_is_not_rigid_is_refused_when_the_pipeline_is_made() {
    let mut cal = read_kalibr_pair(
        &common::data("euroc/cam0_sensor.yaml"),
        &common::data("euroc/cam1_sensor.yaml"),
    )
    .unwrap();
    cal.right.t_bs[(0, 0)] *= 1.01;
    let e = Pipeline::new(Config::default(), Backend::Cpu, &cal)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(
        e.contains("calibration")
            && e.contains("right camera's pose")
            && e.contains("not a rotation"),
        "{e}"
    );
}
