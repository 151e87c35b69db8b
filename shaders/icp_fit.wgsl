// The sums of one ICP iteration's fit from the correspondences of icp_nn.wgsl: the median
// select of the matched squared distances (`reset`, then four rounds of `histogram` + `pick`),
// the frame of the sums from the kept pairs (`bounds`: their box and largest residual as
// integer minima and maxima; `frame`: the box centre and two powers of two), each kept pair's
// terms rounded to integers and added as 64-bit integers per workgroup (`sums`), and the
// workgroups' partial sums added up (`total`). Twin of fallback/src/icp_fit.rs; integer sums
// do not depend on the order of their additions, so the bits are the CPU's.

// Kept in sync with aerograsp_fallback::icp_fit::IcpFitParams.
struct IcpFitParams {
    row0: vec4<f32>,
    row1: vec4<f32>,
    row2: vec4<f32>,
    factor2: f32,
    use_median: u32,
    num_source: u32,
    pad: u32,
}

// Kept in sync with aerograsp_fallback::icp_fit::FitState.
struct FitState {
    round: u32,
    prefix: u32,
    rank: u32,
    found: u32,
    keep: u32,
    centre_x: f32,
    centre_y: f32,
    centre_z: f32,
    scale_a: f32,
    scale_r: f32,
    pad0: u32,
    pad1: u32,
}

const NO_MATCH: u32 = 0xffffffffu;
const NUM_SUMS: u32 = 27u;
const QUANTUM: f32 = 4294967296.0;
const BOUND_WORDS: u32 = 8u;
const GROUP: u32 = 64u;
const BINS: u32 = 256u;
const ROUNDS: u32 = 4u;
const MIN_NORMAL: f32 = 1.17549435e-38;

// Indices of the sums (aerograsp_fallback::icp_fit::sum).
const KEPT: u32 = 0u;
const R: u32 = 1u;
const OFF: u32 = 4u;
const R_OFF: u32 = 5u;
const A: u32 = 8u;
const AA: u32 = 11u;
const AR: u32 = 17u;
const FOUND: u32 = 26u;

@group(0) @binding(0) var<uniform> params: IcpFitParams;
// x, y, z per source point, tightly packed (icp_nn's buffer).
@group(0) @binding(1) var<storage, read> source: array<f32>;
// Per source point: map index (or NO_MATCH), squared distance bits (icp_nn's output).
@group(0) @binding(2) var<storage, read> matches: array<vec2<u32>>;
// x, y, z per map point in the map's own order, tightly packed.
@group(0) @binding(3) var<storage, read> map_xyz: array<f32>;
// Per map point: 1 on the plane, 0 off it.
@group(0) @binding(4) var<storage, read> on_plane: array<u32>;
@group(0) @binding(5) var<storage, read_write> hist: array<atomic<u32>, 256>;
@group(0) @binding(6) var<storage, read_write> state: FitState;
// Per workgroup of `sums`: NUM_SUMS sums as (lo, hi) words.
@group(0) @binding(7) var<storage, read_write> partials: array<vec2<u32>>;
// The NUM_SUMS sums as (lo, hi) words.
@group(0) @binding(8) var<storage, read_write> result: array<vec2<u32>, 27>;
// The kept source points' box as order keys (low x, y, z, high x, y, z) and the bits of the
// largest kept residual component.
@group(0) @binding(9) var<storage, read_write> bounds: array<atomic<u32>, 8>;

var<workgroup> acc: array<array<vec2<u32>, 27>, 64>;

fn linear_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * GROUP;
}

// 64-bit two's complement addition on (lo, hi) words.
fn add64(a: vec2<u32>, b: vec2<u32>) -> vec2<u32> {
    let lo = a.x + b.x;
    return vec2<u32>(lo, a.y + b.y + select(0u, 1u, lo < a.x));
}

// An i32 as (lo, hi) words.
fn wide(v: i32) -> vec2<u32> {
    return vec2<u32>(bitcast<u32>(v), select(0u, 0xffffffffu, v < 0));
}

// x, or zero below the smallest normal (what a GPU that flushes would see).
fn flushed(x: f32) -> f32 {
    return select(x, 0.0, abs(x) < MIN_NORMAL);
}

// x rounded to a multiple of 1 / QUANTUM, as that multiple; below the smallest normal, zero.
fn quantize(x: f32) -> i32 {
    return i32(round(flushed(x) * QUANTUM));
}

// A key of x's bits that orders as the numbers.
fn order_key(x: f32) -> u32 {
    let b = bitcast<u32>(x);
    return select(b | 0x80000000u, ~b, (b & 0x80000000u) != 0u);
}

// The number whose order key is k.
fn from_order_key(k: u32) -> f32 {
    return bitcast<f32>(select(~k, k & 0x7fffffffu, (k & 0x80000000u) != 0u));
}

// The largest power of two 2^k with x * 2^k < 1/4, from x's exponent (x >= 0); 1 for zero
// and values below the smallest normal.
fn quarter_scale(x: f32) -> f32 {
    let e = (bitcast<u32>(x) >> 23u) & 0xffu;
    if (e == 0u) {
        return 1.0;
    }
    let biased = u32(clamp(251 - i32(e), 1, 254));
    return bitcast<f32>(biased << 23u);
}

// Source point i under the current transform: icp_nn.wgsl's arithmetic.
fn transformed(i: u32) -> vec3<f32> {
    let p = vec3<f32>(source[3u * i], source[3u * i + 1u], source[3u * i + 2u]);
    return vec3<f32>(
        params.row0.x * p.x + params.row0.y * p.y + params.row0.z * p.z + params.row0.w,
        params.row1.x * p.x + params.row1.y * p.y + params.row1.z * p.z + params.row1.w,
        params.row2.x * p.x + params.row2.y * p.y + params.row2.z * p.z + params.row2.w,
    );
}

// The state before the first round: keep every match unless the rounds decide otherwise;
// the bounds empty.
@compute @workgroup_size(1)
fn reset() {
    state = FitState(0u, 0u, 0u, 0u, 0x7f800000u, 0.0, 0.0, 0.0, 1.0, 1.0, 0u, 0u);
    for (var k = 0u; k < 3u; k += 1u) {
        atomicStore(&bounds[k], 0xffffffffu);
        atomicStore(&bounds[3u + k], 0u);
    }
    atomicStore(&bounds[6u], 0u);
    atomicStore(&bounds[7u], 0u);
}

// One round of the median select: the histogram of byte 3 - round of the matched distances'
// bits among those whose higher bytes equal the prefix.
@compute @workgroup_size(64)
fn histogram(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if (i >= params.num_source) {
        return;
    }
    let round = state.round;
    let shift = 24u - 8u * round;
    var high = 0u;
    if (round > 0u) {
        high = 0xffffffffu << (shift + 8u);
    }
    let m = matches[i];
    if (m.x != NO_MATCH && (m.y & high) == state.prefix) {
        atomicAdd(&hist[(m.y >> shift) & 0xffu], 1u);
    }
}

// After each round: the bin holding the wanted rank joins the prefix, the histogram is
// cleared; after the last, keep = median * factor².
@compute @workgroup_size(1)
fn pick() {
    var st = state;
    if (st.round == 0u) {
        var found = 0u;
        for (var b = 0u; b < BINS; b += 1u) {
            found += atomicLoad(&hist[b]);
        }
        st.found = found;
        st.rank = found / 2u;
    }
    let shift = 24u - 8u * st.round;
    var below = 0u;
    for (var b = 0u; b < BINS; b += 1u) {
        let n = atomicLoad(&hist[b]);
        atomicStore(&hist[b], 0u);
        if (st.found > 0u && below <= st.rank && st.rank < below + n) {
            st.prefix |= b << shift;
            st.rank -= below;
        }
        below += n;
    }
    st.round += 1u;
    if (st.round == ROUNDS && st.found > 0u) {
        st.keep = bitcast<u32>(bitcast<f32>(st.prefix) * params.factor2);
    }
    state = st;
}

// Source point i's kept pair widens the box of the source points under the transform and
// raises the largest residual component.
@compute @workgroup_size(64)
fn bound(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let i = linear_index(gid, nwg);
    if (i >= params.num_source) {
        return;
    }
    let m = matches[i];
    if (m.x == NO_MATCH || !(bitcast<f32>(m.y) <= bitcast<f32>(state.keep))) {
        return;
    }
    let s = transformed(i);
    let j = m.x;
    let mp = vec3<f32>(map_xyz[3u * j], map_xyz[3u * j + 1u], map_xyz[3u * j + 2u]);
    var vmax = 0.0;
    for (var c = 0u; c < 3u; c += 1u) {
        let k = order_key(flushed(s[c]));
        atomicMin(&bounds[c], k);
        atomicMax(&bounds[3u + c], k);
        vmax = max(vmax, flushed(abs(mp[c] - s[c])));
    }
    atomicMax(&bounds[6u], bitcast<u32>(vmax));
}

// The frame of the sums from the bounds: the box centre, scale_a from its half-width and
// scale_r from the largest residual; the start frame when nothing was kept.
@compute @workgroup_size(1)
fn frame() {
    let lo_x = atomicLoad(&bounds[0u]);
    if (lo_x > atomicLoad(&bounds[3u])) {
        return;
    }
    var half = 0.0;
    var c = vec3<f32>(0.0, 0.0, 0.0);
    for (var k = 0u; k < 3u; k += 1u) {
        let lo = from_order_key(atomicLoad(&bounds[k]));
        let hi = from_order_key(atomicLoad(&bounds[3u + k]));
        c[k] = 0.5 * lo + 0.5 * hi;
        half = max(max(half, hi - c[k]), c[k] - lo);
    }
    state.centre_x = c.x;
    state.centre_y = c.y;
    state.centre_z = c.z;
    state.scale_a = quarter_scale(half);
    state.scale_r = quarter_scale(bitcast<f32>(atomicLoad(&bounds[6u])));
}

// The terms of source point i, added into this invocation's row of `acc`.
fn add_terms(i: u32, lid: u32) {
    let m = matches[i];
    if (m.x == NO_MATCH) {
        return;
    }
    let d2 = bitcast<f32>(m.y);
    acc[lid][FOUND] = add64(acc[lid][FOUND], wide(1));
    if (!(d2 <= bitcast<f32>(state.keep))) {
        return;
    }
    let s = transformed(i);
    let j = m.x;
    let mp = vec3<f32>(map_xyz[3u * j], map_xyz[3u * j + 1u], map_xyz[3u * j + 2u]);
    let c = vec3<f32>(state.centre_x, state.centre_y, state.centre_z);
    let v = (mp - s) * state.scale_r;
    let u = (s - c) * state.scale_a;
    let off = on_plane[j] == 0u;
    acc[lid][KEPT] = add64(acc[lid][KEPT], wide(1));
    if (off) {
        acc[lid][OFF] = add64(acc[lid][OFF], wide(1));
    }
    for (var a = 0u; a < 3u; a += 1u) {
        let q = quantize(v[a]);
        acc[lid][R + a] = add64(acc[lid][R + a], wide(q));
        if (off) {
            acc[lid][R_OFF + a] = add64(acc[lid][R_OFF + a], wide(q));
        }
        acc[lid][A + a] = add64(acc[lid][A + a], wide(quantize(u[a])));
        for (var b = 0u; b < 3u; b += 1u) {
            let k = AR + 3u * a + b;
            acc[lid][k] = add64(acc[lid][k], wide(quantize(u[a] * v[b])));
        }
    }
    var k = AA;
    for (var a = 0u; a < 3u; a += 1u) {
        for (var b = a; b < 3u; b += 1u) {
            acc[lid][k] = add64(acc[lid][k], wide(quantize(u[a] * u[b])));
            k += 1u;
        }
    }
}

// Adds the rows of `acc` into row 0, a tree over the workgroup.
fn reduce(lid: u32) {
    for (var half = GROUP / 2u; half > 0u; half /= 2u) {
        workgroupBarrier();
        if (lid < half) {
            for (var k = 0u; k < NUM_SUMS; k += 1u) {
                acc[lid][k] = add64(acc[lid][k], acc[lid + half][k]);
            }
        }
    }
    workgroupBarrier();
}

// Each workgroup's sums of its 64 points' terms.
@compute @workgroup_size(64)
fn sums(
    @builtin(global_invocation_id) gid: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    for (var k = 0u; k < NUM_SUMS; k += 1u) {
        acc[lid][k] = vec2<u32>(0u, 0u);
    }
    let i = linear_index(gid, nwg);
    if (i < params.num_source) {
        add_terms(i, lid);
    }
    reduce(lid);
    let g = wid.x + wid.y * nwg.x;
    if (lid < NUM_SUMS) {
        partials[g * NUM_SUMS + lid] = acc[0][lid];
    }
}

// The partial sums of the `sums` workgroups added up, by one workgroup.
@compute @workgroup_size(64)
fn total(@builtin(local_invocation_index) lid: u32) {
    for (var k = 0u; k < NUM_SUMS; k += 1u) {
        acc[lid][k] = vec2<u32>(0u, 0u);
    }
    let groups = (params.num_source + GROUP - 1u) / GROUP;
    // At most 2^22 points: 1024 steps per invocation.
    for (var g = lid; g < groups; g += GROUP) {
        for (var k = 0u; k < NUM_SUMS; k += 1u) {
            acc[lid][k] = add64(acc[lid][k], partials[g * NUM_SUMS + k]);
        }
    }
    reduce(lid);
    if (lid < NUM_SUMS) {
        result[lid] = acc[0][lid];
    }
}
