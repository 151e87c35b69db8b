//! EuRoC `sensor.yaml` readers. The first byte picks the reader (even: camera, odd: IMU), the
//! rest is the text. Any input gives `Ok` or a typed `Err`.
#![no_main]

use std::path::Path;

use aerograsp::formats::euroc::{parse_camera_yaml, parse_imu_yaml};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&which, rest)) = data.split_first() else {
        return;
    };
    let Ok(text) = std::str::from_utf8(rest) else {
        return;
    };
    let path = Path::new("sensor.yaml");
    if which % 2 == 0 {
        let _ = parse_camera_yaml(text, path);
    } else {
        let _ = parse_imu_yaml(text, path);
    }
});
