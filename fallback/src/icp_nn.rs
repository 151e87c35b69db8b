//! ICP correspondence search: for every source point transformed by the current estimate, the
//! nearest map point within the maximum correspondence distance, found through a uniform grid
//! over the map, ties broken by the lower map index.
//!
//! The search visits shells of cells around the point's cell (Chebyshev cell distance 0, 1, …,
//! up to `max_shell`) and stops after shell `r` once the best squared distance is below
//! `(r · cell)²`: every point of a farther shell is at least `r · cell` away along some axis.
//! The margin `SHELL_MARGIN` keeps that test safe against rounding at cell boundaries, so the
//! answer is exactly the brute-force nearest neighbour.
//!
//! Twin of `shaders/icp_nn.wgsl`. The transformed coordinates and distances are `f32`, computed
//! without fused multiply-adds on the CPU. lavapipe computes the same bits; a GPU that contracts
//! `a * b + c` may round a transformed coordinate differently, which can only change the answer
//! when two map points are at (nearly) the same distance or one sits at the distance limit. The
//! parity test proves every difference is such a near-tie and counts them.
#![allow(
    clippy::needless_range_loop,
    reason = "keeps the code easily comparable to shaders/icp_nn.wgsl"
)]

use crate::KernelError;

/// No correspondence within the distance.
pub const NO_MATCH: u32 = u32::MAX;
/// Largest number of grid cells.
pub const MAX_CELLS: u64 = 1 << 22;
/// Relative safety margin of the early exit.
pub const SHELL_MARGIN: f32 = 0.999;

/// Per-dispatch parameters. Kept in sync with `IcpNnParams` in `shaders/icp_nn.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct IcpNnParams {
    /// Rows of the 3x4 transform source → map, row-major: `[r00 r01 r02 tx]`, …
    pub transform: [[f32; 4]; 3],
    /// Grid origin (lowest corner), map units.
    pub origin: [f32; 3],
    /// `1 / cell size`.
    pub inv_cell: f32,
    /// Grid size in cells per axis.
    pub dims: [u32; 3],
    /// Number of source points.
    pub num_source: u32,
    /// Squared maximum correspondence distance.
    pub max_dist2: f32,
    /// Cell side.
    pub cell: f32,
    /// Outermost shell searched: `floor(max_dist / cell) + 1`.
    pub max_shell: u32,
    /// Padding.
    pub _pad: u32,
}

/// The map bucketed by grid cell: points sorted by cell with their original indices, and the
/// first point of every cell (`cell_start[c]..cell_start[c + 1]`).
#[derive(Clone, Debug, PartialEq)]
pub struct MapGrid {
    /// Grid origin.
    pub origin: [f32; 3],
    /// Cell size (at least the maximum correspondence distance).
    pub cell: f32,
    /// Cells per axis.
    pub dims: [u32; 3],
    /// Map points sorted by cell, `[x, y, z, original index as f32 bits]`.
    pub points: Vec<[f32; 4]>,
    /// Start of each cell in `points`, plus one final entry.
    pub cell_start: Vec<u32>,
}

/// Cell coordinate of `v` along an axis (may be outside `0..dim`).
#[inline]
pub fn cell_coord(v: f32, origin: f32, inv_cell: f32) -> i32 {
    let c = ((v - origin) * inv_cell).floor();
    // Clamp far values; the search only needs to know they are outside.
    c.clamp(-2.0, 1.0e6) as i32
}

impl MapGrid {
    /// Buckets `map` for correspondences up to `max_dist`. The cell is half the mean spacing of
    /// a map spread over its bounding box, between `max_dist / 16` and `max_dist`, and grown when
    /// the map would need more than 2^22 cells.
    pub fn new(map: &[[f32; 3]], max_dist: f32) -> Result<Self, KernelError> {
        if !(max_dist.is_finite() && max_dist > 0.0) {
            return Err(KernelError::OutOfRange {
                name: "max correspondence distance",
                value: 0,
                range: "finite and > 0",
            });
        }
        if map.len() >= u32::MAX as usize / 2 || map.iter().flatten().any(|v| !v.is_finite()) {
            return Err(KernelError::OutOfRange {
                name: "map points",
                value: map.len() as i64,
                range: "finite coordinates",
            });
        }
        let mut lo = [f32::MAX; 3];
        let mut hi = [f32::MIN; 3];
        for p in map {
            for c in 0..3 {
                lo[c] = lo[c].min(p[c]);
                hi[c] = hi[c].max(p[c]);
            }
        }
        if map.is_empty() {
            lo = [0.0; 3];
            hi = [0.0; 3];
        }
        let volume: f64 = (0..3)
            .map(|c| f64::from((hi[c] - lo[c]).max(max_dist / 4.0)))
            .product();
        let spacing = (volume / map.len().max(1) as f64).cbrt() as f32;
        let mut cell = (0.5 * spacing).clamp(max_dist / 16.0, max_dist);
        let dims = loop {
            let d = [0, 1, 2].map(|c| (((hi[c] - lo[c]) / cell).floor() as u64) + 1);
            if d[0] * d[1] * d[2] <= MAX_CELLS {
                break d.map(|v| v as u32);
            }
            cell *= 1.5;
        };
        let inv = 1.0 / cell;
        let ncells = (dims[0] * dims[1] * dims[2]) as usize;
        let cell_of = |p: &[f32; 3]| {
            let c =
                [0, 1, 2].map(|a| (cell_coord(p[a], lo[a], inv).max(0) as u32).min(dims[a] - 1));
            ((c[0] * dims[1] + c[1]) * dims[2] + c[2]) as usize
        };
        let mut cell_start = vec![0u32; ncells + 1];
        for p in map {
            cell_start[cell_of(p) + 1] += 1;
        }
        for i in 0..ncells {
            cell_start[i + 1] += cell_start[i];
        }
        let mut fill = cell_start.clone();
        let mut points = vec![[0f32; 4]; map.len()];
        // Index order within a cell: stable, so ties can be broken by original index.
        for (i, p) in map.iter().enumerate() {
            let c = cell_of(p);
            points[fill[c] as usize] = [p[0], p[1], p[2], f32::from_bits(i as u32)];
            fill[c] += 1;
        }
        Ok(Self {
            origin: lo,
            cell,
            dims,
            points,
            cell_start,
        })
    }

    /// Kernel parameters for `num_source` points, transform `t` (3x4 row-major) and `max_dist`.
    pub fn params(&self, t: [[f32; 4]; 3], num_source: usize, max_dist: f32) -> IcpNnParams {
        IcpNnParams {
            transform: t,
            origin: self.origin,
            inv_cell: 1.0 / self.cell,
            dims: self.dims,
            num_source: num_source as u32,
            max_dist2: max_dist * max_dist,
            cell: self.cell,
            max_shell: (max_dist / self.cell).floor() as u32 + 1,
            _pad: 0,
        }
    }
}

/// `R · p + t` with the 3x4 transform, unfused, in the shader's order.
#[inline]
pub fn transform_point(t: &[[f32; 4]; 3], p: [f32; 3]) -> [f32; 3] {
    let mut out = [0f32; 3];
    for r in 0..3 {
        out[r] = t[r][0] * p[0] + t[r][1] * p[1] + t[r][2] * p[2] + t[r][3];
    }
    out
}

/// Squared distance, unfused.
#[inline]
pub fn dist2(a: [f32; 3], b: [f32; 3]) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}

/// Nearest map point to source point `s` (already transformed), as `(original index, d²)`, or
/// `(NO_MATCH, 0)`.
pub fn nearest(
    p: &IcpNnParams,
    points: &[[f32; 4]],
    cell_start: &[u32],
    s: [f32; 3],
) -> (u32, f32) {
    let c = [0, 1, 2].map(|a| cell_coord(s[a], p.origin[a], p.inv_cell));
    let mut best = NO_MATCH;
    let mut best_d = p.max_dist2;
    let mut r = 0i32;
    while r <= p.max_shell as i32 {
        for dx in -r..=r {
            for dy in -r..=r {
                // Only the shell (cells at Chebyshev distance exactly r): inside its x and y
                // faces every dz, elsewhere only dz = ±r.
                let step = if dx.abs() == r || dy.abs() == r || r == 0 {
                    1
                } else {
                    2 * r
                };
                let mut dz = -r;
                while dz <= r {
                    let q = [c[0] + dx, c[1] + dy, c[2] + dz];
                    dz += step;
                    if q[0] < 0
                        || q[1] < 0
                        || q[2] < 0
                        || q[0] as u32 >= p.dims[0]
                        || q[1] as u32 >= p.dims[1]
                        || q[2] as u32 >= p.dims[2]
                    {
                        continue;
                    }
                    let cell = ((q[0] as u32 * p.dims[1] + q[1] as u32) * p.dims[2] + q[2] as u32)
                        as usize;
                    for j in cell_start[cell]..cell_start[cell + 1] {
                        let m = points[j as usize];
                        let d = dist2(s, [m[0], m[1], m[2]]);
                        let idx = m[3].to_bits();
                        if d < best_d || (d == best_d && idx < best) {
                            best_d = d;
                            best = idx;
                        }
                    }
                }
            }
        }
        let reach = r as f32 * p.cell * SHELL_MARGIN;
        if best != NO_MATCH && best_d < reach * reach {
            break;
        }
        r += 1;
    }
    if best == NO_MATCH {
        (NO_MATCH, 0.0)
    } else {
        (best, best_d)
    }
}

/// Correspondences of every source point (CPU backend): `out[i] = (map index or NO_MATCH, d²)`.
pub fn icp_nn(p: &IcpNnParams, grid: &MapGrid, source: &[[f32; 3]], out: &mut Vec<(u32, f32)>) {
    out.clear();
    out.extend(source.iter().map(|&s| {
        nearest(
            p,
            &grid.points,
            &grid.cell_start,
            transform_point(&p.transform, s),
        )
    }));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_search_equals_brute_force() {
        let mut x = 99u64;
        let mut u = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 40) as f32 / (1u64 << 24) as f32
        };
        for (n, max, flat) in [
            (2000, 0.05f32, 1.0f32),
            (5000, 0.2, 0.01),
            (300, 0.06, 1.0),
            (4000, 0.08, 0.0),
        ] {
            let mut map: Vec<[f32; 3]> =
                (0..n).map(|_| [u(), u() * 0.5, u() * 0.2 * flat]).collect();
            map.extend_from_within(..n / 10); // exact duplicates: ties broken by index
            let src: Vec<[f32; 3]> = (0..500)
                .map(|_| [u() * 1.2 - 0.1, u() * 0.6, u() * 0.3 * flat])
                .collect();
            let grid = MapGrid::new(&map, max).unwrap();
            let t = [
                [1.0, 0.0, 0.0, 0.01],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, -0.01],
            ];
            let p = grid.params(t, src.len(), max);
            let mut out = Vec::new();
            icp_nn(&p, &grid, &src, &mut out);
            for (i, s) in src.iter().enumerate() {
                let s = transform_point(&t, *s);
                let mut best = (NO_MATCH, max * max);
                for (j, m) in map.iter().enumerate() {
                    let d = dist2(s, *m);
                    if d < best.1 || (d == best.1 && (j as u32) < best.0) {
                        best = (j as u32, d);
                    }
                }
                let want = if best.0 == NO_MATCH {
                    (NO_MATCH, 0.0)
                } else {
                    best
                };
                assert_eq!(out[i], want, "{i} (n {n}, max {max})");
            }
            assert!(out.iter().filter(|o| o.0 != NO_MATCH).count() > 50);
        }
    }
}
