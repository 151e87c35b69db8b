//! The whole loop from the command line on simulated recordings: `run` writes outputs that
//! parse and follow their formats, byte-identical on both backends; `eval` scores them; the
//! floor's three cases are told apart; `config` and `demo` work; bad recordings and bad
//! configurations are one clear error.
//!
//! Recordings are simulated once per test binary (a few seconds each, to keep CI short) and
//! shared by the tests.

#[path = "../../tests/common/mod.rs"]
mod common;
mod support;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};
use support::{assert_error, bin, run, stdout as ok};

fn root() -> PathBuf {
    common::scratch("aerograsp-pipeline")
}

/// Whether the GPU backend can run here (without an adapter, and AEROGRASP_REQUIRE_GPU unset,
/// only the CPU's outputs are checked; in a build without the `gpu` feature, never).
fn has_gpu() -> bool {
    #[cfg(feature = "gpu")]
    {
        common::gpu().is_some()
    }
    #[cfg(not(feature = "gpu"))]
    {
        false
    }
}

/// The recording of `scenario` over `seconds` (default seed), simulated once.
fn recording(scenario: &str, seconds: &str) -> PathBuf {
    seeded_recording(scenario, "0", seconds)
}

/// The recording of `scenario` with `seed` over `seconds`, simulated once.
fn seeded_recording(scenario: &str, seed: &str, seconds: &str) -> PathBuf {
    static CACHE: OnceLock<Mutex<HashMap<String, PathBuf>>> = OnceLock::new();
    let key = format!("{scenario}-{seconds}-seed{seed}");
    let mut cache = CACHE.get_or_init(Default::default).lock().unwrap();
    cache
        .entry(key.clone())
        .or_insert_with(|| {
            let dir = root().join(format!("rec-{key}"));
            let _ = std::fs::remove_dir_all(&dir);
            let args = [
                "simulate",
                "--scenario",
                scenario,
                "--seed",
                seed,
                "--seconds",
                seconds,
            ];
            ok(&bin().args(args).arg("--out").arg(&dir).output().unwrap());
            dir
        })
        .clone()
}

/// `run` on `dataset` with `backend` into a fresh folder named `name`.
/// `run DATASET --out OUT --backend BACKEND`, with `OUT` emptied first; the caller adds
/// options or environment and runs it.
fn run_command(dataset: &Path, out: &Path, backend: &str) -> std::process::Command {
    let _ = std::fs::remove_dir_all(out);
    let mut c = bin();
    c.arg("run")
        .arg(dataset)
        .arg("--out")
        .arg(out)
        .args(["--backend", backend]);
    c
}

fn replay(dataset: &Path, name: &str, backend: &str, extra: &[&str]) -> PathBuf {
    let out = root().join(name);
    let r = run_command(dataset, &out, backend)
        .args(extra)
        .output()
        .unwrap();
    let text = ok(&r);
    assert!(text.starts_with("frames "), "{text}");
    out
}

/// `run` on the CPU with a config file holding `toml` (written as `name.toml`).
fn replay_with(dataset: &Path, name: &str, toml: &str) -> PathBuf {
    let cfg = root().join(format!("{name}.toml"));
    std::fs::write(&cfg, toml).unwrap();
    replay(dataset, name, "cpu", &["--config", cfg.to_str().unwrap()])
}

fn eval(dataset: &Path, out: &Path) -> serde_json::Value {
    let r = bin().arg("eval").arg(dataset).arg(out).output().unwrap();
    let text = ok(&r);
    assert!(text.contains("trajectory ATE RMSE"), "{text}");
    serde_json::from_slice(&std::fs::read(out.join("eval.json")).unwrap()).unwrap()
}

fn reports(out: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(out.join("frames.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn final_case(out: &Path) -> String {
    reports(out).last().unwrap()["floor"]["case"]
        .as_str()
        .unwrap()
        .to_string()
}

/// Every output of `run` parses and follows its format.
fn check_formats(out: &Path, frames: usize) {
    // frames.jsonl: one report per stereo pair, in order, with its fields.
    let reports = reports(out);
    assert_eq!(reports.len(), frames);
    for (i, r) in reports.iter().enumerate() {
        assert_eq!(r["frame"].as_u64(), Some(i as u64));
        for key in [
            "t",
            "t_ns",
            "pose",
            "blur",
            "floor",
            "icp",
            "map_points",
            "candidates",
        ] {
            assert!(!r[key].is_null(), "frame {i}: no {key}");
        }
        assert_eq!(r["pose"]["position"].as_array().unwrap().len(), 3);
        assert_eq!(r["pose"]["orientation"].as_array().unwrap().len(), 4);
        let outcome = r["icp"]["outcome"].as_str().unwrap();
        assert!(
            ["accepted", "rejected", "not_run"].contains(&outcome),
            "{outcome}"
        );
        assert!(r.get("timings").is_none(), "timings belong in timings.csv");
        // No fault in an ordinary run; the key is there.
        assert_eq!(r["faults"], serde_json::json!([]), "frame {i}");
    }
    // timings.csv: a header and one row per frame.
    let timings = std::fs::read_to_string(out.join("timings.csv")).unwrap();
    let mut rows = timings.lines();
    let header = rows.next().unwrap();
    assert!(header.starts_with("frame,"), "{header}");
    let columns = header.split(',').count();
    assert_eq!(rows.clone().count(), frames);
    for row in rows {
        let cells: Vec<&str> = row.split(',').collect();
        assert_eq!(cells.len(), columns, "{row}");
        assert!(cells.iter().all(|c| c.parse::<f64>().is_ok()), "{row}");
    }
    // trajectory.txt: TUM, `t tx ty tz qx qy qz qw`, times increasing, unit quaternions.
    let traj = std::fs::read_to_string(out.join("trajectory.txt")).unwrap();
    let mut last = f64::NEG_INFINITY;
    let mut poses = 0;
    for line in traj.lines().filter(|l| !l.starts_with('#')) {
        let v: Vec<f64> = line
            .split(' ')
            .map(|x| x.parse().unwrap_or_else(|_| panic!("{line}")))
            .collect();
        assert_eq!(v.len(), 8, "{line}");
        assert!(v[0] > last, "{line}");
        last = v[0];
        let q = (v[4] * v[4] + v[5] * v[5] + v[6] * v[6] + v[7] * v[7]).sqrt();
        assert!((q - 1.0).abs() < 1e-6, "{line}");
        poses += 1;
    }
    assert_eq!(poses, frames);
    // objects.json: the final candidates with their grasp data.
    let objects: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("objects.json")).unwrap()).unwrap();
    assert_eq!(objects["frame"], "world");
    for o in objects["objects"].as_array().unwrap() {
        for key in ["id", "points", "first_seen", "last_seen"] {
            assert!(o[key].is_number(), "{o}");
        }
        let axis: Vec<f64> = o["axis"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let norm = axis.iter().map(|a| a * a).sum::<f64>().sqrt();
        assert!((norm - 1.0).abs() < 1e-9, "{o}");
        let ev: Vec<f64> = o["eigenvalues"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert!(ev[0] >= ev[1] && ev[1] >= ev[2] && ev[2] >= 0.0, "{o}");
        assert_eq!(o["covariance"].as_array().unwrap().len(), 3);
    }
    // map.ply: our reader reads it, and its points count is the last report's map size.
    let map = aerograsp::formats::cloud::read_cloud(&out.join("map.ply")).unwrap();
    assert_eq!(
        map.len() as u64,
        reports.last().unwrap()["map_points"].as_u64().unwrap()
    );
    // Overlays: PNGs of the left image's size.
    let overlays: Vec<_> = std::fs::read_dir(out.join("overlays"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert!(!overlays.is_empty());
    for p in overlays {
        let img = image::open(&p).unwrap();
        assert_eq!((img.width(), img.height()), (640, 480), "{}", p.display());
    }
}

/// The outputs that must not depend on the backend are byte-identical.
fn assert_identical(cpu: &Path, gpu: &Path) {
    for f in ["frames.jsonl", "trajectory.txt", "objects.json", "map.ply"] {
        let (a, b) = (
            std::fs::read(cpu.join(f)).unwrap(),
            std::fs::read(gpu.join(f)).unwrap(),
        );
        assert!(a == b, "{f} differs between the backends");
    }
}

#[test]
fn laboratory_outputs_parse_and_are_byte_identical_on_both_backends() {
    let rec = recording("laboratory", "3");
    let cpu = replay(&rec, "lab-cpu", "cpu", &[]);
    check_formats(&cpu, 60);
    if !has_gpu() {
        return;
    }
    let gpu = replay(&rec, "lab-gpu", "gpu", &[]);
    assert_identical(&cpu, &gpu);
}

#[test]
fn the_thread_count_does_not_change_the_outputs() {
    let rec = recording("laboratory", "3");
    let one = replay(&rec, "lab-threads-1", "cpu", &["--frames", "30"]);
    let three = replay(
        &rec,
        "lab-threads-3",
        "cpu",
        &["--frames", "30", "--threads", "3"],
    );
    assert_identical(&one, &three);
    for bad in ["0", "257", "two"] {
        let e = run(&["run", "--threads", bad, "--out", "/nonexistent", "x"]);
        let err = String::from_utf8_lossy(&e.stderr);
        assert!(
            !e.status.success() && err.contains("--threads") && !err.contains("panicked"),
            "{err}"
        );
    }
}

#[test]
fn a_textured_floor_is_masked_and_identical_on_both_backends() {
    let rec = recording("street1", "4");
    let cpu = replay(&rec, "street1-cpu", "cpu", &[]);
    // The gravel is learned within the first second and masked in the sharp images from then
    // on; the model is kept once the floor of the following frames confirms it.
    let r = reports(&cpu);
    let masked = r
        .iter()
        .position(|f| f["floor"]["masked"] == true)
        .expect("the gravel floor is masked");
    assert!(masked < 25, "masked from frame {masked}");
    assert!(r[masked..]
        .iter()
        .filter(|f| f["blur"]["blurry"] == false)
        .all(|f| f["floor"]["masked"] == true));
    let kept = r
        .iter()
        .position(|f| f["floor"]["case"] == "learnable")
        .expect("the model is kept");
    assert!(kept < 70, "kept at frame {kept}");
    if !has_gpu() {
        return;
    }
    let gpu = replay(&rec, "street1-gpu", "gpu", &[]);
    assert_identical(&cpu, &gpu);
}

/// Eight seconds of the laboratory find the objects the camera saw, within the targets of
/// the README (centroid error below the paper's 0.0256 m, axis error below its 0.383 rad).
#[test]
fn laboratory_end_to_end_within_the_targets() {
    let rec = recording("laboratory", "8");
    let out = replay(&rec, "lab8", "cpu", &[]);
    let e = eval(&rec, &out);
    let f = |k: &str| e[k].as_f64().unwrap();
    assert!(f("ate_rmse") < 0.01, "{e}");
    assert!(f("precision") >= 0.9, "{e}");
    assert!(f("recall") >= 0.9, "{e}");
    assert!(
        e["centroid_error"]["mean"].as_f64().unwrap() < 0.0256,
        "{e}"
    );
    assert!(e["axis_error"]["mean"].as_f64().unwrap() < 0.383, "{e}");
    assert_eq!(e["align"], "se3");
    // The yaw alignment (both worlds are gravity-aligned) fits no tilt: its rotation turns
    // about the vertical only, and the run stays within the targets.
    let r = bin()
        .arg("eval")
        .arg(&rec)
        .arg(&out)
        .args(["--align", "yaw"])
        .output()
        .unwrap();
    assert!(ok(&r).contains("(yaw alignment)"));
    let y: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("eval.json")).unwrap()).unwrap();
    assert_eq!(y["align"], "yaw");
    let m = &y["alignment"];
    assert_eq!(m[2][2], 1.0);
    assert!(m[0][2].as_f64().unwrap() == 0.0 && m[2][0].as_f64().unwrap() == 0.0);
    assert!(
        y["centroid_error"]["mean"].as_f64().unwrap() < 0.0256,
        "{y}"
    );
    assert_eq!(final_case(&out), "uniform");
    // errors.png is a picture.
    let img = image::open(out.join("errors.png")).unwrap();
    assert!(img.width() >= 400 && img.height() >= 300);
    // Without candidates there is no precision (not 1.000): "-" and null; recall and F are 0.
    std::fs::write(
        out.join("objects.json"),
        "{\"frame\": \"world\", \"objects\": []}",
    )
    .unwrap();
    let r = bin().arg("eval").arg(&rec).arg(&out).output().unwrap();
    assert!(
        ok(&r).contains("precision / recall / F - / 0.000 / 0.000"),
        "{}",
        ok(&r)
    );
    let n: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("eval.json")).unwrap()).unwrap();
    assert!(n["precision"].is_null(), "{n}");
    assert_eq!(
        (n["recall"].as_f64(), n["f_score"].as_f64()),
        (Some(0.0), Some(0.0))
    );
}

/// The IMU alone drifts; the EKF with ICP does not (a fitness threshold of 0 rejects every
/// alignment, leaving the EKF on the IMU).
#[test]
fn icp_beats_imu_only_integration() {
    let rec = recording("laboratory", "3");
    let with = eval(&rec, &replay(&rec, "lab-icp", "cpu", &[]));
    let without = eval(
        &rec,
        &replay_with(&rec, "lab-imu", "[icp]\nmax_fitness = 1e-300\n"),
    );
    let (a, b) = (
        with["ate_rmse"].as_f64().unwrap(),
        without["ate_rmse"].as_f64().unwrap(),
    );
    assert!(b > 5.0 * a, "EKF+ICP {a} m, IMU only {b} m");
}

/// The paper's three floor cases are told apart: the laboratory's uniform floor (no floor
/// points), the street's gravel (learned, and confirmed by the following frames) and the
/// testbed's patchwork (its model, learned on some patches, fails on the others).
#[test]
fn the_three_floor_cases_are_told_apart() {
    let lab = recording("laboratory", "3");
    assert_eq!(final_case(&replay(&lab, "case-lab", "cpu", &[])), "uniform");
    let street = recording("street1", "4");
    let street_out = replay(&street, "case-street", "cpu", &[]);
    assert_eq!(final_case(&street_out), "learnable");
    // What its mask hid during the validation lies on the gravel (measured 0).
    let hidden = reports(&street_out).last().unwrap()["floor"]["hidden_above"]
        .as_f64()
        .unwrap();
    assert!(hidden < 0.005, "{hidden}");
    // ... and its model took the later frames' gravel for floor.
    let validation = reports(&street_out).last().unwrap()["floor"]["validation"]
        .as_f64()
        .unwrap();
    assert!(validation >= 0.85, "{validation}");
    let testbed = recording("testbed", "4");
    let out = replay(&testbed, "case-testbed", "cpu", &[]);
    assert_eq!(final_case(&out), "unlearnable");
    // Unlearnable: the images are no longer masked.
    assert_eq!(reports(&out).last().unwrap()["floor"]["masked"], false);
    // The floor's margin: widened by the floor's thickness in flight (the testbed; measured
    // 0.0194 m at 4 s), the configured one hand-held (street1, whose floor is removed too).
    let margin = |out: &Path| {
        reports(out).last().unwrap()["floor"]["margin"]
            .as_f64()
            .unwrap()
    };
    assert!(margin(&out) > 0.015, "{}", margin(&out));
    assert_eq!(margin(&street_out), 0.012);
    let off = replay_with(
        &testbed,
        "case-testbed-off",
        "[candidates]\nfloor_noise_margin = 0.0\n",
    );
    assert_eq!(margin(&off), 0.012);
}

/// A floor model that takes the objects for floor is refused, whatever the number of object
/// pixels it was checked on: the uniform floor of the laboratory with seed 2 gives a plane
/// and a model that accepts 96 % of the object pixels (rejects 0.036, of fewer than 500
/// pixels); it used to be kept and mask the objects away (15 s: 0 of 16 objects found, now
/// precision 1.00, recall 0.83). The simulated path depends on the recording's length: 5 s
/// give the plane and the model (rejecting 0.033 of the object pixels; 6 s find no plane,
/// and the floor is uniform).
#[test]
fn a_floor_model_that_takes_the_objects_for_floor_is_refused() {
    let rec = seeded_recording("laboratory", "2", "5");
    let out = replay(&rec, "case-lab-seed2", "cpu", &[]);
    let last = reports(&out).pop().unwrap();
    assert_eq!(last["floor"]["case"], "unlearnable");
    let rejection = last["floor"]["object_rejection"].as_f64().unwrap();
    assert!(rejection < 0.5, "{rejection}");
    assert_eq!(last["floor"]["masked"], false);
    // Hand-held: the configured floor margin, though the points below this floor (bad matches
    // of a plain floor) would widen it to 2–5 cm and lose the short objects.
    assert_eq!(last["floor"]["margin"], 0.012);
    let e = eval(&rec, &out);
    assert!(e["recall"].as_f64().unwrap() >= 0.4, "{e}");
}

/// A floor model that hides the objects is refused for what its mask hides: the testbed with
/// seed 7 learns its patchwork in the first frames, before any object point is in the map (no
/// object pixels to veto it), and the model takes the objects for floor too. During its
/// validation the corners inside its mask are matched: 3 % of them stand on something, in
/// the same places frame after frame (street1's gravel: 0). Without the check
/// (`max_hidden_above = 1`) the model is kept and masks the objects away (over 15 s, 1 of the
/// 16 objects found, 8 with the check).
#[test]
fn a_floor_model_that_hides_the_objects_is_refused() {
    let rec = seeded_recording("testbed", "7", "4");
    let out = replay(&rec, "case-testbed-seed7", "cpu", &[]);
    let last = reports(&out).pop().unwrap();
    assert_eq!(last["floor"]["case"], "unlearnable");
    assert!(last["floor"]["object_rejection"].is_null(), "{last}");
    let hidden = last["floor"]["hidden_above"].as_f64().unwrap();
    assert!(hidden > 0.02, "{hidden}");
    // Refused for what it hides alone: it took the later frames' floor for floor (0.925).
    let validation = last["floor"]["validation"].as_f64().unwrap();
    assert!(validation >= 0.85, "{validation}");
    assert_eq!(last["floor"]["masked"], false);
    let off = replay_with(
        &rec,
        "case-testbed-seed7-off",
        "[floor]\nmax_hidden_above = 1.0\n",
    );
    let last = reports(&off).pop().unwrap();
    assert_eq!(last["floor"]["case"], "learnable");
    assert_eq!(last["floor"]["masked"], true);
    assert!(last["floor"]["hidden_above"].as_f64().unwrap() > 0.02);
}

/// A gravel floor whose later frames the model takes for floor a little less often than the
/// others (street2 with seed 5: 0.838 over 4 s, 0.844 over 15 s, the other gravel floors of
/// seeds 0–7 0.876–0.963, the testbed's patchworks 0.537–0.768) is learned at the default
/// `min_validation` of 0.8; at 0.85, the default before, it was refused and the flight lost
/// (15 s: precision / recall 0.40 / 0.13, now 0.92 / 0.80).
#[test]
fn a_gravel_floor_near_the_validation_threshold_is_learned() {
    let rec = seeded_recording("street2", "5", "4");
    let out = replay(&rec, "case-street2-seed5", "cpu", &[]);
    let floor = reports(&out).pop().unwrap()["floor"].clone();
    assert_eq!(floor["case"], "learnable", "{floor}");
    assert_eq!(floor["masked"], true);
    let validation = floor["validation"].as_f64().unwrap();
    assert!((0.8..0.85).contains(&validation), "{validation}");
    let strict = replay_with(
        &rec,
        "case-street2-seed5-strict",
        "[floor]\nmin_validation = 0.85\n",
    );
    let floor = reports(&strict).pop().unwrap()["floor"].clone();
    assert_eq!(floor["case"], "unlearnable", "{floor}");
    assert_eq!(floor["validation"].as_f64(), Some(validation));
}

/// Over gravel ICP pairs each point with its nearest map point, and a shifted cloud finds
/// near ones everywhere: without the tracking of the previous frame's patches, street1 with
/// seed 1 slides along the floor (4 s: ATE 0.042 m against 0.0085 m with it).
#[test]
fn tracking_keeps_the_position_from_sliding_over_gravel() {
    let rec = seeded_recording("street1", "1", "4");
    let with = replay(&rec, "street1-seed1-tracked", "cpu", &[]);
    let tracked = reports(&with)
        .iter()
        .filter(|f| f["tracking"]["pairs"].as_u64().is_some_and(|n| n >= 12))
        .count();
    assert!(tracked > 20, "{tracked} frames tracked");
    let without = replay_with(
        &rec,
        "street1-seed1-untracked",
        "[tracking]\nenabled = false\n",
    );
    assert!(reports(&without).iter().all(|f| f["tracking"].is_null()));
    let (a, b) = (
        eval(&rec, &with)["ate_rmse"].as_f64().unwrap(),
        eval(&rec, &without)["ate_rmse"].as_f64().unwrap(),
    );
    eprintln!("ATE tracked {a} m, untracked {b} m");
    assert!(a < 0.015 && b > 2.0 * a, "tracked {a} m, untracked {b} m");
}

/// The map's looser outlier threshold (`map.entry_std_dev`) against the paper's 0.1 for the
/// map too: on 4 s of street1 (seed 1, the tracking test's recording) the objects keep more of
/// their sparse points, and one more object is found (measured: 3 of 5 seen against 2, 373
/// candidate points against 273).
#[test]
fn the_map_keeps_the_sparse_object_points_the_paper_threshold_drops() {
    // The floor's RANSAC at its fixed count in both runs (its adaptive stop, the default,
    // changes the floor plane of some frames, and then which points reach the map: this test
    // measures the outlier threshold alone).
    let rec = seeded_recording("street1", "1", "4");
    let loose = replay_with(
        &rec,
        "street1-seed1-entry-default",
        "[floor]\nprobability = 1.0\n",
    );
    let paper = replay_with(
        &rec,
        "street1-seed1-entry-paper",
        "[floor]\nprobability = 1.0\n[map]\nentry_std_dev = 0.1\n",
    );
    let points = |out: &Path| -> u64 {
        let text = std::fs::read_to_string(out.join("objects.json")).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        v["objects"]
            .as_array()
            .unwrap()
            .iter()
            .map(|o| o["points"].as_u64().unwrap())
            .sum()
    };
    let (a, b) = (points(&loose), points(&paper));
    let (ma, mb) = (
        eval(&rec, &loose)["matched"].as_u64().unwrap(),
        eval(&rec, &paper)["matched"].as_u64().unwrap(),
    );
    eprintln!("candidate points {a} against {b}; matched {ma} against {mb}");
    assert!(ma > mb, "matched {ma} with the default, {mb} with 0.1");
    assert!(
        a * 10 >= b * 12,
        "candidate points {a} with the default, {b} with 0.1"
    );
}

#[test]
fn config_default_round_trips_and_bad_keys_are_named() {
    let text = ok(&run(&["config", "--default"]));
    assert!(
        text.contains("[icp]") && text.contains("history = 2"),
        "{text}"
    );
    let file = root().join("default.toml");
    std::fs::write(&file, &text).unwrap();
    let checked = ok(&run(&["config", "--check", file.to_str().unwrap()]));
    assert!(!checked.is_empty());
    let bad = root().join("bad.toml");
    std::fs::write(&bad, "[map]\nvoxle = 0.01\n").unwrap();
    assert_error(
        &run(&["config", "--check", bad.to_str().unwrap()]),
        &["voxle", "bad.toml"],
    );
    std::fs::write(&bad, "[map]\nhistory = 0\n").unwrap();
    let rec = recording("laboratory", "3");
    let out = root().join("bad-config-run");
    let r = bin()
        .arg("run")
        .arg(&rec)
        .arg("--out")
        .arg(&out)
        .arg("--config")
        .arg(&bad)
        .output()
        .unwrap();
    assert_error(&r, &["map.history", "bad.toml"]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert_eq!(err.matches("bad.toml").count(), 1, "{err}");
    assert!(!err.contains("invalid parameter config"), "{err}");
    assert!(!out.exists(), "nothing is written for a bad configuration");
}

/// Copies a recording (files only) so that a test can damage it.
fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let dst = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &dst);
        } else {
            std::fs::copy(e.path(), dst).unwrap();
        }
    }
}

/// A fresh copy of the recording `rec` in the test folder `name`.
fn fresh_copy(rec: &Path, name: &str) -> PathBuf {
    let d = root().join(name);
    let _ = std::fs::remove_dir_all(&d);
    copy_dir(rec, &d);
    d
}

/// Cuts a CSV file down to its header line.
fn keep_header_only(csv: &Path) {
    let text = std::fs::read_to_string(csv).unwrap();
    let header = text.lines().next().unwrap();
    std::fs::write(csv, format!("{header}\n")).unwrap();
}

#[test]
fn damaged_recordings_are_one_clear_error() {
    let rec = recording("laboratory", "3");
    let run_on = |dir: &Path| {
        bin()
            .arg("run")
            .arg(dir)
            .arg("--out")
            .arg(dir.join("out"))
            .args(["--backend", "cpu"])
            .output()
            .unwrap()
    };
    // No IMU.
    let d = root().join("no-imu");
    let _ = std::fs::remove_dir_all(&d);
    copy_dir(&rec, &d);
    std::fs::remove_dir_all(d.join("mav0/imu0")).unwrap();
    assert_error(&run_on(&d), &["imu0"]);
    // An IMU file cut in half, mid-line.
    let d = root().join("cut-imu");
    let _ = std::fs::remove_dir_all(&d);
    copy_dir(&rec, &d);
    let csv = d.join("mav0/imu0/data.csv");
    let bytes = std::fs::read(&csv).unwrap();
    std::fs::write(&csv, &bytes[..bytes.len() / 2 + 7]).unwrap();
    assert_error(&run_on(&d), &["imu0/data.csv"]);
    // A camera image cut in half.
    let d = root().join("cut-png");
    let _ = std::fs::remove_dir_all(&d);
    copy_dir(&rec, &d);
    let frames: Vec<PathBuf> = {
        let mut v: Vec<PathBuf> = std::fs::read_dir(d.join("mav0/cam1/data"))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        v.sort();
        v
    };
    let victim = &frames[frames.len() / 2];
    let bytes = std::fs::read(victim).unwrap();
    std::fs::write(victim, &bytes[..bytes.len() / 2]).unwrap();
    let name = victim.file_name().unwrap().to_str().unwrap().to_string();
    // Into the folder of an earlier, whole run (evaluated): the failed run's outputs all
    // describe the frames before the cut image, and nothing of the earlier run is left.
    let out = d.join("out");
    let whole = bin()
        .arg("run")
        .arg(&rec)
        .arg("--out")
        .arg(&out)
        .args(["--backend", "cpu"])
        .output()
        .unwrap();
    assert!(whole.status.success());
    assert!(bin()
        .arg("eval")
        .arg(&rec)
        .arg(&out)
        .output()
        .unwrap()
        .status
        .success());
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    assert_error(&run_on(&d), &[&name]);
    let lines = |f: &str| {
        std::fs::read_to_string(out.join(f))
            .unwrap()
            .lines()
            .count()
    };
    let done = lines("frames.jsonl");
    assert!(
        done > 0 && done < frames.len(),
        "{done} of {}",
        frames.len()
    );
    assert_eq!(
        lines("trajectory.txt"),
        done + 1,
        "a header and one pose a frame"
    );
    assert!(!out.join("eval.json").exists() && !out.join("errors.png").exists());
    let overlays = std::fs::read_dir(out.join("overlays")).unwrap().count();
    assert!(
        overlays <= done.div_ceil(10),
        "{overlays} overlays for {done} frames"
    );
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "mine"
    );
    // Outputs inside the recording would overwrite it: refused, the ground truth intact.
    let truth = std::fs::read(d.join("mav0/objects0/objects.json")).unwrap();
    let inside = bin()
        .arg("run")
        .arg(&d)
        .arg("--out")
        .arg(d.join("mav0/objects0"))
        .args(["--backend", "cpu"])
        .output()
        .unwrap();
    assert_error(&inside, &["inside the recording"]);
    assert_eq!(
        std::fs::read(d.join("mav0/objects0/objects.json")).unwrap(),
        truth
    );
    // A camera without frames: an error, not an empty run.
    let e = fresh_copy(&rec, "no-right-frames");
    keep_header_only(&e.join("mav0/cam1/data.csv"));
    assert_error(&run_on(&e), &["no stereo pairs", "0 in mav0/cam1/data.csv"]);
    // An IMU that ends early: the run goes on, and says so once.
    let f = fresh_copy(&rec, "short-imu");
    let csv = f.join("mav0/imu0/data.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let keep: Vec<&str> = text.lines().collect();
    std::fs::write(&csv, keep[..keep.len() / 2].join("\n") + "\n").unwrap();
    let r = run_on(&f);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert_eq!(err.matches("the IMU ends at").count(), 1, "{err}");
    // Timestamps in microseconds: the run goes on (nothing contradicts itself), and says
    // that the frames are 1000 times closer than the camera's rate.
    let g = fresh_copy(&rec, "microseconds");
    for csv in [
        "cam0/data.csv",
        "cam1/data.csv",
        "imu0/data.csv",
        "imu0/orientation.csv",
        "state_groundtruth_estimate0/data.csv",
    ] {
        let path = g.join("mav0").join(csv);
        let text = std::fs::read_to_string(&path).unwrap();
        let cut: Vec<String> = text
            .lines()
            .map(|l| match l.split_once(',') {
                Some((t, rest)) if !l.starts_with('#') => format!("{},{rest}", &t[..t.len() - 3]),
                _ => l.to_string(),
            })
            .collect();
        std::fs::write(&path, cut.join("\n") + "\n").unwrap();
    }
    let r = run_on(&g);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(r.status.success(), "{err}");
    assert!(err.contains("are the timestamps in nanoseconds?"), "{err}");
    // Cameras of two resolutions: refused before the first frame, naming both sensor.yaml
    // files (a review found only "image sizes differ: 640x480 and 320x240").
    let k = fresh_copy(&rec, "two-resolutions");
    let yaml = k.join("mav0/cam1/sensor.yaml");
    let text = std::fs::read_to_string(&yaml).unwrap();
    let line = text
        .lines()
        .find(|l| l.starts_with("resolution:"))
        .unwrap()
        .to_string();
    std::fs::write(&yaml, text.replace(&line, "resolution: [320, 240]")).unwrap();
    for command in ["run", "bench"] {
        let r = if command == "run" {
            run_on(&k)
        } else {
            bin().arg("bench").arg(&k).output().unwrap()
        };
        assert_error(
            &r,
            &[
                "mav0/cam0/sensor.yaml and ",
                "mav0/cam1/sensor.yaml: not a stereo pair",
                "image sizes differ",
                "and 320x240 (cam0, cam1)",
            ],
        );
    }
    // A left image of another size than its sensor.yaml's: the error names the image, its
    // size and the calibration's.
    let h = fresh_copy(&rec, "wrong-size");
    let mut lefts: Vec<PathBuf> = std::fs::read_dir(h.join("mav0/cam0/data"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    lefts.sort();
    let victim = &lefts[3];
    let img = image::open(victim).unwrap().to_luma8();
    let small = image::imageops::resize(&img, 600, img.height(), image::imageops::Nearest);
    small.save(victim).unwrap();
    let name = victim.file_name().unwrap().to_str().unwrap();
    let size = format!(
        "600x{}, where mav0/cam0/sensor.yaml gives a resolution of",
        img.height()
    );
    assert_error(&run_on(&h), &[name, &size]);
    // eval without the ground-truth objects: an error, not recall 1 over no object.
    std::fs::remove_file(e.join("mav0/objects0/objects.json")).unwrap();
    let r = bin().arg("eval").arg(&e).arg(&out).output().unwrap();
    assert_error(&r, &["objects0/objects.json", "missing"]);
    // eval without run outputs names the missing file.
    let empty = root().join("no-outputs");
    std::fs::create_dir_all(&empty).unwrap();
    let r = bin().arg("eval").arg(&rec).arg(&empty).output().unwrap();
    assert_error(&r, &["trajectory.txt"]);
}

#[test]
fn demo_simulates_runs_and_evaluates() {
    let r = run(&[
        "demo",
        "--scenario",
        "laboratory",
        "--seconds",
        "2",
        "--backend",
        "cpu",
    ]);
    let text = ok(&r);
    for needle in [
        "scenario laboratory (2 s, seed 0)",
        "frames 40 (",
        "trajectory ATE RMSE",
        "precision / recall / F",
        "centroid error",
        "axis error",
        "paper (Intel NUC)",
    ] {
        assert!(text.contains(needle), "{needle:?} not in\n{text}");
    }
}

/// Blurs frames `from..to` of both cameras of the recording in `d`, as by focus hunting.
fn blur_frames(d: &Path, from: usize, to: usize) {
    for cam in ["cam0", "cam1"] {
        let mut frames: Vec<PathBuf> = std::fs::read_dir(d.join(format!("mav0/{cam}/data")))
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        frames.sort();
        for p in &frames[from..to] {
            let img = image::open(p).unwrap().to_luma8();
            image::imageops::blur(&img, 4.0).save(p).unwrap();
        }
    }
}

/// The paper's Fig. 11: through a long blurry stretch the vision stages are skipped and the
/// EKF runs on the IMU alone; when the images sharpen, ICP re-locks onto the map and the
/// trajectory comes back to the truth.
#[test]
fn after_a_blurry_stretch_icp_relocks() {
    let rec = recording("laboratory", "6");
    let d = root().join("blurry-stretch");
    let _ = std::fs::remove_dir_all(&d);
    copy_dir(&rec, &d);
    // Frames 50..80 (1.5 s) of both cameras blurred as by focus hunting.
    let (from, to) = (50, 80);
    blur_frames(&d, from, to);
    let out = replay(&d, "blurry-stretch-out", "cpu", &[]);
    let r = reports(&out);
    let accepted = |f: &serde_json::Value| f["icp"]["outcome"] == "accepted";
    // The stretch is found blurry (all but its first frames, while the reference adapts) and
    // skipped.
    let blurry = r[from..to]
        .iter()
        .filter(|f| f["blur"]["blurry"] == true)
        .count();
    assert!(blurry >= to - from - 2, "{blurry} blurry of {}", to - from);
    assert!(r[from..to]
        .iter()
        .all(|f| !accepted(f) || f["blur"]["blurry"] == false));
    // ICP re-locks within a few frames after it, and the trajectory is as good as without
    // the stretch.
    let relock = r[to..].iter().position(accepted).expect("ICP re-locks");
    assert!(relock < 5, "re-locked {relock} frames after the stretch");
    let e = eval(&d, &out);
    let clean = eval(&rec, &replay(&rec, "lab6-clean", "cpu", &[]));
    let (a, b) = (
        e["ate_rmse"].as_f64().unwrap(),
        clean["ate_rmse"].as_f64().unwrap(),
    );
    eprintln!("re-locked {relock} frames after; ATE {a} m with the stretch, {b} m without");
    assert!(
        a < 0.02 && a < 3.0 * b,
        "ATE {a} m with the stretch, {b} m without"
    );
}

/// A simulated loss past the recording's last pair says that nothing was simulated, on the
/// GPU and on the CPU, and changes nothing.
#[test]
fn a_gpu_loss_past_the_last_pair_says_it_simulated_nothing() {
    let rec = recording("laboratory", "3");
    let backends: &[&str] = if has_gpu() { &["cpu", "gpu"] } else { &["cpu"] };
    for backend in backends {
        let out = root().join(format!("loss-past-{backend}"));
        let r = run_command(&rec, &out, backend)
            .env("AEROGRASP_GPU_LOSS_AT_FRAME", "100000")
            .output()
            .unwrap();
        ok(&r);
        let stderr = String::from_utf8_lossy(&r.stderr);
        let pairs = reports(&out).len();
        assert!(
            stderr.contains(&format!(
                "AEROGRASP_GPU_LOSS_AT_FRAME=100000: the recording has {pairs} pairs (0..{pairs}), so no loss was simulated"
            )),
            "{backend}: {stderr}"
        );
        assert!(reports(&out)
            .iter()
            .all(|f| f["faults"] == serde_json::json!([])));
    }
}

/// Losing the GPU mid-run (simulated through the engine, `AEROGRASP_GPU_LOSS_AT_FRAME`) does
/// not stop the loop: the first frame that needs the GPU after the loss reports the fault and
/// keeps the EKF's IMU prediction, the pipeline rebuilds its engine on the CPU, and ICP locks
/// again at once. Up to the fault the outputs are the CPU's, byte for byte.
#[test]
fn losing_the_gpu_mid_run_falls_back_to_the_cpu_and_goes_on() {
    if !has_gpu() {
        return;
    }
    let rec = recording("laboratory", "3");
    let cpu = replay(&rec, "lost-cpu", "cpu", &[]);
    let out = root().join("lost-gpu");
    let at = 30;
    let r = run_command(&rec, &out, "gpu")
        .env("AEROGRASP_GPU_LOSS_AT_FRAME", at.to_string())
        .output()
        .unwrap();
    let text = ok(&r);
    let faulty: Vec<serde_json::Value> = reports(&out)
        .into_iter()
        .filter(|f| f["faults"] != serde_json::json!([]))
        .collect();
    assert_eq!(faulty.len(), 1, "one frame reports the fault");
    let k = faulty[0]["frame"].as_u64().unwrap() as usize;
    // The first frame at or after the loss that reaches the vision stages (a blurry one does
    // not).
    assert!((at..at + 10).contains(&k), "fault at frame {k}");
    assert_eq!(faulty[0]["faults"].as_array().unwrap().len(), 1);
    let fault = faulty[0]["faults"][0].as_str().unwrap();
    assert!(fault.contains("device lost (simulated)"), "{fault}");
    assert_eq!(faulty[0]["icp"]["outcome"], "not_run");
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(
        stderr.contains(&format!(
            "aerograsp: warning: frame {k}: GPU error: device lost"
        )),
        "{stderr}"
    );
    assert!(
        text.contains(&format!("on cpu (the GPU failed at frame {k})")),
        "{text}"
    );
    // Before the fault: the CPU's lines.
    let lines = |d: &Path| -> Vec<String> {
        std::fs::read_to_string(d.join("frames.jsonl"))
            .unwrap()
            .lines()
            .map(str::to_owned)
            .collect()
    };
    let (a, b) = (lines(&cpu), lines(&out));
    assert_eq!(a.len(), b.len());
    assert_eq!(a[..k], b[..k]);
    // After it: on the CPU, locked again within two frames, as good a trajectory.
    let after = reports(&out);
    let relock = after[k + 1..]
        .iter()
        .position(|f| f["icp"]["outcome"] == "accepted")
        .expect("ICP locks again");
    assert!(relock <= 2, "locked {relock} frames after the fault");
    let (e, c) = (eval(&rec, &out), eval(&rec, &cpu));
    let (e, c) = (
        e["ate_rmse"].as_f64().unwrap(),
        c["ate_rmse"].as_f64().unwrap(),
    );
    assert!(
        e < 1.5 * c + 0.005,
        "ATE {e} m after the fault, {c} m without"
    );
}

/// Ten seconds of blurry frames (the robustness issue's case) do not stop the loop: every one is
/// reported blurry with its metric, the EKF runs on the IMU alone (its position σ grows, ICP does
/// not run), and when the images sharpen the vision stages come back: ICP is accepted again
/// within a few frames and candidates are found. After 10 s on the IMU the pose has drifted
/// (measured: position σ 0.023 -> 1.45 m, ATE 0.53 m over the flight; ICP accepted again 3
/// frames after the stretch): ICP re-locks onto the clouds seen from the drifted pose, not
/// onto the map from before the stretch (no global relocalisation).
#[test]
fn ten_seconds_of_blurry_frames_keep_the_loop_running() {
    let rec = recording("laboratory", "13");
    let d = root().join("blurry-10s");
    let _ = std::fs::remove_dir_all(&d);
    copy_dir(&rec, &d);
    let (from, to) = (40, 240);
    blur_frames(&d, from, to);
    let out = replay(&d, "blurry-10s-out", "cpu", &[]);
    let r = reports(&out);
    assert_eq!(r.len(), 260);
    let blurry = |f: &serde_json::Value| f["blur"]["blurry"] == true;
    let n = r[from..to].iter().filter(|f| blurry(f)).count();
    assert!(n >= to - from - 5, "{n} blurry of {}", to - from);
    for f in &r[from..to] {
        assert!(
            f["blur"]["ratio"].as_f64().is_some_and(f64::is_finite),
            "{f}"
        );
        if blurry(f) {
            assert_eq!(f["icp"]["outcome"], "not_run");
            assert_eq!(f["corners"], 0);
        }
    }
    let sigma = |f: &serde_json::Value| {
        f["pose"]["position_covariance"][0][0]
            .as_f64()
            .unwrap()
            .sqrt()
    };
    let (s0, s1) = (sigma(&r[from + 5]), sigma(&r[to - 1]));
    assert!(
        s1 > 10.0 * s0 && s1 > 0.3,
        "position σ {s0} m -> {s1} m on the IMU alone"
    );
    let accepted = |f: &serde_json::Value| f["icp"]["outcome"] == "accepted";
    let relock = r[to..].iter().position(accepted).expect("ICP runs again");
    assert!(relock < 6, "accepted {relock} frames after the stretch");
    let sharp_after = r[to..].iter().filter(|f| !blurry(f)).count();
    let accepted_after = r[to..].iter().filter(|f| accepted(f)).count();
    assert!(
        2 * accepted_after >= sharp_after,
        "{accepted_after} of {sharp_after} sharp frames accepted after the stretch"
    );
    assert!(sigma(&r[r.len() - 1]) < 0.05, "{}", sigma(&r[r.len() - 1]));
    assert!(!r[r.len() - 1]["candidates"].as_array().unwrap().is_empty());
    // The drift of 10 s on the IMU, bounded: an EKF that diverged would be metres off.
    let ate = eval(&d, &out)["ate_rmse"].as_f64().unwrap();
    eprintln!(
        "σ {s0} -> {s1} m; accepted {relock} frames after; {accepted_after} of {sharp_after} \
         sharp frames accepted after; ATE {ate} m"
    );
    assert!(ate < 1.0, "ATE {ate} m");
}

/// Removes from camera `cam` of the recording in `d` the frames whose index `keep` refuses,
/// from its `data.csv` and its folder, as a camera that dropped them.
fn drop_frames(d: &Path, cam: &str, keep: impl Fn(usize) -> bool) {
    let csv = d.join(format!("mav0/{cam}/data.csv"));
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let mut out = format!("{}\n", lines.next().unwrap());
    for (i, line) in lines.enumerate() {
        if keep(i) {
            out += line;
            out += "\n";
        } else {
            let name = line.split(',').nth(1).unwrap().trim();
            std::fs::remove_file(d.join(format!("mav0/{cam}/data/{name}"))).unwrap();
        }
    }
    std::fs::write(&csv, out).unwrap();
}

/// Missing right frames do not stop the loop. One right frame in four dropped: its left frame
/// pairs with the right frame next to it (50 ms away, within `camera.max_stereo_offset_s`,
/// compensated by the EKF's motion) and the flight goes on as well as without. The right camera
/// dying for the last second: its left frames are too far from any right frame, each is skipped
/// with its offset as the reason and the EKF runs on the IMU, the run completes.
#[test]
fn missing_right_frames_keep_the_loop_running() {
    let rec = recording("laboratory", "3");
    let clean = eval(&rec, &replay(&rec, "drop-clean", "cpu", &[]));
    let d = root().join("drop-right");
    let _ = std::fs::remove_dir_all(&d);
    copy_dir(&rec, &d);
    drop_frames(&d, "cam1", |i| i % 4 != 2);
    let out = replay(&d, "drop-right-out", "cpu", &[]);
    let r = reports(&out);
    assert_eq!(r.len(), 60);
    let accepted = r
        .iter()
        .filter(|f| f["icp"]["outcome"] == "accepted")
        .count();
    assert!(accepted >= 35, "{accepted} of 60 accepted");
    let (a, b) = (
        eval(&d, &out)["ate_rmse"].as_f64().unwrap(),
        clean["ate_rmse"].as_f64().unwrap(),
    );
    eprintln!("{accepted} of 60 accepted; ATE {a} m with dropped frames, {b} m without");
    assert!(
        a < 2.0 * b + 0.01,
        "ATE {a} m with dropped frames, {b} m without"
    );

    let d = root().join("dead-right");
    let _ = std::fs::remove_dir_all(&d);
    copy_dir(&rec, &d);
    drop_frames(&d, "cam1", |i| i < 40);
    let out = replay(&d, "dead-right-out", "cpu", &[]);
    let r = reports(&out);
    assert_eq!(r.len(), 60);
    for f in &r[42..] {
        let reason = f["icp"]["reason"].as_str().unwrap_or("");
        assert!(
            f["blur"]["blurry"] == true || reason.starts_with("stereo offset"),
            "{}",
            f["icp"]
        );
    }
    assert!(r[..40].iter().any(|f| f["icp"]["outcome"] == "accepted"));
}

/// An IMU sample the pipeline refuses (a reading far beyond any IMU's range, which the file
/// reader takes as a number) does not stop `run`: the sample changes nothing, the next frame
/// lists it in `faults` and stderr says so.
#[test]
fn a_refused_imu_sample_is_reported_and_the_run_goes_on() {
    let rec = recording("laboratory", "3");
    let d = root().join("wild-imu");
    let _ = std::fs::remove_dir_all(&d);
    copy_dir(&rec, &d);
    let csv = d.join("mav0/imu0/data.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_owned).collect();
    let mut cells: Vec<String> = lines[101].split(',').map(str::to_owned).collect();
    let t_ns = cells[0].clone();
    cells[4] = "5000".into();
    lines[101] = cells.join(",");
    std::fs::write(&csv, lines.join("\n") + "\n").unwrap();
    let out = root().join("wild-imu-out");
    let r = run_command(&d, &out, "cpu").output().unwrap();
    ok(&r);
    let listed: Vec<(u64, String)> = reports(&out)
        .iter()
        .flat_map(|f| {
            let k = f["frame"].as_u64().unwrap();
            f["faults"]
                .as_array()
                .unwrap()
                .iter()
                .map(move |x| (k, x.as_str().unwrap().to_owned()))
                .collect::<Vec<_>>()
        })
        .collect();
    assert_eq!(listed.len(), 1, "{listed:?}");
    let (k, fault) = &listed[0];
    assert!(
        fault.starts_with("IMU sample refused: ") && fault.contains(&format!("{t_ns} ns")),
        "{fault}"
    );
    let stderr = String::from_utf8_lossy(&r.stderr);
    assert!(
        stderr.contains(&format!(
            "aerograsp: warning: frame {k}: IMU sample refused"
        )),
        "{stderr}"
    );
    assert_eq!(reports(&out).len(), 60);
}

/// `train` writes the same model file twice for one seed; `run --model` labels the candidates
/// (the same labels on both backends), `frames.jsonl` carries each view's probabilities,
/// `eval` scores the labels (Table 2's layout); a cut or foreign model is one clear error.
#[test]
fn train_run_model_and_eval_labels() {
    let train = |name: &str| {
        let path = root().join(name);
        let r = bin()
            .args([
                "train",
                "--views",
                "2",
                "--scene-frames",
                "1",
                "--words",
                "24",
            ])
            .args(["--seed", "5", "--out"])
            .arg(&path)
            .output()
            .unwrap();
        let text = ok(&r);
        assert!(
            text.contains("objects 17 classes, categories 6 classes"),
            "{text}"
        );
        path
    };
    let (a, b) = (train("model-a.json"), train("model-b.json"));
    let bytes = std::fs::read(&a).unwrap();
    assert_eq!(
        bytes,
        std::fs::read(&b).unwrap(),
        "one seed, one model file"
    );

    let rec = recording("laboratory", "3");
    let model = a.to_str().unwrap();
    let mut backends = vec!["cpu"];
    if has_gpu() {
        backends.push("gpu");
    }
    let mut labels = Vec::new();
    for backend in backends {
        let out = replay(
            &rec,
            &format!("labelled-{backend}"),
            backend,
            &["--model", model],
        );
        let objects: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("objects.json")).unwrap()).unwrap();
        let list = objects["objects"].as_array().unwrap();
        assert!(!list.is_empty());
        for o in list {
            for key in ["label", "category", "confidence", "rejected", "views"] {
                assert!(!o[key].is_null(), "{key} missing in {o}");
            }
            let c = o["confidence"].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&c), "{o}");
        }
        // Views carry one probability list per classifier (17 and 6 classes), summing to 1.
        // A report carries a candidate's probabilities only in the frame that described it
        // (not again in the blurry frames after it), so that they add up to its views.
        let mut views = 0;
        let mut per_id: std::collections::BTreeMap<u64, (u64, Vec<f64>, Vec<f64>)> =
            Default::default();
        for r in reports(&out) {
            for c in r["candidates"].as_array().unwrap() {
                let p = c["recognition"]["frame_probabilities"].as_array().unwrap();
                if p.is_empty() {
                    continue;
                }
                views += 1;
                assert_eq!(p.len(), 2);
                for (list, n) in p.iter().zip([17, 6]) {
                    let v: Vec<f64> = list
                        .as_array()
                        .unwrap()
                        .iter()
                        .map(|x| x.as_f64().unwrap())
                        .collect();
                    assert_eq!(v.len(), n);
                    assert!((v.iter().sum::<f64>() - 1.0).abs() < 1e-6, "{v:?}");
                    let e = per_id.entry(c["id"].as_u64().unwrap()).or_insert((
                        0,
                        vec![0.0; 17],
                        vec![0.0; 6],
                    ));
                    if n == 17 {
                        e.0 += 1;
                    }
                    let sums = if n == 17 { &mut e.1 } else { &mut e.2 };
                    for (a, b) in sums.iter_mut().zip(&v) {
                        *a += b;
                    }
                }
            }
        }
        assert!(views > 0, "no candidate was ever wholly in view");
        // Each object's views and label follow from those probabilities: rejected when the
        // mean of "not an object" (the last class) exceeds the default
        // `recognition.reject_probability` (0.8), else the most probable category and then
        // the most probable object of that category (`recognition.label_within_category`),
        // each probability weighted by the height cue (the defaults, the model's heights and
        // the candidate's height in the last report).
        let model_json: serde_json::Value = serde_json::from_slice(&bytes).unwrap();
        let lead = &model_json["classifiers"][0];
        let cats = &model_json["classifiers"][1];
        assert_eq!(lead["granularity"], "objects");
        assert_eq!(cats["granularity"], "categories");
        let strings = |v: &serde_json::Value| -> Vec<String> {
            v.as_array()
                .unwrap()
                .iter()
                .map(|c| c.as_str().unwrap().to_string())
                .collect()
        };
        let heights = |v: &serde_json::Value| -> Vec<Vec<f64>> {
            v.as_array()
                .unwrap()
                .iter()
                .map(|h| {
                    h.as_array()
                        .unwrap()
                        .iter()
                        .map(|x| x.as_f64().unwrap())
                        .collect()
                })
                .collect()
        };
        let class_names = strings(&lead["classes"]);
        let category_of = strings(&lead["categories"]);
        let category_names = strings(&cats["classes"]);
        let class_heights = heights(&lead["heights"]);
        let category_heights = heights(&cats["heights"]);
        // The model knows each object's category, one the categories classifier tells.
        assert_eq!(category_of.len(), 17);
        assert_eq!(category_of[16], "not_an_object");
        assert!(category_of[..16]
            .iter()
            .all(|c| category_names[..5].contains(c)));
        assert_eq!(class_heights.len(), 17);
        assert!(class_heights[..16]
            .iter()
            .all(|h| h.len() == 1 && h[0] > 0.005));
        assert!(class_heights[16].is_empty());
        let mut height_of = std::collections::BTreeMap::new();
        for r in reports(&out) {
            for c in r["candidates"].as_array().unwrap() {
                height_of.insert(c["id"].as_u64().unwrap(), c["height"].as_f64().unwrap());
            }
        }
        let mut kept = 0;
        for o in list {
            let n = o["views"].as_u64().unwrap();
            let Some((seen, sum, category_sum)) = per_id.get(&o["id"].as_u64().unwrap()) else {
                assert_eq!(n, 0, "{o}");
                continue;
            };
            assert_eq!(*seen, n, "views of {o}");
            let mean: Vec<f64> = sum.iter().map(|s| s / n as f64).collect();
            let rejected = o["rejected"].as_bool().unwrap();
            let reject = aerograsp::pipeline::config::Config::default()
                .recognition
                .reject_probability;
            assert_eq!(rejected, mean[16] > reject, "{o}: {mean:?}");
            let c = o["confidence"].as_f64().unwrap();
            if rejected {
                assert_eq!(o["label"], "not_an_object");
                assert!((c - mean[16]).abs() < 1e-9, "{o}: {mean:?}");
            } else {
                kept += 1;
                assert_ne!(o["category"], "not_an_object");
                let h = height_of[&o["id"].as_u64().unwrap()];
                let cue = |of: &[f64]| {
                    aerograsp::stages::recognition::height_log_likelihood(h, of, 0.025, 0.28)
                };
                let argmax = |w: &[(usize, f64)]| {
                    w.iter().fold(w[0], |b, &x| if x.1 > b.1 { x } else { b }).0
                };
                let category: Vec<(usize, f64)> = (0..5)
                    .map(|k| (k, category_sum[k].ln() + cue(&category_heights[k])))
                    .collect();
                let chosen = &category_names[argmax(&category)];
                assert_eq!(o["category"], chosen.as_str(), "{o}");
                let weighted: Vec<(usize, f64)> = (0..16)
                    .filter(|&k| category_of[k] == *chosen)
                    .map(|k| (k, mean[k].ln() + cue(&class_heights[k])))
                    .collect();
                let best = argmax(&weighted);
                assert_eq!(o["label"], class_names[best].as_str(), "{o}: {mean:?}");
                assert!((c - mean[best]).abs() < 1e-9, "{o}: {mean:?}");
            }
        }
        assert!(kept > 0, "every object rejected");
        let e = eval(&rec, &out);
        let r = &e["recognition"];
        for g in ["objects", "categories"] {
            let p = r[g]["precision"].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&p), "{r}");
        }
        labels.push(objects);
    }
    if labels.len() == 2 {
        assert_eq!(labels[0], labels[1], "the backends label alike");
    }

    // The per-frame budget: at most `recognition.max_per_frame` candidates described a frame
    // (the default, 2, and 1), those with the fewest views first; with no budget (0) more
    // than 4 (this recording has 5 or more candidates in view at once).
    let described = |out: &Path| -> Vec<Vec<(u64, u64)>> {
        reports(out)
            .iter()
            .map(|r| {
                r["candidates"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .filter(|c| {
                        !c["recognition"]["frame_probabilities"]
                            .as_array()
                            .unwrap()
                            .is_empty()
                    })
                    .map(|c| {
                        (
                            c["id"].as_u64().unwrap(),
                            c["recognition"]["views"].as_u64().unwrap(),
                        )
                    })
                    .collect()
            })
            .collect()
    };
    let cpu = root().join("labelled-cpu");
    let most = |d: &[Vec<(u64, u64)>]| d.iter().map(Vec::len).max().unwrap_or(0);
    assert_eq!(most(&described(&cpu)), 2);
    // `run --model` on the CPU with the budget `cap`.
    let budget = |cap: u32| {
        let name = format!("labelled-budget-{cap}");
        let cfg = root().join(format!("{name}.toml"));
        std::fs::write(&cfg, format!("[recognition]\nmax_per_frame = {cap}\n")).unwrap();
        let config = cfg.to_str().unwrap().to_string();
        replay(&rec, &name, "cpu", &["--model", model, "--config", &config])
    };
    let out = budget(1);
    let d = described(&out);
    assert_eq!(most(&d), 1);
    // In turn: the described candidate had the fewest views (then the lowest id) of the frame's
    // candidates wholly in view.
    for (r, chosen) in reports(&out).iter().zip(&d) {
        let Some(&(id, views)) = chosen.first() else {
            continue;
        };
        for c in r["candidates"].as_array().unwrap() {
            let other = c["id"].as_u64().unwrap();
            if other == id
                || c["in_view"] != serde_json::Value::Bool(true)
                || c["hull"].as_array().unwrap().len() < 3
            {
                continue;
            }
            let key = (c["recognition"]["views"].as_u64().unwrap(), other);
            assert!(
                key > (views - 1, id),
                "{other} {key:?} before {id} ({views} views)"
            );
        }
    }
    let ids: std::collections::BTreeSet<u64> = d.iter().flatten().map(|&(id, _)| id).collect();
    assert!(ids.len() >= 2, "only {ids:?} described");
    assert!(
        most(&described(&budget(0))) > 4,
        "the recording has 5+ candidates in view"
    );

    // A bad --out is refused before any rendering: a missing folder, a device.
    for (out, needle) in [
        (
            root().join("no-such-folder/m.json"),
            "folder does not exist",
        ),
        (PathBuf::from("/dev/null"), "not a plain file"),
    ] {
        let r = bin().arg("train").arg("--out").arg(&out).output().unwrap();
        assert_error(&r, &[needle]);
    }

    // A model cut short, of another version, or not a model: one error naming the file.
    let bad = root().join("model-bad.json");
    let out = root().join("labelled-bad");
    let text = String::from_utf8(bytes).unwrap();
    for (content, needle) in [
        (text[..text.len() / 3].to_string(), "cut short"),
        (
            text.replacen("\"version\":2", "\"version\":7", 1),
            "model version 7",
        ),
        ("{\"format\": \"x\"}".to_string(), "not an aerograsp model"),
    ] {
        std::fs::write(&bad, content).unwrap();
        let r = bin()
            .arg("run")
            .arg(&rec)
            .arg("--out")
            .arg(&out)
            .args(["--model", bad.to_str().unwrap()])
            .output()
            .unwrap();
        assert_error(&r, &["model-bad.json", needle]);
    }
}

/// `bench` on a few simulated pairs: the table, the JSON (per backend, per stage, medians
/// between their extremes) and the chart; on a GPU both backends, their speed-up and
/// identical reports; a recording's folder too; bad options fail before the measurement.
#[test]
fn bench_times_the_stages_on_each_backend() {
    let dir = root().join("bench");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (json, png) = (dir.join("bench.json"), dir.join("bench.png"));
    let backend = if has_gpu() { "both" } else { "cpu" };
    let out = ok(&bin()
        .args([
            "bench",
            "--frames",
            "5",
            "--backend",
            backend,
            "--scenario",
            "laboratory",
        ])
        .arg("--json")
        .arg(&json)
        .arg("--plot")
        .arg(&png)
        .output()
        .unwrap());
    assert!(
        out.contains("simulated laboratory, seed 0 (640x480)"),
        "{out}"
    );
    assert!(out.contains("cpu: 5 pairs"), "{out}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let backends = r["backends"].as_array().unwrap();
    assert_eq!(backends.len(), if has_gpu() { 2 } else { 1 });
    for b in backends {
        assert_eq!(b["frames"], 5);
        let vision = b["vision_frames"].as_u64().unwrap();
        assert!((1..=5).contains(&vision), "{b}");
        assert!(b["fps"].as_f64().unwrap() > 0.0);
        let stages = b["stages"].as_array().unwrap();
        let names: Vec<&str> = stages.iter().map(|s| s[0].as_str().unwrap()).collect();
        for n in [
            "blur",
            "rectify",
            "corners",
            "matching",
            "icp",
            "map",
            "candidates",
            "total",
        ] {
            assert!(names.contains(&n), "{n} missing: {names:?}");
        }
        for s in stages {
            let (med, min, max) = (
                s[1]["median_ms"].as_f64().unwrap(),
                s[1]["min_ms"].as_f64().unwrap(),
                s[1]["max_ms"].as_f64().unwrap(),
            );
            assert!(min <= med && med <= max && min >= 0.0, "{s}");
        }
        let total = stages.iter().find(|s| s[0] == "total").unwrap()[1]["median_ms"]
            .as_f64()
            .unwrap();
        let corners = stages.iter().find(|s| s[0] == "corners").unwrap()[1]["median_ms"]
            .as_f64()
            .unwrap();
        assert!(corners > 0.0 && corners < total, "{b}");
    }
    if has_gpu() {
        assert_eq!(r["identical"], true, "{r}");
        assert!(
            out.contains("reports identical on both backends: yes"),
            "{out}"
        );
        let speedup = r["speedup"].as_array().unwrap();
        assert!(speedup
            .iter()
            .any(|s| s[0] == "fps" && s[1].as_f64().unwrap() > 0.0));
    } else {
        assert_eq!(r["identical"], serde_json::Value::Null);
    }
    let chart = image::open(&png).unwrap();
    assert_eq!((chart.width(), chart.height()), (1000, 500));

    // A recording's folder, read into memory first.
    let rec = recording("laboratory", "0.5");
    let out = ok(&bin()
        .args(["bench", "--frames", "3", "--backend", "cpu"])
        .arg(&rec)
        .output()
        .unwrap());
    assert!(
        out.contains("recording ") && out.contains("cpu: 3 pairs"),
        "{out}"
    );

    // Bad options: one clear error, nothing measured.
    let missing = dir.join("no-such-folder").join("b.json");
    let e = bin()
        .args(["bench", "--backend", "cpu", "--json"])
        .arg(&missing)
        .output()
        .unwrap();
    assert_error(&e, &["b.json", "its folder does not exist"]);
    let e = bin()
        .args(["bench", "--backend", "cpu", "--plot"])
        .arg(&dir)
        .output()
        .unwrap();
    assert_error(&e, &["is a folder"]);
    for bad in [
        ["--frames", "0"],
        ["--frames", "2001"],
        ["--backend", "fpga"],
    ] {
        let e = run(&["bench", bad[0], bad[1]]);
        assert!(!e.status.success());
        let err = String::from_utf8_lossy(&e.stderr);
        assert!(err.contains(bad[1]) && !err.contains("panicked"), "{err}");
    }
    let e = bin()
        .args(["bench", "--frames", "2"])
        .arg(dir.join("nothing"))
        .output()
        .unwrap();
    assert_error(&e, &["nothing"]);
    // The chart is a PNG; one path for both outputs is refused; both before the measurement.
    let e = bin()
        .args(["bench", "--plot"])
        .arg(dir.join("chart.jpg"))
        .output()
        .unwrap();
    assert_error(&e, &["chart.jpg", ".png"]);
    let same = dir.join("same.png");
    let e = bin()
        .args(["bench", "--json"])
        .arg(&same)
        .arg("--plot")
        .arg(dir.join(".").join("same.png"))
        .output()
        .unwrap();
    assert_error(&e, &["same.png", "both --json and --plot"]);
    assert!(!same.exists());
    // The chart replaces an existing file whole.
    std::fs::write(&same, b"old").unwrap();
    ok(&bin()
        .args([
            "bench",
            "--frames",
            "2",
            "--backend",
            "cpu",
            "--scenario",
            "laboratory",
            "--plot",
        ])
        .arg(&same)
        .output()
        .unwrap());
    assert!(image::open(&same).is_ok());
    // A pair that never reaches the vision stages: said so, no stage times.
    let out = ok(&run(&[
        "bench",
        "--frames",
        "1",
        "--backend",
        "cpu",
        "--scenario",
        "laboratory",
    ]));
    assert!(
        out.contains("none reached the vision stages") && !out.contains("stage [ms]"),
        "{out}"
    );
}

/// `run` refuses `--frames 0` and a recording whose IMU file holds no samples, naming it.
#[test]
fn run_refuses_no_frames_and_an_empty_imu() {
    let rec = recording("laboratory", "0.5");
    let e = bin()
        .arg("run")
        .arg(&rec)
        .args(["--out", "/nonexistent/x", "--frames", "0"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&e.stderr);
    assert!(
        !e.status.success() && err.contains("--frames") && err.contains(">= 1"),
        "{err}"
    );
    let copy = fresh_copy(&rec, "rec-empty-imu");
    keep_header_only(&copy.join("mav0/imu0/data.csv"));
    let out = root().join("run-empty-imu");
    let e = bin()
        .arg("run")
        .arg(&copy)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_error(&e, &["imu0/data.csv", "no IMU samples"]);
}
