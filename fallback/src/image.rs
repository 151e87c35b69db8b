//! A minimal owned 8-bit grey image, row-major, no padding.

use crate::KernelError;

/// An 8-bit single-channel image, row-major without padding: pixel (x, y) is `data[y * width + x]`.
#[derive(Clone, PartialEq, Eq)]
pub struct GrayImage {
    width: u32,
    height: u32,
    data: Vec<u8>,
}

impl std::fmt::Debug for GrayImage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "GrayImage({}x{})", self.width, self.height)
    }
}

impl GrayImage {
    /// Wraps `data`, which must hold exactly `width * height` bytes.
    pub fn new(width: u32, height: u32, data: Vec<u8>) -> Result<Self, KernelError> {
        let expected = width as usize * height as usize;
        if data.len() != expected {
            return Err(KernelError::BadLength {
                what: "image",
                expected,
                got: data.len(),
            });
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// A black image.
    pub fn zeros(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            data: vec![0; width as usize * height as usize],
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// The pixels, row-major.
    pub fn data(&self) -> &[u8] {
        &self.data
    }

    /// The pixels, row-major, mutable.
    pub fn data_mut(&mut self) -> &mut [u8] {
        &mut self.data
    }

    /// Pixel (x, y); panics out of range, for tests and small tools.
    pub fn get(&self, x: u32, y: u32) -> u8 {
        self.data[y as usize * self.width as usize + x as usize]
    }

    /// Converts interleaved 8-bit RGB to grey with OpenCV's fixed-point ITU-R 601 weights:
    /// `(9798 R + 19235 G + 3735 B + 2^14) >> 15`, which is what `cvtColor(..., COLOR_RGB2GRAY)`
    /// computes for 8-bit input (checked bit for bit against OpenCV 5.1 in the tests).
    pub fn from_rgb8(width: u32, height: u32, rgb: &[u8]) -> Result<Self, KernelError> {
        let expected = width as usize * height as usize * 3;
        if rgb.len() != expected {
            return Err(KernelError::BadLength {
                what: "rgb image",
                expected,
                got: rgb.len(),
            });
        }
        let data = rgb
            .chunks_exact(3)
            .map(|p| rgb_to_gray(p[0], p[1], p[2]))
            .collect();
        Ok(Self {
            width,
            height,
            data,
        })
    }
}

/// Largest image side accepted by every kernel, pixels.
pub const MAX_SIDE: u32 = 16384;
/// Largest image accepted by every kernel, pixels (2^25, e.g. 8192x4096 or 5792x5792): one
/// `u32` per pixel then fits the 128 MiB storage binding that every GPU adapter offers, so both
/// backends accept exactly the same images.
pub const MAX_PIXELS: u64 = 1 << 25;

/// Checks an image size against [`MAX_SIDE`] and [`MAX_PIXELS`].
pub fn check_size(width: u32, height: u32) -> Result<(), KernelError> {
    for (name, v) in [("width", width), ("height", height)] {
        if v == 0 || v > MAX_SIDE {
            return Err(KernelError::OutOfRange {
                name,
                value: i64::from(v),
                range: "1..=16384",
            });
        }
    }
    let n = u64::from(width) * u64::from(height);
    if n > MAX_PIXELS {
        return Err(KernelError::OutOfRange {
            name: "pixels",
            value: n as i64,
            range: "1..=33554432 (2^25)",
        });
    }
    Ok(())
}

/// OpenCV's 8-bit RGB to grey: ITU-R 601 weights (0.299, 0.587, 0.114) in 15-bit fixed point,
/// rounded.
pub fn rgb_to_gray(r: u8, g: u8, b: u8) -> u8 {
    ((9798 * r as u32 + 19235 * g as u32 + 3735 * b as u32 + (1 << 14)) >> 15) as u8
}

/// The indices of the set flags (non-zero bytes, each 0 or 1) of `flags`, in order, read eight
/// at a time as one word; `flags.len()` is a multiple of 8 (pad with zeros), a tail beyond the
/// last whole word is not read.
pub fn set_flags(flags: &[u8]) -> impl Iterator<Item = usize> + '_ {
    flags.chunks_exact(8).enumerate().flat_map(|(k, chunk)| {
        let mut word = [0u8; 8];
        word.copy_from_slice(chunk);
        let mut bits = u64::from_le_bytes(word);
        std::iter::from_fn(move || {
            (bits != 0).then(|| {
                let i = k * 8 + (bits.trailing_zeros() / 8) as usize;
                bits &= bits - 1;
                i
            })
        })
    })
}

/// OpenCV's `BORDER_REFLECT_101` (its `BORDER_DEFAULT`): `gfedcb|abcdefgh|gfedcba`.
/// Valid for `-n < i < 2n - 1`, and for any `i` when `n == 1`.
#[inline]
pub fn reflect101(i: i32, n: i32) -> i32 {
    if n == 1 {
        return 0;
    }
    let mut i = i;
    // Loop so that windows wider than the image still land inside it, as OpenCV's borderInterpolate.
    loop {
        if i < 0 {
            i = -i;
        } else if i >= n {
            i = 2 * n - 2 - i;
        } else {
            return i;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflect101_matches_opencv_table() {
        // n = 5: index -2..7 -> 2 1 | 0 1 2 3 4 | 3 2
        let got: Vec<i32> = (-2..7).map(|i| reflect101(i, 5)).collect();
        assert_eq!(got, vec![2, 1, 0, 1, 2, 3, 4, 3, 2]);
        assert_eq!(reflect101(-3, 2), 1);
    }

    #[test]
    fn gray_weights_sum_to_one() {
        assert_eq!(rgb_to_gray(255, 255, 255), 255);
        assert_eq!(rgb_to_gray(0, 0, 0), 0);
        assert_eq!(rgb_to_gray(255, 0, 0), 76);
    }

    /// `round_half_up((9798 r + 19235 g + 3735 b) / 2^15)`, written with a division.
    fn gray_reference(r: u8, g: u8, b: u8) -> u8 {
        let num = 9798 * u64::from(r) + 19235 * u64::from(g) + 3735 * u64::from(b);
        ((2 * num + 32768) / 65536) as u8
    }

    #[test]
    fn rgb_to_gray_exact_values() {
        assert_eq!(rgb_to_gray(0, 255, 0), 150);
        assert_eq!(rgb_to_gray(0, 0, 255), 29);
        assert_eq!(rgb_to_gray(1, 1, 1), 1);
        assert_eq!(rgb_to_gray(0, 0, 1), 0);
        // (9798 * 2 + 16384) >> 15 = 1: the rounding term decides.
        assert_eq!(rgb_to_gray(2, 0, 0), 1);
        assert_eq!(rgb_to_gray(1, 0, 0), 0);
        for r in (0..=255u8).step_by(5) {
            for g in (0..=255u8).step_by(3) {
                for b in (0..=255u8).step_by(7) {
                    assert_eq!(rgb_to_gray(r, g, b), gray_reference(r, g, b), "{r} {g} {b}");
                }
            }
        }
    }

    #[test]
    fn reflect101_tables() {
        // n = 1: everything maps to 0.
        for i in -5..6 {
            assert_eq!(reflect101(i, 1), 0, "{i}");
        }
        // n = 2: ... 0 1 | 0 1 | 0 1 ...
        let got: Vec<i32> = (-4..6).map(|i| reflect101(i, 2)).collect();
        assert_eq!(got, vec![0, 1, 0, 1, 0, 1, 0, 1, 0, 1]);
        // n = 3, wide windows reflect repeatedly: period 2n - 2 = 4.
        let got: Vec<i32> = (-6..9).map(|i| reflect101(i, 3)).collect();
        assert_eq!(got, vec![2, 1, 0, 1, 2, 1, 0, 1, 2, 1, 0, 1, 2, 1, 0]);
        // Reference: the periodic formula for any i.
        for n in 2..12 {
            let period = 2 * n - 2;
            for i in -40..40 {
                let m = i32::rem_euclid(i, period);
                let want = if m < n { m } else { period - m };
                assert_eq!(reflect101(i, n), want, "i {i} n {n}");
            }
        }
    }

    #[test]
    fn check_size_limits() {
        assert_eq!(check_size(1, 1), Ok(()));
        assert_eq!(check_size(MAX_SIDE, 1), Ok(()));
        assert_eq!(check_size(1, MAX_SIDE), Ok(()));
        for (w, h, name, value) in [
            (0, 1, "width", 0),
            (1, 0, "height", 0),
            (MAX_SIDE + 1, 1, "width", 16385),
            (1, MAX_SIDE + 1, "height", 16385),
            (0, 0, "width", 0),
        ] {
            assert_eq!(
                check_size(w, h),
                Err(KernelError::OutOfRange {
                    name,
                    value,
                    range: "1..=16384"
                }),
                "{w}x{h}"
            );
        }
        // Exactly 2^25 pixels is accepted, one row or column more is not.
        assert_eq!(check_size(8192, 4096), Ok(()));
        assert_eq!(check_size(MAX_SIDE, 2048), Ok(()));
        assert_eq!(check_size(2048, MAX_SIDE), Ok(()));
        for (w, h) in [
            (8193, 4096),
            (8192, 4097),
            (MAX_SIDE, 2049),
            (MAX_SIDE, MAX_SIDE),
        ] {
            assert_eq!(
                check_size(w, h),
                Err(KernelError::OutOfRange {
                    name: "pixels",
                    value: i64::from(w) * i64::from(h),
                    range: "1..=33554432 (2^25)"
                }),
                "{w}x{h}"
            );
        }
    }

    #[test]
    fn gray_image_constructors_and_accessors() {
        let img = GrayImage::new(3, 2, vec![1, 2, 3, 4, 5, 6]).unwrap();
        assert_eq!((img.width(), img.height()), (3, 2));
        assert_eq!(img.data(), &[1, 2, 3, 4, 5, 6]);
        assert_eq!(img.get(0, 0), 1);
        assert_eq!(img.get(2, 0), 3);
        assert_eq!(img.get(0, 1), 4);
        assert_eq!(img.get(2, 1), 6);
        assert_eq!(format!("{img:?}"), "GrayImage(3x2)");
        let mut m = img.clone();
        m.data_mut()[4] = 50;
        assert_eq!(m.get(1, 1), 50);
        assert_ne!(m, img);
        assert_eq!(
            GrayImage::new(3, 2, vec![0; 5]),
            Err(KernelError::BadLength {
                what: "image",
                expected: 6,
                got: 5
            })
        );
        assert_eq!(
            GrayImage::new(3, 2, vec![0; 7]).unwrap_err(),
            KernelError::BadLength {
                what: "image",
                expected: 6,
                got: 7
            }
        );
        let z = GrayImage::zeros(4, 3);
        assert_eq!((z.width(), z.height()), (4, 3));
        assert_eq!(z.data(), &[0; 12]);
        assert_eq!(GrayImage::zeros(0, 5).data().len(), 0);
    }

    #[test]
    fn from_rgb8_converts_every_pixel() {
        let rgb = [255, 0, 0, 0, 255, 0, 0, 0, 255, 10, 20, 30];
        let img = GrayImage::from_rgb8(2, 2, &rgb).unwrap();
        assert_eq!((img.width(), img.height()), (2, 2));
        assert_eq!(img.data(), &[76, 150, 29, gray_reference(10, 20, 30)]);
        assert_eq!(
            GrayImage::from_rgb8(2, 2, &rgb[..11]),
            Err(KernelError::BadLength {
                what: "rgb image",
                expected: 12,
                got: 11
            })
        );
        assert!(GrayImage::from_rgb8(1, 1, &[0; 4]).is_err());
    }
}
