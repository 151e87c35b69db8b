// Epipolar SSD template matching on a rectified pair, in exact integer arithmetic.
// Twin of fallback/src/epipolar_ssd.rs: one invocation per left point runs `match_point`, with
// the same loops, bounds and tie-breaks (lowest cost, ties to the lower disparity).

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
const NO_COST: u32 = 0xffffffffu;

@group(0) @binding(0) var<uniform> params: SsdParams;
// Grey images, 4 pixels per word, little-endian.
@group(0) @binding(1) var<storage, read> left: array<u32>;
@group(0) @binding(2) var<storage, read> right: array<u32>;
@group(0) @binding(3) var<storage, read> points: array<vec2<u32>>;
@group(0) @binding(4) var<storage, read_write> matches: array<SsdMatch>;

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

struct Search {
    found: bool,
    best_d: i32,
    best: u32,
    prev: u32,
    next: u32,
    second: u32,
}

fn search(a: u32, x: i32, y: i32, sign: i32) -> Search {
    var r = Search(false, 0, NO_COST, NO_COST, NO_COST, NO_COST);
    let range = valid_range(x, sign);
    let lo = range.x;
    let hi = range.y;
    if (lo > hi) {
        return r;
    }
    r.found = true;
    r.best_d = lo;
    for (var d = lo; d <= hi; d++) {
        let c = ssd(a, x, x - sign * d, y);
        if (c < r.best) {
            r.best = c;
            r.best_d = d;
        }
    }
    for (var d = lo; d <= hi; d++) {
        if (d == r.best_d - 1) {
            r.prev = ssd(a, x, x - sign * d, y);
        } else if (d == r.best_d + 1) {
            r.next = ssd(a, x, x - sign * d, y);
        } else if (d != r.best_d) {
            r.second = min(r.second, ssd(a, x, x - sign * d, y));
        }
    }
    return r;
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x;
    if (k >= params.num_points) {
        return;
    }
    var m = SsdMatch(0, STATUS_OUT_OF_IMAGE, NO_COST, NO_COST, NO_COST, NO_COST, 0, 0u);
    let pt = points[k];
    let h = params.half;
    if (pt.x < h || pt.y < h || pt.x + h >= params.width || pt.y + h >= params.height) {
        matches[k] = m;
        return;
    }
    let x = i32(pt.x);
    let y = i32(pt.y);
    let r = search(0u, x, y, 1);
    if (!r.found) {
        matches[k] = m;
        return;
    }
    m.disparity = r.best_d;
    m.cost = r.best;
    m.cost_prev = r.prev;
    m.cost_next = r.next;
    m.second = r.second;
    m.lr_disparity = m.disparity;
    if (m.cost > params.max_ssd) {
        m.status = STATUS_SCORE;
        matches[k] = m;
        return;
    }
    if (m.second != NO_COST && m.second * 100u <= m.cost * (100u + params.uniqueness)) {
        m.status = STATUS_AMBIGUOUS;
        matches[k] = m;
        return;
    }
    if (params.lr_check != 0u) {
        let xr = x - m.disparity;
        let back = search(1u, xr, y, -1);
        if (!back.found) {
            m.status = STATUS_LEFT_RIGHT;
            matches[k] = m;
            return;
        }
        m.lr_disparity = back.best_d;
        if (u32(abs(m.lr_disparity - m.disparity)) > params.lr_tolerance) {
            m.status = STATUS_LEFT_RIGHT;
            matches[k] = m;
            return;
        }
    }
    m.status = STATUS_OK;
    matches[k] = m;
}
