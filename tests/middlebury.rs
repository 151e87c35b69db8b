//! Accuracy of the stereo front end on the real Middlebury 2014 "Motorcycle" pair (quarter size)
//! against its ground-truth disparities.

mod common;

use aerograsp::formats::middlebury::read_middlebury;
use aerograsp::stages::corners::{self, CornerParams};
use aerograsp::stages::stereo;
/// The demo's data and parameters, shared with the `aerograsp demo` command.
#[path = "../cli/src/demo_data.rs"]
#[expect(
    dead_code,
    reason = "the test uses only the parameters and the scoring"
)]
mod demo_data;

use aerograsp::formats::pfm::read_pfm;
use aerograsp::{Backend, Engine};
use demo_data::{match_params, score_against};

#[test]
fn motorcycle_matches_are_within_one_pixel_of_ground_truth() {
    let left = common::gray("motorcycle/im0.png");
    let right = common::gray("motorcycle/im1.png");
    let calib = read_middlebury(&common::data("motorcycle/calib.txt")).unwrap();
    let gt = read_pfm(&common::data("motorcycle/disp0.pfm")).unwrap();
    assert_eq!((gt.width, gt.height), (left.width(), left.height()));
    let mut engine = Engine::new(Backend::Cpu).unwrap();
    let corners = corners::detect(&mut engine, &left, None, &CornerParams::default()).unwrap();
    assert!(corners.len() > 1500 && corners.len() <= 2000);
    let matches = stereo::match_corners(
        &mut engine,
        &left,
        &right,
        &corners,
        &match_params(),
        &calib,
    )
    .unwrap();
    for m in &matches {
        // Depth from the calibration: Z = f · B / (d + doffs).
        let z = calib.focal * calib.baseline / (m.disparity + calib.doffs());
        assert!((m.point[2] - z).abs() < 1e-9);
    }
    let s = score_against(&matches, &gt);
    let (known, good) = (s.known, s.within_1px);
    let frac = good as f64 / known as f64;
    println!(
        "corners {} matches {} with ground truth {} within 1 px {} ({:.2} %)",
        corners.len(),
        matches.len(),
        known,
        good,
        100.0 * frac
    );
    assert!(matches.len() >= 600, "{} matches", matches.len());
    assert!(frac >= 0.95, "{:.4}", frac);
}
