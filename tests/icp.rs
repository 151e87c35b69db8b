//! ICP on the real clouds moved by known rigid transforms: recovery within 1 mm and 0.1°, and
//! rejection with the reason.

mod common;

use aerograsp::geometry::rigid::{rotation_deg, translation};
use aerograsp::stages::icp::{align, IcpMode, IcpParams, Rejected, Rejection};
use aerograsp::{Backend, Engine};

/// ICP on the CPU backend.
fn align_cpu(
    source: &[[f32; 3]],
    map: &[[f32; 3]],
    init: &Matrix4<f64>,
    params: &IcpParams,
) -> aerograsp::Result<aerograsp::stages::icp::IcpResult> {
    align(&mut Engine::new(Backend::Cpu)?, source, map, init, params)
}
use nalgebra::Matrix4;

/// (cloud, millimetres per unit, max correspondence distance in cloud units)
const CLOUDS: [(&str, f64, f64); 2] = [
    ("clouds/bunny.ply", 1000.0, 0.05),
    ("clouds/parasaurolophus_6700.ply", 1.0, 50.0),
];

#[test]
fn recovers_known_transforms_within_a_ten_thousandth_of_a_millimetre_and_degree() {
    for (file, mm_per_unit, max_corr) in CLOUDS {
        let map = common::ply_xyz(file);
        let unit = 1.0 / mm_per_unit; // 1 mm in cloud units
        for (axis, deg, t_mm) in [
            ([1.0, 2.0, 3.0], 10.0, [20.0, -10.0, 15.0]),
            ([0.0, 0.0, 1.0], 5.0, [-10.0, 5.0, 0.0]),
            ([1.0, -1.0, 0.5], 8.0, [0.0, 15.0, -10.0]),
        ] {
            let truth = common::rigid(axis, deg, t_mm.map(|v| v * unit));
            // The source is the map moved by the inverse of `truth`: aligning it back is `truth`.
            let source = common::apply(&truth.try_inverse().unwrap(), &map);
            let params = IcpParams {
                max_correspondence: max_corr,
                iterations: 100,
                epsilon: 1e-12 * unit * unit,
                rotation_epsilon: 1e-5,
                rejection: Rejection::NONE,
                mode: IcpMode::Rigid,
                median_factor: None,
            };
            let r = align_cpu(&source, &map, &Matrix4::identity(), &params).unwrap();
            let err = r.transform * truth.try_inverse().unwrap();
            let (dt, dr) = (translation(&err) / unit, rotation_deg(&err));
            println!("{file} {deg}° about {axis:?}: error {dt:.3e} mm {dr:.3e}°, fitness {:.3e}, {} iterations, converged {}", r.fitness, r.iterations, r.converged);
            // README: the measured error is below 1e-4 mm and 1e-4°.
            assert!(dt < 1e-4 && dr < 1e-4, "{file}: {dt} mm {dr}°");
            assert!(
                r.converged,
                "{file}: not converged in {} iterations",
                r.iterations
            );
            assert!(r.rejected.is_none());
        }
    }
}

#[test]
fn results_outside_the_thresholds_are_rejected_with_the_reason() {
    let map = common::ply_xyz("clouds/bunny.ply");
    let truth = common::rigid([0.0, 0.0, 1.0], 8.0, [0.03, 0.0, 0.0]);
    let source = common::apply(&truth.try_inverse().unwrap(), &map);
    let base = IcpParams {
        max_correspondence: 0.05,
        iterations: 100,
        epsilon: 1e-14,
        rotation_epsilon: 1e-5,
        rejection: Rejection::NONE,
        mode: IcpMode::Rigid,
        median_factor: None,
    };
    let ok = align_cpu(&source, &map, &Matrix4::identity(), &base).unwrap();
    assert!(ok.rejected.is_none());
    let t = IcpParams {
        rejection: Rejection {
            max_translation: 0.01,
            ..Rejection::NONE
        },
        ..base
    };
    assert!(matches!(
        align_cpu(&source, &map, &Matrix4::identity(), &t)
            .unwrap()
            .rejected,
        Some(Rejected::Translation { .. })
    ));
    let r = IcpParams {
        rejection: Rejection {
            max_rotation_deg: 5.0,
            ..Rejection::NONE
        },
        ..base
    };
    assert!(matches!(
        align_cpu(&source, &map, &Matrix4::identity(), &r)
            .unwrap()
            .rejected,
        Some(Rejected::Rotation { .. })
    ));
    let f = IcpParams {
        rejection: Rejection {
            max_fitness: ok.fitness / 10.0,
            ..Rejection::NONE
        },
        ..base
    };
    assert!(matches!(
        align_cpu(&source, &map, &Matrix4::identity(), &f)
            .unwrap()
            .rejected,
        Some(Rejected::Fitness { .. })
    ));
    // Clouds a metre apart have no correspondences.
    let far = common::apply(&common::rigid([0.0, 0.0, 1.0], 0.0, [1.0, 0.0, 0.0]), &map);
    assert_eq!(
        align_cpu(&far, &map, &Matrix4::identity(), &base)
            .unwrap()
            .rejected,
        Some(Rejected::NoCorrespondences)
    );
    // Relative to a guess: the same motion is accepted when the guess is close to it.
    let near_guess = common::rigid([0.0, 0.0, 1.0], 7.0, [0.025, 0.0, 0.0]);
    let g = align_cpu(&source, &map, &near_guess, &t).unwrap();
    assert!(g.rejected.is_none(), "{:?}", g.rejected);
}

/// `key:` followed by a 4x4 matrix, or `key: value`, from an ICP oracle file.
fn oracle(rel: &str) -> std::collections::HashMap<String, Vec<f64>> {
    let text = std::fs::read_to_string(common::data(rel)).unwrap();
    let mut out = std::collections::HashMap::new();
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    while let Some(l) = lines.next() {
        let (key, value) = l.split_once(':').unwrap();
        let value = value.trim();
        let numbers: Vec<f64> = if value.is_empty() {
            (0..4)
                .flat_map(|_| {
                    let row = lines.next().unwrap();
                    row.split_whitespace()
                        .map(|v| v.parse::<f64>().unwrap())
                        .collect::<Vec<_>>()
                })
                .collect()
        } else {
            vec![value.parse().unwrap()]
        };
        out.insert(key.to_string(), numbers);
    }
    out
}

/// The peers' ICP on the same clouds (tests/data/clouds/icp_*.txt: PCL's `pcl_icp` and Open3D's
/// `registration_icp`, point-to-point, 50 iterations): our result is the expected transform as
/// closely as theirs, within 1e-4 mm and 1e-4°, and the peers' own results agree with it.
#[test]
fn matches_pcl_and_open3d_on_their_oracle_runs() {
    use aerograsp::formats::cloud::read_cloud;
    for (name, target, unit, max_corr) in [
        ("bunny", "clouds/bunny.ply", 1e-3, 0.05),
        (
            "parasaurolophus",
            "clouds/parasaurolophus_6700.ply",
            1.0,
            50.0,
        ),
    ] {
        let o = oracle(&format!("clouds/icp_{name}.txt"));
        let m = |k: &str| Matrix4::from_row_slice(&o[k]);
        let expected = m("T_expected");
        // The oracle prints 9 significant digits.
        assert!((expected * m("T_true") - Matrix4::identity()).abs().max() < 1e-6);
        let source = read_cloud(&common::data(&format!("clouds/icp_{name}_source.pcd")))
            .unwrap()
            .points;
        let map = common::ply_xyz(target);
        let params = IcpParams {
            max_correspondence: max_corr,
            iterations: 50,
            epsilon: 1e-14 * unit * unit,
            rotation_epsilon: 1e-5,
            rejection: Rejection::NONE,
            mode: IcpMode::Rigid,
            median_factor: None,
        };
        let r = align_cpu(&source, &map, &Matrix4::identity(), &params).unwrap();
        // Rotation error through a quaternion (2·atan2(|v|, w)): well conditioned for small
        // angles, unlike acos of the trace on matrices printed to 9 digits.
        let err = |t: &Matrix4<f64>| {
            let d = t * expected.try_inverse().unwrap();
            let r = nalgebra::Rotation3::from_matrix(&d.fixed_view::<3, 3>(0, 0).into_owned());
            let q = nalgebra::UnitQuaternion::from_rotation_matrix(&r);
            (translation(&d) / unit, q.angle().to_degrees())
        };
        let ours = err(&r.transform);
        let pcl = err(&m("pcl_T"));
        let open3d = err(&m("open3d_T"));
        println!("{name}: ours {ours:?}, PCL {pcl:?}, Open3D {open3d:?} (units mm, degrees)");
        assert!(r.converged, "{name}");
        assert!(ours.0 < 1e-4 && ours.1 < 1e-4, "{name}: {ours:?}");
        // The oracles are what they say: the peers found the same transform.
        assert!(pcl.0 < 1e-3 && pcl.1 < 1e-4 && open3d.0 < 1e-3 && open3d.1 < 1e-4);
        assert_eq!(r.correspondences, source.len());
    }
}

#[test]
fn translation_only_keeps_the_guess_rotation_and_recovers_the_offset() {
    let map = common::ply_xyz("clouds/bunny.ply");
    // The truth turns by 3° and moves by 2 cm; the guess has the right rotation and no move.
    let rotation = common::rigid([0.3, 1.0, 0.2], 3.0, [0.0, 0.0, 0.0]);
    let truth = common::rigid([0.3, 1.0, 0.2], 3.0, [0.02, -0.01, 0.005]);
    let source = common::apply(&truth.try_inverse().unwrap(), &map);
    let params = IcpParams {
        max_correspondence: 0.05,
        iterations: 100,
        epsilon: 1e-14,
        rotation_epsilon: 1e-5,
        rejection: Rejection::NONE,
        mode: IcpMode::TranslationOnly,
        median_factor: None,
    };
    let r = align_cpu(&source, &map, &rotation, &params).unwrap();
    let rot = r.transform.fixed_view::<3, 3>(0, 0) - rotation.fixed_view::<3, 3>(0, 0);
    assert!(rot.amax() < 1e-12, "the rotation moved by {}", rot.amax());
    let err = (r.transform.fixed_view::<3, 1>(0, 3) - truth.fixed_view::<3, 1>(0, 3)).norm();
    assert!(err < 1e-4, "translation off by {err} m");
    assert!(r.converged);
    // From a guess with the wrong rotation the rotation still stays exactly the guess's.
    let r = align_cpu(&source, &map, &Matrix4::identity(), &params).unwrap();
    assert_eq!(
        r.transform.fixed_view::<3, 3>(0, 0),
        Matrix4::<f64>::identity().fixed_view::<3, 3>(0, 0)
    );
}

#[test]
fn the_translation_threshold_measures_the_camera_not_the_world_origin() {
    // A cloud 3 m from the origin: a guess turned by 1° about the origin would move the origin
    // by nothing but the cloud's frame by 5 cm; the threshold is on where the cloud's own origin
    // (the camera) lands.
    let map = common::ply_xyz("clouds/bunny.ply");
    let far = common::rigid([0.0, 0.0, 1.0], 0.0, [3.0, 0.0, 0.0]);
    let map_far = common::apply(&far, &map);
    let truth = far * common::rigid([0.0, 0.0, 1.0], 0.0, [0.01, 0.0, 0.0]);
    let source = common::apply(&truth.try_inverse().unwrap(), &map_far);
    let params = IcpParams {
        max_correspondence: 0.05,
        iterations: 100,
        epsilon: 1e-14,
        rotation_epsilon: 1e-5,
        rejection: Rejection {
            max_translation: 0.015,
            ..Rejection::NONE
        },
        mode: IcpMode::TranslationOnly,
        median_factor: None,
    };
    let r = align_cpu(&source, &map_far, &far, &params).unwrap();
    assert_eq!(r.rejected, None, "moved 1 cm, threshold 1.5 cm");
    let tight = IcpParams {
        rejection: Rejection {
            max_translation: 0.005,
            ..Rejection::NONE
        },
        ..params
    };
    let r = align_cpu(&source, &map_far, &far, &tight).unwrap();
    assert!(
        matches!(r.rejected, Some(Rejected::Translation { distance, .. }) if (distance - 0.01).abs() < 1e-4),
        "{:?}",
        r.rejected
    );
}

/// A floor (z = 0, 5 mm grid over 0.6 m) with an object standing on it: a 4 x 3 x 4 lattice of
/// points 3 cm apart, as the sparse corners of a box (unambiguous for shifts below 1.5 cm).
fn floor_and_box(with_box: bool) -> Vec<[f32; 3]> {
    let mut pts = Vec::new();
    for i in 0..120 {
        for j in 0..120 {
            pts.push([i as f32 * 0.005 - 0.3, j as f32 * 0.005 - 0.3, 0.0]);
        }
    }
    if with_box {
        for i in 0..4 {
            for j in 0..3 {
                for k in 0..4 {
                    pts.push([i as f32 * 0.03, j as f32 * 0.03, 0.02 + k as f32 * 0.03]);
                }
            }
        }
    }
    pts
}

#[test]
fn over_a_known_floor_the_plane_holds_height_and_the_objects_the_rest() {
    let truth = Matrix4::new_translation(&nalgebra::Vector3::new(0.008, -0.006, 0.004));
    let params = IcpParams {
        max_correspondence: 0.05,
        iterations: 100,
        epsilon: 1e-14,
        rotation_epsilon: 1e-5,
        rejection: Rejection::NONE,
        mode: IcpMode::TranslationOnPlane {
            normal: [0.0, 0.0, 1.0],
            offset: 0.0,
            band: 0.002,
        },
        median_factor: None,
    };
    let offset = |r: &aerograsp::stages::icp::IcpResult| {
        [
            r.transform[(0, 3)],
            r.transform[(1, 3)],
            r.transform[(2, 3)],
        ]
    };
    let scene = floor_and_box(true);
    let source = common::apply(&truth.try_inverse().unwrap(), &scene);
    let r = align_cpu(&source, &scene, &Matrix4::identity(), &params).unwrap();
    assert_eq!(r.rejected, None);
    for (got, want) in offset(&r).iter().zip([0.008, -0.006, 0.004]) {
        assert!((got - want).abs() < 1e-4, "{:?}", offset(&r));
    }
    // Point-to-point on the same scene: the floor's 14,400 points outvote the object's 48 and
    // the cloud stays near the guess along the floor.
    let plain = IcpParams {
        mode: IcpMode::TranslationOnly,
        ..params
    };
    let p = align_cpu(&source, &scene, &Matrix4::identity(), &plain).unwrap();
    let along = (offset(&p)[0] - 0.008).hypot(offset(&p)[1] + 0.006);
    assert!(along > 0.005, "point-to-point recovered {:?}", offset(&p));
    // The floor alone: the height is found, the rest stays at the guess exactly.
    let floor = floor_and_box(false);
    let source = common::apply(&truth.try_inverse().unwrap(), &floor);
    let r = align_cpu(&source, &floor, &Matrix4::identity(), &params).unwrap();
    let [x, y, z] = offset(&r);
    assert_eq!((x, y), (0.0, 0.0));
    assert!((z - 0.004).abs() < 1e-6, "{z}");
    // A plane that is no plane is an error, not a silent point-to-point run.
    for mode in [
        IcpMode::TranslationOnPlane {
            normal: [0.0, 0.0, 2.0],
            offset: 0.0,
            band: 0.002,
        },
        IcpMode::TranslationOnPlane {
            normal: [0.0, 0.0, 1.0],
            offset: f64::NAN,
            band: 0.002,
        },
        IcpMode::TranslationOnPlane {
            normal: [0.0, 0.0, 1.0],
            offset: 0.0,
            band: -1.0,
        },
    ] {
        let e = align_cpu(
            &source,
            &floor,
            &Matrix4::identity(),
            &IcpParams { mode, ..params },
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("plane"), "{e}");
    }
}

#[test]
fn the_default_rotation_epsilon_goes_on_where_pcls_threshold_stops() {
    // A tiny translation epsilon: the rotation criterion decides. PCL's cos >= 0.99999 stops
    // while the steps still turn by up to 0.26 degrees; the default goes on and lands five
    // times closer to where the iterations lead.
    // Two disjoint halves of the scan: no exact correspondences, a slow last approach.
    let all = common::ply_xyz("clouds/bunny.ply");
    let map: Vec<[f32; 3]> = all.iter().step_by(2).copied().collect();
    let half: Vec<[f32; 3]> = all.iter().skip(1).step_by(2).copied().collect();
    let truth = common::rigid([1.0, 2.0, 3.0], 6.0, [0.01, -0.005, 0.008]);
    let source = common::apply(&truth.try_inverse().unwrap(), &half);
    let run = |rotation_epsilon: f64, iterations: usize| {
        let p = IcpParams {
            max_correspondence: 0.05,
            iterations,
            epsilon: 1e-10,
            rotation_epsilon,
            rejection: Rejection::NONE,
            mode: IcpMode::Rigid,
            median_factor: None,
        };
        align_cpu(&source, &map, &Matrix4::identity(), &p).unwrap()
    };
    // Where the iterations lead: 500 of them without the rotation criterion.
    let limit = run(0.0, 500).transform;
    let off = |t: &Matrix4<f64>| {
        let d = t * limit.try_inverse().unwrap();
        let cos = 0.5 * (d[(0, 0)] + d[(1, 1)] + d[(2, 2)] - 1.0);
        cos.clamp(-1.0, 1.0).acos().to_degrees()
    };
    let pcl = run(1e-5, 500);
    let ours = run(aerograsp::stages::icp::DEFAULT_ROTATION_EPSILON, 500);
    assert!(pcl.converged && ours.converged);
    assert!(
        ours.iterations > pcl.iterations,
        "{} vs {}",
        ours.iterations,
        pcl.iterations
    );
    let (e_pcl, e_ours) = (off(&pcl.transform), off(&ours.transform));
    assert!(
        e_ours < 0.2 * e_pcl && e_pcl > 0.01,
        "{e_ours} vs {e_pcl} degrees"
    );
    for bad in [-1e-9, f64::NAN, f64::INFINITY] {
        let p = IcpParams {
            rotation_epsilon: bad,
            ..IcpParams::default()
        };
        let e = align_cpu(&source, &map, &Matrix4::identity(), &p).unwrap_err();
        assert!(e.to_string().contains("rotation_epsilon"), "{e}");
        let p = IcpParams {
            epsilon: bad,
            ..IcpParams::default()
        };
        let e = align_cpu(&source, &map, &Matrix4::identity(), &p).unwrap_err();
        assert!(e.to_string().contains("epsilon"), "{e}");
    }
}

/// Epsilon 0 runs every iteration (what a timing against the peers' 30 iterations needs); a
/// positive epsilon below what `f32` placement resolves stops once the steps are rounding
/// (the parasaurolophus, in mm about 100 mm from the origin, wanders by ~1e-5 mm there).
#[test]
fn epsilon_zero_runs_every_iteration_and_a_tiny_one_stops_at_the_f32_floor() {
    let map = common::ply_xyz("clouds/parasaurolophus_6700.ply");
    let truth = common::rigid([1.0, 2.0, 3.0], 10.0, [20.0, -10.0, 15.0]);
    let source = common::apply(&truth.try_inverse().unwrap(), &map);
    let run = |epsilon: f64| {
        let params = IcpParams {
            max_correspondence: 50.0,
            iterations: 60,
            epsilon,
            rotation_epsilon: 0.0,
            rejection: Rejection::NONE,
            mode: IcpMode::Rigid,
            median_factor: None,
        };
        align_cpu(&source, &map, &Matrix4::identity(), &params).unwrap()
    };
    let all = run(0.0);
    assert_eq!((all.iterations, all.converged), (60, false));
    let floor = run(1e-300);
    assert!(floor.converged && floor.iterations < 60, "{floor:?}");
    let err = floor.transform * truth.try_inverse().unwrap();
    assert!(translation(&err) < 1e-4, "{}", translation(&err));
}

/// What a review found of the first fixed-point sums: one map point 2.5 km away that matches
/// nothing, or a correspondence distance of 1000 m over a 15 cm bunny, made the sums too coarse
/// (40° off, "converged"). The sums are now relative to the kept pairs: the same answer.
#[test]
fn a_far_unmatched_map_point_or_a_huge_distance_changes_nothing() {
    let map = common::ply_xyz("clouds/bunny.ply");
    let truth = common::rigid([1.0, 2.0, 3.0], 10.0, [0.02, -0.01, 0.015]);
    let source = common::apply(&truth.try_inverse().unwrap(), &map);
    let params = |max_correspondence: f64| IcpParams {
        max_correspondence,
        iterations: 100,
        epsilon: 1e-18,
        rotation_epsilon: 1e-5,
        rejection: Rejection::NONE,
        mode: IcpMode::Rigid,
        median_factor: None,
    };
    let mut far = map.clone();
    far.push([2500.0; 3]);
    for (name, target, max) in [
        ("plain", &map, 0.05),
        ("a far point", &far, 0.05),
        ("max 1000", &map, 1000.0),
    ] {
        let r = align_cpu(&source, target, &Matrix4::identity(), &params(max)).unwrap();
        let err = r.transform * truth.try_inverse().unwrap();
        let (dt, dr) = (translation(&err) * 1000.0, rotation_deg(&err));
        assert!(
            dt < 1e-4 && dr < 1e-4 && r.converged,
            "{name}: {dt} mm {dr}°, {r:?}"
        );
    }
}

/// Maps that f32 cannot resolve are refused, naming why: one 1e6 m from the origin at a 0.1 m
/// distance (coordinates 6 cm apart there: a review saw 68° off, "converged"), and one 1e-17
/// wide (squared distances below the smallest normal f32). Every correspondence dropped by the
/// median rejection says so.
#[test]
fn unresolvable_maps_are_refused_and_an_empty_median_says_so() {
    let map = common::ply_xyz("clouds/bunny.ply");
    let params = IcpParams {
        max_correspondence: 0.1,
        ..IcpParams::default()
    };
    let far: Vec<[f32; 3]> = map.iter().map(|p| [p[0] + 1e6, p[1], p[2]]).collect();
    let e = align_cpu(&far, &far, &Matrix4::identity(), &params)
        .unwrap_err()
        .to_string();
    assert!(e.contains("reaches") && e.contains("2^20"), "{e}");
    // 1e5 m away is still resolved.
    let near: Vec<[f32; 3]> = map.iter().map(|p| [p[0] + 1e5, p[1], p[2]]).collect();
    assert!(align_cpu(&near, &near, &Matrix4::identity(), &params).is_ok());
    let tiny: Vec<[f32; 3]> = map.iter().map(|p| p.map(|v| v * 1e-16)).collect();
    let tiny_params = IcpParams {
        max_correspondence: 1e-18,
        ..params
    };
    let e = align_cpu(&tiny, &tiny, &Matrix4::identity(), &tiny_params)
        .unwrap_err()
        .to_string();
    assert!(e.contains("map spans") && e.contains("2^-50"), "{e}");
    let source = common::apply(&common::rigid([0.0, 0.0, 1.0], 2.0, [0.01, 0.0, 0.0]), &map);
    let median = IcpParams {
        median_factor: Some(1e-30),
        ..params
    };
    let r = align_cpu(&source, &map, &Matrix4::identity(), &median).unwrap();
    assert_eq!(r.rejected, Some(Rejected::TooFewCorrespondences(0)));
    assert_eq!(
        r.rejected.unwrap().to_string(),
        "no correspondence kept by the median rejection"
    );
}
