//! Scenario simulator: synthetic recordings of the paper's four test scenarios (Ramon Soria et
//! al., Sensors 2016, Section 3 and Table 1), written in the EuRoC layout of [`aerograsp::formats::euroc`].
//!
//! | scenario | location | movement | floor |
//! | --- | --- | --- | --- |
//! | [`Scenario::Laboratory`] | indoor | hand-held | white uniform |
//! | [`Scenario::Street1`] | outdoor | hand-held | gray gravel (photo) |
//! | [`Scenario::Street2`] | outdoor | flight (vibration) | gray gravel (photo) |
//! | [`Scenario::Testbed`] | indoor | flight (vibration) | patchwork of photos and patterns |
//!
//! **World.** Frame: z up, metres, the floor is the plane `z = 0`. Sixteen static objects of the
//! paper's categories stand on it: four cans (upright cylinders), four juice boxes, three
//! circuits (thin boxes), two toy cars and three cardboard boxes, printed with the skins
//! (`sim/assets/skins`, or the images of [`SimParams::skins`]) and procedural patterns, among them
//! look-alikes (a cola can and its generic copy; three juice boxes of one brand in different
//! flavours). They are placed at random inside `[-0.75, 0.75]²` m, centres at least 0.28 m apart.
//! One directional light shades them (ambient + Lambert) and casts their shadows on the floor.
//!
//! **Rig.** Body frame: x forward, y left, z up; the IMU frame is the body frame. Two pinhole
//! cameras, 640x480, fx = fy = 612 px, principal point (320, 240), no distortion, both looking
//! forward and down at 70° below the body's horizontal plane; the right camera sits 0.20 m from
//! the left one along the cameras' x axis, so the pair is already rectified
//! ([`Simulator::rectified`]). The left camera is at `(0.10, 0.10, -0.08)` m in the body frame,
//! the right one at `(0.10, -0.10, -0.08)` m; both `T_BS` (sensor → body) are written to the
//! `sensor.yaml` files.
//!
//! **Motion.** The body flies or is carried 0.5–2 m above the floor (sums of sines in height,
//! heading and position) so that the optical axis sweeps over the objects. Hand-held runs tilt
//! smoothly by a few degrees; flights tilt with the thrust that the motion needs and add a
//! 2–8 Hz attitude wobble (0.3–0.8° in all), 38–110 Hz motor vibration (0.06–0.15°) and a
//! 10–30 µm translational shake.
//!
//! **Images.** The cameras are not synchronised: left frame `k` is taken at `k / fps` and right
//! frame `k` at `k / fps + δ_k` with `δ_k` uniform in `[0, 1 / fps)`, each rendered at its own
//! time. Flights have a rolling shutter (30 ms readout, row `y` exposed at
//! `t + 0.030 y / 480`) and motion blur (each pixel averaged along its image motion over an
//! 8 ms exposure, 12 ms indoors); hand-held runs have moments of long exposure (30–60 ms,
//! motion blur from the smooth motion). Both cameras hunt for focus at random moments
//! (Gaussian blur up to 1.5–3.5 px). Sensor noise: Gaussian, about 1 grey level. Timestamps
//! are the exposure time of the top row (the middle of its exposure), in
//! integer nanoseconds from [`START_NS`].
//!
//! **IMU** at 200 Hz, each sample averaged over its period as an IMU's anti-alias filter does:
//!
//! * gyroscope: body angular velocity (body frame, rad/s), plus a constant bias (uniform in
//!   ±0.005 rad/s per axis), plus white noise whose mean magnitude is 0.05 rad/s (Appendix A);
//! * accelerometer: specific force `R^T (a - g)` in the body frame, `g = (0, 0, -9.81)` m/s²,
//!   plus a constant bias near Appendix A's calibration (`-0.14, 0.051` m/s² and, read as
//!   hundredths, `0.069` m/s², each ±0.02), plus white noise (0.04 m/s² per axis);
//! * `orientation.csv`: the true attitude (world ← body) perturbed by 0.003 rad of noise per
//!   axis, at the IMU's times;
//! * ground truth at the same times: position, orientation (world ← body), velocity and the
//!   biases.
//!
//! Everything follows from [`SimParams::seed`]: the same parameters give byte-identical files on
//! any number of threads, another seed another placement, trajectory and print details.

mod motion;
mod prints;
mod render;
mod rng;
mod texture;
mod views;
mod world;

use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{Matrix3, Matrix4, Vector3};

use aerograsp::fallback::GrayImage;
use aerograsp::formats::euroc::{
    GroundTruth, ImuInfo, ImuSample, ObjectTruth, Orientation, RecordingWriter,
};
use aerograsp::formats::pfm::FloatImage;
use aerograsp::geometry::{PinholeCamera, RectifiedStereo};
use aerograsp::{Error, Result};

pub use render::RenderOptions;
pub use views::{mask_hull, ObjectView, ViewPoint};

use motion::{quat_wxyz, Movement, Trajectory};
use render::{Intrinsics, Pose};
use rng::{hash2, SplitMix64};
use texture::{Canvas, Photo, Texture, Wrap};
use world::{Floor, Patchwork, World};

/// Time of the first left frame, nanoseconds (2020-09-13 12:26:40 UTC as a Unix time; every
/// other timestamp is relative to it).
pub const START_NS: i64 = 1_600_000_000_000_000_000;
/// Image width, pixels.
pub const WIDTH: u32 = 640;
/// Image height, pixels.
pub const HEIGHT: u32 = 480;
/// Focal length of both cameras, pixels (fx = fy).
pub const FOCAL_PX: f64 = 612.0;
/// Stereo baseline along the cameras' x axis, metres.
pub const BASELINE_M: f64 = 0.20;
/// Angle of the optical axes below the body's horizontal plane, degrees.
pub const TILT_DEG: f64 = 70.0;
/// IMU and ground-truth rate, hertz.
pub const IMU_RATE_HZ: f64 = 200.0;

/// Left camera position in the body frame, metres.
const CAM0_BODY: [f64; 3] = [0.10, 0.10, -0.08];
/// Half side of the square holding the objects, metres.
const OBJECT_AREA: f64 = 0.75;
/// Smallest distance between object centres, metres.
const MIN_SPACING: f64 = 0.28;
/// Rolling-shutter readout in flight, seconds.
const READOUT_S: f64 = 0.030;
/// Gyroscope white noise per axis, rad/s: a mean magnitude of 0.05 rad/s (Appendix A).
const GYRO_SIGMA: f64 = 0.05 * 0.626_657_07; // sqrt(pi / 8)
/// Accelerometer white noise per axis, m/s².
const ACCEL_SIGMA: f64 = 0.04;
/// Noise of the orientation estimates per axis, radians.
const ORIENTATION_SIGMA: f64 = 0.003;

/// One of the paper's four test scenarios (Table 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Scenario {
    /// Indoor, hand-held, white uniform floor with very few features.
    Laboratory,
    /// Outdoor, hand-held, gray gravel floor full of features.
    Street1,
    /// Outdoor, in flight (rolling shutter, vibration, motion blur), gray gravel floor.
    Street2,
    /// Indoor, in flight, a complex textured floor whose appearance cannot be learned.
    Testbed,
}

impl Scenario {
    /// All four, in the paper's order.
    pub const ALL: [Scenario; 4] = [
        Scenario::Laboratory,
        Scenario::Street1,
        Scenario::Street2,
        Scenario::Testbed,
    ];

    /// The name [`std::str::FromStr`] accepts: `laboratory`, `street1`, `street2`, `testbed`.
    pub fn name(self) -> &'static str {
        match self {
            Scenario::Laboratory => "laboratory",
            Scenario::Street1 => "street1",
            Scenario::Street2 => "street2",
            Scenario::Testbed => "testbed",
        }
    }

    /// True for the scenarios flown with the motors running (vibration, rolling shutter).
    pub fn in_flight(self) -> bool {
        matches!(self, Scenario::Street2 | Scenario::Testbed)
    }

    /// True for the outdoor scenarios.
    pub fn outdoor(self) -> bool {
        matches!(self, Scenario::Street1 | Scenario::Street2)
    }
}

impl std::fmt::Display for Scenario {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Scenario {
    type Err = Error;

    /// Parses `laboratory`, `street1`, `street2` or `testbed` (ASCII case ignored).
    fn from_str(s: &str) -> Result<Scenario> {
        Scenario::ALL
            .into_iter()
            .find(|sc| sc.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| {
                Error::param(
                    "scenario",
                    format!("{s:?} is not one of laboratory, street1, street2, testbed"),
                )
            })
    }
}

/// What to simulate.
#[derive(Clone, Debug, PartialEq)]
pub struct SimParams {
    /// The scenario.
    pub scenario: Scenario,
    /// Seed of every random choice (placement, trajectory, prints, timing offsets, blur moments,
    /// noise).
    pub seed: u64,
    /// Length of the recording, seconds (default 15, the paper's inspection time).
    pub seconds: f64,
    /// Frame rate of each camera, hertz (default 20).
    pub fps: f64,
    /// An image that replaces the scenario's floor: tiled (mirrored) at 1 mm per pixel.
    pub floor_texture: Option<PathBuf>,
    /// A folder of images (PNG, JPEG, ...; read in file-name order) that replace the built-in
    /// skins printed on the objects.
    pub skins: Option<PathBuf>,
}

impl SimParams {
    /// The defaults for `scenario`: seed 0, 15 s at 20 fps, built-in floor and skins.
    pub fn new(scenario: Scenario) -> SimParams {
        SimParams {
            scenario,
            seed: 0,
            seconds: 15.0,
            fps: 20.0,
            floor_texture: None,
            skins: None,
        }
    }

    fn validate(&self) -> Result<()> {
        if !(self.seconds.is_finite() && self.seconds > 0.0 && self.seconds <= 3600.0) {
            return Err(Error::param(
                "seconds",
                format!("{} is not in (0, 3600]", self.seconds),
            ));
        }
        if !(self.fps.is_finite() && self.fps > 0.0 && self.fps <= 1000.0) {
            return Err(Error::param(
                "fps",
                format!("{} is not in (0, 1000] hertz", self.fps),
            ));
        }
        Ok(())
    }
}

/// What [`simulate`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct SimReport {
    /// The scenario simulated.
    pub scenario: Scenario,
    /// Frames per camera.
    pub frames: usize,
    /// Images written (both cameras).
    pub images: usize,
    /// IMU samples (and ground-truth states, and orientation estimates) written.
    pub imu_samples: usize,
    /// Objects in the scene.
    pub objects: usize,
    /// Seconds spent building the scene (textures, prints, placement).
    pub setup_seconds: f64,
    /// Seconds spent rendering images (wall clock, all threads).
    pub render_seconds: f64,
    /// Seconds from the call to the end of writing.
    pub total_seconds: f64,
}

/// Scenario-dependent settings.
#[derive(Clone, Copy, Debug)]
struct Spec {
    movement: Movement,
    /// Radiance to grey: `255 * gain * radiance`.
    gain: f64,
    noise_sigma: f64,
    /// Flight exposure, seconds.
    flight_exposure_s: f64,
}

impl Spec {
    fn of(s: Scenario) -> Spec {
        match s {
            Scenario::Laboratory => Spec {
                movement: Movement::HandHeld,
                gain: 1.0,
                noise_sigma: 1.2,
                flight_exposure_s: 0.0,
            },
            Scenario::Street1 => Spec {
                movement: Movement::HandHeld,
                gain: 1.1,
                noise_sigma: 1.0,
                flight_exposure_s: 0.0,
            },
            Scenario::Street2 => Spec {
                movement: Movement::Flight,
                gain: 1.1,
                noise_sigma: 1.0,
                flight_exposure_s: 0.008,
            },
            Scenario::Testbed => Spec {
                movement: Movement::Flight,
                gain: 1.0,
                noise_sigma: 1.2,
                flight_exposure_s: 0.012,
            },
        }
    }
}

/// A blur episode: `[start, start + duration)` seconds, with its strength.
#[derive(Clone, Copy, Debug)]
struct Episode {
    start: f64,
    duration: f64,
    strength: f64,
}

impl Episode {
    fn random(seconds: f64, dur: [f64; 2], strength: [f64; 2], rng: &mut SplitMix64) -> Episode {
        Episode {
            start: rng.range(0.0, seconds),
            duration: rng.range(dur[0], dur[1]),
            strength: rng.range(strength[0], strength[1]),
        }
    }

    /// Fraction of the peak at `t`: a triangle over the episode, 0 outside.
    fn weight(&self, t: f64) -> f64 {
        let s = (t - self.start) / self.duration;
        if (0.0..1.0).contains(&s) {
            1.0 - (2.0 * s - 1.0).abs()
        } else {
            0.0
        }
    }
}

/// The per-frame random choices of a run.
#[derive(Clone, Debug)]
struct Schedule {
    /// Right camera delay per frame, seconds.
    right_offset: Vec<f64>,
    /// Hand-held long-exposure moments (strength: exposure, seconds).
    long_exposure: Vec<Episode>,
    /// Focus hunting per camera (strength: peak Gaussian sigma, pixels).
    focus: [Vec<Episode>; 2],
}

/// The IMU's constant errors.
#[derive(Clone, Copy, Debug)]
struct ImuErrors {
    gyro_bias: [f64; 3],
    accel_bias: [f64; 3],
}

/// One frame of one camera as [`simulate`] renders it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameSpec {
    /// Time of the frame's top row, seconds from the start of the recording.
    pub t: f64,
    /// The same time as a timestamp, nanoseconds ([`START_NS`] + `t`).
    pub t_ns: i64,
    /// How the frame is exposed.
    pub options: RenderOptions,
}

/// A built scenario: world, trajectory, cameras and the random schedule of one run. Use
/// [`simulate`] to write a recording, or this directly to render single images and their
/// ground-truth depth.
pub struct Simulator {
    params: SimParams,
    spec: Spec,
    world: World,
    trajectory: Trajectory,
    cameras: [PinholeCamera; 2],
    /// Camera → body rotation (both cameras).
    r_bc: Matrix3<f64>,
    /// Camera positions in the body frame, metres.
    t_bc: [Vector3<f64>; 2],
    schedule: Schedule,
    imu: ImuErrors,
    frames: usize,
}

impl std::fmt::Debug for Simulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Simulator")
            .field("params", &self.params)
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

/// The camera → body rotation: optical axis forward and `TILT_DEG` down, image x to the right
/// (body -y), image y down-and-back.
fn camera_to_body() -> Matrix3<f64> {
    let a = TILT_DEG.to_radians();
    let (s, c) = a.sin_cos();
    let x = Vector3::new(0.0, -1.0, 0.0);
    let z = Vector3::new(c, 0.0, -s);
    let y = z.cross(&x);
    Matrix3::from_columns(&[x, y, z])
}

fn pinhole(r_bc: &Matrix3<f64>, t: &Vector3<f64>) -> PinholeCamera {
    let mut t_bs = Matrix4::identity();
    t_bs.fixed_view_mut::<3, 3>(0, 0).copy_from(r_bc);
    t_bs.fixed_view_mut::<3, 1>(0, 3).copy_from(t);
    // No negative zeros in the written sensor.yaml.
    t_bs.iter_mut().for_each(|v| *v += 0.0);
    PinholeCamera {
        width: WIDTH,
        height: HEIGHT,
        fx: FOCAL_PX,
        fy: FOCAL_PX,
        cx: f64::from(WIDTH) / 2.0,
        cy: f64::from(HEIGHT) / 2.0,
        distortion: [0.0; 4],
        t_bs,
    }
}

/// Loads the skins: the images of `dir` in file-name order, or the built-in ones.
fn load_skins(dir: Option<&Path>) -> Result<Vec<Photo>> {
    let Some(dir) = dir else {
        return texture::assets::SKINS
            .iter()
            .map(|(name, bytes)| Photo::decode(bytes, name))
            .collect();
    };
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    let mut paths = Vec::new();
    for entry in entries {
        let path = entry.map_err(|e| Error::io(dir, e))?.path();
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        if matches!(
            ext.as_deref(),
            Some("png" | "jpg" | "jpeg" | "bmp" | "pgm" | "ppm" | "pnm" | "tif" | "tiff")
        ) {
            paths.push(path);
        }
    }
    paths.sort();
    if paths.is_empty() {
        return Err(Error::param(
            "skins",
            format!(
                "{} holds no PNG, JPEG, BMP, PNM or TIFF image",
                dir.display()
            ),
        ));
    }
    paths
        .iter()
        .map(|p| Ok(Photo::from_gray(&aerograsp::formats::image::load_gray(p)?)))
        .collect()
}

/// A photo as a floor texture for the patchwork, `[min, max]` metres per texel so that it spans
/// `span` metres.
fn patch_texture(photo: &Photo, span: [f32; 2]) -> (Texture, [f32; 2]) {
    let w = texture::pow2_floor(photo.w).clamp(16, 512);
    let h = texture::pow2_floor(photo.h).clamp(16, 512);
    let tex = Texture::from_photo(photo, w, h, Wrap::Mirror);
    (tex, [span[0] / w as f32, span[1] / w as f32])
}

/// The *Street* floor: the gravel photo at 1 mm per pixel, laid in Voronoi patches of about
/// 0.3 m, each rotated and shifted at random, so that the photo does not visibly repeat.
fn gravel_floor(photo: &Photo, rng: &mut SplitMix64) -> Floor {
    let w = texture::pow2_floor(photo.w).clamp(16, 1024);
    let h = texture::pow2_floor(photo.h).clamp(16, 1024);
    let tex = Texture::from_photo(photo, w, h, Wrap::Mirror);
    let texel = 0.001 * photo.w as f32 / w as f32;
    Floor::Patchwork(Patchwork::new(
        vec![(tex, [texel, texel])],
        0.3,
        [0.97, 1.03, 0.0, 0.04],
        rng,
    ))
}

/// The *Testbed* floor: Voronoi patches of gravel, brick, grass, the skins and printed
/// patterns, each at its own scale, rotation and tone.
fn patchwork_floor(skins: &[Photo], rng: &mut SplitMix64) -> Result<Floor> {
    let mut textures = Vec::new();
    for (bytes, name) in [
        (texture::assets::GRAVEL, "gravel.png"),
        (texture::assets::BRICK, "brick.png"),
        (texture::assets::GRASS, "grass.png"),
    ] {
        let p = Photo::decode(bytes, name)?;
        textures.push(patch_texture(&p, [0.3, 1.0]));
    }
    for p in skins {
        textures.push(patch_texture(p, [0.2, 0.5]));
    }
    // Printed mats: a checkerboard, stripes, text.
    let mut checker = Canvas::new(256, 256, 0.5);
    checker.checker([0.0, 0.0, 1.0, 1.0], 8, 8, 0.15, 0.85);
    textures.push((
        checker.into_texture(Wrap::Repeat, Wrap::Repeat),
        [0.001, 0.003],
    ));
    let mut mat = Canvas::new(256, 256, 0.75);
    mat.stripes([0.0, 0.0, 1.0, 1.0], 0.6, 0.125, 0.3, 0.3);
    mat.text([0.0, 0.0, 1.0, 1.0], 12, 0.1, rng.next_u64());
    textures.push((
        mat.into_texture(Wrap::Repeat, Wrap::Repeat),
        [0.0015, 0.003],
    ));
    Ok(Floor::Patchwork(Patchwork::new(
        textures,
        0.45,
        [0.7, 1.25, -0.12, 0.12],
        rng,
    )))
}

impl Simulator {
    /// Builds the scenario of `params`: loads the textures, paints the prints, places the
    /// objects and draws the trajectory and the schedule from the seed.
    pub fn new(params: &SimParams) -> Result<Simulator> {
        Self::with_layout(params, params.seed)
    }

    /// As [`Self::new`], but the floor, the placement, the trajectory and the schedule come
    /// from `layout_seed`, the objects' prints from [`SimParams::seed`]: the same objects in
    /// another scene (training renders that share no scene with a recording).
    pub fn with_layout(params: &SimParams, layout_seed: u64) -> Result<Simulator> {
        params.validate()?;
        let seed = layout_seed;
        let spec = Spec::of(params.scenario);
        let skins = load_skins(params.skins.as_deref())?;

        let mut floor_rng = SplitMix64::stream(seed, 1);
        let floor = match &params.floor_texture {
            Some(path) => {
                let p = Photo::from_gray(&aerograsp::formats::image::load_gray(path)?);
                Floor::Tiled(world::photo_floor(&p, 0.001, 1.0, 0.0))
            }
            None => match params.scenario {
                Scenario::Laboratory => Floor::Tiled(world::white_floor(&mut floor_rng)),
                Scenario::Street1 | Scenario::Street2 => {
                    let p = Photo::decode(texture::assets::GRAVEL, "gravel.png")?;
                    gravel_floor(&p, &mut floor_rng)
                }
                Scenario::Testbed => patchwork_floor(&skins, &mut floor_rng)?,
            },
        };
        let mut print_rng = SplitMix64::stream(params.seed, 2);
        let designs = prints::designs(&prints::Skins(&skins), &mut print_rng);
        let mut place_rng = SplitMix64::stream(seed, 3);
        let world = World::place(floor, designs, OBJECT_AREA, MIN_SPACING, &mut place_rng);

        let r_bc = camera_to_body();
        let t0 = Vector3::from(CAM0_BODY);
        let t1 = t0 + r_bc.column(0) * BASELINE_M;
        let cameras = [pinhole(&r_bc, &t0), pinhole(&r_bc, &t1)];

        let mut traj_rng = SplitMix64::stream(seed, 4);
        let trajectory = Trajectory::random(
            spec.movement,
            OBJECT_AREA,
            CAM0_BODY[0],
            -CAM0_BODY[2],
            TILT_DEG.to_radians(),
            &mut traj_rng,
        );

        let frames = ((params.seconds * params.fps + 1e-9).floor() as usize).max(1);
        let mut sched_rng = SplitMix64::stream(seed, 5);
        let period = 1.0 / params.fps;
        let right_offset = (0..frames).map(|_| sched_rng.uniform() * period).collect();
        let episodes = |rng: &mut SplitMix64, per_s: f64, dur: [f64; 2], st: [f64; 2]| {
            let n = (params.seconds * per_s + rng.uniform()).floor() as usize;
            (0..n)
                .map(|_| Episode::random(params.seconds, dur, st, rng))
                .collect::<Vec<_>>()
        };
        let long_exposure = match spec.movement {
            Movement::HandHeld => episodes(&mut sched_rng, 0.2, [0.2, 0.6], [0.03, 0.06]),
            Movement::Flight => Vec::new(),
        };
        let focus = [
            episodes(&mut sched_rng, 1.0 / 6.0, [0.3, 0.8], [1.5, 3.5]),
            episodes(&mut sched_rng, 1.0 / 6.0, [0.3, 0.8], [1.5, 3.5]),
        ];
        let schedule = Schedule {
            right_offset,
            long_exposure,
            focus,
        };

        let mut imu_rng = SplitMix64::stream(seed, 6);
        let base = [-0.14, 0.051, 0.069];
        let imu = ImuErrors {
            gyro_bias: [0; 3].map(|_| imu_rng.range(-0.005, 0.005)),
            accel_bias: base.map(|b| b + imu_rng.range(-0.02, 0.02)),
        };

        Ok(Simulator {
            params: params.clone(),
            spec,
            world,
            trajectory,
            cameras,
            r_bc,
            t_bc: [t0, t1],
            schedule,
            imu,
            frames,
        })
    }

    /// The parameters this simulator was built from.
    pub fn params(&self) -> &SimParams {
        &self.params
    }

    /// The left (0) and right (1) cameras, with their `T_BS` (sensor → body).
    pub fn cameras(&self) -> &[PinholeCamera; 2] {
        &self.cameras
    }

    /// The pair as a rectified stereo calibration (it needs no rectification): 640x480,
    /// focal 612 px, principal point (320, 240) in both images, baseline 0.20 m.
    pub fn rectified(&self) -> RectifiedStereo {
        let c = &self.cameras[0];
        RectifiedStereo {
            width: c.width,
            height: c.height,
            focal: c.fx,
            cx_left: c.cx,
            cx_right: self.cameras[1].cx,
            cy: c.cy,
            baseline: BASELINE_M,
        }
    }

    /// Frames per camera.
    pub fn frame_count(&self) -> usize {
        self.frames
    }

    /// The IMU's `sensor.yaml`: at the body origin, 200 Hz, the white-noise densities of the
    /// simulated noise; the biases are constant, so their random walks are 0.
    pub fn imu_info(&self) -> ImuInfo {
        let root_dt = (1.0 / IMU_RATE_HZ).sqrt();
        ImuInfo {
            t_bs: Matrix4::identity(),
            rate_hz: IMU_RATE_HZ,
            gyroscope_noise_density: GYRO_SIGMA * root_dt,
            gyroscope_random_walk: 0.0,
            accelerometer_noise_density: ACCEL_SIGMA * root_dt,
            accelerometer_random_walk: 0.0,
        }
    }

    /// Frame `index` of camera `cam` (0 left, 1 right) as [`simulate`] renders it: its time and
    /// its exposure (rolling shutter and motion blur in flight, long exposures and focus hunting
    /// at random moments, sensor noise). `None` when out of range.
    pub fn frame(&self, cam: usize, index: usize) -> Option<FrameSpec> {
        if cam > 1 || index >= self.frames {
            return None;
        }
        let t_left = index as f64 / self.params.fps;
        let t = match cam {
            0 => t_left,
            _ => {
                t_left
                    + self
                        .schedule
                        .right_offset
                        .get(index)
                        .copied()
                        .unwrap_or(0.0)
            }
        };
        let (readout_s, exposure_s) = match self.spec.movement {
            Movement::Flight => (READOUT_S, self.spec.flight_exposure_s),
            Movement::HandHeld => {
                let long = self
                    .schedule
                    .long_exposure
                    .iter()
                    .find(|e| e.weight(t) > 0.0);
                (0.0, long.map_or(0.0, |e| e.strength))
            }
        };
        let focus_sigma_px = self.schedule.focus.get(cam).map_or(0.0, |eps| {
            eps.iter()
                .map(|e| e.strength * e.weight(t))
                .fold(0.0, f64::max)
        });
        let focus_sigma_px = if focus_sigma_px < 0.3 {
            0.0
        } else {
            focus_sigma_px
        };
        Some(FrameSpec {
            t,
            t_ns: START_NS + (t * 1e9).round() as i64,
            options: RenderOptions {
                readout_s,
                exposure_s,
                focus_sigma_px,
                noise_sigma: self.spec.noise_sigma,
                noise_seed: hash2(self.params.seed, (index as u64) << 1 | cam as u64),
            },
        })
    }

    /// Pose of the body at `t` (seconds from the start): `p_world = T p_body`, metres.
    pub fn body_pose(&self, t: f64) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&self.trajectory.rotation(t));
        m.fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&self.trajectory.position(t));
        m
    }

    fn camera_pose_parts(&self, cam: usize, t: f64) -> Pose {
        let r_wb = self.trajectory.rotation(t);
        let p_wb = self.trajectory.position(t);
        let t_bc = self
            .t_bc
            .get(cam.min(1))
            .copied()
            .unwrap_or_else(Vector3::zeros);
        Pose {
            r: r_wb * self.r_bc,
            o: p_wb + r_wb * t_bc,
        }
    }

    /// Pose of camera `cam` (0 left, 1 right; larger is taken as 1) at `t` seconds:
    /// `p_world = T p_camera` (camera frame x right, y down, z forward), metres.
    pub fn camera_pose(&self, cam: usize, t: f64) -> Matrix4<f64> {
        let p = self.camera_pose_parts(cam, t);
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&p.r);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&p.o);
        m
    }

    fn intrinsics(&self, cam: usize) -> Intrinsics {
        let c = &self.cameras[cam.min(1)];
        Intrinsics {
            width: c.width as usize,
            height: c.height as usize,
            fx: c.fx,
            fy: c.fy,
            cx: c.cx,
            cy: c.cy,
        }
    }

    /// Renders camera `cam` (0 left, 1 right; larger is taken as 1) at `t` seconds with
    /// `options` into an 8-bit grey 640x480 image.
    pub fn render(&self, cam: usize, t: f64, options: &RenderOptions) -> GrayImage {
        let k = self.intrinsics(cam);
        let data = render::render(&self.world, &k, t, options, self.spec.gain, &|tt| {
            self.camera_pose_parts(cam, tt)
        });
        GrayImage::new(k.width as u32, k.height as u32, data)
            .unwrap_or_else(|_| GrayImage::zeros(k.width as u32, k.height as u32))
    }

    /// Ground-truth depth of camera `cam` at `t` seconds with a global shutter: for each pixel
    /// (row-major, top row first) the depth of the surface seen at its centre along the camera's
    /// z axis, metres; `inf` where the ray hits nothing. Matches [`Self::render`] with
    /// [`RenderOptions::ideal`] at the same `t`.
    pub fn render_depth(&self, cam: usize, t: f64) -> FloatImage {
        let k = self.intrinsics(cam);
        let pose = self.camera_pose_parts(cam, t);
        FloatImage {
            width: k.width as u32,
            height: k.height as u32,
            data: render::depth(&self.world, &k, &pose),
        }
    }

    /// The objects' ground truth, ids 1..=16: centre (world frame, metres), rotation world ←
    /// object `[w, x, y, z]` (a yaw about z), extents along the object's x, y, z (metres;
    /// a can's are diameter, diameter, height) and the dominant axis: the object's longest axis
    /// in world coordinates, a unit vector with its first non-zero component positive (z up for
    /// upright objects).
    pub fn objects(&self) -> Vec<ObjectTruth> {
        self.world
            .objects
            .iter()
            .enumerate()
            .map(|(i, o)| {
                let size = o.shape.size();
                let (s, c) = o.yaw.sin_cos();
                let axis = if size[2] >= size[0] && size[2] >= size[1] {
                    [0.0, 0.0, 1.0]
                } else {
                    let v = if size[0] >= size[1] { [c, s] } else { [-s, c] };
                    let flip = if v[0].abs() > 1e-12 {
                        v[0] < 0.0
                    } else {
                        v[1] < 0.0
                    };
                    if flip {
                        [-v[0], -v[1], 0.0]
                    } else {
                        [v[0], v[1], 0.0]
                    }
                };
                let half = o.yaw / 2.0;
                let q = [half.cos(), 0.0, 0.0, half.sin()];
                ObjectTruth {
                    id: i as u32 + 1,
                    name: o.name.to_string(),
                    category: o.category.to_string(),
                    position: [o.centre.x, o.centre.y, o.centre.z],
                    orientation: if q[0] < 0.0 { q.map(|v| -v) } else { q },
                    size,
                    dominant_axis: axis,
                }
            })
            .collect()
    }

    /// The IMU samples as [`aerograsp::pipeline::Pipeline::push_imu`] takes them, each with
    /// its orientation estimate. The simulated IMU sits at the body's origin (identity `T_BS`),
    /// so its readings are the body's.
    pub fn pipeline_imu(&self) -> Vec<aerograsp::pipeline::ImuSample> {
        let (imu, _, orientation) = self.inertial();
        imu.iter()
            .zip(&orientation)
            .map(|(s, o)| aerograsp::pipeline::ImuSample {
                t_ns: s.t_ns,
                gyro: s.gyro,
                accel: s.accel,
                orientation: Some(o.q_wxyz),
            })
            .collect()
    }

    /// Each left frame with the right frame nearest in time, as `aerograsp run` pairs the
    /// frames of a recording ([`aerograsp::formats::euroc::pair_frames`]).
    pub fn stereo_pairs(&self) -> Vec<(FrameSpec, FrameSpec)> {
        let specs = |cam: usize| -> Vec<FrameSpec> {
            (0..self.frame_count())
                .filter_map(|k| self.frame(cam, k))
                .collect()
        };
        let (lefts, rights) = (specs(0), specs(1));
        let as_frames = |s: &[FrameSpec]| -> Vec<aerograsp::formats::euroc::Frame> {
            s.iter()
                .map(|f| aerograsp::formats::euroc::Frame {
                    t_ns: f.t_ns,
                    path: PathBuf::new(),
                })
                .collect()
        };
        aerograsp::formats::euroc::pair_frames(&as_frames(&lefts), &as_frames(&rights))
            .iter()
            .map(|p| (lefts[p.left], rights[p.right]))
            .collect()
    }

    /// IMU samples, ground-truth states and orientation estimates at 200 Hz from 0 to
    /// [`SimParams::seconds`] inclusive (see the module documentation for the error model).
    pub fn inertial(&self) -> (Vec<ImuSample>, Vec<GroundTruth>, Vec<Orientation>) {
        let dt = 1.0 / IMU_RATE_HZ;
        let n = (self.params.seconds * IMU_RATE_HZ + 1e-9).floor() as usize + 1;
        let mut rng = SplitMix64::stream(self.params.seed, 7);
        let mut imu = Vec::with_capacity(n);
        let mut gt = Vec::with_capacity(n);
        let mut ori = Vec::with_capacity(n);
        for k in 0..n {
            let t_ns_rel = (k as i64 * 1_000_000_000) / IMU_RATE_HZ as i64;
            let t = t_ns_rel as f64 * 1e-9;
            let t_ns = START_NS + t_ns_rel;
            let w = self.trajectory.mean_angular_velocity(t, dt);
            let f = self.trajectory.mean_specific_force(t, dt);
            let g = self.imu.gyro_bias;
            let a = self.imu.accel_bias;
            let mut gyro = [0.0; 3];
            let mut accel = [0.0; 3];
            for i in 0..3 {
                gyro[i] = w[i] + g[i] + GYRO_SIGMA * rng.normal();
            }
            for i in 0..3 {
                accel[i] = f[i] + a[i] + ACCEL_SIGMA * rng.normal();
            }
            imu.push(ImuSample { t_ns, gyro, accel });
            let r = self.trajectory.rotation(t);
            let p = self.trajectory.position(t);
            let v = self.trajectory.velocity(t);
            gt.push(GroundTruth {
                t_ns,
                position: [p.x, p.y, p.z],
                q_wxyz: quat_wxyz(&r),
                velocity: [v.x, v.y, v.z],
                gyro_bias: g,
                accel_bias: a,
            });
            let e = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * ORIENTATION_SIGMA;
            let r_est = r * nalgebra::Rotation3::new(e).matrix();
            ori.push(Orientation {
                t_ns,
                q_wxyz: quat_wxyz(&r_est),
            });
        }
        (imu, gt, ori)
    }

    /// The lowest and highest height of the body above the floor along the trajectory, metres.
    pub fn height_range(&self) -> (f64, f64) {
        self.trajectory.height_range()
    }
}

/// Simulates `params` and writes the recording to `out` (which must not hold a `mav0/` yet):
/// both cameras' frames and `sensor.yaml`, the IMU's samples, `sensor.yaml` and orientation
/// estimates, the ground-truth states and the objects (see [`aerograsp::formats::euroc`] for the layout).
/// Rendering uses every core; PNG encoding overlaps it on a writer thread.
pub fn simulate(params: &SimParams, out: &Path) -> Result<SimReport> {
    let start = Instant::now();
    let sim = Simulator::new(params)?;
    let setup_seconds = start.elapsed().as_secs_f64();
    let [cam0, cam1] = sim.cameras();
    let mut writer = RecordingWriter::create(out, cam0, cam1, params.fps, Some(&sim.imu_info()))?;
    let (imu, gt, ori) = sim.inertial();
    for s in &imu {
        writer.write_imu(s);
    }
    for g in &gt {
        writer.write_ground_truth(g);
    }
    for o in &ori {
        writer.write_orientation(o);
    }
    let objects = sim.objects();
    writer.write_objects(&objects)?;

    let frames = sim.frame_count();
    let mut render_seconds = 0.0;
    let writer = std::thread::scope(|s| -> Result<RecordingWriter> {
        let (tx, rx) = std::sync::mpsc::sync_channel::<(usize, i64, GrayImage)>(2);
        let handle = s.spawn(move || -> Result<RecordingWriter> {
            let mut writer = writer;
            for (cam, t_ns, img) in rx {
                writer.write_frame(cam, t_ns, &img)?;
            }
            Ok(writer)
        });
        'frames: for k in 0..frames {
            for cam in 0..2 {
                let Some(f) = sim.frame(cam, k) else { continue };
                let t = Instant::now();
                let img = sim.render(cam, f.t, &f.options);
                render_seconds += t.elapsed().as_secs_f64();
                if tx.send((cam, f.t_ns, img)).is_err() {
                    // The writer stopped on an error, which join reports.
                    break 'frames;
                }
            }
        }
        drop(tx);
        handle.join().unwrap_or_else(|_| {
            Err(Error::io(
                out,
                std::io::Error::other("the image writer thread panicked"),
            ))
        })
    })?;
    writer.finish()?;
    Ok(SimReport {
        scenario: params.scenario,
        frames,
        images: 2 * frames,
        imu_samples: imu.len(),
        objects: objects.len(),
        setup_seconds,
        render_seconds,
        total_seconds: start.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn output_does_not_depend_on_the_thread_count() {
        let sim = Simulator::new(&SimParams::new(Scenario::Testbed)).unwrap();
        let f = sim.frame(1, 37).unwrap();
        assert!(f.options.readout_s > 0.0 && f.options.exposure_s > 0.0);
        let opts = RenderOptions {
            focus_sigma_px: 1.7,
            ..f.options
        };
        let mut images = Vec::new();
        for n in [1, 3, 2] {
            render::THREADS_OVERRIDE.store(n, std::sync::atomic::Ordering::Relaxed);
            images.push((sim.render(1, f.t, &opts), sim.render_depth(1, f.t)));
        }
        render::THREADS_OVERRIDE.store(0, std::sync::atomic::Ordering::Relaxed);
        assert!(images.windows(2).all(|w| w[0] == w[1]));
    }

    #[test]
    fn cameras_look_down_at_70_degrees_with_a_020_m_baseline() {
        let sim = Simulator::new(&SimParams::new(Scenario::Street1)).unwrap();
        let [c0, c1] = sim.cameras();
        let r0 = c0.t_bs.fixed_view::<3, 3>(0, 0).into_owned();
        assert!((r0.transpose() * r0 - Matrix3::identity()).norm() < 1e-12);
        assert!((r0.determinant() - 1.0).abs() < 1e-12);
        // Optical axis 70 degrees below the body's horizontal plane, pointing forward.
        let z = r0.column(2);
        assert!((z.z.asin() + TILT_DEG.to_radians()).abs() < 1e-12 && z.x > 0.0);
        let d = c1.t_bs.fixed_view::<3, 1>(0, 3) - c0.t_bs.fixed_view::<3, 1>(0, 3);
        assert!((d - r0.column(0) * BASELINE_M).norm() < 1e-12);
        // A floor point projects where the ground-truth depth says.
        let t = 4.0;
        let depth = sim.render_depth(0, t);
        let (x, y) = (400usize, 300usize);
        let z = f64::from(depth.data[y * 640 + x]);
        let p_cam = Vector3::new(
            (x as f64 - 320.0) / 612.0 * z,
            (y as f64 - 240.0) / 612.0 * z,
            z,
        );
        let t_wc = sim.camera_pose(0, t);
        let p = t_wc.fixed_view::<3, 3>(0, 0) * p_cam + t_wc.fixed_view::<3, 1>(0, 3);
        let on_object = sim
            .objects()
            .iter()
            .any(|o| (p.x - o.position[0]).hypot(p.y - o.position[1]) < 0.15);
        assert!(on_object || p.z.abs() < 1e-6, "{p}");
        // Camera pose = body pose * T_BS.
        let t_wb = sim.body_pose(t);
        assert!((t_wb * c0.t_bs - t_wc).norm() < 1e-12);
    }

    #[test]
    fn objects_do_not_overlap_and_lie_in_the_area() {
        for seed in 0..20 {
            let sim = Simulator::new(&SimParams {
                seed,
                ..SimParams::new(Scenario::Laboratory)
            })
            .unwrap();
            let objects = sim.objects();
            assert_eq!(objects.len(), 16);
            for (i, a) in objects.iter().enumerate() {
                assert!(a.position[0].abs() <= OBJECT_AREA && a.position[1].abs() <= OBJECT_AREA);
                for b in &objects[..i] {
                    let d = (a.position[0] - b.position[0]).hypot(a.position[1] - b.position[1]);
                    assert!(
                        d >= MIN_SPACING,
                        "seed {seed}: {} / {}: {d}",
                        a.name,
                        b.name
                    );
                }
            }
        }
    }

    #[test]
    fn scenario_names_round_trip() {
        for s in Scenario::ALL {
            assert_eq!(s.name().parse::<Scenario>().unwrap(), s);
            assert_eq!(s.to_string().to_uppercase().parse::<Scenario>().unwrap(), s);
        }
        assert!("street3".parse::<Scenario>().is_err());
        let bad = SimParams {
            fps: 0.0,
            ..SimParams::new(Scenario::Testbed)
        };
        assert!(Simulator::new(&bad).is_err());
    }
}
