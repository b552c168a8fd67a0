//! A "+" drawing for the learned-cue tests: a horizontal and a vertical line of 3 px crossing at
//! the centre of a 64 px canvas, rendered by our CPU renderer, and the checks on the strokes found.

use kurbo::{ParamCurve, Point};
use linesplat::engine::render::cpu::CpuRenderer;
use linesplat::engine::render::{GrayImage, Renderer};
use linesplat::engine::stroke::{Drawing, Stroke};

fn line(a: (f64, f64), b: (f64, f64), width: f64) -> Stroke {
    let p = |t: f64| Point::new(a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
    Stroke::new(0, vec![p(0.0), p(1.0 / 3.0), p(2.0 / 3.0), p(1.0)], width)
}

/// The "+" image: lines from 6 to 58 px through (32, 32).
pub fn plus() -> GrayImage {
    let mut d = Drawing::new(64, 64);
    d.push(line((6.0, 32.0), (58.0, 32.0), 3.0));
    d.push(line((32.0, 6.0), (32.0, 58.0), 3.0));
    CpuRenderer::new().render(&d).expect("render the plus")
}

/// (x extent, y extent) of each stroke's centerline.
pub fn extents(d: &Drawing) -> Vec<(f64, f64)> {
    d.strokes
        .iter()
        .map(|s| {
            let pts: Vec<Point> = s
                .segments()
                .flat_map(|seg| (0..=20).map(move |i| seg.eval(i as f64 / 20.0)))
                .collect();
            let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for p in pts {
                x0 = x0.min(p.x);
                x1 = x1.max(p.x);
                y0 = y0.min(p.y);
                y1 = y1.max(p.y);
            }
            (x1 - x0, y1 - y0)
        })
        .collect()
}

/// Whether some stroke runs (almost) the whole vertical line, and some the whole horizontal one.
pub fn whole_lines(d: &Drawing) -> (bool, bool) {
    let e = extents(d);
    (
        e.iter().any(|&(w, h)| h > 40.0 && w < 6.0),
        e.iter().any(|&(w, h)| w > 40.0 && h < 6.0),
    )
}
