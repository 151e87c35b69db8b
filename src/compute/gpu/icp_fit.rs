//! Host side of `shaders/icp_fit.wgsl`: [`aerograsp_fallback::icp_fit`] on the GPU, on the
//! matches that [`GpuIcpNn`] leaves in its buffer. One ICP iteration is one submit: the
//! search, the median select and the sums, and one readback of the sums (216 bytes) with the
//! search's pending count, instead of every correspondence.

use crate::compute::gpu::icp_nn::GpuIcpNn;
use crate::compute::gpu::{shaders, Copy, GpuContext, Kernel, Pass};
use crate::fallback::icp_fit::{self as fit, FitState, FitSums, IcpFitParams, NUM_SUMS};
use crate::fallback::icp_nn::IcpNnParams;
use crate::{Error, Result};

const KERNEL: &str = "icp_fit";
const ENTRIES: [&str; 7] = [
    "reset",
    "histogram",
    "pick",
    "bound",
    "frame",
    "sums",
    "total",
];
/// Bytes of the sums: (lo, hi) words.
const SUM_BYTES: u64 = NUM_SUMS as u64 * 8;

/// The fit's own buffers, kept while the next map and source fit their capacities.
#[derive(Debug)]
struct Buffers {
    /// Capacities: map points, partial sums (workgroups).
    caps: [usize; 2],
    params: wgpu::Buffer,
    map: wgpu::Buffer,
    flags: wgpu::Buffer,
    hist: wgpu::Buffer,
    state: wgpu::Buffer,
    partials: wgpu::Buffer,
    total: wgpu::Buffer,
    staging: wgpu::Buffer,
    bounds: wgpu::Buffer,
}

/// The bind groups of the seven entries, on the fit's buffers and the search's.
#[derive(Debug)]
struct Groups {
    /// The search's buffers' generation that groups 1, 3 and 5 were made on.
    nn_generation: u64,
    groups: [wgpu::BindGroup; 7],
}

/// The entries whose bind groups name the search's buffers (source points, matches).
const ON_SEARCH: [usize; 3] = [1, 3, 5];

/// GPU fit sums. Same sums as [`aerograsp_fallback::icp_fit::icp_fit`] on the same matches.
#[derive(Debug)]
pub struct GpuIcpFit {
    k: Kernel,
    buffers: Option<Buffers>,
    groups: Option<Groups>,
    num_map: usize,
}

impl GpuIcpFit {
    /// Compiles the kernel.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        Ok(Self {
            k: Kernel::new(ctx, KERNEL, shaders::ICP_FIT, &ENTRIES)?,
            buffers: None,
            groups: None,
            num_map: 0,
        })
    }

    /// Uploads the map in its own order and its plane flags (1 on the plane), for the
    /// iterations that follow on `nn`'s clouds (after [`GpuIcpNn::set_clouds`]).
    pub fn set_map(&mut self, nn: &GpuIcpNn, map: &[[f32; 3]], on_plane: &[u32]) -> Result<()> {
        if map.len() != on_plane.len() {
            return Err(Error::param(
                "on_plane",
                format!("{} flags for {} map points", on_plane.len(), map.len()),
            ));
        }
        let ctx = self.k.ctx.clone();
        let (src, matches, num_source) = nn.source_and_matches()?;
        let groups = ctx.groups_1d(num_source as u32)?;
        let num_groups = groups[0] as usize * groups[1] as usize;
        ctx.check_binding(KERNEL, "map points", map.len() as u64 * 12)?;
        ctx.check_binding(KERNEL, "partial sums", num_groups as u64 * SUM_BYTES)?;
        let need = [map.len(), num_groups];
        let fits =
            matches!(&self.buffers, Some(b) if b.caps.iter().zip(&need).all(|(c, n)| c >= n));
        if !fits {
            let caps = [ctx.capacity(need[0], 12), ctx.capacity(need[1], SUM_BYTES)];
            let state_bytes = std::mem::size_of::<FitState>() as u64;
            let b = ctx.scoped("icp_fit buffers", || Buffers {
                caps,
                params: ctx.uniform(
                    "icp_fit params",
                    &<IcpFitParams as bytemuck::Zeroable>::zeroed(),
                ),
                map: ctx.storage("icp_fit map", caps[0] as u64 * 12),
                flags: ctx.storage("icp_fit flags", caps[0] as u64 * 4),
                hist: ctx.storage("icp_fit histogram", fit::BINS as u64 * 4),
                state: ctx.storage("icp_fit state", state_bytes),
                partials: ctx.storage("icp_fit partials", caps[1] as u64 * SUM_BYTES),
                total: ctx.storage("icp_fit total", SUM_BYTES),
                staging: ctx.staging("icp_fit staging", state_bytes + SUM_BYTES),
                bounds: ctx.storage("icp_fit bounds", fit::BOUND_WORDS as u64 * 4),
            })?;
            self.buffers = Some(b);
            self.groups = None;
        }
        let b = self
            .buffers
            .as_ref()
            .ok_or_else(|| Error::Gpu("icp_fit: buffers missing".into()))?;
        let generation = nn.generation();
        let k = &self.k;
        let bind = |entry: usize| -> wgpu::BindGroup {
            match entry {
                0 | 4 => k.bind(entry, &[(6, &b.state), (9, &b.bounds)]),
                1 => k.bind(
                    1,
                    &[(0, &b.params), (2, matches), (5, &b.hist), (6, &b.state)],
                ),
                2 => k.bind(2, &[(0, &b.params), (5, &b.hist), (6, &b.state)]),
                3 => k.bind(
                    3,
                    &[
                        (0, &b.params),
                        (1, src),
                        (2, matches),
                        (3, &b.map),
                        (6, &b.state),
                        (9, &b.bounds),
                    ],
                ),
                5 => k.bind(
                    5,
                    &[
                        (0, &b.params),
                        (1, src),
                        (2, matches),
                        (3, &b.map),
                        (4, &b.flags),
                        (6, &b.state),
                        (7, &b.partials),
                    ],
                ),
                _ => k.bind(6, &[(0, &b.params), (7, &b.partials), (8, &b.total)]),
            }
        };
        match &mut self.groups {
            Some(g) if g.nn_generation == generation => {}
            // The search's buffers changed: only the groups on them are made again.
            Some(g) => {
                ctx.scoped("icp_fit bind groups", || {
                    for e in ON_SEARCH {
                        g.groups[e] = bind(e);
                    }
                })?;
                g.nn_generation = generation;
            }
            None => {
                let groups =
                    ctx.scoped("icp_fit bind groups", || [0, 1, 2, 3, 4, 5, 6].map(bind))?;
                self.groups = Some(Groups {
                    nn_generation: generation,
                    groups,
                });
            }
        }
        let q = ctx.queue();
        q.write_buffer(&b.map, 0, bytemuck::cast_slice(map));
        q.write_buffer(&b.flags, 0, bytemuck::cast_slice(on_plane));
        self.num_map = map.len();
        Ok(())
    }

    /// One iteration: `nn`'s search at `p`, then the median select and the sums at `f` (the
    /// same transform), in one submit per search round; the sums and the median state come
    /// back, not the matches.
    pub fn iterate(
        &mut self,
        nn: &GpuIcpNn,
        p: &IcpNnParams,
        f: &IcpFitParams,
    ) -> Result<(FitSums, FitState)> {
        let (Some(b), Some(groups)) = (self.buffers.as_ref(), self.groups.as_ref()) else {
            return Err(Error::Gpu("icp_fit: set_map was not called".into()));
        };
        if groups.nn_generation != nn.generation() {
            return Err(Error::Gpu(
                "icp_fit: the search's buffers changed since set_map".into(),
            ));
        }
        if f.num_source != p.num_source || f.transform != p.transform {
            return Err(Error::param(
                "icp_fit",
                "the fit's transform and point count must be the search's".to_string(),
            ));
        }
        let ctx = &self.k.ctx;
        ctx.queue()
            .write_buffer(&b.params, 0, bytemuck::bytes_of(f));
        let size = ctx.groups_1d(f.num_source)?;
        let e = &self.k.entries;
        let g = &groups.groups;
        let mut after: Vec<Pass<'_>> = vec![(&e[0], &g[0], [1, 1, 1])];
        if f.use_median != 0 {
            for _ in 0..fit::ROUNDS {
                after.push((&e[1], &g[1], size));
                after.push((&e[2], &g[2], [1, 1, 1]));
            }
        }
        after.push((&e[3], &g[3], size));
        after.push((&e[4], &g[4], [1, 1, 1]));
        after.push((&e[5], &g[5], size));
        after.push((&e[6], &g[6], [1, 1, 1]));
        let state_bytes = std::mem::size_of::<FitState>() as u64;
        let copies = [
            Copy::new(&b.state, 0, state_bytes),
            Copy::new(&b.total, 0, SUM_BYTES),
        ];
        let Some((_, more)) = nn.search(p, false, &after, &[(&b.staging, &copies)])? else {
            // No source points, no dispatch: what the twin gives on no matches.
            return fit::icp_fit(f, &[], &[], &[], &[]).map_err(Error::from);
        };
        let back = more
            .first()
            .ok_or_else(|| Error::Gpu("icp_fit: nothing read back".into()))?;
        let (Some(st), Some(tot)) = (back.first(), back.get(1)) else {
            return Err(Error::Gpu("icp_fit: readback short".into()));
        };
        if st.len() as u64 != state_bytes || tot.len() as u64 != SUM_BYTES {
            return Err(Error::Gpu("icp_fit: readback short".into()));
        }
        let state: FitState = bytemuck::pod_read_unaligned(st);
        let words: Vec<u32> = bytemuck::pod_collect_to_vec(tot);
        Ok((FitSums::from_words(&words), state))
    }
}
