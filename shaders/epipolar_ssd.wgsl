// Epipolar SSD template matching on a rectified pair, in exact integer arithmetic.
// Twin of fallback/src/epipolar_ssd.rs: the four entry points are its passes, with the same
// loops, bounds and tie-breaks (lowest cost, ties to the lower disparity).
//
// No invocation loops more than one template ((2·half + 1)² ≤ 225 steps) or one scan of a cost
// row (2 · 1024 steps): software adapters cap the loop iterations of an invocation (lavapipe:
// 65535 for all loops together, then every loop exits silently).

// Kept in sync with aerograsp_fallback::epipolar_ssd::SsdParams.
struct SsdParams {
    width: u32,
    height: u32,
    half: u32,
    num_points: u32,
    min_disparity: i32,
    max_disparity: i32,
    max_ssd: u32,
    uniqueness: u32,
    lr_check: u32,
    lr_tolerance: u32,
    _pad0: u32,
    _pad1: u32,
}

// Kept in sync with aerograsp_fallback::epipolar_ssd::SsdMatch.
struct SsdMatch {
    disparity: i32,
    status: u32,
    cost: u32,
    cost_prev: u32,
    cost_next: u32,
    second: u32,
    lr_disparity: i32,
    _pad: u32,
}

const STATUS_OK: u32 = 0u;
const STATUS_OUT_OF_IMAGE: u32 = 1u;
const STATUS_SCORE: u32 = 2u;
const STATUS_AMBIGUOUS: u32 = 3u;
const STATUS_LEFT_RIGHT: u32 = 4u;
const STATUS_PENDING: u32 = 5u;
const NO_COST: u32 = 0xffffffffu;

@group(0) @binding(0) var<uniform> params: SsdParams;
// Grey images, 4 pixels per word, little-endian.
@group(0) @binding(1) var<storage, read> left: array<u32>;
@group(0) @binding(2) var<storage, read> right: array<u32>;
@group(0) @binding(3) var<storage, read> points: array<vec2<u32>>;
@group(0) @binding(4) var<storage, read_write> matches: array<SsdMatch>;
// One row of num_disparities() costs per point.
@group(0) @binding(5) var<storage, read_write> costs: array<u32>;

fn num_disparities() -> u32 {
    return u32(params.max_disparity - params.min_disparity + 1);
}

fn linear_index(gid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return gid.x + gid.y * nwg.x * 64u;
}

// Pixel (x, y) of the left image (`which == 0`) or the right one.
fn px(which: u32, x: i32, y: i32) -> i32 {
    let i = u32(y) * params.width + u32(x);
    var word: u32;
    if (which == 0u) {
        word = left[i >> 2u];
    } else {
        word = right[i >> 2u];
    }
    return i32((word >> ((i & 3u) * 8u)) & 0xffu);
}

// SSD between the template of image `a` at (xa, y) and image `1 - a` at (xb, y).
fn ssd(a: u32, xa: i32, xb: i32, y: i32) -> u32 {
    let h = i32(params.half);
    var sum = 0u;
    for (var dy = -h; dy <= h; dy++) {
        for (var dx = -h; dx <= h; dx++) {
            let diff = px(a, xa + dx, y + dy) - px(1u - a, xb + dx, y + dy);
            sum += u32(diff * diff);
        }
    }
    return sum;
}

// Disparities keeping the template at x - sign·d inside the image: (lo, hi), empty if lo > hi.
fn valid_range(x: i32, sign: i32) -> vec2<i32> {
    let h = i32(params.half);
    let w = i32(params.width);
    if (sign > 0) {
        return vec2<i32>(max(params.min_disparity, x + h - (w - 1)), min(params.max_disparity, x - h));
    }
    return vec2<i32>(max(params.min_disparity, h - x), min(params.max_disparity, w - 1 - h - x));
}

fn template_fits(pt: vec2<u32>) -> bool {
    let h = params.half;
    return pt.x >= h && pt.y >= h && pt.x + h < params.width && pt.y + h < params.height;
}

// One entry of a cost row: image `a`'s template at (x, y) against x - sign·d.
fn cost_entry(a: u32, x: i32, y: i32, sign: i32, d: i32) -> u32 {
    let r = valid_range(x, sign);
    if (d < r.x || d > r.y) {
        return NO_COST;
    }
    return ssd(a, x, x - sign * d, y);
}

fn cost_at(k: u32, d: i32) -> u32 {
    return costs[k * num_disparities() + u32(d - params.min_disparity)];
}

// Lowest cost of point k's row over lo..=hi, ties to the lower disparity: (best d, best cost).
fn best_of(k: u32, lo: i32, hi: i32) -> vec2<u32> {
    var best_d = lo;
    var best = NO_COST;
    for (var d = lo; d <= hi; d++) {
        let c = cost_at(k, d);
        if (c < best) {
            best = c;
            best_d = d;
        }
    }
    return vec2<u32>(bitcast<u32>(best_d), best);
}

// Costs at best_d - 1 and best_d + 1, and the lowest cost two or more disparities away.
fn neighbours(k: u32, lo: i32, hi: i32, best_d: i32) -> vec3<u32> {
    var prev = NO_COST;
    var next = NO_COST;
    var second = NO_COST;
    for (var d = lo; d <= hi; d++) {
        let c = cost_at(k, d);
        if (d == best_d - 1) {
            prev = c;
        } else if (d == best_d + 1) {
            next = c;
        } else if (d != best_d) {
            second = min(second, c);
        }
    }
    return vec3<u32>(prev, next, second);
}

// Pass 1: one invocation per (disparity index gid.x, point gid.y).
@compute @workgroup_size(64)
fn costs_forward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let j = gid.x;
    let k = gid.y;
    if (j >= num_disparities() || k >= params.num_points) {
        return;
    }
    let pt = points[k];
    var c = NO_COST;
    if (template_fits(pt)) {
        c = cost_entry(0u, i32(pt.x), i32(pt.y), 1, params.min_disparity + i32(j));
    }
    costs[k * num_disparities() + j] = c;
}

// Pass 2: one invocation per point.
@compute @workgroup_size(64)
fn select_forward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = linear_index(gid, nwg);
    if (k >= params.num_points) {
        return;
    }
    var m = SsdMatch(0, STATUS_OUT_OF_IMAGE, NO_COST, NO_COST, NO_COST, NO_COST, 0, 0u);
    let pt = points[k];
    let r = valid_range(i32(pt.x), 1);
    if (!template_fits(pt) || r.x > r.y) {
        matches[k] = m;
        return;
    }
    let b = best_of(k, r.x, r.y);
    m.disparity = bitcast<i32>(b.x);
    m.cost = b.y;
    let nb = neighbours(k, r.x, r.y, m.disparity);
    m.cost_prev = nb.x;
    m.cost_next = nb.y;
    m.second = nb.z;
    m.lr_disparity = m.disparity;
    if (m.cost > params.max_ssd) {
        m.status = STATUS_SCORE;
    } else if (m.second != NO_COST && m.second * 100u <= m.cost * (100u + params.uniqueness)) {
        m.status = STATUS_AMBIGUOUS;
    } else if (params.lr_check != 0u) {
        m.status = STATUS_PENDING;
    } else {
        m.status = STATUS_OK;
    }
    matches[k] = m;
}

// Pass 3: one invocation per (disparity index gid.x, point gid.y); pending matches only.
@compute @workgroup_size(64)
fn costs_backward(@builtin(global_invocation_id) gid: vec3<u32>) {
    let j = gid.x;
    let k = gid.y;
    if (j >= num_disparities() || k >= params.num_points) {
        return;
    }
    let m = matches[k];
    var c = NO_COST;
    if (m.status == STATUS_PENDING) {
        let pt = points[k];
        c = cost_entry(1u, i32(pt.x) - m.disparity, i32(pt.y), -1, params.min_disparity + i32(j));
    }
    costs[k * num_disparities() + j] = c;
}

// Pass 4: one invocation per point.
@compute @workgroup_size(64)
fn select_backward(@builtin(global_invocation_id) gid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>) {
    let k = linear_index(gid, nwg);
    if (k >= params.num_points) {
        return;
    }
    var m = matches[k];
    if (m.status != STATUS_PENDING) {
        return;
    }
    let pt = points[k];
    let r = valid_range(i32(pt.x) - m.disparity, -1);
    if (r.x > r.y) {
        m.status = STATUS_LEFT_RIGHT;
        matches[k] = m;
        return;
    }
    m.lr_disparity = bitcast<i32>(best_of(k, r.x, r.y).x);
    if (u32(abs(m.lr_disparity - m.disparity)) > params.lr_tolerance) {
        m.status = STATUS_LEFT_RIGHT;
    } else {
        m.status = STATUS_OK;
    }
    matches[k] = m;
}
