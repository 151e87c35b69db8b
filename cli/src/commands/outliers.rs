//! `aerograsp outliers`.

use std::path::PathBuf;

use aerograsp::formats::cloud::write_cloud;
use aerograsp::stages::outliers::{remove_outliers, OutlierParams};
use aerograsp::Result;
use clap::Args;

use crate::common::{check_outputs, emit, finite, read_points};

/// Arguments of `outliers`; defaults from [`OutlierParams::default`].
#[derive(Args, Debug)]
pub struct OutliersArgs {
    /// Input cloud, `.ply` or `.pcd`.
    input: PathBuf,
    /// Output cloud, `.ply` or `.pcd`.
    output: PathBuf,
    /// Neighbours whose mean distance is measured per point.
    #[arg(long, default_value_t = OutlierParams::default().mean_k, allow_negative_numbers = true)]
    mean_k: usize,
    /// Points farther than mean + std-dev · σ are removed.
    #[arg(long, default_value_t = OutlierParams::default().std_dev_mul, allow_negative_numbers = true, value_parser = finite)]
    std_dev: f64,
    /// Allow OUTPUT to be the INPUT file.
    #[arg(long)]
    force: bool,
}

/// Writes the kept points and prints `kept N` and `removed M`.
pub fn run(a: OutliersArgs) -> Result<()> {
    check_outputs(&[&a.input], &[&a.output], a.force)?;
    let cloud = read_points(&a.input)?;
    let params = OutlierParams {
        mean_k: a.mean_k,
        std_dev_mul: a.std_dev,
    };
    // The parameters are checked against the cloud (its finite points): name the file.
    let (kept, _) = remove_outliers(&cloud, &params).map_err(|e| e.in_file(&a.input))?;
    write_cloud(&kept, &a.output)?;
    emit(
        [
            format!("kept {}", kept.len()),
            format!("removed {}", cloud.len() - kept.len()),
        ]
        .into_iter(),
    )
}
