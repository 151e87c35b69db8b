//! The layers' arrows run one way (docs/ARCHITECTURE.md): CLI → pipeline → stages → compute →
//! fallback, with formats and geometry beside them. This test reads the sources and fails on an
//! import against an arrow.

use std::path::{Path, PathBuf};

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            sources(&p, out);
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// Code lines (comments and doc comments left out) of every `.rs` file under `dir` (or of
/// the file `dir`).
fn code(dir: &str) -> Vec<(PathBuf, usize, String)> {
    let mut files = Vec::new();
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(dir);
    if path.is_file() {
        files.push(path);
    } else {
        sources(&path, &mut files);
    }
    let mut lines = Vec::new();
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        for (i, l) in text.lines().enumerate() {
            let t = l.trim_start();
            if !t.starts_with("//") {
                lines.push((f.clone(), i + 1, l.to_string()));
            }
        }
    }
    lines
}

fn forbid(dir: &str, needles: &[&str]) {
    let bad: Vec<String> = code(dir)
        .into_iter()
        .filter(|(_, _, l)| needles.iter().any(|n| l.contains(n)))
        .map(|(f, n, l)| format!("{}:{n}: {}", f.display(), l.trim()))
        .collect();
    assert!(
        bad.is_empty(),
        "{dir} must not use {needles:?}:\n{}",
        bad.join("\n")
    );
}

#[test]
fn fallback_knows_nothing_of_wgpu_or_the_library() {
    forbid("fallback/src", &["wgpu", "aerograsp::", "crate::compute"]);
}

#[test]
fn compute_does_not_reach_up_to_stages_or_formats() {
    forbid("src/compute", &["crate::stages", "crate::formats"]);
}

#[test]
fn stages_call_the_engine_never_wgpu_nor_formats() {
    forbid("src/stages", &["wgpu", "crate::formats", "compute::gpu"]);
}

#[test]
fn formats_and_geometry_stay_apart_from_computation() {
    forbid("src/formats", &["crate::stages", "crate::compute", "wgpu"]);
    forbid(
        "src/geometry",
        &["crate::stages", "crate::compute", "crate::formats", "wgpu"],
    );
}

#[test]
fn the_library_does_not_depend_on_the_simulator_the_cli_or_test_data() {
    forbid(
        "src",
        &["aerograsp_sim", "aerograsp_cli", "clap::", "tests/data"],
    );
}

#[test]
fn the_pipeline_calls_stages_never_wgpu_nor_formats() {
    forbid(
        "src/pipeline",
        &[
            "wgpu",
            "crate::formats",
            "compute::gpu",
            "crate::evaluation",
        ],
    );
}

#[test]
fn evaluation_is_pure_arithmetic_on_results() {
    forbid(
        "src/evaluation.rs",
        &[
            "wgpu",
            "crate::formats",
            "crate::compute",
            "crate::stages",
            "crate::pipeline",
        ],
    );
}

#[test]
fn stages_and_compute_do_not_reach_up_to_the_pipeline() {
    forbid("src/stages", &["crate::pipeline", "crate::evaluation"]);
    forbid("src/compute", &["crate::pipeline", "crate::evaluation"]);
}

#[test]
fn the_bindings_drive_the_pipeline_never_the_kernels() {
    // The C ABI (and the Python bindings) sit beside the CLI: they call the pipeline, the
    // stages' public functions and formats, never wgpu nor the GPU host code.
    forbid("capi/src", &["wgpu", "compute::gpu"]);
    forbid("python/src", &["wgpu", "compute::gpu"]);
}
