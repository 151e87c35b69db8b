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
    common::scratch("aerograsp-cli-cloud").join(name)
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

// ---------------------------------------------------------------------------------------------
// Issue 12: robustness of the cloud commands

use support::assert_error;

fn ply(name: &str, points: &[[f32; 3]]) -> PathBuf {
    let p = tmp(name);
    aerograsp::formats::cloud::write_ply_ascii(
        &aerograsp::geometry::PointCloud::new(points.to_vec()),
        &p,
    )
    .unwrap();
    p
}

#[test]
fn icp_refuses_unrepresentable_grids_instead_of_panicking() {
    let src = data("clouds/icp_bunny_source.pcd");
    let out = run(&[
        "icp",
        &src,
        &data("clouds/bunny.pcd"),
        "--max-correspondence",
        "1e-21",
        "--backend",
        "cpu",
    ]);
    assert_error(
        &out,
        &["bunny.pcd", "max_correspondence", "1e-21", "1e-18..=1e18"],
    );
    for far in [1e19f32, 1e20, 3e38] {
        let t = ply(
            "far_target.ply",
            &[[0.0, 0.0, 0.0], [far, 0.0, 0.0], [0.0, 1.0, 0.0]],
        );
        let out = run(&["icp", &src, t.to_str().unwrap(), "--backend", "cpu"]);
        assert_error(&out, &["far_target.ply", "spans", "2^24"]);
    }
}

#[test]
fn cloud_options_are_checked_where_parsed_with_the_value_as_given() {
    let (src, tgt) = (
        data("clouds/icp_bunny_source.pcd"),
        data("clouds/bunny.pcd"),
    );
    let scene = data("clouds/scene.pcd");
    let out_ply = tmp("never.ply");
    let o = out_ply.to_str().unwrap();
    let mut init: Vec<&str> = "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1".split(' ').collect();
    init[0] = "nan";
    let cases: Vec<(Vec<&str>, &str, &str)> = vec![
        (
            [&["icp", &src, &tgt, "--init"][..], &init].concat(),
            "'nan'",
            "must be finite",
        ),
        (
            vec!["icp", &src, &tgt, "--max-rotation", "nan"],
            "'nan'",
            "must be finite",
        ),
        (
            vec!["icp", &src, &tgt, "--max-translation", "nan"],
            "'nan'",
            "must be finite",
        ),
        (
            vec!["icp", &src, &tgt, "--epsilon", "-1"],
            "'-1'",
            "must be >= 0",
        ),
        (
            vec!["icp", &src, &tgt, "--max-correspondence", "-1"],
            "'-1'",
            "must be > 0",
        ),
        (
            vec!["voxel", &tgt, o, "--leaf", "-1"],
            "'-1'",
            "must be > 0",
        ),
        (
            vec!["voxel", &tgt, o, "--leaf", "nan"],
            "'nan'",
            "must be finite",
        ),
        (
            vec!["voxel", &tgt, o, "--leaf", "inf"],
            "'inf'",
            "must be finite",
        ),
        (
            vec!["plane", &scene, "--threshold", "0"],
            "'0'",
            "must be > 0",
        ),
        (
            vec!["plane", &scene, "--iterations", "4000000000"],
            "'4000000000'",
            "1..=1000000",
        ),
        (
            vec!["cluster", &scene, o, "--tolerance", "-0.5"],
            "'-0.5'",
            "must be > 0",
        ),
    ];
    for (args, value, why) in cases {
        let out = run(&args);
        assert_error(&out, &[value, why]);
    }
    assert!(!out_ply.exists());
    let out = run(&["plane", &scene, "--angle", "5"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("--normal"), "{err}");
}

#[test]
fn plane_refuses_coordinates_too_large_for_the_threshold() {
    let scene = aerograsp::formats::cloud::read_cloud(&common::data("clouds/scene.pcd")).unwrap();
    let pts: Vec<[f32; 3]> = scene.points.iter().map(|p| p.map(|v| v * 1e30)).collect();
    let p = ply("huge.ply", &pts);
    let out = run(&["plane", p.to_str().unwrap()]);
    assert_error(&out, &["huge.ply", "threshold", "too large"]);
}

#[test]
fn outputs_given_twice_or_over_an_input_are_refused() {
    let scene = data("clouds/scene.pcd");
    let x = tmp("both.ply");
    let _ = std::fs::remove_file(&x);
    let out = run(&[
        "plane",
        &scene,
        "--inliers",
        x.to_str().unwrap(),
        "--outliers",
        x.to_str().unwrap(),
    ]);
    assert_error(&out, &["both.ply", "given twice"]);
    assert!(!x.exists());
    let copy = tmp("bunny_copy.pcd");
    std::fs::copy(data("clouds/bunny.pcd"), &copy).unwrap();
    let before = std::fs::read(&copy).unwrap();
    let c = copy.to_str().unwrap();
    for args in [
        vec!["voxel", c, c, "--leaf", "0.01"],
        vec!["outliers", c, c],
        vec!["plane", c, "--outliers", c],
    ] {
        let out = run(&args);
        assert_error(&out, &["bunny_copy.pcd", "--force"]);
        assert_eq!(std::fs::read(&copy).unwrap(), before);
    }
    let out = run(&[
        "voxel",
        c,
        c,
        "--leaf",
        "0.01",
        "--force",
        "--backend",
        "cpu",
    ]);
    stdout(&out);
    assert_ne!(std::fs::read(&copy).unwrap(), before);
}

#[test]
fn cluster_refuses_a_used_outdir_and_force_replaces_only_its_own_files() {
    let scene = data("clouds/scene.pcd");
    let dir = tmp("cluster_reuse");
    let _ = std::fs::remove_dir_all(&dir);
    let d = dir.to_str().unwrap();
    let first = stdout(&run(&[
        "cluster",
        &scene,
        d,
        "--tolerance",
        "0.005",
        "--max",
        "100000",
    ]));
    let n1 = first.lines().count();
    assert!(n1 > 3, "{first}");
    std::fs::write(dir.join("notes.txt"), "mine").unwrap();
    let out = run(&["cluster", &scene, d, "--max", "100000"]);
    assert_error(&out, &["cluster_reuse", "not empty", "--force"]);
    let second = stdout(&run(&[
        "cluster",
        &scene,
        d,
        "--tolerance",
        "0.01",
        "--force",
    ]));
    let n2 = second.lines().count();
    assert!(n2 > 0 && n2 < n1, "{n2} clusters at 0.01, {n1} at 0.005");
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    let mut expected: Vec<String> = (0..n2).map(|i| format!("cluster_{i:03}.ply")).collect();
    expected.push("notes.txt".into());
    assert_eq!(names, expected);
}

#[test]
fn an_outdir_that_is_a_file_and_a_cloud_too_small_for_its_parameters_name_the_path() {
    let file = tmp("cluster_outdir_is_a_file");
    std::fs::write(&file, "mine").unwrap();
    let out = run(&["cluster", &data("clouds/scene.pcd"), file.to_str().unwrap()]);
    assert_error(
        &out,
        &["cluster_outdir_is_a_file", "is a file, not a folder"],
    );
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "mine");
    // Three points cannot have 20 neighbours: the message names the input file.
    let small = ply(
        "outliers_small.ply",
        &[[0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
    );
    let out = run(&[
        "outliers",
        small.to_str().unwrap(),
        tmp("outliers_small_out.ply").to_str().unwrap(),
    ]);
    assert_error(
        &out,
        &["outliers_small.ply", "mean_k = 20 needs at least 21"],
    );
}

#[test]
fn cluster_says_why_nothing_was_written() {
    let dir = tmp("cluster_none");
    let _ = std::fs::remove_dir_all(&dir);
    let out = run(&["cluster", &data("clouds/scene.pcd"), dir.to_str().unwrap()]);
    assert!(out.status.success());
    assert!(out.stdout.is_empty());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no cluster of 15..=5000 points"), "{err}");
    assert!(err.contains("the largest has"), "{err}");
}

#[test]
fn non_finite_points_are_dropped_and_counted_by_every_command() {
    let nan = f32::NAN;
    let mut pts = aerograsp::formats::cloud::read_cloud(&common::data("clouds/bunny.pcd"))
        .unwrap()
        .points;
    pts.insert(3, [nan, 0.0, 0.0]);
    pts.insert(10, [0.0, f32::INFINITY, 0.0]);
    let p = ply("bunny_nan.ply", &pts);
    let pcd = tmp("bunny_nan.pcd");
    aerograsp::formats::cloud::write_pcd(&aerograsp::geometry::PointCloud::new(pts.clone()), &pcd)
        .unwrap();
    let (b, o) = (p.to_str().unwrap().to_string(), tmp("nan_out.ply"));
    let o = o.to_str().unwrap();
    let cdir = tmp("nan_clusters");
    let _ = std::fs::remove_dir_all(&cdir);
    let commands: Vec<Vec<&str>> = vec![
        vec![
            "voxel",
            &b,
            o,
            "--leaf",
            "0.01",
            "--force",
            "--backend",
            "cpu",
        ],
        vec!["outliers", &b, o],
        vec!["plane", &b],
        vec![
            "cluster",
            &b,
            cdir.to_str().unwrap(),
            "--max",
            "100000",
            "--force",
        ],
        vec!["icp", &b, &b, "--backend", "cpu"],
        vec!["icp", pcd.to_str().unwrap(), &b, "--backend", "cpu"],
    ];
    for args in commands {
        let out = run(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{args:?}: {err}");
        let notes = err
            .lines()
            .filter(|l| l.contains("dropped 2 of") && l.contains("NaN or infinite"))
            .count();
        let expected = if args[0] == "icp" { 2 } else { 1 };
        assert_eq!(notes, expected, "{args:?}: {err}");
    }
}

#[test]
fn stale_temporary_files_of_killed_writes_are_removed() {
    let dir = tmp("stale_tmp");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // Pids above Linux's pid_max (2^22) never run; ours is alive.
    let stale = dir.join(".out.ply.999999999-0.aerograsp-tmp");
    let live = dir.join(format!(".out.ply.{}-0.aerograsp-tmp", std::process::id()));
    let other = dir.join(".out.ply.999999999-0.tmp");
    for f in [&stale, &live, &other] {
        std::fs::write(f, vec![0u8; 4 << 20]).unwrap();
    }
    let out = dir.join("out.ply");
    let r = run(&[
        "voxel",
        &data("clouds/bunny.pcd"),
        out.to_str().unwrap(),
        "--backend",
        "cpu",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    assert!(out.exists());
    if std::path::Path::new("/proc/self").exists() {
        assert!(!stale.exists());
    }
    assert!(live.exists() && other.exists());
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n.contains("aerograsp-tmp") && !n.contains(&std::process::id().to_string()))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}
