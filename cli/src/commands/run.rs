//! `aerograsp run`: replays a EuRoC-layout recording through the pipeline.

use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use aerograsp::formats::cloud::write_cloud;
use aerograsp::formats::euroc::{pair_frames, read_recording, FramePair};
use aerograsp::formats::model::read_model;
use aerograsp::formats::results::{
    object_records, objects_json, report_json, write_objects, write_tum, TumPose,
};
use aerograsp::geometry::PointCloud;
use aerograsp::pipeline::{Config, FrameReport, IcpOutcome, ImuSample, Pipeline};
use aerograsp::stages::recognition::Recogniser;
use aerograsp::{Engine, Error, Result};
use clap::Args;

use crate::common::{emit, BackendArg};
use crate::overlay;

/// Arguments of `run`.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// The recording: the folder that holds `mav0/` (EuRoC layout, ours or a real one).
    dataset: PathBuf,
    /// Output folder (created): objects.json, trajectory.txt, frames.jsonl, timings.csv,
    /// map.ply and overlays/.
    #[arg(long)]
    out: PathBuf,
    /// Pipeline configuration (TOML; see `aerograsp config --default`). Default: the paper's.
    #[arg(long)]
    config: Option<PathBuf>,
    /// A recognition model from `aerograsp train`: objects.json then gives each candidate a
    /// label, category, confidence and whether it is rejected ("not an object"), and
    /// frames.jsonl each frame's probabilities.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Process only the first N stereo pairs (N >= 1).
    #[arg(long, value_parser = at_least_one, allow_negative_numbers = true)]
    frames: Option<usize>,
    /// CPU threads for the matching, 1..=256 (the outputs are the same for any count).
    #[arg(long, default_value_t = 1, value_parser = crate::common::threads, allow_negative_numbers = true)]
    threads: usize,
    #[command(flatten)]
    backend: BackendArg,
    /// Also publish over Zenoh (feature `zenoh`): each report on aerograsp/ROBOT/frame (the
    /// frames.jsonl line) and the objects after it on aerograsp/ROBOT/objects (objects.json),
    /// JSON text.
    #[arg(long)]
    publish: bool,
    /// Zenoh configuration (JSON5) for --publish; default: Zenoh's (a peer scouting by
    /// multicast).
    #[arg(long, requires = "publish")]
    zenoh_config: Option<PathBuf>,
    /// The robot's name in the key expressions (one key chunk: letters, digits, _ - .).
    #[arg(long, default_value = "drone", requires = "publish")]
    robot: String,
    /// Before the first frame, wait up to this many seconds for a subscriber of both keys
    /// (0: publish at once; samples nobody subscribes to are lost).
    #[arg(long, default_value_t = 0.0, requires = "publish", value_parser = crate::common::non_negative, allow_negative_numbers = true)]
    wait_subscribers: f64,
}

/// `--frames`: a whole number >= 1.
fn at_least_one(s: &str) -> std::result::Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err("must be a whole number >= 1".into()),
    }
}

/// Environment variable `AEROGRASP_GPU_LOSS_AT_FRAME=N`: the GPU behaves as lost from pair N
/// on ([`Pipeline::simulate_device_loss`]), to test what a lost GPU does to a run (the frame
/// reports the fault, the rest runs on the CPU).
pub const GPU_LOSS_ENV: &str = "AEROGRASP_GPU_LOSS_AT_FRAME";

/// Reads a configuration file, or the defaults.
pub fn load_config(path: Option<&Path>) -> Result<Config> {
    match path {
        None => Ok(Config::default()),
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| Error::io(p, e))?;
            Config::from_toml(&text).map_err(|e| match e {
                // The file named once, then the key (or the TOML error) and the problem.
                Error::InvalidParameter {
                    name: "config",
                    message,
                } => Error::file(p, message),
                Error::InvalidParameter { name, message } => {
                    Error::file(p, format!("{name}: {message}"))
                }
                other => other.in_file(p),
            })
        }
    }
}

/// A frame this long after the last IMU sample is past the IMU's end.
const IMU_GAP_NS: i64 = 100_000_000;

/// What a replay did.
#[derive(Debug)]
pub struct RunSummary {
    /// Stereo pairs processed.
    pub frames: usize,
    /// Pairs found blurry.
    pub blurry: usize,
    /// Pairs whose ICP alignment was accepted.
    pub accepted: usize,
    /// Pairs whose ICP alignment was rejected.
    pub rejected: usize,
    /// Sharp pairs whose vision stages did not run (too far apart in time, before the first
    /// IMU sample, too uncertain a right camera, too few points; `frames.jsonl` gives each
    /// one's reason).
    pub skipped: usize,
    /// Final candidates.
    pub objects: usize,
    /// Map points at the end.
    pub map_points: usize,
    /// Seconds spent in the pipeline (not reading images nor writing outputs).
    pub pipeline_seconds: f64,
    /// The engine's description.
    pub backend: String,
}

impl RunSummary {
    /// Pipeline frames per second.
    pub fn fps(&self) -> f64 {
        self.frames as f64 / self.pipeline_seconds.max(1e-9)
    }

    /// The one-line summary `run` prints.
    pub fn line(&self) -> String {
        format!(
            "frames {} (blurry {}, not aligned {}, icp accepted {}, rejected {}), objects {}, \
             map {} points, {:.1} frames/s on {}",
            self.frames,
            self.blurry,
            self.skipped,
            self.accepted,
            self.rejected,
            self.objects,
            self.map_points,
            self.fps(),
            self.backend
        )
    }
}

/// Gives the pipeline the gyro of the samples of `imu` from `next` on up to `GYRO_AHEAD_NS`
/// past `t_ns` ([`Pipeline::push_gyro_ahead`]): a recording holds the IMU past each pair. A
/// refused reading leaves the pair on the recent mean gyro; `push_imu` reports the sample when
/// it reaches it.
pub fn push_gyro_ahead(
    pipeline: &mut Pipeline,
    imu: &[ImuSample],
    next: usize,
    t_ns: i64,
) -> Result<()> {
    let ahead = imu.get(next..).unwrap_or(&[]);
    let end = ahead
        .iter()
        .position(|s| s.t_ns > t_ns.saturating_add(GYRO_AHEAD_NS))
        .unwrap_or(ahead.len());
    match pipeline.push_gyro_ahead(&ahead[..end]) {
        Ok(()) | Err(Error::InvalidParameter { .. }) => Ok(()),
        Err(e) => Err(e),
    }
}

/// How far past a pair's right capture the gyro is given: more than half the longest readout
/// plus an IMU period.
const GYRO_AHEAD_NS: i64 = 50_000_000;

/// Pushes the samples of `imu` from `*next` on up to time `t_ns` (inclusive) and moves `*next`
/// past them. A sample the pipeline refuses changes nothing (the next report lists it).
pub fn push_imu_until(
    pipeline: &mut Pipeline,
    imu: &[ImuSample],
    next: &mut usize,
    t_ns: i64,
) -> Result<()> {
    while let Some(s) = imu.get(*next).filter(|s| s.t_ns <= t_ns) {
        match pipeline.push_imu(*s) {
            Ok(()) | Err(Error::InvalidParameter { .. }) => {}
            Err(e) => return Err(e),
        }
        *next += 1;
    }
    Ok(())
}

const TIMINGS_HEADER: &str =
    "frame,blur,rectify,floor_mask,corners,matching,filter,tracking,icp,map,floor,candidates,recognition,total";

fn timings_line(r: &FrameReport) -> String {
    let t = &r.timings;
    format!(
        "{},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3}",
        r.frame,
        t.blur,
        t.rectify,
        t.floor_mask,
        t.corners,
        t.matching,
        t.filter,
        t.tracking,
        t.icp,
        t.map,
        t.floor,
        t.candidates,
        t.recognition,
        t.total
    )
}

fn tum(r: &FrameReport) -> TumPose {
    let [w, x, y, z] = r.pose.orientation;
    TumPose {
        t_ns: r.t_ns,
        position: r.pose.position,
        q_xyzw: [x, y, z, w],
    }
}

/// Receives each frame as `run` writes it: the report's `frames.jsonl` line, then the
/// candidates after it as `objects.json` text (`run --publish` sends both over Zenoh).
pub trait FrameSink {
    /// One frame.
    fn frame(&mut self, report_line: &str, objects_json: &str) -> Result<()>;
}

/// Replays `dataset` through a pipeline on `engine` and writes the outputs into `out`; each
/// frame goes to `sink` too.
#[expect(clippy::too_many_arguments, reason = "the run's inputs")]
pub fn replay(
    dataset: &Path,
    out: &Path,
    config: Config,
    engine: Engine,
    max_frames: Option<usize>,
    progress: bool,
    recogniser: Option<Recogniser>,
    mut sink: Option<&mut dyn FrameSink>,
) -> Result<RunSummary> {
    let rec = read_recording(dataset)?;
    let imu = rec.pipeline_imu()?;
    let calibration = rec.stereo_rig()?;
    let mut pairs = pair_frames(&rec.cam0.frames, &rec.cam1.frames);
    if let Some(n) = max_frames {
        pairs.truncate(n);
    }
    if pairs.is_empty() {
        return Err(Error::param(
            "dataset",
            format!(
                "{}: no stereo pairs to replay ({} frames in mav0/cam0/data.csv, {} in mav0/cam1/data.csv)",
                dataset.display(),
                rec.cam0.frames.len(),
                rec.cam1.frames.len()
            ),
        ));
    }
    // Timestamps in another unit than nanoseconds (µs, ms) space the frames far from the
    // camera's rate: say so once.
    let mut gaps: Vec<i64> = rec
        .cam0
        .frames
        .windows(2)
        .map(|w| w[1].t_ns - w[0].t_ns)
        .collect();
    if !gaps.is_empty() && rec.cam0.rate_hz > 0.0 {
        let mid = gaps.len() / 2;
        let median = *gaps.select_nth_unstable(mid).1 as f64 * 1e-9;
        let nominal = 1.0 / rec.cam0.rate_hz;
        if !(0.2..=5.0).contains(&(median / nominal)) {
            eprintln!(
                "aerograsp: warning: {}: the frames are {median:.3e} s apart (median), where rate_hz {} of its sensor.yaml says {nominal:.3e} s: are the timestamps in nanoseconds?",
                dataset.join("mav0/cam0/data.csv").display(),
                rec.cam0.rate_hz
            );
        }
    }
    // Frames past the IMU's end are only predicted from the last sample: say so once.
    if let (Some(last), Some(end)) = (imu.last(), pairs.last()) {
        let after = |p: &&FramePair| rec.cam0.frames[p.left].t_ns > last.t_ns + IMU_GAP_NS;
        if after(&end) {
            eprintln!(
                "aerograsp: warning: {}: the IMU ends at {} ns, before the last {} of {} frames (their orientation is the last sample's)",
                dataset.join("mav0/imu0/data.csv").display(),
                last.t_ns,
                pairs.iter().filter(after).count(),
                pairs.len()
            );
        }
    }
    // Outputs inside the recording would overwrite its files (objects0/objects.json is both).
    let mav0 = dataset.join("mav0");
    if let (Ok(o), Ok(m)) = (std::path::absolute(out), mav0.canonicalize()) {
        let o = o.canonicalize().unwrap_or(o);
        if o.starts_with(&m) {
            return Err(Error::param(
                "out",
                format!(
                    "{}: inside the recording's {} (its files would be overwritten)",
                    out.display(),
                    mav0.display()
                ),
            ));
        }
    }
    let overlay_every = config.output.overlay_every;
    let mut pipeline = Pipeline::with_engine(config, engine, &calibration)?;
    if let Some(r) = recogniser {
        pipeline.set_recogniser(r)?;
    }
    let backend = pipeline.backend_description();

    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    remove_stale_outputs(out)?;
    let overlays = out.join("overlays");
    if overlay_every > 0 {
        std::fs::create_dir_all(&overlays).map_err(|e| Error::io(&overlays, e))?;
    }
    let frames_path = out.join("frames.jsonl");
    let timings_path = out.join("timings.csv");
    let create = |p: &Path| {
        std::fs::File::create(p)
            .map(std::io::BufWriter::new)
            .map_err(|e| Error::io(p, e))
    };
    let mut frames_file = create(&frames_path)?;
    let mut timings_file = create(&timings_path)?;
    writeln!(timings_file, "{TIMINGS_HEADER}").map_err(|e| Error::io(&timings_path, e))?;

    let bar = if progress {
        indicatif::ProgressBar::new(pairs.len() as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    let mut summary = RunSummary {
        frames: 0,
        blurry: 0,
        accepted: 0,
        rejected: 0,
        skipped: 0,
        objects: 0,
        map_points: 0,
        pipeline_seconds: 0.0,
        backend: backend.clone(),
    };
    let mut trajectory = Vec::with_capacity(pairs.len());
    let mut next_imu = 0;
    let lose_gpu_at: Option<usize> = match std::env::var(GPU_LOSS_ENV) {
        Ok(v) => Some(
            v.trim()
                .parse()
                .map_err(|_| Error::param(GPU_LOSS_ENV, format!("{v:?} is not a frame number")))?,
        ),
        Err(_) => None,
    };
    // A frame that fails ends the run, but the outputs still describe the frames before it
    // (frames.jsonl, the trajectory, the objects and the map alike), and the error is returned
    // after them: nothing already computed is lost, and no output of an earlier run is left
    // beside them (see `remove_stale_outputs`).
    let mut failed = None;
    // The simulated loss: made at its pair, shown by the first frame after it that uses the
    // GPU (blurry and skipped pairs do not), which moves the pipeline onto the CPU.
    let mut loss_armed = false;
    for pair in &pairs {
        let mut frame = || -> Result<()> {
            if lose_gpu_at == Some(summary.frames) {
                if pipeline.simulate_device_loss() {
                    loss_armed = true;
                } else {
                    bar.suspend(|| {
                        eprintln!("aerograsp: warning: {GPU_LOSS_ENV}: the pipeline runs on the CPU, no GPU to lose");
                    });
                }
            }
            let t_left = rec.cam0.frames[pair.left].t_ns;
            let t_right = rec.cam1.frames[pair.right].t_ns;
            let left = rec.load_frame(0, pair.left)?;
            let right = rec.load_frame(1, pair.right)?;
            let start = Instant::now();
            push_imu_until(&mut pipeline, &imu, &mut next_imu, t_left)?;
            push_gyro_ahead(&mut pipeline, &imu, next_imu, t_left.max(t_right))?;
            let report = pipeline
                .push_stereo(&left, &right, t_left, t_right)
                .map_err(|e| {
                    // Name the image at fault: one of another size than its camera, else the left.
                    let (l, r) = (&rec.cam0, &rec.cam1);
                    let wrong_right = (right.width(), right.height())
                        != (r.sensor.width, r.sensor.height)
                        && (left.width(), left.height()) == (l.sensor.width, l.sensor.height);
                    let (cam, frame) = if wrong_right {
                        (1, &r.frames[pair.right])
                    } else {
                        (0, &l.frames[pair.left])
                    };
                    // Say which size is the image's and which its camera's sensor.yaml's.
                    let (img, cal) = if wrong_right { (&right, r) } else { (&left, l) };
                    let off_size = (img.width(), img.height()) != (cal.sensor.width, cal.sensor.height);
                    let e = match e {
                        Error::SizeMismatch { .. } if off_size => {
                            Error::param(
                                "image",
                                format!(
                                    "{}x{}, where mav0/cam{cam}/sensor.yaml gives a resolution of {}x{}",
                                    img.width(),
                                    img.height(),
                                    cal.sensor.width,
                                    cal.sensor.height
                                ),
                            )
                        }
                        e => e,
                    };
                    match rec.frame_path(cam, frame) {
                        Ok(path) => e.in_file(path),
                        Err(_) => e,
                    }
                })?;
            summary.pipeline_seconds += start.elapsed().as_secs_f64();
            summary.frames += 1;
            summary.blurry += usize::from(report.blur.blurry);
            match report.icp {
                IcpOutcome::Accepted { .. } => summary.accepted += 1,
                IcpOutcome::Rejected { .. } => summary.rejected += 1,
                IcpOutcome::NotRun { .. } => summary.skipped += usize::from(!report.blur.blurry),
            }
            for fault in &report.faults {
                bar.suspend(|| eprintln!("aerograsp: warning: frame {}: {fault}", report.frame));
            }
            // Only a frame with a fault can have switched the engine.
            if !report.faults.is_empty()
                && summary.backend == backend
                && pipeline.backend_description() != backend
            {
                summary.backend = format!(
                    "{} (the GPU failed at frame {})",
                    pipeline.backend_description(),
                    report.frame
                );
            }
            let line = report_json(&report)?;
            writeln!(frames_file, "{line}").map_err(|e| Error::io(&frames_path, e))?;
            if let Some(sink) = sink.as_deref_mut() {
                sink.frame(
                    &line,
                    &objects_json(&object_records(pipeline.candidates()))?,
                )?;
            }
            writeln!(timings_file, "{}", timings_line(&report))
                .map_err(|e| Error::io(&timings_path, e))?;
            trajectory.push(tum(&report));
            if overlay_every > 0 && report.frame % overlay_every == 0 {
                let img = overlay::draw(&left, &report, &calibration.left);
                let path = overlays.join(format!("{:06}.png", report.frame));
                img.save(&path)
                    .map_err(|e| Error::io(&path, std::io::Error::other(e.to_string())))?;
            }
            bar.inc(1);
            Ok(())
        };
        if let Err(e) = frame() {
            failed = Some(e);
            break;
        }
    }
    bar.finish_and_clear();
    let loss_shown = pipeline.backend_description() != backend;
    if let (Some(n), None, false) = (lose_gpu_at, &failed, loss_shown) {
        if loss_armed {
            eprintln!(
                "aerograsp: warning: {GPU_LOSS_ENV}={n}: no pair from {n} on used the GPU, so \
                 the loss showed nowhere"
            );
        } else if n >= pairs.len() {
            eprintln!(
                "aerograsp: warning: {GPU_LOSS_ENV}={n}: the recording has {} pairs (0..{}), \
                 so no loss was simulated",
                pairs.len(),
                pairs.len()
            );
        }
    }
    frames_file
        .flush()
        .map_err(|e| Error::io(&frames_path, e))?;
    timings_file
        .flush()
        .map_err(|e| Error::io(&timings_path, e))?;

    let objects = object_records(pipeline.candidates());
    summary.objects = objects.len();
    write_objects(&out.join("objects.json"), &objects)?;
    write_tum(&out.join("trajectory.txt"), &trajectory)?;
    let map = PointCloud::new(pipeline.map_points());
    summary.map_points = map.len();
    write_cloud(&map, &out.join("map.ply"))?;
    match failed {
        Some(e) => Err(e),
        None => Ok(summary),
    }
}

/// Removes what an earlier run (and `eval` of it) left in `out` that this run would not
/// replace: its overlays (`overlays/NNNNNN.png`), `eval.json` and `errors.png`. Other files
/// stay.
fn remove_stale_outputs(out: &Path) -> Result<()> {
    let remove = |p: &Path| match std::fs::remove_file(p) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(Error::io(p, e)),
        _ => Ok(()),
    };
    remove(&out.join("eval.json"))?;
    remove(&out.join("errors.png"))?;
    let overlays = out.join("overlays");
    let Ok(entries) = std::fs::read_dir(&overlays) else {
        return Ok(());
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        let stem = name.strip_suffix(".png").unwrap_or("");
        if stem.len() == 6 && stem.bytes().all(|b| b.is_ascii_digit()) {
            remove(&entry.path())?;
        }
    }
    Ok(())
}

/// Runs the recording and prints the summary.
pub fn run(a: RunArgs) -> Result<()> {
    let config = load_config(a.config.as_deref())?;
    let recogniser = match &a.model {
        Some(p) => Some(crate::model::from_file(&read_model(p)?, p)?),
        None => None,
    };
    let mut engine = a.backend.engine()?;
    engine.set_threads(a.threads)?;
    let progress = std::io::stderr().is_terminal();
    let mut sink = if a.publish {
        let prefix = crate::zenoh_io::robot_prefix(&a.robot)?;
        Some(crate::zenoh_io::ZenohSink::open(
            a.zenoh_config.as_deref(),
            &prefix,
            a.wait_subscribers,
        )?)
    } else {
        None
    };
    let s = replay(
        &a.dataset,
        &a.out,
        config,
        engine,
        a.frames,
        progress,
        recogniser,
        sink.as_mut().map(|s| s as &mut dyn FrameSink),
    )?;
    if let Some(sink) = sink {
        sink.close()?;
    }
    emit(std::iter::once(s.line()))
}
