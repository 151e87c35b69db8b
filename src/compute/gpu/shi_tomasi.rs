//! Host side of `shaders/shi_tomasi.wgsl`: the four passes of
//! [`aerograsp_fallback::shi_tomasi`] on the GPU, with buffers kept between frames of one size.
//! Block sizes up to [`st::TILED_MAX_BLOCK`] (the default 5 among them) compute the scores in
//! one fused pass over tiles in workgroup memory (`scores_tiled`) instead of the first three.

use crate::compute::gpu::{groups, pack_bytes, shaders, Copy, CountedResults, GpuContext, Kernel};
use crate::fallback::shi_tomasi::{self as st, Candidate, ShiTomasiParams};
use crate::fallback::KernelError;
use crate::{Error, Result};

const KERNEL: &str = "shi_tomasi";
const ENTRIES: [&str; 5] = [
    "gradients",
    "box_vertical",
    "box_horizontal_score",
    "select_candidates",
    "scores_tiled",
];

/// One band of rows: its parameters and bind groups.
#[derive(Debug)]
struct Band {
    params: ShiTomasiParams,
    groups: [wgpu::BindGroup; 5],
}

#[derive(Debug)]
struct Buffers {
    width: u32,
    height: u32,
    block_size: u32,
    /// Scores through `scores_tiled`: the gradient and window-sum buffers are not used and
    /// take 16 bytes each instead of 16 bytes per pixel.
    tiled: bool,
    img: wgpu::Buffer,
    cov: wgpu::Buffer,
    vsum: wgpu::Buffer,
    mask: wgpu::Buffer,
    scores: wgpu::Buffer,
    state: wgpu::Buffer,
    candidates: wgpu::Buffer,
    staging: wgpu::Buffer,
    uniforms: Vec<wgpu::Buffer>,
    bands: Vec<Band>,
}

/// GPU Shi–Tomasi detector: the four passes of [`aerograsp_fallback::shi_tomasi`], the same
/// maximum and candidate set as [`aerograsp_fallback::shi_tomasi::candidates`].
///
/// Images whose per-pixel buffers do not fit one storage binding are processed in bands of
/// rows (each with the gradient rows its windows reach); the result does not depend on the
/// split.
#[derive(Debug)]
pub struct GpuShiTomasi {
    k: Kernel,
    buffers: Option<Buffers>,
    /// A band's candidates, read back with the state.
    candidates: CountedResults,
    /// Fuse the first three passes into `scores_tiled` where the block size allows.
    tiled: bool,
}

/// Bands `(y0, y1)` of at most `rows` rows covering `0..height`.
fn split_rows(height: u32, rows: u32) -> Vec<(u32, u32)> {
    (0..height.div_ceil(rows))
        .map(|b| (b * rows, ((b + 1) * rows).min(height)))
        .collect()
}

impl GpuShiTomasi {
    /// Compiles the kernel's pipelines.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        Ok(Self {
            k: Kernel::new(ctx, KERNEL, shaders::SHI_TOMASI, &ENTRIES)?,
            buffers: None,
            candidates: CountedResults::default(),
            tiled: true,
        })
    }

    /// Computes the scores through the three passes (`false`) or, for block sizes up to
    /// [`st::TILED_MAX_BLOCK`], the fused tiles (`true`, the default). The results are the
    /// same; the passes leave their intermediate buffers for [`Self::read_gradients`].
    pub fn set_tiled(&mut self, tiled: bool) {
        self.tiled = tiled;
    }

    /// The bands of a `width` x `height` image with windows of `block_size`: as many rows as the
    /// gradient, window-sum and candidate buffers of one band allow in one binding.
    fn plan(&self, width: u32, height: u32, block_size: u32) -> Result<Vec<(u32, u32)>> {
        let ctx = &self.k.ctx;
        let n = u64::from(width) * u64::from(height);
        ctx.check_binding(KERNEL, "image", n.div_ceil(4) * 4)?;
        ctx.check_binding(KERNEL, "score map", n * 4)?;
        let row = u64::from(width) * 16;
        let reach = u64::from(block_size - 1);
        ctx.check_groups(KERNEL, "workgroups per image row", groups(width, 16))?;
        // Rows per band: as many as one binding holds, and 16 per workgroup of a dispatch.
        let per_dispatch = u64::from(ctx.limits().max_groups) * 16;
        let rows = (ctx.limits().max_alloc() / row)
            .min(per_dispatch)
            .saturating_sub(reach);
        if rows == 0 {
            return Err(ctx.limit_error(KERNEL, "one band of gradients", (1 + reach) * row));
        }
        let rows = rows.min(u64::from(height)) as u32;
        let bands = split_rows(height, rows);
        // The exact rows each band's windows reach must fit the gradient buffer.
        for &(y0, y1) in &bands {
            let (c0, c1) = st::cov_window(height, block_size, y0, y1);
            ctx.check_binding(KERNEL, "a band of gradients", u64::from(c1 - c0) * row)?;
        }
        Ok(bands)
    }

    fn alloc(&self, p: &ShiTomasiParams, bands: &[(u32, u32)], tiled: bool) -> Buffers {
        let ctx = &self.k.ctx;
        let (width, height) = (p.width, p.height);
        let w = u64::from(width);
        let n = w * u64::from(height);
        let windows: Vec<(u32, u32)> = bands
            .iter()
            .map(|&(y0, y1)| st::cov_window(height, p.block_size, y0, y1))
            .collect();
        let band_rows = bands.iter().map(|b| b.1 - b.0).max().unwrap_or(0);
        let cov_rows = windows.iter().map(|c| c.1 - c.0).max().unwrap_or(0);
        let img = ctx.storage("image", n.div_ceil(4) * 4);
        let per_pixel = |rows: u32| if tiled { 16 } else { u64::from(rows) * w * 16 };
        let cov = ctx.storage("cov", per_pixel(cov_rows));
        let vsum = ctx.storage("vsum", per_pixel(band_rows));
        let mask = ctx.storage("mask", n.div_ceil(4) * 4);
        let scores = ctx.storage("scores", n * 4);
        let state = ctx.storage("state", 8);
        let candidates = ctx.storage("candidates", u64::from(band_rows) * w * 8);
        // The state, then (a prefix of) a band's candidates: read back together.
        let staging = CountedResults::staging(ctx, "staging", &state, &candidates);
        let mut uniforms = Vec::new();
        let mut out = Vec::new();
        for (&(y0, y1), &(c0, c1)) in bands.iter().zip(&windows) {
            let params = ShiTomasiParams {
                max_candidates: (y1 - y0) * width,
                band_y0: y0,
                band_y1: y1,
                cov_y0: c0,
                cov_y1: c1,
                // The whole score map is on the GPU.
                scores_y0: 0,
                ..*p
            };
            let u = ctx.uniform("shi_tomasi params", &params);
            let groups = [
                self.k.bind(0, &[(0, &u), (1, &img), (2, &cov)]),
                self.k.bind(1, &[(0, &u), (2, &cov), (3, &vsum)]),
                self.k.bind(
                    2,
                    &[(0, &u), (3, &vsum), (4, &mask), (5, &scores), (6, &state)],
                ),
                self.k.bind(
                    3,
                    &[
                        (0, &u),
                        (4, &mask),
                        (5, &scores),
                        (6, &state),
                        (7, &candidates),
                    ],
                ),
                self.k.bind(
                    4,
                    &[(0, &u), (1, &img), (4, &mask), (5, &scores), (6, &state)],
                ),
            ];
            uniforms.push(u);
            out.push(Band { params, groups });
        }
        Buffers {
            width,
            height,
            block_size: p.block_size,
            tiled,
            img,
            cov,
            vsum,
            mask,
            scores,
            state,
            candidates,
            staging,
            uniforms,
            bands: out,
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
        let ctx = self.k.ctx.clone();
        let tiled = self.tiled && p.block_size <= st::TILED_MAX_BLOCK;
        let same = |b: &Buffers| {
            (b.width, b.height, b.block_size, b.tiled) == (p.width, p.height, p.block_size, tiled)
        };
        if !matches!(&self.buffers, Some(b) if same(b)) {
            let bands = self.plan(p.width, p.height, p.block_size)?;
            self.buffers = Some(ctx.scoped("shi_tomasi buffers", || self.alloc(p, &bands, tiled))?);
        }
        let b = self
            .buffers
            .as_ref()
            .ok_or_else(|| Error::Gpu("buffers missing".into()))?;
        let q = ctx.queue();
        // Every band's parameters: this call's, with the band's rows.
        for (u, band) in b.uniforms.iter().zip(&b.bands) {
            let bp = ShiTomasiParams {
                max_candidates: band.params.max_candidates,
                band_y0: band.params.band_y0,
                band_y1: band.params.band_y1,
                cov_y0: band.params.cov_y0,
                cov_y1: band.params.cov_y1,
                scores_y0: 0,
                ..*p
            };
            q.write_buffer(u, 0, bytemuck::bytes_of(&bp));
        }
        q.write_buffer(&b.img, 0, bytemuck::cast_slice(&pack_bytes(img)));
        if let Some(m) = mask {
            q.write_buffer(&b.mask, 0, bytemuck::cast_slice(&pack_bytes(m)));
        }
        q.write_buffer(&b.state, 0, bytemuck::cast_slice(&[0u32, 0u32]));
        // Scores and the maximum for every band, then the candidates band by band. One band
        // (an image that fits the bindings) is one submit and, mostly, one readback: all four
        // passes, then the state and a guess of the candidates.
        let wg = |rows: u32| [groups(p.width, 16), groups(rows, 16), 1];
        let pl = &self.k.entries;
        let mut scores = Vec::new();
        for band in &b.bands {
            let bp = &band.params;
            if tiled {
                scores.push((&pl[4], &band.groups[4], wg(bp.band_y1 - bp.band_y0)));
            } else {
                scores.push((&pl[0], &band.groups[0], wg(bp.cov_y1 - bp.cov_y0)));
                scores.push((&pl[1], &band.groups[1], wg(bp.band_y1 - bp.band_y0)));
                scores.push((&pl[2], &band.groups[2], wg(bp.band_y1 - bp.band_y0)));
            }
        }
        let one_band = b.bands.len() == 1;
        if !one_band {
            ctx.dispatch(KERNEL, &scores)?;
        }
        let mut max = 0;
        let mut out = Vec::new();
        for band in &b.bands {
            let bp = &band.params;
            q.write_buffer(&b.state, 4, bytemuck::bytes_of(&0u32));
            let select = (&pl[3], &band.groups[3], wg(bp.band_y1 - bp.band_y0));
            let mut passes = if one_band { scores.clone() } else { Vec::new() };
            passes.push(select);
            let guess = self.candidates.guess_bytes(8);
            let mut back = ctx.run_and_read(
                KERNEL,
                &passes,
                &b.staging,
                &[
                    Copy::new(&b.state, 0, 8),
                    Copy::new(&b.candidates, 0, guess),
                ],
            )?;
            let state: Vec<u32> = bytemuck::pod_collect_to_vec(&back[0]);
            let count;
            (max, count) = (state[0], state[1]);
            if count > bp.max_candidates {
                return Err(Error::Gpu(format!(
                    "{count} candidates overflow the band buffer of {}",
                    bp.max_candidates
                )));
            }
            let prefix = std::mem::take(&mut back[1]);
            let bytes = self.candidates.finish(
                &ctx,
                u64::from(count),
                8,
                prefix,
                &b.candidates,
                &b.staging,
            )?;
            out.extend(bytemuck::pod_collect_to_vec::<u8, Candidate>(&bytes));
        }
        // The CPU's refusal, for the same count.
        if out.len() > p.max_candidates as usize {
            return Err(KernelError::OutOfRange {
                name: "candidates",
                value: out.len() as i64,
                range: "0..=max_candidates",
            }
            .into());
        }
        Ok((max, out))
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
        let staging = self.k.ctx.staging("read back", n * elem);
        let bytes = self.k.ctx.read(pick(b), &staging, n * elem)?;
        Ok(bytemuck::pod_collect_to_vec(&bytes))
    }

    /// Bands of rows `(first, end)` of the last run: one when the image fits one binding.
    pub fn bands(&self) -> Vec<(u32, u32)> {
        self.buffers.as_ref().map_or_else(Vec::new, |b| {
            b.bands
                .iter()
                .map(|band| (band.params.band_y0, band.params.band_y1))
                .collect()
        })
    }

    fn one_band(&self) -> Result<()> {
        // The buffers of the last run say how it computed its scores.
        if self.buffers.as_ref().is_some_and(|b| b.tiled) {
            return Err(Error::Gpu(
                "the last run computed its scores tiled, without gradient or window-sum buffers \
                 (set_tiled(false) runs the passes)"
                    .into(),
            ));
        }
        match self.bands().len() {
            1 => Ok(()),
            n => Err(Error::Gpu(format!(
                "intermediate buffers hold one band of rows, the last run had {n}"
            ))),
        }
    }

    /// Gradient products of the last run (`[Ix², Ix·Iy, Iy², 0]` per pixel), for parity tests;
    /// only when it ran as one band.
    pub fn read_gradients(&self) -> Result<Vec<[i32; 4]>> {
        self.one_band()?;
        self.read_back(|b| &b.cov, 16)
    }

    /// Vertical window sums of the last run, for parity tests; only when it ran as one band.
    pub fn read_window_sums(&self) -> Result<Vec<[i32; 4]>> {
        self.one_band()?;
        self.read_back(|b| &b.vsum, 16)
    }

    /// Score map of the last run, for parity tests.
    pub fn read_scores(&self) -> Result<Vec<u32>> {
        self.read_back(|b| &b.scores, 4)
    }
}
