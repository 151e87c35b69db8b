//! Helpers shared by the tests of the `aerograsp` binary.
#![allow(dead_code, reason = "each test file uses a part")]

use std::process::{Command, Output};

/// The binary, with the backend variable of the caller's environment removed.
pub fn bin() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_aerograsp"));
    c.env_remove("AEROGRASP_BACKEND")
        .env_remove("AEROGRASP_GPU_LOSS_AT_FRAME");
    c
}

/// Runs the binary with `args`.
pub fn run(args: &[&str]) -> Output {
    bin().args(args).output().unwrap()
}

/// Its stdout, after asserting success (stderr shown otherwise).
pub fn stdout(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone()).unwrap()
}

/// Asserts a failure with one stderr line that contains every `needle`, and no panic.
pub fn assert_error(out: &Output, needles: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = err.lines().filter(|l| l.contains("error")).collect();
    assert!(!out.status.success(), "succeeded: {err}");
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(lines.len(), 1, "{err}");
    for n in needles {
        assert!(lines[0].contains(n), "'{n}' not in '{}'", lines[0]);
    }
}
