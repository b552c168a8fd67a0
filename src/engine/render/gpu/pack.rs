//! Packing drawings for the device: each caller lays out its drawing's samples on its own
//! thread and packs them ([`JobPack::new`]: each centerline sample in f32, [`GpuSample`],
//! and where it sits on its stroke, [`GpuFrame`], from [`Splats::for_each_sample`]; the
//! strokes, their control points and tables (`k`, `d`, width coefficients, texture cells,
//! from which the device evaluates each sample's extent, mass and texture); an upper bound
//! of the (Gaussian, tile) overlaps its rows will make, from the largest scale of each
//! sample's band ([`crate::engine::splat::profile::sigma_bound`]: no extent is evaluated on
//! the CPU), and the scheduler lays the packs of a batch out as one set of arrays
//! ([`Batch::plan`]) and writes each array straight into the device's staging memory, the
//! jobs in parallel, with the indices shifted to the batch's numbering ([`Batch::write`]):
//! one copy per byte, not two, and not on the scheduler thread alone (at 512 px / 100
//! strokes a job uploads about 0.6 MB per iteration; its target only at its first
//! iteration, `targets`, and the pack holds the caller's [`SharedTarget`], not a copy).
//! [`unpack_grad`] reads the strokes' gradients the device returns.
//!
//! The device makes the Gaussians from the samples (`shaders/rows.wgsl`) and bins them into
//! tiles (`shaders/bin.wgsl`: the tiles, the entries sorted by tile then by Gaussian index,
//! which is the reference's compositing order, and each Gaussian's entries in tile order).
//! [`reference_gaussians`] and [`reference_bins`] are the same on the CPU, which the tests hold
//! the device to. Limits: indices are u32 (a batch over 2³² entries or pixels
//! is refused by the size check before any allocation). The one `unsafe` of the crate is
//! here: a `Send` wrapper for wgpu's write-only view of bytes (`SendBytes`).

use super::layout::{
    grad_len, GpuEntry, GpuFrame, GpuGaussian, GpuJob, GpuSample, GpuStroke, GpuTile, BAND_EDGE,
    BAND_FULL, BAND_INTERIOR, FRAME_AT_END, FRAME_CAP, SAMPLE_SLOTTED, TILE,
};
use super::targets::SharedTarget;
use crate::engine::render::cpu::pixel_range;
use crate::engine::splat::device::{SampleShape, SampleView};
use crate::engine::splat::profile::{sigma_bound, Band, BOX_SIGMAS};
use crate::engine::splat::{DrawingGrad, Splats};
use crate::engine::stroke::Drawing;
use bytemuck::Pod;
use rayon::prelude::*;
use std::mem::size_of;
use wgpu::WriteOnly;

/// One drawing, ready to be added to a batch.
#[derive(Debug, Default, PartialEq)]
pub struct JobPack {
    pub width: u32,
    pub height: u32,
    pub ink: f32,
    pub span: f32,
    /// The drawing's Gaussian density ρ.
    pub rho: f32,
    /// Gaussians the device makes from the samples (`shaders/rows.wgsl`).
    pub n_gauss: usize,
    /// An upper bound of the (Gaussian, tile) overlaps those Gaussians make (from each
    /// sample's rows and Gaussian scale, [`entry_bound`]): the batch's entry buffers are sized
    /// by it, and the device counts the real number (`shaders/bin.wgsl`).
    pub n_entries: usize,
    /// The target (`None` for a forward-only render), shared with the caller and the other
    /// packs of its fit, with the hash by which the scheduler finds it on the device; it is
    /// uploaded only where the device does not hold it already ([`super::targets`]).
    pub target: Option<SharedTarget>,
    /// Centerline samples, Gaussian and texture indices relative to this job: the rows
    /// kernel makes their Gaussians, the row adjoint pulls their gradients back.
    pub samples: Vec<GpuSample>,
    /// Where each sample sits on its stroke (the per-sample half of the adjoint,
    /// `shaders/adjoint.wgsl`), in the order of `samples`.
    pub frames: Vec<GpuFrame>,
    /// Every stroke's control points in f32, strokes in order.
    pub points: Vec<[f32; 2]>,
    /// The strokes: their sample ranges, texture tables and gradient ranges
    /// (`shaders/stroke_grad.wgsl`).
    pub strokes: Vec<GpuStroke>,
    /// Floats of the drawing's gradient as the device returns it ([`unpack_grad`]).
    pub n_grad: usize,
    /// Every stroke's texture table, concatenated: rows, cols, then each cell's opacity as
    /// f32 bits.
    pub tex: Vec<u32>,
    /// The most rows any one sample has (a batch with more than
    /// [`SAMPLE_ROWS`](super::layout::SAMPLE_ROWS) is refused: [`Footprint::max_rows`]).
    pub max_rows: usize,
}

/// The tiles a Gaussian's box meets, `[tx0, tx1) × [ty0, ty1)` in its job's tile grid (all
/// zero for an empty box): WGSL `tile_span` (common.wgsl), the same rule.
pub fn tile_span(g: &GpuGaussian) -> (u32, u32, u32, u32) {
    let ((x0, x1), (y0, y1)) = (g.x_range(), g.y_range());
    if x0 >= x1 || y0 >= y1 {
        return (0, 0, 0, 0);
    }
    (
        x0 / TILE,
        (x1 - 1) / TILE + 1,
        y0 / TILE,
        (y1 - 1) / TILE + 1,
    )
}

/// Relative and absolute slack on a Gaussian scale for [`entry_bound`]: the device computes
/// the scale in f32.
const SIGMA_SLACK: (f64, f64) = (1e-4, 1e-4);

/// Most tiles a Gaussian of scale `sigma` can meet in a grid of `tiles` columns (or rows):
/// its box holds at most ⌊2·BOX_SIGMAS·σ⌋ + 1 pixel centres, and a run of L pixels meets at
/// most ⌊(L - 1) / TILE⌋ + 2 tiles.
pub fn tiles_per_axis(sigma: f64, tiles: u32) -> u64 {
    tiles_meeting(sigma).min(tiles as u64)
}

/// [`tiles_per_axis`] in an unbounded grid (`u64::MAX` for a scale that is not finite).
fn tiles_meeting(sigma: f64) -> u64 {
    let s = sigma * (1.0 + SIGMA_SLACK.0) + SIGMA_SLACK.1;
    let span = 2.0 * BOX_SIGMAS * s;
    if !span.is_finite() {
        return u64::MAX;
    }
    // `span ≥ 0`, so truncation is its floor (and no libm call: x86-64's baseline has no
    // rounding instruction; `floor` was 5 % of the packing).
    (span * (1.0 / TILE as f64)) as u64 + 2
}

/// An upper bound of the tile entries of `rows` Gaussians of scale `sigma` in a job of
/// `grid` tiles.
pub fn entry_bound(rows: usize, sigma: f64, grid: (u32, u32)) -> usize {
    let t = tiles_meeting(sigma);
    let per = t.min(grid.0 as u64) * t.min(grid.1 as u64);
    (rows as u64).saturating_mul(per).min(usize::MAX as u64) as usize
}

/// A drawing's Gaussians as the device holds them, converted on the CPU from the f64
/// expansion (`splats` from [`crate::engine::splat::expand`]), with the reference's pixel boxes:
/// the model the device's rows kernel is held to (tests), and the input of
/// [`reference_bins`].
pub fn reference_gaussians(drawing: &Drawing, splats: &Splats) -> Vec<GpuGaussian> {
    let (width, height) = (drawing.width, drawing.height);
    splats
        .gaussians
        .iter()
        .map(|g| {
            let (x0, x1) = pixel_range(g.x, g.sigma, width);
            let (y0, y1) = pixel_range(g.y, g.sigma, height);
            GpuGaussian {
                x: g.x as f32,
                y: g.y as f32,
                sigma: g.sigma as f32,
                opacity: g.opacity as f32,
                xs: GpuGaussian::pair(x0 as u32, x1 as u32),
                ys: GpuGaussian::pair(y0 as u32, y1 as u32),
            }
        })
        .collect()
}

impl JobPack {
    /// Packs the drawing's samples (`splats`, from [`crate::engine::splat::expand_samples_into`]
    /// or a full expansion).
    pub fn new(drawing: &Drawing, splats: &Splats, target: Option<SharedTarget>) -> Self {
        let mut p = JobPack::default();
        p.refill(drawing, splats, target);
        p
    }

    /// [`Self::new`] for a chain of iterations on the device ([`Self::refill_chain`]).
    pub fn new_chain(drawing: &Drawing, splats: &Splats, target: Option<SharedTarget>) -> Self {
        let mut p = JobPack::default();
        p.refill_chain(drawing, splats, target);
        p
    }

    /// [`Self::new`] into this pack's vectors, reusing their memory: fresh vectors of this
    /// size come from the kernel page by page, and those page faults cost more than the
    /// packing itself.
    pub fn refill(&mut self, drawing: &Drawing, splats: &Splats, target: Option<SharedTarget>) {
        self.refill_as(drawing, splats, target, false);
    }

    /// [`Self::refill`] for a chain of iterations on the device
    /// ([`super::context::GpuContext::chain`]): each sample gets its Gaussian slots
    /// ([`SampleView::slots`]) and [`SAMPLE_SLOTTED`], so `shaders/rows.wgsl` makes its
    /// rows follow the stroke's width within them as the CPU's kept layout does; the slots
    /// its rows leave empty hold Gaussians of no pixel.
    pub fn refill_chain(
        &mut self,
        drawing: &Drawing,
        splats: &Splats,
        target: Option<SharedTarget>,
    ) {
        self.refill_as(drawing, splats, target, true);
    }

    fn refill_as(
        &mut self,
        drawing: &Drawing,
        splats: &Splats,
        target: Option<SharedTarget>,
        slotted: bool,
    ) {
        self.width = drawing.width;
        self.height = drawing.height;
        self.samples.clear();
        self.frames.clear();
        self.tex.clear();
        let grid = self.tile_grid();
        (self.n_entries, self.n_grad, self.n_gauss) =
            pack_samples(drawing, splats, grid, self, slotted);
        self.ink = drawing.ink as f32;
        self.rho = drawing.density as f32;
        self.span = (drawing.paper - drawing.ink) as f32;
        self.target = target;
    }

    /// Bytes of memory the pack's vectors hold (their capacity; not the shared target's, which
    /// a pack given back to the pool no longer holds).
    pub fn heap_bytes(&self) -> usize {
        self.samples.capacity() * size_of::<GpuSample>()
            + self.frames.capacity() * size_of::<GpuFrame>()
            + self.points.capacity() * 8
            + self.strokes.capacity() * size_of::<GpuStroke>()
            + self.tex.capacity() * 4
    }

    pub fn pixels(&self) -> u64 {
        self.width as u64 * self.height as u64
    }

    /// The job's tile grid: columns and rows of [`TILE`]-px tiles.
    pub fn tile_grid(&self) -> (u32, u32) {
        (self.width.div_ceil(TILE), self.height.div_ceil(TILE))
    }

    pub fn tiles(&self) -> usize {
        let (x, y) = self.tile_grid();
        x as usize * y as usize
    }

    /// The target, for [`super::targets::TargetCache::place`] (`None` for a forward-only
    /// render).
    pub fn target_ref(&self) -> Option<&SharedTarget> {
        self.target.as_ref()
    }
}

/// The binning of a batch, as the device's `shaders/bin.wgsl` makes it: tiles (row-major per
/// job, jobs in order) with their entry ranges, the entries sorted by tile then by Gaussian
/// index (the compositing order of the CPU reference), and each Gaussian's entries in tile
/// order as a CSR (`gauss_entries[gauss_start[i]..gauss_start[i + 1]]`). From the device
/// ([`super::context::GpuContext::bins`]) also the Gaussians it binned.
#[derive(Debug, Default, PartialEq)]
pub struct Bins {
    pub gaussians: Vec<GpuGaussian>,
    pub tiles: Vec<GpuTile>,
    pub entries: Vec<GpuEntry>,
    pub gauss_start: Vec<u32>,
    pub gauss_entries: Vec<u32>,
}

/// The binning of a planned batch's Gaussians (`gaussians`, the batch's numbering: each job's
/// range is [`Batch::ranges`]), on the CPU: a counting sort by tile, serial. The reference
/// the device's binning is held to (tests), and the form the kernels follow.
pub fn reference_bins(batch: &Batch, gaussians: &[GpuGaussian]) -> Bins {
    let mut b = Bins {
        gauss_start: vec![0],
        ..Bins::default()
    };
    for (job, (j, r)) in batch.jobs.iter().zip(&batch.ranges).enumerate() {
        let tiles_x = j.tiles_x as usize;
        let ntiles = r.tiles;
        let (tile_offset, entry_offset) = (b.tiles.len() as u32, b.entries.len() as u32);
        let own = &gaussians[r.gauss_offset..r.gauss_offset + r.gauss];
        let mut count = vec![0u32; ntiles + 1];
        for g in own {
            let (tx0, tx1, ty0, ty1) = tile_span(g);
            for ty in ty0 as usize..ty1 as usize {
                for tx in tx0 as usize..tx1 as usize {
                    count[ty * tiles_x + tx + 1] += 1;
                }
            }
        }
        for i in 0..ntiles {
            count[i + 1] += count[i];
        }
        let mut fill: Vec<u32> = count[..ntiles].to_vec();
        let mut entries = vec![GpuEntry::default(); count[ntiles] as usize];
        for (gi, g) in own.iter().enumerate() {
            let (tx0, tx1, ty0, ty1) = tile_span(g);
            for ty in ty0 as usize..ty1 as usize {
                for tx in tx0 as usize..tx1 as usize {
                    let t = ty * tiles_x + tx;
                    let slot = fill[t] as usize;
                    fill[t] += 1;
                    entries[slot] = GpuEntry {
                        gauss: (r.gauss_offset + gi) as u32,
                        tile: tile_offset + t as u32,
                    };
                    b.gauss_entries.push(entry_offset + slot as u32);
                }
            }
            b.gauss_start.push(b.gauss_entries.len() as u32);
        }
        b.entries.extend(entries);
        b.tiles.extend((0..ntiles).map(|t| GpuTile {
            job: job as u32,
            px0: (t % tiles_x) as u32 * TILE,
            py0: (t / tiles_x) as u32 * TILE,
            start: entry_offset + count[t],
            end: entry_offset + count[t + 1],
            ..GpuTile::default()
        }));
    }
    b.gaussians = gaussians.to_vec();
    b
}

/// The samples of a drawing in f32 with their frames, the strokes, and every stroke's
/// texture table (in stroke order; the rows of a texture of several rows read it, and the
/// stroke gradient's texture adjoint). Returns the bound of the tile entries the rows make
/// ([`entry_bound`]), the floats of the drawing's gradient and the Gaussians (`slotted`:
/// each sample with its slots and [`SAMPLE_SLOTTED`], [`JobPack::refill_chain`]; else its
/// rows, [`Splats::gaussian_count`] in all).
fn pack_samples(
    drawing: &Drawing,
    splats: &Splats,
    grid: (u32, u32),
    p: &mut JobPack,
    slotted: bool,
) -> (usize, usize, usize) {
    p.strokes.clear();
    p.strokes.reserve(drawing.strokes.len());
    p.points.clear();
    let mut grad = 0usize;
    for (i, s) in drawing.strokes.iter().enumerate() {
        p.strokes.push(GpuStroke {
            grad: grad as u32,
            points: s.points.len() as u32,
            widths: s.width.len() as u32,
            tex: p.tex.len() as u32,
            first_point: p.points.len() as u32,
            ..GpuStroke::default()
        });
        p.points
            .extend(s.points.iter().map(|q| [q.x as f32, q.y as f32]));
        grad += grad_len(s.points.len(), s.width.len(), s.texture.logits.len());
        // The stroke's table (`GpuStroke::tex`): STROKE_TABLE_HEAD words, the widths, the cells.
        p.tex.extend([
            s.texture.rows as u32,
            s.texture.cols as u32,
            (s.texture.k as f32).to_bits(),
            (s.texture.d as f32).to_bits(),
        ]);
        p.tex.extend(s.width.iter().map(|&c| (c as f32).to_bits()));
        p.tex.extend(
            splats
                .texture_opacity(i)
                .iter()
                .map(|&o| (o as f32).to_bits()),
        );
    }
    let inv_rho = 1.0 / drawing.density;
    // The entry bound of one row of each band kind (the bound depends on nothing else of a
    // sample but its rows): evaluated per sample, it was a tenth of the packing.
    let per_row = |band: Band| entry_bound(1, sigma_bound(band) * inv_rho, grid);
    let per_row = [
        per_row(Band::Full),
        per_row(Band::Edge),
        per_row(Band::Interior),
    ];
    let mut bound = 0usize;
    let mut n_gauss = 0usize;
    let (samples, frames, strokes) = (&mut p.samples, &mut p.frames, &mut p.strokes);
    let max_rows = &mut p.max_rows;
    *max_rows = 0;
    splats.for_each_sample(drawing, |v| {
        let k = samples.len() as u32;
        let st = &mut strokes[v.stroke];
        if st.sample_end == 0 {
            st.sample_start = k;
        }
        st.sample_end = k + 1;
        let along = v.along;
        let (band, per) = match v.band {
            Band::Full => (BAND_FULL, per_row[0]),
            Band::Edge => (BAND_EDGE, per_row[1]),
            Band::Interior => (BAND_INTERIOR, per_row[2]),
        };
        // The sample's Gaussians: its rows, or in a chain the rows it may follow to.
        let n = if slotted { v.slots } else { v.rows };
        debug_assert!(slotted || v.first == n_gauss);
        bound = bound.saturating_add(n.saturating_mul(per));
        *max_rows = (*max_rows).max(n);
        let code = GpuSample::encode(v.rows, band, along);
        samples.push(GpuSample {
            first: n_gauss as u32,
            code: if slotted { code | SAMPLE_SLOTTED } else { code },
            stroke: v.stroke as u32,
            cell: v.cell as f32,
        });
        n_gauss += n;
        frames.push(frame_of(v, drawing.strokes[v.stroke].points.len()));
    });
    (bound, grad, n_gauss)
}

/// A drawing's gradient from the floats the device's stroke kernel wrote for it
/// (`shaders/stroke_grad.wgsl`, the layout of [`GpuStroke`]): control points, widths,
/// texture logits, k and d per stroke, and the density (the strokes' shares summed in f64).
/// Ink and paper are left at zero (they come from the loss sums). A slice shorter than
/// the drawing's layout (a device that returned less) leaves the rest at zero.
pub fn unpack_grad(drawing: &Drawing, g: &[f32]) -> DrawingGrad {
    let mut out = DrawingGrad::zeros(drawing);
    let mut at = 0;
    let mut take = |n: usize| {
        let s = g.get(at..at + n).unwrap_or_default();
        at += n;
        s
    };
    for sg in &mut out.strokes {
        let pts = take(2 * sg.points.len());
        for (p, xy) in sg.points.iter_mut().zip(pts.chunks_exact(2)) {
            *p = kurbo::Vec2::new(xy[0] as f64, xy[1] as f64);
        }
        let n = sg.width.len();
        for (w, &v) in sg.width.iter_mut().zip(take(n)) {
            *w = v as f64;
        }
        let n = sg.logits.len();
        for (l, &v) in sg.logits.iter_mut().zip(take(n)) {
            *l = v as f64;
        }
        if let [k, d, density] = take(3) {
            sg.k = *k as f64;
            sg.d = *d as f64;
            out.density += *density as f64;
        }
    }
    out
}

/// A sample's [`GpuFrame`].
fn frame_of(v: &SampleView, n_points: usize) -> GpuFrame {
    let (seg, t) = match v.shape {
        SampleShape::Body { segment, t } => (segment as u32, t),
        SampleShape::Cap { at_end, u, tangent } => {
            let end = if at_end { FRAME_AT_END } else { 0 };
            // No tangent: the end point's own index (see `GpuFrame::seg`).
            let other = match tangent {
                Some(e) if at_end => e.from,
                Some(e) => e.to,
                None if at_end => n_points.saturating_sub(1),
                None => 0,
            };
            (FRAME_CAP | end | other as u32, u)
        }
    };
    GpuFrame {
        seg,
        t: t as f32,
        t_norm: v.t_norm as f32,
    }
}

/// Where one job's data sits in a [`Batch`].
#[derive(Clone, Copy, Debug, Default)]
pub struct JobRange {
    pub pix_offset: usize,
    pub pixels: usize,
    pub tile_offset: usize,
    pub tiles: usize,
    pub gauss_offset: usize,
    pub gauss: usize,
    pub sample_offset: usize,
    pub samples: usize,
    /// The job's gradient in the batch's stroke gradient array ([`unpack_grad`]).
    pub grad_offset: usize,
    pub grad: usize,
    /// The job's first stroke and first control point in the batch's.
    pub stroke_offset: usize,
    pub point_offset: usize,
}

/// Several jobs as one batch: where each job's data sits ([`Batch::plan`]) and, written
/// straight into the device's staging memory ([`Batch::write`]), each upload buffer with the
/// jobs' indices shifted to the batch's numbering.
#[derive(Debug, Default)]
pub struct Batch {
    pub jobs: Vec<GpuJob>,
    pub ranges: Vec<JobRange>,
    /// Per job, the index of its first texture word.
    tex_offsets: Vec<usize>,
    pub n_gauss: usize,
    pub n_tiles: usize,
    pub n_entries: usize,
    pub n_samples: usize,
    pub n_strokes: usize,
    pub n_points: usize,
    /// Floats of the batch's stroke gradients.
    pub n_grad: usize,
    n_tex: usize,
    pub pixels: usize,
}

/// The upload buffers of a batch (one device buffer each; the Gaussians, tiles and entries
/// are made on the device, `shaders/rows.wgsl` and `bin.wgsl`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    Samples,
    Frames,
    Strokes,
    Points,
    Tex,
}

impl Part {
    pub const ALL: [Part; 5] = [
        Part::Samples,
        Part::Frames,
        Part::Strokes,
        Part::Points,
        Part::Tex,
    ];
}

/// Bytes the device needs for a set of jobs, per buffer: the largest single buffer and the
/// total (checked against the device limits before anything is allocated).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Footprint {
    pub largest: u64,
    pub total: u64,
    /// The most rows of one sample ([`JobPack::max_rows`]): more than
    /// [`SAMPLE_ROWS`](super::layout::SAMPLE_ROWS) do not fit a sample's record.
    pub max_rows: u64,
}

impl Footprint {
    /// Footprint of `packs` together.
    pub fn of<'a>(packs: impl IntoIterator<Item = &'a JobPack>) -> Self {
        let (mut pix, mut tiles, mut entries, mut gauss, mut jobs) = (0u64, 0u64, 0u64, 0u64, 0u64);
        let (mut samples, mut tex, mut strokes, mut grad) = (0u64, 0u64, 0u64, 0u64);
        let (mut points, mut max_rows) = (0u64, 0u64);
        for p in packs {
            points += p.points.len() as u64;
            max_rows = max_rows.max(p.max_rows as u64);
            samples += p.samples.len() as u64;
            strokes += p.strokes.len() as u64;
            grad += p.n_grad as u64;
            tex += p.tex.len() as u64;
            pix += p.pixels();
            tiles += p.tiles() as u64;
            entries += p.n_entries as u64;
            gauss += p.n_gauss as u64;
            jobs += 1;
        }
        let scan_sums = (gauss + 1).div_ceil(super::layout::SCAN_BLOCK as u64) * 4;
        // (Bytes of a sample's record.)
        let sb = size_of::<GpuSample>() as u64;
        let sizes = [
            gauss * 24,      // gaussians
            tiles * 32,      // tiles
            jobs * 48,       // jobs
            entries * 8,     // entries
            pix * 4,         // targets (the batch's, at least)
            pix * 4,         // T
            pix * 4,         // G
            tiles * 16,      // tile sums
            entries * 16,    // partial sums
            (gauss + 1) * 4, // gauss_start
            entries * 4,     // gauss_entries
            (tiles + 1) * 4, // tile counts
            tiles * 4,       // tile fill counters
            scan_sums,       // the prefix sums' block totals
            gauss * 16,      // per-Gaussian gradients
            samples * sb,    // samples
            samples * 16,    // their frames
            strokes * 32,    // strokes
            points * 8,      // control points
            tex * 4,         // texture tables
            samples * 48,    // per-sample gradients
            gauss * 4,       // per-row texture gradients
            grad * 4,        // stroke gradients
            pix * 4,         // read-back of T
            tiles * 16,      // read-back of tile sums
            grad * 4,        // read-back of the stroke gradients
        ];
        Footprint {
            largest: sizes.iter().copied().max().unwrap_or(0),
            total: sizes.iter().sum(),
            max_rows,
        }
    }
}

impl Batch {
    /// Lays out `packs` as one batch (offsets only; the data is copied by [`Self::write`]).
    pub fn plan(&mut self, packs: &[&JobPack]) {
        *self = Batch {
            jobs: std::mem::take(&mut self.jobs),
            ranges: std::mem::take(&mut self.ranges),
            tex_offsets: std::mem::take(&mut self.tex_offsets),
            ..Batch::default()
        };
        self.jobs.clear();
        self.ranges.clear();
        self.tex_offsets.clear();
        for p in packs {
            let r = JobRange {
                pix_offset: self.pixels,
                pixels: p.pixels() as usize,
                tile_offset: self.n_tiles,
                tiles: p.tiles(),
                gauss_offset: self.n_gauss,
                gauss: p.n_gauss,
                sample_offset: self.n_samples,
                samples: p.samples.len(),
                grad_offset: self.n_grad,
                grad: p.n_grad,
                stroke_offset: self.n_strokes,
                point_offset: self.n_points,
            };
            // (Offsets past u32 wrap here; the batch's size check refuses such batches
            // before anything reads them.)
            self.jobs.push(GpuJob {
                width: p.width,
                height: p.height,
                pix_offset: r.pix_offset as u32,
                ink: p.ink,
                span: p.span,
                inv_n: 1.0 / r.pixels.max(1) as f32,
                gauss_offset: r.gauss_offset as u32,
                tile_offset: r.tile_offset as u32,
                tiles_x: p.tile_grid().0,
                rho: p.rho,
                ..GpuJob::default()
            });
            self.tex_offsets.push(self.n_tex);
            self.n_entries += p.n_entries;
            self.n_tex += p.tex.len();
            self.n_gauss += r.gauss;
            self.n_tiles += r.tiles;
            self.n_samples += r.samples;
            self.n_strokes += p.strokes.len();
            self.n_points += p.points.len();
            self.n_grad += r.grad;
            self.pixels += r.pixels;
            self.ranges.push(r);
        }
    }

    /// Size of one upload buffer, bytes.
    pub fn bytes(&self, part: Part) -> u64 {
        let (n, size) = match part {
            Part::Samples => (self.n_samples, size_of::<GpuSample>()),
            Part::Frames => (self.n_samples, size_of::<GpuFrame>()),
            Part::Strokes => (self.n_strokes, size_of::<GpuStroke>()),
            Part::Points => (self.n_points, 8),
            Part::Tex => (self.n_tex, 4),
        };
        (n * size) as u64
    }

    /// Writes one upload buffer of the planned batch into `dst` ([`Self::bytes`] long: the
    /// device's staging memory, or any byte slice), the jobs in parallel. `packs` must be the
    /// ones given to [`Self::plan`]. (The scheduler thread would otherwise copy every job
    /// twice, serially: into one set of vectors, then into staging memory.)
    pub fn write(&self, packs: &[&JobPack], part: Part, dst: WriteOnly<'_, [u8]>) {
        debug_assert_eq!(packs.len(), self.ranges.len());
        let mut dst = dst;
        let mut chunks = Vec::with_capacity(packs.len());
        for (k, p) in packs.iter().enumerate() {
            let len = match part {
                Part::Samples => p.samples.len() * size_of::<GpuSample>(),
                Part::Frames => p.frames.len() * size_of::<GpuFrame>(),
                Part::Strokes => p.strokes.len() * size_of::<GpuStroke>(),
                Part::Points => p.points.len() * 8,
                Part::Tex => p.tex.len() * 4,
            };
            let n = len.min(dst.len());
            let (head, rest) = dst.split_at(n);
            chunks.push((k, SendBytes(head)));
            dst = rest;
        }
        chunks.into_par_iter().for_each(|(k, chunk)| {
            self.write_job(packs[k], k, part, chunk.0);
        });
    }

    /// One job's share of [`Self::write`].
    fn write_job(&self, p: &JobPack, k: usize, part: Part, mut dst: WriteOnly<'_, [u8]>) {
        let r = &self.ranges[k];
        let go = r.gauss_offset as u32;
        let xo = self.tex_offsets[k] as u32;
        let (so, ro) = (r.sample_offset as u32, r.grad_offset as u32);
        let (sto, po) = (r.stroke_offset as u32, r.point_offset as u32);
        let job = k as u32;
        match part {
            Part::Samples => write_mapped(&p.samples, dst, |s| GpuSample {
                first: s.first + go,
                stroke: s.stroke + sto,
                ..*s
            }),
            Part::Frames => dst.copy_from_slice(bytemuck::cast_slice(&p.frames)),
            Part::Strokes => write_mapped(&p.strokes, dst, |s| GpuStroke {
                sample_start: s.sample_start + so,
                sample_end: s.sample_end + so,
                grad: s.grad + ro,
                tex: s.tex + xo,
                first_point: s.first_point + po,
                job,
                ..*s
            }),
            Part::Points => dst.copy_from_slice(bytemuck::cast_slice(&p.points)),
            Part::Tex => dst.copy_from_slice(bytemuck::cast_slice(&p.tex)),
        }
    }
}

/// A write-only view of staging bytes that may go to another thread. wgpu implements `Send`
/// for `WriteOnly<T>` only where `T` is sized (an implicit bound of its impl), so not for
/// `WriteOnly<[u8]>`, although that is an exclusive borrow of bytes like `&mut [u8]`.
struct SendBytes<'a>(WriteOnly<'a, [u8]>);

// SAFETY: `WriteOnly<'a, [u8]>` is a pointer to bytes with the borrow rules of `&'a mut [u8]`
// (exclusive, for 'a), and `&mut [u8]` is `Send`; each `SendBytes` holds a disjoint piece
// (from `split_at`), used by one task of a scoped rayon loop that ends before the view does.
unsafe impl Send for SendBytes<'_> {}

/// Writes `f` of each element of `src` into `dst` (as bytes), through a small buffer on the
/// stack so the staging memory is written in long copies.
fn write_mapped<T: Pod>(src: &[T], mut dst: WriteOnly<'_, [u8]>, f: impl Fn(&T) -> T) {
    const BLOCK: usize = 256;
    let size = size_of::<T>();
    let mut buf = [T::zeroed(); BLOCK];
    for (k, chunk) in src.chunks(BLOCK).enumerate() {
        for (b, s) in buf.iter_mut().zip(chunk) {
            *b = f(s);
        }
        let bytes: &[u8] = bytemuck::cast_slice(&buf[..chunk.len()]);
        let at = k * BLOCK * size;
        dst.slice(at..at + bytes.len()).copy_from_slice(bytes);
    }
}

#[cfg(test)]
mod tests {
    use super::super::layout::FRAME_INDEX;
    use super::*;
    use crate::engine::splat;
    use crate::engine::stroke::{Stroke, Texture};
    use kurbo::Point;

    fn drawing(w: u32, h: u32) -> Drawing {
        let mut d = Drawing::new(w, h);
        d.push(Stroke::new(
            0,
            vec![
                Point::new(-4.0, 5.0),
                Point::new(20.0, 40.0),
                Point::new(40.0, 0.0),
                Point::new(w as f64 + 3.0, h as f64 - 6.0),
            ],
            3.0,
        ));
        d
    }

    /// A planned batch's upload buffers, written by [`Batch::write`] into byte vectors and
    /// read back as the device would see them.
    struct Assembled {
        samples: Vec<GpuSample>,
        frames: Vec<GpuFrame>,
        strokes: Vec<GpuStroke>,
        tex: Vec<u32>,
    }

    fn assemble(b: &Batch, packs: &[&JobPack]) -> Assembled {
        let part = |part: Part| {
            // Not zero: a part left unwritten shows.
            let mut bytes = vec![0xA5u8; b.bytes(part) as usize];
            b.write(packs, part, WriteOnly::from(&mut bytes[..]));
            bytes
        };
        Assembled {
            samples: bytemuck::pod_collect_to_vec(&part(Part::Samples)),
            frames: bytemuck::pod_collect_to_vec(&part(Part::Frames)),
            strokes: bytemuck::pod_collect_to_vec(&part(Part::Strokes)),
            tex: bytemuck::pod_collect_to_vec(&part(Part::Tex)),
        }
    }

    /// The batch's Gaussians as the CPU reference makes them (each drawing's, in order).
    fn batch_gaussians(drawings: &[&Drawing]) -> Vec<GpuGaussian> {
        drawings
            .iter()
            .flat_map(|d| reference_gaussians(d, &splat::expand(d)))
            .collect()
    }

    /// Every entry lies in its tile's range, tiles list their Gaussians in index order, the
    /// per-Gaussian lists name exactly that Gaussian's entries, each once, in tile order, and
    /// the packs' entry bounds hold.
    fn check_consistent(b: &Batch, gaussians: &[GpuGaussian], bins: &Bins) {
        assert_eq!(gaussians.len(), b.n_gauss);
        assert_eq!(bins.tiles.len(), b.n_tiles);
        assert!(bins.entries.len() <= b.n_entries, "entry bound");
        assert_eq!(bins.gauss_start.len(), b.n_gauss + 1);
        assert_eq!(bins.gauss_start[0], 0);
        assert_eq!(bins.gauss_start[b.n_gauss] as usize, bins.entries.len());
        let mut hit = vec![0u32; bins.entries.len()];
        let mut at = 0;
        for (ti, t) in bins.tiles.iter().enumerate() {
            assert_eq!(t.start, at, "tiles are contiguous");
            at = t.end;
            let es = &bins.entries[t.start as usize..t.end as usize];
            assert!(es.iter().all(|e| e.tile as usize == ti));
            assert!(
                es.windows(2).all(|w| w[0].gauss < w[1].gauss),
                "tile {ti} order"
            );
            for e in es {
                let g = &gaussians[e.gauss as usize];
                let j = b.jobs[t.job as usize];
                let r = &b.ranges[t.job as usize];
                assert!((r.gauss_offset..r.gauss_offset + r.gauss).contains(&(e.gauss as usize)));
                // The box meets the tile, inside the job's canvas.
                let ((x0, x1), (y0, y1)) = (g.x_range(), g.y_range());
                assert!(x0 < (t.px0 + TILE).min(j.width) && x1 > t.px0);
                assert!(y0 < (t.py0 + TILE).min(j.height) && y1 > t.py0);
            }
        }
        assert_eq!(at as usize, bins.entries.len());
        for gi in 0..gaussians.len() {
            let (s, e) = (
                bins.gauss_start[gi] as usize,
                bins.gauss_start[gi + 1] as usize,
            );
            let mine = &bins.gauss_entries[s..e];
            for &k in mine {
                assert_eq!(bins.entries[k as usize].gauss as usize, gi);
                hit[k as usize] += 1;
            }
            assert!(mine
                .windows(2)
                .all(|w| bins.entries[w[0] as usize].tile < bins.entries[w[1] as usize].tile));
        }
        assert!(hit.iter().all(|&h| h == 1), "each entry listed once");
    }

    #[test]
    fn binning_is_consistent_and_batches_shift_indices() {
        let (a, c) = (drawing(50, 37), drawing(33, 64));
        let (sa, sc) = (splat::expand(&a), splat::expand(&c));
        let pa = JobPack::new(&a, &sa, None);
        let pc = JobPack::new(&c, &sc, Some(SharedTarget::new(&[0.5; 33 * 64])));
        assert_eq!(
            pa.tiles(),
            (50u32.div_ceil(TILE) * 37u32.div_ceil(TILE)) as usize
        );
        assert_eq!(pa.n_gauss, sa.gaussians.len());
        let mut b = Batch::default();
        b.plan(&[&pa]);
        let ga = batch_gaussians(&[&a]);
        let one = reference_bins(&b, &ga);
        assert!(!one.entries.is_empty());
        check_consistent(&b, &ga, &one);
        b.plan(&[&pa, &pc]);
        let x = assemble(&b, &[&pa, &pc]);
        let gac = batch_gaussians(&[&a, &c]);
        let two = reference_bins(&b, &gac);
        check_consistent(&b, &gac, &two);
        // The first job's bins are the same alone and in the batch.
        assert_eq!(two.tiles[..one.tiles.len()], one.tiles[..]);
        assert_eq!(two.entries[..one.entries.len()], one.entries[..]);
        assert_eq!(b.pixels, 50 * 37 + 33 * 64);
        assert_eq!(
            (
                b.jobs[1].gauss_offset,
                b.jobs[1].tile_offset,
                b.jobs[1].tiles_x
            ),
            (pa.n_gauss as u32, pa.tiles() as u32, 33u32.div_ceil(TILE))
        );
        // Targets are not in the batch (the device keeps them, `targets`); the jobs carry
        // the target with its hash, the same for the same bytes.
        assert!(pa.target_ref().is_none());
        let key = |p: &JobPack| p.target_ref().map(|t| (t.key(), t.data().len()));
        let (k, len) = key(&pc).unwrap_or_default();
        assert_eq!(len, 33 * 64);
        let same = JobPack::new(&c, &sc, Some(SharedTarget::new(&[0.5; 33 * 64])));
        assert_eq!(key(&same), Some((k, len)));
        let other = JobPack::new(&c, &sc, Some(SharedTarget::new(&[0.25; 33 * 64])));
        assert_ne!(key(&other), Some((k, len)));
        assert_eq!(b.ranges[1].pix_offset, 50 * 37);
        assert_eq!(b.n_entries, pa.n_entries + pc.n_entries);
        assert_eq!(b.jobs[1].pix_offset, 50 * 37);
        assert!(two.tiles[pa.tiles()..].iter().all(|t| t.job == 1));
        // Every job packs its samples (the device makes their rows); the second job's are
        // shifted to the batch's Gaussians and strokes, whose records name their job.
        assert_eq!(x.samples.len(), pa.samples.len() + pc.samples.len());
        assert_eq!(b.ranges[1].sample_offset, pa.samples.len());
        let second = &x.samples[pa.samples.len()..];
        assert!(second
            .iter()
            .zip(&pc.samples)
            .all(|(s, t)| s.first == t.first + pa.n_gauss as u32 && s.code == t.code));
        assert_eq!((x.strokes[0].job, x.strokes[1].job), (0, 1));
        let last = x.samples.last().expect("samples");
        assert_eq!((last.first + last.rows()) as usize, b.n_gauss);
        assert_eq!(
            pc.max_rows,
            pc.samples.iter().map(|s| s.rows()).max().unwrap_or(0) as usize
        );
        // One-cell textures and constant widths: a table each (the head, the width, the
        // cell: the kernels read the width and texture from it), no sample's rows read one.
        assert_eq!(x.tex.len(), 2 * (4 + 1 + 1));
        assert!(x.samples.iter().all(|s| !s.along()));
        // Strokes name their samples, tables and gradients in the batch's numbering.
        assert_eq!(x.strokes.len(), 2);
        assert_eq!(x.frames.len(), x.samples.len());
        assert_eq!(x.strokes[1].sample_start as usize, pa.samples.len());
        assert_eq!(x.strokes[1].sample_end as usize, x.samples.len());
        assert_eq!(
            (x.strokes[1].grad, x.strokes[1].tex),
            (pa.n_grad as u32, 4 + 1 + 1)
        );
        assert_eq!(x.strokes[1].first_point as usize, pa.points.len());
        assert_eq!(b.jobs[1].rho, c.density as f32);
        assert!(second.iter().all(|s| s.stroke == 1));
        assert!(x.samples[..pa.samples.len()].iter().all(|s| s.stroke == 0));
        // Caps name their end tangent's other point (this stroke's are distinct).
        let caps: Vec<&GpuFrame> = x.frames.iter().filter(|f| f.seg & FRAME_CAP != 0).collect();
        assert!(!caps.is_empty());
        assert!(caps
            .iter()
            .all(|f| f.seg & FRAME_INDEX == if f.seg & FRAME_AT_END != 0 { 2 } else { 1 }));
        assert_eq!(b.n_grad, pa.n_grad + pc.n_grad);
        assert_eq!(pa.n_grad, grad_len(4, 1, 1));
        // Footprint grows with the batch and names the largest buffer.
        let (f1, f2) = (Footprint::of([&pa]), Footprint::of([&pa, &pc]));
        assert!(f2.total > f1.total && f2.largest >= f1.largest);
    }

    /// Enough samples that the staging copies run in several blocks, and several jobs
    /// written in parallel: the batch equals the jobs' own arrays, shifted; the entry bounds
    /// hold for strokes of several widths.
    #[test]
    fn large_batches_are_written_whole() {
        let mut packs = Vec::new();
        let mut drawings = Vec::new();
        for k in 0..5u32 {
            let mut d = Drawing::new(200, 150);
            for i in 0..6 {
                let y = 10.0 + 22.0 * i as f64 + k as f64;
                d.push(Stroke::new(
                    0,
                    vec![
                        Point::new(5.0, y),
                        Point::new(70.0, y + 9.0),
                        Point::new(130.0, y - 9.0),
                        Point::new(195.0, y),
                    ],
                    2.0 + i as f64,
                ));
            }
            let sp = splat::expand(&d);
            packs.push(JobPack::new(
                &d,
                &sp,
                Some(SharedTarget::new(&vec![0.25; 200 * 150])),
            ));
            drawings.push(d);
        }
        let refs: Vec<&JobPack> = packs.iter().collect();
        let mut b = Batch::default();
        b.plan(&refs);
        let x = assemble(&b, &refs);
        let dr: Vec<&Drawing> = drawings.iter().collect();
        check_consistent(
            &b,
            &batch_gaussians(&dr),
            &reference_bins(&b, &batch_gaussians(&dr)),
        );
        assert!(packs[0].samples.len() > 256);
        let mut at = 0;
        for (p, r) in packs.iter().zip(&b.ranges) {
            assert_eq!(r.sample_offset, at);
            let mine = &x.samples[at..at + p.samples.len()];
            assert!(mine
                .iter()
                .zip(&p.samples)
                .all(|(s, t)| s.first == t.first + r.gauss_offset as u32 && s.cell == t.cell));
            at += p.samples.len();
        }
        assert_eq!(at, x.samples.len());
    }

    /// The entry bound against the real count, per job: never below it, and not far above
    /// (the device's entry buffers are sized by it).
    #[test]
    fn entry_bounds_hold_and_stay_close() {
        let mut d = drawing(120, 90);
        let mut wide = Stroke::new(
            0,
            vec![
                Point::new(10.0, 80.0),
                Point::new(40.0, 10.0),
                Point::new(80.0, 85.0),
                Point::new(115.0, 20.0),
            ],
            14.0,
        );
        wide.width = vec![7.0, 3.0, -2.0];
        d.push(wide);
        d.density = 0.3;
        for density in [0.3, 1.0, 3.5] {
            d.density = density;
            let sp = splat::expand(&d);
            let p = JobPack::new(&d, &sp, None);
            let real: usize = reference_gaussians(&d, &sp)
                .iter()
                .map(|g| {
                    let (a, b, c, e) = tile_span(g);
                    ((b - a) * (e - c)) as usize
                })
                .sum();
            assert!(real > 0 && real <= p.n_entries, "{real} > {}", p.n_entries);
            assert!(p.n_entries <= 8 * real, "bound {} for {real}", p.n_entries);
        }
        // Per axis: a point box meets one or two tiles, a 3σ = 8 px box up to four, and never
        // more than the grid has.
        assert_eq!(tiles_per_axis(0.0, 10), 2);
        assert_eq!(tiles_per_axis(8.0 / 3.0, 10), 4);
        assert_eq!(tiles_per_axis(100.0, 3), 3);
        assert_eq!(tiles_per_axis(f64::INFINITY, 7), 7);
    }

    /// Every stroke's texture is packed; each sample of a stroke with a texture of several
    /// rows points at its stroke's table, shifted by the tables of the jobs before it.
    #[test]
    fn texture_tables_are_packed_and_shifted() {
        let mut d = Drawing::new(40, 30);
        let mut s = Stroke::new(
            0,
            vec![
                Point::new(5.0, 5.0),
                Point::new(15.0, 25.0),
                Point::new(25.0, 5.0),
                Point::new(35.0, 25.0),
            ],
            5.0,
        );
        s.texture = Texture {
            rows: 2,
            cols: 3,
            logits: vec![0.0, 1.0, 2.0, -1.0, -2.0, 0.5],
            k: 1.0,
            d: 0.0,
        };
        d.push(s);
        d.push(Stroke::new(
            0,
            vec![
                Point::new(2.0, 28.0),
                Point::new(14.0, 20.0),
                Point::new(26.0, 10.0),
                Point::new(38.0, 2.0),
            ],
            2.0,
        ));
        let mut sp = splat::Splats::default();
        splat::expand_samples_into(&d, &mut sp);
        assert!(sp.gaussians.is_empty() && sp.gaussian_count() > 0);
        let target = vec![0.5; 40 * 30];
        let p = JobPack::new(&d, &sp, Some(SharedTarget::new(&target)));
        assert_eq!(
            p,
            JobPack::new(&d, &splat::expand(&d), Some(SharedTarget::new(&target)))
        );
        // Per stroke: rows, cols, k, d, the one width coefficient, the cells.
        assert_eq!(p.tex.len(), (4 + 1 + 6) + (4 + 1 + 1));
        assert_eq!(&p.tex[..2], &[2, 3]);
        assert_eq!(&p.tex[2..4], &[1.0f32.to_bits(), 0.0f32.to_bits()]);
        assert_eq!(p.tex[4], (d.strokes[0].width[0] as f32).to_bits());
        assert_eq!(&p.tex[11..13], &[1, 1]);
        assert_eq!((p.strokes[0].tex, p.strokes[1].tex), (0, 11));
        let o1 = f32::from_bits(p.tex[6]);
        assert!((o1 - 1.0 / (1.0 + (-1.0f32).exp())).abs() < 1e-6);
        let textured: Vec<&GpuSample> = p.samples.iter().filter(|s| s.along()).collect();
        assert!(!textured.is_empty() && textured.len() < p.samples.len());
        assert!(textured.iter().all(|s| s.stroke == 0 && s.cell > 0.0));
        let mut b = Batch::default();
        b.plan(&[&p, &p]);
        let x = assemble(&b, &[&p, &p]);
        assert_eq!(x.tex.len(), 34);
        assert_eq!(&x.tex[17..], &p.tex[..]);
        let second = &x.samples[p.samples.len()..];
        assert!(second.iter().all(|s| !s.along() || s.stroke == 2));
        assert_eq!((x.strokes[2].tex, x.strokes[3].tex), (17, 28));
    }

    /// The strokes' gradient ranges tile the job's gradient, and [`unpack_grad`] reads each
    /// stroke's points, widths, cells, k, d from its own range; the density is the sum of
    /// the strokes' shares.
    #[test]
    fn stroke_gradients_unpack_from_their_ranges() {
        let mut d = drawing(60, 40);
        let mut s = d.strokes[0].clone();
        s.points.extend([
            Point::new(50.0, 30.0),
            Point::new(55.0, 5.0),
            Point::new(20.0, 20.0),
        ]);
        s.width = vec![2.0, 0.5];
        s.texture = Texture {
            rows: 2,
            cols: 2,
            logits: vec![0.0; 4],
            k: 1.0,
            d: 0.0,
        };
        d.push(s);
        let p = JobPack::new(&d, &splat::expand(&d), None);
        assert_eq!(p.strokes.len(), 2);
        let len1 = grad_len(4, 1, 1);
        assert_eq!((p.strokes[0].grad, p.strokes[1].grad), (0, len1 as u32));
        assert_eq!(p.n_grad, len1 + grad_len(7, 2, 4));
        // Each stroke's samples are its own, in order, and cover the job's.
        assert_eq!(p.strokes[0].sample_start, 0);
        assert_eq!(p.strokes[0].sample_end, p.strokes[1].sample_start);
        assert_eq!(p.strokes[1].sample_end as usize, p.samples.len());
        let floats: Vec<f32> = (0..p.n_grad).map(|i| i as f32).collect();
        let g = unpack_grad(&d, &floats);
        let o = len1 as f64;
        assert_eq!(g.strokes[0].points[3], kurbo::Vec2::new(6.0, 7.0));
        assert_eq!(g.strokes[1].points[0], kurbo::Vec2::new(o, o + 1.0));
        assert_eq!(g.strokes[1].width, vec![o + 14.0, o + 15.0]);
        assert_eq!(
            g.strokes[1].logits,
            vec![o + 16.0, o + 17.0, o + 18.0, o + 19.0]
        );
        assert_eq!((g.strokes[1].k, g.strokes[1].d), (o + 20.0, o + 21.0));
        assert_eq!(g.density, (len1 - 1) as f64 + o + 22.0);
        assert_eq!((g.ink, g.paper), (0.0, 0.0));
        // Short read-backs leave zeros, never panic.
        let short = unpack_grad(&d, &floats[..5]);
        assert_eq!(short.strokes[1], DrawingGrad::zeros(&d).strokes[1]);
    }

    /// A pack refilled with another drawing equals a new pack of it: nothing of the last
    /// drawing (its target, samples, textures, entries) is left over.
    #[test]
    fn a_refilled_pack_equals_a_new_one() {
        let (big, small) = (drawing(90, 70), drawing(33, 20));
        let (sb, ss) = (splat::expand(&big), splat::expand(&small));
        let target = SharedTarget::new(&[0.25; 90 * 70]);
        let mut p = JobPack::new(&big, &sb, Some(target.clone()));
        assert!(!p.samples.is_empty() && p.target_ref().is_some());
        p.refill(&small, &ss, None);
        assert_eq!(p, JobPack::new(&small, &ss, None));
        let small_target = SharedTarget::new(&[0.75; 33 * 20]);
        p.refill(&small, &ss, Some(small_target.clone()));
        assert_eq!(p, JobPack::new(&small, &ss, Some(small_target)));
        p.refill(&big, &sb, Some(target.clone()));
        assert_eq!(p, JobPack::new(&big, &sb, Some(target)));
    }
}
