//! PLY reader: any bytes give `Ok` or a typed `Err`, never a panic, hang or unbounded
//! allocation.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = aerograsp::formats::cloud::ply::parse_ply(data, Path::new("fuzz.ply"));
});
