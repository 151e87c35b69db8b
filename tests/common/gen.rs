//! Deterministic generators of test inputs, shared by the property tests.

use aerograsp::fallback::GrayImage;

/// SplitMix64: a tiny seeded generator so that a proptest seed reproduces the whole input.
pub use aerograsp::fallback::rng::SplitMix64 as Rng;

/// An image of one of several kinds: 0 noise, 1 rectangles (corners, plateaus, exact ties),
/// 2 smooth ramp with sparse noise, 3 saturated checkerboard (extreme gradients).
pub fn image(w: u32, h: u32, seed: u64, kind: u8) -> GrayImage {
    let mut rng = Rng(seed);
    let mut img = GrayImage::zeros(w, h);
    let d = img.data_mut();
    match kind % 4 {
        0 => d.iter_mut().for_each(|p| *p = rng.next() as u8),
        1 => {
            let bg = rng.next() as u8;
            d.iter_mut().for_each(|p| *p = bg);
            for _ in 0..rng.range(1, 8) {
                let (x0, y0) = (rng.range(0, w as i64), rng.range(0, h as i64));
                let (x1, y1) = (rng.range(x0, w as i64 + 1), rng.range(y0, h as i64 + 1));
                let v = rng.next() as u8;
                for y in y0..y1 {
                    for x in x0..x1 {
                        d[(y * w as i64 + x) as usize] = v;
                    }
                }
            }
        }
        2 => {
            for y in 0..h {
                for x in 0..w {
                    let mut v = (x * 3 + y * 2) as i64;
                    if rng.next().is_multiple_of(16) {
                        v += rng.range(-60, 60);
                    }
                    d[(y * w + x) as usize] = v.clamp(0, 255) as u8;
                }
            }
        }
        _ => {
            let s = rng.range(1, 6) as u32;
            for y in 0..h {
                for x in 0..w {
                    d[(y * w + x) as usize] = if ((x / s) + (y / s)).is_multiple_of(2) {
                        255
                    } else {
                        0
                    };
                }
            }
        }
    }
    img
}

/// A random binary mask with roughly `percent` % of pixels set.
pub fn mask(w: u32, h: u32, seed: u64, percent: u64) -> GrayImage {
    let mut rng = Rng(seed ^ 0x5555);
    let mut m = GrayImage::zeros(w, h);
    m.data_mut()
        .iter_mut()
        .for_each(|p| *p = if rng.next() % 100 < percent { 255 } else { 0 });
    m
}

/// A rectified-looking pair: the right image is the left shifted by a per-row disparity plus noise.
pub fn pair(w: u32, h: u32, seed: u64, max_shift: i64, noise: i64) -> (GrayImage, GrayImage) {
    let left = image(w, h, seed, (seed % 3) as u8);
    let mut rng = Rng(seed.rotate_left(17));
    let mut right = GrayImage::zeros(w, h);
    for y in 0..h {
        let shift = rng.range(0, max_shift.max(1));
        for x in 0..w {
            let sx = (x as i64 + shift).min(w as i64 - 1);
            let v = left.get(sx as u32, y) as i64
                + if noise > 0 {
                    rng.range(-noise, noise + 1)
                } else {
                    0
                };
            right.data_mut()[(y * w + x) as usize] = v.clamp(0, 255) as u8;
        }
    }
    (left, right)
}
