//! Whole fits on the device: short and chained fits end where the CPU fit ends, and the CLI's
//! `--backend` flag.

use super::{gpu, FIT_CD_TOL};
use kurbo::Point;
use linesplat::engine::metrics::{centerline_score, centerlines};
use linesplat::engine::pipeline::{self, VectorizeOptions};
use linesplat::engine::render::cpu::CpuRenderer;
use linesplat::engine::render::gpu::GpuRenderer;
use linesplat::engine::render::Renderer;
use linesplat::engine::stroke::{Drawing, Stroke};
use std::ops::ControlFlow;

/// Three small synthetic drawings (rendered by the CPU renderer) as fit targets.
fn fit_cases() -> Vec<Drawing> {
    let curve = |p: [(f64, f64); 4], w: f64| {
        Stroke::new(0, p.iter().map(|&(x, y)| Point::new(x, y)).collect(), w)
    };
    let mut a = Drawing::new(72, 72);
    a.push(curve([(8., 14.), (28., 14.), (46., 14.), (64., 14.)], 3.0));
    a.push(curve([(12., 64.), (22., 44.), (34., 30.), (48., 20.)], 2.5));
    let mut b = Drawing::new(80, 64);
    b.push(curve([(8., 52.), (24., 12.), (56., 12.), (72., 52.)], 4.0));
    let mut c = Drawing::new(64, 80);
    c.push(curve([(10., 10.), (54., 18.), (10., 40.), (54., 70.)], 3.0));
    c.push(curve([(40., 8.), (44., 30.), (20., 50.), (30., 74.)], 2.0));
    vec![a, b, c]
}

#[test]
fn short_fits_match_the_cpu_fit() {
    let Some(g) = gpu() else { return };
    fits_match(
        &g,
        &VectorizeOptions {
            iterations: Some(120),
            ..VectorizeOptions::default()
        },
    );
}

/// With layouts kept for 4 iterations the GPU fit runs them as chains on the device
/// (`Renderer::fit_chain`), and ends where the CPU fit with the same option ends.
#[test]
fn chained_fits_match_the_cpu_fit() {
    use std::sync::atomic::Ordering::Relaxed;
    let Some(g) = gpu() else { return };
    let (chains, iterations) = (&g.stats().chains, &g.stats().chained_iterations);
    let (c0, i0) = (chains.load(Relaxed), iterations.load(Relaxed));
    fits_match(
        &g,
        &VectorizeOptions {
            iterations: Some(120),
            relayout_every: Some(4),
            ..VectorizeOptions::default()
        },
    );
    let (c, i) = (chains.load(Relaxed) - c0, iterations.load(Relaxed) - i0);
    assert!(c > 10, "{c} chains");
    assert!(i >= 3 * c, "{i} iterations in {c} chains");
}

/// The fits of `fit_cases` on the CPU and on `g` end with the same strokes, at centerline
/// Chamfer distances within FIT_CD_TOL.
fn fits_match(g: &GpuRenderer, opts: &VectorizeOptions) {
    let cpu = CpuRenderer::new();
    let mut go = |_: &linesplat::engine::fit::Progress| ControlFlow::Continue(());
    for (i, truth) in fit_cases().into_iter().enumerate() {
        let target = cpu.render(&truth).unwrap();
        let a = pipeline::vectorize(&target, opts, &cpu, &mut go).expect("cpu fit");
        let b = pipeline::vectorize(&target, opts, g, &mut go).expect("gpu fit");
        let cd = |d: &Drawing| {
            centerline_score(&centerlines(d), &centerlines(&truth))
                .cd_px
                .expect("cd")
        };
        let (ca, cb) = (cd(&a.drawing), cd(&b.drawing));
        eprintln!("drawing {i}: CD cpu {ca:.4} px, gpu {cb:.4} px");
        assert_eq!(
            a.drawing.strokes.len(),
            b.drawing.strokes.len(),
            "drawing {i}: stroke counts"
        );
        assert!(
            (ca - cb).abs() < FIT_CD_TOL,
            "drawing {i}: CD cpu {ca} px, gpu {cb} px"
        );
        assert!(b.report.fit.total_iterations() > 0);
    }
}

/// `linesplat vectorize --backend ..`: the summary names the backend; a bad value is exit 2.
#[cfg(feature = "cli")]
#[test]
fn cli_backend_flag() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("in.png");
    let truth = &fit_cases()[1];
    let img = CpuRenderer::new().render(truth).unwrap();
    std::fs::write(&png, img.to_png().unwrap()).unwrap();
    let run = |backend: &str| {
        std::process::Command::new(env!("CARGO_BIN_EXE_linesplat"))
            .args(["vectorize", "--iterations", "5", "--backend", backend, "-o"])
            .arg(dir.path().join(format!("{backend}.svg")))
            .arg(&png)
            .output()
            .unwrap()
    };
    let bad = run("vulkan");
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("auto, gpu or cpu"));
    let cpu = run("cpu");
    assert!(cpu.status.success());
    let err = String::from_utf8_lossy(&cpu.stderr);
    assert!(
        err.contains("backend cpu") && err.trim_end().ends_with(", cpu"),
        "{err}"
    );
    if gpu().is_some() {
        let g = run("gpu");
        let err = String::from_utf8_lossy(&g.stderr);
        assert!(g.status.success(), "{err}");
        assert!(
            err.contains("backend gpu (adapter") && err.trim_end().ends_with(", gpu"),
            "{err}"
        );
    }
}
