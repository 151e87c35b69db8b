//! Host side of `shaders/icp_nn.wgsl`: [`aerograsp_fallback::icp_nn`] on the GPU. The map grid
//! and the source cloud are uploaded once per [`GpuIcpNn::set_clouds`]; each ICP iteration then
//! uploads only the 3x4 transform and reads back the correspondences.

use crate::compute::gpu::{shaders, Copy, GpuContext, Kernel, Pass};
use crate::fallback::icp_nn::{IcpNnParams, MapGrid, NnState, NO_MATCH};
use crate::{Error, Result};

const KERNEL: &str = "icp_nn";
const STATE_BYTES: u64 = std::mem::size_of::<NnState>() as u64;

/// The buffers of the last [`GpuIcpNn::set_clouds`], kept (with their bind groups) while the
/// next clouds fit: capacities grow in powers of two, so a flight creates them a few times, not
/// once a frame.
#[derive(Debug)]
struct Buffers {
    num_source: usize,
    num_map: usize,
    /// Capacities: source points, map points, grid cells.
    caps: [usize; 3],
    params: wgpu::Buffer,
    src: wgpu::Buffer,
    map: wgpu::Buffer,
    starts: wgpu::Buffer,
    out: wgpu::Buffer,
    pending: wgpu::Buffer,
    staging: wgpu::Buffer,
    groups: [wgpu::BindGroup; 2],
}

/// GPU correspondence search. Same output as [`aerograsp_fallback::icp_nn::icp_nn`] up to the
/// near-ties described there.
#[derive(Debug)]
pub struct GpuIcpNn {
    k: Kernel,
    buffers: Option<Buffers>,
    /// Incremented whenever `buffers` is made.
    generation: u64,
}

impl GpuIcpNn {
    /// Compiles the kernel.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        Ok(Self {
            k: Kernel::new(ctx, KERNEL, shaders::ICP_NN, &["begin", "resume"])?,
            buffers: None,
            generation: 0,
        })
    }

    /// Uploads the map grid and the source cloud for the iterations that follow.
    pub fn set_clouds(&mut self, grid: &MapGrid, source: &[[f32; 3]]) -> Result<()> {
        let ctx = self.k.ctx.clone();
        let n = source.len() as u64;
        ctx.check_binding(KERNEL, "source points", n * 12)?;
        ctx.check_binding(KERNEL, "search states", n * STATE_BYTES)?;
        ctx.check_binding(KERNEL, "map points", grid.points.len() as u64 * 16)?;
        ctx.check_binding(KERNEL, "grid cells", grid.cell_start.len() as u64 * 4)?;
        let need = [source.len(), grid.points.len(), grid.cell_start.len()];
        let fits =
            matches!(&self.buffers, Some(b) if b.caps.iter().zip(&need).all(|(c, n)| c >= n));
        if !fits {
            let caps = [
                ctx.capacity(need[0], STATE_BYTES.max(12)),
                ctx.capacity(need[1], 16),
                ctx.capacity(need[2], 4),
            ];
            let b = ctx.scoped("icp_nn buffers", || {
                let params = ctx.uniform(
                    "icp_nn params",
                    &<IcpNnParams as bytemuck::Zeroable>::zeroed(),
                );
                let ns = caps[0] as u64;
                let src = ctx.storage("icp source", ns * 12);
                let map = ctx.storage("icp map", caps[1] as u64 * 16);
                let starts = ctx.storage("icp cells", caps[2] as u64 * 4);
                let out = ctx.storage("icp matches", ns * 8);
                let states = ctx.storage("icp states", ns * STATE_BYTES);
                let pending = ctx.storage("icp pending", 4);
                // The pending count, then the matches: read back together each round.
                let staging = ctx.staging("icp staging", 4 + ns * 8);
                let groups = [
                    self.k
                        .bind(0, &[(0, &params), (1, &src), (3, &starts), (5, &states)]),
                    self.k.bind(
                        1,
                        &[
                            (0, &params),
                            (1, &src),
                            (2, &map),
                            (3, &starts),
                            (4, &out),
                            (5, &states),
                            (6, &pending),
                        ],
                    ),
                ];
                Buffers {
                    num_source: 0,
                    num_map: 0,
                    caps,
                    params,
                    src,
                    map,
                    starts,
                    out,
                    pending,
                    staging,
                    groups,
                }
            })?;
            self.buffers = Some(b);
            self.generation += 1;
        }
        let b = self
            .buffers
            .as_mut()
            .ok_or_else(|| Error::Gpu("icp_nn: buffers missing".into()))?;
        let q = ctx.queue();
        q.write_buffer(&b.src, 0, bytemuck::cast_slice(source));
        q.write_buffer(&b.map, 0, bytemuck::cast_slice(&grid.points));
        q.write_buffer(&b.starts, 0, bytemuck::cast_slice(&grid.cell_start));
        b.num_source = source.len();
        b.num_map = grid.points.len();
        Ok(())
    }

    /// Correspondences for the uploaded clouds with parameters `p` (its transform changes per
    /// iteration): `(map index or NO_MATCH, d²)` per source point.
    pub fn correspondences(&mut self, p: &IcpNnParams, out: &mut Vec<(u32, f32)>) -> Result<()> {
        out.clear();
        let Some(back) = self.search(p, true, &[], &[])? else {
            return Ok(());
        };
        let raw: Vec<[u32; 2]> = back
            .0
            .get(1)
            .map(|b| bytemuck::pod_collect_to_vec(b))
            .unwrap_or_default();
        out.extend(raw.iter().map(|m| {
            if m[0] == NO_MATCH {
                (NO_MATCH, 0.0)
            } else {
                (m[0], f32::from_bits(m[1]))
            }
        }));
        Ok(())
    }

    /// How many times the buffers were made: a kernel that binds them (`icp_fit`) makes its
    /// bind groups again when this changes.
    pub(crate) fn generation(&self) -> u64 {
        self.generation
    }

    /// The uploaded source points and the matches buffer, for a kernel that reads them.
    pub(crate) fn source_and_matches(&self) -> Result<(&wgpu::Buffer, &wgpu::Buffer, usize)> {
        let b = self
            .buffers
            .as_ref()
            .ok_or_else(|| Error::Gpu("icp_nn: set_clouds was not called".into()))?;
        Ok((&b.src, &b.out, b.num_source))
    }

    /// The search for the uploaded clouds with parameters `p`, in rounds until no search is
    /// pending; each round's submit also runs `after` (another kernel's passes on the
    /// matches) and reads `more` back with the pending count (and the matches when
    /// `with_matches`). Returns the last round's readbacks: this kernel's (the count, the
    /// matches) and `more`'s; `None` when no source point was uploaded.
    #[allow(clippy::type_complexity)]
    pub(crate) fn search(
        &self,
        p: &IcpNnParams,
        with_matches: bool,
        after: &[Pass<'_>],
        more: &[(&wgpu::Buffer, &[Copy<'_>])],
    ) -> Result<Option<(Vec<Vec<u8>>, Vec<Vec<Vec<u8>>>)>> {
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
        if b.num_source == 0 {
            return Ok(None);
        }
        let ctx = &self.k.ctx;
        let p = IcpNnParams {
            budget: p.budget.max(1),
            ..*p
        };
        ctx.queue()
            .write_buffer(&b.params, 0, bytemuck::bytes_of(&p));
        let size = ctx.groups_1d(p.num_source)?;
        let (begin, resume) = (
            (&self.k.entries[0], &b.groups[0], size),
            (&self.k.entries[1], &b.groups[1], size),
        );
        // A search takes at most one step per cell of its shells and per map point: that many
        // budgets bound the rounds, so a driver fault cannot turn into an endless loop.
        let shells = 2 * u64::from(p.max_shell) + 1;
        let steps = shells * shells * shells + b.num_map as u64 + 2;
        let max_rounds = steps.div_ceil(u64::from(p.budget)) + 1;
        let mut passes = vec![begin, resume];
        passes.extend_from_slice(after);
        let mut copies = vec![Copy::new(&b.pending, 0, 4)];
        if with_matches {
            copies.push(Copy::new(&b.out, 0, b.num_source as u64 * 8));
        }
        let mut targets: Vec<(&wgpu::Buffer, &[Copy<'_>])> = vec![(&b.staging, &copies)];
        targets.extend_from_slice(more);
        let mut rounds = 0u64;
        loop {
            ctx.queue()
                .write_buffer(&b.pending, 0, bytemuck::bytes_of(&0u32));
            // What the caller needs comes back with the count: a round that finishes every
            // search (most do) needs no second readback.
            let mut back = ctx.run_and_read_all(KERNEL, &passes, &targets)?;
            rounds += 1;
            let own = if back.is_empty() {
                Vec::new()
            } else {
                back.remove(0)
            };
            let pending: u32 = own
                .first()
                .map(|c| bytemuck::pod_read_unaligned(c))
                .unwrap_or(0);
            if pending == 0 {
                return Ok(Some((own, back)));
            }
            if rounds >= max_rounds {
                return Err(Error::Gpu(format!(
                    "icp_nn: {pending} searches unfinished after {rounds} rounds of {} steps",
                    p.budget
                )));
            }
            passes.truncate(1);
            passes[0] = resume;
            passes.extend_from_slice(after);
        }
    }
}
