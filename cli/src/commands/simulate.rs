//! `aerograsp simulate`.

use std::path::PathBuf;

use aerograsp::{Error, Result};
use aerograsp_sim::{simulate, Scenario, SimParams};
use clap::Args;

use crate::common::emit;

fn parse_scenario(s: &str) -> std::result::Result<Scenario, String> {
    s.parse().map_err(|e: Error| e.to_string())
}

/// The defaults of [`SimParams::new`] (the scenario does not change them).
fn defaults() -> SimParams {
    SimParams::new(Scenario::Laboratory)
}

/// Arguments of `simulate`; defaults from [`SimParams::new`].
#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// laboratory, street1, street2 or testbed (paper Table 1).
    #[arg(long, value_parser = parse_scenario)]
    scenario: Scenario,
    /// Output folder; it must not hold a recording (`mav0/`) already.
    #[arg(long)]
    out: PathBuf,
    /// Seed: equal seeds give byte-identical recordings.
    #[arg(long, default_value_t = defaults().seed, allow_negative_numbers = true)]
    seed: u64,
    /// Length, seconds.
    #[arg(long, default_value_t = defaults().seconds, allow_negative_numbers = true)]
    seconds: f64,
    /// Frame rate of each camera, hertz.
    #[arg(long, default_value_t = defaults().fps, allow_negative_numbers = true)]
    fps: f64,
    /// An image that replaces the floor texture.
    #[arg(long)]
    floor_texture: Option<PathBuf>,
    /// A folder of images that replace the objects' printed skins.
    #[arg(long)]
    skins: Option<PathBuf>,
}

/// Writes the recording and prints a summary.
pub fn run(a: SimulateArgs) -> Result<()> {
    let params = SimParams {
        scenario: a.scenario,
        seed: a.seed,
        seconds: a.seconds,
        fps: a.fps,
        floor_texture: a.floor_texture,
        skins: a.skins,
    };
    let r = simulate(&params, &a.out)?;
    emit(
        [
            format!("scenario {}", r.scenario),
            format!("frames {} per camera, {} images", r.frames, r.images),
            format!("imu samples {}", r.imu_samples),
            format!("objects {}", r.objects),
            format!(
                "seconds setup {:.2} render {:.2} total {:.2}",
                r.setup_seconds, r.render_seconds, r.total_seconds
            ),
            format!("written to {}", a.out.display()),
        ]
        .into_iter(),
    )
}
