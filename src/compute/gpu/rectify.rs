//! Host side of `shaders/rectify.wgsl`: [`aerograsp_fallback::rectify`] on the GPU. One
//! [`GpuRectify`] holds one remap table on the device (a calibration gives one per camera), so a
//! stream of frames uploads only the images.

use crate::compute::gpu::{pack_bytes, shaders, Copy, GpuContext, Kernel, Pass};
use crate::fallback::rectify::RemapParams;
use crate::fallback::GrayImage;
use crate::{Error, Result};

/// GPU remap through a fixed table. Same results as [`aerograsp_fallback::rectify::rectify`].
#[derive(Debug)]
pub struct GpuRectify {
    k: Kernel,
    params: RemapParams,
    src: wgpu::Buffer,
    dst: wgpu::Buffer,
    staging: wgpu::Buffer,
    group: wgpu::BindGroup,
}

impl GpuRectify {
    /// Compiles the kernel and uploads `map` (two fixed-point `i32` per destination pixel).
    pub fn new(ctx: &GpuContext, params: &RemapParams, map: &[i32]) -> Result<Self> {
        crate::fallback::rectify::check_table(params, map)?;
        let dst_len = params.dst_width as usize * params.dst_height as usize;
        let k = Kernel::new(ctx, "rectify", shaders::RECTIFY, &["main"])?;
        let src_bytes = (params.src_width as u64 * params.src_height as u64).div_ceil(4) * 4;
        let dst_bytes = (dst_len as u64).div_ceil(4) * 4;
        ctx.check_binding("rectify", "source image", src_bytes)?;
        ctx.check_binding("rectify", "remap table (one component)", dst_len as u64 * 4)?;
        let (xs, ys): (Vec<i32>, Vec<i32>) = map.chunks_exact(2).map(|c| (c[0], c[1])).unzip();
        let (src, dst, staging, group) = ctx.scoped("rectify buffers", || {
            let uniform = ctx.uniform("remap params", params);
            let src = ctx.storage("remap src", src_bytes);
            let table_x = ctx.storage("remap table x", dst_len as u64 * 4);
            let table_y = ctx.storage("remap table y", dst_len as u64 * 4);
            ctx.queue()
                .write_buffer(&table_x, 0, bytemuck::cast_slice(&xs));
            ctx.queue()
                .write_buffer(&table_y, 0, bytemuck::cast_slice(&ys));
            let dst = ctx.storage("remap dst", dst_bytes);
            let staging = ctx.staging("remap staging", dst_bytes);
            let group = k.bind(
                0,
                &[
                    (0, &uniform),
                    (1, &src),
                    (2, &table_x),
                    (3, &dst),
                    (4, &table_y),
                ],
            );
            (src, dst, staging, group)
        })?;
        Ok(Self {
            k,
            params: *params,
            src,
            dst,
            staging,
            group,
        })
    }

    /// Remaps `a` through this table and `b` through `other`'s (on the same device) in one
    /// submit and one readback: a stereo pair's two images.
    pub fn rectify_pair(
        &self,
        a: &GrayImage,
        other: &GpuRectify,
        b: &GrayImage,
    ) -> Result<(GrayImage, GrayImage)> {
        if !self.k.ctx.same_device(&other.k.ctx) {
            return Ok((self.rectify(a)?, other.rectify(b)?));
        }
        let (pa, ga) = self.upload(a)?;
        let (pb, gb) = other.upload(b)?;
        let back = self.k.ctx.run_and_read_all(
            "rectify",
            &[pa, pb],
            &[
                (&self.staging, &[Copy::new(&self.dst, 0, ga)]),
                (&other.staging, &[Copy::new(&other.dst, 0, gb)]),
            ],
        )?;
        let mut images = back.into_iter().map(|mut v| v.pop().unwrap_or_default());
        let first = self.image(images.next().unwrap_or_default())?;
        let second = other.image(images.next().unwrap_or_default())?;
        Ok((first, second))
    }

    /// The remapped image from the bytes read back.
    fn image(&self, mut bytes: Vec<u8>) -> Result<GrayImage> {
        let p = &self.params;
        bytes.truncate(p.dst_width as usize * p.dst_height as usize);
        Ok(GrayImage::new(p.dst_width, p.dst_height, bytes)?)
    }

    /// Checks `src` against the table, uploads it, and returns the pass that remaps it and
    /// the size of its result, bytes.
    fn upload(&self, src: &GrayImage) -> Result<(Pass<'_>, u64)> {
        let p = &self.params;
        if (src.width(), src.height()) != (p.src_width, p.src_height) {
            return Err(Error::size_mismatch(
                (p.src_width, p.src_height),
                (src.width(), src.height()),
            ));
        }
        let dst_len = u64::from(p.dst_width) * u64::from(p.dst_height);
        let words = u32::try_from(dst_len.div_ceil(4))
            .map_err(|_| Error::param("image", "too large".to_string()))?;
        self.k.ctx.queue().write_buffer(
            &self.src,
            0,
            bytemuck::cast_slice(&pack_bytes(src.data())),
        );
        let pass = (
            &self.k.entries[0],
            &self.group,
            self.k.ctx.groups_1d(words)?,
        );
        Ok((pass, dst_len))
    }

    /// Remaps `src` through the table.
    pub fn rectify(&self, src: &GrayImage) -> Result<GrayImage> {
        let (pass, size) = self.upload(src)?;
        let mut out =
            self.k
                .run_and_read(&[pass], &self.staging, &[Copy::new(&self.dst, 0, size)])?;
        self.image(out.pop().unwrap_or_default())
    }
}
