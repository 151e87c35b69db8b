//! `aerograsp voxel`.

use std::path::PathBuf;

use aerograsp::formats::cloud::write_cloud;
use aerograsp::geometry::PointCloud;
use aerograsp::Result;
use clap::Args;

use crate::common::{check_outputs, emit, positive, read_points, BackendArg};

/// Arguments of `voxel`.
#[derive(Args, Debug)]
pub struct VoxelArgs {
    /// Input cloud, `.ply` or `.pcd`.
    input: PathBuf,
    /// Output cloud, `.ply` or `.pcd`.
    output: PathBuf,
    /// Voxel side, in the cloud's units (metres: 0.005–0.03), finite and > 0. The cloud may
    /// span at most 2048 x 2048 x 1023 voxels.
    #[arg(long, default_value_t = 0.005, value_parser = positive, allow_negative_numbers = true)]
    leaf: f64,
    /// Allow OUTPUT to be the INPUT file.
    #[arg(long)]
    force: bool,
    #[command(flatten)]
    backend: BackendArg,
}

/// Writes one point per occupied voxel (the centroid of its points) and prints `voxels N`.
pub fn run(a: VoxelArgs) -> Result<()> {
    check_outputs(&[&a.input], &[&a.output], a.force)?;
    let cloud = read_points(&a.input)?;
    let mut engine = a.backend.engine()?;
    let voxels = engine
        .voxelize(&cloud.points, a.leaf)
        .map_err(|e| e.in_file(&a.input))?;
    let out = PointCloud::new(
        voxels
            .iter()
            .map(|v| v.centroid.map(|c| c as f32))
            .collect(),
    );
    write_cloud(&out, &a.output)?;
    emit(std::iter::once(format!("voxels {}", out.len())))
}
