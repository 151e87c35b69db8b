//! Recordings in the EuRoC MAV "ASL" layout (Burri et al., *The EuRoC micro aerial vehicle
//! datasets*, IJRR 2016), read with [`read_recording`] and written with [`RecordingWriter`].
//!
//! A recording is a folder holding `mav0/`:
//!
//! ```text
//! mav0/cam0/data.csv                        #timestamp [ns],filename       (left camera)
//! mav0/cam0/data/<t_ns>.png
//! mav0/cam0/sensor.yaml                     camera calibration, EuRoC style
//! mav0/cam1/...                             the same for the right camera
//! mav0/imu0/data.csv                        gyro (rad/s) and accelerometer (m/s²)  [optional]
//! mav0/imu0/sensor.yaml                     IMU extrinsics, rate and noise model   [with data.csv]
//! mav0/imu0/orientation.csv                 our extension: the IMU's own attitude  [optional]
//! mav0/state_groundtruth_estimate0/data.csv ground-truth body state                 [optional]
//! mav0/objects0/objects.json                our extension: ground-truth objects     [optional]
//! ```
//!
//! Frames: `S` is a sensor's own frame (camera: x right, y down, z forward; IMU: its axes),
//! `B` the body frame that every `T_BS` maps sensor coordinates into (`p_B = T_BS p_S`, metres),
//! `R` / world the fixed reference frame of the ground truth and objects (metres). Quaternions
//! are Hamilton, `[w, x, y, z]`, and rotate vectors from the body frame into the world frame.
//! Timestamps are integer nanoseconds, on one clock shared by all sensors.
//!
//! Numbers are written with the shortest text that parses back to the same `f64`, so a
//! write → read round trip is exact, bit for bit (signed zeros included). Non-finite numbers
//! are refused on write and on read.
//!
//! Reading is tolerant of the variants of these files found in the wild: `, ` separators, leading
//! and trailing spaces, `#timestamp` or `# timestamp` headers (or a header without `#`), CRLF line
//! ends, blank lines, a UTF-8 byte order mark and a trailing comma. Rows in every CSV file must
//! be strictly increasing in time, and the quaternions of `orientation.csv` and the ground
//! truth of unit norm within [`QUATERNION_NORM_TOLERANCE`]. Errors name the file and, for text files, the
//! 1-based line.

mod writer;

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Matrix4, Vector3};

use crate::fallback::GrayImage;
use crate::formats::kalibr::parse_kalibr_yaml;
use crate::formats::yaml::{t_bs_block, Yaml};
use crate::geometry::{PinholeCamera, StereoCalibration};
use crate::pipeline::ImuSample as PipelineImu;
use crate::{Error, Result};

pub use writer::RecordingWriter;

use crate::formats::text::{csv_numbers, csv_rows, csv_time, fmt_f64, fmt_rate, Row};

/// The header line of a camera's `data.csv`, exactly as EuRoC writes it.
pub const CAMERA_CSV_HEADER: &str = "#timestamp [ns],filename";
/// The header line of `imu0/data.csv`, exactly as EuRoC writes it.
pub const IMU_CSV_HEADER: &str = "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],\
w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]";
/// The header line of our `imu0/orientation.csv` (not part of EuRoC).
pub const ORIENTATION_CSV_HEADER: &str = "#timestamp [ns],q_w,q_x,q_y,q_z";
/// The header line of `state_groundtruth_estimate0/data.csv`, exactly as EuRoC writes it.
pub const GROUND_TRUTH_CSV_HEADER: &str = "#timestamp, p_RS_R_x [m], p_RS_R_y [m], \
p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], \
v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], \
b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]";

const CAMERA_COLUMNS: [&str; 2] = ["timestamp", "filename"];
const IMU_COLUMNS: [&str; 7] = [
    "timestamp",
    "w_RS_S_x",
    "w_RS_S_y",
    "w_RS_S_z",
    "a_RS_S_x",
    "a_RS_S_y",
    "a_RS_S_z",
];
const ORIENTATION_COLUMNS: [&str; 5] = ["timestamp", "q_w", "q_x", "q_y", "q_z"];
const GROUND_TRUTH_COLUMNS: [&str; 17] = [
    "timestamp",
    "p_RS_R_x",
    "p_RS_R_y",
    "p_RS_R_z",
    "q_RS_w",
    "q_RS_x",
    "q_RS_y",
    "q_RS_z",
    "v_RS_R_x",
    "v_RS_R_y",
    "v_RS_R_z",
    "b_w_RS_S_x",
    "b_w_RS_S_y",
    "b_w_RS_S_z",
    "b_a_RS_S_x",
    "b_a_RS_S_y",
    "b_a_RS_S_z",
];

/// One image of a camera stream.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Frame {
    /// Capture time, nanoseconds.
    pub t_ns: i64,
    /// The image file as the camera's `data.csv` names it: usually relative to the camera's
    /// `data/` folder (`<t_ns>.png`, or in a subfolder of it; never absolute nor with `..`).
    /// [`Recording::frame_path`] resolves it.
    pub path: PathBuf,
}

/// One camera of a recording: its calibration and its frames.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// Intrinsics, distortion and pose in the body frame (`sensor.yaml`).
    pub sensor: PinholeCamera,
    /// Nominal frame rate, hertz (`rate_hz` of `sensor.yaml`).
    pub rate_hz: f64,
    /// The frames in file order, which is time order.
    pub frames: Vec<Frame>,
}

/// One IMU measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuSample {
    /// Measurement time, nanoseconds.
    pub t_ns: i64,
    /// Angular velocity `w_RS_S`, rad/s, in the IMU (sensor) frame.
    pub gyro: [f64; 3],
    /// Specific force `a_RS_S`, m/s², in the IMU (sensor) frame.
    pub accel: [f64; 3],
}

/// The IMU's `sensor.yaml`: pose and noise model.
#[derive(Clone, Debug, PartialEq)]
pub struct ImuInfo {
    /// Pose of the IMU in the body frame, `p_B = T_BS p_S` (translation in metres).
    pub t_bs: Matrix4<f64>,
    /// Sample rate, hertz.
    pub rate_hz: f64,
    /// Gyroscope white noise, rad / s / √Hz.
    pub gyroscope_noise_density: f64,
    /// Gyroscope bias random walk, rad / s² / √Hz.
    pub gyroscope_random_walk: f64,
    /// Accelerometer white noise, m / s² / √Hz.
    pub accelerometer_noise_density: f64,
    /// Accelerometer bias random walk, m / s³ / √Hz.
    pub accelerometer_random_walk: f64,
}

/// The IMU's own orientation estimate (its attitude / compass filter), as the paper takes the
/// camera orientation straight from the IMU. Stored in our `imu0/orientation.csv`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Orientation {
    /// Estimate time, nanoseconds.
    pub t_ns: i64,
    /// Rotation world ← body as a unit quaternion `[w, x, y, z]`, unitless.
    pub q_wxyz: [f64; 4],
}

/// One row of `state_groundtruth_estimate0/data.csv`: the body state in the world (`R`) frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundTruth {
    /// State time, nanoseconds.
    pub t_ns: i64,
    /// Body position `p_RS_R`, metres, world frame.
    pub position: [f64; 3],
    /// Body orientation world ← body `q_RS`, unit quaternion `[w, x, y, z]`.
    pub q_wxyz: [f64; 4],
    /// Body velocity `v_RS_R`, m/s, world frame.
    pub velocity: [f64; 3],
    /// Gyroscope bias `b_w_RS_S`, rad/s, IMU frame.
    pub gyro_bias: [f64; 3],
    /// Accelerometer bias `b_a_RS_S`, m/s², IMU frame.
    pub accel_bias: [f64; 3],
}

/// A ground-truth object of the scene (`objects0/objects.json`, our extension), world frame.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObjectTruth {
    /// Identifier, unique within the recording.
    pub id: u32,
    /// Human-readable name.
    pub name: String,
    /// Category (`"can"`, `"box"`, ...).
    pub category: String,
    /// Centre of the object, metres, world frame.
    pub position: [f64; 3],
    /// Rotation world ← object, unit quaternion `[w, x, y, z]`.
    pub orientation: [f64; 4],
    /// Extent along the object's own x, y and z axes, metres.
    pub size: [f64; 3],
    /// Unit direction of the object's dominant (longest / symmetry) axis, world frame.
    pub dominant_axis: [f64; 3],
}

/// The layout of `objects.json`.
#[derive(serde::Serialize, serde::Deserialize)]
struct ObjectsFile {
    objects: Vec<ObjectTruth>,
}

/// A whole recording as [`read_recording`] finds it.
#[derive(Clone, Debug, PartialEq)]
pub struct Recording {
    /// The folder that contains `mav0/`.
    pub root: PathBuf,
    /// The left camera (`mav0/cam0`).
    pub cam0: Camera,
    /// The right camera (`mav0/cam1`).
    pub cam1: Camera,
    /// The IMU's calibration and samples, `None` when there is no `mav0/imu0/data.csv`.
    pub imu: Option<(ImuInfo, Vec<ImuSample>)>,
    /// The IMU's orientation estimates; empty without `mav0/imu0/orientation.csv`.
    pub orientation: Vec<Orientation>,
    /// The ground-truth states; empty without `mav0/state_groundtruth_estimate0/data.csv`.
    pub ground_truth: Vec<GroundTruth>,
    /// The ground-truth objects; empty without `mav0/objects0/objects.json`.
    pub objects: Vec<ObjectTruth>,
}

fn cam_name(cam: usize) -> Result<&'static str> {
    match cam {
        0 => Ok("cam0"),
        1 => Ok("cam1"),
        _ => Err(Error::param(
            "cam",
            format!("{cam} is not a camera index (0 = left cam0, 1 = right cam1)"),
        )),
    }
}

impl Recording {
    /// The IMU samples in the body frame, as the pipeline takes them, each with the IMU's
    /// attitude nearest in time (within 10 ms) when the recording has `orientation.csv`.
    pub fn pipeline_imu(&self) -> Result<Vec<PipelineImu>> {
        let Some((info, samples)) = &self.imu else {
            return Err(Error::param(
                "dataset",
                format!(
                    "{}: no mav0/imu0/data.csv; the pipeline needs the IMU",
                    self.root.display()
                ),
            ));
        };
        if samples.is_empty() {
            return Err(Error::file(
                self.root.join("mav0/imu0/data.csv"),
                "holds no IMU samples; the pipeline needs the IMU",
            ));
        }
        let ori = &self.orientation;
        let mut j = 0;
        let mut out = Vec::with_capacity(samples.len());
        for s in samples {
            while j + 1 < ori.len() && ori[j + 1].t_ns <= s.t_ns {
                j += 1;
            }
            let near = [j, j + 1]
                .into_iter()
                .filter_map(|k| ori.get(k))
                .min_by_key(|o| (o.t_ns - s.t_ns).unsigned_abs())
                .filter(|o| (o.t_ns - s.t_ns).unsigned_abs() <= 10_000_000);
            out.push(PipelineImu {
                t_ns: s.t_ns,
                gyro: imu_to_body(&info.t_bs, s.gyro),
                accel: imu_to_body(&info.t_bs, s.accel),
                orientation: near.map(|o| o.q_wxyz),
            });
        }
        Ok(out)
    }

    /// The left and right cameras' calibration, as the pipeline takes it.
    pub fn stereo_calibration(&self) -> StereoCalibration {
        StereoCalibration {
            left: self.cam0.sensor.clone(),
            right: self.cam1.sensor.clone(),
        }
    }

    /// [`Self::stereo_calibration`], checked to be a horizontal stereo pair
    /// ([`StereoCalibration::geometry_problem`]): an error naming both `sensor.yaml` files
    /// when it is not (cameras of different resolutions, say).
    pub fn stereo_rig(&self) -> Result<StereoCalibration> {
        let c = self.stereo_calibration();
        match c.geometry_problem() {
            None => Ok(c),
            Some(problem) => Err(Error::param(
                "calibration",
                format!(
                    "{} and {}: not a stereo pair the pipeline can use: {problem} (cam0, cam1)",
                    self.root.join("mav0/cam0/sensor.yaml").display(),
                    self.root.join("mav0/cam1/sensor.yaml").display()
                ),
            )),
        }
    }

    /// Camera `cam` (0 = left `cam0`, 1 = right `cam1`).
    pub fn camera(&self, cam: usize) -> Result<&Camera> {
        match cam_name(cam)? {
            "cam0" => Ok(&self.cam0),
            _ => Ok(&self.cam1),
        }
    }

    /// The image folder of camera `cam`: `<root>/mav0/cam<cam>/data`.
    pub fn data_dir(&self, cam: usize) -> Result<PathBuf> {
        Ok(self.root.join("mav0").join(cam_name(cam)?).join("data"))
    }

    /// Where the image of `frame` of camera `cam` lies: [`Frame::path`] resolved against
    /// [`Self::data_dir`].
    pub fn frame_path(&self, cam: usize, frame: &Frame) -> Result<PathBuf> {
        Ok(self.data_dir(cam)?.join(&frame.path))
    }

    /// Loads frame `index` of camera `cam` as 8-bit grey ([`crate::formats::image::load_gray`]).
    pub fn load_frame(&self, cam: usize, index: usize) -> Result<GrayImage> {
        let camera = self.camera(cam)?;
        let frame = camera.frames.get(index).ok_or_else(|| {
            Error::param(
                "frame",
                format!(
                    "{index} is past the last frame of cam{cam} ({} frames)",
                    camera.frames.len()
                ),
            )
        })?;
        // Name the list that gave the image too: a name cut short (a truncated data.csv) or
        // mistyped is found there.
        let dir = self.data_dir(cam)?;
        crate::formats::image::load_gray(&dir.join(&frame.path)).map_err(|e| Error::File {
            // `<camN>/data` -> `<camN>/data.csv`: the list beside the folder.
            path: dir.with_file_name("data.csv"),
            message: format!(
                "frame {index} ({} ns, image {:?}): {e}",
                frame.t_ns, frame.path
            ),
        })
    }
}

/// Reads the recording in `dir`, the folder that contains `mav0/`.
///
/// `cam0` and `cam1` (`data.csv` and `sensor.yaml`) are required; images are not opened (see
/// [`Recording::load_frame`]). The IMU, its orientation file, the ground truth and the objects
/// are optional: a missing file gives `None` / an empty list, while a present but malformed one
/// is an error. `imu0/data.csv` needs `imu0/sensor.yaml` beside it.
pub fn read_recording(dir: &Path) -> Result<Recording> {
    let mav0 = dir.join("mav0");
    let cam0 = read_camera(&mav0.join("cam0"))?;
    let cam1 = read_camera(&mav0.join("cam1"))?;

    let imu_dir = mav0.join("imu0");
    let imu = match read_optional(&imu_dir.join("data.csv"))? {
        None => None,
        Some(text) => {
            let info = read_imu_yaml(&imu_dir.join("sensor.yaml"))?;
            Some((info, parse_imu(&imu_dir.join("data.csv"), &text)?))
        }
    };
    let orientation_path = imu_dir.join("orientation.csv");
    let orientation = match read_optional(&orientation_path)? {
        None => Vec::new(),
        Some(text) => parse_orientation(&orientation_path, &text)?,
    };
    let gt_path = mav0.join("state_groundtruth_estimate0").join("data.csv");
    let ground_truth = match read_optional(&gt_path)? {
        None => Vec::new(),
        Some(text) => parse_ground_truth(&gt_path, &text)?,
    };
    let objects_path = mav0.join("objects0").join("objects.json");
    let objects = match read_optional(&objects_path)? {
        None => Vec::new(),
        Some(text) => parse_objects(&objects_path, &text)?,
    };
    Ok(Recording {
        root: dir.to_path_buf(),
        cam0,
        cam1,
        imu,
        orientation,
        ground_truth,
        objects,
    })
}

/// The text of `path`, `None` when it does not exist.
fn read_optional(path: &Path) -> Result<Option<String>> {
    match std::fs::read_to_string(path) {
        Ok(text) => Ok(Some(text)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(Error::io(path, e)),
    }
}

fn read_camera(dir: &Path) -> Result<Camera> {
    let csv_path = dir.join("data.csv");
    let text = std::fs::read_to_string(&csv_path).map_err(|e| Error::io(&csv_path, e))?;
    let frames = parse_frames(&csv_path, &text)?;
    let (sensor, rate_hz) = read_camera_yaml(&dir.join("sensor.yaml"))?;
    Ok(Camera {
        sensor,
        rate_hz,
        frames,
    })
}

/// Reads a camera `sensor.yaml`: the camera as [`crate::formats::kalibr::read_kalibr`] reads it, and `rate_hz`
/// (hertz, required, positive).
pub fn read_camera_yaml(path: &Path) -> Result<(PinholeCamera, f64)> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_camera_yaml(&text, path)
}

/// Parses the text of a camera `sensor.yaml` as [`read_camera_yaml`] reads it; `path` only
/// names the file in errors.
pub fn parse_camera_yaml(text: &str, path: &Path) -> Result<(PinholeCamera, f64)> {
    let doc = Yaml::parse(path, text)?;
    Ok((parse_kalibr_yaml(path, &doc)?, doc.number("rate_hz", true)?))
}

/// Writes a camera `sensor.yaml` in EuRoC's layout (the same keys, order, comments and number
/// style as the dataset's `mav0/cam0/sensor.yaml`): `sensor_type: camera`, `comment`, `T_BS`,
/// `rate_hz` (hertz), `resolution`, `camera_model: pinhole`, `intrinsics: [fu, fv, cu, cv]`
/// (pixels), `distortion_model: radial-tangential`, `distortion_coefficients: [k1, k2, p1, p2]`.
/// Line breaks in `comment` become spaces.
pub fn write_camera_yaml(
    path: &Path,
    camera: &PinholeCamera,
    rate_hz: f64,
    comment: &str,
) -> Result<()> {
    let list = |v: &[f64]| v.iter().map(|&x| fmt_f64(x)).collect::<Vec<_>>().join(", ");
    let text = format!(
        "# General sensor definitions.\n\
         sensor_type: camera\n\
         comment: {}\n\
         \n\
         # Sensor extrinsics wrt. the body-frame.\n\
         {}\
         \n\
         # Camera specific definitions.\n\
         rate_hz: {}\n\
         resolution: [{}, {}]\n\
         camera_model: pinhole\n\
         intrinsics: [{}] #fu, fv, cu, cv\n\
         distortion_model: radial-tangential\n\
         distortion_coefficients: [{}]\n",
        one_line(comment),
        t_bs_block(&camera.t_bs),
        fmt_rate(rate_hz),
        camera.width,
        camera.height,
        list(&[camera.fx, camera.fy, camera.cx, camera.cy]),
        list(&camera.distortion),
    );
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

/// Reads an IMU `sensor.yaml` (EuRoC's `mav0/imu0/sensor.yaml`): `T_BS` (sensor to body,
/// metres), `rate_hz` (hertz, positive) and the four noise-model parameters (non-negative).
/// `sensor_type`, if present, must be `imu`; other keys are ignored.
pub fn read_imu_yaml(path: &Path) -> Result<ImuInfo> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_imu_yaml(&text, path)
}

/// Parses the text of an IMU `sensor.yaml` as [`read_imu_yaml`] reads it; `path` only names
/// the file in errors.
pub fn parse_imu_yaml(text: &str, path: &Path) -> Result<ImuInfo> {
    let doc = Yaml::parse(path, text)?;
    doc.sensor_type("imu")?;
    Ok(ImuInfo {
        t_bs: doc.t_bs()?,
        rate_hz: doc.number("rate_hz", true)?,
        gyroscope_noise_density: doc.number("gyroscope_noise_density", false)?,
        gyroscope_random_walk: doc.number("gyroscope_random_walk", false)?,
        accelerometer_noise_density: doc.number("accelerometer_noise_density", false)?,
        accelerometer_random_walk: doc.number("accelerometer_random_walk", false)?,
    })
}

/// A vector measured by the IMU (angular velocity, specific force) in the body frame: the
/// rotation of the IMU's `T_BS` applied to it.
pub fn imu_to_body(t_bs: &Matrix4<f64>, v: [f64; 3]) -> [f64; 3] {
    let r_bs: Matrix3<f64> = t_bs.fixed_view::<3, 3>(0, 0).into_owned();
    let b = r_bs * Vector3::from(v);
    [b.x, b.y, b.z]
}

/// Writes an IMU `sensor.yaml` in EuRoC's layout: `sensor_type: imu`, `comment`, `T_BS`,
/// `rate_hz` and the noise model, with EuRoC's unit comments. Line breaks in `comment` become
/// spaces.
pub fn write_imu_yaml(path: &Path, info: &ImuInfo, comment: &str) -> Result<()> {
    let text = format!(
        "#Default imu sensor yaml file\n\
         sensor_type: imu\n\
         comment: {}\n\
         \n\
         # Sensor extrinsics wrt. the body-frame.\n\
         {}\
         rate_hz: {}\n\
         \n\
         # inertial sensor noise model parameters (static)\n\
         gyroscope_noise_density: {}     # [ rad / s / sqrt(Hz) ]   ( gyro \"white noise\" )\n\
         gyroscope_random_walk: {}       # [ rad / s^2 / sqrt(Hz) ] ( gyro bias diffusion )\n\
         accelerometer_noise_density: {}  # [ m / s^2 / sqrt(Hz) ]   ( accel \"white noise\" )\n\
         accelerometer_random_walk: {}    # [ m / s^3 / sqrt(Hz) ].  ( accel bias diffusion )\n",
        one_line(comment),
        t_bs_block(&info.t_bs),
        fmt_rate(info.rate_hz),
        fmt_f64(info.gyroscope_noise_density),
        fmt_f64(info.gyroscope_random_walk),
        fmt_f64(info.accelerometer_noise_density),
        fmt_f64(info.accelerometer_random_walk),
    );
    std::fs::write(path, text).map_err(|e| Error::io(path, e))
}

fn one_line(s: &str) -> String {
    s.replace(['\r', '\n'], " ")
}

/// Parses a camera `data.csv` (timestamp, filename); `path` only names the file in errors.
pub fn parse_frames(path: &Path, text: &str) -> Result<Vec<Frame>> {
    let mut frames: Vec<Frame> = Vec::new();
    for row in csv_rows(path, text, &CAMERA_COLUMNS)? {
        let prev = frames.last().map(|f| f.t_ns);
        let t_ns = csv_time(path, &row, 0, CAMERA_COLUMNS[0], prev)?;
        let name = row.fields[1];
        if name.is_empty() {
            return Err(Error::parse(path, row.line, "filename: empty"));
        }
        // The image must lie in the camera's `data/` folder: a name that climbs out of it (or
        // an absolute path) would read any file the user can read.
        let inside = Path::new(name).components().all(|c| {
            matches!(
                c,
                std::path::Component::Normal(_) | std::path::Component::CurDir
            )
        });
        if !inside {
            return Err(Error::parse(
                path,
                row.line,
                format!(
                    "filename: {name:?} leaves the camera's data/ folder (absolute, or with ..)"
                ),
            ));
        }
        frames.push(Frame {
            t_ns,
            path: PathBuf::from(name),
        });
    }
    Ok(frames)
}

/// Parses `imu0/data.csv` (timestamp, gyro xyz, accel xyz); `path` only names the file in
/// errors.
pub fn parse_imu(path: &Path, text: &str) -> Result<Vec<ImuSample>> {
    let mut out: Vec<ImuSample> = Vec::new();
    for row in csv_rows(path, text, &IMU_COLUMNS)? {
        let t_ns = csv_time(path, &row, 0, IMU_COLUMNS[0], out.last().map(|s| s.t_ns))?;
        out.push(ImuSample {
            t_ns,
            gyro: csv_numbers(path, &row, 1, &IMU_COLUMNS)?,
            accel: csv_numbers(path, &row, 4, &IMU_COLUMNS)?,
        });
    }
    Ok(out)
}

/// Parses `imu0/orientation.csv` (timestamp, quaternion w x y z); `path` only names the file
/// in errors.
pub fn parse_orientation(path: &Path, text: &str) -> Result<Vec<Orientation>> {
    let mut out: Vec<Orientation> = Vec::new();
    for row in csv_rows(path, text, &ORIENTATION_COLUMNS)? {
        let prev = out.last().map(|s| s.t_ns);
        out.push(Orientation {
            t_ns: csv_time(path, &row, 0, ORIENTATION_COLUMNS[0], prev)?,
            q_wxyz: csv_unit_quaternion(path, &row, 1, &ORIENTATION_COLUMNS)?,
        });
    }
    Ok(out)
}

/// How far from 1 a quaternion's norm may be (rounding in a file's printed digits) before it is
/// an error rather than normalised.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// Fields `first..first + 4` of `row` as a quaternion, as written (users normalise it); its
/// norm must be within [`QUATERNION_NORM_TOLERANCE`] of 1 (a larger error is a broken file,
/// not rounding).
fn csv_unit_quaternion(
    path: &Path,
    row: &Row<'_>,
    first: usize,
    columns: &[&str],
) -> Result<[f64; 4]> {
    let q: [f64; 4] = csv_numbers(path, row, first, columns)?;
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(Error::parse(
            path,
            row.line,
            format!(
                "{}..{}: the quaternion's norm is {norm}, not 1 (within {QUATERNION_NORM_TOLERANCE})",
                columns[first],
                columns[first + 3]
            ),
        ));
    }
    Ok(q)
}

/// Parses `state_groundtruth_estimate0/data.csv` (timestamp, position, quaternion, velocity,
/// gyroscope and accelerometer biases); `path` only names the file in errors.
pub fn parse_ground_truth(path: &Path, text: &str) -> Result<Vec<GroundTruth>> {
    let c = &GROUND_TRUTH_COLUMNS;
    let mut out: Vec<GroundTruth> = Vec::new();
    for row in csv_rows(path, text, c)? {
        let prev = out.last().map(|s| s.t_ns);
        out.push(GroundTruth {
            t_ns: csv_time(path, &row, 0, c[0], prev)?,
            position: csv_numbers(path, &row, 1, c)?,
            q_wxyz: csv_unit_quaternion(path, &row, 4, c)?,
            velocity: csv_numbers(path, &row, 8, c)?,
            gyro_bias: csv_numbers(path, &row, 11, c)?,
            accel_bias: csv_numbers(path, &row, 14, c)?,
        });
    }
    Ok(out)
}

/// Parses `objects0/objects.json`; `path` only names the file in errors.
pub fn parse_objects(path: &Path, text: &str) -> Result<Vec<ObjectTruth>> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    serde_json::from_str::<ObjectsFile>(text)
        .map(|f| f.objects)
        .map_err(|e| Error::parse(path, e.line(), e.to_string()))
}

/// A left frame and the right frame captured nearest to it (see [`pair_frames`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FramePair {
    /// Index into the left frames.
    pub left: usize,
    /// Index into the right frames.
    pub right: usize,
    /// `t_right - t_left`, nanoseconds (saturating at the `i64` range).
    pub offset_ns: i64,
}

/// Pairs the frames of two unsynchronised cameras: every left frame, in order, with the right
/// frame nearest to it in time (on a tie, the earlier right frame; among right frames with equal
/// timestamps, the first). A right frame may serve several left frames. Both slices must be
/// sorted by time; an empty `right` gives no pairs. Runs in `O(left + right)`.
pub fn pair_frames(left: &[Frame], right: &[Frame]) -> Vec<FramePair> {
    let mut out = Vec::with_capacity(if right.is_empty() { 0 } else { left.len() });
    if right.is_empty() {
        return out;
    }
    // `next` is the first right frame not earlier than the current left frame.
    let mut next = 0;
    for (li, l) in left.iter().enumerate() {
        while next < right.len() && right[next].t_ns < l.t_ns {
            next += 1;
        }
        let mut ri = if next == 0 {
            0
        } else if next == right.len() {
            next - 1
        } else {
            let before = i128::from(l.t_ns) - i128::from(right[next - 1].t_ns);
            let after = i128::from(right[next].t_ns) - i128::from(l.t_ns);
            if after < before {
                next
            } else {
                next - 1
            }
        };
        while ri > 0 && right[ri - 1].t_ns == right[ri].t_ns {
            ri -= 1;
        }
        out.push(FramePair {
            left: li,
            right: ri,
            offset_ns: right[ri].t_ns.saturating_sub(l.t_ns),
        });
    }
    out
}
