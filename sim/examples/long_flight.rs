//! A long simulated flight through the pipeline, to check that its memory stays flat (the
//! robustness issue's 10-minute run):
//!
//! ```sh
//! cargo run --release -p aerograsp-sim --example long_flight -- [SCENARIO] [SECONDS] [BACKEND]
//! ```
//!
//! (defaults: street1, 600 s, cpu). Each stereo pair is rendered when it is due and dropped
//! after the pipeline took it, so nothing but the pipeline accumulates. A counting global
//! allocator follows the bytes live on the heap; every simulated minute a line gives them, their
//! peak, the map's points, the candidates and the process's resident memory (`VmRSS`, `VmHWM`).

use aerograsp::geometry::StereoCalibration;
use aerograsp::pipeline::{Config, Pipeline};
use aerograsp::Backend;
use aerograsp_sim::{Scenario, SimParams, Simulator};

#[path = "../../tests/common/counting_alloc.rs"]
mod counting_alloc;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

/// `VmRSS` and `VmHWM` of this process, kB (0 where /proc is missing).
fn rss_kb() -> (u64, u64) {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
            .unwrap_or(0)
    };
    (field("VmRSS:"), field("VmHWM:"))
}

fn mb(bytes: usize) -> f64 {
    bytes as f64 / 1e6
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let scenario: Scenario = args.first().map_or("street1", String::as_str).parse()?;
    let seconds: f64 = args.get(1).map_or(Ok(600.0), |s| s.parse())?;
    let backend: Backend = args.get(2).map_or("cpu", String::as_str).parse()?;
    let mut params = SimParams::new(scenario);
    params.seconds = seconds;
    let sim = Simulator::new(&params)?;
    let [left_cam, right_cam] = sim.cameras().clone();
    let imu = sim.pipeline_imu();
    let pairs = sim.stereo_pairs();
    let calibration = StereoCalibration {
        left: left_cam,
        right: right_cam,
    };
    let mut pipeline = Pipeline::new(Config::default(), backend, &calibration)?;
    println!(
        "{} s of {}, {} pairs, on {}",
        seconds,
        scenario.name(),
        pairs.len(),
        pipeline.backend_description()
    );
    println!("minute  live_MB  peak_MB  map_points  candidates  rss_MB  hwm_MB  pipeline_fps");
    let start = std::time::Instant::now();
    let mut in_pipeline = 0.0;
    let mut next_imu = 0;
    let mut next_minute = 60.0;
    let mut after_first_minute = None;
    counting_alloc::reset_peak();
    for (k, (l, r)) in pairs.iter().enumerate() {
        let (left, right) = (
            sim.render(0, l.t, &l.options),
            sim.render(1, r.t, &r.options),
        );
        let t0 = std::time::Instant::now();
        while next_imu < imu.len() && imu[next_imu].t_ns <= l.t_ns {
            pipeline.push_imu(imu[next_imu])?;
            next_imu += 1;
        }
        let report = pipeline.push_stereo(&left, &right, l.t_ns, r.t_ns)?;
        in_pipeline += t0.elapsed().as_secs_f64();
        drop((left, right));
        let last = k + 1 == pairs.len();
        if l.t >= next_minute || last {
            next_minute += 60.0;
            let (rss, hwm) = rss_kb();
            let live = counting_alloc::live();
            if after_first_minute.is_none() {
                after_first_minute = Some((live, report.map_points));
            }
            println!(
                "{:6.1}  {:7.2}  {:7.2}  {:10}  {:10}  {:6.1}  {:6.1}  {:12.1}",
                l.t / 60.0,
                mb(live),
                mb(counting_alloc::peak()),
                report.map_points,
                report.candidates.len(),
                rss as f64 / 1e3,
                hwm as f64 / 1e3,
                (k + 1) as f64 / in_pipeline
            );
        }
        if last {
            let (live0, map0) = after_first_minute.unwrap_or((0, 0));
            let live = counting_alloc::live();
            println!(
                "after minute 1 -> end: live heap {:+.2} MB, map {:+} points; peak heap {:.2} MB; \
                 {:.0} s wall",
                mb(live) - mb(live0),
                report.map_points as i64 - map0 as i64,
                mb(counting_alloc::peak()),
                start.elapsed().as_secs_f64()
            );
        }
    }
    Ok(())
}
