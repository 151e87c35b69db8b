//! Rigid transforms as 4x4 homogeneous matrices (`f64`): their angle and length, the kernels'
//! `f32` rows, and the least-squares fit between point pairs.

use nalgebra::{Matrix3, Matrix4, Vector3};

/// The 3x4 `f32` rows the kernel takes.
pub fn rows_f32(t: &Matrix4<f64>) -> [[f32; 4]; 3] {
    let mut r = [[0f32; 4]; 3];
    for (i, row) in r.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = t[(i, j)] as f32;
        }
    }
    r
}

/// The transform of the kernel's `f32` rows, `0 0 0 1` below: what the kernels apply when
/// given [`rows_f32`] of a transform.
pub fn from_rows_f32(rows: &[[f32; 4]; 3]) -> Matrix4<f64> {
    let mut t = Matrix4::identity();
    for (i, row) in rows.iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            t[(i, j)] = f64::from(v);
        }
    }
    t
}

/// `t` with its 3x3 part replaced by the nearest rotation (the polar factor of its SVD), the
/// translation kept; `t` itself when the SVD fails.
pub fn orthonormalized(t: &Matrix4<f64>) -> Matrix4<f64> {
    let r = t.fixed_view::<3, 3>(0, 0).into_owned();
    let svd = r.svd(true, true);
    let (Some(u), Some(vt)) = (svd.u, svd.v_t) else {
        return *t;
    };
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let mut out = *t;
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&(u * d * vt));
    out
}

/// The inverse of a rigid transform, `[Rᵀ | −Rᵀ t]` (exact only for an orthonormal `R`).
pub fn rigid_inverse(t: &Matrix4<f64>) -> Matrix4<f64> {
    let rt = t.fixed_view::<3, 3>(0, 0).transpose();
    let tr = -(rt * t.fixed_view::<3, 1>(0, 3));
    let mut out = Matrix4::identity();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
    out.fixed_view_mut::<3, 1>(0, 3).copy_from(&tr);
    out
}

/// The rigid transform minimising `Σ |R s_i + t − m_i|²` (Kabsch / Umeyama without scale).
pub fn rigid_fit(pairs: &[(Vector3<f64>, Vector3<f64>)]) -> Option<Matrix4<f64>> {
    if pairs.len() < 3 {
        return None;
    }
    let n = pairs.len() as f64;
    let cs = pairs.iter().fold(Vector3::zeros(), |a, (s, _)| a + s) / n;
    let cm = pairs.iter().fold(Vector3::zeros(), |a, (_, m)| a + m) / n;
    let h = pairs.iter().fold(Matrix3::zeros(), |a, (s, m)| {
        a + (s - cs) * (m - cm).transpose()
    });
    rigid_from_moments(&cs, &cm, &h)
}

/// [`rigid_fit`] from the pairs' moments: the centroids `cs` of the source points and `cm` of
/// their map points, and `h = Σ (s_i − cs)(m_i − cm)ᵀ`. `None` when the SVD fails.
pub fn rigid_from_moments(
    cs: &Vector3<f64>,
    cm: &Vector3<f64>,
    h: &Matrix3<f64>,
) -> Option<Matrix4<f64>> {
    if !h
        .iter()
        .chain(cs.iter())
        .chain(cm.iter())
        .all(|v| v.is_finite())
    {
        return None;
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = vt.transpose() * d * u.transpose();
    let t = cm - r * cs;
    let mut out = Matrix4::identity();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
    out.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
    Some(out)
}

/// Rotation angle of a transform, degrees.
pub fn rotation_deg(t: &Matrix4<f64>) -> f64 {
    let tr = t[(0, 0)] + t[(1, 1)] + t[(2, 2)];
    ((tr - 1.0) / 2.0).clamp(-1.0, 1.0).acos().to_degrees()
}

/// Translation length of a transform.
pub fn translation(t: &Matrix4<f64>) -> f64 {
    Vector3::new(t[(0, 3)], t[(1, 3)], t[(2, 3)]).norm()
}

/// Largest `|RᵀR - I|` element of a camera's pose on the body (`T_BS`), read or given.
pub const RIGID_CALIBRATION: f64 = 1e-6;

/// Why `t` is not a rigid transform, or `None` when it is: finite, the last row `0 0 0 1`
/// exactly, and the 3x3 part a rotation (`RᵀR - I` at most `tolerance` in every element,
/// determinant > 0).
pub fn not_rigid(t: &Matrix4<f64>, tolerance: f64) -> Option<String> {
    let r = t.fixed_view::<3, 3>(0, 0);
    let off = (r.transpose() * r - Matrix3::identity()).amax();
    let last = [t[(3, 0)], t[(3, 1)], t[(3, 2)], t[(3, 3)]];
    let det = r.determinant();
    if !t.iter().all(|v| v.is_finite()) {
        Some("not finite".into())
    } else if last != [0.0, 0.0, 0.0, 1.0] {
        Some(format!("the last row is {last:?}, not [0, 0, 0, 1]"))
    } else if off > tolerance || det <= 0.0 {
        Some(format!(
            "the upper-left 3x3 block is not a rotation (|RᵀR - I| = {off:.3e}, det = {det:.6})"
        ))
    } else {
        None
    }
}
