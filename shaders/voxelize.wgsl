// Voxelisation: points to occupied voxels with exact integer sums. Twin of
// fallback/src/voxelize.rs: the entry points are its passes, in order (clear, quantize, insert,
// compact). The only float operation is one correctly rounded multiply per coordinate, which no
// GPU may contract (there is no addition to fuse with).

// Kept in sync with aerograsp_fallback::voxelize::VoxelParams.
struct VoxelParams {
    num_points: u32,
    inv_quantum: f32,
    table_mask: u32,
    _pad: u32,
}

// Kept in sync with aerograsp_fallback::voxelize::VoxelState.
struct VoxelState {
    min_x: atomic<i32>,
    min_y: atomic<i32>,
    min_z: atomic<i32>,
    error: atomic<u32>,
    max_x: atomic<i32>,
    max_y: atomic<i32>,
    max_z: atomic<i32>,
    voxels: atomic<u32>,
}

// Kept in sync with aerograsp_fallback::voxelize::VoxelSlot.
struct VoxelSlot {
    key: atomic<u32>,
    count: atomic<u32>,
    sum_x: atomic<u32>,
    sum_y: atomic<u32>,
    sum_z: atomic<u32>,
}

struct VoxelRecord {
    key: u32,
    count: u32,
    sum_x: u32,
    sum_y: u32,
    sum_z: u32,
}

const OFFSET_BITS: u32 = 10u;
const KEY_BITS_X: u32 = 11u;
const KEY_BITS_Y: u32 = 11u;
const KEY_BITS_Z: u32 = 10u;
// Voxels per axis a cloud may span (KEY_LIMITS of the CPU twin): z stops one short of its
// 10 bits, so that no packed key is EMPTY.
const KEY_LIMIT_X: i32 = 2048;
const KEY_LIMIT_Y: i32 = 2048;
const KEY_LIMIT_Z: i32 = 1023;
const EMPTY: u32 = 0xffffffffu;
const Q_LIMIT: f32 = 1073741824.0;
const ERROR_RANGE: u32 = 1u;
const ERROR_EXTENT: u32 = 2u;
const ERROR_PROBES: u32 = 4u;
const MAX_PROBES: u32 = 4096u;

@group(0) @binding(0) var<uniform> params: VoxelParams;
// x, y, z per point, tightly packed.
@group(0) @binding(1) var<storage, read> points: array<f32>;
// Quantised points: qx, qy, qz, 0.
@group(0) @binding(2) var<storage, read_write> qpoints: array<vec4<i32>>;
@group(0) @binding(3) var<storage, read_write> state: VoxelState;
// The hash table in two halves, slots 0..capacity/2 and capacity/2..capacity, so that a table
// of 2^23 slots (160 MiB) fits the 128 MiB storage binding every adapter offers.
@group(0) @binding(4) var<storage, read_write> table_lo: array<VoxelSlot>;
@group(0) @binding(6) var<storage, read_write> table_hi: array<VoxelSlot>;
@group(0) @binding(5) var<storage, read_write> records: array<VoxelRecord>;

fn half_slots() -> u32 {
    return (params.table_mask + 1u) / 2u;
}

fn clear_slot(i: u32) {
    let h = half_slots();
    if (i < h) {
        atomicStore(&table_lo[i].key, EMPTY);
        atomicStore(&table_lo[i].count, 0u);
        atomicStore(&table_lo[i].sum_x, 0u);
        atomicStore(&table_lo[i].sum_y, 0u);
        atomicStore(&table_lo[i].sum_z, 0u);
    } else {
        atomicStore(&table_hi[i - h].key, EMPTY);
        atomicStore(&table_hi[i - h].count, 0u);
        atomicStore(&table_hi[i - h].sum_x, 0u);
        atomicStore(&table_hi[i - h].sum_y, 0u);
        atomicStore(&table_hi[i - h].sum_z, 0u);
    }
}

// Tries to claim slot i for `key`: (key found there before, 1 if this call stored it).
fn claim(i: u32, key: u32) -> vec2<u32> {
    let h = half_slots();
    if (i < h) {
        let r = atomicCompareExchangeWeak(&table_lo[i].key, EMPTY, key);
        return vec2<u32>(r.old_value, select(0u, 1u, r.exchanged));
    }
    let r = atomicCompareExchangeWeak(&table_hi[i - h].key, EMPTY, key);
    return vec2<u32>(r.old_value, select(0u, 1u, r.exchanged));
}

fn add_point(i: u32, off: vec3<u32>) {
    let h = half_slots();
    if (i < h) {
        atomicAdd(&table_lo[i].count, 1u);
        atomicAdd(&table_lo[i].sum_x, off.x);
        atomicAdd(&table_lo[i].sum_y, off.y);
        atomicAdd(&table_lo[i].sum_z, off.z);
    } else {
        atomicAdd(&table_hi[i - h].count, 1u);
        atomicAdd(&table_hi[i - h].sum_x, off.x);
        atomicAdd(&table_hi[i - h].sum_y, off.y);
        atomicAdd(&table_hi[i - h].sum_z, off.z);
    }
}

fn load_slot(i: u32) -> VoxelRecord {
    let h = half_slots();
    if (i < h) {
        return VoxelRecord(atomicLoad(&table_lo[i].key), atomicLoad(&table_lo[i].count),
            atomicLoad(&table_lo[i].sum_x), atomicLoad(&table_lo[i].sum_y), atomicLoad(&table_lo[i].sum_z));
    }
    return VoxelRecord(atomicLoad(&table_hi[i - h].key), atomicLoad(&table_hi[i - h].count),
        atomicLoad(&table_hi[i - h].sum_x), atomicLoad(&table_hi[i - h].sum_y), atomicLoad(&table_hi[i - h].sum_z));
}

// Dispatches wider than 65535 workgroups use a second dimension.
fn linear_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * 64u;
}

// A full-avalanche 32-bit mix, so that grid-structured keys spread like random ones.
fn hash(key: u32, mask: u32) -> u32 {
    var x = key;
    x ^= x >> 16u;
    x *= 0x7feb352du;
    x ^= x >> 15u;
    x *= 0x846ca68bu;
    x ^= x >> 16u;
    return x & mask;
}

// floor(v · inv_quantum), with `ok` false out of range (NaN included).
fn quantize_coord(v: f32, ok: ptr<function, bool>) -> i32 {
    let s = v * params.inv_quantum;
    if (abs(s) < Q_LIMIT) {
        return i32(floor(s));
    }
    *ok = false;
    return 0;
}

@compute @workgroup_size(64)
fn clear(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if (i > params.table_mask) {
        return;
    }
    clear_slot(i);
}

@compute @workgroup_size(64)
fn quantize(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if (i >= params.num_points) {
        return;
    }
    var ok = true;
    let qx = quantize_coord(points[3u * i], &ok);
    let qy = quantize_coord(points[3u * i + 1u], &ok);
    let qz = quantize_coord(points[3u * i + 2u], &ok);
    if (!ok) {
        atomicOr(&state.error, ERROR_RANGE);
    }
    atomicMin(&state.min_x, qx >> OFFSET_BITS);
    atomicMin(&state.min_y, qy >> OFFSET_BITS);
    atomicMin(&state.min_z, qz >> OFFSET_BITS);
    atomicMax(&state.max_x, qx >> OFFSET_BITS);
    atomicMax(&state.max_y, qy >> OFFSET_BITS);
    atomicMax(&state.max_z, qz >> OFFSET_BITS);
    qpoints[i] = vec4<i32>(qx, qy, qz, 0);
}

@compute @workgroup_size(64)
fn insert(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if (i >= params.num_points) {
        return;
    }
    let q = qpoints[i];
    let rx = (q.x >> OFFSET_BITS) - atomicLoad(&state.min_x);
    let ry = (q.y >> OFFSET_BITS) - atomicLoad(&state.min_y);
    let rz = (q.z >> OFFSET_BITS) - atomicLoad(&state.min_z);
    if (rx < 0 || ry < 0 || rz < 0 || rx >= KEY_LIMIT_X || ry >= KEY_LIMIT_Y || rz >= KEY_LIMIT_Z) {
        atomicOr(&state.error, ERROR_EXTENT);
        return;
    }
    let key = (u32(rx) << (KEY_BITS_Y + KEY_BITS_Z)) | (u32(ry) << KEY_BITS_Z) | u32(rz);
    var slot = hash(key, params.table_mask);
    // At most n keys in 2n slots: probing ends; past MAX_PROBES the cloud is refused rather than
    // letting one invocation loop long.
    var probes = 0u;
    loop {
        let r = claim(slot, key);
        if (r.y == 1u || r.x == key) {
            break;
        }
        if (r.x != EMPTY) {
            probes += 1u;
            if (probes >= MAX_PROBES) {
                atomicOr(&state.error, ERROR_PROBES);
                return;
            }
            slot = (slot + 1u) & params.table_mask;
        }
        // A spurious failure (old value EMPTY, not exchanged) retries the same slot.
    }
    let offset_mask = (1 << OFFSET_BITS) - 1;
    add_point(slot, vec3<u32>(u32(q.x & offset_mask), u32(q.y & offset_mask), u32(q.z & offset_mask)));
}

@compute @workgroup_size(64)
fn compact(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if (i > params.table_mask) {
        return;
    }
    let rec = load_slot(i);
    if (rec.key == EMPTY) {
        return;
    }
    let k = atomicAdd(&state.voxels, 1u);
    records[k] = rec;
}
