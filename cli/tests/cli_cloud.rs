//! The point-cloud commands of the `aerograsp` binary on the real clouds.

#[path = "../../tests/common/mod.rs"]
mod common;
mod support;

use std::path::PathBuf;
use support::{run, stdout};

fn data(rel: &str) -> String {
    common::data(rel).to_string_lossy().into_owned()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aerograsp-cli-cloud-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

/// The `# key: value` header line of an oracle file.
fn oracle_value(rel: &str, key: &str) -> String {
    let text = std::fs::read_to_string(common::data(rel)).unwrap();
    text.lines()
        .find_map(|l| {
            l.strip_prefix(&format!("# {key}:"))
                .map(|v| v.trim().to_string())
        })
        .unwrap()
}

#[test]
fn voxel_writes_as_many_points_as_pcl() {
    let out = tmp("bunny_voxels.pcd");
    let text = stdout(&run(&[
        "voxel",
        &data("clouds/bunny.ply"),
        out.to_str().unwrap(),
        "--leaf",
        "0.005",
        "--backend",
        "cpu",
    ]));
    let pcl: usize = oracle_value("clouds/voxel_bunny_leaf0.005.txt", "count")
        .parse()
        .unwrap();
    assert_eq!(text.trim(), format!("voxels {pcl}"));
    assert_eq!(
        aerograsp::formats::cloud::read_cloud(&out).unwrap().len(),
        pcl
    );
}

#[test]
fn outliers_keep_what_pcl_keeps() {
    let out = tmp("bunny_sor.ply");
    let text = stdout(&run(&[
        "outliers",
        &data("clouds/bunny.ply"),
        out.to_str().unwrap(),
        "--mean-k",
        "20",
        "--std-dev",
        "2.0",
    ]));
    let kept = oracle_value("clouds/sor_bunny_k20_s2.0.txt", "kept");
    let removed = oracle_value("clouds/sor_bunny_k20_s2.0.txt", "removed");
    assert_eq!(text, format!("kept {kept}\nremoved {removed}\n"));
}

#[test]
fn icp_prints_the_transform_and_recovers_pcls_case() {
    // icp_bunny_source.pcd is the bunny moved by T_true (10° about (1,2,3), (0.02, -0.01, 0.015) m).
    let text = stdout(&run(&[
        "icp",
        &data("clouds/icp_bunny_source.pcd"),
        &data("clouds/bunny.ply"),
        "--max-correspondence",
        "0.05",
        "--iterations",
        "50",
        "--backend",
        "cpu",
    ]));
    let lines: Vec<&str> = text.lines().collect();
    let m: Vec<f64> = lines[0].split(' ').map(|v| v.parse().unwrap()).collect();
    assert_eq!(m.len(), 16);
    let got = nalgebra::Matrix4::from_row_slice(&m);
    let truth = common::rigid([1.0, 2.0, 3.0], 10.0, [0.02, -0.01, 0.015]);
    // Printed with 9 decimals: within 1e-4 mm and, through a quaternion, 1e-4 degrees.
    let err = got * truth;
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix(
        &err.fixed_view::<3, 3>(0, 0).into_owned(),
    ));
    assert!(
        aerograsp::geometry::rigid::translation(&err) < 1e-7 && q.angle().to_degrees() < 1e-4,
        "{got}"
    );
    assert!(lines[1].starts_with("fitness "));
    assert!(lines[2].starts_with("iterations "));
    assert_eq!(lines[3], "converged true");
    assert_eq!(lines.len(), 4);
    // With a tight translation limit the result is rejected, and says why.
    let text = stdout(&run(&[
        "icp",
        &data("clouds/icp_bunny_source.pcd"),
        &data("clouds/bunny.ply"),
        "--max-correspondence",
        "0.05",
        "--max-translation",
        "0.001",
        "--backend",
        "cpu",
    ]));
    assert!(
        text.lines()
            .last()
            .unwrap()
            .starts_with("rejected translation"),
        "{text}"
    );
}

#[test]
fn plane_then_cluster_finds_the_three_bunnies() {
    let off = tmp("scene_off_plane.ply");
    let inl = tmp("scene_plane.pcd");
    let text = stdout(&run(&[
        "plane",
        &data("clouds/scene.ply"),
        "--threshold",
        "0.01",
        "--inliers",
        inl.to_str().unwrap(),
        "--outliers",
        off.to_str().unwrap(),
    ]));
    let lines: Vec<&str> = text.lines().collect();
    let abcd: Vec<f64> = lines[0].split(' ').map(|v| v.parse().unwrap()).collect();
    assert_eq!(abcd.len(), 4);
    assert!(abcd[2].abs() > 0.9999, "{text}");
    let n: usize = lines[1].strip_prefix("inliers ").unwrap().parse().unwrap();
    let pcl: usize = oracle_value("clouds/scene_plane.txt", "inliers")
        .parse()
        .unwrap();
    assert!(
        n.abs_diff(pcl) * 400 <= pcl,
        "{n} vs {pcl}: more than 0.25 %"
    );
    assert_eq!(
        aerograsp::formats::cloud::read_cloud(&inl).unwrap().len(),
        n
    );

    let dir = tmp("clusters");
    let text = stdout(&run(&[
        "cluster",
        off.to_str().unwrap(),
        dir.to_str().unwrap(),
        "--tolerance",
        "0.035",
        "--min",
        "15",
        "--max",
        "5000",
    ]));
    let rows: Vec<Vec<f64>> = text
        .lines()
        .map(|l| l.split(' ').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert_eq!(rows.len(), 3);
    for (i, r) in rows.iter().enumerate() {
        assert_eq!(r[0] as usize, i);
        let file = dir.join(format!("cluster_{i:03}.ply"));
        assert_eq!(
            aerograsp::formats::cloud::read_cloud(&file).unwrap().len(),
            r[1] as usize
        );
    }
    assert!(rows.windows(2).all(|w| w[0][1] >= w[1][1]));
    // PCL's three bunnies (scene_clusters_tol0.035.txt), from PCL's own plane removal: ours
    // removed 12 more floor points, so each cluster may be up to 12 points smaller, and every
    // off-plane point is in a cluster.
    let pcl = [
        (1648, [0.298821064, 0.000149320657, 0.0739659813]),
        (1643, [-0.301153647, -0.299848212, 0.0741582051]),
        (1642, [-0.101179586, 0.35013364, 0.0741967727]),
    ];
    let off_len = aerograsp::formats::cloud::read_cloud(&off).unwrap().len();
    assert_eq!(rows.iter().map(|r| r[1] as usize).sum::<usize>(), off_len);
    for (r, (size, c)) in rows.iter().zip(pcl) {
        assert!(
            r[1] as usize <= size && r[1] as usize + 12 >= size,
            "{r:?} vs {size}"
        );
        for k in 0..3 {
            assert!((r[2 + k] - c[k]).abs() < 1e-3, "{r:?} vs {c:?}");
        }
    }
}

#[test]
fn plane_with_an_expected_normal_finds_the_plane_near_it() {
    // The scene's largest plane is the floor (normal z); expecting x within 10 degrees finds
    // another plane (a bunny's flank) whose normal is within 10 degrees of x.
    let floor = stdout(&run(&[
        "plane",
        &data("clouds/scene.ply"),
        "--normal",
        "0,0.1,1",
    ]));
    let side = stdout(&run(&[
        "plane",
        &data("clouds/scene.ply"),
        "--normal",
        "1,0,0",
        "--angle",
        "10",
    ]));
    let normal = |text: &str| -> [f64; 3] {
        let v: Vec<f64> = text
            .lines()
            .next()
            .unwrap()
            .split(' ')
            .map(|v| v.parse().unwrap())
            .collect();
        [v[0], v[1], v[2]]
    };
    let inliers = |text: &str| -> usize {
        text.lines()
            .nth(1)
            .unwrap()
            .strip_prefix("inliers ")
            .unwrap()
            .parse()
            .unwrap()
    };
    let angle = |n: [f64; 3], e: [f64; 3]| {
        let (dot, len) = (
            n[0] * e[0] + n[1] * e[1] + n[2] * e[2],
            (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt(),
        );
        (dot.abs() / len).acos().to_degrees()
    };
    assert!(angle(normal(&floor), [0.0, 0.1, 1.0]) < 10.0);
    assert!(angle(normal(&floor), [0.0, 0.0, 1.0]) < 0.05);
    assert!(angle(normal(&side), [1.0, 0.0, 0.0]) <= 10.0, "{side}");
    assert!(inliers(&side) < inliers(&floor) / 5, "{side} vs {floor}");
    // An angle no sampled plane meets is an error that says so, not a silent plane.
    let none = run(&[
        "plane",
        &data("clouds/scene.ply"),
        "--normal",
        "1,0,0",
        "--angle",
        "0",
    ]);
    assert!(!none.status.success());
    let err = String::from_utf8_lossy(&none.stderr);
    assert!(err.contains("within the angle tolerance"), "{err}");
}

#[test]
fn icp_starts_from_init_and_rejects_by_fitness_and_rotation() {
    let base = [
        "icp",
        &data("clouds/icp_bunny_source.pcd"),
        &data("clouds/bunny.ply"),
        "--max-correspondence",
        "0.05",
        "--backend",
        "cpu",
    ];
    let with = |extra: &[&str]| {
        let mut args = base.to_vec();
        args.extend_from_slice(extra);
        stdout(&run(&args))
    };
    // From the exact answer as the guess, ICP stops at once and moves nowhere.
    let truth = common::rigid([1.0, 2.0, 3.0], 10.0, [0.02, -0.01, 0.015]);
    let guess = truth.try_inverse().unwrap();
    let init: Vec<String> = (0..4)
        .flat_map(|i| (0..4).map(move |j| (i, j)))
        .map(|(i, j)| format!("{:.12}", guess[(i, j)]))
        .collect();
    let mut init_args = vec!["--init"];
    init_args.extend(init.iter().map(String::as_str));
    let text = with(&init_args);
    let iterations: usize = text
        .lines()
        .nth(2)
        .unwrap()
        .strip_prefix("iterations ")
        .unwrap()
        .parse()
        .unwrap();
    assert!(iterations <= 2, "{text}");
    // A fitness limit below what is reached, and a rotation limit below the 10 degrees moved.
    let text = with(&["--max-fitness", "1e-30"]);
    assert!(
        text.lines().last().unwrap().starts_with("rejected fitness"),
        "{text}"
    );
    let text = with(&["--max-rotation", "5"]);
    assert!(
        text.lines()
            .last()
            .unwrap()
            .starts_with("rejected rotation"),
        "{text}"
    );
    // Relative to a guess of the right motion, the same limit accepts.
    let mut args = vec!["--max-rotation", "5"];
    args.extend_from_slice(&init_args);
    let text = with(&args);
    assert_eq!(text.lines().count(), 4, "{text}");
}

#[test]
fn bad_cloud_files_are_one_clear_error() {
    let bad = tmp("broken.ply");
    std::fs::write(&bad, "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2 3\n4 five 6\n").unwrap();
    let out = tmp("never_written.ply");
    let r = run(&[
        "voxel",
        bad.to_str().unwrap(),
        out.to_str().unwrap(),
        "--backend",
        "cpu",
    ]);
    let err = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success());
    assert!(
        err.contains("broken.ply") && !err.contains("panicked"),
        "{err}"
    );
    assert!(!out.exists());
    let r = run(&[
        "voxel",
        &data("clouds/bunny.ply"),
        tmp("out.xyz").to_str().unwrap(),
    ]);
    assert!(!r.status.success());
    assert!(String::from_utf8_lossy(&r.stderr).contains("out.xyz"));
}
