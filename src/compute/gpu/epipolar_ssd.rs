//! Host side of `shaders/epipolar_ssd.wgsl`: [`aerograsp_fallback::epipolar_ssd`] on the GPU,
//! one workgroup per point (its template and cost row in workgroup memory), one dispatch and
//! one readback per chunk of points, with buffers kept between frames.
//!
//! A chunk holds as many points as one binding of results and a two-dimensional dispatch of
//! workgroups allow; usually the whole frame is one chunk.

use crate::compute::gpu::{pack_bytes, shaders, Copy, GpuContext, Kernel};
use crate::fallback::epipolar_ssd::{SsdMatch, SsdParams, SsdPoint};
use crate::fallback::GrayImage;
use crate::{Error, Result};

const KERNEL: &str = "epipolar_ssd";
const ENTRIES: [&str; 1] = ["match_points"];
const MATCH_BYTES: u64 = std::mem::size_of::<SsdMatch>() as u64;

#[derive(Debug)]
struct Buffers {
    pixels: usize,
    /// Points per chunk.
    chunk: usize,
    params: wgpu::Buffer,
    left: wgpu::Buffer,
    right: wgpu::Buffer,
    pts: wgpu::Buffer,
    matches: wgpu::Buffer,
    staging: wgpu::Buffer,
    group: wgpu::BindGroup,
}

/// GPU epipolar matcher: [`aerograsp_fallback::epipolar_ssd::match_point`] in one workgroup per
/// point, the same
/// results as [`aerograsp_fallback::epipolar_ssd::epipolar_ssd`].
#[derive(Debug)]
pub struct GpuEpipolarSsd {
    k: Kernel,
    buffers: Option<Buffers>,
    raw: Vec<SsdMatch>,
}

impl GpuEpipolarSsd {
    /// Compiles the kernel.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        Ok(Self {
            k: Kernel::new(ctx, KERNEL, shaders::EPIPOLAR_SSD, &ENTRIES)?,
            buffers: None,
            raw: Vec::new(),
        })
    }

    /// Points per chunk for `points` points: as many as one binding of results and one
    /// dispatch folded into two dimensions (`max_groups²` workgroups) hold.
    fn chunk_size(&self, points: usize) -> usize {
        let l = self.k.ctx.limits();
        let fit = (l.max_alloc() / MATCH_BYTES)
            .min(u64::from(l.max_groups) * u64::from(l.max_groups))
            .max(1);
        (points as u64).min(fit) as usize
    }

    fn alloc(&self, pixels: usize, chunk: usize) -> Result<Buffers> {
        let ctx = &self.k.ctx;
        let image_bytes = pixels.div_ceil(4) as u64 * 4;
        ctx.check_binding(KERNEL, "an image", image_bytes)?;
        let params = ctx.uniform("ssd params", &<SsdParams as bytemuck::Zeroable>::zeroed());
        let left = ctx.storage("left", image_bytes);
        let right = ctx.storage("right", image_bytes);
        let pts = ctx.storage("points", chunk as u64 * 8);
        let matches = ctx.storage("matches", chunk as u64 * MATCH_BYTES);
        let staging = ctx.staging("matches staging", chunk as u64 * MATCH_BYTES);
        let group = self.k.bind(
            0,
            &[
                (0, &params),
                (1, &left),
                (2, &right),
                (3, &pts),
                (4, &matches),
            ],
        );
        Ok(Buffers {
            pixels,
            chunk,
            params,
            left,
            right,
            pts,
            matches,
            staging,
            group,
        })
    }

    /// Raw integer results of `points` on a rectified pair, one per point, bit-identical to the
    /// CPU port's.
    pub fn match_raw(
        &mut self,
        left: &GrayImage,
        right: &GrayImage,
        points: &[SsdPoint],
        kp: &SsdParams,
    ) -> Result<&[SsdMatch]> {
        if (left.width(), left.height()) != (right.width(), right.height()) {
            return Err(Error::size_mismatch(
                (left.width(), left.height()),
                (right.width(), right.height()),
            ));
        }
        kp.validate()?;
        let pixels = left.data().len();
        if kp.num_points as usize != points.len()
            || (kp.width as usize * kp.height as usize) != pixels
        {
            return Err(Error::param(
                "points",
                "parameters do not match the inputs".to_string(),
            ));
        }
        self.raw.clear();
        if points.is_empty() {
            return Ok(&self.raw);
        }
        let chunk = self.chunk_size(points.len());
        let fits = matches!(&self.buffers, Some(b) if b.pixels == pixels && b.chunk >= chunk);
        if !fits {
            // Grow the chunk in powers of two so that a varying corner count reuses buffers.
            let cap = chunk.next_power_of_two().min(self.chunk_size(usize::MAX));
            let ctx = self.k.ctx.clone();
            self.buffers = Some(ctx.scoped("epipolar_ssd buffers", || {
                self.alloc(pixels, cap.max(chunk))
            })??);
        }
        let b = self
            .buffers
            .as_ref()
            .ok_or_else(|| Error::Gpu("buffers missing".into()))?;
        let q = self.k.ctx.queue();
        q.write_buffer(&b.left, 0, bytemuck::cast_slice(&pack_bytes(left.data())));
        q.write_buffer(&b.right, 0, bytemuck::cast_slice(&pack_bytes(right.data())));
        for part in points.chunks(chunk) {
            // A chunk has at most max_groups² points, hence fits in u32.
            let n = part.len() as u32;
            let p = SsdParams {
                num_points: n,
                ..*kp
            };
            q.write_buffer(&b.params, 0, bytemuck::bytes_of(&p));
            q.write_buffer(&b.pts, 0, bytemuck::cast_slice(part));
            // One workgroup per point.
            let size = self.k.ctx.fold_groups(n)?;
            let bytes = self.k.run_and_read(
                &[(&self.k.entries[0], &b.group, size)],
                &b.staging,
                &[Copy::new(&b.matches, 0, u64::from(n) * MATCH_BYTES)],
            )?;
            for part in &bytes {
                self.raw
                    .extend(bytemuck::pod_collect_to_vec::<u8, SsdMatch>(part));
            }
        }
        Ok(&self.raw)
    }
}
