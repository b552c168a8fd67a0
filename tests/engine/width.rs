//! Width along a stroke on clean input: synthetic pen-pressure strokes (a linear taper, a swell
//! in the middle), each drawn by our renderer with its width polynomial, are fitted as one
//! stroke each with the width profile of the truth; a constant-width stroke stays constant and
//! exports as a stroked centerline; a tapered stroke round-trips through the SVG with its
//! polynomial.

use kurbo::Point;
use linesplat::engine::export;
use linesplat::engine::fit;
use linesplat::engine::pipeline::{self, VectorizeOptions};
use linesplat::engine::render::cpu::CpuRenderer;
use linesplat::engine::render::Renderer;
use linesplat::engine::stroke::{ArcLengthTable, Drawing, Stroke};
use std::ops::ControlFlow;

/// Largest difference (px) of the fitted half-width from the truth's, along the stroke's
/// interior (what the issue asks of the width profile).
const MAX_WIDTH_ERROR_PX: f64 = 0.3;
/// The ends of the stroke left out of the comparison (share of its length at each end): the
/// caps and the last pixels of a taper are where a centerline's end is uncertain.
const END_SHARE: f64 = 0.08;

/// A stroke along an S-bend on 200×140 with the half-width polynomial `width`.
fn pen_stroke(width: Vec<f64>) -> Drawing {
    let mut d = Drawing::new(200, 140);
    let pts = [(25., 100.), (70., 20.), (130., 130.), (175., 40.)];
    let mut s = Stroke::new(0, pts.iter().map(|&(x, y)| Point::new(x, y)).collect(), 2.0);
    s.width = width;
    d.push(s);
    d.ink = 0.05;
    d.paper = 0.97;
    d
}

fn vectorize(d: &Drawing) -> Drawing {
    let target = CpuRenderer::new().render(d).expect("render");
    pipeline::vectorize(
        &target,
        &VectorizeOptions::default(),
        &CpuRenderer::new(),
        &mut |_: &fit::Progress| ControlFlow::Continue(()),
    )
    .expect("vectorize")
    .drawing
}

/// Points of `s` every `step` of normalised arc length, with their half-widths.
fn samples(s: &Stroke, n: usize) -> Vec<(Point, f64)> {
    let table = ArcLengthTable::new(s);
    (0..=n)
        .map(|i| {
            let t = i as f64 / n as f64;
            (s.frame_at_t(&table, t).point, s.half_width(t))
        })
        .collect()
}

/// The largest difference of `fitted`'s half-width from `truth`'s at the nearest point of the
/// truth, over the interior of `fitted`.
fn width_error(fitted: &Stroke, truth: &Stroke) -> f64 {
    let t = samples(truth, 2000);
    samples(fitted, 200)
        .into_iter()
        .enumerate()
        .filter(|(i, _)| {
            let u = *i as f64 / 200.0;
            (END_SHARE..=1.0 - END_SHARE).contains(&u)
        })
        .map(|(_, (p, w))| {
            let (_, wt) = t
                .iter()
                .min_by(|a, b| (a.0 - p).hypot().total_cmp(&(b.0 - p).hypot()))
                .expect("samples");
            (w - wt).abs()
        })
        .fold(0.0, f64::max)
}

fn check_one_stroke_with_the_profile(width: Vec<f64>, what: &str) {
    let truth = pen_stroke(width);
    let got = vectorize(&truth);
    assert_eq!(got.strokes.len(), 1, "{what}: {:?}", got.strokes);
    let (s, t) = (&got.strokes[0], &truth.strokes[0]);
    assert!(
        s.width.len() > 1,
        "{what}: fitted as constant: {:?}",
        s.width
    );
    let (ls, lt) = (
        ArcLengthTable::new(s).length(),
        ArcLengthTable::new(t).length(),
    );
    assert!((ls / lt - 1.0).abs() < 0.06, "{what}: length {ls} vs {lt}");
    let e = width_error(s, t);
    assert!(
        e <= MAX_WIDTH_ERROR_PX,
        "{what}: width off by {e} px: {:?}",
        s.width
    );
}

#[test]
fn a_linear_taper_is_one_stroke_with_its_profile() {
    // Half-width 4 px at the start, 0.75 px at the end.
    check_one_stroke_with_the_profile(vec![4.0, -3.25], "taper");
}

#[test]
fn a_swell_in_the_middle_is_one_stroke_with_its_profile() {
    // Half-width 1.25 px at both ends, 3.5 px in the middle.
    check_one_stroke_with_the_profile(vec![1.25, 9.0, -9.0], "swell");
}

#[test]
fn a_constant_width_stroke_stays_constant_and_exports_as_a_centerline() {
    let truth = pen_stroke(vec![2.5]);
    let got = vectorize(&truth);
    assert_eq!(got.strokes.len(), 1, "{:?}", got.strokes);
    let s = &got.strokes[0];
    assert_eq!(s.width.len(), 1, "{:?}", s.width);
    assert!((s.width[0] - 2.5).abs() < 0.2, "{:?}", s.width);
    let svg = export::to_svg(&got);
    assert!(svg.contains("fill=\"none\""), "{svg}");
    assert!(
        !svg.contains("-centerline\""),
        "an outline was written: {svg}"
    );
}

#[test]
fn a_tapered_stroke_round_trips_through_svg_with_its_width() {
    let d = pen_stroke(vec![4.0, -3.25]);
    let svg = export::to_svg(&d);
    // Written as a filled outline with an invisible centerline, not as a stroked path.
    let id = d.strokes[0].id;
    assert!(svg.contains(&format!("stroke-{id}-centerline")), "{svg}");
    let back = export::from_svg(svg.as_bytes()).expect("import");
    assert_eq!(back.strokes.len(), 1);
    let (a, b) = (&d.strokes[0], &back.strokes[0]);
    for i in 0..=20 {
        let t = i as f64 / 20.0;
        assert!((a.half_width(t) - b.half_width(t)).abs() < 1e-9, "at {t}");
    }
    // The outline is drawn as the renderer draws the stroke: resvg's raster of the SVG
    // against ours.
    let ours = CpuRenderer::new().render(&d).expect("render");
    let resvg = linesplat::engine::metrics::rasterize_svg(svg.as_bytes(), d.width, d.height)
        .expect("rasterize");
    let p = linesplat::engine::metrics::psnr(&resvg, &ours).expect("psnr");
    assert!(p > 28.0, "outline vs renderer: {p} dB");
}
