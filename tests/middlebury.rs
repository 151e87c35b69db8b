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
    // Independent of the triangulation code: every point projects back to its pixel through the
    // left camera of calib.txt, and where the disparity is within 1 px of the ground truth the
    // depth is the ground truth's within what 1 px of disparity means at that depth.
    for m in &matches {
        let (x, y) = (
            calib.focal * m.point[0] / m.point[2] + calib.cx_left,
            calib.focal * m.point[1] / m.point[2] + calib.cy,
        );
        assert!((x - f64::from(m.x)).abs() < 1e-9 && (y - f64::from(m.y)).abs() < 1e-9);
        let g = f64::from(gt.data[(m.y * gt.width + m.x) as usize]);
        if g.is_finite() && (m.disparity - g).abs() <= 1.0 {
            let depth = |d: f64| calib.focal * calib.baseline / (d + calib.doffs());
            assert!((m.point[2] - depth(g)).abs() <= depth(g - 1.0) - depth(g));
        }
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
    // The README's figures, exactly: the run is deterministic.
    assert_eq!((matches.len(), known, good), (722, 681, 653));
    assert!((s.median_error - 0.120).abs() < 5e-4, "{}", s.median_error);

    // With the CLI's template, score and left-right tolerance (disparities 0..=70, this pair's
    // range): 1386 matches, 87.6 % of those with ground truth within 1 px.
    let defaults = aerograsp::stages::stereo::MatchParams {
        min_disparity: 0,
        max_disparity: 70,
        ..Default::default()
    };
    let matches =
        stereo::match_corners(&mut engine, &left, &right, &corners, &defaults, &calib).unwrap();
    let s = score_against(&matches, &gt);
    println!(
        "match defaults: {} matches, {} of {} within 1 px",
        matches.len(),
        s.within_1px,
        s.known
    );
    assert_eq!(matches.len(), 1386);
    assert!((s.fraction() - 0.876).abs() < 5e-4, "{}", s.fraction());
}
