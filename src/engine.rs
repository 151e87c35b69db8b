//! [`Engine`]: every kernel (stereo front end and map stages) on the backend chosen once, with
//! buffers reused across frames.

use crate::backend::Backend;
use crate::calib::{Rectification, RectifiedStereo};
use crate::corners::{Corner, CornerParams, CpuShiTomasi};
use crate::fallback::epipolar_ssd::{SsdMatch, SsdParams, SsdPoint};
use crate::fallback::rectify::{self as remap, RemapParams};
use crate::fallback::GrayImage;
use crate::stereo::{self, CpuMatcher, MatchParams, StereoMatch};
use crate::{Error, Result};

use crate::fallback::voxelize::Voxel;
#[cfg(feature = "gpu")]
use crate::gpu::{
    epipolar_ssd::GpuEpipolarSsd, icp_nn::GpuIcpNn, rectify::GpuRectify, shi_tomasi::GpuShiTomasi,
    tcvf::GpuTcvf, voxelize::GpuVoxelize, GpuContext,
};
use crate::icp::{IcpParams, IcpResult};

#[cfg(feature = "gpu")]
struct GpuStages {
    ctx: GpuContext,
    self_test: std::time::Duration,
    corners: GpuShiTomasi,
    matcher: GpuEpipolarSsd,
    voxelize: GpuVoxelize,
    tcvf: GpuTcvf,
    icp_nn: GpuIcpNn,
}

/// The kernels of the stereo front end on one backend. Build it once and feed it frames.
pub struct Engine {
    cpu_corners: CpuShiTomasi,
    cpu_matcher: CpuMatcher,
    #[cfg(feature = "gpu")]
    gpu: Option<GpuStages>,
    warning: Option<String>,
}

impl std::fmt::Debug for Engine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.description())
    }
}

impl Engine {
    /// Resolves `backend`: `Cpu` always works; `Gpu` opens any adapter (software ones included)
    /// or fails with [`Error::NoAdapter`]; `Auto` takes a hardware adapter when there is one and
    /// the CPU otherwise.
    ///
    /// A GPU is used only after it passes the known-answer self-test
    /// ([`crate::gpu::self_test`]): every kernel once on a built-in input, compared with its CPU
    /// twin. On a mismatch `Gpu` fails with [`Error::SelfTest`] and `Auto` falls back to the CPU
    /// and says why in [`Engine::warning`].
    pub fn new(backend: Backend) -> Result<Self> {
        #[cfg_attr(
            not(feature = "gpu"),
            allow(unused_mut, reason = "set only by the GPU path")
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
            cpu_corners: CpuShiTomasi::default(),
            cpu_matcher: CpuMatcher::default(),
            #[cfg(feature = "gpu")]
            gpu,
            warning,
        })
    }

    /// Why this engine runs on the CPU although `Auto` found a GPU (the GPU failed its
    /// self-test), as one line; `None` otherwise.
    pub fn warning(&self) -> Option<&str> {
        self.warning.as_deref()
    }

    #[cfg(feature = "gpu")]
    fn open_gpu(hardware_only: bool) -> Result<GpuStages> {
        let ctx = GpuContext::new(hardware_only)?;
        let mut corners = GpuShiTomasi::new(&ctx)?;
        let mut matcher = GpuEpipolarSsd::new(&ctx)?;
        let mut voxelize = GpuVoxelize::new(&ctx)?;
        let mut tcvf = GpuTcvf::new(&ctx)?;
        let mut icp_nn = GpuIcpNn::new(&ctx)?;
        let t0 = std::time::Instant::now();
        crate::gpu::self_test::run(
            &ctx,
            crate::gpu::self_test::Kernels {
                corners: &mut corners,
                matcher: &mut matcher,
                voxelize: &mut voxelize,
                tcvf: &mut tcvf,
                icp_nn: &mut icp_nn,
            },
        )?;
        Ok(GpuStages {
            ctx,
            self_test: t0.elapsed(),
            corners,
            matcher,
            voxelize,
            tcvf,
            icp_nn,
        })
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

    /// Shi–Tomasi corners of `img`, strongest first. `mask`: non-zero pixels may hold corners.
    pub fn corners(
        &mut self,
        img: &GrayImage,
        mask: Option<&GrayImage>,
        params: &CornerParams,
    ) -> Result<Vec<Corner>> {
        #[cfg(feature = "gpu")]
        if let Some(g) = &mut self.gpu {
            return g.corners.detect(img, mask, params);
        }
        self.cpu_corners.detect(img, mask, params)
    }

    /// The kernel's integer results for `points` on a rectified pair.
    pub fn match_raw(
        &mut self,
        left: &GrayImage,
        right: &GrayImage,
        points: &[SsdPoint],
        kp: &SsdParams,
    ) -> Result<Vec<SsdMatch>> {
        #[cfg(feature = "gpu")]
        if let Some(g) = &mut self.gpu {
            return g
                .matcher
                .match_raw(left, right, points, kp)
                .map(<[SsdMatch]>::to_vec);
        }
        self.cpu_matcher
            .match_raw(left, right, points, kp)
            .map(<[SsdMatch]>::to_vec)
    }

    /// Matches `corners` of the rectified left image in the rectified right image and
    /// triangulates them with `calib`.
    pub fn match_corners(
        &mut self,
        left: &GrayImage,
        right: &GrayImage,
        corners: &[Corner],
        params: &MatchParams,
        calib: &RectifiedStereo,
    ) -> Result<Vec<StereoMatch>> {
        stereo::check_pair(left, right)?;
        if (left.width(), left.height()) != (calib.width, calib.height) {
            return Err(Error::size_mismatch(
                (left.width(), left.height()),
                (calib.width, calib.height),
            ));
        }
        let points = stereo::points_of(corners);
        let kp = params.kernel_params(left.width(), left.height(), points.len())?;
        let raw = self.match_raw(left, right, &points, &kp)?;
        Ok(stereo::finish(&points, &raw, &kp, params, calib))
    }

    /// Occupied voxels of `points` at `leaf` (same units), sorted by key, with centroids.
    pub fn voxelize(&mut self, points: &[[f32; 3]], leaf: f64) -> Result<Vec<Voxel>> {
        #[cfg(feature = "gpu")]
        if let Some(g) = &mut self.gpu {
            return g.voxelize.voxelize(points, leaf);
        }
        crate::fallback::voxelize::voxelize(points, leaf)?
            .map_err(|e| Error::param("cloud", format!("cannot voxelise at leaf {leaf}: {e}")))
    }

    /// TCVF: the voxel keys occupied in every cloud of the history, sorted.
    pub fn tcvf(&mut self, history: &[&[[i32; 3]]]) -> Result<Vec<[i32; 3]>> {
        #[cfg(feature = "gpu")]
        if let Some(g) = &mut self.gpu {
            return g.tcvf.tcvf(history);
        }
        Ok(crate::fallback::tcvf::tcvf(history)?)
    }

    /// Point-to-point ICP of `source` to `map` from `init` (source → map), correspondences on
    /// this engine's backend.
    pub fn icp(
        &mut self,
        source: &[[f32; 3]],
        map: &[[f32; 3]],
        init: &nalgebra::Matrix4<f64>,
        params: &IcpParams,
    ) -> Result<IcpResult> {
        crate::fallback::icp_nn::check_points("source points", source.len())?;
        let grid = crate::fallback::icp_nn::MapGrid::new(map, params.max_correspondence as f32)?;
        #[cfg(feature = "gpu")]
        if let Some(g) = &mut self.gpu {
            g.icp_nn.set_clouds(&grid, source)?;
            let nn = &mut g.icp_nn;
            return crate::icp::align(source, map, &grid, init, params, &mut |p, out| {
                nn.correspondences(p, out)
            });
        }
        let gr = &grid;
        crate::icp::align(source, map, &grid, init, params, &mut |p, out| {
            crate::fallback::icp_nn::icp_nn(p, gr, source, out);
            Ok(())
        })
    }

    /// A rectifier for a raw pair, on this engine's backend, holding both tables.
    pub fn rectifier(&self, rect: &Rectification) -> Result<Rectifier> {
        let params = rect.remap_params();
        #[cfg(feature = "gpu")]
        if let Some(g) = &self.gpu {
            let left = GpuRectify::new(&g.ctx, &params, &rect.left_map)?;
            let right = GpuRectify::new(&g.ctx, &params, &rect.right_map)?;
            return Ok(Rectifier {
                params,
                inner: RectifierInner::Gpu(Box::new((left, right))),
            });
        }
        Ok(Rectifier {
            params,
            inner: RectifierInner::Cpu(rect.left_map.clone(), rect.right_map.clone()),
        })
    }
}

enum RectifierInner {
    Cpu(Vec<i32>, Vec<i32>),
    #[cfg(feature = "gpu")]
    Gpu(Box<(GpuRectify, GpuRectify)>),
}

/// Remaps raw stereo pairs into rectified ones (see [`Engine::rectifier`]).
pub struct Rectifier {
    params: RemapParams,
    inner: RectifierInner,
}

impl std::fmt::Debug for Rectifier {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Rectifier")
            .field("params", &self.params)
            .finish()
    }
}

impl Rectifier {
    /// The rectified left and right images.
    pub fn rectify_pair(
        &self,
        left: &GrayImage,
        right: &GrayImage,
    ) -> Result<(GrayImage, GrayImage)> {
        stereo::check_pair(left, right)?;
        match &self.inner {
            RectifierInner::Cpu(lm, rm) => {
                let p = &self.params;
                if (left.width(), left.height()) != (p.src_width, p.src_height) {
                    return Err(Error::size_mismatch(
                        (p.src_width, p.src_height),
                        (left.width(), left.height()),
                    ));
                }
                let mut out_l = GrayImage::zeros(p.dst_width, p.dst_height);
                let mut out_r = GrayImage::zeros(p.dst_width, p.dst_height);
                remap::rectify(p, left.data(), lm, out_l.data_mut())?;
                remap::rectify(p, right.data(), rm, out_r.data_mut())?;
                Ok((out_l, out_r))
            }
            #[cfg(feature = "gpu")]
            RectifierInner::Gpu(g) => Ok((g.0.rectify(left)?, g.1.rectify(right)?)),
        }
    }
}
