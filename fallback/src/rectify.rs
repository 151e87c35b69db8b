//! Image remapping through a fixed-point table: the CPU twin of `shaders/rectify.wgsl`.
//!
//! The table holds, for every destination pixel, the source position to sample, in pixels of the
//! source image with [`REMAP_FRAC_BITS`] fractional bits (`value / 32` is the position, pixel
//! centres at integer coordinates, as OpenCV's `remap`). Sampling is bilinear in integer
//! arithmetic; a neighbour outside the source image counts as 0 (OpenCV's `BORDER_CONSTANT` with
//! value 0), so any position at or beyond one pixel outside the image gives 0.

use crate::KernelError;

/// Fractional bits of the remap table's fixed-point coordinates: 5, i.e. 1/32 px, as OpenCV's
/// `INTER_BITS`.
pub const REMAP_FRAC_BITS: u32 = 5;

/// A table coordinate that samples nothing: `-(1 << 20)`, i.e. -32768 px, far enough outside any
/// image that every bilinear neighbour is outside and the result is 0. Rectification tables store
/// it (in both components) for positions that fall outside the source image.
pub const REMAP_OUTSIDE: i32 = -(1 << 20);

/// Sizes of a remap, in pixels.
// Kept in sync with shaders/rectify.wgsl (struct RemapParams, binding 0).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct RemapParams {
    /// Width of the source image, pixels.
    pub src_width: u32,
    /// Height of the source image, pixels.
    pub src_height: u32,
    /// Width of the destination image (and of the table), pixels.
    pub dst_width: u32,
    /// Height of the destination image (and of the table), pixels.
    pub dst_height: u32,
}

/// Source pixel `(x, y)`, or 0 outside the image (`BORDER_CONSTANT`, value 0).
#[inline]
fn fetch(params: &RemapParams, src: &[u8], x: i32, y: i32) -> u32 {
    if x < 0 || y < 0 || x >= params.src_width as i32 || y >= params.src_height as i32 {
        return 0;
    }
    let idx = y as usize * params.src_width as usize + x as usize;
    src.get(idx).copied().unwrap_or(0) as u32
}

/// One destination pixel from its fixed-point source position `(sx, sy)` (1/32 px).
#[inline]
pub fn sample(params: &RemapParams, src: &[u8], sx: i32, sy: i32) -> u8 {
    let one = 1i32 << REMAP_FRAC_BITS;
    let mask = one - 1;
    // Arithmetic shifts: floor for negative positions too.
    let x0 = sx >> REMAP_FRAC_BITS;
    let y0 = sy >> REMAP_FRAC_BITS;
    let fx = (sx & mask) as u32;
    let fy = (sy & mask) as u32;
    let one = one as u32;
    let p00 = fetch(params, src, x0, y0);
    let p10 = fetch(params, src, x0 + 1, y0);
    let p01 = fetch(params, src, x0, y0 + 1);
    let p11 = fetch(params, src, x0 + 1, y0 + 1);
    let acc = (one - fx) * (one - fy) * p00
        + fx * (one - fy) * p10
        + (one - fx) * fy * p01
        + fx * fy * p11;
    // Weights sum to 32 * 32 = 1 << 10; add half and shift to round to nearest.
    let shift = 2 * REMAP_FRAC_BITS;
    ((acc + (1 << (shift - 1))) >> shift) as u8
}

/// Checks that `src` and `dst` hold the images of `params`' sizes.
fn check_images(params: &RemapParams, src: &[u8], dst: &[u8]) -> Result<(), KernelError> {
    let src_len = params.src_width as usize * params.src_height as usize;
    let dst_len = params.dst_width as usize * params.dst_height as usize;
    if src.len() != src_len {
        return Err(KernelError::BadLength {
            what: "remap source",
            expected: src_len,
            got: src.len(),
        });
    }
    if dst.len() != dst_len {
        return Err(KernelError::BadLength {
            what: "remap destination",
            expected: dst_len,
            got: dst.len(),
        });
    }
    Ok(())
}

/// Checks a remap's sizes ([`crate::image::check_size`]) and that `map` holds two `i32` per
/// destination pixel.
pub fn check_table(params: &RemapParams, map: &[i32]) -> Result<(), KernelError> {
    crate::image::check_size(params.src_width, params.src_height)?;
    crate::image::check_size(params.dst_width, params.dst_height)?;
    let dst_len = params.dst_width as usize * params.dst_height as usize;
    if map.len() != 2 * dst_len {
        return Err(KernelError::BadLength {
            what: "remap table",
            expected: 2 * dst_len,
            got: map.len(),
        });
    }
    Ok(())
}

/// Remaps `src` (`src_width * src_height` bytes, row-major) into `dst`
/// (`dst_width * dst_height` bytes) through `map`, which holds two `i32` per destination pixel,
/// row-major: the source x then the source y, in pixels with [`REMAP_FRAC_BITS`] fractional bits.
///
/// Every destination pixel is the bilinear interpolation of its four source neighbours with
/// 5-bit weights, `((32-fx)(32-fy) p00 + fx(32-fy) p10 + (32-fx)fy p01 + fx fy p11 + 512) >> 10`,
/// neighbours outside the source counting as 0.
pub fn rectify(
    params: &RemapParams,
    src: &[u8],
    map: &[i32],
    dst: &mut [u8],
) -> Result<(), KernelError> {
    check_table(params, map)?;
    check_images(params, src, dst)?;
    // Same order as the shader: one destination pixel after the other, row-major.
    for (i, out) in dst.iter_mut().enumerate() {
        let sx = map[2 * i];
        let sy = map[2 * i + 1];
        *out = sample(params, src, sx, sy);
    }
    Ok(())
}

/// One destination pixel of a [`ResolvedMap`]: the source index of its top-left bilinear
/// neighbour and the four weights of [`sample`], or [`BORDER`] when a neighbour is outside the
/// source (then [`sample`] itself runs).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Resolved {
    index: u32,
    /// The sub-pixel fractions `fx, fy` of [`sample`] (0..32); its weights of p00, p10, p01,
    /// p11 are `(32-fx)(32-fy), fx(32-fy), (32-fx)fy, fx·fy`.
    frac: [u8; 2],
}

/// [`Resolved::index`] of a pixel sampled through [`sample`].
const BORDER: u32 = u32::MAX;

/// One pixel in the fixed point of [`REMAP_FRAC_BITS`].
const ONE: u32 = 1 << REMAP_FRAC_BITS;

/// A remap table resolved once for the CPU: per destination pixel where [`sample`] reads and
/// with which weights, so that [`rectify_resolved`] runs without bounds tests inside the
/// source. The results equal [`rectify`]'s (the same integer formula; tested).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ResolvedMap {
    params: RemapParams,
    pixels: Vec<Resolved>,
    /// The table's positions of the [`BORDER`] pixels, in destination order.
    border: Vec<[i32; 2]>,
}

impl ResolvedMap {
    /// Resolves `map` for sources of `params`' size.
    pub fn new(params: &RemapParams, map: &[i32]) -> Result<ResolvedMap, KernelError> {
        check_table(params, map)?;
        let one = 1i32 << REMAP_FRAC_BITS;
        let mask = one - 1;
        let (w, h) = (params.src_width as i64, params.src_height as i64);
        let mut border = Vec::new();
        let pixels = map
            .chunks_exact(2)
            .map(|xy| {
                let (sx, sy) = (xy[0], xy[1]);
                let (x0, y0) = (
                    i64::from(sx >> REMAP_FRAC_BITS),
                    i64::from(sy >> REMAP_FRAC_BITS),
                );
                if x0 < 0 || y0 < 0 || x0 + 1 >= w || y0 + 1 >= h {
                    border.push([sx, sy]);
                    return Resolved {
                        index: BORDER,
                        frac: [0; 2],
                    };
                }
                Resolved {
                    index: (y0 * w + x0) as u32,
                    frac: [(sx & mask) as u8, (sy & mask) as u8],
                }
            })
            .collect();
        Ok(ResolvedMap {
            params: *params,
            pixels,
            border,
        })
    }

    /// The sizes it was resolved for.
    pub fn params(&self) -> &RemapParams {
        &self.params
    }
}

/// [`rectify`] through a [`ResolvedMap`]: the same pixels.
pub fn rectify_resolved(
    resolved: &ResolvedMap,
    src: &[u8],
    dst: &mut [u8],
) -> Result<(), KernelError> {
    let params = &resolved.params;
    check_images(params, src, dst)?;
    let w = params.src_width as usize;
    let shift = 2 * REMAP_FRAC_BITS;
    let mut border = resolved.border.iter();
    for (out, r) in dst.iter_mut().zip(&resolved.pixels) {
        *out = if r.index == BORDER {
            // One position per border pixel, in the same order (built together).
            let [sx, sy] = border.next().copied().unwrap_or([REMAP_OUTSIDE; 2]);
            sample(params, src, sx, sy)
        } else {
            // The four neighbours from one slice (one bounds test), interpolated along x and
            // then y: `(32-fy)((32-fx)p00 + fx p10) + fy((32-fx)p01 + fx p11)` is the weighted
            // sum of `sample`, the same integer.
            let k = r.index as usize;
            let s = &src[k..k + w + 2];
            let [fx, fy] = r.frac.map(u32::from);
            let (gx, gy) = (ONE - fx, ONE - fy);
            let top = gx * u32::from(s[0]) + fx * u32::from(s[1]);
            let bottom = gx * u32::from(s[w]) + fx * u32::from(s[w + 1]);
            let acc = gy * top + fy * bottom;
            ((acc + (1 << (shift - 1))) >> shift) as u8
        };
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_resolved_map_gives_the_same_pixels() {
        // Positions inside, on the last row and column, half and one pixel outside, far
        // outside, negative, at every sub-pixel fraction; sources from 1x1 up.
        let mut rng = crate::rng::SplitMix64(7);
        let mut next = || rng.next();
        for (sw, sh, dw, dh) in [
            (1, 1, 3, 2),
            (2, 2, 5, 5),
            (17, 9, 13, 11),
            (64, 48, 70, 50),
        ] {
            let params = RemapParams {
                src_width: sw,
                src_height: sh,
                dst_width: dw,
                dst_height: dh,
            };
            let src: Vec<u8> = (0..sw * sh).map(|_| next() as u8).collect();
            let span = |n: u32| (i64::from(n) + 4) * 32;
            let map: Vec<i32> = (0..dw * dh)
                .flat_map(|_| {
                    let k = next();
                    if k % 11 == 0 {
                        [REMAP_OUTSIDE, REMAP_OUTSIDE]
                    } else {
                        [
                            ((next() as i64).rem_euclid(span(sw)) - 64) as i32,
                            ((next() as i64).rem_euclid(span(sh)) - 64) as i32,
                        ]
                    }
                })
                .collect();
            let (mut a, mut b) = (vec![0u8; (dw * dh) as usize], vec![1u8; (dw * dh) as usize]);
            rectify(&params, &src, &map, &mut a).unwrap();
            let resolved = ResolvedMap::new(&params, &map).unwrap();
            rectify_resolved(&resolved, &src, &mut b).unwrap();
            assert_eq!(a, b, "{sw}x{sh} -> {dw}x{dh}");
            assert!(rectify_resolved(&resolved, &src[1..], &mut b).is_err());
            assert!(rectify_resolved(&resolved, &src, &mut b[1..]).is_err());
        }
    }

    fn params(w: u32, h: u32) -> RemapParams {
        RemapParams {
            src_width: w,
            src_height: h,
            dst_width: w,
            dst_height: h,
        }
    }

    fn identity_map(w: u32, h: u32) -> Vec<i32> {
        let mut map = Vec::new();
        for y in 0..h as i32 {
            for x in 0..w as i32 {
                map.push(x << REMAP_FRAC_BITS);
                map.push(y << REMAP_FRAC_BITS);
            }
        }
        map
    }

    fn test_image(w: u32, h: u32) -> Vec<u8> {
        (0..w * h)
            .map(|i| (i.wrapping_mul(2654435761) >> 24) as u8)
            .collect()
    }

    #[test]
    fn rectify_identity_map_gives_image_back() {
        let (w, h) = (13, 7);
        let src = test_image(w, h);
        let mut dst = vec![0; (w * h) as usize];
        rectify(&params(w, h), &src, &identity_map(w, h), &mut dst).unwrap();
        assert_eq!(dst, src);
    }

    #[test]
    fn rectify_half_pixel_shift_gives_rounded_average() {
        let (w, h) = (9, 5);
        let src = test_image(w, h);
        let half = 1 << (REMAP_FRAC_BITS - 1);
        // Shift by half a pixel in x: average of horizontal neighbours, rounded half up.
        let map: Vec<i32> = identity_map(w, h)
            .chunks(2)
            .flat_map(|c| [c[0] + half, c[1]])
            .collect();
        let mut dst = vec![0; (w * h) as usize];
        rectify(&params(w, h), &src, &map, &mut dst).unwrap();
        for y in 0..h as usize {
            for x in 0..w as usize - 1 {
                let a = src[y * w as usize + x] as u32;
                let b = src[y * w as usize + x + 1] as u32;
                assert_eq!(
                    dst[y * w as usize + x] as u32,
                    (a + b).div_ceil(2),
                    "at ({x}, {y})"
                );
            }
            // Last column: the right neighbour is outside and counts as 0.
            let a = src[y * w as usize + w as usize - 1] as u32;
            assert_eq!(dst[y * w as usize + w as usize - 1] as u32, a.div_ceil(2));
        }
        // Half a pixel in both directions: the average of four, rounded.
        let map: Vec<i32> = identity_map(w, h)
            .chunks(2)
            .flat_map(|c| [c[0] + half, c[1] + half])
            .collect();
        rectify(&params(w, h), &src, &map, &mut dst).unwrap();
        let p = |x: usize, y: usize| src[y * w as usize + x] as u32;
        for y in 0..h as usize - 1 {
            for x in 0..w as usize - 1 {
                let sum = p(x, y) + p(x + 1, y) + p(x, y + 1) + p(x + 1, y + 1);
                assert_eq!(dst[y * w as usize + x] as u32, (sum + 2) / 4);
            }
        }
    }

    #[test]
    fn rectify_out_of_range_gives_zero() {
        // REMAP_OUTSIDE is the documented -32768 px (before the left and top edges).
        assert_eq!(REMAP_OUTSIDE >> REMAP_FRAC_BITS, -32768);
        let (w, h) = (6, 4);
        let src = vec![255u8; (w * h) as usize];
        let one = 1 << REMAP_FRAC_BITS;
        let far = -1 << 20;
        let positions = [
            (-one, 0),
            (0, -one),
            (w as i32 * one, 0),
            (0, h as i32 * one),
            (far, far),
            (-3 * one / 2, 2 * one),
            (i32::MIN, i32::MAX),
            (i32::MAX, i32::MIN),
        ];
        let map: Vec<i32> = positions.iter().flat_map(|&(x, y)| [x, y]).collect();
        let p = RemapParams {
            src_width: w,
            src_height: h,
            dst_width: positions.len() as u32,
            dst_height: 1,
        };
        let mut dst = vec![1u8; positions.len()];
        rectify(&p, &src, &map, &mut dst).unwrap();
        assert_eq!(dst, vec![0; positions.len()]);
        // Half a pixel outside the left edge: half of the edge pixel.
        let map = [-one / 2, 0];
        let p = RemapParams {
            src_width: w,
            src_height: h,
            dst_width: 1,
            dst_height: 1,
        };
        let mut dst = [0u8];
        rectify(&p, &src, &map, &mut dst).unwrap();
        assert_eq!(dst[0], 128);
    }

    #[test]
    fn rectify_checks_lengths() {
        let p = params(4, 3);
        let mut dst = vec![0; 12];
        let map = identity_map(4, 3);
        assert!(matches!(
            rectify(&p, &[0; 11], &map, &mut dst),
            Err(KernelError::BadLength {
                expected: 12,
                got: 11,
                ..
            })
        ));
        assert!(matches!(
            rectify(&p, &[0; 12], &map[..23], &mut dst),
            Err(KernelError::BadLength {
                expected: 24,
                got: 23,
                ..
            })
        ));
        assert!(matches!(
            rectify(&p, &[0; 12], &map, &mut dst[..10]),
            Err(KernelError::BadLength {
                expected: 12,
                got: 10,
                ..
            })
        ));
    }

    /// The bilinear formula of the module docs, written directly: floor division for the
    /// integer part, neighbours outside the image are 0.
    fn reference(w: u32, h: u32, src: &[u8], sx: i32, sy: i32) -> u8 {
        let (x0, fx) = (i64::from(sx).div_euclid(32), i64::from(sx).rem_euclid(32));
        let (y0, fy) = (i64::from(sy).div_euclid(32), i64::from(sy).rem_euclid(32));
        let px = |x: i64, y: i64| {
            if (0..i64::from(w)).contains(&x) && (0..i64::from(h)).contains(&y) {
                i64::from(src[(y * i64::from(w) + x) as usize])
            } else {
                0
            }
        };
        let acc = (32 - fx) * (32 - fy) * px(x0, y0)
            + fx * (32 - fy) * px(x0 + 1, y0)
            + (32 - fx) * fy * px(x0, y0 + 1)
            + fx * fy * px(x0 + 1, y0 + 1);
        ((acc + 512) / 1024) as u8
    }

    #[test]
    fn rectify_equals_the_bilinear_formula() {
        let mut seed = 0x1234_5678_9abc_def0u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        for case in 0..200 {
            let (w, h) = (1 + (next() % 12) as u32, 1 + (next() % 9) as u32);
            let src: Vec<u8> = (0..w * h).map(|_| next() as u8).collect();
            let (dw, dh) = (1 + (next() % 7) as u32, 1 + (next() % 5) as u32);
            let map: Vec<i32> = (0..2 * dw * dh)
                .map(|i| {
                    let side = if i % 2 == 0 { w } else { h } as i64;
                    match case % 4 {
                        // Anywhere from two pixels before to two pixels after the image.
                        0 | 1 => ((next() % ((side as u64 + 4) * 32)) as i64 - 64) as i32,
                        // Whole pixels, half pixels and the extremes.
                        2 => {
                            [0, 16, 31, 32, -1, -16, -32, -33, REMAP_OUTSIDE][(next() % 9) as usize]
                        }
                        _ => next() as i32,
                    }
                })
                .collect();
            let p = RemapParams {
                src_width: w,
                src_height: h,
                dst_width: dw,
                dst_height: dh,
            };
            let mut dst = vec![7u8; (dw * dh) as usize];
            rectify(&p, &src, &map, &mut dst).unwrap();
            for i in 0..(dw * dh) as usize {
                let want = reference(w, h, &src, map[2 * i], map[2 * i + 1]);
                assert_eq!(
                    dst[i],
                    want,
                    "case {case} at {i}: {:?}",
                    &map[2 * i..2 * i + 2]
                );
                assert_eq!(sample(&p, &src, map[2 * i], map[2 * i + 1]), want);
            }
        }
    }

    #[test]
    fn sample_weights_and_rounding() {
        // 2x2 source: 0 100 / 200 255.
        let p = params(2, 2);
        let src = [0u8, 100, 200, 255];
        assert_eq!(sample(&p, &src, 0, 0), 0);
        assert_eq!(sample(&p, &src, 32, 0), 100);
        assert_eq!(sample(&p, &src, 0, 32), 200);
        assert_eq!(sample(&p, &src, 32, 32), 255);
        // A quarter pixel right: (24 · 0 + 8 · 100) / 32 = 25.
        assert_eq!(sample(&p, &src, 8, 0), 25);
        // A quarter pixel down: (24 · 0 + 8 · 200) / 32 = 50.
        assert_eq!(sample(&p, &src, 0, 8), 50);
        // One 32nd: 100 / 32 = 3.125 -> 3; 200 / 32 = 6.25 -> 6; 3 · 100 / 32 = 9.375 -> 9.
        assert_eq!(sample(&p, &src, 1, 0), 3);
        assert_eq!(sample(&p, &src, 0, 1), 6);
        assert_eq!(sample(&p, &src, 3, 0), 9);
        // The centre: (256 · (0 + 100 + 200 + 255) + 512) >> 10 = 139.
        assert_eq!(sample(&p, &src, 16, 16), 139);
        // Half up: 255 / 2 = 127.5 -> 128; 255 · 31 / 32 = 247.03 -> 247.
        assert_eq!(sample(&params(1, 1), &[255], 16, 0), 128);
        assert_eq!(sample(&params(1, 1), &[255], 1, 0), 247);
        // Mixed weights: fx = 8, fy = 24.
        let p00 = 0; // src[0], kept in the formula for readability
        let want = (24 * 8 * p00 + 8 * 8 * 100 + 24 * 24 * 200 + 8 * 24 * 255 + 512) >> 10;
        assert_eq!(sample(&p, &src, 8, 24) as u32, want);
        // Negative fractions floor: -8 is pixel -1 with fx = 24.
        // (8 · 32 · 0 (outside) + 24 · 32 · src[0] + 512) >> 10.
        assert_eq!(sample(&p, &src, -8, 0), 0);
        assert_eq!(
            sample(&p, &[255, 0, 0, 0], -8, 0),
            ((24 * 32 * 255 + 512) >> 10) as u8
        );
        let one = [255u8];
        let q = params(1, 1);
        assert_eq!(sample(&q, &one, -8, 0), ((24 * 255 * 32 + 512) >> 10) as u8);
        assert_eq!(sample(&q, &one, 0, -8), ((24 * 255 * 32 + 512) >> 10) as u8);
        assert_eq!(sample(&q, &one, 8, 8), ((24 * 24 * 255 + 512) >> 10) as u8);
        assert_eq!(sample(&q, &one, REMAP_OUTSIDE, REMAP_OUTSIDE), 0);
        assert_eq!(sample(&q, &one, -32, 0), 0);
        assert_eq!(sample(&q, &one, 0, -32), 0);
        assert_eq!(sample(&q, &one, 32, 0), 0);
        assert_eq!(sample(&q, &one, 0, 32), 0);
    }

    #[test]
    fn check_table_sizes() {
        let ok = params(4, 3);
        assert_eq!(check_table(&ok, &[0; 24]), Ok(()));
        for (p, name) in [
            (RemapParams { src_width: 0, ..ok }, "width"),
            (
                RemapParams {
                    src_height: 16385,
                    ..ok
                },
                "height",
            ),
            (
                RemapParams {
                    dst_width: 16385,
                    ..ok
                },
                "width",
            ),
            (
                RemapParams {
                    dst_height: 0,
                    ..ok
                },
                "height",
            ),
        ] {
            let map = vec![0; 2 * (p.dst_width * p.dst_height) as usize];
            match check_table(&p, &map) {
                Err(KernelError::OutOfRange { name: n, .. }) => assert_eq!(n, name, "{p:?}"),
                other => panic!("{other:?} for {p:?}"),
            }
            let mut dst = vec![0; (p.dst_width * p.dst_height) as usize];
            let src = vec![0; (p.src_width * p.src_height) as usize];
            assert!(rectify(&p, &src, &map, &mut dst).is_err());
        }
        assert_eq!(
            check_table(&ok, &[0; 25]),
            Err(KernelError::BadLength {
                what: "remap table",
                expected: 24,
                got: 25
            })
        );
        // Source and destination sizes differ.
        let p = RemapParams {
            src_width: 2,
            src_height: 1,
            dst_width: 3,
            dst_height: 1,
        };
        let mut dst = [9u8; 3];
        rectify(&p, &[10, 20], &[0, 0, 32, 0, 16, 0], &mut dst).unwrap();
        assert_eq!(dst, [10, 20, 15]);
        assert!(matches!(
            rectify(&p, &[10, 20, 30], &[0; 6], &mut dst),
            Err(KernelError::BadLength {
                what: "remap source",
                expected: 2,
                got: 3
            })
        ));
        assert!(matches!(
            rectify(&p, &[10, 20], &[0; 6], &mut [0; 4]),
            Err(KernelError::BadLength {
                what: "remap destination",
                expected: 3,
                got: 4
            })
        ));
    }
}
