//! One module per command: its arguments and its `run`.

pub mod bench;
pub mod cluster;
pub mod config;
pub mod corners;
pub mod demo;
pub mod eval;
pub mod icp;
pub mod listen;
pub mod matching;
pub mod outliers;
pub mod plane;
pub mod run;
pub mod simulate;
pub mod train;
pub mod voxel;
