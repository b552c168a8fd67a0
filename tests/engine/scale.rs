//! Scan resolution: a drawing and the same drawing at 4× (a 1200 px scan of a 300 px page) give
//! the same strokes. The large one is initialised and fitted at a working resolution
//! (`init::scale`), refined at its own, and reports both; its previews and result are in its
//! own coordinates; the CLI says the working resolution and `--full-resolution` turns it off.

use kurbo::Point;
use linesplat::engine::fit::{self, Stage};
use linesplat::engine::pipeline::{self, Outcome, VectorizeOptions};
use linesplat::engine::render::cpu::CpuRenderer;
use linesplat::engine::render::{GrayImage, Renderer};
use linesplat::engine::stroke::{ArcLengthTable, Drawing, Stroke};
use std::ops::ControlFlow;

/// Scale of the large drawing.
const K: f64 = 4.0;
/// Largest mean centerline distance between the two fits, px at 1× (the bar).
const MAX_GEOMETRY_PX: f64 = 0.25;

/// Four strokes on 300×300, 4-6 px wide, two of them crossing.
fn page() -> Drawing {
    let mut d = Drawing::new(300, 300);
    let strokes: [([(f64, f64); 4], f64); 4] = [
        ([(30., 60.), (110., 10.), (190., 120.), (270., 50.)], 2.5),
        ([(40., 250.), (90., 150.), (160., 290.), (260., 200.)], 3.0),
        ([(150., 40.), (120., 120.), (190., 180.), (150., 270.)], 2.0),
        ([(40., 120.), (60., 200.), (90., 110.), (110., 180.)], 2.5),
    ];
    for (p, hw) in strokes {
        d.push(Stroke::new(
            0,
            p.iter().map(|&(x, y)| Point::new(x, y)).collect(),
            hw,
        ));
    }
    d.ink = 0.05;
    d.paper = 0.97;
    d
}

fn render(d: &Drawing) -> GrayImage {
    CpuRenderer::new().render(d).expect("render")
}

fn vectorize(img: &GrayImage, opts: &VectorizeOptions, stages: &mut Vec<(Stage, bool)>) -> Outcome {
    pipeline::vectorize(img, opts, &CpuRenderer::new(), &mut |p: &fit::Progress| {
        let canvas = p
            .preview
            .as_ref()
            .is_none_or(|d| (d.width, d.height) == (img.width, img.height));
        stages.push((p.stage, canvas));
        ControlFlow::Continue(())
    })
    .expect("vectorize")
}

/// Centerline samples of a drawing, every ~0.5 px, scaled by `f`.
fn samples(d: &Drawing, f: f64) -> Vec<Point> {
    let mut out = Vec::new();
    for s in &d.strokes {
        let table = ArcLengthTable::new(s);
        let n = ((table.length() * f / 0.5).ceil() as usize).max(2);
        out.extend((0..=n).map(|i| {
            let p = s.frame_at_t(&table, i as f64 / n as f64).point;
            Point::new(p.x * f, p.y * f)
        }));
    }
    out
}

/// Symmetric mean nearest-point distance (the bench's centerline Chamfer distance).
fn chamfer(a: &[Point], b: &[Point]) -> f64 {
    let one = |a: &[Point], b: &[Point]| {
        a.iter()
            .map(|p| {
                b.iter()
                    .map(|q| p.distance(*q))
                    .fold(f64::INFINITY, f64::min)
            })
            .sum::<f64>()
            / a.len() as f64
    };
    0.5 * (one(a, b) + one(b, a))
}

#[test]
fn a_drawing_at_four_times_the_resolution_gives_the_same_strokes() {
    let small = page();
    let large = fit::scale_drawing(&small, K, 1200, 1200);
    let opts = VectorizeOptions::default();
    let mut s1 = Vec::new();
    let one = vectorize(&render(&small), &opts, &mut s1);
    let mut s4 = Vec::new();
    let four = vectorize(&render(&large), &opts, &mut s4);

    assert_eq!(one.report.working_scale, 1.0);
    assert_eq!(
        four.report.working_scale, 0.5,
        "a 1200 px page is fitted at 600 px"
    );
    assert!(
        four.report.fit.refine_iterations > 0,
        "{:?}",
        four.report.fit
    );
    assert!(!s1.iter().any(|(s, _)| *s == Stage::Refine));
    assert!(
        s4.iter().any(|(s, _)| *s == Stage::Refine),
        "the refinement reports progress"
    );
    assert!(
        s4.iter().all(|(_, canvas)| *canvas),
        "every preview is on the input's canvas"
    );
    assert_eq!((four.drawing.width, four.drawing.height), (1200, 1200));

    assert_eq!(
        one.drawing.strokes.len(),
        four.drawing.strokes.len(),
        "the same stroke count at 1× and 4×"
    );
    let d = chamfer(
        &samples(&one.drawing, 1.0),
        &samples(&four.drawing, 1.0 / K),
    );
    assert!(d <= MAX_GEOMETRY_PX, "centerlines {d:.3} px apart at 1×");
    let truth = chamfer(&samples(&small, 1.0), &samples(&four.drawing, 1.0 / K));
    assert!(
        truth <= MAX_GEOMETRY_PX,
        "{truth:.3} px from the truth at 1×"
    );
    assert!(
        four.report.psnr >= 30.0,
        "the refined drawing matches the scan: {:.2} dB",
        four.report.psnr
    );
}

#[test]
fn a_drawing_at_twice_the_resolution_fitted_at_its_own_size_gives_the_same_strokes() {
    // 600 × 600 is under the working resolution's threshold: the fit itself, with its edits,
    // must give the same strokes as at 1×.
    let small = page();
    let large = fit::scale_drawing(&small, 2.0, 600, 600);
    let opts = VectorizeOptions::default();
    let one = vectorize(&render(&small), &opts, &mut Vec::new());
    let two = vectorize(&render(&large), &opts, &mut Vec::new());
    assert_eq!(two.report.working_scale, 1.0);
    assert_eq!(
        one.drawing.strokes.len(),
        two.drawing.strokes.len(),
        "the same stroke count at 1× and 2×"
    );
    let d = chamfer(&samples(&one.drawing, 1.0), &samples(&two.drawing, 0.5));
    assert!(d <= MAX_GEOMETRY_PX, "centerlines {d:.3} px apart at 1×");
}

#[test]
fn full_resolution_fits_a_large_drawing_at_its_own_size() {
    let large = fit::scale_drawing(&page(), K, 1200, 1200);
    let opts = VectorizeOptions {
        full_resolution: true,
        iterations: Some(0),
        ..VectorizeOptions::default()
    };
    let out = vectorize(&render(&large), &opts, &mut Vec::new());
    assert_eq!(out.report.working_scale, 1.0);
    assert_eq!(out.report.fit.refine_iterations, 0);
    // The same job without the flag works at half the size and, with no fit asked for, is not
    // refined either.
    let opts = VectorizeOptions {
        iterations: Some(0),
        ..VectorizeOptions::default()
    };
    let out = vectorize(&render(&large), &opts, &mut Vec::new());
    assert_eq!(out.report.working_scale, 0.5);
    assert_eq!(out.report.fit.refine_iterations, 0);
    assert!(out.report.psnr > 20.0, "{}", out.report.psnr);
}

#[test]
fn the_cli_says_the_working_resolution_and_writes_the_full_canvas() {
    let dir = std::env::temp_dir().join(format!("linesplat-scale-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let png = dir.join("scan.png");
    let large = fit::scale_drawing(&page(), K, 1200, 1200);
    std::fs::write(&png, render(&large).to_png().unwrap()).unwrap();
    let run = |extra: &[&str], name: &str| {
        let json = dir.join(format!("{name}.json"));
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_linesplat"))
            .args(["vectorize", png.to_str().unwrap(), "-o"])
            .arg(dir.join(format!("{name}.svg")))
            .arg("--json")
            .arg(&json)
            .args(["--iterations", "5"])
            .args(extra)
            .output()
            .unwrap();
        let said = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(out.status.success(), "{said}");
        let d =
            linesplat::engine::export::from_json(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(
            (d.width, d.height),
            (1200, 1200),
            "{name}: the input's canvas"
        );
        said
    };
    let said = run(&[], "working");
    assert!(said.contains("1200x1200 (fitted at 600x600)"), "{said}");
    let said = run(&["--full-resolution"], "full");
    assert!(!said.contains("fitted at"), "{said}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_time_limit_spent_at_the_working_resolution_skips_the_refinement() {
    let large = fit::scale_drawing(&page(), K, 1200, 1200);
    let opts = VectorizeOptions {
        time_limit: Some(std::time::Duration::from_millis(1)),
        ..VectorizeOptions::default()
    };
    let out = vectorize(&render(&large), &opts, &mut Vec::new());
    assert_eq!(out.report.fit.stopped, fit::StopReason::TimeLimit);
    assert_eq!(out.report.fit.refine_iterations, 0);
    assert_eq!((out.drawing.width, out.drawing.height), (1200, 1200));
    assert!(!out.drawing.strokes.is_empty());
    assert!(out.report.psnr.is_finite(), "scored at full resolution");
}
