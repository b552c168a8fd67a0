//! The device: adapter and queue, the five compute pipelines, buffers that grow and are reused
//! across batches, and [`GpuContext::run`], which uploads a [`Batch`], dispatches forward →
//! loss → backward → reduce → adjoint (the row half of the expansion's adjoint) in one
//! submission, and reads back the per-tile loss sums, the per-sample gradients, the per-row
//! texture gradients (only for batches with textures of several rows) and (for renders) the
//! transmittance. The per-Gaussian gradients stay on the device, and so do the targets of
//! recent jobs ([`super::targets`]: a fit's target is uploaded once, not every iteration).
//!
//! Errors never panic: wgpu's uncaptured-error handler is replaced by one that records the
//! error, each batch runs inside out-of-memory and validation error scopes, device loss is
//! recorded by the device-lost callback, and every buffer size is checked against the device
//! limits before allocation. Limits: one submission per batch is waited on before the next
//! (no overlap of upload and compute across batches).

use super::layout::{kernel_source, GpuJob, GpuParams, GROUP_1D, KERNELS};
use super::pack::{Batch, Footprint, JobPack, Part};
use super::targets::{TargetCache, DEFAULT_KEEP};
use crate::core::render::RenderError;
use std::mem::size_of;
use std::sync::{Arc, Mutex};

/// Workgroups per dimension the WebGPU default limits guarantee.
const MAX_GROUPS_PER_DIM: u32 = 65_535;

/// Results of one batch.
#[derive(Debug, Default)]
pub struct Readback {
    /// Per tile: (Σ r², Σ ∂L/∂ink, Σ ∂L/∂paper, 0).
    pub tile_sums: Vec<[f32; 4]>,
    /// Per sample, two entries: (origin.x, origin.y, normal.x, normal.y) and (curvature,
    /// band extent, shared texture value, density) of its [`crate::core::splat::SampleGrad`].
    pub sample_grad: Vec<[f32; 4]>,
    /// Per Gaussian, the texture-value gradient of rows of textures of several rows (empty
    /// when the batch has none; other entries are not meaningful).
    pub row_tex: Vec<f32>,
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
    g_img: Slot,
    tile_sums: Slot,
    partial: Slot,
    gauss_start: Slot,
    gauss_entries: Slot,
    gauss_grad: Slot,
    samples: Slot,
    tex: Slot,
    sample_grad: Slot,
    row_tex: Slot,
    read_sums: Slot,
    read_sample_grad: Slot,
    read_row_tex: Slot,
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
            .map(|(name, src)| {
                let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
                    label: Some(name),
                    source: wgpu::ShaderSource::Wgsl(kernel_source(src).into()),
                });
                device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(name),
                    layout: None,
                    module: &module,
                    entry_point: Some("main"),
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
        let read = U::MAP_READ | U::COPY_DST;
        Ok(GpuContext {
            device,
            queue,
            pipelines,
            limits,
            info,
            health,
            params: Slot::new("params", U::UNIFORM | U::COPY_DST),
            gauss: Slot::new("gaussians", input),
            entries: Slot::new("entries", input),
            tiles: Slot::new("tiles", input),
            jobs: Slot::new("jobs", input),
            t_img: Slot::new("transmittance", output),
            targets: None,
            target_cache: TargetCache::new(DEFAULT_KEEP),
            g_img: Slot::new("gradient image", U::STORAGE),
            tile_sums: Slot::new("tile sums", output),
            partial: Slot::new("partial sums", U::STORAGE),
            gauss_start: Slot::new("gauss start", input),
            gauss_entries: Slot::new("gauss entries", input),
            gauss_grad: Slot::new("gauss grad", U::STORAGE),
            samples: Slot::new("samples", input),
            tex: Slot::new("textures", input),
            sample_grad: Slot::new("sample grad", output),
            row_tex: Slot::new("row texture grad", output),
            read_sums: Slot::new("read sums", read),
            read_sample_grad: Slot::new("read sample grad", read),
            read_row_tex: Slot::new("read row texture grad", read),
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

    /// Runs one batch: upload, five dispatches, one submission, read-back.
    pub fn run(
        &mut self,
        b: &Batch,
        packs: &[&JobPack],
        want_t: bool,
    ) -> Result<Readback, RenderError> {
        if let Some(f) = self.failure() {
            return Err(RenderError::Backend(f));
        }
        let n_tiles = u32::try_from(b.n_tiles).map_err(too_big)?;
        let n_entries = u32::try_from(b.n_entries).map_err(too_big)?;
        let n_gauss = u32::try_from(b.n_gauss).map_err(too_big)?;
        let n_samples = u32::try_from(b.n_samples).map_err(too_big)?;
        u32::try_from(b.pixels).map_err(too_big)?;
        let g_tiles = Self::grid(n_tiles)?;
        let g_entries = Self::grid(n_entries.div_ceil(GROUP_1D))?;
        let g_gauss = Self::grid(n_gauss.div_ceil(GROUP_1D))?;
        let g_samples = Self::grid(n_samples.div_ceil(GROUP_1D))?;
        let params = GpuParams {
            n_tiles,
            n_entries,
            n_gauss,
            n_samples,
            groups_x_tiles: g_tiles.0,
            groups_x_entries: g_entries.0,
            groups_x_gauss: g_gauss.0,
            groups_x_samples: g_samples.0,
        };
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let val = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let grids = [g_tiles, g_entries, g_gauss, g_samples];
        let result = self.encode_and_submit(b, packs, &params, grids, want_t);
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

    fn encode_and_submit(
        &mut self,
        b: &Batch,
        packs: &[&JobPack],
        params: &GpuParams,
        grids: [(u32, u32); 4],
        want_t: bool,
    ) -> Result<Readback, RenderError> {
        let max = self.limits.max_buffer_size;
        let pix = b.pixels as u64 * 4;
        let tiles16 = b.n_tiles as u64 * 16;
        let gauss16 = b.n_gauss as u64 * 16;
        let samples32 = b.n_samples as u64 * 32;
        let row_tex4 = if b.has_row_textures() {
            b.n_gauss as u64 * 4
        } else {
            0
        };
        let t_write = std::time::Instant::now();
        let (offsets, targets_uploaded, target_bytes) = self.place_targets(packs);
        let mut jobs = b.jobs.clone();
        for (j, off) in jobs.iter_mut().zip(offsets) {
            j.target_offset = off;
        }
        let mut uploaded =
            target_bytes + (size_of::<GpuParams>() + b.jobs.len() * size_of::<GpuJob>()) as u64;
        let (dev, q) = (&self.device, &self.queue);
        let write = |slot: &mut Slot, bytes: &[u8]| {
            let buf = slot.ensure(dev, bytes.len() as u64, max);
            if !bytes.is_empty() {
                q.write_buffer(buf, 0, bytes);
            }
        };
        write(&mut self.params, bytemuck::bytes_of(params));
        write(&mut self.jobs, bytemuck::cast_slice(&jobs));
        // The jobs' arrays go straight into staging memory, shifted, in parallel.
        for part in Part::ALL {
            let slot = match part {
                Part::Gaussians => &mut self.gauss,
                Part::Tiles => &mut self.tiles,
                Part::Entries => &mut self.entries,
                Part::GaussStart => &mut self.gauss_start,
                Part::GaussEntries => &mut self.gauss_entries,
                Part::Samples => &mut self.samples,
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
        self.t_img.ensure(dev, pix, max);
        self.g_img.ensure(dev, pix, max);
        self.tile_sums.ensure(dev, tiles16, max);
        self.partial.ensure(dev, b.n_entries as u64 * 16, max);
        self.gauss_grad.ensure(dev, gauss16, max);
        self.sample_grad.ensure(dev, samples32, max);
        self.row_tex.ensure(dev, b.n_gauss as u64 * 4, max);
        self.read_sums.ensure(dev, tiles16, max);
        self.read_sample_grad.ensure(dev, samples32, max);
        if row_tex4 > 0 {
            self.read_row_tex.ensure(dev, row_tex4, max);
        }
        if want_t {
            self.read_t.ensure(dev, pix, max);
        }
        let bindings: [Vec<(u32, wgpu::BindingResource)>; 5] = [
            vec![
                (0, binding(&self.params)),
                (1, binding(&self.gauss)),
                (2, binding(&self.entries)),
                (3, binding(&self.tiles)),
                (4, binding(&self.jobs)),
                (5, binding(&self.t_img)),
            ],
            vec![
                (0, binding(&self.params)),
                (3, binding(&self.tiles)),
                (4, binding(&self.jobs)),
                (5, binding(&self.t_img)),
                (
                    6,
                    self.targets
                        .as_ref()
                        .expect("placed above")
                        .as_entire_binding(),
                ),
                (7, binding(&self.g_img)),
                (8, binding(&self.tile_sums)),
            ],
            vec![
                (0, binding(&self.params)),
                (1, binding(&self.gauss)),
                (2, binding(&self.entries)),
                (3, binding(&self.tiles)),
                (4, binding(&self.jobs)),
                (7, binding(&self.g_img)),
                (9, binding(&self.partial)),
            ],
            vec![
                (0, binding(&self.params)),
                (9, binding(&self.partial)),
                (10, binding(&self.gauss_start)),
                (11, binding(&self.gauss_entries)),
                (12, binding(&self.gauss_grad)),
            ],
            vec![
                (0, binding(&self.params)),
                (12, binding(&self.gauss_grad)),
                (13, binding(&self.samples)),
                (14, binding(&self.tex)),
                (15, binding(&self.sample_grad)),
                (16, binding(&self.row_tex)),
            ],
        ];
        let groups: [(u32, u32, bool); 5] = [
            (grids[0].0, grids[0].1, b.n_tiles > 0),
            (grids[0].0, grids[0].1, b.n_tiles > 0),
            (grids[1].0, grids[1].1, b.n_entries > 0),
            (grids[2].0, grids[2].1, b.n_gauss > 0),
            (grids[3].0, grids[3].1, b.n_samples > 0),
        ];
        let mut enc = dev.create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("linesplat batch"),
        });
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("forward-backward"),
                timestamp_writes: None,
            });
            for ((pipe, binds), (gx, gy, run)) in self.pipelines.iter().zip(bindings).zip(groups) {
                if !run {
                    continue;
                }
                let entries: Vec<wgpu::BindGroupEntry> = binds
                    .into_iter()
                    .map(|(binding, resource)| wgpu::BindGroupEntry { binding, resource })
                    .collect();
                let bg = dev.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: None,
                    layout: &pipe.get_bind_group_layout(0),
                    entries: &entries,
                });
                pass.set_pipeline(pipe);
                pass.set_bind_group(0, &bg, &[]);
                pass.dispatch_workgroups(gx, gy, 1);
            }
        }
        let copies: Vec<(&Slot, &Slot, u64)> = [
            (&self.tile_sums, &self.read_sums, tiles16),
            (&self.sample_grad, &self.read_sample_grad, samples32),
            (&self.row_tex, &self.read_row_tex, row_tex4),
        ]
        .into_iter()
        .chain(want_t.then_some((&self.t_img, &self.read_t, pix)))
        .filter(|c| c.2 > 0)
        .collect();
        for (from, to, n) in &copies {
            enc.copy_buffer_to_buffer(buffer(from), 0, buffer(to), 0, *n);
        }
        let write_time = t_write.elapsed();
        let t_wait = std::time::Instant::now();
        q.submit(Some(enc.finish()));
        // Map every read-back buffer, wait once, then copy out.
        let (tx, rx) = std::sync::mpsc::channel();
        for (i, (_, to, n)) in copies.iter().enumerate() {
            let tx = tx.clone();
            buffer(to)
                .slice(0..*n)
                .map_async(wgpu::MapMode::Read, move |r| {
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
            readback_bytes: copies.iter().map(|c| c.2).sum(),
            write_time,
            wait_time: t_wait.elapsed(),
            ..Readback::default()
        };
        for (i, (from, to, n)) in copies.iter().enumerate() {
            let b = buffer(to);
            let mapped = b.slice(0..*n).get_mapped_range();
            let Ok(view) = mapped else {
                // Unmap the rest before failing, so the next batch can map them again.
                for (_, t, _) in &copies[i..] {
                    buffer(t).unmap();
                }
                return Err(RenderError::Backend(
                    "GPU read-back: the mapped range could not be read".into(),
                ));
            };
            {
                let view = &view[..];
                if std::ptr::eq(*from, &self.tile_sums) {
                    rb.tile_sums = bytemuck::pod_collect_to_vec(view);
                } else if std::ptr::eq(*from, &self.sample_grad) {
                    rb.sample_grad = bytemuck::pod_collect_to_vec(view);
                } else if std::ptr::eq(*from, &self.row_tex) {
                    rb.row_tex = bytemuck::pod_collect_to_vec(view);
                } else {
                    rb.t_img = bytemuck::pod_collect_to_vec(view);
                }
            }
            drop(view);
            b.unmap();
        }
        Ok(rb)
    }
}

impl GpuContext {
    /// Places the batch's targets in the resident target buffer ([`super::targets`]): grows
    /// the buffer where needed (copying what it held on the device, in a submission of its
    /// own so the uploads that follow land after it) and uploads the targets it does not
    /// hold. Returns each job's target offset, the targets uploaded and their bytes.
    fn place_targets(&mut self, packs: &[&JobPack]) -> (Vec<u32>, u64, u64) {
        let refs: Vec<Option<(u64, &[f32])>> = packs.iter().map(|p| p.target_ref()).collect();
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
            let data: &[u8] = bytemuck::cast_slice(&packs[j].target);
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
    RenderError::Backend("the batch has more than 2^32 pixels, tiles or Gaussians".into())
}
