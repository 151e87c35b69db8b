//! Frame-to-frame tracking of the stereo points: a better guess for the ICP of paper Section
//! 2.5 than the EKF's prediction alone.
//!
//! ICP pairs each point with its nearest map point. Over a textured floor, or along a wall, a
//! shifted cloud still finds near neighbours, so the alignment measures the shift across the
//! surface and keeps whatever the guess says along it: the position drifts with the IMU. The
//! points of consecutive frames carry their image patches, and a patch tells one floor corner
//! from its neighbours where the 3-D points cannot. [`track`] pairs each point of this frame
//! with the previous frame's point of the most similar patch within a radius of where the
//! guess puts it, and returns the translation that moves the guess onto the previous points:
//! the median of the pairs' offsets, then the mean of the pairs near it. The orientation stays
//! the IMU's, as in the ICP.
//!
//! Everything is exact and ordered: integer patch costs, ties to the lower index, so both
//! backends (which give the same stereo points) track identically.

use crate::fallback::GrayImage;
use crate::stages::search::KdTree;
use crate::{Error, Result};

/// Side of a tracked patch, pixels.
pub const PATCH: usize = 9;
/// Pixels in a patch.
pub const PATCH_LEN: usize = PATCH * PATCH;

/// A tracked point: where it is in the world and how it looks in its left image.
#[derive(Clone, Debug, PartialEq)]
pub struct Keypoint {
    /// World position, metres.
    pub world: [f32; 3],
    /// The rectified left image's `PATCH` x `PATCH` pixels around it, rows.
    pub patch: [u8; PATCH_LEN],
}

/// Tracking parameters.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackParams {
    /// A point is paired only with previous points this close to where the guess puts it,
    /// metres: the guess's error over a frame or two.
    pub radius: f64,
    /// Largest accepted patch cost, the zero-mean SSD over `PATCH_LEN · 255²` (0 is equal).
    pub max_cost: f64,
    /// A pair is kept only when its cost is below this fraction of the next best candidate's
    /// (a repeated texture gives none), 0..=1.
    pub max_ratio: f64,
    /// Fewest agreeing pairs for a result.
    pub min_pairs: usize,
    /// Pairs whose offset is within this of the median offset agree, metres.
    pub inlier: f64,
    /// Fewest agreeing pairs as a fraction of all pairs, 0..=1. On a floor the offsets of
    /// wrong pairs spread over a disc of the radius, and a dozen of hundreds can agree by
    /// chance; right pairs agree by the majority.
    pub min_agreement: f64,
}

impl Default for TrackParams {
    fn default() -> Self {
        Self {
            radius: 0.05,
            max_cost: 0.02,
            max_ratio: 0.8,
            min_pairs: 12,
            inlier: 0.01,
            min_agreement: 0.5,
        }
    }
}

impl TrackParams {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<()> {
        let pos = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(Error::param(name, format!("{v} is not > 0")))
            }
        };
        pos("radius", self.radius)?;
        pos("inlier", self.inlier)?;
        if !(self.max_cost.is_finite() && self.max_cost >= 0.0) {
            return Err(Error::param(
                "max_cost",
                format!("{} is not >= 0", self.max_cost),
            ));
        }
        if !(0.0..=1.0).contains(&self.min_agreement) {
            return Err(Error::param(
                "min_agreement",
                format!("{} is not in 0..=1", self.min_agreement),
            ));
        }
        if !(0.0..=1.0).contains(&self.max_ratio) {
            return Err(Error::param(
                "max_ratio",
                format!("{} is not in 0..=1", self.max_ratio),
            ));
        }
        if self.min_pairs == 0 {
            return Err(Error::param("min_pairs", "0 is not >= 1"));
        }
        Ok(())
    }
}

/// What [`track`] found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tracked {
    /// Translation that moves the guess onto the previous frame's points, world frame, metres.
    pub shift: [f64; 3],
    /// Pairs that agree with it.
    pub pairs: usize,
}

/// The `PATCH` x `PATCH` patch of `image` centred on `(x, y)`; `None` when it does not fit.
pub fn patch_at(image: &GrayImage, x: u32, y: u32) -> Option<[u8; PATCH_LEN]> {
    let h = (PATCH / 2) as u32;
    if x < h || y < h || x + h >= image.width() || y + h >= image.height() {
        return None;
    }
    let w = image.width() as usize;
    let data = image.data();
    let mut out = [0u8; PATCH_LEN];
    for (r, row) in out.chunks_exact_mut(PATCH).enumerate() {
        let start = (y - h) as usize * w + r * w + (x - h) as usize;
        row.copy_from_slice(&data[start..start + PATCH]);
    }
    Some(out)
}

/// The sum of a patch's pixels.
fn patch_sum(a: &[u8; PATCH_LEN]) -> i64 {
    a.iter().map(|&v| i64::from(v)).sum()
}

/// Zero-mean SSD of two patches with their sums `sa`, `sb` ([`patch_sum`]), times
/// `PATCH_LEN²` to stay an integer: `Σ (N a_i − Σa − N b_i + Σb)²`. Divided by
/// `N² · N · 255²` it is the normalised cost.
fn cost(a: &[u8; PATCH_LEN], sa: i64, b: &[u8; PATCH_LEN], sb: i64) -> u64 {
    let n = PATCH_LEN as i64;
    a.iter()
        .zip(b)
        .map(|(&x, &y)| {
            let d = (n * i64::from(x) - sa) - (n * i64::from(y) - sb);
            d.unsigned_abs() * d.unsigned_abs()
        })
        .sum()
}

/// The translation that moves this frame's points (`current`: each point where the guess puts
/// it in the world, and its patch) onto the `previous` frame's, or `None` when fewer than
/// `min_pairs` pairs, or fewer than `min_agreement` of them, agree on one. `params` must be valid ([`TrackParams::validate`]).
pub fn track(
    previous: &[Keypoint],
    current: &[([f32; 3], [u8; PATCH_LEN])],
    params: &TrackParams,
) -> Option<Tracked> {
    if previous.len() < params.min_pairs || current.len() < params.min_pairs {
        return None;
    }
    let world: Vec<[f32; 3]> = previous.iter().map(|k| k.world).collect();
    let tree = KdTree::new(&world);
    // Each patch's sum once, not once per candidate.
    let sums: Vec<i64> = previous.iter().map(|k| patch_sum(&k.patch)).collect();
    let n = PATCH_LEN as f64;
    let scale = n * n * n * 255.0 * 255.0;
    let max_cost = params.max_cost * scale;
    // (cost, current, previous) of each point's best candidate.
    let mut pairs: Vec<(u64, usize, usize)> = Vec::new();
    let r2 = params.radius * params.radius;
    for (i, (q, patch)) in current.iter().enumerate() {
        let s = patch_sum(patch);
        let mut best: Option<(u64, usize)> = None;
        let mut second = u64::MAX;
        // In any order: the best is the lowest (cost, index), the second the next cost.
        tree.radius_visit(*q, r2, false, |j, _| {
            let c = cost(patch, s, &previous[j].patch, sums[j]);
            match best {
                Some((b, bj)) if (c, j) >= (b, bj) => second = second.min(c),
                Some((b, _)) => {
                    second = b;
                    best = Some((c, j));
                }
                None => best = Some((c, j)),
            }
        });
        if let Some((c, j)) = best {
            let distinct = second == u64::MAX || (c as f64) < params.max_ratio * second as f64;
            if (c as f64) <= max_cost && distinct {
                pairs.push((c, i, j));
            }
        }
    }
    // A previous point pairs once: with the current point of the lowest cost.
    pairs.sort_unstable();
    let mut taken = vec![false; previous.len()];
    let offsets: Vec<[f64; 3]> = pairs
        .iter()
        .filter(|&&(_, _, j)| !std::mem::replace(&mut taken[j], true))
        .map(|&(_, i, j)| {
            let (p, q) = (previous[j].world, current[i].0);
            [0, 1, 2].map(|k| f64::from(p[k]) - f64::from(q[k]))
        })
        .collect();
    if offsets.len() < params.min_pairs {
        return None;
    }
    let median = [0, 1, 2].map(|k| {
        let mut v: Vec<f64> = offsets.iter().map(|o| o[k]).collect();
        v.sort_unstable_by(f64::total_cmp);
        let m = v.len() / 2;
        if v.len() % 2 == 1 {
            v[m]
        } else {
            0.5 * (v[m - 1] + v[m])
        }
    });
    let agree: Vec<&[f64; 3]> = offsets
        .iter()
        .filter(|o| {
            let d2: f64 = (0..3).map(|k| (o[k] - median[k]).powi(2)).sum();
            d2 <= params.inlier * params.inlier
        })
        .collect();
    if agree.len() < params.min_pairs
        || (agree.len() as f64) < params.min_agreement * offsets.len() as f64
    {
        return None;
    }
    let m = agree.len() as f64;
    let shift = [0, 1, 2].map(|k| agree.iter().map(|o| o[k]).sum::<f64>() / m);
    Some(Tracked {
        shift,
        pairs: agree.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fallback::rng::SplitMix64;

    /// A random texture and points on a plane (a floor seen from above: pixel = 1 mm).
    fn floor(seed: u64) -> GrayImage {
        let mut rng = SplitMix64(seed);
        let (w, h) = (200u32, 160u32);
        let data = (0..w * h).map(|_| rng.below(256) as u8).collect();
        GrayImage::new(w, h, data).unwrap()
    }

    fn keypoints(img: &GrayImage, at: &[(u32, u32)], offset: [f32; 3]) -> Vec<Keypoint> {
        at.iter()
            .map(|&(x, y)| Keypoint {
                world: [
                    x as f32 * 1e-3 + offset[0],
                    y as f32 * 1e-3 + offset[1],
                    offset[2],
                ],
                patch: patch_at(img, x, y).unwrap(),
            })
            .collect()
    }

    fn grid() -> Vec<(u32, u32)> {
        (0..10)
            .flat_map(|i| (0..8).map(move |j| (10 + 18 * i, 10 + 17 * j)))
            .collect()
    }

    #[test]
    fn a_shifted_guess_over_a_texture_is_put_back() {
        let img = floor(7);
        let prev = keypoints(&img, &grid(), [0.0; 3]);
        // The same points where a guess 12 mm, -7 mm, 3 mm off puts them.
        let off = [0.012f32, -0.007, 0.003];
        let cur: Vec<([f32; 3], [u8; PATCH_LEN])> = keypoints(&img, &grid(), off)
            .into_iter()
            .map(|k| (k.world, k.patch))
            .collect();
        let params = TrackParams::default();
        let t = track(&prev, &cur, &params).unwrap();
        assert_eq!(t.pairs, prev.len());
        for (s, o) in t.shift.iter().zip(off) {
            assert!((s + f64::from(o)).abs() < 1e-6, "{:?}", t.shift);
        }
        // Beyond the radius nothing pairs; too few points give nothing either.
        let far: Vec<_> = cur
            .iter()
            .map(|(q, p)| ([q[0] + 0.1, q[1], q[2]], *p))
            .collect();
        assert_eq!(track(&prev, &far, &params), None);
        assert_eq!(track(&prev[..11], &cur, &params), None);
        assert_eq!(track(&[], &[], &params), None);
    }

    #[test]
    fn a_point_pairs_by_its_patch_not_by_the_nearest_point() {
        // A dense grid, 3 mm apart: the nearest previous point of each shifted point is the
        // wrong one, the patch finds the right one.
        let img = floor(11);
        let at: Vec<(u32, u32)> = (0..12)
            .flat_map(|i| (0..12).map(move |j| (20 + 3 * i, 20 + 3 * j)))
            .collect();
        let prev = keypoints(&img, &at, [0.0; 3]);
        let cur: Vec<_> = keypoints(&img, &at, [0.006, 0.0, 0.0])
            .into_iter()
            .map(|k| (k.world, k.patch))
            .collect();
        let t = track(&prev, &cur, &TrackParams::default()).unwrap();
        assert!((t.shift[0] + 0.006).abs() < 1e-6, "{:?}", t.shift);
        assert!(t.shift[1].abs() < 1e-9 && t.shift[2].abs() < 1e-9);
    }

    #[test]
    fn a_repeated_texture_gives_no_pairs() {
        // Every patch alike: no pair passes the ratio test.
        let img = GrayImage::new(
            200,
            160,
            (0..200 * 160)
                .map(|i| if i % 2 == 0 { 200 } else { 20 })
                .collect(),
        )
        .unwrap();
        let at: Vec<(u32, u32)> = (0..10)
            .flat_map(|i| (0..8).map(move |j| (10 + 2 * i, 10 + 2 * j)))
            .collect();
        let prev = keypoints(&img, &at, [0.0; 3]);
        let cur: Vec<_> = prev.iter().map(|k| (k.world, k.patch)).collect();
        assert_eq!(track(&prev, &cur, &TrackParams::default()), None);
    }

    #[test]
    fn patches_stop_at_the_border_and_costs_ignore_brightness() {
        let img = floor(3);
        assert!(patch_at(&img, 3, 50).is_none());
        assert!(patch_at(&img, 4, 4).is_some());
        assert!(patch_at(&img, 195, 155).is_some());
        assert!(patch_at(&img, 196, 50).is_none());
        let a = patch_at(&img, 50, 50).unwrap();
        let brighter = a.map(|v| v.saturating_add(0).min(200) + 20);
        let clipped = a.map(|v| v.min(200));
        let c = |a: &[u8; PATCH_LEN], b: &[u8; PATCH_LEN]| cost(a, patch_sum(a), b, patch_sum(b));
        assert_eq!(c(&clipped, &brighter), 0);
        assert!(c(&a, &patch_at(&img, 51, 50).unwrap()) > 0);
    }

    #[test]
    fn parameters_are_checked() {
        let ok = TrackParams::default();
        ok.validate().unwrap();
        for bad in [
            TrackParams { radius: 0.0, ..ok },
            TrackParams {
                radius: f64::NAN,
                ..ok
            },
            TrackParams { inlier: -1.0, ..ok },
            TrackParams {
                max_cost: -0.1,
                ..ok
            },
            TrackParams {
                max_ratio: 1.5,
                ..ok
            },
            TrackParams { min_pairs: 0, ..ok },
            TrackParams {
                min_agreement: 1.1,
                ..ok
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }
}
