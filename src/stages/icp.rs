//! Point-to-point ICP of a cloud to the map (paper Section 2.5): correspondences from the
//! `icp_nn` kernel on either backend, the rigid fit by SVD, PCL-style convergence and fitness,
//! and rejection of a result that moved too far from the EKF's guess.

use std::borrow::Cow;

use nalgebra::{Matrix3, Matrix4, Vector3};

use crate::compute::Engine;
use crate::fallback::icp_fit::{sum, FitState, FitSums, IcpFitParams, QUANTUM};
use crate::fallback::icp_nn::{self, MapGrid};
use crate::geometry::rigid::{
    from_rows_f32, orthonormalized, rigid_from_moments, rigid_inverse, rotation_deg, rows_f32,
};
use crate::{Error, Result};

/// When to reject an alignment (paper Appendix A). `f64::INFINITY` disables a test.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rejection {
    /// Largest fitness score (mean squared correspondence distance, map units²): Appendix A
    /// "ICP max fitting score", 0.05–0.1.
    pub max_fitness: f64,
    /// Largest distance between where the guess and the result put the source's origin (the
    /// camera), map units: 0.05–0.15 m.
    pub max_translation: f64,
    /// Largest rotation between the guess and the result, degrees: 10–20°.
    pub max_rotation_deg: f64,
}

impl Rejection {
    /// No rejection.
    pub const NONE: Rejection = Rejection {
        max_fitness: f64::INFINITY,
        max_translation: f64::INFINITY,
        max_rotation_deg: f64::INFINITY,
    };
}

impl Default for Rejection {
    /// The upper ends of Appendix A's ranges: fitness 0.1, translation 0.15 m, rotation 20°.
    fn default() -> Self {
        Self {
            max_fitness: 0.1,
            max_translation: 0.15,
            max_rotation_deg: 20.0,
        }
    }
}

/// [`IcpParams::rotation_epsilon`]'s default: 1 − cos θ for θ ≈ 0.0001° (1.5e-12).
pub const DEFAULT_ROTATION_EPSILON: f64 = 1.5e-12;

/// ICP parameters (Appendix A: max epsilon 0.001, iterations 10–50, max correspondence
/// distance 0.1–0.2 m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IcpParams {
    /// Largest distance of a correspondence, map units.
    pub max_correspondence: f64,
    /// Largest number of iterations.
    pub iterations: usize,
    /// Converged when an iteration moves the estimate by at most this squared translation
    /// (PCL's transformation epsilon), >= 0, and rotates it by at most `rotation_epsilon`.
    /// The kernels place the points in `f32`, so a positive value below the square of
    /// `2^-23` times the farthest placed point's distance from the origin counts as that
    /// square (a smaller move is rounding, and the iterations would wander within it); 0 runs
    /// every iteration (unless one moves by exactly nothing).
    pub epsilon: f64,
    /// Converged needs also `1 − cos θ <= rotation_epsilon` for the iteration's rotation
    /// angle θ, >= 0. PCL's rotation threshold (cos θ >= 0.99999) is 1e-5 (θ ≈ 0.26°), which
    /// stops a rigid alignment early (25 iterations, 0.028° off on a real scan where 30 reach
    /// 0.011°); the default [`DEFAULT_ROTATION_EPSILON`] is stricter.
    pub rotation_epsilon: f64,
    /// Rejection thresholds, relative to the initial guess.
    pub rejection: Rejection,
    /// What the alignment may change.
    pub mode: IcpMode,
    /// Each iteration drops the correspondences farther than this factor times their median
    /// distance (PCL's `CorrespondenceRejectorMedianDistance`); `None` keeps them all.
    pub median_factor: Option<f64>,
}

/// The degrees of freedom of an alignment.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum IcpMode {
    /// Rotation and translation (PCL's point-to-point ICP, the SVD of the correspondences).
    #[default]
    Rigid,
    /// Translation only, the guess's rotation kept: each step moves by the mean offset of the
    /// correspondences. For a pipeline whose orientation comes from the IMU (the paper's
    /// Section 2.6), where a free rotation fitted to a sparse cloud would couple into the
    /// position through the lever arm of the points.
    TranslationOnly,
    /// Translation only, over a known plane of the map (a floor): a correspondence whose map
    /// point lies within `band` of the plane `normal · x + offset = 0` pulls along the normal
    /// only (point-to-plane), any other pulls fully (point-to-point). A plane's dense points
    /// hold the cloud in the normal's direction and, along the plane, only at the guess (any
    /// shift finds a neighbour): along the plane the step is what the points off it say, and
    /// zero when fewer than three are off it. `normal` must be a unit vector.
    TranslationOnPlane {
        /// The plane's unit normal.
        normal: [f64; 3],
        /// The plane's offset: `normal · x + offset = 0` on the plane.
        offset: f64,
        /// Map points this close to the plane belong to it, map units.
        band: f64,
    },
}

/// The flag per map point that `icp_fit` takes: 1 for a point within the band of
/// [`IcpMode::TranslationOnPlane`]'s plane, 0 otherwise (every point in the other modes).
fn plane_flags(map: &[[f32; 3]], mode: &IcpMode) -> Vec<u32> {
    match *mode {
        IcpMode::TranslationOnPlane {
            normal,
            offset,
            band,
        } => {
            let n = Vector3::from(normal);
            map.iter()
                .map(|m| {
                    let m = Vector3::new(f64::from(m[0]), f64::from(m[1]), f64::from(m[2]));
                    u32::from((n.dot(&m) + offset).abs() <= band)
                })
                .collect()
        }
        IcpMode::Rigid | IcpMode::TranslationOnly => vec![0; map.len()],
    }
}

/// One iteration's kept correspondences as the fits need them, from `icp_fit`'s sums: with
/// `s` a source point under the transform, `m` its map point, `c` the kept points' box centre,
/// `u = s − c` and `r = m − s`.
struct Moments {
    /// Kept pairs.
    kept: usize,
    /// Kept pairs whose map point is off the plane.
    off: usize,
    /// `c`.
    centre: Vector3<f64>,
    /// `Σ r`.
    r: Vector3<f64>,
    /// `Σ r` over the pairs off the plane.
    r_off: Vector3<f64>,
    /// `Σ u`.
    u: Vector3<f64>,
    /// `Σ u uᵀ`.
    uu: Matrix3<f64>,
    /// `Σ u rᵀ`.
    ur: Matrix3<f64>,
}

impl Moments {
    fn new(f: &FitSums, frame: &FitState) -> Self {
        let s = &f.sums;
        let q = f64::from(QUANTUM);
        let (sa, sr) = (f64::from(frame.scale_a), f64::from(frame.scale_r));
        let v = |i: usize, scale: f64| Vector3::from_fn(|c, _| s[i + c] as f64 / q / scale);
        let mut uu = Matrix3::zeros();
        let mut k = sum::AA;
        for c in 0..3 {
            for d in c..3 {
                uu[(c, d)] = s[k] as f64 / q / (sa * sa);
                uu[(d, c)] = uu[(c, d)];
                k += 1;
            }
        }
        Self {
            kept: s[sum::KEPT] as usize,
            off: s[sum::OFF] as usize,
            centre: Vector3::from(frame.centre.map(f64::from)),
            r: v(sum::R, sr),
            r_off: v(sum::R_OFF, sr),
            u: v(sum::A, sa),
            uu,
            ur: Matrix3::from_fn(|c, d| s[sum::AR + 3 * c + d] as f64 / q / (sa * sr)),
        }
    }

    /// The rigid transform of the pairs (Kabsch), from `Σ (s − s̄)(m − m̄)ᵀ = Σ u uᵀ + Σ u rᵀ −
    /// n ū (ū + r̄)ᵀ`; `None` with fewer than three pairs.
    fn rigid(&self) -> Option<Matrix4<f64>> {
        if self.kept < 3 {
            return None;
        }
        let n = self.kept as f64;
        let (u, r) = (self.u / n, self.r / n);
        let h = self.uu + self.ur - n * u * (u + r).transpose();
        rigid_from_moments(&(self.centre + u), &(self.centre + u + r), &h)
    }

    /// The translation that moves the source points onto their map points on average.
    fn translation(&self) -> Option<Matrix4<f64>> {
        (self.kept > 0).then(|| Matrix4::new_translation(&(self.r / self.kept as f64)))
    }

    /// The translation step of [`IcpMode::TranslationOnPlane`]: the least-squares step of the
    /// point-to-plane residuals of the pairs on the plane and the point-to-point residuals of
    /// the others, with no step along the plane unless three pairs or more are off it.
    fn translation_on_plane(&self, normal: &Vector3<f64>) -> Option<Matrix4<f64>> {
        if self.kept == 0 {
            return None;
        }
        // Along the normal every pair counts (a pair on the plane by its normal residual, one
        // off it by its whole residual's normal part): n·Σr over all of them.
        let along = normal.dot(&self.r) / self.kept as f64;
        // Along the plane, only those off it.
        let in_plane = if self.off >= 3 {
            let mean = self.r_off / self.off as f64;
            mean - normal * normal.dot(&mean)
        } else {
            Vector3::zeros()
        };
        Some(Matrix4::new_translation(&(in_plane + normal * along)))
    }
}

impl Default for IcpParams {
    fn default() -> Self {
        Self {
            max_correspondence: 0.1,
            iterations: 30,
            epsilon: 1e-8,
            rotation_epsilon: DEFAULT_ROTATION_EPSILON,
            rejection: Rejection::NONE,
            mode: IcpMode::Rigid,
            median_factor: None,
        }
    }
}

/// Why an alignment was rejected.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rejected {
    /// No source point had a map point within the correspondence distance.
    NoCorrespondences,
    /// Fewer than three correspondences (kept by the median rejection, when on; 0 when it
    /// dropped every one): the fit is undetermined.
    TooFewCorrespondences(usize),
    /// The fitness score exceeded the threshold.
    Fitness {
        /// The score.
        fitness: f64,
        /// The threshold.
        max: f64,
    },
    /// The result moved farther than allowed from the guess.
    Translation {
        /// Distance from the guess, map units.
        distance: f64,
        /// The threshold.
        max: f64,
    },
    /// The result turned farther than allowed from the guess.
    Rotation {
        /// Angle from the guess, degrees.
        degrees: f64,
        /// The threshold.
        max: f64,
    },
}

impl std::fmt::Display for Rejected {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Rejected::NoCorrespondences => write!(f, "no correspondences"),
            Rejected::TooFewCorrespondences(0) => {
                write!(f, "no correspondence kept by the median rejection")
            }
            Rejected::TooFewCorrespondences(1) => write!(f, "only 1 correspondence"),
            Rejected::TooFewCorrespondences(n) => write!(f, "only {n} correspondences"),
            Rejected::Fitness { fitness, max } => write!(f, "fitness {fitness:.6e} > {max}"),
            Rejected::Translation { distance, max } => {
                write!(f, "translation {distance:.6} > {max}")
            }
            Rejected::Rotation { degrees, max } => write!(f, "rotation {degrees:.4} deg > {max}"),
        }
    }
}

/// The result of [`align`].
#[derive(Clone, Debug, PartialEq)]
pub struct IcpResult {
    /// Source → map transform.
    pub transform: Matrix4<f64>,
    /// PCL's fitness score at the final transform: mean squared distance of the source points to
    /// their nearest map point, over the points that have one within the correspondence distance.
    pub fitness: f64,
    /// Iterations run.
    pub iterations: usize,
    /// True when the epsilon criterion stopped the loop before the iteration limit.
    pub converged: bool,
    /// Correspondences at the final transform.
    pub correspondences: usize,
    /// Why the result must not be used, if it must not.
    pub rejected: Option<Rejected>,
}

/// How far the result puts the source's origin (the camera) from where the guess put it.
fn moved(t: &Matrix4<f64>, init: &Matrix4<f64>) -> f64 {
    (t.fixed_view::<3, 1>(0, 3) - init.fixed_view::<3, 1>(0, 3)).norm()
}

/// The maximum correspondence distance as the kernel takes it, or an error naming the value as
/// given: it must be within [`icp_nn::MAX_DIST_RANGE`] (1e-18..=1e18), so that its square is a
/// normal `f32` on every backend.
pub fn check_max_correspondence(v: f64) -> Result<f32> {
    let (lo, hi) = icp_nn::MAX_DIST_RANGE;
    // Compared as the kernel takes it (f32): the limits as written, 1e-18 and 1e18, are in.
    let f = v as f32;
    if !(v.is_finite() && f >= lo && f <= hi) {
        return Err(Error::param(
            "max_correspondence",
            format!("{v:?} is outside {}", icp_nn::MAX_DIST_RANGE_TEXT),
        ));
    }
    Ok(v as f32)
}

/// Checks that [`align`] can search `map` (its finite points) at `params.max_correspondence`:
/// the distance within 1e-18..=1e18, the map spanning at most 2^24 times it along every axis
/// ([`icp_nn::MAX_EXTENT_RATIO`]) and reaching at most 2^20 times it from the origin
/// ([`MAX_REACH_RATIO`]), beyond which `f32` coordinates cannot resolve the distance, and its
/// box, unless a single point, at least [`MIN_MAP_SIDE`] wide.
pub fn check_map(map: &[[f32; 3]], params: &IcpParams) -> Result<()> {
    let max = check_max_correspondence(params.max_correspondence)?;
    check_finite_map(&finite_only(map), max, params)
}

/// [`check_map`] on a map of finite points, at the checked distance `max`.
fn check_finite_map(map: &[[f32; 3]], max: f32, params: &IcpParams) -> Result<()> {
    let (lo, hi) = icp_nn::bounds(map);
    // The box's widest side.
    let side = (0..3)
        .map(|c| f64::from(hi[c]) - f64::from(lo[c]))
        .fold(0.0, f64::max);
    if icp_nn::check_extent(lo, hi, max).is_err() {
        return Err(Error::param(
            "max_correspondence",
            format!(
                "the map spans {:e} along an axis, more than 2^24 times the maximum \
                 correspondence distance {:?} (f32 coordinates cannot resolve it there)",
                side as f32, params.max_correspondence
            ),
        ));
    }
    if side > 0.0 && side < MIN_MAP_SIDE {
        return Err(Error::param(
            "map",
            format!(
                "the map spans {:e}, below 2^-50 (8.9e-16): the squared distances between \
                 its points fall below the smallest normal f32 (a GPU flushes them to 0)",
                side as f32
            ),
        ));
    }
    let reach = lo
        .iter()
        .chain(&hi)
        .map(|v| f64::from(v.abs()))
        .fold(0.0, f64::max);
    if reach > MAX_REACH_RATIO * f64::from(max) {
        return Err(Error::param(
            "max_correspondence",
            format!(
                "the map reaches {reach:e} from the origin, more than 2^20 times the maximum \
                 correspondence distance {:?}: f32 coordinates there are {:e} apart, too coarse \
                 for it (move the clouds nearer the origin)",
                params.max_correspondence,
                ulp(reach as f32)
            ),
        ));
    }
    Ok(())
}

/// Smallest nonzero side of a map's box that [`check_map`] accepts (2^-50): below it the
/// squared distances between the points underflow `f32`'s normal range.
pub const MIN_MAP_SIDE: f64 = 8.881_784_197_001_252e-16;

/// Largest distance from the origin of a map point, in maximum correspondence distances
/// (2^20), that [`check_map`] accepts: there `f32` coordinates are at most 1/8 of the
/// distance apart.
pub const MAX_REACH_RATIO: f64 = 1_048_576.0;

/// The spacing of `f32` values at `x` (its unit in the last place).
fn ulp(x: f32) -> f32 {
    f32::from_bits(x.abs().to_bits() + 1) - x.abs()
}

/// `points` without those with a NaN or infinite coordinate, copied only when there are some.
fn finite_only(points: &[[f32; 3]]) -> Cow<'_, [[f32; 3]]> {
    if points.iter().flatten().all(|v| v.is_finite()) {
        Cow::Borrowed(points)
    } else {
        Cow::Owned(
            points
                .iter()
                .filter(|p| p.iter().all(|v| v.is_finite()))
                .copied()
                .collect(),
        )
    }
}

/// Largest difference from a rotation that an initial guess may have, per element of `RᵀR - I`
/// (a rotation written with 5 decimals passes; a scale of 1.0001 does not).
pub const RIGID_TOLERANCE: f64 = 1e-4;

/// Refuses an initial guess that is not a rigid transform: its 3x3 part must be a rotation
/// (`RᵀR = I` within [`RIGID_TOLERANCE`] per element, determinant > 0) and its last row
/// `0 0 0 1`, all finite. ICP composes rigid steps onto it, so a scaled or sheared guess would
/// come back as a "transform" that is neither.
fn check_rigid(init: &Matrix4<f64>) -> Result<()> {
    match crate::geometry::rigid::not_rigid(init, RIGID_TOLERANCE) {
        Some(why) => Err(Error::param(
            "init",
            format!("not a rigid transform: {why}"),
        )),
        None => Ok(()),
    }
}

/// Point-to-point ICP of `source` to `map` from `init` (source → map), with the `icp_nn`
/// correspondence search on the [`Engine`]'s backend. Points with a NaN or infinite coordinate,
/// in either cloud, are ignored.
///
/// # Errors
/// [`Error::InvalidParameter`] (`max_correspondence`) when [`check_map`] refuses the map;
/// (`plane`) for an [`IcpMode::TranslationOnPlane`] whose normal is not a finite unit vector or
/// whose offset or band is not finite (the band also not negative).
pub fn align(
    engine: &mut Engine,
    source: &[[f32; 3]],
    map: &[[f32; 3]],
    init: &Matrix4<f64>,
    params: &IcpParams,
) -> Result<IcpResult> {
    let max = check_max_correspondence(params.max_correspondence)?;
    for (name, v) in [
        ("epsilon", params.epsilon),
        ("rotation_epsilon", params.rotation_epsilon),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(Error::param(name, format!("{v} is not finite and >= 0")));
        }
    }
    if let IcpMode::TranslationOnPlane {
        normal,
        offset,
        band,
    } = params.mode
    {
        let n = Vector3::from(normal);
        let unit = n.iter().all(|v| v.is_finite()) && (n.norm() - 1.0).abs() <= 1e-6;
        if !(unit && offset.is_finite() && band.is_finite() && band >= 0.0) {
            return Err(Error::param(
                "plane",
                format!("normal {normal:?} (a unit vector), offset {offset:?} and band {band:?} (>= 0) must be finite"),
            ));
        }
    }
    check_rigid(init)?;
    let source = finite_only(source);
    let source = &source[..];
    let map = finite_only(map);
    let map = &map[..];
    check_finite_map(map, max, params)?;
    let grid = MapGrid::new(map, max)?;
    let on_plane = plane_flags(map, &params.mode);
    let mut nn = engine.icp_fit(&grid, source, map, &on_plane)?;
    // The farthest source point from the origin (a rotation keeps the distance).
    let radius = source.iter().fold(0f64, |r, p| {
        r.max(Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])).norm())
    });

    let mut t = *init;
    let mut iterations = 0;
    let mut converged = false;
    let mut rejected = None;
    while iterations < params.iterations {
        // The kernels place the points by the f32 rows of `t`: the step corrects that
        // transform, so it applies to it (the estimate stays f64, and stands still, converged,
        // once the rows no longer change).
        let rows = rows_f32(&t);
        let (sums, frame) = nn.fit(
            &grid.params(rows, source.len(), max),
            &IcpFitParams::new(rows, source.len(), params.median_factor),
        )?;
        iterations += 1;
        let m = Moments::new(&sums, &frame);
        let step = match params.mode {
            IcpMode::Rigid => m.rigid(),
            IcpMode::TranslationOnly => m.translation(),
            IcpMode::TranslationOnPlane { normal, .. } => m.translation_on_plane(&normal.into()),
        };
        let Some(step) = step else {
            rejected = Some(if sums.sums[sum::FOUND] == 0 {
                Rejected::NoCorrespondences
            } else {
                Rejected::TooFewCorrespondences(m.kept)
            });
            break;
        };
        let next = match params.mode {
            // The rigid step corrects the placement the kernels used (whose 3x3 part is only
            // nearly a rotation): applied to it and made a rotation again.
            IcpMode::Rigid => orthonormalized(&(step * from_rows_f32(&rows))),
            // A translation applies to the estimate itself: its rotation stays the guess's,
            // bit for bit.
            IcpMode::TranslationOnly | IcpMode::TranslationOnPlane { .. } => step * t,
        };
        // What the iteration moved the estimate by.
        let moved = next * rigid_inverse(&t);
        t = next;
        let cos = 0.5 * (moved[(0, 0)] + moved[(1, 1)] + moved[(2, 2)] - 1.0);
        let dt2 = moved[(0, 3)].powi(2) + moved[(1, 3)].powi(2) + moved[(2, 3)].powi(2);
        // The kernels place a point in f32: a move below that resolution at the points'
        // distance from the origin is noise, not progress (a positive epsilon is raised to
        // it; 0 runs every iteration).
        let floor = f32::EPSILON as f64 * (radius + t.fixed_view::<3, 1>(0, 3).norm());
        let epsilon = match params.epsilon > 0.0 {
            true => params.epsilon.max(floor * floor),
            false => 0.0,
        };
        if 1.0 - cos <= params.rotation_epsilon && dt2 <= epsilon {
            converged = true;
            break;
        }
    }
    // The fitness from the final search's own distances (f64 sums keep the relative
    // precision of a tiny score, which fixed point would not).
    let mut matches = Vec::with_capacity(source.len());
    nn.correspondences(&grid.params(rows_f32(&t), source.len(), max), &mut matches)?;
    let (found, total) = matches
        .iter()
        .filter(|m| m.0 != icp_nn::NO_MATCH)
        .fold((0usize, 0f64), |(n, s), m| (n + 1, s + f64::from(m.1)));
    let fitness = if found == 0 {
        f64::INFINITY
    } else {
        total / found as f64
    };
    if rejected.is_none() {
        let inv = init
            .try_inverse()
            .ok_or_else(|| Error::param("init", "not invertible".to_string()))?;
        let delta = t * inv;
        let r = &params.rejection;
        rejected = if found == 0 {
            Some(Rejected::NoCorrespondences)
        } else if fitness > r.max_fitness {
            Some(Rejected::Fitness {
                fitness,
                max: r.max_fitness,
            })
        } else if moved(&t, init) > r.max_translation {
            Some(Rejected::Translation {
                distance: moved(&t, init),
                max: r.max_translation,
            })
        } else if rotation_deg(&delta) > r.max_rotation_deg {
            Some(Rejected::Rotation {
                degrees: rotation_deg(&delta),
                max: r.max_rotation_deg,
            })
        } else {
            None
        };
    }
    Ok(IcpResult {
        transform: t,
        fitness,
        iterations,
        converged,
        correspondences: found,
        rejected,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_guess_that_is_not_rigid_is_refused() {
        let m = |v: [f64; 16]| Matrix4::from_row_slice(&v);
        let c = std::f64::consts::FRAC_1_SQRT_2;
        // A turn of 45° written with 5 decimals, and one about x, pass.
        let r5 = (c * 1e5).round() / 1e5;
        for ok in [
            m([
                r5, -r5, 0., 0.1, r5, r5, 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.,
            ]),
            m([1., 0., 0., 0., 0., c, -c, 2., 0., c, c, 0., 0., 0., 0., 1.]),
        ] {
            assert!(check_rigid(&ok).is_ok(), "{ok}");
        }
        for bad in [
            // scaled, mirrored, sheared, a projective last row, not finite
            m([
                2., 0., 0., 0., 0., 2., 0., 0., 0., 0., 2., 0., 0., 0., 0., 1.,
            ]),
            m([
                -1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.,
            ]),
            m([
                1., 0.01, 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1.,
            ]),
            m([
                1., 0., 0., 0., 0., 1., 0., 0., 0., 0., 1., 0., 0., 0., 0.5, 1.,
            ]),
            m([
                1.,
                0.,
                0.,
                f64::NAN,
                0.,
                1.,
                0.,
                0.,
                0.,
                0.,
                1.,
                0.,
                0.,
                0.,
                0.,
                1.,
            ]),
        ] {
            let e = check_rigid(&bad).unwrap_err().to_string();
            assert!(e.contains("init: not a rigid transform"), "{e}");
        }
        // align refuses it before any search.
        let mut engine = Engine::new(crate::Backend::Cpu).unwrap();
        let pts = [
            [0.0f32; 3],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [0.0, 0.0, 1.0],
        ];
        let scaled = m([
            2., 0., 0., 0., 0., 2., 0., 0., 0., 0., 2., 0., 0., 0., 0., 1.,
        ]);
        assert!(align(&mut engine, &pts, &pts, &scaled, &IcpParams::default()).is_err());
    }

    #[test]
    fn the_correspondence_limits_as_written_are_accepted() {
        // 1e-18 and 1e18 are not f32 values: the f64 limits widened from f32 would refuse
        // them (a review found "1e-18 is outside 1e-18..=1e18").
        assert_eq!(check_max_correspondence(1e-18).unwrap(), 1e-18f32);
        assert_eq!(check_max_correspondence(1e18).unwrap(), 1e18f32);
        assert_eq!(check_max_correspondence(0.1).unwrap(), 0.1f32);
        for bad in [0.0, -0.1, 9e-19, 1.1e18, 1e300, f64::INFINITY, f64::NAN] {
            let e = check_max_correspondence(bad).unwrap_err().to_string();
            assert!(
                e.contains("max_correspondence") && e.contains("outside"),
                "{e}"
            );
        }
    }
}
