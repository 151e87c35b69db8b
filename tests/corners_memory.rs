//! Corner detection's memory budget (README "Limits"): at most 12 bytes per pixel beyond the
//! image itself on the CPU backend, measured with a counting global allocator. The detector
//! sweeps the image row by row, so its buffers do not grow with the image; what does is the
//! candidate list (8 bytes per candidate, at most one per pixel) and the spacing grid (at most
//! 1 byte per pixel).

#[path = "common/counting_alloc.rs"]
mod counting_alloc;

#[global_allocator]
static ALLOC: counting_alloc::Counting = counting_alloc::Counting;

use std::path::Path;

use aerograsp::fallback::GrayImage;
use aerograsp::formats::image::load_gray;
use aerograsp::stages::corners::{self, CornerParams};
use aerograsp::{Backend, Engine};

/// The tests of this binary measure one at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// The budget of the README, per pixel beyond the image.
const BUDGET: f64 = 12.0;

/// Peak heap bytes beyond what was live before, per pixel, of one detection; and its corners.
fn bytes_per_pixel(img: &GrayImage, params: &CornerParams) -> (f64, usize) {
    let mut engine = Engine::new(Backend::Cpu).unwrap();
    let (extra, corners) =
        counting_alloc::peak_during(|| corners::detect(&mut engine, img, None, params).unwrap());
    let n = img.data().len() as f64;
    (extra as f64 / n, corners.len())
}

/// `tile` mirrored and repeated over `width` x `height`.
fn tiled(tile: &GrayImage, width: u32, height: u32) -> GrayImage {
    let (tw, th) = (tile.width(), tile.height());
    let fold = |v: u32, n: u32| {
        let m = v % (2 * n);
        if m < n {
            m
        } else {
            2 * n - 1 - m
        }
    };
    let mut data = Vec::with_capacity(width as usize * height as usize);
    for y in 0..height {
        let ty = fold(y, th);
        data.extend((0..width).map(|x| tile.get(fold(x, tw), ty)));
    }
    GrayImage::new(width, height, data).unwrap()
}

#[test]
fn corners_stay_within_12_bytes_per_pixel_beyond_the_image() {
    let _one_at_a_time = SERIAL.lock();
    let gravel = load_gray(Path::new("tests/data/corners/gravel.png")).unwrap();

    // The largest image the kernels accept (2^25 pixels; 12000 x 12000 is refused by that
    // limit), of a real texture so that there are corners to find.
    let big = tiled(&gravel, 5792, 5792);
    let (per_px, found) = bytes_per_pixel(&big, &CornerParams::default());
    eprintln!("5792x5792 gravel: {per_px:.3} bytes per pixel beyond the image, {found} corners");
    assert_eq!(found, CornerParams::default().max_corners);
    assert!(per_px <= BUDGET, "{per_px} bytes per pixel");

    // Every corner kept, at 3000 x 2000: the candidate list and the grid at their largest for
    // a real image.
    let all = CornerParams {
        max_corners: 0,
        min_distance: 1.0,
        ..CornerParams::default()
    };
    let mid = tiled(&gravel, 3000, 2000);
    let (per_px, found) = bytes_per_pixel(&mid, &all);
    eprintln!("3000x2000 gravel, every corner: {per_px:.3} bytes per pixel, {found} corners");
    assert!(found > 10_000, "{found}");
    // The returned list (12 bytes per corner) is the caller's, not the detector's.
    let own = per_px - 12.0 * found as f64 / mid.data().len() as f64;
    assert!(own <= BUDGET, "{own} bytes per pixel");

    // The worst case: a texture of period 3 under windows of 3 gives the same score at every
    // interior pixel, so every one of them is a (plateau) maximum and a candidate.
    let three = CornerParams {
        block_size: 3,
        ..CornerParams::default()
    };
    let (w, h) = (2000u32, 1500u32);
    let table = [0u8, 255, 40, 180, 10, 90, 255, 0, 130];
    let data = (0..w * h)
        .map(|i| table[((i % w) % 3 + 3 * ((i / w) % 3)) as usize])
        .collect();
    let plateau = GrayImage::new(w, h, data).unwrap();
    let mut engine = Engine::new(Backend::Cpu).unwrap();
    let p = three.kernel_params(w, h, false).unwrap();
    let (_, candidates) = engine.shi_tomasi(&p, plateau.data(), None).unwrap();
    let n = candidates.len();
    assert!(
        n as f64 > 0.9 * f64::from(w * h),
        "{n} candidates of {} pixels",
        w * h
    );
    let (per_px, found) = bytes_per_pixel(&plateau, &three);
    eprintln!("{w}x{h} plateau: {per_px:.3} bytes per pixel, {n} candidates, {found} corners");
    assert!(per_px <= BUDGET, "{per_px} bytes per pixel");
    // Most of it is the candidates: the bound is not loose by much.
    assert!(per_px > 7.0, "{per_px} bytes per pixel");
}

/// The robustness issue's 12000 x 12000 grey PNG (5.3 GB before bands): over the pixel limit,
/// refused from its header without decoding 144 MB of pixels.
#[test]
fn a_too_large_png_is_refused_before_decoding() {
    let mut png = Vec::new();
    image::GrayImage::from_pixel(12_000, 12_000, image::Luma([128u8]))
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    let _one_at_a_time = SERIAL.lock();
    let (extra, err) = counting_alloc::peak_during(|| {
        aerograsp::formats::image::decode_gray(&png, Path::new("big.png")).unwrap_err()
    });
    assert_eq!(
        err.to_string(),
        "big.png: pixels = 144000000 is outside 1..=33554432 (2^25)"
    );
    assert!(extra < 1 << 20, "{extra} bytes to refuse it");
}
