//! CPU ray casting of the world into 8-bit grey images: rolling shutter, motion blur (a line
//! blur along each pixel's image motion during the exposure), focus blur (Gaussian) and sensor
//! noise; ground-truth depth.
//!
//! Rows are shared out to `std::thread::scope` workers; every pixel is a function of the scene,
//! the time and its coordinates only, so the output does not depend on the thread count.

use std::sync::atomic::{AtomicUsize, Ordering};

use nalgebra::{Matrix3, Vector3};

use super::world::{pixel_noise, Candidate, World};

/// How one image is exposed and read out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RenderOptions {
    /// Rolling-shutter readout time, seconds: row `y` of an `h`-row image is exposed at
    /// `t + y * readout_s / h`; 0 is a global shutter (every row at `t`).
    pub readout_s: f64,
    /// Exposure time, seconds: each pixel averages what it sees over
    /// `[t_row - exposure_s / 2, t_row + exposure_s / 2]` (motion blur, rendered as a line blur
    /// along the pixel's image motion over that window); 0 for none.
    pub exposure_s: f64,
    /// Standard deviation of the Gaussian focus blur, pixels; 0 for a sharp image.
    pub focus_sigma_px: f64,
    /// Standard deviation of the additive sensor noise, grey levels; 0 for none.
    pub noise_sigma: f64,
    /// Seed of the sensor noise pattern.
    pub noise_seed: u64,
}

impl RenderOptions {
    /// A sharp, noise-free, global-shutter image at one instant.
    pub fn ideal() -> RenderOptions {
        RenderOptions {
            readout_s: 0.0,
            exposure_s: 0.0,
            focus_sigma_px: 0.0,
            noise_sigma: 0.0,
            noise_seed: 0,
        }
    }
}

/// The intrinsics the renderer needs, pixels.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Intrinsics {
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

/// A camera pose: `p_world = r * p_cam + o`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Pose {
    pub r: Matrix3<f64>,
    pub o: Vector3<f64>,
}

/// Unit tests set this to force a thread count (0: all cores).
#[cfg(test)]
pub(crate) static THREADS_OVERRIDE: AtomicUsize = AtomicUsize::new(0);

/// Threads to render with.
fn threads() -> usize {
    #[cfg(test)]
    {
        let o = THREADS_OVERRIDE.load(Ordering::Relaxed);
        if o > 0 {
            return o;
        }
    }
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
        .clamp(1, 16)
}

/// Rows per work item.
const CHUNK_ROWS: usize = 8;

/// Runs `row(y, out_row)` for every row of a float image of `h` rows of `w` values on all
/// cores.
fn par_rows<T: Copy + Default + Send>(
    w: usize,
    h: usize,
    row: &(dyn Fn(usize, &mut [T]) + Sync),
) -> Vec<T> {
    let mut out = vec![T::default(); w * h];
    let n_chunks = h.div_ceil(CHUNK_ROWS);
    let next = AtomicUsize::new(0);
    let n_threads = threads().min(n_chunks.max(1));
    let results: Vec<Vec<(usize, Vec<T>)>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..n_threads)
            .map(|_| {
                s.spawn(|| {
                    let mut done = Vec::new();
                    loop {
                        let c = next.fetch_add(1, Ordering::Relaxed);
                        if c >= n_chunks {
                            break;
                        }
                        let y0 = c * CHUNK_ROWS;
                        let y1 = (y0 + CHUNK_ROWS).min(h);
                        let mut buf = vec![T::default(); (y1 - y0) * w];
                        for (i, y) in (y0..y1).enumerate() {
                            if let Some(r) = buf.get_mut(i * w..(i + 1) * w) {
                                row(y, r);
                            }
                        }
                        done.push((c, buf));
                    }
                    done
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_default())
            .collect()
    });
    for (c, buf) in results.into_iter().flatten() {
        let start = c * CHUNK_ROWS * w;
        if let Some(dst) = out.get_mut(start..start + buf.len()) {
            dst.copy_from_slice(&buf);
        }
    }
    out
}

/// Per-row setup: the ray directions of the row are `d0 + x * dx`; `objects` and `shadows`
/// list the objects whose bounding spheres (and shadows) the row's plane of rays can touch.
struct RowRays {
    o: Vector3<f64>,
    d0: Vector3<f64>,
    dx: Vector3<f64>,
    objects: Vec<Candidate>,
    shadows: Vec<u16>,
}

/// The columns of a row whose rays can pass within `radius` of the point `c` (camera frame):
/// the rays' projections on the camera's xz plane must come within `radius` of `(c.x, c.z)`.
/// `None` when no ray in front of the camera can.
fn column_range(k: &Intrinsics, c: &Vector3<f64>, radius: f64) -> Option<(f32, f32)> {
    let (x, z) = (c.x, c.z);
    if z < -radius {
        return None;
    }
    let a = z * z - radius * radius;
    if z <= radius || a <= 1e-12 {
        return Some((f32::NEG_INFINITY, f32::INFINITY));
    }
    let disc = x * x + z * z - radius * radius;
    let root = radius * disc.max(0.0).sqrt();
    let lo = (x * z - root) / a;
    let hi = (x * z + root) / a;
    Some((
        (k.cx + k.fx * lo - 1.0) as f32,
        (k.cx + k.fx * hi + 1.0) as f32,
    ))
}

fn row_rays(world: &World, k: &Intrinsics, pose: &Pose, y: usize) -> RowRays {
    let yn = (y as f64 - k.cy) / k.fy;
    let d0 = pose.r * Vector3::new(-k.cx / k.fx, yn, 1.0);
    let dx = pose.r * Vector3::new(1.0 / k.fx, 0.0, 0.0);
    let n = d0.cross(&dx).normalize();
    let o = pose.o;
    let mut objects = Vec::new();
    let mut shadows = Vec::new();
    for (i, obj) in world.objects.iter().enumerate() {
        let Ok(i) = u16::try_from(i) else { break };
        let rel = obj.centre - o;
        if n.dot(&rel).abs() <= obj.bound {
            let c = pose.r.transpose() * rel;
            if let Some((lo, hi)) = column_range(k, &c, obj.bound) {
                if hi >= 0.0 && lo <= k.width as f32 {
                    objects.push(Candidate { index: i, lo, hi });
                }
            }
        }
        if obj.shadow_touches_plane(&n, &o) {
            shadows.push(i);
        }
    }
    RowRays {
        o,
        d0,
        dx,
        objects,
        shadows,
    }
}

/// Radiance and ray parameter (depth) of every pixel, interleaved: `[radiance, depth]` per
/// pixel; `poses[y]` is the pose of row `y`, or `poses[0]` of every row when there is one.
fn radiance_depth(world: &World, k: &Intrinsics, poses: &[Pose]) -> Vec<f32> {
    let pixel_angle = 1.0 / k.fx;
    par_rows(2 * k.width, k.height, &|y, out: &mut [f32]| {
        let Some(pose) = poses.get(y).or(poses.first()) else {
            return;
        };
        let rr = row_rays(world, k, pose, y);
        for (x, px) in out.chunks_exact_mut(2).enumerate() {
            let d = rr.d0 + rr.dx * x as f64;
            let hit = world.cast(
                &rr.o,
                &d,
                x as f32,
                &rr.objects,
                &rr.shadows,
                pixel_angle,
                true,
            );
            px[0] = hit.map_or(0.5, |h| h.radiance);
            px[1] = hit.map_or(f32::INFINITY, |h| h.t as f32);
        }
    })
}

/// Bilinear lookup of a `w` x `h` float image at `(x, y)` pixels, clamped to the border.
#[inline]
fn sample_clamped(img: &[f32], w: usize, h: usize, x: f32, y: f32) -> f32 {
    let x = x.clamp(0.0, (w - 1) as f32);
    let y = y.clamp(0.0, (h - 1) as f32);
    let (x0, y0) = (x as usize, y as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let at = |xx: usize, yy: usize| img.get(yy * w + xx).copied().unwrap_or(0.0);
    let top = at(x0, y0) + (at(x1, y0) - at(x0, y0)) * fx;
    let bottom = at(x0, y1) + (at(x1, y1) - at(x0, y1)) * fx;
    top + (bottom - top) * fy
}

/// Bilinear lookup at `(x, y)` with `0 <= x < w - 1` and `0 <= y < h - 1` (row stride `w`).
#[inline(always)]
fn sample_inside(img: &[f32], w: usize, x: f32, y: f32) -> f32 {
    let (x0, y0) = (x as usize, y as usize);
    let (fx, fy) = (x - x0 as f32, y - y0 as f32);
    let i = y0 * w + x0;
    match (img.get(i..i + 2), img.get(i + w..i + w + 2)) {
        (Some(a), Some(b)) => {
            let top = a[0] + (a[1] - a[0]) * fx;
            let bottom = b[0] + (b[1] - b[0]) * fx;
            top + (bottom - top) * fy
        }
        _ => 0.0,
    }
}

/// Most taps of the motion blur per pixel.
const MAX_TAPS: usize = 24;

/// Motion blur: each pixel averages the sharp image along the path of its image motion. The
/// point seen at pixel `p` at the row's time moves to `q(τ)` at time `τ` of the exposure; under
/// a locally uniform motion, `p` sees at `τ` what the sharp image shows at `p - (q(τ) - p)`.
/// `start[y]`, `mid[y]`, `end[y]` are row `y`'s poses at the start, middle and end of its
/// exposure.
fn motion_blur(
    k: &Intrinsics,
    sharp: &[f32],
    start: &[Pose],
    mid: &[Pose],
    end: &[Pose],
) -> Vec<f32> {
    let (w, h) = (k.width, k.height);
    let radiance: Vec<f32> = sharp.chunks_exact(2).map(|p| p[0]).collect();
    par_rows(w, h, &|y, out: &mut [f32]| {
        let (Some(pa), Some(pm), Some(pb)) = (start.get(y), mid.get(y), end.get(y)) else {
            return;
        };
        let yn = (y as f64 - k.cy) / k.fy;
        let d0 = pm.r * Vector3::new(-k.cx / k.fx, yn, 1.0);
        let dx = pm.r * Vector3::new(1.0 / k.fx, 0.0, 0.0);
        // The point of pixel x at ray parameter t is o + t (d0 + x dx); in camera `q`'s frame
        // it is a + t (b + x c).
        let frame = |q: &Pose| {
            let rt = q.r.transpose();
            (rt * (pm.o - q.o), rt * d0, rt * dx)
        };
        let (aa, ba, ca) = frame(pa);
        let (ab, bb, cb) = frame(pb);
        let project = |a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>, x: f64, t: f64| {
            let p = a + (b + c * x) * t;
            (p.z > 1e-6).then(|| [k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy])
        };
        let yf = y as f64;
        let (wm, hm) = ((w - 1) as f32, (h - 1) as f32);
        for (x, px) in out.iter_mut().enumerate() {
            let i = y * w + x;
            let r0 = radiance.get(i).copied().unwrap_or(0.0);
            let t = sharp.get(2 * i + 1).copied().unwrap_or(f32::INFINITY);
            *px = r0;
            if !t.is_finite() {
                continue;
            }
            let (xf, tf) = (x as f64, f64::from(t));
            let (Some(qa), Some(qb)) = (
                project(&aa, &ba, &ca, xf, tf),
                project(&ab, &bb, &cb, xf, tf),
            ) else {
                continue;
            };
            let da = [qa[0] - xf, qa[1] - yf];
            let db = [qb[0] - xf, qb[1] - yf];
            let len = ((db[0] - da[0]).powi(2) + (db[1] - da[1]).powi(2)).sqrt();
            if len.is_nan() || len < 0.5 {
                continue;
            }
            // A tap every 1.5 pixels of motion, bilinear in between.
            let taps = ((len / 1.5) as usize + 2).clamp(2, MAX_TAPS);
            // Tap positions: from `p - da` towards `p - db`, in f32.
            let inv = 1.0 / taps as f32;
            let sx = (xf - da[0]) as f32;
            let sy = (yf - da[1]) as f32;
            let stx = (da[0] - db[0]) as f32 * inv;
            let sty = (da[1] - db[1]) as f32 * inv;
            let (x0, y0) = (sx + 0.5 * stx, sy + 0.5 * sty);
            let (x1, y1) = (x0 + (taps - 1) as f32 * stx, y0 + (taps - 1) as f32 * sty);
            let inside =
                x0.min(x1) >= 0.0 && y0.min(y1) >= 0.0 && x0.max(x1) < wm && y0.max(y1) < hm;
            let mut acc = 0.0f32;
            if inside {
                for j in 0..taps {
                    let (tx, ty) = (x0 + j as f32 * stx, y0 + j as f32 * sty);
                    acc += sample_inside(&radiance, w, tx, ty);
                }
            } else {
                for j in 0..taps {
                    let (tx, ty) = (x0 + j as f32 * stx, y0 + j as f32 * sty);
                    acc += sample_clamped(&radiance, w, h, tx, ty);
                }
            }
            *px = acc / taps as f32;
        }
    })
}

/// Depth along the camera z axis of every pixel, metres (`inf` where the ray hits nothing).
pub(crate) fn depth(world: &World, k: &Intrinsics, pose: &Pose) -> Vec<f32> {
    let pixel_angle = 1.0 / k.fx;
    par_rows(k.width, k.height, &|y, out: &mut [f32]| {
        let rr = row_rays(world, k, pose, y);
        for (x, px) in out.iter_mut().enumerate() {
            let d = rr.d0 + rr.dx * x as f64;
            *px = world
                .cast(
                    &rr.o,
                    &d,
                    x as f32,
                    &rr.objects,
                    &rr.shadows,
                    pixel_angle,
                    false,
                )
                .map_or(f32::INFINITY, |h| h.t as f32);
        }
    })
}

/// Separable Gaussian blur with standard deviation `sigma` pixels, borders clamped.
fn gaussian_blur(img: &mut [f32], w: usize, h: usize, sigma: f64) {
    if sigma.is_nan() || sigma <= 0.0 || w == 0 || h == 0 {
        return;
    }
    let r = (3.0 * sigma).ceil().clamp(1.0, 50.0) as usize;
    let mut kernel: Vec<f32> = (0..=2 * r)
        .map(|i| {
            let x = i as f64 - r as f64;
            (-x * x / (2.0 * sigma * sigma)).exp() as f32
        })
        .collect();
    let sum: f32 = kernel.iter().sum();
    kernel.iter_mut().for_each(|v| *v /= sum);
    let mut tmp = vec![0.0f32; w * h];
    for (y, row) in tmp.chunks_exact_mut(w).enumerate() {
        let src = img.get(y * w..(y + 1) * w).unwrap_or(&[]);
        for (x, out) in row.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (i, kv) in kernel.iter().enumerate() {
                let sx = (x + i).saturating_sub(r).min(w - 1);
                acc += kv * src.get(sx).copied().unwrap_or(0.0);
            }
            *out = acc;
        }
    }
    for (y, row) in img.chunks_exact_mut(w).enumerate() {
        for (x, out) in row.iter_mut().enumerate() {
            let mut acc = 0.0;
            for (i, kv) in kernel.iter().enumerate() {
                let sy = (y + i).saturating_sub(r).min(h - 1);
                acc += kv * tmp.get(sy * w + x).copied().unwrap_or(0.0);
            }
            *out = acc;
        }
    }
}

/// `pose(y)` for `y` in `0..rows`, on all cores.
fn poses(rows: usize, pose: &(dyn Fn(usize) -> Pose + Sync)) -> Vec<Pose> {
    let flat = par_rows(12, rows, &|y, out: &mut [f64]| {
        let p = pose(y);
        for (o, v) in out.iter_mut().zip(p.r.iter().chain(p.o.iter())) {
            *o = *v;
        }
    });
    flat.chunks_exact(12)
        .map(|c| Pose {
            r: Matrix3::from_column_slice(&c[..9]),
            o: Vector3::new(c[9], c[10], c[11]),
        })
        .collect()
}

/// Renders one 8-bit grey image: `pose_at(t)` gives the camera pose at time `t` (seconds);
/// `gain` maps radiance to grey (`255 * gain * radiance`).
pub(crate) fn render(
    world: &World,
    k: &Intrinsics,
    t: f64,
    opts: &RenderOptions,
    gain: f64,
    pose_at: &(dyn Fn(f64) -> Pose + Sync),
) -> Vec<u8> {
    let rolling = opts.readout_s > 0.0;
    let blur = opts.exposure_s > 0.0;
    let rows = if rolling || blur { k.height } else { 1 };
    let row_t = |y: usize| t + opts.readout_s * y as f64 / k.height as f64;
    let mid = poses(rows, &|y| pose_at(row_t(y)));
    let sharp = radiance_depth(world, k, &mid);
    let mut rad = if blur {
        let half = opts.exposure_s / 2.0;
        let start = poses(rows, &|y| pose_at(row_t(y) - half));
        let end = poses(rows, &|y| pose_at(row_t(y) + half));
        motion_blur(k, &sharp, &start, &mid, &end)
    } else {
        sharp.chunks_exact(2).map(|p| p[0]).collect()
    };
    gaussian_blur(&mut rad, k.width, k.height, opts.focus_sigma_px);
    let scale = (255.0 * gain) as f32;
    let sigma = opts.noise_sigma as f32;
    let w = k.width;
    par_rows(w, k.height, &|y, out: &mut [u8]| {
        for (x, px) in out.iter_mut().enumerate() {
            let i = y * w + x;
            let v = rad.get(i).copied().unwrap_or(0.0);
            let n = if sigma > 0.0 {
                sigma * pixel_noise(opts.noise_seed, 0, i as u64)
            } else {
                0.0
            };
            *px = (v * scale + n + 0.5).clamp(0.0, 255.0) as u8;
        }
    })
}
