//! One module per command: its arguments and its `run`.

pub mod cluster;
pub mod corners;
pub mod demo;
pub mod icp;
pub mod matching;
pub mod outliers;
pub mod plane;
pub mod simulate;
pub mod voxel;
