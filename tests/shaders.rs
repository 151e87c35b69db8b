//! CPU-only checks of every WGSL kernel: naga parses and validates it, and each struct shared
//! with Rust has the Rust struct's size and field offsets.

use std::mem::{offset_of, size_of};

use aerograsp::fallback::epipolar_ssd::{SsdMatch, SsdParams};
use aerograsp::fallback::rectify::RemapParams;
use aerograsp::fallback::shi_tomasi::ShiTomasiParams;

fn module(name: &str) -> naga::Module {
    let path = format!("{}/shaders/{name}.wgsl", env!("CARGO_MANIFEST_DIR"));
    let source = std::fs::read_to_string(&path).unwrap();
    let module = naga::front::wgsl::parse_str(&source)
        .unwrap_or_else(|e| panic!("{path}: {}", e.emit_to_string(&source)));
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    )
    .validate(&module)
    .unwrap_or_else(|e| panic!("{path}: {e:?}"));
    module
}

/// Asserts that WGSL struct `name` has size `size` and exactly the members `fields` at the
/// given offsets, in order.
fn assert_layout(m: &naga::Module, name: &str, size: usize, fields: &[(&str, usize)]) {
    let ty = m
        .types
        .iter()
        .find(|(_, t)| t.name.as_deref() == Some(name))
        .unwrap_or_else(|| panic!("no struct {name}"))
        .1;
    let naga::TypeInner::Struct { members, span } = &ty.inner else {
        panic!("{name} is not a struct")
    };
    assert_eq!(*span as usize, size, "{name}: size");
    let got: Vec<(String, usize)> = members
        .iter()
        .map(|mb| (mb.name.clone().unwrap_or_default(), mb.offset as usize))
        .collect();
    let want: Vec<(String, usize)> = fields.iter().map(|(n, o)| (n.to_string(), *o)).collect();
    assert_eq!(got, want, "{name}: members and offsets");
}

fn entry_points(m: &naga::Module) -> Vec<String> {
    m.entry_points.iter().map(|e| e.name.clone()).collect()
}

/// The value of the module's `const NAME: u32`.
fn const_u32(m: &naga::Module, name: &str) -> u32 {
    let (_, c) = m
        .constants
        .iter()
        .find(|(_, c)| c.name.as_deref() == Some(name))
        .unwrap_or_else(|| panic!("no const {name}"));
    match m.global_expressions[c.init] {
        naga::Expression::Literal(naga::Literal::U32(v)) => v,
        ref e => panic!("const {name} is {e:?}"),
    }
}

#[test]
fn shi_tomasi_shader_matches_rust() {
    let m = module("shi_tomasi");
    type P = ShiTomasiParams;
    assert_layout(
        &m,
        "ShiTomasiParams",
        size_of::<P>(),
        &[
            ("width", offset_of!(P, width)),
            ("height", offset_of!(P, height)),
            ("block_size", offset_of!(P, block_size)),
            ("quality_fp", offset_of!(P, quality_fp)),
            ("roi_x0", offset_of!(P, roi_x0)),
            ("roi_y0", offset_of!(P, roi_y0)),
            ("roi_x1", offset_of!(P, roi_x1)),
            ("roi_y1", offset_of!(P, roi_y1)),
            ("use_mask", offset_of!(P, use_mask)),
            ("max_candidates", offset_of!(P, max_candidates)),
            ("band_y0", offset_of!(P, band_y0)),
            ("band_y1", offset_of!(P, band_y1)),
            ("cov_y0", offset_of!(P, cov_y0)),
            ("cov_y1", offset_of!(P, cov_y1)),
            ("scores_y0", offset_of!(P, scores_y0)),
            ("_pad", offset_of!(P, _pad)),
        ],
    );
    assert_eq!(
        entry_points(&m),
        [
            "gradients",
            "box_vertical",
            "box_horizontal_score",
            "select_candidates",
            "scores_tiled"
        ]
    );
    // The tiles' side and largest block size size the workgroup arrays the CPU twin mirrors.
    use aerograsp::fallback::shi_tomasi::{TILE, TILED_MAX_BLOCK};
    assert_eq!(const_u32(&m, "TILE"), TILE);
    assert_eq!(const_u32(&m, "TILED_MAX_BLOCK"), TILED_MAX_BLOCK);
    assert_eq!(const_u32(&m, "HALO"), TILE + TILED_MAX_BLOCK - 1);
    // The candidate record is a vec2<u32> on the GPU.
    assert_eq!(size_of::<aerograsp::fallback::shi_tomasi::Candidate>(), 8);
}

#[test]
fn epipolar_ssd_shader_matches_rust() {
    let m = module("epipolar_ssd");
    type P = SsdParams;
    assert_layout(
        &m,
        "SsdParams",
        size_of::<P>(),
        &[
            ("width", offset_of!(P, width)),
            ("height", offset_of!(P, height)),
            ("half", offset_of!(P, half)),
            ("num_points", offset_of!(P, num_points)),
            ("min_disparity", offset_of!(P, min_disparity)),
            ("max_disparity", offset_of!(P, max_disparity)),
            ("max_ssd", offset_of!(P, max_ssd)),
            ("uniqueness", offset_of!(P, uniqueness)),
            ("lr_check", offset_of!(P, lr_check)),
            ("lr_tolerance", offset_of!(P, lr_tolerance)),
            ("_pad0", offset_of!(P, _pad)),
            ("_pad1", offset_of!(P, _pad) + 4),
        ],
    );
    type M = SsdMatch;
    assert_layout(
        &m,
        "SsdMatch",
        size_of::<M>(),
        &[
            ("disparity", offset_of!(M, disparity)),
            ("status", offset_of!(M, status)),
            ("cost", offset_of!(M, cost)),
            ("cost_prev", offset_of!(M, cost_prev)),
            ("cost_next", offset_of!(M, cost_next)),
            ("second", offset_of!(M, second)),
            ("lr_disparity", offset_of!(M, lr_disparity)),
            ("_pad", offset_of!(M, _pad)),
        ],
    );
    assert_eq!(entry_points(&m), ["match_points"]);
    assert_eq!(size_of::<aerograsp::fallback::epipolar_ssd::SsdPoint>(), 8);
}

#[test]
fn rectify_shader_matches_rust() {
    let m = module("rectify");
    type P = RemapParams;
    assert_layout(
        &m,
        "RemapParams",
        size_of::<P>(),
        &[
            ("src_width", offset_of!(P, src_width)),
            ("src_height", offset_of!(P, src_height)),
            ("dst_width", offset_of!(P, dst_width)),
            ("dst_height", offset_of!(P, dst_height)),
        ],
    );
}

#[test]
fn voxelize_shader_matches_rust() {
    use aerograsp::fallback::voxelize::{VoxelParams, VoxelSlot, VoxelState};
    let m = module("voxelize");
    type P = VoxelParams;
    assert_layout(
        &m,
        "VoxelParams",
        size_of::<P>(),
        &[
            ("num_points", offset_of!(P, num_points)),
            ("inv_quantum", offset_of!(P, inv_quantum)),
            ("table_mask", offset_of!(P, table_mask)),
            ("_pad", offset_of!(P, _pad)),
        ],
    );
    type S = VoxelState;
    assert_layout(
        &m,
        "VoxelState",
        size_of::<S>(),
        &[
            ("min_x", offset_of!(S, min_key)),
            ("min_y", offset_of!(S, min_key) + 4),
            ("min_z", offset_of!(S, min_key) + 8),
            ("error", offset_of!(S, error)),
            ("max_x", offset_of!(S, max_key)),
            ("max_y", offset_of!(S, max_key) + 4),
            ("max_z", offset_of!(S, max_key) + 8),
            ("voxels", offset_of!(S, voxels)),
        ],
    );
    type V = VoxelSlot;
    let slot = [
        ("key", offset_of!(V, key)),
        ("count", offset_of!(V, count)),
        ("sum_x", offset_of!(V, sum)),
        ("sum_y", offset_of!(V, sum) + 4),
        ("sum_z", offset_of!(V, sum) + 8),
    ];
    assert_layout(&m, "VoxelSlot", size_of::<V>(), &slot);
    assert_layout(&m, "VoxelRecord", size_of::<V>(), &slot);
    assert_eq!(entry_points(&m), ["clear", "quantize", "insert", "compact"]);
}

#[test]
fn tcvf_shader_matches_rust() {
    use aerograsp::fallback::tcvf::TcvfParams;
    let m = module("tcvf");
    type P = TcvfParams;
    assert_layout(
        &m,
        "TcvfParams",
        size_of::<P>(),
        &[
            ("origin_x", offset_of!(P, origin)),
            ("origin_y", offset_of!(P, origin) + 4),
            ("origin_z", offset_of!(P, origin) + 8),
            ("num_clouds", offset_of!(P, num_clouds)),
            ("dim_x", offset_of!(P, dims)),
            ("dim_y", offset_of!(P, dims) + 4),
            ("dim_z", offset_of!(P, dims) + 8),
            ("words_per_cloud", offset_of!(P, words_per_cloud)),
            ("num_voxels", offset_of!(P, num_voxels)),
            ("smallest_offset", offset_of!(P, smallest_offset)),
            ("smallest_len", offset_of!(P, smallest_len)),
            ("_pad", offset_of!(P, _pad)),
        ],
    );
    assert_eq!(entry_points(&m), ["clear", "mark", "test_all"]);
}

#[test]
fn icp_nn_shader_matches_rust() {
    use aerograsp::fallback::icp_nn::IcpNnParams;
    let m = module("icp_nn");
    type P = IcpNnParams;
    assert_layout(
        &m,
        "IcpNnParams",
        size_of::<P>(),
        &[
            ("row0", offset_of!(P, transform)),
            ("row1", offset_of!(P, transform) + 16),
            ("row2", offset_of!(P, transform) + 32),
            ("origin_x", offset_of!(P, origin)),
            ("origin_y", offset_of!(P, origin) + 4),
            ("origin_z", offset_of!(P, origin) + 8),
            ("inv_cell", offset_of!(P, inv_cell)),
            ("dim_x", offset_of!(P, dims)),
            ("dim_y", offset_of!(P, dims) + 4),
            ("dim_z", offset_of!(P, dims) + 8),
            ("num_source", offset_of!(P, num_source)),
            ("max_dist2", offset_of!(P, max_dist2)),
            ("cell", offset_of!(P, cell)),
            ("max_shell", offset_of!(P, max_shell)),
            ("budget", offset_of!(P, budget)),
        ],
    );
    type S = aerograsp::fallback::icp_nn::NnState;
    assert_layout(
        &m,
        "NnState",
        size_of::<S>(),
        &[
            ("r", offset_of!(S, r)),
            ("dx", offset_of!(S, dx)),
            ("dy", offset_of!(S, dy)),
            ("dz", offset_of!(S, dz)),
            ("j", offset_of!(S, j)),
            ("end", offset_of!(S, end)),
            ("best", offset_of!(S, best)),
            ("best_d", offset_of!(S, best_d)),
        ],
    );
    assert_eq!(entry_points(&m), ["begin", "resume"]);
}

#[test]
fn icp_fit_shader_matches_rust() {
    use aerograsp::fallback::icp_fit::{self as fit, sum, FitState, IcpFitParams};
    let m = module("icp_fit");
    type P = IcpFitParams;
    assert_layout(
        &m,
        "IcpFitParams",
        size_of::<P>(),
        &[
            ("row0", offset_of!(P, transform)),
            ("row1", offset_of!(P, transform) + 16),
            ("row2", offset_of!(P, transform) + 32),
            ("factor2", offset_of!(P, factor2)),
            ("use_median", offset_of!(P, use_median)),
            ("num_source", offset_of!(P, num_source)),
            ("pad", offset_of!(P, pad)),
        ],
    );
    type S = FitState;
    assert_layout(
        &m,
        "FitState",
        size_of::<S>(),
        &[
            ("round", offset_of!(S, round)),
            ("prefix", offset_of!(S, prefix)),
            ("rank", offset_of!(S, rank)),
            ("found", offset_of!(S, found)),
            ("keep", offset_of!(S, keep)),
            ("centre_x", offset_of!(S, centre)),
            ("centre_y", offset_of!(S, centre) + 4),
            ("centre_z", offset_of!(S, centre) + 8),
            ("scale_a", offset_of!(S, scale_a)),
            ("scale_r", offset_of!(S, scale_r)),
            ("pad0", offset_of!(S, pad)),
            ("pad1", offset_of!(S, pad) + 4),
        ],
    );
    for (name, v) in [
        ("NUM_SUMS", fit::NUM_SUMS),
        ("GROUP", fit::GROUP as usize),
        ("BINS", fit::BINS),
        ("ROUNDS", fit::ROUNDS as usize),
        ("BOUND_WORDS", fit::BOUND_WORDS),
        ("KEPT", sum::KEPT),
        ("R", sum::R),
        ("OFF", sum::OFF),
        ("R_OFF", sum::R_OFF),
        ("A", sum::A),
        ("AA", sum::AA),
        ("AR", sum::AR),
        ("FOUND", sum::FOUND),
    ] {
        assert_eq!(const_u32(&m, name) as usize, v, "{name}");
    }
    assert_eq!(
        entry_points(&m),
        [
            "reset",
            "histogram",
            "pick",
            "bound",
            "frame",
            "sums",
            "total"
        ]
    );
}

#[test]
fn every_shader_file_is_checked() {
    let dir = format!("{}/shaders", env!("CARGO_MANIFEST_DIR"));
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(
        names,
        [
            "epipolar_ssd.wgsl",
            "icp_fit.wgsl",
            "icp_nn.wgsl",
            "rectify.wgsl",
            "shi_tomasi.wgsl",
            "tcvf.wgsl",
            "voxelize.wgsl"
        ]
    );
}
