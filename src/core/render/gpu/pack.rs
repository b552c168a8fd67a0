//! Packing drawings for the device: each caller expands its drawing on its own thread
//! ([`JobPack::new`]: Gaussians to f32 with their pixel boxes, binned into tiles), and the
//! scheduler concatenates the packs of a batch into one set of arrays ([`Batch`]), with the
//! indices shifted to the batch's numbering.
//!
//! Binning is a counting sort on the CPU: entries are ordered by tile, then by Gaussian index,
//! which is the reference's compositing order; each Gaussian's entries are listed in tile order
//! for the reduction. Limits: indices are u32 (a batch over 2³² entries or pixels is refused by
//! the size check before any allocation).

use super::layout::{GpuEntry, GpuGaussian, GpuJob, GpuTile, TILE};
use crate::core::render::cpu::pixel_range;
use crate::core::splat::Splats;
use crate::core::stroke::Drawing;

/// One drawing, ready to be added to a batch.
#[derive(Debug, Default)]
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
    /// The target (empty for a forward-only render).
    pub target: Vec<f32>,
}

impl JobPack {
    /// Packs the drawing's Gaussians (`splats`, from [`crate::core::splat::expand`]).
    pub fn new(drawing: &Drawing, splats: &Splats, target: Option<&[f32]>) -> Self {
        let (width, height) = (drawing.width, drawing.height);
        let tiles_x = width.div_ceil(TILE) as usize;
        let tiles_y = height.div_ceil(TILE) as usize;
        let gaussians: Vec<GpuGaussian> = splats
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
                    x0: x0 as u32,
                    x1: x1 as u32,
                    y0: y0 as u32,
                    y1: y1 as u32,
                }
            })
            .collect();
        // Tile range [tx0, tx1) x [ty0, ty1) of each Gaussian's box (empty box: no tiles).
        let span_of = |g: &GpuGaussian| {
            if g.x0 >= g.x1 || g.y0 >= g.y1 {
                return (0, 0, 0, 0);
            }
            (
                (g.x0 / TILE) as usize,
                ((g.x1 - 1) / TILE) as usize + 1,
                (g.y0 / TILE) as usize,
                ((g.y1 - 1) / TILE) as usize + 1,
            )
        };
        let ntiles = tiles_x * tiles_y;
        let mut count = vec![0u32; ntiles + 1];
        for g in &gaussians {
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
        let mut entries = vec![GpuEntry::default(); total];
        let mut gauss_start = Vec::with_capacity(gaussians.len() + 1);
        let mut gauss_entries = Vec::with_capacity(total);
        gauss_start.push(0);
        for (gi, g) in gaussians.iter().enumerate() {
            let (tx0, tx1, ty0, ty1) = span_of(g);
            for ty in ty0..ty1 {
                for tx in tx0..tx1 {
                    let t = ty * tiles_x + tx;
                    let slot = fill[t] as usize;
                    fill[t] += 1;
                    entries[slot] = GpuEntry {
                        gauss: gi as u32,
                        tile: t as u32,
                    };
                    gauss_entries.push(slot as u32);
                }
            }
            gauss_start.push(gauss_entries.len() as u32);
        }
        let tiles = (0..ntiles)
            .map(|t| GpuTile {
                job: 0,
                px0: (t % tiles_x) as u32 * TILE,
                py0: (t / tiles_x) as u32 * TILE,
                start: count[t],
                end: count[t + 1],
                ..GpuTile::default()
            })
            .collect();
        JobPack {
            width,
            height,
            ink: drawing.ink as f32,
            span: (drawing.paper - drawing.ink) as f32,
            gaussians,
            tiles,
            entries,
            gauss_start,
            gauss_entries,
            target: target.map(<[f32]>::to_vec).unwrap_or_default(),
        }
    }

    pub fn pixels(&self) -> u64 {
        self.width as u64 * self.height as u64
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
}

/// Several jobs concatenated, indices in the batch's numbering.
#[derive(Debug, Default)]
pub struct Batch {
    pub jobs: Vec<GpuJob>,
    pub ranges: Vec<JobRange>,
    pub gaussians: Vec<GpuGaussian>,
    pub tiles: Vec<GpuTile>,
    pub entries: Vec<GpuEntry>,
    pub gauss_start: Vec<u32>,
    pub gauss_entries: Vec<u32>,
    pub target: Vec<f32>,
    pub pixels: usize,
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
        for p in packs {
            pix += p.pixels();
            tiles += p.tiles.len() as u64;
            entries += p.entries.len() as u64;
            gauss += p.gaussians.len() as u64;
            jobs += 1;
        }
        let sizes = [
            gauss * 32,           // gaussians
            tiles * 32,           // tiles
            jobs * 32,            // jobs
            entries * 8,          // entries
            pix * 4,              // target
            pix * 4,              // T
            pix * 4,              // G
            tiles * 16,           // tile sums
            entries * 16,         // partial sums
            (gauss + 1) * 4,      // gauss_start
            entries * 4,          // gauss_entries
            gauss * 16,           // per-Gaussian gradients
            pix * 4,              // read-back of T
            (tiles + gauss) * 16, // read-back of sums and gradients
        ];
        Footprint {
            largest: sizes.iter().copied().max().unwrap_or(0),
            total: sizes.iter().sum(),
        }
    }
}

impl Batch {
    /// Concatenates `packs` (reusing this batch's vectors).
    pub fn fill<'a>(&mut self, packs: impl IntoIterator<Item = &'a JobPack>) {
        self.jobs.clear();
        self.ranges.clear();
        self.gaussians.clear();
        self.tiles.clear();
        self.entries.clear();
        self.gauss_start.clear();
        self.gauss_entries.clear();
        self.target.clear();
        self.pixels = 0;
        self.gauss_start.push(0);
        for p in packs {
            let job = self.jobs.len() as u32;
            let r = JobRange {
                pix_offset: self.pixels,
                pixels: p.pixels() as usize,
                tile_offset: self.tiles.len(),
                tiles: p.tiles.len(),
                gauss_offset: self.gaussians.len(),
                gauss: p.gaussians.len(),
            };
            let entry_offset = self.entries.len() as u32;
            let (go, to) = (r.gauss_offset as u32, r.tile_offset as u32);
            self.jobs.push(GpuJob {
                width: p.width,
                height: p.height,
                pix_offset: r.pix_offset as u32,
                ink: p.ink,
                span: p.span,
                inv_n: 1.0 / r.pixels.max(1) as f32,
                ..GpuJob::default()
            });
            self.gaussians.extend_from_slice(&p.gaussians);
            self.tiles.extend(p.tiles.iter().map(|t| GpuTile {
                job,
                start: t.start + entry_offset,
                end: t.end + entry_offset,
                ..*t
            }));
            self.entries.extend(p.entries.iter().map(|e| GpuEntry {
                gauss: e.gauss + go,
                tile: e.tile + to,
            }));
            let base = *self.gauss_start.last().unwrap_or(&0);
            self.gauss_start
                .extend(p.gauss_start.iter().skip(1).map(|&s| s + base));
            self.gauss_entries
                .extend(p.gauss_entries.iter().map(|&k| k + entry_offset));
            if p.target.len() == r.pixels {
                self.target.extend_from_slice(&p.target);
            } else {
                // Forward-only job: any target will do; its loss and gradients are discarded.
                self.target.resize(self.target.len() + r.pixels, 0.0);
            }
            self.pixels += r.pixels;
            self.ranges.push(r);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::splat;
    use crate::core::stroke::Stroke;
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

    /// Every entry lies in its tile's range, tiles list their Gaussians in index order, and
    /// the per-Gaussian lists name exactly that Gaussian's entries, each once.
    fn check_consistent(b: &Batch) {
        let mut hit = vec![0u32; b.entries.len()];
        for (ti, t) in b.tiles.iter().enumerate() {
            let es = &b.entries[t.start as usize..t.end as usize];
            assert!(es.iter().all(|e| e.tile as usize == ti));
            assert!(
                es.windows(2).all(|w| w[0].gauss < w[1].gauss),
                "tile {ti} order"
            );
            for e in es {
                let g = &b.gaussians[e.gauss as usize];
                let j = b.jobs[t.job as usize];
                // The box meets the tile, inside the job's canvas.
                assert!(g.x0 < (t.px0 + TILE).min(j.width) && g.x1 > t.px0);
                assert!(g.y0 < (t.py0 + TILE).min(j.height) && g.y1 > t.py0);
            }
        }
        for gi in 0..b.gaussians.len() {
            let (s, e) = (b.gauss_start[gi] as usize, b.gauss_start[gi + 1] as usize);
            for &k in &b.gauss_entries[s..e] {
                assert_eq!(b.entries[k as usize].gauss as usize, gi);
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
        b.fill([&pa]);
        check_consistent(&b);
        b.fill([&pa, &pc]);
        check_consistent(&b);
        assert_eq!(b.pixels, 50 * 37 + 33 * 64);
        assert_eq!(b.target.len(), b.pixels);
        assert_eq!(b.ranges[1].pix_offset, 50 * 37);
        assert_eq!(b.entries.len(), pa.entries.len() + pc.entries.len());
        assert_eq!(b.jobs[1].pix_offset, 50 * 37);
        // Footprint grows with the batch and names the largest buffer.
        let (f1, f2) = (Footprint::of([&pa]), Footprint::of([&pa, &pc]));
        assert!(f2.total > f1.total && f2.largest >= f1.largest);
    }
}
