//! The pipeline's memory after warm-up: over a simulated flight (street1: a textured floor that
//! is learned and masked), what it holds grows with its map and nothing else. Frames are
//! rendered in memory before the measurement, and a counting global allocator follows the
//! bytes live on the heap after each frame.

use aerograsp::geometry::StereoCalibration;
use aerograsp::pipeline::{Config, Pipeline};
use aerograsp::Backend;
use aerograsp_sim::{Scenario, SimParams, Simulator};

#[path = "../../tests/common/counting_alloc.rs"]
mod counting_alloc;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

/// Frames of warm-up (the floor is learned, masked and validated within them), then frames
/// measured.
const WARM_UP: usize = 100;
const MEASURED: usize = 100;

#[test]
fn after_warm_up_memory_grows_with_the_map_only() {
    let mut params = SimParams::new(Scenario::Street1);
    params.seconds = (WARM_UP + MEASURED) as f64 / params.fps;
    let sim = Simulator::new(&params).unwrap();
    let [left_cam, right_cam] = sim.cameras().clone();
    let imu = sim.pipeline_imu();
    let frames: Vec<_> = sim
        .stereo_pairs()
        .iter()
        .map(|(l, r)| {
            (
                sim.render(0, l.t, &l.options),
                sim.render(1, r.t, &r.options),
                l.t_ns,
                r.t_ns,
            )
        })
        .collect();
    assert_eq!(frames.len(), WARM_UP + MEASURED);

    let calibration = StereoCalibration {
        left: left_cam,
        right: right_cam,
    };
    let mut pipeline = Pipeline::new(Config::default(), Backend::Cpu, &calibration).unwrap();
    let mut next = 0;
    // (live bytes, map points, candidates, allocations) after each measured frame.
    let mut after = Vec::new();
    let mut case = String::new();
    for (k, (left, right, t_left, t_right)) in frames.iter().enumerate() {
        while next < imu.len() && imu[next].t_ns <= *t_left {
            pipeline.push_imu(imu[next]).unwrap();
            next += 1;
        }
        let before = counting_alloc::allocations();
        let report = pipeline
            .push_stereo(left, right, *t_left, *t_right)
            .unwrap();
        let allocations = counting_alloc::allocations() - before;
        case = format!("{:?}", report.floor.case);
        if k + 1 >= WARM_UP {
            after.push((
                counting_alloc::live(),
                report.map_points,
                report.candidates.len(),
                allocations,
            ));
        }
        drop(report);
    }
    // Warm-up covered the floor's decision (street1's floor is learned and kept).
    assert_eq!(case, "Learnable");
    let (live0, map0, _, _) = after[0];
    let (live1, map1, cands, _) = after[after.len() - 1];
    assert!(map1 > map0, "the map did not grow ({map0} → {map1} points)");
    // What the map may hold per point: its points (12 bytes) in the map and in the last
    // `history` clouds, the voxel index (hash slots at part load, doubled when they fill) and
    // the candidates' point lists. Measured: +103 kB while the map grew 1560 points (66 bytes
    // a point); a leak of 2 kB a frame would fail. (The tracking's keypoints, up to 96 bytes
    // per corner, sit in a buffer reserved up front.)
    const PER_MAP_POINT: usize = 100;
    const SLACK: usize = 64 * 1024;
    let growth = live1.saturating_sub(live0);
    let allowed = PER_MAP_POINT * (map1 - map0) + SLACK;
    eprintln!(
        "live {live0} → {live1} bytes (+{growth}) while the map grew {map0} → {map1} points \
         ({cands} candidates); allowed +{allowed}; allocations per frame: {:?}",
        after.iter().map(|a| a.3).collect::<Vec<_>>()
    );
    assert!(
        growth <= allowed,
        "the pipeline grew {growth} bytes over {MEASURED} frames while its map grew {} points",
        map1 - map0
    );
    // Nothing accumulates per frame: the largest live size after a frame is bounded the same
    // way at every frame, not only at the last.
    for &(live, map, _, _) in &after {
        assert!(
            live.saturating_sub(live0) <= PER_MAP_POINT * map.saturating_sub(map0) + SLACK,
            "live {live} bytes with {map} map points (started at {live0} with {map0})"
        );
    }
}
