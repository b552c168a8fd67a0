//! One batch on the device, from upload to read-back ([`GpuContext::encode_and_submit`]): the
//! batch's counts and grids as uniforms, its targets placed ([`super::buffers`]), its packs'
//! arrays written into staging memory, the buffers sized, the dispatches of
//! [`super::dispatch`] encoded (for a chain, once per iteration with the chain's Adam
//! dispatches after each, [`super::chain`]), one submission, and the read-back mapped once
//! and copied out.
//!
//! Behaviour: a loss batch reads back the tile entry count, the per-tile loss sums, the
//! strokes' gradients and (when asked) the transmittance into kept buffers; a binning-only
//! batch (tests) reads back the whole binning into buffers made per call. The entry count is
//! checked against the planned bound: a count past it fails the batch.
//!
//! Limits: counts past u32 fail the batch before anything is encoded.

use super::buffers::{buffer, Slot};
use super::chain::ChainBuffers;
use super::{GpuContext, Readback};
use crate::engine::render::gpu::batch::{Batch, Part};
use crate::engine::render::gpu::layout::{
    GpuEntry, GpuJob, GpuParams, GpuScanParams, GpuTile, GROUP_1D, SCAN_BLOCK,
};
use crate::engine::render::gpu::pack::JobPack;
use crate::engine::render::RenderError;
use std::mem::size_of;
use std::sync::Arc;

impl GpuContext {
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

    pub(super) fn encode_and_submit(
        &mut self,
        b: &Batch,
        packs: &[&JobPack],
        mode: Mode,
        chain: Option<&ChainBuffers>,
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
            (vec![super::super::layout::NO_TARGET; packs.len()], 0, 0)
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
        // The entry buffers were sized by the CPU's bound (bound::entry_bound); a count past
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
pub(super) enum Mode {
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

fn too_big(_: std::num::TryFromIntError) -> RenderError {
    too_big_msg()
}

fn too_big_msg() -> RenderError {
    RenderError::Backend("the batch has more than 2^32 pixels, tiles or Gaussians".into())
}
