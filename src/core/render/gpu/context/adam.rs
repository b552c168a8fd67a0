//! Running the device's Adam step (`shaders/adam.wgsl`) on a packed drawing
//! ([`AdamPack`]): the values and both moments stay on the device from one step to the
//! next, and come back once, after the last.
//!
//! Limits: each step is its own submission with its gradient uploaded before it (the
//! gradients here come from the caller; in a fit they would come from the same submission's
//! `stroke_grad.wgsl`), and the buffers are made per call, not pooled as the batch's are.

use super::GpuContext;
use crate::core::fit::adam::LearningRates;
use crate::core::render::gpu::adam::AdamPack;
use crate::core::render::gpu::layout::{GpuAdamParams, Kernel, GROUP_1D};
use crate::core::render::RenderError;
use wgpu::util::DeviceExt;

/// What the device's steps leave: the parameters and the two moments, in the layout of
/// [`AdamPack::values`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AdamState {
    pub values: Vec<f32>,
    pub m: Vec<f32>,
    pub v: Vec<f32>,
}

impl GpuContext {
    /// Runs one Adam step per item of `steps` (its gradient, in the layout of
    /// [`AdamPack::values`], and its learning rates) on `pack`, from zero moments; the
    /// `i`-th step counts `i` steps past the entries' own count.
    pub fn adam_steps(
        &self,
        pack: &AdamPack,
        steps: &[(Vec<f32>, LearningRates)],
    ) -> Result<AdamState, RenderError> {
        if let Some(f) = self.failure() {
            return Err(RenderError::Backend(f));
        }
        let n = pack.values.len();
        if let Some((g, _)) = steps.iter().find(|(g, _)| g.len() != n) {
            return Err(RenderError::Backend(format!(
                "a gradient of {} floats for {n} parameters",
                g.len()
            )));
        }
        let dev = &self.device;
        let oom = dev.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let val = dev.push_error_scope(wgpu::ErrorFilter::Validation);
        let result = self.adam_steps_in(pack, steps);
        let val_err = pollster::block_on(val.pop());
        let oom_err = pollster::block_on(oom.pop());
        if let Some(e) = oom_err {
            return Err(RenderError::Backend(format!("GPU out of memory: {e}")));
        }
        if let Some(e) = val_err {
            return Err(RenderError::Backend(format!("GPU error: {e}")));
        }
        let state = result?;
        if let Some(f) = self.failure() {
            return Err(RenderError::Backend(f));
        }
        Ok(state)
    }

    fn adam_steps_in(
        &self,
        pack: &AdamPack,
        steps: &[(Vec<f32>, LearningRates)],
    ) -> Result<AdamState, RenderError> {
        use wgpu::BufferUsages as U;
        let (dev, q) = (&self.device, &self.queue);
        let n_entries = u32::try_from(pack.entries.len())
            .map_err(|_| RenderError::Backend("too many strokes for the device".into()))?;
        let groups = GpuContext::grid(n_entries.div_ceil(GROUP_1D))?;
        let bytes = (pack.values.len().max(1) * 4) as u64;
        let init = |label: &str, data: &[u8], usage: U| {
            dev.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: data,
                usage,
            })
        };
        // Storage bindings may not be empty: pad the per-point flags with one word.
        let mut frozen = pack.point_frozen.clone();
        frozen.push(0);
        let entries = init(
            "adam entries",
            bytemuck::cast_slice(&pack.entries),
            U::STORAGE,
        );
        let values = init(
            "adam values",
            bytemuck::cast_slice(&pack.values),
            U::STORAGE | U::COPY_SRC,
        );
        let zeros = vec![0f32; pack.values.len()];
        let m = init(
            "adam first moments",
            bytemuck::cast_slice(&zeros),
            U::STORAGE | U::COPY_SRC,
        );
        let v = init(
            "adam second moments",
            bytemuck::cast_slice(&zeros),
            U::STORAGE | U::COPY_SRC,
        );
        let point_frozen = init(
            "adam frozen points",
            bytemuck::cast_slice(&frozen),
            U::STORAGE,
        );
        let grads = init(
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
        let pipe = &self.pipelines[Kernel::Adam as usize];
        let bg = dev.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("adam"),
            layout: &pipe.get_bind_group_layout(0),
            entries: &[&params, &entries, &values, &grads, &m, &v, &point_frozen]
                .iter()
                .enumerate()
                .map(|(i, b)| wgpu::BindGroupEntry {
                    binding: i as u32,
                    resource: b.as_entire_binding(),
                })
                .collect::<Vec<_>>(),
        });
        for (i, (g, lr)) in steps.iter().enumerate() {
            let p = GpuAdamParams {
                lr_points: lr.points as f32,
                lr_width: lr.width as f32,
                lr_texture: lr.texture as f32,
                lr_kd: lr.kd as f32,
                lr_levels: lr.levels as f32,
                lr_density: lr.density as f32,
                n_entries,
                groups_x: groups.0,
                step: i as u32,
                ..GpuAdamParams::default()
            };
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
                pass.dispatch_workgroups(groups.0, groups.1, 1);
            }
            q.submit(Some(enc.finish()));
        }
        let read = dev.create_buffer(&wgpu::BufferDescriptor {
            label: Some("adam read-back"),
            size: 3 * bytes,
            usage: U::MAP_READ | U::COPY_DST,
            mapped_at_creation: false,
        });
        let mut enc = dev.create_command_encoder(&Default::default());
        for (k, b) in [&values, &m, &v].into_iter().enumerate() {
            enc.copy_buffer_to_buffer(b, 0, &read, k as u64 * bytes, bytes);
        }
        q.submit(Some(enc.finish()));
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
        let all: Vec<f32> = {
            let view = read.slice(..).get_mapped_range().map_err(|_| {
                RenderError::Backend("GPU read-back: the mapped range could not be read".into())
            })?;
            bytemuck::pod_collect_to_vec(&view[..])
        };
        read.unmap();
        let n = pack.values.len();
        let part = |k: usize| all[k * (bytes as usize / 4)..][..n].to_vec();
        Ok(AdamState {
            values: part(0),
            m: part(1),
            v: part(2),
        })
    }
}
