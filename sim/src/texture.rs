//! Grey textures with mip-maps and trilinear lookup, a small raster canvas to paint object prints
//! on, and the embedded photographs of `assets/`.
//!
//! Texture coordinates are normalised: `(u, v)` in `[0, 1)` covers the texture once, `u` to the
//! right, `v` down; the centre of texel `(i, j)` of a `w` x `h` level is at
//! `((i + 0.5) / w, (j + 0.5) / h)`. Values are albedos in `[0, 1]`.

use std::path::Path;

use aerograsp::fallback::GrayImage;
use aerograsp::Result;

/// The photographs shipped under `assets/`, embedded in the library.
pub(crate) mod assets {
    /// Gravel floor photo (512 x 512 grey PNG).
    pub const GRAVEL: &[u8] = include_bytes!("../assets/textures/gravel.png");
    /// Brick pavement photo (512 x 512 grey PNG).
    pub const BRICK: &[u8] = include_bytes!("../assets/textures/brick.png");
    /// Grass photo (512 x 512 grey PNG).
    pub const GRASS: &[u8] = include_bytes!("../assets/textures/grass.png");
    /// The built-in skins, in the order object prints refer to them.
    pub const SKINS: [(&str, &[u8]); 8] = [
        ("chelsea.png", include_bytes!("../assets/skins/chelsea.png")),
        ("coffee.png", include_bytes!("../assets/skins/coffee.png")),
        ("coins.png", include_bytes!("../assets/skins/coins.png")),
        ("color.png", include_bytes!("../assets/skins/color.png")),
        ("logo.png", include_bytes!("../assets/skins/logo.png")),
        ("page.png", include_bytes!("../assets/skins/page.png")),
        ("rocket.jpg", include_bytes!("../assets/skins/rocket.jpg")),
        ("text.png", include_bytes!("../assets/skins/text.png")),
    ];
}

/// A grey photograph as albedos in `[0, 1]`, row-major.
#[derive(Clone, Debug)]
pub(crate) struct Photo {
    pub w: usize,
    pub h: usize,
    pub data: Vec<f32>,
}

impl Photo {
    pub fn from_gray(img: &GrayImage) -> Photo {
        Photo {
            w: img.width() as usize,
            h: img.height() as usize,
            data: img.data().iter().map(|&p| f32::from(p) / 255.0).collect(),
        }
    }

    /// Decodes an embedded image.
    pub fn decode(bytes: &[u8], name: &str) -> Result<Photo> {
        Ok(Photo::from_gray(&aerograsp::formats::image::decode_gray(
            bytes,
            Path::new(name),
        )?))
    }

    /// Bilinear lookup at normalised `(u, v)`, clamped to the border.
    pub fn sample(&self, u: f32, v: f32) -> f32 {
        bilinear(&self.data, self.w, self.h, u, v, Wrap::Clamp, Wrap::Clamp)
    }

    /// Mean and standard deviation of the albedos.
    pub fn stats(&self) -> (f32, f32) {
        let n = self.data.len().max(1) as f64;
        let mean = self.data.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
        let var = self
            .data
            .iter()
            .map(|&v| (f64::from(v) - mean).powi(2))
            .sum::<f64>()
            / n;
        (mean as f32, var.sqrt() as f32)
    }
}

/// What happens outside `[0, 1)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Wrap {
    /// Periodic.
    Repeat,
    /// Periodic with every other copy mirrored: seamless for any photo.
    Mirror,
    /// The border texel extends.
    Clamp,
}

#[inline(always)]
fn wrap_index(i: i64, n: usize, wrap: Wrap) -> usize {
    let n = n as i64;
    let j = if n & (n - 1) == 0 {
        // Powers of two (every texture level): masks instead of divisions.
        match wrap {
            Wrap::Repeat => i & (n - 1),
            Wrap::Mirror => {
                let k = i & (2 * n - 1);
                if k >= n {
                    2 * n - 1 - k
                } else {
                    k
                }
            }
            Wrap::Clamp => i.clamp(0, n - 1),
        }
    } else {
        match wrap {
            Wrap::Repeat => i.rem_euclid(n),
            Wrap::Mirror => {
                let k = i.rem_euclid(2 * n);
                if k >= n {
                    2 * n - 1 - k
                } else {
                    k
                }
            }
            Wrap::Clamp => i.clamp(0, n - 1),
        }
    };
    j as usize
}

/// `floor(x)` as an integer without a libm call (`x` finite, within ±2^30).
#[inline]
fn floor_i(x: f32) -> i64 {
    let t = x as i64;
    if (t as f32) > x {
        t - 1
    } else {
        t
    }
}

#[inline(always)]
fn bilinear(data: &[f32], w: usize, h: usize, u: f32, v: f32, wu: Wrap, wv: Wrap) -> f32 {
    if w == 0 || h == 0 {
        return 0.0;
    }
    let x = u * w as f32 - 0.5;
    let y = v * h as f32 - 0.5;
    if !(x.abs() < 1.0e9 && y.abs() < 1.0e9) {
        return 0.0;
    }
    let (x0, y0) = (floor_i(x), floor_i(y));
    let fx = x - x0 as f32;
    let fy = y - y0 as f32;
    let xa = wrap_index(x0, w, wu);
    let xb = wrap_index(x0 + 1, w, wu);
    let ya = wrap_index(y0, h, wv) * w;
    let yb = wrap_index(y0 + 1, h, wv) * w;
    let (Some(&p00), Some(&p10), Some(&p01), Some(&p11)) = (
        data.get(ya + xa),
        data.get(ya + xb),
        data.get(yb + xa),
        data.get(yb + xb),
    ) else {
        return 0.0;
    };
    let top = p00 + (p10 - p00) * fx;
    let bottom = p01 + (p11 - p01) * fx;
    top + (bottom - top) * fy
}

#[derive(Clone, Debug)]
struct Level {
    w: usize,
    h: usize,
    data: Vec<f32>,
}

/// A mip-mapped grey texture.
#[derive(Clone, Debug)]
pub(crate) struct Texture {
    levels: Vec<Level>,
    wrap_u: Wrap,
    wrap_v: Wrap,
}

impl Texture {
    /// A texture from `w` x `h` albedos; both sides must be powers of two (mip levels halve
    /// them exactly) and `data.len() == w * h`.
    pub fn new(w: usize, h: usize, data: Vec<f32>, wrap_u: Wrap, wrap_v: Wrap) -> Texture {
        let mut levels = vec![Level { w, h, data }];
        while let Some(last) = levels.last() {
            if last.w < 2 && last.h < 2 {
                break;
            }
            let (nw, nh) = ((last.w / 2).max(1), (last.h / 2).max(1));
            let mut next = vec![0.0f32; nw * nh];
            for y in 0..nh {
                for x in 0..nw {
                    let mut s = 0.0;
                    for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                        let sx = (2 * x + dx).min(last.w - 1);
                        let sy = (2 * y + dy).min(last.h - 1);
                        s += last.data.get(sy * last.w + sx).copied().unwrap_or(0.0);
                    }
                    next[y * nw + x] = 0.25 * s;
                }
            }
            levels.push(Level {
                w: nw,
                h: nh,
                data: next,
            });
        }
        Texture {
            levels,
            wrap_u,
            wrap_v,
        }
    }

    /// A photo resampled (bilinear, with `wrap` at the borders) to `w` x `h` (powers of two).
    pub fn from_photo(photo: &Photo, w: usize, h: usize, wrap: Wrap) -> Texture {
        let mut data = vec![0.0f32; w * h];
        for y in 0..h {
            for x in 0..w {
                let u = (x as f32 + 0.5) / w as f32;
                let v = (y as f32 + 0.5) / h as f32;
                data[y * w + x] = bilinear(&photo.data, photo.w, photo.h, u, v, wrap, wrap);
            }
        }
        Texture::new(w, h, data, wrap, wrap)
    }

    /// Width of the finest level, texels.
    pub fn width(&self) -> usize {
        self.levels.first().map_or(1, |l| l.w)
    }

    /// Trilinear lookup at normalised `(u, v)`; `lod` is log2 of the footprint of a pixel in
    /// texels of the finest level (0 or less: finest level).
    #[inline]
    pub fn sample(&self, u: f32, v: f32, lod: f32) -> f32 {
        let max = (self.levels.len() - 1) as f32;
        let lod = if lod.is_nan() {
            0.0
        } else {
            lod.clamp(0.0, max)
        };
        // lod >= 0 here, so truncation is the floor.
        let i0 = lod as usize;
        let f = lod - i0 as f32;
        let a = self.level_sample(i0, u, v);
        if f <= 1e-3 || i0 + 1 >= self.levels.len() {
            return a;
        }
        let b = self.level_sample(i0 + 1, u, v);
        a + (b - a) * f
    }

    #[inline]
    fn level_sample(&self, i: usize, u: f32, v: f32) -> f32 {
        match self.levels.get(i) {
            Some(l) => bilinear(&l.data, l.w, l.h, u, v, self.wrap_u, self.wrap_v),
            None => 0.0,
        }
    }
}

/// A raster to paint object prints on, `w` x `h` albedos; coordinates of the painting calls are
/// normalised (`0..1` across the canvas).
#[derive(Clone, Debug)]
pub(crate) struct Canvas {
    pub w: usize,
    pub h: usize,
    pub data: Vec<f32>,
}

impl Canvas {
    pub fn new(w: usize, h: usize, value: f32) -> Canvas {
        Canvas {
            w,
            h,
            data: vec![value; w * h],
        }
    }

    /// Pixel range covered by normalised `[a, b)` along an axis of `n` pixels.
    fn span(a: f32, b: f32, n: usize) -> (usize, usize) {
        let lo = (a.min(b) * n as f32).round().clamp(0.0, n as f32) as usize;
        let hi = (a.max(b) * n as f32).round().clamp(0.0, n as f32) as usize;
        (lo, hi)
    }

    /// Calls `f(x, y)` (normalised pixel centres) for every pixel of the rectangle and stores
    /// what it returns, if anything.
    fn paint(&mut self, rect: [f32; 4], mut f: impl FnMut(f32, f32, f32) -> Option<f32>) {
        let (x0, x1) = Self::span(rect[0], rect[2], self.w);
        let (y0, y1) = Self::span(rect[1], rect[3], self.h);
        for y in y0..y1 {
            let yn = (y as f32 + 0.5) / self.h as f32;
            for x in x0..x1 {
                let xn = (x as f32 + 0.5) / self.w as f32;
                let i = y * self.w + x;
                if let Some(old) = self.data.get(i).copied() {
                    if let Some(v) = f(xn, yn, old) {
                        self.data[i] = v.clamp(0.0, 1.0);
                    }
                }
            }
        }
    }

    /// Fills the rectangle `[x0, y0, x1, y1]` with `value`.
    pub fn rect(&mut self, rect: [f32; 4], value: f32) {
        self.paint(rect, |_, _, _| Some(value));
    }

    /// A rectangle outline of `thickness` (normalised along x).
    pub fn frame(&mut self, rect: [f32; 4], thickness: f32, value: f32) {
        let ty = thickness * self.w as f32 / self.h as f32;
        let [x0, y0, x1, y1] = rect;
        self.rect([x0, y0, x1, y0 + ty], value);
        self.rect([x0, y1 - ty, x1, y1], value);
        self.rect([x0, y0, x0 + thickness, y1], value);
        self.rect([x1 - thickness, y0, x1, y1], value);
    }

    /// An ellipse with centre `(cx, cy)` and radii `(rx, ry)`, normalised.
    pub fn ellipse(&mut self, cx: f32, cy: f32, rx: f32, ry: f32, value: f32) {
        let rect = [cx - rx, cy - ry, cx + rx, cy + ry];
        self.paint(rect, |x, y, _| {
            let dx = (x - cx) / rx;
            let dy = (y - cy) / ry;
            (dx * dx + dy * dy <= 1.0).then_some(value)
        });
    }

    /// A band between `y = centre(x) ± half` where `centre` is a sine wave.
    pub fn wave(&mut self, y: f32, amplitude: f32, cycles: f32, phase: f32, half: f32, value: f32) {
        self.paint([0.0, 0.0, 1.0, 1.0], |x, yy, _| {
            let c = y + amplitude * (std::f32::consts::TAU * (cycles * x + phase)).sin();
            ((yy - c).abs() <= half).then_some(value)
        });
    }

    /// Parallel stripes of `period` (normalised along x) at `angle` radians, `duty` of each
    /// period painted `value`, inside `rect`.
    pub fn stripes(&mut self, rect: [f32; 4], angle: f32, period: f32, duty: f32, value: f32) {
        let (s, c) = angle.sin_cos();
        let aspect = self.h as f32 / self.w as f32;
        self.paint(rect, |x, y, _| {
            let t = (x * c + y * aspect * s) / period;
            (t - t.floor() < duty).then_some(value)
        });
    }

    /// A checkerboard of `n` x `m` cells inside `rect`, alternating `a` and `b`.
    pub fn checker(&mut self, rect: [f32; 4], n: usize, m: usize, a: f32, b: f32) {
        let [x0, y0, x1, y1] = rect;
        self.paint(rect, |x, y, _| {
            let i = ((x - x0) / (x1 - x0) * n as f32).floor() as i64;
            let j = ((y - y0) / (y1 - y0) * m as f32).floor() as i64;
            Some(if (i + j).rem_euclid(2) == 0 { a } else { b })
        });
    }

    /// The photo stretched over `rect`, its albedo mapped to `bias + gain * (p - mean) / std`
    /// so that any photo prints with the same contrast. `flip` mirrors it horizontally;
    /// `crop` selects a normalised part `[u0, v0, u1, v1]` of the photo.
    pub fn photo(
        &mut self,
        rect: [f32; 4],
        photo: &Photo,
        crop: [f32; 4],
        gain: f32,
        bias: f32,
        flip: bool,
    ) {
        let (mean, std) = photo.stats();
        let std = std.max(0.02);
        let [x0, y0, x1, y1] = rect;
        let [u0, v0, u1, v1] = crop;
        self.paint(rect, |x, y, _| {
            let mut s = (x - x0) / (x1 - x0);
            if flip {
                s = 1.0 - s;
            }
            let t = (y - y0) / (y1 - y0);
            let p = photo.sample(u0 + (u1 - u0) * s, v0 + (v1 - v0) * t);
            Some(bias + gain * (p - mean) / std)
        });
    }

    /// Rows of glyph-like marks (small dark blocks of random widths) inside `rect`: `rows` lines,
    /// mimicking printed text; `seed` picks the "words".
    pub fn text(&mut self, rect: [f32; 4], rows: usize, value: f32, seed: u64) {
        let [x0, y0, x1, y1] = rect;
        let line_h = (y1 - y0) / rows.max(1) as f32;
        let mut rng = super::rng::SplitMix64::new(seed);
        for r in 0..rows {
            let top = y0 + r as f32 * line_h + 0.2 * line_h;
            let bottom = top + 0.6 * line_h;
            let mut x = x0 + rng.range(0.0, 0.05) as f32 * (x1 - x0);
            while x < x1 {
                let word = rng.range(0.03, 0.12) as f32 * (x1 - x0);
                let end = (x + word).min(x1);
                // Letters: blocks with thin gaps.
                let mut lx = x;
                while lx < end {
                    let lw = rng.range(0.008, 0.02) as f32 * (x1 - x0);
                    let tall = rng.uniform() < 0.3;
                    let t = if tall { top - 0.15 * line_h } else { top };
                    self.rect([lx, t, (lx + lw).min(end), bottom], value);
                    lx += lw * 1.6;
                }
                x = end + rng.range(0.02, 0.05) as f32 * (x1 - x0);
            }
        }
    }

    /// Uniform noise of amplitude `amp` added everywhere (printing grain).
    pub fn grain(&mut self, amp: f32, seed: u64) {
        for (i, p) in self.data.iter_mut().enumerate() {
            let h = super::rng::hash2(seed, i as u64);
            let n = (h >> 40) as f32 / (1u64 << 24) as f32 - 0.5;
            *p = (*p + amp * n).clamp(0.0, 1.0);
        }
    }

    /// The canvas as a mip-mapped texture.
    pub fn into_texture(self, wrap_u: Wrap, wrap_v: Wrap) -> Texture {
        Texture::new(self.w, self.h, self.data, wrap_u, wrap_v)
    }
}

/// A fast approximation of `log2(x)` for `x > 0` (piecewise linear between powers of two,
/// error below 0.09), enough to pick mip levels.
#[inline(always)]
pub(crate) fn fast_log2(x: f32) -> f32 {
    let x = x.max(1e-30);
    (x.to_bits() as f32) * (1.0 / (1u32 << 23) as f32) - 127.0
}

/// The largest power of two `<= n`, at least 1.
pub(crate) fn pow2_floor(n: usize) -> usize {
    if n <= 1 {
        1
    } else {
        1usize << (usize::BITS - 1 - n.leading_zeros())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_hits_texel_centres_and_wraps() {
        let data = vec![0.0, 1.0, 0.5, 0.25];
        let t = Texture::new(2, 2, data, Wrap::Repeat, Wrap::Repeat);
        assert!((t.sample(0.25, 0.25, 0.0) - 0.0).abs() < 1e-6);
        assert!((t.sample(0.75, 0.25, 0.0) - 1.0).abs() < 1e-6);
        assert!((t.sample(1.25, 0.25, 0.0) - 0.0).abs() < 1e-6);
        // The coarsest level is the mean.
        assert!((t.sample(0.3, 0.7, 10.0) - 0.4375).abs() < 1e-6);
    }

    #[test]
    fn mirror_wrap_is_continuous() {
        assert_eq!(wrap_index(-1, 4, Wrap::Mirror), 0);
        assert_eq!(wrap_index(4, 4, Wrap::Mirror), 3);
        assert_eq!(wrap_index(8, 4, Wrap::Mirror), 0);
        assert_eq!(pow2_floor(600), 512);
    }
}
