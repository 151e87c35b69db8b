//! The stages of the per-frame loop (paper Fig. 2), each written once above both backends: it
//! validates its parameters, calls the [`crate::compute::Engine`] for its kernels and finishes
//! their results on the host. No stage touches wgpu.

pub mod bow;
pub mod clusters;
pub mod corners;
pub mod icp;
pub mod local_map;
pub mod outliers;
pub mod plane;
pub mod recognition;
pub mod rectify;
pub mod search;
pub mod sift;
pub mod stereo;
pub mod svm;
pub mod track;
