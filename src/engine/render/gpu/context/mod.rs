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

use super::layout::{
    kernel_source, GpuEntry, GpuJob, GpuParams, GpuScanParams, GpuTile, GROUP_1D, KERNELS,
    SCAN_BLOCK,
};
use super::batch::{Batch, Bins, Footprint, Part};
use super::pack::JobPack;
use super::targets::{TargetCache, DEFAULT_KEEP};

mod chain;
pub use chain::ChainResult;
mod step;
mod steps;
use crate::engine::render::RenderError;
use std::mem::size_of;
use std::sync::{Arc, Mutex};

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

struct Slot {
    buf: Option<wgpu::Buffer>,
    cap: u64,
    usage: wgpu::BufferUsages,
    label: &'static str,
}

impl Slot {
    fn new(label: &'static str, usage: wgpu::BufferUsages) -> Self {
        Slot {
            buf: None,
            cap: 0,
            usage,
            label,
        }
    }

    /// A slot holding `data` from the start (a buffer no batch resizes or rewrites).
    fn with_data(device: &wgpu::Device, label: &'static str, data: &[u8]) -> Self {
        use wgpu::util::DeviceExt;
        let buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: data,
            usage: wgpu::BufferUsages::STORAGE,
        });
        Slot {
            cap: buf.size(),
            buf: Some(buf),
            usage: wgpu::BufferUsages::STORAGE,
            label,
        }
    }

    /// The buffer, grown (to the next power of two, within `max`) to hold `size` bytes.
    fn ensure(&mut self, device: &wgpu::Device, size: u64, max: u64) -> &wgpu::Buffer {
        let size = size.max(256).next_multiple_of(wgpu::COPY_BUFFER_ALIGNMENT);
        if self.buf.is_none() || self.cap < size {
            let cap = size.next_power_of_two().min(max).max(size);
            self.buf = Some(device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(self.label),
                size: cap,
                usage: self.usage,
                mapped_at_creation: false,
            }));
            self.cap = cap;
        }
        self.buf.as_ref().expect("buffer allocated above")
    }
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
    /// compare with [`super::pack::reference_bins`].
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

    /// The batch's counts and dispatch grids, and the two prefix sums' parameters
    /// (Gaussians' entry counts, tiles' entry counts).
    fn params(b: &Batch) -> Result<(GpuParams, [GpuScanParams; 2]), RenderError> {
        let n_tiles = u32::try_from(b.n_tiles).map_err(too_big)?;
        let n_entries = u32::try_from(b.n_entries).map_err(too_big)?;
        let n_gauss = u32::try_from(b.n_gauss).map_err(too_big)?;
        let n_samples = u32::try_from(b.n_samples).map_err(too_big)?;
        let n_strokes = u32::try_from(b.n_strokes).map_err(too_big)?;
        u32::try_from(b.n_grad).map_err(too_big)?;
        u32::try_from(b.pixels).map_err(too_big)?;
        // The scans run over one count more than they have (the total lands there).
        let scan = |n: u32| -> Result<GpuScanParams, RenderError> {
            let n = n.checked_add(1).ok_or_else(too_big_msg)?;
            let n_blocks = n.div_ceil(SCAN_BLOCK);
            Ok(GpuScanParams {
                n,
                n_blocks,
                groups_x: Self::grid(n_blocks)?.0,
                _pad: 0,
            })
        };
        let params = GpuParams {
            n_tiles,
            n_entries,
            n_gauss,
            n_samples,
            groups_x_tiles: Self::grid(n_tiles)?.0,
            groups_x_entries: Self::grid(n_entries.div_ceil(GROUP_1D))?.0,
            groups_x_gauss: Self::grid(n_gauss.div_ceil(GROUP_1D))?.0,
            groups_x_samples: Self::grid(n_samples.div_ceil(GROUP_1D))?.0,
            n_jobs: u32::try_from(b.jobs.len()).map_err(too_big)?,
            groups_x_tiles_1d: Self::grid(n_tiles.div_ceil(GROUP_1D))?.0,
            n_strokes,
            groups_x_strokes: Self::grid(n_strokes.div_ceil(GROUP_1D))?.0,
        };
        Ok((params, [scan(n_gauss)?, scan(n_tiles)?]))
    }

    fn encode_and_submit(
        &mut self,
        b: &Batch,
        packs: &[&JobPack],
        mode: Mode,
        chain: Option<&chain::ChainBuffers>,
    ) -> Result<Readback, RenderError> {
        let (params, [scan_g, scan_t]) = Self::params(b)?;
        let want_t = mode == Mode::Loss { want_t: true };
        let loss = matches!(mode, Mode::Loss { .. });
        let max = self.limits.max_buffer_size;
        let pix = b.pixels as u64 * 4;
        let tiles16 = b.n_tiles as u64 * 16;
        let gauss16 = b.n_gauss as u64 * 16;
        // The adjoint runs (and the stroke gradients come back) only for batches with a loss
        // job.
        let any_target = packs.iter().any(|p| p.target_ref().is_some());
        let grad4 = if any_target { b.n_grad as u64 * 4 } else { 0 };
        // A chain's job gradients (ink, paper, density) go after the strokes'.
        let grad4_room = grad4 + chain.map_or(0, |c| c.n_jobs() as u64 * 12);
        let t_write = std::time::Instant::now();
        let (offsets, targets_uploaded, target_bytes) = if loss {
            self.place_targets(packs)
        } else {
            (vec![super::layout::NO_TARGET; packs.len()], 0, 0)
        };
        let mut jobs = b.jobs.clone();
        for (j, off) in jobs.iter_mut().zip(offsets) {
            j.target_offset = off;
        }
        let mut uploaded = target_bytes
            + (size_of::<GpuParams>() + 2 * size_of::<GpuScanParams>()) as u64
            + (b.jobs.len() * size_of::<GpuJob>()) as u64;
        let (dev, q) = (&self.device, &self.queue);
        let write = |slot: &mut Slot, bytes: &[u8]| {
            let buf = slot.ensure(dev, bytes.len() as u64, max);
            if !bytes.is_empty() {
                q.write_buffer(buf, 0, bytes);
            }
        };
        write(&mut self.params, bytemuck::bytes_of(&params));
        write(&mut self.scan_gauss, bytemuck::bytes_of(&scan_g));
        write(&mut self.scan_tiles, bytemuck::bytes_of(&scan_t));
        write(&mut self.jobs, bytemuck::cast_slice(&jobs));
        // The jobs' arrays go straight into staging memory, shifted, in parallel.
        for part in Part::ALL {
            let slot = match part {
                Part::Samples => &mut self.samples,
                Part::Frames => &mut self.frames,
                Part::Strokes => &mut self.strokes,
                Part::Points => &mut self.points,
                Part::Tex => &mut self.tex,
            };
            let size = b.bytes(part);
            uploaded += size;
            let buf = slot.ensure(dev, size, max);
            let Some(size) = wgpu::BufferSize::new(size) else {
                continue;
            };
            let Some(mut view) = q.write_buffer_with(buf, 0, size) else {
                // Refused on a lost device, mostly: let its callback run so the failure is
                // recorded (and later calls go to the CPU), and name it.
                let _ = dev.poll(wgpu::PollType::Poll);
                let why = self.failure().unwrap_or_else(|| {
                    format!("GPU upload of {} bytes ({part:?}) was refused", size.get())
                });
                return Err(RenderError::Backend(why));
            };
            b.write(packs, part, view.slice(..));
        }
        let n_entries = b.n_entries as u64;
        let tile_counts = (b.n_tiles as u64 + 1) * 4;
        self.gauss.ensure(dev, b.n_gauss as u64 * 24, max);
        self.read_total.ensure(dev, 4, max);
        self.tiles.ensure(dev, b.n_tiles as u64 * 32, max);
        self.entries.ensure(dev, n_entries * 8, max);
        self.gauss_start
            .ensure(dev, (b.n_gauss as u64 + 1) * 4, max);
        self.gauss_entries.ensure(dev, n_entries * 4, max);
        self.tile_count.ensure(dev, tile_counts, max);
        self.tile_fill.ensure(dev, b.n_tiles as u64 * 4, max);
        let blocks = scan_g.n_blocks.max(scan_t.n_blocks) as u64;
        self.scan_sums.ensure(dev, blocks * 4, max);
        if loss {
            self.t_img.ensure(dev, pix, max);
            self.g_img.ensure(dev, pix, max);
            self.tile_sums.ensure(dev, tiles16, max);
            self.partial.ensure(dev, n_entries * 16, max);
            self.gauss_grad.ensure(dev, gauss16, max);
            self.sample_grad.ensure(dev, b.n_samples as u64 * 48, max);
            self.row_tex.ensure(dev, b.n_gauss as u64 * 4, max);
            self.stroke_grad.ensure(dev, grad4_room, max);
            self.read_sums.ensure(dev, tiles16, max);
            self.read_stroke_grad.ensure(dev, grad4, max);
            if want_t {
                self.read_t.ensure(dev, pix, max);
            }
        }
        let steps = self.steps(b, &params, [&scan_g, &scan_t], loss, grad4 > 0)?;
        let dispatches: Vec<(&wgpu::ComputePipeline, wgpu::BindGroup, u32, u32)> = steps
            .into_iter()
            .filter(|st| st.run)
            .map(|st| {
                let pipe = &self.pipelines[st.kernel as usize];
                let entries: Vec<wgpu::BindGroupEntry> = st
                    .binds
                    .into_iter()
                    .map(|(binding, resource)| wgpu::BindGroupEntry { binding, resource })
                    .collect();
                let bg = dev.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: None,
                    layout: &pipe.get_bind_group_layout(0),
                    entries: &entries,
                });
                (pipe, bg, st.grid.0, st.grid.1)
            })
            .collect();
        let chained = chain.map(|c| c.bind_groups(self));
        let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("linesplat batch"),
        });
        let iterations = chain.map_or(1, |c| c.iterations());
        for it in 0..iterations {
            // The counts start at zero (the count kernel leaves gauss_start's last one alone).
            enc.clear_buffer(buffer(&self.tile_count), 0, Some(tile_counts));
            enc.clear_buffer(buffer(&self.tile_fill), 0, None);
            enc.clear_buffer(buffer(&self.gauss_start), b.n_gauss as u64 * 4, Some(4));
            {
                let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("binning, forward-backward"),
                    timestamp_writes: None,
                });
                for (pipe, bg, gx, gy) in &dispatches {
                    pass.set_pipeline(pipe);
                    pass.set_bind_group(0, bg, &[]);
                    pass.dispatch_workgroups(*gx, *gy, 1);
                }
                if let (Some(c), Some(groups)) = (chain, &chained) {
                    c.encode(self, &mut pass, groups, it);
                }
            }
            if let Some(c) = chain {
                // Each iteration's entry count, checked against the bound after the chain.
                c.record_total(&mut enc, buffer(&self.tile_count), b.n_tiles as u64 * 4, it);
            }
        }
        // Read-back: (from, offset, bytes, where it goes). The entry count always.
        let total = (&self.tile_count, b.n_tiles as u64 * 4, 4, Dest::Total);
        let wanted: Vec<(&Slot, u64, u64, Dest)> = if loss {
            [
                total,
                (&self.tile_sums, 0, tiles16, Dest::TileSums),
                (&self.stroke_grad, 0, grad4, Dest::StrokeGrad),
            ]
            .into_iter()
            .chain(want_t.then_some((&self.t_img, 0, pix, Dest::T)))
            .collect()
        } else {
            vec![
                total,
                (&self.gauss, 0, b.n_gauss as u64 * 24, Dest::Gaussians),
                (&self.tiles, 0, b.n_tiles as u64 * 32, Dest::Tiles),
                (&self.entries, 0, n_entries * 8, Dest::Entries),
                (
                    &self.gauss_start,
                    0,
                    (b.n_gauss as u64 + 1) * 4,
                    Dest::GaussStart,
                ),
                (&self.gauss_entries, 0, n_entries * 4, Dest::GaussEntries),
            ]
        };
        // The loss's read-back buffers are kept; the binning's (tests) are made per call.
        let scratch: Vec<Option<wgpu::Buffer>> = wanted
            .iter()
            .map(|&(_, _, n, dest)| {
                dest.kept().is_none().then(|| {
                    dev.create_buffer(&wgpu::BufferDescriptor {
                        label: Some("read bins"),
                        size: n.max(4),
                        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                        mapped_at_creation: false,
                    })
                })
            })
            .collect();
        let copies: Vec<(&wgpu::Buffer, u64, &wgpu::Buffer, u64, Dest)> = wanted
            .iter()
            .zip(&scratch)
            .filter(|((_, _, n, _), _)| *n > 0)
            .map(|(&(from, at, n, dest), own)| {
                let to = match dest.kept() {
                    Some(ReadSlot::Total) => buffer(&self.read_total),
                    Some(ReadSlot::Sums) => buffer(&self.read_sums),
                    Some(ReadSlot::StrokeGrad) => buffer(&self.read_stroke_grad),
                    Some(ReadSlot::T) => buffer(&self.read_t),
                    None => own.as_ref().expect("made above for every unkept read-back"),
                };
                (buffer(from), at, to, n, dest)
            })
            .collect();
        for (from, at, to, n, _) in &copies {
            enc.copy_buffer_to_buffer(from, *at, to, 0, *n);
        }
        let write_time = t_write.elapsed();
        let t_wait = std::time::Instant::now();
        q.submit(Some(enc.finish()));
        // Map every read-back buffer, wait once, then copy out.
        let (tx, rx) = std::sync::mpsc::channel();
        for (i, (_, _, to, n, _)) in copies.iter().enumerate() {
            let tx = tx.clone();
            to.slice(0..*n).map_async(wgpu::MapMode::Read, move |r| {
                let _ = tx.send((i, r));
            });
        }
        drop(tx);
        dev.poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| RenderError::Backend(format!("GPU poll failed: {e}")))?;
        for _ in 0..copies.len() {
            match rx.recv() {
                Ok((_, Ok(()))) => {}
                Ok((_, Err(e))) => {
                    return Err(RenderError::Backend(format!("GPU read-back failed: {e}")))
                }
                Err(_) => return Err(RenderError::Backend("GPU read-back never completed".into())),
            }
        }
        let mut rb = Readback {
            targets_uploaded,
            upload_bytes: uploaded,
            readback_bytes: copies.iter().map(|c| c.3).sum(),
            write_time,
            wait_time: t_wait.elapsed(),
            ..Readback::default()
        };
        let mut entry_count = 0u32;
        let t_read = std::time::Instant::now();
        let mut grads = self
            .last_grads
            .take()
            .and_then(|g| Arc::try_unwrap(g).ok())
            .unwrap_or_default();
        grads.strokes.clear();
        for (i, (_, _, to, n, dest)) in copies.iter().enumerate() {
            let mapped = to.slice(0..*n).get_mapped_range();
            let Ok(view) = mapped else {
                // Unmap the rest before failing, so the next batch can map them again.
                for (_, _, t, _, _) in &copies[i..] {
                    t.unmap();
                }
                return Err(RenderError::Backend(
                    "GPU read-back: the mapped range could not be read".into(),
                ));
            };
            {
                let view = &view[..];
                match dest {
                    Dest::Total => {
                        entry_count = bytemuck::pod_read_unaligned(&view[..4]);
                    }
                    Dest::Gaussians => rb.bins.gaussians = bytemuck::pod_collect_to_vec(view),
                    Dest::TileSums => rb.tile_sums = bytemuck::pod_collect_to_vec(view),
                    Dest::StrokeGrad => fill(&mut grads.strokes, view),
                    Dest::T => rb.t_img = bytemuck::pod_collect_to_vec(view),
                    Dest::Tiles => {
                        rb.bins.tiles = bytemuck::pod_collect_to_vec::<u8, GpuTile>(view)
                    }
                    Dest::Entries => {
                        rb.bins.entries = bytemuck::pod_collect_to_vec::<u8, GpuEntry>(view)
                    }
                    Dest::GaussStart => rb.bins.gauss_start = bytemuck::pod_collect_to_vec(view),
                    Dest::GaussEntries => {
                        rb.bins.gauss_entries = bytemuck::pod_collect_to_vec(view)
                    }
                }
            }
            drop(view);
            to.unmap();
        }
        // The entry buffers were sized by the CPU's bound (pack::entry_bound); a count past
        // it would mean a bound that does not hold: the batch's results are incomplete.
        if entry_count as usize > b.n_entries {
            return Err(RenderError::Backend(format!(
                "the device made {entry_count} tile entries, more than the {} planned \
                 (a bug in the entry bound)",
                b.n_entries
            )));
        }
        let grads = Arc::new(grads);
        self.last_grads = Some(grads.clone());
        rb.grads = grads;
        rb.read_time = t_read.elapsed();
        rb.entries = entry_count as usize;
        rb.bins.entries.truncate(rb.entries);
        rb.bins.gauss_entries.truncate(rb.entries);
        Ok(rb)
    }
}

/// What a batch computes: the loss and its gradient (and, when asked, the transmittance), or
/// only the binning (read back for the tests).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Mode {
    Loss { want_t: bool },
    Bins,
}

/// Where a read-back goes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Dest {
    Total,
    Gaussians,
    TileSums,
    StrokeGrad,
    T,
    Tiles,
    Entries,
    GaussStart,
    GaussEntries,
}

/// The kept read-back buffers.
enum ReadSlot {
    Total,
    Sums,
    StrokeGrad,
    T,
}

impl Dest {
    fn kept(self) -> Option<ReadSlot> {
        match self {
            Dest::Total => Some(ReadSlot::Total),
            Dest::TileSums => Some(ReadSlot::Sums),
            Dest::StrokeGrad => Some(ReadSlot::StrokeGrad),
            Dest::T => Some(ReadSlot::T),
            _ => None,
        }
    }
}

impl GpuContext {
    /// Places the batch's targets in the resident target buffer ([`super::targets`]): grows
    /// the buffer where needed (copying what it held on the device, in a submission of its
    /// own so the uploads that follow land after it) and uploads the targets it does not
    /// hold. Returns each job's target offset, the targets uploaded and their bytes.
    fn place_targets(&mut self, packs: &[&JobPack]) -> (Vec<u32>, u64, u64) {
        let refs: Vec<Option<&super::targets::SharedTarget>> =
            packs.iter().map(|p| p.target_ref()).collect();
        // Offsets are u32 elements.
        let limit = (self.max_binding() / 4).min(u32::MAX as u64) as usize;
        let placed = self.target_cache.place(&refs, limit);
        let (dev, q) = (&self.device, &self.queue);
        if let Some(g) = placed.grow {
            let new = target_buffer(dev, g.to as u64 * 4);
            if let (Some(old), true) = (&self.targets, g.copy > 0) {
                let n = (g.copy as u64 * 4).min(old.size()) / 4 * 4;
                let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("grow targets"),
                });
                enc.copy_buffer_to_buffer(old, 0, &new, 0, n);
                q.submit(Some(enc.finish()));
            }
            self.targets = Some(new);
        }
        let buf = self.targets.get_or_insert_with(|| target_buffer(dev, 0));
        let mut bytes = 0;
        for &(j, offset) in &placed.uploads {
            let data: &[u8] =
                bytemuck::cast_slice(packs[j].target_ref().map(|t| t.data()).unwrap_or_default());
            if !data.is_empty() {
                q.write_buffer(buf, offset as u64 * 4, data);
            }
            bytes += data.len() as u64;
        }
        (placed.offsets, placed.uploads.len() as u64, bytes)
    }
}

/// A target buffer of at least `bytes` (256 at least: a binding may not be empty).
fn target_buffer(dev: &wgpu::Device, bytes: u64) -> wgpu::Buffer {
    use wgpu::BufferUsages as U;
    dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some("targets"),
        size: bytes.max(256).next_multiple_of(wgpu::COPY_BUFFER_ALIGNMENT),
        usage: U::STORAGE | U::COPY_DST | U::COPY_SRC,
        mapped_at_creation: false,
    })
}

/// `dst` holding the elements of `bytes` (mapped memory: aligned for `T` in practice; read
/// element by element otherwise), its memory reused.
fn fill<T: bytemuck::Pod>(dst: &mut Vec<T>, bytes: &[u8]) {
    dst.clear();
    match bytemuck::try_cast_slice::<u8, T>(bytes) {
        Ok(items) => dst.extend_from_slice(items),
        Err(_) => dst.extend(
            bytes
                .chunks_exact(size_of::<T>())
                .map(bytemuck::pod_read_unaligned::<T>),
        ),
    }
}

/// The buffer of a slot that [`Slot::ensure`] has allocated.
fn buffer(s: &Slot) -> &wgpu::Buffer {
    s.buf
        .as_ref()
        .expect("allocated by Slot::ensure before use")
}

fn binding(s: &Slot) -> wgpu::BindingResource<'_> {
    buffer(s).as_entire_binding()
}

fn too_big(_: std::num::TryFromIntError) -> RenderError {
    too_big_msg()
}

fn too_big_msg() -> RenderError {
    RenderError::Backend("the batch has more than 2^32 pixels, tiles or Gaussians".into())
}
