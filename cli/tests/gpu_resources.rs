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

#[test]
fn frames_after_warm_up_create_no_gpu_objects() {
    let Some(ctx) = common::gpu() else { return };
    let mut params = SimParams::new(Scenario::Street1);
    params.seconds = 6.0;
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
    let mut next = 0;
    let mut per_frame: Vec<(usize, GpuCreations, bool)> = Vec::new();
    let mut last = p.gpu_creations().expect("on the GPU");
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
        let now = p.gpu_creations().expect("on the GPU");
        let vision = report.corners > 0;
        per_frame.push((
            report.frame,
            GpuCreations {
                buffers: now.buffers - last.buffers,
                bind_groups: now.bind_groups - last.bind_groups,
                pipelines: now.pipelines - last.pipelines,
            },
            vision,
        ));
        last = now;
    }
    let vision: Vec<_> = per_frame.iter().filter(|f| f.2).collect();
    assert!(
        vision.len() >= 20,
        "{} frames reached the vision stages",
        vision.len()
    );
    let creating: Vec<_> = per_frame
        .iter()
        .filter(|(_, c, _)| *c != GpuCreations::default())
        .collect();
    assert!(
        creating.len() * 5 <= vision.len(),
        "{} of {} frames create GPU objects: {creating:?}",
        creating.len(),
        vision.len()
    );
    assert!(
        creating.iter().all(|(_, c, _)| c.pipelines == 0),
        "{creating:?}"
    );
    // Each creating frame re-creates at most every buffer of one pipeline's kernels: none
    // creates more than the first frame did.
    let first = creating.first().map(|c| c.1).unwrap_or_default();
    assert!(
        creating
            .iter()
            .all(|(_, c, _)| c.buffers <= first.buffers && c.bind_groups <= first.bind_groups),
        "{creating:?}"
    );
}
