// ICP correspondence search through a uniform grid over the map. Twin of
// fallback/src/icp_nn.rs: same transform, same 27-cell loop order, same tie-break (lower map
// index). Floats decide here; see the Rust docs for why differences are near-ties only.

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
    _pad: u32,
}

const SHELL_MARGIN: f32 = 0.999;

const NO_MATCH: u32 = 0xffffffffu;

@group(0) @binding(0) var<uniform> params: IcpNnParams;
// x, y, z per source point, tightly packed.
@group(0) @binding(1) var<storage, read> source: array<f32>;
// Map points sorted by cell: x, y, z, original index (as bits).
@group(0) @binding(2) var<storage, read> map_points: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> cell_start: array<u32>;
// Per source point: map index (or NO_MATCH), squared distance bits.
@group(0) @binding(4) var<storage, read_write> matches: array<vec2<u32>>;

fn linear_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * 64u;
}

fn cell_coord(v: f32, origin: f32) -> i32 {
    let c = floor((v - origin) * params.inv_cell);
    return i32(clamp(c, -2.0, 1.0e6));
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if (i >= params.num_source) {
        return;
    }
    let p = vec3<f32>(source[3u * i], source[3u * i + 1u], source[3u * i + 2u]);
    let s = vec3<f32>(
        params.row0.x * p.x + params.row0.y * p.y + params.row0.z * p.z + params.row0.w,
        params.row1.x * p.x + params.row1.y * p.y + params.row1.z * p.z + params.row1.w,
        params.row2.x * p.x + params.row2.y * p.y + params.row2.z * p.z + params.row2.w,
    );
    let c = vec3<i32>(cell_coord(s.x, params.origin_x), cell_coord(s.y, params.origin_y), cell_coord(s.z, params.origin_z));
    var best = NO_MATCH;
    var best_d = params.max_dist2;
    for (var r = 0; r <= i32(params.max_shell); r++) {
        for (var dx = -r; dx <= r; dx++) {
            for (var dy = -r; dy <= r; dy++) {
                // Only the shell (cells at Chebyshev distance exactly r): inside its x and y
                // faces every dz, elsewhere only dz = ±r.
                var step = 2 * r;
                if (abs(dx) == r || abs(dy) == r || r == 0) {
                    step = 1;
                }
                for (var dz = -r; dz <= r; dz += step) {
                    let q = c + vec3<i32>(dx, dy, dz);
                    if (q.x < 0 || q.y < 0 || q.z < 0 || u32(q.x) >= params.dim_x || u32(q.y) >= params.dim_y || u32(q.z) >= params.dim_z) {
                        continue;
                    }
                    let cell = (u32(q.x) * params.dim_y + u32(q.y)) * params.dim_z + u32(q.z);
                    for (var j = cell_start[cell]; j < cell_start[cell + 1u]; j++) {
                        let m = map_points[j];
                        let d = s - m.xyz;
                        let d2 = d.x * d.x + d.y * d.y + d.z * d.z;
                        let idx = bitcast<u32>(m.w);
                        if (d2 < best_d || (d2 == best_d && idx < best)) {
                            best_d = d2;
                            best = idx;
                        }
                    }
                }
            }
        }
        let reach = f32(r) * params.cell * SHELL_MARGIN;
        if (best != NO_MATCH && best_d < reach * reach) {
            break;
        }
    }
    if (best == NO_MATCH) {
        matches[i] = vec2<u32>(NO_MATCH, 0u);
    } else {
        matches[i] = vec2<u32>(best, bitcast<u32>(best_d));
    }
}
