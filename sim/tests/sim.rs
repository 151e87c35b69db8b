//! The scenario simulator: determinism, stereo geometry against the rendered ground-truth depth,
//! complete recordings for all four scenarios, and IMU readings consistent with the ground truth.

use std::path::{Path, PathBuf};

use aerograsp::formats::euroc::{read_recording, GroundTruth, Recording};
use aerograsp::geometry::RectifiedStereo;
use aerograsp::stages::corners::{self, CornerParams};
use aerograsp::stages::stereo::{self, MatchParams};
use aerograsp::{Backend, Engine};
use aerograsp_sim::{simulate, RenderOptions, Scenario, SimParams, Simulator};
use nalgebra::{Rotation3, UnitQuaternion, Vector3};

/// A fresh, empty temporary folder for this test process.
fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aerograsp-sim-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn short(scenario: Scenario, seed: u64) -> SimParams {
    SimParams {
        seed,
        seconds: 0.5,
        fps: 4.0,
        ..SimParams::new(scenario)
    }
}

/// Every file under `dir`, relative to it, sorted.
fn files(dir: &Path) -> Vec<PathBuf> {
    fn walk(root: &Path, dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.push(p.strip_prefix(root).unwrap().to_path_buf());
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

/// (1) The same seed writes byte-identical recordings; another seed another scene.
#[test]
fn same_seed_gives_byte_identical_files() {
    // Street 2 exercises everything random: rolling shutter, vibration, blur, timing offsets.
    let params = short(Scenario::Street2, 7);
    let (a, b) = (tmp("det-a"), tmp("det-b"));
    let ra = simulate(&params, &a).unwrap();
    let rb = simulate(&params, &b).unwrap();
    assert_eq!((ra.frames, ra.images, ra.imu_samples), (2, 4, 101));
    assert_eq!((rb.frames, rb.objects), (ra.frames, ra.objects));
    let (fa, fb) = (files(&a), files(&b));
    assert_eq!(fa, fb);
    assert!(fa.len() >= 4 + 2 + 2 + 5, "{fa:?}");
    for f in &fa {
        let (x, y) = (
            std::fs::read(a.join(f)).unwrap(),
            std::fs::read(b.join(f)).unwrap(),
        );
        assert!(
            x == y,
            "{} differs between two runs of one seed",
            f.display()
        );
    }

    let c = tmp("det-c");
    simulate(&short(Scenario::Street2, 8), &c).unwrap();
    let objects = Path::new("mav0/objects0/objects.json");
    assert_ne!(
        std::fs::read(a.join(objects)).unwrap(),
        std::fs::read(c.join(objects)).unwrap(),
        "another seed must place the objects elsewhere"
    );
    let gt = Path::new("mav0/state_groundtruth_estimate0/data.csv");
    assert_ne!(
        std::fs::read(a.join(gt)).unwrap(),
        std::fs::read(c.join(gt)).unwrap(),
        "another seed must fly another trajectory"
    );
    for d in [a, b, c] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// (2) Geometry: on a synchronised, sharp Street 1 pair, corners matched along the epipolar
/// lines and triangulated with the nominal calibration land on the rendered depth. Tolerance:
/// at least 200 matches, and at least 90 % of them with a triangulated Z within 5 % of the
/// ground-truth depth at the corner's pixel (the rest are corners on depth edges and
/// mismatches).
#[test]
fn triangulated_corners_match_ground_truth_depth() {
    let sim = Simulator::new(&SimParams {
        seed: 3,
        ..SimParams::new(Scenario::Street1)
    })
    .unwrap();
    let calib = RectifiedStereo {
        width: 640,
        height: 480,
        focal: 612.0,
        cx_left: 320.0,
        cx_right: 320.0,
        cy: 240.0,
        baseline: 0.2,
    };
    assert_eq!(sim.rectified(), calib);
    let (lo, hi) = sim.height_range();
    assert!(lo >= 0.5 && hi <= 2.0, "body height range {lo}..{hi} m");

    let mut engine = Engine::new(Backend::Cpu).unwrap();
    // Depths 0.5–2.5 m are disparities 0.2 * 612 / Z = 49–245 px.
    let params = MatchParams {
        min_disparity: 45,
        max_disparity: 250,
        ..MatchParams::default()
    };
    let mut total = 0;
    for t in [2.0, 7.5] {
        let opts = RenderOptions {
            noise_sigma: 1.0,
            noise_seed: 11,
            ..RenderOptions::ideal()
        };
        let left = sim.render(0, t, &opts);
        let right = sim.render(
            1,
            t,
            &RenderOptions {
                noise_seed: 12,
                ..opts
            },
        );
        let depth = sim.render_depth(0, t);
        assert_eq!((depth.width, depth.height), (640, 480));
        let corners = corners::detect(&mut engine, &left, None, &CornerParams::default()).unwrap();
        let matches =
            stereo::match_corners(&mut engine, &left, &right, &corners, &params, &calib).unwrap();
        let good = matches
            .iter()
            .filter(|m| {
                let gt = f64::from(depth.data[m.y as usize * 640 + m.x as usize]);
                (m.point[2] - gt).abs() <= 0.05 * gt
            })
            .count();
        let fraction = good as f64 / matches.len().max(1) as f64;
        eprintln!(
            "t = {t} s: {} corners, {} matches, {good} within 5 % ({:.1} %)",
            corners.len(),
            matches.len(),
            100.0 * fraction
        );
        assert!(matches.len() >= 200, "only {} matches", matches.len());
        assert!(fraction >= 0.9, "only {:.1} % within 5 %", 100.0 * fraction);
        total += matches.len();
    }
    assert!(total >= 400);
}

fn check_recording(rec: &Recording, sim: &Simulator, scenario: Scenario) {
    let frames = sim.frame_count();
    assert_eq!(frames, 2, "{scenario}");
    for cam in 0..2 {
        let c = rec.camera(cam).unwrap();
        assert_eq!(c.frames.len(), frames, "{scenario} cam{cam}");
        assert_eq!(c.rate_hz, 4.0);
        assert_eq!(
            c.sensor,
            sim.cameras()[cam],
            "{scenario} cam{cam} sensor.yaml"
        );
        assert_eq!(c.sensor.distortion, [0.0; 4]);
        assert_eq!(
            (c.sensor.fx, c.sensor.cx, c.sensor.cy),
            (612.0, 320.0, 240.0)
        );
        for i in 0..frames {
            let img = rec.load_frame(cam, i).unwrap();
            assert_eq!((img.width(), img.height()), (640, 480), "{scenario}");
            // Not blank: the floor and objects give some contrast.
            let (min, max) = img
                .data()
                .iter()
                .fold((255u8, 0u8), |(a, b), &v| (a.min(v), b.max(v)));
            assert!(
                max - min > 60,
                "{scenario} cam{cam} frame {i}: {min}..{max}"
            );
        }
    }
    // Unsynchronised: the right frame follows the left one by less than a frame period.
    let period_ns = 250_000_000;
    for (l, r) in rec.cam0.frames.iter().zip(&rec.cam1.frames) {
        assert!(
            r.t_ns >= l.t_ns && r.t_ns - l.t_ns < period_ns,
            "{scenario}"
        );
    }
    // Baseline 0.2 m along the cameras' x axis, both looking 70 degrees down.
    let (t0, t1) = (&rec.cam0.sensor.t_bs, &rec.cam1.sensor.t_bs);
    let x_axis = t0.fixed_view::<3, 1>(0, 0).into_owned();
    let d = t1.fixed_view::<3, 1>(0, 3) - t0.fixed_view::<3, 1>(0, 3);
    assert!((d - x_axis * 0.2).norm() < 1e-12, "{scenario}: {d}");
    let z_axis = t0.fixed_view::<3, 1>(0, 2).into_owned();
    assert!((z_axis.z + 70f64.to_radians().sin()).abs() < 1e-12);

    let (info, imu) = rec.imu.as_ref().unwrap();
    assert_eq!(info.rate_hz, 200.0);
    assert_eq!(imu.len(), 101, "{scenario}");
    assert_eq!(rec.ground_truth.len(), 101);
    assert_eq!(rec.orientation.len(), 101);
    assert_eq!(rec.objects.len(), 16);
    let mut categories: Vec<&str> = rec.objects.iter().map(|o| o.category.as_str()).collect();
    categories.sort();
    categories.dedup();
    assert_eq!(categories, ["box", "can", "car", "circuit", "juice_box"]);
    for (i, a) in rec.objects.iter().enumerate() {
        assert!(
            (a.position[2] - a.size[2] / 2.0).abs() < 1e-12,
            "on the floor"
        );
        assert!((Vector3::from(a.dominant_axis).norm() - 1.0).abs() < 1e-12);
        for b in &rec.objects[..i] {
            let d = ((a.position[0] - b.position[0]).powi(2)
                + (a.position[1] - b.position[1]).powi(2))
            .sqrt();
            assert!(d >= 0.25, "{} and {} are {d} m apart", a.name, b.name);
        }
    }
}

/// (3) Every scenario writes a complete recording.
#[test]
fn all_scenarios_write_complete_recordings() {
    for scenario in Scenario::ALL {
        assert_eq!(scenario.name().parse::<Scenario>().unwrap(), scenario);
        let params = short(scenario, 21);
        let dir = tmp(&format!("all-{scenario}"));
        let report = simulate(&params, &dir).unwrap();
        assert_eq!((report.frames, report.images, report.objects), (2, 4, 16));
        let rec = read_recording(&dir).unwrap();
        let sim = Simulator::new(&params).unwrap();
        check_recording(&rec, &sim, scenario);
        // objects.json goes through serde_json, whose default parser may be one ulp off.
        let expected = sim.objects();
        assert_eq!(rec.objects.len(), expected.len());
        for (a, b) in rec.objects.iter().zip(&expected) {
            assert_eq!((a.id, &a.name, &a.category), (b.id, &b.name, &b.category));
            let close = |x: &[f64], y: &[f64]| x.iter().zip(y).all(|(p, q)| (p - q).abs() < 1e-12);
            assert!(close(&a.position, &b.position) && close(&a.orientation, &b.orientation));
            assert!(close(&a.size, &b.size) && close(&a.dominant_axis, &b.dominant_axis));
        }
        let _ = std::fs::remove_dir_all(dir);
    }
    assert!("hangar".parse::<Scenario>().is_err());
}

fn rotation(g: &GroundTruth) -> Rotation3<f64> {
    let [w, x, y, z] = g.q_wxyz;
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z)).to_rotation_matrix()
}

/// (4) Integrating the written IMU over 1 s reproduces the written ground truth: the gyro (bias
/// removed) gives the rotation within 0.02 rad, the accelerometer (bias removed, gravity
/// added back) the velocity change within 0.03 m/s, and the ground-truth velocity the position
/// change within 1 mm. The IMU samples are averages over their period, so sample `k` covers
/// `[t_k - dt/2, t_k + dt/2]` and the end samples count half.
#[test]
fn imu_integrates_to_ground_truth() {
    for scenario in [Scenario::Street1, Scenario::Testbed] {
        let params = SimParams {
            seed: 5,
            seconds: 1.5,
            fps: 2.0,
            ..SimParams::new(scenario)
        };
        let dir = tmp(&format!("imu-{scenario}"));
        simulate(&params, &dir).unwrap();
        let rec = read_recording(&dir).unwrap();
        let (_, imu) = rec.imu.as_ref().unwrap();
        let gt = &rec.ground_truth;
        assert_eq!(imu.len(), gt.len());
        let dt = 0.005;
        let (k0, k1) = (40, 240);
        let weight = |k: usize| if k == k0 || k == k1 { 0.5 } else { 1.0 };

        let mut r = rotation(&gt[k0]);
        let mut v = Vector3::from(gt[k0].velocity);
        let mut p = Vector3::from(gt[k0].position);
        let g = Vector3::new(0.0, 0.0, -9.81);
        for k in k0..=k1 {
            assert_eq!(imu[k].t_ns, gt[k].t_ns);
            let w = Vector3::from(imu[k].gyro) - Vector3::from(gt[k].gyro_bias);
            let f = Vector3::from(imu[k].accel) - Vector3::from(gt[k].accel_bias);
            r *= Rotation3::new(w * dt * weight(k));
            v += (rotation(&gt[k]) * f + g) * dt * weight(k);
            if k < k1 {
                let va = Vector3::from(gt[k].velocity);
                let vb = Vector3::from(gt[k + 1].velocity);
                p += (va + vb) * dt / 2.0;
            }
        }
        let angle = (r.transpose() * rotation(&gt[k1])).angle();
        let dv = (v - Vector3::from(gt[k1].velocity)).norm();
        let dp = (p - Vector3::from(gt[k1].position)).norm();
        eprintln!(
            "{scenario}: rotation error {angle:.4} rad, velocity {dv:.4} m/s, position {dp:.5} m"
        );
        assert!(
            angle < 0.02,
            "{scenario}: gyro integrates to {angle} rad off"
        );
        assert!(
            dv < 0.03,
            "{scenario}: accelerometer integrates to {dv} m/s off"
        );
        assert!(dp < 1e-3, "{scenario}: velocity integrates to {dp} m off");

        // The orientation estimates stay within a degree of the truth.
        for (o, s) in rec.orientation.iter().zip(gt) {
            let [w, x, y, z] = o.q_wxyz;
            let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
            let e = (q.to_rotation_matrix().transpose() * rotation(s)).angle();
            assert!(e < 1f64.to_radians(), "{scenario}: orientation {e} rad off");
        }
        let _ = std::fs::remove_dir_all(dir);
    }
}

/// Custom skins and a custom floor replace the built-in ones; a folder without images is
/// refused with an error naming it.
#[test]
fn custom_skins_and_floor_replace_the_built_in_ones() {
    let dir = tmp("custom");
    let skins = dir.join("skins");
    std::fs::create_dir_all(&skins).unwrap();
    // A checkerboard skin and a striped floor.
    let mut checker = aerograsp::fallback::GrayImage::zeros(64, 48);
    for y in 0..48 {
        for x in 0..64 {
            checker.data_mut()[y * 64 + x] = if (x / 8 + y / 8) % 2 == 0 { 30 } else { 220 };
        }
    }
    aerograsp::formats::image::save_gray(&checker, &skins.join("checker.png")).unwrap();
    std::fs::write(skins.join("notes.txt"), "not an image").unwrap();
    let mut stripes = aerograsp::fallback::GrayImage::zeros(128, 128);
    for (i, p) in stripes.data_mut().iter_mut().enumerate() {
        *p = if (i % 128) / 16 % 2 == 0 { 60 } else { 200 };
    }
    let floor = dir.join("floor.png");
    aerograsp::formats::image::save_gray(&stripes, &floor).unwrap();

    let base = SimParams::new(Scenario::Street1);
    let custom = SimParams {
        skins: Some(skins.clone()),
        floor_texture: Some(floor),
        ..base.clone()
    };
    let a = Simulator::new(&base).unwrap();
    let b = Simulator::new(&custom).unwrap();
    // Same seed: same placement, different looks.
    assert_eq!(a.objects(), b.objects());
    let (ia, ib) = (
        a.render(0, 1.0, &RenderOptions::ideal()),
        b.render(0, 1.0, &RenderOptions::ideal()),
    );
    let differing = ia
        .data()
        .iter()
        .zip(ib.data())
        .filter(|(p, q)| p.abs_diff(**q) > 10)
        .count();
    assert!(differing > 640 * 480 / 4, "{differing}");

    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let err = Simulator::new(&SimParams {
        skins: Some(empty),
        ..base
    })
    .unwrap_err()
    .to_string();
    assert!(err.contains("skins") && err.contains("empty"), "{err}");
    let _ = std::fs::remove_dir_all(dir);
}

/// Mean squared horizontal gradient: falls when an image is blurred.
fn sharpness(img: &aerograsp::fallback::GrayImage) -> f64 {
    let (w, h) = (img.width(), img.height());
    let mut sum = 0.0;
    for y in 0..h {
        for x in 1..w {
            let d = f64::from(img.get(x, y)) - f64::from(img.get(x - 1, y));
            sum += d * d;
        }
    }
    sum / f64::from((w - 1) * h)
}

/// The camera effects the README lists, each observed: the right camera lags the left by a
/// varying offset below one frame period; flight scenarios read out with a rolling shutter and
/// blur moving images; focus hunting blurs some frames; hand-held ones have a global shutter.
#[test]
fn camera_effects_are_there_and_change_the_images() {
    let params = SimParams {
        seed: 3,
        seconds: 6.0,
        fps: 10.0,
        ..SimParams::new(Scenario::Street2)
    };
    let sim = Simulator::new(&params).unwrap();
    let period = 1.0 / params.fps;
    let n = sim.frame_count();
    let offsets: Vec<f64> = (0..n)
        .map(|i| sim.frame(1, i).unwrap().t - sim.frame(0, i).unwrap().t)
        .collect();
    assert!(
        offsets.iter().all(|&o| (0.0..period).contains(&o)),
        "{offsets:?}"
    );
    let (lo, hi) = offsets
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), &o| (a.min(o), b.max(o)));
    assert!(hi - lo > period / 4.0, "offsets barely vary: {lo}..{hi}");

    // Rolling shutter and motion blur in flight: the rendered frame differs from a global,
    // instantaneous exposure at the same time, and is less sharp.
    let spec = sim.frame(0, n / 2).unwrap();
    assert!(spec.options.readout_s > 0.0 && spec.options.exposure_s > 0.0);
    let ideal = RenderOptions {
        noise_sigma: 0.0,
        ..RenderOptions::ideal()
    };
    let as_flown = RenderOptions {
        noise_sigma: 0.0,
        focus_sigma_px: 0.0,
        ..spec.options
    };
    let a = sim.render(0, spec.t, &ideal);
    let b = sim.render(0, spec.t, &as_flown);
    let changed = a
        .data()
        .iter()
        .zip(b.data())
        .filter(|(p, q)| p != q)
        .count();
    assert!(
        changed * 10 > a.data().len(),
        "only {changed} pixels changed"
    );
    assert!(sharpness(&b) < sharpness(&a), "motion blur did not blur");
    let shutter_only = RenderOptions {
        readout_s: spec.options.readout_s,
        ..ideal
    };
    assert_ne!(
        sim.render(0, spec.t, &shutter_only),
        a,
        "rolling shutter changed nothing"
    );

    // Focus hunting: some frames of either camera are defocused, and they are less sharp.
    let focus = (0..n)
        .flat_map(|i| [sim.frame(0, i).unwrap(), sim.frame(1, i).unwrap()])
        .find(|f| f.options.focus_sigma_px > 0.0)
        .expect("a defocused frame in 6 s");
    let blurred = RenderOptions {
        focus_sigma_px: focus.options.focus_sigma_px,
        ..ideal
    };
    assert!(
        sharpness(&sim.render(0, focus.t, &blurred)) < sharpness(&sim.render(0, focus.t, &ideal))
    );

    // Hand-held scenarios have a global shutter.
    let lab = Simulator::new(&SimParams::new(Scenario::Laboratory)).unwrap();
    assert!((0..lab.frame_count()).all(|i| lab.frame(0, i).unwrap().options.readout_s == 0.0));
}

/// The IMU's errors are those `sensor.yaml` states: white noise of the written density (the
/// difference of consecutive samples has variance 2σ², the motion being smooth at 200 Hz), and
/// constant, non-zero biases of Appendix A's size in the ground truth.
#[test]
fn imu_noise_and_bias_are_what_sensor_yaml_says() {
    let params = SimParams {
        seed: 11,
        seconds: 10.0,
        fps: 2.0,
        ..SimParams::new(Scenario::Street1)
    };
    let sim = Simulator::new(&params).unwrap();
    let info = sim.imu_info();
    let (imu, gt, _) = sim.inertial();
    let sigma = |density: f64| density * info.rate_hz.sqrt();
    for (name, pick, want) in [
        ("gyro", 0usize, sigma(info.gyroscope_noise_density)),
        ("accel", 1, sigma(info.accelerometer_noise_density)),
    ] {
        for axis in 0..3 {
            let v: Vec<f64> = imu
                .iter()
                .map(|s| {
                    if pick == 0 {
                        s.gyro[axis]
                    } else {
                        s.accel[axis]
                    }
                })
                .collect();
            let d2: f64 =
                v.windows(2).map(|w| (w[1] - w[0]).powi(2)).sum::<f64>() / (v.len() - 1) as f64;
            let got = (d2 / 2.0).sqrt();
            assert!(
                (got - want).abs() < 0.1 * want,
                "{name} axis {axis}: noise {got} vs {want}"
            );
        }
    }
    let (g, a) = (gt[0].gyro_bias, gt[0].accel_bias);
    assert!(gt.iter().all(|s| s.gyro_bias == g && s.accel_bias == a));
    assert!(g.iter().all(|v| v.abs() <= 0.005) && g.iter().any(|&v| v != 0.0));
    for (v, centre) in a.iter().zip([-0.14, 0.051, 0.069]) {
        assert!((v - centre).abs() <= 0.02, "accel bias {a:?}");
    }
}
