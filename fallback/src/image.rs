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
}
