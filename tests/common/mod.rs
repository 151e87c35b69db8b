//! Helpers shared by the integration tests.
#![allow(dead_code, reason = "each test binary uses a different subset")]

use std::path::PathBuf;

use aerograsp::fallback::GrayImage;

/// Path of a file under tests/data.
pub fn data(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/data").join(rel)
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
            (it.next().unwrap().round() as i64, it.next().unwrap().round() as i64)
        })
        .collect()
}
