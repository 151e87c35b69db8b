//! Middlebury `calib.txt`: any text gives `Ok` or a typed `Err`.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = aerograsp::formats::middlebury::parse_middlebury(Path::new("calib.txt"), text);
    }
});
