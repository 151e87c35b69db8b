//! [`Engine`]: every kernel on the backend chosen once, with buffers reused across frames.
//!
//! Dispatch only: one method per kernel, taking the kernel's own parameters (the `#[repr(C)]`
//! structs of [`crate::fallback`]) and returning its raw output. Validation of user-facing
//! parameters, ordering, triangulation and every other step around a kernel belongs to the
//! stages ([`crate::stages`]), written once above both backends.

use crate::compute::backend::Backend;
use crate::fallback::epipolar_ssd::{self as es, SsdMatch, SsdParams, SsdPoint};
use crate::fallback::icp_fit::{self as fit, FitState, FitSums, IcpFitParams};
use crate::fallback::icp_nn::{self as nn, IcpNnParams, MapGrid};
use crate::fallback::rectify::{self as remap, RemapParams};
use crate::fallback::shi_tomasi::{self as st, Candidate, ShiTomasiParams, ShiTomasiScratch};
use crate::fallback::voxelize::{self as vx, Voxel};
use crate::fallback::{tcvf, GrayImage};
use crate::{Error, Result};

#[cfg(feature = "gpu")]
use crate::compute::gpu::{
    epipolar_ssd::GpuEpipolarSsd, icp_fit::GpuIcpFit, icp_nn::GpuIcpNn, rectify::GpuRectify,
    shi_tomasi::GpuShiTomasi, tcvf::GpuTcvf, voxelize::GpuVoxelize, GpuContext,
};

#[cfg(feature = "gpu")]
struct GpuKernels {
    ctx: GpuContext,
    self_test: std::time::Duration,
    shi_tomasi: GpuShiTomasi,
    epipolar_ssd: GpuEpipolarSsd,
    voxelize: GpuVoxelize,
    tcvf: GpuTcvf,
    icp_nn: GpuIcpNn,
    icp_fit: GpuIcpFit,
}

/// Most CPU threads an engine splits a kernel over ([`Engine::set_threads`]).
pub const MAX_THREADS: usize = 256;

/// Fewest points per thread for `epipolar_ssd` to be split (smaller inputs run on one).
const MIN_POINTS_PER_THREAD: usize = 64;

/// Every kernel on one backend. Build it once and feed it frames.
pub struct Engine {
    scratch: ShiTomasiScratch,
    matches: Vec<SsdMatch>,
    /// CPU threads for the kernels that split (1: the calling thread alone).
    threads: usize,
    #[cfg(feature = "gpu")]
    gpu: Option<GpuKernels>,
    /// The GPU's last `shi_tomasi` candidates (the CPU's stay in `scratch`).
    #[cfg(feature = "gpu")]
    gpu_candidates: Vec<Candidate>,
    warning: Option<String>,
}

impl std::fmt::Debug for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.description())
    }
}

/// Checks that two images of a pair have the same size.
pub fn check_same_size(a: &GrayImage, b: &GrayImage) -> Result<()> {
    if (a.width(), a.height()) != (b.width(), b.height()) {
        return Err(Error::size_mismatch(
            (a.width(), a.height()),
            (b.width(), b.height()),
        ));
    }
    Ok(())
}

impl Engine {
    /// Resolves `backend`: `Cpu` always works; `Gpu` opens any adapter (software ones included)
    /// or fails with [`Error::NoAdapter`]; `Auto` takes a hardware adapter when there is one and
    /// the CPU otherwise.
    ///
    /// A GPU is used only after it passes the known-answer self-test
    /// ([`crate::compute::gpu::self_test`]): every kernel once on a built-in input, compared
    /// with its CPU twin. On a mismatch `Gpu` fails with [`Error::SelfTest`] and `Auto` falls
    /// back to the CPU and says why in [`Engine::warning`].
    pub fn new(backend: Backend) -> Result<Self> {
        #[cfg_attr(
            not(feature = "gpu"),
            expect(unused_mut, reason = "set only by the GPU path")
        )]
        let mut warning = None;
        #[cfg(feature = "gpu")]
        let gpu = match backend {
            Backend::Cpu => None,
            Backend::Gpu => Some(Self::open_gpu(false)?),
            Backend::Auto => match Self::open_gpu(true) {
                Ok(g) => Some(g),
                Err(e @ Error::SelfTest { .. }) => {
                    warning = Some(format!("{e}; using the CPU"));
                    None
                }
                Err(_) => None,
            },
        };
        #[cfg(not(feature = "gpu"))]
        if backend == Backend::Gpu {
            return Err(Error::NoAdapter(
                "aerograsp was built without the `gpu` feature".into(),
            ));
        }
        Ok(Self {
            scratch: ShiTomasiScratch::default(),
            matches: Vec::new(),
            threads: 1,
            #[cfg(feature = "gpu")]
            gpu,
            #[cfg(feature = "gpu")]
            gpu_candidates: Vec::new(),
            warning,
        })
    }

    /// An engine on an already opened GPU context, for instance one with lowered planning
    /// limits ([`GpuContext::with_limits`]). The GPU must pass the self-test, as in
    /// [`Engine::new`].
    #[cfg(feature = "gpu")]
    pub fn on_gpu(ctx: GpuContext) -> Result<Self> {
        Ok(Self {
            scratch: ShiTomasiScratch::default(),
            matches: Vec::new(),
            threads: 1,
            gpu: Some(Self::kernels(ctx)?),
            gpu_candidates: Vec::new(),
            warning: None,
        })
    }

    #[cfg(feature = "gpu")]
    fn open_gpu(hardware_only: bool) -> Result<GpuKernels> {
        Self::kernels(GpuContext::new(hardware_only)?)
    }

    #[cfg(feature = "gpu")]
    fn kernels(ctx: GpuContext) -> Result<GpuKernels> {
        use crate::compute::gpu::self_test;
        let mut shi_tomasi = GpuShiTomasi::new(&ctx)?;
        let mut epipolar_ssd = GpuEpipolarSsd::new(&ctx)?;
        let mut voxelize = GpuVoxelize::new(&ctx)?;
        let mut tcvf = GpuTcvf::new(&ctx)?;
        let mut icp_nn = GpuIcpNn::new(&ctx)?;
        let mut icp_fit = GpuIcpFit::new(&ctx)?;
        let t0 = std::time::Instant::now();
        self_test::run(
            &ctx,
            self_test::Kernels {
                corners: &mut shi_tomasi,
                matcher: &mut epipolar_ssd,
                voxelize: &mut voxelize,
                tcvf: &mut tcvf,
                icp_nn: &mut icp_nn,
                icp_fit: &mut icp_fit,
            },
        )?;
        Ok(GpuKernels {
            ctx,
            self_test: t0.elapsed(),
            shi_tomasi,
            epipolar_ssd,
            voxelize,
            tcvf,
            icp_nn,
            icp_fit,
        })
    }

    /// Splits the CPU's `epipolar_ssd` over `n` threads (scoped, per call; the points in `n`
    /// consecutive runs, the results joined in order), 1..=[`MAX_THREADS`]. Every point is
    /// matched alone, so the results are the same for any `n`. 1 (the default) runs on the
    /// calling thread. The GPU backend ignores it.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] (`threads`) outside 1..=[`MAX_THREADS`].
    pub fn set_threads(&mut self, n: usize) -> Result<()> {
        if !(1..=MAX_THREADS).contains(&n) {
            return Err(Error::param(
                "threads",
                format!("{n} is outside 1..={MAX_THREADS}"),
            ));
        }
        self.threads = n;
        Ok(())
    }

    /// The CPU threads of [`Engine::set_threads`].
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Why this engine runs on the CPU although `Auto` found a GPU (the GPU failed its
    /// self-test), as one line; `None` otherwise.
    pub fn warning(&self) -> Option<&str> {
        self.warning.as_deref()
    }

    /// Makes the GPU behave as if the device were lost (wgpu's device-lost callback fired):
    /// every later kernel call fails with [`Error::Gpu`]. For testing how a caller, the
    /// [`crate::pipeline::Pipeline`] say, survives losing its GPU mid-run. Returns false, and
    /// does nothing, on the CPU.
    pub fn simulate_device_loss(&mut self) -> bool {
        #[cfg(feature = "gpu")]
        if let Some(g) = &self.gpu {
            g.ctx.mark_lost("simulated");
            return true;
        }
        false
    }

    /// The GPU objects (buffers, bind groups, pipelines) this engine's device has created so
    /// far; `None` on the CPU.
    #[cfg(feature = "gpu")]
    pub fn gpu_creations(&self) -> Option<crate::compute::GpuCreations> {
        self.gpu.as_ref().map(|g| g.ctx.creations())
    }

    /// The submissions and readback waits on this engine's device so far; `None` on the CPU.
    #[cfg(feature = "gpu")]
    pub fn gpu_traffic(&self) -> Option<crate::compute::GpuTraffic> {
        self.gpu.as_ref().map(|g| g.ctx.traffic())
    }

    /// On the GPU, computes the corner scores through fused tiles (`true`, the default) or the
    /// three passes (`false`), for benchmarking one against the other; the corners are the same.
    /// Returns whether a GPU took the setting (`false` on the CPU).
    pub fn set_tiled_corners(&mut self, tiled: bool) -> bool {
        #[cfg(feature = "gpu")]
        {
            self.gpu
                .as_mut()
                .map(|g| g.shi_tomasi.set_tiled(tiled))
                .is_some()
        }
        #[cfg(not(feature = "gpu"))]
        {
            let _ = tiled;
            false
        }
    }

    /// True when the kernels run on a GPU adapter.
    pub fn is_gpu(&self) -> bool {
        #[cfg(feature = "gpu")]
        {
            self.gpu.is_some()
        }
        #[cfg(not(feature = "gpu"))]
        {
            false
        }
    }

    /// True when the kernels run on a software GPU adapter (lavapipe, llvmpipe).
    pub fn is_software_gpu(&self) -> bool {
        #[cfg(feature = "gpu")]
        if let Some(g) = &self.gpu {
            return g.ctx.is_software();
        }
        false
    }

    /// `cpu`, or `gpu: ADAPTER (BACKEND)`.
    pub fn description(&self) -> String {
        #[cfg(feature = "gpu")]
        if let Some(g) = &self.gpu {
            return format!("gpu: {}", g.ctx.adapter_name());
        }
        "cpu".to_string()
    }

    /// How long the GPU's start-up self-test took; `None` on the CPU.
    pub fn self_test_time(&self) -> Option<std::time::Duration> {
        #[cfg(feature = "gpu")]
        if let Some(g) = &self.gpu {
            return Some(g.self_test);
        }
        None
    }

    /// Kernel `shi_tomasi`: the maximum score and the candidates of `img` (in no particular
    /// order), held by the engine until its next call, so that the caller can order them in
    /// place. `mask` must be `Some` exactly when `p.use_mask == 1`.
    pub fn shi_tomasi(
        &mut self,
        p: &ShiTomasiParams,
        img: &[u8],
        mask: Option<&[u8]>,
    ) -> Result<(u32, &mut [Candidate])> {
        #[cfg(feature = "gpu")]
        if let Some(g) = &mut self.gpu {
            let (max, candidates) = g.shi_tomasi.candidates(p, img, mask)?;
            self.gpu_candidates = candidates;
            return Ok((max, &mut self.gpu_candidates));
        }
        if mask.is_some() != (p.use_mask != 0) {
            return Err(Error::param("mask", "given without use_mask, or missing"));
        }
        let max = st::candidates(p, img, mask.unwrap_or(&[]), &mut self.scratch)?;
        Ok((max, self.scratch.candidates_mut()))
    }

    /// Kernel `epipolar_ssd`: the integer result of every point on a rectified pair.
    pub fn epipolar_ssd(
        &mut self,
        p: &SsdParams,
        left: &GrayImage,
        right: &GrayImage,
        points: &[SsdPoint],
    ) -> Result<&[SsdMatch]> {
        check_same_size(left, right)?;
        #[cfg(feature = "gpu")]
        if let Some(g) = &mut self.gpu {
            return g.epipolar_ssd.match_raw(left, right, points, p);
        }
        let n = self
            .threads
            .min(points.len() / MIN_POINTS_PER_THREAD)
            .max(1);
        // A wrong point count is the kernel's error, from the single-thread call.
        if n == 1 || points.len() != p.num_points as usize {
            es::epipolar_ssd(p, left.data(), right.data(), points, &mut self.matches)?;
            return Ok(&self.matches);
        }
        let (l, r) = (left.data(), right.data());
        let parts: Vec<std::thread::Result<std::result::Result<Vec<SsdMatch>, _>>> =
            std::thread::scope(|s| {
                let handles: Vec<_> = points
                    .chunks(points.len().div_ceil(n))
                    .map(|part| {
                        s.spawn(move || {
                            let q = SsdParams {
                                num_points: part.len() as u32,
                                ..*p
                            };
                            let mut out = Vec::with_capacity(part.len());
                            es::epipolar_ssd(&q, l, r, part, &mut out).map(|()| out)
                        })
                    })
                    .collect();
                handles.into_iter().map(|h| h.join()).collect()
            });
        self.matches.clear();
        for part in parts {
            let part = part
                .map_err(|_| Error::param("threads", "a matching thread stopped unexpectedly"))?;
            self.matches.extend(part?);
        }
        Ok(&self.matches)
    }

    /// Kernel `voxelize`: the occupied voxels of `points` at `leaf` (same units), sorted by
    /// key, with centroids.
    pub fn voxelize(&mut self, points: &[[f32; 3]], leaf: f64) -> Result<Vec<Voxel>> {
        #[cfg(feature = "gpu")]
        if let Some(g) = &mut self.gpu {
            return g.voxelize.voxelize(points, leaf);
        }
        Ok(vx::voxelize(points, leaf)?)
    }

    /// Kernel `tcvf`: the voxel keys occupied in every cloud of `history`, sorted.
    pub fn tcvf(&mut self, history: &[&[[i32; 3]]]) -> Result<Vec<[i32; 3]>> {
        #[cfg(feature = "gpu")]
        if let Some(g) = &mut self.gpu {
            return g.tcvf.tcvf(history);
        }
        Ok(tcvf::tcvf(history)?)
    }

    /// Kernel `icp_nn` for `source` against the bucketed map `grid`: the clouds are uploaded
    /// once, then [`IcpNn::correspondences`] runs per iteration.
    pub fn icp_nn<'a>(
        &'a mut self,
        grid: &'a MapGrid,
        source: &'a [[f32; 3]],
    ) -> Result<IcpNn<'a>> {
        nn::check_points("source points", source.len())?;
        #[cfg(feature = "gpu")]
        if let Some(g) = &mut self.gpu {
            g.icp_nn.set_clouds(grid, source)?;
            return Ok(IcpNn(NnInner::Gpu {
                nn: &mut g.icp_nn,
                fit: None,
            }));
        }
        Ok(IcpNn(NnInner::Cpu {
            tree: Box::new(nn::MapTree::from_grid(grid)),
            source,
            fit: None,
            matches: Vec::new(),
            columns: Box::default(),
        }))
    }

    /// Kernels `icp_nn` and then `icp_fit` for `source` against `map` (bucketed as `grid`),
    /// `on_plane` a flag per map point (1 on the plane): the clouds are uploaded once, then
    /// [`IcpNn::fit`] runs per iteration and returns the fit's sums alone.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] when `on_plane` and `map` differ in length or `grid` holds
    /// another number of points.
    pub fn icp_fit<'a>(
        &'a mut self,
        grid: &'a MapGrid,
        source: &'a [[f32; 3]],
        map: &'a [[f32; 3]],
        on_plane: &'a [u32],
    ) -> Result<IcpNn<'a>> {
        if on_plane.len() != map.len() || grid.points.len() != map.len() {
            return Err(Error::param(
                "on_plane",
                format!(
                    "{} flags, {} map points, {} in the grid",
                    on_plane.len(),
                    map.len(),
                    grid.points.len()
                ),
            ));
        }
        nn::check_points("source points", source.len())?;
        #[cfg(feature = "gpu")]
        if let Some(g) = &mut self.gpu {
            g.icp_nn.set_clouds(grid, source)?;
            g.icp_fit.set_map(&g.icp_nn, map, on_plane)?;
            return Ok(IcpNn(NnInner::Gpu {
                nn: &mut g.icp_nn,
                fit: Some(&mut g.icp_fit),
            }));
        }
        Ok(IcpNn(NnInner::Cpu {
            tree: Box::new(nn::MapTree::from_grid(grid)),
            source,
            fit: Some((map, on_plane)),
            matches: Vec::with_capacity(source.len()),
            columns: Box::default(),
        }))
    }

    /// Kernel `rectify`: a remap table held by this engine's backend, to apply to frames.
    pub fn remap(&self, p: &RemapParams, map: &[i32]) -> Result<Remap> {
        #[cfg(feature = "gpu")]
        if let Some(g) = &self.gpu {
            return Ok(Remap(RemapInner::Gpu(Box::new(GpuRectify::new(
                &g.ctx, p, map,
            )?))));
        }
        Ok(Remap(RemapInner::Cpu(remap::ResolvedMap::new(p, map)?)))
    }
}

enum NnInner<'a> {
    /// The CPU searches a KD-tree of the grid's points: the same answers as the grid's search
    /// ([`nn::MapTree`]), in fewer steps.
    Cpu {
        tree: Box<nn::MapTree>,
        source: &'a [[f32; 3]],
        /// The map in its own order and its plane flags, for `icp_fit`.
        fit: Option<(&'a [[f32; 3]], &'a [u32])>,
        /// The last search's matches, for `icp_fit`.
        matches: Vec<(u32, f32)>,
        /// The fit's columns, kept between iterations.
        columns: Box<fit::FitColumns>,
    },
    #[cfg(feature = "gpu")]
    Gpu {
        nn: &'a mut GpuIcpNn,
        fit: Option<&'a mut GpuIcpFit>,
    },
}

/// The `icp_nn` kernel with its clouds in place (see [`Engine::icp_nn`]), and `icp_fit` after
/// it when made by [`Engine::icp_fit`].
pub struct IcpNn<'a>(NnInner<'a>);

impl IcpNn<'_> {
    /// Correspondences under the transform of `p`: `out[i] = (map index or NO_MATCH, d²)` per
    /// source point.
    pub fn correspondences(&mut self, p: &IcpNnParams, out: &mut Vec<(u32, f32)>) -> Result<()> {
        match &mut self.0 {
            NnInner::Cpu { tree, source, .. } => {
                tree.correspondences(p, source, out);
                Ok(())
            }
            #[cfg(feature = "gpu")]
            NnInner::Gpu { nn, .. } => nn.correspondences(p, out),
        }
    }

    /// The search under the transform of `p`, then `icp_fit` with `f` (the same transform and
    /// point count) on its matches: the fit's sums and its state (the median select's, and the
    /// frame the sums are in).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] when this search was made by [`Engine::icp_nn`] (no map for
    /// the fit) or `f` does not match `p`.
    pub fn fit(&mut self, p: &IcpNnParams, f: &IcpFitParams) -> Result<(FitSums, FitState)> {
        if f.num_source != p.num_source || f.transform != p.transform {
            return Err(Error::param(
                "icp_fit",
                "the fit's transform and point count must be the search's".to_string(),
            ));
        }
        let no_map = || Error::param("icp_fit", "made without a map (Engine::icp_nn)".to_string());
        match &mut self.0 {
            NnInner::Cpu {
                tree,
                source,
                fit: map,
                matches,
                columns,
            } => {
                let (map, on_plane) = map.ok_or_else(no_map)?;
                tree.correspondences(p, source, matches);
                Ok(fit::icp_fit_by_columns(
                    f, source, matches, map, on_plane, columns,
                )?)
            }
            #[cfg(feature = "gpu")]
            NnInner::Gpu { nn, fit } => fit.as_mut().ok_or_else(no_map)?.iterate(nn, p, f),
        }
    }
}

enum RemapInner {
    /// The table resolved once ([`remap::ResolvedMap`]; the same pixels as [`remap::rectify`]).
    Cpu(remap::ResolvedMap),
    #[cfg(feature = "gpu")]
    Gpu(Box<GpuRectify>),
}

/// A remap table on one backend (see [`Engine::remap`]).
pub struct Remap(RemapInner);

impl std::fmt::Debug for Remap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match &self.0 {
            RemapInner::Cpu(_) => "Remap(cpu)",
            #[cfg(feature = "gpu")]
            RemapInner::Gpu(_) => "Remap(gpu)",
        })
    }
}

impl Remap {
    /// Remaps `a` through this table and `b` through `other`'s: on the GPU one submit and one
    /// readback for both (a stereo pair), the same images as two [`Remap::apply`] calls.
    pub fn apply_pair(
        &self,
        a: &GrayImage,
        other: &Remap,
        b: &GrayImage,
    ) -> Result<(GrayImage, GrayImage)> {
        match (&self.0, &other.0) {
            #[cfg(feature = "gpu")]
            (RemapInner::Gpu(x), RemapInner::Gpu(y)) => x.rectify_pair(a, y, b),
            _ => Ok((self.apply(a)?, other.apply(b)?)),
        }
    }

    /// Remaps `src` through the table.
    pub fn apply(&self, src: &GrayImage) -> Result<GrayImage> {
        match &self.0 {
            RemapInner::Cpu(resolved) => {
                let p = resolved.params();
                if (src.width(), src.height()) != (p.src_width, p.src_height) {
                    return Err(Error::size_mismatch(
                        (p.src_width, p.src_height),
                        (src.width(), src.height()),
                    ));
                }
                let mut out = GrayImage::zeros(p.dst_width, p.dst_height);
                remap::rectify_resolved(resolved, src.data(), out.data_mut())?;
                Ok(out)
            }
            #[cfg(feature = "gpu")]
            RemapInner::Gpu(g) => g.rectify(src),
        }
    }
}
