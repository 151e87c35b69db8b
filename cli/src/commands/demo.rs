//! `aerograsp demo`: corners, matching and triangulation on the built-in Middlebury pair.

use std::time::Instant;

use aerograsp::stages::corners::{self, CornerParams};
use aerograsp::stages::stereo;
use aerograsp::Result;
use clap::Args;

use crate::common::BackendArg;
use crate::demo_data as d;

/// Arguments of `demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    #[command(flatten)]
    backend: BackendArg,
}

/// Runs the demo and prints its summary.
pub fn run(a: DemoArgs) -> Result<()> {
    let left = d::image(d::LEFT_PNG, "built-in im0.png")?;
    let right = d::image(d::RIGHT_PNG, "built-in im1.png")?;
    let calib = d::calibration()?;
    let gt = d::ground_truth()?;
    let mut engine = a.backend.engine()?;
    let cp = CornerParams::default();
    let mp = d::match_params();
    // One warm-up frame (pipelines, buffers), then timed frames.
    let corners = corners::detect(&mut engine, &left, None, &cp)?;
    stereo::match_corners(&mut engine, &left, &right, &corners, &mp, &calib)?;
    let frames = 10;
    let (mut t_corners, mut t_match) = (0.0, 0.0);
    let mut matches = Vec::new();
    for _ in 0..frames {
        let t0 = Instant::now();
        let c = corners::detect(&mut engine, &left, None, &cp)?;
        let t1 = Instant::now();
        matches = stereo::match_corners(&mut engine, &left, &right, &c, &mp, &calib)?;
        let t2 = Instant::now();
        t_corners += (t1 - t0).as_secs_f64();
        t_match += (t2 - t1).as_secs_f64();
    }
    let s = d::score_against(&matches, &gt);
    println!(
        "Middlebury 2014 Motorcycle (quarter size, {}x{}), backend {}",
        left.width(),
        left.height(),
        engine.description()
    );
    println!(
        "corners: {} (max {}, quality {}, min distance {} px, block {})",
        corners.len(),
        cp.max_corners,
        cp.quality,
        cp.min_distance,
        cp.block_size
    );
    println!(
        "matches: {} (template {}, disparities {}..={}, max score {}, left-right check ±{})",
        matches.len(),
        mp.template,
        mp.min_disparity,
        mp.max_disparity,
        mp.max_score,
        mp.lr_tolerance
    );
    println!(
        "ground truth known at {} matches; within 1 px: {} ({:.1} %); median |error| {:.3} px",
        s.known,
        s.within_1px,
        100.0 * s.fraction(),
        s.median_error
    );
    if let (Some(near), Some(far)) = (
        matches.iter().map(|m| m.point[2]).reduce(f64::min),
        matches.iter().map(|m| m.point[2]).reduce(f64::max),
    ) {
        println!("depth range of the points: {near:.3} m .. {far:.3} m");
    }
    println!(
        "time per frame (mean of {frames}): corners {:.2} ms, matching + triangulation {:.2} ms",
        1e3 * t_corners / frames as f64,
        1e3 * t_match / frames as f64
    );
    Ok(())
}
