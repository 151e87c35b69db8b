//! The TOML pipeline configuration: any text gives `Ok` (a validated config) or a typed `Err`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = aerograsp::pipeline::Config::from_toml(text);
    }
});
