//! `aerograsp cluster`.

use std::path::{Path, PathBuf};

use aerograsp::formats::cloud::write_cloud;
use aerograsp::stages::clusters::{centroid, euclidean_clusters, ClusterParams};
use aerograsp::{Error, Result};
use clap::Args;

use crate::common::{emit, positive, read_points};

/// Arguments of `cluster`; defaults from [`ClusterParams::default`].
#[derive(Args, Debug)]
pub struct ClusterArgs {
    /// Input cloud, `.ply` or `.pcd`.
    input: PathBuf,
    /// Folder for the cluster files (created if missing; it must be empty unless --force).
    outdir: PathBuf,
    /// Largest distance between neighbours of one cluster, cloud units (Appendix A: 0.035 m),
    /// finite and > 0.
    #[arg(long, default_value_t = ClusterParams::default().tolerance, value_parser = positive, allow_negative_numbers = true)]
    tolerance: f64,
    /// Smallest cluster kept, points.
    #[arg(long, default_value_t = ClusterParams::default().min_size, allow_negative_numbers = true)]
    min: usize,
    /// Largest cluster kept, points (larger clusters are dropped whole, as PCL does).
    #[arg(long, default_value_t = ClusterParams::default().max_size, allow_negative_numbers = true)]
    max: usize,
    /// Write into a non-empty OUTDIR: its earlier `cluster_NNN.ply` files are removed first,
    /// nothing else is touched.
    #[arg(long)]
    force: bool,
}

/// True for the names this command writes: `cluster_` then three or more digits, `.ply`.
fn is_cluster_file(name: &str) -> bool {
    name.strip_prefix("cluster_")
        .and_then(|r| r.strip_suffix(".ply"))
        .is_some_and(|d| d.len() >= 3 && d.bytes().all(|b| b.is_ascii_digit()))
}

/// Makes `dir` ready: created when missing; refused when it holds anything unless `force`, which
/// removes only the earlier `cluster_NNN.ply` files.
fn prepare_outdir(dir: &Path, force: bool) -> Result<()> {
    if dir.exists() && !dir.is_dir() {
        return Err(Error::File {
            path: dir.into(),
            message: "is a file, not a folder: OUTDIR is the folder the clusters are written into"
                .into(),
        });
    }
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let mut ours = Vec::new();
    let mut others = 0usize;
    for entry in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let entry = entry.map_err(|e| Error::io(dir, e))?;
        let name = entry.file_name();
        let is_file = entry.file_type().is_ok_and(|t| t.is_file());
        match name.to_str() {
            Some(n) if is_file && is_cluster_file(n) => ours.push(entry.path()),
            _ => others += 1,
        }
    }
    if ours.is_empty() && others == 0 {
        return Ok(());
    }
    if !force {
        return Err(Error::file(
            dir,
            format!(
                "the output folder is not empty ({} earlier cluster files, {others} other \
                 entries); pass --force to replace the cluster files",
                ours.len()
            ),
        ));
    }
    for p in ours {
        std::fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
    }
    Ok(())
}

/// Writes OUTDIR/cluster_NNN.ply and prints `index points cx cy cz` per cluster; says on stderr
/// when no cluster is within the size range.
pub fn run(a: ClusterArgs) -> Result<()> {
    let cloud = read_points(&a.input)?;
    let params = ClusterParams {
        tolerance: a.tolerance,
        min_size: a.min,
        max_size: a.max,
    };
    let clusters = euclidean_clusters(&cloud, &params).map_err(|e| e.in_file(&a.input))?;
    let in_dir = a.input.canonicalize().ok().filter(|p| {
        a.outdir
            .canonicalize()
            .is_ok_and(|d| p.parent() == Some(&d))
            && p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(is_cluster_file)
    });
    if let Some(p) = in_dir {
        return Err(Error::file(
            p,
            "the input is a cluster file of OUTDIR, which this run would replace",
        ));
    }
    prepare_outdir(&a.outdir, a.force)?;
    if clusters.is_empty() {
        let all = euclidean_clusters(
            &cloud,
            &ClusterParams {
                min_size: 1,
                max_size: usize::MAX,
                ..params
            },
        )?;
        let (small, large) = (
            all.iter().filter(|c| c.len() < a.min).count(),
            all.iter().filter(|c| c.len() > a.max).count(),
        );
        let largest = all.first().map_or(0, Vec::len);
        eprintln!(
            "aerograsp: {}: no cluster of {}..={} points at tolerance {}: {} clusters, {small} \
             smaller, {large} larger (the largest has {largest} points)",
            a.input.display(),
            a.min,
            a.max,
            a.tolerance,
            all.len()
        );
    }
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
