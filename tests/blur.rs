//! The Marziliano blur check on a real image: the Middlebury left view is sharp, the same view
//! blurred (a box filter, as focus hunting gives; a horizontal smear, as motion gives) is found
//! blurry, and the smear widens the horizontal edges far more than the vertical ones.

mod common;

use aerograsp::fallback::GrayImage;
use aerograsp::pipeline::blur::{edge_width, BlurCheck};

/// Mean over a `(2 rx + 1) x (2 ry + 1)` box, clamped at the borders.
fn box_blur(img: &GrayImage, rx: i64, ry: i64) -> GrayImage {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let mut out = GrayImage::zeros(img.width(), img.height());
    for y in 0..h {
        for x in 0..w {
            let mut s = 0u32;
            for dy in -ry..=ry {
                for dx in -rx..=rx {
                    s += u32::from(img.get(
                        (x + dx).clamp(0, w - 1) as u32,
                        (y + dy).clamp(0, h - 1) as u32,
                    ));
                }
            }
            let n = ((2 * rx + 1) * (2 * ry + 1)) as u32;
            out.data_mut()[(y * w + x) as usize] = ((s + n / 2) / n) as u8;
        }
    }
    out
}

#[test]
fn a_real_view_is_sharp_and_its_blurred_copies_are_blurry() {
    let sharp = common::gray("motorcycle/im0.png");
    let focus = box_blur(&sharp, 3, 3);
    let motion = box_blur(&sharp, 5, 0);
    let (ws, wf, wm) = (edge_width(&sharp), edge_width(&focus), edge_width(&motion));
    // A sharp photo's edges are a few pixels wide; a 7x7 box widens both axes.
    assert!(ws.horizontal < 4.5 && ws.vertical < 4.5, "{ws:?}");
    assert!(wf.horizontal > 1.3 * ws.horizontal, "{wf:?} vs {ws:?}");
    assert!(wf.vertical > 1.3 * ws.vertical, "{wf:?} vs {ws:?}");
    // A horizontal smear widens the edges met along rows far more than those met along
    // columns (only slanted edges widen there): 3.2x against 1.25x here.
    assert!(wm.horizontal > 2.5 * ws.horizontal, "{wm:?} vs {ws:?}");
    assert!(
        wm.horizontal / ws.horizontal > 2.0 * (wm.vertical / ws.vertical),
        "{wm:?} vs {ws:?}"
    );

    // The check with the paper's default threshold (1.3) over a window of sharp frames.
    let mut check = BlurCheck::new(1.3, 15);
    for _ in 0..5 {
        let r = check.check(&sharp);
        assert!(!r.blurry, "{r:?}");
    }
    for img in [&focus, &motion] {
        let r = check.check(img);
        assert!(r.blurry && r.ratio > 1.3, "{r:?}");
    }
    // The blurry frames did not become the reference: the sharp one still passes.
    assert!(!check.check(&sharp).blurry);
}
