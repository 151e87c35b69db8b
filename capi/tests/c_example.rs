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
fn rust_replay(dataset: &Path) -> (Vec<String>, String) {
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

#[test]
fn c_replay_equals_the_rust_pipeline() {
    let dir = scratch("c-example");
    let dataset = dir.join("rec");
    let params = SimParams {
        seconds: 3.0,
        ..SimParams::new(Scenario::Laboratory)
    };
    simulate(&params, &dataset).expect("simulated recording");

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

    let (lines, objects) = rust_replay(&dataset);
    assert!(lines.len() >= 50, "{} pairs", lines.len());
    assert!(
        objects.matches("\"id\"").count() >= 2,
        "the short laboratory run finds objects:\n{objects}"
    );

    let mut backends = vec!["cpu"];
    if cfg!(feature = "gpu") {
        backends.push("gpu");
    }
    for backend in backends {
        let reports = dir.join(format!("reports-{backend}.jsonl"));
        let run = Command::new(&exe)
            .arg(&dataset)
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
        for (i, (g, want)) in got.iter().zip(&lines).enumerate() {
            assert_eq!(g, want, "report of pair {i} on {backend}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
