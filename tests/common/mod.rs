//! Helpers shared by the integration tests.
#![allow(dead_code, reason = "each test binary uses a different subset")]

use std::path::PathBuf;

use aerograsp::fallback::GrayImage;

/// Path of a file under tests/data.
pub fn data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel)
}

/// Loads a grey test image.
pub fn gray(rel: &str) -> GrayImage {
    aerograsp::io::load_gray(&data(rel)).unwrap()
}

/// Reads an `x,y` CSV with a header.
pub fn read_xy(rel: &str) -> Vec<(i64, i64)> {
    let text = std::fs::read_to_string(data(rel)).unwrap();
    text.lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let mut it = l.split(',').map(|v| v.trim().parse::<f64>().unwrap());
            (
                it.next().unwrap().round() as i64,
                it.next().unwrap().round() as i64,
            )
        })
        .collect()
}

pub mod gen;

/// The GPU context for parity tests. With `AEROGRASP_REQUIRE_GPU=1` (set by `.ci/run`) a missing
/// adapter fails the test; otherwise the test says so on stderr and returns `None`.
#[cfg(feature = "gpu")]
pub fn gpu() -> Option<aerograsp::gpu::GpuContext> {
    static CTX: std::sync::OnceLock<Result<aerograsp::gpu::GpuContext, String>> =
        std::sync::OnceLock::new();
    let ctx = CTX.get_or_init(|| aerograsp::gpu::GpuContext::new(false).map_err(|e| e.to_string()));
    match ctx.clone() {
        Ok(ctx) => Some(ctx),
        Err(e) => {
            let required = std::env::var("AEROGRASP_REQUIRE_GPU").is_ok_and(|v| v == "1");
            assert!(!required, "AEROGRASP_REQUIRE_GPU=1 but no GPU adapter: {e}");
            eprintln!("no GPU adapter ({e}); GPU parity not checked (set AEROGRASP_REQUIRE_GPU=1 to fail)");
            None
        }
    }
}
