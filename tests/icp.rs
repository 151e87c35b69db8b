//! ICP on the real clouds moved by known rigid transforms: recovery within 1 mm and 0.1°, and
//! rejection with the reason.

mod common;

use aerograsp::geometry::rigid::{rotation_deg, translation};
use aerograsp::stages::icp::{align, IcpParams, Rejected, Rejection};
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
fn recovers_known_transforms_within_1mm_and_a_tenth_of_a_degree() {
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
                rejection: Rejection::NONE,
            };
            let r = align_cpu(&source, &map, &Matrix4::identity(), &params).unwrap();
            let err = r.transform * truth.try_inverse().unwrap();
            let (dt, dr) = (translation(&err) / unit, rotation_deg(&err));
            println!("{file} {deg}° about {axis:?}: error {dt:.4} mm {dr:.5}°, fitness {:.3e}, {} iterations, converged {}", r.fitness, r.iterations, r.converged);
            assert!(dt < 1.0 && dr < 0.1, "{file}: {dt} mm {dr}°");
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
        rejection: Rejection::NONE,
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
