//! SIFT descriptors against OpenCV 5.1's `SIFT.compute` at the same keypoints (oracle made by
//! tests/data/opencv/make_sift_oracle.py, see tests/data/opencv/README.md), and the
//! invariances a Bag of Words relies on: the same texture rotated by 30° and scaled by 1.2
//! gives a close descriptor, another texture does not; and a Bag of Words of them on real
//! textures.

mod common;

use aerograsp::fallback::image::GrayImage;
use aerograsp::stages::sift::{self, Keypoint, SiftImage, DESCRIPTOR_LEN};

fn distance(a: &[f32], b: &[f32]) -> f32 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f32>()
        .sqrt()
}

/// Every one of the 300 descriptors (sizes 4–16 px, whole and sub-pixel positions, any
/// orientation) is within 1 % of the descriptor's norm (512) of OpenCV's, 0.75 % on average
/// (measured: 0.69 % at worst, 0.63 % on average). What is left: OpenCV's fast `atan2` and
/// `exp` and its SIMD sums.
#[test]
fn descriptors_are_opencvs() {
    let text = std::fs::read_to_string(common::data("opencv/sift_compute.csv")).unwrap();
    let mut images = std::collections::HashMap::new();
    let (mut worst, mut sum, mut n) = (0f32, 0f32, 0usize);
    for line in text.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), 5 + DESCRIPTOR_LEN);
        let img = images
            .entry(f[0].to_string())
            .or_insert_with(|| SiftImage::new(&common::gray(&format!("corners/{}", f[0]))));
        let v: Vec<f32> = f[1..].iter().map(|s| s.parse().unwrap()).collect();
        let kp = Keypoint {
            x: v[0],
            y: v[1],
            size: v[2],
            angle: v[3],
        };
        let ours = sift::describe(img, &kp).unwrap();
        let d = distance(&ours, &v[4..]);
        assert!(d < 0.01 * 512.0, "{kp:?}: distance {d}");
        worst = worst.max(d);
        sum += d;
        n += 1;
    }
    assert_eq!(n, 300);
    let mean = sum / n as f32;
    assert!(mean < 0.0075 * 512.0, "mean distance {mean}, worst {worst}");
    eprintln!("{n} descriptors: mean distance {mean}, worst {worst} (norm 512)");
}

/// `img` turned by `deg` (counter-clockwise as seen) and scaled by `s` about its centre,
/// bilinear, the outside grey.
fn warp(img: &GrayImage, deg: f32, s: f32) -> GrayImage {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let (cx, cy) = (w as f32 / 2.0, h as f32 / 2.0);
    let (sin, cos) = deg.to_radians().sin_cos();
    let mut out = vec![128u8; w * h];
    for y in 0..h {
        for x in 0..w {
            // Inverse map: output pixel -> source pixel (y down, so a visual counter-clockwise
            // turn is clockwise in these coordinates).
            let (dx, dy) = ((x as f32 - cx) / s, (y as f32 - cy) / s);
            let sx = cos * dx - sin * dy + cx;
            let sy = sin * dx + cos * dy + cy;
            if sx < 0.0 || sy < 0.0 || sx >= (w - 1) as f32 || sy >= (h - 1) as f32 {
                continue;
            }
            let (x0, y0) = (sx.floor() as usize, sy.floor() as usize);
            let (fx, fy) = (sx - x0 as f32, sy - y0 as f32);
            let p = |xx: usize, yy: usize| f32::from(img.data()[yy * w + xx]);
            let v = p(x0, y0) * (1.0 - fx) * (1.0 - fy)
                + p(x0 + 1, y0) * fx * (1.0 - fy)
                + p(x0, y0 + 1) * (1.0 - fx) * fy
                + p(x0 + 1, y0 + 1) * fx * fy;
            out[y * w + x] = v.round() as u8;
        }
    }
    GrayImage::new(w as u32, h as u32, out).unwrap()
}

/// The centre of a 128x128 crop of a texture, described with its own orientation.
fn centre_descriptor(img: &GrayImage, size: f32) -> ([f32; DESCRIPTOR_LEN], f32) {
    let s = SiftImage::new(img);
    let (x, y) = (img.width() as f32 / 2.0, img.height() as f32 / 2.0);
    let angle = sift::orientation(&s, x, y, size).unwrap().unwrap();
    let kp = Keypoint { x, y, size, angle };
    (sift::describe(&s, &kp).unwrap(), angle)
}

fn crop(img: &GrayImage, x0: usize, y0: usize, side: usize) -> GrayImage {
    let w = img.width() as usize;
    let data: Vec<u8> = (0..side)
        .flat_map(|y| img.data()[(y0 + y) * w + x0..(y0 + y) * w + x0 + side].to_vec())
        .collect();
    GrayImage::new(side as u32, side as u32, data).unwrap()
}

/// Rotated by 30° and scaled by 1.2 (the keypoint's size scaled with it, as a detector that
/// knows the scale would give), the descriptor stays within a third of its norm of the
/// original's, and the orientation turns by the 30° (within 5°); the same point of two other
/// textures is more than twice as far. Measured on brick, gravel and grass crops: turned by
/// 29.8° / 31.9° / 34.5°, distances 13 / 38 / 73 (of 512).
#[test]
fn rotation_and_scale_keep_the_descriptor_other_textures_do_not() {
    let names = ["brick.png", "gravel.png", "grass.png"];
    let crops: Vec<GrayImage> = names
        .iter()
        .map(|n| crop(&common::gray(&format!("corners/{n}")), 200, 150, 128))
        .collect();
    let size = 8.0;
    for (i, c) in crops.iter().enumerate() {
        let (d0, a0) = centre_descriptor(c, size);
        let turned = warp(c, 30.0, 1.2);
        let (d1, a1) = centre_descriptor(&turned, size * 1.2);
        let turn = (a1 - a0).rem_euclid(360.0);
        assert!((turn - 30.0).abs() < 5.0, "{}: turned by {turn}°", names[i]);
        let same = distance(&d0, &d1);
        assert!(same < 512.0 / 3.0, "{}: distance {same}", names[i]);
        for (j, other) in crops.iter().enumerate() {
            if i == j {
                continue;
            }
            let (d2, _) = centre_descriptor(other, size);
            let diff = distance(&d0, &d2);
            assert!(
                diff > 2.0 * same,
                "{} against {}: {diff}, against itself turned {same}",
                names[i],
                names[j]
            );
        }
        eprintln!("{}: turned {turn}°, distance {same}", names[i]);
    }
}

/// Descriptors of the Shi–Tomasi corners (our detector) of a crop, each at its own orientation.
fn crop_descriptors(img: &GrayImage, size: f32) -> Vec<[f32; DESCRIPTOR_LEN]> {
    use aerograsp::stages::corners::{self, CornerParams};
    let mut engine = aerograsp::Engine::new(aerograsp::Backend::Cpu).unwrap();
    let params = CornerParams {
        max_corners: 200,
        min_distance: 4.0,
        ..Default::default()
    };
    let s = SiftImage::new(img);
    corners::detect(&mut engine, img, None, &params)
        .unwrap()
        .iter()
        .filter_map(|c| {
            let (x, y) = (c.x as f32, c.y as f32);
            let angle = sift::orientation(&s, x, y, size).unwrap()?;
            Some(sift::describe(&s, &Keypoint { x, y, size, angle }).unwrap())
        })
        .collect()
}

/// A Bag of Words on real textures: a 96-word vocabulary learned from the descriptors (8 px) of
/// the left halves of five images (brick, grass, gravel, rocket, the motorcycle); the word
/// histogram of the right half of each texture (brick, grass, gravel) is nearest to its own
/// left half's. Measured (L2 histograms): brick 0.72 against 1.38 or more, grass 0.34 against
/// 0.53 (gravel), gravel 0.35 against 0.44 (grass): greyscale gravel and grass share words.
#[test]
fn word_histograms_tell_the_textures_apart() {
    use aerograsp::stages::bow::{KMeansParams, Norm, Vocabulary};
    let names = [
        "brick.png",
        "grass.png",
        "gravel.png",
        "rocket.png",
        "motorcycle_left.png",
    ];
    let halves: Vec<(GrayImage, GrayImage)> = names
        .iter()
        .map(|n| {
            let img = common::gray(&format!("corners/{n}"));
            let side = (img.height() as usize).min(img.width() as usize / 2);
            (
                crop(&img, 0, 0, side),
                crop(&img, img.width() as usize - side, 0, side),
            )
        })
        .collect();
    let size = 8.0;
    let left: Vec<Vec<[f32; DESCRIPTOR_LEN]>> = halves
        .iter()
        .map(|(l, _)| crop_descriptors(l, size))
        .collect();
    let all: Vec<[f32; DESCRIPTOR_LEN]> = left.iter().flatten().copied().collect();
    let voc = Vocabulary::train(
        &all,
        &KMeansParams {
            words: 96,
            iterations: 30,
            seed: 2016,
        },
    )
    .unwrap();
    let hist_left: Vec<Vec<f32>> = left.iter().map(|d| voc.histogram(d, Norm::L2)).collect();
    // The three stationary textures; the rocket's and the motorcycle's halves show different
    // things, and stay as distractors.
    for (i, (_, right)) in halves.iter().enumerate().take(3) {
        let h = voc.histogram(&crop_descriptors(right, size), Norm::L2);
        let d: Vec<f32> = hist_left.iter().map(|l| distance(l, &h)).collect();
        let nearest = (0..d.len()).min_by(|&a, &b| d[a].total_cmp(&d[b])).unwrap();
        eprintln!("{}: distances to the left halves {d:?}", names[i]);
        assert_eq!(nearest, i, "{}: {d:?}", names[i]);
    }
}
