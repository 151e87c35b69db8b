//! What `aerograsp run` writes and `aerograsp eval` reads back:
//!
//! - `objects.json`: `{"frame": "world", "objects": [{"id", "centroid", "axis", "eigenvalues",
//!   "covariance", "points", "first_seen", "last_seen"}]}`, metres and seconds, world frame;
//!   with a recognition model each object adds `"label"`, `"category"`, `"confidence"`,
//!   `"rejected"` and `"views"`;
//! - `trajectory.txt`: the TUM format, one pose per line, `t tx ty tz qx qy qz qw` (seconds,
//!   metres, unit quaternion world ← body), `#` comments allowed, as `evo` reads it.
//!
//! Readers name the file and the line of a problem; writers replace a file atomically.

use std::fmt::Write as _;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::write_atomic;
use crate::pipeline::{Candidate, FrameReport};
use crate::{Error, Result};

/// One object of `objects.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectRecord {
    /// The candidate's id.
    pub id: u32,
    /// Centroid, metres, world frame.
    pub centroid: [f64; 3],
    /// Unit dominant axis, world frame.
    pub axis: [f64; 3],
    /// Eigenvalues of the covariance, largest first, m².
    pub eigenvalues: [f64; 3],
    /// Covariance of the points, m².
    pub covariance: [[f64; 3]; 3],
    /// Map points in the object.
    pub points: usize,
    /// First seen, seconds from the start.
    pub first_seen: f64,
    /// Last seen, seconds from the start.
    pub last_seen: f64,
    /// Recognition (with `run --model`): the object label.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    /// The category label.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub category: Option<String>,
    /// The label's mean probability over the views.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<f64>,
    /// The best class is "not an object" (the candidate is kept, marked).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rejected: Option<bool>,
    /// Views the labels were averaged over.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub views: Option<usize>,
}

impl From<&Candidate> for ObjectRecord {
    /// The candidate as `objects.json` lists it (its recognition, if any, included).
    fn from(c: &Candidate) -> ObjectRecord {
        let r = c.recognition.as_ref();
        ObjectRecord {
            id: c.id,
            centroid: c.centroid,
            axis: c.axis,
            eigenvalues: c.eigenvalues,
            covariance: c.covariance,
            points: c.points,
            first_seen: c.first_seen,
            last_seen: c.last_seen,
            label: r.and_then(|r| r.label.clone()),
            category: r.and_then(|r| r.category.clone()),
            confidence: r.map(|r| r.confidence),
            rejected: r.map(|r| r.rejected),
            views: r.map(|r| r.views),
        }
    }
}

/// The records of `candidates`, in order.
pub fn object_records(candidates: &[Candidate]) -> Vec<ObjectRecord> {
    candidates.iter().map(ObjectRecord::from).collect()
}

/// A report as `frames.jsonl` holds it, one line of JSON: every field but the timings (which
/// `run` writes to `timings.csv`), so that equal inputs give byte-identical text on every
/// backend.
pub fn report_json(r: &FrameReport) -> Result<String> {
    let mut v = serde_json::to_value(r)
        .map_err(|e| Error::param("frames.jsonl", format!("cannot encode: {e}")))?;
    if let Some(m) = v.as_object_mut() {
        m.remove("timings");
    }
    Ok(v.to_string())
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ObjectsFile {
    frame: String,
    objects: Vec<ObjectRecord>,
}

/// The text of `objects.json` (pretty-printed, world frame, a final newline).
pub fn objects_json(objects: &[ObjectRecord]) -> Result<String> {
    let file = ObjectsFile {
        frame: "world".into(),
        objects: objects.to_vec(),
    };
    let mut text = serde_json::to_string_pretty(&file)
        .map_err(|e| Error::param("objects.json", format!("cannot encode: {e}")))?;
    text.push('\n');
    Ok(text)
}

/// Writes `objects.json` ([`objects_json`]), replacing the file atomically.
pub fn write_objects(path: &Path, objects: &[ObjectRecord]) -> Result<()> {
    let text = objects_json(objects).map_err(|e| e.in_file(path))?;
    write_atomic(path, text.as_bytes())
}

/// Reads `objects.json`; every number must be finite and the frame `"world"`.
pub fn read_objects(path: &Path) -> Result<Vec<ObjectRecord>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let file: ObjectsFile = serde_json::from_str(text.strip_prefix('\u{feff}').unwrap_or(&text))
        .map_err(|e| Error::parse(path, e.line(), e.to_string()))?;
    if file.frame != "world" {
        return Err(Error::parse(
            path,
            0,
            format!("frame {:?}: only \"world\" is known", file.frame),
        ));
    }
    for o in &file.objects {
        let all = o
            .centroid
            .iter()
            .chain(&o.axis)
            .chain(&o.eigenvalues)
            .chain(o.covariance.iter().flatten())
            .chain([&o.first_seen, &o.last_seen])
            .chain(&o.confidence);
        if all.into_iter().any(|v| !v.is_finite()) {
            return Err(Error::parse(
                path,
                0,
                format!("object {}: a value is not finite", o.id),
            ));
        }
    }
    Ok(file.objects)
}

/// One pose of a TUM trajectory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TumPose {
    /// Time, nanoseconds (written and read as seconds with nine decimals, exactly).
    pub t_ns: i64,
    /// Position, metres.
    pub position: [f64; 3],
    /// Orientation world ← body, unit quaternion `[x, y, z, w]` (TUM's order).
    pub q_xyzw: [f64; 4],
}

/// Formats a TUM trajectory: a comment line, then `t tx ty tz qx qy qz qw` per pose, with
/// nanosecond times and sub-micrometre positions.
pub fn format_tum(poses: &[TumPose]) -> String {
    let mut out = String::from("# t tx ty tz qx qy qz qw\n");
    for p in poses {
        let [x, y, z] = p.position;
        let [qx, qy, qz, qw] = p.q_xyzw;
        // Infallible: writing to a String.
        let _ = writeln!(
            out,
            "{} {x:.9} {y:.9} {z:.9} {qx:.9} {qy:.9} {qz:.9} {qw:.9}",
            ns_to_text(p.t_ns)
        );
    }
    out
}

/// Writes a TUM trajectory ([`format_tum`]).
pub fn write_tum(path: &Path, poses: &[TumPose]) -> Result<()> {
    write_atomic(path, format_tum(poses).as_bytes())
}

/// Reads a TUM trajectory: 8 finite numbers per line, separated by spaces (or commas), times
/// in seconds strictly increasing (decimals are read exactly to the nanosecond, an exponent
/// form through `f64`), quaternions of non-zero norm (normalised on reading); blank lines and
/// `#` comments are skipped.
pub fn read_tum(path: &Path) -> Result<Vec<TumPose>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut out: Vec<TumPose> = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let n = i + 1;
        let fields: Vec<&str> = line
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|s| !s.is_empty())
            .collect();
        let v: Vec<f64> = fields
            .iter()
            .map(|s| match s.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(v),
                _ => Err(Error::parse(
                    path,
                    n,
                    format!("{s:?} is not a finite number"),
                )),
            })
            .collect::<Result<_>>()?;
        let [_, x, y, z, qx, qy, qz, qw] = v[..] else {
            return Err(Error::parse(
                path,
                n,
                format!("{} values, TUM needs 8: t tx ty tz qx qy qz qw", v.len()),
            ));
        };
        let t_ns = seconds_to_ns(fields[0]).ok_or_else(|| {
            Error::parse(
                path,
                n,
                format!("time {:?} is beyond ±292 years in nanoseconds", fields[0]),
            )
        })?;
        let norm = (qx * qx + qy * qy + qz * qz + qw * qw).sqrt();
        if norm < 1e-6 {
            return Err(Error::parse(path, n, "the quaternion is zero"));
        }
        if let Some(last) = out.last() {
            if t_ns <= last.t_ns {
                return Err(Error::parse(
                    path,
                    n,
                    format!(
                        "time {} does not follow {}",
                        fields[0],
                        ns_to_text(last.t_ns)
                    ),
                ));
            }
        }
        out.push(TumPose {
            t_ns,
            position: [x, y, z],
            q_xyzw: [qx, qy, qz, qw].map(|q| q / norm),
        });
    }
    Ok(out)
}

/// `t_ns` as seconds with nine decimals, as [`format_tum`] writes it.
fn ns_to_text(t_ns: i64) -> String {
    let sign = if t_ns < 0 { "-" } else { "" };
    let a = t_ns.unsigned_abs();
    format!("{sign}{}.{:09}", a / 1_000_000_000, a % 1_000_000_000)
}

/// Seconds written in decimal (`-12.5`, `1403636580.049999952`) as nanoseconds, exactly: digits
/// past the ninth decimal round half away from zero. Other forms (`1.4e9`) go through `f64`.
/// `None` when the value is outside `i64` nanoseconds or not a number.
fn seconds_to_ns(s: &str) -> Option<i64> {
    let (neg, body) = match s.as_bytes().first() {
        Some(b'-') => (true, &s[1..]),
        Some(b'+') => (false, &s[1..]),
        _ => (false, s),
    };
    let (int, frac) = body.split_once('.').unwrap_or((body, ""));
    let digits = |t: &str| t.bytes().all(|b| b.is_ascii_digit());
    if (int.is_empty() && frac.is_empty()) || !digits(int) || !digits(frac) {
        let v = s.parse::<f64>().ok()? * 1e9;
        // `as` saturates; a value at the limits is out of range.
        return (v.is_finite() && v.abs() < 9.2e18).then(|| v.round() as i64);
    }
    let mut ns: i128 = 0;
    for b in int.bytes() {
        ns = ns * 10 + i128::from(b - b'0');
        if ns > i128::from(i64::MAX) {
            return None;
        }
    }
    let mut f = frac.bytes().map(|b| i128::from(b - b'0'));
    for _ in 0..9 {
        ns = ns * 10 + f.next().unwrap_or(0);
    }
    if f.next().is_some_and(|d| d >= 5) {
        ns += 1;
    }
    let ns = if neg { -ns } else { ns };
    i64::try_from(ns).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> std::path::PathBuf {
        // One folder for every run (not one per process): the files are overwritten each time.
        let d = std::env::temp_dir().join("aerograsp-results-tests");
        std::fs::create_dir_all(&d).unwrap();
        d.join(format!("{}-{name}", std::process::id()))
    }

    #[test]
    fn tum_round_trips_and_names_the_line_of_a_problem() {
        let poses = vec![
            TumPose {
                t_ns: 50_000_000,
                position: [1.0, -2.0, 0.5],
                q_xyzw: [0.0, 0.0, 0.0, 1.0],
            },
            TumPose {
                t_ns: 1_403_636_580_049_999_952,
                position: [1.125, -2.0, 0.5],
                q_xyzw: [0.0, 0.6, 0.0, 0.8],
            },
        ];
        let p = tmp("t.txt");
        write_tum(&p, &poses).unwrap();
        assert_eq!(read_tum(&p).unwrap(), poses);
        // The times are the nanoseconds exactly, not their f64 seconds.
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.contains("\n0.050000000 ") && text.contains("\n1403636580.049999952 "));
        std::fs::write(&p, "# c\n0 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 1\n").unwrap();
        let e = read_tum(&p).unwrap_err().to_string();
        assert!(e.contains("t.txt:3:") && e.contains("7 values"), "{e}");
        std::fs::write(&p, "0 0 0 0 0 0 0 1\n0 0 0 0 0 0 0 1\n").unwrap();
        let e = read_tum(&p).unwrap_err().to_string();
        assert!(
            e.contains("t.txt:2:") && e.contains("does not follow"),
            "{e}"
        );
        std::fs::write(&p, "0 0 0 nan 0 0 0 1\n").unwrap();
        assert!(read_tum(&p).unwrap_err().to_string().contains("finite"));
        std::fs::remove_file(&p).unwrap();
    }

    #[test]
    fn tum_times_are_read_to_the_nanosecond() {
        assert_eq!(seconds_to_ns("0.05"), Some(50_000_000));
        assert_eq!(seconds_to_ns("+3"), Some(3_000_000_000));
        assert_eq!(seconds_to_ns("-1.5"), Some(-1_500_000_000));
        assert_eq!(seconds_to_ns(".25"), Some(250_000_000));
        assert_eq!(seconds_to_ns("7."), Some(7_000_000_000));
        assert_eq!(
            seconds_to_ns("1403636580.049999952"),
            Some(1_403_636_580_049_999_952)
        );
        // Past the ninth decimal: half away from zero.
        assert_eq!(seconds_to_ns("0.0000000015"), Some(2));
        assert_eq!(seconds_to_ns("0.0000000014999"), Some(1));
        assert_eq!(seconds_to_ns("-0.0000000015"), Some(-2));
        assert_eq!(seconds_to_ns("1.4e9"), Some(1_400_000_000_000_000_000));
        assert_eq!(seconds_to_ns("9223372036.854775807"), Some(i64::MAX));
        assert_eq!(seconds_to_ns("9223372036.854775808"), None);
        assert_eq!(seconds_to_ns("99999999999999999999999"), None);
        assert_eq!(seconds_to_ns("1e30"), None);
        assert_eq!(seconds_to_ns("-"), None);
        assert_eq!(seconds_to_ns("."), None);
        assert_eq!(ns_to_text(-1_500_000_001), "-1.500000001");
        let p = tmp("t-range.txt");
        std::fs::write(&p, "1e30 0 0 0 0 0 0 1\n").unwrap();
        let e = read_tum(&p).unwrap_err().to_string();
        assert!(e.contains("t-range.txt:1:") && e.contains("beyond"), "{e}");
        std::fs::remove_file(&p).unwrap();
    }

    #[test]
    fn objects_round_trip_and_a_cut_file_is_an_error() {
        let o = ObjectRecord {
            id: 3,
            centroid: [0.5, 0.25, 0.125],
            axis: [0.0, 0.0, 1.0],
            eigenvalues: [3e-3, 1e-3, 1e-4],
            covariance: [[1e-3, 0.0, 0.0], [0.0, 1e-3, 0.0], [0.0, 0.0, 3e-3]],
            points: 120,
            first_seen: 0.5,
            last_seen: 4.0,
            label: Some("cola".into()),
            category: Some("can".into()),
            confidence: Some(0.75),
            rejected: Some(false),
            views: Some(12),
        };
        let p = tmp("o.json");
        write_objects(&p, std::slice::from_ref(&o)).unwrap();
        assert_eq!(read_objects(&p).unwrap(), vec![o]);
        let text = std::fs::read_to_string(&p).unwrap();
        std::fs::write(&p, &text[..text.len() / 2]).unwrap();
        let e = read_objects(&p).unwrap_err().to_string();
        assert!(e.contains("o.json"), "{e}");
        std::fs::remove_file(&p).unwrap();
    }
}
