//! `aerograsp config`: the pipeline's configuration file.

use std::path::PathBuf;

use aerograsp::pipeline::config::DEFAULT_TOML;
use aerograsp::{Error, Result};
use clap::Args;

use crate::commands::run::load_config;

/// Arguments of `config`.
#[derive(Args, Debug)]
pub struct ConfigArgs {
    /// Print the default configuration, with a comment per key.
    #[arg(long, conflicts_with = "check")]
    default: bool,
    /// Check a configuration file: prints `ok` or names the bad key.
    #[arg(long)]
    check: Option<PathBuf>,
}

/// Prints the default file or checks one.
pub fn run(a: ConfigArgs) -> Result<()> {
    match (a.default, a.check) {
        (true, _) => {
            print!("{DEFAULT_TOML}");
            Ok(())
        }
        (false, Some(p)) => {
            load_config(Some(&p))?;
            println!("ok");
            Ok(())
        }
        (false, None) => Err(Error::param(
            "config",
            "give --default (print the defaults) or --check FILE",
        )),
    }
}
