//! `aerograsp bench`: the whole loop's time per stage and frames per second on each backend.
//!
//! The frames come from a simulated recording rendered in memory (`--scenario`, `--seed`) or
//! from a recording's folder, read into memory before the clock starts, so that only the
//! pipeline is timed (`Pipeline::push_imu` and `push_stereo`), as `run` counts it. Each backend
//! replays the same frames through a pipeline of its own; with two backends the reports
//! (without their times) are compared, frame by frame, and the first difference is shown.

use std::path::{Path, PathBuf};
use std::time::Instant;

use aerograsp::fallback::GrayImage;
use aerograsp::formats::euroc::{pair_frames, read_recording};
use aerograsp::formats::model::read_model;
use aerograsp::geometry::StereoCalibration;
use aerograsp::pipeline::{Config, FrameReport, ImuSample, Pipeline, Timings};
use aerograsp::{Backend, Engine, Error, Result};
use aerograsp_sim::{Scenario, SimParams, Simulator};
use clap::Args;
use serde::Serialize;

use crate::commands::run::{load_config, push_gyro_ahead, push_imu_until};
use crate::common::{check_out_file, emit};
use aerograsp::formats::results::report_json;

/// Stage medians below this (a stage with nothing to do, recognition without a model) get
/// no speed-up: their ratio is the clock's noise.
const MEASURABLE_MS: f64 = 0.01;

/// Most frames a bench holds in memory (a 640x480 pair is 0.6 MB).
pub const MAX_FRAMES: usize = 2000;

fn parse_scenario(s: &str) -> std::result::Result<Scenario, String> {
    s.parse().map_err(|e: Error| e.to_string())
}

fn parse_frames(s: &str) -> std::result::Result<usize, String> {
    match s.trim().parse::<usize>() {
        Ok(n) if (1..=MAX_FRAMES).contains(&n) => Ok(n),
        _ => Err(format!("'{s}' is not a frame count in 1..={MAX_FRAMES}")),
    }
}

/// Which backends a bench measures.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BenchBackends {
    /// Both when a GPU adapter (software ones included) passes the self-test, else the CPU
    /// alone, with a line that says why.
    Auto,
    /// The CPU alone.
    Cpu,
    /// The GPU alone; an error without one.
    Gpu,
    /// The CPU and the GPU; an error without a GPU.
    Both,
}

fn parse_backends(s: &str) -> std::result::Result<BenchBackends, String> {
    match s.trim().to_ascii_lowercase().as_str() {
        "auto" => Ok(BenchBackends::Auto),
        "cpu" => Ok(BenchBackends::Cpu),
        "gpu" => Ok(BenchBackends::Gpu),
        "both" => Ok(BenchBackends::Both),
        other => Err(format!("'{other}' is not one of auto, cpu, gpu, both")),
    }
}

/// Arguments of `bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// A recording (the folder that holds `mav0/`, EuRoC layout) instead of a simulated one.
    dataset: Option<PathBuf>,
    /// The simulated scenario (laboratory, street1, street2 or testbed), rendered in memory.
    #[arg(long, value_parser = parse_scenario, default_value = "street1", conflicts_with = "dataset")]
    scenario: Scenario,
    /// Simulator seed.
    #[arg(
        long,
        default_value_t = 0,
        conflicts_with = "dataset",
        allow_negative_numbers = true
    )]
    seed: u64,
    /// Stereo pairs to replay (the first N of the recording), 1..=2000.
    #[arg(long, default_value_t = 200, value_parser = parse_frames, allow_negative_numbers = true)]
    frames: usize,
    /// Backends: auto (the CPU, and the GPU when an adapter passes the self-test, software
    /// ones included), cpu, gpu or both (an error without a GPU).
    #[arg(long, default_value = "auto", value_parser = parse_backends)]
    backend: BenchBackends,
    /// CPU threads for the matching, 1..=256 (the reports are the same for any count).
    #[arg(long, default_value_t = 1, value_parser = crate::common::threads, allow_negative_numbers = true)]
    threads: usize,
    /// Pipeline configuration (TOML). Default: the paper's.
    #[arg(long)]
    config: Option<PathBuf>,
    /// A recognition model from `aerograsp train`, so that recognition is timed too.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Also write the results as JSON to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Also draw the median time of each stage per backend as a bar chart (PNG).
    #[arg(long)]
    plot: Option<PathBuf>,
}

/// One stereo pair in memory.
struct Pair {
    left: GrayImage,
    right: GrayImage,
    t_left: i64,
    t_right: i64,
}

/// What a bench replays.
struct Input {
    /// What it is, in words.
    name: String,
    calibration: StereoCalibration,
    imu: Vec<ImuSample>,
    pairs: Vec<Pair>,
}

/// Median, least and most of one stage's times, milliseconds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct StageStats {
    /// Median.
    pub median_ms: f64,
    /// Least.
    pub min_ms: f64,
    /// Most.
    pub max_ms: f64,
}

impl StageStats {
    /// The statistics of `times` (none when empty).
    pub fn of(times: &[f64]) -> Option<StageStats> {
        let mut t: Vec<f64> = times.iter().copied().filter(|v| v.is_finite()).collect();
        if t.is_empty() {
            return None;
        }
        t.sort_by(f64::total_cmp);
        let n = t.len();
        let median = if n % 2 == 1 {
            t[n / 2]
        } else {
            0.5 * (t[n / 2 - 1] + t[n / 2])
        };
        Some(StageStats {
            median_ms: median,
            min_ms: t[0],
            max_ms: t[n - 1],
        })
    }
}

/// The stages of [`Timings`] in the order of the loop, with their names.
pub fn stage_times(t: &Timings) -> [(&'static str, f64); 13] {
    [
        ("blur", t.blur),
        ("rectify", t.rectify),
        ("floor_mask", t.floor_mask),
        ("corners", t.corners),
        ("matching", t.matching),
        ("filter", t.filter),
        ("tracking", t.tracking),
        ("icp", t.icp),
        ("map", t.map),
        ("floor", t.floor),
        ("candidates", t.candidates),
        ("recognition", t.recognition),
        ("total", t.total),
    ]
}

/// One backend's results.
#[derive(Clone, Debug, Serialize)]
pub struct BackendResult {
    /// `cpu` or `gpu`.
    pub backend: String,
    /// The engine, in words (the adapter for a GPU).
    pub description: String,
    /// Pairs replayed.
    pub frames: usize,
    /// Pairs that reached the vision stages (sharp, not skipped).
    pub vision_frames: usize,
    /// Seconds in the pipeline over all pairs.
    pub seconds: f64,
    /// Pairs per second over all pairs (blurry ones included, as `run` counts them).
    pub fps: f64,
    /// Pairs per second at the median time of a pair that reached the vision stages (none
    /// when no pair did).
    pub vision_fps: Option<f64>,
    /// Per stage, over the pairs that reached the vision stages (`total`: the whole pair).
    pub stages: Vec<(String, StageStats)>,
}

/// What `bench` measured.
#[derive(Clone, Debug, Serialize)]
pub struct BenchResult {
    /// The frames' source.
    pub input: String,
    /// Image size, pixels.
    pub width: u32,
    /// Image size, pixels.
    pub height: u32,
    /// Corners, disparity range and template of the configuration.
    pub settings: String,
    /// Each backend measured.
    pub backends: Vec<BackendResult>,
    /// CPU median over GPU median per stage, and `fps` GPU over CPU (both backends only).
    pub speedup: Option<Vec<(String, f64)>>,
    /// Whether both backends gave the same reports, times aside (both backends only).
    pub identical: Option<bool>,
    /// The first frame whose reports differ, if any.
    pub first_difference: Option<usize>,
    /// Why the GPU was not measured (`--backend auto` without a usable GPU).
    pub gpu_skipped: Option<String>,
}

fn simulated(scenario: Scenario, seed: u64, frames: usize) -> Result<Input> {
    let mut params = SimParams::new(scenario);
    params.seed = seed;
    // A frame more than asked: the pairing may drop the last one.
    params.seconds = (frames + 1) as f64 / params.fps;
    let sim = Simulator::new(&params)?;
    let [left, right] = sim.cameras().clone();
    let mut specs = sim.stereo_pairs();
    specs.truncate(frames);
    let pairs = specs
        .iter()
        .map(|(l, r)| Pair {
            left: sim.render(0, l.t, &l.options),
            right: sim.render(1, r.t, &r.options),
            t_left: l.t_ns,
            t_right: r.t_ns,
        })
        .collect();
    Ok(Input {
        name: format!("simulated {scenario}, seed {seed}"),
        calibration: StereoCalibration { left, right },
        imu: sim.pipeline_imu(),
        pairs,
    })
}

fn recorded(dataset: &Path, frames: usize) -> Result<Input> {
    let rec = read_recording(dataset)?;
    let calibration = rec.stereo_rig()?;
    let imu = rec.pipeline_imu()?;
    let mut index = pair_frames(&rec.cam0.frames, &rec.cam1.frames);
    index.truncate(frames);
    let pairs = index
        .iter()
        .map(|p| {
            Ok(Pair {
                left: rec.load_frame(0, p.left)?,
                right: rec.load_frame(1, p.right)?,
                t_left: rec.cam0.frames[p.left].t_ns,
                t_right: rec.cam1.frames[p.right].t_ns,
            })
        })
        .collect::<Result<Vec<Pair>>>()?;
    Ok(Input {
        name: format!("recording {}", dataset.display()),
        calibration,
        imu,
        pairs,
    })
}

/// Replays `input` on `engine`: the result and each pair's report line (times aside).
fn replay(
    input: &Input,
    config: &Config,
    engine: Engine,
    name: &str,
    model: Option<&Path>,
) -> Result<(BackendResult, Vec<String>)> {
    let description = match (engine.is_gpu(), engine.threads()) {
        (false, n) if n > 1 => format!("{} ({n} threads)", engine.description()),
        (false, _) => format!("{} (1 thread)", engine.description()),
        (true, _) => engine.description(),
    };
    let mut pipeline = Pipeline::with_engine(config.clone(), engine, &input.calibration)?;
    if let Some(p) = model {
        pipeline.set_recogniser(crate::model::from_file(&read_model(p)?, p)?)?;
    }
    let mut next = 0;
    let mut seconds = 0.0;
    let mut lines = Vec::with_capacity(input.pairs.len());
    let mut timings: Vec<Timings> = Vec::with_capacity(input.pairs.len());
    for pair in &input.pairs {
        let start = Instant::now();
        push_imu_until(&mut pipeline, &input.imu, &mut next, pair.t_left)?;
        push_gyro_ahead(
            &mut pipeline,
            &input.imu,
            next,
            pair.t_left.max(pair.t_right),
        )?;
        let report: FrameReport =
            pipeline.push_stereo(&pair.left, &pair.right, pair.t_left, pair.t_right)?;
        seconds += start.elapsed().as_secs_f64();
        if let Some(fault) = report.faults.first() {
            return Err(Error::param(
                "bench",
                format!(
                    "{name}: frame {}: {fault} (a bench must not mix backends)",
                    report.frame
                ),
            ));
        }
        // Rectification runs first in every pair that reaches the vision stages.
        if report.timings.rectify > 0.0 {
            timings.push(report.timings.clone());
        }
        lines.push(report_json(&report)?);
    }
    let names = stage_times(&Timings::default()).map(|(n, _)| n);
    let stages = names
        .iter()
        .enumerate()
        .filter_map(|(k, name)| {
            let times: Vec<f64> = timings.iter().map(|t| stage_times(t)[k].1).collect();
            StageStats::of(&times).map(|s| ((*name).to_owned(), s))
        })
        .collect::<Vec<_>>();
    let frames = input.pairs.len();
    let vision_fps = stages
        .iter()
        .find(|(n, _)| n == "total")
        .map(|(_, s)| 1e3 / s.median_ms.max(1e-9));
    Ok((
        BackendResult {
            backend: name.to_owned(),
            description,
            frames,
            vision_frames: timings.len(),
            seconds,
            fps: frames as f64 / seconds.max(1e-9),
            vision_fps,
            stages,
        },
        lines,
    ))
}

/// Engines with their names (`cpu`, `gpu`).
type Engines = Vec<(&'static str, Engine)>;

/// The engines to measure, and why the GPU is not one of them when `auto` left it out.
fn engines(which: BenchBackends, threads: usize) -> Result<(Engines, Option<String>)> {
    let cpu = || -> Result<Engine> {
        let mut e = Engine::new(Backend::Cpu)?;
        e.set_threads(threads)?;
        Ok(e)
    };
    let gpu = || -> Result<Engine> {
        let e = Engine::new(Backend::Gpu)?;
        if let Some(w) = e.warning() {
            eprintln!("aerograsp: warning: {w}");
        }
        Ok(e)
    };
    Ok(match which {
        BenchBackends::Cpu => (vec![("cpu", cpu()?)], None),
        BenchBackends::Gpu => (vec![("gpu", gpu()?)], None),
        BenchBackends::Both => (vec![("cpu", cpu()?), ("gpu", gpu()?)], None),
        BenchBackends::Auto => match gpu() {
            Ok(g) => (vec![("cpu", cpu()?), ("gpu", g)], None),
            Err(e) => (vec![("cpu", cpu()?)], Some(e.to_string())),
        },
    })
}

/// The first index where `a` and `b` differ (one ending before the other counts).
pub fn first_difference(a: &[String], b: &[String]) -> Option<usize> {
    a.iter()
        .zip(b)
        .position(|(x, y)| x != y)
        .or_else(|| (a.len() != b.len()).then(|| a.len().min(b.len())))
}

/// Measures the backends on `input`.
fn measure(
    input: &Input,
    config: &Config,
    which: BenchBackends,
    threads: usize,
    model: Option<&Path>,
) -> Result<BenchResult> {
    let (width, height) = input
        .pairs
        .first()
        .map_or((0, 0), |p| (p.left.width(), p.left.height()));
    if input.pairs.is_empty() {
        return Err(Error::param(
            "bench",
            format!("{}: no stereo pairs to replay", input.name),
        ));
    }
    let (engines, gpu_skipped) = engines(which, threads)?;
    let mut backends = Vec::new();
    let mut outputs = Vec::new();
    for (name, engine) in engines {
        let (r, lines) = replay(input, config, engine, name, model)?;
        backends.push(r);
        outputs.push(lines);
    }
    let (speedup, identical, first_difference) = match (backends.as_slice(), outputs.as_slice()) {
        ([cpu, gpu], [a, b]) => {
            let mut s: Vec<(String, f64)> = cpu
                .stages
                .iter()
                .filter_map(|(n, c)| {
                    let g = gpu.stages.iter().find(|(m, _)| m == n)?.1;
                    (g.median_ms >= MEASURABLE_MS && c.median_ms >= MEASURABLE_MS)
                        .then(|| (n.clone(), c.median_ms / g.median_ms))
                })
                .collect();
            s.push(("fps".into(), gpu.fps / cpu.fps.max(1e-12)));
            let first = first_difference(a, b);
            (Some(s), Some(first.is_none()), first)
        }
        _ => (None, None, None),
    };
    let m = &config.matching;
    Ok(BenchResult {
        input: input.name.clone(),
        width,
        height,
        settings: format!(
            "{} corners, disparities {}..={}, template {}",
            match config.corners.max_corners {
                0 => "all".to_string(),
                n => n.to_string(),
            },
            m.min_disparity,
            m.max_disparity,
            m.template
        ),
        backends,
        speedup,
        identical,
        first_difference,
        gpu_skipped,
    })
}

/// The table `bench` prints.
pub fn table(r: &BenchResult) -> Vec<String> {
    let mut out = vec![format!(
        "{} ({}x{}), {}",
        r.input, r.width, r.height, r.settings
    )];
    for b in &r.backends {
        out.push(if b.description.starts_with(&b.backend) {
            b.description.clone()
        } else {
            format!("{}: {}", b.backend, b.description)
        });
    }
    if let Some(why) = &r.gpu_skipped {
        out.push(format!("gpu: not measured: {why}"));
    }
    let mut head = format!("{:<12}", "stage [ms]");
    for b in &r.backends {
        head.push_str(&format!(
            " | {:>8} {:>8} {:>8}",
            format!("{} med", b.backend),
            "min",
            "max"
        ));
    }
    if r.speedup.is_some() {
        head.push_str(" | gpu/cpu");
    }
    if r.backends.iter().any(|b| !b.stages.is_empty()) {
        out.push(head);
    }
    let names: Vec<String> = r
        .backends
        .first()
        .map(|b| b.stages.iter().map(|(n, _)| n.clone()).collect())
        .unwrap_or_default();
    for n in &names {
        let mut line = format!("{n:<12}");
        for b in &r.backends {
            match b.stages.iter().find(|(m, _)| m == n) {
                Some((_, s)) => line.push_str(&format!(
                    " | {:>8.3} {:>8.3} {:>8.3}",
                    s.median_ms, s.min_ms, s.max_ms
                )),
                None => line.push_str(&format!(" | {:>8} {:>8} {:>8}", "-", "-", "-")),
            }
        }
        if let Some(s) = &r.speedup {
            match s.iter().find(|(m, _)| m == n) {
                Some((_, x)) => line.push_str(&format!(" | {x:>6.2}x")),
                None => line.push_str(" |      -"),
            }
        }
        out.push(line);
    }
    for b in &r.backends {
        out.push(match b.vision_fps {
            Some(v) => format!(
                "{}: {} pairs ({} through the vision stages) in {:.3} s: {:.1} frames/s, {v:.1} frames/s at the median vision pair",
                b.backend, b.frames, b.vision_frames, b.seconds, b.fps
            ),
            None => format!(
                "{}: {} pairs in {:.3} s: {:.1} frames/s; none reached the vision stages (blurry, or skipped while the velocity was unknown): no stage times",
                b.backend, b.frames, b.seconds, b.fps
            ),
        });
    }
    if let Some(s) = r
        .speedup
        .as_ref()
        .and_then(|s| s.iter().find(|(n, _)| n == "fps"))
    {
        out.push(format!("gpu/cpu speed-up: {:.2}x frames/s", s.1));
    }
    match (r.identical, r.first_difference) {
        (Some(true), _) => out.push("reports identical on both backends: yes".into()),
        (Some(false), Some(f)) => out.push(format!(
            "reports identical on both backends: NO (first difference at frame {f})"
        )),
        _ => {}
    }
    out
}

/// Runs the bench and prints the table.
pub fn run(a: BenchArgs) -> Result<()> {
    let config = load_config(a.config.as_deref())?;
    // Outputs that cannot be written fail before minutes of measuring.
    if let Some(p) = &a.json {
        check_out_file(p, "--json names the results file")?;
    }
    if let Some(p) = &a.plot {
        check_out_file(p, "--plot names the chart's PNG file")?;
        let png = p.extension().is_some_and(|e| e.eq_ignore_ascii_case("png"));
        if !png {
            return Err(Error::file(
                p,
                "--plot writes a PNG: the name must end in .png",
            ));
        }
    }
    if let (Some(j), Some(p)) = (&a.json, &a.plot) {
        let abs = |q: &Path| std::path::absolute(q).unwrap_or_else(|_| q.to_path_buf());
        if abs(j) == abs(p) {
            return Err(Error::file(j, "given to both --json and --plot"));
        }
    }
    if let Some(p) = &a.model {
        // Checked before the frames are rendered.
        crate::model::from_file(&read_model(p)?, p)?;
    }
    let input = match &a.dataset {
        Some(d) => recorded(d, a.frames)?,
        None => simulated(a.scenario, a.seed, a.frames)?,
    };
    let result = measure(&input, &config, a.backend, a.threads, a.model.as_deref())?;
    emit(table(&result).into_iter())?;
    if let Some(p) = &a.json {
        let text = serde_json::to_string_pretty(&result)
            .map_err(|e| Error::param("json", format!("cannot encode: {e}")))?;
        aerograsp::formats::write_atomic(p, (text + "\n").as_bytes())?;
    }
    if let Some(p) = &a.plot {
        crate::plot::stages_png(p, &result)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stage_stats_take_the_median_and_ignore_non_finite_times() {
        let s = StageStats::of(&[3.0, 1.0, 2.0]).unwrap();
        assert_eq!((s.median_ms, s.min_ms, s.max_ms), (2.0, 1.0, 3.0));
        let s = StageStats::of(&[4.0, f64::NAN, 1.0, 2.0, 8.0]).unwrap();
        assert_eq!((s.median_ms, s.min_ms, s.max_ms), (3.0, 1.0, 8.0));
        assert_eq!(StageStats::of(&[]), None);
        assert_eq!(StageStats::of(&[f64::INFINITY]), None);
    }

    #[test]
    fn reports_differ_where_a_line_differs_or_one_list_ends() {
        let l = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        assert_eq!(first_difference(&l(&["a", "b"]), &l(&["a", "b"])), None);
        assert_eq!(first_difference(&l(&["a", "b"]), &l(&["a", "c"])), Some(1));
        assert_eq!(first_difference(&l(&["a", "b"]), &l(&["a"])), Some(1));
        assert_eq!(first_difference(&l(&[]), &l(&["a"])), Some(0));
    }

    #[test]
    fn stage_names_follow_the_timings_fields() {
        let t = Timings {
            corners: 1.5,
            total: 9.0,
            ..Timings::default()
        };
        let s = stage_times(&t);
        assert_eq!(s[3], ("corners", 1.5));
        assert_eq!(s[12], ("total", 9.0));
        assert_eq!(s.iter().filter(|(_, v)| *v != 0.0).count(), 2);
    }
}
