//! `aerograsp demo`: the whole loop on a simulated recording (simulate, run, evaluate), or
//! with `--stereo` corners, matching and triangulation on the built-in Middlebury pair.

use std::path::{Path, PathBuf};
use std::time::Instant;

use aerograsp::stages::corners::{self, CornerParams};
use aerograsp::stages::stereo;
use aerograsp::{Error, Result};
use aerograsp_sim::{simulate, Scenario, SimParams};
use clap::Args;

use crate::commands::eval::evaluate;
use crate::commands::run::replay;
use crate::common::{emit, BackendArg};
use crate::demo_data as d;
use aerograsp::evaluation::AlignKind;

fn parse_scenario(s: &str) -> std::result::Result<Scenario, String> {
    s.parse().map_err(|e: Error| e.to_string())
}

/// Arguments of `demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// The simulated scenario: laboratory, street1, street2 or testbed (paper Table 1).
    #[arg(long, value_parser = parse_scenario, default_value = "street1")]
    scenario: Scenario,
    /// Seconds to simulate.
    #[arg(long, default_value_t = 15.0, allow_negative_numbers = true)]
    seconds: f64,
    /// Simulator seed.
    #[arg(long, default_value_t = SimParams::new(Scenario::Laboratory).seed, allow_negative_numbers = true)]
    seed: u64,
    /// Keep the recording and the run's outputs in this folder (created; it must not hold a
    /// recording already). Default: a temporary folder, removed at the end.
    #[arg(long)]
    keep: Option<PathBuf>,
    /// Instead: corners, matching and triangulation on the built-in Middlebury pair.
    #[arg(long)]
    stereo: bool,
    #[command(flatten)]
    backend: BackendArg,
}

/// A folder removed when dropped.
struct TempDir(PathBuf);

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Runs the demo and prints its summary.
pub fn run(a: DemoArgs) -> Result<()> {
    if a.stereo {
        return stereo_demo(&a);
    }
    let engine = a.backend.engine()?;
    let (_temp, root) = match &a.keep {
        Some(dir) => (None, dir.clone()),
        None => {
            let dir = std::env::temp_dir().join(format!(
                "aerograsp-demo-{}-{}",
                std::process::id(),
                std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_or(0, |d| d.as_nanos())
            ));
            (Some(TempDir(dir.clone())), dir)
        }
    };
    whole_loop(&a, engine, &root)
}

fn whole_loop(a: &DemoArgs, engine: aerograsp::Engine, root: &Path) -> Result<()> {
    let recording = root.join("recording");
    let out = root.join("run");
    let params = SimParams {
        seconds: a.seconds,
        seed: a.seed,
        ..SimParams::new(a.scenario)
    };
    eprintln!(
        "aerograsp: simulating {} s of {} (seed {})",
        a.seconds, a.scenario, a.seed
    );
    let sim = simulate(&params, &recording)?;
    eprintln!(
        "aerograsp: {} stereo frames rendered in {:.1} s; running the pipeline",
        sim.frames, sim.render_seconds
    );
    let config = aerograsp::pipeline::Config::default();
    let summary = replay(
        &recording,
        &out,
        config.clone(),
        engine,
        None,
        false,
        None,
        None,
    )?;
    let report = evaluate(&recording, &out, 0.05, AlignKind::Se3, &config)?;
    let mut lines = vec![
        format!("scenario {} ({} s, seed {})", a.scenario, a.seconds, a.seed),
        summary.line(),
    ];
    lines.extend(report.table());
    lines.push(
        "paper (Intel NUC): about 5 frames/s; centroid error 0.0256 m, axis error 0.383 rad \
         (Table 3 means)"
            .into(),
    );
    if a.keep.is_some() {
        lines.push(format!(
            "recording in {}, outputs in {}",
            recording.display(),
            out.display()
        ));
    }
    emit(lines.into_iter())
}

/// Corners, matching and triangulation on the built-in Middlebury pair, timed.
fn stereo_demo(a: &DemoArgs) -> Result<()> {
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
