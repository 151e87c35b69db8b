//! Candidate objects (paper Sections 2.7–2.9): Euclidean clusters of the map above the floor,
//! tracked across frames, with the grasp data of eqs. (5)–(7) and their convex hull in the
//! current left image.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use serde::Serialize;

pub use crate::geometry::polygon::convex_hull;

/// A candidate object.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Candidate {
    /// Stable across frames while the cluster's centroid stays within the tracking radius.
    pub id: u32,
    /// Map points in the cluster.
    pub points: usize,
    /// Centroid, eq. (5), world frame, metres: of the solid the points bound on the floor
    /// ([`prism_data`]) or of the points themselves (config `candidates.shape`).
    pub centroid: [f64; 3],
    /// Covariance, eq. (6), m², of the same.
    pub covariance: [[f64; 3]; 3],
    /// Eigenvalues of the covariance, eq. (7), largest first, m².
    pub eigenvalues: [f64; 3],
    /// Unit eigenvectors, one per eigenvalue, in the same order.
    pub eigenvectors: [[f64; 3]; 3],
    /// The dominant axis: the eigenvector of the largest eigenvalue, its sign chosen so that its
    /// largest component is positive.
    pub axis: [f64; 3],
    /// Height of its top above the support plane, metres ([`top_height`]: the prism's top);
    /// 0 when none of its points is above the plane.
    pub height: f64,
    /// Time it was first seen, seconds from the start.
    pub first_seen: f64,
    /// Time it was last seen, seconds.
    pub last_seen: f64,
    /// The convex hull in the current (raw) left image, pixels, counter-clockwise, of its points
    /// more than 5 mm off the support plane (of all its points when fewer than three are: the
    /// points at its foot and on its shadow's edge stay out); empty when fewer than three of
    /// them are in front of the camera and inside the image.
    pub hull: Vec<[f64; 2]>,
    /// Every one of its points is in front of the camera and inside the image this frame: the
    /// whole object is in view, and its hull patch may be recognised.
    pub in_view: bool,
    /// What recognition says of it, when the pipeline has a recogniser.
    pub recognition: Option<Recognition>,
}

/// Recognition of a candidate over time (paper Section 2.8): the mean of its views'
/// probabilities. A view is a sharp frame in which it is wholly in view.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Recognition {
    /// Views so far.
    pub views: usize,
    /// The object class of the highest mean probability (the objects classifier's), `None`
    /// without that classifier or before the first view.
    pub label: Option<String>,
    /// The category of the highest mean probability (the categories classifier's).
    pub category: Option<String>,
    /// The mean probability of the label (of the category without an objects classifier).
    pub confidence: f64,
    /// The best class is "not an object".
    pub rejected: bool,
    /// This frame's probabilities, one list per classifier in the model's order, in its class
    /// order; empty when this frame was not a view.
    pub frame_probabilities: Vec<Vec<f64>>,
}

/// The grasp data of a point set (eqs. 5–7).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraspData {
    /// Mean of the points (eq. 5).
    pub centroid: [f64; 3],
    /// Sample covariance, rows (eq. 6).
    pub covariance: [[f64; 3]; 3],
    /// Eigenvalues of the covariance, descending, clamped at 0 (eq. 7).
    pub eigenvalues: [f64; 3],
    /// Unit eigenvectors in the eigenvalues' order, each with its largest component positive.
    pub eigenvectors: [[f64; 3]; 3],
}

/// The grasp data of `points`; `None` for fewer than two points.
pub fn grasp_data(points: &[[f32; 3]]) -> Option<GraspData> {
    let n = points.len();
    if n < 2 {
        return None;
    }
    let v = |p: &[f32; 3]| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
    let c = points.iter().map(v).sum::<Vector3<f64>>() / n as f64;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = v(p) - c;
        cov += d * d.transpose();
    }
    cov /= (n - 1) as f64;
    let m = |r: usize| [cov[(r, 0)], cov[(r, 1)], cov[(r, 2)]];
    Some(from_moments([c.x, c.y, c.z], [m(0), m(1), m(2)]))
}

/// The grasp data of a centroid and covariance: eigenvalues descending, eigenvectors
/// canonical.
fn from_moments(centroid: [f64; 3], covariance: [[f64; 3]; 3]) -> GraspData {
    let cov = Matrix3::from_fn(|r, c| covariance[r][c]);
    let eig = SymmetricEigen::new(cov);
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
    let values = order.map(|i| eig.eigenvalues[i].max(0.0));
    let vectors = order.map(|i| {
        let e = eig.eigenvectors.column(i);
        canonical([e[0], e[1], e[2]])
    });
    GraspData {
        centroid,
        covariance,
        eigenvalues: values,
        eigenvectors: vectors,
    }
}

/// The height of a cluster's top above the plane `(n, d)` (`n` pointing up), as
/// [`prism_data`] takes it (the same heights, the same rule: [`quantile_top`]); 0 when no
/// point is above the plane (or the plane has no normal).
pub fn top_height(points: &[[f32; 3]], plane: &([f64; 3], f64), top_quantile: f64) -> f64 {
    let Some((n, origin)) = unit_plane(plane) else {
        return 0.0;
    };
    let mut h: Vec<f64> = points.iter().map(|p| (v3(p) - origin).dot(&n)).collect();
    let highest = h.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let top = quantile_top(&mut h, highest, top_quantile);
    if top > 0.0 {
        top
    } else {
        0.0
    }
}

/// A point as `f64`.
fn v3(p: &[f32; 3]) -> Vector3<f64> {
    Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
}

/// The unit normal of the plane `(n, d)` and its point nearest the origin; `None` without a
/// normal.
fn unit_plane(plane: &([f64; 3], f64)) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let n = Vector3::from(plane.0);
    let norm = n.norm();
    if norm.is_nan() || norm <= 0.0 {
        return None;
    }
    let n = n / norm;
    Some((n, -(plane.1 / norm) * n))
}

/// The top of points at `heights` above a plane whose highest is `highest`: the
/// `top_quantile` quantile (the sorted heights' element `round((len - 1) · q)`; 1 takes
/// `highest` without sorting), or `highest` again when that is not above the plane. Sorts
/// `heights`.
fn quantile_top(heights: &mut [f64], highest: f64, top_quantile: f64) -> f64 {
    if top_quantile >= 1.0 || heights.is_empty() {
        return highest;
    }
    heights.sort_by(f64::total_cmp);
    let k = ((heights.len() - 1) as f64 * top_quantile.clamp(0.0, 1.0)).round() as usize;
    let t = heights[k.min(heights.len() - 1)];
    if t > 0.0 {
        t
    } else {
        highest
    }
}

/// The grasp data of the solid a cluster bounds on its support plane `(n, d)` (points `p` with
/// `n · p + d = 0`, `n` pointing up): the prism whose base is the convex hull of the points
/// projected onto the plane and whose height is the `top_quantile` quantile of the points'
/// heights (1 takes the highest point; the sorted heights' element `round((len - 1) · q)`; the
/// highest point again when that is not above the plane). Eqs. (5)–(7) applied to
/// the solid (uniform density) rather than to the points, which lie only on the surfaces the
/// cameras saw (mostly the top): their mean sits high and towards the camera, and the top of a
/// can or a standing box is flat, so its points' dominant axis lies in the plane. `None` when
/// the cluster has fewer than three points, no extent on the plane, or nothing above it.
///
/// The footprint is the hull of the points at least `footprint_from` times the top's height
/// above the plane (all of them when fewer than three are; 0 takes all).
pub fn prism_data(
    points: &[[f32; 3]],
    plane: &([f64; 3], f64),
    footprint_from: f64,
    top_quantile: f64,
) -> Option<GraspData> {
    if points.len() < 3 {
        return None;
    }
    let (n, origin) = unit_plane(plane)?;
    let e = if n.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = n.cross(&e).normalize();
    let v = n.cross(&u);
    let mut top = f64::NEG_INFINITY;
    let all: Vec<[f64; 3]> = points
        .iter()
        .map(|p| {
            let q = v3(p) - origin;
            top = top.max(q.dot(&n));
            [q.dot(&u), q.dot(&v), q.dot(&n)]
        })
        .collect();
    if top.is_nan() || top <= 0.0 {
        return None;
    }
    // The highest point is the noisiest: one bad match above an object raises its top, and
    // the centroid by half as much.
    if top_quantile < 1.0 {
        let mut h: Vec<f64> = all.iter().map(|q| q[2]).collect();
        top = quantile_top(&mut h, top, top_quantile);
    }
    // The footprint comes from the upper part only: the points low around a base are mostly
    // the floor's next to it (matches at the object's silhouette, texture just above the
    // floor band), and a few of them stretch a hull far more than they move a mean.
    let high: Vec<[f64; 2]> = all
        .iter()
        .filter(|q| q[2] >= footprint_from * top)
        .map(|q| [q[0], q[1]])
        .collect();
    let flat: Vec<[f64; 2]> = if high.len() >= 3 {
        high
    } else {
        all.iter().map(|q| [q[0], q[1]]).collect()
    };
    let hull = convex_hull(&flat);
    if hull.len() < 3 {
        return None;
    }
    // Area moments of the hull (shoelace sums), about its first vertex for precision.
    let [x0, y0] = hull[0];
    let (mut a2, mut sx, mut sy, mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for i in 0..hull.len() {
        let (xa, ya) = (hull[i][0] - x0, hull[i][1] - y0);
        let j = (i + 1) % hull.len();
        let (xb, yb) = (hull[j][0] - x0, hull[j][1] - y0);
        let c = xa * yb - xb * ya;
        a2 += c;
        sx += (xa + xb) * c;
        sy += (ya + yb) * c;
        sxx += (xa * xa + xa * xb + xb * xb) * c;
        syy += (ya * ya + ya * yb + yb * yb) * c;
        sxy += (xa * yb + 2.0 * xa * ya + 2.0 * xb * yb + xb * ya) * c;
    }
    let area = a2 / 2.0;
    if area.is_nan() || area <= 1e-12 {
        return None;
    }
    let (cx, cy) = (sx / (6.0 * area), sy / (6.0 * area));
    let var_x = sxx / (12.0 * area) - cx * cx;
    let var_y = syy / (12.0 * area) - cy * cy;
    let cov_xy = sxy / (24.0 * area) - cx * cy;
    let centroid = origin + (cx + x0) * u + (cy + y0) * v + 0.5 * top * n;
    let r = Matrix3::from_columns(&[u, v, n]);
    let local = Matrix3::new(
        var_x,
        cov_xy,
        0.0,
        cov_xy,
        var_y,
        0.0,
        0.0,
        0.0,
        top * top / 12.0,
    );
    let cov = r * local * r.transpose();
    let m = |row: usize| [cov[(row, 0)], cov[(row, 1)], cov[(row, 2)]];
    Some(from_moments(
        [centroid.x, centroid.y, centroid.z],
        [m(0), m(1), m(2)],
    ))
}

/// `v` with the sign that makes its largest component (by magnitude) positive.
fn canonical(v: [f64; 3]) -> [f64; 3] {
    let i = (0..3)
        .max_by(|&a, &b| v[a].abs().total_cmp(&v[b].abs()))
        .unwrap_or(0);
    if v[i] < 0.0 {
        v.map(|x| -x)
    } else {
        v
    }
}

/// Merges clusters that stand on one footprint: those whose horizontal (x–y, the world frame
/// being gravity-aligned) bounding boxes overlap once each is grown by `grow` on every side.
/// Objects stand on the floor and are seen from above, so the rim of a can and its base, or
/// the two textured ends of a box, are one object even when the Euclidean clustering (which
/// needs points within its tolerance) splits them. Merging is transitive; the result keeps
/// the order of each group's first cluster, and each group's points in cluster order.
pub fn merge_footprints(clusters: Vec<Vec<[f32; 3]>>, grow: f64) -> Vec<Vec<[f32; 3]>> {
    let boxes: Vec<[f64; 4]> = clusters
        .iter()
        .map(|c| {
            c.iter().fold(
                [
                    f64::INFINITY,
                    f64::INFINITY,
                    f64::NEG_INFINITY,
                    f64::NEG_INFINITY,
                ],
                |b, p| {
                    let (x, y) = (f64::from(p[0]), f64::from(p[1]));
                    [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)]
                },
            )
        })
        .collect();
    let n = clusters.len();
    let mut group: Vec<usize> = (0..n).collect();
    fn root(g: &mut [usize], mut i: usize) -> usize {
        while g[i] != i {
            g[i] = g[g[i]];
            i = g[i];
        }
        i
    }
    for i in 0..n {
        for j in i + 1..n {
            let (a, b) = (&boxes[i], &boxes[j]);
            let overlap = a[0] - grow <= b[2] + grow
                && b[0] - grow <= a[2] + grow
                && a[1] - grow <= b[3] + grow
                && b[1] - grow <= a[3] + grow;
            if overlap {
                let (ri, rj) = (root(&mut group, i), root(&mut group, j));
                group[ri.max(rj)] = ri.min(rj);
            }
        }
    }
    let mut out: Vec<Vec<[f32; 3]>> = Vec::new();
    let mut slot = vec![usize::MAX; n];
    for (i, c) in clusters.into_iter().enumerate() {
        let r = root(&mut group, i);
        if slot[r] == usize::MAX {
            slot[r] = out.len();
            out.push(c);
        } else {
            out[slot[r]].extend(c);
        }
    }
    out
}

/// Assigns ids to each frame's clusters: a cluster takes the id of the nearest candidate of the
/// previous frame within the radius (nearest pairs first), else a new one.
#[derive(Clone, Debug, Default)]
pub struct Tracker {
    next_id: u32,
    previous: Vec<Candidate>,
}

impl Tracker {
    /// The candidates of this frame from its clusters (lists of map points), at time `t`, with
    /// the grasp data that `grasp` gives each cluster (one it gives none is dropped), in id
    /// order.
    pub fn update(
        &mut self,
        clusters: &[Vec<[f32; 3]>],
        t: f64,
        radius: f64,
        grasp: impl Fn(&[[f32; 3]]) -> Option<GraspData>,
    ) -> Vec<Candidate> {
        self.update_with_clusters(clusters, t, radius, grasp)
            .into_iter()
            .map(|(c, _)| c)
            .collect()
    }

    /// As [`Self::update`], each candidate with the index of its cluster in `clusters` (the
    /// candidates come in id order, not in the clusters' order).
    pub fn update_with_clusters(
        &mut self,
        clusters: &[Vec<[f32; 3]>],
        t: f64,
        radius: f64,
        grasp: impl Fn(&[[f32; 3]]) -> Option<GraspData>,
    ) -> Vec<(Candidate, usize)> {
        let mut source: Vec<usize> = Vec::with_capacity(clusters.len());
        let mut fresh: Vec<Candidate> = clusters
            .iter()
            .enumerate()
            .filter_map(|(k, pts)| {
                let GraspData {
                    centroid,
                    covariance,
                    eigenvalues,
                    eigenvectors,
                } = grasp(pts)?;
                source.push(k);
                Some(Candidate {
                    id: u32::MAX,
                    points: pts.len(),
                    centroid,
                    covariance,
                    eigenvalues,
                    eigenvectors,
                    axis: eigenvectors[0],
                    height: 0.0,
                    first_seen: t,
                    last_seen: t,
                    hull: Vec::new(),
                    in_view: false,
                    recognition: None,
                })
            })
            .collect();
        let dist = |a: &[f64; 3], b: &[f64; 3]| {
            ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
        };
        let mut pairs: Vec<(f64, usize, usize)> = Vec::new();
        for (i, c) in fresh.iter().enumerate() {
            for (j, old) in self.previous.iter().enumerate() {
                let d = dist(&c.centroid, &old.centroid);
                if d <= radius {
                    pairs.push((d, i, j));
                }
            }
        }
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
        let mut taken = vec![false; self.previous.len()];
        for (_, i, j) in pairs {
            if fresh[i].id == u32::MAX && !taken[j] {
                fresh[i].id = self.previous[j].id;
                fresh[i].first_seen = self.previous[j].first_seen;
                taken[j] = true;
            }
        }
        for c in &mut fresh {
            if c.id == u32::MAX {
                c.id = self.next_id;
                self.next_id += 1;
            }
        }
        let mut out: Vec<(Candidate, usize)> = fresh.into_iter().zip(source).collect();
        out.sort_by_key(|(c, _)| c.id);
        self.previous = out.iter().map(|(c, _)| c.clone()).collect();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Points only on the top face and one side of a 0.2 x 0.1 x 0.05 box standing on the
    /// floor z = 0.3, centred at (1, 2): the prism is the box itself, so the centroid is its
    /// centre and the covariance that of a uniform box, (a^2, b^2, h^2) / 12; the points' own
    /// mean sits on the top and their covariance says nothing of the height.
    #[test]
    fn the_prism_of_a_box_seen_from_above_is_the_box() {
        let (a, b, h, floor) = (0.2f32, 0.1f32, 0.05f32, 0.3f32);
        let mut pts = Vec::new();
        for i in 0..=20 {
            for j in 0..=10 {
                let (x, y) = (i as f32 / 20.0 - 0.5, j as f32 / 10.0 - 0.5);
                pts.push([1.0 + a * x, 2.0 + b * y, floor + h]);
            }
            // The side y = -b/2, down to the floor.
            for k in 0..5 {
                pts.push([
                    1.0 + a * (i as f32 / 20.0 - 0.5),
                    2.0 - b / 2.0,
                    floor + h * k as f32 / 5.0,
                ]);
            }
        }
        let g = prism_data(&pts, &([0.0, 0.0, 1.0], -f64::from(floor)), 0.0, 1.0).unwrap();
        let want = [1.0, 2.0, f64::from(floor + h / 2.0)];
        for (got, want) in g.centroid.iter().zip(want) {
            assert!((got - want).abs() < 1e-6, "{:?}", g.centroid);
        }
        let var = [a, b, h].map(|s| f64::from(s * s) / 12.0);
        for (r, row) in g.covariance.iter().enumerate() {
            for (c, got) in row.iter().enumerate() {
                let w = if r == c { var[r] } else { 0.0 };
                assert!((got - w).abs() < 1e-8, "{:?}", g.covariance);
            }
        }
        assert_eq!(g.eigenvectors[0].map(|v| v.round()), [1.0, 0.0, 0.0]);
        // The points' own data: the mean near the top, the height nearly invisible.
        let p = grasp_data(&pts).unwrap();
        assert!(
            p.centroid[2] > f64::from(floor + 0.8 * h),
            "{:?}",
            p.centroid
        );
        // A can (diameter 0.066, height 0.122) seen as its rim: the prism's dominant axis is
        // vertical, the rim's lies in the floor.
        let rim: Vec<[f32; 3]> = (0..36)
            .map(|i| {
                let t = i as f32 * std::f32::consts::PI / 18.0;
                [0.033 * t.cos(), 0.033 * t.sin(), 0.122]
            })
            .collect();
        let can = prism_data(&rim, &([0.0, 0.0, 1.0], 0.0), 0.0, 1.0).unwrap();
        assert_eq!(can.eigenvectors[0].map(|v| v.round()), [0.0, 0.0, 1.0]);
        assert!((can.centroid[2] - 0.061).abs() < 1e-6);
        assert!(grasp_data(&rim).unwrap().eigenvectors[0][2].abs() < 0.1);
        // A tilted floor: the same box on the plane x = 0 (normal +x) has its height along x.
        let turned: Vec<[f32; 3]> = pts.iter().map(|p| [p[2], p[1], -p[0]]).collect();
        let t = prism_data(&turned, &([1.0, 0.0, 0.0], -f64::from(floor)), 0.0, 1.0).unwrap();
        assert!((t.centroid[0] - want[2]).abs() < 1e-6, "{:?}", t.centroid);
        assert!(
            (t.covariance[0][0] - var[2]).abs() < 1e-8,
            "{:?}",
            t.covariance
        );
        // Nothing above the plane, too few points, or no footprint: none.
        assert!(prism_data(&pts, &([0.0, 0.0, 1.0], -1.0), 0.0, 1.0).is_none());
        assert!(prism_data(&pts[..2], &([0.0, 0.0, 1.0], 0.0), 0.0, 1.0).is_none());
        let line: Vec<[f32; 3]> = (0..5).map(|i| [i as f32, 0.0, 1.0]).collect();
        assert!(prism_data(&line, &([0.0, 0.0, 1.0], 0.0), 0.0, 1.0).is_none());
        assert!(prism_data(&pts, &([0.0, 0.0, 0.0], 0.0), 0.0, 1.0).is_none());
    }

    #[test]
    fn low_points_beside_a_base_do_not_draw_the_footprint() {
        // A can (radius 0.033, height 0.122) at the origin seen on one side and on its rim,
        // with floor texture matched 1-3 cm above the floor on one side of it.
        let mut pts: Vec<[f32; 3]> = (0..36)
            .map(|i| {
                let t = i as f32 * std::f32::consts::PI / 18.0;
                [0.033 * t.cos(), 0.033 * t.sin(), 0.122]
            })
            .collect();
        for k in 0..10 {
            let z = 0.01 + 0.002 * k as f32;
            pts.push([0.06 + 0.002 * k as f32, 0.01 * (k % 3) as f32, z]);
        }
        let plane = ([0.0, 0.0, 1.0], 0.0);
        let all = prism_data(&pts, &plane, 0.0, 1.0).unwrap();
        let half = prism_data(&pts, &plane, 0.5, 1.0).unwrap();
        assert!(all.centroid[0] > 0.01, "{:?}", all.centroid);
        assert!(
            half.centroid[0].abs() < 1e-3 && half.centroid[1].abs() < 1e-3,
            "{:?}",
            half.centroid
        );
        assert!((half.centroid[2] - 0.061).abs() < 1e-6);
        // Fewer than three points high enough: all of them draw it.
        let few = [[0.0, 0.0, 0.1], [0.1, 0.0, 0.01], [0.0, 0.1, 0.01]];
        assert_eq!(
            prism_data(&few, &plane, 0.5, 1.0).unwrap().centroid,
            prism_data(&few, &plane, 0.0, 1.0).unwrap().centroid
        );
    }

    /// Two bad matches 4 cm above a 10 cm box top: the highest point makes the prism 14 cm
    /// tall (centroid 2 cm high), the 0.9 quantile keeps it at the top's 10 cm.
    #[test]
    fn a_few_high_outliers_do_not_raise_the_quantile_top() {
        let mut pts = Vec::new();
        for i in 0..=10 {
            for j in 0..=10 {
                pts.push([0.006 * i as f32, 0.004 * j as f32, 0.10]);
            }
        }
        pts.push([0.03, 0.02, 0.14]);
        pts.push([0.02, 0.01, 0.14]);
        let plane = ([0.0, 0.0, 1.0], 0.0);
        let max = prism_data(&pts, &plane, 0.0, 1.0).unwrap();
        let q = prism_data(&pts, &plane, 0.0, 0.9).unwrap();
        assert!((max.centroid[2] - 0.07).abs() < 1e-6, "{:?}", max.centroid);
        assert!((q.centroid[2] - 0.05).abs() < 1e-6, "{:?}", q.centroid);
        // The same footprint either way.
        assert!((q.centroid[0] - max.centroid[0]).abs() < 1e-9);
        // Quantile 0 takes the lowest point, the top's here; below the plane falls back to
        // the highest point.
        assert!((prism_data(&pts, &plane, 0.0, 0.0).unwrap().centroid[2] - 0.05).abs() < 1e-6);
        let mut sunk = pts.clone();
        for p in sunk.iter_mut().take(100) {
            p[2] = -0.01;
        }
        let s = prism_data(&sunk, &plane, 0.0, 0.5).unwrap();
        assert!((s.centroid[2] - 0.07).abs() < 1e-6, "{:?}", s.centroid);
        // The top height is the prism's: twice its centroid's height, by the same rule.
        for (cloud, q) in [(&pts, 1.0), (&pts, 0.9), (&pts, 0.0), (&sunk, 0.5)] {
            let top = top_height(cloud, &plane, q);
            let c = prism_data(cloud, &plane, 0.0, q).unwrap().centroid[2];
            assert!((top - 2.0 * c).abs() < 1e-6, "{q}: {top} vs {c}");
        }
        // On a tilted, unnormalised plane: 2x - 1 = 0 is x = 0.5 with the normal +x.
        let h = top_height(
            &[[0.6, 0.0, 0.0], [0.8, 9.0, 9.0]],
            &([2.0, 0.0, 0.0], -1.0),
            1.0,
        );
        assert!((h - 0.3).abs() < 1e-6, "{h}");
        // Nothing above the plane, no points, no normal: 0.
        let plane_up = ([0.0, 0.0, 1.0], -1.0);
        assert_eq!(top_height(&pts, &plane_up, 0.9), 0.0);
        assert_eq!(top_height(&[], &plane, 0.9), 0.0);
        assert_eq!(top_height(&pts, &([0.0; 3], 0.0), 0.9), 0.0);
        assert_eq!(top_height(&pts, &([f64::NAN, 0.0, 1.0], 0.0), 0.9), 0.0);
    }

    #[test]
    fn grasp_data_of_a_rod_is_its_axis() {
        // A rod along (1, 1, 0)/√2 with a little thickness.
        let pts: Vec<[f32; 3]> = (0..200)
            .map(|i| {
                let s = i as f32 * 0.001;
                let j = ((i * 37) % 7) as f32 * 0.0002;
                [s + j, s - j, 0.5 + j]
            })
            .collect();
        let g = grasp_data(&pts).unwrap();
        let (c, values, vectors) = (g.centroid, g.eigenvalues, g.eigenvectors);
        assert!(
            (c[0] - 0.0995).abs() < 1e-3 && (c[2] - 0.5006).abs() < 1e-3,
            "{c:?}"
        );
        assert!(values[0] > 100.0 * values[1] && values[1] >= values[2]);
        let a = vectors[0];
        assert!(
            (a[0] - 0.5f64.sqrt()).abs() < 1e-3 && (a[1] - 0.5f64.sqrt()).abs() < 1e-3,
            "{a:?}"
        );
        assert!(grasp_data(&pts[..1]).is_none());
    }

    #[test]
    fn hull_of_a_square_with_inner_points() {
        let mut pts = vec![
            [0.0, 0.0],
            [2.0, 0.0],
            [2.0, 2.0],
            [0.0, 2.0],
            [1.0, 1.0],
            [1.0, 0.0],
        ];
        pts.push([0.5, 1.5]);
        let h = convex_hull(&pts);
        assert_eq!(h, vec![[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]);
        assert_eq!(convex_hull(&[[1.0, 1.0], [1.0, 1.0]]).len(), 1);
    }

    #[test]
    fn clusters_on_one_footprint_merge_and_neighbours_do_not() {
        let blob = |x: f32, y: f32, z: f32| -> Vec<[f32; 3]> {
            (0..10)
                .map(|i| [x + (i % 3) as f32 * 0.01, y + (i / 3) as f32 * 0.01, z])
                .collect()
        };
        // A can's rim above its base, a box 20 cm away, and a third cluster touching the box's
        // grown footprint from the side.
        let rim = blob(0.0, 0.0, 0.12);
        let base = blob(0.01, 0.005, 0.01);
        let other = blob(0.3, 0.0, 0.05);
        let side = blob(0.335, 0.0, 0.02);
        let out = merge_footprints(
            vec![rim.clone(), other.clone(), base.clone(), side.clone()],
            0.01,
        );
        assert_eq!(out.len(), 2);
        assert_eq!(out[0], [rim, base].concat());
        assert_eq!(out[1], [other, side].concat());
        // Growing by nothing keeps boxes 3 cm apart separate (the blobs are 2 cm wide).
        let out = merge_footprints(vec![blob(0.0, 0.0, 0.0), blob(0.05, 0.0, 0.0)], 0.0);
        assert_eq!(out.len(), 2);
        let out = merge_footprints(vec![blob(0.0, 0.0, 0.0), blob(0.05, 0.0, 0.0)], 0.016);
        assert_eq!(out.len(), 1);
        assert!(merge_footprints(Vec::new(), 0.1).is_empty());
    }

    #[test]
    fn tracker_keeps_ids_within_the_radius() {
        let cluster = |x: f32| -> Vec<[f32; 3]> {
            (0..20).map(|i| [x + i as f32 * 0.001, 0.0, 0.0]).collect()
        };
        let mut t = Tracker::default();
        let a = t.update(&[cluster(0.0), cluster(1.0)], 0.0, 0.05, grasp_data);
        assert_eq!(a.iter().map(|c| c.id).collect::<Vec<_>>(), [0, 1]);
        // Moved by 2 cm: same ids; a new one far away gets id 2.
        let b = t.update(
            &[cluster(1.02), cluster(0.02), cluster(3.0)],
            1.0,
            0.05,
            grasp_data,
        );
        assert_eq!(
            b.iter().map(|c| (c.id, c.first_seen)).collect::<Vec<_>>(),
            [(0, 0.0), (1, 0.0), (2, 1.0)]
        );
        assert!((b[0].centroid[0] - 0.0295).abs() < 1e-6);
        // In id order, each with its cluster: the first cluster (at 1.02) is candidate 1.
        let c = t.update_with_clusters(
            &[cluster(1.03), cluster(0.03), cluster(3.01)],
            2.0,
            0.05,
            grasp_data,
        );
        assert_eq!(
            c.iter().map(|(c, k)| (c.id, *k)).collect::<Vec<_>>(),
            [(0, 1), (1, 0), (2, 2)]
        );
    }
}
