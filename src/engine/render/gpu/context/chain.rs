//! Chains of fitting iterations on the device: [`GpuContext::chains`] runs whole iterations
//! (the loss and its gradient on the batch's kernels, then `shaders/adam.wgsl`'s `globals`,
//! the Adam step and `write`), several in one submission, for one drawing or several as layers
//! of one batch (each with its own learning rates, all with the same number of iterations).
//!
//! Owns: [`ChainResult`], the chain's buffers and dispatches ([`ChainBuffers`], encoded by
//! the batch after each iteration's loss and gradient), and the merge of the jobs' Adam packs
//! into the batch's numbering.
//!
//! Behaviour: each job runs on the sample layout it was packed with, which follows the stepped
//! strokes from one iteration to the next as a kept layout does on the CPU (`write` moves the
//! samples and scales their cells, `shaders/rows.wgsl` sets their rows within the Gaussian
//! slots of a pack made by `JobPack::refill_chain`; `splat::expand_kept_into`): only the
//! parameters, the moments, each iteration's loss and tile-entry count come back, once.
//!
//! Limits: the buffers of a chain are made per call, not pooled as the batch's are.

use super::buffers::buffer;
use super::step::{adam_params, bind_group, floats, init, read_parts, scratch, StepBuffers};
use super::submit::Mode;
use super::GpuContext;
use crate::engine::optim::LearningRates;
use crate::engine::render::gpu::adam_pack::{AdamPack, AdamState};
use crate::engine::render::gpu::batch::Batch;
use crate::engine::render::gpu::layout::{
    GpuAdamEntry, GpuChainJob, GpuRates, Kernel, ADAM_GLOBAL, GROUP_1D,
};
use crate::engine::render::gpu::pack::JobPack;
use crate::engine::render::RenderError;

/// What a chain leaves: the parameters and moments after its last step, and each
/// iteration's loss (before its step), in order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ChainResult {
    pub state: AdamState,
    pub losses: Vec<f32>,
}

/// The buffers of one chain, and its dispatches ([`GpuContext::encode_and_submit`] encodes
/// them after each iteration's loss and gradient).
pub(super) struct ChainBuffers {
    step: StepBuffers,
    /// The jobs' learning rates, a row per iteration.
    rates: wgpu::Buffer,
    jobs: wgpu::Buffer,
    losses: wgpu::Buffer,
    totals: wgpu::Buffer,
    /// One uniform per iteration (its learning rates and step).
    params: Vec<wgpu::Buffer>,
    /// What `write` keeps of the layout at the first iteration, for the kept layout to
    /// follow its strokes: each entry's stroke length and each sample's cell.
    laid_len: wgpu::Buffer,
    laid_cell: wgpu::Buffer,
    n_jobs: u32,
}

impl ChainBuffers {
    /// `rates[i]`: iteration `i`'s learning rates, one per job; `n_samples`: the batch's.
    fn new(
        ctx: &GpuContext,
        pack: &AdamPack,
        jobs: &[GpuChainJob],
        rates: &[GpuRates],
        iterations: usize,
        n_samples: usize,
    ) -> Result<Self, RenderError> {
        use wgpu::BufferUsages as U;
        let dev = &ctx.device;
        let step = StepBuffers::new(ctx, pack)?;
        let n_jobs = u32::try_from(jobs.len())
            .map_err(|_| RenderError::Backend("too many jobs for the device".into()))?;
        let params = (0..iterations)
            .map(|i| {
                let p = adam_params(step.n_entries, step.groups.0, i as u32, n_jobs);
                init(dev, "chain step", bytemuck::bytes_of(&p), U::UNIFORM)
            })
            .collect();
        let losses = vec![0f32; iterations * jobs.len()];
        Ok(ChainBuffers {
            step,
            rates: init(dev, "chain rates", bytemuck::cast_slice(rates), U::STORAGE),
            jobs: init(dev, "chain jobs", bytemuck::cast_slice(jobs), U::STORAGE),
            losses: init(
                dev,
                "chain losses",
                bytemuck::cast_slice(&losses),
                U::STORAGE | U::COPY_SRC,
            ),
            totals: init(
                dev,
                "chain entry counts",
                bytemuck::cast_slice(&vec![0u32; iterations]),
                U::COPY_DST | U::COPY_SRC,
            ),
            params,
            // Storage bindings may not be empty.
            laid_len: scratch(dev, "chain laid lengths", pack.entries.len()),
            laid_cell: scratch(dev, "chain laid cells", n_samples),
            n_jobs,
        })
    }

    pub(super) fn iterations(&self) -> usize {
        self.params.len()
    }

    pub(super) fn n_jobs(&self) -> u32 {
        self.n_jobs
    }

    /// Per iteration, the bind groups of `globals`, the step and `write` (the batch's
    /// buffers already sized for it).
    pub(super) fn bind_groups(&self, ctx: &GpuContext) -> Vec<[wgpu::BindGroup; 3]> {
        let grads = buffer(&ctx.stroke_grad);
        let sb = &self.step;
        self.params
            .iter()
            .map(|p| {
                [
                    bind_group(
                        ctx,
                        Kernel::AdamGlobals,
                        &[
                            (0, p),
                            (11, &self.jobs),
                            (12, buffer(&ctx.jobs)),
                            (13, buffer(&ctx.tile_sums)),
                            (14, buffer(&ctx.strokes)),
                            (15, buffer(&ctx.tex)),
                            (16, grads),
                            (17, &self.losses),
                        ],
                    ),
                    sb.step_group(ctx, p, grads, &self.rates),
                    bind_group(
                        ctx,
                        Kernel::AdamWrite,
                        &[
                            (0, p),
                            (1, &sb.entries),
                            (2, &sb.values),
                            (14, buffer(&ctx.strokes)),
                            (18, buffer(&ctx.points)),
                            (19, buffer(&ctx.tex)),
                            (20, buffer(&ctx.jobs)),
                            (21, buffer(&ctx.frames)),
                            (22, buffer(&ctx.samples)),
                            (23, &self.laid_len),
                            (24, &self.laid_cell),
                        ],
                    ),
                ]
            })
            .collect()
    }

    /// Iteration `it`'s `globals`, step and `write`, after its loss and gradient. The last
    /// iteration runs no `write`: nothing reads what it writes (the stepped state comes back
    /// from the step's own buffers), and its arc-length walk would cost a pass per stroke.
    pub(super) fn encode(
        &self,
        ctx: &GpuContext,
        pass: &mut wgpu::ComputePass<'_>,
        groups: &[[wgpu::BindGroup; 3]],
        it: usize,
    ) {
        let [g, a, w] = &groups[it];
        let job_groups = (self.n_jobs.div_ceil(GROUP_1D).max(1), 1);
        let last = it + 1 == groups.len();
        let kernels = [
            (Kernel::AdamGlobals, g, job_groups),
            (Kernel::Adam, a, self.step.groups),
            (Kernel::AdamWrite, w, self.step.groups),
        ];
        for &(kernel, bg, grid) in &kernels[..if last { 2 } else { 3 }] {
            pass.set_pipeline(&ctx.pipelines[kernel as usize]);
            pass.set_bind_group(0, bg, &[]);
            pass.dispatch_workgroups(grid.0, grid.1, 1);
        }
    }

    /// Copies iteration `it`'s entry count (`from` at `offset`) aside.
    pub(super) fn record_total(
        &self,
        enc: &mut wgpu::CommandEncoder,
        from: &wgpu::Buffer,
        offset: u64,
        it: usize,
    ) {
        enc.copy_buffer_to_buffer(from, offset, &self.totals, it as u64 * 4, 4);
    }

    /// Reads the chain's results back: the state, the losses and the entry counts.
    fn read(&self, ctx: &GpuContext) -> Result<(AdamState, Vec<f32>, Vec<u32>), RenderError> {
        let n = self.iterations() as u64;
        let [s0, s1, s2] = self.step.state_parts();
        let parts = [
            s0,
            s1,
            s2,
            (&self.losses, n * self.n_jobs as u64 * 4),
            (&self.totals, n * 4),
        ];
        let [values, m, v, losses, totals] = read_parts(ctx, &parts)?
            .try_into()
            .map_err(|_| RenderError::Backend("GPU read-back: parts missing".into()))?;
        let state = AdamState {
            values: floats(values),
            m: floats(m),
            v: floats(v),
        };
        Ok((state, floats(losses), totals))
    }
}

impl GpuContext {
    /// Runs `lrs.len()` fitting iterations of one drawing on the device in one submission:
    /// each renders `pack` (its sample counts as packed, the samples following the strokes
    /// as a kept layout does, their rows only where the pack gave them slots:
    /// [`JobPack::refill_chain`]), takes the loss against its
    /// target and the gradient, and steps `adam` (packed from the same drawing) with that
    /// iteration's learning rates, on the gradient times the pixel count, as the fit does;
    /// the stepped parameters are what the next iteration draws. The moments start at the
    /// pack's ([`AdamPack::finish`] hands them back to the fit's optimiser).
    pub fn chain(
        &mut self,
        pack: &JobPack,
        adam: &AdamPack,
        lrs: &[LearningRates],
    ) -> Result<ChainResult, RenderError> {
        self.chains(&[(pack, adam, lrs)])?
            .pop()
            .ok_or_else(|| RenderError::Backend("a chain without a result".into()))
    }

    /// [`GpuContext::chain`] for several drawings at once, as layers of one batch: the same
    /// number of iterations each (their rates their own), one submission, one read-back.
    pub fn chains(
        &mut self,
        jobs: &[(&JobPack, &AdamPack, &[LearningRates])],
    ) -> Result<Vec<ChainResult>, RenderError> {
        let iterations = jobs.first().map_or(0, |j| j.2.len());
        if jobs.iter().any(|j| j.2.len() != iterations) {
            return Err(RenderError::Backend(
                "the chains of one batch must have the same length".into(),
            ));
        }
        if jobs.iter().any(|j| j.0.target_ref().is_none()) {
            return Err(RenderError::Backend("a chain needs a target".into()));
        }
        let packs: Vec<&JobPack> = jobs.iter().map(|j| j.0).collect();
        let mut b = Batch::default();
        b.plan(&packs);
        let merged = merge(&b, jobs)?;
        let chain_jobs: Vec<GpuChainJob> = b
            .ranges
            .iter()
            .enumerate()
            .map(|(j, r)| GpuChainJob {
                grad: (b.n_grad + 3 * j) as u32,
                first_stroke: r.stroke_offset as u32,
                n_strokes: jobs[j].0.strokes.len() as u32,
                n_tiles: r.tiles as u32,
            })
            .collect();
        let rates: Vec<GpuRates> = (0..iterations)
            .flat_map(|i| jobs.iter().map(move |j| GpuRates::of(&j.2[i])))
            .collect();
        let cb = ChainBuffers::new(self, &merged, &chain_jobs, &rates, iterations, b.n_samples)?;
        let (state, losses, totals) = self.guarded(|ctx| {
            ctx.encode_and_submit(&b, &packs, Mode::Loss { want_t: false }, Some(&cb))?;
            cb.read(ctx)
        })?;
        if let Some(t) = totals.iter().find(|&&t| t as usize > b.n_entries) {
            return Err(RenderError::Backend(format!(
                "an iteration of the chain made {t} tile entries, more than the {} planned",
                b.n_entries
            )));
        }
        // Each job's share of the state (its values where its pack put them) and losses.
        let n_jobs = jobs.len();
        let mut at = 0;
        Ok(jobs
            .iter()
            .enumerate()
            .map(|(j, (_, adam, _))| {
                let n = adam.values.len();
                let part = |xs: &[f32]| xs[at..at + n].to_vec();
                let r = ChainResult {
                    state: AdamState {
                        values: part(&state.values),
                        m: part(&state.m),
                        v: part(&state.v),
                    },
                    losses: (0..iterations).map(|i| losses[i * n_jobs + j]).collect(),
                };
                at += n;
                r
            })
            .collect())
    }
}

/// The jobs' Adam packs as one, in the batch's numbering: each job's values after the last
/// one's, its strokes' gradients where the batch put them (and its globals' three after all
/// the strokes', in job order), its strokes' and job's tables for `write`, its rates by job,
/// and every gradient scaled by its job's pixel count (the fit steps on the loss times it).
fn merge(
    b: &Batch,
    jobs: &[(&JobPack, &AdamPack, &[LearningRates])],
) -> Result<AdamPack, RenderError> {
    let mut out = AdamPack::default();
    for (j, ((pack, adam, _), r)) in jobs.iter().zip(&b.ranges).enumerate() {
        let consistent = adam.entries.len() == pack.strokes.len() + 1
            && adam
                .entries
                .last()
                .is_some_and(|g| g.flags & ADAM_GLOBAL != 0)
            && adam
                .entries
                .iter()
                .zip(&pack.strokes)
                .all(|(e, s)| e.grad == s.grad);
        if !consistent {
            return Err(RenderError::Backend(
                "the Adam pack is not of the drawing packed for the chain".into(),
            ));
        }
        let (values, frozen) = (out.values.len() as u32, out.point_frozen.len() as u32);
        let npix = (pack.width as f64 * pack.height as f64) as f32;
        for (k, e) in adam.entries.iter().enumerate() {
            let global = e.flags & ADAM_GLOBAL != 0;
            out.entries.push(GpuAdamEntry {
                start: e.start + values,
                grad: if global {
                    (b.n_grad + 3 * j) as u32
                } else {
                    e.grad + r.grad_offset as u32
                },
                first_point: e.first_point + frozen,
                scale: npix,
                owner: if global {
                    j as u32
                } else {
                    (r.stroke_offset + k) as u32
                },
                job: j as u32,
                ..*e
            });
        }
        out.values.extend(&adam.values);
        out.m.extend(&adam.m);
        out.v.extend(&adam.v);
        out.point_frozen.extend(&adam.point_frozen);
    }
    Ok(out)
}
