//! Host side of `shaders/epipolar_ssd.wgsl`: [`aerograsp_fallback::epipolar_ssd`] on the GPU,
//! one invocation per point, with buffers kept between frames.

use crate::fallback::epipolar_ssd::{SsdMatch, SsdParams, SsdPoint};
use crate::fallback::GrayImage;
use crate::gpu::{groups, pack_bytes, shaders, GpuContext};
use crate::stereo::check_pair;
use crate::{Error, Result};

struct Buffers {
    pixels: usize,
    points: usize,
    params: wgpu::Buffer,
    left: wgpu::Buffer,
    right: wgpu::Buffer,
    pts: wgpu::Buffer,
    matches: wgpu::Buffer,
    staging: wgpu::Buffer,
    group: wgpu::BindGroup,
}

/// GPU epipolar matcher. Same inputs and outputs as [`crate::stereo::CpuMatcher`].
pub struct GpuEpipolarSsd {
    ctx: GpuContext,
    pipeline: wgpu::ComputePipeline,
    buffers: Option<Buffers>,
    raw: Vec<SsdMatch>,
}

impl std::fmt::Debug for GpuEpipolarSsd {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuEpipolarSsd")
            .field("adapter", &self.ctx.adapter_name())
            .finish()
    }
}

impl GpuEpipolarSsd {
    /// Compiles the kernel.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        let mut p = ctx.pipeline("epipolar_ssd", shaders::EPIPOLAR_SSD, &["main"])?;
        let pipeline = p
            .pop()
            .ok_or_else(|| Error::Gpu("epipolar_ssd pipeline missing".into()))?;
        Ok(Self {
            ctx: ctx.clone(),
            pipeline,
            buffers: None,
            raw: Vec::new(),
        })
    }

    fn alloc(&self, pixels: usize, points: usize) -> Buffers {
        let ctx = &self.ctx;
        let params = ctx.uniform("ssd params", &<SsdParams as bytemuck::Zeroable>::zeroed());
        let left = ctx.storage("left", pixels.div_ceil(4) as u64 * 4);
        let right = ctx.storage("right", pixels.div_ceil(4) as u64 * 4);
        let pts = ctx.storage("points", points as u64 * 8);
        let size = points as u64 * std::mem::size_of::<SsdMatch>() as u64;
        let matches = ctx.storage("matches", size);
        let staging = ctx.staging("matches staging", size);
        let group = ctx.bind(
            "epipolar_ssd",
            &self.pipeline,
            &[
                (0, &params),
                (1, &left),
                (2, &right),
                (3, &pts),
                (4, &matches),
            ],
        );
        Buffers {
            pixels,
            points,
            params,
            left,
            right,
            pts,
            matches,
            staging,
            group,
        }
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
        check_pair(left, right)?;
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
        let fits =
            matches!(&self.buffers, Some(b) if b.pixels == pixels && b.points >= points.len());
        if !fits {
            // Grow the point capacity in powers of two so that a varying corner count reuses buffers.
            let cap = points.len().next_power_of_two();
            let ctx = self.ctx.clone();
            self.buffers = Some(ctx.scoped("epipolar_ssd buffers", || self.alloc(pixels, cap))?);
        }
        let b = self
            .buffers
            .as_ref()
            .ok_or_else(|| Error::Gpu("buffers missing".into()))?;
        let q = self.ctx.queue();
        q.write_buffer(&b.params, 0, bytemuck::bytes_of(kp));
        q.write_buffer(&b.left, 0, bytemuck::cast_slice(&pack_bytes(left.data())));
        q.write_buffer(&b.right, 0, bytemuck::cast_slice(&pack_bytes(right.data())));
        q.write_buffer(&b.pts, 0, bytemuck::cast_slice(points));
        let n = u32::try_from(points.len())
            .map_err(|_| Error::param("points", "too many".to_string()))?;
        self.ctx.dispatch(
            "epipolar_ssd",
            &[(&self.pipeline, &b.group, [groups(n, 64), 1, 1])],
        )?;
        let size = points.len() as u64 * std::mem::size_of::<SsdMatch>() as u64;
        let bytes = self.ctx.read(&b.matches, &b.staging, size)?;
        self.raw = bytemuck::pod_collect_to_vec(&bytes);
        Ok(&self.raw)
    }
}
