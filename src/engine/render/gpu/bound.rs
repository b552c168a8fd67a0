//! The upper bound of the (Gaussian, tile) entries a pack's rows make, from which the
//! batch's entry buffers are sized before the device counts the real number
//! (`shaders/bin.wgsl`).
//!
//! Algorithm: a Gaussian of scale σ has a box of at most ⌊2·BOX_SIGMAS·σ⌋ + 1 pixel centres a
//! side, and a run of L pixels meets at most ⌊(L - 1) / TILE⌋ + 2 tiles; per sample the bound is
//! its rows times the square of that (clipped to the job's grid), with σ the largest scale of
//! its band, padded for the device's f32.
//!
//! Limits: a bound, not the count: it exceeds the real number by a small factor (the
//! `entry_bounds_hold_and_stay_close` test holds it within 8×); the device checks the real
//! count against it and fails the batch where it does not hold.

use super::layout::TILE;
use crate::engine::splat::profile::BOX_SIGMAS;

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
    // rounding instruction, and this runs for every band kind of every pack).
    (span * (1.0 / TILE as f64)) as u64 + 2
}

/// An upper bound of the tile entries of `rows` Gaussians of scale `sigma` in a job of
/// `grid` tiles.
pub fn entry_bound(rows: usize, sigma: f64, grid: (u32, u32)) -> usize {
    let t = tiles_meeting(sigma);
    let per = t.min(grid.0 as u64) * t.min(grid.1 as u64);
    (rows as u64).saturating_mul(per).min(usize::MAX as u64) as usize
}

#[cfg(test)]
mod tests {
    use super::super::pack::tests::drawing;
    use super::super::pack::JobPack;
    use super::super::reference::{reference_gaussians, tile_span};
    use super::*;
    use crate::engine::splat;
    use crate::engine::stroke::Stroke;
    use kurbo::Point;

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
}
