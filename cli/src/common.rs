//! What several commands share: the backend option, the corner and matching options, and
//! output.

use std::io::Write;
use std::path::{Path, PathBuf};

use aerograsp::fallback::GrayImage;
use aerograsp::formats::cloud::read_cloud;
use aerograsp::geometry::PointCloud;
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
        if engine.is_software_gpu() {
            eprintln!(
                "aerograsp: note: this GPU is a software rasteriser on the CPU: the same results \
                 as --backend cpu, 10-40x slower (ICP 100-200x; for testing the GPU path, not for speed)"
            );
        }
        Ok(engine)
    }
}

/// The corner detector's options; defaults from [`CornerParams::default`].
#[derive(Args, Debug)]
pub struct CornerArgs {
    /// Keep at most this many corners (0: all).
    #[arg(long, default_value_t = CornerParams::default().max_corners, allow_negative_numbers = true)]
    max_corners: usize,
    /// Minimal score as a fraction of the best one, in (0, 1].
    #[arg(long, default_value_t = CornerParams::default().quality, value_parser = fraction, allow_negative_numbers = true)]
    quality: f64,
    /// Minimal distance between corners, pixels, 0..=1000000.
    #[arg(long, default_value_t = CornerParams::default().min_distance, value_parser = min_distance, allow_negative_numbers = true)]
    min_distance: f64,
    /// Window of the gradient sums, pixels (1..=31).
    #[arg(long, default_value_t = CornerParams::default().block_size, value_parser = block_size, allow_negative_numbers = true)]
    block_size: u32,
    /// Region of interest `x,y,width,height`: corners only inside it.
    #[arg(long, value_parser = parse_roi, allow_hyphen_values = true)]
    roi: Option<Roi>,
    /// Mask image of the same size: corners only where it is non-zero (any channel, at the
    /// file's own bit depth: a 16-bit label of 1 counts).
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

    /// The mask image, when one was given, checked to be of `image`'s size.
    pub fn mask(&self, image: (&Path, &GrayImage)) -> Result<Option<GrayImage>> {
        let Some(path) = self.mask.as_deref() else {
            return Ok(None);
        };
        let mask = aerograsp::formats::image::load_mask(path)?;
        same_size(image, (path, &mask))?;
        Ok(Some(mask))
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
    #[arg(long, default_value_t = MatchParams::default().template, value_parser = template, allow_negative_numbers = true)]
    template: u32,
    /// Largest normalised SSD score SSD / (N² · 255²) accepted.
    #[arg(long, default_value_t = MatchParams::default().max_score, value_parser = non_negative, allow_negative_numbers = true)]
    max_score: f64,
    /// Uniqueness margin in percent (second best must be this much worse), 0..=100.
    #[arg(long, default_value_t = MatchParams::default().uniqueness, value_parser = uniqueness, allow_negative_numbers = true)]
    uniqueness: u32,
    /// Skip the left–right consistency check.
    #[arg(long)]
    no_lr_check: bool,
    /// Largest disparity difference of the left–right check, pixels.
    #[arg(long, default_value_t = MatchParams::default().lr_tolerance, allow_negative_numbers = true)]
    lr_tolerance: u32,
    /// Nearest depth kept, metres.
    #[arg(long, default_value_t = MatchParams::default().min_depth, value_parser = non_negative, allow_negative_numbers = true)]
    min_depth: f64,
    /// Farthest depth kept, metres.
    #[arg(long, default_value_t = MatchParams::default().max_depth, value_parser = positive_or_inf, allow_negative_numbers = true)]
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

/// A number as clap's value parsers take it: the text as given is in every message.
fn number(s: &str) -> std::result::Result<f64, String> {
    s.trim()
        .parse::<f64>()
        .map_err(|_| "not a number".to_string())
}

/// A finite number.
pub fn finite(s: &str) -> std::result::Result<f64, String> {
    match number(s)? {
        v if v.is_finite() => Ok(v),
        _ => Err("must be finite".into()),
    }
}

/// A finite number > 0.
pub fn positive(s: &str) -> std::result::Result<f64, String> {
    match finite(s)? {
        v if v > 0.0 => Ok(v),
        _ => Err("must be > 0".into()),
    }
}

/// A number > 0, `inf` included (no limit).
fn positive_or_inf(s: &str) -> std::result::Result<f64, String> {
    match number(s)? {
        v if v > 0.0 => Ok(v),
        v if v.is_nan() => Err("not a number".into()),
        _ => Err("must be > 0".into()),
    }
}

/// A finite number >= 0.
pub fn non_negative(s: &str) -> std::result::Result<f64, String> {
    match finite(s)? {
        v if v >= 0.0 => Ok(v),
        _ => Err("must be >= 0".into()),
    }
}

/// A number in (0, 1].
fn fraction(s: &str) -> std::result::Result<f64, String> {
    match finite(s)? {
        v if v > 0.0 && v <= 1.0 => Ok(v),
        _ => Err("must be in (0, 1]".into()),
    }
}

/// `--min-distance`: 0..=[`corners::MAX_MIN_DISTANCE`] pixels.
fn min_distance(s: &str) -> std::result::Result<f64, String> {
    match non_negative(s)? {
        v if v <= aerograsp::stages::corners::MAX_MIN_DISTANCE => Ok(v),
        _ => Err(format!(
            "must be at most {} pixels",
            aerograsp::stages::corners::MAX_MIN_DISTANCE
        )),
    }
}

/// A whole number in `lo..=hi`.
fn int_in(s: &str, lo: u32, hi: u32) -> std::result::Result<u32, String> {
    match s.trim().parse::<i64>() {
        Ok(v) if (i64::from(lo)..=i64::from(hi)).contains(&v) => Ok(v as u32),
        Ok(_) => Err(format!("must be in {lo}..={hi}")),
        Err(_) => Err(format!("not a whole number (it must be in {lo}..={hi})")),
    }
}

/// `--block-size`: 1..=[`aerograsp::fallback::shi_tomasi::MAX_BLOCK_SIZE`] pixels.
fn block_size(s: &str) -> std::result::Result<u32, String> {
    int_in(s, 1, aerograsp::fallback::shi_tomasi::MAX_BLOCK_SIZE)
}

/// `--template`: an odd side in 1..=15 pixels.
fn template(s: &str) -> std::result::Result<u32, String> {
    let max = 2 * aerograsp::fallback::epipolar_ssd::MAX_HALF + 1;
    match int_in(s, 1, max)? {
        v if v % 2 == 1 => Ok(v),
        _ => Err(format!("must be odd (1, 3, …, {max})")),
    }
}

/// `--uniqueness`: 0..=100 percent.
fn uniqueness(s: &str) -> std::result::Result<u32, String> {
    int_in(s, 0, aerograsp::fallback::epipolar_ssd::MAX_UNIQUENESS)
}

/// Reads a cloud and drops its points with a NaN or infinite coordinate, saying on stderr how
/// many (every command treats such points the same way, as PCL's `removeNaNFromPointCloud`).
pub fn read_points(path: &Path) -> Result<PointCloud> {
    let mut cloud = read_cloud(path)?;
    let dropped = cloud.retain_finite();
    if dropped > 0 {
        eprintln!(
            "aerograsp: {}: dropped {dropped} of {} points with a NaN or infinite coordinate",
            path.display(),
            dropped + cloud.len()
        );
    }
    Ok(cloud)
}

/// An error naming `b` unless the images `a` and `b` (path, image) have the same size.
pub fn same_size(a: (&Path, &GrayImage), b: (&Path, &GrayImage)) -> Result<()> {
    let (sa, sb) = ((a.1.width(), a.1.height()), (b.1.width(), b.1.height()));
    if sa != sb {
        return Err(Error::file(
            b.0,
            format!(
                "{}x{} pixels, but {} is {}x{}; the images must have the same size",
                sb.0,
                sb.1,
                a.0.display(),
                sa.0,
                sa.1
            ),
        ));
    }
    Ok(())
}

/// The path as it would be opened: canonical when it (or its folder) exists.
fn resolved(p: &Path) -> PathBuf {
    if let Ok(c) = p.canonicalize() {
        return c;
    }
    match (p.parent(), p.file_name()) {
        (Some(dir), Some(name)) => {
            let dir = if dir.as_os_str().is_empty() {
                Path::new(".")
            } else {
                dir
            };
            dir.canonicalize()
                .map(|d| d.join(name))
                .unwrap_or_else(|_| p.to_path_buf())
        }
        _ => p.to_path_buf(),
    }
}

/// Refuses the same output path given twice, and an output over an input unless `force`.
pub fn check_outputs(inputs: &[&Path], outputs: &[&Path], force: bool) -> Result<()> {
    let ins: Vec<PathBuf> = inputs.iter().map(|p| resolved(p)).collect();
    let outs: Vec<PathBuf> = outputs.iter().map(|p| resolved(p)).collect();
    for (i, o) in outs.iter().enumerate() {
        if outs[..i].contains(o) {
            return Err(Error::file(
                outputs[i],
                "given twice as an output; each output needs its own file",
            ));
        }
        if !force && ins.contains(o) {
            return Err(Error::file(
                outputs[i],
                "is also an input; pass --force to overwrite it",
            ));
        }
    }
    Ok(())
}

/// `x,y,z`.
pub fn parse_vec3(s: &str) -> std::result::Result<[f64; 3], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| match p.trim().parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            Ok(_) => Err(format!("'{p}' is not finite")),
            Err(_) => Err(format!("'{p}' is not a number")),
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

/// Refuses an output file path before minutes of work: a folder, something that is not a
/// plain file (a device, a pipe: an atomic write would replace it) or a path whose folder does
/// not exist. `what` ends the message ("--out names the model file").
pub fn check_out_file(path: &Path, what: &str) -> Result<()> {
    if path.is_dir() {
        return Err(Error::file(path, format!("is a folder; {what}")));
    }
    if let Ok(m) = std::fs::symlink_metadata(path) {
        if !m.file_type().is_file() {
            return Err(Error::file(
                path,
                format!("exists and is not a plain file; {what}"),
            ));
        }
    }
    let parent = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    if !parent.is_dir() {
        return Err(Error::file(path, "its folder does not exist"));
    }
    Ok(())
}

/// `--threads`: 1..=[`aerograsp::compute::engine::MAX_THREADS`].
pub fn threads(s: &str) -> std::result::Result<usize, String> {
    let max = aerograsp::compute::engine::MAX_THREADS;
    match s.trim().parse::<usize>() {
        Ok(n) if (1..=max).contains(&n) => Ok(n),
        _ => Err(format!("must be a whole number in 1..={max}")),
    }
}
