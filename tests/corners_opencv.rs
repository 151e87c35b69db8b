//! Our Shi–Tomasi corners against OpenCV's `goodFeaturesToTrack` on real 640x480 images.
//! The OpenCV lists were made by `tests/data/corners/make_opencv_corners.py` (see its README).

mod common;

use aerograsp::fallback::GrayImage;
use aerograsp::stages::corners::{self, CornerParams};
use aerograsp::{Backend, Engine};

const IMAGES: [&str; 6] = [
    "motorcycle_left",
    "motorcycle_right",
    "gravel",
    "brick",
    "grass",
    "rocket",
];

fn sets() -> Vec<(&'static str, CornerParams)> {
    vec![
        ("default", CornerParams::default()),
        (
            "b3",
            CornerParams {
                max_corners: 500,
                quality: 0.05,
                min_distance: 10.0,
                block_size: 3,
                roi: None,
            },
        ),
        (
            "b7",
            CornerParams {
                max_corners: 1000,
                quality: 0.02,
                min_distance: 3.0,
                block_size: 7,
                roi: None,
            },
        ),
    ]
}

/// Fraction of `a` at exactly a pixel of `b`.
fn exact(a: &[(i64, i64)], b: &[(i64, i64)]) -> f64 {
    let set: std::collections::HashSet<_> = b.iter().collect();
    a.iter().filter(|p| set.contains(p)).count() as f64 / a.len().max(1) as f64
}

/// Fraction of `a` that has a point of `b` within 1 px (Chebyshev and Euclidean agree at 1 px
/// for integer points only up to diagonals, so Euclidean distance <= 1 is used).
fn covered(a: &[(i64, i64)], b: &[(i64, i64)]) -> f64 {
    let hit = a
        .iter()
        .filter(|p| {
            b.iter()
                .any(|q| (p.0 - q.0).pow(2) + (p.1 - q.1).pow(2) <= 1)
        })
        .count();
    hit as f64 / a.len().max(1) as f64
}

fn ours(img: &GrayImage, mask: Option<&GrayImage>, p: &CornerParams) -> Vec<(i64, i64)> {
    let mut engine = Engine::new(Backend::Cpu).unwrap();
    corners::detect(&mut engine, img, mask, p)
        .unwrap()
        .iter()
        .map(|c| (i64::from(c.x), i64::from(c.y)))
        .collect()
}

#[test]
fn the_same_corners_as_opencv_in_every_case() {
    let mut worst = 1.0f64;
    for name in IMAGES {
        let img = common::gray(&format!("corners/{name}.png"));
        assert_eq!((img.width(), img.height()), (640, 480));
        for (set, p) in sets() {
            let cv = common::read_xy(&format!("corners/{name}__{set}.csv"));
            let us = ours(&img, None, &p);
            let (a, b) = (covered(&cv, &us), covered(&us, &cv));
            let same = exact(&cv, &us);
            println!("{name:>17} {set:>7}: opencv {:>5} ours {:>5}  opencv found {:.4}  ours found {:.4}  same pixel {same:.4}", cv.len(), us.len(), a, b);
            worst = worst.min(a).min(b);
            // README: 100 % found within 1 px both ways, equal counts.
            assert_eq!((a, b), (1.0, 1.0), "{name} {set}");
            assert_eq!(cv.len(), us.len(), "{name} {set}: counts");
        }
    }
    println!("worst overlap {worst:.4}");
}

#[test]
fn overlap_with_opencv_under_a_mask() {
    let img = common::gray("corners/motorcycle_left.png");
    let mut m = GrayImage::zeros(640, 480);
    for y in 50..400 {
        for x in 100..500 {
            m.data_mut()[y * 640 + x] = 255;
        }
    }
    let cv = common::read_xy("corners/motorcycle_left__default_mask.csv");
    let us = ours(&img, Some(&m), &CornerParams::default());
    let (a, b) = (covered(&cv, &us), covered(&us, &cv));
    println!(
        "masked: opencv {} ours {} -> {a:.4} {b:.4}",
        cv.len(),
        us.len()
    );
    assert_eq!((a, b), (1.0, 1.0));
    assert_eq!(cv.len(), us.len(), "counts");
    assert!(us
        .iter()
        .all(|&(x, y)| (100..500).contains(&x) && (50..400).contains(&y)));
}

#[test]
fn gray_conversion_matches_opencv_bit_for_bit() {
    let ours = common::gray("motorcycle/im0.png");
    let cv = common::gray("corners/motorcycle_left_gray_oracle.png");
    assert_eq!((ours.width(), ours.height()), (cv.width(), cv.height()));
    let diff = ours
        .data()
        .iter()
        .zip(cv.data())
        .filter(|(a, b)| a != b)
        .count();
    assert_eq!(diff, 0, "{diff} pixels differ");
}

/// Equal scores are ordered by pixel index, the higher first (OpenCV's comparator on
/// addresses): two identical bright squares give eight corners of one score, ordered from the
/// last pixel to the first.
#[test]
fn equal_scores_put_the_higher_pixel_index_first() {
    let mut img = GrayImage::zeros(64, 48);
    for (x0, y0) in [(10usize, 8usize), (40, 30)] {
        for y in y0..y0 + 6 {
            for x in x0..x0 + 6 {
                img.data_mut()[y * 64 + x] = 200;
            }
        }
    }
    let p = CornerParams {
        max_corners: 0,
        min_distance: 0.0,
        ..Default::default()
    };
    let mut engine = Engine::new(Backend::Cpu).unwrap();
    let list = corners::detect(&mut engine, &img, None, &p).unwrap();
    assert_eq!(list.len(), 8, "{list:?}");
    for pair in list.windows(2) {
        let idx = |c: &aerograsp::fallback::shi_tomasi::Corner| c.y * 64 + c.x;
        assert!(
            pair[0].score > pair[1].score
                || (pair[0].score == pair[1].score && idx(&pair[0]) > idx(&pair[1])),
            "{pair:?}"
        );
    }
    // All eight corners (4 per square) have one score: the order is the index order, reversed,
    // so the second square's corners come first.
    assert!(list.iter().all(|c| c.score == list[0].score));
    assert!(
        list[..4].iter().all(|c| c.y >= 30) && list[4..].iter().all(|c| c.y < 30),
        "{list:?}"
    );
}
