//! Fitting on synthetic drawings with known strokes (each made here, rendered by our renderer):
//! quality (centerline Chamfer distance, PSNR of the exported SVG through resvg), the mode
//! detection, freezing (bit-identical frozen values), resuming from a drawing, determinism and
//! cancellation, through the library and through the real binary.

use kurbo::Point;
use linesplat::engine::export;
use linesplat::engine::fit::{self, FitOptions, Mode, StopReason};
use linesplat::engine::metrics::{centerline_score, centerlines, psnr, rasterize_svg};
use linesplat::engine::pipeline::{self, GroupFreeze, ModeChoice, VectorizeOptions};
use linesplat::engine::render::cpu::CpuRenderer;
use linesplat::engine::render::{GrayImage, Renderer};
use linesplat::engine::stroke::{Drawing, Stroke, Texture};
use std::ops::ControlFlow;
use std::process::Command;

/// Largest centerline Chamfer distance of a fit from the truth, px.
const MAX_CD_PX: f64 = 0.45;
/// Smallest PSNR of the exported SVG (rasterized by resvg) against the input, dB.
const MIN_PSNR_DB: f64 = 30.0;

fn curve(p: [(f64, f64); 4], width: f64) -> Stroke {
    Stroke::new(0, p.iter().map(|&(x, y)| Point::new(x, y)).collect(), width)
}

/// Four strokes on 160×160: two crossing lines, an arc and a thick hook.
fn truth() -> Drawing {
    let mut d = Drawing::new(160, 160);
    d.push(curve(
        [(20., 30.), (60., 30.), (100., 30.), (140., 30.)],
        4.0,
    ));
    d.push(curve(
        [(30., 140.), (50., 100.), (70., 70.), (90., 40.)],
        3.0,
    ));
    d.push(curve(
        [(20., 110.), (50., 60.), (110., 60.), (140., 110.)],
        5.0,
    ));
    d.push(curve(
        [(95., 150.), (125., 152.), (150., 140.), (148., 120.)],
        8.0,
    ));
    d
}

fn render(d: &Drawing) -> GrayImage {
    CpuRenderer::new().render(d).expect("render")
}

fn go(_: &fit::Progress) -> ControlFlow<()> {
    ControlFlow::Continue(())
}

/// The whole pipeline with its defaults, on the CPU renderer.
fn vectorize_default(target: &GrayImage) -> pipeline::Outcome {
    pipeline::vectorize(
        target,
        &VectorizeOptions::default(),
        &CpuRenderer::new(),
        &mut go,
    )
    .expect("vectorize")
}

fn svg_psnr(d: &Drawing, target: &GrayImage) -> f64 {
    let img = rasterize_svg(export::to_svg(d).as_bytes(), d.width, d.height).expect("rasterize");
    psnr(&img, target).expect("psnr")
}

#[test]
fn fit_recovers_perturbed_strokes() {
    let t = truth();
    let target = render(&t);
    let mut d = t.clone();
    // Move every control point by up to 1.5 px and every width by ±30 %.
    for (i, s) in d.strokes.iter_mut().enumerate() {
        for (j, p) in s.points.iter_mut().enumerate() {
            let k = (i * 7 + j * 3) as f64;
            p.x += 1.5 * (k * 1.3).sin();
            p.y += 1.5 * (k * 0.7).cos();
        }
        s.width[0] *= if i % 2 == 0 { 1.3 } else { 0.7 };
    }
    let before = centerline_score(&centerlines(&d), &centerlines(&t))
        .cd_px
        .unwrap();
    let opts = FitOptions::for_mode(Mode::Clean);
    let r = fit::fit(&mut d, &target, &CpuRenderer::new(), &opts, &mut go).expect("fit");
    let cd = centerline_score(&centerlines(&d), &centerlines(&t))
        .cd_px
        .unwrap();
    assert!(r.loss < r.initial_loss / 5.0, "{r:?}");
    assert!(cd < MAX_CD_PX && cd < before / 2.0, "cd {before} -> {cd}");
    let p = svg_psnr(&d, &target);
    assert!(p > MIN_PSNR_DB, "exported SVG PSNR {p}");
    for (s, ts) in d.strokes.iter().zip(&t.strokes) {
        let (w, tw) = (s.mean_full_width(), ts.mean_full_width());
        assert!((w - tw).abs() < 0.25 * tw, "width {w} vs {tw}");
    }
}

#[test]
fn vectorize_from_raster_meets_the_quality_bars() {
    let t = truth();
    let target = render(&t);
    let out = vectorize_default(&target);
    assert_eq!(out.report.mode, Mode::Clean);
    assert!(out.report.fit.total_iterations() > 0);
    let sc = centerline_score(&centerlines(&out.drawing), &centerlines(&t));
    let cd = sc.cd_px.unwrap();
    assert!(cd < MAX_CD_PX, "cd {cd}");
    let ratio = sc.stroke_ratio().unwrap();
    assert!((0.75..=1.5).contains(&ratio), "strokes {ratio}");
    let len = sc.len_diff_pct.unwrap();
    assert!(len < 8.0, "length difference {len} %");
    let p = svg_psnr(&out.drawing, &target);
    assert!(p > MIN_PSNR_DB, "exported SVG PSNR {p}");
    assert!(out.report.psnr > MIN_PSNR_DB, "{:?}", out.report);
}

/// Layouts kept for 4 iterations (`--relayout-every 4`) change the fit (the option reaches
/// it) and still meet the quality bars.
#[test]
fn kept_sample_layouts_still_meet_the_quality_bars() {
    let t = truth();
    let target = render(&t);
    let opts = VectorizeOptions {
        relayout_every: Some(4),
        ..VectorizeOptions::default()
    };
    let out = pipeline::vectorize(&target, &opts, &CpuRenderer::new(), &mut go).expect("vectorize");
    assert_ne!(out.drawing, vectorize_default(&target).drawing);
    let sc = centerline_score(&centerlines(&out.drawing), &centerlines(&t));
    let cd = sc.cd_px.unwrap();
    assert!(cd < MAX_CD_PX, "cd {cd}");
    let ratio = sc.stroke_ratio().unwrap();
    assert!((0.75..=1.5).contains(&ratio), "strokes {ratio}");
    assert!(out.report.psnr > MIN_PSNR_DB, "{:?}", out.report);
}

/// The truth with a texture of streaks along each stroke, on grainy paper. The logits span
/// [-9, 1], so most of the ink is mid-grey: `init::texture_score` 0.54, over its threshold of
/// 0.45 (a span such as [-8, 2] lands just under it).
fn textured_input() -> (Drawing, GrayImage) {
    let mut t = truth();
    for (i, s) in t.strokes.iter_mut().enumerate() {
        let (rows, cols) = (8, 32);
        s.texture = Texture {
            rows,
            cols,
            logits: (0..rows * cols)
                .map(|c| {
                    let h = ((c + 64 * i) as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 40;
                    (h % 1000) as f64 / 1000.0 * 10.0 - 9.0
                })
                .collect(),
            k: 3.0,
            d: 0.0,
        };
    }
    t.paper = 0.96;
    t.ink = 0.08;
    let mut img = render(&t);
    for (i, v) in img.data.iter_mut().enumerate() {
        let h = (i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) >> 40;
        *v = (*v + ((h % 1000) as f32 / 1000.0 - 0.5) * 0.03).clamp(0.0, 1.0);
    }
    (t, img)
}

/// Largest loss of PSNR from our render to resvg's rendering of our SVG on textured input.
const SVG_TEXTURE_LOSS_DB: f64 = 1.2;

#[test]
fn textured_input_is_detected_and_fitted_with_texture() {
    let (t, img) = textured_input();
    assert_eq!(pipeline::detect_mode(&img), Mode::Textured);
    assert_eq!(pipeline::detect_mode(&render(&truth())), Mode::Clean);
    let opts = VectorizeOptions {
        iterations: Some(40),
        ..VectorizeOptions::default()
    };
    let out = pipeline::vectorize(&img, &opts, &CpuRenderer::new(), &mut go).expect("vectorize");
    assert_eq!(out.report.mode, Mode::Textured);
    assert!(out.report.fit.iterations[1] > 0, "{:?}", out.report.fit);
    assert!(out
        .drawing
        .strokes
        .iter()
        .all(|s| s.texture.rows == fit::TEXTURE_ROWS && s.texture.cols == fit::TEXTURE_COLS));
    let sc = centerline_score(&centerlines(&out.drawing), &centerlines(&t));
    assert!(sc.cd_px.unwrap() < 1.0, "{sc:?}");
    assert!(sc.stroke_ratio().unwrap() <= 1.5, "{sc:?}");
    // The levels are fitted: ink and paper move towards 0.08 and 0.96.
    assert!(
        (out.drawing.paper - 0.96).abs() < 0.02,
        "{}",
        out.drawing.paper
    );
    assert!(out.report.psnr > 24.0, "{:?}", out.report);
    // The SVG carries the texture (masks): resvg draws it about as our renderer does.
    // Our renderer's softer rims (fitted density) are cut at the path's edge: about 0.8 dB
    // here, where the fit leaves little other error; 0.1 dB on the benchmark's textured set.
    let svg = svg_psnr(&out.drawing, &img);
    let flat = {
        let opts = export::SvgOptions {
            texture: export::SvgTexture::MeanOpacity,
        };
        let svg = export::to_svg_with(&out.drawing, &opts);
        let img2 = rasterize_svg(svg.as_bytes(), img.width, img.height).expect("rasterize");
        psnr(&img2, &img).expect("psnr")
    };
    assert!(
        svg > out.report.psnr - SVG_TEXTURE_LOSS_DB && svg > flat + 0.8,
        "SVG through resvg {svg:.2} dB (flat textures {flat:.2} dB), our render {:.2} dB",
        out.report.psnr
    );
}

#[test]
fn frozen_values_stay_bit_identical() {
    let t = truth();
    let target = render(&t);
    let mut d = t.clone();
    for s in &mut d.strokes {
        for p in &mut s.points {
            p.x += 0.8;
        }
        s.width[0] *= 1.2;
    }
    d.strokes[0].freeze.stroke = true;
    d.strokes[1].freeze.control_points.insert(0);
    d.strokes[1].freeze.control_points.insert(3);
    d.strokes[2].freeze.width = true;
    let before = d.clone();
    let opts = FitOptions::for_mode(Mode::Clean);
    fit::fit(&mut d, &target, &CpuRenderer::new(), &opts, &mut go).expect("fit");
    let find = |d: &Drawing, id| d.strokes.iter().find(|s| s.id == id).cloned().unwrap();
    let ids: Vec<u64> = before.strokes.iter().map(|s| s.id).collect();
    assert_eq!(find(&d, ids[0]), before.strokes[0], "frozen stroke");
    let (s1, b1) = (find(&d, ids[1]), &before.strokes[1]);
    for i in [0, 3] {
        assert_eq!(s1.points[i].x.to_bits(), b1.points[i].x.to_bits());
        assert_eq!(s1.points[i].y.to_bits(), b1.points[i].y.to_bits());
    }
    assert_ne!(s1.points[1], b1.points[1], "unfrozen points move");
    assert_eq!(
        find(&d, ids[2]).width,
        before.strokes[2].width,
        "frozen width"
    );
    assert_ne!(find(&d, ids[3]).width, before.strokes[3].width);
}

#[test]
fn global_freeze_and_determinism() {
    let target = render(&truth());
    let opts = VectorizeOptions {
        freeze: "width".parse::<GroupFreeze>().unwrap(),
        iterations: Some(15),
        ..VectorizeOptions::default()
    };
    let a = pipeline::vectorize(&target, &opts, &CpuRenderer::new(), &mut go).unwrap();
    let b = pipeline::vectorize(&target, &opts, &CpuRenderer::new(), &mut go).unwrap();
    assert_eq!(export::to_json(&a.drawing), export::to_json(&b.drawing));
    let init = pipeline::vectorize(
        &target,
        &VectorizeOptions {
            iterations: Some(0),
            ..VectorizeOptions::default()
        },
        &CpuRenderer::new(),
        &mut go,
    )
    .unwrap();
    // Widths frozen: the constant-width conversion does not touch them either.
    for (s, i) in a.drawing.strokes.iter().zip(&init.drawing.strokes) {
        if s.id == i.id {
            assert_eq!(s.width, i.width);
        }
    }
    assert!("points,bogus".parse::<GroupFreeze>().is_err());
    assert!("nope".parse::<ModeChoice>().is_err());
}

#[test]
fn cancel_stops_within_one_iteration() {
    let target = render(&truth());
    let mut calls = 0;
    let mut stop_at_3 = |p: &fit::Progress| {
        calls += 1;
        if p.iteration >= 3 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    };
    let out = pipeline::vectorize(
        &target,
        &VectorizeOptions::default(),
        &CpuRenderer::new(),
        &mut stop_at_3,
    )
    .unwrap();
    assert_eq!(out.report.fit.stopped, StopReason::Cancelled);
    assert_eq!(out.report.fit.total_iterations(), 3);
    assert_eq!(calls, 4, "init report + 3 iterations");
    assert!(!out.drawing.strokes.is_empty());
}

#[test]
fn resume_rejects_mismatched_drawings() {
    let target = render(&truth());
    let small = Drawing::new(10, 10);
    let e = pipeline::vectorize(
        &target,
        &VectorizeOptions {
            init: Some(small),
            ..VectorizeOptions::default()
        },
        &CpuRenderer::new(),
        &mut go,
    )
    .unwrap_err();
    assert!(e.to_string().contains("10x10"), "{e}");
    let e = pipeline::vectorize(
        &target,
        &VectorizeOptions {
            init: Some(truth()),
            frozen_strokes: vec![999],
            ..VectorizeOptions::default()
        },
        &CpuRenderer::new(),
        &mut go,
    )
    .unwrap_err();
    assert!(e.to_string().contains("999"), "{e}");
}

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_linesplat"))
}

#[test]
fn cli_vectorize_resume_with_frozen_stroke() {
    let dir = std::env::temp_dir().join(format!("linesplat-fit-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let png = dir.join("in.png");
    std::fs::write(&png, render(&truth()).to_png().unwrap()).unwrap();
    let (svg, json) = (dir.join("a.svg"), dir.join("a.json"));
    let out = bin()
        .args(["vectorize", png.to_str().unwrap(), "-o"])
        .arg(&svg)
        .arg("--json")
        .arg(&json)
        .args(["--iterations", "20"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary = String::from_utf8_lossy(&out.stderr);
    assert!(
        summary.contains("strokes") && summary.contains("PSNR") && summary.contains("iterations"),
        "{summary}"
    );
    let first = export::from_json(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let id = first.strokes[0].id;
    // Resume from the SVG we wrote (its embedded drawing), one stroke frozen.
    let json2 = dir.join("b.json");
    let out = bin()
        .args(["vectorize", png.to_str().unwrap(), "-o"])
        .arg(dir.join("b.svg"))
        .arg("--json")
        .arg(&json2)
        .arg("--init")
        .arg(&svg)
        .args([
            "--freeze-stroke",
            &id.to_string(),
            "--iterations",
            "20",
            "--quiet",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.stderr.is_empty(), "--quiet prints nothing");
    let second = export::from_json(&std::fs::read_to_string(&json2).unwrap()).unwrap();
    let (a, b) = (
        first.strokes.iter().find(|s| s.id == id).unwrap(),
        second.strokes.iter().find(|s| s.id == id).unwrap(),
    );
    assert_eq!(a.points, b.points);
    assert_eq!(a.width, b.width);
    assert!(b.freeze.stroke, "the freeze is recorded in the output");

    // Bad input: a drawing of another size, an unknown stroke, a bad group name.
    let other = dir.join("other.json");
    std::fs::write(&other, export::to_json(&Drawing::new(20, 20))).unwrap();
    for (args, needle) in [
        (vec!["--init", other.to_str().unwrap()], "other.json"),
        (
            vec!["--init", json.to_str().unwrap(), "--freeze-stroke", "9999"],
            "9999",
        ),
        (vec!["--freeze", "colour"], "colour"),
        (vec!["--mode", "sketchy"], "sketchy"),
        (vec!["--svg-texture", "glossy"], "glossy"),
        (vec!["--relayout-every", "0"], "relayout-every"),
        (vec!["--max-pixels", "300000000"], "1..=268435456"),
    ] {
        let out = bin()
            .args(["vectorize", png.to_str().unwrap(), "-o"])
            .arg(dir.join("c.svg"))
            .args(&args)
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    // Outputs that cannot be written are refused before the fit (exit 2), not after it (a
    // failed write is exit 1): a folder that does not exist, for each output, or a folder.
    let missing = dir.join("no-such-folder");
    let svg_in = |p: &std::path::Path| vec!["-o".to_string(), p.display().to_string()];
    let c_svg = svg_in(&dir.join("c.svg"));
    let c = dir.join("c.svg").display().to_string();
    for (args, needle) in [
        (
            svg_in(&missing.join("c.svg")),
            "c.svg: cannot be written: the folder",
        ),
        (svg_in(&dir), ": is a folder, not a file to write"),
        (
            [
                c_svg.clone(),
                vec![
                    "--json".into(),
                    missing.join("c.json").display().to_string(),
                ],
            ]
            .concat(),
            "no-such-folder/c.json: cannot be written: the folder",
        ),
        (
            [
                c_svg,
                vec![
                    "--brush".into(),
                    missing.join("b.png").display().to_string(),
                ],
            ]
            .concat(),
            "no-such-folder/b.png: cannot be written: the folder",
        ),
        // An output over the input (here named by another path to it) or another output.
        (svg_in(&dir.join(".").join("in.png")), "in.png: is also"),
        (
            vec!["-o".into(), c.clone(), "--json".into(), c.clone()],
            "c.svg: is also",
        ),
    ] {
        let out = bin()
            .args(["vectorize", png.to_str().unwrap()])
            .args(&args)
            .args(["--iterations", "20", "--quiet"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
    }
    assert!(
        image::open(&png).is_ok(),
        "the input is still the image it was"
    );
    assert!(
        !missing.exists() && !dir.join("c.svg").exists(),
        "nothing written"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_stroke_left_under_another_at_the_end_of_a_stage_is_dropped() {
    // A short copy lying on the first stroke: no edit round runs within these 8 iterations
    // (edits every 20), so only the stage's closing check can remove it.
    let t = truth();
    let target = render(&t);
    let mut d = t.clone();
    let dup = d.push(curve([(50., 30.), (60., 30.), (70., 30.), (80., 30.)], 3.0));
    let mut opts = FitOptions::for_mode(Mode::Clean);
    opts.geometry_iterations = 8;
    let r = fit::fit(&mut d, &target, &CpuRenderer::new(), &opts, &mut go).expect("fit");
    assert!(d.strokes.iter().all(|s| s.id != dup), "duplicate kept");
    assert_eq!(d.strokes.len(), t.strokes.len());
    assert_eq!(r.pruned, 1, "{r:?}");
    // With edits off (edit_every 0) the drawing keeps every stroke it was given.
    let mut d = t.clone();
    d.push(curve([(50., 30.), (60., 30.), (70., 30.), (80., 30.)], 3.0));
    opts.edit_every = 0;
    fit::fit(&mut d, &target, &CpuRenderer::new(), &opts, &mut go).expect("fit");
    assert_eq!(d.strokes.len(), t.strokes.len() + 1);
}

/// A thick bowl drawn the way a pen plotter font (Hershey's) draws the thick part of a
/// letter: two 2.5 px lines that leave one end together, run up to 3 px apart (a light gap
/// of half a pixel between them) and meet again at the other end.
fn doubled_pen() -> Drawing {
    let mut d = Drawing::new(140, 90);
    d.push(curve(
        [(20., 70.), (50., 20.), (90., 20.), (120., 70.)],
        2.5,
    ));
    d.push(curve(
        [(20., 70.), (50., 24.), (90., 24.), (120., 70.)],
        2.5,
    ));
    d
}

#[test]
fn parallel_pen_lines_are_fitted_as_two_strokes() {
    let t = doubled_pen();
    let target = render(&t);
    let out = vectorize_default(&target);
    let sc = centerline_score(&centerlines(&out.drawing), &centerlines(&t));
    let len = sc.len_diff_pct.unwrap();
    let cd = sc.cd_px.unwrap();
    let p = svg_psnr(&out.drawing, &target);
    // One stroke over both lines leaves about half of their length unaccounted for, far over
    // the bound below; two strokes recover it (see docs/benchmarks.md). Where the lines
    // overlap by more than a quarter of their width near the ends, the image cannot tell them
    // from one line, which bounds the length recovered.
    assert_eq!(out.drawing.strokes.len(), 2, "{:?}", out.drawing.strokes);
    assert!(len < 20.0, "length difference {len} %");
    assert!(cd < MAX_CD_PX, "cd {cd}");
    assert!(p > MIN_PSNR_DB, "exported SVG PSNR {p}");
}
