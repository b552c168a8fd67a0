//! Packing drawings for the device: each caller expands its drawing on its own thread
//! ([`JobPack::new`]: Gaussians to f32 with their pixel boxes, binned into tiles), and the
//! scheduler lays the packs of a batch out as one set of arrays ([`Batch::plan`]) and writes
//! each array straight into the device's staging memory, the jobs in parallel, with the
//! indices shifted to the batch's numbering ([`Batch::write`]): one copy per byte, not two,
//! and not on the scheduler thread alone (at 512 px / 100 strokes a job uploads about 4.1 MB
//! per iteration; its target only at its first iteration, `targets`).
//!
//! A job with a target (a gradient) also packs its centerline samples ([`GpuSample`], from
//! [`Splats::samples`]) and the opacity tables of its textures of several rows, which the
//! row adjoint (`shaders/adjoint.wgsl`) reads.
//!
//! Binning is a counting sort on the CPU: entries are ordered by tile, then by Gaussian index,
//! which is the reference's compositing order; each Gaussian's entries are listed in tile order
//! for the reduction. Limits: indices are u32 (a batch over 2³² entries or pixels is refused by
//! the size check before any allocation). The one `unsafe` of the crate is here: a `Send`
//! wrapper for wgpu's write-only view of bytes (`SendBytes`).

use super::layout::{
    GpuEntry, GpuGaussian, GpuJob, GpuSample, GpuTile, BAND_EDGE, BAND_FULL, BAND_INTERIOR, NO_TEX,
    TILE,
};
use crate::core::render::cpu::pixel_range;
use crate::core::splat::device::RowTexture;
use crate::core::splat::profile::Band;
use crate::core::splat::Splats;
use crate::core::stroke::Drawing;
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
    pub gaussians: Vec<GpuGaussian>,
    /// Tiles, row-major, entry ranges relative to this job.
    pub tiles: Vec<GpuTile>,
    pub entries: Vec<GpuEntry>,
    /// CSR of each Gaussian's entries: `gauss_entries[gauss_start[i]..gauss_start[i + 1]]`.
    pub gauss_start: Vec<u32>,
    pub gauss_entries: Vec<u32>,
    /// The target (empty for a forward-only render); the scheduler uploads it only where the
    /// device does not hold it already ([`super::targets`]).
    pub target: Vec<f32>,
    /// Hash of the target's bytes (0 without one): how the scheduler finds it on the device.
    pub target_key: u64,
    /// Centerline samples for the row adjoint (empty for a forward-only render), Gaussian
    /// and texture indices relative to this job.
    pub samples: Vec<GpuSample>,
    /// Tables of the textures of several rows, concatenated: rows, cols, then each cell's
    /// opacity as f32 bits.
    pub tex: Vec<u32>,
    /// Whether some sample reads a texture of several rows.
    pub row_textures: bool,
}

impl JobPack {
    /// Packs the drawing's Gaussians (`splats`, from [`crate::core::splat::expand`]).
    pub fn new(drawing: &Drawing, splats: &Splats, target: Option<&[f32]>) -> Self {
        let mut p = JobPack::default();
        p.refill(drawing, splats, target);
        p
    }

    /// [`Self::new`] into this pack's vectors, reusing their memory: fresh vectors of this
    /// size (7 MB at 512 px / 100 strokes) come from the kernel page by page, and those page
    /// faults cost more than the packing itself (`perf stat -e page-faults`: about 1500 per
    /// fresh pack).
    pub fn refill(&mut self, drawing: &Drawing, splats: &Splats, target: Option<&[f32]>) {
        let (width, height) = (drawing.width, drawing.height);
        let tiles_x = width.div_ceil(TILE) as usize;
        let tiles_y = height.div_ceil(TILE) as usize;
        self.gaussians.clear();
        self.gaussians.extend(splats.gaussians.iter().map(|g| {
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
        }));
        // Tile range [tx0, tx1) x [ty0, ty1) of each Gaussian's box (empty box: no tiles).
        let span_of = |g: &GpuGaussian| {
            let ((x0, x1), (y0, y1)) = (g.x_range(), g.y_range());
            if x0 >= x1 || y0 >= y1 {
                return (0, 0, 0, 0);
            }
            (
                (x0 / TILE) as usize,
                ((x1 - 1) / TILE) as usize + 1,
                (y0 / TILE) as usize,
                ((y1 - 1) / TILE) as usize + 1,
            )
        };
        let ntiles = tiles_x * tiles_y;
        let mut count = vec![0u32; ntiles + 1];
        for g in &self.gaussians {
            let (tx0, tx1, ty0, ty1) = span_of(g);
            for ty in ty0..ty1 {
                for tx in tx0..tx1 {
                    count[ty * tiles_x + tx + 1] += 1;
                }
            }
        }
        for i in 0..ntiles {
            count[i + 1] += count[i];
        }
        let total = count[ntiles] as usize;
        let mut fill: Vec<u32> = count[..ntiles].to_vec();
        self.entries.clear();
        self.entries.resize(total, GpuEntry::default());
        self.gauss_start.clear();
        self.gauss_entries.clear();
        self.gauss_start.reserve(self.gaussians.len() + 1);
        self.gauss_entries.reserve(total);
        self.gauss_start.push(0);
        for (gi, g) in self.gaussians.iter().enumerate() {
            let (tx0, tx1, ty0, ty1) = span_of(g);
            for ty in ty0..ty1 {
                for tx in tx0..tx1 {
                    let t = ty * tiles_x + tx;
                    let slot = fill[t] as usize;
                    fill[t] += 1;
                    self.entries[slot] = GpuEntry {
                        gauss: gi as u32,
                        tile: t as u32,
                    };
                    self.gauss_entries.push(slot as u32);
                }
            }
            self.gauss_start.push(self.gauss_entries.len() as u32);
        }
        self.tiles.clear();
        self.tiles.extend((0..ntiles).map(|t| GpuTile {
            job: 0,
            px0: (t % tiles_x) as u32 * TILE,
            py0: (t / tiles_x) as u32 * TILE,
            start: count[t],
            end: count[t + 1],
            ..GpuTile::default()
        }));
        self.samples.clear();
        self.tex.clear();
        if target.is_some() {
            pack_samples(drawing, splats, &mut self.samples, &mut self.tex);
        }
        self.width = width;
        self.height = height;
        self.ink = drawing.ink as f32;
        self.span = (drawing.paper - drawing.ink) as f32;
        self.target.clear();
        self.target.extend_from_slice(target.unwrap_or_default());
        self.target_key = target.map(target_key).unwrap_or(0);
        self.row_textures = self.samples.iter().any(|s| s.tex != NO_TEX);
    }

    /// Bytes of memory the pack's vectors hold (their capacity).
    pub fn heap_bytes(&self) -> usize {
        self.gaussians.capacity() * size_of::<GpuGaussian>()
            + self.tiles.capacity() * size_of::<GpuTile>()
            + self.entries.capacity() * size_of::<GpuEntry>()
            + (self.gauss_start.capacity() + self.gauss_entries.capacity()) * 4
            + self.target.capacity() * 4
            + self.samples.capacity() * size_of::<GpuSample>()
            + self.tex.capacity() * 4
    }

    pub fn pixels(&self) -> u64 {
        self.width as u64 * self.height as u64
    }

    /// The target's hash and bytes, for [`super::targets::TargetCache::place`] (`None`
    /// for a forward-only render).
    pub fn target_ref(&self) -> Option<(u64, &[f32])> {
        (self.target_key != 0).then_some((self.target_key, &self.target[..]))
    }
}

/// Hash of a target's bytes (rustc-hash's FxHasher: fast, not collision-proof; a hit is
/// confirmed by comparing the bytes).
fn target_key(target: &[f32]) -> u64 {
    use std::hash::Hasher;
    let mut h = rustc_hash::FxHasher::default();
    h.write_usize(target.len());
    h.write(bytemuck::cast_slice(target));
    // Never 0, which marks "no target".
    h.finish().max(1)
}

/// The samples of a drawing in f32, and the opacity tables their rows read (one per stroke
/// with a texture of several rows, in stroke order).
fn pack_samples(
    drawing: &Drawing,
    splats: &Splats,
    samples: &mut Vec<GpuSample>,
    tex: &mut Vec<u32>,
) {
    let mut tex_at: Vec<u32> = Vec::with_capacity(drawing.strokes.len());
    for (i, s) in drawing.strokes.iter().enumerate() {
        if s.texture.rows > 1 {
            tex_at.push(tex.len() as u32);
            tex.extend([s.texture.rows as u32, s.texture.cols as u32]);
            tex.extend(
                splats
                    .texture_opacity(i)
                    .iter()
                    .map(|&o| (o as f32).to_bits()),
            );
        } else {
            tex_at.push(NO_TEX);
        }
    }
    let rho = drawing.density as f32;
    samples.extend(splats.samples(drawing).map(|v| {
        // (j1 = j0 + 1 modulo the columns: the device works it out.)
        let (tex, tex_value, j0) = match v.texture {
            RowTexture::Shared(value) => (NO_TEX, value as f32, 0),
            RowTexture::Along { j0, wu, .. } => (tex_at[v.stroke], wu as f32, j0),
        };
        GpuSample {
            first: v.first as u32,
            rows: v.rows as u32,
            band: match v.band {
                Band::Full => BAND_FULL,
                Band::Edge => BAND_EDGE,
                Band::Interior => BAND_INTERIOR,
            },
            tex,
            nx: v.normal.x as f32,
            ny: v.normal.y as f32,
            curvature: v.curvature as f32,
            extent: v.extent as f32,
            mass: v.mass as f32,
            rho,
            tex_value,
            j0: j0 as u32,
        }
    }));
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
}

/// Several jobs as one batch: where each job's data sits ([`Batch::plan`]) and, written
/// straight into the device's staging memory ([`Batch::write`]), each upload buffer with the
/// jobs' indices shifted to the batch's numbering.
#[derive(Debug, Default)]
pub struct Batch {
    pub jobs: Vec<GpuJob>,
    pub ranges: Vec<JobRange>,
    /// Per job, the index of its first entry and of its first texture word.
    entry_offsets: Vec<usize>,
    tex_offsets: Vec<usize>,
    pub n_gauss: usize,
    pub n_tiles: usize,
    pub n_entries: usize,
    pub n_samples: usize,
    n_tex: usize,
    pub pixels: usize,
    /// Whether some sample's rows read a texture of several rows.
    row_textures: bool,
}

/// The upload buffers of a batch (one device buffer each).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    Gaussians,
    Tiles,
    Entries,
    GaussStart,
    GaussEntries,
    Samples,
    Tex,
}

impl Part {
    pub const ALL: [Part; 7] = [
        Part::Gaussians,
        Part::Tiles,
        Part::Entries,
        Part::GaussStart,
        Part::GaussEntries,
        Part::Samples,
        Part::Tex,
    ];
}

/// Bytes the device needs for a set of jobs, per buffer: the largest single buffer and the
/// total (checked against the device limits before anything is allocated).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Footprint {
    pub largest: u64,
    pub total: u64,
}

impl Footprint {
    /// Footprint of `packs` together.
    pub fn of<'a>(packs: impl IntoIterator<Item = &'a JobPack>) -> Self {
        let (mut pix, mut tiles, mut entries, mut gauss, mut jobs) = (0u64, 0u64, 0u64, 0u64, 0u64);
        let (mut samples, mut tex) = (0u64, 0u64);
        for p in packs {
            samples += p.samples.len() as u64;
            tex += p.tex.len() as u64;
            pix += p.pixels();
            tiles += p.tiles.len() as u64;
            entries += p.entries.len() as u64;
            gauss += p.gaussians.len() as u64;
            jobs += 1;
        }
        let sizes = [
            gauss * 24,      // gaussians
            tiles * 32,      // tiles
            jobs * 32,       // jobs
            entries * 8,     // entries
            pix * 4,         // targets (the batch's, at least)
            pix * 4,         // T
            pix * 4,         // G
            tiles * 16,      // tile sums
            entries * 16,    // partial sums
            (gauss + 1) * 4, // gauss_start
            entries * 4,     // gauss_entries
            gauss * 16,      // per-Gaussian gradients
            samples * 48,    // samples
            tex * 4,         // texture tables
            samples * 32,    // per-sample gradients
            gauss * 4,       // per-row texture gradients
            pix * 4,         // read-back of T
            tiles * 16,      // read-back of tile sums
            samples * 32,    // read-back of per-sample gradients
            gauss * 4,       // read-back of per-row texture gradients
        ];
        Footprint {
            largest: sizes.iter().copied().max().unwrap_or(0),
            total: sizes.iter().sum(),
        }
    }
}

impl Batch {
    /// Lays out `packs` as one batch (offsets only; the data is copied by [`Self::write`]).
    pub fn plan(&mut self, packs: &[&JobPack]) {
        *self = Batch {
            jobs: std::mem::take(&mut self.jobs),
            ranges: std::mem::take(&mut self.ranges),
            entry_offsets: std::mem::take(&mut self.entry_offsets),
            tex_offsets: std::mem::take(&mut self.tex_offsets),
            ..Batch::default()
        };
        self.jobs.clear();
        self.ranges.clear();
        self.entry_offsets.clear();
        self.tex_offsets.clear();
        for p in packs {
            let r = JobRange {
                pix_offset: self.pixels,
                pixels: p.pixels() as usize,
                tile_offset: self.n_tiles,
                tiles: p.tiles.len(),
                gauss_offset: self.n_gauss,
                gauss: p.gaussians.len(),
                sample_offset: self.n_samples,
                samples: p.samples.len(),
            };
            self.jobs.push(GpuJob {
                width: p.width,
                height: p.height,
                pix_offset: r.pix_offset as u32,
                ink: p.ink,
                span: p.span,
                inv_n: 1.0 / r.pixels.max(1) as f32,
                ..GpuJob::default()
            });
            self.entry_offsets.push(self.n_entries);
            self.tex_offsets.push(self.n_tex);
            self.n_entries += p.entries.len();
            self.n_tex += p.tex.len();
            self.n_gauss += r.gauss;
            self.n_tiles += r.tiles;
            self.n_samples += r.samples;
            self.pixels += r.pixels;
            self.row_textures |= p.row_textures;
            self.ranges.push(r);
        }
    }

    /// Whether some sample's rows read a texture of several rows (the row adjoint then
    /// writes per-Gaussian texture gradients, which are read back).
    pub fn has_row_textures(&self) -> bool {
        self.row_textures
    }

    /// Size of one upload buffer, bytes.
    pub fn bytes(&self, part: Part) -> u64 {
        let (n, size) = match part {
            Part::Gaussians => (self.n_gauss, size_of::<GpuGaussian>()),
            Part::Tiles => (self.n_tiles, size_of::<GpuTile>()),
            Part::Entries => (self.n_entries, size_of::<GpuEntry>()),
            Part::GaussStart => (self.n_gauss + 1, 4),
            Part::GaussEntries => (self.n_entries, 4),
            Part::Samples => (self.n_samples, size_of::<GpuSample>()),
            Part::Tex => (self.n_tex, 4),
        };
        (n * size) as u64
    }

    /// Writes one upload buffer of the planned batch into `dst` ([`Self::bytes`] long: the
    /// device's staging memory, or any byte slice), the jobs in parallel. `packs` must be the
    /// ones given to [`Self::plan`]. (The scheduler thread would otherwise copy every job
    /// twice, serially: into one set of vectors, then into staging memory; about 2 ms per
    /// job at 512 px / 100 strokes.)
    pub fn write(&self, packs: &[&JobPack], part: Part, dst: WriteOnly<'_, [u8]>) {
        debug_assert_eq!(packs.len(), self.ranges.len());
        let mut dst = dst;
        if part == Part::GaussStart {
            // The CSR's leading zero; each job then adds its own ends.
            let n = 4.min(dst.len());
            let (head, rest) = dst.split_at(n);
            let mut head = head;
            head.copy_from_slice(&0u32.to_ne_bytes()[..head.len()]);
            dst = rest;
        }
        let mut chunks = Vec::with_capacity(packs.len());
        for (k, p) in packs.iter().enumerate() {
            let len = match part {
                Part::Gaussians => p.gaussians.len() * size_of::<GpuGaussian>(),
                Part::Tiles => p.tiles.len() * size_of::<GpuTile>(),
                Part::Entries => p.entries.len() * size_of::<GpuEntry>(),
                Part::GaussStart => p.gaussians.len() * 4,
                Part::GaussEntries => p.gauss_entries.len() * 4,
                Part::Samples => p.samples.len() * size_of::<GpuSample>(),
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
        let (go, to) = (r.gauss_offset as u32, r.tile_offset as u32);
        let eo = self.entry_offsets[k] as u32;
        let xo = self.tex_offsets[k] as u32;
        let job = k as u32;
        match part {
            Part::Gaussians => dst.copy_from_slice(bytemuck::cast_slice(&p.gaussians)),
            Part::Tiles => write_mapped(&p.tiles, dst, |t| GpuTile {
                job,
                start: t.start + eo,
                end: t.end + eo,
                ..*t
            }),
            Part::Entries => write_mapped(&p.entries, dst, |e| GpuEntry {
                gauss: e.gauss + go,
                tile: e.tile + to,
            }),
            Part::GaussStart => write_mapped(&p.gauss_start[1..], dst, |&s| s + eo),
            Part::GaussEntries => write_mapped(&p.gauss_entries, dst, |&e| e + eo),
            Part::Samples => write_mapped(&p.samples, dst, |s| GpuSample {
                first: s.first + go,
                tex: if s.tex == NO_TEX { NO_TEX } else { s.tex + xo },
                ..*s
            }),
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
    use super::*;
    use crate::core::splat;
    use crate::core::stroke::{Stroke, Texture};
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
        gaussians: Vec<GpuGaussian>,
        tiles: Vec<GpuTile>,
        entries: Vec<GpuEntry>,
        gauss_start: Vec<u32>,
        gauss_entries: Vec<u32>,
        samples: Vec<GpuSample>,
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
            gaussians: bytemuck::pod_collect_to_vec(&part(Part::Gaussians)),
            tiles: bytemuck::pod_collect_to_vec(&part(Part::Tiles)),
            entries: bytemuck::pod_collect_to_vec(&part(Part::Entries)),
            gauss_start: bytemuck::pod_collect_to_vec(&part(Part::GaussStart)),
            gauss_entries: bytemuck::pod_collect_to_vec(&part(Part::GaussEntries)),
            samples: bytemuck::pod_collect_to_vec(&part(Part::Samples)),
            tex: bytemuck::pod_collect_to_vec(&part(Part::Tex)),
        }
    }

    /// Every entry lies in its tile's range, tiles list their Gaussians in index order, and
    /// the per-Gaussian lists name exactly that Gaussian's entries, each once.
    fn check_consistent(b: &Batch, a: &Assembled) {
        assert_eq!(a.gaussians.len(), b.n_gauss);
        assert_eq!(a.gauss_start.len(), b.n_gauss + 1);
        assert_eq!(a.gauss_start[0], 0);
        assert_eq!(a.gauss_start[b.n_gauss] as usize, a.entries.len());
        let mut hit = vec![0u32; a.entries.len()];
        for (ti, t) in a.tiles.iter().enumerate() {
            let es = &a.entries[t.start as usize..t.end as usize];
            assert!(es.iter().all(|e| e.tile as usize == ti));
            assert!(
                es.windows(2).all(|w| w[0].gauss < w[1].gauss),
                "tile {ti} order"
            );
            for e in es {
                let g = &a.gaussians[e.gauss as usize];
                let j = b.jobs[t.job as usize];
                // The box meets the tile, inside the job's canvas.
                let ((x0, x1), (y0, y1)) = (g.x_range(), g.y_range());
                assert!(x0 < (t.px0 + TILE).min(j.width) && x1 > t.px0);
                assert!(y0 < (t.py0 + TILE).min(j.height) && y1 > t.py0);
            }
        }
        for gi in 0..a.gaussians.len() {
            let (s, e) = (a.gauss_start[gi] as usize, a.gauss_start[gi + 1] as usize);
            for &k in &a.gauss_entries[s..e] {
                assert_eq!(a.entries[k as usize].gauss as usize, gi);
                hit[k as usize] += 1;
            }
        }
        assert!(hit.iter().all(|&h| h == 1), "each entry listed once");
    }

    #[test]
    fn binning_is_consistent_and_batches_shift_indices() {
        let (a, c) = (drawing(50, 37), drawing(33, 64));
        let (sa, sc) = (splat::expand(&a), splat::expand(&c));
        let pa = JobPack::new(&a, &sa, None);
        let pc = JobPack::new(&c, &sc, Some(&vec![0.5; 33 * 64]));
        assert_eq!(
            pa.tiles.len(),
            (50u32.div_ceil(TILE) * 37u32.div_ceil(TILE)) as usize
        );
        assert!(!pa.entries.is_empty() && !pc.entries.is_empty());
        let mut b = Batch::default();
        b.plan(&[&pa]);
        check_consistent(&b, &assemble(&b, &[&pa]));
        b.plan(&[&pa, &pc]);
        let x = assemble(&b, &[&pa, &pc]);
        check_consistent(&b, &x);
        assert_eq!(b.pixels, 50 * 37 + 33 * 64);
        // Targets are not in the batch (the device keeps them, `targets`); the jobs carry
        // the target's hash, the same for the same bytes.
        assert!(pa.target.is_empty() && pa.target_key == 0);
        assert_eq!(pc.target.len(), 33 * 64);
        assert_eq!(
            pc.target_key,
            JobPack::new(&c, &sc, Some(&vec![0.5; 33 * 64])).target_key
        );
        assert_ne!(
            pc.target_key,
            JobPack::new(&c, &sc, Some(&vec![0.25; 33 * 64])).target_key
        );
        assert_eq!(b.ranges[1].pix_offset, 50 * 37);
        assert_eq!(x.entries.len(), pa.entries.len() + pc.entries.len());
        assert_eq!(b.jobs[1].pix_offset, 50 * 37);
        assert!(x.tiles[pa.tiles.len()..].iter().all(|t| t.job == 1));
        // Samples only for gradient jobs; their rows are shifted to the batch's Gaussians.
        assert!(pa.samples.is_empty() && !pc.samples.is_empty());
        assert_eq!(x.samples.len(), pc.samples.len());
        assert_eq!(b.ranges[1].sample_offset, 0);
        assert!(x
            .samples
            .iter()
            .zip(&pc.samples)
            .all(|(s, t)| s.first == t.first + pa.gaussians.len() as u32));
        let last = x.samples.last().expect("samples");
        assert_eq!((last.first + last.rows) as usize, x.gaussians.len());
        assert!(x.tex.is_empty() && !b.has_row_textures());
        // Footprint grows with the batch and names the largest buffer.
        let (f1, f2) = (Footprint::of([&pa]), Footprint::of([&pa, &pc]));
        assert!(f2.total > f1.total && f2.largest >= f1.largest);
    }

    /// Enough Gaussians that the staging copies run in several blocks, and several jobs
    /// written in parallel: the batch equals the jobs' own arrays, shifted.
    #[test]
    fn large_batches_are_written_whole() {
        let mut packs = Vec::new();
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
            packs.push(JobPack::new(&d, &sp, Some(&vec![0.25; 200 * 150])));
        }
        let refs: Vec<&JobPack> = packs.iter().collect();
        let mut b = Batch::default();
        b.plan(&refs);
        let x = assemble(&b, &refs);
        check_consistent(&b, &x);
        assert!(packs[0].gaussians.len() > 1000);
        let mut at = 0;
        for (p, r) in packs.iter().zip(&b.ranges) {
            assert_eq!(r.gauss_offset, at);
            assert_eq!(&x.gaussians[at..at + p.gaussians.len()], &p.gaussians[..]);
            at += p.gaussians.len();
        }
        assert_eq!(at, x.gaussians.len());
    }

    /// Only textures of several rows are packed; each sample of a textured stroke points at
    /// its stroke's table, shifted by the tables of the jobs before it.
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
        let sp = splat::expand(&d);
        let target = vec![0.5; 40 * 30];
        let p = JobPack::new(&d, &sp, Some(&target));
        assert_eq!(p.tex.len(), 2 + 6);
        assert_eq!(&p.tex[..2], &[2, 3]);
        let o1 = f32::from_bits(p.tex[3]);
        assert!((o1 - 1.0 / (1.0 + (-1.0f32).exp())).abs() < 1e-6);
        let textured: Vec<&GpuSample> = p.samples.iter().filter(|s| s.tex != NO_TEX).collect();
        assert!(!textured.is_empty() && textured.len() < p.samples.len());
        assert!(textured.iter().all(|s| s.tex == 0 && s.j0 < 3));
        let mut b = Batch::default();
        b.plan(&[&p, &p]);
        assert!(b.has_row_textures());
        let x = assemble(&b, &[&p, &p]);
        assert_eq!(x.tex.len(), 16);
        assert_eq!(&x.tex[8..], &p.tex[..]);
        let second = &x.samples[p.samples.len()..];
        assert!(second.iter().all(|s| s.tex == NO_TEX || s.tex == 8));
    }

    /// A pack refilled with another drawing equals a new pack of it: nothing of the last
    /// drawing (its target, samples, textures, entries) is left over.
    #[test]
    fn a_refilled_pack_equals_a_new_one() {
        let (big, small) = (drawing(90, 70), drawing(33, 20));
        let (sb, ss) = (splat::expand(&big), splat::expand(&small));
        let target = vec![0.25; 90 * 70];
        let mut p = JobPack::new(&big, &sb, Some(&target));
        assert!(!p.samples.is_empty() && p.target_key != 0);
        p.refill(&small, &ss, None);
        assert_eq!(p, JobPack::new(&small, &ss, None));
        let small_target = vec![0.75; 33 * 20];
        p.refill(&small, &ss, Some(&small_target));
        assert_eq!(p, JobPack::new(&small, &ss, Some(&small_target)));
        p.refill(&big, &sb, Some(&target));
        assert_eq!(p, JobPack::new(&big, &sb, Some(&target)));
    }
}
