// Epipolar SSD template matching on a rectified pair, in exact integer arithmetic.
// Twin of fallback/src/epipolar_ssd.rs. One entry point, `match_points`: one workgroup per
// point, its four steps the twin's functions of the same names (costs_forward, select_forward,
// costs_backward, select_backward), with the same bounds and tie-breaks (lowest cost, ties to
// the lower disparity). The template sits in workgroup memory, a point's cost row too; the
// disparities are spread over the 64 invocations (invocation i takes entries i, i + 64, …) and
// the best and second-best costs are tree reductions over the workgroup.
//
// No invocation loops more than 16 templates ((2·half + 1)² ≤ 225 steps each) per direction,
// whatever the parameters: software adapters cap the loop iterations of an invocation
// (lavapipe: 65535 for all loops together, then every loop exits silently).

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

// Invocations per workgroup, the stride over a cost row.
const WG: u32 = 64u;
// The template of the point being matched (image a's pixels, row by row, side 2·half + 1 ≤ 15).
var<workgroup> tmpl: array<i32, 225>;
// The point's cost row: entry j for disparity min_disparity + j (at most 1024 disparities).
var<workgroup> row: array<u32, 1024>;
// Scratch of the reductions: one (cost, disparity) per invocation.
var<workgroup> red_cost: array<u32, 64>;
var<workgroup> red_d: array<i32, 64>;

fn num_disparities() -> u32 {
    return u32(params.max_disparity - params.min_disparity + 1);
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

// SSD between the template in `tmpl` (centred at y) and image `b`'s template at (xb, y): the
// twin's ssd(a, b, xa, xb, y) with image a's pixels read from workgroup memory.
fn ssd(b: u32, xb: i32, y: i32) -> u32 {
    let h = i32(params.half);
    let n = 2 * h + 1;
    var sum = 0u;
    for (var dy = 0; dy < n; dy++) {
        for (var dx = 0; dx < n; dx++) {
            let diff = tmpl[dy * n + dx] - px(b, xb - h + dx, y - h + dy);
            sum += u32(diff * diff);
        }
    }
    return sum;
}

// Image `a`'s template at (x, y) into `tmpl`, its pixels spread over the invocations.
fn load_template(lid: u32, a: u32, x: i32, y: i32) {
    let h = i32(params.half);
    let n = u32(2 * h + 1);
    for (var i = lid; i < n * n; i += WG) {
        tmpl[i] = px(a, x - h + i32(i % n), y - h + i32(i / n));
    }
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

// This invocation's entries of the cost row of the template in `tmpl` (image a's at (x, y))
// against image `b` at x − sign·d: NO_COST outside the valid range r. Returns its lowest
// (disparity, cost), ties to the lower disparity, (i32 max, NO_COST) when it has none.
fn cost_row(lid: u32, b: u32, x: i32, y: i32, sign: i32, r: vec2<i32>) -> vec2<u32> {
    var best_d = 0x7fffffff;
    var best = NO_COST;
    for (var j = lid; j < num_disparities(); j += WG) {
        let d = params.min_disparity + i32(j);
        var c = NO_COST;
        if (d >= r.x && d <= r.y) {
            c = ssd(b, x - sign * d, y);
        }
        row[j] = c;
        if (c < best) {
            best = c;
            best_d = d;
        }
    }
    return vec2<u32>(bitcast<u32>(best_d), best);
}

// The lowest (disparity, cost) over the workgroup, ties to the lower disparity: with each
// invocation's lowest from cost_row, the twin's best_of over the whole row. The result is
// uniform (every invocation gets it).
fn reduce_best(lid: u32, mine: vec2<u32>) -> vec2<u32> {
    red_d[lid] = bitcast<i32>(mine.x);
    red_cost[lid] = mine.y;
    workgroupBarrier();
    for (var s = WG / 2u; s > 0u; s >>= 1u) {
        if (lid < s) {
            let c = red_cost[lid + s];
            let d = red_d[lid + s];
            if (c < red_cost[lid] || (c == red_cost[lid] && d < red_d[lid])) {
                red_cost[lid] = c;
                red_d[lid] = d;
            }
        }
        workgroupBarrier();
    }
    let best = vec2<u32>(bitcast<u32>(workgroupUniformLoad(&red_d[0])), workgroupUniformLoad(&red_cost[0]));
    // No invocation overwrites the scratch before every one has read it.
    workgroupBarrier();
    return best;
}

// Step 1: the left template at pt against the right image; this invocation's lowest entry.
fn costs_forward(lid: u32, pt: vec2<u32>, r: vec2<i32>) -> vec2<u32> {
    load_template(lid, 0u, i32(pt.x), i32(pt.y));
    workgroupBarrier();
    return cost_row(lid, 1u, i32(pt.x), i32(pt.y), 1, r);
}

// Step 2: the best disparity, its neighbours' costs, the second best (the lowest cost two or
// more disparities away) and the score and uniqueness tests.
fn select_forward(lid: u32, mine: vec2<u32>, r: vec2<i32>) -> SsdMatch {
    var m = SsdMatch(0, STATUS_OUT_OF_IMAGE, NO_COST, NO_COST, NO_COST, NO_COST, 0, 0u);
    let b = reduce_best(lid, mine);
    m.disparity = bitcast<i32>(b.x);
    m.cost = b.y;
    let j = u32(m.disparity - params.min_disparity);
    if (m.disparity - 1 >= r.x) {
        m.cost_prev = row[j - 1u];
    }
    if (m.disparity + 1 <= r.y) {
        m.cost_next = row[j + 1u];
    }
    // Entries outside r are NO_COST, so the minimum over the whole row is the twin's.
    var second = NO_COST;
    for (var i = lid; i < num_disparities(); i += WG) {
        let d = params.min_disparity + i32(i);
        if (d < m.disparity - 1 || d > m.disparity + 1) {
            second = min(second, row[i]);
        }
    }
    m.second = reduce_best(lid, vec2<u32>(0u, second)).y;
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
    return m;
}

// Step 3: the right template at xr = x − disparity against the left image at xr + d'.
fn costs_backward(lid: u32, pt: vec2<u32>, m: SsdMatch, r: vec2<i32>) -> vec2<u32> {
    let xr = i32(pt.x) - m.disparity;
    load_template(lid, 1u, xr, i32(pt.y));
    workgroupBarrier();
    return cost_row(lid, 0u, xr, i32(pt.y), -1, r);
}

// Step 4: the disparity found from the right image, and the left–right decision.
fn select_backward(lid: u32, m: ptr<function, SsdMatch>, mine: vec2<u32>, r: vec2<i32>) {
    let lr = bitcast<i32>(reduce_best(lid, mine).x);
    if (r.x > r.y) {
        (*m).status = STATUS_LEFT_RIGHT;
        return;
    }
    (*m).lr_disparity = lr;
    if (u32(abs((*m).lr_disparity - (*m).disparity)) > params.lr_tolerance) {
        (*m).status = STATUS_LEFT_RIGHT;
    } else {
        (*m).status = STATUS_OK;
    }
}

// One workgroup per point: point k = wid.x + wid.y · num_workgroups.x.
@compute @workgroup_size(64)
fn match_points(
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let k = wid.x + wid.y * nwg.x;
    if (k >= params.num_points) {
        return;
    }
    let pt = points[k];
    let r = valid_range(i32(pt.x), 1);
    var m = SsdMatch(0, STATUS_OUT_OF_IMAGE, NO_COST, NO_COST, NO_COST, NO_COST, 0, 0u);
    if (template_fits(pt) && r.x <= r.y) {
        m = select_forward(lid, costs_forward(lid, pt, r), r);
        if (m.status == STATUS_PENDING) {
            let rb = valid_range(i32(pt.x) - m.disparity, -1);
            // Every invocation is done with the forward row and template.
            workgroupBarrier();
            select_backward(lid, &m, costs_backward(lid, pt, m, rb), rb);
        }
    }
    if (lid == 0u) {
        matches[k] = m;
    }
}
