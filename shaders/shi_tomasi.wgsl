// Shi–Tomasi corners (OpenCV goodFeaturesToTrack semantics) in exact integer arithmetic.
// Twin of fallback/src/shi_tomasi.rs: the entry points are its passes, in order, with the same
// loops, bounds and tie-breaks. Nothing here uses floating point, so every GPU computes the same
// bits as the CPU port.

// Kept in sync with aerograsp_fallback::shi_tomasi::ShiTomasiParams.
struct ShiTomasiParams {
    width: u32,
    height: u32,
    block_size: u32,
    quality_fp: u32,
    roi_x0: u32,
    roi_y0: u32,
    roi_x1: u32,
    roi_y1: u32,
    use_mask: u32,
    max_candidates: u32,
    band_y0: u32,
    band_y1: u32,
    cov_y0: u32,
    cov_y1: u32,
    scores_y0: u32,
    _pad: u32,
}

struct State {
    max_score: atomic<u32>,
    count: atomic<u32>,
}

const QUALITY_SHIFT: u32 = 24u;

@group(0) @binding(0) var<uniform> params: ShiTomasiParams;
// Grey image, 4 pixels per word, little-endian.
@group(0) @binding(1) var<storage, read> img: array<u32>;
// The image is processed in bands of rows band_y0..band_y1, so that the per-pixel buffers of a
// band fit one storage binding; cov holds rows cov_y0..cov_y1 (the band and the rows its windows
// reach), vsum the band's rows. Both are indexed relative to their first row.
// Per pixel: Ix², Ix·Iy, Iy², 0.
@group(0) @binding(2) var<storage, read_write> cov: array<vec4<i32>>;
// Per pixel: vertical window sums of cov.
@group(0) @binding(3) var<storage, read_write> vsum: array<vec4<i32>>;
// Mask, packed as img; non-zero allows a corner.
@group(0) @binding(4) var<storage, read> mask: array<u32>;
@group(0) @binding(5) var<storage, read_write> scores: array<u32>;
@group(0) @binding(6) var<storage, read_write> state: State;
// (score, pixel index) in arrival order; the host sorts.
@group(0) @binding(7) var<storage, read_write> candidates: array<vec2<u32>>;

// OpenCV BORDER_REFLECT_101.
fn reflect101(i0: i32, n: i32) -> i32 {
    if (n == 1) {
        return 0;
    }
    var i = i0;
    while (i < 0 || i >= n) {
        if (i < 0) {
            i = -i;
        } else {
            i = 2 * n - 2 - i;
        }
    }
    return i;
}

fn px(x: i32, y: i32) -> i32 {
    let i = u32(y) * params.width + u32(x);
    return i32((img[i >> 2u] >> ((i & 3u) * 8u)) & 0xffu);
}

// 32 x 32 -> 64-bit product as (low, high) words.
fn mul_wide(a: u32, b: u32) -> vec2<u32> {
    let a0 = a & 0xffffu;
    let a1 = a >> 16u;
    let b0 = b & 0xffffu;
    let b1 = b >> 16u;
    let p00 = a0 * b0;
    let p01 = a0 * b1;
    let p10 = a1 * b0;
    let p11 = a1 * b1;
    let mid = (p00 >> 16u) + (p01 & 0xffffu) + (p10 & 0xffffu);
    let lo = (p00 & 0xffffu) | (mid << 16u);
    let hi = p11 + (p01 >> 16u) + (p10 >> 16u) + (mid >> 16u);
    return vec2<u32>(lo, hi);
}

fn add64(a: vec2<u32>, b: vec2<u32>) -> vec2<u32> {
    let lo = a.x + b.x;
    let carry = select(0u, 1u, lo < a.x);
    return vec2<u32>(lo, a.y + b.y + carry);
}

fn le64(a: vec2<u32>, b: vec2<u32>) -> bool {
    return a.y < b.y || (a.y == b.y && a.x <= b.x);
}

// floor(sqrt(d)), built bit by bit: keep a bit when its square still fits.
fn isqrt64(d: vec2<u32>) -> u32 {
    var r = 0u;
    for (var i = 31i; i >= 0i; i--) {
        let c = r | (1u << u32(i));
        if (le64(mul_wide(c, c), d)) {
            r = c;
        }
    }
    return r;
}

// a + c - isqrt((a - c)² + 4b²): twice the minimum eigenvalue, rounded up.
fn score(a: i32, b: i32, c: i32) -> u32 {
    let amc = u32(abs(a - c));
    let b2 = u32(abs(2i * b));
    let d = add64(mul_wide(amc, amc), mul_wide(b2, b2));
    let s = a + c - i32(isqrt64(d));
    return u32(max(s, 0i));
}

// score > quality · max, in 64-bit integers.
fn above_threshold(v: u32, mx: u32, quality_fp: u32) -> bool {
    let lhs = vec2<u32>(v << QUALITY_SHIFT, v >> (32u - QUALITY_SHIFT));
    return !le64(lhs, mul_wide(mx, quality_fp));
}

fn allowed(x: u32, y: u32) -> bool {
    let in_roi = x >= params.roi_x0 && x < params.roi_x1 && y >= params.roi_y0 && y < params.roi_y1;
    if (!in_roi) {
        return false;
    }
    if (params.use_mask == 0u) {
        return true;
    }
    let i = y * params.width + x;
    return ((mask[i >> 2u] >> ((i & 3u) * 8u)) & 0xffu) != 0u;
}

// 3x3 Sobel at pixel (x, y) of a w x h image (BORDER_REFLECT_101): Ix², Ix·Iy, Iy².
fn gradient_products(x: i32, y: i32, w: i32, h: i32) -> vec3<i32> {
    let ym = reflect101(y - 1, h);
    let yp = reflect101(y + 1, h);
    let xm = reflect101(x - 1, w);
    let xp = reflect101(x + 1, w);
    let dx = (px(xp, ym) - px(xm, ym)) + 2 * (px(xp, y) - px(xm, y)) + (px(xp, yp) - px(xm, yp));
    let dy = (px(xm, yp) - px(xm, ym)) + 2 * (px(x, yp) - px(x, ym)) + (px(xp, yp) - px(xp, ym));
    return vec3<i32>(dx * dx, dx * dy, dy * dy);
}

@compute @workgroup_size(16, 16)
fn gradients(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.width || gid.y >= params.cov_y1 - params.cov_y0) {
        return;
    }
    let w = i32(params.width);
    let h = i32(params.height);
    let g = gradient_products(i32(gid.x), i32(params.cov_y0 + gid.y), w, h);
    cov[gid.y * params.width + gid.x] = vec4<i32>(g, 0);
}

@compute @workgroup_size(16, 16)
fn box_vertical(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.width || gid.y >= params.band_y1 - params.band_y0) {
        return;
    }
    let w = i32(params.width);
    let h = i32(params.height);
    let bs = i32(params.block_size);
    let anchor = bs / 2;
    let x = i32(gid.x);
    let y = i32(params.band_y0 + gid.y);
    var s = vec4<i32>(0);
    for (var k = 0; k < bs; k++) {
        let yy = reflect101(y - anchor + k, h) - i32(params.cov_y0);
        let c = cov[yy * w + x];
        s = vec4<i32>(s.x + c.x, s.y + c.y, s.z + c.z, 0);
    }
    vsum[gid.y * params.width + gid.x] = s;
}

@compute @workgroup_size(16, 16)
fn box_horizontal_score(@builtin(global_invocation_id) gid: vec3<u32>) {
    if (gid.x >= params.width || gid.y >= params.band_y1 - params.band_y0) {
        return;
    }
    let w = i32(params.width);
    let bs = i32(params.block_size);
    let anchor = bs / 2;
    let x = i32(gid.x);
    let y = params.band_y0 + gid.y;
    var s = vec3<i32>(0);
    for (var k = 0; k < bs; k++) {
        let xx = reflect101(x - anchor + k, w);
        let c = vsum[i32(gid.y) * w + xx];
        s = vec3<i32>(s.x + c.x, s.y + c.y, s.z + c.z);
    }
    let v = score(s.x, s.y, s.z);
    scores[(y - params.scores_y0) * params.width + gid.x] = v;
    if (allowed(gid.x, y)) {
        atomicMax(&state.max_score, v);
    }
}

@compute @workgroup_size(16, 16)
fn select_candidates(@builtin(global_invocation_id) gid: vec3<u32>) {
    let x = gid.x;
    let y = params.band_y0 + gid.y;
    if (y >= params.band_y1 || x < 1u || y < 1u || x + 1u >= params.width || y + 1u >= params.height) {
        return;
    }
    let w = params.width;
    let i = y * w + x;
    let s = (y - params.scores_y0) * w + x;
    let v = scores[s];
    if (!allowed(x, y) || !above_threshold(v, atomicLoad(&state.max_score), params.quality_fp)) {
        return;
    }
    for (var dy = 0u; dy < 3u; dy++) {
        for (var dx = 0u; dx < 3u; dx++) {
            if (scores[s + dy * w + dx - w - 1u] > v) {
                return;
            }
        }
    }
    let slot = atomicAdd(&state.count, 1u);
    if (slot < params.max_candidates) {
        candidates[slot] = vec2<u32>(v, i);
    }
}

// Passes 1-3 fused for one tile of TILE x TILE output pixels (`scores_tiled`, block sizes up to
// TILED_MAX_BLOCK): the gradient products of the tile and the rows and columns its windows reach
// go to workgroup memory, then their vertical sums, then each pixel's horizontal sum and score.
// The same integers as the three passes: every window reads the same reflected pixels and integer
// sums do not depend on their order. Twin of fallback/src/shi_tomasi.rs `scores_tiled`.
const TILE: u32 = 16u;
const TILED_MAX_BLOCK: u32 = 9u;
// Side of the largest halo: the tile and the window's reach.
const HALO: u32 = TILE + TILED_MAX_BLOCK - 1u;

var<workgroup> halo_xx: array<i32, HALO * HALO>;
var<workgroup> halo_xy: array<i32, HALO * HALO>;
var<workgroup> halo_yy: array<i32, HALO * HALO>;
var<workgroup> col_xx: array<i32, HALO * TILE>;
var<workgroup> col_xy: array<i32, HALO * TILE>;
var<workgroup> col_yy: array<i32, HALO * TILE>;

@compute @workgroup_size(16, 16)
fn scores_tiled(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let w = i32(params.width);
    let h = i32(params.height);
    let bs = params.block_size;
    let anchor = i32(bs / 2u);
    // Halo side for this block size: the tile's columns (rows) and the window's reach.
    let span = TILE + bs - 1u;
    let x0 = i32(wid.x * TILE);
    let y0 = i32(params.band_y0 + wid.y * TILE);
    // 1. Gradient products at the reflected pixels the windows read: halo (hx, hy) is pixel
    // (x0 - anchor + hx, y0 - anchor + hy), each axis reflected.
    for (var i = li; i < span * span; i += TILE * TILE) {
        let hx = i % span;
        let hy = i / span;
        let x = reflect101(x0 - anchor + i32(hx), w);
        let y = reflect101(y0 - anchor + i32(hy), h);
        let g = gradient_products(x, y, w, h);
        let k = hy * HALO + hx;
        halo_xx[k] = g.x;
        halo_xy[k] = g.y;
        halo_yy[k] = g.z;
    }
    workgroupBarrier();
    // 2. Vertical sums: halo column hx, tile row r sums halo rows r..r + bs.
    for (var i = li; i < span * TILE; i += TILE * TILE) {
        let hx = i % span;
        let r = i / span;
        var s = vec3<i32>(0);
        for (var k = 0u; k < bs; k++) {
            let j = (r + k) * HALO + hx;
            s = vec3<i32>(s.x + halo_xx[j], s.y + halo_xy[j], s.z + halo_yy[j]);
        }
        let o = r * HALO + hx;
        col_xx[o] = s.x;
        col_xy[o] = s.y;
        col_yy[o] = s.z;
    }
    workgroupBarrier();
    // 3. Horizontal sums and the score of the tile's pixel (lid.x, lid.y).
    let x = u32(x0) + lid.x;
    let y = u32(y0) + lid.y;
    if (x >= params.width || y >= params.band_y1) {
        return;
    }
    var s = vec3<i32>(0);
    for (var k = 0u; k < bs; k++) {
        let j = lid.y * HALO + lid.x + k;
        s = vec3<i32>(s.x + col_xx[j], s.y + col_xy[j], s.z + col_yy[j]);
    }
    let v = score(s.x, s.y, s.z);
    scores[(y - params.scores_y0) * params.width + x] = v;
    if (allowed(x, y)) {
        atomicMax(&state.max_score, v);
    }
}
