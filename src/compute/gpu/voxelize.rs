//! Host side of `shaders/voxelize.wgsl`: [`aerograsp_fallback::voxelize`] on the GPU, with
//! buffers kept while the cloud size does not grow.

use crate::compute::gpu::{shaders, Copy, CountedResults, GpuContext, Kernel};
use crate::fallback::voxelize::{self as vx, Voxel, VoxelSlot, VoxelState};
use crate::{Error, Result};

const KERNEL: &str = "voxelize";
const STATE_BYTES: u64 = std::mem::size_of::<VoxelState>() as u64;
const SLOT_BYTES: u64 = std::mem::size_of::<VoxelSlot>() as u64;
const ENTRIES: [&str; 4] = ["clear", "quantize", "insert", "compact"];

#[derive(Debug)]
struct Buffers {
    points_cap: usize,
    params: wgpu::Buffer,
    points: wgpu::Buffer,
    state: wgpu::Buffer,
    records: wgpu::Buffer,
    staging: wgpu::Buffer,
    groups: [wgpu::BindGroup; 4],
}

/// GPU voxeliser. Same output as [`aerograsp_fallback::voxelize::voxelize`].
#[derive(Debug)]
pub struct GpuVoxelize {
    k: Kernel,
    buffers: Option<Buffers>,
    /// The records, read back with the state.
    records: CountedResults,
}

impl GpuVoxelize {
    /// Compiles the kernel.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        Ok(Self {
            k: Kernel::new(ctx, KERNEL, shaders::VOXELIZE, &ENTRIES)?,
            buffers: None,
            records: CountedResults::default(),
        })
    }

    fn alloc(&self, cap: usize) -> Result<Buffers> {
        let ctx = &self.k.ctx;
        let half = vx::table_capacity(cap) as u64 / 2;
        let slot_size = std::mem::size_of::<VoxelSlot>() as u64;
        let n = cap as u64;
        for (what, bytes) in [
            ("points", n * 12),
            ("quantised points", n * 16),
            ("hash table half", half * slot_size),
            ("voxel records", n * slot_size),
        ] {
            ctx.check_binding(KERNEL, what, bytes)?;
        }
        let params = ctx.uniform(
            "voxel params",
            &<vx::VoxelParams as bytemuck::Zeroable>::zeroed(),
        );
        let points = ctx.storage("points", n * 12);
        let qpoints = ctx.storage("qpoints", n * 16);
        let state = ctx.storage("voxel state", std::mem::size_of::<VoxelState>() as u64);
        let table_lo = ctx.storage("voxel table lo", half * slot_size);
        let table_hi = ctx.storage("voxel table hi", half * slot_size);
        let records = ctx.storage("voxel records", n * slot_size);
        // The state, then (a prefix of) the records: read back together.
        let staging = CountedResults::staging(ctx, "voxel staging", &state, &records);
        let groups = [
            self.k
                .bind(0, &[(0, &params), (4, &table_lo), (6, &table_hi)]),
            self.k
                .bind(1, &[(0, &params), (1, &points), (2, &qpoints), (3, &state)]),
            self.k.bind(
                2,
                &[
                    (0, &params),
                    (2, &qpoints),
                    (3, &state),
                    (4, &table_lo),
                    (6, &table_hi),
                ],
            ),
            self.k.bind(
                3,
                &[
                    (0, &params),
                    (3, &state),
                    (4, &table_lo),
                    (5, &records),
                    (6, &table_hi),
                ],
            ),
        ];
        Ok(Buffers {
            points_cap: cap,
            params,
            points,
            state,
            records,
            staging,
            groups,
        })
    }

    /// Occupied voxels of `points` with leaf size `leaf` (same units), sorted by key.
    pub fn voxelize(&mut self, points: &[[f32; 3]], leaf: f64) -> Result<Vec<Voxel>> {
        let p = vx::params(points.len(), leaf)?;
        if points.is_empty() {
            return Ok(Vec::new());
        }
        if !matches!(&self.buffers, Some(b) if b.points_cap >= points.len()) {
            let cap = points.len().next_power_of_two();
            let ctx = self.k.ctx.clone();
            self.buffers = Some(ctx.scoped("voxelize buffers", || self.alloc(cap))??);
        }
        let b = self
            .buffers
            .as_ref()
            .ok_or_else(|| Error::Gpu("buffers missing".into()))?;
        let q = self.k.ctx.queue();
        q.write_buffer(&b.params, 0, bytemuck::bytes_of(&p));
        q.write_buffer(&b.points, 0, bytemuck::cast_slice(points));
        q.write_buffer(&b.state, 0, bytemuck::bytes_of(&VoxelState::initial()));
        let over_table = self.k.ctx.groups_1d(p.table_mask + 1)?;
        let over_points = self.k.ctx.groups_1d(p.num_points)?;
        let sizes = [over_table, over_points, over_points, over_table];
        let passes: Vec<_> = self
            .k
            .entries
            .iter()
            .zip(&b.groups)
            .zip(sizes)
            .map(|((pl, g), s)| (pl, g, s))
            .collect();
        // The state and a guess of the records in one round trip; the rest only when the
        // guess was short.
        let guess = self.records.guess_bytes(SLOT_BYTES);
        let mut back = self.k.run_and_read(
            &passes,
            &b.staging,
            &[
                Copy::new(&b.state, 0, STATE_BYTES),
                Copy::new(&b.records, 0, guess),
            ],
        )?;
        let state: VoxelState = bytemuck::pod_read_unaligned(&back[0]);
        if let Some(e) = vx::state_error(&state) {
            return Err(vx::refusal(leaf, e).into());
        }
        let prefix = std::mem::take(&mut back[1]);
        let bytes = self.records.finish(
            &self.k.ctx,
            u64::from(state.voxels),
            SLOT_BYTES,
            prefix,
            &b.records,
            &b.staging,
        )?;
        let mut records: Vec<VoxelSlot> = bytemuck::pod_collect_to_vec(&bytes);
        Ok(vx::finish(&mut records, &state, leaf))
    }
}
