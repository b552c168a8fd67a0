//! Renderer benchmarks: forward and forward+backward of the fast CPU path on line-art-like
//! drawings (512 px / 100 strokes, 1024 px / 300 strokes, widths 1-10 px), wide long strokes
//! (1024 px / 24 strokes 200-400 px long, widths 8-16 px: what the fitting bench hits), time
//! against stroke count, and time against canvas size at fixed ink. Each case prints its
//! Gaussian count. Run: `cargo bench --bench render`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
#[path = "common/line_art.rs"]
mod line_art;

use line_art::{line_art, line_art_with};
use linesplat::engine::render::cpu::CpuRenderer;
use linesplat::engine::render::{GrayImage, Renderer};
use linesplat::engine::stroke::Drawing;

fn target_for(d: &Drawing) -> GrayImage {
    // A slightly shifted copy of the drawing, so the gradient is not zero.
    let mut t = d.clone();
    for s in &mut t.strokes {
        for p in &mut s.points {
            p.x += 0.7;
        }
    }
    CpuRenderer::new().render(&t).unwrap()
}

fn gaussians(d: &Drawing) -> usize {
    linesplat::engine::splat::expand(d).gaussians.len()
}

fn bench_sizes(c: &mut Criterion) {
    let r = CpuRenderer::new();
    let mut g = c.benchmark_group("render");
    let cases = [
        ("", line_art(512, 512.0, 100, 7)),
        ("", line_art(1024, 1024.0, 300, 7)),
        (
            "_wide",
            line_art_with(1024, 1024.0, 24, 7, 100.0..200.0, 8.0..16.0),
        ),
    ];
    for (tag, d) in &cases {
        let t = target_for(d);
        let label = format!("{}px_{}strokes{tag}", d.width, d.strokes.len());
        eprintln!("{label}: {} Gaussians", gaussians(d));
        g.bench_function(BenchmarkId::new("forward", &label), |b| {
            b.iter(|| r.render(d).unwrap())
        });
        g.bench_function(BenchmarkId::new("forward_backward", &label), |b| {
            b.iter(|| r.loss_grad(d, &t).unwrap())
        });
    }
    g.finish();
}

fn bench_scaling(c: &mut Criterion) {
    let r = CpuRenderer::new();
    let mut g = c.benchmark_group("strokes_512px");
    for &n in &[25usize, 50, 100, 200, 400] {
        let d = line_art(512, 512.0, n, 11);
        let t = target_for(&d);
        eprintln!("strokes_512px/{n}: {} Gaussians", gaussians(&d));
        g.bench_function(BenchmarkId::new("forward_backward", n), |b| {
            b.iter(|| r.loss_grad(&d, &t).unwrap())
        });
    }
    g.finish();
    let mut g = c.benchmark_group("canvas_fixed_ink");
    for &size in &[256u32, 512, 1024, 2048] {
        let d = line_art(size, 256.0, 50, 13);
        let t = target_for(&d);
        eprintln!("canvas_fixed_ink/{size}: {} Gaussians", gaussians(&d));
        g.bench_function(BenchmarkId::new("forward_backward", size), |b| {
            b.iter(|| r.loss_grad(&d, &t).unwrap())
        });
    }
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30).measurement_time(std::time::Duration::from_secs(3));
    targets = bench_sizes, bench_scaling
}
criterion_main!(benches);
