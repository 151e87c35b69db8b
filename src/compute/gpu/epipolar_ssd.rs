//! Host side of `shaders/epipolar_ssd.wgsl`: [`aerograsp_fallback::epipolar_ssd`] on the GPU,
//! its four passes in one submission per chunk of points, with buffers kept between frames.
//!
//! The points are processed in chunks small enough that a chunk's cost rows
//! (`points × disparities × 4` bytes) fit one storage binding and its points one dispatch
//! dimension; usually the whole frame is one chunk.

use crate::compute::gpu::{groups, pack_bytes, shaders, GpuContext, Kernel};
use crate::fallback::epipolar_ssd::{self as es, SsdMatch, SsdParams, SsdPoint};
use crate::fallback::GrayImage;
use crate::{Error, Result};

const KERNEL: &str = "epipolar_ssd";
const ENTRIES: [&str; 4] = [
    "costs_forward",
    "select_forward",
    "costs_backward",
    "select_backward",
];
const MATCH_BYTES: u64 = std::mem::size_of::<SsdMatch>() as u64;

#[derive(Debug)]
struct Buffers {
    pixels: usize,
    /// Points per chunk.
    chunk: usize,
    /// Disparities per cost row.
    disparities: usize,
    params: wgpu::Buffer,
    left: wgpu::Buffer,
    right: wgpu::Buffer,
    pts: wgpu::Buffer,
    matches: wgpu::Buffer,
    staging: wgpu::Buffer,
    groups: [wgpu::BindGroup; 4],
}

/// GPU epipolar matcher: the four passes of [`aerograsp_fallback::epipolar_ssd`], the same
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

    /// Points per chunk for `points` points and rows of `disparities` costs: as many as one
    /// binding and one dispatch dimension hold.
    fn chunk_size(&self, points: usize, disparities: usize) -> Result<usize> {
        let l = self.k.ctx.limits();
        let row = disparities as u64 * 4;
        let fit = (l.max_alloc() / row)
            .min(l.max_alloc() / MATCH_BYTES)
            .min(u64::from(l.max_groups));
        if fit == 0 {
            return Err(self.k.ctx.limit_error(KERNEL, "one cost row", row));
        }
        self.k.ctx.check_groups(
            KERNEL,
            "workgroups per cost row",
            groups(disparities as u32, 64),
        )?;
        Ok((points as u64).min(fit) as usize)
    }

    fn alloc(&self, pixels: usize, chunk: usize, disparities: usize) -> Result<Buffers> {
        let ctx = &self.k.ctx;
        let image_bytes = pixels.div_ceil(4) as u64 * 4;
        ctx.check_binding(KERNEL, "an image", image_bytes)?;
        let params = ctx.uniform("ssd params", &<SsdParams as bytemuck::Zeroable>::zeroed());
        let left = ctx.storage("left", image_bytes);
        let right = ctx.storage("right", image_bytes);
        let pts = ctx.storage("points", chunk as u64 * 8);
        let matches = ctx.storage("matches", chunk as u64 * MATCH_BYTES);
        let costs = ctx.storage("costs", chunk as u64 * disparities as u64 * 4);
        let staging = ctx.staging("matches staging", chunk as u64 * MATCH_BYTES);
        let groups = [
            self.k.bind(
                0,
                &[
                    (0, &params),
                    (1, &left),
                    (2, &right),
                    (3, &pts),
                    (5, &costs),
                ],
            ),
            self.k
                .bind(1, &[(0, &params), (3, &pts), (4, &matches), (5, &costs)]),
            self.k.bind(
                2,
                &[
                    (0, &params),
                    (1, &left),
                    (2, &right),
                    (3, &pts),
                    (4, &matches),
                    (5, &costs),
                ],
            ),
            self.k
                .bind(3, &[(0, &params), (3, &pts), (4, &matches), (5, &costs)]),
        ];
        Ok(Buffers {
            pixels,
            chunk,
            disparities,
            params,
            left,
            right,
            pts,
            matches,
            staging,
            groups,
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
        let disparities = es::num_disparities(kp);
        let chunk = self.chunk_size(points.len(), disparities)?;
        let fits = matches!(&self.buffers, Some(b) if b.pixels == pixels
            && b.chunk >= chunk && b.disparities == disparities);
        if !fits {
            // Grow the chunk in powers of two so that a varying corner count reuses buffers.
            let cap = chunk
                .next_power_of_two()
                .min(self.chunk_size(usize::MAX, disparities)?);
            let ctx = self.k.ctx.clone();
            self.buffers = Some(ctx.scoped("epipolar_ssd buffers", || {
                self.alloc(pixels, cap.max(chunk), disparities)
            })??);
        }
        let b = self
            .buffers
            .as_ref()
            .ok_or_else(|| Error::Gpu("buffers missing".into()))?;
        let q = self.k.ctx.queue();
        q.write_buffer(&b.left, 0, bytemuck::cast_slice(&pack_bytes(left.data())));
        q.write_buffer(&b.right, 0, bytemuck::cast_slice(&pack_bytes(right.data())));
        let row_groups = groups(disparities as u32, 64);
        for part in points.chunks(chunk) {
            // `chunk` fits in one dispatch dimension, hence in u32.
            let n = part.len() as u32;
            let p = SsdParams {
                num_points: n,
                ..*kp
            };
            q.write_buffer(&b.params, 0, bytemuck::bytes_of(&p));
            q.write_buffer(&b.pts, 0, bytemuck::cast_slice(part));
            let per_point = self.k.ctx.groups_1d(n)?;
            let sizes = [[row_groups, n, 1], per_point, [row_groups, n, 1], per_point];
            let passes: Vec<_> = self
                .k
                .entries
                .iter()
                .zip(&b.groups)
                .zip(sizes)
                .take(if kp.lr_check != 0 { 4 } else { 2 })
                .map(|((pl, g), s)| (pl, g, s))
                .collect();
            self.k.dispatch(&passes)?;
            let bytes = self
                .k
                .ctx
                .read(&b.matches, &b.staging, u64::from(n) * MATCH_BYTES)?;
            self.raw
                .extend(bytemuck::pod_collect_to_vec::<u8, SsdMatch>(&bytes));
        }
        Ok(&self.raw)
    }
}
