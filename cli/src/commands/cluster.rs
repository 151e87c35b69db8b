//! `aerograsp cluster`.

use std::path::PathBuf;

use aerograsp::formats::cloud::{read_cloud, write_cloud};
use aerograsp::stages::clusters::{centroid, euclidean_clusters, ClusterParams};
use aerograsp::{Error, Result};
use clap::Args;

use crate::common::emit;

/// Arguments of `cluster`; defaults from [`ClusterParams::default`].
#[derive(Args, Debug)]
pub struct ClusterArgs {
    /// Input cloud, `.ply` or `.pcd`.
    input: PathBuf,
    /// Folder for the cluster files (created if missing).
    outdir: PathBuf,
    /// Largest distance between neighbours of one cluster, cloud units (Appendix A: 0.035 m).
    #[arg(long, default_value_t = ClusterParams::default().tolerance)]
    tolerance: f64,
    /// Smallest cluster kept, points.
    #[arg(long, default_value_t = ClusterParams::default().min_size)]
    min: usize,
    /// Largest cluster kept, points.
    #[arg(long, default_value_t = ClusterParams::default().max_size)]
    max: usize,
}

/// Writes OUTDIR/cluster_NNN.ply and prints `index points cx cy cz` per cluster.
pub fn run(a: ClusterArgs) -> Result<()> {
    let cloud = read_cloud(&a.input)?;
    let params = ClusterParams {
        tolerance: a.tolerance,
        min_size: a.min,
        max_size: a.max,
    };
    let clusters = euclidean_clusters(&cloud, &params)?;
    std::fs::create_dir_all(&a.outdir).map_err(|e| Error::io(&a.outdir, e))?;
    let mut lines = Vec::new();
    for (i, idx) in clusters.iter().enumerate() {
        write_cloud(
            &cloud.select(idx),
            &a.outdir.join(format!("cluster_{i:03}.ply")),
        )?;
        let c = centroid(&cloud, idx);
        lines.push(format!(
            "{i} {} {:.6} {:.6} {:.6}",
            idx.len(),
            c[0],
            c[1],
            c[2]
        ));
    }
    emit(lines.into_iter())
}
