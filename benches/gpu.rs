//! GPU vs CPU bench (bench binary, `cargo bench --bench gpu`): ms per iteration (loss +
//! gradient: expansion, forward, backward, adjoint) at 512 px / 100 strokes, and the batched
//! throughput with 1, 4 and 16 concurrent jobs (one thread each, as the service's workers),
//! in iterations per second in total; for the GPU rows also the bytes moved per iteration
//! and how the scheduler's time per submission splits between writing the upload into
//! staging memory, waiting for the device (kernels and transfers) and copying the read-back
//! out of mapped memory. Prints one Markdown table; then a second, of fitting iterations
//! (loss, gradient and the Adam step) run one call at a time (the backend's
//! `loss_grad_kept`, the CPU's Adam) against chains of iterations on the device
//! (`Renderer::fit_chain`: one submission and one read-back per chain, the layout kept for
//! it; concurrent jobs' chains share a submission).
//!
//! Knobs (environment): `LINESPLAT_BENCH_SIZE` (canvas side, 512), `LINESPLAT_BENCH_STROKES`
//! (100), `LINESPLAT_BENCH_ITERS` (iterations per job per measurement, 10),
//! `LINESPLAT_BENCH_JOBS` (comma list, `1,4,16`), `LINESPLAT_BENCH_CPU` (`0` skips the CPU rows),
//! `LINESPLAT_BENCH_CHAIN` (iterations per chain, and per job in the second table, 8; `0`
//! or `1` skips that table), `LINESPLAT_BENCH_CHAIN_JOBS` (its concurrent jobs, `1,4`; at
//! most the largest of `LINESPLAT_BENCH_JOBS`).

use kurbo::Point;
use linesplat::engine::optim::{Adam, Groups, LearningRates};
use linesplat::engine::render::cpu::CpuRenderer;
use linesplat::engine::render::gpu::GpuRenderer;
use linesplat::engine::render::{GrayImage, KeptLayout, Renderer};
use linesplat::engine::stroke::{Drawing, Stroke};
use std::time::Instant;

fn env<T: std::str::FromStr>(k: &str, default: T) -> T {
    std::env::var(k)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// `n` strokes of widths 1.5-6 px on a `side` canvas, placed by a fixed LCG (seeded per job).
fn drawing(side: u32, n: usize, seed: u64) -> Drawing {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut rnd = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let f = side as f64;
    let mut d = Drawing::new(side, side);
    for _ in 0..n {
        let (x, y) = (rnd() * f, rnd() * f);
        let pts: Vec<Point> = (0..4)
            .map(|k| {
                let t = k as f64 / 3.0;
                Point::new(
                    (x + (rnd() - 0.5) * 0.3 * f * t).clamp(0.0, f),
                    (y + (rnd() - 0.5) * 0.3 * f * t).clamp(0.0, f),
                )
            })
            .collect();
        d.push(Stroke::new(0, pts, 1.5 + 4.5 * rnd()));
    }
    d
}

/// Wall time per iteration (ms) and total iterations/s of `jobs` threads each running
/// `iters` loss+gradient calls on its own drawing.
fn run(r: &dyn Renderer, cases: &[(Drawing, GrayImage)], iters: usize) -> (f64, f64) {
    // Warm-up (pipelines, buffers grown to size).
    std::thread::scope(|s| {
        for (d, t) in cases {
            s.spawn(move || r.loss_grad(d, t).expect("loss_grad"));
        }
    });
    let start = Instant::now();
    std::thread::scope(|s| {
        for (d, t) in cases {
            s.spawn(move || {
                for _ in 0..iters {
                    r.loss_grad(d, t).expect("loss_grad");
                }
            });
        }
    });
    let secs = start.elapsed().as_secs_f64();
    let total = (cases.len() * iters) as f64;
    (secs * 1e3 / iters as f64, total / secs)
}

fn main() {
    let side: u32 = env("LINESPLAT_BENCH_SIZE", 512);
    let strokes: usize = env("LINESPLAT_BENCH_STROKES", 100);
    let iters: usize = env("LINESPLAT_BENCH_ITERS", 10);
    let with_cpu = env("LINESPLAT_BENCH_CPU", 1u32) != 0;
    let jobs: Vec<usize> = std::env::var("LINESPLAT_BENCH_JOBS")
        .unwrap_or_else(|_| "1,4,16".into())
        .split(',')
        .filter_map(|v| v.trim().parse().ok())
        .collect();
    let cpu = CpuRenderer::new();
    let gpu = match GpuRenderer::shared() {
        Ok(g) => Some(g),
        Err(e) => {
            eprintln!("no GPU rows: {e}");
            None
        }
    };
    let max_jobs = jobs.iter().copied().max().unwrap_or(1);
    let cases: Vec<(Drawing, GrayImage)> = (0..max_jobs)
        .map(|j| {
            let truth = drawing(side, strokes, j as u64);
            let target = cpu.render(&truth).expect("render");
            // Fit-like state: the drawing moved off its target.
            let mut d = truth.clone();
            for s in &mut d.strokes {
                for p in &mut s.points {
                    p.x += 0.7;
                    p.y -= 0.4;
                }
            }
            (d, target)
        })
        .collect();
    let expanded = linesplat::engine::splat::expand(&cases[0].0);
    let (gaussians, samples) = (expanded.gaussians.len(), expanded.sample_count());
    println!(
        "canvas {side}x{side}, {strokes} strokes ({gaussians} Gaussians, {samples} centerline \
         samples per drawing), {iters} iterations per job"
    );
    if let Some(g) = &gpu {
        println!("GPU adapter: {}", g.adapter());
    }
    println!();
    println!(
        "| backend | concurrent jobs | ms per iteration (per job) | iterations/s (total) | MB up / down per iteration | scheduler ms per submission: staging writes / device wait / read-back copy |"
    );
    println!("|---|---:|---:|---:|---:|---:|");
    for &n in &jobs {
        let c = &cases[..n];
        if with_cpu {
            let (ms, ips) = run(&cpu, c, iters);
            println!("| cpu | {n} | {ms:.2} | {ips:.1} | – | – |");
        }
        if let Some(g) = &gpu {
            use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
            let st = g.stats();
            let counters = |s: &linesplat::engine::render::gpu::Stats| {
                let v = |a: &AtomicU64| a.load(Relaxed) as f64;
                [
                    v(&s.batches),
                    v(&s.jobs),
                    v(&s.upload_bytes),
                    v(&s.readback_bytes),
                    v(&s.write_ns),
                    v(&s.wait_ns),
                    v(&s.read_ns),
                ]
            };
            let c0 = counters(st);
            let (ms, ips) = run(g.as_ref(), c, iters);
            let c1 = counters(st);
            let d: Vec<f64> = c0.iter().zip(&c1).map(|(a, b)| b - a).collect();
            let (batches, jobs_run) = (d[0].max(1.0), d[1].max(1.0));
            let per = jobs_run / batches;
            let (up, down) = (d[2] / jobs_run / 1e6, d[3] / jobs_run / 1e6);
            let (w, wait, read) = (
                d[4] / batches / 1e6,
                d[5] / batches / 1e6,
                d[6] / batches / 1e6,
            );
            println!(
                "| gpu | {n} | {ms:.2} | {ips:.1} (≈{per:.1} jobs per submission) | {up:.2} / {down:.2} | {w:.2} / {wait:.2} / {read:.2} |"
            );
        }
    }
    let chain: usize = env("LINESPLAT_BENCH_CHAIN", 8);
    let chain_jobs: Vec<usize> = std::env::var("LINESPLAT_BENCH_CHAIN_JOBS")
        .unwrap_or_else(|_| "1,4".into())
        .split(',')
        .filter_map(|v| v.trim().parse().ok())
        .filter(|&n| n > 0 && n <= cases.len())
        .collect();
    if let (Some(g), true) = (&gpu, chain > 1) {
        chain_table(g.as_ref(), &cases, &chain_jobs, chain);
    }
}

/// Fitting iterations (clean geometry stage: points, width, levels) of `jobs` concurrent
/// jobs (threads, as the service's workers) through the backend's scheduler: one call per
/// iteration (`loss_grad_kept` with the layout kept for `chain` calls, the CPU's Adam) against
/// chains of `chain` on the device (`Renderer::fit_chain`; the chains of concurrent jobs
/// share a submission). Returns ms per iteration per job and iterations/s in total.
fn fit_iterations(
    g: &GpuRenderer,
    cases: &[(Drawing, GrayImage)],
    iters: usize,
    chain: usize,
    chained: bool,
) -> (f64, f64) {
    let on = Groups {
        points: true,
        width: true,
        levels: true,
        ..Groups::default()
    };
    let lrs = vec![LearningRates::default(); chain];
    let job = |(d0, target): &(Drawing, GrayImage), n: usize| {
        let npix = (d0.width * d0.height) as f64;
        let mut d = d0.clone();
        let mut adam = Adam::new();
        let mut kept = KeptLayout::new(chain as u32);
        let mut done = 0;
        while done < n {
            if chained {
                g.fit_chain(&mut d, target, &mut kept, &mut adam, &lrs, on)
                    .expect("the GPU backend chains")
                    .expect("chain");
                done += chain;
            } else {
                let mut lg = g.loss_grad_kept(&d, target, &mut kept).expect("loss_grad");
                lg.grad.scale(npix);
                adam.step(&mut d, &lg.grad, &lrs[0], on);
                done += 1;
            }
        }
    };
    // Each thread warms up (pipelines, buffers, its target on the device) and then runs:
    // the same threads, so the scheduler expects no caller that has gone.
    let ready = std::sync::Barrier::new(cases.len() + 1);
    let secs = std::thread::scope(|s| {
        for c in cases {
            let ready = &ready;
            s.spawn(move || {
                job(c, 1);
                ready.wait();
                job(c, iters);
            });
        }
        ready.wait();
        let start = Instant::now();
        // The scope joins the threads before it returns; time them from here.
        start
    })
    .elapsed()
    .as_secs_f64();
    let per_job = iters.div_ceil(chain) * chain;
    (
        secs * 1e3 / per_job as f64,
        (cases.len() * per_job) as f64 / secs,
    )
}

/// The second table: fitting iterations one call at a time against chains, for each count of
/// concurrent jobs in `jobs`.
fn chain_table(g: &GpuRenderer, cases: &[(Drawing, GrayImage)], jobs: &[usize], chain: usize) {
    let iters = 2 * chain;
    println!();
    println!(
        "| fitting iterations ({iters} per job) | concurrent jobs | ms per iteration (per job) | iterations/s (total) |"
    );
    println!("|---|---:|---:|---:|");
    for &n in jobs {
        let c = &cases[..n.min(cases.len())];
        let (ms, ips) = fit_iterations(g, c, iters, chain, false);
        println!(
            "| one call per iteration (loss_grad_kept + CPU Adam) | {n} | {ms:.2} | {ips:.1} |"
        );
        let (ms, ips) = fit_iterations(g, c, iters, chain, true);
        println!("| chains of {chain} on the device (fit_chain) | {n} | {ms:.2} | {ips:.1} |");
    }
}
