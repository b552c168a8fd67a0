//! The device's buffers: [`Slot`]s that grow (to the next power of two, within the device
//! limit) and are reused across batches, and the resident target buffer, into which
//! [`GpuContext::place_targets`] puts a batch's targets as the [`TargetCache`] decides.
//!
//! Limits: a slot never shrinks; a grown target buffer is copied over on the device in a
//! submission of its own, before the uploads that follow it.
//!
//! [`TargetCache`]: super::super::targets::TargetCache

use super::GpuContext;
use crate::engine::render::gpu::pack::JobPack;

/// A device buffer that grows and is reused across batches (none until first sized).
pub(super) struct Slot {
    buf: Option<wgpu::Buffer>,
    cap: u64,
    usage: wgpu::BufferUsages,
    label: &'static str,
}

impl Slot {
    pub(super) fn new(label: &'static str, usage: wgpu::BufferUsages) -> Self {
        Slot {
            buf: None,
            cap: 0,
            usage,
            label,
        }
    }

    /// A slot holding `data` from the start (a buffer no batch resizes or rewrites).
    pub(super) fn with_data(device: &wgpu::Device, label: &'static str, data: &[u8]) -> Self {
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
    pub(super) fn ensure(&mut self, device: &wgpu::Device, size: u64, max: u64) -> &wgpu::Buffer {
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

impl GpuContext {
    /// Places the batch's targets in the resident target buffer ([`super::super::targets`]): grows
    /// the buffer where needed (copying what it held on the device, in a submission of its
    /// own so the uploads that follow land after it) and uploads the targets it does not
    /// hold. Returns each job's target offset, the targets uploaded and their bytes.
    pub(super) fn place_targets(&mut self, packs: &[&JobPack]) -> (Vec<u32>, u64, u64) {
        let refs: Vec<Option<&super::super::targets::SharedTarget>> =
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

/// The buffer of a slot that [`Slot::ensure`] has allocated.
pub(super) fn buffer(s: &Slot) -> &wgpu::Buffer {
    s.buf
        .as_ref()
        .expect("allocated by Slot::ensure before use")
}

pub(super) fn binding(s: &Slot) -> wgpu::BindingResource<'_> {
    buffer(s).as_entire_binding()
}
