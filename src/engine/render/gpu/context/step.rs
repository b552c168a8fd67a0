//! The device's Adam step (`shaders/adam.wgsl`'s `main`) on a packed drawing ([`AdamPack`]),
//! and the buffers every such step binds.
//!
//! Owns: [`GpuContext::adam_steps`] (steps on gradients the caller gives: the values and both
//! moments stay on the device from one step to the next and come back once, after the last),
//! [`StepBuffers`] (the entries, values, moments and frozen points a step binds, shared with
//! the chains of [`super::chain`]), and the small helpers of both: buffers made from data,
//! bind groups of one kernel, and one read-back of several buffers.
//!
//! Limits: the buffers are made per call, not pooled as the batch's are; each step of
//! `adam_steps` is its own submission with its gradient uploaded before it.

use super::GpuContext;
use crate::engine::optim::LearningRates;
use crate::engine::render::gpu::adam_pack::{AdamPack, AdamState};
use crate::engine::render::gpu::layout::{GpuAdamParams, GpuRates, Kernel, GROUP_1D};
use crate::engine::render::RenderError;
use wgpu::util::DeviceExt;

impl GpuContext {
    /// Runs one Adam step per item of `steps` (its gradient, in the layout of
    /// [`AdamPack::values`], and its learning rates) on `pack`, from its moments; the
    /// `i`-th step counts `i` steps past the entries' own count.
    pub fn adam_steps(
        &mut self,
        pack: &AdamPack,
        steps: &[(Vec<f32>, LearningRates)],
    ) -> Result<AdamState, RenderError> {
        let n = pack.values.len();
        if let Some((g, _)) = steps.iter().find(|(g, _)| g.len() != n) {
            return Err(RenderError::Backend(format!(
                "a gradient of {} floats for {n} parameters",
                g.len()
            )));
        }
        self.guarded(|ctx| ctx.adam_steps_in(pack, steps))
    }

    fn adam_steps_in(
        &self,
        pack: &AdamPack,
        steps: &[(Vec<f32>, LearningRates)],
    ) -> Result<AdamState, RenderError> {
        use wgpu::BufferUsages as U;
        let (dev, q) = (&self.device, &self.queue);
        let sb = StepBuffers::new(self, pack)?;
        let zeros = vec![0f32; pack.values.len()];
        let grads = init(
            dev,
            "adam gradient",
            bytemuck::cast_slice(&zeros),
            U::STORAGE | U::COPY_DST,
        );
        let params = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("adam params"),
            size: std::mem::size_of::<GpuAdamParams>() as u64,
            usage: U::UNIFORM | U::COPY_DST,
            mapped_at_creation: false,
        });
        let rates: Vec<GpuRates> = steps.iter().map(|(_, lr)| GpuRates::of(lr)).collect();
        let rates = init(dev, "adam rates", bytemuck::cast_slice(&rates), U::STORAGE);
        let pipe = &self.pipelines[Kernel::Adam as usize];
        let bg = sb.step_group(self, &params, &grads, &rates);
        for (i, (g, _)) in steps.iter().enumerate() {
            let p = adam_params(sb.n_entries, sb.groups.0, i as u32, 1);
            // Written before the submission that reads them (the queue orders the two).
            q.write_buffer(&params, 0, bytemuck::bytes_of(&p));
            if !g.is_empty() {
                q.write_buffer(&grads, 0, bytemuck::cast_slice(g));
            }
            let mut enc = dev.create_command_encoder(&Default::default());
            {
                let mut pass = enc.begin_compute_pass(&Default::default());
                pass.set_pipeline(pipe);
                pass.set_bind_group(0, &bg, &[]);
                pass.dispatch_workgroups(sb.groups.0, sb.groups.1, 1);
            }
            q.submit(Some(enc.finish()));
        }
        let [values, m, v] = read_parts(self, &sb.state_parts())?
            .try_into()
            .map_err(|_| RenderError::Backend("GPU read-back: parts missing".into()))?;
        Ok(AdamState {
            values: floats(values),
            m: floats(m),
            v: floats(v),
        })
    }
}

/// A buffer holding `data`.
pub(super) fn init(
    dev: &wgpu::Device,
    label: &str,
    data: &[u8],
    usage: wgpu::BufferUsages,
) -> wgpu::Buffer {
    dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: data,
        usage,
    })
}

/// A storage buffer of `n` floats (at least one) the device fills.
pub(super) fn scratch(dev: &wgpu::Device, label: &str, n: usize) -> wgpu::Buffer {
    dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: n.max(1) as u64 * 4,
        usage: wgpu::BufferUsages::STORAGE,
        mapped_at_creation: false,
    })
}

pub(super) fn floats(words: Vec<u32>) -> Vec<f32> {
    words.into_iter().map(f32::from_bits).collect()
}

/// What every Adam step on the device binds besides its uniform and gradient: the entries,
/// the values, both moments (from the pack's) and the frozen points.
pub(super) struct StepBuffers {
    pub(super) entries: wgpu::Buffer,
    pub(super) values: wgpu::Buffer,
    m: wgpu::Buffer,
    v: wgpu::Buffer,
    point_frozen: wgpu::Buffer,
    n_values: usize,
    pub(super) n_entries: u32,
    pub(super) groups: (u32, u32),
}

impl StepBuffers {
    pub(super) fn new(ctx: &GpuContext, pack: &AdamPack) -> Result<Self, RenderError> {
        use wgpu::BufferUsages as U;
        let dev = &ctx.device;
        let n_entries = u32::try_from(pack.entries.len())
            .map_err(|_| RenderError::Backend("too many strokes for the device".into()))?;
        // Storage bindings may not be empty: the per-point flags get one word more.
        let mut frozen = pack.point_frozen.clone();
        frozen.push(0);
        let state = U::STORAGE | U::COPY_SRC;
        Ok(StepBuffers {
            entries: init(
                dev,
                "adam entries",
                bytemuck::cast_slice(&pack.entries),
                U::STORAGE,
            ),
            values: init(
                dev,
                "adam values",
                bytemuck::cast_slice(&pack.values),
                state,
            ),
            m: init(dev, "adam m", bytemuck::cast_slice(&pack.m), state),
            v: init(dev, "adam v", bytemuck::cast_slice(&pack.v), state),
            point_frozen: init(
                dev,
                "adam frozen points",
                bytemuck::cast_slice(&frozen),
                U::STORAGE,
            ),
            n_values: pack.values.len(),
            n_entries,
            groups: GpuContext::grid(n_entries.div_ceil(GROUP_1D))?,
        })
    }

    /// The step's bind group with uniform `params`, gradient `grads` and learning `rates`.
    pub(super) fn step_group(
        &self,
        ctx: &GpuContext,
        params: &wgpu::Buffer,
        grads: &wgpu::Buffer,
        rates: &wgpu::Buffer,
    ) -> wgpu::BindGroup {
        bind_group(
            ctx,
            Kernel::Adam,
            &[
                (0, params),
                (1, &self.entries),
                (2, &self.values),
                (3, grads),
                (4, &self.m),
                (5, &self.v),
                (6, &self.point_frozen),
                (7, rates),
            ],
        )
    }

    /// The values and moments, for [`read_parts`].
    pub(super) fn state_parts(&self) -> [(&wgpu::Buffer, u64); 3] {
        let bytes = (self.n_values * 4) as u64;
        [(&self.values, bytes), (&self.m, bytes), (&self.v, bytes)]
    }
}

/// A bind group of `kernel`'s pipeline.
pub(super) fn bind_group(
    ctx: &GpuContext,
    kernel: Kernel,
    binds: &[(u32, &wgpu::Buffer)],
) -> wgpu::BindGroup {
    let pipe = &ctx.pipelines[kernel as usize];
    let entries: Vec<wgpu::BindGroupEntry> = binds
        .iter()
        .map(|&(binding, b)| wgpu::BindGroupEntry {
            binding,
            resource: b.as_entire_binding(),
        })
        .collect();
    ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(kernel_label(kernel)),
        layout: &pipe.get_bind_group_layout(0),
        entries: &entries,
    })
}

fn kernel_label(kernel: Kernel) -> &'static str {
    crate::engine::render::gpu::layout::KERNELS[kernel as usize].0
}

/// Copies the first bytes of each buffer of `parts` into one read-back buffer, waits, and
/// returns each part's words.
pub(super) fn read_parts(
    ctx: &GpuContext,
    parts: &[(&wgpu::Buffer, u64)],
) -> Result<Vec<Vec<u32>>, RenderError> {
    let (dev, q) = (&ctx.device, &ctx.queue);
    let size: u64 = parts.iter().map(|p| p.1).sum();
    let read = dev.create_buffer(&wgpu::BufferDescriptor {
        label: Some("adam read-back"),
        size: size.max(4),
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let mut enc = dev.create_command_encoder(&Default::default());
    let mut at = 0;
    for &(b, n) in parts {
        if n > 0 {
            enc.copy_buffer_to_buffer(b, 0, &read, at, n);
        }
        at += n;
    }
    q.submit(Some(enc.finish()));
    let words = map_words(dev, &read)?;
    let mut rest = &words[..];
    Ok(parts
        .iter()
        .map(|&(_, n)| {
            let (a, b) = rest.split_at((n / 4) as usize);
            rest = b;
            a.to_vec()
        })
        .collect())
}

/// The counts of one step, for the device.
pub(super) fn adam_params(n_entries: u32, groups_x: u32, step: u32, n_jobs: u32) -> GpuAdamParams {
    GpuAdamParams {
        n_entries,
        groups_x,
        step,
        n_jobs,
    }
}

/// Maps `read` (after the submission that fills it) and returns its words.
fn map_words(dev: &wgpu::Device, read: &wgpu::Buffer) -> Result<Vec<u32>, RenderError> {
    let (tx, rx) = std::sync::mpsc::channel();
    read.slice(..).map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    dev.poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| RenderError::Backend(format!("GPU poll failed: {e}")))?;
    match rx.recv() {
        Ok(Ok(())) => {}
        Ok(Err(e)) => return Err(RenderError::Backend(format!("GPU read-back failed: {e}"))),
        Err(_) => return Err(RenderError::Backend("GPU read-back never completed".into())),
    }
    let words = {
        let view = read.slice(..).get_mapped_range().map_err(|_| {
            RenderError::Backend("GPU read-back: the mapped range could not be read".into())
        })?;
        bytemuck::pod_collect_to_vec(&view[..])
    };
    read.unmap();
    Ok(words)
}
