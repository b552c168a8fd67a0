//! Forward images and gradients (by a random cotangent) against the f64 reference renderer,
//! on fresh and on kept sample layouts.

use super::{
    flat, gpu, noise, noisy_target, shapes_drawing, test_drawing, COTANGENT_RTOL, GRAD_RTOL,
    IMAGE_TOL, LOSS_RTOL,
};
use kurbo::Point;
use linesplat::engine::render::cpu::ReferenceRenderer;
use linesplat::engine::render::{KeptLayout, Renderer};

#[test]
fn forward_matches_reference() {
    let Some(g) = gpu() else { return };
    for (w, h) in [(48, 40), (67, 33), (130, 97)] {
        let d = test_drawing(w, h);
        let a = ReferenceRenderer.render(&d).unwrap();
        let b = g.render(&d).unwrap();
        assert_eq!((b.width, b.height), (w, h));
        let worst = a
            .data
            .iter()
            .zip(&b.data)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f32::max);
        assert!(worst < IMAGE_TOL, "{w}x{h}: image differs by {worst}");
        // It drew something: the test would pass on a blank image otherwise.
        assert!(a.data.iter().any(|&v| v < 0.5));
    }
}

#[test]
fn gradients_match_reference_by_random_cotangent() {
    let Some(g) = gpu() else { return };
    let cases = [test_drawing(48, 40), test_drawing(93, 71), shapes_drawing()];
    for (k, d) in cases.into_iter().enumerate() {
        assert!(d.validate().is_ok(), "case {k}");
        let (w, h) = (d.width, d.height);
        // Target = image - v: the cotangent of the image is 2v/n on both backends.
        let target = noisy_target(&d, 7 + k as u64);
        let a = ReferenceRenderer.loss_grad(&d, &target).unwrap();
        let b = g.loss_grad(&d, &target).unwrap();
        assert!(
            (a.loss - b.loss).abs() <= LOSS_RTOL * a.loss,
            "loss {} vs {}",
            a.loss,
            b.loss
        );
        let (fa, fb) = (flat(&a.grad), flat(&b.grad));
        let all_a: Vec<f64> = fa.iter().flatten().copied().collect();
        let all_b: Vec<f64> = fb.iter().flatten().copied().collect();
        let wv = noise(99 + k as u64, all_a.len());
        let dot = |x: &[f64]| x.iter().zip(&wv).map(|(p, q)| p * q).sum::<f64>();
        let norm = |x: &[f64]| x.iter().map(|p| p * p).sum::<f64>().sqrt();
        let (da, db) = (dot(&all_a), dot(&all_b));
        let scale = norm(&all_a) * norm(&wv);
        assert!(scale > 0.0);
        assert!(
            (da - db).abs() <= COTANGENT_RTOL * scale,
            "<w, J^T v>: reference {da}, gpu {db} (scale {scale})"
        );
        for (kind, (xa, xb)) in ["points", "widths", "texture", "levels"]
            .iter()
            .zip(fa.iter().zip(&fb))
        {
            let diff: Vec<f64> = xa.iter().zip(xb).map(|(p, q)| p - q).collect();
            let rel = norm(&diff) / norm(xa).max(1e-30);
            assert!(rel < GRAD_RTOL, "{w}x{h} {kind}: relative difference {rel}");
        }
    }
}

/// On a kept sample layout the device's loss and gradients are those of the reference on
/// the same kept samples, followed to the moved strokes (and not of a fresh layout).
#[test]
fn kept_layouts_match_the_reference_on_the_kept_samples() {
    let Some(g) = gpu() else { return };
    for d0 in [test_drawing(93, 71), shapes_drawing()] {
        let (w, h) = (d0.width, d0.height);
        let target = noisy_target(&d0, 5);
        // Every control point 4 % further from the canvas' centre: strokes 4 % longer.
        let mut d1 = d0.clone();
        let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
        for s in &mut d1.strokes {
            for p in &mut s.points {
                *p = Point::new(cx + (p.x - cx) * 1.04, cy + (p.y - cy) * 1.04);
            }
        }
        let mut kept = KeptLayout::new(2);
        g.loss_grad_kept(&d0, &target, &mut kept).unwrap();
        let b = g.loss_grad_kept(&d1, &target, &mut kept).unwrap();
        let t64: Vec<f64> = target.data.iter().map(|&x| x as f64).collect();
        // The layout of d0, kept and followed to d1 (its samples moved to their arc lengths
        // on d1, the counts of d0).
        let mut layout0 = linesplat::engine::splat::Splats::default();
        linesplat::engine::splat::expand_kept_into(&d0, &mut layout0, 2);
        linesplat::engine::splat::expand_kept_into(&d1, &mut layout0, 2);
        let on_kept = ReferenceRenderer.loss_f64_on_layout(&d1, &t64, &layout0);
        let fresh = ReferenceRenderer.loss_f64(&d1, &t64);
        assert!(
            (on_kept - fresh).abs() > 20.0 * LOSS_RTOL * fresh,
            "{w}x{h}: the layouts must differ: {on_kept} vs {fresh}"
        );
        assert!(
            (b.loss - on_kept).abs() <= LOSS_RTOL * on_kept,
            "{w}x{h}: loss on the kept layout {} vs reference {on_kept}",
            b.loss
        );
        let a = ReferenceRenderer.loss_grad_f64_on_layout(&d1, &t64, &layout0);
        let norm = |x: &[f64]| x.iter().map(|p| p * p).sum::<f64>().sqrt();
        for (kind, (xa, xb)) in ["points", "widths", "texture", "levels"]
            .iter()
            .zip(flat(&a.grad).iter().zip(&flat(&b.grad)))
        {
            let diff: Vec<f64> = xa.iter().zip(xb).map(|(p, q)| p - q).collect();
            let rel = norm(&diff) / norm(xa).max(1e-30);
            assert!(rel < GRAD_RTOL, "{w}x{h} {kind}: relative difference {rel}");
        }
    }
}
