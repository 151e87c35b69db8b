//! CPU kernels of aerograsp and the `#[repr(C)]` structs they share with the WGSL shaders.
//!
//! Every kernel here has a twin in `shaders/NAME.wgsl` with the same name, the same inputs in the
//! same order and the same loops. The ports are deliberately written to stay comparable with the
//! shaders, and every value that decides a discrete outcome (which corner, which disparity, which
//! pixel) is computed in integer arithmetic so that both backends agree bit for bit.
#![deny(missing_docs)]

pub mod epipolar_ssd;
pub mod icp_fit;
pub mod icp_nn;
pub mod image;
pub mod rectify;
pub mod rng;
pub mod shi_tomasi;
pub mod tcvf;
pub mod voxelize;

pub use image::GrayImage;

/// Why a CPU kernel refused its input.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum KernelError {
    /// A buffer's length does not match the dimensions it is described with.
    #[error("{what}: expected {expected} elements, got {got}")]
    BadLength {
        /// Which buffer.
        what: &'static str,
        /// Length implied by the dimensions.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// A parameter is outside the range the kernel's integer arithmetic is proven for.
    #[error("{name} = {value} is outside {range}")]
    OutOfRange {
        /// The parameter.
        name: &'static str,
        /// Its value.
        value: i64,
        /// The valid range, in words.
        range: &'static str,
    },
    /// A real-valued parameter is outside its valid range; the value as given (`-1`, `NaN`).
    #[error("{name} = {value} is outside {range}")]
    InvalidValue {
        /// The parameter.
        name: &'static str,
        /// Its value, formatted with `{:?}` (so `1e-21`, `NaN`, `-inf` read as given).
        value: String,
        /// The valid range, in words.
        range: &'static str,
    },
    /// The input is valid but the kernel cannot represent it (a range its integer arithmetic is
    /// not proven for).
    #[error("cannot {kernel}: {reason}")]
    Unrepresentable {
        /// What the kernel does, as a verb: `"voxelise at leaf 0.005"`.
        kernel: String,
        /// Why not.
        reason: &'static str,
    },
}
