//! The overlay images of `aerograsp run`: the left image with each candidate's convex hull,
//! centroid, dominant axis and id.

use aerograsp::fallback::GrayImage;
use aerograsp::geometry::PinholeCamera;
use aerograsp::pipeline::FrameReport;
use image::{Rgb, RgbImage};
use nalgebra::{Matrix4, Point3, UnitQuaternion, Vector3};

/// Distinct colours, one per id (cycled).
const COLOURS: [[u8; 3]; 6] = [
    [255, 64, 64],
    [64, 255, 64],
    [64, 160, 255],
    [255, 220, 0],
    [255, 64, 255],
    [0, 255, 255],
];

/// 3×5 digit glyphs, one row per `u8` (3 low bits, left to right from bit 2).
const DIGITS: [[u8; 5]; 10] = [
    [7, 5, 5, 5, 7],
    [2, 6, 2, 2, 7],
    [7, 1, 7, 4, 7],
    [7, 1, 7, 1, 7],
    [5, 5, 7, 1, 1],
    [7, 4, 7, 1, 7],
    [7, 4, 7, 5, 7],
    [7, 1, 1, 1, 1],
    [7, 5, 7, 5, 7],
    [7, 5, 7, 1, 7],
];

fn put(img: &mut RgbImage, x: i64, y: i64, c: Rgb<u8>) {
    if x >= 0 && y >= 0 && x < i64::from(img.width()) && y < i64::from(img.height()) {
        img.put_pixel(x as u32, y as u32, c);
    }
}

/// A line from `a` to `b` (pixels), clipped to the image; long or non-finite ones are skipped.
fn line(img: &mut RgbImage, a: [f64; 2], b: [f64; 2], c: Rgb<u8>) {
    let n = (b[0] - a[0]).abs().max((b[1] - a[1]).abs()).ceil();
    if !n.is_finite() || n > 4096.0 {
        return;
    }
    let n = n.max(1.0) as i64;
    for i in 0..=n {
        let t = i as f64 / n as f64;
        let x = a[0] + (b[0] - a[0]) * t;
        let y = a[1] + (b[1] - a[1]) * t;
        put(img, x.round() as i64, y.round() as i64, c);
    }
}

fn text(img: &mut RgbImage, at: [f64; 2], s: &str, c: Rgb<u8>) {
    let scale = 2;
    let (mut x0, y0) = (at[0].round() as i64, at[1].round() as i64);
    for ch in s.chars() {
        if let Some(d) = ch.to_digit(10) {
            for (row, bits) in DIGITS[d as usize].iter().enumerate() {
                for col in 0..3 {
                    if bits >> (2 - col) & 1 == 1 {
                        for dy in 0..scale {
                            for dx in 0..scale {
                                put(img, x0 + col * scale + dx, y0 + row as i64 * scale + dy, c);
                            }
                        }
                    }
                }
            }
        }
        x0 += 4 * scale;
    }
}

/// The left image of `report`'s frame with its candidates drawn; `left` is the raw left camera.
pub fn draw(image: &GrayImage, report: &FrameReport, left: &PinholeCamera) -> RgbImage {
    let (width, data) = (image.width(), image.data());
    let mut img = RgbImage::from_fn(width, image.height(), |x, y| {
        let v = data[(y * width + x) as usize];
        Rgb([v, v, v])
    });
    let [w, x, y, z] = report.pose.orientation;
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
    let mut world_from_body = q.to_homogeneous();
    world_from_body
        .fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&Vector3::from(report.pose.position));
    let cam_from_world = (world_from_body * left.t_bs)
        .try_inverse()
        .unwrap_or_else(Matrix4::identity);
    let project = |p: [f64; 3]| {
        let c = cam_from_world.transform_point(&Point3::from(p));
        left.project(&c.coords)
    };
    for cand in &report.candidates {
        let c = Rgb(COLOURS[cand.id as usize % COLOURS.len()]);
        for (i, a) in cand.hull.iter().enumerate() {
            line(&mut img, *a, cand.hull[(i + 1) % cand.hull.len()], c);
        }
        let Some(centre) = project(cand.centroid) else {
            continue;
        };
        for d in [[-4.0, 0.0], [4.0, 0.0], [0.0, -4.0], [0.0, 4.0]] {
            line(&mut img, centre, [centre[0] + d[0], centre[1] + d[1]], c);
        }
        let half = 2.0 * cand.eigenvalues[0].max(0.0).sqrt();
        let end = |s: f64| project([0, 1, 2].map(|k| cand.centroid[k] + s * half * cand.axis[k]));
        if let (Some(a), Some(b)) = (end(-1.0), end(1.0)) {
            line(&mut img, a, b, c);
        }
        text(
            &mut img,
            [centre[0] + 6.0, centre[1] - 12.0],
            &cand.id.to_string(),
            c,
        );
    }
    img
}
