//! Host side of `shaders/icp_fit.wgsl`: [`aerograsp_fallback::icp_fit`] on the GPU, on the
//! matches that [`GpuIcpNn`] leaves in its buffer. One ICP iteration is one submit: the
//! search, the median select and the sums, and one readback of the sums (216 bytes) with the
//! search's pending count, instead of every correspondence.

use crate::compute::gpu::icp_nn::GpuIcpNn;
use crate::compute::gpu::{shaders, Copy, GpuContext, Kernel, Pass};
use crate::fallback::icp_fit::{self as fit, FitSums, IcpFitParams, MedianState, NUM_SUMS};
use crate::fallback::icp_nn::IcpNnParams;
use crate::{Error, Result};

const KERNEL: &str = "icp_fit";
const ENTRIES: [&str; 5] = ["reset", "histogram", "pick", "sums", "total"];
/// Bytes of the sums: (lo, hi) words.
const SUM_BYTES: u64 = NUM_SUMS as u64 * 8;

/// The map-side buffers (kept while the next map fits) and the bind groups on them and on
/// the search's buffers (made again when either changes).
#[derive(Debug)]
struct Buffers {
    /// Capacities: map points, partial sums (workgroups).
    caps: [usize; 2],
    /// The search's buffers' generation the bind groups were made on.
    nn_generation: u64,
    params: wgpu::Buffer,
    map: wgpu::Buffer,
    flags: wgpu::Buffer,
    state: wgpu::Buffer,
    total: wgpu::Buffer,
    staging: wgpu::Buffer,
    groups: [wgpu::BindGroup; 5],
}

/// GPU fit sums. Same sums as [`aerograsp_fallback::icp_fit::icp_fit`] on the same matches.
#[derive(Debug)]
pub struct GpuIcpFit {
    k: Kernel,
    buffers: Option<Buffers>,
    num_map: usize,
}

impl GpuIcpFit {
    /// Compiles the kernel.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        Ok(Self {
            k: Kernel::new(ctx, KERNEL, shaders::ICP_FIT, &ENTRIES)?,
            buffers: None,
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
        let fits = matches!(&self.buffers, Some(b) if b.caps.iter().zip(&need).all(|(c, n)| c >= n)
            && b.nn_generation == nn.generation());
        if !fits {
            let caps = match &self.buffers {
                Some(b) if b.caps.iter().zip(&need).all(|(c, n)| c >= n) => b.caps,
                _ => [ctx.capacity(need[0], 12), ctx.capacity(need[1], SUM_BYTES)],
            };
            let b = ctx.scoped("icp_fit buffers", || {
                let params = ctx.uniform(
                    "icp_fit params",
                    &<IcpFitParams as bytemuck::Zeroable>::zeroed(),
                );
                let mapb = ctx.storage("icp_fit map", caps[0] as u64 * 12);
                let flags = ctx.storage("icp_fit flags", caps[0] as u64 * 4);
                let hist = ctx.storage("icp_fit histogram", fit::BINS as u64 * 4);
                let state =
                    ctx.storage("icp_fit median", std::mem::size_of::<MedianState>() as u64);
                let partials = ctx.storage("icp_fit partials", caps[1] as u64 * SUM_BYTES);
                let total = ctx.storage("icp_fit total", SUM_BYTES);
                let staging = ctx.staging(
                    "icp_fit staging",
                    std::mem::size_of::<MedianState>() as u64 + SUM_BYTES,
                );
                let groups = [
                    self.k.bind(0, &[(6, &state)]),
                    self.k
                        .bind(1, &[(0, &params), (2, matches), (5, &hist), (6, &state)]),
                    self.k.bind(2, &[(0, &params), (5, &hist), (6, &state)]),
                    self.k.bind(
                        3,
                        &[
                            (0, &params),
                            (1, src),
                            (2, matches),
                            (3, &mapb),
                            (4, &flags),
                            (6, &state),
                            (7, &partials),
                        ],
                    ),
                    self.k.bind(4, &[(0, &params), (7, &partials), (8, &total)]),
                ];
                Buffers {
                    caps,
                    nn_generation: nn.generation(),
                    params,
                    map: mapb,
                    flags,
                    state,
                    total,
                    staging,
                    groups,
                }
            })?;
            self.buffers = Some(b);
        }
        let b = self
            .buffers
            .as_ref()
            .ok_or_else(|| Error::Gpu("icp_fit: buffers missing".into()))?;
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
    ) -> Result<(FitSums, MedianState)> {
        let b = self
            .buffers
            .as_ref()
            .ok_or_else(|| Error::Gpu("icp_fit: set_map was not called".into()))?;
        if b.nn_generation != nn.generation() {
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
        let g = &b.groups;
        let mut after: Vec<Pass<'_>> = vec![(&e[0], &g[0], [1, 1, 1])];
        if f.use_median != 0 {
            for _ in 0..fit::ROUNDS {
                after.push((&e[1], &g[1], size));
                after.push((&e[2], &g[2], [1, 1, 1]));
            }
        }
        after.push((&e[3], &g[3], size));
        after.push((&e[4], &g[4], [1, 1, 1]));
        let state_bytes = std::mem::size_of::<MedianState>() as u64;
        let copies = [
            Copy::new(&b.state, 0, state_bytes),
            Copy::new(&b.total, 0, SUM_BYTES),
        ];
        let Some((_, more)) = nn.search(p, false, &after, &[(&b.staging, &copies)])? else {
            // No source points, no dispatch: what the twin gives on no matches.
            return Ok((FitSums::default(), fit::median(f, &[])));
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
        let state: MedianState = bytemuck::pod_read_unaligned(st);
        let words: Vec<u32> = bytemuck::pod_collect_to_vec(tot);
        Ok((FitSums::from_words(&words), state))
    }
}
