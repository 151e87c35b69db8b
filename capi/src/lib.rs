//! The C ABI of aerograsp: the on-board pipeline ([`aerograsp::pipeline::Pipeline`]) for C and
//! C++ flight stacks. The header is `include/aerograsp.h` (generated from this file by
//! cbindgen; `tests/header.rs` checks that the committed one is current).
//!
//! # Use
//!
//! ```c
//! AgPipeline *p = ag_pipeline_new(NULL, "auto");            /* default configuration */
//! ag_pipeline_set_calibration(p, left_yaml, right_yaml);     /* EuRoC / Kalibr sensor.yaml texts */
//! ag_push_imu(p, t_ns, gyro, accel, q_wxyz);                 /* each IMU sample, in time order */
//! ag_push_stereo(p, t_l, t_r, left, right, w, h, stride, 1); /* each pair, after its IMU samples */
//! puts(ag_report_json(p));                                   /* the frame's report */
//! puts(ag_objects_json(p));                                  /* the candidates, as objects.json */
//! ag_pipeline_free(p);
//! ```
//!
//! # Errors
//!
//! Functions returning `int` return [`AG_OK`] (0) or a negative `AG_ERR_*` code; those returning
//! a pointer return NULL on error. Either way [`ag_last_error`] then gives the reason as one
//! line. Every call clears the thread's last error first, so after a success it is NULL.
//! No panic crosses the boundary: one is caught, reported as [`AG_ERR_INTERNAL`] (a bug), and
//! the pipeline it happened in refuses further pushes (free it).
//!
//! # Threads
//!
//! An `AgPipeline` belongs to one thread at a time: it may move between threads, but two calls
//! on the same pipeline must never run at once (calls on different pipelines may). The last
//! error is per thread. [`ag_version`] and [`ag_last_error`] may be called from any thread.
#![deny(missing_docs)]

use std::cell::RefCell;
use std::ffi::{c_char, c_int, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

use aerograsp::fallback::GrayImage;
use aerograsp::formats::euroc::{imu_to_body, parse_imu_yaml};
use aerograsp::formats::image::load_gray;
use aerograsp::formats::kalibr::parse_kalibr_pair;
use aerograsp::formats::results::{object_records, objects_json, report_json};
use aerograsp::pipeline::{Config, ImuSample, Pipeline};
use aerograsp::{Backend, Engine};

/// Success.
pub const AG_OK: c_int = 0;
/// A pointer that must not be NULL was NULL.
pub const AG_ERR_NULL: c_int = -1;
/// An argument is invalid: a size, a channel count, a non-finite number, text that is not
/// UTF-8, a configuration or calibration that does not parse.
pub const AG_ERR_INVALID: c_int = -2;
/// The call does not fit the pipeline's state: no calibration yet, a calibration after the
/// first push, or a pipeline that an internal error left unusable.
pub const AG_ERR_STATE: c_int = -3;
/// The pipeline refused the input or failed on it (a sample or pair out of time order, a GPU
/// fault that could not be recovered from, ...); the message says which.
pub const AG_ERR_PIPELINE: c_int = -4;
/// An internal error (a bug in aerograsp, caught before it crossed the boundary).
pub const AG_ERR_INTERNAL: c_int = -5;

/// Largest number of compute threads [`ag_pipeline_set_threads`] takes.
pub const AG_MAX_THREADS: u32 = 256;

/// An on-board pipeline: configuration, compute engine, and (once calibrated) the per-frame
/// loop with its map, filter and candidates. Opaque to C.
pub struct AgPipeline {
    config: Config,
    backend_choice: Backend,
    /// The engine until the calibration moves it into the pipeline.
    engine: Option<Engine>,
    threads: usize,
    /// The IMU's pose on the body (`T_BS`), when not the identity.
    imu_t_bs: Option<nalgebra::Matrix4<f64>>,
    pipeline: Option<Pipeline>,
    /// Something was pushed: the calibration is fixed.
    pushed: bool,
    /// An internal error happened in a call on this pipeline.
    broken: bool,
    report: Option<CString>,
    objects: Option<CString>,
    backend: Option<CString>,
}

/// A failure inside a call: its code and its one-line message.
struct Failure(c_int, String);

impl Failure {
    fn invalid(message: impl Into<String>) -> Failure {
        Failure(AG_ERR_INVALID, message.into())
    }
    fn state(message: impl Into<String>) -> Failure {
        Failure(AG_ERR_STATE, message.into())
    }
}

thread_local! {
    static LAST_ERROR: RefCell<Option<CString>> = const { RefCell::new(None) };
}

fn set_error(message: &str) {
    // One line, no NUL.
    let line: String = message
        .split(['\n', '\r'])
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect::<Vec<_>>()
        .join("; ")
        .replace('\0', " ");
    LAST_ERROR.with(|e| *e.borrow_mut() = CString::new(line).ok());
}

fn clear_error() {
    LAST_ERROR.with(|e| *e.borrow_mut() = None);
}

/// The text of a caught panic.
fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    let what = payload
        .downcast_ref::<&str>()
        .map(|s| (*s).to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic".into());
    format!("internal error (a bug in aerograsp, please report it): {what}")
}

/// Runs `f` with the thread's last error cleared, turning a failure or a panic into the last
/// error and `fail`'s value.
fn guarded<T>(f: impl FnOnce() -> Result<T, Failure>, fail: impl FnOnce(c_int) -> T) -> T {
    clear_error();
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(v)) => v,
        Ok(Err(Failure(code, message))) => {
            set_error(&message);
            fail(code)
        }
        Err(payload) => {
            set_error(&panic_message(payload.as_ref()));
            fail(AG_ERR_INTERNAL)
        }
    }
}

/// [`guarded`] for the functions returning a status.
fn status(f: impl FnOnce() -> Result<(), Failure>) -> c_int {
    guarded(|| f().map(|()| AG_OK), |code| code)
}

/// [`guarded`] on a pipeline: NULL is [`AG_ERR_NULL`], a broken pipeline [`AG_ERR_STATE`], and
/// a panic breaks it.
fn on_pipeline(
    p: *mut AgPipeline,
    f: impl FnOnce(&mut AgPipeline) -> Result<(), Failure>,
) -> c_int {
    // SAFETY: the caller passes a pointer from `ag_pipeline_new` not yet freed, used by one
    // thread at a time (the documented contract), or NULL.
    let Some(p) = (unsafe { p.as_mut() }) else {
        clear_error();
        set_error("the pipeline is NULL");
        return AG_ERR_NULL;
    };
    if p.broken {
        clear_error();
        set_error("an earlier internal error left this pipeline unusable; free it");
        return AG_ERR_STATE;
    }
    let code = status(|| f(p));
    if code == AG_ERR_INTERNAL {
        p.broken = true;
    }
    code
}

/// A NUL-terminated UTF-8 argument, `None` for NULL.
///
/// # Safety
/// `s` is NULL or points to a NUL-terminated string.
unsafe fn text<'a>(s: *const c_char, what: &str) -> Result<Option<&'a str>, Failure> {
    if s.is_null() {
        return Ok(None);
    }
    // SAFETY: non-NULL and NUL-terminated by the caller's contract.
    let c = unsafe { CStr::from_ptr(s) };
    c.to_str()
        .map(Some)
        .map_err(|e| Failure::invalid(format!("{what} is not UTF-8: {e}")))
}

/// Three or four numbers from a C array, each finite.
///
/// # Safety
/// `v` is NULL or points to `N` doubles.
unsafe fn numbers<const N: usize>(v: *const f64, what: &str) -> Result<Option<[f64; N]>, Failure> {
    if v.is_null() {
        return Ok(None);
    }
    // SAFETY: non-NULL, `N` readable doubles by the caller's contract.
    let a: [f64; N] = unsafe { std::ptr::read_unaligned(v.cast::<[f64; N]>()) };
    if let Some(bad) = a.iter().find(|x| !x.is_finite()) {
        return Err(Failure::invalid(format!(
            "{what} holds {bad}, not a finite number"
        )));
    }
    Ok(Some(a))
}

fn pipeline_error(e: aerograsp::Error) -> Failure {
    let code = match e {
        aerograsp::Error::InvalidParameter { .. }
        | aerograsp::Error::SizeMismatch { .. }
        | aerograsp::Error::Kernel(_) => AG_ERR_INVALID,
        _ => AG_ERR_PIPELINE,
    };
    Failure(code, e.to_string())
}

/// The version of aerograsp, e.g. `"0.1.0"`; a static string. Threads: any thread.
#[no_mangle]
pub extern "C" fn ag_version() -> *const c_char {
    concat!(env!("CARGO_PKG_VERSION"), "\0").as_ptr().cast()
}

/// The last error of this thread as one line, or NULL when the last call succeeded; valid until
/// the next call on this thread. Threads: any thread (each has its own last error).
#[no_mangle]
pub extern "C" fn ag_last_error() -> *const c_char {
    LAST_ERROR.with(|e| e.borrow().as_ref().map_or(std::ptr::null(), |c| c.as_ptr()))
}

/// A new pipeline. `config_toml` is the text of a configuration file (`aerograsp config
/// --default` prints one; every key optional) or NULL for the defaults; `backend` is `"auto"`,
/// `"cpu"` or `"gpu"` (NULL means `"auto"`). NULL on error (a bad key or value, no GPU for
/// `"gpu"`). The pipeline needs a calibration ([`ag_pipeline_set_calibration`]) before the
/// first push. Free it with [`ag_pipeline_free`].
///
/// Threads: any thread; the new pipeline belongs to the caller's.
///
/// # Safety
/// `config_toml` and `backend` are NULL or NUL-terminated strings.
#[no_mangle]
pub unsafe extern "C" fn ag_pipeline_new(
    config_toml: *const c_char,
    backend: *const c_char,
) -> *mut AgPipeline {
    guarded(
        || {
            // SAFETY: the caller's contract.
            let toml = unsafe { text(config_toml, "config_toml") }?;
            // SAFETY: the caller's contract.
            let backend = unsafe { text(backend, "backend") }?.unwrap_or("auto");
            let config = match toml {
                Some(t) => Config::from_toml(t),
                None => Ok(Config::default()),
            }
            .map_err(|e| Failure::invalid(format!("config: {e}")))?;
            let backend: Backend = backend
                .parse()
                .map_err(|e| Failure::invalid(format!("{e}")))?;
            let engine =
                Engine::new(backend).map_err(|e| Failure(AG_ERR_PIPELINE, e.to_string()))?;
            Ok(Box::into_raw(Box::new(AgPipeline {
                config,
                backend_choice: backend,
                engine: Some(engine),
                threads: 1,
                imu_t_bs: None,
                pipeline: None,
                pushed: false,
                broken: false,
                report: None,
                objects: None,
                backend: None,
            })))
        },
        |_| std::ptr::null_mut(),
    )
}

/// Frees a pipeline from [`ag_pipeline_new`]; NULL is ignored. Every string it returned becomes
/// invalid.
///
/// Threads: the thread that owns the pipeline, when no other call on it runs.
///
/// # Safety
/// `p` is NULL or a pipeline from `ag_pipeline_new` not yet freed, not in use by another thread.
#[no_mangle]
pub unsafe extern "C" fn ag_pipeline_free(p: *mut AgPipeline) {
    if p.is_null() {
        return;
    }
    // Dropping the pipeline releases GPU resources, which must not unwind into C.
    let _ = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: from `Box::into_raw` in `ag_pipeline_new`, freed once (the caller's contract).
        drop(unsafe { Box::from_raw(p) });
    }));
}

/// Sets the stereo calibration from the texts of the left and right cameras' EuRoC / Kalibr
/// `sensor.yaml` (pinhole, radial-tangential, `T_BS` camera to body, metres); it must come
/// before the first push (a later call is [`AG_ERR_STATE`]). The IMU is the body frame: IMU
/// samples are pushed in it. Images pushed must have the calibration's size.
///
/// Threads: the thread that owns the pipeline, one call on it at a time.
///
/// # Safety
/// `p` is a live pipeline (or NULL); the texts are NULL or NUL-terminated strings.
#[no_mangle]
pub unsafe extern "C" fn ag_pipeline_set_calibration(
    p: *mut AgPipeline,
    left_yaml: *const c_char,
    right_yaml: *const c_char,
) -> c_int {
    on_pipeline(p, |p| {
        if p.pushed {
            return Err(Failure::state(
                "the calibration is set before the first push, not after",
            ));
        }
        // SAFETY: the caller's contract.
        let left = unsafe { text(left_yaml, "left_yaml") }?;
        // SAFETY: the caller's contract.
        let right = unsafe { text(right_yaml, "right_yaml") }?;
        let (Some(left), Some(right)) = (left, right) else {
            return Err(Failure(AG_ERR_NULL, "a calibration text is NULL".into()));
        };
        let calibration = parse_kalibr_pair(
            Path::new("left sensor.yaml"),
            left,
            Path::new("right sensor.yaml"),
            right,
        )
        .map_err(|e| Failure::invalid(e.to_string()))?;
        // The engine moves into the pipeline; a second calibration opens another.
        let engine = match p.engine.take() {
            Some(e) => e,
            None => Engine::new(p.backend_choice)
                .map_err(|e| Failure(AG_ERR_PIPELINE, e.to_string()))?,
        };
        let mut pipeline = Pipeline::with_engine(p.config.clone(), engine, &calibration)
            .map_err(|e| Failure::invalid(e.to_string()))?;
        pipeline
            .set_threads(p.threads)
            .map_err(|e| Failure::invalid(e.to_string()))?;
        p.pipeline = Some(pipeline);
        Ok(())
    })
}

/// Sets the IMU's mounting from the text of its EuRoC `sensor.yaml` (`T_BS`, IMU to body):
/// from then on the gyro and accelerometer vectors of [`ag_push_imu`] are rotated into the
/// body frame, as `aerograsp run` does with a recording's `imu0/sensor.yaml`. Without it the
/// IMU is the body frame. Any time; NULL restores the identity.
///
/// Threads: the thread that owns the pipeline, one call on it at a time.
///
/// # Safety
/// `p` is a live pipeline (or NULL); `imu_yaml` is NULL or a NUL-terminated string.
#[no_mangle]
pub unsafe extern "C" fn ag_pipeline_set_imu_calibration(
    p: *mut AgPipeline,
    imu_yaml: *const c_char,
) -> c_int {
    on_pipeline(p, |p| {
        // SAFETY: the caller's contract.
        p.imu_t_bs = match unsafe { text(imu_yaml, "imu_yaml") }? {
            None => None,
            Some(t) => Some(
                parse_imu_yaml(t, Path::new("imu sensor.yaml"))
                    .map_err(|e| Failure::invalid(e.to_string()))?
                    .t_bs,
            ),
        };
        Ok(())
    })
}

/// Splits the matching over `threads` compute threads (1 to [`AG_MAX_THREADS`]); the results
/// are identical for any count. The default is 1.
///
/// Threads: the thread that owns the pipeline, one call on it at a time.
///
/// # Safety
/// `p` is a live pipeline (or NULL).
#[no_mangle]
pub unsafe extern "C" fn ag_pipeline_set_threads(p: *mut AgPipeline, threads: u32) -> c_int {
    on_pipeline(p, |p| {
        if threads == 0 || threads > AG_MAX_THREADS {
            return Err(Failure::invalid(format!(
                "threads {threads}: 1 to {AG_MAX_THREADS}"
            )));
        }
        if let Some(pl) = p.pipeline.as_mut() {
            pl.set_threads(threads as usize)
                .map_err(|e| Failure::invalid(e.to_string()))?;
        }
        p.threads = threads as usize;
        Ok(())
    })
}

/// Pushes one IMU sample: time (ns, not decreasing), angular velocity (rad/s) and specific force
/// (m/s², gravity included) in the body frame, and optionally the IMU's attitude estimate
/// (world ← body, `w, x, y, z`; NULL: the gyro is integrated). 0 on success, negative on
/// error (a sample older than the previous one is [`AG_ERR_INVALID`] and changes nothing).
///
/// Threads: the thread that owns the pipeline, one call on it at a time.
///
/// # Safety
/// `p` is a live pipeline (or NULL); `gyro` and `accel` point to 3 doubles, `q_wxyz` to 4 or
/// is NULL.
#[no_mangle]
pub unsafe extern "C" fn ag_push_imu(
    p: *mut AgPipeline,
    t_ns: i64,
    gyro: *const f64,
    accel: *const f64,
    q_wxyz: *const f64,
) -> c_int {
    on_pipeline(p, |p| {
        // SAFETY: the caller's contract.
        let g = unsafe { numbers::<3>(gyro, "gyro") }?;
        // SAFETY: the caller's contract.
        let a = unsafe { numbers::<3>(accel, "accel") }?;
        // SAFETY: the caller's contract.
        let q = unsafe { numbers::<4>(q_wxyz, "q_wxyz") }?;
        let (Some(gyro), Some(accel)) = (g, a) else {
            return Err(Failure(AG_ERR_NULL, "gyro or accel is NULL".into()));
        };
        let (gyro, accel) = match &p.imu_t_bs {
            Some(t_bs) => (imu_to_body(t_bs, gyro), imu_to_body(t_bs, accel)),
            None => (gyro, accel),
        };
        let pl = p.pipeline.as_mut().ok_or_else(no_calibration)?;
        p.pushed = true;
        pl.push_imu(ImuSample {
            t_ns,
            gyro,
            accel,
            orientation: q,
        })
        .map_err(pipeline_error)
    })
}

/// Most gyro samples [`ag_push_gyro_ahead`] takes in one call (50 ms of any IMU is far fewer).
pub const AG_MAX_GYRO_AHEAD: u32 = 65536;

/// Gives the gyro readings of IMU samples not yet pushed, after the latest one and in time order
/// (`n` times in ns at `t_ns`, `n` readings of 3 doubles, rad/s, at `gyro`), before the next
/// [`ag_push_stereo`]: in flight the pair's right camera then turns by the gyro's integral
/// between the captures rather than by the recent mean (`Pipeline::push_gyro_ahead`).
/// `aerograsp run` gives the samples up to 50 ms past the pair's later capture; [`ag_push_imu`]
/// still takes every sample. `n` = 0 forgets those given before. 0 on success, negative on
/// error ([`AG_ERR_INVALID`] for more than [`AG_MAX_GYRO_AHEAD`] samples, a non-finite
/// reading or samples out of order, and nothing is kept).
///
/// Threads: the thread that owns the pipeline, one call on it at a time.
///
/// # Safety
/// `p` is a live pipeline (or NULL); `t_ns` points to `n` readable `int64_t` and `gyro` to
/// `3 n` readable doubles (either may be NULL when `n` is 0).
#[no_mangle]
pub unsafe extern "C" fn ag_push_gyro_ahead(
    p: *mut AgPipeline,
    n: u32,
    t_ns: *const i64,
    gyro: *const f64,
) -> c_int {
    on_pipeline(p, |p| {
        if n > AG_MAX_GYRO_AHEAD {
            return Err(Failure::invalid(format!(
                "{n} gyro samples: at most {AG_MAX_GYRO_AHEAD}"
            )));
        }
        if n > 0 && (t_ns.is_null() || gyro.is_null()) {
            return Err(Failure(AG_ERR_NULL, "t_ns or gyro is NULL".into()));
        }
        let mut samples = Vec::with_capacity(n as usize);
        for i in 0..n as usize {
            // SAFETY: the caller's contract: `n` times and `3 n` doubles.
            let t = unsafe { std::ptr::read_unaligned(t_ns.add(i)) };
            // SAFETY: as above.
            let g = unsafe { numbers::<3>(gyro.add(3 * i), "gyro") }?;
            let g = g.ok_or_else(|| Failure(AG_ERR_NULL, "gyro is NULL".into()))?;
            let g = match &p.imu_t_bs {
                Some(t_bs) => imu_to_body(t_bs, g),
                None => g,
            };
            samples.push(ImuSample {
                t_ns: t,
                gyro: g,
                accel: [0.0; 3],
                orientation: None,
            });
        }
        let pl = p.pipeline.as_mut().ok_or_else(no_calibration)?;
        pl.push_gyro_ahead(&samples).map_err(pipeline_error)
    })
}

fn no_calibration() -> Failure {
    Failure::state("no calibration: call ag_pipeline_set_calibration first")
}

/// An 8-bit image from C memory as grey: `channels` 1 (grey) or 3 (RGB, converted with
/// OpenCV's fixed-point weights as the CLI converts colour files), rows `stride` bytes apart.
///
/// # Safety
/// `data` points to `stride * (height - 1) + width * channels` readable bytes.
unsafe fn image_from(
    data: *const u8,
    width: u32,
    height: u32,
    stride: u32,
    channels: u32,
    what: &str,
) -> Result<GrayImage, Failure> {
    if data.is_null() {
        return Err(Failure(AG_ERR_NULL, format!("the {what} image is NULL")));
    }
    if channels != 1 && channels != 3 {
        return Err(Failure::invalid(format!(
            "channels {channels}: 1 (grey) or 3 (RGB)"
        )));
    }
    if width == 0 || height == 0 {
        return Err(Failure::invalid(format!(
            "the image is empty ({width}x{height})"
        )));
    }
    let row = width as usize * channels as usize;
    if (stride as usize) < row {
        return Err(Failure::invalid(format!(
            "stride {stride} is less than width x channels = {row} bytes"
        )));
    }
    let len = (height as usize - 1)
        .checked_mul(stride as usize)
        .and_then(|n| n.checked_add(row))
        .ok_or_else(|| Failure::invalid("the image does not fit in memory"))?;
    // SAFETY: `len` readable bytes at `data` by the caller's contract.
    let bytes = unsafe { std::slice::from_raw_parts(data, len) };
    let mut packed = Vec::with_capacity(row * height as usize);
    for y in 0..height as usize {
        packed.extend_from_slice(&bytes[y * stride as usize..y * stride as usize + row]);
    }
    let img = if channels == 1 {
        GrayImage::new(width, height, packed)
    } else {
        GrayImage::from_rgb8(width, height, &packed)
    };
    img.map_err(|e| Failure::invalid(format!("the {what} image: {e}")))
}

/// Processes one stereo pair: the left image taken at `t_left_ns`, the right at `t_right_ns`
/// (unsynchronised cameras: they may differ by up to a frame period), both `width` x `height`
/// (the calibration's size), 8-bit, `channels` 1 (grey) or 3 (RGB), rows `stride` bytes apart.
/// Push the IMU samples up to `t_left_ns` first. 0 on success; the report is then
/// [`ag_report_json`]. A pair not after the previous one, or of another size, is
/// [`AG_ERR_INVALID`] and changes nothing.
///
/// Threads: the thread that owns the pipeline, one call on it at a time.
///
/// # Safety
/// `p` is a live pipeline (or NULL); `left` and `right` are NULL or point to
/// `stride * (height - 1) + width * channels` readable bytes each.
#[no_mangle]
pub unsafe extern "C" fn ag_push_stereo(
    p: *mut AgPipeline,
    t_left_ns: i64,
    t_right_ns: i64,
    left: *const u8,
    right: *const u8,
    width: u32,
    height: u32,
    stride: u32,
    channels: u32,
) -> c_int {
    on_pipeline(p, |p| {
        // The size first: a wrong one must not make us read past the caller's buffers.
        let size = p.pipeline.as_ref().ok_or_else(no_calibration)?.image_size();
        if (width, height) != size {
            return Err(Failure::invalid(format!(
                "the images are {width}x{height}, the calibration's {}x{}",
                size.0, size.1
            )));
        }
        // SAFETY: the caller's contract.
        let l = unsafe { image_from(left, width, height, stride, channels, "left") }?;
        // SAFETY: the caller's contract.
        let r = unsafe { image_from(right, width, height, stride, channels, "right") }?;
        let pl = p.pipeline.as_mut().ok_or_else(no_calibration)?;
        p.pushed = true;
        let report = pl
            .push_stereo(&l, &r, t_left_ns, t_right_ns)
            .map_err(pipeline_error)?;
        let json = report_json(&report).map_err(|e| Failure(AG_ERR_INTERNAL, e.to_string()))?;
        p.report = Some(CString::new(json).map_err(|e| Failure(AG_ERR_INTERNAL, e.to_string()))?);
        p.objects = None;
        Ok(())
    })
}

/// A string owned by the pipeline, or NULL with the last error set.
fn owned_text(
    p: *const AgPipeline,
    f: impl FnOnce(&mut AgPipeline) -> Result<*const c_char, Failure>,
) -> *const c_char {
    guarded(
        || {
            // SAFETY: the caller passes a live pipeline or NULL; the strings it caches are
            // interior state, written only by the thread that owns the pipeline.
            let p = unsafe { p.cast_mut().as_mut() }
                .ok_or_else(|| Failure(AG_ERR_NULL, "the pipeline is NULL".into()))?;
            f(p)
        },
        |_| std::ptr::null(),
    )
}

/// The last pair's `FrameReport` as one line of JSON, the fields of `frames.jsonl` (time, pose
/// with covariance and velocity, blur, floor case, corners, matches, ICP outcome, map size,
/// candidates, faults); NULL before the first successful [`ag_push_stereo`]. Valid until the
/// next push or [`ag_pipeline_free`].
///
/// Threads: the thread that owns the pipeline, one call on it at a time.
///
/// # Safety
/// `p` is a live pipeline (or NULL).
#[no_mangle]
pub unsafe extern "C" fn ag_report_json(p: *const AgPipeline) -> *const c_char {
    owned_text(p, |p| {
        p.report
            .as_ref()
            .map(|c| c.as_ptr())
            .ok_or_else(|| Failure::state("no report yet: no pair was processed"))
    })
}

/// The current candidates as the text of `objects.json` (world frame: id, centroid, axis,
/// eigenvalues, covariance, points, first and last seen). Valid until the next push, the next
/// call of this function or [`ag_pipeline_free`].
///
/// Threads: the thread that owns the pipeline, one call on it at a time.
///
/// # Safety
/// `p` is a live pipeline (or NULL).
#[no_mangle]
pub unsafe extern "C" fn ag_objects_json(p: *const AgPipeline) -> *const c_char {
    owned_text(p, |p| {
        let records = p
            .pipeline
            .as_ref()
            .map(|pl| object_records(pl.candidates()))
            .unwrap_or_default();
        let json = objects_json(&records).map_err(|e| Failure(AG_ERR_INTERNAL, e.to_string()))?;
        let c = CString::new(json).map_err(|e| Failure(AG_ERR_INTERNAL, e.to_string()))?;
        Ok(p.objects.insert(c).as_ptr())
    })
}

/// What computes, e.g. `"cpu"` or the GPU adapter's name (after a GPU fault the pipeline goes
/// on on the CPU and this says so). Valid until the next call on the pipeline.
///
/// Threads: the thread that owns the pipeline, one call on it at a time.
///
/// # Safety
/// `p` is a live pipeline (or NULL).
#[no_mangle]
pub unsafe extern "C" fn ag_pipeline_backend(p: *const AgPipeline) -> *const c_char {
    owned_text(p, |p| {
        let d = match (&p.pipeline, &p.engine) {
            (Some(pl), _) => pl.backend_description(),
            (None, Some(e)) => e.description(),
            (None, None) => return Err(Failure::state("the pipeline has no engine")),
        };
        let c = CString::new(d).map_err(|e| Failure(AG_ERR_INTERNAL, e.to_string()))?;
        Ok(p.backend.insert(c).as_ptr())
    })
}

/// Loads an image file (PNG, JPEG, PNM, BMP, TIFF) as 8-bit grey, as the CLI reads a
/// recording's frames, for C programs without an image library. Returns `width * height`
/// bytes (rows packed, stride = width) and writes the size, or NULL on error. Free the pixels
/// with [`ag_image_free`].
///
/// Threads: any thread.
///
/// # Safety
/// `path` is a NUL-terminated string; `width` and `height` point to writable `uint32_t`s.
#[no_mangle]
pub unsafe extern "C" fn ag_image_load_gray(
    path: *const c_char,
    width: *mut u32,
    height: *mut u32,
) -> *mut u8 {
    guarded(
        || {
            if width.is_null() || height.is_null() {
                return Err(Failure(AG_ERR_NULL, "width or height is NULL".into()));
            }
            // SAFETY: the caller's contract.
            let path = unsafe { text(path, "path") }?
                .ok_or_else(|| Failure(AG_ERR_NULL, "path is NULL".into()))?;
            let img = load_gray(Path::new(path)).map_err(|e| Failure::invalid(e.to_string()))?;
            // SAFETY: writable by the caller's contract.
            unsafe {
                width.write(img.width());
                height.write(img.height());
            }
            let pixels: Box<[u8]> = img.data().into();
            Ok(Box::into_raw(pixels).cast::<u8>())
        },
        |_| std::ptr::null_mut(),
    )
}

/// Frees pixels from [`ag_image_load_gray`], given the size it wrote; NULL is ignored.
///
/// Threads: any thread.
///
/// # Safety
/// `pixels` is NULL or from `ag_image_load_gray` with this `width` and `height`, not yet freed.
#[no_mangle]
pub unsafe extern "C" fn ag_image_free(pixels: *mut u8, width: u32, height: u32) {
    if pixels.is_null() {
        return;
    }
    let len = width as usize * height as usize;
    // SAFETY: a boxed slice of `len` bytes from `ag_image_load_gray` (the caller's contract).
    drop(unsafe { Box::from_raw(std::ptr::slice_from_raw_parts_mut(pixels, len)) });
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A panic inside a call is caught: the code is `AG_ERR_INTERNAL`, the last error says
    /// what panicked, and the pipeline refuses every later call.
    #[test]
    fn a_panic_becomes_an_error_and_breaks_the_pipeline() {
        assert_eq!(status(|| panic!("boom")), AG_ERR_INTERNAL);
        let e = ag_last_error();
        assert!(!e.is_null());
        // SAFETY: a NUL-terminated string from the thread's last error.
        let msg = unsafe { CStr::from_ptr(e) }.to_string_lossy().into_owned();
        assert!(
            msg.contains("internal error") && msg.contains("boom"),
            "{msg}"
        );

        // SAFETY: NULL config and backend are allowed.
        let p = unsafe { ag_pipeline_new(std::ptr::null(), c"cpu".as_ptr()) };
        assert!(!p.is_null());
        assert_eq!(on_pipeline(p, |_| panic!("inside")), AG_ERR_INTERNAL);
        assert_eq!(on_pipeline(p, |_| Ok(())), AG_ERR_STATE);
        // SAFETY: a live pipeline.
        assert_eq!(unsafe { ag_pipeline_set_threads(p, 2) }, AG_ERR_STATE);
        // SAFETY: a live pipeline, freed once.
        unsafe { ag_pipeline_free(p) };
    }

    #[test]
    fn messages_are_one_line_without_nul() {
        set_error("first\nsecond\r\nthird\0end");
        // SAFETY: set just above.
        let msg = unsafe { CStr::from_ptr(ag_last_error()) }
            .to_string_lossy()
            .into_owned();
        assert_eq!(msg, "first; second; third end");
        clear_error();
        assert!(ag_last_error().is_null());
    }
}
