//! The `aerograsp` binary: outputs, and one clear error line with a non-zero exit on bad input.

#[path = "../../tests/common/mod.rs"]
mod common;
mod support;

use std::path::PathBuf;

use support::{assert_error, bin, run};

fn data(rel: &str) -> String {
    common::data(rel).to_string_lossy().into_owned()
}

fn tmp(name: &str) -> PathBuf {
    common::scratch("aerograsp-cli").join(name)
}

#[test]
fn corners_prints_csv_strongest_first_and_matches_the_library() {
    let out = run(&[
        "corners",
        &data("corners/gravel.png"),
        "--backend",
        "cpu",
        "--max-corners",
        "300",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("x,y,score"));
    let rows: Vec<(u32, u32, f64)> = lines
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (
                v[0].parse().unwrap(),
                v[1].parse().unwrap(),
                v[2].parse().unwrap(),
            )
        })
        .collect();
    assert_eq!(rows.len(), 300);
    assert!(rows.windows(2).all(|w| w[0].2 >= w[1].2));
    let img = common::gray("corners/gravel.png");
    let p = aerograsp::stages::corners::CornerParams {
        max_corners: 300,
        ..Default::default()
    };
    let mut engine = aerograsp::Engine::new(aerograsp::Backend::Cpu).unwrap();
    let lib = aerograsp::stages::corners::detect(&mut engine, &img, None, &p).unwrap();
    let xy: Vec<(u32, u32)> = rows.iter().map(|r| (r.0, r.1)).collect();
    assert_eq!(xy, lib.iter().map(|c| (c.x, c.y)).collect::<Vec<_>>());
    // The score column is OpenCV's eigenvalue (tests/opencv_oracles.rs checks it against
    // cornerMinEigenVal), printed to 10 significant digits.
    for (r, c) in rows.iter().zip(&lib) {
        let want = p.eigenvalue(c.score);
        assert!((r.2 - want).abs() <= 1e-9 * want, "{r:?} vs {want}");
    }
}

#[test]
fn match_prints_triangulated_csv_on_middlebury() {
    let out = run(&[
        "match",
        &data("motorcycle/im0.png"),
        &data("motorcycle/im1.png"),
        "--calib",
        &data("motorcycle/calib.txt"),
        "--min-disparity",
        "0",
        "--max-disparity",
        "70",
        "--backend",
        "cpu",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("x,y,disparity,score,X,Y,Z"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    assert!(rows.len() > 1000, "{} matches", rows.len());
    // Independent facts: the ground-truth disparity map and the camera of calib.txt.
    let gt = aerograsp::formats::pfm::read_pfm(&common::data("motorcycle/disp0.pfm")).unwrap();
    let calib =
        aerograsp::formats::middlebury::read_middlebury(&common::data("motorcycle/calib.txt"))
            .unwrap();
    let (mut known, mut within) = (0, 0);
    for r in &rows {
        let (x, y, d) = (r[0], r[1], r[2]);
        assert!(r[3] <= 0.01, "score {r:?}");
        // The point projects back to its pixel through the left camera.
        let (px, py) = (
            calib.focal * r[4] / r[6] + calib.cx_left,
            calib.focal * r[5] / r[6] + calib.cy,
        );
        assert!((px - x).abs() < 1e-3 && (py - y).abs() < 1e-3, "{r:?}");
        let g = f64::from(gt.data[(y as u32 * gt.width + x as u32) as usize]);
        if g.is_finite() {
            known += 1;
            if (d - g).abs() <= 1.0 {
                within += 1;
                // Its depth is the ground truth's within the 1 px disparity error.
                let z_gt = calib.focal * calib.baseline / (g + calib.doffs());
                let dz = calib.focal * calib.baseline / (g - 1.0 + calib.doffs()) - z_gt;
                assert!((r[6] - z_gt).abs() <= dz, "{r:?}: Z {} vs {z_gt}", r[6]);
            }
        }
    }
    // With the 11 px template and score 0.01 at 0..=70: about 87 % within 1 px.
    assert!(within * 100 >= 85 * known, "{within} of {known}");
}

#[test]
fn match_rectifies_a_kalibr_pair() {
    // Raw 752x480 images: crops of the real motorcycle pair, run through the EuRoC calibration.
    let crop = |src: &str, name: &str| {
        let img = common::gray(src);
        // 752 columns (EuRoC's width): the last real column repeats.
        let mut wide = aerograsp::fallback::GrayImage::zeros(752, 480);
        for y in 0..480u32 {
            for x in 0..752u32 {
                wide.data_mut()[(y * 752 + x) as usize] = img.get(x.min(740), y);
            }
        }
        let p = tmp(name);
        aerograsp::formats::image::save_gray(&wide, &p).unwrap();
        p.to_string_lossy().into_owned()
    };
    let l = crop("motorcycle/im0.png", "raw_l.png");
    let r = crop("motorcycle/im1.png", "raw_r.png");
    let out = run(&[
        "match",
        &l,
        &r,
        "--calib",
        &data("euroc/cam0_sensor.yaml"),
        "--right-calib",
        &data("euroc/cam1_sensor.yaml"),
        "--min-disparity",
        "0",
        "--max-disparity",
        "80",
        "--backend",
        "cpu",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(text.starts_with("x,y,disparity,score,X,Y,Z\n"));
    let rows: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    // The warped crop still gives matches (140 today), each in front of the rectified camera and
    // projecting back to its pixel through it.
    assert!(rows.len() > 100, "{} matches", rows.len());
    let rect = aerograsp::formats::kalibr::read_kalibr_pair(
        &common::data("euroc/cam0_sensor.yaml"),
        &common::data("euroc/cam1_sensor.yaml"),
    )
    .unwrap()
    .rectify()
    .unwrap()
    .rectified;
    for r in &rows {
        assert!(r[6] > 0.0, "{r:?}");
        let (px, py) = (
            rect.focal * r[4] / r[6] + rect.cx_left,
            rect.focal * r[5] / r[6] + rect.cy,
        );
        assert!(
            (px - r[0]).abs() < 1e-3 && (py - r[1]).abs() < 1e-3,
            "{r:?}"
        );
    }
}

#[test]
fn unreadable_image_names_the_file() {
    let out = run(&["corners", "/nonexistent/frame.png"]);
    assert_error(&out, &["/nonexistent/frame.png"]);
    let bad = tmp("garbage.png");
    std::fs::write(&bad, b"not a png at all").unwrap();
    let out = corners_cpu(&bad);
    assert_error(&out, &["garbage.png"]);
}

#[test]
fn differing_sizes_are_an_error() {
    let out = run(&[
        "match",
        &data("motorcycle/im0.png"),
        &data("corners/gravel.png"),
        "--calib",
        &data("motorcycle/calib.txt"),
        "--backend",
        "cpu",
    ]);
    assert_error(&out, &["741x500", "640x480"]);
}

#[test]
fn bad_calibration_names_file_and_line() {
    let bad = tmp("calib.txt");
    std::fs::write(
        &bad,
        "cam0=[994.978 0 311.193; 0 994.978 254.877; 0 0 1]\ncam1=[oops]\n",
    )
    .unwrap();
    let out = run(&[
        "match",
        &data("motorcycle/im0.png"),
        &data("motorcycle/im1.png"),
        "--calib",
        bad.to_str().unwrap(),
    ]);
    assert_error(&out, &["calib.txt:2"]);
}

#[test]
fn bad_parameters_are_errors_not_panics() {
    for args in [
        vec!["corners", "IMG", "--block-size", "0", "--backend", "cpu"],
        vec!["corners", "IMG", "--quality", "1.5", "--backend", "cpu"],
        vec!["corners", "IMG", "--roi", "700,0,10,10", "--backend", "cpu"],
        vec!["corners", "IMG", "--backend", "quantum"],
    ] {
        let img = data("corners/brick.png");
        let args: Vec<&str> = args
            .iter()
            .map(|a| if *a == "IMG" { img.as_str() } else { a })
            .collect();
        let out = run(&args);
        assert_error(&out, &[]);
    }
    let img = data("motorcycle/im0.png");
    let calib = data("motorcycle/calib.txt");
    let out = run(&[
        "match",
        &img,
        &img,
        "--calib",
        &calib,
        "--template",
        "8",
        "--backend",
        "cpu",
    ]);
    assert_error(&out, &["template"]);
}

#[test]
fn backend_env_var_is_read() {
    let out = bin()
        .env("AEROGRASP_BACKEND", "cpu")
        .args(["corners", &data("corners/brick.png"), "--max-corners", "5"])
        .output()
        .unwrap();
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("backend cpu -> cpu"));
    let out = bin()
        .env("AEROGRASP_BACKEND", "nope")
        .args(["corners", &data("corners/brick.png")])
        .output()
        .unwrap();
    assert_error(&out, &["nope"]);
}

#[test]
fn demo_runs_on_built_in_data() {
    let out = run(&["demo", "--stereo", "--backend", "cpu"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    // The README's figures for the demo, exactly (the run is deterministic).
    for line in [
        "corners: 1858 (max 2000, quality 0.01, min distance 5 px, block 5)",
        "matches: 722 (template 7, disparities 0..=70, max score 0.0015, left-right check ±0)",
        "ground truth known at 681 matches; within 1 px: 653 (95.9 %); median |error| 0.120 px",
    ] {
        assert!(
            text.lines().any(|l| l == line),
            "missing {line:?} in\n{text}"
        );
    }
}

#[test]
fn simulate_writes_a_recording_the_reader_reads() {
    let out = tmp("sim_street2");
    let _ = std::fs::remove_dir_all(&out);
    let r = run(&[
        "simulate",
        "--scenario",
        "street2",
        "--out",
        out.to_str().unwrap(),
        "--seconds",
        "0.5",
        "--fps",
        "10",
        "--seed",
        "3",
    ]);
    assert!(r.status.success(), "{}", String::from_utf8_lossy(&r.stderr));
    let text = String::from_utf8_lossy(&r.stdout);
    assert!(
        text.starts_with("scenario street2\nframes 5 per camera, 10 images\n"),
        "{text}"
    );
    let rec = aerograsp::formats::euroc::read_recording(&out).unwrap();
    assert_eq!((rec.cam0.frames.len(), rec.cam1.frames.len()), (5, 5));
    assert_eq!(rec.objects.len(), 16);
    assert!(rec.imu.is_some() && !rec.ground_truth.is_empty());
    // A second run into the same folder refuses instead of mixing recordings.
    let again = run(&[
        "simulate",
        "--scenario",
        "street2",
        "--out",
        out.to_str().unwrap(),
        "--seconds",
        "0.5",
    ]);
    assert_error(&again, &[]);
    assert_error(
        &run(&[
            "simulate",
            "--scenario",
            "mars",
            "--out",
            tmp("x").to_str().unwrap(),
        ]),
        &["mars"],
    );
}

/// The `[default: X]` that `aerograsp COMMAND --help` shows for `--option`.
fn help_default(command: &str, option: &str) -> String {
    let out = run(&[command, "--help"]);
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let line = text
        .lines()
        .find(|l| l.trim_start().starts_with(&format!("--{option} ")))
        .unwrap_or_else(|| panic!("--{option} not in {command} --help:\n{text}"));
    let start = line.find("[default: ").expect("a default") + "[default: ".len();
    line[start..line.len() - 1].to_string()
}

#[test]
fn help_states_the_image_size_limit() {
    use aerograsp::fallback::image::{MAX_PIXELS, MAX_SIDE};
    assert_eq!((MAX_SIDE, MAX_PIXELS), (16384, 1 << 25));
    for command in ["corners", "match"] {
        let out = run(&[command, "--help"]);
        let text = String::from_utf8_lossy(&out.stdout).replace('\n', " ");
        let text = text.split_whitespace().collect::<Vec<_>>().join(" ");
        assert!(
            text.contains("at most 16384 px") && text.contains("2^25 pixels"),
            "{text}"
        );
    }
}

#[test]
fn help_shows_the_library_defaults() {
    use aerograsp::stages::{clusters, corners, icp, outliers, plane, stereo};
    let cp = corners::CornerParams::default();
    let mp = stereo::MatchParams::default();
    let pp = plane::PlaneParams::default();
    let ip = icp::IcpParams::default();
    let op = outliers::OutlierParams::default();
    let kp = clusters::ClusterParams::default();
    let cases: Vec<(&str, &str, String)> = vec![
        ("corners", "max-corners", cp.max_corners.to_string()),
        ("corners", "quality", cp.quality.to_string()),
        ("corners", "min-distance", cp.min_distance.to_string()),
        ("corners", "block-size", cp.block_size.to_string()),
        ("match", "min-disparity", mp.min_disparity.to_string()),
        ("match", "max-disparity", mp.max_disparity.to_string()),
        ("match", "template", mp.template.to_string()),
        ("match", "max-score", mp.max_score.to_string()),
        ("match", "uniqueness", mp.uniqueness.to_string()),
        ("match", "lr-tolerance", mp.lr_tolerance.to_string()),
        ("match", "max-depth", mp.max_depth.to_string()),
        ("plane", "threshold", pp.threshold.to_string()),
        ("plane", "iterations", pp.iterations.to_string()),
        ("plane", "seed", pp.seed.to_string()),
        ("plane", "angle", pp.angle_tolerance_deg.to_string()),
        (
            "icp",
            "max-correspondence",
            ip.max_correspondence.to_string(),
        ),
        ("icp", "iterations", ip.iterations.to_string()),
        ("icp", "epsilon", ip.epsilon.to_string()),
        ("outliers", "mean-k", op.mean_k.to_string()),
        ("outliers", "std-dev", op.std_dev_mul.to_string()),
        ("cluster", "tolerance", kp.tolerance.to_string()),
        ("cluster", "min", kp.min_size.to_string()),
        ("cluster", "max", kp.max_size.to_string()),
    ];
    for (command, option, want) in cases {
        assert_eq!(help_default(command, option), want, "{command} --{option}");
    }
    // The plane angle once differed (15 in the CLI, 10 in the library).
    assert_eq!(help_default("plane", "angle"), "10");
}

// ---------------------------------------------------------------------------------------------
// Issue 12: robustness of the image commands

/// `corners IMAGE --backend cpu`.
fn corners_cpu(image: &std::path::Path) -> std::process::Output {
    run(&["corners", image.to_str().unwrap(), "--backend", "cpu"])
}

#[test]
fn truncated_images_are_errors_naming_the_file() {
    let jpeg = std::fs::read(common::data("corners/sources/rocket.jpg")).unwrap();
    assert!(jpeg.len() > 20_000);
    let full = tmp("rocket_full.jpg");
    std::fs::write(&full, &jpeg).unwrap();
    assert!(corners_cpu(&full).status.success());
    let cut = tmp("rocket_cut.jpg");
    std::fs::write(&cut, &jpeg[..20_000]).unwrap();
    let out = corners_cpu(&cut);
    assert_error(&out, &["rocket_cut.jpg", "truncated JPEG", "20000"]);
    assert!(out.stdout.is_empty());
    let png = std::fs::read(common::data("motorcycle/im0.png")).unwrap();
    let cut = tmp("im0_cut.png");
    std::fs::write(&cut, &png[..png.len() / 2]).unwrap();
    let out = corners_cpu(&cut);
    assert_error(&out, &["im0_cut.png", "truncated PNG"]);
}

/// A JPEG whose header declares more pixels than its data can hold (at least a bit per 8x8
/// block) is an error, not a grey-filled image: here a 64x64 JPEG with its frame size
/// rewritten to 4000x4000. A uniform 4000x4000 JPEG at the lowest quality still decodes.
#[test]
fn a_jpeg_whose_header_lies_about_its_size_is_an_error() {
    let noise: Vec<u8> = (0..64 * 64u32)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 24) as u8)
        .collect();
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, 90)
        .encode(&noise, 64, 64, image::ExtendedColorType::L8)
        .unwrap();
    let small = tmp("small.jpg");
    std::fs::write(&small, &jpeg).unwrap();
    assert!(corners_cpu(&small).status.success());
    let sof = (0..jpeg.len() - 1)
        .find(|&i| jpeg[i] == 0xFF && (0xC0..=0xC2).contains(&jpeg[i + 1]))
        .unwrap();
    jpeg[sof + 5..sof + 9].copy_from_slice(&[0x0F, 0xA0, 0x0F, 0xA0]);
    let lie = tmp("lie.jpg");
    std::fs::write(&lie, &jpeg).unwrap();
    let out = corners_cpu(&lie);
    assert_error(
        &out,
        &[
            "lie.jpg",
            "corrupt JPEG",
            "cannot hold the 4000x4000 pixels",
        ],
    );
    let mut plain = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut plain, 1)
        .encode(
            &vec![128u8; 4000 * 4000],
            4000,
            4000,
            image::ExtendedColorType::L8,
        )
        .unwrap();
    let grey = tmp("grey4000.jpg");
    std::fs::write(&grey, &plain).unwrap();
    let out = corners_cpu(&grey);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn an_empty_image_is_blamed_not_the_roi() {
    let empty = tmp("empty.pgm");
    std::fs::write(&empty, b"P5\n0 0\n255\n").unwrap();
    let out = corners_cpu(&empty);
    assert_error(&out, &["empty.pgm", "empty (0x0)"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("roi"), "{err}");
}

#[test]
fn corner_options_are_checked_where_parsed_with_the_value_as_given() {
    let img = data("motorcycle/im0.png");
    for (flag, value, why) in [
        ("--min-distance", "-1", "must be >= 0"),
        ("--min-distance", "1e9", "at most 1000000"),
        ("--min-distance", "nan", "must be finite"),
        ("--quality", "0", "(0, 1]"),
    ] {
        let out = run(&["corners", &img, flag, value, "--backend", "cpu"]);
        assert_error(&out, &[&format!("'{value}'"), flag, why]);
    }
}

/// Out-of-range and negative integers are refused by the parser (exit 2, as every option's
/// bad value), with the value and the range, not "unexpected argument" nor the library's later
/// error (exit 1); a region beyond the image is named in pixels, not as a Rust struct.
#[test]
fn integer_options_are_refused_where_parsed_negative_ones_included() {
    let img = data("motorcycle/im0.png");
    let calib = data("motorcycle/calib.txt");
    let corners =
        |flag: &str, value: &str| run(&["corners", &img, flag, value, "--backend", "cpu"]);
    let matching = |flag: &str, value: &str| {
        run(&[
            "match",
            &img,
            &img,
            "--calib",
            &calib,
            flag,
            value,
            "--backend",
            "cpu",
        ])
    };
    for (command, flag, value, why) in [
        ("corners", "--block-size", "32", "1..=31"),
        ("corners", "--block-size", "-3", "1..=31"),
        ("corners", "--block-size", "0", "1..=31"),
        ("corners", "--max-corners", "-1", ""),
        ("corners", "--roi", "-1,0,5,5", "pixel count"),
        ("matching", "--template", "8", "odd"),
        ("matching", "--template", "17", "1..=15"),
        ("matching", "--template", "-1", "1..=15"),
        ("matching", "--uniqueness", "101", "0..=100"),
        ("matching", "--lr-tolerance", "-2", ""),
    ] {
        let out = match command {
            "corners" => corners(flag, value),
            _ => matching(flag, value),
        };
        assert_error(&out, &[&format!("'{value}'"), flag, why]);
        assert_eq!(out.status.code(), Some(2), "{flag} {value}");
    }
    // Numbers of other commands that the parser can check, checked there too.
    for (args, why) in [
        (vec!["eval", "x", "y", "--radius", "-1"], "must be > 0"),
        (vec!["eval", "x", "y", "--radius", "nan"], "finite"),
        (vec!["train", "--out", "m.json", "--c", "0"], "[1e-6, 1e6]"),
        (
            vec!["train", "--out", "m.json", "--gamma", "-1"],
            "[1e-9, 1e9]",
        ),
        (
            vec!["train", "--out", "m.json", "--grey-weight", "200"],
            "[0, 100]",
        ),
        (
            vec!["train", "--out", "m.json", "--grey-bins", "257"],
            "0..=256",
        ),
    ] {
        let out = run(&args);
        assert_error(&out, &[why]);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
    }
    let out = corners("--roi", "5000,5000,5,5");
    assert_error(
        &out,
        &["5x5 at (5000, 5000)", "does not overlap the 741x500 image"],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("Roi {"), "{err}");
    // The limits themselves are accepted.
    for (flag, value) in [("--block-size", "31"), ("--block-size", "1")] {
        let out = corners(flag, value);
        assert!(
            out.status.success(),
            "{flag} {value}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

#[test]
fn size_mismatches_name_the_files() {
    let out = run(&[
        "match",
        &data("motorcycle/im0.png"),
        &data("corners/gravel.png"),
        "--calib",
        &data("motorcycle/calib.txt"),
        "--backend",
        "cpu",
    ]);
    assert_error(&out, &["gravel.png", "im0.png", "741x500", "640x480"]);
    let out = run(&[
        "corners",
        &data("motorcycle/im0.png"),
        "--mask",
        &data("corners/gravel.png"),
        "--backend",
        "cpu",
    ]);
    assert_error(&out, &["gravel.png", "im0.png", "640x480", "741x500"]);
    let out = run(&[
        "match",
        &data("corners/gravel.png"),
        &data("corners/gravel.png"),
        "--calib",
        &data("motorcycle/calib.txt"),
        "--backend",
        "cpu",
    ]);
    assert_error(&out, &["gravel.png", "calib.txt", "640x480", "741x500"]);
}

#[test]
fn a_calibration_with_a_utf8_bom_is_read() {
    let text = std::fs::read(common::data("motorcycle/calib.txt")).unwrap();
    let bom = tmp("calib_bom.txt");
    std::fs::write(&bom, [&[0xEF, 0xBB, 0xBF][..], &text].concat()).unwrap();
    let args = |calib: &str| {
        [
            "match".to_string(),
            data("motorcycle/im0.png"),
            data("motorcycle/im1.png"),
            "--calib".into(),
            calib.to_string(),
            "--backend".into(),
            "cpu".into(),
        ]
    };
    let plain = run(&args(&data("motorcycle/calib.txt"))
        .each_ref()
        .map(|s| s.as_str()));
    let with_bom = run(&args(bom.to_str().unwrap()).each_ref().map(|s| s.as_str()));
    assert!(
        with_bom.status.success(),
        "{}",
        String::from_utf8_lossy(&with_bom.stderr)
    );
    assert_eq!(plain.stdout, with_bom.stdout);
}
