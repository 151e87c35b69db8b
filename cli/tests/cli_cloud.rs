//! The point-cloud commands of the `aerograsp` binary on the real clouds.

#[path = "../../tests/common/mod.rs"]
mod common;

use std::path::PathBuf;
use std::process::{Command, Output};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_aerograsp"))
        .env_remove("AEROGRASP_BACKEND")
        .args(args)
        .output()
        .unwrap()
}

fn data(rel: &str) -> String {
    common::data(rel).to_string_lossy().into_owned()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aerograsp-cli-cloud-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn stdout(out: &Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone()).unwrap()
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
    let err = got * truth;
    assert!(
        aerograsp::geometry::rigid::translation(&err) < 1e-3
            && aerograsp::geometry::rigid::rotation_deg(&err) < 0.1,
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
    assert!(n.abs_diff(pcl) as f64 <= 0.01 * pcl as f64, "{n} vs {pcl}");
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
