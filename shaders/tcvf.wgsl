// Temporal Convolution Voxel Filtering: occupancy AND over the last k voxelised clouds.
// Twin of fallback/src/tcvf.rs: entry points `clear`, `mark`, `test_all`, integer work only.

// Kept in sync with aerograsp_fallback::tcvf::TcvfParams.
struct TcvfParams {
    origin_x: i32,
    origin_y: i32,
    origin_z: i32,
    num_clouds: u32,
    dim_x: u32,
    dim_y: u32,
    dim_z: u32,
    words_per_cloud: u32,
    num_voxels: u32,
    smallest_offset: u32,
    smallest_len: u32,
    _pad: u32,
}

struct Passing {
    count: atomic<u32>,
    index: array<u32>,
}

@group(0) @binding(0) var<uniform> params: TcvfParams;
// kx, ky, kz, cloud index per voxel, all clouds concatenated.
@group(0) @binding(1) var<storage, read> voxels: array<vec4<i32>>;
// One bitset of words_per_cloud words per cloud.
@group(0) @binding(2) var<storage, read_write> bits: array<atomic<u32>>;
@group(0) @binding(3) var<storage, read_write> passing: Passing;

fn linear_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * 64u;
}

// Grid bit of a key, or 0xffffffff outside the grid.
fn bit_of(k: vec3<i32>) -> u32 {
    let d = k - vec3<i32>(params.origin_x, params.origin_y, params.origin_z);
    if (any(d < vec3<i32>(0)) || u32(d.x) >= params.dim_x || u32(d.y) >= params.dim_y || u32(d.z) >= params.dim_z) {
        return 0xffffffffu;
    }
    return (u32(d.x) * params.dim_y + u32(d.y)) * params.dim_z + u32(d.z);
}

@compute @workgroup_size(64)
fn clear(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if (i >= params.words_per_cloud * params.num_clouds) {
        return;
    }
    atomicStore(&bits[i], 0u);
    if (i == 0u) {
        atomicStore(&passing.count, 0u);
    }
}

@compute @workgroup_size(64)
fn mark(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if (i >= params.num_voxels) {
        return;
    }
    let v = voxels[i];
    let b = bit_of(v.xyz);
    if (b == 0xffffffffu) {
        return;
    }
    let word = u32(v.w) * params.words_per_cloud + (b >> 5u);
    atomicOr(&bits[word], 1u << (b & 31u));
}

@compute @workgroup_size(64)
fn test_all(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if (i >= params.smallest_len) {
        return;
    }
    let v = voxels[params.smallest_offset + i];
    let b = bit_of(v.xyz);
    if (b == 0xffffffffu) {
        return;
    }
    var all = true;
    for (var j = 0u; j < params.num_clouds; j++) {
        let word = j * params.words_per_cloud + (b >> 5u);
        if ((atomicLoad(&bits[word]) & (1u << (b & 31u))) == 0u) {
            all = false;
        }
    }
    if (all) {
        let slot = atomicAdd(&passing.count, 1u);
        passing.index[slot] = i;
    }
}
