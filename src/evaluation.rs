//! Evaluation against ground truth, as `aerograsp eval` reports it: the trajectory aligned to
//! the ground truth by Umeyama's method (SE(3), no scale) or by a yaw and a translation (two
//! gravity-aligned frames), its absolute trajectory error, and
//! the candidate objects matched to the true ones (precision, recall, F-score, centroid and
//! dominant-axis errors: the paper's Table 3).

use nalgebra::{Matrix3, Matrix4, Vector3};

/// The rigid transform `T` (rotation and translation, no scale) that minimises
/// `Σ |T a_i − b_i|²` (Umeyama 1991, with the reflection guard); `None` for fewer than three
/// pairs, or when the points are collinear or coincide (the rotation is then open).
pub fn umeyama(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Option<Matrix4<f64>> {
    let (n, ma, mb) = means(a, b, 3)?;
    let mut cov = Matrix3::zeros();
    for (p, q) in a.iter().zip(b) {
        cov += (q - mb) * (p - ma).transpose();
    }
    cov /= n as f64;
    let svd = cov.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let s = &svd.singular_values;
    // Rank below 2: the rotation about the points' line is undetermined.
    if s[1] <= 1e-12 * s[0].max(1e-300) {
        return None;
    }
    let mut d = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    Some(rotation_then_means(u * d * v_t, &ma, &mb))
}

/// The number of pairs and the means of `a` and `b`; `None` for fewer than `min` pairs or
/// lengths that differ.
fn means(
    a: &[Vector3<f64>],
    b: &[Vector3<f64>],
    min: usize,
) -> Option<(usize, Vector3<f64>, Vector3<f64>)> {
    let n = a.len();
    if n < min || b.len() != n {
        return None;
    }
    let ma = a.iter().sum::<Vector3<f64>>() / n as f64;
    let mb = b.iter().sum::<Vector3<f64>>() / n as f64;
    Some((n, ma, mb))
}

/// The transform that turns by `r` and takes the mean `ma` onto `mb`.
fn rotation_then_means(r: Matrix3<f64>, ma: &Vector3<f64>, mb: &Vector3<f64>) -> Matrix4<f64> {
    let t = mb - r * ma;
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
    m
}

/// The rotation about z and the translation that minimise `Σ |T a_i − b_i|²`: the alignment
/// of two frames that share their vertical (both gravity-aligned), where a tilt can only be a
/// fit to noise. `None` for fewer than two pairs or no horizontal spread (the yaw is open).
pub fn yaw_alignment(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Option<Matrix4<f64>> {
    let (_, ma, mb) = means(a, b, 2)?;
    // The yaw that turns the centred horizontal components of `a` onto those of `b`.
    let (mut sin, mut cos, mut spread) = (0.0, 0.0, 0.0);
    for (p, q) in a.iter().zip(b) {
        let (p, q) = (p - ma, q - mb);
        sin += p.x * q.y - p.y * q.x;
        cos += p.x * q.x + p.y * q.y;
        spread += p.x * p.x + p.y * p.y;
    }
    if spread.is_nan() || spread <= 1e-18 || (sin == 0.0 && cos == 0.0) {
        return None;
    }
    let yaw = sin.atan2(cos);
    let r = *nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), yaw).matrix();
    Some(rotation_then_means(r, &ma, &mb))
}

/// How [`align_trajectory`] aligns.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum AlignKind {
    /// Rotation and translation ([`umeyama`]).
    #[default]
    Se3,
    /// Yaw and translation ([`yaw_alignment`]).
    Yaw,
}

impl AlignKind {
    /// Every kind.
    pub const ALL: [AlignKind; 2] = [AlignKind::Se3, AlignKind::Yaw];

    /// Its name as `eval --align` and `eval.json` spell it.
    pub fn name(self) -> &'static str {
        match self {
            AlignKind::Se3 => "se3",
            AlignKind::Yaw => "yaw",
        }
    }
}

/// A position at a time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stamped {
    /// Seconds.
    pub t: f64,
    /// Metres.
    pub position: [f64; 3],
}

/// The ground truth's position at `t`, linearly interpolated; `None` outside its time span.
/// `truth` must be sorted by time.
pub fn interpolate(truth: &[Stamped], t: f64) -> Option<[f64; 3]> {
    let i = truth.partition_point(|s| s.t < t);
    let b = truth.get(i)?;
    if b.t == t {
        return Some(b.position);
    }
    let a = truth.get(i.checked_sub(1)?)?;
    let w = (t - a.t) / (b.t - a.t);
    Some([0, 1, 2].map(|k| a.position[k] + w * (b.position[k] - a.position[k])))
}

/// A trajectory aligned to the ground truth.
#[derive(Clone, Debug, PartialEq)]
pub struct Alignment {
    /// Ground-truth world ← estimate world.
    pub transform: Matrix4<f64>,
    /// Root-mean-square position error after the alignment, metres.
    pub ate_rmse: f64,
    /// Poses compared (those within the ground truth's time span).
    pub poses: usize,
    /// Each compared pose's time and error, seconds and metres.
    pub errors: Vec<(f64, f64)>,
}

/// Aligns `estimate` to `truth` (both sorted by time) on the positions at the estimate's times,
/// by [`umeyama`] or [`yaw_alignment`]; `None` when too few poses overlap the truth or they
/// leave the rotation open.
pub fn align_trajectory(
    estimate: &[Stamped],
    truth: &[Stamped],
    kind: AlignKind,
) -> Option<Alignment> {
    let (mut a, mut b, mut times) = (Vec::new(), Vec::new(), Vec::new());
    for e in estimate {
        if let Some(g) = interpolate(truth, e.t) {
            a.push(Vector3::from(e.position));
            b.push(Vector3::from(g));
            times.push(e.t);
        }
    }
    let transform = match kind {
        AlignKind::Se3 => umeyama(&a, &b)?,
        AlignKind::Yaw => yaw_alignment(&a, &b)?,
    };
    let errors: Vec<(f64, f64)> = a
        .iter()
        .zip(&b)
        .zip(&times)
        .map(|((p, q), &t)| {
            (
                t,
                (transform.transform_point(&(*p).into()).coords - q).norm(),
            )
        })
        .collect();
    let ate_rmse = (errors.iter().map(|e| e.1 * e.1).sum::<f64>() / errors.len() as f64).sqrt();
    Some(Alignment {
        transform,
        ate_rmse,
        poses: errors.len(),
        errors,
    })
}

/// An object for [`match_objects`]: an id, a position and a unit axis, metres, one world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObjectPoint {
    /// Identifier.
    pub id: u32,
    /// Centre (a candidate's centroid, a true object's position), metres.
    pub position: [f64; 3],
    /// Unit dominant axis.
    pub axis: [f64; 3],
    /// A true object's other axes as long as `axis` (a box with a square footprint has one, a
    /// cube two): its dominant axis is any of them, and the axis error is to the nearest.
    pub equal_axes: [Option<[f64; 3]>; 2],
}

/// One matched pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ObjectMatch {
    /// The candidate's id.
    pub candidate: u32,
    /// The true object's id.
    pub truth: u32,
    /// Centroid error, metres.
    pub centroid_error: f64,
    /// Angle between the axes, radians, sign ignored (0 ..= π/2).
    pub axis_error: f64,
}

/// How candidates compare with the true objects.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectScores {
    /// The matched pairs, nearest first.
    pub matches: Vec<ObjectMatch>,
    /// Candidates.
    pub candidates: usize,
    /// True objects counted (those the camera saw).
    pub truths: usize,
}

impl ObjectScores {
    /// Matched candidates over all candidates; `None` when there are no candidates (nothing
    /// was claimed, so there is no precision to speak of).
    pub fn precision(&self) -> Option<f64> {
        ratio(self.matches.len(), self.candidates)
    }

    /// Matched true objects over the true objects counted; `None` when none are counted.
    pub fn recall(&self) -> Option<f64> {
        ratio(self.matches.len(), self.truths)
    }

    /// Harmonic mean of precision and recall, `2·matched / (candidates + truths)`: 0 when one of
    /// them is undefined and the other is not (nothing found, or nothing to find but
    /// candidates); `None` only when there are neither candidates nor true objects.
    pub fn f_score(&self) -> Option<f64> {
        ratio(2 * self.matches.len(), self.candidates + self.truths)
    }

    /// Mean and population standard deviation of the centroid errors, metres.
    pub fn centroid_error(&self) -> Option<(f64, f64)> {
        mean_std(self.matches.iter().map(|m| m.centroid_error))
    }

    /// Mean and population standard deviation of the axis errors, radians.
    pub fn axis_error(&self) -> Option<(f64, f64)> {
        mean_std(self.matches.iter().map(|m| m.axis_error))
    }
}

fn ratio(a: usize, b: usize) -> Option<f64> {
    (b != 0).then(|| a as f64 / b as f64)
}

fn mean_std(v: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let v: Vec<f64> = v.collect();
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    let s = (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n).sqrt();
    Some((m, s))
}

/// Angle between two axes, sign ignored, radians.
pub fn axis_angle(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let (a, b) = (Vector3::from(*a), Vector3::from(*b));
    let d = a.norm() * b.norm();
    if d == 0.0 {
        return std::f64::consts::FRAC_PI_2;
    }
    (a.dot(&b).abs() / d).clamp(0.0, 1.0).acos()
}

/// Matches `candidates` (already in the truth's frame) to `truths`: repeatedly the nearest
/// candidate–truth pair among those not yet matched, while nearer than `radius`; ties by
/// candidate then truth order. Every truth given is counted in the recall.
pub fn match_objects(
    candidates: &[ObjectPoint],
    truths: &[ObjectPoint],
    radius: f64,
) -> ObjectScores {
    let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
    for (i, c) in candidates.iter().enumerate() {
        for (j, g) in truths.iter().enumerate() {
            let d = (Vector3::from(c.position) - Vector3::from(g.position)).norm();
            if d < radius {
                pairs.push((d, i, j));
            }
        }
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    let (mut used_c, mut used_g) = (vec![false; candidates.len()], vec![false; truths.len()]);
    let mut matches = Vec::new();
    for (d, i, j) in pairs {
        if used_c[i] || used_g[j] {
            continue;
        }
        used_c[i] = true;
        used_g[j] = true;
        matches.push(ObjectMatch {
            candidate: candidates[i].id,
            truth: truths[j].id,
            centroid_error: d,
            axis_error: std::iter::once(truths[j].axis)
                .chain(truths[j].equal_axes.iter().flatten().copied())
                .map(|a| axis_angle(&candidates[i].axis, &a))
                .fold(std::f64::consts::FRAC_PI_2, f64::min),
        });
    }
    ObjectScores {
        matches,
        candidates: candidates.len(),
        truths: truths.len(),
    }
}

/// `p` moved by `t`, and axis `a` turned by it.
pub fn transform_object(t: &Matrix4<f64>, o: &ObjectPoint) -> ObjectPoint {
    let p = t.transform_point(&Vector3::from(o.position).into());
    let r = t.fixed_view::<3, 3>(0, 0);
    let turn = |a: &[f64; 3]| {
        let a = r * Vector3::from(*a);
        [a.x, a.y, a.z]
    };
    ObjectPoint {
        id: o.id,
        position: [p.x, p.y, p.z],
        axis: turn(&o.axis),
        equal_axes: o.equal_axes.map(|a| a.as_ref().map(turn)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn umeyama_recovers_a_rigid_motion_and_refuses_a_line() {
        let r = Rotation3::from_axis_angle(
            &nalgebra::Unit::new_normalize(Vector3::new(0.2, -1.0, 0.4)),
            0.7,
        );
        let t = Vector3::new(1.0, -2.0, 0.5);
        let a: Vec<Vector3<f64>> = (0..20)
            .map(|i| {
                let f = i as f64;
                Vector3::new(f.sin() * 3.0, (f * 0.7).cos(), f * 0.1)
            })
            .collect();
        let b: Vec<Vector3<f64>> = a.iter().map(|p| r * p + t).collect();
        let m = umeyama(&a, &b).unwrap();
        assert!((m.fixed_view::<3, 3>(0, 0) - r.matrix()).amax() < 1e-12);
        assert!((m.fixed_view::<3, 1>(0, 3) - t).amax() < 1e-12);
        let line: Vec<Vector3<f64>> = (0..5).map(|i| Vector3::x() * i as f64).collect();
        assert_eq!(umeyama(&line, &line), None);
        assert_eq!(umeyama(&a[..2], &b[..2]), None);
    }

    #[test]
    fn a_trajectory_moved_rigidly_has_zero_error_and_interpolation_is_linear() {
        let truth: Vec<Stamped> = (0..100)
            .map(|i| {
                let t = i as f64 * 0.01;
                Stamped {
                    t,
                    position: [t.sin(), t * t, 0.3 * t],
                }
            })
            .collect();
        assert_eq!(interpolate(&truth, 0.005).map(|p| p[2]), Some(0.3 * 0.005));
        assert_eq!(interpolate(&truth, 5.0), None);
        assert_eq!(interpolate(&truth, -1.0), None);
        let m = Rotation3::from_euler_angles(0.1, 0.2, 0.3);
        let est: Vec<Stamped> = truth
            .iter()
            .map(|s| {
                let p = m * Vector3::from(s.position) + Vector3::new(4.0, 5.0, 6.0);
                Stamped {
                    t: s.t,
                    position: [p.x, p.y, p.z],
                }
            })
            .collect();
        let a = align_trajectory(&est, &truth, AlignKind::Se3).unwrap();
        assert!(a.ate_rmse < 1e-9, "{}", a.ate_rmse);
        assert_eq!(a.poses, 100);
        // A 1 cm offset along one axis on every other pose: RMSE of 1 cm / √2 about its mean.
        let noisy: Vec<Stamped> = est
            .iter()
            .enumerate()
            .map(|(i, s)| Stamped {
                t: s.t,
                position: [
                    s.position[0] + if i % 2 == 0 { 0.01 } else { 0.0 },
                    s.position[1],
                    s.position[2],
                ],
            })
            .collect();
        let a = align_trajectory(&noisy, &truth, AlignKind::Se3).unwrap();
        assert!((a.ate_rmse - 0.005).abs() < 2e-4, "{}", a.ate_rmse);
    }

    #[test]
    fn the_yaw_alignment_finds_a_yaw_and_fits_no_tilt_to_noise() {
        let a: Vec<Vector3<f64>> = (0..50)
            .map(|i| {
                let f = i as f64 * 0.1;
                Vector3::new(0.4 * f.sin(), 0.3 * (0.7 * f).cos(), 1.0 + 0.05 * f.sin())
            })
            .collect();
        let yaw = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.4);
        let t = Vector3::new(1.0, -2.0, 0.5);
        let b: Vec<Vector3<f64>> = a.iter().map(|p| yaw * p + t).collect();
        let m = yaw_alignment(&a, &b).unwrap();
        assert!((m.fixed_view::<3, 3>(0, 0) - yaw.matrix()).amax() < 1e-12);
        assert!((m.fixed_view::<3, 1>(0, 3) - t).amax() < 1e-12);
        // Vertical noise correlated with x (1 cm over the 0.8 m path): SE(3) tilts to fit
        // it, which moves a point 1.5 m away by centimetres; the yaw alignment does not.
        let noisy: Vec<Vector3<f64>> = b
            .iter()
            .zip(&a)
            .map(|(q, p)| q + Vector3::new(0.0, 0.0, 0.0125 * p.x / 0.4))
            .collect();
        let far = Vector3::new(1.5, 0.0, 0.0);
        let se3 = umeyama(&a, &noisy).unwrap();
        let flat = yaw_alignment(&a, &noisy).unwrap();
        let truth = yaw * far + t;
        let err = |m: &Matrix4<f64>| (m.transform_point(&far.into()).coords - truth).norm();
        // (The yaw alignment keeps the noise's mean height, 2 mm.)
        assert!(err(&se3) > 0.03, "{}", err(&se3));
        assert!(err(&flat) < 0.003, "{}", err(&flat));
        assert_eq!(flat[(2, 2)], 1.0);
        // Too few poses, or no horizontal spread: none.
        assert_eq!(yaw_alignment(&a[..1], &b[..1]), None);
        let column: Vec<Vector3<f64>> = (0..5).map(|i| Vector3::z() * i as f64).collect();
        assert_eq!(yaw_alignment(&column, &column), None);
    }

    #[test]
    fn objects_match_nearest_first_within_the_radius() {
        let o = |id, x: f64, axis| ObjectPoint {
            id,
            position: [x, 0.0, 0.0],
            axis,
            equal_axes: [None; 2],
        };
        let truths = [o(10, 0.0, [0.0, 0.0, 1.0]), o(11, 1.0, [1.0, 0.0, 0.0])];
        // Candidate 1 is nearer truth 10 than candidate 2 is; candidate 3 is too far from both.
        let cands = [
            o(2, 0.03, [0.0, 0.0, 1.0]),
            o(1, 0.01, [0.0, 1.0, 1.0]),
            o(3, 0.5, [0.0, 0.0, 1.0]),
            o(4, 1.04, [-1.0, 0.0, 0.0]),
        ];
        let s = match_objects(&cands, &truths, 0.05);
        assert_eq!(s.matches.len(), 2);
        assert_eq!((s.matches[0].candidate, s.matches[0].truth), (1, 10));
        assert!((s.matches[0].axis_error - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
        assert_eq!((s.matches[1].candidate, s.matches[1].truth), (4, 11));
        assert!(s.matches[1].axis_error.abs() < 1e-12, "the sign is ignored");
        assert_eq!(s.precision(), Some(0.5));
        assert_eq!(s.recall(), Some(1.0));
        assert!((s.f_score().unwrap() - 2.0 / 3.0).abs() < 1e-12);
        let (m, sd) = s.centroid_error().unwrap();
        assert!((m - 0.025).abs() < 1e-12 && (sd - 0.015).abs() < 1e-12);
        let none = match_objects(&[], &truths, 0.05);
        assert_eq!(
            (none.precision(), none.recall(), none.f_score()),
            (None, Some(0.0), Some(0.0))
        );
        let nothing_to_find = match_objects(&cands, &[], 0.05);
        assert_eq!(
            (
                nothing_to_find.precision(),
                nothing_to_find.recall(),
                nothing_to_find.f_score()
            ),
            (Some(0.0), None, Some(0.0))
        );
        let empty = match_objects(&[], &[], 0.05);
        assert_eq!(
            (empty.precision(), empty.recall(), empty.f_score()),
            (None, None, None)
        );
        assert_eq!(none.centroid_error(), None);
        // A square footprint: the candidate's axis along the other equal side is no error.
        let square = ObjectPoint {
            equal_axes: [Some([0.0, 1.0, 0.0]), None],
            ..o(12, 2.0, [1.0, 0.0, 0.0])
        };
        let c = [o(5, 2.01, [0.1, 1.0, 0.0]), o(6, 0.0, [0.0, 0.0, 1.0])];
        let s = match_objects(&c, &[square], 0.05);
        assert!((s.matches[0].axis_error - 0.1f64.atan()).abs() < 1e-12);
        let turned = transform_object(
            &Rotation3::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2)
                .to_homogeneous(),
            &square,
        );
        let e = turned.equal_axes[0].unwrap();
        assert!((e[0] + 1.0).abs() < 1e-12 && e[1].abs() < 1e-12, "{e:?}");
    }
}
