//! What several commands share: the backend option, the corner and matching options, and
//! output.

use std::io::Write;
use std::path::PathBuf;

use aerograsp::fallback::GrayImage;
use aerograsp::stages::corners::{CornerParams, Roi};
use aerograsp::stages::stereo::MatchParams;
use aerograsp::{Backend, Engine, Error, Result};
use clap::Args;

/// `--backend`.
#[derive(Args, Debug)]
pub struct BackendArg {
    /// Compute backend: auto (a hardware GPU if present, else CPU), cpu, or gpu (any adapter,
    /// software ones included). A GPU must pass a start-up self-test against the CPU first.
    /// Default: $AEROGRASP_BACKEND, else auto.
    #[arg(long, value_parser = parse_backend)]
    pub backend: Option<Backend>,
}

fn parse_backend(s: &str) -> std::result::Result<Backend, String> {
    s.parse().map_err(|e: Error| e.to_string())
}

impl BackendArg {
    /// The engine on the chosen backend; says which on stderr.
    pub fn engine(&self) -> Result<Engine> {
        let backend = match self.backend {
            Some(b) => b,
            None => Backend::from_env()?.unwrap_or_default(),
        };
        let engine = Engine::new(backend)?;
        if let Some(w) = engine.warning() {
            eprintln!("aerograsp: warning: {w}");
        }
        match engine.self_test_time() {
            Some(t) => eprintln!(
                "aerograsp: backend {backend} -> {} (self-test passed in {:.1} ms)",
                engine.description(),
                t.as_secs_f64() * 1e3
            ),
            None => eprintln!("aerograsp: backend {backend} -> {}", engine.description()),
        }
        Ok(engine)
    }
}

/// The corner detector's options; defaults from [`CornerParams::default`].
#[derive(Args, Debug)]
pub struct CornerArgs {
    /// Keep at most this many corners (0: all).
    #[arg(long, default_value_t = CornerParams::default().max_corners)]
    max_corners: usize,
    /// Minimal score as a fraction of the best one, in (0, 1].
    #[arg(long, default_value_t = CornerParams::default().quality)]
    quality: f64,
    /// Minimal distance between corners, pixels.
    #[arg(long, default_value_t = CornerParams::default().min_distance)]
    min_distance: f64,
    /// Window of the gradient sums, pixels (1..=31).
    #[arg(long, default_value_t = CornerParams::default().block_size)]
    block_size: u32,
    /// Region of interest `x,y,width,height`: corners only inside it.
    #[arg(long, value_parser = parse_roi)]
    roi: Option<Roi>,
    /// Mask image of the same size: corners only where it is non-zero.
    #[arg(long)]
    mask: Option<PathBuf>,
}

impl CornerArgs {
    /// The detector's parameters.
    pub fn params(&self) -> CornerParams {
        CornerParams {
            max_corners: self.max_corners,
            quality: self.quality,
            min_distance: self.min_distance,
            block_size: self.block_size,
            roi: self.roi,
        }
    }

    /// The mask image, when one was given.
    pub fn mask(&self) -> Result<Option<GrayImage>> {
        self.mask
            .as_deref()
            .map(aerograsp::formats::image::load_gray)
            .transpose()
    }
}

/// The matcher's options; defaults from [`MatchParams::default`].
#[derive(Args, Debug)]
pub struct MatchArgs {
    /// Smallest disparity searched, pixels.
    #[arg(long, default_value_t = MatchParams::default().min_disparity, allow_negative_numbers = true)]
    min_disparity: i32,
    /// Largest disparity searched, pixels; at most 1024 disparities in all.
    #[arg(long, default_value_t = MatchParams::default().max_disparity, allow_negative_numbers = true)]
    max_disparity: i32,
    /// Template side, odd, 1..=15 pixels.
    #[arg(long, default_value_t = MatchParams::default().template)]
    template: u32,
    /// Largest normalised SSD score SSD / (N² · 255²) accepted.
    #[arg(long, default_value_t = MatchParams::default().max_score)]
    max_score: f64,
    /// Uniqueness margin in percent (second best must be this much worse), 0..=100.
    #[arg(long, default_value_t = MatchParams::default().uniqueness)]
    uniqueness: u32,
    /// Skip the left–right consistency check.
    #[arg(long)]
    no_lr_check: bool,
    /// Largest disparity difference of the left–right check, pixels.
    #[arg(long, default_value_t = MatchParams::default().lr_tolerance)]
    lr_tolerance: u32,
    /// Nearest depth kept, metres.
    #[arg(long, default_value_t = MatchParams::default().min_depth)]
    min_depth: f64,
    /// Farthest depth kept, metres.
    #[arg(long, default_value_t = MatchParams::default().max_depth)]
    max_depth: f64,
}

impl MatchArgs {
    /// The matcher's parameters.
    pub fn params(&self) -> MatchParams {
        MatchParams {
            template: self.template,
            min_disparity: self.min_disparity,
            max_disparity: self.max_disparity,
            max_score: self.max_score,
            uniqueness: self.uniqueness,
            lr_check: !self.no_lr_check,
            lr_tolerance: self.lr_tolerance,
            min_depth: self.min_depth,
            max_depth: self.max_depth,
        }
    }
}

/// `x,y,z`.
pub fn parse_vec3(s: &str) -> std::result::Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| {
            p.trim()
                .parse::<f64>()
                .map_err(|_| format!("'{p}' is not a number"))
        })
        .collect::<std::result::Result<_, _>>()?;
    match v[..] {
        [x, y, z] => Ok([x, y, z]),
        _ => Err("expected x,y,z".into()),
    }
}

fn parse_roi(s: &str) -> std::result::Result<Roi, String> {
    let v: Vec<u32> = s
        .split(',')
        .map(|p| {
            p.trim()
                .parse::<u32>()
                .map_err(|_| format!("'{p}' is not a pixel count"))
        })
        .collect::<std::result::Result<_, _>>()?;
    match v[..] {
        [x, y, width, height] if width > 0 && height > 0 => Ok(Roi {
            x,
            y,
            width,
            height,
        }),
        _ => Err("expected x,y,width,height with width, height > 0".into()),
    }
}

/// Writes lines to stdout; a closed pipe ends the output quietly.
pub fn emit(mut lines: impl Iterator<Item = String>) -> Result<()> {
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let res = lines
        .try_for_each(|l| writeln!(out, "{l}"))
        .and_then(|_| out.flush());
    match res {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(Error::io("<stdout>", e)),
        _ => Ok(()),
    }
}
