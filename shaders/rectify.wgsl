// Image remapping through a fixed-point table: the GPU twin of fallback/src/rectify.rs.
//
// For every destination pixel, map holds the source position to sample (x then y), in source
// pixels with REMAP_FRAC_BITS = 5 fractional bits. Sampling is bilinear with 5-bit weights in
// integer arithmetic; a neighbour outside the source image counts as 0 (BORDER_CONSTANT, 0).
//
// Images are 8-bit grey, row-major, packed 4 pixels per u32 little-endian: pixel i is byte
// (i & 3) of word i >> 2. One invocation computes one destination word (4 consecutive pixels);
// the last word may be partial, its unused bytes are written as 0.

// Kept in sync with aerograsp_fallback::rectify::RemapParams (#[repr(C)], 16 bytes).
struct RemapParams {
    src_width: u32,
    src_height: u32,
    dst_width: u32,
    dst_height: u32,
}

const REMAP_FRAC_BITS: u32 = 5u;

@group(0) @binding(0) var<uniform> params: RemapParams;
@group(0) @binding(1) var<storage, read> src: array<u32>;
// The table's x and y components in two arrays (the host splits the interleaved table), so that
// each fits one storage binding at the largest image size.
@group(0) @binding(2) var<storage, read> map_x: array<i32>;
@group(0) @binding(4) var<storage, read> map_y: array<i32>;
@group(0) @binding(3) var<storage, read_write> dst: array<u32>;

// Source pixel (x, y), or 0 outside the image.
fn fetch(x: i32, y: i32) -> u32 {
    if (x < 0 || y < 0 || x >= i32(params.src_width) || y >= i32(params.src_height)) {
        return 0u;
    }
    let idx = u32(y) * params.src_width + u32(x);
    return (src[idx >> 2u] >> ((idx & 3u) * 8u)) & 0xffu;
}

// One destination pixel from its fixed-point source position (sx, sy), 1/32 px.
fn sample(sx: i32, sy: i32) -> u32 {
    let one = 1u << REMAP_FRAC_BITS;
    let mask = i32(one - 1u);
    // Arithmetic shifts (sign replicated): floor for negative positions too.
    let x0 = sx >> REMAP_FRAC_BITS;
    let y0 = sy >> REMAP_FRAC_BITS;
    let fx = u32(sx & mask);
    let fy = u32(sy & mask);
    let p00 = fetch(x0, y0);
    let p10 = fetch(x0 + 1, y0);
    let p01 = fetch(x0, y0 + 1);
    let p11 = fetch(x0 + 1, y0 + 1);
    let acc = (one - fx) * (one - fy) * p00
        + fx * (one - fy) * p10
        + (one - fx) * fy * p01
        + fx * fy * p11;
    // Weights sum to 32 * 32 = 1 << 10; add half and shift to round to nearest.
    let shift = 2u * REMAP_FRAC_BITS;
    return (acc + (1u << (shift - 1u))) >> shift;
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let n = params.dst_width * params.dst_height;
    // Dispatches wider than the per-dimension limit use a second dimension.
    let word = gid.x + gid.y * nwg.x * 64u;
    if (word >= (n + 3u) / 4u) {
        return;
    }
    var packed = 0u;
    for (var k = 0u; k < 4u; k = k + 1u) {
        let i = word * 4u + k;
        if (i >= n) {
            break;
        }
        let v = sample(map_x[i], map_y[i]);
        packed = packed | (v << (8u * k));
    }
    dst[word] = packed;
}
