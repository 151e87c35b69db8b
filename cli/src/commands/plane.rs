//! `aerograsp plane`.

use std::path::PathBuf;

use aerograsp::formats::cloud::{read_cloud, write_cloud};
use aerograsp::stages::plane::{ransac_plane, remove_indices, PlaneParams};
use aerograsp::Result;
use clap::Args;

use crate::common::{emit, parse_vec3};

/// Arguments of `plane`; defaults from [`PlaneParams::default`].
#[derive(Args, Debug)]
pub struct PlaneArgs {
    /// Input cloud, `.ply` or `.pcd`.
    input: PathBuf,
    /// Largest point-to-plane distance of an inlier, cloud units.
    #[arg(long, default_value_t = PlaneParams::default().threshold)]
    threshold: f64,
    /// RANSAC iterations.
    #[arg(long, default_value_t = PlaneParams::default().iterations)]
    iterations: usize,
    /// Seed of the sampling: equal seeds give equal planes.
    #[arg(long, default_value_t = PlaneParams::default().seed)]
    seed: u64,
    /// Expected normal `x,y,z` (e.g. the floor's); planes farther than --angle are ignored.
    #[arg(long, value_parser = parse_vec3)]
    normal: Option<[f64; 3]>,
    /// Angle tolerance around --normal, degrees.
    #[arg(long, default_value_t = PlaneParams::default().angle_tolerance_deg)]
    angle: f64,
    /// Write the inliers to this cloud file.
    #[arg(long)]
    inliers: Option<PathBuf>,
    /// Write the points off the plane to this cloud file.
    #[arg(long)]
    outliers: Option<PathBuf>,
}

/// Prints `a b c d` and `inliers N`, and writes the inliers and outliers when asked.
pub fn run(a: PlaneArgs) -> Result<()> {
    let cloud = read_cloud(&a.input)?;
    let p = PlaneParams {
        threshold: a.threshold,
        iterations: a.iterations,
        seed: a.seed,
        expected_normal: a.normal,
        angle_tolerance_deg: a.angle,
    };
    let m = ransac_plane(&cloud, &p)?;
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
