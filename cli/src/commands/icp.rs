//! `aerograsp icp`.

use std::path::PathBuf;

use aerograsp::stages::icp::{self, IcpMode, IcpParams, Rejection};
use aerograsp::Result;
use clap::Args;

use crate::common::{emit, finite, non_negative, positive, read_points, BackendArg};

/// Arguments of `icp`; defaults from [`IcpParams::default`] (no rejection unless asked).
#[derive(Args, Debug)]
pub struct IcpArgs {
    /// Cloud to move, `.ply` or `.pcd`.
    source: PathBuf,
    /// Cloud to align to, `.ply` or `.pcd`.
    target: PathBuf,
    /// Largest correspondence distance, cloud units, 1e-18..=1e18; the target may span at most
    /// 2^24 times it along an axis.
    #[arg(long, default_value_t = IcpParams::default().max_correspondence, value_parser = positive, allow_negative_numbers = true)]
    max_correspondence: f64,
    /// Largest number of iterations.
    #[arg(long, default_value_t = IcpParams::default().iterations, allow_negative_numbers = true)]
    iterations: usize,
    /// Convergence: squared translation of an iteration at most this (>= 0; 0 runs every
    /// iteration; a positive value below what f32 placement resolves, (2^-23 x the points'
    /// distance from the origin)^2, counts as that).
    #[arg(long, default_value_t = IcpParams::default().epsilon, value_parser = non_negative, allow_negative_numbers = true)]
    epsilon: f64,
    /// Convergence: and 1 − cos of the iteration's rotation angle at most this (>= 0; PCL's
    /// 0.99999 threshold is 1e-5).
    #[arg(long, default_value_t = IcpParams::default().rotation_epsilon, value_parser = non_negative, allow_negative_numbers = true)]
    rotation_epsilon: f64,
    /// Initial guess, 16 numbers row-major: a rigid transform (its 3x3 part a rotation within
    /// 1e-4, its last row 0 0 0 1).
    #[arg(
        long,
        num_args = 16,
        allow_negative_numbers = true,
        value_delimiter = ' ',
        value_parser = finite
    )]
    init: Option<Vec<f64>>,
    /// Reject when the fitness score exceeds this (cloud units², >= 0).
    #[arg(long, value_parser = non_negative, allow_negative_numbers = true)]
    max_fitness: Option<f64>,
    /// Reject when the result is farther than this from the guess (cloud units, >= 0).
    #[arg(long, value_parser = non_negative, allow_negative_numbers = true)]
    max_translation: Option<f64>,
    /// Reject when the result turns more than this from the guess (degrees, >= 0).
    #[arg(long, value_parser = non_negative, allow_negative_numbers = true)]
    max_rotation: Option<f64>,
    /// Drop correspondences farther than this factor times their median distance, each
    /// iteration (PCL's median-distance rejector; > 0).
    #[arg(long, value_parser = positive, allow_negative_numbers = true)]
    median_factor: Option<f64>,
    /// Keep the guess's rotation and fit the translation only.
    #[arg(long)]
    translation_only: bool,
    #[command(flatten)]
    backend: BackendArg,
}

/// Prints the transform, `fitness`, `iterations`, `converged` and `rejected REASON` if any.
pub fn run(a: IcpArgs) -> Result<()> {
    let src = read_points(&a.source)?;
    let tgt = read_points(&a.target)?;
    let init = match &a.init {
        Some(v) => nalgebra::Matrix4::from_row_slice(v),
        None => nalgebra::Matrix4::identity(),
    };
    let none = IcpParams::default().rejection;
    let params = IcpParams {
        max_correspondence: a.max_correspondence,
        iterations: a.iterations,
        epsilon: a.epsilon,
        rotation_epsilon: a.rotation_epsilon,
        rejection: Rejection {
            max_fitness: a.max_fitness.unwrap_or(none.max_fitness),
            max_translation: a.max_translation.unwrap_or(none.max_translation),
            max_rotation_deg: a.max_rotation.unwrap_or(none.max_rotation_deg),
        },
        mode: if a.translation_only {
            IcpMode::TranslationOnly
        } else {
            IcpMode::Rigid
        },
        median_factor: a.median_factor,
    };
    let mut engine = a.backend.engine()?;
    icp::check_map(&tgt.points, &params).map_err(|e| e.in_file(&a.target))?;
    let r = icp::align(&mut engine, &src.points, &tgt.points, &init, &params)?;
    let m: Vec<String> = (0..4)
        .flat_map(|i| (0..4).map(move |j| (i, j)))
        .map(|(i, j)| format!("{:.9}", r.transform[(i, j)]))
        .collect();
    let mut lines = vec![
        m.join(" "),
        format!("fitness {:.9e}", r.fitness),
        format!("iterations {}", r.iterations),
        format!("converged {}", r.converged),
    ];
    if let Some(why) = r.rejected {
        lines.push(format!("rejected {why}"));
    }
    emit(lines.into_iter())
}
