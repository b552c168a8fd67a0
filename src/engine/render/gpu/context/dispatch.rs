//! The dispatch table of one batch: every kernel in dispatch order with exactly the bindings
//! its entry point uses (the pipelines' layouts are derived from the shaders, so a binding
//! more or less is a validation error), its grid, and whether it runs. Rows → binning
//! (count, two prefix sums, tiles, scatter, sort, per-Gaussian lists) → forward → loss →
//! backward → reduce → adjoint → stroke gradients; a binning-only batch ([`super::GpuContext::bins`]) stops
//! after the binning.

use super::buffers::binding;
use super::GpuContext;
use crate::engine::render::gpu::batch::Batch;
use crate::engine::render::gpu::layout::{GpuParams, GpuScanParams, Kernel, GROUP_1D};
use crate::engine::render::RenderError;

/// One dispatch.
pub(super) struct Step<'a> {
    pub kernel: Kernel,
    pub binds: Vec<(u32, wgpu::BindingResource<'a>)>,
    pub grid: (u32, u32),
    pub run: bool,
}

fn step(
    kernel: Kernel,
    binds: Vec<(u32, wgpu::BindingResource<'_>)>,
    grid: (u32, u32),
    run: bool,
) -> Step<'_> {
    Step {
        kernel,
        binds,
        grid,
        run,
    }
}

impl GpuContext {
    /// The batch's dispatches (buffers already sized for it): the loss and its gradient
    /// when `loss`, the adjoint and the stroke gradients when `run_adjoint` too.
    pub(super) fn steps(
        &self,
        b: &Batch,
        params: &GpuParams,
        [scan_g, scan_t]: [&GpuScanParams; 2],
        loss: bool,
        run_adjoint: bool,
    ) -> Result<Vec<Step<'_>>, RenderError> {
        let g_strokes = GpuContext::grid(params.n_strokes.div_ceil(GROUP_1D))?;
        let (g_gauss, g_tiles, g_tiles_1d, g_entries, g_samples) = (
            GpuContext::grid(params.n_gauss.div_ceil(GROUP_1D))?,
            GpuContext::grid(params.n_tiles)?,
            GpuContext::grid(params.n_tiles.div_ceil(GROUP_1D))?,
            GpuContext::grid(params.n_entries.div_ceil(GROUP_1D))?,
            GpuContext::grid(params.n_samples.div_ceil(GROUP_1D))?,
        );
        let (g_scan_g, g_scan_t) = (
            GpuContext::grid(scan_g.n_blocks)?,
            GpuContext::grid(scan_t.n_blocks)?,
        );
        let (has_gauss, has_tiles, has_entries) = (b.n_gauss > 0, b.n_tiles > 0, b.n_entries > 0);
        let mut steps: Vec<Step> = vec![step(
            Kernel::Rows,
            vec![
                (0, binding(&self.params)),
                (1, binding(&self.gauss)),
                (4, binding(&self.jobs)),
                (13, binding(&self.samples)),
                (14, binding(&self.tex)),
                (19, binding(&self.frames)),
                (20, binding(&self.strokes)),
                (22, binding(&self.points)),
                (23, binding(&self.calibration)),
            ],
            g_samples,
            b.n_samples > 0,
        )];
        steps.push(step(
            Kernel::BinCount,
            vec![
                (0, binding(&self.params)),
                (1, binding(&self.gauss)),
                (4, binding(&self.jobs)),
                (10, binding(&self.gauss_start)),
                (17, binding(&self.tile_count)),
            ],
            g_gauss,
            has_gauss,
        ));
        for (data, sp, grid) in [
            (&self.gauss_start, &self.scan_gauss, g_scan_g),
            (&self.tile_count, &self.scan_tiles, g_scan_t),
        ] {
            steps.extend([
                step(
                    Kernel::ScanBlocks,
                    vec![
                        (0, binding(sp)),
                        (1, binding(data)),
                        (2, binding(&self.scan_sums)),
                    ],
                    grid,
                    true,
                ),
                step(
                    Kernel::ScanSums,
                    vec![(0, binding(sp)), (2, binding(&self.scan_sums))],
                    (1, 1),
                    true,
                ),
                step(
                    Kernel::ScanAdd,
                    vec![
                        (0, binding(sp)),
                        (1, binding(data)),
                        (2, binding(&self.scan_sums)),
                    ],
                    grid,
                    true,
                ),
            ]);
        }
        steps.extend([
            step(
                Kernel::BinTiles,
                vec![
                    (0, binding(&self.params)),
                    (3, binding(&self.tiles)),
                    (4, binding(&self.jobs)),
                    (17, binding(&self.tile_count)),
                ],
                g_tiles_1d,
                has_tiles,
            ),
            step(
                Kernel::BinScatter,
                vec![
                    (0, binding(&self.params)),
                    (1, binding(&self.gauss)),
                    (2, binding(&self.entries)),
                    (3, binding(&self.tiles)),
                    (4, binding(&self.jobs)),
                    (18, binding(&self.tile_fill)),
                ],
                g_gauss,
                has_gauss,
            ),
            step(
                Kernel::BinSort,
                vec![
                    (0, binding(&self.params)),
                    (2, binding(&self.entries)),
                    (3, binding(&self.tiles)),
                ],
                g_tiles,
                has_entries,
            ),
            step(
                Kernel::BinCsr,
                vec![
                    (0, binding(&self.params)),
                    (1, binding(&self.gauss)),
                    (2, binding(&self.entries)),
                    (3, binding(&self.tiles)),
                    (10, binding(&self.gauss_start)),
                    (11, binding(&self.gauss_entries)),
                    (17, binding(&self.tile_count)),
                ],
                g_entries,
                has_entries,
            ),
        ]);
        if loss {
            let targets = self
                .targets
                .as_ref()
                .expect("placed above")
                .as_entire_binding();
            steps.extend([
                step(
                    Kernel::Forward,
                    vec![
                        (0, binding(&self.params)),
                        (1, binding(&self.gauss)),
                        (2, binding(&self.entries)),
                        (3, binding(&self.tiles)),
                        (4, binding(&self.jobs)),
                        (5, binding(&self.t_img)),
                    ],
                    g_tiles,
                    has_tiles,
                ),
                step(
                    Kernel::Loss,
                    vec![
                        (0, binding(&self.params)),
                        (3, binding(&self.tiles)),
                        (4, binding(&self.jobs)),
                        (5, binding(&self.t_img)),
                        (6, targets),
                        (7, binding(&self.g_img)),
                        (8, binding(&self.tile_sums)),
                    ],
                    g_tiles,
                    has_tiles,
                ),
                step(
                    Kernel::Backward,
                    vec![
                        (0, binding(&self.params)),
                        (1, binding(&self.gauss)),
                        (2, binding(&self.entries)),
                        (3, binding(&self.tiles)),
                        (4, binding(&self.jobs)),
                        (7, binding(&self.g_img)),
                        (9, binding(&self.partial)),
                        (17, binding(&self.tile_count)),
                    ],
                    g_entries,
                    has_entries,
                ),
                step(
                    Kernel::Reduce,
                    vec![
                        (0, binding(&self.params)),
                        (9, binding(&self.partial)),
                        (10, binding(&self.gauss_start)),
                        (11, binding(&self.gauss_entries)),
                        (12, binding(&self.gauss_grad)),
                    ],
                    g_gauss,
                    has_gauss,
                ),
                step(
                    Kernel::Adjoint,
                    vec![
                        (0, binding(&self.params)),
                        (12, binding(&self.gauss_grad)),
                        (13, binding(&self.samples)),
                        (14, binding(&self.tex)),
                        (15, binding(&self.sample_grad)),
                        (16, binding(&self.row_tex)),
                        (4, binding(&self.jobs)),
                        (19, binding(&self.frames)),
                        (20, binding(&self.strokes)),
                        (22, binding(&self.points)),
                        (23, binding(&self.calibration)),
                    ],
                    g_samples,
                    run_adjoint,
                ),
                step(
                    Kernel::StrokeGrad,
                    vec![
                        (0, binding(&self.params)),
                        (13, binding(&self.samples)),
                        (14, binding(&self.tex)),
                        (15, binding(&self.sample_grad)),
                        (16, binding(&self.row_tex)),
                        (19, binding(&self.frames)),
                        (20, binding(&self.strokes)),
                        (21, binding(&self.stroke_grad)),
                        (23, binding(&self.calibration)),
                    ],
                    g_strokes,
                    run_adjoint && b.n_strokes > 0,
                ),
            ]);
        }
        Ok(steps)
    }
}
