//! `aerograsp plane`.

use std::path::PathBuf;

use aerograsp::formats::cloud::write_cloud;
use aerograsp::stages::plane::{ransac_plane, remove_indices, PlaneParams, MAX_ITERATIONS};
use aerograsp::Result;
use clap::Args;

use crate::common::{check_outputs, emit, non_negative, parse_vec3, positive, read_points};

/// Arguments of `plane`; defaults from [`PlaneParams::default`].
#[derive(Args, Debug)]
pub struct PlaneArgs {
    /// Input cloud, `.ply` or `.pcd`.
    input: PathBuf,
    /// Largest point-to-plane distance of an inlier, cloud units, finite and > 0.
    #[arg(long, default_value_t = PlaneParams::default().threshold, value_parser = positive, allow_negative_numbers = true)]
    threshold: f64,
    /// RANSAC iterations at most, 1..=1000000.
    #[arg(long, default_value_t = PlaneParams::default().iterations, value_parser = iterations, allow_negative_numbers = true)]
    iterations: usize,
    /// Stop early once three inliers of the best plane were sampled with this probability
    /// (PCL's adaptive rule; PCL's default is 0.99), in (0, 1]; 1 (the default) samples
    /// exactly --iterations times.
    #[arg(long, default_value_t = PlaneParams::default().probability, value_parser = probability, allow_negative_numbers = true)]
    probability: f64,
    /// Seed of the sampling: equal seeds give equal planes.
    #[arg(long, default_value_t = PlaneParams::default().seed, allow_negative_numbers = true)]
    seed: u64,
    /// Expected normal `x,y,z` (e.g. the floor's); planes farther than --angle are ignored.
    #[arg(long, value_parser = parse_vec3)]
    normal: Option<[f64; 3]>,
    /// Angle tolerance around --normal, degrees, >= 0 (only with --normal).
    #[arg(long, default_value_t = PlaneParams::default().angle_tolerance_deg, requires = "normal", value_parser = non_negative, allow_negative_numbers = true)]
    angle: f64,
    /// Write the inliers to this cloud file.
    #[arg(long)]
    inliers: Option<PathBuf>,
    /// Write the points off the plane to this cloud file.
    #[arg(long)]
    outliers: Option<PathBuf>,
    /// Allow --inliers or --outliers to be the INPUT file.
    #[arg(long)]
    force: bool,
}

/// `--iterations`: 1..=[`MAX_ITERATIONS`].
fn iterations(s: &str) -> std::result::Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if (1..=MAX_ITERATIONS).contains(&n) => Ok(n),
        Ok(_) => Err(format!("must be in 1..={MAX_ITERATIONS}")),
        Err(_) => Err("not a whole number".into()),
    }
}

/// `--probability`: (0, 1].
fn probability(s: &str) -> std::result::Result<f64, String> {
    match s.trim().parse::<f64>() {
        Ok(p) if p > 0.0 && p <= 1.0 => Ok(p),
        Ok(_) => Err("must be in (0, 1]".into()),
        Err(_) => Err("not a number".into()),
    }
}

/// Prints `a b c d` and `inliers N`, and writes the inliers and outliers when asked.
pub fn run(a: PlaneArgs) -> Result<()> {
    let outputs: Vec<&std::path::Path> = a
        .inliers
        .iter()
        .chain(&a.outliers)
        .map(|p| p.as_path())
        .collect();
    check_outputs(&[&a.input], &outputs, a.force)?;
    let cloud = read_points(&a.input)?;
    let p = PlaneParams {
        threshold: a.threshold,
        iterations: a.iterations,
        probability: a.probability,
        seed: a.seed,
        expected_normal: a.normal,
        angle_tolerance_deg: a.angle,
    };
    let m = ransac_plane(&cloud, &p).map_err(|e| e.in_file(&a.input))?;
    if let Some(path) = &a.inliers {
        write_cloud(&cloud.select(&m.inliers), path)?;
    }
    if let Some(path) = &a.outliers {
        write_cloud(&remove_indices(&cloud, &m.inliers), path)?;
    }
    let [x, y, z] = m.normal;
    emit(
        [
            format!("{x:.9} {y:.9} {z:.9} {:.9}", m.d),
            format!("inliers {}", m.inliers.len()),
        ]
        .into_iter(),
    )
}
