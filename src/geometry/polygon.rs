//! Convex polygons in the image: the hull of a candidate's reprojected points (paper Section
//! 2.8) and the mask of the pixels it covers, the patch that recognition describes.
//!
//! Coordinates are pixels: points beyond ±[`MAX_COORD`] are outside the domain (their cross
//! products would overflow), and [`convex_hull`] ignores them as it ignores non-finite ones;
//! [`fill_convex`] refuses a polygon with such a vertex.

use crate::{Error, Result};

/// The largest coordinate magnitude, pixels.
pub const MAX_COORD: f64 = 1e12;

/// The most pixels a mask may have (a 16384 x 16384 image).
pub const MAX_MASK_PIXELS: usize = 1 << 28;

/// The convex hull of `points` (Andrew's monotone chain), counter-clockwise without repeated
/// or collinear points; fewer than three distinct points give what there is. Points with a
/// coordinate that is not finite or beyond ±[`MAX_COORD`] are ignored; `-0.0` is `0.0`.
pub fn convex_hull(points: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut p: Vec<[f64; 2]> = points
        .iter()
        .filter(|q| q.iter().all(|v| v.abs() <= MAX_COORD))
        // Adding +0.0 turns -0.0 into +0.0, so that equal points sort next to each other.
        .map(|q| [q[0] + 0.0, q[1] + 0.0])
        .collect();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::with_capacity(2 * p.len());
    for &q in &p {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
            hull.pop();
        }
        hull.push(q);
    }
    let lower = hull.len() + 1;
    for &q in p.iter().rev().skip(1) {
        while hull.len() >= lower && cross(hull[hull.len() - 2], hull[hull.len() - 1], q) <= 0.0 {
            hull.pop();
        }
        hull.push(q);
    }
    hull.pop();
    hull
}

/// Distance from `p` to the segment `a`–`b`.
fn segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len2 = dx * dx + dy * dy;
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (ex, ey) = (a[0] + t * dx - p[0], a[1] + t * dy - p[1]);
    (ex * ex + ey * ey).sqrt()
}

/// The mask (`width × height`, row-major, 255 inside, 0 outside) of the pixels whose centre
/// (`x`, `y` integer) lies in the convex polygon `hull` (counter-clockwise, as
/// [`convex_hull`] gives it) grown by `grow` pixels: within `grow` of the polygon. A hull of
/// one or two points covers the pixels within `grow` of that point or segment; an empty hull
/// none. Pixels are tested only inside the grown bounding box, so a hull far outside the
/// image costs nothing.
///
/// # Errors
/// [`Error::InvalidParameter`] when `grow` is negative or not finite, a vertex is not finite
/// or beyond ±[`MAX_COORD`], the polygon turns clockwise, or the mask would have more than
/// [`MAX_MASK_PIXELS`] pixels.
pub fn fill_convex(width: usize, height: usize, hull: &[[f64; 2]], grow: f64) -> Result<Vec<u8>> {
    if !(grow.is_finite() && grow >= 0.0) {
        return Err(Error::param(
            "grow",
            format!("must be finite and >= 0, got {grow}"),
        ));
    }
    let pixels = width.checked_mul(height).filter(|&n| n <= MAX_MASK_PIXELS);
    let Some(pixels) = pixels else {
        return Err(Error::param(
            "mask",
            format!("{width} x {height} is more than {MAX_MASK_PIXELS} pixels"),
        ));
    };
    if let Some(v) = hull
        .iter()
        .find(|p| !p.iter().all(|v| v.abs() <= MAX_COORD))
    {
        return Err(Error::param(
            "hull",
            format!("vertex {v:?} is not finite or beyond ±{MAX_COORD} px"),
        ));
    }
    let area2: f64 = (0..hull.len())
        .map(|i| {
            let (a, b) = (hull[i], hull[(i + 1) % hull.len()]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum();
    if area2 < 0.0 {
        return Err(Error::param("hull", "the polygon turns clockwise"));
    }
    let mut mask = vec![0u8; pixels];
    if hull.is_empty() {
        return Ok(mask);
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in hull {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let x0 = (lo[0] - grow).ceil().max(0.0);
    let y0 = (lo[1] - grow).ceil().max(0.0);
    let x1 = (hi[0] + grow).floor().min(width as f64 - 1.0);
    let y1 = (hi[1] + grow).floor().min(height as f64 - 1.0);
    if x0 > x1 || y0 > y1 {
        return Ok(mask);
    }
    let n = hull.len();
    // Each edge as (start, end), in order.
    let edges: Vec<([f64; 2], [f64; 2])> = (0..n).map(|i| (hull[i], hull[(i + 1) % n])).collect();
    let inside = |x: usize, y: usize| {
        let p = [x as f64, y as f64];
        n >= 3
            && edges
                .iter()
                .all(|&(a, b)| (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) >= 0.0)
    };
    let near = |x: usize, y: usize| {
        let p = [x as f64, y as f64];
        edges
            .iter()
            .any(|&(a, b)| segment_distance(p, a, b) <= grow)
    };
    let (x0, x1) = (x0 as usize, x1 as usize);
    for y in y0 as usize..=y1 as usize {
        let row = &mut mask[y * width..(y + 1) * width];
        // Each edge's test, as computed, is monotone along a row (a difference whose varying
        // term is a constant times `x − a.x`, each step rounded monotonically), so the pixels
        // that pass them all form one run: find its ends from both sides, testing the pixels
        // before them for the grown margin, and fill the run untested.
        let mut first = None;
        for (x, v) in row.iter_mut().enumerate().take(x1 + 1).skip(x0) {
            if inside(x, y) {
                first = Some(x);
                break;
            }
            if near(x, y) {
                *v = 255;
            }
        }
        let Some(first) = first else {
            continue;
        };
        let mut last = first;
        for x in (first + 1..=x1).rev() {
            if inside(x, y) {
                last = x;
                break;
            }
            if near(x, y) {
                row[x] = 255;
            }
        }
        row[first..=last].fill(255);
    }
    Ok(mask)
}

/// [`fill_convex`] pixel by pixel, the reference it is tested against.
#[cfg(test)]
fn fill_convex_reference(width: usize, height: usize, hull: &[[f64; 2]], grow: f64) -> Vec<u8> {
    let mut mask = vec![0u8; width * height];
    let n = hull.len();
    for y in 0..height {
        for x in 0..width {
            let p = [x as f64, y as f64];
            let inside = n >= 3
                && (0..n).all(|i| {
                    let (a, b) = (hull[i], hull[(i + 1) % n]);
                    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) >= 0.0
                });
            let near = || (0..n).any(|i| segment_distance(p, hull[i], hull[(i + 1) % n]) <= grow);
            if inside || near() {
                mask[y * width + x] = 255;
            }
        }
    }
    mask
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_square_fills_its_pixels_and_grows_by_a_rounded_margin() {
        let hull = convex_hull(&[[2.0, 2.0], [6.0, 2.0], [6.0, 5.0], [2.0, 5.0], [4.0, 3.0]]);
        assert_eq!(hull.len(), 4);
        let m = fill_convex(10, 8, &hull, 0.0).unwrap();
        let count = m.iter().filter(|&&v| v == 255).count();
        assert_eq!(count, 5 * 4, "x 2..=6, y 2..=5");
        assert_eq!(m[2 * 10 + 2], 255);
        assert_eq!(m[2 * 10 + 7], 0);
        let g = fill_convex(10, 8, &hull, 1.0).unwrap();
        // One pixel out on each side; the corners' diagonal neighbours are sqrt(2) away.
        assert_eq!(g.iter().filter(|&&v| v == 255).count(), 7 * 6 - 4);
        assert_eq!(g[10 + 1], 0);
        assert_eq!(g[10 + 2], 255);
    }

    #[test]
    fn the_runs_fill_as_the_pixel_by_pixel_reference() {
        let mut rng = crate::fallback::rng::SplitMix64(9);
        let mut coord = |scale: f64, integer: bool| {
            let v = (rng.unit() as f64 - 0.25) * scale;
            if integer {
                v.round()
            } else {
                v
            }
        };
        for t in 0..3000 {
            let (w, h) = (1 + t % 37, 1 + (t * 7) % 29);
            let integer = t % 3 == 0;
            let scale = [4.0, 40.0, 400.0][t % 3];
            let points: Vec<[f64; 2]> = (0..1 + t % 9)
                .map(|_| [coord(scale, integer), coord(scale, integer)])
                .collect();
            let hull = convex_hull(&points);
            // Integer and fractional margins, none, and one that ties integer distances.
            let grow = [0.0, 1.0, 2.5, 3.0, 0.3][t % 5];
            let (a, b) = (
                fill_convex(w, h, &hull, grow).unwrap(),
                fill_convex_reference(w, h, &hull, grow),
            );
            assert_eq!(a, b, "{w}x{h}, {hull:?}, grow {grow}");
        }
        // A polygon counter-clockwise but not convex: the runs are its edges' half-planes'.
        let dart = [[0.0, 0.0], [10.0, 5.0], [0.0, 10.0], [3.0, 5.0]];
        for grow in [0.0, 1.5] {
            assert_eq!(
                fill_convex(12, 12, &dart, grow).unwrap(),
                fill_convex_reference(12, 12, &dart, grow)
            );
        }
    }

    #[test]
    fn degenerate_and_outside_hulls() {
        assert!(fill_convex(5, 5, &[], 3.0).unwrap().iter().all(|&v| v == 0));
        let seg = fill_convex(5, 5, &[[0.0, 2.0], [4.0, 2.0]], 0.0).unwrap();
        assert_eq!(seg.iter().filter(|&&v| v == 255).count(), 5);
        let dot = fill_convex(9, 9, &[[4.0, 4.0]], 2.0).unwrap();
        assert_eq!(dot.iter().filter(|&&v| v == 255).count(), 13);
        let far = fill_convex(5, 5, &[[100.0, 100.0], [200.0, 100.0], [150.0, 200.0]], 2.0);
        assert!(far.unwrap().iter().all(|&v| v == 0));
        // A triangle larger than the image covers all of it, up to the domain's limit.
        for s in [100.0, MAX_COORD / 2.0] {
            let big = fill_convex(5, 5, &[[-s, -s], [s, -s], [0.0, s]], 0.0).unwrap();
            assert!(big.iter().all(|&v| v == 255), "{s}");
        }
    }

    #[test]
    fn bad_polygons_and_sizes_are_errors() {
        let tri = [[0.0, 0.0], [4.0, 0.0], [0.0, 4.0]];
        let nan = [[f64::NAN, 0.0], [1.0, 1.0], [0.0, 1.0]];
        assert!(fill_convex(5, 5, &nan, 1.0).is_err());
        assert!(fill_convex(5, 5, &[[0.0, 0.0], [1e13, 0.0], [0.0, 1.0]], 1.0).is_err());
        for g in [-1.0, f64::NAN, f64::INFINITY] {
            assert!(fill_convex(5, 5, &tri, g).is_err(), "{g}");
        }
        let clockwise = [[2.0, 2.0], [2.0, 6.0], [6.0, 6.0], [6.0, 2.0]];
        assert!(fill_convex(8, 8, &clockwise, 0.0).is_err());
        assert!(fill_convex(usize::MAX, usize::MAX, &tri, 0.0).is_err());
        assert!(fill_convex(1 << 15, 1 << 14, &tri, 0.0).is_err());
    }

    #[test]
    fn signed_zeros_and_huge_points_do_not_break_the_hull() {
        let h = convex_hull(&[[0.0, 0.0], [-0.0, -0.0], [-0.0, 1.0], [1.0, 0.0]]);
        assert_eq!(h.len(), 3, "{h:?}");
        let h = convex_hull(&[[-0.0, 5.0], [0.0, 0.0], [5.0, 0.0], [0.0, 5.0]]);
        assert_eq!(h.len(), 3, "{h:?}");
        let m = fill_convex(8, 8, &h, 0.0).unwrap();
        assert_eq!(m.iter().filter(|&&v| v == 255).count(), 21);
        // Points beyond the domain are dropped like non-finite ones.
        let h = convex_hull(&[[6.8e154, 8.9e154], [0.0, 0.0], [3.0, 0.0], [0.0, 3.0]]);
        assert_eq!(h.len(), 3, "{h:?}");
    }
}
