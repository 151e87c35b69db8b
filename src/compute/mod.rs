//! The compute layer: the [`Backend`] choice and the dispatch-only [`Engine`], which runs every
//! kernel either as its CPU twin in [`crate::fallback`] or as its WGSL shader through
//! [`gpu`] (feature `gpu`).

pub mod backend;
pub mod engine;
#[cfg(feature = "gpu")]
pub mod gpu;
#[cfg(feature = "gpu")]
pub use gpu::{GpuCreations, GpuTraffic};

pub use backend::Backend;
pub use engine::{Engine, IcpNn, Remap};
