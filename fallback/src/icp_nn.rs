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
use crate::KernelError;

/// No correspondence within the distance.
pub const NO_MATCH: u32 = u32::MAX;
/// Largest number of grid cells.
pub const MAX_CELLS: u64 = 1 << 22;
/// Largest number of map points, and of source points: 2^22 (on the GPU a source point's search
/// state takes 32 bytes, so 2^22 of them fill one 128 MiB binding).
pub const MAX_POINTS: usize = 1 << 22;

/// Checks a cloud's size against [`MAX_POINTS`].
pub fn check_points(name: &'static str, n: usize) -> Result<(), KernelError> {
    if n > MAX_POINTS {
        return Err(KernelError::OutOfRange {
            name,
            value: n as i64,
            range: "0..=4194304",
        });
    }
    Ok(())
}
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
    /// Steps per point per dispatch ([`DEFAULT_BUDGET`]); the answer does not depend on it.
    pub budget: u32,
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
        check_points("map points", map.len())?;
        if map.iter().flatten().any(|v| !v.is_finite()) {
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
            budget: DEFAULT_BUDGET,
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

/// Where the search of one source point stands, so that it can stop after a budget of steps
/// and resume in a later dispatch. Kept in sync with `NnState` in the shader.
///
/// The search visits the cells of shell `r` in the order `dx`, then `dy`, then `dz` (only
/// `dz = ±r` inside the shell's x and y faces), and in each cell its points `j..end`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct NnState {
    /// Current shell, or [`SEARCH_DONE`].
    pub r: i32,
    /// Current cell, relative to the point's own cell.
    pub dx: i32,
    /// See `dx`.
    pub dy: i32,
    /// See `dx`.
    pub dz: i32,
    /// Next point of the current cell.
    pub j: u32,
    /// End of the current cell's points.
    pub end: u32,
    /// Best map index so far, or [`NO_MATCH`].
    pub best: u32,
    /// Its squared distance (the squared limit while there is none).
    pub best_d: f32,
}

/// [`NnState::r`] of a finished search.
pub const SEARCH_DONE: i32 = -1;
/// Steps (point visits and cell moves) per point per dispatch on the GPU. It bounds the loop
/// iterations of one invocation: lavapipe caps them at 65535 per invocation and silently leaves
/// every loop after that, so a dense map must not make one invocation loop longer.
pub const DEFAULT_BUDGET: u32 = 8192;

/// The cell of transformed point `s`.
#[inline]
pub fn home_cell(p: &IcpNnParams, s: [f32; 3]) -> [i32; 3] {
    [0, 1, 2].map(|a| cell_coord(s[a], p.origin[a], p.inv_cell))
}

/// The point range `start..end` of cell `c + d`, empty outside the grid.
#[inline]
pub fn cell_range(p: &IcpNnParams, cell_start: &[u32], c: [i32; 3], d: [i32; 3]) -> (u32, u32) {
    let q = [c[0] + d[0], c[1] + d[1], c[2] + d[2]];
    if q[0] < 0
        || q[1] < 0
        || q[2] < 0
        || q[0] as u32 >= p.dims[0]
        || q[1] as u32 >= p.dims[1]
        || q[2] as u32 >= p.dims[2]
    {
        return (0, 0);
    }
    let cell = ((q[0] as u32 * p.dims[1] + q[1] as u32) * p.dims[2] + q[2] as u32) as usize;
    (cell_start[cell], cell_start[cell + 1])
}

/// The state before the first step: shell 0, the point's own cell.
pub fn begin(p: &IcpNnParams, cell_start: &[u32], s: [f32; 3]) -> NnState {
    let (j, end) = cell_range(p, cell_start, home_cell(p, s), [0; 3]);
    NnState {
        r: 0,
        dx: 0,
        dy: 0,
        dz: 0,
        j,
        end,
        best: NO_MATCH,
        best_d: p.max_dist2,
    }
}

/// Runs up to `budget` steps of the search of transformed point `s`; true when it is finished.
/// Each step visits one map point or moves to the next cell. After a whole shell `r`, the
/// search stops once the best squared distance is below `(r · cell · SHELL_MARGIN)²`, or after
/// shell `max_shell`.
pub fn resume(
    p: &IcpNnParams,
    points: &[[f32; 4]],
    cell_start: &[u32],
    s: [f32; 3],
    st: &mut NnState,
    budget: u32,
) -> bool {
    let c = home_cell(p, s);
    let mut left = budget;
    while st.r != SEARCH_DONE && left > 0 {
        left -= 1;
        if st.j < st.end {
            let m = points[st.j as usize];
            let d = dist2(s, [m[0], m[1], m[2]]);
            let idx = m[3].to_bits();
            if d < st.best_d || (d == st.best_d && idx < st.best) {
                st.best_d = d;
                st.best = idx;
            }
            st.j += 1;
            continue;
        }
        // The next cell of shell r: inside its x and y faces every dz, elsewhere only dz = ±r.
        let r = st.r;
        let step = if st.dx.abs() == r || st.dy.abs() == r || r == 0 {
            1
        } else {
            2 * r
        };
        st.dz += step;
        if st.dz > r {
            st.dz = -r;
            st.dy += 1;
            if st.dy > r {
                st.dy = -r;
                st.dx += 1;
            }
        }
        if st.dx > r {
            // Shell r is complete.
            let reach = r as f32 * p.cell * SHELL_MARGIN;
            if (st.best != NO_MATCH && st.best_d < reach * reach) || r >= p.max_shell as i32 {
                st.r = SEARCH_DONE;
                break;
            }
            st.r = r + 1;
            (st.dx, st.dy, st.dz) = (-st.r, -st.r, -st.r);
        }
        (st.j, st.end) = cell_range(p, cell_start, c, [st.dx, st.dy, st.dz]);
    }
    st.r == SEARCH_DONE
}

/// The answer of a finished search: `(original index, d²)`, or `(NO_MATCH, 0)`.
#[inline]
pub fn answer(st: &NnState) -> (u32, f32) {
    if st.best == NO_MATCH {
        (NO_MATCH, 0.0)
    } else {
        (st.best, st.best_d)
    }
}

/// Nearest map point to source point `s` (already transformed), as `(original index, d²)`, or
/// `(NO_MATCH, 0)`: the whole search, in budgets of `p.budget` steps as the GPU runs it (the
/// answer does not depend on the budget).
pub fn nearest(
    p: &IcpNnParams,
    points: &[[f32; 4]],
    cell_start: &[u32],
    s: [f32; 3],
) -> (u32, f32) {
    let mut st = begin(p, cell_start, s);
    while !resume(p, points, cell_start, s, &mut st, p.budget.max(1)) {}
    answer(&st)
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
