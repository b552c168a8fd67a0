//! The CPU reference of `shaders/bin.wgsl`: which tiles a Gaussian's box meets ([`tile_span`],
//! WGSL `tile_span` of common.wgsl) and a planned batch's binning ([`reference_bins`]).
//!
//! Algorithm: a counting sort by tile, serial: count each tile's entries, prefix-sum the
//! counts, scatter the entries in Gaussian order (so each tile's entries are sorted by
//! Gaussian index, the compositing order of the CPU reference), and list each Gaussian's
//! entries in tile order as a CSR.
//!
//! Limits: serial; for tests.

use super::super::batch::{Batch, Bins};
use super::super::layout::{GpuEntry, GpuGaussian, GpuTile, TILE};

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
