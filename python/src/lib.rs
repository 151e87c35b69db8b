//! Python bindings of aerograsp: `aerograsp.Pipeline` (the on-board loop) and the stages on
//! numpy arrays, with the CLI's defaults and backends. Every function releases the GIL while
//! it computes.
#![deny(missing_docs)]

use std::path::Path;
use std::sync::Mutex;

use ag::fallback::GrayImage;
use ag::formats::euroc::{imu_to_body, parse_imu_yaml};
use ag::formats::kalibr::parse_kalibr_pair;
use ag::formats::results::{object_records, objects_json, report_json};
use ag::formats::Calibration;
use ag::geometry::PointCloud;
use ag::pipeline::{Config, ImuSample};
use ag::stages::clusters::{euclidean_clusters, ClusterParams};
use ag::stages::corners::{self, CornerParams};
use ag::stages::icp::{self, IcpMode, IcpParams};
use ag::stages::outliers::{remove_outliers as remove, OutlierParams};
use ag::stages::plane::{ransac_plane, PlaneParams};
use ag::stages::rectify::Rectifier;
use ag::stages::stereo::{self, MatchParams};
use ag::{Backend, Engine, Error};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray2, PyReadonlyArrayDyn};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;

pyo3::create_exception!(
    aerograsp,
    AerograspError,
    pyo3::exceptions::PyException,
    "An aerograsp computation failed (a GPU fault, a file that cannot be read, ...)."
);

/// A library error as a Python exception: bad parameters, sizes and inputs a kernel refuses
/// are `ValueError`, the rest `aerograsp.AerograspError`.
fn py_err(e: Error) -> PyErr {
    match e {
        Error::InvalidParameter { .. } | Error::SizeMismatch { .. } | Error::Kernel(_) => {
            PyValueError::new_err(e.to_string())
        }
        other => AerograspError::new_err(other.to_string()),
    }
}

fn engine(backend: &str) -> PyResult<Engine> {
    let b: Backend = backend.parse().map_err(py_err)?;
    Engine::new(b).map_err(py_err)
}

/// An 8-bit image from numpy: `(H, W)` grey or `(H, W, 3)` RGB (converted with OpenCV's
/// weights, as the CLI converts colour files).
fn gray(image: &Bound<'_, PyAny>, what: &str) -> PyResult<GrayImage> {
    let a: PyReadonlyArrayDyn<'_, u8> = image.extract().map_err(|_| {
        PyTypeError::new_err(format!(
            "{what}: a numpy uint8 array of shape (H, W) or (H, W, 3) is needed"
        ))
    })?;
    let v = a.as_array();
    let shape = v.shape().to_vec();
    let (h, w, ch) = match shape[..] {
        [h, w] => (h, w, 1),
        [h, w, 3] => (h, w, 3),
        _ => {
            return Err(PyValueError::new_err(format!(
                "{what}: shape {shape:?}, not (H, W) or (H, W, 3)"
            )))
        }
    };
    let (w32, h32) = match (u32::try_from(w), u32::try_from(h)) {
        (Ok(w), Ok(h)) if w > 0 && h > 0 => (w, h),
        _ => {
            return Err(PyValueError::new_err(format!(
                "{what}: {w}x{h} pixels is not a usable size"
            )))
        }
    };
    // Row-major whatever the array's strides.
    let bytes: Vec<u8> = v.iter().copied().collect();
    let img = if ch == 1 {
        GrayImage::new(w32, h32, bytes)
    } else {
        GrayImage::from_rgb8(w32, h32, &bytes)
    };
    img.map_err(|e| PyValueError::new_err(format!("{what}: {e}")))
}

/// An `(N, 3)` float array (float32 or float64) as points.
fn points(a: &Bound<'_, PyAny>, what: &str) -> PyResult<Vec<[f32; 3]>> {
    let bad = || {
        PyTypeError::new_err(format!(
            "{what}: a numpy float array of shape (N, 3) is needed"
        ))
    };
    let rows: Vec<[f32; 3]> = if let Ok(x) = a.extract::<PyReadonlyArray2<'_, f32>>() {
        let v = x.as_array();
        if v.ncols() != 3 {
            return Err(bad());
        }
        v.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect()
    } else if let Ok(x) = a.extract::<PyReadonlyArray2<'_, f64>>() {
        let v = x.as_array();
        if v.ncols() != 3 {
            return Err(bad());
        }
        v.rows()
            .into_iter()
            .map(|r| [r[0] as f32, r[1] as f32, r[2] as f32])
            .collect()
    } else {
        return Err(bad());
    };
    Ok(rows)
}

fn rows_array<const N: usize>(py: Python<'_>, rows: Vec<[f64; N]>) -> Bound<'_, PyArray2<f64>> {
    let n = rows.len();
    let flat: Vec<f64> = rows.into_iter().flatten().collect();
    Array2::from_shape_vec((n, N), flat)
        .unwrap_or_else(|_| Array2::zeros((0, N)))
        .into_pyarray(py)
}

fn indices(py: Python<'_>, v: Vec<usize>) -> Bound<'_, PyArray1<u64>> {
    v.into_iter()
        .map(|i| i as u64)
        .collect::<Vec<u64>>()
        .into_pyarray(py)
}

fn json_loads<'py>(py: Python<'py>, text: &str) -> PyResult<Bound<'py, PyAny>> {
    py.import("json")?.call_method1("loads", (text,))
}

/// The on-board pipeline: push IMU samples and stereo pairs, get one report (a dict, the
/// fields of `frames.jsonl`) per pair, and the candidates as `objects.json` holds them.
///
/// `config` is the text of a configuration file (`aerograsp config --default`) or None for
/// the defaults; `backend` is "auto", "cpu" or "gpu". The calibration (the cameras'
/// `sensor.yaml` texts) comes before the first push.
#[pyclass(module = "aerograsp")]
struct Pipeline {
    inner: Mutex<State>,
}

struct State {
    config: Config,
    backend: Backend,
    engine: Option<Engine>,
    pipeline: Option<ag::pipeline::Pipeline>,
    imu_t_bs: Option<nalgebra::Matrix4<f64>>,
    pushed: bool,
}

fn locked(p: &Pipeline) -> PyResult<std::sync::MutexGuard<'_, State>> {
    p.inner
        .lock()
        .map_err(|_| AerograspError::new_err("an earlier call panicked; make a new Pipeline"))
}

fn no_calibration() -> PyErr {
    PyRuntimeError::new_err("no calibration: call set_calibration(left_yaml, right_yaml) first")
}

#[pymethods]
impl Pipeline {
    #[new]
    #[pyo3(signature = (config=None, backend="auto"))]
    fn new(py: Python<'_>, config: Option<&str>, backend: &str) -> PyResult<Self> {
        let config = match config {
            Some(t) => Config::from_toml(t).map_err(py_err)?,
            None => Config::default(),
        };
        let b: Backend = backend.parse().map_err(py_err)?;
        let engine = py.detach(|| Engine::new(b)).map_err(py_err)?;
        Ok(Pipeline {
            inner: Mutex::new(State {
                config,
                backend: b,
                engine: Some(engine),
                pipeline: None,
                imu_t_bs: None,
                pushed: false,
            }),
        })
    }

    /// Sets the stereo calibration from the texts of the left and right cameras' EuRoC /
    /// Kalibr `sensor.yaml`; before the first push.
    fn set_calibration(&self, py: Python<'_>, left_yaml: &str, right_yaml: &str) -> PyResult<()> {
        let mut s = locked(self)?;
        if s.pushed {
            return Err(PyRuntimeError::new_err(
                "the calibration is set before the first push, not after",
            ));
        }
        let calibration = parse_kalibr_pair(
            Path::new("left sensor.yaml"),
            left_yaml,
            Path::new("right sensor.yaml"),
            right_yaml,
        )
        .map_err(py_err)?;
        let engine = match s.engine.take() {
            Some(e) => e,
            None => {
                let b = s.backend;
                py.detach(|| Engine::new(b)).map_err(py_err)?
            }
        };
        let config = s.config.clone();
        let p = py
            .detach(|| ag::pipeline::Pipeline::with_engine(config, engine, &calibration))
            .map_err(py_err)?;
        s.pipeline = Some(p);
        Ok(())
    }

    /// Sets the IMU's mounting from its EuRoC `sensor.yaml` text (`T_BS`): gyro and
    /// accelerometer vectors are rotated into the body frame from then on. None: the IMU is
    /// the body frame.
    #[pyo3(signature = (imu_yaml=None))]
    fn set_imu_calibration(&self, imu_yaml: Option<&str>) -> PyResult<()> {
        let mut s = locked(self)?;
        s.imu_t_bs = match imu_yaml {
            None => None,
            Some(t) => Some(
                parse_imu_yaml(t, Path::new("imu sensor.yaml"))
                    .map_err(py_err)?
                    .t_bs,
            ),
        };
        Ok(())
    }

    /// Compute threads for the matching (1 to 256); the reports are the same for any count.
    fn set_threads(&self, threads: usize) -> PyResult<()> {
        let mut s = locked(self)?;
        let p = s.pipeline.as_mut().ok_or_else(no_calibration)?;
        p.set_threads(threads).map_err(py_err)
    }

    /// Pushes one IMU sample: time (ns), body-frame angular velocity (rad/s) and specific
    /// force (m/s²), and optionally the IMU's attitude (world ← body, w, x, y, z).
    #[pyo3(signature = (t_ns, gyro, accel, q_wxyz=None))]
    fn push_imu(
        &self,
        t_ns: i64,
        gyro: [f64; 3],
        accel: [f64; 3],
        q_wxyz: Option<[f64; 4]>,
    ) -> PyResult<()> {
        let mut s = locked(self)?;
        let (gyro, accel) = match &s.imu_t_bs {
            Some(t) => (imu_to_body(t, gyro), imu_to_body(t, accel)),
            None => (gyro, accel),
        };
        let all = gyro.iter().chain(&accel).chain(q_wxyz.iter().flatten());
        if all.into_iter().any(|v| !v.is_finite()) {
            return Err(PyValueError::new_err("an IMU value is not finite"));
        }
        s.pushed = true;
        let p = s.pipeline.as_mut().ok_or_else(no_calibration)?;
        p.push_imu(ImuSample {
            t_ns,
            gyro,
            accel,
            orientation: q_wxyz,
        })
        .map_err(py_err)
    }

    /// Gives the gyro readings (body frame, rad/s, one [x, y, z] per time in `t_ns`) of IMU
    /// samples not yet pushed, after the latest one and in time order, before the next
    /// `push_stereo`: in flight its right camera then turns by the gyro's integral between the
    /// captures (`Pipeline::push_gyro_ahead`). `aerograsp run` gives those up to 50 ms past
    /// the pair's later capture.
    fn push_gyro_ahead(&self, t_ns: Vec<i64>, gyro: Vec<[f64; 3]>) -> PyResult<()> {
        if t_ns.len() != gyro.len() {
            return Err(PyValueError::new_err(format!(
                "{} times and {} gyro readings",
                t_ns.len(),
                gyro.len()
            )));
        }
        let mut s = locked(self)?;
        let t_bs = s.imu_t_bs;
        let samples: Vec<ImuSample> = t_ns
            .iter()
            .zip(&gyro)
            .map(|(&t_ns, &g)| ImuSample {
                t_ns,
                gyro: match &t_bs {
                    Some(t) => imu_to_body(t, g),
                    None => g,
                },
                accel: [0.0; 3],
                orientation: None,
            })
            .collect();
        let p = s.pipeline.as_mut().ok_or_else(no_calibration)?;
        p.push_gyro_ahead(&samples).map_err(py_err)
    }

    /// Processes one stereo pair (uint8 arrays, (H, W) grey or (H, W, 3) RGB, the
    /// calibration's size) taken at `t_left` and `t_right` (ns); returns the report as a dict.
    fn push_stereo<'py>(
        &self,
        py: Python<'py>,
        left: &Bound<'py, PyAny>,
        right: &Bound<'py, PyAny>,
        t_left: i64,
        t_right: i64,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (l, r) = (gray(left, "left")?, gray(right, "right")?);
        let mut s = locked(self)?;
        let state = &mut *s;
        let p = state.pipeline.as_mut().ok_or_else(no_calibration)?;
        state.pushed = true;
        let text = py.detach(|| report_json(&p.push_stereo(&l, &r, t_left, t_right)?));
        json_loads(py, &text.map_err(py_err)?)
    }

    /// The current candidates as `objects.json` holds them (a dict: `frame`, `objects`).
    fn objects<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let s = locked(self)?;
        let records = s
            .pipeline
            .as_ref()
            .map(|p| object_records(p.candidates()))
            .unwrap_or_default();
        json_loads(py, &objects_json(&records).map_err(py_err)?)
    }

    /// What computes: "cpu" or the GPU adapter.
    #[getter]
    fn backend(&self) -> PyResult<String> {
        let s = locked(self)?;
        Ok(match (&s.pipeline, &s.engine) {
            (Some(p), _) => p.backend_description(),
            (None, Some(e)) => e.description(),
            (None, None) => String::new(),
        })
    }
}

/// The detector's parameters from the keywords (no region of interest).
fn corner_params(
    max_corners: usize,
    quality: f64,
    min_distance: f64,
    block_size: u32,
) -> CornerParams {
    CornerParams {
        max_corners,
        quality,
        min_distance,
        block_size,
        roi: None,
    }
}

/// Shi–Tomasi corners of an 8-bit image, as `aerograsp corners` finds them: an `(N, 3)` float64
/// array of `x, y, score` (the minimal eigenvalue), strongest first.
#[pyfunction(name = "corners")]
#[pyo3(signature = (image, max_corners=2000, quality=0.01, min_distance=5.0, block_size=5, backend="auto"))]
fn corners_py<'py>(
    py: Python<'py>,
    image: &Bound<'py, PyAny>,
    max_corners: usize,
    quality: f64,
    min_distance: f64,
    block_size: u32,
    backend: &str,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let img = gray(image, "image")?;
    let params = corner_params(max_corners, quality, min_distance, block_size);
    let mut e = engine(backend)?;
    let found = py
        .detach(|| corners::detect(&mut e, &img, None, &params))
        .map_err(py_err)?;
    let rows = found
        .iter()
        .map(|c| [f64::from(c.x), f64::from(c.y), params.eigenvalue(c.score)])
        .collect();
    Ok(rows_array(py, rows))
}

/// Corners of the left image matched along the epipolar line in the right one and
/// triangulated, as `aerograsp match` does: `calib` is a Middlebury `calib.txt` (rectified
/// images) or, with `right_calib`, the left and right `sensor.yaml`; `max_depth` None is no
/// limit. Returns an `(N, 7)`
/// float64 array of `x, y, disparity, score, X, Y, Z` (rectified left camera, metres).
#[pyfunction(name = "match")]
#[pyo3(signature = (left, right, calib, right_calib=None, min_disparity=50, max_disparity=300,
    template=11, max_score=0.01, uniqueness=10, lr_check=true, lr_tolerance=1, min_depth=0.0,
    max_depth=None, max_corners=2000, quality=0.01, min_distance=5.0, block_size=5,
    backend="auto"))]
#[expect(clippy::too_many_arguments, reason = "the CLI's options, as keywords")]
fn match_corners<'py>(
    py: Python<'py>,
    left: &Bound<'py, PyAny>,
    right: &Bound<'py, PyAny>,
    calib: &str,
    right_calib: Option<&str>,
    min_disparity: i32,
    max_disparity: i32,
    template: u32,
    max_score: f64,
    uniqueness: u32,
    lr_check: bool,
    lr_tolerance: u32,
    min_depth: f64,
    max_depth: Option<f64>,
    max_corners: usize,
    quality: f64,
    min_distance: f64,
    block_size: u32,
    backend: &str,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (l, r) = (gray(left, "left")?, gray(right, "right")?);
    if (l.width(), l.height()) != (r.width(), r.height()) {
        return Err(py_err(Error::size_mismatch(
            (r.width(), r.height()),
            (l.width(), l.height()),
        )));
    }
    let cal = Calibration::load(Path::new(calib), right_calib.map(Path::new)).map_err(py_err)?;
    let detector = corner_params(max_corners, quality, min_distance, block_size);
    let match_params = MatchParams {
        template,
        min_disparity,
        max_disparity,
        max_score,
        uniqueness,
        lr_check,
        lr_tolerance,
        min_depth,
        max_depth: max_depth.unwrap_or(f64::INFINITY),
    };
    let mut e = engine(backend)?;
    let matches = py
        .detach(|| {
            let (l, r, geometry) = match &cal {
                Calibration::Rectified(g) => (l, r, *g),
                Calibration::Stereo(s) => {
                    if (s.left.width, s.left.height) != (l.width(), l.height()) {
                        return Err(Error::size_mismatch(
                            (l.width(), l.height()),
                            (s.left.width, s.left.height),
                        ));
                    }
                    let rect = s.rectify()?;
                    let (l, r) = Rectifier::new(&e, &rect)?.rectify_pair(&l, &r)?;
                    (l, r, rect.rectified)
                }
            };
            let found = corners::detect(&mut e, &l, None, &detector)?;
            stereo::match_corners(&mut e, &l, &r, &found, &match_params, &geometry)
        })
        .map_err(py_err)?;
    let rows = matches
        .iter()
        .map(|m| {
            [
                f64::from(m.x),
                f64::from(m.y),
                m.disparity,
                m.score,
                m.point[0],
                m.point[1],
                m.point[2],
            ]
        })
        .collect();
    Ok(rows_array(py, rows))
}

/// Voxel-grid centroids of `(N, 3)` points, as `aerograsp voxel`: an `(M, 3)` float64 array in
/// the order of the voxels' keys.
#[pyfunction]
#[pyo3(signature = (points, leaf=0.005, backend="auto"))]
fn voxelize<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    leaf: f64,
    backend: &str,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let pts = self::points(points, "points")?;
    let mut e = engine(backend)?;
    let voxels = py.detach(|| e.voxelize(&pts, leaf)).map_err(py_err)?;
    Ok(rows_array(py, voxels.iter().map(|v| v.centroid).collect()))
}

/// Point-to-point ICP of `source` onto `target` (`(N, 3)` arrays) from `init` (4x4, None: the
/// identity), as `aerograsp icp`: returns `(transform 4x4, fitness, iterations, converged)`.
#[pyfunction(name = "icp")]
#[pyo3(signature = (source, target, max_correspondence=0.1, iterations=30, init=None,
    epsilon=1e-8, rotation_epsilon=1.5e-12, translation_only=false,
    backend="auto"))]
#[expect(clippy::too_many_arguments, reason = "the CLI's options, as keywords")]
fn icp_py<'py>(
    py: Python<'py>,
    source: &Bound<'py, PyAny>,
    target: &Bound<'py, PyAny>,
    max_correspondence: f64,
    iterations: usize,
    init: Option<PyReadonlyArray2<'py, f64>>,
    epsilon: f64,
    rotation_epsilon: f64,
    translation_only: bool,
    backend: &str,
) -> PyResult<(Bound<'py, PyArray2<f64>>, f64, usize, bool)> {
    let (src, tgt) = (points(source, "source")?, points(target, "target")?);
    let init = match init {
        None => nalgebra::Matrix4::identity(),
        Some(a) => {
            let v = a.as_array();
            if v.shape() != [4, 4] {
                return Err(PyValueError::new_err(format!(
                    "init: shape {:?}, not (4, 4)",
                    v.shape()
                )));
            }
            nalgebra::Matrix4::from_fn(|i, j| v[[i, j]])
        }
    };
    let params = IcpParams {
        max_correspondence,
        iterations,
        epsilon,
        rotation_epsilon,
        mode: if translation_only {
            IcpMode::TranslationOnly
        } else {
            IcpMode::Rigid
        },
        ..IcpParams::default()
    };
    let mut e = engine(backend)?;
    let r = py
        .detach(|| {
            icp::check_map(&tgt, &params)?;
            icp::align(&mut e, &src, &tgt, &init, &params)
        })
        .map_err(py_err)?;
    let m: Vec<[f64; 4]> = (0..4)
        .map(|i| [0, 1, 2, 3].map(|j| r.transform[(i, j)]))
        .collect();
    Ok((rows_array(py, m), r.fitness, r.iterations, r.converged))
}

/// Points and their indices in the input.
type PointsAndIndices<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<u64>>);

/// Statistical outlier removal, as `aerograsp outliers`: returns `(kept points (K, 3),
/// their indices)`.
#[pyfunction]
#[pyo3(signature = (points, mean_k=20, std_dev=2.0))]
fn remove_outliers<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    mean_k: usize,
    std_dev: f64,
) -> PyResult<PointsAndIndices<'py>> {
    let cloud = PointCloud::new(self::points(points, "points")?);
    let params = OutlierParams {
        mean_k,
        std_dev_mul: std_dev,
    };
    let (kept, idx) = py.detach(|| remove(&cloud, &params)).map_err(py_err)?;
    let rows = kept.points.iter().map(|p| p.map(f64::from)).collect();
    Ok((rows_array(py, rows), indices(py, idx)))
}

/// RANSAC plane, as `aerograsp plane`: returns `([a, b, c, d], inlier indices)` with
/// `a x + b y + c z + d = 0` and a unit normal.
#[pyfunction]
#[pyo3(signature = (points, threshold=0.01, iterations=1000, probability=1.0, seed=1,
    normal=None, angle=10.0))]
#[expect(clippy::too_many_arguments, reason = "the CLI's options, as keywords")]
fn segment_plane<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    threshold: f64,
    iterations: usize,
    probability: f64,
    seed: u64,
    normal: Option<[f64; 3]>,
    angle: f64,
) -> PyResult<([f64; 4], Bound<'py, PyArray1<u64>>)> {
    let cloud = PointCloud::new(self::points(points, "points")?);
    let params = PlaneParams {
        threshold,
        iterations,
        probability,
        seed,
        expected_normal: normal,
        angle_tolerance_deg: angle,
    };
    let m = py
        .detach(|| ransac_plane(&cloud, &params))
        .map_err(py_err)?;
    let [a, b, c] = m.normal;
    Ok(([a, b, c, m.d], indices(py, m.inliers)))
}

/// Euclidean clusters, as `aerograsp cluster`: a list of index arrays, largest first.
#[pyfunction]
#[pyo3(signature = (points, tolerance=0.035, min_size=15, max_size=5000))]
fn cluster<'py>(
    py: Python<'py>,
    points: &Bound<'py, PyAny>,
    tolerance: f64,
    min_size: usize,
    max_size: usize,
) -> PyResult<Vec<Bound<'py, PyArray1<u64>>>> {
    let cloud = PointCloud::new(self::points(points, "points")?);
    let params = ClusterParams {
        tolerance,
        min_size,
        max_size,
    };
    let c = py
        .detach(|| euclidean_clusters(&cloud, &params))
        .map_err(py_err)?;
    Ok(c.into_iter().map(|v| indices(py, v)).collect())
}

/// An image file (PNG, JPEG, PNM, BMP, TIFF) as an `(H, W)` uint8 grey array, as the CLI
/// reads images.
#[pyfunction]
fn load_gray<'py>(py: Python<'py>, path: &str) -> PyResult<Bound<'py, PyArray2<u8>>> {
    let img = py
        .detach(|| ag::formats::image::load_gray(Path::new(path)))
        .map_err(py_err)?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    Array2::from_shape_vec((h, w), img.data().to_vec())
        .map(|a| a.into_pyarray(py))
        .map_err(|e| AerograspError::new_err(e.to_string()))
}

/// A point cloud file (PLY or PCD, ASCII or binary) as an `(N, 3)` float32 array; points with
/// a NaN or infinite coordinate are dropped, as the CLI drops them.
#[pyfunction]
fn read_points<'py>(py: Python<'py>, path: &str) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let mut cloud = py
        .detach(|| ag::formats::cloud::read_cloud(Path::new(path)))
        .map_err(py_err)?;
    cloud.retain_finite();
    let n = cloud.len();
    let flat: Vec<f32> = cloud.points.into_iter().flatten().collect();
    Array2::from_shape_vec((n, 3), flat)
        .map(|a| a.into_pyarray(py))
        .map_err(|e| AerograspError::new_err(e.to_string()))
}

/// The library's defaults of the stage functions' keywords, for checking the signatures.
#[pyfunction]
fn _library_defaults(py: Python<'_>) -> PyResult<Bound<'_, PyAny>> {
    let c = CornerParams::default();
    let m = MatchParams::default();
    let i = IcpParams::default();
    let o = OutlierParams::default();
    let p = PlaneParams::default();
    let k = ClusterParams::default();
    let corner = serde_json::json!({
        "max_corners": c.max_corners, "quality": c.quality,
        "min_distance": c.min_distance, "block_size": c.block_size,
    });
    let mut matching = corner.clone();
    if let Some(obj) = matching.as_object_mut() {
        for (key, v) in [
            ("min_disparity", serde_json::json!(m.min_disparity)),
            ("max_disparity", serde_json::json!(m.max_disparity)),
            ("template", serde_json::json!(m.template)),
            ("max_score", serde_json::json!(m.max_score)),
            ("uniqueness", serde_json::json!(m.uniqueness)),
            ("lr_check", serde_json::json!(m.lr_check)),
            ("lr_tolerance", serde_json::json!(m.lr_tolerance)),
            ("min_depth", serde_json::json!(m.min_depth)),
            // None for no limit (JSON has no infinity).
            (
                "max_depth",
                serde_json::json!(m.max_depth.is_finite().then_some(m.max_depth)),
            ),
        ] {
            obj.insert(key.into(), v);
        }
    }
    let all = serde_json::json!({
        "corners": corner,
        "match": matching,
        "icp": {
            "max_correspondence": i.max_correspondence, "iterations": i.iterations,
            "epsilon": i.epsilon, "rotation_epsilon": i.rotation_epsilon,
        },
        "remove_outliers": {"mean_k": o.mean_k, "std_dev": o.std_dev_mul},
        "segment_plane": {
            "threshold": p.threshold, "iterations": p.iterations,
            "probability": p.probability, "seed": p.seed, "angle": p.angle_tolerance_deg,
        },
        "cluster": {"tolerance": k.tolerance, "min_size": k.min_size, "max_size": k.max_size},
    });
    json_loads(py, &all.to_string())
}

/// aerograsp: object extraction for aerial manipulation with low-cost unsynchronised stereo
/// (Ramon Soria et al., Sensors 2016). `Pipeline` runs the on-board loop; the stage functions
/// work on numpy arrays with the CLI's defaults; `backend` is "auto", "cpu" or "gpu" with
/// identical results.
#[pymodule(name = "aerograsp")]
fn aerograsp_module(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("AerograspError", m.py().get_type::<AerograspError>())?;
    m.add_class::<Pipeline>()?;
    m.add_function(wrap_pyfunction!(corners_py, m)?)?;
    m.add_function(wrap_pyfunction!(match_corners, m)?)?;
    m.add_function(wrap_pyfunction!(voxelize, m)?)?;
    m.add_function(wrap_pyfunction!(icp_py, m)?)?;
    m.add_function(wrap_pyfunction!(remove_outliers, m)?)?;
    m.add_function(wrap_pyfunction!(segment_plane, m)?)?;
    m.add_function(wrap_pyfunction!(cluster, m)?)?;
    m.add_function(wrap_pyfunction!(load_gray, m)?)?;
    m.add_function(wrap_pyfunction!(read_points, m)?)?;
    m.add_function(wrap_pyfunction!(_library_defaults, m)?)?;
    Ok(())
}
