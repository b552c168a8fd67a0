//! Several packs as one batch: where each job's data sits ([`Batch::plan`]), the bytes it
//! needs on the device ([`Footprint`], checked against the device limits before anything is
//! allocated), and the upload buffers written straight into the device's staging memory
//! ([`Batch::write`]), the jobs in parallel with their indices shifted to the batch's
//! numbering: one copy per byte, not two, and not on the scheduler thread alone. [`Bins`] is a
//! batch's binning as `shaders/bin.wgsl` makes it (read back by the tests, made on the CPU by
//! [`super::reference::reference_bins`]).
//!
//! Limits: offsets are u32 on the device (a batch past them is refused by its size check
//! before anything reads them). The one `unsafe` of the crate is here: a `Send` wrapper for
//! wgpu's write-only view of bytes (`SendBytes`).

use super::layout::{GpuEntry, GpuFrame, GpuGaussian, GpuJob, GpuSample, GpuStroke, GpuTile};
use super::pack::JobPack;
use bytemuck::Pod;
use rayon::prelude::*;
use std::mem::size_of;
use wgpu::WriteOnly;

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
    /// The job's gradient in the batch's stroke gradient array ([`super::pack::unpack_grad`]).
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
pub(super) mod tests {
    use super::super::layout::{grad_len, FRAME_AT_END, FRAME_CAP, FRAME_INDEX, TILE};
    use super::super::pack::tests::drawing;
    use super::super::reference::{reference_bins, reference_gaussians};
    use super::super::targets::SharedTarget;
    use super::*;
    use crate::engine::splat;
    use crate::engine::stroke::{Drawing, Stroke};
    use kurbo::Point;

    /// A planned batch's upload buffers, written by [`Batch::write`] into byte vectors and
    /// read back as the device would see them.
    pub(crate) struct Assembled {
        pub(crate) samples: Vec<GpuSample>,
        pub(crate) frames: Vec<GpuFrame>,
        pub(crate) strokes: Vec<GpuStroke>,
        pub(crate) tex: Vec<u32>,
    }

    pub(crate) fn assemble(b: &Batch, packs: &[&JobPack]) -> Assembled {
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
}
