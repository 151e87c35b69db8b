//! File formats, apart from the computation: they are used by the CLI, the simulator and
//! dataset replay, never by [`crate::compute`] or [`crate::stages`].
//!
//! - [`yaml`]: the one YAML reader (sensor calibrations);
//! - [`middlebury`], [`kalibr`]: stereo calibrations, and [`Calibration`], either of them;
//! - [`image`], [`pfm`]: images and float maps;
//! - [`cloud`]: PLY and PCD point clouds;
//! - [`euroc`]: EuRoC MAV recordings;
//! - [`results`]: what `aerograsp run` writes (objects, TUM trajectory) and `eval` reads;
//! - [`model`]: the recognition model file of `aerograsp train`.

pub mod cloud;
pub mod euroc;
pub mod image;
pub mod kalibr;
pub mod middlebury;
pub mod model;
pub mod pfm;
pub mod results;
pub(crate) mod text;
pub mod yaml;

use std::ffi::OsString;
use std::io::Write as _;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};

use crate::geometry::{RectifiedStereo, StereoCalibration};
use crate::{Error, Result};

/// A finite number, or an error naming the file, the line and `what`.
pub(crate) fn parse_f64(path: &Path, line: usize, what: &str, text: &str) -> Result<f64> {
    match text.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(_) => Err(Error::calib(
            path,
            line,
            format!("{what}: {text:?} is not a finite number"),
        )),
        Err(_) => Err(Error::calib(
            path,
            line,
            format!("{what}: {text:?} is not a number"),
        )),
    }
}

/// A positive integer, or an error naming the file, the line and `what`.
pub(crate) fn parse_u32_positive(path: &Path, line: usize, what: &str, text: &str) -> Result<u32> {
    match text.trim().parse::<u32>() {
        Ok(v) if v > 0 => Ok(v),
        _ => Err(Error::calib(
            path,
            line,
            format!("{what}: {text:?} is not a positive integer"),
        )),
    }
}

/// A stereo calibration as the pipeline receives it.
#[expect(clippy::large_enum_variant, reason = "loaded once per run")]
#[derive(Clone, Debug, PartialEq)]
pub enum Calibration {
    /// The images are already rectified (Middlebury `calib.txt`).
    Rectified(RectifiedStereo),
    /// Raw cameras that still need rectification (two EuRoC / Kalibr `sensor.yaml` files).
    Stereo(StereoCalibration),
}

impl Calibration {
    /// Loads a calibration: with `right_calib`, `calib` and `right_calib` are the left and right
    /// cameras' Kalibr `sensor.yaml` files ([`kalibr::read_kalibr_pair`]); without it,
    /// `calib` is a Middlebury `calib.txt` ([`middlebury::read_middlebury`]).
    pub fn load(calib: &Path, right_calib: Option<&Path>) -> Result<Calibration> {
        match right_calib {
            Some(right) => Ok(Calibration::Stereo(kalibr::read_kalibr_pair(calib, right)?)),
            None => Ok(Calibration::Rectified(middlebury::read_middlebury(calib)?)),
        }
    }
}

/// The suffix of the temporary files [`write_atomic`] writes: `.NAME.PID-N.aerograsp-tmp` beside
/// the target `NAME`.
pub const TMP_SUFFIX: &str = ".aerograsp-tmp";

/// The pid of a temporary file of ours (`.NAME.PID-N.aerograsp-tmp`), `None` for any other name.
fn tmp_pid(name: &str) -> Option<u32> {
    let stem = name.strip_prefix('.')?.strip_suffix(TMP_SUFFIX)?;
    let (rest, n) = stem.rsplit_once('-')?;
    let (_, pid) = rest.rsplit_once('.')?;
    if n.is_empty() || !n.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    pid.parse().ok()
}

/// Removes, once per folder and process, the temporary files of earlier writes into `dir` that
/// were killed before they could remove their own: only names of our pattern ([`TMP_SUFFIX`])
/// whose process is gone. Where liveness cannot be known (no `/proc`), nothing is removed.
fn remove_stale_tmp(dir: &Path) {
    static DONE: std::sync::Mutex<Vec<std::path::PathBuf>> = std::sync::Mutex::new(Vec::new());
    let proc = Path::new("/proc/self");
    if !proc.exists() {
        return;
    }
    let key = dir.canonicalize().unwrap_or_else(|_| dir.to_path_buf());
    {
        let Ok(mut done) = DONE.lock() else { return };
        if done.contains(&key) {
            return;
        }
        done.push(key);
    }
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    let me = std::process::id();
    for entry in entries.flatten() {
        let name = entry.file_name();
        let Some(pid) = name.to_str().and_then(tmp_pid) else {
            continue;
        };
        let alive = Path::new("/proc").join(pid.to_string()).exists();
        if pid != me && !alive && entry.file_type().is_ok_and(|t| t.is_file()) {
            // Best effort: another run may remove it at the same time.
            let _ = std::fs::remove_file(entry.path());
        }
    }
}

/// Writes `data` to a fresh temporary file next to `path`, then renames it onto `path`: a
/// failure leaves what `path` held before, and no temporary file. The temporary file is named
/// `.NAME.PID-N.aerograsp-tmp`; one left by a killed process is removed by the next write into
/// the same folder.
pub fn write_atomic(path: &Path, data: &[u8]) -> Result<()> {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let Some(name) = path.file_name() else {
        return Err(Error::io(
            path,
            std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a file name"),
        ));
    };
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p,
        _ => Path::new("."),
    };
    remove_stale_tmp(dir);
    let mut tmp_name = OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(
        ".{}-{}{TMP_SUFFIX}",
        std::process::id(),
        COUNTER.fetch_add(1, Ordering::Relaxed)
    ));
    let tmp = dir.join(tmp_name);
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&tmp)
        .map_err(|e| Error::io(path, e))?;
    let written = file
        .write_all(data)
        .and_then(|()| file.sync_all())
        .and_then(|()| {
            drop(file);
            std::fs::rename(&tmp, path)
        });
    if let Err(e) = written {
        // Best effort: the temporary file is ours and holds nothing of value.
        let _ = std::fs::remove_file(&tmp);
        return Err(Error::io(path, e));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tmp_names_are_recognised_only_in_our_pattern() {
        assert_eq!(tmp_pid(".out.ply.1234-0.aerograsp-tmp"), Some(1234));
        assert_eq!(tmp_pid(".a.b.pcd.77-12.aerograsp-tmp"), Some(77));
        assert_eq!(tmp_pid(".out.ply.1234-0.tmp"), None);
        assert_eq!(tmp_pid("out.ply.1234-0.aerograsp-tmp"), None);
        assert_eq!(tmp_pid(".out.ply.x-0.aerograsp-tmp"), None);
        assert_eq!(tmp_pid(".out.ply.12-.aerograsp-tmp"), None);
    }
}
