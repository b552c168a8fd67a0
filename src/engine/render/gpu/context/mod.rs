//! The device: adapter and queue, the compute pipelines, buffers that grow and are reused
//! across batches, and [`GpuContext::run`], which uploads a [`Batch`]'s samples, dispatches
//! rows (the samples' Gaussians) → the tile binning (bin.wgsl with scan.wgsl's prefix sums)
//! → forward → loss → backward → reduce → adjoint (the expansion's adjoint per sample) →
//! stroke_grad (its sums per stroke) in one submission, and reads back the number of tile
//! entries (checked against the planned bound), the per-tile loss sums, every stroke's
//! gradient and (for renders) the transmittance. The per-Gaussian and per-sample gradients
//! stay on the device, and so do the targets of recent jobs ([`super::targets`]: a fit's
//! target is uploaded once, not every iteration).
//!
//! Errors never panic: wgpu's uncaptured-error handler is replaced by one that records the
//! error, each batch runs inside out-of-memory and validation error scopes, device loss is
//! recorded by the device-lost callback, and every buffer size is checked against the device
//! limits before allocation. Limits: one submission per batch is waited on before the next
//! (no overlap of upload and compute across batches).
//!
//! This file owns [`GpuContext`] itself (opening the device and building the pipelines, its
//! limits and health, the error scopes of [`GpuContext::run`] and its kin) and the results of
//! a batch ([`Readback`], [`Grads`]). The rest is in submodules: `buffers` (slots that grow,
//! the resident target buffer), `dispatch` (the dispatch table of one batch), `submit` (one
//! batch from upload to read-back), `step` (the device's Adam step) and `chain` (chains of
//! fitting iterations on the device).

mod buffers;
mod chain;
mod dispatch;
mod step;
mod submit;

pub use chain::ChainResult;

use super::batch::{Batch, Bins, Footprint};
use super::layout::{kernel_source, KERNELS};
use super::pack::JobPack;
use super::targets::{TargetCache, DEFAULT_KEEP};
use crate::engine::render::RenderError;
use buffers::Slot;
use std::sync::{Arc, Mutex};
use submit::Mode;

/// Workgroups per dimension the WebGPU default limits guarantee.
const MAX_GROUPS_PER_DIM: u32 = 65_535;

/// The stroke gradients of one batch, shared by its jobs' replies (an `Arc`, so no job
/// copies its share out). The context keeps the last one and refills its vector once no
/// reply holds it any more.
#[derive(Debug, Default)]
pub struct Grads {
    /// Every stroke's gradient, jobs in order, each job's as [`super::pack::unpack_grad`]
    /// reads it (empty for a batch without a loss job).
    pub strokes: Vec<f32>,
}

/// Results of one batch.
#[derive(Debug, Default)]
pub struct Readback {
    /// Per tile: (Σ r², Σ ∂L/∂ink, Σ ∂L/∂paper, 0).
    pub tile_sums: Vec<[f32; 4]>,
    pub grads: Arc<Grads>,
    /// Transmittance, all jobs packed (only when asked for).
    pub t_img: Vec<f32>,
    /// Targets uploaded (the others were on the device already).
    pub targets_uploaded: u64,
    /// Bytes uploaded and read back.
    pub upload_bytes: u64,
    pub readback_bytes: u64,
    /// Time spent writing the upload into staging memory, and from the submission to the
    /// read-back being mapped (device time, transfers included).
    pub write_time: std::time::Duration,
    pub wait_time: std::time::Duration,
    /// Time spent copying the read-back out of mapped memory.
    pub read_time: std::time::Duration,
    /// The device's binning ([`GpuContext::bins`] only; empty otherwise).
    pub bins: Bins,
    /// Tile entries the device made (at most the batch's planned bound).
    pub entries: usize,
}

/// What the error handlers saw.
#[derive(Default)]
struct Health {
    lost: Option<String>,
    uncaptured: Option<String>,
}

/// One device and everything allocated on it.
pub struct GpuContext {
    device: wgpu::Device,
    queue: wgpu::Queue,
    pipelines: Vec<wgpu::ComputePipeline>,
    limits: wgpu::Limits,
    info: wgpu::AdapterInfo,
    health: Arc<Mutex<Health>>,
    params: Slot,
    gauss: Slot,
    entries: Slot,
    tiles: Slot,
    jobs: Slot,
    t_img: Slot,
    /// The resident targets ([`super::targets`]): the buffer and its bookkeeping.
    targets: Option<wgpu::Buffer>,
    target_cache: TargetCache,
    /// The last batch's [`Grads`], refilled when no reply holds it any more.
    last_grads: Option<Arc<Grads>>,
    g_img: Slot,
    tile_sums: Slot,
    partial: Slot,
    gauss_start: Slot,
    gauss_entries: Slot,
    tile_count: Slot,
    tile_fill: Slot,
    scan_sums: Slot,
    scan_gauss: Slot,
    scan_tiles: Slot,
    gauss_grad: Slot,
    samples: Slot,
    frames: Slot,
    strokes: Slot,
    points: Slot,
    /// Each stroke's table (`GpuStroke::tex`: texture size, `k`, `d`, width coefficients,
    /// texture cells).
    tex: Slot,
    /// The band calibration's half-ink table (`layout::calibration_table`), uploaded once.
    calibration: Slot,
    sample_grad: Slot,
    row_tex: Slot,
    stroke_grad: Slot,
    read_sums: Slot,
    /// The binning's entry count (4 bytes), read back with every batch.
    read_total: Slot,
    read_stroke_grad: Slot,
    read_t: Slot,
}

/// Why no device could be opened.
pub fn no_adapter_message(e: impl std::fmt::Display) -> String {
    format!("no GPU adapter: {e} (install a Vulkan driver, e.g. Debian's mesa-vulkan-drivers)")
}

fn instance_and_adapter() -> Result<wgpu::Adapter, String> {
    let instance =
        wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
    pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
        power_preference: wgpu::PowerPreference::HighPerformance,
        ..Default::default()
    }))
    .map_err(no_adapter_message)
}

/// The adapter [`GpuContext::new`] would open, without opening a device: its name and
/// whether it is a software rasteriser (llvmpipe, WARP, SwiftShader).
pub fn probe() -> Result<(String, bool), String> {
    let info = instance_and_adapter()?.get_info();
    Ok((
        format!("{} ({:?})", info.name, info.backend),
        info.device_type == wgpu::DeviceType::Cpu,
    ))
}

impl GpuContext {
    /// Opens the best adapter wgpu finds (environment: `WGPU_BACKEND`, `WGPU_ADAPTER_NAME`) and
    /// builds the pipelines.
    pub fn new() -> Result<Self, String> {
        let adapter = instance_and_adapter()?;
        let info = adapter.get_info();
        // Ask for everything the adapter offers: large images need more than the default
        // 128 MiB storage bindings.
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("linesplat"),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| format!("GPU adapter {:?} refused a device: {e}", info.name))?;
        let health = Arc::new(Mutex::new(Health::default()));
        {
            let h = health.clone();
            device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
                if let Ok(mut h) = h.lock() {
                    h.uncaptured = Some(e.to_string());
                }
            }));
            let h = health.clone();
            device.set_device_lost_callback(move |reason, msg| {
                if let Ok(mut h) = h.lock() {
                    h.lost = Some(format!("{reason:?}: {msg}"));
                }
            });
        }
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let pipelines = KERNELS
            .iter()
            .map(|(name, src, entry)| {
                let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(name),
                    source: wgpu::ShaderSource::Wgsl(kernel_source(src).into()),
                });
                device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(name),
                    layout: None,
                    module: &module,
                    entry_point: Some(entry),
                    compilation_options: Default::default(),
                    cache: None,
                })
            })
            .collect();
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(format!("GPU pipelines failed to build: {e}"));
        }
        use wgpu::BufferUsages as U;
        let input = U::STORAGE | U::COPY_DST;
        let output = U::STORAGE | U::COPY_SRC;
        // Made on the device, cleared before use, read back by `bins`.
        let made = U::STORAGE | U::COPY_SRC | U::COPY_DST;
        let read = U::MAP_READ | U::COPY_DST;
        let calibration = Slot::with_data(
            &device,
            "band calibration",
            bytemuck::cast_slice(&super::layout::calibration_table()),
        );
        Ok(GpuContext {
            device,
            queue,
            pipelines,
            limits,
            info,
            health,
            params: Slot::new("params", U::UNIFORM | U::COPY_DST),
            gauss: Slot::new("gaussians", made),
            entries: Slot::new("entries", made),
            tiles: Slot::new("tiles", made),
            jobs: Slot::new("jobs", input),
            t_img: Slot::new("transmittance", output),
            targets: None,
            target_cache: TargetCache::new(DEFAULT_KEEP),
            last_grads: None,
            g_img: Slot::new("gradient image", U::STORAGE),
            tile_sums: Slot::new("tile sums", output),
            partial: Slot::new("partial sums", U::STORAGE),
            gauss_start: Slot::new("gauss start", made),
            gauss_entries: Slot::new("gauss entries", made),
            tile_count: Slot::new("tile counts", made),
            tile_fill: Slot::new("tile fill", made),
            scan_sums: Slot::new("scan sums", U::STORAGE),
            scan_gauss: Slot::new("scan params (Gaussians)", U::UNIFORM | U::COPY_DST),
            scan_tiles: Slot::new("scan params (tiles)", U::UNIFORM | U::COPY_DST),
            gauss_grad: Slot::new("gauss grad", U::STORAGE),
            samples: Slot::new("samples", input),
            frames: Slot::new("frames", input),
            strokes: Slot::new("strokes", input),
            points: Slot::new("control points", input),
            tex: Slot::new("stroke tables", input),
            calibration,
            sample_grad: Slot::new("sample grad", U::STORAGE),
            row_tex: Slot::new("row texture grad", U::STORAGE),
            stroke_grad: Slot::new("stroke grad", output),
            read_sums: Slot::new("read sums", read),
            read_total: Slot::new("read entry count", read),
            read_stroke_grad: Slot::new("read stroke grad", read),
            read_t: Slot::new("read transmittance", read),
        })
    }

    /// Destroys the device (tests of the device-loss path).
    pub fn destroy(&self) {
        self.device.destroy();
    }

    /// `"<adapter name> (<backend>)"`.
    pub fn adapter(&self) -> String {
        format!("{} ({:?})", self.info.name, self.info.backend)
    }

    /// The largest buffer the device can bind as storage, in bytes.
    pub fn max_binding(&self) -> u64 {
        self.limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size)
    }

    /// Checks a batch's footprint against the device limits (before anything is allocated).
    pub fn check_fits(&self, fp: Footprint) -> Result<(), RenderError> {
        let max_binding = self.max_binding();
        if fp.largest > max_binding {
            return Err(RenderError::Backend(format!(
                "the drawing needs a GPU buffer of {} bytes; the device's limit is {} bytes \
                 (use a smaller canvas or the CPU backend)",
                fp.largest, max_binding
            )));
        }
        if fp.max_rows > u64::from(crate::engine::render::gpu::layout::SAMPLE_ROWS) {
            return Err(RenderError::Backend(format!(
                "a centerline sample of the drawing has {} rows of Gaussians; the GPU backend \
                 takes at most {} (use the CPU backend)",
                fp.max_rows,
                crate::engine::render::gpu::layout::SAMPLE_ROWS
            )));
        }
        Ok(())
    }

    /// The device's failure, if it has had one.
    pub fn failure(&self) -> Option<String> {
        let h = self.health.lock().ok()?;
        h.lost
            .as_ref()
            .map(|m| format!("GPU device lost ({m})"))
            .or_else(|| h.uncaptured.as_ref().map(|m| format!("GPU error: {m}")))
    }

    /// Dispatch grid for `n` workgroups: (x, y) with x ≤ 65535.
    fn grid(n: u32) -> Result<(u32, u32), RenderError> {
        let x = n.clamp(1, MAX_GROUPS_PER_DIM);
        let y = n.div_ceil(x).max(1);
        if y > MAX_GROUPS_PER_DIM {
            return Err(RenderError::Backend(format!(
                "{n} workgroups exceed the dispatch grid"
            )));
        }
        Ok((x, y))
    }

    /// Runs one batch: upload, the binning and the five dispatches of the loss and its
    /// gradient, one submission, read-back.
    pub fn run(
        &mut self,
        b: &Batch,
        packs: &[&JobPack],
        want_t: bool,
    ) -> Result<Readback, RenderError> {
        self.guarded(|ctx| ctx.encode_and_submit(b, packs, Mode::Loss { want_t }, None))
    }

    /// Runs only the binning of a batch on the device and reads it back: what the tests
    /// compare with [`super::reference::reference_bins`].
    pub fn bins(&mut self, b: &Batch, packs: &[&JobPack]) -> Result<Bins, RenderError> {
        self.guarded(|ctx| ctx.encode_and_submit(b, packs, Mode::Bins, None))
            .map(|rb| rb.bins)
    }

    /// `f` inside out-of-memory and validation error scopes, with the device's health
    /// checked before and after.
    fn guarded<T>(
        &mut self,
        f: impl FnOnce(&mut Self) -> Result<T, RenderError>,
    ) -> Result<T, RenderError> {
        if let Some(f) = self.failure() {
            return Err(RenderError::Backend(f));
        }
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let val = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let result = f(self);
        let val_err = pollster::block_on(val.pop());
        let oom_err = pollster::block_on(oom.pop());
        let failed = oom_err.is_some() || val_err.is_some() || result.is_err();
        if failed || self.failure().is_some() {
            // What the batch's target uploads left on the device is unknown.
            self.target_cache.clear();
        }
        if let Some(e) = oom_err {
            return Err(RenderError::Backend(format!("GPU out of memory: {e}")));
        }
        if let Some(e) = val_err {
            return Err(RenderError::Backend(format!("GPU error: {e}")));
        }
        let rb = result?;
        if let Some(f) = self.failure() {
            return Err(RenderError::Backend(f));
        }
        Ok(rb)
    }
}
