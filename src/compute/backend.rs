//! Choosing the compute backend.

use std::fmt;
use std::str::FromStr;

use crate::{Error, Result};

/// Environment variable with the same meaning as `--backend`.
pub const BACKEND_ENV: &str = "AEROGRASP_BACKEND";

/// Which implementation of the kernels runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Backend {
    /// A hardware GPU adapter when one exists, else the CPU. Software adapters (lavapipe,
    /// llvmpipe) are not chosen by `auto`: the CPU port is faster than them.
    #[default]
    Auto,
    /// The CPU ports in `aerograsp-fallback`.
    Cpu,
    /// The WGSL kernels through wgpu, on any adapter including software ones; an error when none
    /// exists or the crate was built without the `gpu` feature.
    Gpu,
}

impl FromStr for Backend {
    type Err = Error;

    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "auto" => Ok(Backend::Auto),
            "cpu" => Ok(Backend::Cpu),
            "gpu" => Ok(Backend::Gpu),
            other => Err(Error::param(
                "backend",
                format!("'{other}' is not one of auto, cpu, gpu"),
            )),
        }
    }
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Backend::Auto => "auto",
            Backend::Cpu => "cpu",
            Backend::Gpu => "gpu",
        })
    }
}

impl Backend {
    /// The backend named by [`BACKEND_ENV`], or `None` when it is unset or empty.
    pub fn from_env() -> Result<Option<Self>> {
        match std::env::var(BACKEND_ENV) {
            Ok(v) if !v.trim().is_empty() => v.parse().map(Some),
            _ => Ok(None),
        }
    }
}
