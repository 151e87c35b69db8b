//! `aerograsp listen`: prints what `run --publish` sends over Zenoh.

use std::path::PathBuf;

use aerograsp::Result;
use clap::Args;

/// Arguments of `listen`.
#[derive(Args, Debug)]
pub struct ListenArgs {
    /// The key expression to subscribe to.
    #[arg(long, default_value = "aerograsp/**")]
    key: String,
    /// Stop after this many samples (default: run until interrupted).
    #[arg(long, allow_negative_numbers = true)]
    count: Option<usize>,
    /// Zenoh configuration (JSON5); default: Zenoh's (a peer scouting by multicast).
    #[arg(long)]
    zenoh_config: Option<PathBuf>,
    /// Fail when no sample arrives for this many seconds.
    #[arg(long, value_parser = crate::common::positive, allow_negative_numbers = true)]
    timeout: Option<f64>,
}

/// Runs `listen`.
pub fn run(a: ListenArgs) -> Result<()> {
    crate::zenoh_io::listen(&a.key, a.count, a.zenoh_config.as_deref(), a.timeout)
}
