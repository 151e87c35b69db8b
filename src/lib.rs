//! aerograsp: object extraction for aerial manipulation with low-cost, unsynchronised stereo
//! cameras, after Ramon Soria, Bevec, Arrue, Ude and Ollero, *Extracting Objects for Aerial
//! Manipulation on UAVs Using Low Cost Stereo Sensors*, Sensors 2016.
//!
//! Every compute kernel exists twice with identical semantics: a CPU port in
//! [`aerograsp_fallback`] and a WGSL shader driven by [`compute::gpu`] (feature `gpu`). Which one runs is
//! chosen explicitly with a [`Backend`].
#![deny(missing_docs)]

pub mod compute;
pub mod error;
pub mod evaluation;
pub mod formats;
pub mod geometry;
pub mod pipeline;
pub mod stages;

pub use aerograsp_fallback as fallback;
pub use compute::{Backend, Engine};
pub use error::{Error, Result};
