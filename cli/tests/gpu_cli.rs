//! The `aerograsp` binary on the GPU as a user runs it: the same output as on the CPU at the
//! CLI's own defaults and at the limits, no stray stderr lines, and a GPU that fails its
//! self-test refused with one line.
#![cfg(feature = "gpu")]

#[path = "../../tests/common/mod.rs"]
mod common;

use std::process::{Command, Output};

fn run(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_aerograsp"));
    c.env_remove("AEROGRASP_BACKEND")
        .env_remove(aerograsp::compute::gpu::self_test::FAULT_ENV)
        // What a bare headless session has: no runtime dir, no layer switches.
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("NODEVICE_SELECT")
        .envs(env.iter().copied());
    c.args(args).output().unwrap()
}

fn data(rel: &str) -> String {
    common::data(rel).to_string_lossy().into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `match` on the Middlebury pair: identical CSV on both backends, over the table of issue 7
/// (the GPU used to lose most matches from 0..=180 up).
#[test]
fn match_gives_the_cpu_list_on_the_gpu_at_the_defaults_and_the_limits() {
    let Some(_) = common::gpu() else { return };
    let (l, r, c) = (
        data("motorcycle/im0.png"),
        data("motorcycle/im1.png"),
        data("motorcycle/calib.txt"),
    );
    for (extra, at_least) in [
        (&[][..], 500),
        (
            &["--min-disparity", "0", "--max-disparity", "224"][..],
            1300,
        ),
        (
            &[
                "--min-disparity",
                "0",
                "--max-disparity",
                "150",
                "--template",
                "15",
            ][..],
            1250,
        ),
        (
            &[
                "--min-disparity",
                "0",
                "--max-disparity",
                "1023",
                "--template",
                "15",
            ][..],
            1250,
        ),
        (
            &[
                "--min-disparity",
                "0",
                "--max-disparity",
                "224",
                "--no-lr-check",
            ][..],
            1400,
        ),
    ] {
        let out: Vec<Output> = ["cpu", "gpu"]
            .iter()
            .map(|b| {
                let mut args = vec!["match", &l, &r, "--calib", &c, "--backend", b];
                args.extend_from_slice(extra);
                run(&args, &[])
            })
            .collect();
        for o in &out {
            assert!(o.status.success(), "{extra:?}: {}", stderr(o));
        }
        let rows = String::from_utf8_lossy(&out[0].stdout).lines().count() - 1;
        assert!(rows >= at_least, "{extra:?}: {rows} matches");
        assert_eq!(out[0].stdout, out[1].stdout, "{extra:?}");
    }
}

#[test]
fn a_gpu_run_prints_only_its_own_backend_line_on_stderr() {
    let Some(_) = common::gpu() else { return };
    let out = run(
        &["corners", &data("corners/gravel.png"), "--backend", "gpu"],
        &[],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let err = stderr(&out);
    let lines: Vec<&str> = err.lines().collect();
    assert!(
        lines[0].starts_with("aerograsp: backend gpu -> gpu: "),
        "{err}"
    );
    assert!(lines[0].contains("self-test passed in"), "{err}");
    // A software adapter (lavapipe is llvmpipe's Vulkan) adds one note that it is slow.
    let software = lines[0].contains("llvmpipe") || lines[0].contains("SwiftShader");
    assert_eq!(lines.len(), 1 + usize::from(software), "{err}");
    if software {
        assert!(lines[1].contains("software rasteriser"), "{err}");
    }
}

#[test]
fn a_gpu_failing_its_self_test_is_refused_with_one_line_naming_the_kernel() {
    let Some(_) = common::gpu() else { return };
    let img = data("corners/gravel.png");
    for kernel in [
        "shi_tomasi",
        "epipolar_ssd",
        "rectify",
        "voxelize",
        "tcvf",
        "icp_nn",
    ] {
        let fault = [(aerograsp::compute::gpu::self_test::FAULT_ENV, kernel)];
        let out = run(&["corners", &img, "--backend", "gpu"], &fault);
        let err = stderr(&out);
        assert!(!out.status.success(), "{kernel}: {err}");
        assert_eq!(err.lines().count(), 1, "{err}");
        assert!(err.contains("self-test") && err.contains(kernel), "{err}");
        // The CPU backend does not depend on the GPU.
        let out = run(&["corners", &img, "--backend", "cpu"], &fault);
        assert!(out.status.success(), "{}", stderr(&out));
    }
}
