//! Host side of `shaders/shi_tomasi.wgsl`: the four passes of
//! [`aerograsp_fallback::shi_tomasi`] on the GPU, with buffers kept between frames of one size.

use crate::corners::{check_mask, Corner, CornerParams};
use crate::fallback::shi_tomasi::{self as st, Candidate, ShiTomasiParams};
use crate::fallback::GrayImage;
use crate::gpu::{groups, pack_bytes, shaders, GpuContext};
use crate::{Error, Result};

const ENTRIES: [&str; 4] = [
    "gradients",
    "box_vertical",
    "box_horizontal_score",
    "select_candidates",
];

struct Buffers {
    width: u32,
    height: u32,
    params: wgpu::Buffer,
    img: wgpu::Buffer,
    cov: wgpu::Buffer,
    vsum: wgpu::Buffer,
    mask: wgpu::Buffer,
    scores: wgpu::Buffer,
    state: wgpu::Buffer,
    candidates: wgpu::Buffer,
    staging: wgpu::Buffer,
    groups: [wgpu::BindGroup; 4],
}

/// GPU Shi–Tomasi detector. Same inputs and outputs as [`crate::corners::CpuShiTomasi`].
pub struct GpuShiTomasi {
    ctx: GpuContext,
    pipelines: Vec<wgpu::ComputePipeline>,
    buffers: Option<Buffers>,
}

impl std::fmt::Debug for GpuShiTomasi {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuShiTomasi")
            .field("adapter", &self.ctx.adapter_name())
            .finish()
    }
}

impl GpuShiTomasi {
    /// Compiles the kernel's pipelines.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        let pipelines = ctx.pipeline("shi_tomasi", shaders::SHI_TOMASI, &ENTRIES)?;
        Ok(Self {
            ctx: ctx.clone(),
            pipelines,
            buffers: None,
        })
    }

    fn alloc(ctx: &GpuContext, p: &[wgpu::ComputePipeline], width: u32, height: u32) -> Buffers {
        let n = u64::from(width) * u64::from(height);
        let zero = ShiTomasiParams {
            width,
            height,
            ..bytemuck::Zeroable::zeroed()
        };
        let params = ctx.uniform("shi_tomasi params", &zero);
        let img = ctx.storage("image", n.div_ceil(4) * 4);
        let cov = ctx.storage("cov", n * 16);
        let vsum = ctx.storage("vsum", n * 16);
        let mask = ctx.storage("mask", n.div_ceil(4) * 4);
        let scores = ctx.storage("scores", n * 4);
        let state = ctx.storage("state", 8);
        let candidates = ctx.storage("candidates", n * 8);
        let staging = ctx.staging("staging", n * 16);
        let groups = [
            ctx.bind("gradients", &p[0], &[(0, &params), (1, &img), (2, &cov)]),
            ctx.bind(
                "box_vertical",
                &p[1],
                &[(0, &params), (2, &cov), (3, &vsum)],
            ),
            ctx.bind(
                "box_horizontal_score",
                &p[2],
                &[
                    (0, &params),
                    (3, &vsum),
                    (4, &mask),
                    (5, &scores),
                    (6, &state),
                ],
            ),
            ctx.bind(
                "select_candidates",
                &p[3],
                &[
                    (0, &params),
                    (4, &mask),
                    (5, &scores),
                    (6, &state),
                    (7, &candidates),
                ],
            ),
        ];
        Buffers {
            width,
            height,
            params,
            img,
            cov,
            vsum,
            mask,
            scores,
            state,
            candidates,
            staging,
            groups,
        }
    }

    /// Runs the four passes on `img` and returns the maximum score and the candidates in the
    /// order the GPU appended them. `mask` must be `Some` exactly when `p.use_mask == 1`.
    pub fn candidates(
        &mut self,
        p: &ShiTomasiParams,
        img: &[u8],
        mask: Option<&[u8]>,
    ) -> Result<(u32, Vec<Candidate>)> {
        p.validate()?;
        let n = p.len();
        if img.len() != n
            || mask.is_some_and(|m| m.len() != n)
            || mask.is_some() != (p.use_mask != 0)
        {
            return Err(Error::param(
                "image",
                format!(
                    "buffers do not match {}x{} (mask: {})",
                    p.width, p.height, p.use_mask
                ),
            ));
        }
        let ctx = self.ctx.clone();
        if !matches!(&self.buffers, Some(b) if b.width == p.width && b.height == p.height) {
            self.buffers = Some(ctx.scoped("shi_tomasi buffers", || {
                Self::alloc(&ctx, &self.pipelines, p.width, p.height)
            })?);
        }
        let b = self
            .buffers
            .as_ref()
            .ok_or_else(|| Error::Gpu("buffers missing".into()))?;
        ctx.queue()
            .write_buffer(&b.params, 0, bytemuck::bytes_of(p));
        ctx.queue()
            .write_buffer(&b.img, 0, bytemuck::cast_slice(&pack_bytes(img)));
        if let Some(m) = mask {
            ctx.queue()
                .write_buffer(&b.mask, 0, bytemuck::cast_slice(&pack_bytes(m)));
        }
        ctx.queue()
            .write_buffer(&b.state, 0, bytemuck::cast_slice(&[0u32, 0u32]));
        let wg = [groups(p.width, 16), groups(p.height, 16), 1];
        let passes: Vec<_> = self
            .pipelines
            .iter()
            .zip(&b.groups)
            .map(|(pl, g)| (pl, g, wg))
            .collect();
        ctx.dispatch("shi_tomasi", &passes)?;
        let state: Vec<u32> = bytemuck::pod_collect_to_vec(&ctx.read(&b.state, &b.staging, 8)?);
        let (max, count) = (state[0], state[1]);
        if count > p.max_candidates {
            return Err(Error::Gpu(format!(
                "{count} candidates overflow the buffer of {}",
                p.max_candidates
            )));
        }
        let bytes = ctx.read(&b.candidates, &b.staging, u64::from(count) * 8)?;
        Ok((max, bytemuck::pod_collect_to_vec(&bytes)))
    }

    /// Corners of `img`, strongest first; the same list as the CPU detector returns.
    pub fn detect(
        &mut self,
        img: &GrayImage,
        mask: Option<&GrayImage>,
        params: &CornerParams,
    ) -> Result<Vec<Corner>> {
        check_mask(img, mask)?;
        let p = params.kernel_params(img.width(), img.height(), mask.is_some())?;
        let (_, mut cands) = self.candidates(&p, img.data(), mask.map(|m| m.data()))?;
        Ok(st::order_and_space(
            img.width(),
            img.height(),
            &mut cands,
            params.min_distance,
            params.max_corners,
        ))
    }

    fn read_back<T: bytemuck::Pod>(
        &self,
        pick: impl Fn(&Buffers) -> &wgpu::Buffer,
        elem: u64,
    ) -> Result<Vec<T>> {
        let b = self
            .buffers
            .as_ref()
            .ok_or_else(|| Error::Gpu("no detection has run yet".into()))?;
        let n = u64::from(b.width) * u64::from(b.height);
        let bytes = self.ctx.read(pick(b), &b.staging, n * elem)?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    /// Gradient products of the last run (`[Ix², Ix·Iy, Iy², 0]` per pixel), for parity tests.
    pub fn read_gradients(&self) -> Result<Vec<[i32; 4]>> {
        self.read_back(|b| &b.cov, 16)
    }

    /// Vertical window sums of the last run, for parity tests.
    pub fn read_window_sums(&self) -> Result<Vec<[i32; 4]>> {
        self.read_back(|b| &b.vsum, 16)
    }

    /// Score map of the last run, for parity tests.
    pub fn read_scores(&self) -> Result<Vec<u32>> {
        self.read_back(|b| &b.scores, 4)
    }
}
