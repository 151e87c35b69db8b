//! [`RecordingWriter`]: writes a recording in the EuRoC layout.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use crate::fallback::GrayImage;
use crate::geometry::PinholeCamera;
use crate::{Error, Result};

use super::{
    cam_name, read_camera_yaml, read_imu_yaml, write_camera_yaml, write_imu_yaml, GroundTruth,
    ImuInfo, ImuSample, ObjectTruth, Orientation, CAMERA_CSV_HEADER, GROUND_TRUTH_CSV_HEADER,
    IMU_CSV_HEADER, ORIENTATION_CSV_HEADER,
};
use crate::formats::text::fmt_f64;

/// A buffered CSV file whose rows are sorted by time.
struct Csv {
    path: PathBuf,
    out: BufWriter<File>,
    last_t: Option<i64>,
}

impl Csv {
    fn create(path: PathBuf, header: &str) -> Result<Self> {
        let file = File::create(&path).map_err(|e| Error::io(&path, e))?;
        let mut csv = Csv {
            path,
            out: BufWriter::new(file),
            last_t: None,
        };
        csv.write_line(header)?;
        Ok(csv)
    }

    /// Refuses `t_ns` when it is before the previous row's (or equal to it, when `strict`).
    fn check_time(&self, t_ns: i64, strict: bool) -> Result<()> {
        match self.last_t {
            Some(p) if t_ns < p || (strict && t_ns == p) => Err(Error::param(
                "t_ns",
                format!(
                    "{}: timestamp {t_ns} ns is not after the previous row's {p} ns",
                    self.path.display()
                ),
            )),
            _ => Ok(()),
        }
    }

    fn write_line(&mut self, line: &str) -> Result<()> {
        writeln!(self.out, "{line}").map_err(|e| Error::io(&self.path, e))
    }

    /// Writes `t_ns` followed by `values`, which must be finite; `what` names them in errors.
    fn write_row(&mut self, what: &'static str, t_ns: i64, values: &[f64]) -> Result<()> {
        self.check_time(t_ns, false)?;
        if let Some(v) = values.iter().find(|v| !v.is_finite()) {
            return Err(Error::param(
                what,
                format!(
                    "{}: the row at {t_ns} ns holds the non-finite value {v}",
                    self.path.display()
                ),
            ));
        }
        let mut line = t_ns.to_string();
        for &v in values {
            line.push(',');
            line += &fmt_f64(v);
        }
        self.write_line(&line)?;
        self.last_t = Some(t_ns);
        Ok(())
    }

    fn flush(&mut self) -> Result<()> {
        self.out.flush().map_err(|e| Error::io(&self.path, e))
    }
}

struct CameraStream {
    data_dir: PathBuf,
    csv: Csv,
    width: u32,
    height: u32,
}

/// Writes a recording in the EuRoC MAV layout (see the [module documentation](super)) that
/// [`super::read_recording`] reads back exactly.
///
/// [`Self::create`] writes both cameras' `sensor.yaml` (and the IMU's, given one) and opens the
/// CSV files; frames, samples and states are then appended in time order, and [`Self::finish`]
/// flushes everything. The optional orientation and ground-truth files are created by their
/// first row, `objects.json` by [`Self::write_objects`].
///
/// [`Self::write_imu`], [`Self::write_orientation`] and [`Self::write_ground_truth`] return
/// nothing: the first problem they meet (an I/O error, a non-finite value, a timestamp before
/// the previous one, IMU samples without IMU information) is kept, later rows still go on, and
/// [`Self::finish`] returns that error. Dropping the writer without `finish` flushes the files
/// but loses any error.
pub struct RecordingWriter {
    root: PathBuf,
    mav0: PathBuf,
    cams: [CameraStream; 2],
    imu: Option<Csv>,
    orientation: Option<Csv>,
    ground_truth: Option<Csv>,
    deferred: Option<Error>,
}

impl std::fmt::Debug for RecordingWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RecordingWriter")
            .field("root", &self.root)
            .finish_non_exhaustive()
    }
}

fn positive_rate(name: &'static str, rate_hz: f64) -> Result<()> {
    if rate_hz.is_finite() && rate_hz > 0.0 {
        Ok(())
    } else {
        Err(Error::param(
            name,
            format!("{rate_hz} is not a positive rate in hertz"),
        ))
    }
}

fn create_dir_all(path: &Path) -> Result<()> {
    std::fs::create_dir_all(path).map_err(|e| Error::io(path, e))
}

impl RecordingWriter {
    /// Starts a recording in `dir` (created if needed), which must not hold a `mav0/` already:
    /// the writer never mixes its files with those of an earlier recording.
    ///
    /// `cam0` is the left camera, `cam1` the right one; both run at `rate_hz` (hertz, written to
    /// their `sensor.yaml`). With `imu`, `mav0/imu0/sensor.yaml` and `data.csv` are written too.
    /// Every `sensor.yaml` is read back once written, so a calibration that the reader would
    /// refuse (a `T_BS` that is not rigid, a zero size) is refused here.
    pub fn create(
        dir: &Path,
        cam0: &PinholeCamera,
        cam1: &PinholeCamera,
        rate_hz: f64,
        imu: Option<&ImuInfo>,
    ) -> Result<Self> {
        positive_rate("rate_hz", rate_hz)?;
        if let Some(info) = imu {
            positive_rate("imu.rate_hz", info.rate_hz)?;
        }
        create_dir_all(dir)?;
        let mav0 = dir.join("mav0");
        std::fs::create_dir(&mav0).map_err(|e| {
            let message = if e.kind() == std::io::ErrorKind::AlreadyExists {
                format!("{e}; RecordingWriter does not overwrite an existing recording")
            } else {
                e.to_string()
            };
            Error::io(&mav0, std::io::Error::new(e.kind(), message))
        })?;

        let camera = |index: usize, sensor: &PinholeCamera| -> Result<CameraStream> {
            let name = cam_name(index)?;
            let cam_dir = mav0.join(name);
            let data_dir = cam_dir.join("data");
            create_dir_all(&data_dir)?;
            let yaml = cam_dir.join("sensor.yaml");
            let side = if index == 0 { "left" } else { "right" };
            write_camera_yaml(
                &yaml,
                sensor,
                rate_hz,
                &format!("aerograsp {name} ({side})"),
            )?;
            if read_camera_yaml(&yaml)? != (sensor.clone(), rate_hz) {
                return Err(Error::calib(&yaml, 0, "does not read back as written"));
            }
            Ok(CameraStream {
                data_dir,
                csv: Csv::create(cam_dir.join("data.csv"), CAMERA_CSV_HEADER)?,
                width: sensor.width,
                height: sensor.height,
            })
        };
        let cams = [camera(0, cam0)?, camera(1, cam1)?];

        let imu = match imu {
            None => None,
            Some(info) => {
                let imu_dir = mav0.join("imu0");
                create_dir_all(&imu_dir)?;
                let yaml = imu_dir.join("sensor.yaml");
                write_imu_yaml(&yaml, info, "aerograsp imu0")?;
                if read_imu_yaml(&yaml)? != *info {
                    return Err(Error::calib(&yaml, 0, "does not read back as written"));
                }
                Some(Csv::create(imu_dir.join("data.csv"), IMU_CSV_HEADER)?)
            }
        };

        Ok(RecordingWriter {
            root: dir.to_path_buf(),
            mav0,
            cams,
            imu,
            orientation: None,
            ground_truth: None,
            deferred: None,
        })
    }

    /// The folder that contains `mav0/`.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Saves `img` as `mav0/cam<cam>/data/<t_ns>.png` and appends its row to that camera's
    /// `data.csv`. `cam` is 0 (left) or 1 (right); the image must have the camera's resolution,
    /// and `t_ns` (nanoseconds) must be after that camera's previous frame.
    pub fn write_frame(&mut self, cam: usize, t_ns: i64, img: &GrayImage) -> Result<()> {
        let name = cam_name(cam)?;
        let stream = &mut self.cams[cam];
        if (img.width(), img.height()) != (stream.width, stream.height) {
            return Err(Error::param(
                "img",
                format!(
                    "{}x{} image for {name}, whose resolution is {}x{}",
                    img.width(),
                    img.height(),
                    stream.width,
                    stream.height
                ),
            ));
        }
        stream.csv.check_time(t_ns, true)?;
        let file = format!("{t_ns}.png");
        crate::formats::image::save_gray(img, &stream.data_dir.join(&file))?;
        stream.csv.write_line(&format!("{t_ns},{file}"))?;
        stream.csv.last_t = Some(t_ns);
        Ok(())
    }

    fn defer(&mut self, result: Result<()>) {
        if let Err(e) = result {
            self.deferred.get_or_insert(e);
        }
    }

    /// Appends an IMU sample to `mav0/imu0/data.csv` (gyro then accelerometer, EuRoC's column
    /// order). Needs the writer to have been created with IMU information; errors are reported
    /// by [`Self::finish`].
    pub fn write_imu(&mut self, s: &ImuSample) {
        let result = match self.imu.as_mut() {
            None => Err(Error::param(
                "imu",
                "IMU sample written, but the RecordingWriter was created without ImuInfo",
            )),
            Some(csv) => {
                let [gx, gy, gz] = s.gyro;
                let [ax, ay, az] = s.accel;
                csv.write_row("imu", s.t_ns, &[gx, gy, gz, ax, ay, az])
            }
        };
        self.defer(result);
    }

    /// Appends an orientation estimate to `mav0/imu0/orientation.csv` (created by the first
    /// call); errors are reported by [`Self::finish`].
    pub fn write_orientation(&mut self, o: &Orientation) {
        let result = Self::lazy_csv(
            &mut self.orientation,
            &self.mav0.join("imu0"),
            "orientation.csv",
            ORIENTATION_CSV_HEADER,
        )
        .and_then(|csv| csv.write_row("orientation", o.t_ns, &o.q_wxyz));
        self.defer(result);
    }

    /// Appends a ground-truth state to `mav0/state_groundtruth_estimate0/data.csv` (created by
    /// the first call) in EuRoC's column order; errors are reported by [`Self::finish`].
    pub fn write_ground_truth(&mut self, g: &GroundTruth) {
        let mut values = [0.0; 16];
        values[0..3].copy_from_slice(&g.position);
        values[3..7].copy_from_slice(&g.q_wxyz);
        values[7..10].copy_from_slice(&g.velocity);
        values[10..13].copy_from_slice(&g.gyro_bias);
        values[13..16].copy_from_slice(&g.accel_bias);
        let result = Self::lazy_csv(
            &mut self.ground_truth,
            &self.mav0.join("state_groundtruth_estimate0"),
            "data.csv",
            GROUND_TRUTH_CSV_HEADER,
        )
        .and_then(|csv| csv.write_row("ground_truth", g.t_ns, &values));
        self.defer(result);
    }

    fn lazy_csv<'a>(
        slot: &'a mut Option<Csv>,
        dir: &Path,
        file: &str,
        header: &str,
    ) -> Result<&'a mut Csv> {
        if slot.is_none() {
            create_dir_all(dir)?;
            *slot = Some(Csv::create(dir.join(file), header)?);
        }
        slot.as_mut()
            .ok_or_else(|| Error::param("csv", "internal: CSV file not open"))
    }

    /// Writes `mav0/objects0/objects.json` (`{"objects": [...]}`, world frame, metres), replacing
    /// an earlier call's. Ids must be unique and every number finite.
    pub fn write_objects(&mut self, objects: &[ObjectTruth]) -> Result<()> {
        for (i, o) in objects.iter().enumerate() {
            if objects[..i].iter().any(|p| p.id == o.id) {
                return Err(Error::param(
                    "objects",
                    format!("id {} is used twice", o.id),
                ));
            }
            let numbers = o
                .position
                .iter()
                .chain(&o.orientation)
                .chain(&o.size)
                .chain(&o.dominant_axis);
            if numbers.clone().any(|v| !v.is_finite()) {
                return Err(Error::param(
                    "objects",
                    format!("object {} ({}) holds a non-finite number", o.id, o.name),
                ));
            }
        }
        let dir = self.mav0.join("objects0");
        create_dir_all(&dir)?;
        let path = dir.join("objects.json");
        // One object per line: `{"objects": [\n    {...},\n    {...}\n  ]}`.
        let mut lines = Vec::with_capacity(objects.len());
        for o in objects {
            lines.push(
                serde_json::to_string(o).map_err(|e| Error::io(&path, std::io::Error::other(e)))?,
            );
        }
        let text = if lines.is_empty() {
            "{\n  \"objects\": []\n}\n".to_string()
        } else {
            format!(
                "{{\n  \"objects\": [\n    {}\n  ]\n}}\n",
                lines.join(",\n    ")
            )
        };
        std::fs::write(&path, text).map_err(|e| Error::io(&path, e))
    }

    /// Flushes every CSV file and returns the first error met by the calls that could not
    /// return one, or else the first flush error.
    pub fn finish(mut self) -> Result<()> {
        let mut first: Option<Error> = self.deferred.take();
        let [c0, c1] = &mut self.cams;
        let csvs = [
            Some(&mut c0.csv),
            Some(&mut c1.csv),
            self.imu.as_mut(),
            self.orientation.as_mut(),
            self.ground_truth.as_mut(),
        ];
        for csv in csvs.into_iter().flatten() {
            if let Err(e) = csv.flush() {
                first.get_or_insert(e);
            }
        }
        match first {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }
}
