//! Pruning: the strokes that draw almost nothing, and the strokes that lie under others.
//!
//! Owns [`prune`] (faint strokes, mean opacity below [`EditOptions::prune_opacity`], and
//! hairlines, half-width below [`EditOptions::min_half_width`] everywhere) and
//! [`prune_redundant`] (strokes whose centerline lies under other strokes' ink).
//!
//! Algorithm of [`prune_redundant`]: every stroke's footprint (the pixels within its
//! half-width, at least half a pixel, of its centerline sampled every half pixel: the mean
//! half-width for a constant-width stroke, the local one for a variable one) is counted
//! into a coverage image; strokes are visited shortest first, and one whose centerline pixels
//! are covered twice or more for at least [`REDUNDANT_SHARE`] of them is removed and its
//! footprint taken off the count, so of two copies one stays.
//!
//! Behaviour: frozen strokes are never pruned; short strokes are kept by [`prune`] (with their
//! round caps they are dots), and a drawing of one stroke keeps it. Limits: the footprint is
//! a disc per sample, not the exact outline.

use super::{sample_centerline, stroke_length, EditOptions};
use crate::engine::stroke::{ArcLengthTable, Drawing};

/// Removes faint, tiny and hairline strokes; returns how many.
pub fn prune(d: &mut Drawing, opts: &EditOptions) -> usize {
    let before = d.strokes.len();
    d.strokes.retain(|s| {
        if s.freeze.stroke {
            return true;
        }
        // Short strokes stay: with their round caps they are dots.
        let faint = s.texture.mean_opacity() < opts.prune_opacity;
        let thin = (0..=16).all(|i| s.half_width(i as f64 / 16.0) < opts.min_half_width);
        !(faint || thin)
    });
    before - d.strokes.len()
}

/// Share of a stroke's centerline that must lie under other strokes' ink for it to be redundant.
pub const REDUNDANT_SHARE: f64 = 0.92;

/// Removes strokes whose centerline lies almost entirely under other strokes (duplicates left
/// by the initialisation or by densify), shortest first; returns how many.
pub fn prune_redundant(d: &mut Drawing) -> usize {
    let (w, h) = (d.width as i64, d.height as i64);
    let mut count = vec![0u16; (w * h) as usize];
    let footprint = |s: &crate::engine::stroke::Stroke| -> Vec<usize> {
        // A constant width covers its mean; a variable one its width where each sample is.
        let samples: Vec<(kurbo::Point, f64)> = if s.width.len() <= 1 {
            let hw = (s.mean_full_width() / 2.0).max(0.5);
            sample_centerline(s, 0.5)
                .into_iter()
                .map(|p| (p, hw))
                .collect()
        } else {
            let table = ArcLengthTable::new(s);
            let n = ((table.length() / 0.5).ceil() as usize).max(1);
            (0..=n)
                .map(|i| {
                    let t = i as f64 / n as f64;
                    (s.frame_at_t(&table, t).point, s.half_width(t).max(0.5))
                })
                .collect()
        };
        let mut px = Vec::new();
        for (p, hw) in samples {
            let r = hw.ceil() as i64;
            let (cx, cy) = (p.x.floor() as i64, p.y.floor() as i64);
            for y in cy - r..=cy + r {
                for x in cx - r..=cx + r {
                    let dx = x as f64 + 0.5 - p.x;
                    let dy = y as f64 + 0.5 - p.y;
                    if x >= 0 && y >= 0 && x < w && y < h && dx * dx + dy * dy <= hw * hw {
                        px.push((y * w + x) as usize);
                    }
                }
            }
        }
        px.sort_unstable();
        px.dedup();
        px
    };
    let prints: Vec<Vec<usize>> = d.strokes.iter().map(footprint).collect();
    for fp in &prints {
        for &i in fp {
            count[i] = count[i].saturating_add(1);
        }
    }
    let mut order: Vec<usize> = (0..d.strokes.len()).collect();
    let lengths: Vec<f64> = d.strokes.iter().map(stroke_length).collect();
    order.sort_by(|&a, &b| lengths[a].total_cmp(&lengths[b]));
    let mut remove = vec![false; d.strokes.len()];
    for &k in &order {
        let s = &d.strokes[k];
        if s.freeze.stroke || d.strokes.len() < 2 {
            continue;
        }
        let centre: Vec<usize> = sample_centerline(s, 0.5)
            .iter()
            .filter_map(|p| {
                let (x, y) = (p.x.floor() as i64, p.y.floor() as i64);
                (x >= 0 && y >= 0 && x < w && y < h).then_some((y * w + x) as usize)
            })
            .collect();
        if centre.is_empty() {
            continue;
        }
        let covered = centre.iter().filter(|&&i| count[i] >= 2).count();
        if covered as f64 >= REDUNDANT_SHARE * centre.len() as f64 {
            remove[k] = true;
            for &i in &prints[k] {
                count[i] = count[i].saturating_sub(1);
            }
        }
    }
    let before = d.strokes.len();
    let mut k = 0;
    d.strokes.retain(|_| {
        k += 1;
        !remove[k - 1]
    });
    before - d.strokes.len()
}
