//! `aerograsp voxel`.

use std::path::PathBuf;

use aerograsp::formats::cloud::{read_cloud, write_cloud};
use aerograsp::geometry::PointCloud;
use aerograsp::Result;
use clap::Args;

use crate::common::{emit, BackendArg};

/// Arguments of `voxel`.
#[derive(Args, Debug)]
pub struct VoxelArgs {
    /// Input cloud, `.ply` or `.pcd`.
    input: PathBuf,
    /// Output cloud, `.ply` or `.pcd`.
    output: PathBuf,
    /// Voxel side, in the cloud's units (metres: 0.005–0.03).
    #[arg(long, default_value_t = 0.005)]
    leaf: f64,
    #[command(flatten)]
    backend: BackendArg,
}

/// Writes one point per occupied voxel (the centroid of its points) and prints `voxels N`.
pub fn run(a: VoxelArgs) -> Result<()> {
    let cloud = read_cloud(&a.input)?;
    let mut engine = a.backend.engine()?;
    let voxels = engine.voxelize(&cloud.points, a.leaf)?;
    let out = PointCloud::new(
        voxels
            .iter()
            .map(|v| v.centroid.map(|c| c as f32))
            .collect(),
    );
    write_cloud(&out, &a.output)?;
    emit(std::iter::once(format!("voxels {}", out.len())))
}
