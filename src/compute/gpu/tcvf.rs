//! Host side of `shaders/tcvf.wgsl`: [`aerograsp_fallback::tcvf`] on the GPU.

use crate::compute::gpu::{shaders, Copy, GpuContext, Kernel};
use crate::fallback::tcvf::{self as tc, TcvfParams};
use crate::{Error, Result};

const ENTRIES: [&str; 3] = ["clear", "mark", "test_all"];

/// GPU TCVF. Same output as [`aerograsp_fallback::tcvf::tcvf`]. Buffers are sized per call and
/// kept while they are large enough.
#[derive(Debug)]
pub struct GpuTcvf {
    k: Kernel,
    /// (voxel capacity, bitset words, buffers: params, voxels, bits, passing, staging, and the
    /// three passes' bind groups on them), kept while the next clouds fit.
    buffers: Option<(usize, usize, [wgpu::Buffer; 5], [wgpu::BindGroup; 3])>,
}

impl GpuTcvf {
    /// Compiles the kernel.
    pub fn new(ctx: &GpuContext) -> Result<Self> {
        Ok(Self {
            k: Kernel::new(ctx, "tcvf", shaders::TCVF, &ENTRIES)?,
            buffers: None,
        })
    }

    /// The keys occupied in every cloud of `clouds`, sorted.
    pub fn tcvf(&mut self, clouds: &[&[[i32; 3]]]) -> Result<Vec<[i32; 3]>> {
        let Some(p) = tc::plan(clouds)? else {
            return Ok(Vec::new());
        };
        let voxels = tc::concat(clouds);
        let words = p.words_per_cloud as usize * p.num_clouds as usize;
        let ctx = self.k.ctx.clone();
        ctx.check_binding("tcvf", "voxels", voxels.len() as u64 * 16)?;
        ctx.check_binding("tcvf", "bitsets", words as u64 * 4)?;
        ctx.check_binding("tcvf", "passing list", 4 + u64::from(p.smallest_len) * 4)?;
        if !matches!(&self.buffers, Some((v, w, _, _)) if *v >= voxels.len() && *w >= words) {
            let (vc, wc) = (ctx.capacity(voxels.len(), 16), ctx.capacity(words, 4));
            let (bufs, groups) = ctx.scoped("tcvf buffers", || {
                let bufs = [
                    ctx.uniform("tcvf params", &p),
                    ctx.storage("tcvf voxels", vc as u64 * 16),
                    ctx.storage("tcvf bits", wc as u64 * 4),
                    ctx.storage("tcvf passing", 4 + vc as u64 * 4),
                    ctx.staging("tcvf staging", 4 + vc as u64 * 4),
                ];
                let [params, vbuf, bits, passing, _] = &bufs;
                let groups = [
                    self.k.bind(0, &[(0, params), (2, bits), (3, passing)]),
                    self.k.bind(1, &[(0, params), (1, vbuf), (2, bits)]),
                    self.k
                        .bind(2, &[(0, params), (1, vbuf), (2, bits), (3, passing)]),
                ];
                (bufs, groups)
            })?;
            self.buffers = Some((vc, wc, bufs, groups));
        }
        let Some((_, _, [params, vbuf, _, passing, staging], groups)) = &self.buffers else {
            return Err(Error::Gpu("buffers missing".into()));
        };
        let q = ctx.queue();
        q.write_buffer(params, 0, bytemuck::bytes_of::<TcvfParams>(&p));
        q.write_buffer(vbuf, 0, bytemuck::cast_slice(&voxels));
        let pl = &self.k.entries;
        let sizes = [
            ctx.groups_1d(words as u32)?,
            ctx.groups_1d(p.num_voxels)?,
            ctx.groups_1d(p.smallest_len)?,
        ];
        let passes: Vec<_> = pl
            .iter()
            .zip(groups.iter())
            .zip(sizes)
            .map(|((a, b), s)| (a, b, s))
            .collect();
        let bytes = self.k.run_and_read(
            &passes,
            staging,
            &[Copy::new(passing, 0, 4 + u64::from(p.smallest_len) * 4)],
        )?;
        let all: Vec<u32> = bytes
            .first()
            .map(|b| bytemuck::pod_collect_to_vec(b))
            .unwrap_or_default();
        let count = all.first().copied().unwrap_or(0) as usize;
        let mut idx = all
            .get(1..1 + count)
            .map(<[u32]>::to_vec)
            .unwrap_or_default();
        Ok(tc::keys_of(&p, &voxels, &mut idx))
    }
}
