//! Calibration readers, stereo rectification and the remap kernel (CPU and WGSL).

use std::path::{Path, PathBuf};

mod common;

use aerograsp::formats::kalibr::{read_kalibr, read_kalibr_pair};
use aerograsp::formats::middlebury::read_middlebury;
use aerograsp::formats::Calibration;
use aerograsp::geometry::{PinholeCamera, RectifiedStereo, StereoCalibration};
use aerograsp::Error;
use aerograsp_fallback::rectify::{rectify, RemapParams, REMAP_FRAC_BITS, REMAP_OUTSIDE};
use aerograsp_fallback::GrayImage;
use nalgebra::{Matrix3, Vector3};

fn data(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(rel)
}

fn euroc_pair() -> StereoCalibration {
    read_kalibr_pair(
        &data("euroc/cam0_sensor.yaml"),
        &data("euroc/cam1_sensor.yaml"),
    )
    .unwrap()
}

/// A fresh directory under the system temp dir for this test.
fn temp_dir(name: &str) -> PathBuf {
    // Under one folder per process, which the next run removes.
    let dir = common::scratch("aerograsp-rectify").join(name);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Deterministic uniform numbers in [0, 1).
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

// ------------------------------------------------------------------------------------------
// (a) Middlebury
// ------------------------------------------------------------------------------------------

#[test]
fn middlebury_motorcycle_calib() {
    let r = read_middlebury(&data("motorcycle/calib.txt")).unwrap();
    assert_eq!((r.width, r.height), (741, 500));
    assert_eq!(r.focal, 994.978);
    assert_eq!(r.cx_left, 311.193);
    assert_eq!(r.cx_right, 342.279);
    assert_eq!(r.cy, 254.877);
    assert!((r.baseline - 0.193001).abs() < 1e-12, "{}", r.baseline);
    assert!((r.doffs() - 31.086).abs() < 1e-9, "{}", r.doffs());
    // Z = baseline * f / (d + doffs): a disparity of 60 px is 0.193001 * 994.978 / 91.086 m.
    let [x, y, z] = r.triangulate(311.193, 254.877, 60.0).unwrap();
    assert!((z - 0.193001 * 994.978 / 91.086).abs() < 1e-12);
    assert!(x.abs() < 1e-12 && y.abs() < 1e-12);
    assert!(r.triangulate(0.0, 0.0, -31.1).is_none());

    match Calibration::load(&data("motorcycle/calib.txt"), None).unwrap() {
        Calibration::Rectified(loaded) => assert_eq!(loaded, r),
        other => panic!("expected a rectified calibration, got {other:?}"),
    }
}

// ------------------------------------------------------------------------------------------
// (b) Malformed files
// ------------------------------------------------------------------------------------------

const MOTO: &str = "cam0=[994.978 0 311.193; 0 994.978 254.877; 0 0 1]
cam1=[994.978 0 342.279; 0 994.978 254.877; 0 0 1]
doffs=31.086
baseline=193.001
width=741
height=500
ndisp=64
";

/// Asserts that `err` displays as `PATH:LINE: ...` (`PATH: ...` for line 0, a problem of the
/// whole file) and mentions `what`.
fn assert_names_file_and_line(err: &Error, path: &Path, line: usize, what: &str) {
    let shown = err.to_string();
    let prefix = match line {
        0 => format!("{}: ", path.display()),
        _ => format!("{}:{line}: ", path.display()),
    };
    assert!(
        shown.starts_with(&prefix),
        "expected {prefix:?}..., got {shown:?}"
    );
    assert!(shown.contains(what), "expected {what:?} in {shown:?}");
}

#[test]
fn malformed_middlebury_files_name_file_and_line() {
    let dir = temp_dir("middlebury");
    let cases: &[(&str, String, usize, &str)] = &[
        (
            "missing",
            MOTO.replace("baseline=193.001\n", ""),
            0,
            "missing key baseline",
        ),
        (
            "nonnumeric",
            MOTO.replace("doffs=31.086", "doffs=31.O86"),
            3,
            "not a number",
        ),
        (
            "zero_focal",
            MOTO.replace(
                "cam0=[994.978 0 311.193; 0 994.978",
                "cam0=[0 0 311.193; 0 0",
            ),
            1,
            "focal length must be positive",
        ),
        (
            "cy_differ",
            MOTO.replace("342.279; 0 994.978 254.877", "342.279; 0 994.978 250"),
            2,
            "different cy",
        ),
        (
            "fy_differ",
            MOTO.replace(
                "cam1=[994.978 0 342.279; 0 994.978",
                "cam1=[990 0 342.279; 0 990",
            ),
            2,
            "different focal",
        ),
        (
            "fx_ne_fy",
            MOTO.replace(
                "cam0=[994.978 0 311.193; 0 994.978",
                "cam0=[994.978 0 311.193; 0 990",
            ),
            1,
            "fx = 994.978 and fy = 990",
        ),
        (
            "not_a_matrix",
            MOTO.replace("; 0 0 1]\ncam1", "]\ncam1"),
            1,
            "3 rows",
        ),
        (
            "skew",
            MOTO.replace("cam0=[994.978 0 ", "cam0=[994.978 1 "),
            1,
            "not of the form",
        ),
        (
            "no_equals",
            format!("{MOTO}garbage\n"),
            8,
            "expected key=value",
        ),
        (
            "duplicate",
            format!("{MOTO}width=10\n"),
            8,
            "duplicate key width",
        ),
        (
            "doffs_wrong",
            MOTO.replace("doffs=31.086", "doffs=30"),
            3,
            "disagrees",
        ),
        (
            "neg_baseline",
            MOTO.replace("baseline=193.001", "baseline=-1"),
            4,
            "positive",
        ),
        (
            "bad_width",
            MOTO.replace("width=741", "width=74.1"),
            5,
            "positive integer",
        ),
        (
            "empty_height",
            MOTO.replace("height=500", "height="),
            6,
            "empty value",
        ),
    ];
    for (name, text, line, what) in cases {
        let path = dir.join(format!("{name}.txt"));
        std::fs::write(&path, text).unwrap();
        let err = read_middlebury(&path).unwrap_err();
        assert!(matches!(err, Error::Calibration { .. }), "{name}: {err:?}");
        assert_names_file_and_line(&err, &path, *line, what);
    }
    // A file that does not exist is an I/O error naming it.
    let missing = dir.join("does_not_exist.txt");
    let err = read_middlebury(&missing).unwrap_err();
    assert!(matches!(err, Error::Io { .. }));
    assert!(err.to_string().starts_with(&missing.display().to_string()));
}

#[test]
fn malformed_kalibr_files_name_file_and_line() {
    let dir = temp_dir("kalibr");
    let good = std::fs::read_to_string(data("euroc/cam0_sensor.yaml")).unwrap();
    let cases: &[(&str, String, usize, &str)] = &[
        (
            "omni",
            good.replace("camera_model: pinhole", "camera_model: omni"),
            17,
            "camera_model \"omni\" is not supported",
        ),
        (
            "equidistant",
            good.replace(
                "distortion_model: radial-tangential",
                "distortion_model: equidistant",
            ),
            19,
            "distortion_model \"equidistant\" is not supported",
        ),
        (
            "nonnumeric_in_multiline_list",
            good.replace("0.025715529948", "0.0257x15529948"),
            10,
            "not a number",
        ),
        (
            "missing_intrinsics",
            good.replace("intrinsics:", "intrinsix:"),
            0,
            "missing key intrinsics",
        ),
        (
            "short_data",
            good.replace("0.0, 0.0, 0.0, 1.0]", "0.0, 0.0, 1.0]"),
            9,
            "expected 16 values, got 15",
        ),
        (
            "unclosed",
            good.replace("1.0]", "1.0"),
            16,
            "opened on line 9 missing its ']'",
        ),
        (
            "not_rigid",
            good.replace("0.0, 0.0, 0.0, 1.0]", "0.0, 0.0, 0.0, 2.0]"),
            9,
            "last row",
        ),
        (
            "not_rotation",
            good.replace("0.999557249008", "0.5"),
            9,
            "not a rotation",
        ),
        (
            "imu",
            good.replace("sensor_type: camera", "sensor_type: imu"),
            2,
            "sensor_type",
        ),
        (
            "zero_focal",
            good.replace("[458.654,", "[0,"),
            18,
            "focal lengths must be positive",
        ),
        (
            "principal_point",
            good.replace("367.215, 248.375]", "367.215, 1e9]"),
            18,
            "principal point (367.215, 1000000000) lies outside the 752x480 image",
        ),
        (
            "resolution",
            good.replace("[752, 480]", "[752, -480]"),
            16,
            "positive integer",
        ),
        (
            "rows",
            good.replace("rows: 4", "rows: 3"),
            8,
            "T_BS.rows is 3",
        ),
        (
            "duplicate",
            format!("{good}rate_hz: 30\n"),
            21,
            "duplicate key rate_hz",
        ),
        ("tab", good.replace("  cols: 4", "\tcols: 4"), 7, "tabs"),
    ];
    for (name, text, line, what) in cases {
        let path = dir.join(format!("{name}.yaml"));
        std::fs::write(&path, text).unwrap();
        let err = read_kalibr(&path).unwrap_err();
        assert!(matches!(err, Error::Calibration { .. }), "{name}: {err:?}");
        assert_names_file_and_line(&err, &path, *line, what);
    }
    // `radtan` is accepted as a synonym.
    let path = dir.join("radtan.yaml");
    std::fs::write(&path, good.replace("radial-tangential", "radtan")).unwrap();
    assert_eq!(
        read_kalibr(&path).unwrap(),
        read_kalibr(&data("euroc/cam0_sensor.yaml")).unwrap()
    );
    // Swapped cameras are refused with the right-hand file named.
    let err = read_kalibr_pair(
        &data("euroc/cam1_sensor.yaml"),
        &data("euroc/cam0_sensor.yaml"),
    )
    .unwrap_err();
    assert_names_file_and_line(&err, &data("euroc/cam0_sensor.yaml"), 0, "to the left");
}

// ------------------------------------------------------------------------------------------
// (c) EuRoC rectification
// ------------------------------------------------------------------------------------------

#[test]
fn kalibr_reads_euroc_values() {
    let cam = read_kalibr(&data("euroc/cam0_sensor.yaml")).unwrap();
    assert_eq!((cam.width, cam.height), (752, 480));
    assert_eq!(
        [cam.fx, cam.fy, cam.cx, cam.cy],
        [458.654, 457.296, 367.215, 248.375]
    );
    assert_eq!(
        cam.distortion,
        [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]
    );
    assert_eq!(cam.t_bs[(0, 1)], -0.999880929698);
    assert_eq!(cam.t_bs[(1, 3)], -0.064676986768);
    assert_eq!(cam.t_bs[(2, 0)], -0.0257744366974);
    assert_eq!(cam.t_bs[(3, 3)], 1.0);

    let pair = euroc_pair();
    let (r, t) = pair.right_from_left();
    // EuRoC's stereo baseline is about 11 cm along the left camera's x axis.
    assert!((t.norm() - 0.1101).abs() < 1e-3, "{t}");
    assert!(t.x < -0.109, "{t}");
    assert!((r * r.transpose() - Matrix3::identity()).abs().max() < 1e-9);
    match Calibration::load(
        &data("euroc/cam0_sensor.yaml"),
        Some(&data("euroc/cam1_sensor.yaml")),
    )
    .unwrap()
    {
        Calibration::Stereo(loaded) => assert_eq!(loaded, pair),
        other => panic!("expected a stereo calibration, got {other:?}"),
    }
}

/// The raw pixel of camera-frame point `p`, with the radial-tangential model written out
/// independently of the library.
fn project_raw(cam: &PinholeCamera, p: &Vector3<f64>) -> [f64; 2] {
    let (x, y) = (p.x / p.z, p.y / p.z);
    let [k1, k2, p1, p2] = cam.distortion;
    let r2 = x * x + y * y;
    let radial = 1.0 + k1 * r2 + k2 * r2 * r2;
    let xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x);
    let yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y;
    [cam.fx * xd + cam.cx, cam.fy * yd + cam.cy]
}

/// The rectified pixel of rectified-frame point `p`.
fn project_rectified(r: &RectifiedStereo, cx: f64, p: &Vector3<f64>) -> [f64; 2] {
    [r.focal * p.x / p.z + cx, r.focal * p.y / p.z + r.cy]
}

/// The map's source position at fractional destination pixel `(u, v)`, bilinearly interpolated,
/// in pixels; `None` if a neighbour is outside the table or marked outside the source.
fn map_at(map: &[i32], w: u32, h: u32, u: f64, v: f64) -> Option<[f64; 2]> {
    if u < 0.0 || v < 0.0 || u > (w - 1) as f64 || v > (h - 1) as f64 {
        return None;
    }
    let (u0, v0) = ((u.floor() as u32).min(w - 2), (v.floor() as u32).min(h - 2));
    let (fu, fv) = (u - u0 as f64, v - v0 as f64);
    let scale = (1u32 << REMAP_FRAC_BITS) as f64;
    let mut out = [0.0; 2];
    for (dv, wv) in [(0, 1.0 - fv), (1, fv)] {
        for (du, wu) in [(0, 1.0 - fu), (1, fu)] {
            let i = ((v0 + dv) * w + u0 + du) as usize;
            let (sx, sy) = (map[2 * i], map[2 * i + 1]);
            if sx == REMAP_OUTSIDE || sy == REMAP_OUTSIDE {
                return None;
            }
            out[0] += wu * wv * sx as f64 / scale;
            out[1] += wu * wv * sy as f64 / scale;
        }
    }
    Some(out)
}

#[test]
fn euroc_rectification_aligns_rows_and_triangulates() {
    let pair = euroc_pair();
    let rect = pair.rectify().unwrap();
    let rs = rect.rectified;
    let (w, h) = (rs.width, rs.height);
    assert_eq!((w, h), (752, 480));
    assert_eq!(rs.doffs(), 0.0);
    assert!((rs.baseline - 0.1101).abs() < 1e-3, "{}", rs.baseline);
    assert_eq!(rect.left_map.len(), 2 * (w * h) as usize);
    assert_eq!(rect.right_map.len(), 2 * (w * h) as usize);
    for r in [rect.r_left, rect.r_right] {
        assert!((r * r.transpose() - Matrix3::identity()).abs().max() < 1e-12);
        assert!((r.determinant() - 1.0).abs() < 1e-12);
    }
    // alpha = 0: (almost) every rectified pixel sees the inside of both raw images.
    for map in [&rect.left_map, &rect.right_map] {
        let outside = map.chunks(2).filter(|c| c[0] == REMAP_OUTSIDE).count();
        assert!(
            outside * 1000 < (w * h) as usize,
            "{outside} pixels outside"
        );
    }

    let (rot, t) = pair.right_from_left();
    let k_inv = rs.left_camera_matrix().try_inverse().unwrap();
    let mut rng = Lcg(0x5eed);
    let tolerance = 0.1 + 1.0 / 32.0;
    let (mut checked_left, mut checked_right, mut worst) = (0, 0, 0.0f64);
    let n = 2000;
    for _ in 0..n {
        // A point 0.5 to 5 m in front of the left camera, in view of its rectified image.
        let (u, v) = (rng.next() * (w - 1) as f64, rng.next() * (h - 1) as f64);
        let depth = 0.5 + 4.5 * rng.next();
        let p_rect_left = k_inv * Vector3::new(u, v, 1.0) * depth;
        let p_left = rect.r_left.transpose() * p_rect_left;
        assert!(p_left.z > 0.4);
        let p_right = rot * p_left + t;

        let raw_left = project_raw(&pair.left, &p_left);
        let raw_right = project_raw(&pair.right, &p_right);
        let [ul, vl] = project_rectified(&rs, rs.cx_left, &(rect.r_left * p_left));
        let [ur, vr] = project_rectified(&rs, rs.cx_right, &(rect.r_right * p_right));

        // Rows agree.
        assert!((vl - vr).abs() < 1e-6, "rows differ: {vl} vs {vr}");
        // Triangulation recovers the point in the rectified left frame.
        let got = Vector3::from(rs.triangulate(ul, vl, ul - ur).unwrap());
        let err = (got - p_rect_left).norm() / p_rect_left.norm();
        assert!(
            err < 1e-6,
            "triangulation error {err}: {got} vs {p_rect_left}"
        );
        // The tables send rectified pixels back to the raw projections.
        if let Some(src) = map_at(&rect.left_map, w, h, ul, vl) {
            let e = (src[0] - raw_left[0]).hypot(src[1] - raw_left[1]);
            worst = worst.max(e);
            assert!(
                e < tolerance,
                "left map at ({ul}, {vl}): {src:?} vs raw {raw_left:?}"
            );
            checked_left += 1;
        }
        if let Some(src) = map_at(&rect.right_map, w, h, ur, vr) {
            let e = (src[0] - raw_right[0]).hypot(src[1] - raw_right[1]);
            worst = worst.max(e);
            assert!(
                e < tolerance,
                "right map at ({ur}, {vr}): {src:?} vs raw {raw_right:?}"
            );
            checked_right += 1;
        }
    }
    assert!(checked_left > n * 99 / 100, "{checked_left}");
    assert!(checked_right > n / 2, "{checked_right}");
    eprintln!("worst remap error {worst:.4} px over {checked_left} + {checked_right} points");
}

// ------------------------------------------------------------------------------------------
// OpenCV oracle (tests/data/euroc/opencv_rectify.txt, from make_opencv_rectify.py)
// ------------------------------------------------------------------------------------------

#[test]
fn euroc_rectification_matches_opencv() {
    let text = std::fs::read_to_string(data("euroc/opencv_rectify.txt")).unwrap();
    let pair = euroc_pair();
    let (_, t) = pair.right_from_left();
    let mut rects = std::collections::HashMap::new();
    let mut maps = Vec::new();
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let f: Vec<&str> = line.split_whitespace().collect();
        let nums = |from: usize| {
            f[from..]
                .iter()
                .map(|s| s.parse::<f64>().unwrap())
                .collect::<Vec<_>>()
        };
        match f[0] {
            "T" => {
                let cv_t = nums(1);
                for i in 0..3 {
                    assert!((cv_t[i] - t[i]).abs() < 1e-12, "T: {cv_t:?} vs {t}");
                }
            }
            "rect" => {
                rects.insert((f[1].parse::<i32>().unwrap(), f[2].to_string()), nums(3));
            }
            "map" => maps.push((f[1].parse::<i32>().unwrap(), nums(2))),
            other => panic!("unknown record {other}"),
        }
    }
    for alpha in [-1, 0, 1] {
        let rect = pair.rectify_with_alpha(alpha as f64).unwrap();
        let rs = rect.rectified;
        let get = |name: &str| &rects[&(alpha, name.to_string())];
        for (name, ours) in [("R1", rect.r_left), ("R2", rect.r_right)] {
            let cv = get(name);
            for r in 0..3 {
                for c in 0..3 {
                    let d = (ours[(r, c)] - cv[3 * r + c]).abs();
                    assert!(
                        d < 1e-12,
                        "alpha {alpha} {name}[{r}][{c}]: {} vs {}",
                        ours[(r, c)],
                        cv[3 * r + c]
                    );
                }
            }
        }
        for name in ["P1", "P2"] {
            let cv = get(name);
            assert!(
                (rs.focal - cv[0]).abs() < 1e-9,
                "alpha {alpha} f: {} vs {}",
                rs.focal,
                cv[0]
            );
            assert!((rs.focal - cv[5]).abs() < 1e-9);
            assert!(
                (rs.cx_left - cv[2]).abs() < 1e-9,
                "alpha {alpha} cx: {} vs {}",
                rs.cx_left,
                cv[2]
            );
            assert!(
                (rs.cy - cv[6]).abs() < 1e-9,
                "alpha {alpha} cy: {} vs {}",
                rs.cy,
                cv[6]
            );
        }
        // P2[0][3] = Tx * f with Tx = -baseline.
        let cv_tx = get("P2")[3] / get("P2")[0];
        assert!(
            (rs.baseline + cv_tx).abs() < 1e-12,
            "baseline {} vs {}",
            rs.baseline,
            -cv_tx
        );
    }
    let mut compared = 0;
    let mut by_alpha = std::collections::HashMap::new();
    for (alpha, m) in maps {
        let rect = by_alpha
            .entry(alpha)
            .or_insert_with(|| pair.rectify_with_alpha(alpha as f64).unwrap());
        let (cam, u, v, x, y) = (m[0] as usize, m[1] as u32, m[2] as u32, m[3], m[4]);
        let (map, raw) = if cam == 0 {
            (&rect.left_map, &pair.left)
        } else {
            (&rect.right_map, &pair.right)
        };
        let i = (v * rect.rectified.width + u) as usize;
        let (sx, sy) = (map[2 * i], map[2 * i + 1]);
        let inside = |p: f64, n: u32| (-2.0..=n as f64 + 1.0).contains(&p);
        if sx == REMAP_OUTSIDE {
            assert_eq!(sy, REMAP_OUTSIDE);
            assert!(
                !inside(x, raw.width) || !inside(y, raw.height),
                "({u}, {v}): ours outside, cv ({x}, {y})"
            );
        } else {
            let scale = (1u32 << REMAP_FRAC_BITS) as f64;
            let (ox, oy) = (sx as f64 / scale, sy as f64 / scale);
            let tol = 0.5 / scale + 1e-3;
            assert!(
                (ox - x).abs() <= tol && (oy - y).abs() <= tol,
                "alpha {alpha} cam {cam} ({u}, {v}): ({ox}, {oy}) vs cv ({x}, {y})"
            );
            compared += 1;
        }
    }
    assert!(compared > 200, "{compared}");
}

// ------------------------------------------------------------------------------------------
// (d) CPU remap of a real image
// ------------------------------------------------------------------------------------------

fn motorcycle_gray() -> GrayImage {
    let rgb = image::open(data("motorcycle/im0.png")).unwrap().to_rgb8();
    GrayImage::from_rgb8(rgb.width(), rgb.height(), rgb.as_raw()).unwrap()
}

fn identity_map(w: u32, h: u32) -> Vec<i32> {
    (0..h as i32)
        .flat_map(|y| (0..w as i32).flat_map(move |x| [x << REMAP_FRAC_BITS, y << REMAP_FRAC_BITS]))
        .collect()
}

#[test]
fn cpu_remap_identity_on_motorcycle_is_exact() {
    let img = motorcycle_gray();
    let (w, h) = (img.width(), img.height());
    let params = RemapParams {
        src_width: w,
        src_height: h,
        dst_width: w,
        dst_height: h,
    };
    let mut dst = GrayImage::zeros(w, h);
    rectify(&params, img.data(), &identity_map(w, h), dst.data_mut()).unwrap();
    assert_eq!(dst, img);
}

/// The left remap table of the EuRoC pair against OpenCV's (tests/data/opencv/euroc_left_map.csv:
/// `stereoRectify(CALIB_ZERO_DISPARITY, alpha 0)` + `initUndistortRectifyMap`, float maps on a
/// 7 px grid): every position inside the image is OpenCV's rounded to 1/32 px.
#[test]
fn euroc_remap_table_is_opencvs_map_in_fixed_point() {
    let rect = euroc_pair().rectify().unwrap();
    let w = rect.remap_params().dst_width as usize;
    let text = std::fs::read_to_string(data("opencv/euroc_left_map.csv")).unwrap();
    let mut checked = 0;
    let mut worst = 0f64;
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        let i = v[1] as usize * w + v[0] as usize;
        let (sx, sy) = (rect.left_map[2 * i], rect.left_map[2 * i + 1]);
        if sx == REMAP_OUTSIDE {
            // Outside: OpenCV's position lies at or beyond one pixel outside the raw image.
            assert!(
                v[2] < -0.9 || v[3] < -0.9 || v[2] > 752.9 || v[3] > 480.9,
                "{line}"
            );
            continue;
        }
        for (ours, cv) in [(sx, v[2]), (sy, v[3])] {
            let e = (f64::from(ours) / 32.0 - cv).abs();
            worst = worst.max(e);
            assert!(
                e <= 1.0 / 64.0 + 1e-3,
                "({}, {}): ours {} vs {cv}",
                v[0],
                v[1],
                f64::from(ours) / 32.0
            );
        }
        checked += 1;
    }
    println!("{checked} positions, worst {worst:.5} px from OpenCV's");
    assert!(checked > 6000);
}

// ------------------------------------------------------------------------------------------
// The WGSL twin
// ------------------------------------------------------------------------------------------

#[test]
fn wgsl_rectify_validates_and_matches_remap_params_layout() {
    use naga::valid::{Capabilities, ValidationFlags, Validator};
    use naga::{AddressSpace, StorageAccess, TypeInner};

    let source =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("shaders/rectify.wgsl"))
            .unwrap();
    let module = naga::front::wgsl::parse_str(&source)
        .unwrap_or_else(|e| panic!("{}", e.emit_to_string(&source)));
    Validator::new(ValidationFlags::all(), Capabilities::empty())
        .validate(&module)
        .unwrap_or_else(|e| panic!("{}", e.emit_to_string(&source)));

    let global = |binding: u32| {
        module
            .global_variables
            .iter()
            .map(|(_, g)| g)
            .find(|g| {
                g.binding
                    .as_ref()
                    .is_some_and(|b| b.group == 0 && b.binding == binding)
            })
            .unwrap_or_else(|| panic!("no @group(0) @binding({binding})"))
    };

    let params = global(0);
    assert_eq!(params.space, AddressSpace::Uniform);
    let TypeInner::Struct { members, span } = &module.types[params.ty].inner else {
        panic!("binding 0 is not a struct");
    };
    assert_eq!(*span as usize, std::mem::size_of::<RemapParams>());
    let rust_fields = [
        ("src_width", std::mem::offset_of!(RemapParams, src_width)),
        ("src_height", std::mem::offset_of!(RemapParams, src_height)),
        ("dst_width", std::mem::offset_of!(RemapParams, dst_width)),
        ("dst_height", std::mem::offset_of!(RemapParams, dst_height)),
    ];
    assert_eq!(members.len(), rust_fields.len());
    for (m, (name, offset)) in members.iter().zip(rust_fields) {
        assert_eq!(m.name.as_deref(), Some(name));
        assert_eq!(m.offset as usize, offset, "{name}");
        assert!(matches!(module.types[m.ty].inner, TypeInner::Scalar(s) if s == naga::Scalar::U32));
    }

    for (binding, scalar, writable) in [
        (1, naga::Scalar::U32, false),
        (2, naga::Scalar::I32, false),
        (3, naga::Scalar::U32, true),
    ] {
        let g = global(binding);
        let AddressSpace::Storage { access } = g.space else {
            panic!("binding {binding} is not a storage buffer");
        };
        assert_eq!(
            access.contains(StorageAccess::STORE),
            writable,
            "binding {binding}"
        );
        let TypeInner::Array { base, .. } = module.types[g.ty].inner else {
            panic!("binding {binding} is not an array");
        };
        assert!(
            matches!(module.types[base].inner, TypeInner::Scalar(s) if s == scalar),
            "binding {binding}"
        );
    }

    let entry = module
        .entry_points
        .iter()
        .find(|e| e.name == "main")
        .expect("entry point main");
    assert_eq!(entry.stage, naga::ShaderStage::Compute);
    assert_eq!(entry.workgroup_size, [64, 1, 1]);
}
