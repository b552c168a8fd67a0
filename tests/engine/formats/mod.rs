//! File formats end to end: JSON v1 (bit-exact round trip, bench ground truth, errors, JSON
//! Schema), SVG (usvg view of our files, round trip, edited files, hand-written files, outline
//! accuracy, invisible centerlines), our SVGs in Inkscape and Chromium, and the PNGs
//! (`linesplat render`, the brush PNG). Every test makes its own data; this file holds the
//! drawings and checks the topic files share.

mod json;
mod outline;
mod png;
mod svg;
mod viewers;

use kurbo::{Point, Vec2};
use linesplat::engine::export::{to_json, FormatError};
use linesplat::engine::stroke::{Drawing, Stroke, Texture};

/// Several strokes: multi-segment with awkward floats, closed loop, variable width of degree 3
/// with a 16x32 texture and per-point freezes, a frozen stroke.
fn rich_drawing() -> Drawing {
    let mut d = Drawing::new(200, 150);
    d.ink = 0.1;
    d.paper = 0.97;
    d.density = 1.3;
    d.freeze.levels = true;
    d.freeze.density = true;

    let third = 1.0 / 3.0;
    let mut a = Stroke::new(
        1,
        vec![
            Point::new(10.0 + third, 20.0),
            Point::new(20.0, 2.0_f64.sqrt() * 10.0),
            Point::new(30.000_000_000_000_004, 25.0),
            Point::new(40.0, 30.0),
            Point::new(50.0, 35.0),
            Point::new(60.0 + 1e-7, 20.0),
            Point::new(70.0, 22.5),
            Point::new(80.0, 25.0),
            Point::new(90.0, 40.0),
            Point::new(95.123_456_789, 60.987_654_321),
        ],
        2.5,
    );
    a.freeze.points = true;

    let k = 0.552_284_749_830_793_4 * 20.0;
    let c = Point::new(140.0, 60.0);
    let mut b = Stroke::new(
        5,
        vec![
            c + Vec2::new(20.0, 0.0),
            c + Vec2::new(20.0, k),
            c + Vec2::new(k, 20.0),
            c + Vec2::new(0.0, 20.0),
            c + Vec2::new(-k, 20.0),
            c + Vec2::new(-20.0, k),
            c + Vec2::new(-20.0, 0.0),
            c + Vec2::new(-20.0, -k),
            c + Vec2::new(-k, -20.0),
            c + Vec2::new(0.0, -20.0),
            c + Vec2::new(k, -20.0),
            c + Vec2::new(20.0, -k),
            c + Vec2::new(20.0, 0.0),
        ],
        4.0,
    );
    b.closed = true;

    d.strokes.push(a);
    d.strokes.push(b);
    d.strokes.push(variable_stroke(9));

    let mut e = Stroke::new(
        2,
        vec![
            Point::new(5.0, 140.0),
            Point::new(50.0, 130.0),
            Point::new(100.0, 145.0),
            Point::new(190.0, 135.0),
        ],
        1.25,
    );
    e.freeze.stroke = true;
    d.strokes.push(e);
    d.validate().unwrap();
    d
}

/// Two G1-joined segments, tapered width of degree 3, a 16x32 texture, some freezes.
fn variable_stroke(id: u64) -> Stroke {
    let joint = Point::new(80.0, 100.0);
    let v = Vec2::new(15.0, 10.0);
    let mut s = Stroke::new(
        id,
        vec![
            Point::new(20.0, 120.0),
            Point::new(35.0, 70.0),
            joint - v,
            joint,
            joint + v,
            Point::new(120.0, 130.0),
            Point::new(130.0, 95.0),
        ],
        3.0,
    );
    s.width = vec![1.0, 9.0, -11.0, 3.5];
    let logits = (0..16 * 32)
        .map(|i| (i as f64 * 0.37).sin() * 4.0 + 1.0 / 7.0)
        .collect();
    s.texture = Texture {
        rows: 16,
        cols: 32,
        logits,
        k: 2.5,
        d: 0.25,
    };
    s.freeze.texture = true;
    s.freeze.control_points = [0, 3, 6].into_iter().collect();
    s
}

/// Equal as values and as bits (the shortest round-trip JSON of every float is equal).
fn assert_bit_identical(a: &Drawing, b: &Drawing) {
    assert_eq!(a, b);
    assert_eq!(to_json(a), to_json(b));
}

fn err_text(r: Result<Drawing, FormatError>) -> String {
    match r {
        Ok(d) => panic!(
            "expected an error, got a drawing with {} strokes",
            d.strokes.len()
        ),
        Err(e) => e.to_string(),
    }
}

/// Deterministic pseudo-random numbers for the no-panic sweeps.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        self.0 >> 33
    }
}

/// `svg` drawn by resvg: its RGBA pixels.
fn render(svg: &str) -> Vec<u8> {
    let tree = resvg::usvg::Tree::from_str(svg, &resvg::usvg::Options::default()).unwrap();
    let size = tree.size().to_int_size();
    let mut pm = resvg::tiny_skia::Pixmap::new(size.width(), size.height()).unwrap();
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::default(),
        &mut pm.as_mut(),
    );
    pm.data().to_vec()
}
