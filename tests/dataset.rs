//! EuRoC-layout recordings: write → read round trips, EuRoC's exact headers and `sensor.yaml`
//! style, header variants from the wild, errors, and pairing of unsynchronised frames.
//!
//! Numbers are compared exactly (`==`, and bit for bit where stated): the writer prints every
//! `f64` with the shortest text that parses back to the same value.
#![expect(
    clippy::excessive_precision,
    reason = "EuRoC's rows are quoted digit for digit"
)]

use std::path::{Path, PathBuf};

use aerograsp::fallback::GrayImage;
use aerograsp::formats::euroc::{
    pair_frames, read_camera_yaml, read_imu_yaml, read_recording, write_camera_yaml, Frame,
    FramePair, GroundTruth, ImuInfo, ImuSample, ObjectTruth, Orientation, RecordingWriter,
    CAMERA_CSV_HEADER, GROUND_TRUTH_CSV_HEADER, IMU_CSV_HEADER, ORIENTATION_CSV_HEADER,
};
use aerograsp::formats::kalibr::read_kalibr;
use aerograsp::geometry::PinholeCamera;
use nalgebra::Matrix4;
use proptest::prelude::*;

/// EuRoC's header lines, as in the dataset's files.
const EUROC_CAM_HEADER: &str = "#timestamp [ns],filename";
const EUROC_IMU_HEADER: &str = "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]";
const EUROC_GT_HEADER: &str = "#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]";

fn fixture(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/euroc")
        .join(name)
}

/// A fresh, empty temporary folder for one test.
fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aerograsp-dataset-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// EuRoC's two cameras, shrunk to 8x6 pixels so that the test images stay tiny.
fn cameras() -> (PinholeCamera, PinholeCamera) {
    let mut c0 = read_kalibr(&fixture("cam0_sensor.yaml")).unwrap();
    let mut c1 = read_kalibr(&fixture("cam1_sensor.yaml")).unwrap();
    for c in [&mut c0, &mut c1] {
        // Tiny images; the principal point scaled with them (it must lie in the image).
        c.cx *= 8.0 / f64::from(c.width);
        c.cy *= 6.0 / f64::from(c.height);
        c.width = 8;
        c.height = 6;
    }
    (c0, c1)
}

fn imu_info() -> ImuInfo {
    ImuInfo {
        t_bs: Matrix4::identity(),
        rate_hz: 200.0,
        gyroscope_noise_density: 1.6968e-04,
        gyroscope_random_walk: 1.9393e-05,
        accelerometer_noise_density: 2.0000e-3,
        accelerometer_random_walk: 3.0000e-3,
    }
}

fn image(seed: u8) -> GrayImage {
    let data = (0..48u32)
        .map(|i| (i as u8).wrapping_mul(5).wrapping_add(seed))
        .collect();
    GrayImage::new(8, 6, data).unwrap()
}

/// Values that need every digit, or an exponent, to round-trip.
const AWKWARD: [f64; 8] = [
    0.1 + 0.2,
    -1.0 / 3.0,
    1.76187114e-05,
    5e-324,
    -1.7976931348623157e308,
    1e21,
    -0.0,
    9.80665,
];

fn awk(i: usize) -> f64 {
    AWKWARD[i % AWKWARD.len()]
}

/// `q` scaled to unit norm (through its largest value first, so that no square overflows); its
/// values stay awkward to print.
fn unit(q: [f64; 4]) -> [f64; 4] {
    let m = q.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let s = q.map(|v| v / m);
    let n = s.iter().map(|v| v * v).sum::<f64>().sqrt();
    s.map(|v| v / n)
}

struct Written {
    cam0: PinholeCamera,
    cam1: PinholeCamera,
    frames: [Vec<i64>; 2],
    imu: Vec<ImuSample>,
    orientation: Vec<Orientation>,
    ground_truth: Vec<GroundTruth>,
    objects: Vec<ObjectTruth>,
}

fn objects() -> Vec<ObjectTruth> {
    vec![
        ObjectTruth {
            id: 0,
            name: "red can".into(),
            category: "can".into(),
            position: [1.5, -0.25, 0.1 + 0.2],
            orientation: [1.0, 0.0, 0.0, 0.0],
            size: [0.066, 0.066, 0.115],
            dominant_axis: [0.0, 0.0, 1.0],
        },
        ObjectTruth {
            id: 7,
            name: "box \"B\" / ü".into(),
            category: "box".into(),
            position: [-2.0, 1e-17, 3.0],
            orientation: [
                std::f64::consts::FRAC_1_SQRT_2,
                0.0,
                0.0,
                std::f64::consts::FRAC_1_SQRT_2,
            ],
            size: [0.2, 0.1, 0.05],
            dominant_axis: [0.0, 1.0, 0.0],
        },
    ]
}

/// Writes a complete recording into `dir` and returns what was written.
fn write_full(dir: &Path) -> Written {
    let (cam0, cam1) = cameras();
    let t0 = 1_403_636_579_763_555_584_i64;
    let mut w = RecordingWriter::create(dir, &cam0, &cam1, 20.0, Some(&imu_info())).unwrap();
    // Unsynchronised cameras: cam1 lags by a few milliseconds.
    let frames = [
        vec![t0, t0 + 50_000_000, t0 + 100_000_000],
        vec![
            t0 + 3_000_000,
            t0 + 52_500_000,
            t0 + 104_000_000,
            t0 + 150_000_000,
        ],
    ];
    for (cam, ts) in frames.iter().enumerate() {
        for (k, &t) in ts.iter().enumerate() {
            w.write_frame(cam, t, &image((10 * cam + k) as u8)).unwrap();
        }
    }
    let imu: Vec<ImuSample> = (0..10)
        .map(|i| ImuSample {
            t_ns: t0 + i as i64 * 5_000_000,
            gyro: [awk(i), awk(i + 1), awk(i + 2)],
            accel: [awk(i + 3), awk(i + 4), awk(i + 5)],
        })
        .collect();
    let orientation: Vec<Orientation> = (0..4)
        .map(|i| Orientation {
            t_ns: t0 + i as i64 * 10_000_000,
            q_wxyz: unit([awk(i), awk(i + 1), awk(i + 2), awk(i + 3)]),
        })
        .collect();
    let ground_truth: Vec<GroundTruth> = (0..5)
        .map(|i| GroundTruth {
            t_ns: t0 + i as i64 * 5_000_000,
            position: [awk(i), awk(i + 1), awk(i + 2)],
            q_wxyz: unit([awk(i + 3), awk(i + 4), awk(i + 5), awk(i + 6)]),
            velocity: [awk(i + 7), awk(i + 8), awk(i + 9)],
            gyro_bias: [awk(i + 10), awk(i + 11), awk(i + 12)],
            accel_bias: [awk(i + 13), awk(i + 14), awk(i + 15)],
        })
        .collect();
    imu.iter().for_each(|s| w.write_imu(s));
    orientation.iter().for_each(|o| w.write_orientation(o));
    ground_truth.iter().for_each(|g| w.write_ground_truth(g));
    let objects = objects();
    w.write_objects(&objects).unwrap();
    w.finish().unwrap();
    Written {
        cam0,
        cam1,
        frames,
        imu,
        orientation,
        ground_truth,
        objects,
    }
}

fn bits<const N: usize>(v: [f64; N]) -> [u64; N] {
    v.map(f64::to_bits)
}

#[test]
fn round_trip_of_every_file_is_exact() {
    let dir = tmp("round-trip");
    let w = write_full(&dir);
    let r = read_recording(&dir).unwrap();
    assert_eq!(r.root, dir);

    for (cam, (camera, sensor)) in [(&r.cam0, &w.cam0), (&r.cam1, &w.cam1)]
        .into_iter()
        .enumerate()
    {
        assert_eq!(&camera.sensor, sensor);
        assert_eq!(camera.rate_hz, 20.0);
        let expected: Vec<Frame> = w.frames[cam]
            .iter()
            .map(|&t| Frame {
                t_ns: t,
                path: PathBuf::from(format!("{t}.png")),
            })
            .collect();
        assert_eq!(camera.frames, expected);
        for (k, f) in camera.frames.iter().enumerate() {
            let path = r.frame_path(cam, f).unwrap();
            assert_eq!(path, dir.join(format!("mav0/cam{cam}/data/{}.png", f.t_ns)));
            let img = r.load_frame(cam, k).unwrap();
            assert_eq!(img.data(), image((10 * cam + k) as u8).data());
        }
    }
    assert!(r.load_frame(0, 3).is_err());
    assert!(r.load_frame(2, 0).is_err());
    // A missing image names the list that names it, the frame and the image.
    let f1 = r.frame_path(1, &r.cam1.frames[1]).unwrap();
    std::fs::rename(&f1, dir.join("moved.png")).unwrap();
    let e = r.load_frame(1, 1).unwrap_err().to_string();
    let t = r.cam1.frames[1].t_ns;
    assert!(
        e.starts_with(&format!(
            "{}: frame 1 ({t} ns, image \"{t}.png\"): ",
            dir.join("mav0/cam1/data.csv").display()
        )),
        "{e}"
    );
    assert!(e.contains(&f1.display().to_string()), "{e}");
    std::fs::rename(dir.join("moved.png"), &f1).unwrap();

    let (info, samples) = r.imu.clone().unwrap();
    assert_eq!(info, imu_info());
    assert_eq!(samples, w.imu);
    assert_eq!(r.orientation, w.orientation);
    assert_eq!(r.ground_truth, w.ground_truth);
    assert_eq!(r.objects, w.objects);
    // Bit for bit, signed zeros and subnormals included.
    for (a, b) in samples.iter().zip(&w.imu) {
        assert_eq!(bits(a.gyro), bits(b.gyro));
        assert_eq!(bits(a.accel), bits(b.accel));
    }
    for (a, b) in r.ground_truth.iter().zip(&w.ground_truth) {
        assert_eq!(bits(a.position), bits(b.position));
        assert_eq!(bits(a.q_wxyz), bits(b.q_wxyz));
        assert_eq!(bits(a.velocity), bits(b.velocity));
        assert_eq!(bits(a.gyro_bias), bits(b.gyro_bias));
        assert_eq!(bits(a.accel_bias), bits(b.accel_bias));
    }
    for (a, b) in r.orientation.iter().zip(&w.orientation) {
        assert_eq!(bits(a.q_wxyz), bits(b.q_wxyz));
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

fn first_line(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap();
    text.split('\n').next().unwrap().to_string()
}

#[test]
fn written_headers_and_column_order_are_euroc_s() {
    let dir = tmp("headers");
    let w = write_full(&dir);
    let mav0 = dir.join("mav0");
    assert_eq!(CAMERA_CSV_HEADER, EUROC_CAM_HEADER);
    assert_eq!(IMU_CSV_HEADER, EUROC_IMU_HEADER);
    assert_eq!(GROUND_TRUTH_CSV_HEADER, EUROC_GT_HEADER);
    assert_eq!(ORIENTATION_CSV_HEADER, "#timestamp [ns],q_w,q_x,q_y,q_z");
    for (file, header) in [
        ("cam0/data.csv", EUROC_CAM_HEADER),
        ("cam1/data.csv", EUROC_CAM_HEADER),
        ("imu0/data.csv", EUROC_IMU_HEADER),
        ("imu0/orientation.csv", ORIENTATION_CSV_HEADER),
        ("state_groundtruth_estimate0/data.csv", EUROC_GT_HEADER),
    ] {
        assert_eq!(
            first_line(&mav0.join(file)).as_bytes(),
            header.as_bytes(),
            "{file}"
        );
    }

    // Rows: plain ',' separators, LF line ends, EuRoC's column order.
    let cam0 = std::fs::read_to_string(mav0.join("cam0/data.csv")).unwrap();
    let t = w.frames[0][0];
    assert_eq!(cam0.lines().nth(1).unwrap(), format!("{t},{t}.png"));
    assert!(!cam0.contains('\r') && cam0.ends_with(".png\n"));
    assert!(mav0.join(format!("cam0/data/{t}.png")).is_file());

    let parse = |file: &str| -> Vec<f64> {
        let text = std::fs::read_to_string(mav0.join(file)).unwrap();
        let row = text.lines().nth(1).unwrap().to_string();
        assert!(!row.contains(' '), "{row}");
        row.split(',').map(|v| v.parse().unwrap()).collect()
    };
    let s = &w.imu[0];
    let imu_row = parse("imu0/data.csv");
    assert_eq!(imu_row[0], s.t_ns as f64);
    assert_eq!(&imu_row[1..], &[s.gyro, s.accel].concat()[..]);
    let g = &w.ground_truth[0];
    let gt_row = parse("state_groundtruth_estimate0/data.csv");
    assert_eq!(gt_row.len(), 17);
    assert_eq!(
        &gt_row[1..],
        &[
            &g.position[..],
            &g.q_wxyz[..],
            &g.velocity[..],
            &g.gyro_bias[..],
            &g.accel_bias[..]
        ]
        .concat()[..]
    );
    let o = &w.orientation[0];
    assert_eq!(&parse("imu0/orientation.csv")[1..], &o.q_wxyz[..]);

    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(mav0.join("objects0/objects.json")).unwrap())
            .unwrap();
    let first = &json["objects"][0];
    assert_eq!(first["id"], 0);
    assert_eq!(first["category"], "can");
    assert_eq!(first["orientation"][0], 1.0);
    assert_eq!(first["dominant_axis"][2], 1.0);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn camera_yaml_is_written_in_euroc_s_exact_style() {
    let dir = tmp("cam-yaml");
    let fixture_path = fixture("cam0_sensor.yaml");
    let cam0 = read_kalibr(&fixture_path).unwrap();
    let out = dir.join("sensor.yaml");
    write_camera_yaml(&out, &cam0, 20.0, "VI-Sensor cam0 (MT9M034)").unwrap();
    assert_eq!(
        std::fs::read_to_string(&out).unwrap(),
        std::fs::read_to_string(&fixture_path).unwrap()
    );
    // cam1's file writes one coefficient as 3.55590700e-05; the values still agree exactly.
    let cam1 = read_kalibr(&fixture("cam1_sensor.yaml")).unwrap();
    write_camera_yaml(&out, &cam1, 20.0, "VI-Sensor cam1 (MT9M034)").unwrap();
    assert_eq!(read_kalibr(&out).unwrap(), cam1);
    assert_eq!(
        read_camera_yaml(&fixture("cam1_sensor.yaml")).unwrap(),
        (cam1, 20.0)
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn recorded_sensor_yaml_is_read_by_read_kalibr() {
    let dir = tmp("kalibr");
    let w = write_full(&dir);
    let mav0 = dir.join("mav0");
    assert_eq!(read_kalibr(&mav0.join("cam0/sensor.yaml")).unwrap(), w.cam0);
    assert_eq!(read_kalibr(&mav0.join("cam1/sensor.yaml")).unwrap(), w.cam1);
    let text = std::fs::read_to_string(mav0.join("cam1/sensor.yaml")).unwrap();
    let keys: Vec<&str> = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with(' ') && l.contains(':'))
        .map(|l| l.split(':').next().unwrap())
        .collect();
    assert_eq!(
        keys,
        [
            "sensor_type",
            "comment",
            "T_BS",
            "rate_hz",
            "resolution",
            "camera_model",
            "intrinsics",
            "distortion_model",
            "distortion_coefficients"
        ]
    );
    assert!(text.contains("sensor_type: camera\n"));
    assert!(text.contains("  cols: 4\n  rows: 4\n  data: ["));
    assert!(text.contains("rate_hz: 20\nresolution: [8, 6]\ncamera_model: pinhole\n"));
    assert!(text.contains("] #fu, fv, cu, cv\ndistortion_model: radial-tangential\n"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn imu_yaml_has_euroc_s_keys_and_round_trips() {
    let dir = tmp("imu-yaml");
    write_full(&dir);
    let path = dir.join("mav0/imu0/sensor.yaml");
    let text = std::fs::read_to_string(&path).unwrap();
    let keys: Vec<&str> = text
        .lines()
        .filter(|l| !l.starts_with('#') && !l.starts_with(' ') && l.contains(':'))
        .map(|l| l.split(':').next().unwrap())
        .collect();
    assert_eq!(
        keys,
        [
            "sensor_type",
            "comment",
            "T_BS",
            "rate_hz",
            "gyroscope_noise_density",
            "gyroscope_random_walk",
            "accelerometer_noise_density",
            "accelerometer_random_walk"
        ]
    );
    assert!(text.contains("sensor_type: imu\n"));
    assert!(text.contains("rate_hz: 200\n"));
    assert!(text.contains(
        "  data: [1.0, 0.0, 0.0, 0.0,\n         0.0, 1.0, 0.0, 0.0,\n         0.0, 0.0, 1.0, 0.0,\n         0.0, 0.0, 0.0, 1.0]\n"
    ));
    assert_eq!(read_imu_yaml(&path).unwrap(), imu_info());
    // A camera file is not an IMU file.
    let err = read_imu_yaml(&fixture("cam0_sensor.yaml"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("cam0_sensor.yaml:2: sensor_type"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// EuRoC's own IMU `sensor.yaml`, as the dataset ships it.
const EUROC_IMU_YAML: &str = "#Default imu sensor yaml file
sensor_type: imu
comment: VI-Sensor IMU (ADIS16448)

# Sensor extrinsics wrt. the body-frame.
T_BS:
  cols: 4
  rows: 4
  data: [1.0, 0.0, 0.0, 0.0,
         0.0, 1.0, 0.0, 0.0,
         0.0, 0.0, 1.0, 0.0,
         0.0, 0.0, 0.0, 1.0]
rate_hz: 200

# inertial sensor noise model parameters (static)
gyroscope_noise_density: 1.6968e-04     # [ rad / s / sqrt(Hz) ]   ( gyro \"white noise\" )
gyroscope_random_walk: 1.9393e-05       # [ rad / s^2 / sqrt(Hz) ] ( gyro bias diffusion )
accelerometer_noise_density: 2.0000e-3  # [ m / s^2 / sqrt(Hz) ]   ( accel \"white noise\" )
accelerometer_random_walk: 3.0000e-3    # [ m / s^3 / sqrt(Hz) ].  ( accel bias diffusion )
";

/// Writes a minimal recording by hand: two cameras from the fixtures, and `files` (relative to
/// `mav0/`) with the given contents.
fn hand_written(name: &str, files: &[(&str, &str)]) -> PathBuf {
    let dir = tmp(name);
    for cam in ["cam0", "cam1"] {
        let d = dir.join("mav0").join(cam);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::copy(
            fixture(&format!("{cam}_sensor.yaml")),
            d.join("sensor.yaml"),
        )
        .unwrap();
        std::fs::write(d.join("data.csv"), "#timestamp [ns],filename\n").unwrap();
    }
    for (file, text) in files {
        let p = dir.join("mav0").join(file);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, text).unwrap();
    }
    dir
}

#[test]
fn header_variants_from_the_wild_are_accepted() {
    let gt_row = "1403636580838555648,4.688319,-1.786938,0.783338,0.534108,-0.153029,-0.827383,-0.082152,-0.027876,0.033207,0.800006,-0.003172,0.021267,0.078502,-0.025266,0.136696,0.075593";
    // The same row 5 ms later (rows must be strictly increasing in time).
    let gt_spaced = gt_row
        .replace("1403636580838555648", "1403636580843555648")
        .replace(',', ", ");
    let cases: Vec<(&str, String)> = vec![
        // ", " separators everywhere, `# timestamp`, CRLF, trailing empty lines.
        (
            "cam0/data.csv",
            "# timestamp [ns], filename\r\n1403636579763555584, 1403636579763555584.png\r\n\
             1403636579813555456 ,1403636579813555456.png \r\n\r\n\r\n"
                .to_string(),
        ),
        // Leading spaces, no '#', trailing comma, tabs.
        (
            "cam1/data.csv",
            "  timestamp [ns],filename\n  1403636579763555584,1403636579763555584.png,\n\
             \t1403636579813555456,\t1403636579813555456.png\n\n"
                .to_string(),
        ),
        (
            "imu0/data.csv",
            "\u{feff}#timestamp [ns], w_RS_S_x [rad s^-1], w_RS_S_y [rad s^-1], w_RS_S_z [rad s^-1], a_RS_S_x [m s^-2], a_RS_S_y [m s^-2], a_RS_S_z [m s^-2]\r\n\
             1403636579758555392,-0.099134701513277898,0.14730578886832138,0.02722713633111154,8.1476917083333333,-0.37592158333333331,-2.4026292499999999\r\n\
             \x20  1403636579763555584 , -0.099134701513277898 , 0.14032447186034408 , 0.029321531433504864 , 8.033280791666666 , -0.40861041666666664 , -2.4026292499999999 \r\n"
                .to_string(),
        ),
        ("imu0/sensor.yaml", EUROC_IMU_YAML.replace('\n', "\r\n")),
        (
            "imu0/orientation.csv",
            "#  timestamp [ns], q_w, q_x, q_y, q_z\n 10, 1, 0, 0, 0\n\n".to_string(),
        ),
        (
            "state_groundtruth_estimate0/data.csv",
            format!("{EUROC_GT_HEADER}\r\n{gt_row}\r\n  {gt_spaced}  \r\n\r\n"),
        ),
        (
            "objects0/objects.json",
            "\u{feff}{\r\n \"objects\": [{\"id\": 3, \"name\": \"can\", \"category\": \"can\", \"position\": [1, 2, 3], \"orientation\": [1, 0, 0, 0], \"size\": [0.1, 0.1, 0.2], \"dominant_axis\": [0, 0, 1], \"extra\": true}]\r\n}\r\n"
                .to_string(),
        ),
    ];
    let files: Vec<(&str, &str)> = cases.iter().map(|(f, t)| (*f, t.as_str())).collect();
    let dir = hand_written("variants", &files);
    let r = read_recording(&dir).unwrap();
    let frames = vec![
        Frame {
            t_ns: 1403636579763555584,
            path: "1403636579763555584.png".into(),
        },
        Frame {
            t_ns: 1403636579813555456,
            path: "1403636579813555456.png".into(),
        },
    ];
    assert_eq!(r.cam0.frames, frames);
    assert_eq!(r.cam1.frames, frames);
    assert_eq!(
        r.cam0.sensor,
        read_kalibr(&fixture("cam0_sensor.yaml")).unwrap()
    );
    let (info, imu) = r.imu.unwrap();
    assert_eq!(info, imu_info());
    assert_eq!(
        imu,
        vec![
            ImuSample {
                t_ns: 1403636579758555392,
                gyro: [
                    -0.099134701513277898,
                    0.14730578886832138,
                    0.02722713633111154
                ],
                accel: [
                    8.1476917083333333,
                    -0.37592158333333331,
                    -2.4026292499999999
                ],
            },
            ImuSample {
                t_ns: 1403636579763555584,
                gyro: [
                    -0.099134701513277898,
                    0.14032447186034408,
                    0.029321531433504864
                ],
                accel: [8.033280791666666, -0.40861041666666664, -2.4026292499999999],
            }
        ]
    );
    assert_eq!(
        r.orientation,
        vec![Orientation {
            t_ns: 10,
            q_wxyz: [1.0, 0.0, 0.0, 0.0]
        }]
    );
    let g = GroundTruth {
        t_ns: 1403636580838555648,
        position: [4.688319, -1.786938, 0.783338],
        q_wxyz: [0.534108, -0.153029, -0.827383, -0.082152],
        velocity: [-0.027876, 0.033207, 0.800006],
        gyro_bias: [-0.003172, 0.021267, 0.078502],
        accel_bias: [-0.025266, 0.136696, 0.075593],
    };
    let g2 = GroundTruth {
        t_ns: 1403636580843555648,
        ..g
    };
    assert_eq!(r.ground_truth, vec![g, g2]);
    assert_eq!(r.objects.len(), 1);
    assert_eq!(r.objects[0].id, 3);
    assert_eq!(r.objects[0].size, [0.1, 0.1, 0.2]);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn missing_optional_parts_are_none_or_empty() {
    let dir = hand_written("optional", &[]);
    let r = read_recording(&dir).unwrap();
    assert!(r.cam0.frames.is_empty() && r.cam1.frames.is_empty());
    assert_eq!(r.cam0.rate_hz, 20.0);
    assert!(r.imu.is_none());
    assert!(r.orientation.is_empty() && r.ground_truth.is_empty() && r.objects.is_empty());
    std::fs::remove_dir_all(&dir).unwrap();

    // A writer without IMU, ground truth or objects gives the same.
    let dir = tmp("optional-writer");
    let (c0, c1) = cameras();
    let mut w = RecordingWriter::create(&dir, &c0, &c1, 15.0, None).unwrap();
    w.write_frame(1, 5, &image(0)).unwrap();
    w.write_objects(&[]).unwrap();
    w.finish().unwrap();
    assert!(!dir.join("mav0/imu0").exists());
    assert!(dir.join("mav0/objects0/objects.json").is_file());
    let r = read_recording(&dir).unwrap();
    assert!(r.imu.is_none() && r.ground_truth.is_empty() && r.objects.is_empty());
    assert_eq!(r.cam1.rate_hz, 15.0);
    assert_eq!(r.cam1.frames.len(), 1);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn missing_cameras_are_errors_naming_the_file() {
    let dir = hand_written("no-cam1", &[]);
    std::fs::remove_dir_all(dir.join("mav0/cam1")).unwrap();
    let err = read_recording(&dir).unwrap_err().to_string();
    assert!(err.contains("cam1") && err.contains("data.csv"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();

    let dir = hand_written("no-cam1-yaml", &[]);
    std::fs::remove_file(dir.join("mav0/cam1/sensor.yaml")).unwrap();
    let err = read_recording(&dir).unwrap_err().to_string();
    assert!(err.contains("cam1") && err.contains("sensor.yaml"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();

    let dir = tmp("no-mav0");
    let err = read_recording(&dir).unwrap_err().to_string();
    assert!(err.contains("mav0") && err.contains("cam0"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();

    // IMU samples without their sensor.yaml.
    let dir = hand_written("no-imu-yaml", &[("imu0/data.csv", EUROC_IMU_HEADER)]);
    let err = read_recording(&dir).unwrap_err().to_string();
    assert!(err.contains("imu0") && err.contains("sensor.yaml"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn malformed_rows_give_errors_naming_file_and_line() {
    let imu_ok = "1,0,0,0,0,0,9.8";
    let cases: Vec<(&str, String, usize, &str)> = vec![
        (
            "cam0/data.csv",
            "#timestamp [ns],filename\n1,1.png\n2\n".into(),
            3,
            "expected 2 comma-separated fields",
        ),
        (
            "cam1/data.csv",
            "#timestamp [ns],filename\n1,1.png\n1.5e9,x.png\n".into(),
            3,
            "not an integer timestamp",
        ),
        (
            "cam1/data.csv",
            "#timestamp [ns],filename\n\n5,5.png\n4,4.png\n".into(),
            4,
            "earlier than the previous",
        ),
        (
            "cam0/data.csv",
            "#timestamp [ns],filename\n5,5.png\n7,7.png\n7,8.png\n".into(),
            4,
            "7 repeats the previous row's",
        ),
        (
            "cam0/data.csv",
            "#timestamp [ns],filename\n1, \n".into(),
            2,
            "filename: empty",
        ),
        (
            "imu0/data.csv",
            format!("{EUROC_IMU_HEADER}\r\n{imu_ok}\r\n2,0,0,zero,0,0,9.8\r\n"),
            3,
            "w_RS_S_z: \"zero\" is not a number",
        ),
        (
            "imu0/data.csv",
            format!("{EUROC_IMU_HEADER}\n{imu_ok}\n2,0,0,0,0,0,9.8\n3,0,0,0,0,0,NaN\n"),
            4,
            "a_RS_S_z: \"NaN\" is not a finite number",
        ),
        (
            "imu0/data.csv",
            format!("{EUROC_IMU_HEADER}\n{imu_ok}\n2,0,0,0,0,0,9.8\n2,0,0,0,0,0,9.8\n"),
            4,
            "2 repeats the previous row's",
        ),
        (
            "cam0/data.csv",
            "#timestamp [ns],filename\n1,1.png\n2,../../cam1/data/2.png\n".into(),
            3,
            "leaves the camera's data/ folder",
        ),
        (
            "cam1/data.csv",
            "#timestamp [ns],filename\n1,/etc/passwd\n".into(),
            2,
            "leaves the camera's data/ folder",
        ),
        (
            "imu0/orientation.csv",
            "#timestamp [ns],q_w,q_x,q_y,q_z\n1,1,0,0,0\n1,1,0,0,0\n".into(),
            3,
            "1 repeats the previous row's",
        ),
        (
            "imu0/orientation.csv",
            "#timestamp [ns],q_w,q_x,q_y,q_z\n1,1,0,0,0\n2,0.5,0.5,0.5,0.5\n3,2,0,0,0\n".into(),
            4,
            "q_w..q_z: the quaternion's norm is 2, not 1",
        ),
        (
            "state_groundtruth_estimate0/data.csv",
            format!(
                "{EUROC_GT_HEADER}\n1,0,0,0,0.99,0,0,0,{}\n",
                ["0"; 9].join(",")
            ),
            2,
            "q_RS_w..q_RS_z: the quaternion's norm is 0.99,",
        ),
        (
            "imu0/orientation.csv",
            "#timestamp [ns],q_w,q_x,q_y,q_z\n1,1,0,0\n".into(),
            2,
            "expected 5 comma-separated fields",
        ),
        (
            "state_groundtruth_estimate0/data.csv",
            format!("{EUROC_GT_HEADER}\n1,{}\n", ["0"; 15].join(",")),
            2,
            "expected 17 comma-separated fields",
        ),
        (
            "imu0/sensor.yaml",
            EUROC_IMU_YAML.replace("rate_hz: 200", "rate_hz: fast"),
            13,
            "rate_hz: \"fast\" is not a number",
        ),
        (
            "imu0/sensor.yaml",
            EUROC_IMU_YAML.replace("0.0, 0.0, 0.0, 1.0]", "0.0, 0.0, 0.0]"),
            9,
            "T_BS.data: expected 16 values, got 15",
        ),
        (
            "objects0/objects.json",
            "{\"objects\": [\n  {\"id\": 1, \"name\": \"a\"}\n]}\n".into(),
            2,
            "missing field",
        ),
        (
            "objects0/objects.json",
            "{\"objects\": [\n\n  {\"id\": -1,".into(),
            3,
            "",
        ),
    ];
    for (i, (file, text, line, message)) in cases.into_iter().enumerate() {
        let mut files = vec![(file, text.as_str())];
        if file.starts_with("imu0/data") {
            files.push(("imu0/sensor.yaml", EUROC_IMU_YAML));
        } else if file == "imu0/sensor.yaml" {
            files.push(("imu0/data.csv", EUROC_IMU_HEADER));
        }
        let dir = hand_written(&format!("malformed-{i}"), &files);
        let err = read_recording(&dir).unwrap_err();
        // Data files (CSV, JSON) are parse errors; sensor.yaml files are calibration errors.
        if file.ends_with(".yaml") {
            assert!(
                matches!(err, aerograsp::Error::Calibration { .. }),
                "{file}: {err:?}"
            );
        } else {
            assert!(
                matches!(err, aerograsp::Error::Parse { .. }),
                "{file}: {err:?}"
            );
        }
        let err = err.to_string();
        let prefix = format!("{}:{line}: ", dir.join("mav0").join(file).display());
        assert!(
            err.starts_with(&prefix),
            "{file}: {err:?} does not start with {prefix:?}"
        );
        assert!(err.contains(message), "{file}: {err:?} lacks {message:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn writer_refuses_bad_input() {
    let (c0, c1) = cameras();
    let dir = tmp("writer-bad");
    let mut w = RecordingWriter::create(&dir, &c0, &c1, 20.0, None).unwrap();
    assert_eq!(w.root(), dir);
    assert!(w
        .write_frame(2, 1, &image(0))
        .unwrap_err()
        .to_string()
        .contains("cam"));
    let small = GrayImage::zeros(4, 3);
    let err = w.write_frame(0, 1, &small).unwrap_err().to_string();
    assert!(err.contains("4x3") && err.contains("8x6"), "{err}");
    w.write_frame(0, 10, &image(0)).unwrap();
    let err = w.write_frame(0, 10, &image(1)).unwrap_err().to_string();
    assert!(err.contains("cam0") && err.contains("not after"), "{err}");
    w.write_frame(1, 10, &image(1)).unwrap();
    let mut bad = objects();
    bad[1].id = 0;
    assert!(w
        .write_objects(&bad)
        .unwrap_err()
        .to_string()
        .contains("twice"));
    bad[1].id = 1;
    bad[1].size[0] = f64::INFINITY;
    assert!(w
        .write_objects(&bad)
        .unwrap_err()
        .to_string()
        .contains("non-finite"));
    // The first deferred error is the one finish reports.
    w.write_imu(&ImuSample {
        t_ns: 1,
        gyro: [0.0; 3],
        accel: [0.0; 3],
    });
    w.write_orientation(&Orientation {
        t_ns: 1,
        q_wxyz: [f64::NAN, 0.0, 0.0, 0.0],
    });
    let err = w.finish().unwrap_err().to_string();
    assert!(err.contains("without ImuInfo"), "{err}");
    // What was written before the errors reads back.
    let r = read_recording(&dir).unwrap();
    assert_eq!(r.cam0.frames.len(), 1);
    assert_eq!(r.cam1.frames.len(), 1);
    assert!(r.orientation.is_empty());

    // An existing recording is never overwritten.
    let err = RecordingWriter::create(&dir, &c0, &c1, 20.0, None)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("mav0") && err.contains("existing recording"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();

    let dir = tmp("writer-bad-2");
    let mut w = RecordingWriter::create(&dir, &c0, &c1, 20.0, Some(&imu_info())).unwrap();
    let gt = |t_ns, x| GroundTruth {
        t_ns,
        position: [x, 0.0, 0.0],
        q_wxyz: [1.0, 0.0, 0.0, 0.0],
        velocity: [0.0; 3],
        gyro_bias: [0.0; 3],
        accel_bias: [0.0; 3],
    };
    w.write_ground_truth(&gt(5, 0.0));
    w.write_ground_truth(&gt(4, 0.0));
    let err = w.finish().unwrap_err().to_string();
    assert!(
        err.contains("state_groundtruth_estimate0") && err.contains("not after"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();

    for (name, rate) in [("rate-zero", 0.0), ("rate-nan", f64::NAN)] {
        let dir = tmp(name);
        let err = RecordingWriter::create(&dir, &c0, &c1, rate, None).unwrap_err();
        assert!(err.to_string().contains("rate_hz"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
    let dir = tmp("bad-t-bs");
    let mut skew = c1.clone();
    skew.t_bs[(0, 1)] += 0.5;
    let err = RecordingWriter::create(&dir, &c0, &skew, 20.0, None)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("cam1") && err.contains("not a rotation"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

fn frames(ts: &[i64]) -> Vec<Frame> {
    ts.iter()
        .map(|&t| Frame {
            t_ns: t,
            path: format!("{t}.png").into(),
        })
        .collect()
}

fn pairs(p: &[FramePair]) -> Vec<(usize, usize, i64)> {
    p.iter().map(|p| (p.left, p.right, p.offset_ns)).collect()
}

#[test]
fn pair_frames_takes_the_nearest_right_frame() {
    // 20 Hz cameras, the right one jittered by up to ±4 ms and starting late.
    let left = frames(&[0, 50_000_000, 100_000_000, 150_000_000, 200_000_000]);
    let right = frames(&[
        53_900_000,
        96_100_000,
        126_000_000, // nearer to 150 ms than 96.1 ms is, but 173 ms is nearer still
        173_000_000,
        250_000_000,
    ]);
    assert_eq!(
        pairs(&pair_frames(&left, &right)),
        [
            (0, 0, 53_900_000),
            (1, 0, 3_900_000),
            (2, 1, -3_900_000),
            (3, 3, 23_000_000),
            (4, 3, -27_000_000)
        ]
    );
    // Ties go to the earlier right frame; equal right timestamps give the first of them.
    let left = frames(&[10, 20, 30, 45]);
    let right = frames(&[5, 15, 15, 25, 40, 50]);
    assert_eq!(
        pairs(&pair_frames(&left, &right)),
        [(0, 0, -5), (1, 1, -5), (2, 3, -5), (3, 4, -5)]
    );
    // Exact matches, a lone right frame, no right frames, extreme timestamps.
    assert_eq!(
        pairs(&pair_frames(&frames(&[7, 8]), &frames(&[8]))),
        [(0, 0, 1), (1, 0, 0)]
    );
    assert!(pair_frames(&frames(&[1, 2]), &[]).is_empty());
    assert!(pair_frames(&[], &frames(&[1])).is_empty());
    assert_eq!(
        pairs(&pair_frames(&frames(&[i64::MIN]), &frames(&[i64::MAX]))),
        [(0, 0, i64::MAX)]
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn pair_frames_agrees_with_brute_force(
        mut l in prop::collection::vec(-1_000i64..1_000, 0..20),
        mut r in prop::collection::vec(-1_000i64..1_000, 0..20),
    ) {
        l.sort();
        r.sort();
        let (left, right) = (frames(&l), frames(&r));
        let got = pair_frames(&left, &right);
        if r.is_empty() {
            prop_assert!(got.is_empty());
        } else {
            prop_assert_eq!(got.len(), l.len());
            for (i, p) in got.iter().enumerate() {
                // The first right frame among those at the smallest distance.
                let best = (0..r.len()).min_by_key(|&j| ((r[j] - l[i]).abs(), j)).unwrap();
                prop_assert_eq!((p.left, p.right, p.offset_ns), (i, best, r[best] - l[i]));
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(8))]

    #[test]
    fn any_finite_imu_values_round_trip_bit_for_bit(
        values in prop::collection::vec(
            any::<f64>().prop_filter("finite", |v| v.is_finite()), 6 * 16),
    ) {
        let dir = tmp("prop-imu");
        let (c0, c1) = cameras();
        let mut w = RecordingWriter::create(&dir, &c0, &c1, 20.0, Some(&imu_info())).unwrap();
        let samples: Vec<ImuSample> = values
            .chunks(6)
            .enumerate()
            .map(|(i, c)| ImuSample {
                t_ns: i as i64,
                gyro: [c[0], c[1], c[2]],
                accel: [c[3], c[4], c[5]],
            })
            .collect();
        samples.iter().for_each(|s| w.write_imu(s));
        w.finish().unwrap();
        let (_, back) = read_recording(&dir).unwrap().imu.unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
        prop_assert_eq!(back.len(), samples.len());
        for (a, b) in back.iter().zip(&samples) {
            prop_assert_eq!(bits(a.gyro), bits(b.gyro));
            prop_assert_eq!(bits(a.accel), bits(b.accel));
        }
    }
}
