//! EuRoC CSV (and objects.json) readers. The first byte picks the reader (mod 5: camera
//! `data.csv`, IMU `data.csv`, `orientation.csv`, ground truth `data.csv`, `objects.json`),
//! the rest is the text. Any input gives `Ok` or a typed `Err`.
#![no_main]

use std::path::Path;

use aerograsp::formats::euroc::{
    parse_frames, parse_ground_truth, parse_imu, parse_objects, parse_orientation,
};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((&which, rest)) = data.split_first() else {
        return;
    };
    let Ok(text) = std::str::from_utf8(rest) else {
        return;
    };
    let path = Path::new("data.csv");
    match which % 5 {
        0 => drop(parse_frames(path, text)),
        1 => drop(parse_imu(path, text)),
        2 => drop(parse_orientation(path, text)),
        3 => drop(parse_ground_truth(path, text)),
        _ => drop(parse_objects(path, text)),
    }
});
