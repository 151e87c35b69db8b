//! PCD reader (ascii, binary, binary_compressed with LZF): any bytes give `Ok` or a typed
//! `Err`, never a panic, hang or unbounded allocation.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = aerograsp::formats::cloud::pcd::parse_pcd(data, Path::new("fuzz.pcd"));
});
