//! `aerograsp eval`: a run's outputs against the recording's ground truth.

use std::path::{Path, PathBuf};

use aerograsp::evaluation::{
    align_trajectory, match_objects, transform_object, AlignKind, ObjectPoint, ObjectScores,
    Stamped,
};
use aerograsp::formats::euroc::{read_recording, GroundTruth, ObjectTruth};
use aerograsp::formats::results::{read_objects, read_tum, ObjectRecord};
use aerograsp::formats::write_atomic;
use aerograsp::pipeline::Config;
use aerograsp::stages::recognition::NOT_AN_OBJECT;
use aerograsp::{Error, Result};
use clap::Args;
use nalgebra::{Matrix4, Quaternion, UnitQuaternion, Vector3};
use serde::Serialize;

use crate::commands::run::load_config;
use crate::common::emit;

/// Arguments of `eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// The recording that was run, with its ground truth (`state_groundtruth_estimate0`,
    /// `objects0`).
    dataset: PathBuf,
    /// The output folder of `aerograsp run`; eval.json and errors.png are written into it.
    out: PathBuf,
    /// A candidate matches a true object within this distance, metres.
    #[arg(long, default_value_t = 0.05, value_parser = crate::common::positive, allow_negative_numbers = true)]
    radius: f64,
    /// The configuration the run used (its depth range and image ROI decide which objects the
    /// camera saw). Default: the defaults.
    #[arg(long)]
    config: Option<PathBuf>,
    /// How the trajectory is aligned to the ground truth: `se3` (Umeyama, rotation and
    /// translation) or `yaw` (a rotation about the vertical and a translation: the run's world
    /// is gravity-aligned like the ground truth's, so a tilt that SE(3) fits to a short
    /// trajectory's noise moves the objects, a metre or two away, by centimetres).
    #[arg(long, value_parser = parse_align, default_value = "se3")]
    align: AlignKind,
}

fn parse_align(s: &str) -> std::result::Result<AlignKind, String> {
    AlignKind::ALL
        .into_iter()
        .find(|k| k.name() == s)
        .ok_or_else(|| format!("{s:?} is neither se3 nor yaw"))
}

/// Mean and standard deviation.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Population standard deviation.
    pub std: f64,
}

/// One matched object in `eval.json`.
#[derive(Clone, Debug, Serialize)]
pub struct MatchRecord {
    /// The candidate's id.
    pub candidate: u32,
    /// The true object's id.
    pub truth: u32,
    /// Its name in the recording.
    pub name: String,
    /// Centroid error, metres.
    pub centroid_error: f64,
    /// Axis error, radians.
    pub axis_error: f64,
}

/// What `eval` measures (and writes to `eval.json`).
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    /// RMSE of the positions after the alignment, metres.
    pub ate_rmse: f64,
    /// The alignment: `"se3"` or `"yaw"`.
    pub align: &'static str,
    /// Poses compared.
    pub poses: usize,
    /// Candidates in objects.json.
    pub candidates: usize,
    /// True objects the left camera saw.
    pub visible_objects: usize,
    /// True objects in the recording.
    pub objects: usize,
    /// Matched candidates.
    pub matched: usize,
    /// Matched / candidates; `null` without candidates.
    pub precision: Option<f64>,
    /// Matched / visible objects; `null` when the camera saw none.
    pub recall: Option<f64>,
    /// Harmonic mean of precision and recall, `2·matched / (candidates + visible objects)`;
    /// `null` only without either.
    pub f_score: Option<f64>,
    /// Centroid error of the matches, metres.
    pub centroid_error: Option<MeanStd>,
    /// Dominant-axis angle error of the matches, radians, sign ignored.
    pub axis_error: Option<MeanStd>,
    /// The matches.
    pub matches: Vec<MatchRecord>,
    /// The matching radius, metres.
    pub radius: f64,
    /// The alignment, ground-truth world ← run's world, row-major.
    pub alignment: [[f64; 4]; 4],
    /// Recognition scores (the paper's Table 2), when objects.json has labels.
    pub recognition: Option<RecognitionScores>,
}

/// Precision, recall and F-score of labels at one granularity (the paper's Table 2): a
/// prediction is a candidate with a label other than "not an object"; it is right when the
/// candidate matches a true object and the label is the object's name (category). A rejected
/// candidate predicts nothing.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct LabelScores {
    /// Candidates labelled (not rejected).
    pub predictions: usize,
    /// Of them, matched to a true object of that name (category).
    pub correct: usize,
    /// Correct / predictions (0 without predictions).
    pub precision: f64,
    /// Correct / visible objects.
    pub recall: f64,
    /// Harmonic mean.
    pub f_score: f64,
}

impl LabelScores {
    fn new(predictions: usize, correct: usize, visible: usize) -> Self {
        let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
        let (p, r) = (ratio(correct, predictions), ratio(correct, visible));
        Self {
            predictions,
            correct,
            precision: p,
            recall: r,
            f_score: if p + r > 0.0 {
                2.0 * p * r / (p + r)
            } else {
                0.0
            },
        }
    }
}

/// Recognition scores per granularity.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct RecognitionScores {
    /// Object labels.
    pub objects: Option<LabelScores>,
    /// Category labels.
    pub categories: Option<LabelScores>,
    /// Candidates marked rejected.
    pub rejected: usize,
}

/// A score with three decimals, `-` when undefined (no candidates, say).
fn score(v: Option<f64>) -> String {
    v.map_or_else(|| "-".into(), |v| format!("{v:.3}"))
}

impl EvalReport {
    /// The table `eval` prints.
    pub fn table(&self) -> Vec<String> {
        let ms = |m: Option<MeanStd>, unit: &str, scale: f64| match m {
            Some(m) => format!("{:.4} ± {:.4} {unit}", m.mean * scale, m.std * scale),
            None => "-".into(),
        };
        let mut lines = vec![
            format!(
                "trajectory ATE RMSE    {:.4} m over {} poses ({} alignment)",
                self.ate_rmse, self.poses, self.align
            ),
            format!(
                "candidates             {} ({} matched within {} m)",
                self.candidates, self.matched, self.radius
            ),
            format!(
                "objects seen           {} of {}",
                self.visible_objects, self.objects
            ),
            format!(
                "precision / recall / F {} / {} / {}",
                score(self.precision),
                score(self.recall),
                score(self.f_score)
            ),
            format!(
                "centroid error         {}",
                ms(self.centroid_error, "m", 1.0)
            ),
            format!("axis error             {}", ms(self.axis_error, "rad", 1.0)),
        ];
        if let Some(r) = &self.recognition {
            for (name, l) in [("objects", r.objects), ("categories", r.categories)] {
                if let Some(l) = l {
                    lines.push(format!(
                        "{name:<10} P / R / F {:.3} / {:.3} / {:.3} ({} of {} labels right)",
                        l.precision, l.recall, l.f_score, l.correct, l.predictions
                    ));
                }
            }
            lines.push(format!("rejected               {} candidates", r.rejected));
        }
        lines
    }
}

fn mean_std(v: Option<(f64, f64)>) -> Option<MeanStd> {
    v.map(|(mean, std)| MeanStd { mean, std })
}

/// The ground-truth body pose nearest in time to `t_ns`.
fn truth_pose(gt: &[GroundTruth], t_ns: i64) -> Option<Matrix4<f64>> {
    let i = gt.partition_point(|g| g.t_ns < t_ns);
    let g = [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|k| gt.get(k))
        .min_by_key(|g| (g.t_ns - t_ns).unsigned_abs())?;
    let [w, x, y, z] = g.q_wxyz;
    let mut m = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)).to_homogeneous();
    m.fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&Vector3::from(g.position));
    Some(m)
}

fn parse_error(path: &Path, line: usize, what: &str) -> Error {
    Error::parse(path, line, what.to_string())
}

/// Per frame of frames.jsonl: time (s), blurry, and the candidates (id, centroid, axis).
type FrameCandidates = (f64, i64, bool, Vec<ObjectPoint>);

fn read_frames(path: &Path) -> Result<Vec<FrameCandidates>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut out = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let v: serde_json::Value =
            serde_json::from_str(line).map_err(|e| Error::parse(path, i + 1, e.to_string()))?;
        let num = |v: &serde_json::Value| v.as_f64().filter(|x| x.is_finite());
        let vec3 = |v: &serde_json::Value| -> Option<[f64; 3]> {
            let a = v.as_array()?;
            match a.as_slice() {
                [x, y, z] => Some([num(x)?, num(y)?, num(z)?]),
                _ => None,
            }
        };
        let t = num(&v["t"]).ok_or_else(|| parse_error(path, i + 1, "no time \"t\""))?;
        let t_ns = v["t_ns"]
            .as_i64()
            .ok_or_else(|| parse_error(path, i + 1, "no \"t_ns\""))?;
        let blurry = v["blur"]["blurry"]
            .as_bool()
            .ok_or_else(|| parse_error(path, i + 1, "no \"blur.blurry\""))?;
        let cands = v["candidates"]
            .as_array()
            .ok_or_else(|| parse_error(path, i + 1, "no \"candidates\""))?
            .iter()
            .map(|c| {
                Some(ObjectPoint {
                    id: u32::try_from(c["id"].as_u64()?).ok()?,
                    position: vec3(&c["centroid"])?,
                    axis: vec3(&c["axis"])?,
                    equal_axes: [None; 2],
                })
            })
            .collect::<Option<Vec<_>>>()
            .ok_or_else(|| parse_error(path, i + 1, "a candidate without id, centroid or axis"))?;
        out.push((t, t_ns, blurry, cands));
    }
    Ok(out)
}

/// The true object's axes (world frame) as long as its dominant one, the dominant one itself
/// left out: for a box with a square footprint the other side, for a cube the other two.
/// Lengths within 1 mm are equal. An object whose dominant axis is not its longest (a
/// symmetry axis) has none.
fn equal_axes(o: &ObjectTruth) -> [Option<[f64; 3]>; 2] {
    let [w, x, y, z] = o.orientation;
    let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    let longest = o.size.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let axes: Vec<Vector3<f64>> = (0..3)
        .filter(|&i| o.size[i] >= longest - 1e-3)
        .map(|i| q * Vector3::ith(i, 1.0))
        .collect();
    let dominant = Vector3::from(o.dominant_axis);
    if !axes.iter().any(|a| a.dot(&dominant).abs() > 1.0 - 1e-9) {
        return [None; 2];
    }
    let mut out = [None; 2];
    for (slot, a) in out
        .iter_mut()
        .zip(axes.iter().filter(|a| a.dot(&dominant).abs() <= 1.0 - 1e-9))
    {
        *slot = Some([a.x, a.y, a.z]);
    }
    out
}

/// Evaluates the run in `out` against `dataset` and writes `eval.json` and `errors.png`.
pub fn evaluate(
    dataset: &Path,
    out: &Path,
    radius: f64,
    align: AlignKind,
    config: &Config,
) -> Result<EvalReport> {
    if !(radius.is_finite() && radius > 0.0) {
        return Err(Error::param("radius", format!("{radius} is not > 0")));
    }
    let rec = read_recording(dataset)?;
    if rec.ground_truth.is_empty() {
        return Err(Error::param(
            "dataset",
            format!(
                "{}: no mav0/state_groundtruth_estimate0/data.csv to compare with",
                dataset.display()
            ),
        ));
    }
    let objects_path = dataset.join("mav0").join("objects0").join("objects.json");
    if !objects_path.exists() {
        // Without it every candidate would score as unmatched against no object (recall 1).
        return Err(Error::param(
            "dataset",
            format!(
                "{}: missing: no ground-truth objects to score the candidates against",
                objects_path.display()
            ),
        ));
    }
    let traj_path = out.join("trajectory.txt");
    let trajectory = read_tum(&traj_path)?;
    let objects = read_objects(&out.join("objects.json"))?;
    let frames = read_frames(&out.join("frames.jsonl"))?;

    let truth: Vec<Stamped> = rec
        .ground_truth
        .iter()
        .map(|g| Stamped {
            t: g.t_ns as f64 * 1e-9,
            position: g.position,
        })
        .collect();
    let estimate: Vec<Stamped> = trajectory
        .iter()
        .map(|p| Stamped {
            t: p.t_ns as f64 * 1e-9,
            position: p.position,
        })
        .collect();
    let alignment = align_trajectory(&estimate, &truth, align).ok_or_else(|| {
        Error::param(
            "trajectory",
            format!(
                "{}: {}: cannot align",
                traj_path.display(),
                match align {
                    AlignKind::Se3 => {
                        "fewer than three poses within the ground truth's time span, or all on \
                         one line"
                    }
                    AlignKind::Yaw => {
                        "fewer than two poses within the ground truth's time span, or all on \
                         one vertical"
                    }
                }
            ),
        )
    })?;

    // The objects the left camera saw: centre in the ROI and the depth range in at least
    // `history` sharp frames (TCVF needs as many).
    let cam = &rec.cam0.sensor;
    let roi = config.camera.roi;
    let m = &config.matching;
    let mut seen = vec![0usize; rec.objects.len()];
    for (_, t_ns, blurry, _) in &frames {
        if *blurry {
            continue;
        }
        let Some(body) = truth_pose(&rec.ground_truth, *t_ns) else {
            continue;
        };
        let Some(cam_from_world) = (body * cam.t_bs).try_inverse() else {
            continue;
        };
        for (k, o) in rec.objects.iter().enumerate() {
            let c = cam_from_world.transform_point(&Vector3::from(o.position).into());
            if c.z < m.min_depth || c.z > m.max_depth {
                continue;
            }
            if let Some([u, v]) = cam.project(&c.coords) {
                if u >= f64::from(roi[0])
                    && v >= f64::from(roi[1])
                    && u < f64::from(roi[2])
                    && v < f64::from(roi[3])
                {
                    seen[k] += 1;
                }
            }
        }
    }
    let truths: Vec<ObjectPoint> = rec
        .objects
        .iter()
        .zip(&seen)
        .filter(|(_, &n)| n >= config.map.history)
        .map(|(o, _)| ObjectPoint {
            id: o.id,
            position: o.position,
            axis: o.dominant_axis,
            equal_axes: equal_axes(o),
        })
        .collect();
    let t = &alignment.transform;
    let cands: Vec<ObjectPoint> = objects
        .iter()
        .map(|o| {
            transform_object(
                t,
                &ObjectPoint {
                    id: o.id,
                    position: o.centroid,
                    axis: o.axis,
                    equal_axes: [None; 2],
                },
            )
        })
        .collect();
    let scores: ObjectScores = match_objects(&cands, &truths, radius);
    let name = |id: u32| {
        rec.objects
            .iter()
            .find(|o| o.id == id)
            .map(|o| o.name.clone())
            .unwrap_or_default()
    };
    let report = EvalReport {
        ate_rmse: alignment.ate_rmse,
        align: align.name(),
        poses: alignment.poses,
        candidates: scores.candidates,
        visible_objects: truths.len(),
        objects: rec.objects.len(),
        matched: scores.matches.len(),
        precision: scores.precision(),
        recall: scores.recall(),
        f_score: scores.f_score(),
        centroid_error: mean_std(scores.centroid_error()),
        axis_error: mean_std(scores.axis_error()),
        matches: scores
            .matches
            .iter()
            .map(|m| MatchRecord {
                candidate: m.candidate,
                truth: m.truth,
                name: name(m.truth),
                centroid_error: m.centroid_error,
                axis_error: m.axis_error,
            })
            .collect(),
        radius,
        alignment: [0, 1, 2, 3].map(|r| [0, 1, 2, 3].map(|c| alignment.transform[(r, c)])),
        recognition: recognition_scores(&objects, &scores, &rec.objects, truths.len()),
    };
    let mut json = serde_json::to_string_pretty(&report)
        .map_err(|e| Error::param("eval.json", format!("cannot encode: {e}")))?;
    json.push('\n');
    write_atomic(&out.join("eval.json"), json.as_bytes())?;

    // Errors over time per true object (the paper's Fig. 14).
    let mut series: Vec<crate::plot::ErrorSeries> =
        truths.iter().map(|g| (g.id, Vec::new())).collect();
    for (time, _, _, frame_cands) in &frames {
        let moved: Vec<ObjectPoint> = frame_cands.iter().map(|c| transform_object(t, c)).collect();
        for m in match_objects(&moved, &truths, radius).matches {
            if let Some((_, s)) = series.iter_mut().find(|(id, _)| *id == m.truth) {
                s.push((*time, m.centroid_error, m.axis_error));
            }
        }
    }
    series.retain(|(_, s)| !s.is_empty());
    crate::plot::errors_png(&out.join("errors.png"), &series, radius)?;
    Ok(report)
}

/// Table 2's scores from the labels of objects.json, or `None` when it has none.
fn recognition_scores(
    objects: &[ObjectRecord],
    scores: &ObjectScores,
    truth: &[ObjectTruth],
    visible: usize,
) -> Option<RecognitionScores> {
    if objects
        .iter()
        .all(|o| o.label.is_none() && o.category.is_none())
    {
        return None;
    }
    let matched = |id: u32| {
        let m = scores.matches.iter().find(|m| m.candidate == id)?;
        truth.iter().find(|o| o.id == m.truth)
    };
    let score = |label: &dyn Fn(&ObjectRecord) -> Option<&String>,
                 of: &dyn Fn(&ObjectTruth) -> &String| {
        if objects.iter().all(|o| label(o).is_none()) {
            return None;
        }
        let predicted: Vec<&ObjectRecord> = objects
            .iter()
            .filter(|o| o.rejected != Some(true) && label(o).is_some_and(|l| l != NOT_AN_OBJECT))
            .collect();
        let correct = predicted
            .iter()
            .filter(|o| matched(o.id).is_some_and(|t| label(o) == Some(of(t))))
            .count();
        Some(LabelScores::new(predicted.len(), correct, visible))
    };
    Some(RecognitionScores {
        objects: score(&|o| o.label.as_ref(), &|t| &t.name),
        categories: score(&|o| o.category.as_ref(), &|t| &t.category),
        rejected: objects.iter().filter(|o| o.rejected == Some(true)).count(),
    })
}

/// Evaluates and prints the table.
pub fn run(a: EvalArgs) -> Result<()> {
    let config = load_config(a.config.as_deref())?;
    let r = evaluate(&a.dataset, &a.out, a.radius, a.align, &config)?;
    emit(r.table().into_iter())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn object(size: [f64; 3], yaw: f64, dominant_axis: [f64; 3]) -> ObjectTruth {
        let h = yaw / 2.0;
        ObjectTruth {
            id: 1,
            name: "o".into(),
            category: "box".into(),
            position: [0.0; 3],
            orientation: [h.cos(), 0.0, 0.0, h.sin()],
            size,
            dominant_axis,
        }
    }

    #[test]
    fn only_sides_as_long_as_the_dominant_axis_are_equal_axes() {
        let yaw = 0.3f64;
        let (c, s) = (yaw.cos(), yaw.sin());
        // A square footprint: the other side, turned by the yaw.
        let e = equal_axes(&object([0.12, 0.12, 0.07], yaw, [c, s, 0.0]));
        let a = e[0].unwrap();
        assert!(
            (a[0] + s).abs() < 1e-12 && (a[1] - c).abs() < 1e-12,
            "{a:?}"
        );
        assert_eq!(e[1], None);
        // Sides 2 mm apart, a can, a cube.
        assert_eq!(
            equal_axes(&object([0.122, 0.12, 0.07], yaw, [c, s, 0.0])),
            [None; 2]
        );
        assert_eq!(
            equal_axes(&object([0.066, 0.066, 0.122], yaw, [0.0, 0.0, 1.0])),
            [None; 2]
        );
        let cube = equal_axes(&object([0.1; 3], 0.0, [1.0, 0.0, 0.0]));
        assert!(cube.iter().all(Option::is_some), "{cube:?}");
        // A dominant axis that is none of the longest sides (a symmetry axis): none.
        assert_eq!(
            equal_axes(&object([0.1, 0.1, 0.05], 0.0, [0.0, 0.0, 1.0])),
            [None; 2]
        );
    }
}
