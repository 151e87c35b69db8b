// ICP correspondence search through a uniform grid over the map. Twin of
// fallback/src/icp_nn.rs: same transform, same shell and cell order, same tie-break (lower map
// index). Floats decide here; see the Rust docs for why differences are near-ties only.
// The search of a point is resumable: `resume` does at most params.budget steps per dispatch and
// the host dispatches it again while any search is pending, so that no invocation loops long
// (lavapipe caps an invocation at 65535 loop iterations and then leaves every loop silently).

// Kept in sync with aerograsp_fallback::icp_nn::IcpNnParams.
struct IcpNnParams {
    row0: vec4<f32>,
    row1: vec4<f32>,
    row2: vec4<f32>,
    origin_x: f32,
    origin_y: f32,
    origin_z: f32,
    inv_cell: f32,
    dim_x: u32,
    dim_y: u32,
    dim_z: u32,
    num_source: u32,
    max_dist2: f32,
    cell: f32,
    max_shell: u32,
    budget: u32,
}

const SHELL_MARGIN: f32 = 0.999;

const NO_MATCH: u32 = 0xffffffffu;
const SEARCH_DONE: i32 = -1;

// Kept in sync with aerograsp_fallback::icp_nn::NnState.
struct NnState {
    r: i32,
    dx: i32,
    dy: i32,
    dz: i32,
    j: u32,
    end: u32,
    best: u32,
    best_d: f32,
}

@group(0) @binding(0) var<uniform> params: IcpNnParams;
// x, y, z per source point, tightly packed.
@group(0) @binding(1) var<storage, read> source: array<f32>;
// Map points sorted by cell: x, y, z, original index (as bits).
@group(0) @binding(2) var<storage, read> map_points: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> cell_start: array<u32>;
// Per source point: map index (or NO_MATCH), squared distance bits.
@group(0) @binding(4) var<storage, read_write> matches: array<vec2<u32>>;
// Per source point: where its search stands.
@group(0) @binding(5) var<storage, read_write> states: array<NnState>;
// Searches left unfinished by this dispatch.
@group(0) @binding(6) var<storage, read_write> pending: atomic<u32>;

fn linear_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * 64u;
}

fn cell_coord(v: f32, origin: f32) -> i32 {
    let c = floor((v - origin) * params.inv_cell);
    return i32(clamp(c, -2.0, 1.0e6));
}

// Source point i under the current transform.
fn transformed(i: u32) -> vec3<f32> {
    let p = vec3<f32>(source[3u * i], source[3u * i + 1u], source[3u * i + 2u]);
    return vec3<f32>(
        params.row0.x * p.x + params.row0.y * p.y + params.row0.z * p.z + params.row0.w,
        params.row1.x * p.x + params.row1.y * p.y + params.row1.z * p.z + params.row1.w,
        params.row2.x * p.x + params.row2.y * p.y + params.row2.z * p.z + params.row2.w,
    );
}

fn home_cell(s: vec3<f32>) -> vec3<i32> {
    return vec3<i32>(cell_coord(s.x, params.origin_x), cell_coord(s.y, params.origin_y), cell_coord(s.z, params.origin_z));
}

// Points start..end of cell c + d, empty outside the grid.
fn cell_range(c: vec3<i32>, d: vec3<i32>) -> vec2<u32> {
    let q = c + d;
    if (q.x < 0 || q.y < 0 || q.z < 0 || u32(q.x) >= params.dim_x || u32(q.y) >= params.dim_y || u32(q.z) >= params.dim_z) {
        return vec2<u32>(0u, 0u);
    }
    let cell = (u32(q.x) * params.dim_y + u32(q.y)) * params.dim_z + u32(q.z);
    return vec2<u32>(cell_start[cell], cell_start[cell + 1u]);
}

// The state before the first step: shell 0, the point's own cell.
@compute @workgroup_size(64)
fn begin(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if (i >= params.num_source) {
        return;
    }
    let range = cell_range(home_cell(transformed(i)), vec3<i32>(0));
    states[i] = NnState(0, 0, 0, 0, range.x, range.y, NO_MATCH, params.max_dist2);
}

// Up to params.budget steps of each unfinished search: one map point or one cell move each.
@compute @workgroup_size(64)
fn resume(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if (i >= params.num_source) {
        return;
    }
    var st = states[i];
    if (st.r == SEARCH_DONE) {
        return;
    }
    let s = transformed(i);
    let c = home_cell(s);
    var left = params.budget;
    while (st.r != SEARCH_DONE && left > 0u) {
        left -= 1u;
        if (st.j < st.end) {
            let m = map_points[st.j];
            let d = s - m.xyz;
            let d2 = d.x * d.x + d.y * d.y + d.z * d.z;
            let idx = bitcast<u32>(m.w);
            if (d2 < st.best_d || (d2 == st.best_d && idx < st.best)) {
                st.best_d = d2;
                st.best = idx;
            }
            st.j += 1u;
            continue;
        }
        // The next cell of shell r: inside its x and y faces every dz, elsewhere only dz = ±r.
        let r = st.r;
        var step = 2 * r;
        if (abs(st.dx) == r || abs(st.dy) == r || r == 0) {
            step = 1;
        }
        st.dz += step;
        if (st.dz > r) {
            st.dz = -r;
            st.dy += 1;
            if (st.dy > r) {
                st.dy = -r;
                st.dx += 1;
            }
        }
        if (st.dx > r) {
            // Shell r is complete.
            let reach = f32(r) * params.cell * SHELL_MARGIN;
            if ((st.best != NO_MATCH && st.best_d < reach * reach) || r >= i32(params.max_shell)) {
                st.r = SEARCH_DONE;
                break;
            }
            st.r = r + 1;
            st.dx = -st.r;
            st.dy = -st.r;
            st.dz = -st.r;
        }
        let range = cell_range(c, vec3<i32>(st.dx, st.dy, st.dz));
        st.j = range.x;
        st.end = range.y;
    }
    states[i] = st;
    if (st.r != SEARCH_DONE) {
        atomicAdd(&pending, 1u);
    } else if (st.best == NO_MATCH) {
        matches[i] = vec2<u32>(NO_MATCH, 0u);
    } else {
        matches[i] = vec2<u32>(st.best, bitcast<u32>(st.best_d));
    }
}
