//! The library's one error type.

use std::path::PathBuf;

/// Everything that can go wrong in aerograsp. Each variant carries what is needed to understand
/// the failure without a debugger: the file, the line, the sizes that disagree.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        source: std::io::Error,
    },
    /// An image file could not be decoded or encoded.
    #[error("{path}: {message}")]
    Image {
        /// The file.
        path: PathBuf,
        /// What the decoder said.
        message: String,
    },
    /// A calibration file (Middlebury `calib.txt`, Kalibr / EuRoC `sensor.yaml`) is malformed or
    /// inconsistent.
    #[error("{path}{}: {message}", at_line(*line))]
    Calibration {
        /// The file.
        path: PathBuf,
        /// 1-based line number, 0 when the problem is not tied to one line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A data file (CSV, JSON) is malformed.
    #[error("{path}{}: {message}", at_line(*line))]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number, 0 when the problem is not tied to one line.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A point-cloud file (PLY or PCD) is malformed, truncated or of an unsupported kind.
    #[error("{path}: {location}: {message}")]
    Cloud {
        /// The file.
        path: PathBuf,
        /// Where in the file: `"line 12"` for header and text problems, `"byte 345"` for binary
        /// data, `"extension"` when the file name itself is the problem.
        location: String,
        /// What is wrong.
        message: String,
    },
    /// A file given on the command line cannot be used as asked: an output named twice, an
    /// output over an input, a non-empty output folder, images of sizes that disagree.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// An error about the contents of a file, found after reading it (a cloud the stage cannot
    /// represent, an image the calibration does not fit).
    #[error("{path}: {source}")]
    InFile {
        /// The file.
        path: PathBuf,
        /// The error.
        source: Box<Error>,
    },
    /// Two images that must have equal sizes do not.
    #[error("image sizes differ: {left_width}x{left_height} and {right_width}x{right_height}")]
    SizeMismatch {
        /// Width of the first image.
        left_width: u32,
        /// Height of the first image.
        left_height: u32,
        /// Width of the second image.
        right_width: u32,
        /// Height of the second image.
        right_height: u32,
    },
    /// A parameter is outside its valid range.
    #[error("invalid parameter {name}: {message}")]
    InvalidParameter {
        /// The parameter's name as the CLI and config spell it.
        name: &'static str,
        /// Why the value is refused.
        message: String,
    },
    /// A CPU kernel refused its input.
    #[error(transparent)]
    Kernel(#[from] aerograsp_fallback::KernelError),
    /// The GPU backend was requested but no adapter could be found or opened.
    #[error("no GPU adapter: {0}")]
    NoAdapter(String),
    /// An input needs a GPU buffer or dispatch beyond the adapter's limits; refused before
    /// anything runs.
    #[error("GPU {kernel}: {what} needs {asked} bytes, above the adapter's {limit} of {max}")]
    GpuLimit {
        /// The kernel.
        kernel: &'static str,
        /// The buffer.
        what: &'static str,
        /// The wgpu limit's name.
        limit: &'static str,
        /// Bytes the input needs.
        asked: u64,
        /// The limit, bytes.
        max: u64,
    },
    /// A GPU kernel computed a different answer from its CPU twin in the start-up self-test:
    /// the driver is not trusted.
    #[error(
        "GPU self-test failed on {adapter}: kernel {kernel} differs from its CPU twin ({detail})"
    )]
    SelfTest {
        /// The adapter.
        adapter: String,
        /// The kernel that disagreed.
        kernel: &'static str,
        /// What differed.
        detail: String,
    },
    /// The GPU reported an error: validation, out of memory, or device loss.
    #[error("GPU error: {0}")]
    Gpu(String),
    /// Something outside aerograsp failed: the middleware a result is published on, ...
    #[error("{what}: {message}")]
    External {
        /// What failed (`"zenoh"`, ...).
        what: &'static str,
        /// Why.
        message: String,
    },
}

/// Shorthand for results of this crate.
pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    /// An [`Error::Io`] for `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.into(),
            source,
        }
    }

    /// An [`Error::Calibration`] for `path` at `line`.
    pub fn calib(path: impl Into<PathBuf>, line: usize, message: impl Into<String>) -> Self {
        Error::Calibration {
            path: path.into(),
            line,
            message: message.into(),
        }
    }

    /// An [`Error::Parse`] for `path` at `line`.
    pub fn parse(path: impl Into<PathBuf>, line: usize, message: impl Into<String>) -> Self {
        Error::Parse {
            path: path.into(),
            line,
            message: message.into(),
        }
    }

    /// An [`Error::SizeMismatch`] between images of sizes `a` and `b` (width, height).
    pub fn size_mismatch(a: (u32, u32), b: (u32, u32)) -> Self {
        Error::SizeMismatch {
            left_width: a.0,
            left_height: a.1,
            right_width: b.0,
            right_height: b.1,
        }
    }

    /// An [`Error::File`] for `path`.
    pub fn file(path: impl Into<PathBuf>, message: impl Into<String>) -> Self {
        Error::File {
            path: path.into(),
            message: message.into(),
        }
    }

    /// This error, said to be about `path` ([`Error::InFile`]).
    pub fn in_file(self, path: impl Into<PathBuf>) -> Self {
        Error::InFile {
            path: path.into(),
            source: Box::new(self),
        }
    }

    /// An [`Error::InvalidParameter`].
    pub fn param(name: &'static str, message: impl Into<String>) -> Self {
        Error::InvalidParameter {
            name,
            message: message.into(),
        }
    }
}

/// `:line` after a file's name, nothing for line 0 (a problem of the whole file, as a missing
/// key).
fn at_line(line: usize) -> String {
    if line == 0 {
        String::new()
    } else {
        format!(":{line}")
    }
}
