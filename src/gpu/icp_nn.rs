//! Host side of `shaders/icp_nn.wgsl`: [`aerograsp_fallback::icp_nn`] on the GPU. The map grid
//! and the source cloud are uploaded once per [`GpuIcpNn::set_clouds`]; each ICP iteration then
//! uploads only the 3x4 transform and reads back the correspondences.

use crate::fallback::icp_nn::{IcpNnParams, MapGrid, NO_MATCH};
use crate::gpu::{groups_1d, shaders, GpuContext};
use crate::{Error, Result};

struct Buffers {
    num_source: usize,
    params: wgpu::Buffer,
    out: wgpu::Buffer,
    staging: wgpu::Buffer,
    group: wgpu::BindGroup,
}

/// GPU correspondence search. Same output as [`aerograsp_fallback::icp_nn::icp_nn`] up to the
/// near-ties described there.
pub struct GpuIcpNn {
    ctx: GpuContext,
    pipeline: wgpu::ComputePipeline,
    buffers: Option<Buffers>,
}

impl std::fmt::Debug for GpuIcpNn {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuIcpNn")
            .field("adapter", &self.ctx.adapter_name())
            .finish()
    }
}

impl GpuIcpNn {
    /// Compiles the kernel.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        let mut p = ctx.pipeline("icp_nn", shaders::ICP_NN, &["main"])?;
        let pipeline = p
            .pop()
            .ok_or_else(|| Error::Gpu("icp_nn pipeline missing".into()))?;
        Ok(Self {
            ctx: ctx.clone(),
            pipeline,
            buffers: None,
        })
    }

    /// Uploads the map grid and the source cloud for the iterations that follow.
    pub fn set_clouds(&mut self, grid: &MapGrid, source: &[[f32; 3]]) -> Result<()> {
        let ctx = self.ctx.clone();
        let b = ctx.scoped("icp_nn buffers", || {
            let params = ctx.uniform(
                "icp_nn params",
                &<IcpNnParams as bytemuck::Zeroable>::zeroed(),
            );
            let src = ctx.storage("icp source", source.len() as u64 * 12);
            let map = ctx.storage("icp map", grid.points.len() as u64 * 16);
            let starts = ctx.storage("icp cells", grid.cell_start.len() as u64 * 4);
            let out = ctx.storage("icp matches", source.len() as u64 * 8);
            let staging = ctx.staging("icp staging", source.len() as u64 * 8);
            ctx.queue()
                .write_buffer(&src, 0, bytemuck::cast_slice(source));
            ctx.queue()
                .write_buffer(&map, 0, bytemuck::cast_slice(&grid.points));
            ctx.queue()
                .write_buffer(&starts, 0, bytemuck::cast_slice(&grid.cell_start));
            let group = ctx.bind(
                "icp_nn",
                &self.pipeline,
                &[(0, &params), (1, &src), (2, &map), (3, &starts), (4, &out)],
            );
            Buffers {
                num_source: source.len(),
                params,
                out,
                staging,
                group,
            }
        })?;
        self.buffers = Some(b);
        Ok(())
    }

    /// Correspondences for the uploaded clouds with parameters `p` (its transform changes per
    /// iteration): `(map index or NO_MATCH, d²)` per source point.
    pub fn correspondences(&mut self, p: &IcpNnParams, out: &mut Vec<(u32, f32)>) -> Result<()> {
        let b = self
            .buffers
            .as_ref()
            .ok_or_else(|| Error::Gpu("icp_nn: set_clouds was not called".into()))?;
        if p.num_source as usize != b.num_source {
            return Err(Error::param(
                "source",
                format!("{} points, {} uploaded", p.num_source, b.num_source),
            ));
        }
        out.clear();
        if b.num_source == 0 {
            return Ok(());
        }
        self.ctx
            .queue()
            .write_buffer(&b.params, 0, bytemuck::bytes_of(p));
        self.ctx.dispatch(
            "icp_nn",
            &[(&self.pipeline, &b.group, groups_1d(p.num_source))],
        )?;
        let raw: Vec<[u32; 2]> = bytemuck::pod_collect_to_vec(&self.ctx.read(
            &b.out,
            &b.staging,
            b.num_source as u64 * 8,
        )?);
        out.extend(raw.iter().map(|m| {
            if m[0] == NO_MATCH {
                (NO_MATCH, 0.0)
            } else {
                (m[0], f32::from_bits(m[1]))
            }
        }));
        Ok(())
    }
}
