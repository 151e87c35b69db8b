//! The GPU pipeline creates buffers and bind groups only when an input outgrows what a kernel
//! holds (capacities grow in powers of two), and compute pipelines only at start-up: over a
//! simulated flight on the GPU most frames create nothing (before this was counted, every
//! frame created 8 buffers and 5 bind groups).
#![cfg(feature = "gpu")]

#[path = "../../tests/common/mod.rs"]
mod common;

use aerograsp::compute::GpuCreations;
use aerograsp::geometry::StereoCalibration;
use aerograsp::pipeline::{Config, Pipeline};
use aerograsp::Engine;
use aerograsp_sim::{Scenario, SimParams, Simulator};

/// Replays `seconds` of simulated street1 through a pipeline on the shared GPU device, calling
/// `each` once the pipeline is built (no report) and after every pair with its report;
/// `None` without an adapter.
fn replay_street1(
    seconds: f64,
    mut each: impl FnMut(Option<&aerograsp::pipeline::FrameReport>, &Pipeline),
) -> Option<()> {
    let ctx = common::gpu()?;
    let mut params = SimParams::new(Scenario::Street1);
    params.seconds = seconds;
    let sim = Simulator::new(&params).expect("simulator");
    let [left, right] = sim.cameras().clone();
    let imu = sim.pipeline_imu();
    let engine = Engine::on_gpu(ctx).expect("engine");
    let mut p = Pipeline::with_engine(
        Config::default(),
        engine,
        &StereoCalibration { left, right },
    )
    .expect("pipeline");
    each(None, &p);
    let mut next = 0;
    for (l, r) in sim.stereo_pairs() {
        while next < imu.len() && imu[next].t_ns <= l.t_ns {
            p.push_imu(imu[next]).expect("imu");
            next += 1;
        }
        let report = p
            .push_stereo(
                &sim.render(0, l.t, &l.options),
                &sim.render(1, r.t, &r.options),
                l.t_ns,
                r.t_ns,
            )
            .expect("pair");
        each(Some(&report), &p);
    }
    Some(())
}

/// The tests share one device, whose counters they read: one at a time.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn frames_after_warm_up_create_no_gpu_objects() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut per_frame: Vec<(usize, GpuCreations, bool, bool)> = Vec::new();
    let mut last = GpuCreations::default();
    let ran = replay_street1(6.0, |report, p| {
        let now = p.gpu_creations().expect("on the GPU");
        let (before, report) = (last, report);
        last = now;
        let Some(report) = report else { return };
        per_frame.push((
            report.frame,
            GpuCreations {
                buffers: now.buffers - before.buffers,
                bind_groups: now.bind_groups - before.bind_groups,
                pipelines: now.pipelines - before.pipelines,
            },
            report.corners > 0,
            !matches!(report.icp, aerograsp::pipeline::IcpOutcome::NotRun { .. }),
        ));
    });
    if ran.is_none() {
        return;
    }
    let vision: Vec<_> = per_frame.iter().filter(|f| f.2).collect();
    assert!(
        vision.len() >= 20,
        "{} frames reached the vision stages",
        vision.len()
    );
    let creating: Vec<_> = per_frame
        .iter()
        .filter(|(_, c, _, _)| *c != GpuCreations::default())
        .collect();
    assert!(
        creating.len() * 5 <= vision.len(),
        "{} of {} frames create GPU objects: {creating:?}",
        creating.len(),
        vision.len()
    );
    assert!(
        creating.iter().all(|(_, c, _, _)| c.pipelines == 0),
        "{creating:?}"
    );
    // The warm-up, up to the first frame that runs ICP, creates every kernel's objects once;
    // a later creating frame re-creates at most those of some kernels (a capacity
    // outgrown): none creates more than the warm-up did.
    let warm_end = per_frame.iter().position(|f| f.3).expect("a frame ran ICP");
    let warm = per_frame[..=warm_end]
        .iter()
        .fold(GpuCreations::default(), |a, f| GpuCreations {
            buffers: a.buffers + f.1.buffers,
            bind_groups: a.bind_groups + f.1.bind_groups,
            pipelines: a.pipelines + f.1.pipelines,
        });
    assert!(
        per_frame[warm_end + 1..]
            .iter()
            .all(|(_, c, _, _)| c.buffers <= warm.buffers && c.bind_groups <= warm.bind_groups),
        "warm-up {warm:?}, then {creating:?}"
    );
}

/// A frame's talk with the GPU: each kernel call is one submit and (mostly) one readback wait,
/// its passes and the copies of what the CPU needs encoded together, a count and a guess of
/// the results read back at once.
#[test]
fn a_frame_submits_once_per_kernel_call() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut rows = Vec::new();
    let mut last = aerograsp::compute::GpuTraffic::default();
    let ran = replay_street1(3.0, |report, p| {
        let now = p.gpu_traffic().expect("on the GPU");
        let (submits, waits) = (now.submits - last.submits, now.waits - last.waits);
        last = now;
        let Some(report) = report else { return };
        if report.corners > 0 {
            let iterations = match &report.icp {
                aerograsp::pipeline::IcpOutcome::Accepted { iterations, .. } => *iterations,
                _ => 0,
            };
            let probed = report.floor.hidden_points.is_some();
            rows.push((report.frame, submits, waits, iterations, probed));
        }
    });
    if ran.is_none() {
        return;
    }
    eprintln!("frame, submits, waits, ICP iterations: {rows:?}");
    assert!(rows.len() >= 20, "{rows:?}");
    for &(frame, submits, waits, _, _) in &rows {
        // Every submit is waited for once, with what its kernel's caller needs: no submit
        // without its readback, no second readback for a count's results.
        assert_eq!(submits, waits, "frame {frame}");
    }
    // Per sharp frame: the pair's rectification, the corners, the matching, the cloud's and
    // the map's voxels, the TCVF, then one search per ICP iteration (street1: 7 submits at
    // one iteration; 20 submits and 12 waits before the passes and readbacks were joined).
    // In the 2 s of a floor model's validation a frame also finds and matches the corners
    // its mask hides: up to 3 more (the corners' count, then their results, and the
    // matching).
    let n = rows.len() as u64;
    let submits: u64 = rows.iter().map(|r| r.1).sum();
    let iterations: u64 = rows.iter().map(|r| r.3 as u64).sum();
    let probed = rows.iter().filter(|r| r.4).count() as u64;
    assert!(probed >= 10, "{rows:?}");
    assert!(
        submits <= 7 * n + iterations + 3 * probed,
        "{submits} submits over {n} frames ({probed} probing what the floor mask hides) and \
         {iterations} ICP iterations"
    );
}
