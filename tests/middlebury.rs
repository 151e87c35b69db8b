//! Accuracy of the stereo front end on the real Middlebury 2014 "Motorcycle" pair (quarter size)
//! against its ground-truth disparities.

mod common;

use aerograsp::calib::read_middlebury;
use aerograsp::corners::CornerParams;
use aerograsp::io::read_pfm;
use aerograsp::stereo::MatchParams;
use aerograsp::{Backend, Engine};

/// The parameters the README reports. The motorcycle's disparities lie in [7, 60] (its
/// calib.txt), so the search covers 0..=70; a 7x7 template with a strict score (0.0015) and an
/// exact left–right check keep the matches that are right. Most rejected errors sit at depth
/// discontinuities, where a template straddling foreground and background "fattens" the
/// foreground — a limit of SSD template matching itself.
pub fn match_params() -> MatchParams {
    MatchParams {
        template: 7,
        min_disparity: 0,
        max_disparity: 70,
        max_score: 0.0015,
        uniqueness: 10,
        lr_check: true,
        lr_tolerance: 0,
        ..MatchParams::default()
    }
}

#[test]
fn motorcycle_matches_are_within_one_pixel_of_ground_truth() {
    let left = common::gray("motorcycle/im0.png");
    let right = common::gray("motorcycle/im1.png");
    let calib = read_middlebury(&common::data("motorcycle/calib.txt")).unwrap();
    let gt = read_pfm(&common::data("motorcycle/disp0.pfm")).unwrap();
    assert_eq!((gt.width, gt.height), (left.width(), left.height()));
    let mut engine = Engine::new(Backend::Cpu).unwrap();
    let corners = engine.corners(&left, None, &CornerParams::default()).unwrap();
    assert!(corners.len() > 1500 && corners.len() <= 2000);
    let matches = engine.match_corners(&left, &right, &corners, &match_params(), &calib).unwrap();
    let mut known = 0usize;
    let mut good = 0usize;
    for m in &matches {
        let d = gt.data[(m.y * gt.width + m.x) as usize];
        if d.is_finite() {
            known += 1;
            if (m.disparity - f64::from(d)).abs() <= 1.0 {
                good += 1;
            }
        }
        // Depth from the calibration: Z = f · B / (d + doffs).
        let z = calib.focal * calib.baseline / (m.disparity + calib.doffs());
        assert!((m.point[2] - z).abs() < 1e-9);
    }
    let frac = good as f64 / known as f64;
    println!("corners {} matches {} with ground truth {} within 1 px {} ({:.2} %)", corners.len(), matches.len(), known, good, 100.0 * frac);
    assert!(matches.len() >= 600, "{} matches", matches.len());
    assert!(frac >= 0.95, "{:.4}", frac);
}
