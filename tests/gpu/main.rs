//! The GPU backend held to the CPU: every WGSL kernel validated by naga, the Rust structs
//! shared with WGSL checked against naga's layout, forward images and gradients (random
//! cotangent) against the f64 reference, batched calls against separate ones, the size checks
//! and the device-loss path, and short full fits against the CPU fit.
//!
//! Tests that need a device skip, printing why, where no adapter exists (CI installs Mesa's
//! llvmpipe, `mesa-vulkan-drivers`, so they run there).
//!
//! This file holds the tolerances, devices and drawings the topic files share.

#![cfg(feature = "gpu")]

mod batching;
mod binning;
mod device_adam;
mod fits;
mod limits;
mod reference;
mod rows;
mod shaders;

use kurbo::Point;
use linesplat::engine::render::cpu::ReferenceRenderer;
use linesplat::engine::render::gpu::GpuRenderer;
use linesplat::engine::render::{GrayImage, Renderer};
use linesplat::engine::splat::DrawingGrad;
use linesplat::engine::stroke::{Drawing, Stroke, Texture};
use std::sync::Arc;

/// Largest difference of a GPU pixel from the f64 reference (grey levels in [0, 1]).
const IMAGE_TOL: f32 = 2e-5;

/// Relative difference of the GPU loss from the reference loss.
const LOSS_RTOL: f64 = 1e-5;

/// Relative difference of ⟨w, Jᵀv⟩ (random w, v) between GPU and reference.
const COTANGENT_RTOL: f64 = 2e-4;

/// Relative L2 difference of each kind of gradient (points, widths, texture, levels): the
/// device sums in f32 (per Gaussian, per sample, per stroke); on llvmpipe the differences are
/// 1e-6 to 2e-5, and dropping one cap's end-tangent term moves the points by 1.4e-3.
const GRAD_RTOL: f64 = 2e-4;

/// Largest difference of the fit's centerline Chamfer distance, GPU vs CPU fit, px.
const FIT_CD_TOL: f64 = 0.05;

/// The shared device, or `None` (printing why) where no adapter exists.
fn gpu() -> Option<Arc<GpuRenderer>> {
    match GpuRenderer::shared() {
        Ok(g) => Some(g),
        Err(e) => {
            eprintln!("skipping: {e}");
            None
        }
    }
}

/// A device of its own (the kernels run without the scheduler), or `None` (printing why)
/// where no adapter exists.
fn context() -> Option<linesplat::engine::render::gpu::context::GpuContext> {
    match linesplat::engine::render::gpu::context::GpuContext::new() {
        Ok(c) => Some(c),
        Err(e) => {
            eprintln!("skipping: {e}");
            None
        }
    }
}

fn parse(src: &str) -> naga::Module {
    naga::front::wgsl::parse_str(src).unwrap_or_else(|e| panic!("{}", e.emit_to_string(src)))
}

fn test_drawing(w: u32, h: u32) -> Drawing {
    let mut d = Drawing::new(w, h);
    d.ink = 0.08;
    d.paper = 0.93;
    d.density = 1.07;
    let (sx, sy) = (w as f64 / 48.0, h as f64 / 40.0);
    let p = |x: f64, y: f64| Point::new(x * sx, y * sy);
    let mut s = Stroke::new(
        0,
        vec![
            p(6.3, 30.2),
            p(10.1, 8.7),
            p(20.4, 6.9),
            p(24.2, 18.1),
            p(27.6, 28.3),
            p(36.9, 31.7),
            p(41.2, 12.4),
        ],
        4.0,
    );
    s.width = vec![1.9, 0.7, -0.9];
    s.texture = Texture {
        rows: 4,
        cols: 6,
        logits: (0..24)
            .map(|i| 1.5 + ((i * 7 % 11) as f64 - 5.0) * 0.3)
            .collect(),
        k: 1.7,
        d: 0.23,
    };
    d.push(s);
    d.push(Stroke::new(
        0,
        vec![p(4.2, 6.1), p(15.0, 14.4), p(28.8, 22.1), p(43.3, 33.6)],
        1.6,
    ));
    // A stroke running off the canvas (clipped boxes).
    d.push(Stroke::new(
        0,
        vec![p(-3.0, 36.0), p(12.0, 44.0), p(40.0, 41.0), p(52.0, 2.0)],
        2.5,
    ));
    d
}

/// What `test_drawing` lacks, for the device's stroke gradients: caps whose end tangent skips
/// a coincident control point, a closed stroke (no caps), a one-row texture of several
/// columns (shared by all rows, wrapping along the stroke), a wide stroke with split bands
/// and a cubic width, strokes of several segments, and a dot (all control points at one
/// place).
fn shapes_drawing() -> Drawing {
    let mut d = Drawing::new(120, 90);
    d.density = 0.94;
    let mut s = Stroke::new(
        0,
        vec![
            Point::new(12.0, 70.0),
            Point::new(12.0, 70.0),
            Point::new(20.0, 30.0),
            Point::new(35.0, 25.0),
            Point::new(50.0, 20.0),
            Point::new(55.0, 60.0),
            Point::new(70.0, 62.0),
            Point::new(85.0, 64.0),
            Point::new(96.0, 40.0),
            Point::new(96.0, 40.0),
        ],
        5.0,
    );
    s.width = vec![2.4, 0.6, -0.8];
    s.texture = Texture {
        rows: 1,
        cols: 5,
        logits: vec![1.2, -0.4, 2.0, 0.3, -1.1],
        k: 2.3,
        // Not 0.4: k + d = 2.7 put a column boundary exactly at T = 1 (frac · 5 - 0.5 = 3),
        // where ∂/∂k and ∂/∂d are one-sided, and the device's f32 took the other side there
        // than the reference's f64 (the gradients in k and d 5 % apart).
        d: 0.43,
    };
    d.push(s);
    let mut ring = Stroke::new(
        0,
        vec![
            Point::new(30.0, 45.0),
            Point::new(30.0, 80.0),
            Point::new(75.0, 80.0),
            Point::new(75.0, 55.0),
            Point::new(75.0, 30.0),
            Point::new(30.0, 10.0),
            Point::new(30.0, 45.0),
        ],
        2.2,
    );
    ring.closed = true;
    d.push(ring);
    let mut wide = Stroke::new(
        0,
        vec![
            Point::new(8.0, 12.0),
            Point::new(40.0, 4.0),
            Point::new(80.0, 30.0),
            Point::new(112.0, 14.0),
        ],
        15.0,
    );
    wide.width = vec![6.5, 2.0, -3.0, 1.5];
    d.push(wide);
    // A dot: no direction anywhere (fixed frames, caps without a tangent).
    let p = Point::new(100.0, 75.0);
    d.push(Stroke::new(0, vec![p, p, p, p], 3.0));
    d
}

/// Deterministic pseudo-random numbers in [-1, 1) (splitmix64).
fn noise(seed: u64, n: usize) -> Vec<f64> {
    let mut s = seed;
    (0..n)
        .map(|_| {
            s = s.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = s;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 52) as f64 - 1.0
        })
        .collect()
}

/// The gradient as vectors per kind: points, widths, texture, levels.
fn flat(g: &DrawingGrad) -> [Vec<f64>; 4] {
    let (mut pts, mut wid, mut tex) = (Vec::new(), Vec::new(), Vec::new());
    for s in &g.strokes {
        for p in &s.points {
            pts.extend([p.x, p.y]);
        }
        wid.extend(&s.width);
        tex.extend(&s.logits);
        tex.extend([s.k, s.d]);
    }
    [pts, wid, tex, vec![g.ink, g.paper, g.density]]
}

/// Two arrays equal, or a panic naming the first difference (not printing both whole).
fn same<T: PartialEq + std::fmt::Debug>(what: &str, got: &[T], want: &[T]) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    if let Some(i) = (0..got.len()).find(|&i| got[i] != want[i]) {
        panic!("{what}[{i}]: device {:?}, reference {:?}", got[i], want[i]);
    }
}

/// The reference's image of `d` minus 0.2 × noise of `seed`.
fn noisy_target(d: &Drawing, seed: u64) -> GrayImage {
    let base = ReferenceRenderer.render(d).unwrap();
    let v = noise(seed, base.data.len());
    GrayImage {
        width: d.width,
        height: d.height,
        data: base
            .data
            .iter()
            .zip(&v)
            .map(|(&p, &n)| p - 0.2 * n as f32)
            .collect(),
    }
}

/// Many strokes through one point, so that one tile is met by more Gaussians than the
/// device's sort holds in workgroup memory (bin.wgsl's SORT_SHARED, 2048).
fn star(w: u32, h: u32, n: usize) -> Drawing {
    let mut d = Drawing::new(w, h);
    let c = Point::new(w as f64 * 0.5 + 0.3, h as f64 * 0.5 - 0.2);
    for i in 0..n {
        let a = i as f64 * std::f64::consts::PI / n as f64;
        let (dx, dy) = (a.cos() * 20.0, a.sin() * 20.0);
        d.push(Stroke::new(
            0,
            vec![
                Point::new(c.x - dx, c.y - dy),
                Point::new(c.x - dx / 3.0, c.y - dy / 3.0),
                Point::new(c.x + dx / 3.0, c.y + dy / 3.0),
                Point::new(c.x + dx, c.y + dy),
            ],
            6.0,
        ));
    }
    d
}
