//! The kernels against OpenCV 5.1 on real images (oracles made by
//! tests/data/opencv/make_opencv_oracles.py, see tests/data/opencv/README.md): the corner score
//! against `cornerMinEigenVal`, every SSD cost against `matchTemplate(TM_SQDIFF)`, and every
//! remapped pixel against `remap(INTER_LINEAR, BORDER_CONSTANT)`. Each kernel runs through the
//! `Engine` on the CPU, and on the GPU when there is one.

mod common;

use aerograsp::fallback::epipolar_ssd::{self as es, SsdParams};
use aerograsp::fallback::rectify::RemapParams;
use aerograsp::fallback::shi_tomasi as st;
use aerograsp::stages::corners::CornerParams;
use aerograsp::{Backend, Engine};

fn rows(rel: &str) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(common::data(rel)).unwrap();
    text.lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

fn engines() -> Vec<Engine> {
    let cpu = Engine::new(Backend::Cpu).unwrap();
    #[cfg(feature = "gpu")]
    if common::gpu().is_some() {
        return vec![cpu, Engine::new(Backend::Gpu).unwrap()];
    }
    vec![cpu]
}

/// Our score, converted to OpenCV's eigenvalue units, equals `cornerMinEigenVal` within the
/// error of OpenCV's own `f32` arithmetic: the minimum eigenvalue `(A + C)/2 - sqrt(...)` cancels
/// against the larger one, so OpenCV's value carries an error of a few `f32` ulps of the larger
/// eigenvalue; ours carries at most one unit of the integer score (the exact integer square root
/// rounds the score up by less than one).
#[test]
fn corner_score_is_opencvs_minimum_eigenvalue() {
    let oracle = rows("opencv/min_eigen.csv");
    let mut checked = 0;
    let mut worst = 0f64;
    for name in ["gravel.png", "motorcycle_left.png"] {
        let img = common::gray(&format!("corners/{name}"));
        let (w, h) = (img.width() as i32, img.height() as i32);
        for bs in [3u32, 5, 7] {
            let params = CornerParams {
                block_size: bs,
                ..Default::default()
            };
            let kp = params
                .kernel_params(img.width(), img.height(), false)
                .unwrap();
            let st::ScoreMap { cov, scores, .. } = st::score_map(&kp, img.data(), &[]).unwrap();
            let s = 1.0 / (4.0 * f64::from(bs) * 255.0);
            let unit = params.eigenvalue(1);
            let cases: Vec<(u32, u32, f64)> = oracle
                .iter()
                .filter(|r| r[0] == name && r[1] == bs.to_string())
                .map(|r| {
                    (
                        r[2].parse().unwrap(),
                        r[3].parse().unwrap(),
                        r[4].parse().unwrap(),
                    )
                })
                .collect();
            assert!(cases.len() > 1500, "{name} {bs}");
            for &(x, y, cv) in &cases {
                // The larger eigenvalue, from the window sums (reflect-101 borders).
                let (mut a, mut b, mut c) = (0f64, 0f64, 0f64);
                let anchor = bs as i32 / 2;
                for dy in 0..bs as i32 {
                    for dx in 0..bs as i32 {
                        let yy = aerograsp::fallback::image::reflect101(y as i32 - anchor + dy, h);
                        let xx = aerograsp::fallback::image::reflect101(x as i32 - anchor + dx, w);
                        let g = cov[(yy * w + xx) as usize];
                        (a, b, c) = (
                            a + f64::from(g[0]),
                            b + f64::from(g[1]),
                            c + f64::from(g[2]),
                        );
                    }
                }
                let (a, b, c) = (a * s * s, b * s * s, c * s * s);
                let big = (a + c) / 2.0 + (((a - c) / 2.0).powi(2) + b * b).sqrt();
                let ours = params.eigenvalue(scores[(y * img.width() + x) as usize]);
                let bound = 8.0 * f64::from(f32::EPSILON) * big + unit;
                assert!(
                    (ours - cv).abs() <= bound,
                    "{name} block {bs} ({x}, {y}): ours {ours:e}, OpenCV {cv:e}, bound {bound:e}"
                );
                worst = worst.max((ours - cv).abs() / bound);
                checked += 1;
            }
        }
    }
    println!("{checked} pixels, worst difference {worst:.3} of the bound");
    assert!(checked > 10_000);
}

/// Every cost of the matcher's cost row equals OpenCV's `TM_SQDIFF`: 60 points x 71 disparities
/// of an 11x11 template on the Middlebury pair, exactly (integer sums below 2^24 are exact in
/// OpenCV's f32). The best disparity of each point is the lowest of those costs, ties to the
/// lower disparity.
#[test]
fn ssd_costs_are_opencvs_tm_sqdiff() {
    let left = common::gray("corners/motorcycle_left.png");
    let right = common::gray("corners/motorcycle_right.png");
    let oracle = rows("opencv/ssd_tm_sqdiff.csv");
    let mut points: Vec<(u32, u32)> = oracle
        .iter()
        .map(|r| (r[0].parse().unwrap(), r[1].parse().unwrap()))
        .collect();
    points.dedup();
    assert_eq!(points.len(), 60);
    let p = SsdParams {
        width: left.width(),
        height: left.height(),
        half: 5,
        num_points: 1,
        min_disparity: 0,
        max_disparity: 70,
        max_ssd: u32::MAX - 1,
        uniqueness: 0,
        lr_check: 0,
        lr_tolerance: 0,
        _pad: [0; 2],
    };
    let mut row = vec![0u32; 71];
    for (i, &(x, y)) in points.iter().enumerate() {
        let cv: Vec<u32> = oracle[i * 71..(i + 1) * 71]
            .iter()
            .map(|r| r[3].parse().unwrap())
            .collect();
        es::costs_forward(
            &p,
            left.data(),
            right.data(),
            es::SsdPoint { x, y },
            &mut row,
        );
        assert_eq!(row, cv, "point ({x}, {y})");
        let best = (0..71).min_by_key(|&d| (cv[d], d)).unwrap() as i32;
        for e in &mut engines() {
            let m = e
                .epipolar_ssd(&p, &left, &right, &[es::SsdPoint { x, y }])
                .unwrap()[0];
            assert_eq!(
                (m.disparity, m.cost),
                (best, cv[best as usize]),
                "({x}, {y})"
            );
        }
    }
}

/// Every remapped pixel is the bilinear interpolation of its four neighbours rounded to the
/// nearest integer (halves up), computed here in `f64` from the definition, and agrees with
/// OpenCV's `remap` (`INTER_LINEAR`, zero constant border) to within 1 grey level. OpenCV's
/// fixed-point path comes out one lower in a few pixels (27 of 5917 with OpenCV 5.1): less than
/// 1 % may differ, by exactly 1.
#[test]
fn remap_is_the_rounded_bilinear_value_and_opencvs_within_one() {
    let src = common::gray("corners/gravel.png");
    let oracle = rows("opencv/remap_gravel.csv");
    let (dw, dh) = (97u32, 61u32);
    assert_eq!(oracle.len(), (dw * dh) as usize);
    let map: Vec<i32> = oracle
        .iter()
        .flat_map(|r| [r[2].parse().unwrap(), r[3].parse().unwrap()])
        .collect();
    let cv: Vec<u8> = oracle.iter().map(|r| r[4].parse().unwrap()).collect();
    let pixel = |x: i64, y: i64| {
        if x < 0 || y < 0 || x >= i64::from(src.width()) || y >= i64::from(src.height()) {
            0.0
        } else {
            f64::from(src.get(x as u32, y as u32))
        }
    };
    let exact: Vec<u8> = map
        .chunks(2)
        .map(|m| {
            let (x, y) = (f64::from(m[0]) / 32.0, f64::from(m[1]) / 32.0);
            let (x0, y0) = (x.floor(), y.floor());
            let (fx, fy) = (x - x0, y - y0);
            let (x0, y0) = (x0 as i64, y0 as i64);
            let v = (1.0 - fx) * (1.0 - fy) * pixel(x0, y0)
                + fx * (1.0 - fy) * pixel(x0 + 1, y0)
                + (1.0 - fx) * fy * pixel(x0, y0 + 1)
                + fx * fy * pixel(x0 + 1, y0 + 1);
            (v + 0.5).floor() as u8
        })
        .collect();
    let p = RemapParams {
        src_width: src.width(),
        src_height: src.height(),
        dst_width: dw,
        dst_height: dh,
    };
    for e in &engines() {
        let got = e.remap(&p, &map).unwrap().apply(&src).unwrap();
        assert_eq!(got.data(), &exact[..], "{}", e.description());
    }
    let off: Vec<i32> = exact
        .iter()
        .zip(&cv)
        .map(|(&a, &b)| i32::from(a) - i32::from(b))
        .filter(|&d| d != 0)
        .collect();
    assert!(off.iter().all(|&d| d == 1), "{off:?}");
    assert!(off.len() * 100 < cv.len(), "{} of {}", off.len(), cv.len());
}
