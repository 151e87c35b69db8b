//! The on-board loop of paper Fig. 2, for a flight stack to embed: push IMU samples as they
//! arrive and stereo pairs as they are captured; each pair returns a [`FrameReport`] with the
//! pose, the stages' outcomes and the current candidate objects with their grasp data.
//!
//! Per pair (Fig. 2): the EKF predicts from the IMU; the blur check may skip the vision stages,
//! and so may a pair whose right camera the motion compensation cannot place (the velocity
//! still unknown over a large time offset); otherwise the floor is masked (once learned),
//! Shi–Tomasi corners of the left image are matched along the epipolar line of the rectified
//! right image and triangulated (the right camera moved by the EKF's motion over the pair's
//! time offset), the cloud is cleaned of outliers, aligned by ICP from the EKF's guess to the
//! map (and, while the map is small, to the previous cloud; once the floor plane is known, the
//! floor's correspondences pull along its normal only; rejected by fitness, translation and
//! rotation from the guess), the
//! accepted position corrects the EKF, and the cloud enters the map, voxelised in the world
//! frame, through TCVF (Algorithm 1). The map's floor plane is found by RANSAC with its normal
//! near gravity; the floor case is decided once (Fig. 4): no plane holds the map → uniform; a
//! plane does → a model of its look is learned and masks at once, and is kept (learnable) when
//! the next 2 s of floor confirm it and the corners it hides over those 2 s do not stand on
//! something above the floor, else refused (unlearnable: the floor plane is removed in 3D
//! only). The rest of the map is clustered into candidates, tracked across frames, each with
//! its grasp data (eqs. 5–7, on the solid it bounds on the floor by default) and its convex
//! hull in the left image.
//!
//! Frames: the world frame is gravity-aligned (z up), its origin the body's first position and
//! its yaw the IMU's. Clouds are in metres. The pipeline has no global state and is `Send`.

pub mod blur;
pub mod candidates;
pub mod config;
pub mod ekf;
pub mod floor;

use std::collections::HashMap;
use std::time::Instant;

use nalgebra::{Matrix3, Matrix4, Rotation3, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::fallback::GrayImage;
use crate::geometry::{PinholeCamera, PointCloud, RectifiedStereo, RightMotion, StereoCalibration};
use crate::stages::clusters::{euclidean_clusters, ClusterParams};
use crate::stages::icp::{self, IcpMode, IcpParams, Rejection};
use crate::stages::local_map::LocalMap;
use crate::stages::outliers::OutlierStats;
use crate::stages::plane::{ransac_plane, signed_distance, PlaneModel, PlaneParams};
use crate::stages::recognition::{
    describe_patch, grey_histogram, patch_mask, Granularity, Recogniser, NOT_AN_OBJECT,
};
use crate::stages::rectify::Rectifier;
use crate::stages::{corners, stereo, track};
use crate::{Backend, Engine, Error, Result};

pub use blur::BlurReport;
pub use candidates::Candidate;
pub use config::{Config, Shape};
pub use floor::FloorCase;

/// One IMU sample: body-frame angular velocity and specific force, and optionally the IMU's own
/// attitude estimate (world ← body, `w, x, y, z`; EuRoC `orientation.csv`). Without it the gyro
/// is integrated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuSample {
    /// Time, nanoseconds.
    pub t_ns: i64,
    /// Angular velocity, body frame, rad/s.
    pub gyro: [f64; 3],
    /// Specific force, body frame, m/s².
    pub accel: [f64; 3],
    /// Attitude, world ← body, `w, x, y, z`.
    pub orientation: Option<[f64; 4]>,
}

/// The pose estimate of a frame.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Pose {
    /// Body position, world frame, metres.
    pub position: [f64; 3],
    /// Body orientation, world ← body, `w, x, y, z`.
    pub orientation: [f64; 4],
    /// Covariance of the position, m².
    pub position_covariance: [[f64; 3]; 3],
    /// Body velocity, world frame, m/s.
    pub velocity: [f64; 3],
}

/// What ICP did with a frame's cloud.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
pub enum IcpOutcome {
    /// Not run: the frame was blurry, the cloud too small, or the map still filling.
    NotRun {
        /// Why.
        reason: String,
    },
    /// Accepted: its pose corrected the EKF.
    Accepted {
        /// PCL's fitness score, m².
        fitness: f64,
        /// Iterations run.
        iterations: usize,
        /// The body position ICP found (the EKF's observation), world frame, metres.
        position: [f64; 3],
    },
    /// Rejected, with the typed reason in words; the EKF's prediction stands.
    Rejected {
        /// Why.
        reason: String,
    },
}

/// What the tracking of the previous frame's points found ([`crate::stages::track`]).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrackingReport {
    /// Pairs that agreed on the shift.
    pub pairs: usize,
    /// How far it moved the EKF's guess, world frame, metres.
    pub shift: [f64; 3],
}

/// The floor's state in a frame.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FloorReport {
    /// The case the pipeline has decided on.
    pub case: FloorCase,
    /// Whether the left image was masked before corner detection.
    pub masked: bool,
    /// The floor plane `normal · x + d = 0` in the world frame, when found.
    pub plane: Option<([f64; 3], f64)>,
    /// Once the floor's look was learned and 50 object pixels seen: the fraction of them its
    /// model rejects (a model that rejects less than `floor.min_object_rejection` of them is
    /// refused: the floor is unlearnable).
    pub object_rejection: Option<f64>,
    /// Once a floor model's validation ended: the median, over its frames, of the share of
    /// the floor's pixels (an unmasked grid on the floor plane, away from the map's objects)
    /// that the model took for floor; a model below `floor.min_validation` is refused (the
    /// floor is unlearnable: a patchwork shows patches the model never saw). `None` before.
    pub validation: Option<f64>,
    /// Once a floor model's validation ended: of the points its mask hid (each frame of the
    /// validation, corners inside the mask matched and triangulated), the fraction that stand
    /// on something, 2.4 cm to 0.3 m above the floor, in 2 cm voxels where hidden points came
    /// back in 3 frames or more (a model hiding more than `floor.max_hidden_above` is refused:
    /// the floor is unlearnable); `None` before, or with fewer than 100 hidden points.
    pub hidden_above: Option<f64>,
    /// In a frame of a floor model's validation: how many points its mask hid this frame
    /// (corners inside the mask, at most 500, matched and triangulated within the depth
    /// range), the input of `hidden_above`; `None` in the other frames.
    pub hidden_points: Option<usize>,
    /// How close above the floor plane a map point belongs to the floor this frame, metres:
    /// `candidates.floor_margin`, widened in flight by the floor's thickness
    /// (`candidates.floor_noise_margin`).
    pub margin: f64,
}

/// Time spent per stage, milliseconds.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Timings {
    /// The blur check.
    pub blur: f64,
    /// Rectification.
    pub rectify: f64,
    /// Floor masking.
    pub floor_mask: f64,
    /// Corner detection.
    pub corners: f64,
    /// Matching and triangulation.
    pub matching: f64,
    /// Outlier removal and voxelisation.
    pub filter: f64,
    /// Tracking the previous frame's points.
    pub tracking: f64,
    /// ICP.
    pub icp: f64,
    /// TCVF into the map.
    pub map: f64,
    /// Floor plane and learning.
    pub floor: f64,
    /// Clusters, tracking and hulls.
    pub candidates: f64,
    /// Recognition of the candidates' patches.
    pub recognition: f64,
    /// The whole frame.
    pub total: f64,
}

/// Everything the pipeline decided for one stereo pair.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameReport {
    /// Index of the pair.
    pub frame: usize,
    /// Time of the left image, seconds from the first IMU sample.
    pub t: f64,
    /// Time of the left image, nanoseconds.
    pub t_ns: i64,
    /// The pose after this frame.
    pub pose: Pose,
    /// The blur check.
    pub blur: BlurReport,
    /// The floor.
    pub floor: FloorReport,
    /// Corners detected in the left image.
    pub corners: usize,
    /// Triangulated matches.
    pub matches: usize,
    /// Points of the cleaned, voxelised cloud.
    pub cloud: usize,
    /// How the tracking moved the EKF's guess before ICP; `None` when it did not (the first
    /// frame, too few agreeing pairs, or `tracking.enabled = false`).
    pub tracking: Option<TrackingReport>,
    /// ICP's outcome.
    pub icp: IcpOutcome,
    /// Voxels in the map.
    pub map_points: usize,
    /// The current candidates.
    pub candidates: Vec<Candidate>,
    /// Time per stage, milliseconds (differs between runs; everything else does not).
    pub timings: Timings,
    /// What went wrong since the previous report, in order, each in one line (empty when
    /// nothing did): IMU samples and stereo pairs refused by [`Pipeline::push_imu`] and
    /// [`Pipeline::push_stereo`] (they changed nothing), and a fault of the compute backend
    /// during this frame (the GPU lost, say). On a backend fault the pipeline gives the GPU up
    /// and rebuilds its engine on the CPU (the same results, bit for bit): this frame keeps
    /// what was done before the fault (the EKF's IMU prediction at least), the next frames run
    /// on the CPU. At most 16 lines; a last one counts the rest.
    pub faults: Vec<String>,
}

/// The gyro samples of a recent window, body frame, rad/s.
#[derive(Clone, Debug, Default)]
struct GyroWindow {
    samples: std::collections::VecDeque<(i64, Vector3<f64>)>,
}

impl GyroWindow {
    /// Adds the sample taken at `t_ns` and drops those older than `window_ns` before it, and
    /// the oldest beyond `MAX_GYRO_SAMPLES`: the latest is always kept.
    fn push(&mut self, t_ns: i64, w: Vector3<f64>, window_ns: i64) {
        let oldest = t_ns.saturating_sub(window_ns);
        while self.samples.len() >= MAX_GYRO_SAMPLES
            || self.samples.front().is_some_and(|&(t, _)| t < oldest)
        {
            self.samples.pop_front();
        }
        self.samples.push_back((t_ns, w));
    }

    /// The spread of the samples held: the norm of their per-axis standard deviations, rad/s
    /// (zero for fewer than two).
    fn spread(&self) -> f64 {
        if self.samples.len() < 2 {
            return 0.0;
        }
        let mean = self.mean();
        let n = self.samples.len() as f64;
        let var = self
            .samples
            .iter()
            .map(|(_, w)| (w - mean).component_mul(&(w - mean)))
            .sum::<Vector3<f64>>()
            / n;
        var.map(f64::sqrt).norm()
    }

    /// The mean of the samples held (zero when none is).
    fn mean(&self) -> Vector3<f64> {
        if self.samples.is_empty() {
            return Vector3::zeros();
        }
        self.samples.iter().map(|(_, w)| w).sum::<Vector3<f64>>() / self.samples.len() as f64
    }
}

/// The body's turn from `from_ns` to `to_ns` (body frame) by gyro samples in time order,
/// `(t_ns, rate)`: the product of each sample's turn over its share of the interval, a sample
/// being the mean rate between the midpoints to its neighbours (the first and the last as far
/// out as to their one neighbour), as an IMU's anti-alias filter makes it. `None` unless the
/// samples cover the interval. One pass, no allocation (it runs once a frame).
fn gyro_turn<I>(samples: I, from_ns: i64, to_ns: i64) -> Option<Rotation3<f64>>
where
    I: IntoIterator<Item = (i64, Vector3<f64>)>,
{
    let (lo, hi) = (from_ns.min(to_ns), from_ns.max(to_ns));
    let mut samples = samples.into_iter().peekable();
    let (mut previous, mut first_below, mut last_above) = (None::<i64>, None::<i64>, i64::MIN);
    let mut turn = Rotation3::identity();
    while let Some((t, w)) = samples.next() {
        let next = samples.peek().map(|s| s.0);
        // The boundaries below and above this sample.
        let (below, above) = match (previous, next) {
            (Some(p), Some(n)) => (p + (t - p) / 2, t + (n - t) / 2),
            (None, Some(n)) => (t - (n - t) / 2, t + (n - t) / 2),
            (Some(p), None) => (p + (t - p) / 2, t + (t - p) / 2),
            (None, None) => return None,
        };
        first_below.get_or_insert(below);
        last_above = above;
        let share = (above.min(hi) - below.max(lo)).max(0) as f64 * 1e-9;
        if share > 0.0 {
            turn *= Rotation3::from_scaled_axis(w * share);
        }
        previous = Some(t);
    }
    if first_below? > lo || last_above < hi {
        return None;
    }
    Some(if to_ns < from_ns {
        turn.inverse()
    } else {
        turn
    })
}

/// The camera rig: rectification and the rectified left camera's place on the body.
struct Rig {
    rectifier: Rectifier,
    rectified: RectifiedStereo,
    /// Body ← rectified left camera.
    body_from_cam: Matrix4<f64>,
    left: PinholeCamera,
    /// Raw left camera ← rectified left camera.
    raw_from_rect: Matrix3<f64>,
    /// The calibration it came from, to rebuild the rectifier on another engine.
    calibration: StereoCalibration,
}

/// The pipeline. `Send`: run it on its own thread.
pub struct Pipeline {
    config: Config,
    engine: Engine,
    rig: Rig,
    ekf: ekf::Ekf,
    blur: blur::BlurCheck,
    /// Buffers of the floor mask's grid features.
    floor_grid: floor::GridScratch,
    map: LocalMap,
    tracker: candidates::Tracker,
    orientation: UnitQuaternion<f64>,
    t0_ns: Option<i64>,
    t_last_ns: i64,
    /// Time of the last IMU sample taken, and of the last pair taken.
    last_imu_ns: Option<i64>,
    last_pair_ns: Option<i64>,
    frames: usize,
    floor_case: FloorCase,
    floor_model: Option<floor::FloorModel>,
    /// The floor plane in use and those before it.
    floor_planes: floor::FloorPlanes,
    /// Consecutive pairs skipped because the right camera's compensated position was too
    /// uncertain.
    uncertain_skips: usize,
    /// Gyro samples after the latest IMU sample, for the coming pair's turn
    /// ([`Pipeline::push_gyro_ahead`]); [`Pipeline::push_imu`] drops those it passes.
    gyro_ahead: Vec<(i64, Vector3<f64>)>,
    floor_rejection: Option<f64>,
    /// [`FloorReport::validation`].
    floor_validation_median: Option<f64>,
    /// [`FloorReport::hidden_above`].
    floor_hidden_above: Option<f64>,
    /// What the pending floor model's mask hid, over its validation.
    hidden: HiddenCheck,
    /// The floor margin of the latest frame that reached the floor stage, metres.
    floor_margin: f64,
    /// Object pixels' features gathered from the frames while the floor case is undecided
    /// (few object points reach one frame's cloud on a textured floor).
    object_samples: Vec<[f64; 2]>,
    /// The previous frame's uncleaned points above the floor, while the case is undecided.
    previous_high: Vec<[f32; 3]>,
    /// Consecutive floor attempts that found no plane holding the map.
    uniform_votes: usize,
    /// A floor model waiting for validation: the model, its object rejection, the frame count
    /// when it was learned.
    floor_pending: Option<(floor::FloorModel, Option<f64>, usize)>,
    /// The pending model's acceptance of each validation frame's floor.
    floor_validation: Vec<f64>,
    /// Frames that reached the floor stage, and those of them whose gyro spread showed the
    /// vibration of a flight (`camera.gyro_integral_spread`).
    floor_frames: usize,
    vibrating_frames: usize,
    /// How far below the floor the map's points lie (reused every frame).
    below_floor: Vec<f64>,
    candidates: Vec<Candidate>,
    /// The last cloud that entered the history, world frame: the ICP target while the map is
    /// smaller than `icp.min_map_points` (the sequential alignment of Section 2.6).
    previous: Vec<[f32; 3]>,
    /// The previous processed frame's points with their patches, world frame, for tracking.
    tracked: Vec<track::Keypoint>,
    /// The gyro samples of the last `camera.gyro_window_s` (at most `MAX_GYRO_SAMPLES`, the
    /// latest always), body frame, rad/s: their mean is the angular velocity that the stereo
    /// offset is compensated with.
    gyro: GyroWindow,
    /// Faults since the last report (refused samples and pairs), and how many more there were.
    faults: Vec<String>,
    faults_dropped: usize,
    /// The recogniser, when one is set, and each candidate id's sums of view probabilities.
    recogniser: Option<Recogniser>,
    views: std::collections::BTreeMap<u32, ViewSums>,
}

/// A candidate's accumulated views: per classifier the sums of their probabilities.
#[derive(Clone, Debug)]
struct ViewSums {
    views: usize,
    sums: Vec<Vec<f64>>,
}

fn rigid(r: &Matrix3<f64>, t: &Vector3<f64>) -> Matrix4<f64> {
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(t);
    m
}

fn transform(m: &Matrix4<f64>, p: &[f32; 3]) -> [f32; 3] {
    let q = m.transform_point(&nalgebra::Point3::new(
        f64::from(p[0]),
        f64::from(p[1]),
        f64::from(p[2]),
    ));
    [q.x as f32, q.y as f32, q.z as f32]
}

/// Largest accepted accelerometer reading, m/s² per axis.
const MAX_ACCEL: f64 = 1000.0;
/// Largest accepted gyroscope reading, rad/s per axis.
const MAX_GYRO: f64 = 100.0;
/// Map size from which clouds are aligned to the map alone, not to the previous cloud too.
/// Measured on the simulated street2 flight: its ATE fell from 0.070 m (always both) to
/// 0.027 m; the other scenarios kept their scores or improved (street1 0.016 -> 0.014 m).
const PREVIOUS_UNTIL: usize = 1000;
/// Keypoints reserved for the tracking at most (6 MB): `corners.max_corners` is the bound.
const MAX_TRACK_RESERVE: usize = 1 << 16;
/// At most this many gyro samples in the window (64 ms of a 1 kHz IMU).
const MAX_GYRO_SAMPLES: usize = 64;
/// Object pixels from which a floor model's rejection of them is reported.
const MIN_OBJECT_PIXELS: usize = 50;
/// Object pixels from which a floor model that rejects too few of them is refused. Measured
/// on the simulated scenarios, seeds 0–3: the uniform laboratory floor of seed 2 gave a model
/// rejecting 0.036 of fewer than 500 object pixels, which 500 let through (it then masked the
/// objects away: recall 0 -> 0.75 with 50); of the other fifteen runs only the testbed of seed
/// 2 changed (recall 0.50 -> 0.67).
const VETO_OBJECT_PIXELS: usize = 50;
/// How far below the floor plane a map point still counts as the floor's depth error (for
/// `candidates.floor_noise_margin`), metres: farther ones are other errors (an early layer of
/// the floor mapped before a drift was corrected).
const FLOOR_NOISE_DEPTH: f64 = 0.05;
/// Fewest map points below the floor from which the floor's thickness is measured.
const MIN_BELOW_FLOOR: usize = 50;
/// The floor's margin widened by its thickness (`candidates.floor_noise_margin`): at least
/// `factor` times the 0.9 quantile of how far the points of `map` lie below the floor
/// `n · x + d = 0`, counting those within [`FLOOR_NOISE_DEPTH`] below it, and never below
/// `margin`; `margin` itself when `factor` is 0 or fewer than [`MIN_BELOW_FLOOR`] points lie
/// there. `below` is scratch space.
fn floor_noise_margin(
    map: &[[f32; 3]],
    (n, d): ([f64; 3], f64),
    margin: f64,
    factor: f64,
    below: &mut Vec<f64>,
) -> f64 {
    if factor <= 0.0 {
        return margin;
    }
    below.clear();
    below.extend(
        map.iter()
            .map(|q| -signed_distance(n, d, *q))
            .filter(|&b| b > 0.0 && b <= FLOOR_NOISE_DEPTH),
    );
    if below.len() < MIN_BELOW_FLOOR {
        return margin;
    }
    let k = below.len() * 9 / 10;
    let q90 = *below.select_nth_unstable_by(k, f64::total_cmp).1;
    margin.max(factor * q90)
}

/// Frames between learning a floor model and validating it.
const VALIDATE_AFTER: usize = 20;
/// Frames over which a floor model keeps being validated (a patchwork floor may show its
/// other patches only after the camera has moved).
const VALIDATE_WINDOW: usize = 40;
/// During a floor model's validation, each frame matches at most this many corners inside its
/// mask (the check of `floor.max_hidden_above`).
const HIDDEN_CORNERS: usize = 500;
/// A hidden point stands on something when it lies between twice `candidates.floor_margin` and
/// this above the floor (metres: the objects' heights), in a voxel of this side (metres) where
/// hidden points were found in this many frames of the validation or more (a bad match does
/// not come back to the same place; an object hidden by the mask does).
const HIDDEN_BAND: f64 = 0.3;
const HIDDEN_VOXEL: f64 = 0.02;
const HIDDEN_FRAMES: usize = 3;
/// Fewest hidden points over a validation from which the check decides.
const MIN_HIDDEN: usize = 100;

/// The check of `floor.max_hidden_above`: the points a pending floor model's mask hid.
#[derive(Clone, Debug, Default)]
struct HiddenCheck {
    /// This frame's (rectified left camera frame).
    frame: Vec<[f32; 3]>,
    /// Over the validation: how many, and the voxels of those above the floor.
    count: usize,
    voxels: HashMap<[i64; 3], HiddenVoxel>,
}

/// A voxel of hidden points above the floor during a floor model's validation.
#[derive(Clone, Copy, Debug)]
struct HiddenVoxel {
    /// Frames in which hidden points fell in it, the latest of them, and the points.
    frames: usize,
    last: usize,
    points: usize,
}

impl HiddenCheck {
    /// Adds this frame's hidden points (frame number `frame_no`) to the validation's: those
    /// between `margin` and `HIDDEN_BAND` above `plane` into their voxels.
    fn accumulate(
        &mut self,
        frame_no: usize,
        world_from_cam: &Matrix4<f64>,
        plane: &([f64; 3], f64),
        margin: f64,
    ) {
        for q in &self.frame {
            let w = transform(world_from_cam, q);
            let h = signed_distance(plane.0, plane.1, w);
            self.count += 1;
            if h > margin && h < HIDDEN_BAND {
                let key = w.map(|c| (f64::from(c) / HIDDEN_VOXEL).floor() as i64);
                let v = self.voxels.entry(key).or_insert(HiddenVoxel {
                    frames: 0,
                    last: usize::MAX,
                    points: 0,
                });
                if v.last != frame_no {
                    v.frames += 1;
                    v.last = frame_no;
                }
                v.points += 1;
            }
        }
    }

    /// Ends the validation: the fraction of its hidden points in voxels seen in
    /// `HIDDEN_FRAMES` frames or more ([`FloorReport::hidden_above`]), `None` under
    /// `MIN_HIDDEN` points; the check starts afresh.
    fn finish(&mut self) -> Option<f64> {
        let done = std::mem::take(self);
        let persistent: usize = done
            .voxels
            .values()
            .filter(|v| v.frames >= HIDDEN_FRAMES)
            .map(|v| v.points)
            .sum();
        (done.count >= MIN_HIDDEN).then(|| persistent as f64 / done.count as f64)
    }
}
/// Consecutive attempts without a floor plane that decide a uniform floor.
const UNIFORM_VOTES: usize = 5;
/// Most object pixels gathered over the frames for floor learning.
const MAX_OBJECT_SAMPLES: usize = 20_000;
/// Fewest points above the floor, in the cloud and in what it is aligned to, for the floor's
/// points to be left out of ICP. With fewer (before the floor is masked, or on a floor that
/// cannot be) the textured floor's points hold the alignment better than a handful of object
/// points: on the simulated street1, 150 gave an ATE of 0.016 m where 20 gave 0.029 m.
const MIN_ABOVE_FLOOR: usize = 150;
/// Consecutive pairs skipped for the right camera's uncertainty
/// (`camera.max_right_uncertainty`) after which one is matched anyway (a rig whose offset is
/// always large would otherwise never start).
const MAX_UNCERTAIN_SKIPS: usize = 10;
/// Most fault lines a report lists (a last line counts the rest).
const MAX_FAULTS: usize = 15;
/// Fewest points of a cloud, or of what it is aligned to, for ICP to run.
const MIN_CLOUD: usize = 20;

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl Pipeline {
    /// A pipeline for the stereo rig `calibration` (two raw cameras with their poses on the
    /// body, as EuRoC / Kalibr files give them), with `config` (validated) on `backend`.
    pub fn new(config: Config, backend: Backend, calibration: &StereoCalibration) -> Result<Self> {
        config.validate()?;
        Self::with_engine(config, Engine::new(backend)?, calibration)
    }

    /// [`Self::new`] on an engine made beforehand (to report its self-test, say).
    pub fn with_engine(
        config: Config,
        engine: Engine,
        calibration: &StereoCalibration,
    ) -> Result<Self> {
        config.validate()?;
        for (name, cam) in [("left", &calibration.left), ("right", &calibration.right)] {
            let tol = crate::geometry::rigid::RIGID_CALIBRATION;
            if let Some(why) = crate::geometry::rigid::not_rigid(&cam.t_bs, tol) {
                return Err(Error::param(
                    "calibration",
                    format!("the {name} camera's pose on the body (T_BS): {why}"),
                ));
            }
        }
        let rect = calibration.rectify()?;
        let rectifier = Rectifier::new(&engine, &rect)?;
        let raw_from_rect = rect.r_left.transpose();
        let body_from_cam = calibration.left.t_bs * rigid(&raw_from_rect, &Vector3::zeros());
        let map = LocalMap::new(config.map.voxel, config.map.history)?;
        let e = &config.ekf;
        Ok(Self {
            ekf: ekf::Ekf::new(e.accel_bias, e.jerk_noise, e.bias_noise, e.accel_noise),
            blur: blur::BlurCheck::new(config.camera.blur_threshold, config.camera.blur_window),
            floor_grid: floor::GridScratch::default(),
            map,
            tracker: candidates::Tracker::default(),
            orientation: UnitQuaternion::identity(),
            t0_ns: None,
            t_last_ns: 0,
            last_imu_ns: None,
            last_pair_ns: None,
            frames: 0,
            floor_case: FloorCase::Undecided,
            floor_model: None,
            floor_planes: floor::FloorPlanes::default(),
            uncertain_skips: 0,
            gyro_ahead: Vec::new(),
            floor_rejection: None,
            floor_validation_median: None,
            floor_hidden_above: None,
            hidden: HiddenCheck::default(),
            floor_margin: config.candidates.floor_margin,
            object_samples: Vec::new(),
            previous_high: Vec::new(),
            uniform_votes: 0,
            floor_pending: None,
            floor_validation: Vec::new(),
            floor_frames: 0,
            vibrating_frames: 0,
            below_floor: Vec::new(),
            candidates: Vec::new(),
            previous: Vec::new(),
            // Room for every corner a frame keeps (0 keeps all: it grows as it needs).
            tracked: Vec::with_capacity(config.corners.max_corners.min(MAX_TRACK_RESERVE)),
            gyro: GyroWindow::default(),
            faults: Vec::new(),
            faults_dropped: 0,
            recogniser: None,
            views: std::collections::BTreeMap::new(),
            rig: Rig {
                rectifier,
                rectified: rect.rectified,
                body_from_cam,
                left: calibration.left.clone(),
                raw_from_rect,
                calibration: calibration.clone(),
            },
            engine,
            config,
        })
    }

    /// The engine's backend, for the record (`cpu` or `gpu: ADAPTER`).
    pub fn backend_description(&self) -> String {
        self.engine.description()
    }

    /// The GPU objects created so far ([`Engine::gpu_creations`]); `None` on the CPU.
    #[cfg(feature = "gpu")]
    pub fn gpu_creations(&self) -> Option<crate::compute::GpuCreations> {
        self.engine.gpu_creations()
    }

    /// The submissions and readback waits so far ([`Engine::gpu_traffic`]); `None` on the CPU.
    #[cfg(feature = "gpu")]
    pub fn gpu_traffic(&self) -> Option<crate::compute::GpuTraffic> {
        self.engine.gpu_traffic()
    }

    /// CPU threads for the stages that split ([`Engine::set_threads`]: the matching), kept
    /// when a GPU fault moves the pipeline to the CPU. The reports are the same for any count.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] (`threads`) outside 1..=[`crate::compute::engine::MAX_THREADS`].
    pub fn set_threads(&mut self, n: usize) -> Result<()> {
        self.engine.set_threads(n)
    }

    /// Sets the recogniser that labels the candidates (`aerograsp run --model`): from the next
    /// frame on, every sharp frame in which a candidate is wholly in view adds its hull
    /// patch's class probabilities to the candidate's mean.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] when the recogniser's parts do not fit together.
    pub fn set_recogniser(&mut self, recogniser: Recogniser) -> Result<()> {
        recogniser.validate()?;
        self.recogniser = Some(recogniser);
        self.views.clear();
        Ok(())
    }

    /// The current candidates.
    pub fn candidates(&self) -> &[Candidate] {
        &self.candidates
    }

    /// The map's points, world frame, metres.
    pub fn map_points(&self) -> Vec<[f32; 3]> {
        self.map.points()
    }

    /// The configuration in use.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Feeds one IMU sample (in time order): the EKF predicts to its time and takes its
    /// accelerometer reading; the orientation follows the sample's attitude or its gyro.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] (`imu`), with the state unchanged, for a non-finite
    /// reading, one beyond any IMU's range, a bad attitude, or a sample older than the
    /// previous one (an equal time is taken). A sample older than the last stereo pair is
    /// taken (an IMU's data may arrive late) without moving the filter back in time.
    /// A refused sample is also listed in the next [`FrameReport::faults`].
    pub fn push_imu(&mut self, s: ImuSample) -> Result<()> {
        self.gyro_ahead.retain(|a| a.0 > s.t_ns);
        let r = self.take_imu(s);
        if let Err(e) = &r {
            self.note_fault(format!("IMU sample refused: {e}"));
        }
        r
    }

    /// Records a fault for the next report, within [`MAX_FAULTS`] lines.
    fn note_fault(&mut self, line: String) {
        if self.faults.len() < MAX_FAULTS {
            self.faults.push(line);
        } else {
            self.faults_dropped += 1;
        }
    }

    /// Notes a fault that must be listed however many came before it: when the list is full
    /// it takes the last line (counted as left out instead).
    fn note_fault_listed(&mut self, line: String) {
        if self.faults.len() >= MAX_FAULTS {
            self.faults.pop();
            self.faults_dropped += 1;
        }
        self.faults.push(line);
    }

    /// The faults recorded since the last report, with the count of those left out.
    fn take_faults(&mut self) -> Vec<String> {
        let mut f = std::mem::take(&mut self.faults);
        if self.faults_dropped > 0 {
            f.push(format!("and {} more", self.faults_dropped));
            self.faults_dropped = 0;
        }
        f
    }

    fn take_imu(&mut self, s: ImuSample) -> Result<()> {
        if s.gyro.iter().chain(&s.accel).any(|v| !v.is_finite()) {
            return Err(Error::param(
                "imu",
                format!("non-finite sample at {} ns", s.t_ns),
            ));
        }
        // Far beyond any IMU's range (MEMS parts saturate near 16 g and 35 rad/s): a corrupt
        // sample, which would throw the filter off for good.
        if s.accel.iter().any(|v| v.abs() > MAX_ACCEL) || s.gyro.iter().any(|v| v.abs() > MAX_GYRO)
        {
            return Err(Error::param(
                "imu",
                format!(
                    "sample at {} ns beyond ±{MAX_ACCEL} m/s² or ±{MAX_GYRO} rad/s",
                    s.t_ns
                ),
            ));
        }
        let attitude = match s.orientation {
            Some([w, x, y, z]) => {
                let q = nalgebra::Quaternion::new(w, x, y, z);
                if !q.coords.iter().all(|v| v.is_finite()) || q.norm() < 1e-6 {
                    return Err(Error::param(
                        "imu",
                        format!("bad orientation at {} ns", s.t_ns),
                    ));
                }
                Some(UnitQuaternion::from_quaternion(q))
            }
            None => None,
        };
        if let Some(last) = self.last_imu_ns.filter(|&l| s.t_ns < l) {
            return Err(Error::param(
                "imu",
                format!(
                    "sample at {} ns is older than the previous one at {last} ns",
                    s.t_ns
                ),
            ));
        }
        // Validated: from here on the sample changes the state.
        let first = self.last_imu_ns.is_none();
        self.last_imu_ns = Some(s.t_ns);
        if self.t0_ns.is_none() {
            self.t0_ns = Some(s.t_ns);
            self.t_last_ns = s.t_ns;
        }
        let dt = (s.t_ns - self.t_last_ns) as f64 * 1e-9;
        let window_ns = (self.config.camera.gyro_window_s * 1e9) as i64;
        self.gyro.push(s.t_ns, Vector3::from(s.gyro), window_ns);
        match attitude {
            Some(q) => self.orientation = q,
            None if first => {
                // Roll and pitch from gravity; yaw 0.
                let f = Vector3::from(s.accel);
                if f.norm() > 1e-6 {
                    let up = f.normalize();
                    self.orientation = UnitQuaternion::rotation_between(&up, &Vector3::z())
                        .unwrap_or_else(UnitQuaternion::identity);
                }
            }
            None if dt > 0.0 => {
                self.orientation *= UnitQuaternion::from_scaled_axis(Vector3::from(s.gyro) * dt);
            }
            None => {}
        }
        if dt > 0.0 {
            self.ekf.predict(dt);
            self.t_last_ns = s.t_ns;
        }
        self.ekf
            .update_accel(s.accel, self.orientation.to_rotation_matrix().matrix());
        Ok(())
    }

    fn pose(&self) -> Pose {
        let p = self.ekf.position();
        let q = self.orientation;
        let c = self.ekf.position_covariance();
        Pose {
            position: [p.x, p.y, p.z],
            orientation: [q.w, q.i, q.j, q.k],
            position_covariance: [0, 1, 2].map(|r| [c[(r, 0)], c[(r, 1)], c[(r, 2)]]),
            velocity: self.ekf.velocity().into(),
        }
    }

    /// World ← body at the current estimate.
    fn world_from_body(&self) -> Matrix4<f64> {
        rigid(
            self.orientation.to_rotation_matrix().matrix(),
            &self.ekf.position(),
        )
    }

    /// Gives the gyro readings of IMU samples not yet pushed, taken after the latest one (in
    /// time order): the coming pair's right camera is then turned by the gyro's integral
    /// between the captures (`camera.gyro_integral_spread`, `camera.readout_s`) rather than by
    /// the recent mean. Nothing else uses them; [`Self::push_imu`] still takes each sample,
    /// and drops those ahead that it passes. A flight stack that can wait for the IMU to reach
    /// a pair's right capture plus half the readout (a few tens of ms) gives them before
    /// [`Self::push_stereo`]; without them the mean is used.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] (`imu`), with nothing kept, for a non-finite or
    /// out-of-range reading or samples out of time order.
    pub fn push_gyro_ahead(&mut self, samples: &[ImuSample]) -> Result<()> {
        let last = self.gyro.samples.back().map_or(i64::MIN, |s| s.0);
        let mut previous = last;
        for s in samples {
            if s.gyro.iter().any(|v| !v.is_finite() || v.abs() > MAX_GYRO) {
                return Err(Error::param(
                    "imu",
                    format!(
                        "gyro ahead at {} ns: {:?} is not a gyro reading",
                        s.t_ns, s.gyro
                    ),
                ));
            }
            if s.t_ns < previous {
                return Err(Error::param(
                    "imu",
                    format!("gyro ahead at {} ns: before the sample before it", s.t_ns),
                ));
            }
            previous = s.t_ns;
        }
        self.gyro_ahead.clear();
        self.gyro_ahead.extend(
            samples
                .iter()
                .filter(|s| s.t_ns > last)
                .map(|s| (s.t_ns, Vector3::from(s.gyro))),
        );
        Ok(())
    }

    /// Processes one stereo pair (8-bit grey, raw, as captured) whose left image was taken at
    /// `t_left_ns` and right at `t_right_ns`.
    ///
    /// A pair not after the previous one (`t_left_ns`) is an [`Error::InvalidParameter`]
    /// (`stereo`) and changes nothing, as images of another size than the calibration's do;
    /// the next report lists it in [`FrameReport::faults`].
    pub fn push_stereo(
        &mut self,
        left: &GrayImage,
        right: &GrayImage,
        t_left_ns: i64,
        t_right_ns: i64,
    ) -> Result<FrameReport> {
        let t_all = Instant::now();
        let mut timings = Timings::default();
        if let Err(e) = self.check_pair(left, right, t_left_ns) {
            self.note_fault(format!("stereo pair refused: {e}"));
            return Err(e);
        }
        self.last_pair_ns = Some(t_left_ns);
        let t0 = match self.t0_ns {
            Some(t0) => t0,
            // A pair before any IMU sample starts the clock (the filter's time with it).
            None => {
                self.t0_ns = Some(t_left_ns);
                self.t_last_ns = t_left_ns;
                t_left_ns
            }
        };
        if t_left_ns > self.t_last_ns {
            self.ekf.predict((t_left_ns - self.t_last_ns) as f64 * 1e-9);
            self.t_last_ns = t_left_ns;
        }
        let frame = self.frames;
        self.frames += 1;
        let t = (t_left_ns - t0) as f64 * 1e-9;
        // The candidates carry this frame's probabilities only once recognition has described
        // them in it: a pair skipped before (blurry, or a fault) reports none.
        for c in &mut self.candidates {
            if let Some(r) = &mut c.recognition {
                r.frame_probabilities.clear();
            }
        }

        let tt = Instant::now();
        let blur = self.blur.check(left);
        timings.blur = ms(tt);
        let offset = (t_right_ns - t_left_ns).abs() as f64 * 1e-9;
        let mut report = FrameReport {
            frame,
            t,
            t_ns: t_left_ns,
            pose: self.pose(),
            blur,
            floor: FloorReport {
                case: self.floor_case,
                masked: false,
                plane: self.floor_planes.current(),
                object_rejection: self.floor_rejection,
                validation: self.floor_validation_median,
                hidden_above: self.floor_hidden_above,
                hidden_points: None,
                margin: self.floor_margin,
            },
            corners: 0,
            matches: 0,
            cloud: 0,
            tracking: None,
            icp: IcpOutcome::NotRun {
                reason: "blurry".into(),
            },
            map_points: self.map.len(),
            candidates: self.candidates.clone(),
            timings: Timings::default(),
            faults: Vec::new(),
        };
        // How far the right camera may be from where the compensation puts it: the velocity's
        // uncertainty over the pair's offset. Large while the velocity is unknown (the first
        // frames of a flight), when a pair far apart in time gives a cloud scaled by the
        // motion, and the first ICP results teach the filter a wrong velocity for good.
        let sv = self
            .ekf
            .velocity_covariance()
            .diagonal()
            .max()
            .max(0.0)
            .sqrt();
        let max_unc = self.config.camera.max_right_uncertainty;
        let uncertain =
            max_unc > 0.0 && sv * offset > max_unc && self.uncertain_skips < MAX_UNCERTAIN_SKIPS;
        if uncertain {
            self.uncertain_skips += 1;
        } else if !blur.blurry {
            self.uncertain_skips = 0;
        }
        // Before the first IMU sample the orientation is unknown: such a pair is not used.
        let no_imu = self.last_imu_ns.is_none();
        if no_imu || blur.blurry || offset > self.config.camera.max_stereo_offset_s || uncertain {
            if no_imu || !blur.blurry {
                report.icp = IcpOutcome::NotRun {
                    reason: if no_imu {
                        "no IMU sample yet: the orientation is unknown".into()
                    } else if uncertain {
                        format!(
                            "stereo offset {offset:.3} s with the velocity known to {sv:.3} m/s"
                        )
                    } else {
                        format!("stereo offset {offset:.3} s")
                    },
                };
            }
            timings.total = ms(t_all);
            report.timings = timings;
            report.faults = self.take_faults();
            return Ok(report);
        }

        report.icp = IcpOutcome::NotRun {
            reason: "backend fault".into(),
        };
        match self.vision(
            left,
            right,
            t_left_ns,
            t_right_ns,
            t,
            &mut report,
            &mut timings,
        ) {
            Ok(()) => {}
            Err(Error::Gpu(why)) if self.engine.is_gpu() => {
                self.note_fault_listed(format!(
                    "GPU error: {why}; the CPU engine runs from the next frame"
                ));
                self.fall_back_to_cpu()?;
            }
            // The faults noted so far wait for the next report.
            Err(e) => return Err(e),
        }

        report.pose = self.pose();
        report.floor.case = self.floor_case;
        report.floor.plane = self.floor_planes.current();
        report.floor.object_rejection = self.floor_rejection;
        report.floor.validation = self.floor_validation_median;
        report.floor.hidden_above = self.floor_hidden_above;
        report.floor.margin = self.floor_margin;
        report.candidates = self.candidates.clone();
        timings.total = ms(t_all);
        report.timings = timings;
        report.faults = self.take_faults();
        Ok(report)
    }

    /// The images' size the calibration is for, `(width, height)`: what
    /// [`Pipeline::push_stereo`] takes.
    pub fn image_size(&self) -> (u32, u32) {
        (self.rig.left.width, self.rig.left.height)
    }

    /// A pair's images have the calibration's size and it comes after the previous pair.
    fn check_pair(&self, left: &GrayImage, right: &GrayImage, t_left_ns: i64) -> Result<()> {
        let size = self.image_size();
        for img in [left, right] {
            if (img.width(), img.height()) != size {
                return Err(Error::size_mismatch((img.width(), img.height()), size));
            }
        }
        if let Some(last) = self.last_pair_ns.filter(|&l| t_left_ns <= l) {
            return Err(Error::param(
                "stereo",
                format!("pair at {t_left_ns} ns is not after the previous pair at {last} ns"),
            ));
        }
        Ok(())
    }

    /// The vision stages of one sharp pair: rectification, floor mask, corners, matching,
    /// triangulation, cleaning, ICP and the EKF update, the map, the floor and the candidates.
    #[expect(clippy::too_many_arguments, reason = "one frame's inputs and outputs")]
    fn vision(
        &mut self,
        left: &GrayImage,
        right: &GrayImage,
        t_left_ns: i64,
        t_right_ns: i64,
        t: f64,
        report: &mut FrameReport,
        timings: &mut Timings,
    ) -> Result<()> {
        // Rectify, mask the floor, corners, matching and triangulation.
        let tt = Instant::now();
        let (l, r) = self.rig.rectifier.rectify_pair(left, right)?;
        timings.rectify = ms(tt);
        let tt = Instant::now();
        // A model waiting for validation masks too: the sooner the floor's corners go, the
        // sooner the objects' come (it stops if the validation fails).
        let model = match self.floor_case {
            FloorCase::Learnable => self.floor_model.as_ref(),
            FloorCase::Undecided => self.floor_pending.as_ref().map(|p| &p.0),
            _ => None,
        };
        let grid = &mut self.floor_grid;
        let mask = model.map(|m| m.mask_with(&l, grid));
        report.floor.masked = mask.is_some();
        timings.floor_mask = ms(tt);
        let tt = Instant::now();
        let found = corners::detect(
            &mut self.engine,
            &l,
            mask.as_ref(),
            &self.config.corner_params(),
        )?;
        report.corners = found.len();
        timings.corners = ms(tt);
        let tt = Instant::now();
        let motion = if self.config.camera.compensate_offset {
            self.right_motion(t_left_ns, t_right_ns)
        } else {
            RightMotion::NONE
        };
        // Each point with its patch for the tracking (none near the image's border, nor when
        // it is off).
        let tracking = self.config.tracking.enabled;
        let (points, patches): (Vec<[f32; 3]>, Vec<Option<[u8; track::PATCH_LEN]>>) = self
            .match_in_range(&l, &r, &found, &motion)?
            .into_iter()
            .map(|(m, p)| {
                let patch = tracking.then(|| track::patch_at(&l, m.x, m.y)).flatten();
                (p, patch)
            })
            .unzip();
        self.hidden.frame.clear();
        if let Some(mask) = mask.as_ref().filter(|_| self.probes_hidden()) {
            let mut hidden_only = mask.clone();
            for v in hidden_only.data_mut() {
                *v = if *v == 0 { 255 } else { 0 };
            }
            let params = corners::CornerParams {
                max_corners: HIDDEN_CORNERS,
                ..self.config.corner_params()
            };
            let found = corners::detect(&mut self.engine, &l, Some(&hidden_only), &params)?;
            let hidden = self.match_in_range(&l, &r, &found, &motion)?;
            self.hidden.frame = hidden.into_iter().map(|(_, p)| p).collect();
            report.floor.hidden_points = Some(self.hidden.frame.len());
        }
        report.matches = points.len();
        timings.matching = ms(tt);

        // Clean, in the rectified left camera frame (voxelised in the world frame, by the map).
        let tt = Instant::now();
        // The points with a patch, for the tracking.
        let keyed: Vec<([f32; 3], [u8; track::PATCH_LEN])> = points
            .iter()
            .zip(&patches)
            .filter_map(|(p, patch)| Some((*p, (*patch)?)))
            .collect();
        let raw = PointCloud::new(points);
        // While the floor is being learned, the uncleaned points are kept for it: on a
        // textured floor the outlier filter, tuned to the floor's dense points, strips most of
        // the few on the objects.
        let uncleaned = if self.floor_case == FloorCase::Undecided && self.floor_pending.is_none() {
            raw.points.clone()
        } else {
            Vec::new()
        };
        // One neighbour search, two thresholds: the paper's harsh one for the cloud ICP
        // aligns, a looser one for the points that enter the map (`map.entry_std_dev`).
        let mp = &self.config.map;
        let (cloud, entering) = if raw.len() > mp.outlier_mean_k {
            let stats = OutlierStats::new(&raw, mp.outlier_mean_k)?;
            (
                raw.select(&stats.kept(mp.outlier_std_dev)).points,
                raw.select(&stats.kept(mp.entry_std_dev)).points,
            )
        } else {
            (raw.points.clone(), raw.points)
        };
        report.cloud = cloud.len();
        timings.filter = ms(tt);

        // The EKF's guess, moved onto the previous frame's points by their patches.
        let tt = Instant::now();
        let mut guess = self.world_from_body() * self.rig.body_from_cam;
        if tracking {
            let current: Vec<([f32; 3], [u8; track::PATCH_LEN])> = keyed
                .iter()
                .map(|(p, patch)| (transform(&guess, p), *patch))
                .collect();
            if let Some(t) = track::track(&self.tracked, &current, &self.config.track_params()) {
                for (k, s) in t.shift.iter().enumerate() {
                    guess[(k, 3)] += s;
                }
                report.tracking = Some(TrackingReport {
                    pairs: t.pairs,
                    shift: t.shift,
                });
            }
        }
        timings.tracking = ms(tt);

        // Align to the map from the guess.
        let tt = Instant::now();
        let mut world_from_cam = guess;
        let map_pts = self.map.points();
        // The previous cloud and the map while the map is small: the first keeps consecutive
        // clouds consistent (as TCVF needs), the second keeps the trajectory from drifting.
        // Then the map alone: aligning to the previous cloud integrates its error.
        // (A copy: a GPU fault in ICP must not lose the previous cloud.)
        let mut target = if map_pts.len() >= PREVIOUS_UNTIL {
            Vec::new()
        } else {
            self.previous.clone()
        };
        target.extend(map_pts);
        // On a textured floor (cases 2 and 3, and as soon as its plane is found) a plane holds
        // ICP in only one direction, and its dense points let the cloud slide along it: either
        // its correspondences pull along its normal only (`icp.floor_constraint`, the ICP mode
        // below), or its points are left out of the alignment. The objects fix the rest.
        let band = 2.0 * self.config.floor.threshold;
        let textured_floor = self
            .floor_planes
            .current()
            .filter(|_| self.floor_case != FloorCase::Uniform);
        let mut source: Vec<[f32; 3]> = cloud.clone();
        if let (Some(plane), false) = (textured_floor, self.config.icp.floor_constraint) {
            let above = |p: &[f32; 3]| signed_distance(plane.0, plane.1, *p) > band;
            let src: Vec<[f32; 3]> = cloud
                .iter()
                .filter(|p| above(&transform(&guess, p)))
                .copied()
                .collect();
            let tgt: Vec<[f32; 3]> = target.iter().filter(|p| above(p)).copied().collect();
            if src.len() >= MIN_ABOVE_FLOOR && tgt.len() >= MIN_ABOVE_FLOOR {
                source = src;
                target = tgt;
            }
        }
        report.icp = if source.len() < MIN_CLOUD {
            IcpOutcome::NotRun {
                reason: format!("{} points in the cloud", source.len()),
            }
        } else if target.len() < MIN_CLOUD {
            IcpOutcome::NotRun {
                reason: format!("{} points to align to", target.len()),
            }
        } else {
            let c = &self.config.icp;
            let params = IcpParams {
                max_correspondence: c.max_correspondence,
                iterations: c.max_iterations,
                epsilon: c.max_epsilon * c.max_epsilon,
                rotation_epsilon: crate::stages::icp::DEFAULT_ROTATION_EPSILON,
                rejection: Rejection {
                    max_fitness: c.max_fitness,
                    max_translation: c.max_translation,
                    max_rotation_deg: c.max_rotation_deg,
                },
                mode: match (c.free_rotation, textured_floor) {
                    (true, _) => IcpMode::Rigid,
                    (false, Some((normal, offset))) if c.floor_constraint => {
                        IcpMode::TranslationOnPlane {
                            normal,
                            offset,
                            band,
                        }
                    }
                    (false, _) => IcpMode::TranslationOnly,
                },
                median_factor: (c.median_factor > 0.0).then_some(c.median_factor),
            };
            let r = icp::align(&mut self.engine, &source, &target, &guess, &params)?;
            match r.rejected {
                Some(why) => IcpOutcome::Rejected {
                    reason: why.to_string(),
                },
                None => {
                    world_from_cam = r.transform;
                    let body = world_from_cam
                        * self
                            .rig
                            .body_from_cam
                            .try_inverse()
                            .unwrap_or_else(Matrix4::identity);
                    let p = Vector3::new(body[(0, 3)], body[(1, 3)], body[(2, 3)]);
                    self.ekf
                        .update_position(&p, self.config.ekf.icp_sigma(r.fitness));
                    IcpOutcome::Accepted {
                        fitness: r.fitness,
                        iterations: r.iterations,
                        position: [p.x, p.y, p.z],
                    }
                }
            }
        };
        timings.icp = ms(tt);

        // Into the map, within the work zone.
        let tt = Instant::now();
        let zone = self.config.map.work_zone as f32;
        let in_zone = |cloud: &[[f32; 3]]| -> Vec<[f32; 3]> {
            cloud
                .iter()
                .map(|p| transform(&world_from_cam, p))
                .filter(|p| p.iter().all(|v| v.abs() <= zone))
                .collect()
        };
        let world = in_zone(&cloud);
        self.map.integrate(&mut self.engine, &in_zone(&entering))?;
        self.previous = world.clone();
        // Into the buffer reserved for the corners a frame keeps: the same memory each frame.
        self.tracked.clear();
        self.tracked
            .extend(keyed.iter().map(|(p, patch)| track::Keypoint {
                world: transform(&world_from_cam, p),
                patch: *patch,
            }));
        report.map_points = self.map.len();
        timings.map = ms(tt);

        // The floor, then the candidates.
        let tt = Instant::now();
        let map_cloud = PointCloud::new(self.map.points());
        let uncleaned: Vec<[f32; 3]> = uncleaned
            .iter()
            .map(|p| transform(&world_from_cam, p))
            .collect();
        let on_floor = self.update_floor(&map_cloud, &world, &uncleaned, &l, &world_from_cam)?;
        timings.floor = ms(tt);
        let tt = Instant::now();
        self.candidates = self.find_candidates(&map_cloud, &on_floor, t, &world_from_cam)?;
        timings.candidates = ms(tt);
        let tt = Instant::now();
        self.recognise(left)?;
        timings.recognition = ms(tt);

        Ok(())
    }

    /// Gives the GPU up after a fault: a CPU engine and the rectifier on it. The CPU computes
    /// the same results as the GPU, so the flight goes on as if nothing had happened.
    fn fall_back_to_cpu(&mut self) -> Result<()> {
        let mut engine = Engine::new(Backend::Cpu)?;
        engine.set_threads(self.engine.threads())?;
        let rect = self.rig.calibration.rectify()?;
        self.rig.rectifier = Rectifier::new(&engine, &rect)?;
        self.engine = engine;
        Ok(())
    }

    /// Makes the pipeline's GPU behave as if the device were lost
    /// ([`Engine::simulate_device_loss`]): the next frame that reaches the vision stages
    /// reports the fault in [`FrameReport::fault`] and falls back to the CPU. Returns false, and
    /// does nothing, on the CPU backend.
    pub fn simulate_device_loss(&mut self) -> bool {
        self.engine.simulate_device_loss()
    }

    /// The mean of the recent gyro samples, body frame, rad/s (zero before the first).
    fn angular_velocity(&self) -> Vector3<f64> {
        self.gyro.mean()
    }

    /// How the right camera moves from the left capture (`t_left_ns`) to its own (`t_right_ns`)
    /// at the current velocity, turning by the gyro's integral over the pair's middle row when
    /// the gyro spreads (`camera.gyro_integral_spread`) and the samples cover it, else at the
    /// recent mean angular velocity (the unsynchronised pair of Section 2.5), in the rectified
    /// left camera frame.
    fn right_motion(&self, t_left_ns: i64, t_right_ns: i64) -> RightMotion {
        let dt = (t_right_ns - t_left_ns) as f64 * 1e-9;
        let r_wb = *self.orientation.to_rotation_matrix().matrix();
        let body_from_cam = &self.rig.body_from_cam;
        let r_bc: Matrix3<f64> = body_from_cam.fixed_view::<3, 3>(0, 0).into_owned();
        let r_cw = (r_wb * r_bc).transpose();
        // The right camera's centre on the body, and its velocity in the world.
        let right_body = body_from_cam
            .transform_point(&nalgebra::Point3::new(
                self.rig.rectified.baseline,
                0.0,
                0.0,
            ))
            .coords;
        let gyro = self.angular_velocity();
        let v = self.ekf.velocity() + r_wb * gyro.cross(&right_body);
        let omega_cam = r_bc.transpose() * gyro;
        let cam = &self.config.camera;
        let half_readout = (cam.readout_s * 0.5e9) as i64;
        let turn = (self.gyro.spread() > cam.gyro_integral_spread)
            .then(|| {
                self.gyro_turn(
                    t_left_ns.saturating_add(half_readout),
                    t_right_ns.saturating_add(half_readout),
                )
            })
            .flatten();
        let rotation = match turn {
            // Body frame to the camera's.
            Some(r) => r_bc.transpose() * r.matrix() * r_bc,
            None => *Rotation3::from_scaled_axis(omega_cam * dt).matrix(),
        };
        RightMotion {
            rotation,
            translation: r_cw * v * dt,
        }
    }

    /// The body's turn from `from_ns` to `to_ns` (body frame) by the gyro samples held and
    /// those pushed ahead ([`gyro_turn`]).
    fn gyro_turn(&self, from_ns: i64, to_ns: i64) -> Option<Rotation3<f64>> {
        let last = self.gyro.samples.back().map_or(i64::MIN, |s| s.0);
        let ahead = self.gyro_ahead.iter().copied().filter(move |s| s.0 > last);
        gyro_turn(
            self.gyro.samples.iter().copied().chain(ahead),
            from_ns,
            to_ns,
        )
    }

    /// Rectified-camera pixel of world point `p`, or `None` behind the camera or outside.
    fn project_rect(&self, cam_from_world: &Matrix4<f64>, p: &[f32; 3]) -> Option<[f64; 2]> {
        let q = transform(cam_from_world, p);
        let r = &self.rig.rectified;
        if q[2] <= 0.05 {
            return None;
        }
        let (z, x, y) = (f64::from(q[2]), f64::from(q[0]), f64::from(q[1]));
        let u = r.focal * x / z + r.cx_left;
        let v = r.focal * y / z + r.cy;
        (u >= 0.0 && v >= 0.0 && u < f64::from(r.width) && v < f64::from(r.height))
            .then_some([u, v])
    }

    /// Finds the floor plane and, once, decides the floor case; returns which map points are on
    /// the floor (or below it).
    fn update_floor(
        &mut self,
        map: &PointCloud,
        frame: &[[f32; 3]],
        uncleaned: &[[f32; 3]],
        left_rect: &GrayImage,
        world_from_cam: &Matrix4<f64>,
    ) -> Result<Vec<bool>> {
        let f = &self.config.floor;
        let margin = self.config.candidates.floor_margin;
        let mut on_floor = vec![false; map.len()];
        if map.len() >= f.min_map_points {
            let p = PlaneParams {
                threshold: f.threshold,
                iterations: f.iterations,
                probability: f.probability,
                seed: 1,
                expected_normal: Some([0.0, 0.0, 1.0]),
                angle_tolerance_deg: f.gravity_tolerance_deg,
            };
            if let Ok(plane) = ransac_plane(map, &p) {
                let plane = plane.with_sign_of([0.0, 0.0, 1.0]);
                // The floor holds a good part of the map and has (almost) nothing below it;
                // a plane through the tops of objects of one height has.
                let fraction = plane.inliers.len() as f64 / map.len() as f64;
                let is_floor = self.floor_planes.is_floor(
                    &map.points,
                    (plane.normal, plane.d),
                    plane.inliers.len(),
                    f.threshold,
                    f.textured_fraction,
                    f.max_below_fraction,
                );
                if is_floor {
                    self.floor_planes.push((plane.normal, plane.d), f.threshold);
                }
                if self.floor_case == FloorCase::Undecided {
                    if is_floor {
                        self.uniform_votes = 0;
                        self.floor_case = self.learn_floor(
                            frame,
                            uncleaned,
                            &map.points,
                            &plane,
                            left_rect,
                            world_from_cam,
                        );
                    } else if fraction < f.textured_fraction && self.floor_pending.is_none() {
                        // No plane holds the map: the floor gives no points. Decided once
                        // the map has said so a few times in a row (not while a floor model,
                        // masking the floor away, waits for its validation).
                        self.uniform_votes += 1;
                        if self.uniform_votes >= UNIFORM_VOTES {
                            self.floor_case = FloorCase::Uniform;
                        }
                    }
                    // A plane with much below it: the tops of objects, or a map not yet
                    // consistent (two layers of one floor); wait.
                }
            }
        }
        if self.floor_case == FloorCase::Undecided && self.floor_pending.is_some() {
            self.floor_case = self.validate_floor(&map.points, left_rect, world_from_cam);
        }
        // Cases 2 and 3 remove the floor plane's points from the map before clustering; case 1
        // processes the whole map.
        self.floor_frames += 1;
        self.vibrating_frames +=
            usize::from(self.gyro.spread() > self.config.camera.gyro_integral_spread);
        self.floor_margin = match (self.floor_planes.current(), self.floor_case) {
            (Some((n, d)), FloorCase::Learnable | FloorCase::Unlearnable) => {
                let margin = self.margin_of(&map.points, n, d);
                for (i, q) in map.points.iter().enumerate() {
                    on_floor[i] = signed_distance(n, d, *q) <= margin;
                }
                margin
            }
            _ => margin,
        };
        Ok(on_floor)
    }

    /// The floor's margin this frame: [`floor_noise_margin`] in flight (most frames so far
    /// vibrating), `candidates.floor_margin` otherwise.
    fn margin_of(&mut self, map: &[[f32; 3]], n: [f64; 3], d: f64) -> f64 {
        let c = &self.config.candidates;
        if 2 * self.vibrating_frames > self.floor_frames {
            floor_noise_margin(
                map,
                (n, d),
                c.floor_margin,
                c.floor_noise_margin,
                &mut self.below_floor,
            )
        } else {
            c.floor_margin
        }
    }

    /// The corners matched along their epipolar lines and triangulated (the right camera
    /// moved by `motion`), those within the matching's depth range, with their points in
    /// the rectified left camera frame.
    fn match_in_range(
        &mut self,
        l: &GrayImage,
        r: &GrayImage,
        found: &[corners::Corner],
        motion: &RightMotion,
    ) -> Result<Vec<(stereo::StereoMatch, [f32; 3])>> {
        let matches = stereo::match_corners(
            &mut self.engine,
            l,
            r,
            found,
            &self.config.match_params(),
            &self.rig.rectified,
        )?;
        let (near, far) = (
            self.config.matching.min_depth,
            self.config.matching.max_depth,
        );
        Ok(matches
            .into_iter()
            .filter_map(|m| {
                let p = self.rig.rectified.triangulate_moving(
                    f64::from(m.x),
                    f64::from(m.y),
                    m.disparity,
                    motion,
                )?;
                (p[2] >= near && p[2] <= far).then(|| (m, p.map(|v| v as f32)))
            })
            .collect())
    }

    /// Whether this frame checks what the pending floor model's mask hides: the frames of its
    /// validation window.
    fn probes_hidden(&self) -> bool {
        match (&self.floor_pending, self.floor_case) {
            (Some((_, _, at)), FloorCase::Undecided) => {
                self.frames.saturating_sub(*at) >= VALIDATE_AFTER
            }
            _ => false,
        }
    }

    /// Validates a pending floor model on this frame's floor, once `VALIDATE_AFTER` frames
    /// have passed since it was learned: a floor of one texture (gravel) looks the same a
    /// second later; a patchwork shows patches the model never saw. `Undecided` until then.
    fn validate_floor(
        &mut self,
        map: &[[f32; 3]],
        left_rect: &GrayImage,
        world_from_cam: &Matrix4<f64>,
    ) -> FloorCase {
        let (Some(plane), Some(cam_from_world)) =
            (self.floor_planes.current(), world_from_cam.try_inverse())
        else {
            return FloorCase::Undecided;
        };
        let Some((model, rejection, at)) = self.floor_pending.take() else {
            return FloorCase::Undecided;
        };
        self.hidden.accumulate(
            self.frames,
            world_from_cam,
            &plane,
            2.0 * self.config.candidates.floor_margin,
        );
        let samples = if self.frames >= at + VALIDATE_AFTER {
            self.floor_samples(map, &plane, left_rect, world_from_cam, &cam_from_world)
        } else {
            Vec::new()
        };
        if samples.len() < 200 {
            self.floor_pending = Some((model, rejection, at));
            return FloorCase::Undecided;
        }
        let accepted =
            samples.iter().filter(|x| model.is_floor(x)).count() as f64 / samples.len() as f64;
        self.floor_validation.push(accepted);
        if self.frames < at + VALIDATE_AFTER + VALIDATE_WINDOW {
            self.floor_pending = Some((model, rejection, at));
            return FloorCase::Undecided;
        }
        // The median over the window: one shaken or half-blurred frame does not decide.
        let mut v = std::mem::take(&mut self.floor_validation);
        v.sort_by(f64::total_cmp);
        let median = v[v.len() / 2];
        self.floor_rejection = rejection;
        self.floor_validation_median = Some(median);
        self.floor_hidden_above = self.hidden.finish();
        let hides_objects = self
            .floor_hidden_above
            .is_some_and(|x| x > self.config.floor.max_hidden_above);
        if median >= self.config.floor.min_validation && !hides_objects {
            self.floor_model = Some(model);
            FloorCase::Learnable
        } else {
            FloorCase::Unlearnable
        }
    }

    /// Features of this frame's floor, unbiased by any mask: an 8-pixel grid of the rectified
    /// left image, each pixel whose ray meets the floor plane within the matching depth range,
    /// away (12 px) from where the map's points above the floor project.
    fn floor_samples(
        &self,
        map: &[[f32; 3]],
        plane: &([f64; 3], f64),
        left_rect: &GrayImage,
        world_from_cam: &Matrix4<f64>,
        cam_from_world: &Matrix4<f64>,
    ) -> Vec<[f64; 2]> {
        let r = &self.rig.rectified;
        let margin = self.config.candidates.floor_margin;
        let objects: Vec<[f64; 2]> = map
            .iter()
            .filter(|q| signed_distance(plane.0, plane.1, **q) > 2.0 * margin)
            .filter_map(|q| self.project_rect(cam_from_world, q))
            .collect();
        let n = Vector3::from(plane.0);
        let origin = Vector3::new(
            world_from_cam[(0, 3)],
            world_from_cam[(1, 3)],
            world_from_cam[(2, 3)],
        );
        let rot: Matrix3<f64> = world_from_cam.fixed_view::<3, 3>(0, 0).into_owned();
        let (near, far) = (
            self.config.matching.min_depth,
            self.config.matching.max_depth,
        );
        let mut out = Vec::new();
        for y in (0..left_rect.height()).step_by(8) {
            for x in (0..left_rect.width()).step_by(8) {
                let (u, v) = (f64::from(x), f64::from(y));
                let ray = rot * Vector3::new((u - r.cx_left) / r.focal, (v - r.cy) / r.focal, 1.0);
                let denom = n.dot(&ray);
                if denom.abs() < 1e-9 {
                    continue;
                }
                // Depth along the optical axis, the ray's z being 1 in the camera.
                let depth = -(n.dot(&origin) + plane.1) / denom;
                if !(depth >= near && depth <= far) {
                    continue;
                }
                if objects
                    .iter()
                    .any(|o| (o[0] - u).powi(2) + (o[1] - v).powi(2) < 144.0)
                {
                    continue;
                }
                out.push((x, y));
            }
        }
        floor::features_of(left_rect, &out)
    }

    /// Learns the floor's look (Fig. 4) from features on a small grid around where points
    /// project into this frame's left image: this frame's cleaned points (`frame`, world frame)
    /// on the floor plane, and the points well above it of the map (which TCVF filtered) and of
    /// this frame before outlier removal (`uncleaned`) when grouped (a bad match stands alone).
    /// `Learnable` when the model tells them apart, `Unlearnable` when not, `Undecided` while
    /// too few pixels are seen.
    fn learn_floor(
        &mut self,
        frame: &[[f32; 3]],
        uncleaned: &[[f32; 3]],
        map: &[[f32; 3]],
        plane: &PlaneModel,
        left_rect: &GrayImage,
        world_from_cam: &Matrix4<f64>,
    ) -> FloorCase {
        // A model already waits for its validation (`validate_floor`): nothing to learn.
        if self.floor_pending.is_some() {
            return FloorCase::Undecided;
        }
        let f = &self.config.floor;
        let margin = self.config.candidates.floor_margin;
        let Some(cam_from_world) = world_from_cam.try_inverse() else {
            return FloorCase::Undecided;
        };
        let (w, h) = (left_rect.width() as f64, left_rect.height() as f64);
        let floor_points = frame
            .iter()
            .filter(|q| plane.signed_distance(**q).abs() <= f.threshold);
        // Object points: the map's above the floor, and this frame's uncleaned ones above it that
        // have at least three others within 2 cm (a bad match stands alone).
        let high: Vec<&[f32; 3]> = uncleaned
            .iter()
            .filter(|q| plane.signed_distance(**q) > 2.0 * margin)
            .collect();
        let close = |a: &[f32; 3], b: &[f32; 3]| {
            (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f32>() < 0.02 * 0.02
        };
        // Grouped, and seen in the previous frame too (a bad match does not repeat).
        let previous = std::mem::take(&mut self.previous_high);
        let grouped: Vec<&[f32; 3]> = high
            .iter()
            .filter(|a| high.iter().filter(|b| close(a, b)).count() > 3)
            .filter(|a| previous.iter().any(|b| close(a, b)))
            .copied()
            .collect();
        self.previous_high = high.iter().map(|p| **p).collect();
        let map_objects = map
            .iter()
            .filter(|q| plane.signed_distance(**q) > 2.0 * margin);
        // Floor pixels on a 5x5 grid 4 pixels apart around each floor point (the floor is
        // everywhere, not only at its corners); object pixels closer, to stay on the object.
        let wide: Vec<(f64, f64)> = (-2..=2)
            .flat_map(|j| (-2..=2).map(move |i| (4.0 * f64::from(i), 4.0 * f64::from(j))))
            .collect();
        let near = [(0.0, 0.0), (-2.0, 0.0), (2.0, 0.0), (0.0, -2.0), (0.0, 2.0)];
        // The pixels of the three lists first, then their features in one go.
        let (mut floor_at, mut object_at, mut frame_at) = (Vec::new(), Vec::new(), Vec::new());
        for (list, points, grid) in [
            (&mut floor_at, floor_points.collect::<Vec<_>>(), &wide[..]),
            (&mut object_at, map_objects.collect(), &near[..]),
            (&mut frame_at, grouped, &near[..]),
        ] {
            for q in points {
                let Some([u, v]) = self.project_rect(&cam_from_world, q) else {
                    continue;
                };
                for &(dx, dy) in grid {
                    let (x, y) = (u + dx, v + dy);
                    if x >= 0.0 && y >= 0.0 && x < w && y < h {
                        list.push((x as u32, y as u32));
                    }
                }
            }
        }
        let split = [floor_at.len(), floor_at.len() + object_at.len()];
        floor_at.extend(object_at);
        floor_at.extend(frame_at);
        let mut all = floor::features_of(left_rect, &floor_at);
        let frame_px = all.split_off(split[1]);
        let mut object_px = all.split_off(split[0]);
        let floor_px = all;
        if self.object_samples.len() < MAX_OBJECT_SAMPLES {
            self.object_samples.extend(frame_px);
        }
        object_px.extend_from_slice(&self.object_samples);
        // The model needs only the floor; object pixels, when there are enough of them, can
        // veto it (a model that accepts the objects too would mask them away).
        let Some(model) = floor::FloorModel::fit(&floor_px, f.components) else {
            return FloorCase::Undecided;
        };
        let rejection = (object_px.len() >= MIN_OBJECT_PIXELS).then(|| model.rejection(&object_px));
        if let Some(r) = rejection {
            if object_px.len() >= VETO_OBJECT_PIXELS && r < f.min_object_rejection {
                self.floor_rejection = Some(r);
                return FloorCase::Unlearnable;
            }
        }
        self.floor_pending = Some((model, rejection, self.frames));
        FloorCase::Undecided
    }

    fn find_candidates(
        &mut self,
        map: &PointCloud,
        on_floor: &[bool],
        t: f64,
        world_from_cam: &Matrix4<f64>,
    ) -> Result<Vec<Candidate>> {
        let above = PointCloud::new(
            map.points
                .iter()
                .zip(on_floor)
                .filter(|(_, f)| !**f)
                .map(|(p, _)| *p)
                .collect(),
        );
        let c = &self.config.candidates;
        let clusters = if above.len() >= c.min_points {
            euclidean_clusters(
                &above,
                &ClusterParams {
                    tolerance: c.tolerance,
                    min_size: c.min_points,
                    max_size: c.max_points,
                },
            )?
        } else {
            Vec::new()
        };
        let mut point_lists: Vec<Vec<[f32; 3]>> = clusters
            .iter()
            .map(|idx| idx.iter().map(|&i| above.points[i]).collect())
            .collect();
        if c.merge_footprints {
            point_lists = candidates::merge_footprints(point_lists, c.footprint_margin);
            point_lists.retain(|p| p.len() <= c.max_points);
        }
        // The support plane of the prisms: the floor, or where it is not seen (a uniform
        // floor gives no points) the horizontal plane through the lowest map points.
        let support = self.floor_planes.current().unwrap_or_else(|| {
            let mut z: Vec<f32> = map.points.iter().map(|p| p[2]).collect();
            let k = z.len() / 100;
            let low = if z.is_empty() {
                0.0
            } else {
                *z.select_nth_unstable_by(k, f32::total_cmp).1
            };
            ([0.0, 0.0, 1.0], -f64::from(low))
        });
        let shape = c.shape;
        let footprint_from = c.footprint_from;
        let top_quantile = c.top_quantile;
        let mut out = self
            .tracker
            .update_with_clusters(&point_lists, t, c.track_radius, |pts| match shape {
                Shape::Prism => candidates::prism_data(pts, &support, footprint_from, top_quantile)
                    .or_else(|| candidates::grasp_data(pts)),
                Shape::Points => candidates::grasp_data(pts),
            });
        // Hulls in the raw left image.
        let raw_from_world = (world_from_cam
            * rigid(&self.rig.raw_from_rect.transpose(), &Vector3::zeros()))
        .try_inverse()
        .unwrap_or_else(Matrix4::identity);
        let (w, h) = (
            f64::from(self.rig.left.width),
            f64::from(self.rig.left.height),
        );
        // A map point's pixel in the raw left image, if in front of the camera and inside.
        let pixel = |p: &[f32; 3]| {
            let q = transform(&raw_from_world, p);
            self.rig
                .left
                .project(&Vector3::new(
                    f64::from(q[0]),
                    f64::from(q[1]),
                    f64::from(q[2]),
                ))
                .filter(|[u, v]| *u >= 0.0 && *v >= 0.0 && *u < w && *v < h)
        };
        // Each candidate with its own cluster: the tracker returns them in id order.
        for (cand, k) in out.iter_mut() {
            let pts = &point_lists[*k];
            cand.height = candidates::top_height(pts, &support, top_quantile);
            // Each point projected once: its pixel, and whether it stands off the support plane.
            let seen: Vec<(Option<[f64; 2]>, bool)> = pts
                .iter()
                .map(|p| {
                    let off = signed_distance(support.0, support.1, *p).abs() > HULL_MIN_HEIGHT_M;
                    (pixel(p), off)
                })
                .collect();
            cand.in_view = !seen.is_empty() && seen.iter().all(|(q, _)| q.is_some());
            // The hull outlines the object, not its shadow: points on the support plane (a
            // shadow's edge, the floor at its foot) stay out when enough points stand above it.
            let use_all = seen.iter().filter(|(_, off)| *off).count() < 3;
            let px: Vec<[f64; 2]> = seen
                .iter()
                .filter(|(_, off)| use_all || *off)
                .filter_map(|(q, _)| *q)
                .collect();
            if px.len() >= 3 {
                cand.hull = candidates::convex_hull(&px);
            }
        }
        Ok(out.into_iter().map(|(c, _)| c).collect())
    }
}

impl Pipeline {
    /// Recognition of this sharp frame's candidates that are wholly in view (paper Section
    /// 2.8), accumulated per candidate id; every candidate carries its mean so far.
    fn recognise(&mut self, left: &GrayImage) -> Result<()> {
        let Some(r) = &self.recogniser else {
            return Ok(());
        };
        let live: std::collections::BTreeSet<u32> = self.candidates.iter().map(|c| c.id).collect();
        // This frame's share: the candidates wholly in view, those with the fewest views first
        // (ties: the lower id), at most `recognition.max_per_frame` of them (0: all).
        let mut eligible: Vec<(usize, u32)> = self
            .candidates
            .iter()
            .filter(|c| c.in_view && c.hull.len() >= 3)
            .map(|c| (self.views.get(&c.id).map_or(0, |v| v.views), c.id))
            .collect();
        eligible.sort_unstable();
        let cap = self.config.recognition.max_per_frame;
        if cap > 0 {
            eligible.truncate(cap);
        }
        let chosen: std::collections::BTreeSet<u32> = eligible.iter().map(|&(_, id)| id).collect();
        let classes: Vec<ClassesOf<'_>> = r
            .classifiers
            .iter()
            .map(|c| {
                (
                    c.granularity,
                    c.classes.as_slice(),
                    c.heights.as_slice(),
                    c.categories.as_slice(),
                )
            })
            .collect();
        let rc = &self.config.recognition;
        let rule = LabelRule {
            reject_above: rc.reject_probability,
            within_category: rc.label_within_category,
        };
        for cand in &mut self.candidates {
            let mut frame = Vec::new();
            if chosen.contains(&cand.id) {
                let mask = patch_mask(left.width(), left.height(), &cand.hull, &r.features)?;
                let descriptors = describe_patch(&mut self.engine, left, &mask, &r.features)?;
                if !descriptors.is_empty() {
                    let grey = grey_histogram(left, &mask, r.features.grey_bins)?;
                    let h = r.features_of(&descriptors, &grey);
                    for c in &r.classifiers {
                        frame.push(c.svm.probabilities(&h)?);
                    }
                }
            }
            let sums = self.views.entry(cand.id).or_insert_with(|| ViewSums {
                views: 0,
                sums: r
                    .classifiers
                    .iter()
                    .map(|c| vec![0.0; c.classes.len()])
                    .collect(),
            });
            if !frame.is_empty() {
                for (s, p) in sums.sums.iter_mut().zip(&frame) {
                    for (a, b) in s.iter_mut().zip(p) {
                        *a += b;
                    }
                }
                sums.views += 1;
            }
            let cue = HeightCue {
                height: cand.height,
                noise: rc.height_noise,
                spread: rc.height_spread,
            };
            cand.recognition = Some(summarise(&classes, sums, frame, rule, cue));
        }
        // Forget the sums of candidates that are gone (their ids are never reused).
        self.views.retain(|id, _| live.contains(id));
        Ok(())
    }
}

/// One classifier as [`summarise`] reads it: granularity, class names, class heights, class
/// categories ([`Classifier::categories`](crate::stages::recognition::Classifier::categories)).
type ClassesOf<'a> = (Granularity, &'a [String], &'a [Vec<f64>], &'a [String]);

/// The height cue of [`summarise`]: the candidate's height (metres) and
/// `recognition.height_noise` and `height_spread`.
#[derive(Clone, Copy, Debug)]
struct HeightCue {
    height: f64,
    noise: f64,
    spread: f64,
}

/// How [`summarise`] decides: `recognition.reject_probability` and
/// `recognition.label_within_category`.
#[derive(Clone, Copy, Debug)]
struct LabelRule {
    reject_above: f64,
    within_category: bool,
}

/// A candidate's recognition from its view sums. It is rejected when the lead classifier's
/// (the objects', or the only one) mean probability of "not an object" exceeds
/// `rule.reject_above`; then each classifier's label is its most probable class of all,
/// otherwise the most probable of the others, each probability weighted by the class's
/// [`height_log_likelihood`](crate::stages::recognition::height_log_likelihood) under `cue` when the
/// model has heights. A kept candidate's category is decided first; with
/// `rule.within_category` and a model that knows each object's category, its label is then the
/// most probable object of that category (the category and the label never disagree), and an
/// objects classifier alone gives its label's category. `reject_above == 0`: the rule before,
/// rejected when "not an object" is the lead's most probable class, every label the most
/// probable of all. The confidence is the lead label's mean probability (the images' alone).
fn summarise(
    classifiers: &[ClassesOf<'_>],
    sums: &ViewSums,
    frame_probabilities: Vec<Vec<f64>>,
    rule: LabelRule,
    cue: HeightCue,
) -> candidates::Recognition {
    let reject_above = rule.reject_above;
    let mut out = candidates::Recognition {
        views: sums.views,
        label: None,
        category: None,
        confidence: 0.0,
        rejected: false,
        frame_probabilities,
    };
    if sums.views == 0 {
        return out;
    }
    let views = sums.views as f64;
    // The objects classifier decides confidence and rejection when there is one.
    let lead = classifiers
        .iter()
        .position(|(g, ..)| *g == Granularity::Objects)
        .unwrap_or(0);
    let negative = |classes: &[String]| classes.iter().position(|n| n == NOT_AN_OBJECT);
    if let (Some((_, c, ..)), Some(s)) = (classifiers.get(lead), sums.sums.get(lead)) {
        out.rejected = negative(c).is_some_and(|k| {
            if reject_above > 0.0 {
                s.get(k).is_some_and(|&p| p / views > reject_above)
            } else {
                crate::stages::svm::argmax(s).0 == k
            }
        });
    }
    let kept = !out.rejected && reject_above > 0.0;
    // The categories first, so that a kept candidate's label can follow its category.
    let mut order: Vec<usize> = (0..classifiers.len()).collect();
    order.sort_by_key(|&i| classifiers[i].0 != Granularity::Categories);
    for i in order {
        let (Some(&(granularity, c, heights, categories)), Some(s)) =
            (classifiers.get(i), sums.sums.get(i))
        else {
            continue;
        };
        // The most probable class, leaving "not an object" out of a candidate kept, each
        // weighted by how well the candidate's height fits it (in the log: a narrow spread
        // must rank the classes, not underflow them all to 0).
        let skip = negative(c).filter(|_| kept);
        let log_weight = |k: usize| {
            heights.get(k).map_or(0.0, |of| {
                crate::stages::recognition::height_log_likelihood(
                    cue.height, of, cue.noise, cue.spread,
                )
            })
        };
        let within = match (&out.category, categories.is_empty()) {
            (Some(cat), false) if kept && rule.within_category => Some(cat.as_str()),
            _ => None,
        };
        let best_of = |in_category: Option<&str>| {
            s.iter()
                .enumerate()
                .filter(|&(k, _)| Some(k) != skip)
                .filter(|&(k, _)| {
                    in_category.is_none_or(|cat| categories.get(k).map(String::as_str) == Some(cat))
                })
                .map(|(k, &v)| (k, v.ln() + log_weight(k)))
                .fold(None, |b: Option<(usize, f64)>, (k, v)| match b {
                    // The first highest, as before: only a greater value replaces it.
                    Some((_, bv)) if v > bv => Some((k, v)),
                    Some(_) => b,
                    None => Some((k, v)),
                })
                .map(|(k, _)| k)
        };
        // A category without an object in this classifier: the best of all.
        let best = best_of(within).or_else(|| best_of(None)).unwrap_or(0);
        let name = c.get(best).cloned().unwrap_or_default();
        if i == lead {
            out.confidence = s.get(best).copied().unwrap_or(0.0) / views;
        }
        match granularity {
            Granularity::Objects => {
                if out.category.is_none() && rule.within_category {
                    out.category = categories.get(best).cloned();
                }
                out.label = Some(name);
            }
            Granularity::Categories => out.category = Some(name),
        }
    }
    out
}

/// Height above the support plane from which a candidate's points outline its hull, metres.
const HULL_MIN_HEIGHT_M: f64 = 0.005;

/// Rotation angle between two orientations, radians.
pub fn angle_between(a: &Rotation3<f64>, b: &Rotation3<f64>) -> f64 {
    (a.transpose() * b).angle()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(n: &[&str]) -> Vec<String> {
        n.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn rejection_weighs_not_an_object_against_all_the_objects_together() {
        let objects = names(&["cola", "beer", "box", NOT_AN_OBJECT]);
        let categories = names(&["can", "box", NOT_AN_OBJECT]);
        let both: [ClassesOf<'_>; 2] = [
            (Granularity::Objects, objects.as_slice(), &[], &[]),
            (Granularity::Categories, categories.as_slice(), &[], &[]),
        ];
        let sums = |views, o: [f64; 4], c: [f64; 3]| ViewSums {
            views,
            sums: vec![o.to_vec(), c.to_vec()],
        };
        // Two views: the two cans hold 0.6 between them, "not an object" 0.4 on average.
        let spread = sums(2, [0.5, 0.7, 0.0, 0.8], [1.0, 0.2, 0.8]);
        let r = summarise(&both, &spread, vec![vec![0.1]], rule(0.5), NO_CUE);
        assert!(!r.rejected);
        assert_eq!(r.label.as_deref(), Some("beer"));
        assert_eq!(r.category.as_deref(), Some("can"));
        assert!((r.confidence - 0.35).abs() < 1e-12, "{}", r.confidence);
        assert_eq!(
            (r.views, r.frame_probabilities.clone()),
            (2, vec![vec![0.1]])
        );
        // The rule before: "not an object" is the most probable single class.
        let r = summarise(&both, &spread, Vec::new(), rule(0.0), NO_CUE);
        assert!(r.rejected);
        assert_eq!(r.label.as_deref(), Some(NOT_AN_OBJECT));
        assert_eq!(r.category.as_deref(), Some("can"));
        assert!((r.confidence - 0.4).abs() < 1e-12);
        // Kept by either rule, the category still leaves "not an object" out only by the new
        // one (the rule before takes each classifier's most probable class of all).
        let split = sums(1, [0.6, 0.0, 0.0, 0.4], [0.3, 0.2, 0.5]);
        let r = summarise(&both, &split, Vec::new(), rule(0.5), NO_CUE);
        assert_eq!((r.rejected, r.category.as_deref()), (false, Some("can")));
        let r = summarise(&both, &split, Vec::new(), rule(0.0), NO_CUE);
        assert_eq!(
            (r.rejected, r.label.as_deref(), r.category.as_deref()),
            (false, Some("cola"), Some(NOT_AN_OBJECT))
        );
        // Above the threshold it rejects, at it (exactly one half) it keeps.
        let most = sums(1, [0.2, 0.1, 0.1, 0.6], [0.3, 0.1, 0.6]);
        let r = summarise(&both, &most, Vec::new(), rule(0.5), NO_CUE);
        assert!(r.rejected);
        assert_eq!(r.label.as_deref(), Some(NOT_AN_OBJECT));
        assert_eq!(r.category.as_deref(), Some(NOT_AN_OBJECT));
        assert!((r.confidence - 0.6).abs() < 1e-12);
        assert!(!summarise(&both, &most, Vec::new(), rule(0.6), NO_CUE).rejected);
        let half = sums(2, [0.5, 0.3, 0.2, 1.0], [0.8, 0.2, 1.0]);
        let r = summarise(&both, &half, Vec::new(), rule(0.5), NO_CUE);
        assert_eq!((r.rejected, r.label.as_deref()), (false, Some("cola")));
        // 1 never rejects, even a certain "not an object".
        let sure = sums(1, [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 1.0]);
        let r = summarise(&both, &sure, Vec::new(), rule(1.0), NO_CUE);
        assert_eq!(
            (r.rejected, r.label.as_deref(), r.category.as_deref()),
            (false, Some("cola"), Some("can"))
        );
        assert!(summarise(&both, &sure, Vec::new(), rule(0.99), NO_CUE).rejected);
        // Without the objects classifier the categories decide.
        let only: [ClassesOf<'_>; 1] = [(Granularity::Categories, categories.as_slice(), &[], &[])];
        let c = ViewSums {
            views: 1,
            sums: vec![vec![0.3, 0.1, 0.6]],
        };
        let r = summarise(&only, &c, Vec::new(), rule(0.5), NO_CUE);
        assert_eq!((r.rejected, r.label.clone()), (true, None));
        let c = ViewSums {
            views: 1,
            sums: vec![vec![0.3, 0.25, 0.45]],
        };
        let r = summarise(&only, &c, Vec::new(), rule(0.5), NO_CUE);
        assert_eq!((r.rejected, r.category.as_deref()), (false, Some("can")));
        assert!((r.confidence - 0.3).abs() < 1e-12);
        // No view yet: no label.
        let none = ViewSums {
            views: 0,
            sums: vec![vec![0.0; 4], vec![0.0; 3]],
        };
        let r = summarise(&both, &none, Vec::new(), rule(0.5), NO_CUE);
        assert_eq!((r.label, r.category, r.rejected), (None, None, false));
    }

    /// `recognition.reject_probability` at `reject_above`, every classifier alone.
    fn rule(reject_above: f64) -> LabelRule {
        LabelRule {
            reject_above,
            within_category: false,
        }
    }

    /// No height cue.
    const NO_CUE: HeightCue = HeightCue {
        height: 0.1,
        noise: 0.025,
        spread: 0.0,
    };

    #[test]
    fn the_height_cue_weighs_the_labels_but_not_the_rejection() {
        let objects = names(&["cola", "circuit", NOT_AN_OBJECT]);
        let categories = names(&["can", "circuit", NOT_AN_OBJECT]);
        let oh = [vec![0.122], vec![0.016], Vec::new()];
        let ch = [vec![0.122, 0.105], vec![0.016, 0.02], Vec::new()];
        let both: [ClassesOf<'_>; 2] = [
            (Granularity::Objects, objects.as_slice(), &oh, &[]),
            (Granularity::Categories, categories.as_slice(), &ch, &[]),
        ];
        // The images lean to the circuit; a 12 cm tall candidate is the can.
        let sums = ViewSums {
            views: 2,
            sums: vec![vec![0.5, 0.7, 0.8], vec![0.5, 0.7, 0.8]],
        };
        let cue = |height| HeightCue {
            height,
            noise: 0.025,
            spread: 0.28,
        };
        let r = summarise(&both, &sums, Vec::new(), rule(0.5), cue(0.12));
        assert_eq!(
            (r.rejected, r.label.as_deref(), r.category.as_deref()),
            (false, Some("cola"), Some("can"))
        );
        // The confidence is the label's mean probability, not weighted.
        assert!((r.confidence - 0.25).abs() < 1e-12, "{}", r.confidence);
        // A flat one is the circuit; no cue, an unknown height (0) or a model without
        // heights: the images alone.
        for (c, h) in [(cue(0.03), &both), (NO_CUE, &both), (cue(0.0), &both)] {
            let r = summarise(h, &sums, Vec::new(), rule(0.5), c);
            assert_eq!(
                (r.label.as_deref(), r.category.as_deref()),
                (Some("circuit"), Some("circuit")),
                "{c:?}"
            );
        }
        let bare: [ClassesOf<'_>; 2] = [
            (Granularity::Objects, objects.as_slice(), &[], &[]),
            (Granularity::Categories, categories.as_slice(), &[], &[]),
        ];
        let r = summarise(&bare, &sums, Vec::new(), rule(0.5), cue(0.12));
        assert_eq!(r.label.as_deref(), Some("circuit"));
        // A spread so narrow that every likelihood would underflow still picks the nearest
        // height, not the first class (a review found every object labelled "cola").
        for spread in [0.01, 1e-3, 1e-6] {
            let narrow = HeightCue {
                height: 0.03,
                noise: 0.025,
                spread,
            };
            let r = summarise(&both, &sums, Vec::new(), rule(0.5), narrow);
            assert_eq!(
                (r.label.as_deref(), r.category.as_deref()),
                (Some("circuit"), Some("circuit")),
                "{spread}"
            );
            let tall = HeightCue {
                height: 0.12,
                ..narrow
            };
            let r = summarise(&both, &sums, Vec::new(), rule(0.5), tall);
            assert_eq!(r.label.as_deref(), Some("cola"), "{spread}");
        }
        // The rejection stays the images': a likely "not an object" is rejected at any height.
        let neg = ViewSums {
            views: 1,
            sums: vec![vec![0.1, 0.2, 0.7], vec![0.1, 0.2, 0.7]],
        };
        let r = summarise(&both, &neg, Vec::new(), rule(0.5), cue(0.12));
        assert_eq!(
            (r.rejected, r.label.as_deref()),
            (true, Some(NOT_AN_OBJECT))
        );
    }

    #[test]
    fn a_kept_candidates_label_is_the_best_object_of_its_category() {
        let objects = names(&["cola", "energy", "juice", NOT_AN_OBJECT]);
        let of = names(&["can", "can", "juice_box", NOT_AN_OBJECT]);
        let categories = names(&["can", "juice_box", NOT_AN_OBJECT]);
        let both: [ClassesOf<'_>; 2] = [
            (Granularity::Objects, objects.as_slice(), &[], of.as_slice()),
            (Granularity::Categories, categories.as_slice(), &[], &[]),
        ];
        // The objects classifier leans to the juice box, the categories one is sure of a can:
        // the label is the more probable can.
        let sums = ViewSums {
            views: 2,
            sums: vec![vec![0.5, 0.4, 0.9, 0.2], vec![1.6, 0.3, 0.1]],
        };
        let within = LabelRule {
            reject_above: 0.8,
            within_category: true,
        };
        let r = summarise(&both, &sums, Vec::new(), within, NO_CUE);
        assert_eq!(
            (r.rejected, r.label.as_deref(), r.category.as_deref()),
            (false, Some("cola"), Some("can"))
        );
        // The confidence is that label's mean probability.
        assert!((r.confidence - 0.25).abs() < 1e-12, "{}", r.confidence);
        // Each alone (the key off, or a model without the objects' categories): the juice box.
        let alone = LabelRule {
            within_category: false,
            ..within
        };
        let r = summarise(&both, &sums, Vec::new(), alone, NO_CUE);
        assert_eq!(
            (r.label.as_deref(), r.category.as_deref()),
            (Some("juice"), Some("can"))
        );
        let old: [ClassesOf<'_>; 2] = [
            (Granularity::Objects, objects.as_slice(), &[], &[]),
            (Granularity::Categories, categories.as_slice(), &[], &[]),
        ];
        let r = summarise(&old, &sums, Vec::new(), within, NO_CUE);
        assert_eq!(r.label.as_deref(), Some("juice"));
        // Within the category the height cue still weighs the objects.
        let oh = [vec![0.122], vec![0.03], vec![0.105], Vec::new()];
        let tall: [ClassesOf<'_>; 2] = [
            (Granularity::Objects, objects.as_slice(), &oh, of.as_slice()),
            (Granularity::Categories, categories.as_slice(), &[], &[]),
        ];
        let flat = HeightCue {
            height: 0.035,
            noise: 0.025,
            spread: 0.28,
        };
        let r = summarise(&tall, &sums, Vec::new(), within, flat);
        assert_eq!(
            (r.label.as_deref(), r.category.as_deref()),
            (Some("energy"), Some("can"))
        );
        // A rejected candidate: each classifier's most probable class of all, as before.
        let neg = ViewSums {
            views: 1,
            sums: vec![vec![0.05, 0.0, 0.05, 0.9], vec![0.0, 0.6, 0.4]],
        };
        let r = summarise(&both, &neg, Vec::new(), within, NO_CUE);
        assert_eq!(
            (r.rejected, r.label.as_deref(), r.category.as_deref()),
            (true, Some(NOT_AN_OBJECT), Some("juice_box"))
        );
        // The rule before (0) takes each classifier's most probable class of all.
        let first = LabelRule {
            reject_above: 0.0,
            ..within
        };
        let r = summarise(&both, &sums, Vec::new(), first, NO_CUE);
        assert_eq!(
            (r.label.as_deref(), r.category.as_deref()),
            (Some("juice"), Some("can"))
        );
        // A category the objects classifier has no object of: the best object of all.
        let other = names(&["cola", "energy", "juice", NOT_AN_OBJECT]);
        let none_of = names(&["box", "box", "box", NOT_AN_OBJECT]);
        let odd: [ClassesOf<'_>; 2] = [
            (
                Granularity::Objects,
                other.as_slice(),
                &[],
                none_of.as_slice(),
            ),
            (Granularity::Categories, categories.as_slice(), &[], &[]),
        ];
        let r = summarise(&odd, &sums, Vec::new(), within, NO_CUE);
        assert_eq!(r.label.as_deref(), Some("juice"));
        // An objects classifier alone gives its label's category (none when the key is off).
        let solo: [ClassesOf<'_>; 1] =
            [(Granularity::Objects, objects.as_slice(), &[], of.as_slice())];
        let s1 = ViewSums {
            views: 1,
            sums: vec![vec![0.2, 0.1, 0.6, 0.1]],
        };
        let r = summarise(&solo, &s1, Vec::new(), within, NO_CUE);
        assert_eq!(
            (r.label.as_deref(), r.category.as_deref()),
            (Some("juice"), Some("juice_box"))
        );
        let r = summarise(&solo, &s1, Vec::new(), alone, NO_CUE);
        assert_eq!((r.label.as_deref(), r.category), (Some("juice"), None));
        // Probabilities of 0 everywhere in the category still give one of its objects.
        let zero = ViewSums {
            views: 1,
            sums: vec![vec![0.0, 0.0, 0.7, 0.3], vec![0.6, 0.1, 0.3]],
        };
        let r = summarise(&both, &zero, Vec::new(), within, NO_CUE);
        assert_eq!(
            (r.label.as_deref(), r.category.as_deref()),
            (Some("cola"), Some("can"))
        );
    }

    #[test]
    fn height_likelihood_peaks_at_the_measured_height_of_the_class() {
        use crate::stages::recognition::height_log_likelihood as l;
        let expected = (0.1f64 * 0.1 + 0.025 * 0.025).sqrt();
        assert!(l(expected, &[0.1], 0.025, 0.28).abs() < 1e-12);
        // One spread away (a factor e^0.28): -1/2.
        let one = l(expected * 0.28f64.exp(), &[0.1], 0.025, 0.28);
        assert!((one + 0.5).abs() < 1e-12, "{one}");
        // The best of a category's heights; symmetric in the log.
        assert_eq!(l(0.1, &[0.02, 0.1], 0.0, 0.3), 0.0);
        let (a, b) = (l(0.2, &[0.1], 0.0, 0.3), l(0.05, &[0.1], 0.0, 0.3));
        assert!((a - b).abs() < 1e-12 && a < -2.0);
        // A spread so narrow that the likelihoods would underflow still ranks the fits.
        assert!(l(0.078, &[0.08], 0.0, 1e-6) > l(0.078, &[0.122], 0.0, 1e-6));
        assert_eq!(l(0.08, &[0.08], 0.0, 1e-300), 0.0);
        // No evidence: no heights, no spread, no height.
        for (h, of, s) in [
            (0.1, &[][..], 0.3),
            (0.1, &[0.5][..], 0.0),
            (0.0, &[0.5][..], 0.3),
        ] {
            assert_eq!(l(h, of, 0.025, s), 0.0);
        }
        assert_eq!(l(f64::NAN, &[0.5], 0.025, 0.3), 0.0);
        assert_eq!(l(-1.0, &[0.5], 0.025, 0.3), 0.0);
    }

    fn assert_send<T: Send>() {}

    #[test]
    fn the_gyro_window_averages_a_vibration_away() {
        // 200 Hz samples: 0.1 rad/s about z plus a 50 Hz vibration of 1.5 rad/s about x.
        let mut g = GyroWindow::default();
        assert_eq!(g.mean(), Vector3::zeros());
        for k in 0..400i64 {
            let phase = std::f64::consts::TAU * 50.0 * k as f64 / 200.0;
            g.push(
                k * 5_000_000,
                Vector3::new(1.5 * phase.cos(), 0.0, 0.1),
                50_000_000,
            );
        }
        // 11 samples (50 ms, both ends kept): the vibration leaves 1.5/11.
        assert_eq!(g.samples.len(), 11);
        let m = g.mean();
        assert!(
            (m.z - 0.1).abs() < 1e-12 && m.x.abs() <= 1.5 / 11.0 + 1e-12,
            "{m}"
        );
        // A window of 0 keeps the latest sample (and any taken at the same time).
        g.push(400 * 5_000_000, Vector3::new(2.0, 0.0, 0.0), 0);
        assert_eq!(g.samples.len(), 1);
        assert_eq!(g.mean(), Vector3::new(2.0, 0.0, 0.0));
        // A 1 kHz IMU over a long window keeps at most MAX_GYRO_SAMPLES.
        for k in 0..1000i64 {
            g.push(3_000_000_000 + k * 1_000_000, Vector3::x(), 1_000_000_000);
        }
        assert_eq!(g.samples.len(), MAX_GYRO_SAMPLES);
    }

    /// A 50 Hz vibration sampled at 200 Hz, each sample the mean rate over its 5 ms: the turn
    /// over whole sample periods is the vibration's own (1e-12), where the window's mean times
    /// the interval is far off; the spread tells the vibration from noise-free smooth motion;
    /// an interval the samples do not cover, or fewer than two samples, gives `None`; a
    /// reversed interval gives the inverse.
    #[test]
    fn the_gyro_integral_turns_with_a_vibration() {
        let (amp, f) = (0.002f64, 50.0f64);
        let w = std::f64::consts::TAU * f;
        let angle = |t: f64| amp * (w * t).sin();
        let h = 0.0025;
        let samples: Vec<(i64, Vector3<f64>)> = (0..40i64)
            .map(|k| {
                let t = k as f64 * 0.005;
                (
                    k * 5_000_000,
                    Vector3::new((angle(t + h) - angle(t - h)) / (2.0 * h), 0.0, 0.0),
                )
            })
            .collect();
        // From the boundary below sample 10 to that above sample 16.
        let (from, to) = (50_000_000 - 2_500_000, 80_000_000 + 2_500_000);
        let turn = gyro_turn(samples.iter().copied(), from, to).unwrap();
        let truth = angle(0.0825) - angle(0.0475);
        assert!(
            (turn.scaled_axis().x - truth).abs() < 1e-12,
            "{} vs {truth}",
            turn.scaled_axis()
        );
        let back = gyro_turn(samples.iter().copied(), to, from).unwrap();
        assert!((back.scaled_axis().x + truth).abs() < 1e-12);
        // The mean of the 50 ms before, times the interval.
        let mut g = GyroWindow::default();
        for &(t, r) in &samples[..11] {
            g.push(t, r, 50_000_000);
        }
        let mean_turn = g.mean().x * 0.035;
        assert!(
            (mean_turn - truth).abs() > 0.5 * truth.abs(),
            "{mean_turn} vs {truth}"
        );
        assert!(g.spread() > 0.2, "{}", g.spread());
        let mut smooth = GyroWindow::default();
        for k in 0..11i64 {
            smooth.push(k * 5_000_000, Vector3::new(0.3, 0.0, 0.1), 50_000_000);
        }
        assert!(smooth.spread() < 1e-12);
        // Not covered, at either end; too few samples.
        assert!(gyro_turn(samples.iter().copied(), -3_000_000, 10_000_000).is_none());
        assert!(gyro_turn(samples.iter().copied(), 100_000_000, 198_000_000).is_none());
        assert!(gyro_turn(samples[..1].iter().copied(), 0, 1).is_none());
    }

    #[test]
    fn the_floor_margin_widens_by_the_floors_depth_below_it() {
        // The floor z = 0 (normal up): 100 points at 0.5, 1.5, ..., 99.5 mm below it, of which
        // those deeper than FLOOR_NOISE_DEPTH (the last 50) are not the floor's.
        let plane = ([0.0, 0.0, 1.0], 0.0);
        let mut scratch = Vec::new();
        let below: Vec<[f32; 3]> = (0..100)
            .map(|i| [0.0, 0.0, -(i as f32 + 0.5) * 1e-3])
            .collect();
        let above: Vec<[f32; 3]> = (1..=500).map(|i| [0.0, 0.0, i as f32 * 1e-3]).collect();
        let map: Vec<[f32; 3]> = below.iter().chain(&above).copied().collect();
        // 0.5..=49.5 mm count: their 0.9 quantile (index 45 of 50) is 45.5 mm.
        let m = floor_noise_margin(&map, plane, 0.012, 1.5, &mut scratch);
        assert!((m - 1.5 * 0.0455).abs() < 1e-6, "{m}");
        let m = floor_noise_margin(&map, plane, 0.001, 1.0, &mut scratch);
        assert!((m - 0.0455).abs() < 1e-6, "{m}");
        // Never below the configured margin; off at factor 0.
        assert_eq!(floor_noise_margin(&map, plane, 0.2, 1.5, &mut scratch), 0.2);
        assert_eq!(
            floor_noise_margin(&map, plane, 0.012, 0.0, &mut scratch),
            0.012
        );
        // Too few points below (49): the configured margin.
        assert_eq!(
            floor_noise_margin(&map[1..], plane, 0.012, 1.5, &mut scratch),
            0.012
        );
        // The plane's side matters: under a downward normal the same points lie above it.
        let flipped = ([0.0, 0.0, -1.0], 0.0);
        assert_eq!(
            floor_noise_margin(&below, flipped, 0.012, 1.5, &mut scratch),
            0.012
        );
    }

    #[test]
    fn the_pipeline_can_run_on_its_own_thread() {
        assert_send::<Pipeline>();
    }
}
