//! `examples/c/replay.c`, compiled with gcc against the static library, replays a simulated
//! recording through the C ABI: its reports and objects equal, byte for byte, those of the
//! Rust `Pipeline` driven the way `aerograsp run` drives it, on the CPU and (with the `gpu`
//! feature) on the GPU.

use std::path::{Path, PathBuf};
use std::process::Command;

use aerograsp::formats::euroc::{pair_frames, read_recording};
use aerograsp::formats::results::{object_records, objects_json, report_json};
use aerograsp::pipeline::{Config, Pipeline};
use aerograsp::Backend;
use aerograsp_sim::{simulate, Scenario, SimParams};

/// The static library cargo built with this test: beside the test binary (`target/<profile>/
/// deps/`, where `cargo test` leaves it), else in `target/<profile>/` (after `cargo build`);
/// the newer when both exist.
fn static_library() -> PathBuf {
    let exe = std::env::current_exe().expect("test binary path");
    let deps = exe.parent().expect("target/<profile>/deps");
    let candidates = [
        deps.to_path_buf(),
        deps.parent().unwrap_or(deps).to_path_buf(),
    ];
    let found = candidates
        .iter()
        .map(|d| d.join("libaerograsp_capi.a"))
        .filter_map(|p| Some((std::fs::metadata(&p).ok()?.modified().ok()?, p)))
        .max();
    match found {
        Some((_, p)) => p,
        None => panic!(
            "libaerograsp_capi.a is in none of {candidates:?}: cargo builds it with the crate"
        ),
    }
}

fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aerograsp-capi-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch folder");
    d
}

/// What the Rust pipeline reports for `dataset`: one JSON line per pair, then objects.json.
fn rust_replay(dataset: &Path, gyro_ahead: bool) -> (Vec<String>, String) {
    let rec = read_recording(dataset).expect("recording");
    let imu = rec.pipeline_imu().expect("imu");
    let mut p = Pipeline::new(Config::default(), Backend::Cpu, &rec.stereo_calibration())
        .expect("pipeline");
    let mut lines = Vec::new();
    let mut next = 0;
    for pair in pair_frames(&rec.cam0.frames, &rec.cam1.frames) {
        let (tl, tr) = (
            rec.cam0.frames[pair.left].t_ns,
            rec.cam1.frames[pair.right].t_ns,
        );
        while let Some(s) = imu.get(next).filter(|s| s.t_ns <= tl) {
            p.push_imu(*s).expect("imu sample");
            next += 1;
        }
        if gyro_ahead {
            // As `aerograsp run`: the samples not pushed yet, up to 50 ms past the later
            // capture.
            let until = tl.max(tr) + 50_000_000;
            let ahead: Vec<_> = imu[next..]
                .iter()
                .take_while(|s| s.t_ns <= until)
                .copied()
                .collect();
            p.push_gyro_ahead(&ahead).expect("gyro ahead");
        }
        let l = rec.load_frame(0, pair.left).expect("left");
        let r = rec.load_frame(1, pair.right).expect("right");
        let report = p.push_stereo(&l, &r, tl, tr).expect("pair");
        lines.push(report_json(&report).expect("json"));
    }
    (
        lines,
        objects_json(&object_records(p.candidates())).expect("objects"),
    )
}

/// Builds `examples/c/replay.c` into `dir` against the static library.
fn build_replay(dir: &Path) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let lib = static_library();
    let exe = dir.join("replay");
    let out = Command::new("gcc")
        .args(["-O2", "-Wall", "-Wextra", "-Werror", "-std=c11", "-I"])
        .arg(root.join("capi/include"))
        .arg(root.join("examples/c/replay.c"))
        .arg(&lib)
        .args(["-lm", "-lpthread", "-ldl", "-o"])
        .arg(&exe)
        .output()
        .expect("gcc runs (install gcc)");
    assert!(
        out.status.success(),
        "gcc failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    exe
}

/// Runs the C replay of `dataset` on each backend and compares its reports and objects with
/// the Rust pipeline's `lines` and `objects`.
fn c_equals(
    exe: &Path,
    dir: &Path,
    dataset: &Path,
    backends: &[&str],
    lines: &[String],
    objects: &str,
) {
    for &backend in backends {
        let reports = dir.join(format!("reports-{backend}.jsonl"));
        let run = Command::new(exe)
            .arg(dataset)
            .args(["--backend", backend, "--reports"])
            .arg(&reports)
            .output()
            .expect("replay runs");
        let stderr = String::from_utf8_lossy(&run.stderr);
        if backend == "gpu"
            && !run.status.success()
            && stderr.contains("adapter")
            && std::env::var_os("AEROGRASP_REQUIRE_GPU").is_none()
        {
            eprintln!("no GPU adapter (set AEROGRASP_REQUIRE_GPU=1 to fail): {stderr}");
            continue;
        }
        assert!(run.status.success(), "replay --backend {backend}: {stderr}");
        assert_eq!(
            String::from_utf8_lossy(&run.stdout),
            objects,
            "objects on {backend}"
        );
        let got = std::fs::read_to_string(&reports).expect("reports");
        let got: Vec<&str> = got.lines().collect();
        assert_eq!(got.len(), lines.len(), "reports on {backend}");
        for (i, (g, want)) in got.iter().zip(lines).enumerate() {
            assert_eq!(g, want, "report of pair {i} on {backend}");
        }
    }
}

#[test]
fn c_replay_equals_the_rust_pipeline() {
    let dir = scratch("c-example");
    let dataset = dir.join("rec");
    let params = SimParams {
        seconds: 3.0,
        ..SimParams::new(Scenario::Laboratory)
    };
    simulate(&params, &dataset).expect("simulated recording");
    let exe = build_replay(&dir);
    let (lines, objects) = rust_replay(&dataset, true);
    assert!(lines.len() >= 50, "{} pairs", lines.len());
    assert!(
        objects.matches("\"id\"").count() >= 2,
        "the short laboratory run finds objects:\n{objects}"
    );
    let mut backends = vec!["cpu"];
    if cfg!(feature = "gpu") {
        backends.push("gpu");
    }
    c_equals(&exe, &dir, &dataset, &backends, &lines, &objects);
    let _ = std::fs::remove_dir_all(&dir);
}

/// In flight the right camera turns by the gyro's integral between the captures, from the
/// samples given ahead (`ag_push_gyro_ahead`): the C replay gives them as `aerograsp run` does,
/// and its reports are the Rust pipeline's with them, not without.
#[test]
fn c_replay_gives_the_gyro_ahead_in_flight() {
    let dir = scratch("c-example-flight");
    let dataset = dir.join("rec");
    let params = SimParams {
        seconds: 2.0,
        ..SimParams::new(Scenario::Street2)
    };
    simulate(&params, &dataset).expect("simulated recording");
    let exe = build_replay(&dir);
    let (lines, objects) = rust_replay(&dataset, true);
    let (without, _) = rust_replay(&dataset, false);
    assert!(lines.len() >= 30, "{} pairs", lines.len());
    assert_ne!(
        lines, without,
        "the gyro ahead changes the flight's reports"
    );
    c_equals(&exe, &dir, &dataset, &["cpu"], &lines, &objects);
    let _ = std::fs::remove_dir_all(&dir);
}
