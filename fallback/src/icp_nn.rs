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
//! [`MapTree`] answers the same searches from a KD-tree of the same points: the CPU backend's
//! structure (fewer points visited per query), tested equal to the grid and to brute force.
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
/// Largest number of grid cells per map point (and at least [`MIN_CELLS`]): a sparse map's
/// grid then takes at most 32 bytes per point (`cell_start` and its fill counters, 4 bytes
/// each per cell). Larger cells only make the search visit more points per cell; the answer is
/// the same.
pub const CELLS_PER_POINT: u64 = 4;
/// Cells a grid may always use, whatever the map's size.
pub const MIN_CELLS: u64 = 4096;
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

/// Smallest and largest maximum correspondence distance: its square must be a normal, finite
/// `f32` on both backends (GPUs may flush subnormals to zero).
pub const MAX_DIST_RANGE: (f32, f32) = (1e-18, 1e18);
/// [`MAX_DIST_RANGE`] as the errors name it.
pub const MAX_DIST_RANGE_TEXT: &str = "1e-18..=1e18";
/// Largest extent of the map along an axis, in maximum correspondence distances (2^24): beyond
/// it `f32` coordinates cannot resolve the distance across the map.
pub const MAX_EXTENT_RATIO: f64 = 16_777_216.0;

/// Checks a maximum correspondence distance against [`MAX_DIST_RANGE`].
pub fn check_max_dist(max_dist: f32) -> Result<(), KernelError> {
    let (lo, hi) = MAX_DIST_RANGE;
    if !(max_dist.is_finite() && (lo..=hi).contains(&max_dist)) {
        return Err(KernelError::InvalidValue {
            name: "max correspondence distance",
            value: format!("{max_dist:?}"),
            range: MAX_DIST_RANGE_TEXT,
        });
    }
    Ok(())
}

/// The bounding box `(lowest, highest)` of finite points; zeros for an empty cloud.
pub fn bounds(points: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    if points.is_empty() {
        return ([0.0; 3], [0.0; 3]);
    }
    let mut lo = [f32::MAX; 3];
    let mut hi = [f32::MIN; 3];
    for p in points {
        for c in 0..3 {
            lo[c] = lo[c].min(p[c]);
            hi[c] = hi[c].max(p[c]);
        }
    }
    (lo, hi)
}

/// Checks that a map with bounding box `lo..hi` spans at most [`MAX_EXTENT_RATIO`] times
/// `max_dist` along every axis.
pub fn check_extent(lo: [f32; 3], hi: [f32; 3], max_dist: f32) -> Result<(), KernelError> {
    let span = (0..3)
        .map(|c| f64::from(hi[c]) - f64::from(lo[c]))
        .fold(0.0, f64::max);
    if span.is_nan() || span > MAX_EXTENT_RATIO * f64::from(max_dist) {
        return Err(KernelError::Unrepresentable {
            kernel: format!("search correspondences up to {max_dist:?}"),
            reason: "the map spans more than 2^24 correspondence distances along an axis",
        });
    }
    Ok(())
}

impl MapGrid {
    /// Buckets `map` for correspondences up to `max_dist`. The cell is half the mean spacing of
    /// a map spread over its bounding box, between `max_dist / 16` and `max_dist`, and grown when
    /// the map would need more than 2^22 cells.
    pub fn new(map: &[[f32; 3]], max_dist: f32) -> Result<Self, KernelError> {
        check_max_dist(max_dist)?;
        check_points("map points", map.len())?;
        if map.iter().flatten().any(|v| !v.is_finite()) {
            return Err(KernelError::OutOfRange {
                name: "map points",
                value: map.len() as i64,
                range: "finite coordinates",
            });
        }
        let (lo, hi) = bounds(map);
        check_extent(lo, hi, max_dist)?;
        // Sizes in f64: a cell count over u64 cannot overflow here.
        let volume: f64 = (0..3)
            .map(|c| f64::from((hi[c] - lo[c]).max(max_dist / 4.0)))
            .product();
        let spacing = (volume / map.len().max(1) as f64).cbrt() as f32;
        let mut cell = (0.5 * spacing).clamp(max_dist / 16.0, max_dist);
        let max_cells = (CELLS_PER_POINT * map.len() as u64).clamp(MIN_CELLS, MAX_CELLS);
        let dims = loop {
            // The quotient in f32 as the bucketing computes it; the span is below 2^24 · 1e18.
            let d = [0, 1, 2].map(|c| f64::from(((hi[c] - lo[c]) / cell).floor()) + 1.0);
            if d[0] * d[1] * d[2] <= max_cells as f64 {
                break d.map(|v| v as u32);
            }
            // Terminates: the extent check bounds the span by 2^24 · max_dist, so a cell of
            // 2^24 · max_dist (reached in at most ~46 steps from max_dist / 16) gives one cell.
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
#[inline(always)]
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

/// [`nearest`]'s answer without its resumable state: the same shells, cells and stopping rule as
/// loops, and each run of cells along z (consecutive in memory) as one slice of points. The
/// best is the least `(d², index)` over the points visited, whatever their order, so the answer
/// is the same (tested). The CPU backend's search, compiled also for AVX-512 and AVX2.
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512dq+avx512vl+avx512bw+avx2+fma",
    "x86_64+avx2+fma"
))]
pub fn nearest_direct(
    p: &IcpNnParams,
    points: &[[f32; 4]],
    cell_start: &[u32],
    s: [f32; 3],
) -> (u32, f32) {
    let c = home_cell(p, s);
    // (best index, its d²).
    let mut b = (NO_MATCH, p.max_dist2);
    let dims = p.dims.map(|d| d as i32);
    // The points of cells (x, y, z0..=z1), clipped to the grid.
    let visit = |b: &mut (u32, f32), x: i32, y: i32, z0: i32, z1: i32| {
        let (z0, z1) = (z0.max(0), z1.min(dims[2] - 1));
        if x < 0 || y < 0 || x >= dims[0] || y >= dims[1] || z0 > z1 {
            return;
        }
        let row = (x as u32 * p.dims[1] + y as u32) * p.dims[2];
        let (lo, hi) = (
            cell_start[(row + z0 as u32) as usize] as usize,
            cell_start[(row + z1 as u32) as usize + 1] as usize,
        );
        take(b, min_key(&points[lo..hi], s));
    };
    // Shell 0 never stops the search (its reach is 0): it and shell 1 are the 3x3 columns of
    // three cells around the point's own.
    for dx in -1..=1 {
        for dy in -1..=1 {
            visit(&mut b, c[0] + dx, c[1] + dy, c[2] - 1, c[2] + 1);
        }
    }
    let mut r = 1i32;
    loop {
        let reach = r as f32 * p.cell * SHELL_MARGIN;
        if (b.0 != NO_MATCH && b.1 < reach * reach) || r >= p.max_shell as i32 {
            break;
        }
        r += 1;
        for dx in -r..=r {
            for dy in -r..=r {
                let (x, y) = (c[0] + dx, c[1] + dy);
                if dx.abs() == r || dy.abs() == r {
                    visit(&mut b, x, y, c[2] - r, c[2] + r);
                } else {
                    visit(&mut b, x, y, c[2] - r, c[2] - r);
                    visit(&mut b, x, y, c[2] + r, c[2] + r);
                }
            }
        }
    }
    if b.0 == NO_MATCH {
        (NO_MATCH, 0.0)
    } else {
        b
    }
}

/// Correspondences of every source point (CPU backend): `out[i] = (map index or NO_MATCH, d²)`,
/// [`nearest`]'s answers found by [`nearest_direct`].
pub fn icp_nn(p: &IcpNnParams, grid: &MapGrid, source: &[[f32; 3]], out: &mut Vec<(u32, f32)>) {
    out.clear();
    out.extend(source.iter().map(|&s| {
        nearest_direct(
            p,
            &grid.points,
            &grid.cell_start,
            transform_point(&p.transform, s),
        )
    }));
}

/// Most points per leaf of a [`MapTree`] (a leaf holds more than half as many). Large: a leaf's
/// scan is a few vector instructions per eight points, a descent a chain of unpredictable
/// branches. On the peers' 20k cloud 128 took 83 ms where 32 took 103 ms and 64 90 ms (256
/// and 512 slower again); on the bunny, which converges at once, all took 7 ms.
const LEAF: usize = 128;

/// The least `(d², index)` of `points` for `s` as one integer (`u64::MAX` for none): `d² >= 0`,
/// so its bits order as the number (a NaN above everything, never taken, as the comparisons of
/// `resume` never take it), and the least key is the least `d²` with the least index: a
/// reduction the vector unit does. Inlined into the multiversioned searches.
#[inline(always)]
fn min_key(points: &[[f32; 4]], s: [f32; 3]) -> u64 {
    points
        .iter()
        .map(|m| {
            (u64::from(dist2(s, [m[0], m[1], m[2]]).to_bits()) << 32) | u64::from(m[3].to_bits())
        })
        .min()
        .unwrap_or(u64::MAX)
}

/// Takes the candidate `key` ([`min_key`]) into the best `b = (index, d²)` when it is nearer,
/// or as near with a lower index (the starting bound `(NO_MATCH, max_dist2)` admits `d² <=
/// max_dist2`).
#[inline(always)]
fn take(b: &mut (u32, f32), key: u64) {
    let (d, idx) = (f32::from_bits((key >> 32) as u32), key as u32);
    if d < b.1 || (d == b.1 && idx < b.0) {
        *b = (idx, d);
    }
}

/// The least `d²` ([`dist2`]) of one leaf of a [`MapTree`] for `s`, as its bits (`u32::MAX`
/// for none): `d² >= 0`, so its bits order as the number and a NaN's lie above every other, and
/// the minimum is an integer reduction the vector unit does (eight lanes with AVX2, where the
/// 64-bit keys of [`min_key`] take four and a compare-and-blend). Compiled also for AVX-512 and
/// AVX2 within [`search_all`].
#[inline(always)]
fn leaf_min(x: &[f32], y: &[f32], z: &[f32], s: [f32; 3]) -> u32 {
    x.iter()
        .zip(y)
        .zip(z)
        .map(|((&x, &y), &z)| dist2(s, [x, y, z]).to_bits())
        .min()
        .unwrap_or(u32::MAX)
}

/// The least original index among the leaf's points whose `d²` has the bits `d` (found by
/// [`leaf_min`]; the same expression gives the same bits), as a vector select and minimum.
#[inline(always)]
fn leaf_index(x: &[f32], y: &[f32], z: &[f32], ids: &[u32], s: [f32; 3], d: u32) -> u32 {
    x.iter()
        .zip(y)
        .zip(z)
        .zip(ids)
        .map(|(((&x, &y), &z), &id)| {
            if dist2(s, [x, y, z]).to_bits() == d {
                id
            } else {
                NO_MATCH
            }
        })
        .min()
        .unwrap_or(NO_MATCH)
}

/// The map as a KD-tree, the CPU backend's faster structure for the same search: the answer of
/// [`MapTree::nearest`] is [`nearest`]'s (the least `(d², index)` within the distance, `d²` by
/// [`dist2`]), whatever the structure (tested against it and against brute force).
///
/// Built once per alignment: each node splits its points at their median along the axis of
/// their widest extent, down to one depth where every leaf holds at most `LEAF` points. A far
/// subtree is skipped only when the lower bound of its points' `d²` ([`Pending`]) exceeds the
/// best `d²`, so no candidate (nor a tie with a lower index) is lost. A leaf is scanned for
/// its least `d²` first ([`leaf_min`]) and for the index only when that may beat the best.
#[derive(Clone, Debug, PartialEq)]
pub struct MapTree {
    /// Map points in tree order, one coordinate per array (the leaves' scans load eight
    /// lanes of one coordinate at a time), and their original indices.
    xyz: [Vec<f32>; 3],
    /// Per point in tree order, its original index.
    ids: Vec<u32>,
    /// Per node (heap order: root 1, children `2n` and `2n + 1`), the split value.
    split: Vec<f32>,
    /// Per node, the split axis.
    axis: Vec<u8>,
    /// Per leaf (node `split.len() + k` is leaf `k`), the start of its points in tree order,
    /// plus one final entry.
    leaf_start: Vec<u32>,
}

/// Depth of [`MapTree::nearest`]'s stack of pending subtrees: one per level, and a tree over
/// at most 2^32 points has fewer than 64 levels.
const TREE_STACK: usize = 64;

/// A subtree of a [`MapTree`] still to visit: its node and, per axis, the square of the
/// query's distance to the subtree's side of the farthest split along that axis between it and
/// the query (0 where none is). A point of the subtree differs from the query along an axis by
/// at least that split's distance, with both differences rounded monotonically, so its `dist2`
/// (the same three squares summed in the same order) is at least `off[0] + off[1] + off[2]`:
/// nanoflann's incremental distance, kept per axis so that no subtraction rounds it.
#[derive(Clone, Copy, Debug, Default)]
struct Pending {
    node: u32,
    off: [f32; 3],
}

impl MapTree {
    /// The tree over the points of `grid` (checked when the grid was built), for the same
    /// searches.
    pub fn from_grid(grid: &MapGrid) -> Self {
        let mut points = grid.points.clone();
        // Every leaf at the same depth, the least at which halving leaves at most LEAF points
        // (the halves of a halving differ by at most one, so all leaves have ⌊n / 2^depth⌋ or
        // ⌈n / 2^depth⌉ points): a descent is a fixed number of steps.
        let mut depth = 0;
        while points.len().div_ceil(1 << depth) > LEAF {
            depth += 1;
        }
        let first_leaf = 1usize << depth;
        let (mut split, mut axis) = (vec![0.0; first_leaf], vec![0; first_leaf]);
        let mut leaf_start = vec![0; first_leaf + 1];
        let n = points.len() as u32;
        Self::build(
            &mut points,
            1,
            0,
            first_leaf,
            &mut split,
            &mut axis,
            &mut leaf_start,
        );
        leaf_start[first_leaf] = n;
        Self {
            xyz: [0, 1, 2].map(|c| points.iter().map(|m| m[c]).collect()),
            ids: points.iter().map(|m| m[3].to_bits()).collect(),
            split,
            axis,
            leaf_start,
        }
    }

    /// Orders `pts`, the points of `node` (starting at `base` in tree order), into its subtree
    /// and records its splits, or its start when it is a leaf (`node >= first_leaf`).
    fn build(
        pts: &mut [[f32; 4]],
        node: usize,
        base: u32,
        first_leaf: usize,
        split: &mut [f32],
        axes: &mut [u8],
        leaf_start: &mut [u32],
    ) {
        if node >= first_leaf {
            leaf_start[node - first_leaf] = base;
            return;
        }
        let (lo, hi) = pts
            .iter()
            .fold(([f32::MAX; 3], [f32::MIN; 3]), |(lo, hi), p| {
                (
                    [0, 1, 2].map(|c| lo[c].min(p[c])),
                    [0, 1, 2].map(|c| hi[c].max(p[c])),
                )
            });
        let ext = [0, 1, 2].map(|c| hi[c] - lo[c]);
        let axis = if ext[0] >= ext[1] && ext[0] >= ext[2] {
            0
        } else if ext[1] >= ext[2] {
            1
        } else {
            2
        };
        let mid = pts.len() / 2;
        // (An inner node holds more than LEAF points; a split of no point is never searched.)
        if mid < pts.len() {
            // Ties by original index: the same tree whatever the sort's internals.
            pts.select_nth_unstable_by(mid, |a, b| {
                a[axis]
                    .total_cmp(&b[axis])
                    .then(a[3].to_bits().cmp(&b[3].to_bits()))
            });
            split[node] = pts[mid][axis];
        }
        axes[node] = axis as u8;
        let (left, right) = pts.split_at_mut(mid);
        let half = base + mid as u32;
        Self::build(left, 2 * node, base, first_leaf, split, axes, leaf_start);
        Self::build(
            right,
            2 * node + 1,
            half,
            first_leaf,
            split,
            axes,
            leaf_start,
        );
    }

    /// The least `(d², map index)` with `d² <= max_dist2` for `s` (already transformed), or
    /// `(NO_MATCH, 0.0)`.
    pub fn nearest(&self, max_dist2: f32, s: [f32; 3]) -> (u32, f32) {
        self.nearest_with(&mut [Pending::default(); TREE_STACK], max_dist2, s)
    }

    /// [`MapTree::nearest`] with the stack of pending subtrees given, so that a stream of
    /// queries does not clear one each (its contents on entry do not matter).
    #[inline(always)]
    fn nearest_with(
        &self,
        stack: &mut [Pending; TREE_STACK],
        max_dist2: f32,
        s: [f32; 3],
    ) -> (u32, f32) {
        let mut b = (NO_MATCH, max_dist2);
        let [xs, ys, zs] = &self.xyz;
        let (split, axes) = (&self.split[..], &self.axis[..]);
        let first_leaf = split.len();
        let mut top = 0;
        let mut cur = Pending {
            node: 1,
            off: [0.0; 3],
        };
        loop {
            // Down to a leaf, the far side of each split left pending.
            let mut node = cur.node as usize;
            while node < first_leaf {
                let axis = axes[node] as usize;
                let diff = s[axis] - split[node];
                let mut off = cur.off;
                off[axis] = diff * diff;
                // A branch, not a select: the descent runs ahead on the prediction instead of
                // waiting for each split's load.
                let (near, far) = if diff < 0.0 {
                    (2 * node, 2 * node + 1)
                } else {
                    (2 * node + 1, 2 * node)
                };
                stack[top] = Pending {
                    node: far as u32,
                    off,
                };
                top += 1;
                node = near;
            }
            let leaf = node - first_leaf;
            let (lo, hi) = (
                self.leaf_start[leaf] as usize,
                self.leaf_start[leaf + 1] as usize,
            );
            let (x, y, z) = (&xs[lo..hi], &ys[lo..hi], &zs[lo..hi]);
            let d = leaf_min(x, y, z, s);
            // Only a leaf that may beat the best (most do not) looks for its index.
            if f32::from_bits(d) <= b.1 {
                let id = leaf_index(x, y, z, &self.ids[lo..hi], s, d);
                take(&mut b, (u64::from(d) << 32) | u64::from(id));
            }
            // The next pending subtree that may still hold a better point.
            loop {
                if top == 0 {
                    return if b.0 == NO_MATCH { (NO_MATCH, 0.0) } else { b };
                }
                top -= 1;
                let next = stack[top];
                // A lower bound of every `d²` in the subtree, summed as `dist2` sums (a NaN
                // source point skips it: it matches nothing anyway).
                if next.off[0] + next.off[1] + next.off[2] <= b.1 {
                    cur = next;
                    break;
                }
            }
        }
    }

    /// Correspondences of every source point under the transform of `p` (only its transform
    /// and `max_dist2` are read): `out[i] = (map index or NO_MATCH, d²)`, [`icp_nn`]'s answers.
    pub fn correspondences(&self, p: &IcpNnParams, source: &[[f32; 3]], out: &mut Vec<(u32, f32)>) {
        out.clear();
        out.resize(source.len(), (NO_MATCH, 0.0));
        search_all(self, p, source, out);
    }
}

/// [`MapTree::correspondences`]' searches, compiled also for AVX-512 and AVX2 (one choice per
/// call, not per leaf).
#[multiversion::multiversion(targets(
    "x86_64+avx512f+avx512dq+avx512vl+avx512bw+avx2+fma",
    "x86_64+avx2+fma"
))]
fn search_all(tree: &MapTree, p: &IcpNnParams, source: &[[f32; 3]], out: &mut [(u32, f32)]) {
    let mut stack = [Pending::default(); TREE_STACK];
    for (o, &s) in out.iter_mut().zip(source) {
        *o = tree.nearest_with(&mut stack, p.max_dist2, transform_point(&p.transform, s));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The small rotation and shift the search tests move their sources by.
    const NUDGE: [[f32; 4]; 3] = [
        [1.0, 0.01, 0.0, 0.003],
        [-0.01, 1.0, 0.0, -0.002],
        [0.0, 0.0, 1.0, 0.001],
    ];

    /// `n` random points in the unit cube, or in a 1 cm slab of it (`flat`).
    fn random_map(u: &mut impl FnMut() -> f32, n: usize, flat: bool) -> Vec<[f32; 3]> {
        (0..n)
            .map(|_| [u(), u(), if flat { 0.01 * u() } else { u() }])
            .collect()
    }

    /// `map` with every 7th point repeated at its end (ties broken by index).
    fn with_duplicates(mut map: Vec<[f32; 3]>) -> Vec<[f32; 3]> {
        let dup: Vec<[f32; 3]> = map.iter().step_by(7).copied().collect();
        map.extend(dup);
        map
    }

    /// Every third map point, then `extra`, then 300 random points around and beyond the map
    /// and one far away.
    fn sources(map: &[[f32; 3]], extra: &[[f32; 3]], u: &mut impl FnMut() -> f32) -> Vec<[f32; 3]> {
        let mut out: Vec<[f32; 3]> = map.iter().step_by(3).copied().collect();
        out.extend_from_slice(extra);
        out.extend((0..300).map(|_| [3.0 * u() - 1.0, 3.0 * u() - 1.0, 3.0 * u() - 1.0]));
        out.push([1e6, -1e6, 0.0]);
        out
    }

    /// Random maps of the search tests: (points, flat, max distance). Surfaces and volumes,
    /// sparse and dense, max distances from a fraction of the spacing to the whole map.
    const MAPS: [(usize, bool, f32); 6] = [
        (2000, true, 0.05),
        (2000, false, 0.05),
        (500, true, 0.001),
        (3000, true, 0.3),
        (50, false, 2.0),
        (1, false, 0.1),
    ];

    #[test]
    fn the_direct_search_answers_as_the_resumable_one() {
        // Surfaces and volumes, sparse and dense, with duplicated points (ties by index),
        // sources near, far and off the grid, max distances from a fraction of the spacing to
        // the whole map; every source point's answer equal.
        let mut rng = crate::rng::SplitMix64(5);
        let mut u = || rng.unit();
        for (n, flat, max_dist) in MAPS {
            let map = with_duplicates(random_map(&mut u, n, flat));
            let grid = MapGrid::new(&map, max_dist).unwrap();
            let p = grid.params(NUDGE, 0, max_dist);
            for s in sources(&map, &[], &mut u) {
                let s = transform_point(&p.transform, s);
                assert_eq!(
                    nearest_direct(&p, &grid.points, &grid.cell_start, s),
                    nearest(&p, &grid.points, &grid.cell_start, s),
                    "n {n} flat {flat} max {max_dist} at {s:?}"
                );
            }
        }
    }

    /// The KD-tree gives the grid's answer and the brute-force one: surfaces and volumes,
    /// duplicates (ties by index), points on split planes (a lattice), sources on and off the
    /// map, distances from below the spacing to the whole map, one point and none.
    #[test]
    fn the_tree_answers_as_the_grid_and_brute_force() {
        let mut rng = crate::rng::SplitMix64(9);
        let mut u = || rng.unit();
        let lattice: Vec<[f32; 3]> = (0..1000)
            .map(|i| {
                [
                    (i % 10) as f32 * 0.01,
                    (i / 10 % 10) as f32 * 0.01,
                    (i / 100) as f32 * 0.01,
                ]
            })
            .collect();
        let off_lattice: Vec<[f32; 3]> = lattice
            .iter()
            .step_by(11)
            .map(|p| [p[0] + 0.005, p[1], p[2]])
            .collect();
        // MAPS, no point, and the lattice (case 7).
        let cases = MAPS
            .into_iter()
            .chain([(0, false, 0.1), (1000, false, 0.015)]);
        for (case, (n, flat, max_dist)) in cases.enumerate() {
            let map = with_duplicates(if case == MAPS.len() + 1 {
                lattice.clone()
            } else {
                random_map(&mut u, n, flat)
            });
            let grid = MapGrid::new(&map, max_dist).unwrap();
            let tree = MapTree::from_grid(&grid);
            let mut sources = sources(&map, &off_lattice, &mut u);
            sources.push([f32::NAN, 0.5, 0.5]);
            for t in [NUDGE, IDENTITY] {
                let p = grid.params(t, sources.len(), max_dist);
                let (mut a, mut b) = (Vec::new(), Vec::new());
                tree.correspondences(&p, &sources, &mut a);
                icp_nn(&p, &grid, &sources, &mut b);
                assert_eq!(a, b, "case {case}");
                for (s, got) in sources.iter().zip(&a) {
                    let s = transform_point(&p.transform, *s);
                    assert_eq!(
                        *got,
                        brute_force(&map, s, p.max_dist2),
                        "case {case} at {s:?}"
                    );
                }
            }
        }
    }

    /// Issue 12: a tiny distance or a far point made the cell count overflow and the bucketing
    /// index out of bounds; both are now refused, and every grid the checks allow is searchable.
    #[test]
    fn extreme_extents_and_distances_are_refused_not_panics() {
        let far = [[0.0, 0.0, 0.0], [1e20, 0.0, 0.0], [0.0, 1.0, 0.0]];
        let e = MapGrid::new(&far, 0.1).unwrap_err();
        assert!(matches!(e, KernelError::Unrepresentable { .. }), "{e}");
        let e19 = [[0.0, 0.0, 0.0], [1e19, 0.0, 0.0]];
        assert!(MapGrid::new(&e19, 0.1).is_err());
        let huge = [[-3e38, 0.0, 0.0], [3e38, 0.0, 0.0]];
        assert!(MapGrid::new(&huge, 1e18).is_err());
        let bunny = [[0.0, 0.0, 0.0], [0.15, 0.1, 0.12]];
        let e = MapGrid::new(&bunny, 1e-21).unwrap_err();
        assert!(e.to_string().contains("1e-21"), "{e}");
        // At the limits: a grid, and the nearest neighbour found.
        let map = [[0.0, 0.0, 0.0], [16_000_000.0, 0.0, 0.0], [0.5, 0.0, 0.0]];
        let g = MapGrid::new(&map, 1.0).unwrap();
        let p = g.params(
            [
                [1.0, 0.0, 0.0, 0.0],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
            ],
            1,
            1.0,
        );
        let mut out = Vec::new();
        icp_nn(&p, &g, &[[0.4, 0.0, 0.0]], &mut out);
        assert_eq!(out[0].0, 2);
        let tiny = [[0.0, 0.0, 0.0], [1e-12, 1e-12, 1e-12]];
        let g = MapGrid::new(&tiny, 1e-18).unwrap();
        assert!(g.cell_start.len() as u64 <= MAX_CELLS + 1);
    }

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

    use crate::rng::SplitMix64 as Rng;

    /// The nearest map point within the distance (inclusive), ties to the lower index.
    fn brute_force(map: &[[f32; 3]], s: [f32; 3], max_dist2: f32) -> (u32, f32) {
        let mut best = (NO_MATCH, 0.0);
        for (j, m) in map.iter().enumerate() {
            let d = dist2(s, *m);
            if d <= max_dist2 && (best.0 == NO_MATCH || d < best.1) {
                best = (j as u32, d);
            }
        }
        best
    }

    const IDENTITY: [[f32; 4]; 3] = [
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0, 0.0],
    ];

    #[test]
    fn small_maps_and_budgets_equal_brute_force() {
        let mut rng = Rng(3);
        let mut matched = 0;
        for case in 0..150 {
            let n = rng.below(60) as usize;
            // Points on a coarse lattice make equal distances (ties) common.
            let lattice = case % 2 == 0;
            let coord = |rng: &mut Rng| {
                if lattice {
                    rng.below(6) as f32 * 0.25
                } else {
                    rng.unit() * 1.5
                }
            };
            let map: Vec<[f32; 3]> = (0..n).map(|_| [0; 3].map(|_| coord(&mut rng))).collect();
            let max = [0.1f32, 0.3, 0.5, 1.0, 2.0][case % 5];
            let grid = MapGrid::new(&map, max).unwrap();
            let src: Vec<[f32; 3]> = (0..40)
                .map(|_| [0; 3].map(|_| coord(&mut rng) * 1.4 - 0.3))
                .collect();
            let t = [
                [1.0, 0.0, 0.0, 0.125],
                [0.0, 1.0, 0.0, -0.25],
                [0.0, 0.0, 1.0, 0.0],
            ];
            let mut p = grid.params(t, src.len(), max);
            let mut want = Vec::new();
            for s in &src {
                let s = transform_point(&t, *s);
                want.push(brute_force(&map, s, max * max));
            }
            matched += want.iter().filter(|w| w.0 != NO_MATCH).count();
            for budget in [DEFAULT_BUDGET, 1, 2, 7, 0] {
                p.budget = budget;
                let mut out = vec![(7, 7.0)];
                icp_nn(&p, &grid, &src, &mut out);
                assert_eq!(out, want, "case {case} budget {budget} max {max}");
            }
        }
        assert!(matched > 1000, "{matched}");
    }

    #[test]
    fn distance_limit_is_inclusive_and_ties_take_the_lower_index() {
        // Two map points at the same distance 0.5 from the origin, and one farther.
        let map = [
            [0.5f32, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [-0.5, 0.0, 0.0],
            [0.0, 0.5, 0.0],
        ];
        for max in [0.5f32, 0.75, 2.0] {
            let grid = MapGrid::new(&map, max).unwrap();
            let p = grid.params(IDENTITY, 1, max);
            assert_eq!(
                nearest(&p, &grid.points, &grid.cell_start, [0.0; 3]),
                (0, 0.25),
                "{max}"
            );
        }
        // Exactly at the limit: matched; beyond: not.
        let grid = MapGrid::new(&map, 0.25).unwrap();
        let p = grid.params(IDENTITY, 1, 0.25);
        assert_eq!(
            nearest(&p, &grid.points, &grid.cell_start, [0.25, 0.0, 0.0]),
            (0, 0.0625)
        );
        assert_eq!(
            nearest(&p, &grid.points, &grid.cell_start, [-0.25, 0.0, 0.0]),
            (2, 0.0625)
        );
        assert_eq!(
            nearest(&p, &grid.points, &grid.cell_start, [0.0, 0.0, 0.0]),
            (NO_MATCH, 0.0)
        );
        assert_eq!(
            nearest(&p, &grid.points, &grid.cell_start, [0.0, 0.25, 0.0]),
            (3, 0.0625)
        );
        // Ties with the higher index in a nearer cell: the lower index still wins.
        let map = [[1.0f32, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, 0.0, 0.0]];
        let grid = MapGrid::new(&map, 0.6).unwrap();
        let p = grid.params(IDENTITY, 1, 0.6);
        assert_eq!(
            nearest(&p, &grid.points, &grid.cell_start, [0.75, 0.0, 0.0]),
            (0, 0.0625)
        );
        assert_eq!(
            nearest(&p, &grid.points, &grid.cell_start, [0.25, 0.0, 0.0]),
            (1, 0.0625)
        );
    }

    #[test]
    fn empty_map_and_far_sources() {
        let grid = MapGrid::new(&[], 0.1).unwrap();
        assert_eq!(grid.dims, [1, 1, 1]);
        assert_eq!(grid.cell_start, vec![0, 0]);
        let p = grid.params(IDENTITY, 2, 0.1);
        let mut out = Vec::new();
        icp_nn(&p, &grid, &[[0.0; 3], [5.0, -3.0, 1e30]], &mut out);
        assert_eq!(out, vec![(NO_MATCH, 0.0); 2]);
        let map = [[0.0f32; 3], [1.0, 1.0, 1.0]];
        let grid = MapGrid::new(&map, 0.2).unwrap();
        let p = grid.params(IDENTITY, 4, 0.2);
        let src = [
            [-1e30f32, 0.0, 0.0],
            [1e30, 1e30, 1e30],
            [-0.1, -0.1, -0.1],
            [1.05, 1.1, 1.0],
        ];
        icp_nn(&p, &grid, &src, &mut out);
        let d = dist2([-0.1, -0.1, -0.1], [0.0; 3]);
        let e = dist2([1.05, 1.1, 1.0], [1.0; 3]);
        assert_eq!(out, vec![(NO_MATCH, 0.0), (NO_MATCH, 0.0), (0, d), (1, e)]);
    }

    #[test]
    fn shells_visit_every_cell_once_in_order() {
        // A grid of 9^3 empty cells, the point in the middle: record the cell after every step.
        let p = IcpNnParams {
            transform: IDENTITY,
            origin: [0.0; 3],
            inv_cell: 1.0,
            dims: [9, 9, 9],
            num_source: 1,
            max_dist2: 100.0,
            cell: 1.0,
            max_shell: 3,
            budget: 1,
        };
        let cell_start = vec![0u32; 9 * 9 * 9 + 1];
        let s = [4.5f32, 4.5, 4.5];
        let mut st = begin(&p, &cell_start, s);
        assert_eq!(
            st,
            NnState {
                r: 0,
                dx: 0,
                dy: 0,
                dz: 0,
                j: 0,
                end: 0,
                best: NO_MATCH,
                best_d: 100.0
            }
        );
        let mut visited = vec![(0, 0, 0, 0)];
        while !resume(&p, &[], &cell_start, s, &mut st, 1) {
            visited.push((st.r, st.dx, st.dy, st.dz));
        }
        assert_eq!(st.r, SEARCH_DONE);
        let mut want = Vec::new();
        for r in 0..=3i32 {
            for dx in -r..=r {
                for dy in -r..=r {
                    for dz in -r..=r {
                        if dx.abs().max(dy.abs()).max(dz.abs()) == r {
                            want.push((r, dx, dy, dz));
                        }
                    }
                }
            }
        }
        assert_eq!(visited, want);
        // A budget of 0 does nothing; a finished search stays finished.
        let mut st = begin(&p, &cell_start, s);
        let before = st;
        assert!(!resume(&p, &[], &cell_start, s, &mut st, 0));
        assert_eq!(st, before);
        let mut done = NnState {
            r: SEARCH_DONE,
            ..before
        };
        assert!(resume(&p, &[], &cell_start, s, &mut done, 5));
        assert_eq!(done.dx, 0);
    }

    #[test]
    fn search_stops_after_the_shell_that_proves_the_answer() {
        // One map point per cell along x; the point sits in cell 0 at distance 0.3 of point 0.
        let p = IcpNnParams {
            transform: IDENTITY,
            origin: [0.0; 3],
            inv_cell: 1.0,
            dims: [9, 1, 1],
            num_source: 1,
            max_dist2: 100.0,
            cell: 1.0,
            max_shell: 8,
            budget: 1,
        };
        let points: Vec<[f32; 4]> = (0..9)
            .map(|i| [i as f32 + 0.5, 0.5, 0.5, f32::from_bits(i)])
            .collect();
        let cell_start: Vec<u32> = (0..=9).collect();
        let shells = |s: [f32; 3]| {
            let mut st = begin(&p, &cell_start, s);
            let mut last = 0;
            while !resume(&p, &points, &cell_start, s, &mut st, 1) {
                last = st.r;
            }
            (answer(&st), last)
        };
        // Best 0.3² < (1 · 0.999)² after shell 1: stops there.
        assert_eq!(
            shells([0.2, 0.5, 0.5]),
            ((0, dist2([0.2, 0.5, 0.5], [0.5; 3])), 1)
        );
        // Distance 0.5 < 0.999 too.
        assert_eq!(shells([4.0, 0.5, 0.5]).1, 1);
        // A far-away point is only proven after max_shell.
        let far = shells([4.5, 0.5, 5.0]);
        assert_eq!(far.0, (4, 4.5 * 4.5));
        assert_eq!(far.1, 5);
        // No match at all: every shell up to max_shell.
        let p2 = IcpNnParams {
            max_dist2: 1.0,
            max_shell: 2,
            ..p
        };
        let mut st = begin(&p2, &cell_start, [4.5, 0.5, 9.0]);
        let mut shells_seen = vec![];
        while !resume(&p2, &points, &cell_start, [4.5, 0.5, 9.0], &mut st, 1) {
            if shells_seen.last() != Some(&st.r) {
                shells_seen.push(st.r);
            }
        }
        assert_eq!(shells_seen, vec![1, 2]);
        assert_eq!(answer(&st), (NO_MATCH, 0.0));
    }

    #[test]
    fn shell_margin_is_a_safety_margin() {
        // A 9x3x1 grid of unit cells; the point is in cell (0, 1, 0), just left of x = 1.
        let p = IcpNnParams {
            transform: IDENTITY,
            origin: [0.0; 3],
            inv_cell: 1.0,
            dims: [9, 3, 1],
            num_source: 1,
            max_dist2: 25.0,
            cell: 1.0,
            max_shell: 6,
            budget: DEFAULT_BUDGET,
        };
        let s = [0.9999f32, 1.5, 0.5];
        // A in cell (0, 0, 0) (shell 1) at 1.00015 from s; B in cell (2, 1, 0) (shell 2) at
        // 1.0001. After shell 1 the best, A, is farther than one cell: shell 2 must be searched.
        let a = [0.9999f32, 1.5 - 1.00015, 0.5];
        let b = [2.0f32, 1.5, 0.5];
        let points = [
            [a[0], a[1], a[2], f32::from_bits(0)],
            [b[0], b[1], b[2], f32::from_bits(1)],
        ];
        let mut cell_start = vec![2u32; 28];
        cell_start[0] = 0;
        cell_start[1..=7].fill(1);
        assert_eq!(nearest(&p, &points, &cell_start, s), (1, dist2(s, b)));
        assert!(dist2(s, b) < dist2(s, a));
        // A best exactly at the reach (r · cell · SHELL_MARGIN)² does not stop the search: the
        // test is "below".
        let reach = SHELL_MARGIN;
        let s = [0.5f32, 0.0, 0.5];
        let m = [0.5f32, reach, 0.5];
        assert_eq!(dist2(s, m), reach * reach);
        let points = [[m[0], m[1], m[2], f32::from_bits(0)]];
        let mut cell_start = vec![1u32; 28];
        cell_start[0] = 0;
        let mut st = begin(&p, &cell_start, s);
        let mut last = 0;
        while !resume(&p, &points, &cell_start, s, &mut st, 1) {
            last = st.r;
        }
        assert_eq!(last, 2);
        assert_eq!(answer(&st), (0, reach * reach));
        // Just below it: stops after shell 1.
        let m = [0.5f32, 0.998, 0.5];
        let points = [[m[0], m[1], m[2], f32::from_bits(0)]];
        let mut st = begin(&p, &cell_start, s);
        let mut last = 0;
        while !resume(&p, &points, &cell_start, s, &mut st, 1) {
            last = st.r;
        }
        assert_eq!(last, 1);
    }

    #[test]
    fn grid_buckets_every_point_in_its_cell() {
        let mut rng = Rng(11);
        for case in 0..40 {
            let n = 1 + rng.below(300) as usize;
            let scale = [1.0f32, 0.01, 100.0, 3.0][case % 4];
            let map: Vec<[f32; 3]> = (0..n)
                .map(|_| {
                    [
                        rng.unit() * scale,
                        rng.unit() * scale * 0.5,
                        rng.unit() * scale * 0.1,
                    ]
                })
                .collect();
            let max = scale * [0.01f32, 0.1, 1.0, 5.0][case % 4];
            let g = MapGrid::new(&map, max).unwrap();
            assert!(
                g.cell >= max / 16.0 && g.cell <= max * 1.5f32.powi(20),
                "{}",
                g.cell
            );
            let ncells = (g.dims[0] * g.dims[1] * g.dims[2]) as usize;
            assert!(ncells as u64 <= MAX_CELLS);
            assert_eq!(g.cell_start.len(), ncells + 1);
            assert_eq!(g.cell_start[0], 0);
            assert_eq!(g.cell_start[ncells] as usize, n);
            let mut seen = vec![false; n];
            for c in 0..ncells {
                let (a, b) = (g.cell_start[c] as usize, g.cell_start[c + 1] as usize);
                assert!(a <= b);
                let mut prev = None;
                for q in &g.points[a..b] {
                    let i = q[3].to_bits() as usize;
                    assert!(prev < Some(i), "stable order within a cell");
                    prev = Some(i);
                    assert!(!seen[i]);
                    seen[i] = true;
                    assert_eq!([q[0], q[1], q[2]], map[i]);
                    // The cell of the point, computed directly.
                    let k: Vec<usize> = (0..3)
                        .map(|a| {
                            let v = ((map[i][a] - g.origin[a]) * (1.0 / g.cell)).floor();
                            (v.max(0.0) as usize).min(g.dims[a] as usize - 1)
                        })
                        .collect();
                    let dims = g.dims.map(|d| d as usize);
                    assert_eq!((k[0] * dims[1] + k[1]) * dims[2] + k[2], c);
                }
            }
            assert!(seen.iter().all(|&s| s));
            // The origin is the lowest corner.
            for a in 0..3 {
                let lo = map.iter().map(|p| p[a]).fold(f32::MAX, f32::min);
                assert_eq!(g.origin[a], lo);
            }
        }
    }

    #[test]
    fn grid_cell_size() {
        // 8 corners of a unit cube, max 1: volume 1, spacing 0.5, cell 0.25, 5 cells per axis.
        let cube: Vec<[f32; 3]> = (0..8)
            .map(|i| [(i & 1) as f32, (i >> 1 & 1) as f32, (i >> 2 & 1) as f32])
            .collect();
        let g = MapGrid::new(&cube, 1.0).unwrap();
        assert_eq!((g.cell, g.dims), (0.25, [5, 5, 5]));
        assert_eq!(g.origin, [0.0; 3]);
        // The cell of each corner.
        let corner_cells: Vec<u32> = (0..125)
            .filter(|&c| g.cell_start[c + 1] > g.cell_start[c])
            .map(|c| c as u32)
            .collect();
        assert_eq!(corner_cells, vec![0, 4, 20, 24, 100, 104, 120, 124]);
        // Sparse: clamped to max_dist.
        let g = MapGrid::new(&cube, 0.1).unwrap();
        assert_eq!((g.cell, g.dims), (0.1, [11, 11, 11]));
        // Dense: clamped to max_dist / 16.
        let g = MapGrid::new(&cube, 64.0).unwrap();
        assert_eq!((g.cell, g.dims), (4.0, [1, 1, 1]));
        // A flat extent counts as max_dist / 4: 2 points 1 apart along x, max 1: volume
        // 1 · 0.25 · 0.25 over 2 points, spacing 0.3150, cell 0.1575.
        let g = MapGrid::new(&[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], 1.0).unwrap();
        let want = (0.5 * (1.0f64 * 0.25 * 0.25 / 2.0).cbrt()) as f32;
        assert!((g.cell - want).abs() < 1e-6, "{} {want}", g.cell);
        assert_eq!(g.dims, [(1.0 / g.cell).floor() as u32 + 1, 1, 1]);
        // One point: a single cell.
        let g = MapGrid::new(&[[3.0, 4.0, 5.0]], 0.5).unwrap();
        assert_eq!(
            (g.dims, g.origin, g.cell_start.clone()),
            ([1, 1, 1], [3.0, 4.0, 5.0], vec![0, 1])
        );
        // A huge extent with a small distance: the cell grows by 1.5 until the cells fit
        // max(4 per point, 4096) (at most 2^22).
        let g = MapGrid::new(&[[0.0; 3], [1000.0, 1000.0, 1000.0]], 0.01).unwrap();
        let cells = u64::from(g.dims[0]) * u64::from(g.dims[1]) * u64::from(g.dims[2]);
        assert!(cells <= MIN_CELLS, "{cells}");
        let smaller = g.cell / 1.5;
        let d = ((1000.0 / smaller).floor() as u64) + 1;
        assert!(d * d * d > MIN_CELLS, "grown once too often: {}", g.cell);
        assert_eq!(g.cell_start[cells as usize], 2);
        assert_eq!(g.cell_start[cells as usize - 1], 1);
        assert_eq!(g.cell_start[1], 1);
        // 3000 points on the diagonal: 4 cells per point.
        let diagonal: Vec<[f32; 3]> = (0..3000).map(|i| [i as f32 / 3.0; 3]).collect();
        let g = MapGrid::new(&diagonal, 0.01).unwrap();
        let cells = u64::from(g.dims[0]) * u64::from(g.dims[1]) * u64::from(g.dims[2]);
        assert!(cells <= CELLS_PER_POINT * 3000, "{cells}");
        let d = ((999.6667f64 / f64::from(g.cell / 1.5)).floor() as u64) + 1;
        assert!(
            d * d * d > CELLS_PER_POINT * 3000,
            "grown once too often: {}",
            g.cell
        );
        assert_eq!(g.cell_start.len() as u64, cells + 1);
    }

    #[test]
    fn grid_refuses_bad_input() {
        for max in [0.0, -1.0, f32::NAN, f32::INFINITY, 1e-21, 1e19] {
            assert_eq!(
                MapGrid::new(&[[0.0; 3]], max),
                Err(KernelError::InvalidValue {
                    name: "max correspondence distance",
                    value: format!("{max:?}"),
                    range: "1e-18..=1e18"
                })
            );
        }
        assert!(MapGrid::new(&[[0.0; 3]], 1e-18).is_ok());
        assert!(MapGrid::new(&[[0.0; 3]], 1e18).is_ok());
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
            for c in 0..3 {
                let mut p = [[1.0f32; 3]; 2];
                p[1][c] = bad;
                assert_eq!(
                    MapGrid::new(&p, 0.1),
                    Err(KernelError::OutOfRange {
                        name: "map points",
                        value: 2,
                        range: "finite coordinates"
                    })
                );
            }
        }
        assert_eq!(check_points("x", MAX_POINTS), Ok(()));
        assert_eq!(check_points("x", 0), Ok(()));
        assert_eq!(
            check_points("source points", MAX_POINTS + 1),
            Err(KernelError::OutOfRange {
                name: "source points",
                value: MAX_POINTS as i64 + 1,
                range: "0..=4194304"
            })
        );
    }

    #[test]
    fn params_and_helpers() {
        let g = MapGrid {
            origin: [1.0, 2.0, 3.0],
            cell: 0.25,
            dims: [4, 5, 6],
            points: vec![],
            cell_start: vec![0; 121],
        };
        let t = [[2.0; 4], [3.0; 4], [4.0; 4]];
        let p = g.params(t, 17, 0.6);
        assert_eq!(
            p,
            IcpNnParams {
                transform: t,
                origin: [1.0, 2.0, 3.0],
                inv_cell: 4.0,
                dims: [4, 5, 6],
                num_source: 17,
                max_dist2: 0.6 * 0.6,
                cell: 0.25,
                max_shell: 3,
                budget: DEFAULT_BUDGET
            }
        );
        assert_eq!(g.params(t, 0, 0.5).max_shell, 3);
        assert_eq!(g.params(t, 0, 0.49).max_shell, 2);
        // transform_point: rows of R · p + t.
        let t = [
            [1.0, 2.0, 3.0, 4.0],
            [-1.0, 0.5, 0.0, 0.25],
            [0.0, 0.0, -2.0, -8.0],
        ];
        assert_eq!(
            transform_point(&t, [1.0, 10.0, 100.0]),
            [325.0, 4.25, -208.0]
        );
        assert_eq!(dist2([1.0, 2.0, 3.0], [0.0, 4.0, -1.0]), 1.0 + 4.0 + 16.0);
        // cell_coord: floor, clamped to [-2, 1e6].
        assert_eq!(cell_coord(1.74, 1.0, 4.0), 2);
        assert_eq!(cell_coord(0.99, 1.0, 4.0), -1);
        assert_eq!(cell_coord(-1e30, 0.0, 1.0), -2);
        assert_eq!(cell_coord(1e30, 0.0, 1.0), 1_000_000);
        assert_eq!(cell_coord(f32::NAN, 0.0, 1.0), 0);
        // home_cell and cell_range.
        let p = g.params(IDENTITY, 0, 0.5);
        assert_eq!(home_cell(&p, [1.3, 2.0, 4.6]), [1, 0, 6]);
        let cs: Vec<u32> = (0..=120).map(|i| i * 2).collect();
        assert_eq!(cell_range(&p, &cs, [1, 2, 3], [0; 3]), (2 * 45, 2 * 46));
        assert_eq!(cell_range(&p, &cs, [3, 4, 5], [0; 3]), (238, 240));
        assert_eq!(cell_range(&p, &cs, [1, 2, 3], [-1, -2, -3]), (0, 2));
        for (c, d) in [
            ([0, 0, 0], [-1, 0, 0]),
            ([0, 0, 0], [0, -1, 0]),
            ([0, 0, 0], [0, 0, -1]),
            ([3, 0, 0], [1, 0, 0]),
            ([0, 4, 0], [0, 1, 0]),
            ([0, 0, 5], [0, 0, 1]),
        ] {
            assert_eq!(cell_range(&p, &cs, c, d), (0, 0), "{c:?} {d:?}");
        }
        let st = NnState {
            r: SEARCH_DONE,
            dx: 0,
            dy: 0,
            dz: 0,
            j: 0,
            end: 0,
            best: 5,
            best_d: 0.5,
        };
        assert_eq!(answer(&st), (5, 0.5));
        assert_eq!(
            answer(&NnState {
                best: NO_MATCH,
                ..st
            }),
            (NO_MATCH, 0.0)
        );
    }
}
