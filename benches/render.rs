//! Renderer benchmarks: forward and forward+backward of the fast CPU path on line-art-like
//! drawings (512 px / 100 strokes, 1024 px / 300 strokes, widths 1-10 px), wide long strokes
//! (1024 px / 24 strokes 200-400 px long, widths 8-16 px: what the fitting bench hits), time
//! against stroke count, and time against canvas size at fixed ink. Each case prints its
//! Gaussian count. Run: `cargo bench --bench render`.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use kurbo::Point;
use linesplat::core::render::cpu::CpuRenderer;
use linesplat::core::render::{GrayImage, Renderer};
use linesplat::core::stroke::{Drawing, Stroke};
use rand::{Rng, SeedableRng};

/// Strokes shaped like line art: smooth 2-4 segment curves 40-160 px long (scaled with the
/// region), widths 1-10 px,
/// inside a `region`-px square at the top left of a `canvas`-px canvas.
fn line_art(canvas: u32, region: f64, strokes: usize, seed: u64) -> Drawing {
    line_art_with(canvas, region, strokes, seed, 40.0..160.0, 1.0..10.0)
}

/// [`line_art`] with the length (at 512 px, scaled with the region) and width ranges given.
fn line_art_with(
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
    linesplat::core::splat::expand(d).gaussians.len()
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
