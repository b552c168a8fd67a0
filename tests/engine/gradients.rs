//! Finite-difference checks of the reference renderer's gradients, one per parameter kind,
//! and the fast path held to the reference.

use kurbo::Point;
use linesplat::engine::render::cpu::{CpuRenderer, ReferenceRenderer};
use linesplat::engine::render::{GrayImage, KeptLayout, Renderer};
use linesplat::engine::splat;
use linesplat::engine::stroke::{Drawing, Stroke, Texture};

/// Central-difference step for f64 finite differences.
const FD_STEP: f64 = 1e-6;
/// Relative tolerance between analytic and finite-difference derivatives.
const FD_RTOL: f64 = 2e-4;
/// Absolute tolerance, as a fraction of the largest derivative of the same kind.
const FD_ATOL_REL: f64 = 1e-4;

fn test_drawing() -> Drawing {
    let mut d = Drawing::new(48, 40);
    d.ink = 0.08;
    d.paper = 0.93;
    d.density = 1.07;
    // Two-segment curved stroke, quadratic width, 4x6 texture. Its half-width (about 2 px)
    // makes a split band (profile::Band), whose rows' texture coordinate moves with the width.
    let mut s = Stroke::new(
        0,
        vec![
            Point::new(6.3, 30.2),
            Point::new(10.1, 8.7),
            Point::new(20.4, 6.9),
            Point::new(24.2, 18.1),
            Point::new(27.6, 28.3),
            Point::new(36.9, 31.7),
            Point::new(41.2, 12.4),
        ],
        4.0,
    );
    s.width = vec![1.9, 0.7, -0.9];
    let logits: Vec<f64> = (0..24)
        .map(|i| 1.5 + ((i * 7 % 11) as f64 - 5.0) * 0.3)
        .collect();
    s.texture = Texture {
        rows: 4,
        cols: 6,
        logits,
        k: 1.7,
        d: 0.23,
    };
    d.push(s);
    // A straight thin stroke crossing it, constant width.
    d.push(Stroke::new(
        0,
        vec![
            Point::new(4.2, 6.1),
            Point::new(15.0, 14.4),
            Point::new(28.8, 22.1),
            Point::new(43.3, 33.6),
        ],
        1.6,
    ));
    // A closed loop.
    let mut c = Stroke::new(
        0,
        vec![
            Point::new(30.0, 5.0),
            Point::new(38.0, 3.0),
            Point::new(40.0, 11.0),
            Point::new(33.0, 12.0),
            Point::new(27.0, 13.0),
            Point::new(24.0, 7.0),
            Point::new(30.0, 5.0),
        ],
        2.4,
    );
    c.closed = true;
    d.push(c);
    // A wide curved stroke with a one-cell texture: its band is split into pixel-scale edge
    // rows and coarser interior rows (profile::Band), with a width that varies along it.
    let mut w = Stroke::new(
        0,
        vec![
            Point::new(8.4, 20.3),
            Point::new(16.0, 34.1),
            Point::new(30.2, 36.8),
            Point::new(40.6, 24.9),
        ],
        7.0,
    );
    w.width = vec![2.9, 1.4, -0.8];
    w.texture.logits = vec![1.3];
    d.push(w);
    d
}

fn target(d: &Drawing) -> Vec<f64> {
    (0..d.width * d.height)
        .map(|i| {
            let x = (i % d.width) as f64;
            let y = (i / d.width) as f64;
            0.5 + 0.4 * (0.37 * x + 0.21 * y).sin() * (0.11 * x - 0.29 * y).cos()
        })
        .collect()
}

/// Checks `analytic` against central differences of `set` on `drawing`.
fn check(name: &str, params: &[(String, f64, f64)]) {
    let scale = params
        .iter()
        .map(|p| p.1.abs().max(p.2.abs()))
        .fold(0.0, f64::max);
    assert!(scale > 0.0, "{name}: every derivative is zero");
    let mut bad = Vec::new();
    for (label, fd, an) in params {
        let tol = FD_ATOL_REL * scale + FD_RTOL * fd.abs().max(an.abs());
        if (fd - an).abs() > tol {
            bad.push(format!("{label}: fd {fd:.6e} analytic {an:.6e}"));
        }
    }
    assert!(bad.is_empty(), "{name}:\n{}", bad.join("\n"));
}

/// Central difference of the loss on the sample layout of `d` (sample positions are held fixed
/// within an iteration, so that is the function the gradient is of).
fn fd(d: &Drawing, tg: &[f64], mut set: impl FnMut(&mut Drawing, f64)) -> f64 {
    let r = ReferenceRenderer;
    let layout = splat::expand(d);
    let mut p = d.clone();
    set(&mut p, FD_STEP);
    let lp = r.loss_f64_on_layout(&p, tg, &layout);
    let mut m = d.clone();
    set(&mut m, -FD_STEP);
    let lm = r.loss_f64_on_layout(&m, tg, &layout);
    (lp - lm) / (2.0 * FD_STEP)
}

#[test]
fn control_point_gradients_match_finite_differences() {
    let d = test_drawing();
    let tg = target(&d);
    let g = ReferenceRenderer.loss_grad_f64(&d, &tg).grad;
    let mut rows = Vec::new();
    for (si, s) in d.strokes.iter().enumerate() {
        for pi in 0..s.points.len() {
            for axis in 0..2 {
                let v = fd(&d, &tg, |dr, e| {
                    let p = &mut dr.strokes[si].points[pi];
                    if axis == 0 {
                        p.x += e
                    } else {
                        p.y += e
                    }
                });
                let an = if axis == 0 {
                    g.strokes[si].points[pi].x
                } else {
                    g.strokes[si].points[pi].y
                };
                rows.push((format!("stroke {si} point {pi} axis {axis}"), v, an));
            }
        }
    }
    check("points", &rows);
}

#[test]
fn width_gradients_match_finite_differences() {
    let d = test_drawing();
    let tg = target(&d);
    let g = ReferenceRenderer.loss_grad_f64(&d, &tg).grad;
    let mut rows = Vec::new();
    for (si, s) in d.strokes.iter().enumerate() {
        for k in 0..s.width.len() {
            let v = fd(&d, &tg, |dr, e| dr.strokes[si].width[k] += e);
            rows.push((format!("stroke {si} a{k}"), v, g.strokes[si].width[k]));
        }
    }
    check("width", &rows);
}

#[test]
fn texture_gradients_match_finite_differences() {
    let d = test_drawing();
    let tg = target(&d);
    let g = ReferenceRenderer.loss_grad_f64(&d, &tg).grad;
    let mut rows = Vec::new();
    for c in 0..d.strokes[0].texture.logits.len() {
        let v = fd(&d, &tg, |dr, e| dr.strokes[0].texture.logits[c] += e);
        rows.push((format!("logit {c}"), v, g.strokes[0].logits[c]));
    }
    // The split wide stroke's one-cell texture.
    let v = fd(&d, &tg, |dr, e| dr.strokes[3].texture.logits[0] += e);
    rows.push(("stroke 3 logit 0".into(), v, g.strokes[3].logits[0]));
    check("texture logits", &rows);
    let v = fd(&d, &tg, |dr, e| dr.strokes[0].texture.k += e);
    let w = fd(&d, &tg, |dr, e| dr.strokes[0].texture.d += e);
    check(
        "texture k, d",
        &[
            ("k".into(), v, g.strokes[0].k),
            ("d".into(), w, g.strokes[0].d),
        ],
    );
}

#[test]
fn drawing_level_gradients_match_finite_differences() {
    let d = test_drawing();
    let tg = target(&d);
    let g = ReferenceRenderer.loss_grad_f64(&d, &tg).grad;
    let rows = vec![
        (
            "density".to_string(),
            fd(&d, &tg, |dr, e| dr.density += e),
            g.density,
        ),
        ("ink".to_string(), fd(&d, &tg, |dr, e| dr.ink += e), g.ink),
        (
            "paper".to_string(),
            fd(&d, &tg, |dr, e| dr.paper += e),
            g.paper,
        ),
    ];
    for r in &rows {
        check(&r.0.clone(), std::slice::from_ref(r));
    }
}

/// Fast path vs reference: image within this absolute grey difference per pixel.
const FAST_IMAGE_TOL: f32 = 2e-4;
/// Fast path vs reference: gradient within this fraction of the largest gradient of its kind.
const FAST_GRAD_TOL: f64 = 2e-3;

#[test]
fn fast_path_matches_reference() {
    assert_fast_matches_reference(&test_drawing());
}

/// A drawing big enough that the fast path bins its Gaussians in several parallel chunks
/// (more than 4096 Gaussians) over many bands of rows, with strokes crossing band edges.
fn many_chunk_drawing() -> Drawing {
    let mut d = Drawing::new(160, 240);
    for i in 0..14 {
        let x = 8.0 + 10.5 * i as f64;
        let wobble = if i % 2 == 0 { 9.0 } else { -7.0 };
        let mut s = Stroke::new(
            0,
            vec![
                Point::new(x, 6.0 + i as f64),
                Point::new(x + wobble, 80.0),
                Point::new(x - wobble, 160.0),
                Point::new(x + 0.5 * wobble, 232.0 - i as f64),
            ],
            1.2 + 0.6 * (i % 7) as f64,
        );
        if i % 3 == 0 {
            s.width = vec![1.0 + 0.3 * (i % 5) as f64, 0.8, -0.6];
        }
        d.push(s);
    }
    d
}

#[test]
fn fast_path_matches_reference_over_many_chunks_and_any_thread_count() {
    let d = many_chunk_drawing();
    let n = splat::expand(&d).gaussians.len();
    assert!(n > 3 * 4096, "only {n} Gaussians: one binning chunk");
    assert_fast_matches_reference(&d);
    // The binning and the reduction of the partials are parallel over chunks: the result
    // must not depend on how many threads run them.
    let tgi = target_image(&d);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| CpuRenderer::new().loss_grad(&d, &tgi).unwrap())
    };
    let (one, three) = (run(1), run(3));
    assert_eq!(one.loss.to_bits(), three.loss.to_bits());
    assert_eq!(one.grad, three.grad);
}

/// A tall canvas whose ink lies in its top rows: most bands of the fast path hold no Gaussian
/// and are scored from the target alone.
fn mostly_paper_drawing() -> Drawing {
    let mut d = test_drawing();
    d.height = 200;
    d
}

#[test]
fn fast_path_matches_reference_on_bands_of_paper_and_a_reused_workspace() {
    let d = mostly_paper_drawing();
    // The target has grey in the empty bands too, so they add to the loss and to the paper
    // level's gradient.
    let mut tgi = target_image(&d);
    for (i, v) in tgi.data.iter_mut().enumerate().skip(64 * 48) {
        *v -= 0.05 * ((i % 7) as f32 / 7.0);
    }
    let fast = CpuRenderer::new();
    let fresh = fast.loss_grad(&d, &tgi).unwrap();
    let reference = ReferenceRenderer.loss_grad(&d, &tgi).unwrap();
    assert!(
        (reference.loss - fresh.loss).abs() < 1e-6 * reference.loss,
        "loss {} against {}",
        fresh.loss,
        reference.loss
    );
    let paper = reference.grad.paper;
    assert!(paper.abs() > 1e-4, "the empty bands pull the paper level");
    assert!((fresh.grad.paper - paper).abs() <= FAST_GRAD_TOL * paper.abs());
    // The same workspace after a drawing with ink everywhere: the rows the empty bands leave
    // unwritten hold that drawing's values, which must not leak into this one.
    let mut full = many_chunk_drawing();
    full.width = d.width;
    full.height = d.height;
    let _ = fast.loss_grad(&full, &target_image(&full)).unwrap();
    let again = fast.loss_grad(&d, &tgi).unwrap();
    assert_eq!(fresh.loss.to_bits(), again.loss.to_bits());
    assert_eq!(fresh.grad, again.grad);
    let image = fast.render(&d).unwrap();
    assert_eq!(image.data, CpuRenderer::new().render(&d).unwrap().data);
}

fn target_image(d: &Drawing) -> GrayImage {
    GrayImage {
        width: d.width,
        height: d.height,
        data: target(d).iter().map(|&v| v as f32).collect(),
    }
}

/// The fast renderer's image and gradients on `d` against the reference renderer's.
fn assert_fast_matches_reference(d: &Drawing) {
    let tgi = target_image(d);
    let fast = CpuRenderer::new();
    let a = ReferenceRenderer.render(d).unwrap();
    let b = fast.render(d).unwrap();
    let worst = a
        .data
        .iter()
        .zip(&b.data)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max);
    assert!(worst < FAST_IMAGE_TOL, "image differs by {worst}");
    let ga = ReferenceRenderer.loss_grad(d, &tgi).unwrap();
    let gb = fast.loss_grad(d, &tgi).unwrap();
    assert!((ga.loss - gb.loss).abs() < 1e-6 * ga.loss.max(1e-3));
    let flat = |g: &linesplat::engine::splat::DrawingGrad| {
        let mut pts = Vec::new();
        let mut wid = Vec::new();
        let mut tex = Vec::new();
        for s in &g.strokes {
            for p in &s.points {
                pts.extend([p.x, p.y]);
            }
            wid.extend(&s.width);
            tex.extend(&s.logits);
            tex.extend([s.k, s.d]);
        }
        vec![pts, wid, tex, vec![g.ink, g.paper, g.density]]
    };
    for (kind, (xa, xb)) in ["points", "width", "texture", "levels"]
        .iter()
        .zip(flat(&ga.grad).into_iter().zip(flat(&gb.grad)))
    {
        let scale = xa.iter().map(|v| v.abs()).fold(0.0, f64::max);
        for (i, (u, v)) in xa.iter().zip(&xb).enumerate() {
            assert!(
                (u - v).abs() <= FAST_GRAD_TOL * scale,
                "{kind}[{i}]: reference {u:e} fast {v:e} (scale {scale:e})"
            );
        }
    }
}

/// On a kept layout ([`KeptLayout`]) the fast renderer differentiates the loss of the kept
/// samples (followed to the moved strokes) evaluated at the new parameters (the reference's
/// `loss_f64_on_layout`), not of a fresh layout, until the layout's uses are spent; its first
/// use is `loss_grad` itself.
#[test]
fn kept_layout_losses_and_gradients_are_those_of_the_kept_samples() {
    let d0 = test_drawing();
    let tg = target(&d0);
    let tgi = target_image(&d0);
    let fast = CpuRenderer::new();
    let mut kept = KeptLayout::new(2);
    let first = fast.loss_grad_kept(&d0, &tgi, &mut kept).unwrap();
    let plain = fast.loss_grad(&d0, &tgi).unwrap();
    assert_eq!(first.loss, plain.loss);
    assert_eq!(first.grad, plain.grad);
    // Every control point 4 % further from the canvas' corner: strokes 4 % longer.
    let mut d1 = d0.clone();
    for s in &mut d1.strokes {
        for p in &mut s.points {
            *p = Point::new(p.x * 1.04, p.y * 1.04);
        }
    }
    // The layout of d0, kept and followed to d1 (its samples at their arc lengths on d1).
    let mut layout0 = splat::Splats::default();
    splat::expand_kept_into(&d0, &mut layout0, 2);
    splat::expand_kept_into(&d1, &mut layout0, 2);
    let on_kept = ReferenceRenderer.loss_f64_on_layout(&d1, &tg, &layout0);
    let on_fresh = ReferenceRenderer.loss_f64(&d1, &tg);
    assert!(
        (on_kept - on_fresh).abs() > 1e-3 * on_fresh,
        "the test must tell the layouts apart: {on_kept} vs {on_fresh}"
    );
    let second = fast.loss_grad_kept(&d1, &tgi, &mut kept).unwrap();
    assert!(
        (second.loss - on_kept).abs() < 1e-5 * on_kept,
        "loss on the kept layout {} vs reference {on_kept}",
        second.loss
    );
    // A control point's derivative, by central differences on the kept layout.
    let (si, pi) = (0, 1);
    let at = |e: f64| {
        let mut p = d1.clone();
        p.strokes[si].points[pi].x += e;
        ReferenceRenderer.loss_f64_on_layout(&p, &tg, &layout0)
    };
    let fd = (at(FD_STEP) - at(-FD_STEP)) / (2.0 * FD_STEP);
    let an = second.grad.strokes[si].points[pi].x;
    assert!(
        (an - fd).abs() <= 1e-3 * fd.abs().max(1e-6),
        "d loss / d x: kept layout {an}, finite differences {fd}"
    );
    // Its uses spent, the layout is fresh again.
    let third = fast.loss_grad_kept(&d1, &tgi, &mut kept).unwrap();
    let plain1 = fast.loss_grad(&d1, &tgi).unwrap();
    assert_eq!(third.loss, plain1.loss);
    assert_eq!(third.grad, plain1.grad);
}

/// At unchanged parameters a kept layout is the fresh one: every use gives `loss_grad`'s
/// result, bit for bit.
#[test]
fn a_kept_layout_at_unchanged_parameters_gives_the_fresh_result_on_every_use() {
    let d = test_drawing();
    let tgi = target_image(&d);
    let fast = CpuRenderer::new();
    let plain = fast.loss_grad(&d, &tgi).unwrap();
    let mut kept = KeptLayout::new(4);
    for i in 0..9 {
        let k = fast.loss_grad_kept(&d, &tgi, &mut kept).unwrap();
        assert_eq!(k.loss, plain.loss, "use {i}");
        assert_eq!(k.grad, plain.grad, "use {i}");
    }
}
