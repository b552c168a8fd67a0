//! Median and lower-quartile wall time of one `loss_grad` (forward + backward) of the fast CPU
//! renderer on the line-art drawings of `benches/render.rs` (same generator, seed 7, target
//! shifted 0.7 px as there). For back-to-back comparisons of two builds on a noisy machine:
//! copy each build's binary aside and run them alternately. Prints a check value (loss plus
//! one gradient) that must match between builds whose output is meant to be identical.
//!
//! Run: `cargo run --release --example loss_grad_wall -- [SIZE] [STROKES] [CALLS]`
//! (default 512 100 200).

#[path = "../benches/common/line_art.rs"]
mod line_art;

use line_art::line_art;
use linesplat::engine::render::cpu::CpuRenderer;
use linesplat::engine::render::Renderer;
use std::time::Instant;

fn main() {
    let arg = |i: usize, default: usize| {
        std::env::args()
            .nth(i)
            .and_then(|a| a.parse().ok())
            .unwrap_or(default)
    };
    let (size, strokes, calls) = (arg(1, 512) as u32, arg(2, 100), arg(3, 200).max(1));
    let d = line_art(size, size as f64, strokes, 7);
    let mut shifted = d.clone();
    for s in &mut shifted.strokes {
        for p in &mut s.points {
            p.x += 0.7;
        }
    }
    let r = CpuRenderer::new();
    let target = match r.render(&shifted) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("loss_grad_wall: cannot render the target: {e}");
            std::process::exit(1);
        }
    };
    let mut ms = Vec::with_capacity(calls);
    let mut check = 0.0;
    for _ in 0..calls {
        let t0 = Instant::now();
        let lg = match r.loss_grad(&d, &target) {
            Ok(lg) => lg,
            Err(e) => {
                eprintln!("loss_grad_wall: {e}");
                std::process::exit(1);
            }
        };
        ms.push(t0.elapsed().as_secs_f64() * 1e3);
        check = lg.loss + lg.grad.strokes.first().map_or(0.0, |s| s.points[0].x);
    }
    ms.sort_by(f64::total_cmp);
    println!(
        "{size}px_{strokes}strokes: {} Gaussians; loss_grad median {:.3} ms, p25 {:.3} ms over {calls} calls; check {check:e}",
        linesplat::engine::splat::expand(&d).gaussians.len(),
        ms[calls / 2],
        ms[calls / 4],
    );
}
