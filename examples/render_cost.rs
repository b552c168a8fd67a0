//! Cost of one render of the fast CPU renderer, in CPU time summed over all threads, per
//! phase: expansion (strokes → Gaussians; and its second half alone, [`splat::reexpand`] on
//! the sample layout kept from the first), adjoint (Gaussian gradients → stroke gradients),
//! the GPU backend's share of the expansion ([`splat::expand_samples_into`]: the sample
//! layout alone; the device evaluates each sample and makes its rows; and the same with each stroke's layout kept
//! for 4 calls, [`splat::expand_samples_kept_into`]), its packing of one job
//! ([`linesplat::engine::render::gpu::pack::JobPack::new`]: samples and where they sit, strokes
//! and their tables, the bound of tile entries, the target's hash; feature `gpu`;
//! fresh, and refilled into a kept pack as the backend does) and its reading of the strokes'
//! gradients out of what the device returns (`unpack_grad`; the whole adjoint runs on the
//! device),
//! forward (`render`: expansion + rasterisation) and forward + backward (`loss_grad`). CPU
//! time is what a shared, loaded machine disturbs least (wall time there depends on who else
//! runs); `cargo bench --bench render` gives criterion's wall times on an idle one.
//! The drawings are those of `benches/render.rs` (same generator, same seeds).
//! Linux only (reads `/proc/self/stat`, 10 ms ticks: use enough calls).
//!
//! Run: `cargo run --release --example render_cost -- [CALLS]` (default 30 per phase).

#[path = "../benches/common/line_art.rs"]
mod line_art;

use line_art::{line_art, line_art_with};
use linesplat::engine::render::cpu::CpuRenderer;
use linesplat::engine::render::Renderer;
use linesplat::engine::splat::{self, DrawingGrad, GaussianGrad, Splats};
use std::time::Instant;

/// CPU time of this process (user + system, all threads), seconds.
fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    let fields: Vec<&str> = stat.rsplit(')').next()?.split_whitespace().collect();
    let ticks = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// Mean CPU and wall milliseconds of `f` over `n` calls.
fn cost(n: usize, mut f: impl FnMut()) -> (f64, f64) {
    let (c0, t0) = (cpu_seconds().unwrap_or(0.0), Instant::now());
    for _ in 0..n {
        f();
    }
    let cpu = cpu_seconds().unwrap_or(0.0) - c0;
    (
        cpu * 1e3 / n as f64,
        t0.elapsed().as_secs_f64() * 1e3 / n as f64,
    )
}

fn main() {
    let n: usize = match std::env::args().nth(1).map(|s| s.parse()) {
        None => 30,
        Some(Ok(n)) if n > 0 => n,
        Some(_) => {
            eprintln!("usage: render_cost [CALLS > 0]");
            std::process::exit(2);
        }
    };
    let cases = [
        ("512px_100strokes", line_art(512, 512.0, 100, 7)),
        ("1024px_300strokes", line_art(1024, 1024.0, 300, 7)),
        (
            "1024px_24strokes_wide",
            line_art_with(1024, 1024.0, 24, 7, 100.0..200.0, 8.0..16.0),
        ),
    ];
    let r = CpuRenderer::new();
    println!("{n} calls per phase; CPU ms (all threads) / wall ms per call");
    for (name, d) in &cases {
        // The target of the bench: the drawing shifted by 0.7 px.
        let mut shifted = d.clone();
        for s in &mut shifted.strokes {
            for p in &mut s.points {
                p.x += 0.7;
            }
        }
        let Ok(target) = r.render(&shifted) else {
            eprintln!("{name}: render failed");
            std::process::exit(1);
        };
        let mut sp = Splats::default();
        splat::expand_into(d, &mut sp);
        let gg = vec![
            GaussianGrad {
                x: 1e-3,
                y: 1e-3,
                sigma: 1e-3,
                opacity: 1e-3
            };
            sp.gaussians.len()
        ];
        let ex = cost(n, || splat::expand_into(d, &mut sp));
        let re = cost(n, || splat::reexpand(d, &mut sp));
        let ad = cost(n, || {
            let mut g = DrawingGrad::zeros(d);
            splat::adjoint(d, &sp, &gg, &mut g);
        });
        #[cfg(feature = "gpu")]
        let pack = {
            use linesplat::engine::render::gpu::pack::JobPack;
            use linesplat::engine::render::gpu::targets::SharedTarget;
            let new_target = || Some(SharedTarget::new(&target.data));
            let fresh = cost(n, || drop(JobPack::new(d, &sp, new_target())));
            let mut kept = JobPack::default();
            // As `loss_grad_kept` refills: the fit's target shared, compared with the image
            // passed (a memcmp), neither copied nor hashed; and with a new copy each call,
            // as `loss_grad` does.
            let mut memo = None;
            let refilled = cost(n, || {
                kept.refill(d, &sp, Some(SharedTarget::reuse(&mut memo, &target.data)))
            });
            let copied = cost(n, || kept.refill(d, &sp, new_target()));
            // What the GPU backend expands on the CPU: the sample layout (the device
            // evaluates the samples and makes the rows).
            let mut samples_only = Splats::default();
            let layout = cost(n, || splat::expand_samples_into(d, &mut samples_only));
            // The same with each stroke's layout kept for 4 calls (`FitOptions::relayout_every`).
            let mut kept_samples = Splats::default();
            let kept4 = cost(n, || {
                splat::expand_samples_kept_into(d, &mut kept_samples, 4);
            });
            // The GPU backend's CPU share of the adjoint: reading the strokes' gradients out
            // of what the device returns.
            let floats = vec![1e-3f32; kept.n_grad];
            let unpack = cost(n, || {
                drop(linesplat::engine::render::gpu::pack::unpack_grad(
                    d, &floats,
                ))
            });
            format!(
                ", gpu: samples only {:.1}/{:.1} (layout kept 4 calls {:.1}/{:.1}), pack fresh {:.1}/{:.1} (refilled {:.1}/{:.1}, with a new copy of the target {:.1}/{:.1}), unpack {:.2}/{:.2} ({} samples)",
                layout.0, layout.1, kept4.0, kept4.1, fresh.0, fresh.1, refilled.0, refilled.1, copied.0, copied.1, unpack.0, unpack.1, kept.samples.len()
            )
        };
        #[cfg(not(feature = "gpu"))]
        let pack = String::new();
        let fw = cost(n, || drop(r.render(d)));
        let fb = cost(n, || drop(r.loss_grad(d, &target)));
        println!(
            "{name}: {} Gaussians; expand {:.1}/{:.1} (of which rows on the kept layout {:.1}/{:.1}), adjoint {:.1}/{:.1}{pack}, forward {:.1}/{:.1}, forward+backward {:.1}/{:.1}",
            sp.gaussians.len(), ex.0, ex.1, re.0, re.1, ad.0, ad.1, fw.0, fw.1, fb.0, fb.1
        );
    }
}
