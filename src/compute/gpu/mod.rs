//! GPU host code: one [`GpuContext`] holding the device and queue, and one pipeline object per
//! kernel (`shaders/NAME.wgsl` is driven by `src/gpu/NAME.rs`) with persistent buffers.
//!
//! Transfers are explicit: each pipeline uploads its inputs and reads back its outputs in its
//! `run`-style methods and nowhere else.

pub mod epipolar_ssd;
pub mod icp_fit;
pub mod icp_nn;
pub mod rectify;
pub mod self_test;
pub mod shi_tomasi;
pub mod tcvf;
pub mod voxelize;

use std::sync::{Arc, Mutex};

use wgpu::util::DeviceExt;

use crate::{Error, Result};

/// WGSL sources, embedded at build time.
pub mod shaders {
    /// `shaders/shi_tomasi.wgsl`.
    pub const SHI_TOMASI: &str = include_str!("../../../shaders/shi_tomasi.wgsl");
    /// `shaders/epipolar_ssd.wgsl`.
    pub const EPIPOLAR_SSD: &str = include_str!("../../../shaders/epipolar_ssd.wgsl");
    /// `shaders/icp_fit.wgsl`.
    pub const ICP_FIT: &str = include_str!("../../../shaders/icp_fit.wgsl");
    /// `shaders/icp_nn.wgsl`.
    pub const ICP_NN: &str = include_str!("../../../shaders/icp_nn.wgsl");
    /// `shaders/rectify.wgsl`.
    pub const RECTIFY: &str = include_str!("../../../shaders/rectify.wgsl");
    /// `shaders/tcvf.wgsl`.
    pub const TCVF: &str = include_str!("../../../shaders/tcvf.wgsl");
    /// `shaders/voxelize.wgsl`.
    pub const VOXELIZE: &str = include_str!("../../../shaders/voxelize.wgsl");
}

/// The sizes the host code plans its buffers and dispatches against: the device's limits, or
/// lower ones set with [`GpuContext::with_limits`] (tests use that to exercise the split paths
/// on small inputs).
///
/// Every kernel splits its work so that no binding, buffer or dispatch exceeds these, and
/// refuses with [`Error::GpuLimit`] before running when it cannot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GpuLimits {
    /// Largest storage-buffer binding, bytes (`max_storage_buffer_binding_size`).
    pub max_binding: u64,
    /// Largest buffer, bytes (`max_buffer_size`).
    pub max_buffer: u64,
    /// Largest workgroup count per dispatch dimension (`max_compute_workgroups_per_dimension`).
    pub max_groups: u32,
}

impl GpuLimits {
    /// WebGPU's downlevel defaults, the least any adapter we open must offer: 128 MiB bindings,
    /// 256 MiB buffers, 65535 workgroups per dimension. The documented input limits of every
    /// kernel fit these.
    pub const MINIMUM: GpuLimits = GpuLimits {
        max_binding: 128 << 20,
        max_buffer: 256 << 20,
        max_groups: 65535,
    };

    fn of(l: &wgpu::Limits) -> Self {
        Self {
            max_binding: l.max_storage_buffer_binding_size,
            max_buffer: l.max_buffer_size,
            max_groups: l.max_compute_workgroups_per_dimension,
        }
    }

    /// The smaller of each limit.
    pub fn min(self, o: GpuLimits) -> GpuLimits {
        GpuLimits {
            max_binding: self.max_binding.min(o.max_binding),
            max_buffer: self.max_buffer.min(o.max_buffer),
            max_groups: self.max_groups.min(o.max_groups),
        }
    }

    /// The largest buffer the kernels create: every buffer is bound whole, or is a staging copy
    /// of one that is, so it must fit both one binding and one buffer.
    pub fn max_alloc(&self) -> u64 {
        self.max_binding.min(self.max_buffer)
    }
}

/// The part every kernel's host object shares: the context and the compiled entry points of
/// `shaders/NAME.wgsl`, in the order the host runs them.
#[derive(Clone)]
pub(crate) struct Kernel {
    pub(crate) ctx: GpuContext,
    pub(crate) name: &'static str,
    names: Vec<&'static str>,
    pub(crate) entries: Vec<wgpu::ComputePipeline>,
}

impl std::fmt::Debug for Kernel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "kernel {} on {}", self.name, self.ctx.adapter_name())
    }
}

impl Kernel {
    /// Compiles the entry points `names` of `source`, the WGSL of kernel `name`.
    pub(crate) fn new(
        ctx: &GpuContext,
        name: &'static str,
        source: &str,
        names: &[&'static str],
    ) -> Result<Self> {
        let entries = ctx.pipeline(name, source, names)?;
        if entries.len() != names.len() {
            return Err(Error::Gpu(format!("{name}: pipelines missing")));
        }
        Ok(Self {
            ctx: ctx.clone(),
            name,
            names: names.to_vec(),
            entries,
        })
    }

    /// A bind group for entry point `entry` from `(binding, buffer)` pairs: exactly the bindings
    /// that entry point uses.
    pub(crate) fn bind(&self, entry: usize, bindings: &[(u32, &wgpu::Buffer)]) -> wgpu::BindGroup {
        self.ctx
            .bind(self.names[entry], &self.entries[entry], bindings)
    }

    /// Submits `passes` and reads `copies` back through `staging`, in one submit and one wait
    /// ([`GpuContext::run_and_read`]).
    pub(crate) fn run_and_read(
        &self,
        passes: &[Pass<'_>],
        staging: &wgpu::Buffer,
        copies: &[Copy<'_>],
    ) -> Result<Vec<Vec<u8>>> {
        self.ctx.run_and_read(self.name, passes, staging, copies)
    }
}

/// Smallest storage buffer: one element of the largest array element type of any shader.
pub(crate) const MIN_STORAGE: u64 = 64;

/// How many GPU objects a context has created so far: buffers, bind groups and compute
/// pipelines (each shader module with them). A frame after the first creates none of them
/// (`tests/gpu_resources.rs` counts).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GpuCreations {
    /// Buffers (storage, uniform, staging).
    pub buffers: u64,
    /// Bind groups.
    pub bind_groups: u64,
    /// Compute pipelines.
    pub pipelines: u64,
}

/// How often a context has talked to its device so far: command submissions, and the waits
/// for a readback (each a round trip: the CPU stops until the GPU has finished and copied).
/// `tests/gpu_resources.rs` counts them per frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GpuTraffic {
    /// `queue.submit` calls.
    pub submits: u64,
    /// Readbacks waited for.
    pub waits: u64,
}

#[derive(Debug, Default)]
struct CreationCounts {
    buffers: std::sync::atomic::AtomicU64,
    bind_groups: std::sync::atomic::AtomicU64,
    pipelines: std::sync::atomic::AtomicU64,
    submits: std::sync::atomic::AtomicU64,
    waits: std::sync::atomic::AtomicU64,
}

impl CreationCounts {
    fn add(counter: &std::sync::atomic::AtomicU64, n: u64) {
        counter.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
    }
}

/// Device, queue and the adapter they came from. Cheap to clone (wgpu handles are shared).
#[derive(Clone, Debug)]
pub struct GpuContext {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    lost: Arc<Mutex<Option<String>>>,
    limits: GpuLimits,
    /// Shared by the clones: one count per device.
    created: Arc<CreationCounts>,
}

/// Keeps the Vulkan loader's implicit `VK_LAYER_MESA_device_select` layer from probing Wayland
/// and X11 to pick a display GPU (it prints `error: XDG_RUNTIME_DIR is invalid ...` twice on a
/// headless machine). We rank adapters ourselves, so the layer has nothing to add. Its own
/// manifest names `NODEVICE_SELECT=1` as the switch; a value the user set is left alone.
fn quiet_window_system_probing() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if std::env::var_os("NODEVICE_SELECT").is_none() {
            // Set once, before the first Vulkan call of the process, from the thread opening the
            // GPU; Rust's environment lock orders it with every other std::env access.
            std::env::set_var("NODEVICE_SELECT", "1");
        }
    });
}

/// Condenses a wgpu error report (a multi-line "Validation Error / Caused by:" dump) to one line.
pub(crate) fn one_line(report: &str) -> String {
    report
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && *l != "Caused by:" && *l != "Validation Error")
        .collect::<Vec<_>>()
        .join(": ")
}

impl GpuContext {
    /// Opens the best adapter: Vulkan, or GL when Vulkan has none. With
    /// `hardware_only`, software adapters (lavapipe, llvmpipe) are refused. The device asks for
    /// WebGPU's downlevel limits only, so a software Vulkan driver suffices.
    pub fn new(hardware_only: bool) -> Result<Self> {
        quiet_window_system_probing();
        // Vulkan first; GL only when Vulkan has no adapter (its EGL probing is noisy and slow).
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        desc.backends = wgpu::Backends::VULKAN;
        let mut instance = wgpu::Instance::new(desc);
        let mut adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::VULKAN));
        if adapters.is_empty() {
            let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
            desc.backends = wgpu::Backends::GL;
            instance = wgpu::Instance::new(desc);
            adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::GL));
        }
        let rank = |a: &wgpu::Adapter| {
            let i = a.get_info();
            let kind = match i.device_type {
                wgpu::DeviceType::DiscreteGpu => 0,
                wgpu::DeviceType::IntegratedGpu => 1,
                wgpu::DeviceType::VirtualGpu => 2,
                wgpu::DeviceType::Other => 3,
                wgpu::DeviceType::Cpu => 4,
            };
            // Prefer Vulkan over GL for the same kind of device.
            (kind, i.backend != wgpu::Backend::Vulkan)
        };
        let mut candidates: Vec<wgpu::Adapter> = adapters
            .into_iter()
            .filter(|a| {
                a.get_downlevel_capabilities()
                    .flags
                    .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS)
            })
            .filter(|a| !hardware_only || a.get_info().device_type != wgpu::DeviceType::Cpu)
            .collect();
        candidates.sort_by_key(rank);
        let adapter = candidates.into_iter().next().ok_or_else(|| {
            Error::NoAdapter(if hardware_only {
                "no hardware adapter with compute shaders".into()
            } else {
                "no adapter with compute shaders (install mesa-vulkan-drivers for lavapipe)".into()
            })
        })?;
        let info = adapter.get_info();
        // The adapter's real limits, which are often larger than the downlevel defaults: fewer,
        // larger chunks. Below the minimum every kernel is planned for, the adapter is refused.
        let required_limits = adapter.limits();
        let limits = GpuLimits::of(&required_limits);
        if limits.min(GpuLimits::MINIMUM) != GpuLimits::MINIMUM {
            return Err(Error::NoAdapter(format!(
                "{}: limits {limits:?} are below the minimum {:?}",
                info.name,
                GpuLimits::MINIMUM
            )));
        }
        let desc = wgpu::DeviceDescriptor {
            label: Some("aerograsp"),
            required_features: wgpu::Features::empty(),
            required_limits,
            ..Default::default()
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc)).map_err(|e| {
            Error::NoAdapter(format!("{}: {}", info.name, one_line(&e.to_string())))
        })?;
        let lost = Arc::new(Mutex::new(None));
        let flag = lost.clone();
        device.set_device_lost_callback(move |reason, message| {
            if let Ok(mut g) = flag.lock() {
                *g = Some(format!("device lost ({reason:?}): {message}"));
            }
        });
        Ok(Self {
            device,
            queue,
            info,
            lost,
            limits,
            created: Arc::default(),
        })
    }

    /// The GPU objects created on this device so far.
    pub fn creations(&self) -> GpuCreations {
        use std::sync::atomic::Ordering::Relaxed;
        let c = &self.created;
        GpuCreations {
            buffers: c.buffers.load(Relaxed),
            bind_groups: c.bind_groups.load(Relaxed),
            pipelines: c.pipelines.load(Relaxed),
        }
    }

    /// The submissions and readback waits on this device so far.
    pub fn traffic(&self) -> GpuTraffic {
        use std::sync::atomic::Ordering::Relaxed;
        GpuTraffic {
            submits: self.created.submits.load(Relaxed),
            waits: self.created.waits.load(Relaxed),
        }
    }

    /// A capacity for `n` elements of `elem` bytes that later inputs can reuse: the next power
    /// of two, but never above what one allocation holds (and never below `n`).
    pub(crate) fn capacity(&self, n: usize, elem: u64) -> usize {
        (n.next_power_of_two() as u64)
            .min(self.limits.max_alloc() / elem.max(1))
            .max(n as u64) as usize
    }

    /// The limits the kernels plan against.
    pub fn limits(&self) -> GpuLimits {
        self.limits
    }

    /// This context with its planning limits lowered to `limits` (never raised above the
    /// device's). Kernels built from the returned context split their work at these sizes.
    pub fn with_limits(&self, limits: GpuLimits) -> Self {
        Self {
            limits: self.limits.min(limits),
            ..self.clone()
        }
    }

    /// The error for a buffer of `bytes` above the binding limit.
    pub(crate) fn limit_error(
        &self,
        kernel: &'static str,
        what: &'static str,
        bytes: u64,
    ) -> Error {
        Error::GpuLimit {
            kernel,
            what,
            limit: "max_storage_buffer_binding_size",
            asked: bytes,
            max: self.limits.max_binding,
        }
    }

    /// Refuses a binding of `bytes` that exceeds the binding limit, naming `kernel` and `what`.
    pub(crate) fn check_binding(
        &self,
        kernel: &'static str,
        what: &'static str,
        bytes: u64,
    ) -> Result<()> {
        if bytes > self.limits.max_binding {
            return Err(self.limit_error(kernel, what, bytes));
        }
        Ok(())
    }

    /// Refuses `groups` workgroups in one dispatch dimension beyond the limit.
    pub(crate) fn check_groups(
        &self,
        kernel: &'static str,
        what: &'static str,
        groups: u32,
    ) -> Result<()> {
        if groups > self.limits.max_groups {
            return Err(Error::GpuLimit {
                kernel,
                what,
                limit: "max_compute_workgroups_per_dimension",
                asked: u64::from(groups),
                max: u64::from(self.limits.max_groups),
            });
        }
        Ok(())
    }

    /// Workgroup counts for `n` items in 1-D groups of 64, folded into a second dimension past
    /// the per-dimension limit; shaders rebuild the index as
    /// `gid.x + gid.y · num_workgroups.x · 64`.
    pub(crate) fn groups_1d(&self, n: u32) -> Result<[u32; 3]> {
        self.fold_groups(groups(n, 64))
    }

    /// `g` workgroups in one dimension, folded into a second past the per-dimension limit;
    /// shaders rebuild the workgroup's index as `wid.x + wid.y · num_workgroups.x`.
    pub(crate) fn fold_groups(&self, g: u32) -> Result<[u32; 3]> {
        let m = self.limits.max_groups;
        if g <= m {
            Ok([g, 1, 1])
        } else if g.div_ceil(m) <= m {
            Ok([m, g.div_ceil(m), 1])
        } else {
            Err(Error::GpuLimit {
                kernel: "dispatch",
                what: "workgroups",
                limit: "max_compute_workgroups_per_dimension",
                asked: u64::from(g),
                max: u64::from(m),
            })
        }
    }

    /// Adapter name and backend, e.g. `llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan)`.
    pub fn adapter_name(&self) -> String {
        format!("{} ({:?})", self.info.name, self.info.backend)
    }

    /// True for a software adapter such as lavapipe.
    pub fn is_software(&self) -> bool {
        self.info.device_type == wgpu::DeviceType::Cpu
    }

    /// The wgpu device.
    pub fn device(&self) -> &wgpu::Device {
        &self.device
    }

    /// The wgpu queue.
    pub fn queue(&self) -> &wgpu::Queue {
        &self.queue
    }

    /// Marks the device lost, as wgpu's device-lost callback does: every later call on this
    /// context fails with [`Error::Gpu`] `device lost …`. For tests of what a lost GPU does to a
    /// caller ([`crate::Engine::simulate_device_loss`]).
    pub(crate) fn mark_lost(&self, why: &str) {
        if let Ok(mut g) = self.lost.lock() {
            *g = Some(format!("device lost ({why})"));
        }
    }

    fn check_lost(&self) -> Result<()> {
        match self.lost.lock() {
            Ok(g) => match g.as_ref() {
                Some(m) => Err(Error::Gpu(m.clone())),
                None => Ok(()),
            },
            Err(_) => Err(Error::Gpu("device-lost flag poisoned".into())),
        }
    }

    /// Runs `f` inside validation and out-of-memory error scopes and turns a captured error or a
    /// lost device into [`Error::Gpu`].
    pub(crate) fn scoped<T>(&self, what: &str, f: impl FnOnce() -> T) -> Result<T> {
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let val = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        let v = pollster::block_on(val.pop());
        let o = pollster::block_on(oom.pop());
        if let Some(e) = v.or(o) {
            return Err(Error::Gpu(format!("{what}: {}", one_line(&e.to_string()))));
        }
        self.check_lost()?;
        Ok(out)
    }

    /// Compiles `entry` of a WGSL `source` into a compute pipeline with an automatic layout.
    pub(crate) fn pipeline(
        &self,
        label: &str,
        source: &str,
        entries: &[&str],
    ) -> Result<Vec<wgpu::ComputePipeline>> {
        self.scoped(label, || {
            let module = self
                .device
                .create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(label),
                    source: wgpu::ShaderSource::Wgsl(source.into()),
                });
            CreationCounts::add(&self.created.pipelines, entries.len() as u64);
            entries
                .iter()
                .map(|entry| {
                    self.device
                        .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                            label: Some(entry),
                            layout: None,
                            module: &module,
                            entry_point: Some(entry),
                            compilation_options: Default::default(),
                            cache: None,
                        })
                })
                .collect()
        })
    }

    /// A storage buffer of `size` bytes that can be copied from and written to; at least
    /// [`MIN_STORAGE`] bytes, so that an empty input still binds one element of any array.
    pub(crate) fn storage(&self, label: &str, size: u64) -> wgpu::Buffer {
        CreationCounts::add(&self.created.buffers, 1);
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: size.max(MIN_STORAGE).next_multiple_of(4),
            usage: wgpu::BufferUsages::STORAGE
                | wgpu::BufferUsages::COPY_SRC
                | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    /// A uniform buffer holding `value`.
    pub(crate) fn uniform<T: bytemuck::Pod>(&self, label: &str, value: &T) -> wgpu::Buffer {
        CreationCounts::add(&self.created.buffers, 1);
        self.device
            .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: bytemuck::bytes_of(value),
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            })
    }

    /// A readback buffer of `size` bytes (at least [`MIN_STORAGE`], so that it also holds any
    /// kernel's small state).
    pub(crate) fn staging(&self, label: &str, size: u64) -> wgpu::Buffer {
        CreationCounts::add(&self.created.buffers, 1);
        self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: size.max(MIN_STORAGE).next_multiple_of(4),
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        })
    }

    /// Copies `size` bytes of `src` into `staging`, waits, and returns them.
    pub(crate) fn read(
        &self,
        src: &wgpu::Buffer,
        staging: &wgpu::Buffer,
        size: u64,
    ) -> Result<Vec<u8>> {
        let mut out = self.run_and_read("readback", &[], staging, &[Copy::new(src, 0, size)])?;
        Ok(out.pop().unwrap_or_default())
    }

    /// The one submit-and-readback ritual: encodes one compute pass per `(pipeline, bind
    /// group, workgroups)`, then copies each of `copies` into `staging` one after another (at
    /// 4-byte offsets), submits that once, waits once, and returns each copy's bytes. A kernel
    /// that reads a count and then that many results copies its state and a prefix of the
    /// results together ([`Copy`]), so that most calls take one round trip.
    pub(crate) fn run_and_read(
        &self,
        label: &str,
        passes: &[Pass<'_>],
        staging: &wgpu::Buffer,
        copies: &[Copy<'_>],
    ) -> Result<Vec<Vec<u8>>> {
        let mut out = self.run_and_read_all(label, passes, &[(staging, copies)])?;
        Ok(out.pop().unwrap_or_default())
    }

    /// [`Self::run_and_read`] into several staging buffers (two kernels' results, say): one
    /// submit, one wait; the bytes of each target's copies, in order.
    pub(crate) fn run_and_read_all(
        &self,
        label: &str,
        passes: &[Pass<'_>],
        targets: &[(&wgpu::Buffer, &[Copy<'_>])],
    ) -> Result<Vec<Vec<Vec<u8>>>> {
        // Each copy's offset in its staging buffer, and how much of each is used.
        let mut layout = Vec::with_capacity(targets.len());
        for (staging, copies) in targets {
            let mut at = Vec::with_capacity(copies.len());
            let mut end = 0u64;
            for c in copies.iter() {
                at.push(end);
                end += c.size.next_multiple_of(4);
            }
            if end > staging.size() {
                return Err(Error::Gpu(format!(
                    "{label}: {end} bytes to read back, the staging buffer holds {}",
                    staging.size()
                )));
            }
            layout.push((at, end));
        }
        self.scoped(label, || {
            let mut enc = self
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) });
            encode_passes(&mut enc, label, passes);
            for ((staging, copies), (at, _)) in targets.iter().zip(&layout) {
                for (c, &off) in copies.iter().zip(at) {
                    let n = c.size.next_multiple_of(4);
                    if n > 0 {
                        enc.copy_buffer_to_buffer(c.src, c.offset, staging, off, n);
                    }
                }
            }
            self.queue.submit([enc.finish()]);
            CreationCounts::add(&self.created.submits, 1);
        })?;
        // Map every used staging buffer, then wait once for all of them.
        let mut pending = Vec::new();
        for ((staging, _), (_, end)) in targets.iter().zip(&layout) {
            if *end == 0 {
                pending.push(None);
                continue;
            }
            let (tx, rx) = std::sync::mpsc::channel();
            staging
                .slice(..*end)
                .map_async(wgpu::MapMode::Read, move |r| {
                    let _ = tx.send(r);
                });
            pending.push(Some(rx));
        }
        if pending.iter().any(Option::is_some) {
            self.device
                .poll(wgpu::PollType::wait_indefinitely())
                .map_err(|e| Error::Gpu(format!("poll: {e}")))?;
            CreationCounts::add(&self.created.waits, 1);
        }
        let mut out = Vec::with_capacity(targets.len());
        for (((staging, copies), (at, end)), rx) in targets.iter().zip(&layout).zip(pending) {
            let Some(rx) = rx else {
                out.push(vec![Vec::new(); copies.len()]);
                continue;
            };
            rx.recv()
                .map_err(|_| Error::Gpu("map callback dropped".into()))?
                .map_err(|e| Error::Gpu(format!("map: {e}")))?;
            let slice = staging.slice(..*end);
            let bytes = {
                let view = slice
                    .get_mapped_range()
                    .map_err(|e| Error::Gpu(format!("map range: {e}")))?;
                copies
                    .iter()
                    .zip(at)
                    .map(|(c, &off)| view[off as usize..(off + c.size) as usize].to_vec())
                    .collect()
            };
            staging.unmap();
            out.push(bytes);
        }
        self.check_lost()?;
        Ok(out)
    }

    /// Whether `other` talks to the same device (a clone of this context).
    pub(crate) fn same_device(&self, other: &GpuContext) -> bool {
        Arc::ptr_eq(&self.created, &other.created)
    }

    /// Encodes one compute pass per `(pipeline, bind group, workgroups)` and submits them.
    pub(crate) fn dispatch(&self, label: &str, passes: &[Pass<'_>]) -> Result<()> {
        self.scoped(label, || {
            let mut enc = self
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some(label) });
            encode_passes(&mut enc, label, passes);
            self.queue.submit([enc.finish()]);
            CreationCounts::add(&self.created.submits, 1);
        })
    }

    /// A bind group for group 0 of `pipeline` from `(binding, buffer)` pairs.
    pub(crate) fn bind(
        &self,
        label: &str,
        pipeline: &wgpu::ComputePipeline,
        entries: &[(u32, &wgpu::Buffer)],
    ) -> wgpu::BindGroup {
        let entries: Vec<wgpu::BindGroupEntry> = entries
            .iter()
            .map(|(binding, buffer)| wgpu::BindGroupEntry {
                binding: *binding,
                resource: buffer.as_entire_binding(),
            })
            .collect();
        CreationCounts::add(&self.created.bind_groups, 1);
        self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(label),
            layout: &pipeline.get_bind_group_layout(0),
            entries: &entries,
        })
    }
}

/// One compute pass: a pipeline, its bind group and the workgroup counts.
pub(crate) type Pass<'a> = (&'a wgpu::ComputePipeline, &'a wgpu::BindGroup, [u32; 3]);

/// `size` bytes of `src` from `offset`, to read back ([`GpuContext::run_and_read`]).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Copy<'a> {
    src: &'a wgpu::Buffer,
    offset: u64,
    size: u64,
}

impl<'a> Copy<'a> {
    /// `size` bytes of `src` from `offset`, cut to what `src` holds (a speculative prefix of
    /// results may ask for more than the buffer has).
    pub(crate) fn new(src: &'a wgpu::Buffer, offset: u64, size: u64) -> Self {
        let size = size.min(src.size().saturating_sub(offset));
        Self { src, offset, size }
    }
}

/// The results of a kernel that returns a count and then that many of them (corner
/// candidates, voxels): a guess of them is read back with the count, twice the last count and
/// at least [`Self::MIN_GUESS`], and the rest only when the guess was short.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct CountedResults {
    last: u64,
}

impl CountedResults {
    /// Fewest results read back with the count.
    const MIN_GUESS: u64 = 4096;

    /// A staging buffer for `head` (the count, a kernel's state) and then a guess of the
    /// `results`. Sized by both buffers as created, which are at least [`MIN_STORAGE`] bytes:
    /// a guess is cut to what `results` holds ([`Copy::new`]), so it may read it whole.
    pub(crate) fn staging(
        ctx: &GpuContext,
        label: &str,
        head: &wgpu::Buffer,
        results: &wgpu::Buffer,
    ) -> wgpu::Buffer {
        ctx.staging(label, head.size() + results.size())
    }

    /// The guess for results of `elem` bytes, bytes.
    pub(crate) fn guess_bytes(&self, elem: u64) -> u64 {
        (2 * self.last).max(Self::MIN_GUESS) * elem
    }

    /// The bytes of `count` results of `elem` bytes: from `prefix` (what came back with the
    /// count) when it holds them, else read again from `src` through `staging`. The count
    /// becomes the next guess's base.
    pub(crate) fn finish(
        &mut self,
        ctx: &GpuContext,
        count: u64,
        elem: u64,
        mut prefix: Vec<u8>,
        src: &wgpu::Buffer,
        staging: &wgpu::Buffer,
    ) -> Result<Vec<u8>> {
        self.last = count;
        let size = count * elem;
        if size <= prefix.len() as u64 {
            prefix.truncate(size as usize);
            Ok(prefix)
        } else {
            ctx.read(src, staging, size)
        }
    }
}

/// One compute pass per `(pipeline, bind group, workgroups)` into `enc`.
fn encode_passes(enc: &mut wgpu::CommandEncoder, label: &str, passes: &[Pass<'_>]) {
    for (pipeline, group, [x, y, z]) in passes {
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(label),
            timestamp_writes: None,
        });
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, *group, &[]);
        pass.dispatch_workgroups(*x, *y, *z);
    }
}

/// Packs bytes four to a little-endian word, as the shaders read images.
pub fn pack_bytes(bytes: &[u8]) -> Vec<u32> {
    bytes
        .chunks(4)
        .map(|c| {
            c.iter()
                .enumerate()
                .fold(0u32, |w, (i, &b)| w | (u32::from(b) << (8 * i)))
        })
        .collect()
}

/// Workgroup counts covering `n` items with groups of `size`.
pub(crate) fn groups(n: u32, size: u32) -> u32 {
    n.div_ceil(size).max(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wgpu_reports_become_one_line() {
        let report = "Validation Error\n\nCaused by:\n  In Device::create_bind_group, label = 'x'\n    Buffer binding 4 range 167772160 exceeds `max_*_buffer_binding_size` limit 134217728\n";
        assert_eq!(
            one_line(report),
            "In Device::create_bind_group, label = 'x': Buffer binding 4 range 167772160 exceeds `max_*_buffer_binding_size` limit 134217728"
        );
        assert_eq!(one_line("plain"), "plain");
    }

    #[test]
    fn workgroups_fold_into_a_second_dimension() {
        assert_eq!(groups(0, 64), 1);
        assert_eq!(groups(65, 64), 2);
    }
}
