//! The line-art drawings of the renderer benchmarks, shared by `benches/render.rs` and
//! `examples/render_cost.rs` (included with `#[path]`; a file in a subfolder of benches/ is not
//! a bench target of its own).

use kurbo::Point;
use linesplat::engine::stroke::{Drawing, Stroke};
use rand::{Rng, SeedableRng};

/// Strokes shaped like line art: smooth 2-4 segment curves 40-160 px long (scaled with the
/// region), widths 1-10 px,
/// inside a `region`-px square at the top left of a `canvas`-px canvas.
pub fn line_art(canvas: u32, region: f64, strokes: usize, seed: u64) -> Drawing {
    line_art_with(canvas, region, strokes, seed, 40.0..160.0, 1.0..10.0)
}

/// [`line_art`] with the length (at 512 px, scaled with the region) and width ranges given.
pub fn line_art_with(
    canvas: u32,
    region: f64,
    strokes: usize,
    seed: u64,
    lengths: std::ops::Range<f64>,
    widths: std::ops::Range<f64>,
) -> Drawing {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut d = Drawing::new(canvas, canvas);
    let scale = region / 512.0;
    for _ in 0..strokes {
        let segs = rng.random_range(2..=4);
        let len = rng.random_range(lengths.clone()) * scale;
        let step = len / (3 * segs) as f64;
        let mut p = Point::new(
            rng.random_range(0.1..0.9) * region,
            rng.random_range(0.1..0.9) * region,
        );
        let mut dir: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let mut pts = vec![p];
        for _ in 0..3 * segs {
            dir += rng.random_range(-0.35..0.35);
            p = Point::new(
                (p.x + step * dir.cos()).clamp(2.0, region - 2.0),
                (p.y + step * dir.sin()).clamp(2.0, region - 2.0),
            );
            pts.push(p);
        }
        let width = rng.random_range(widths.clone());
        d.push(Stroke::new(0, pts, width));
    }
    d
}
