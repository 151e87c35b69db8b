//! The pipeline's configuration: every parameter of the paper's Appendix A (with the paper's
//! value as default, or the middle of its range), and every threshold the loop adds, read from
//! TOML. Unknown keys and out-of-range values are errors naming the key.

use serde::{Deserialize, Serialize};

use crate::stages::corners::CornerParams;
use crate::stages::stereo::MatchParams;
use crate::stages::track::TrackParams;
use crate::{Error, Result};

/// Camera and image parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Usable part of the left image, `[x0, y0, x1, y1]` pixels (Appendix A: ~30, ~30, ~610, ~450).
    pub roi: [u32; 4],
    /// A pair is blurry when its edge width exceeds the median of the recent sharp frames by this
    /// factor (Appendix A's blur threshold, 1.1–1.5).
    pub blur_threshold: f64,
    /// Sharp frames whose median edge width is the blur reference.
    pub blur_window: usize,
    /// Pairs whose right image is further than this from the left one are not matched, seconds.
    pub max_stereo_offset_s: f64,
    /// Undo the rig's motion between the left and the right capture when triangulating (from
    /// the EKF's velocity and the gyro), as unsynchronised webcams need.
    pub compensate_offset: bool,
    /// Pairs whose right camera the compensation places less surely than this (the velocity's
    /// standard deviation times the pair's offset) are not matched, metres; 0: all are. While
    /// the velocity is unknown (the first frames of a flight) a pair far apart in time gives a
    /// cloud distorted by the motion, and its alignment teaches the filter a wrong velocity.
    /// After 10 such pairs in a row one is matched anyway.
    pub max_right_uncertainty: f64,
    /// The angular velocity that the stereo offset is compensated with is the mean of the gyro
    /// samples of this many last seconds (0: the latest sample alone). One sample carries the
    /// gyro's noise and, in flight, the motors' vibration (40-110 Hz), which extrapolated over
    /// a 50 ms offset turns the right camera by degrees that never happened.
    pub gyro_window_s: f64,
    /// Turn the right camera by the gyro's integral between the pair's captures (each IMU
    /// sample is the mean rate over its period, so the sum is the turn, vibration included)
    /// when the gyro's samples over `gyro_window_s` spread more than this (the norm of their
    /// standard deviations, rad/s), and the samples cover the captures
    /// ([`crate::Pipeline::push_gyro_ahead`]). Below it, the mean: on smooth motion the few
    /// samples inside a pair carry their noise, which the mean averages away. 0: the integral
    /// whenever covered.
    pub gyro_integral_spread: f64,
    /// The cameras' rolling-shutter readout, seconds (0: a global shutter). The integral is
    /// taken over the middle row's interval, half the readout after the captures' stamps.
    pub readout_s: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            roi: [30, 30, 610, 450],
            blur_threshold: 1.3,
            blur_window: 15,
            max_stereo_offset_s: 0.06,
            compensate_offset: true,
            max_right_uncertainty: 0.005,
            gyro_window_s: 0.05,
            gyro_integral_spread: 0.2,
            readout_s: 0.03,
        }
    }
}

/// Corner detection (Section 2.3).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CornersConfig {
    /// Strongest corners kept (0: all).
    pub max_corners: usize,
    /// Minimal score as a fraction of the best, (0, 1].
    pub quality: f64,
    /// Minimal distance between corners, pixels.
    pub min_distance: f64,
    /// Gradient window, pixels.
    pub block_size: u32,
}

impl Default for CornersConfig {
    /// [`CornerParams::default`] with a lower quality and a shorter distance: the small,
    /// sparsely textured objects of an inspection flight give few corners, and TCVF keeps only
    /// those seen in every cloud of its history (measured on the simulated laboratory, 15 s:
    /// quality 0.01 and distance 5 gave 437 map points and recall 0.31; 0.001 and 3, 868 and
    /// 0.75; 0.0003 with a history of 2, 2705 and 1.0).
    fn default() -> Self {
        let c = CornerParams::default();
        Self {
            max_corners: c.max_corners,
            quality: 0.0003,
            min_distance: 3.0,
            block_size: c.block_size,
        }
    }
}

/// Template matching along the epipolar line (Section 2.3, Appendix A).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MatchingConfig {
    /// Template side, odd, pixels (Appendix A: 7–15).
    pub template: u32,
    /// Smallest disparity, pixels (Appendix A: ~50).
    pub min_disparity: i32,
    /// Largest disparity, pixels (Appendix A: ~300).
    pub max_disparity: i32,
    /// Largest normalised SSD score (Appendix A: 0.004–0.05; default 0.02, the matcher's own
    /// default being 0.01).
    pub max_score: f64,
    /// Uniqueness margin, percent.
    pub uniqueness: u32,
    /// Left–right consistency check.
    pub lr_check: bool,
    /// Tolerance of the left–right check, pixels.
    pub lr_tolerance: u32,
    /// Nearest depth kept, metres (Appendix A: ~0.3).
    pub min_depth: f64,
    /// Farthest depth kept, metres (Appendix A: ~2).
    pub max_depth: f64,
}

impl Default for MatchingConfig {
    fn default() -> Self {
        let m = MatchParams::default();
        Self {
            template: m.template,
            min_disparity: m.min_disparity,
            max_disparity: m.max_disparity,
            max_score: 0.02,
            uniqueness: m.uniqueness,
            lr_check: m.lr_check,
            lr_tolerance: m.lr_tolerance,
            min_depth: 0.3,
            max_depth: 2.0,
        }
    }
}

/// Map generation (Section 2.5, Appendix A).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapConfig {
    /// Voxel side, metres (Appendix A: 0.005–0.03; the paper's flights: 0.005). The default,
    /// 0.01, is inside Appendix A's range: at 0.005 the simulated laboratory's map held 179
    /// points and gave 2 candidates, at 0.01 it gives 868 and 12 (triangulation noise of a few
    /// millimetres rarely stays in one 5 mm voxel through three clouds).
    pub voxel: f64,
    /// Neighbours of the statistical outlier removal (Appendix A: 10–20).
    pub outlier_mean_k: usize,
    /// Standard-deviation multiplier of the outlier removal (Appendix A: 0.05–0.1), for the
    /// cloud that ICP aligns.
    pub outlier_std_dev: f64,
    /// Standard-deviation multiplier of the outlier removal for the points that enter the map
    /// (TCVF), from the same statistics; not in the paper. Default 1.0: the paper's 0.1 keeps
    /// only points about as dense as the average, and on a masked textured floor that is the
    /// floor's patches, not an object's few corners (a juice box of street1 seed 1 gave 10–26
    /// points a frame and kept 1–4). TCVF itself drops a bad match, which does not repeat.
    pub entry_std_dev: f64,
    /// TCVF history size (Appendix A: 2–4; the paper's experiments: 3). Default 2: with 3 the
    /// sparse object points of the simulated laboratory left a third of the objects below the
    /// cluster size (recall 0.88 against 1.0 at 2, same precision).
    pub history: usize,
    /// The work zone: points farther than this from the first body position (horizontally) or
    /// more than this below or above it are dropped, metres.
    pub work_zone: f64,
}

impl Default for MapConfig {
    fn default() -> Self {
        Self {
            voxel: 0.01,
            outlier_mean_k: 20,
            outlier_std_dev: 0.1,
            entry_std_dev: 1.0,
            history: 2,
            work_zone: 3.0,
        }
    }
}

/// ICP alignment and its rejection (Section 2.6, Appendix A).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IcpConfig {
    /// Convergence: ICP stops once an iteration moves the cloud less than this, metres
    /// (Appendix A's max epsilon; its square is the ICP stage's `epsilon`, PCL's
    /// transformation epsilon).
    pub max_epsilon: f64,
    /// Iterations (Appendix A: 10–50).
    pub max_iterations: usize,
    /// Largest correspondence distance, metres (Appendix A: 0.1–0.2).
    pub max_correspondence: f64,
    /// Reject above this fitness score, m² (Appendix A: 0.05–0.1).
    pub max_fitness: f64,
    /// Reject when the result is farther than this from the EKF's guess, metres (Appendix A:
    /// 0.05–0.15).
    pub max_translation: f64,
    /// Reject when the result turns more than this from the guess, degrees (Appendix A: 10–20).
    pub max_rotation_deg: f64,
    /// Let ICP rotate the cloud too. Off by default: the orientation comes from the IMU
    /// (Section 2.6) and ICP fits the translation only.
    pub free_rotation: bool,
    /// Each iteration drops correspondences farther than this times their median distance
    /// (0: keep all).
    pub median_factor: f64,
    /// Once the floor plane is found (and the floor is not uniform), correspondences on it pull
    /// along its normal only and the others fully ([`crate::stages::icp::IcpMode::TranslationOnPlane`]),
    /// instead of leaving the floor out when 150 points stand above it. On by default: over
    /// the simulated scenarios, seeds 0–3, it took the mean ATE of street2 from 0.104 to 0.033 m
    /// and of the testbed from 0.141 to 0.044 m (recall 0.33 -> 0.53 and 0.04 -> 0.29), the
    /// laboratory's stayed (0.012 -> 0.011 m), street1's lost (ATE 0.025 -> 0.031 m, recall
    /// 0.67 -> 0.54).
    pub floor_constraint: bool,
}

impl Default for IcpConfig {
    fn default() -> Self {
        Self {
            max_epsilon: 0.001,
            max_iterations: 30,
            max_correspondence: 0.1,
            max_fitness: 0.05,
            max_translation: 0.1,
            max_rotation_deg: 15.0,
            free_rotation: false,
            median_factor: 2.0,
            floor_constraint: true,
        }
    }
}

/// The EKF (Section 2.6, Appendix A).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EkfConfig {
    /// Initial accelerometer bias, m/s², body frame (Appendix A: −0.14, 0.051, 6.935; the last
    /// read as hundredths).
    pub accel_bias: [f64; 3],
    /// Gyroscope noise, rad/s (Appendix A: 0.05), used when the gyro is integrated.
    pub gyro_noise: f64,
    /// Accelerometer noise, m/s² per sample.
    pub accel_noise: f64,
    /// Process noise of the acceleration (jerk), m/s³ per √s.
    pub jerk_noise: f64,
    /// Process noise of the bias, m/s² per √s.
    pub bias_noise: f64,
    /// Standard deviation of an ICP position, metres.
    pub icp_noise: f64,
    /// The correspondences' RMS distance (the square root of ICP's fitness), metres, up to
    /// which an accepted ICP position has [`EkfConfig::icp_noise`]; beyond it the noise grows
    /// in proportion, so that a loose fit (few points, sliding along a surface) corrects the
    /// filter less. 0 keeps `icp_noise` for every fit.
    pub icp_fit_rms: f64,
}

impl EkfConfig {
    /// The standard deviation of an accepted ICP position of this fitness (map units²):
    /// `icp_noise · max(1, √fitness / icp_fit_rms)`.
    pub fn icp_sigma(&self, fitness: f64) -> f64 {
        if self.icp_fit_rms > 0.0 && fitness.is_finite() {
            self.icp_noise * (fitness.max(0.0).sqrt() / self.icp_fit_rms).max(1.0)
        } else {
            self.icp_noise
        }
    }
}

impl Default for EkfConfig {
    fn default() -> Self {
        Self {
            accel_bias: [-0.14, 0.051, 0.069],
            gyro_noise: 0.05,
            accel_noise: 0.05,
            jerk_noise: 5.0,
            bias_noise: 0.01,
            icp_noise: 0.01,
            icp_fit_rms: 0.015,
        }
    }
}

/// Floor detection and learning (Section 2.4, Fig. 4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FloorConfig {
    /// RANSAC inlier distance, metres.
    pub threshold: f64,
    /// RANSAC iterations at most.
    pub iterations: usize,
    /// RANSAC stops early once it has, with this probability, sampled three floor points
    /// (PCL's adaptive rule; 1: always `iterations`), in (0, 1].
    pub probability: f64,
    /// The floor's normal is within this of gravity, degrees.
    pub gravity_tolerance_deg: f64,
    /// The floor is textured (cases 2 and 3) when at least this fraction of the map lies on it;
    /// below, it is uniform (case 1).
    pub textured_fraction: f64,
    /// The floor is decided on once the map holds this many points.
    pub min_map_points: usize,
    /// A plane with more than this fraction of the map below it is not the floor (the points
    /// on floor planes found before do not count: [`crate::pipeline::floor::FloorPlanes`]).
    pub max_below_fraction: f64,
    /// Gaussian components of the appearance model.
    pub components: usize,
    /// A floor model (which keeps 95 % of the floor's pixels) that rejects less than this
    /// fraction of the object pixels, once 50 or more are seen, is refused: the floor is then
    /// unlearnable. (The model is otherwise kept when a later frame's floor confirms it.)
    pub min_object_rejection: f64,
    /// While a floor model waits for its validation it masks, and what it masks is checked:
    /// each frame of the validation, the corners inside its mask are matched and triangulated,
    /// and the model is refused when more than this fraction of those points stand on
    /// something, above the floor where hidden points come back frame after frame (bad matches
    /// do not): it hides objects ([`crate::pipeline::FloorReport::hidden_above`]; 1: never).
    /// 0.01: over the learnable gravel of the simulated streets (seeds 0–7) the fraction was
    /// 0–0.0037; a patchwork model that took the objects for floor (testbed, seed 7) hid
    /// 0.030–0.038.
    pub max_hidden_above: f64,
    /// A floor model is kept when, over its 2 s of validation, the median share of the later
    /// floor's pixels it takes for floor is at least this
    /// ([`crate::pipeline::FloorReport::validation`]; 0: always); a patchwork shows patches
    /// the model never saw. 0.8: measured on the simulated scenarios (seeds 0–7), gravel
    /// (street1, street2) 0.844–0.963 and the testbed's patchwork 0.537–0.768 (a patchwork
    /// model that takes the objects for floor, 0.925, is refused by `max_hidden_above`); 0.85
    /// refused street2's gravel of seed 5 (0.844), and with no threshold the testbed's
    /// patchworks of seeds 1 and 3 lost precision (0.71 → 0.55, 0.81 → 0.64).
    pub min_validation: f64,
}

impl Default for FloorConfig {
    fn default() -> Self {
        Self {
            threshold: 0.01,
            iterations: 500,
            probability: crate::stages::plane::PCL_PROBABILITY,
            gravity_tolerance_deg: 10.0,
            textured_fraction: 0.4,
            min_map_points: 200,
            max_below_fraction: 0.05,
            components: 3,
            min_object_rejection: 0.5,
            max_hidden_above: 0.01,
            min_validation: 0.8,
        }
    }
}

/// Candidate objects (Sections 2.7 and 2.9).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CandidatesConfig {
    /// Euclidean cluster tolerance, metres (Appendix A's cluster affiliation distance: 0.035).
    pub tolerance: f64,
    /// Smallest cluster, points. 7 (the paper gives none): on the simulated street1 (seed 0)
    /// a dark juice box seen from above gives 7–9 map points; 10 lost it, 5–8 added no false
    /// candidate on the laboratory and streets, one on the testbed.
    pub min_points: usize,
    /// Largest cluster, points.
    pub max_points: usize,
    /// Points closer than this above the floor plane belong to the floor, metres.
    pub floor_margin: f64,
    /// In flight, the floor's own thickness widens the margin: points closer above the floor
    /// than this many times the 0.9 quantile of how far the map's points lie below it (within
    /// 5 cm; a floor has nothing below it but its own depth errors) belong to the floor too
    /// (0: never). "In flight" is the gyro's spread above `camera.gyro_integral_spread` in
    /// most frames so far: the vibration between the unsynchronised captures thickens the
    /// floor there, and leaked floor joins objects into slabs. Hand-held, the points below a
    /// floor are a few bad matches of a plain floor, and a wider margin only removes the short
    /// objects. 1.5, measured on the simulated scenarios (seeds 0–7; see the README).
    pub floor_noise_margin: f64,
    /// A cluster keeps a candidate's id when its centroid is within this of it, metres.
    pub track_radius: f64,
    /// Merge clusters standing on one footprint (see
    /// [`crate::pipeline::candidates::merge_footprints`]).
    pub merge_footprints: bool,
    /// How far apart two footprints may be and still merge, metres.
    pub footprint_margin: f64,
    /// What the grasp data (eqs. 5–7) are computed on.
    pub shape: Shape,
    /// A prism's footprint is drawn by the points at least this fraction of its height above
    /// the floor (0: all of them). 0.5: on the simulated recordings (four scenarios, seeds
    /// 0–3) the low points around a base are mostly the floor's beside it, and a few stretch
    /// the hull; from half the height the laboratory's centroid errors fell from 0.019–0.035 m
    /// to 0.010–0.032 m, the others' did not move by more than 0.002 m (see the README).
    pub footprint_from: f64,
    /// A prism's top is this quantile of its points' heights above the floor (1: the highest
    /// point). 0.9: the highest point is the noisiest, and on the textured floors it stood
    /// 13–17 mm above the true top on average, raising centroids by 7–9 mm. Over the four
    /// scenarios with seeds 0–3 the mean centroid error went from 0.0248 to 0.0228 m and the
    /// axis error from 0.175 to 0.152 rad (0.95: 0.0235 m and 0.154 rad; see the README).
    pub top_quantile: f64,
}

/// What a candidate's grasp data are computed on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Shape {
    /// The solid the points bound on the floor: their footprint's convex hull raised to the
    /// highest point ([`crate::pipeline::candidates::prism_data`]). Measured on the simulated
    /// laboratory: centroid and axis errors well below the points' (see the README).
    #[default]
    Prism,
    /// The cluster's points, as the paper's eqs. (5)–(7) literally read.
    Points,
}

impl Default for CandidatesConfig {
    fn default() -> Self {
        Self {
            tolerance: 0.035,
            min_points: 7,
            max_points: 5000,
            floor_margin: 0.012,
            floor_noise_margin: 1.5,
            track_radius: 0.05,
            merge_footprints: true,
            footprint_margin: 0.02,
            shape: Shape::Prism,
            footprint_from: 0.5,
            top_quantile: 0.9,
        }
    }
}

/// Frame-to-frame tracking of the stereo points, which moves the EKF's guess before ICP
/// ([`crate::stages::track`]; not in the paper: its ICP alone lets the position slide along a
/// textured floor).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackingConfig {
    /// Track (off: ICP starts from the EKF's prediction, as in the paper).
    pub enabled: bool,
    /// A point pairs with previous points this close to where the guess puts it, metres.
    pub radius: f64,
    /// Largest patch cost, zero-mean SSD over `81 · 255²`.
    pub max_cost: f64,
    /// A pair's cost must be below this fraction of the next candidate's, 0..=1.
    pub max_ratio: f64,
    /// Fewest agreeing pairs for a result.
    pub min_pairs: usize,
    /// Pairs whose offset is this close to the median offset agree, metres.
    pub inlier: f64,
    /// Fewest agreeing pairs as a fraction of all pairs, 0..=1.
    pub min_agreement: f64,
}

impl Default for TrackingConfig {
    fn default() -> Self {
        let d = TrackParams::default();
        Self {
            enabled: true,
            radius: d.radius,
            max_cost: d.max_cost,
            max_ratio: d.max_ratio,
            min_pairs: d.min_pairs,
            inlier: d.inlier,
            min_agreement: d.min_agreement,
        }
    }
}

/// The narrowest height cue `recognition.height_spread` takes (a 1 % spread of the log height;
/// 0 turns the cue off).
pub const MIN_HEIGHT_SPREAD: f64 = 0.01;

/// Recognition of the candidates (Section 2.8), when a recogniser is set
/// ([`crate::pipeline::Pipeline::set_recogniser`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RecognitionConfig {
    /// Candidates described in one frame at most (0: every candidate wholly in view). Each
    /// frame takes those with the fewest views so far (ties: the lower id), so that all of them
    /// gather views in turn and a new one is described at once. Describing a patch (its
    /// corners, SIFT, histogram and both SVMs) costs a few milliseconds, and the views of a
    /// still object at 20 frames/s repeat each other: 2 took the loop with recognition on
    /// street1 from 17–20 to 38 frames/s (recognition 38–45 → 9 ms a frame) and changed one
    /// label or two in 8 of the 32 simulated runs (seeds 0–7), Table 2's cells by −0.037 to
    /// +0.025, none across the paper's value; 8 (the default before) changed no label against
    /// no budget on seeds 0–3, 1 lowered the testbed's categories on seeds 4–7 below the
    /// paper's (see the README).
    pub max_per_frame: usize,
    /// A candidate is rejected as "not an object" when the mean probability of that class
    /// over its views (the objects classifier's, or the categories' without one) exceeds
    /// this; otherwise its label and category are the most probable of the other classes.
    /// 0.8: rejected when "not an object" is four times as probable as all the objects
    /// together. Over the simulated scenarios (seeds 0–7) the candidates rejected at 0.5 were
    /// 27 true objects and 5 others (the leaked floor and noise clusters mostly score below
    /// 0.5); at 0.8 Table 2's F-scores rose in 8 of the 16 cells (seeds 0–3 and 4–7), fell
    /// in 3, street1's, by up to 0.02, and stayed in 5 (see the README). 0 keeps the first
    /// rule: rejected only when "not an object" is the single most probable class, and each
    /// classifier's label its most probable class of all, which let the mass spread over
    /// look-alike objects (four cans) reject an object; 1 never rejects.
    pub reject_probability: f64,
    /// The height cue: a kept candidate's label and category are the classes of the highest
    /// mean probability times the likelihood of its height (its top above the support plane)
    /// given the class's heights in the model
    /// ([`crate::stages::recognition::height_log_likelihood`], compared in the log).
    /// This is the log-normal spread of that likelihood (0: no cue, the images alone; the
    /// rejection never uses it). 0.28 and `height_noise` 0.025 m are the spread and noise
    /// floor of the heights the loop measured of true objects on simulator seeds 0–3 (RMS
    /// log error 0.28 about `√(height² + 0.025²)`); seeds 4–7 then gave 0.25.
    pub height_spread: f64,
    /// The height the map measures of a flat object, metres (see `height_spread`).
    pub height_noise: f64,
    /// A kept candidate's label is the most probable object of its category (decided first,
    /// by the categories classifier), so that the two never disagree; with an objects
    /// classifier alone, the category is its label's. Needs a model that knows each object's
    /// category (trained since this key; an older model labels as before), and a
    /// `reject_probability` above 0 (0 keeps the first rule, each classifier alone). The categories
    /// classifier is right more often than the objects classifier is about the category: on
    /// the simulated scenarios (seeds 0–7, Table 2's matching) it raised the objects' F in
    /// three of the eight cells by 0.02–0.06, lowered it in one by 0.02 and left the
    /// categories as they were (see the README). `false`: each classifier alone.
    pub label_within_category: bool,
}

impl Default for RecognitionConfig {
    fn default() -> Self {
        Self {
            max_per_frame: 2,
            reject_probability: 0.8,
            height_spread: 0.28,
            height_noise: 0.025,
            label_within_category: true,
        }
    }
}

/// What `aerograsp run` writes besides the results.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OutputConfig {
    /// An overlay image every this many frames (0: none).
    pub overlay_every: usize,
}

impl Default for OutputConfig {
    fn default() -> Self {
        Self { overlay_every: 10 }
    }
}

/// The whole configuration.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// Camera and image parameters.
    pub camera: CameraConfig,
    /// Corner detection.
    pub corners: CornersConfig,
    /// Template matching.
    pub matching: MatchingConfig,
    /// Map generation.
    pub map: MapConfig,
    /// ICP alignment.
    pub icp: IcpConfig,
    /// Tracking before ICP.
    pub tracking: TrackingConfig,
    /// The EKF.
    pub ekf: EkfConfig,
    /// Floor detection and learning.
    pub floor: FloorConfig,
    /// Candidate objects.
    pub candidates: CandidatesConfig,
    /// Recognition of the candidates.
    pub recognition: RecognitionConfig,
    /// Outputs of `aerograsp run`.
    pub output: OutputConfig,
}

/// The default configuration as TOML, with a comment per key: what `aerograsp config --default`
/// prints. `Config::from_toml(DEFAULT_TOML)` is `Config::default()` (tested).
pub const DEFAULT_TOML: &str = r#"# aerograsp pipeline configuration. Every key is optional; the values below are the defaults
# (the paper's Appendix A values, or the middle of its ranges).

[camera]
roi = [30, 30, 610, 450]       # usable part of the left image: x0, y0, x1, y1, pixels (Appendix A)
blur_threshold = 1.3           # blurry when the edge width exceeds the recent median by this (Appendix A: 1.1-1.5)
blur_window = 15               # sharp frames whose median edge width is the blur reference
max_stereo_offset_s = 0.06     # pairs further apart than this are not matched, seconds
compensate_offset = true       # undo the rig's motion between the left and right captures
max_right_uncertainty = 0.005  # skip pairs whose compensated right camera is less sure than this, metres (0: none)
gyro_window_s = 0.05           # compensate the offset with the mean gyro of this many last seconds (0: the latest sample)
gyro_integral_spread = 0.2     # above this gyro spread (rad/s) turn the right camera by the gyro's integral between the captures
readout_s = 0.03               # the cameras' rolling-shutter readout, seconds (0: global shutter)

[corners]
max_corners = 2000             # strongest corners kept (0: all)
quality = 0.0003               # minimal score as a fraction of the best
min_distance = 3.0             # minimal distance between corners, pixels
block_size = 5                 # gradient window, pixels

[matching]
template = 11                  # template side, pixels (Appendix A: 7-15)
min_disparity = 50             # pixels (Appendix A: ~50)
max_disparity = 300            # pixels (Appendix A: ~300)
max_score = 0.02               # largest normalised SSD score (Appendix A: 0.004-0.05)
uniqueness = 10                # uniqueness margin, percent
lr_check = true                # left-right consistency check
lr_tolerance = 1               # pixels
min_depth = 0.3                # metres (Appendix A: ~0.3)
max_depth = 2.0                # metres (Appendix A: ~2)

[map]
voxel = 0.01                   # voxel side, metres (Appendix A: 0.005-0.03; the paper's flights: 0.005)
outlier_mean_k = 20            # outlier removal neighbours (Appendix A: 10-20)
outlier_std_dev = 0.1          # outlier removal std-dev multiplier (Appendix A: 0.05-0.1), for ICP
entry_std_dev = 1.0            # the same multiplier for the points that enter the map
history = 2                    # TCVF history size (Appendix A: 2-4)
work_zone = 3.0                # half-extent of the mapped zone around the start, metres

[icp]
max_epsilon = 0.001            # convergence: an iteration moving less than this, metres (Appendix A)
max_iterations = 30            # (Appendix A: 10-50)
max_correspondence = 0.1       # metres (Appendix A: 0.1-0.2)
max_fitness = 0.05             # reject above this fitness, m^2 (Appendix A: 0.05-0.1)
max_translation = 0.1          # reject farther than this from the guess, metres (Appendix A: 0.05-0.15)
max_rotation_deg = 15.0        # reject turning more than this from the guess (Appendix A: 10-20)
free_rotation = false          # let ICP rotate too (off: the IMU gives the orientation)
median_factor = 2.0            # drop correspondences beyond this times the median distance (0: none)
floor_constraint = true        # over a found floor: floor correspondences along its normal only

[tracking]
enabled = true                 # pair points with the previous frame's by their patches to guess for ICP
radius = 0.05                  # pair with previous points this close to where the guess puts them, metres
max_cost = 0.02                # largest patch cost (zero-mean SSD over 81 * 255^2)
max_ratio = 0.8                # a pair's cost must be below this fraction of the next candidate's
min_pairs = 12                 # fewest agreeing pairs for a result
inlier = 0.01                  # pairs this close to the median offset agree, metres
min_agreement = 0.5            # fewest agreeing pairs, as a fraction of all pairs

[ekf]
accel_bias = [-0.14, 0.051, 0.069]  # initial accelerometer bias, m/s^2 (Appendix A)
gyro_noise = 0.05              # rad/s (Appendix A)
accel_noise = 0.05             # m/s^2 per sample
jerk_noise = 5.0               # process noise of the acceleration, m/s^3 per sqrt(s)
bias_noise = 0.01              # process noise of the bias, m/s^2 per sqrt(s)
icp_noise = 0.01               # standard deviation of an ICP position, metres
icp_fit_rms = 0.015            # beyond this RMS correspondence distance (m) the ICP noise grows with it; 0: never

[floor]
threshold = 0.01               # RANSAC inlier distance, metres
iterations = 500               # RANSAC iterations at most
probability = 0.99             # RANSAC stops once it drew 3 floor points with this probability (1: never early)
gravity_tolerance_deg = 10.0   # the floor's normal is within this of gravity
textured_fraction = 0.4        # below this fraction of the map on the floor, the floor is uniform
min_map_points = 200           # the floor is decided on once the map holds this many points
max_below_fraction = 0.05      # a plane with more of the map below it (off earlier floors) is not the floor
components = 3                 # Gaussian components of the floor appearance model
min_object_rejection = 0.5     # a floor model rejecting less of 50+ object pixels is refused
max_hidden_above = 0.01        # a floor model whose mask hides more of its points on objects is refused (1: never)
min_validation = 0.8           # a floor model taking less of the later floor for floor is refused (0: never)

[candidates]
tolerance = 0.035              # cluster tolerance, metres (Appendix A: 0.035)
min_points = 7                 # smallest cluster, points
max_points = 5000              # largest cluster, points
floor_margin = 0.012           # points this close above the floor plane are floor, metres
floor_noise_margin = 1.5       # in flight, also within this many times the floor's depth below it (0: off)
track_radius = 0.05            # a cluster keeps an id within this of its centroid, metres
merge_footprints = true        # merge clusters standing on one footprint (a can's rim and base)
footprint_margin = 0.02        # footprints this close still merge, metres
shape = "prism"                # grasp data of "prism" (the solid on the floor) or "points"
footprint_from = 0.5           # a prism's footprint from the points above this fraction of its height
top_quantile = 0.9             # a prism's top: this quantile of its points' heights (1: the highest)

[recognition]
max_per_frame = 2              # candidates described per frame at most, fewest views first (0: all)
reject_probability = 0.8       # rejected when the mean probability of "not an object" exceeds this (0: when it is the most probable class)
height_spread = 0.28           # the height cue's log-normal spread, 0.01..=10 (0: labels from the images alone)
height_noise = 0.025           # the height the map measures of a flat object, metres
label_within_category = true   # a kept candidate's label is the most probable object of its category

[output]
overlay_every = 10             # an overlay image every this many frames (0: none)
"#;

fn check(key: &'static str, ok: bool, what: &str) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(Error::param(key, what.to_string()))
    }
}

fn finite_pos(key: &'static str, v: f64) -> Result<()> {
    check(
        key,
        v.is_finite() && v > 0.0,
        &format!("{v} is not a finite number > 0"),
    )
}

impl Config {
    /// Parses TOML text; `source` names it in errors.
    pub fn from_toml(text: &str) -> Result<Config> {
        let c: Config =
            toml::from_str(text).map_err(|e| Error::param("config", one_line(&e.to_string())))?;
        c.validate()?;
        Ok(c)
    }

    /// Checks every value's range; the error names the key (`section.key`).
    pub fn validate(&self) -> Result<()> {
        let c = &self.camera;
        check(
            "camera.roi",
            c.roi[0] < c.roi[2] && c.roi[1] < c.roi[3],
            &format!("{:?} is empty (x0 < x1 and y0 < y1 needed)", c.roi),
        )?;
        check(
            "camera.blur_threshold",
            c.blur_threshold.is_finite() && c.blur_threshold >= 1.0,
            &format!("{} is not >= 1", c.blur_threshold),
        )?;
        check(
            "camera.blur_window",
            c.blur_window >= 1,
            "must be at least 1",
        )?;
        finite_pos("camera.max_stereo_offset_s", c.max_stereo_offset_s)?;
        check(
            "camera.max_right_uncertainty",
            c.max_right_uncertainty.is_finite() && c.max_right_uncertainty >= 0.0,
            &format!("{} is not >= 0", c.max_right_uncertainty),
        )?;
        check(
            "camera.gyro_window_s",
            (0.0..=1.0).contains(&c.gyro_window_s),
            &format!("{} is not in 0..=1", c.gyro_window_s),
        )?;
        check(
            "camera.gyro_integral_spread",
            c.gyro_integral_spread.is_finite() && c.gyro_integral_spread >= 0.0,
            &format!("{} is not a finite value >= 0", c.gyro_integral_spread),
        )?;
        check(
            "camera.readout_s",
            (0.0..=1.0).contains(&c.readout_s),
            &format!("{} is not in 0..=1", c.readout_s),
        )?;
        let k = &self.corners;
        check(
            "corners.quality",
            k.quality > 0.0 && k.quality <= 1.0,
            &format!("{} is not in (0, 1]", k.quality),
        )?;
        let max_min_distance = crate::stages::corners::MAX_MIN_DISTANCE;
        check(
            "corners.min_distance",
            (0.0..=max_min_distance).contains(&k.min_distance),
            &format!(
                "{} is outside 0..={max_min_distance:?} pixels",
                k.min_distance
            ),
        )?;
        check(
            "corners.block_size",
            (1..=31).contains(&k.block_size),
            &format!("{} is not in 1..=31", k.block_size),
        )?;
        let m = &self.matching;
        check(
            "matching.template",
            m.template % 2 == 1 && m.template <= 15,
            &format!("{} is not an odd size in 1..=15", m.template),
        )?;
        check(
            "matching.max_disparity",
            m.max_disparity >= m.min_disparity && m.max_disparity - m.min_disparity < 1024,
            &format!(
                "{}..={} is not a range of 1..=1024 disparities",
                m.min_disparity, m.max_disparity
            ),
        )?;
        check(
            "matching.max_score",
            m.max_score.is_finite() && m.max_score >= 0.0,
            &format!("{} is not >= 0", m.max_score),
        )?;
        check(
            "matching.uniqueness",
            m.uniqueness <= 100,
            "is not in 0..=100",
        )?;
        check(
            "matching.max_depth",
            m.min_depth >= 0.0 && m.max_depth > m.min_depth,
            &format!("[{}, {}] is empty", m.min_depth, m.max_depth),
        )?;
        let p = &self.map;
        finite_pos("map.voxel", p.voxel)?;
        check(
            "map.outlier_mean_k",
            p.outlier_mean_k >= 1,
            "must be at least 1",
        )?;
        finite_pos("map.outlier_std_dev", p.outlier_std_dev)?;
        finite_pos("map.entry_std_dev", p.entry_std_dev)?;
        check(
            "map.history",
            (1..=32).contains(&p.history),
            &format!("{} is not in 1..=32", p.history),
        )?;
        finite_pos("map.work_zone", p.work_zone)?;
        // The map spans the work zone, and a voxel key holds 1023 voxels along z (the
        // fewest of the three axes): a finer voxel could not key the map.
        let across = 2.0 * p.work_zone / p.voxel;
        let keyed = f64::from(crate::fallback::voxelize::KEY_LIMITS[2]) - 1.0;
        check(
            "map.voxel",
            across <= keyed,
            &format!(
                "{} m is too fine for the work zone of ±{} m: {across:.0} voxels across, at most {keyed} (map.voxel >= {:.4} m)",
                p.voxel,
                p.work_zone,
                2.0 * p.work_zone / keyed
            ),
        )?;
        let i = &self.icp;
        finite_pos("icp.max_epsilon", i.max_epsilon)?;
        check(
            "icp.max_iterations",
            i.max_iterations >= 1,
            "must be at least 1",
        )?;
        check(
            "icp.max_correspondence",
            crate::stages::icp::check_max_correspondence(i.max_correspondence).is_ok(),
            &format!(
                "{} is outside {} metres",
                i.max_correspondence,
                crate::fallback::icp_nn::MAX_DIST_RANGE_TEXT
            ),
        )?;
        // The map lies within the work zone: ICP refuses a map that reaches more than 2^20
        // correspondence distances from the origin (f32 coordinates too coarse there).
        let reach = crate::stages::icp::MAX_REACH_RATIO * i.max_correspondence;
        check(
            "icp.max_correspondence",
            p.work_zone <= reach,
            &format!(
                "{} m is too small for the work zone of ±{} m: f32 coordinates there cannot \
                 resolve it (icp.max_correspondence >= {:e} m, 2^-20 of the zone)",
                i.max_correspondence,
                p.work_zone,
                p.work_zone / crate::stages::icp::MAX_REACH_RATIO
            ),
        )?;
        finite_pos("icp.max_fitness", i.max_fitness)?;
        finite_pos("icp.max_translation", i.max_translation)?;
        finite_pos("icp.max_rotation_deg", i.max_rotation_deg)?;
        check(
            "icp.median_factor",
            i.median_factor.is_finite() && i.median_factor >= 0.0,
            &format!("{} is not >= 0", i.median_factor),
        )?;
        let e = &self.ekf;
        check(
            "ekf.accel_bias",
            e.accel_bias.iter().all(|v| v.is_finite()),
            "has a non-finite value",
        )?;
        for (key, v) in [
            ("ekf.gyro_noise", e.gyro_noise),
            ("ekf.accel_noise", e.accel_noise),
            ("ekf.jerk_noise", e.jerk_noise),
            ("ekf.bias_noise", e.bias_noise),
            ("ekf.icp_noise", e.icp_noise),
        ] {
            finite_pos(key, v)?;
        }
        check(
            "ekf.icp_fit_rms",
            e.icp_fit_rms.is_finite() && e.icp_fit_rms >= 0.0,
            &format!("{} is not finite and >= 0", e.icp_fit_rms),
        )?;
        let f = &self.floor;
        finite_pos("floor.threshold", f.threshold)?;
        check(
            "floor.iterations",
            (1..=crate::stages::plane::MAX_ITERATIONS).contains(&f.iterations),
            &format!(
                "{} is outside 1..={}",
                f.iterations,
                crate::stages::plane::MAX_ITERATIONS
            ),
        )?;
        check(
            "floor.probability",
            f.probability > 0.0 && f.probability <= 1.0,
            &format!("{} is not in (0, 1]", f.probability),
        )?;
        check(
            "floor.gravity_tolerance_deg",
            f.gravity_tolerance_deg > 0.0 && f.gravity_tolerance_deg < 90.0,
            &format!("{} is not in (0, 90)", f.gravity_tolerance_deg),
        )?;
        check(
            "floor.textured_fraction",
            f.textured_fraction > 0.0 && f.textured_fraction < 1.0,
            &format!("{} is not in (0, 1)", f.textured_fraction),
        )?;
        check(
            "floor.max_below_fraction",
            (0.0..1.0).contains(&f.max_below_fraction),
            &format!("{} is not in [0, 1)", f.max_below_fraction),
        )?;
        check(
            "floor.components",
            (1..=8).contains(&f.components),
            &format!("{} is not in 1..=8", f.components),
        )?;
        check(
            "floor.min_object_rejection",
            f.min_object_rejection > 0.0 && f.min_object_rejection <= 1.0,
            &format!("{} is not in (0, 1]", f.min_object_rejection),
        )?;
        check(
            "floor.max_hidden_above",
            (0.0..=1.0).contains(&f.max_hidden_above),
            &format!("{} is not in 0..=1", f.max_hidden_above),
        )?;
        check(
            "floor.min_validation",
            (0.0..=1.0).contains(&f.min_validation),
            &format!("{} is not in 0..=1", f.min_validation),
        )?;
        let d = &self.candidates;
        let t = &self.tracking;
        finite_pos("tracking.radius", t.radius)?;
        finite_pos("tracking.inlier", t.inlier)?;
        check(
            "tracking.max_cost",
            t.max_cost.is_finite() && t.max_cost >= 0.0,
            &format!("{} is not >= 0", t.max_cost),
        )?;
        check(
            "tracking.max_ratio",
            (0.0..=1.0).contains(&t.max_ratio),
            &format!("{} is not in 0..=1", t.max_ratio),
        )?;
        check("tracking.min_pairs", t.min_pairs >= 1, "must be at least 1")?;
        check(
            "tracking.min_agreement",
            (0.0..=1.0).contains(&t.min_agreement),
            &format!("{} is not in 0..=1", t.min_agreement),
        )?;
        finite_pos("candidates.tolerance", d.tolerance)?;
        check(
            "candidates.max_points",
            d.min_points >= 1 && d.max_points >= d.min_points,
            &format!("{}..={} is empty", d.min_points, d.max_points),
        )?;
        check(
            "candidates.floor_margin",
            d.floor_margin.is_finite() && d.floor_margin >= 0.0,
            &format!("{} is not >= 0", d.floor_margin),
        )?;
        check(
            "candidates.floor_noise_margin",
            (0.0..=10.0).contains(&d.floor_noise_margin),
            &format!("{} is not in 0..=10", d.floor_noise_margin),
        )?;
        finite_pos("candidates.track_radius", d.track_radius)?;
        check(
            "candidates.footprint_margin",
            d.footprint_margin.is_finite() && d.footprint_margin >= 0.0,
            &format!("{} is not >= 0", d.footprint_margin),
        )?;
        check(
            "candidates.footprint_from",
            (0.0..=1.0).contains(&d.footprint_from),
            &format!("{} is not in 0..=1", d.footprint_from),
        )?;
        check(
            "candidates.top_quantile",
            (0.0..=1.0).contains(&d.top_quantile),
            &format!("{} is not in 0..=1", d.top_quantile),
        )?;
        let r = &self.recognition;
        check(
            "recognition.reject_probability",
            (0.0..=1.0).contains(&r.reject_probability),
            &format!("{:?} is not in 0..=1", r.reject_probability),
        )?;
        check(
            "recognition.height_spread",
            r.height_spread == 0.0 || (MIN_HEIGHT_SPREAD..=10.0).contains(&r.height_spread),
            &format!(
                "{:?} is neither 0 (no height cue) nor in {MIN_HEIGHT_SPREAD}..=10",
                r.height_spread
            ),
        )?;
        check(
            "recognition.height_noise",
            (0.0..=1.0).contains(&r.height_noise),
            &format!("{:?} is not in 0..=1", r.height_noise),
        )?;
        Ok(())
    }

    /// The tracking's parameters.
    pub fn track_params(&self) -> TrackParams {
        let t = &self.tracking;
        TrackParams {
            radius: t.radius,
            max_cost: t.max_cost,
            max_ratio: t.max_ratio,
            min_pairs: t.min_pairs,
            inlier: t.inlier,
            min_agreement: t.min_agreement,
        }
    }

    /// The corner detector's parameters.
    pub fn corner_params(&self) -> CornerParams {
        let k = &self.corners;
        let r = self.camera.roi;
        CornerParams {
            max_corners: k.max_corners,
            quality: k.quality,
            min_distance: k.min_distance,
            block_size: k.block_size,
            roi: Some(crate::stages::corners::Roi {
                x: r[0],
                y: r[1],
                width: r[2] - r[0],
                height: r[3] - r[1],
            }),
        }
    }

    /// The matcher's parameters.
    pub fn match_params(&self) -> MatchParams {
        let m = &self.matching;
        MatchParams {
            template: m.template,
            min_disparity: m.min_disparity,
            max_disparity: m.max_disparity,
            max_score: m.max_score,
            uniqueness: m.uniqueness,
            lr_check: m.lr_check,
            lr_tolerance: m.lr_tolerance,
            min_depth: m.min_depth,
            max_depth: m.max_depth,
        }
    }
}

fn one_line(s: &str) -> String {
    s.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_file_is_the_default_config() {
        assert_eq!(Config::from_toml(DEFAULT_TOML).unwrap(), Config::default());
        assert_eq!(Config::from_toml("").unwrap(), Config::default());
        Config::default().validate().unwrap();
    }

    #[test]
    fn unknown_keys_and_bad_values_name_the_key() {
        let err = Config::from_toml("[map]\nvoxl = 0.01\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("voxl"), "{err}");
        let err = Config::from_toml("[map]\nvoxel = -1.0\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("map.voxel"), "{err}");
        // Too fine for the work zone's voxel keys: refused when read, not at the first frame
        // (a review found `config --check` passing 1e-300, then `run` failing on an image).
        for (voxel, zone) in [(1e-300, 3.0), (0.005, 3.0), (0.01, 6.0)] {
            let err = Config::from_toml(&format!("[map]\nvoxel = {voxel}\nwork_zone = {zone}\n"))
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("map.voxel") && err.contains("too fine"),
                "{err}"
            );
        }
        Config::from_toml("[map]\nvoxel = 0.006\nwork_zone = 3.0\n").unwrap();
        let err = Config::from_toml("[matching]\ntemplate = 8\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("matching.template"), "{err}");
        let err = Config::from_toml("[nope]\n").unwrap_err().to_string();
        assert!(err.contains("nope"), "{err}");
        let err = Config::from_toml("[icp]\nmax_iterations = \"many\"\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("max_iterations"), "{err}");
        // The floor's RANSAC takes what the plane stage takes (a larger count would make every
        // floor search fail, and the pipeline would go on without a floor).
        for n in [0, crate::stages::plane::MAX_ITERATIONS + 1] {
            let err = Config::from_toml(&format!("[floor]\niterations = {n}\n"))
                .unwrap_err()
                .to_string();
            assert!(
                err.contains("floor.iterations") && err.contains(&n.to_string()),
                "{err}"
            );
        }
        let max = crate::stages::plane::MAX_ITERATIONS;
        Config::from_toml(&format!("[floor]\niterations = {max}\n")).unwrap();
        for (key, bad) in [
            ("radius", "0.0"),
            ("inlier", "-1.0"),
            ("max_cost", "-0.5"),
            ("max_ratio", "1.2"),
            ("min_pairs", "0"),
            ("min_agreement", "1.5"),
        ] {
            let err = Config::from_toml(&format!("[tracking]\n{key} = {bad}\n"))
                .unwrap_err()
                .to_string();
            assert!(err.contains(&format!("tracking.{key}")), "{err}");
        }
        // `section.key`: the bad values are errors naming it, the good ones are accepted.
        let range = |section: &str, key: &str, bad: &[&str], good: &[&str]| {
            for v in bad {
                let err = Config::from_toml(&format!("[{section}]\n{key} = {v}\n"))
                    .unwrap_err()
                    .to_string();
                assert!(err.contains(&format!("{section}.{key}")), "{v}: {err}");
            }
            for v in good {
                Config::from_toml(&format!("[{section}]\n{key} = {v}\n")).unwrap();
            }
        };
        range(
            "floor",
            "max_hidden_above",
            &["-0.01", "1.01", "nan"],
            &["0.0", "1.0"],
        );
        range(
            "floor",
            "min_validation",
            &["-0.01", "1.01", "nan"],
            &["0.0", "1.0"],
        );
        range(
            "candidates",
            "floor_noise_margin",
            &["-0.1", "10.5", "nan"],
            &["0.0", "10.0"],
        );
        // Fractions of the height: 0 and 1 are the ends.
        for key in ["footprint_from", "top_quantile"] {
            range("candidates", key, &["-0.1", "1.01", "nan"], &["0.0", "1.0"]);
        }
        range(
            "recognition",
            "reject_probability",
            &["-0.1", "1.01", "nan", "inf"],
            &["0.0", "0.5", "1.0"],
        );
        range(
            "recognition",
            "height_spread",
            &["-0.1", "10.5", "nan", "inf", "0.0099", "1e-300", "-0.0001"],
            &["0.0", "-0.0", "0.01", "0.28", "10.0"],
        );
        range(
            "recognition",
            "height_noise",
            &["-0.001", "1.5", "nan", "inf"],
            &["0.0", "0.025", "1.0"],
        );
        // A tiny or a huge value is named briefly, not in hundreds of digits.
        for (key, v) in [
            ("height_spread", "-1e-300"),
            ("reject_probability", "1e308"),
        ] {
            let e = Config::from_toml(&format!("[recognition]\n{key} = {v}\n"))
                .unwrap_err()
                .to_string();
            assert!(e.len() < 120 && e.contains(v), "{e}");
        }
        range(
            "map",
            "entry_std_dev",
            &["0.0", "-1.0", "nan", "inf"],
            &["1e-9", "100.0"],
        );
        let c = Config::from_toml("[map]\nentry_std_dev = 0.1\n").unwrap();
        assert_eq!(c.map.entry_std_dev, 0.1);
        // The stages' own limits, refused when read (a review found `config --check` passing
        // these, then `run` failing on the first frame with the image's name).
        range(
            "corners",
            "min_distance",
            &["-1.0", "1000000.5", "1e12", "nan"],
            &["0.0", "1000000.0"],
        );
        range(
            "icp",
            "max_correspondence",
            &["0.0", "1e-19", "1e-6", "1.1e18", "1e300", "inf", "nan"],
            &["3e-6", "1e18"],
        );
        range(
            "ekf",
            "icp_fit_rms",
            &["-0.01", "nan", "inf"],
            &["0.0", "0.015", "1.0"],
        );
        // The kernel's limit 1e-18 with a work zone that f32 resolves at it; the default zone
        // (±3 m) needs 3 / 2^20 m.
        let tiny = "[map]\nwork_zone = 1e-12\nvoxel = 1e-14\n[icp]\nmax_correspondence = 1e-18\n";
        Config::from_toml(tiny).unwrap();
        let err = Config::from_toml("[icp]\nmax_correspondence = 2.8e-6\n")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("icp.max_correspondence") && err.contains("work zone of ±3 m"),
            "{err}"
        );
    }

    #[test]
    fn a_loose_icp_fit_corrects_the_filter_less() {
        let e = EkfConfig::default();
        // Within 15 mm RMS the configured noise; at 45 mm three times it.
        assert_eq!(e.icp_sigma(1e-4), e.icp_noise);
        assert_eq!(e.icp_sigma(0.015f64.powi(2)), e.icp_noise);
        assert!((e.icp_sigma(0.045f64.powi(2)) - 3.0 * e.icp_noise).abs() < 1e-15);
        assert_eq!(e.icp_sigma(f64::NAN), e.icp_noise);
        let off = EkfConfig {
            icp_fit_rms: 0.0,
            ..e
        };
        assert_eq!(off.icp_sigma(1.0), off.icp_noise);
    }

    #[test]
    fn a_partial_file_keeps_the_other_defaults() {
        let c = Config::from_toml("[map]\nhistory = 4\n").unwrap();
        assert_eq!(c.map.history, 4);
        assert_eq!(c.map.voxel, MapConfig::default().voxel);
        assert_eq!(c.icp, IcpConfig::default());
    }
}
