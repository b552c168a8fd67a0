//! The GPU backend held to the CPU: every WGSL kernel validated by naga, the Rust structs
//! shared with WGSL checked against naga's layout, forward images and gradients (random
//! cotangent) against the f64 reference, batched calls against separate ones, the size checks
//! and the device-loss path, and short full fits against the CPU fit.
//!
//! Tests that need a device skip, printing why, where no adapter exists (CI installs Mesa's
//! llvmpipe, `mesa-vulkan-drivers`, so they run there).
#![cfg(feature = "gpu")]

use kurbo::Point;
use linesplat::engine::metrics::{centerline_score, centerlines};
use linesplat::engine::pipeline::{self, VectorizeOptions};
use linesplat::engine::render::cpu::{CpuRenderer, ReferenceRenderer};
use linesplat::engine::render::gpu::layout::{self, kernel_source, KERNELS};
use linesplat::engine::render::gpu::GpuRenderer;
use linesplat::engine::render::{GrayImage, KeptLayout, RenderError, Renderer};
use linesplat::engine::splat::DrawingGrad;
use linesplat::engine::stroke::{Drawing, Stroke, Texture};
use std::ops::ControlFlow;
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

#[path = "gpu/adam.rs"]
mod adam;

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

#[test]
fn every_shader_validates() {
    assert_eq!(KERNELS.len(), 18);
    for (name, src, entry) in KERNELS {
        let full = kernel_source(src);
        let module = parse(&full);
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::empty(),
        )
        .validate(&module)
        .unwrap_or_else(|e| panic!("{name}: {}", e.emit_to_string(&full)));
        assert!(
            module.entry_points.iter().any(|e| e.name == entry),
            "{name} has no entry point {entry}"
        );
    }
}

#[test]
fn layout_matches_wgsl() {
    use std::mem::{offset_of, size_of};
    // The common structs, and scan.wgsl's own (ScanParams), in one module.
    let scan = KERNELS
        .iter()
        .find(|k| k.0 == "scan_blocks")
        .expect("scan kernel")
        .1;
    let module = parse(&kernel_source(scan));
    let mut layouter = naga::proc::Layouter::default();
    layouter.update(module.to_ctx()).expect("layout");
    // (WGSL name, Rust size, Rust field offsets in declaration order)
    let rust: [(&str, usize, Vec<usize>); 9] = [
        (
            "ScanParams",
            size_of::<layout::GpuScanParams>(),
            vec![
                offset_of!(layout::GpuScanParams, n),
                offset_of!(layout::GpuScanParams, n_blocks),
                offset_of!(layout::GpuScanParams, groups_x),
                offset_of!(layout::GpuScanParams, _pad),
            ],
        ),
        (
            "Gaussian",
            size_of::<layout::GpuGaussian>(),
            vec![
                offset_of!(layout::GpuGaussian, x),
                offset_of!(layout::GpuGaussian, y),
                offset_of!(layout::GpuGaussian, sigma),
                offset_of!(layout::GpuGaussian, opacity),
                offset_of!(layout::GpuGaussian, xs),
                offset_of!(layout::GpuGaussian, ys),
            ],
        ),
        (
            "Tile",
            size_of::<layout::GpuTile>(),
            vec![
                offset_of!(layout::GpuTile, job),
                offset_of!(layout::GpuTile, px0),
                offset_of!(layout::GpuTile, py0),
                offset_of!(layout::GpuTile, start),
                offset_of!(layout::GpuTile, end),
                offset_of!(layout::GpuTile, _pad0),
                offset_of!(layout::GpuTile, _pad1),
                offset_of!(layout::GpuTile, _pad2),
            ],
        ),
        (
            "Job",
            size_of::<layout::GpuJob>(),
            vec![
                offset_of!(layout::GpuJob, width),
                offset_of!(layout::GpuJob, height),
                offset_of!(layout::GpuJob, pix_offset),
                offset_of!(layout::GpuJob, target_offset),
                offset_of!(layout::GpuJob, ink),
                offset_of!(layout::GpuJob, span),
                offset_of!(layout::GpuJob, inv_n),
                offset_of!(layout::GpuJob, gauss_offset),
                offset_of!(layout::GpuJob, tile_offset),
                offset_of!(layout::GpuJob, tiles_x),
                offset_of!(layout::GpuJob, rho),
                offset_of!(layout::GpuJob, _pad1),
            ],
        ),
        (
            "Entry",
            size_of::<layout::GpuEntry>(),
            vec![
                offset_of!(layout::GpuEntry, gauss),
                offset_of!(layout::GpuEntry, tile),
            ],
        ),
        (
            "Params",
            size_of::<layout::GpuParams>(),
            vec![
                offset_of!(layout::GpuParams, n_tiles),
                offset_of!(layout::GpuParams, n_entries),
                offset_of!(layout::GpuParams, n_gauss),
                offset_of!(layout::GpuParams, n_samples),
                offset_of!(layout::GpuParams, groups_x_tiles),
                offset_of!(layout::GpuParams, groups_x_entries),
                offset_of!(layout::GpuParams, groups_x_gauss),
                offset_of!(layout::GpuParams, groups_x_samples),
                offset_of!(layout::GpuParams, n_jobs),
                offset_of!(layout::GpuParams, groups_x_tiles_1d),
                offset_of!(layout::GpuParams, n_strokes),
                offset_of!(layout::GpuParams, groups_x_strokes),
            ],
        ),
        (
            "Sample",
            size_of::<layout::GpuSample>(),
            vec![
                offset_of!(layout::GpuSample, first),
                offset_of!(layout::GpuSample, code),
                offset_of!(layout::GpuSample, stroke),
                offset_of!(layout::GpuSample, cell),
            ],
        ),
        (
            "Frame",
            size_of::<layout::GpuFrame>(),
            vec![
                offset_of!(layout::GpuFrame, seg),
                offset_of!(layout::GpuFrame, t),
                offset_of!(layout::GpuFrame, t_norm),
            ],
        ),
        (
            "StrokeRef",
            size_of::<layout::GpuStroke>(),
            vec![
                offset_of!(layout::GpuStroke, sample_start),
                offset_of!(layout::GpuStroke, sample_end),
                offset_of!(layout::GpuStroke, grad),
                offset_of!(layout::GpuStroke, points),
                offset_of!(layout::GpuStroke, widths),
                offset_of!(layout::GpuStroke, tex),
                offset_of!(layout::GpuStroke, first_point),
                offset_of!(layout::GpuStroke, job),
            ],
        ),
    ];
    for (name, size, offsets) in rust {
        let (handle, ty) = module
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("WGSL struct {name} missing"));
        let naga::TypeInner::Struct { members, span } = &ty.inner else {
            panic!("{name} is not a struct");
        };
        assert_eq!(
            *span as usize, size,
            "{name}: WGSL size {span}, Rust {size}"
        );
        assert_eq!(layouter[handle].size as usize, size, "{name} size");
        let wgsl: Vec<usize> = members.iter().map(|m| m.offset as usize).collect();
        assert_eq!(wgsl, offsets, "{name}: field offsets");
    }
    // Uniform buffers need 16-byte multiples; storage arrays of these structs their size.
    assert_eq!(size_of::<layout::GpuParams>() % 16, 0);
    assert_eq!(size_of::<layout::GpuScanParams>() % 16, 0);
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

/// The device's tile binning (bin.wgsl, scan.wgsl) equals the CPU's counting sort, array for
/// array: alone and batched, with a job of no Gaussians, boxes clipped at the canvas, tiles
/// of one, of hundreds and of thousands of entries, and canvases that are no multiple of
/// the tile.
#[test]
fn device_binning_equals_the_reference() {
    use linesplat::engine::render::gpu::pack::{reference_bins, Batch, JobPack};
    use linesplat::engine::splat;
    let Some(mut ctx) = context() else { return };
    let drawings = [
        test_drawing(70, 45),
        Drawing::new(30, 21),
        star(61, 57, 90),
        test_drawing(203, 130),
        test_drawing(9, 8),
    ];
    let packs: Vec<JobPack> = drawings
        .iter()
        .map(|d| JobPack::new(d, &splat::expand(d), None))
        .collect();
    let all: Vec<&JobPack> = packs.iter().collect();
    assert_eq!(packs[1].n_gauss, 0);
    let mut batch = Batch::default();
    let mut longest = 0;
    for set in [&all[..1], &all[2..3], &all[..]] {
        batch.plan(set);
        let device = ctx.bins(&batch, set).expect("binning on the device");
        // The reference bins the Gaussians the device made (rows.wgsl; held to the f64
        // expansion by device_rows_match_the_f64_expansion).
        let want = reference_bins(&batch, &device.gaussians);
        same("tiles", &device.tiles, &want.tiles);
        same("entries", &device.entries, &want.entries);
        same("gauss_start", &device.gauss_start, &want.gauss_start);
        same("gauss_entries", &device.gauss_entries, &want.gauss_entries);
        longest = want
            .tiles
            .iter()
            .map(|t| t.end - t.start)
            .fold(longest, u32::max);
    }
    assert!(longest > 2048, "a tile beyond workgroup memory ({longest})");
    let again = ctx.bins(&batch, &all).expect("again");
    assert!(
        again == ctx.bins(&batch, &all).expect("and again"),
        "deterministic"
    );
}

/// A batch whose planned entry bound is too small (a bug the bound's own tests guard
/// against) fails with an error naming it, not with a wrong image or gradient, and the
/// device then runs the next, correct batch as before.
#[test]
fn an_entry_bound_that_does_not_hold_is_an_error() {
    use linesplat::engine::render::gpu::pack::{reference_bins, Batch, JobPack};
    use linesplat::engine::render::gpu::targets::SharedTarget;
    use linesplat::engine::splat;
    let Some(mut ctx) = context() else { return };
    let d = test_drawing(70, 45);
    let target = SharedTarget::new(&[0.5f32; 70 * 45]);
    let good = JobPack::new(&d, &splat::expand(&d), Some(target.clone()));
    let mut bad = JobPack::new(&d, &splat::expand(&d), Some(target));
    bad.n_entries = 10;
    let mut batch = Batch::default();
    batch.plan(&[&bad]);
    let e = ctx
        .run(&batch, &[&bad], false)
        .expect_err("too few entries planned");
    assert!(e.to_string().contains("tile entries"), "{e}");
    batch.plan(&[&good]);
    let rb = ctx
        .run(&batch, &[&good], false)
        .expect("a correct batch after it");
    assert!(rb.entries > 10 && rb.entries <= good.n_entries);
    let bins = ctx.bins(&batch, &[&good]).expect("bins");
    assert!(bins == reference_bins(&batch, &bins.gaussians));
    assert_eq!(bins.entries.len(), rb.entries);
}

/// Largest difference of a device-made Gaussian's centre from the f64 expansion's, px, per px
/// of coordinate and absolute (f32 rounding of the sample's origin and the row offset).
const ROW_POS_TOL: (f64, f64) = (1e-6, 1e-4);
/// Relative difference of its scale, and absolute difference of its opacity.
const ROW_SIGMA_RTOL: f64 = 1e-5;
const ROW_OPACITY_TOL: f64 = 1e-5;
/// A box end may differ by one pixel where the f64 reference's c ± 3σ - 1/2 lies this close
/// to a whole number (the box is a truncation; f32 can land on the other side).
const BOX_EDGE_TOL: f64 = 1e-3;

/// The device's rows (rows.wgsl) make the f64 expansion's Gaussians in f32: centres, scales
/// and opacities within named tolerances, pixel boxes equal except at a box edge that lies
/// within f32 rounding of a pixel centre; textured strokes of several rows, caps, clipped
/// boxes and several jobs included.
#[test]
fn device_rows_match_the_f64_expansion() {
    use linesplat::engine::render::cpu::pixel_range;
    use linesplat::engine::render::gpu::pack::{reference_gaussians, Batch, JobPack};
    use linesplat::engine::splat;
    let Some(mut ctx) = context() else { return };
    let mut thick = test_drawing(150, 120);
    thick.density = 0.6;
    // A large canvas too: the device evaluates the frames in f32 from f32 control points.
    let drawings = [
        test_drawing(70, 45),
        star(61, 57, 20),
        thick,
        test_drawing(1000, 800),
        shapes_drawing(),
    ];
    let expanded: Vec<splat::Splats> = drawings.iter().map(splat::expand).collect();
    let packs: Vec<JobPack> = drawings
        .iter()
        .zip(&expanded)
        .map(|(d, sp)| JobPack::new(d, sp, None))
        .collect();
    let all: Vec<&JobPack> = packs.iter().collect();
    let mut batch = Batch::default();
    batch.plan(&all);
    let device = ctx
        .bins(&batch, &all)
        .expect("rows on the device")
        .gaussians;
    let (mut at, mut flips, mut total) = (0, 0, 0);
    let mut worst: f64 = 0.0;
    for (d, sp) in drawings.iter().zip(&expanded) {
        let want = reference_gaussians(d, sp);
        for ((g, w), f) in device[at..at + want.len()]
            .iter()
            .zip(&want)
            .zip(&sp.gaussians)
        {
            let pos_tol = |c: f64| ROW_POS_TOL.1 + ROW_POS_TOL.0 * c.abs();
            worst = worst.max((g.x as f64 - f.x).abs().max((g.y as f64 - f.y).abs()));
            assert!(
                (g.x as f64 - f.x).abs() <= pos_tol(f.x),
                "x {} vs {}",
                g.x,
                f.x
            );
            assert!(
                (g.y as f64 - f.y).abs() <= pos_tol(f.y),
                "y {} vs {}",
                g.y,
                f.y
            );
            assert!((g.sigma as f64 / f.sigma - 1.0).abs() <= ROW_SIGMA_RTOL);
            assert!((g.opacity as f64 - f.opacity).abs() <= ROW_OPACITY_TOL);
            for (got, exp, c, n) in [
                (g.x_range(), w.x_range(), f.x, d.width),
                (g.y_range(), w.y_range(), f.y, d.height),
            ] {
                if got == exp {
                    continue;
                }
                // Only an end whose f64 value sits on a pixel centre may move, by one.
                let r = 3.0 * f.sigma;
                let near = |v: f64| (v - v.round()).abs() < BOX_EDGE_TOL;
                let lo_ok = got.0 == exp.0 || (got.0.abs_diff(exp.0) == 1 && near(c - r - 0.5));
                let hi_ok = got.1 == exp.1 || (got.1.abs_diff(exp.1) == 1 && near(c + r - 0.5));
                assert!(
                    lo_ok && hi_ok,
                    "box {got:?} vs {exp:?} (c {c}, σ {}, n {n}; f64 box {:?})",
                    f.sigma,
                    pixel_range(c, f.sigma, n)
                );
                flips += 1;
            }
        }
        at += want.len();
        total += want.len();
    }
    assert_eq!(at, device.len());
    eprintln!(
        "{flips} box ends moved, of {total} Gaussians; largest centre difference {worst:e} px"
    );
    assert!(
        total > 5000 && flips * 1000 <= total,
        "{flips} box ends moved of {total}"
    );
}

/// Two arrays equal, or a panic naming the first difference (not printing both whole).
fn same<T: PartialEq + std::fmt::Debug>(what: &str, got: &[T], want: &[T]) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    if let Some(i) = (0..got.len()).find(|&i| got[i] != want[i]) {
        panic!("{what}[{i}]: device {:?}, reference {:?}", got[i], want[i]);
    }
}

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

#[test]
fn concurrent_callers_get_the_results_of_separate_calls() {
    let Some(g) = gpu() else { return };
    let n = 6;
    let cases: Vec<(Drawing, GrayImage)> = (0..n)
        .map(|i| {
            let d = test_drawing(40 + 9 * i as u32, 36 + 5 * i as u32);
            let img = CpuRenderer::new().render(&d).unwrap();
            let v = noise(i as u64, img.data.len());
            let t = GrayImage {
                data: img
                    .data
                    .iter()
                    .zip(&v)
                    .map(|(&p, &q)| p - 0.1 * q as f32)
                    .collect(),
                ..img
            };
            (d, t)
        })
        .collect();
    let separate: Vec<_> = cases
        .iter()
        .map(|(d, t)| g.loss_grad(d, t).unwrap())
        .collect();
    let before = g.stats().batches.load(std::sync::atomic::Ordering::Relaxed);
    let pairs: Vec<(&Drawing, &GrayImage)> = cases.iter().map(|(d, t)| (d, t)).collect();
    let batched = g.loss_grad_batch(&pairs);
    let batches = g.stats().batches.load(std::sync::atomic::Ordering::Relaxed) - before;
    // Threads of one call run concurrently: fewer submissions than drawings (other tests on
    // the shared device may add their own, hence the bound and not an equality).
    assert!(
        batches < n as u64 + 2,
        "{batches} submissions for {n} drawings"
    );
    for (i, (s, b)) in separate.iter().zip(batched).enumerate() {
        let b = b.unwrap();
        // The same kernels on the same data: identical up to f32 summation order (none differs).
        assert_eq!(s.loss, b.loss, "drawing {i}");
        assert_eq!(flat(&s.grad), flat(&b.grad), "drawing {i}");
    }
    // Explicit concurrent callers, as the service's workers are.
    std::thread::scope(|sc| {
        let hs: Vec<_> = cases
            .iter()
            .map(|(d, t)| sc.spawn(|| g.loss_grad(d, t).unwrap()))
            .collect();
        for (i, (h, s)) in hs.into_iter().zip(&separate).enumerate() {
            let r = h.join().unwrap();
            assert_eq!(r.loss, s.loss, "thread {i}");
            assert_eq!(flat(&r.grad), flat(&s.grad), "thread {i}");
        }
    });
}

#[test]
fn batching_gathers_concurrent_callers_into_one_submission() {
    // A device of its own with a long window, so the counts are not disturbed by other tests.
    let g = match GpuRenderer::open(std::time::Duration::from_millis(200)) {
        Ok(g) => g,
        Err(e) => return eprintln!("skipping: {e}"),
    };
    let d = test_drawing(64, 64);
    let t = CpuRenderer::new().render(&d).unwrap();
    let count = |g: &GpuRenderer| {
        (
            g.stats().batches.load(std::sync::atomic::Ordering::Relaxed),
            g.stats().jobs.load(std::sync::atomic::Ordering::Relaxed),
        )
    };
    // loss_grad_batch: one request, one submission.
    let pairs: Vec<(&Drawing, &GrayImage)> = (0..8).map(|_| (&d, &t)).collect();
    let r = g.loss_grad_batch(&pairs);
    assert!(r.iter().all(|r| r.is_ok()));
    assert_eq!(count(&g), (1, 8));
    // 8 worker threads, 4 iterations each: 32 calls gathered into a few submissions (the
    // first round may split while the scheduler learns who is active).
    let (threads, iters) = (8, 4);
    std::thread::scope(|s| {
        for _ in 0..threads {
            s.spawn(|| {
                for _ in 0..iters {
                    g.loss_grad(&d, &t).unwrap();
                }
            });
        }
    });
    let (batches, jobs) = count(&g);
    assert_eq!(jobs, 8 + threads * iters);
    let calls = threads * iters;
    assert!(
        batches - 1 <= iters + 3,
        "{calls} concurrent calls took {} submissions",
        batches - 1
    );
}

#[test]
fn targets_are_uploaded_once_and_kept_apart_on_the_device() {
    // A device of its own, so the counters are this test's.
    let g = match GpuRenderer::open(std::time::Duration::from_millis(2)) {
        Ok(g) => g,
        Err(e) => return eprintln!("skipping: {e}"),
    };
    let (w, h) = (64u32, 48u32);
    let d = test_drawing(w, h);
    let img = CpuRenderer::new().render(&d).unwrap();
    // Targets of one size, each other noise: enough of them that the buffer grows several
    // times (its contents copied over on the device).
    let targets: Vec<GrayImage> = (0..24)
        .map(|i| GrayImage {
            data: img
                .data
                .iter()
                .zip(noise(300 + i, img.data.len()))
                .map(|(&p, q)| p - 0.1 * q as f32)
                .collect(),
            ..img.clone()
        })
        .collect();
    let want: Vec<f64> = targets
        .iter()
        .map(|t| ReferenceRenderer.loss_grad(&d, t).unwrap().loss)
        .collect();
    let counters = || {
        let s = g.stats();
        (
            s.targets_uploaded
                .load(std::sync::atomic::Ordering::Relaxed),
            s.upload_bytes.load(std::sync::atomic::Ordering::Relaxed),
        )
    };
    let check = |i: usize, loss: f64| {
        assert!(
            (loss - want[i]).abs() <= LOSS_RTOL * want[i],
            "target {i}: loss {loss}, reference {}",
            want[i]
        );
    };
    // The first call uploads the target, the second finds it: one image's bytes less.
    let (n0, b0) = counters();
    check(0, g.loss_grad(&d, &targets[0]).unwrap().loss);
    let (n1, b1) = counters();
    check(0, g.loss_grad(&d, &targets[0]).unwrap().loss);
    let (n2, b2) = counters();
    assert_eq!((n1 - n0, n2 - n1), (1, 0), "uploads of one target, twice");
    assert_eq!((b1 - b0) - (b2 - b1), w as u64 * h as u64 * 4);
    // Every other target once, then all again: nothing uploaded the second time, and each
    // loss is its own target's (a wrong offset or a lost copy would show).
    for (i, t) in targets.iter().enumerate().skip(1) {
        check(i, g.loss_grad(&d, t).unwrap().loss);
    }
    let (n3, _) = counters();
    assert_eq!(n3 - n2, targets.len() as u64 - 1);
    for (i, t) in targets.iter().enumerate().rev() {
        check(i, g.loss_grad(&d, t).unwrap().loss);
    }
    // Batched, with one target twice, and a forward-only render: no upload either.
    let pairs: Vec<(&Drawing, &GrayImage)> =
        [5, 2, 5, 17].iter().map(|&i| (&d, &targets[i])).collect();
    for (r, i) in g.loss_grad_batch(&pairs).into_iter().zip([5, 2, 5, 17]) {
        check(i, r.unwrap().loss);
    }
    g.render(&d).unwrap();
    assert_eq!(counters().0, n3, "resident targets uploaded again");
    // A fit's iterations (`loss_grad_kept`) share its target: nothing uploaded while the
    // image stays the same; changed in place (same allocation), it is noticed, uploaded
    // and read, and the old one's loss does not come back.
    let mut kept = KeptLayout::new(1);
    let mut image = targets[3].clone();
    for _ in 0..3 {
        check(3, g.loss_grad_kept(&d, &image, &mut kept).unwrap().loss);
    }
    assert_eq!(counters().0, n3, "a fit's resident target uploaded again");
    for (p, q) in image.data.iter_mut().zip(&targets[11].data) {
        *p = *q;
    }
    check(11, g.loss_grad_kept(&d, &image, &mut kept).unwrap().loss);
    assert_eq!(counters().0, n3, "target 11 is resident already");
    for p in image.data.iter_mut().step_by(5) {
        *p = 1.0 - *p;
    }
    let changed = ReferenceRenderer.loss_grad(&d, &image).unwrap().loss;
    let got = g.loss_grad_kept(&d, &image, &mut kept).unwrap().loss;
    assert!(
        (got - changed).abs() <= LOSS_RTOL * changed,
        "changed in place: loss {got}, reference {changed}"
    );
    assert_eq!(counters().0, n3 + 1, "the changed image uploaded once");
}

#[test]
fn oversize_canvas_is_refused_before_allocation() {
    let Some(g) = gpu() else { return };
    // A side over the u16 pixel boxes, whatever the buffer limits.
    let mut wide = Drawing::new(layout::MAX_SIDE + 1, 4);
    wide.push(Stroke::new(
        0,
        vec![
            Point::new(10., 1.),
            Point::new(20., 2.),
            Point::new(30., 2.),
            Point::new(40., 1.),
        ],
        1.0,
    ));
    let t = GrayImage {
        width: wide.width,
        height: wide.height,
        data: vec![1.0; wide.width as usize * 4],
    };
    let side_error = |r: Result<(), RenderError>| match r {
        Err(RenderError::Backend(m)) => assert!(m.contains("65535 px a side"), "{m}"),
        other => panic!("expected a side error, got {other:?}"),
    };
    side_error(g.render(&wide).map(|_| ()));
    side_error(g.loss_grad(&wide, &t).map(|_| ()));
    side_error(g.loss_grad_batch(&[(&wide, &t)]).remove(0).map(|_| ()));
    let limit = g.max_buffer_bytes();
    // The smallest square canvas whose transmittance image exceeds the binding limit.
    let side = ((limit / 4) as f64).sqrt().ceil() as u32 + 16;
    if side > 20_000 {
        return eprintln!("skipping: the device's limit ({limit} bytes) needs a {side} px canvas");
    }
    let mut d = Drawing::new(side, side);
    d.push(Stroke::new(
        0,
        vec![
            Point::new(10., 10.),
            Point::new(20., 20.),
            Point::new(30., 20.),
            Point::new(40., 10.),
        ],
        2.0,
    ));
    match g.render(&d) {
        Err(RenderError::Backend(m)) => assert!(m.contains("device's limit"), "{m}"),
        other => panic!("expected a size error, got {:?}", other.map(|i| i.width)),
    }
    // The device still works afterwards.
    let small = test_drawing(48, 40);
    assert!(g.render(&small).is_ok());
}

/// A sample's record holds at most `layout::SAMPLE_ROWS` rows: a batch whose largest
/// sample has more is refused, naming the limit, before anything is allocated.
#[test]
fn samples_of_too_many_rows_are_refused() {
    let Some(ctx) = context() else { return };
    let fp = |max_rows| linesplat::engine::render::gpu::pack::Footprint {
        largest: 1024,
        total: 4096,
        max_rows,
    };
    assert!(ctx.check_fits(fp(u64::from(layout::SAMPLE_ROWS))).is_ok());
    match ctx.check_fits(fp(u64::from(layout::SAMPLE_ROWS) + 1)) {
        Err(RenderError::Backend(m)) => {
            assert!(
                m.contains("rows") && m.contains(&layout::SAMPLE_ROWS.to_string()),
                "{m}"
            )
        }
        other => panic!("expected a rows error, got {other:?}"),
    }
}

#[test]
fn device_loss_fails_the_job_then_falls_back_to_the_cpu() {
    let g = match GpuRenderer::open(std::time::Duration::from_millis(1)) {
        Ok(g) => g,
        Err(e) => return eprintln!("skipping: {e}"),
    };
    let d = test_drawing(48, 40);
    let t = CpuRenderer::new().render(&d).unwrap();
    assert!(g.loss_grad(&d, &t).is_ok());
    g.destroy_device();
    match g.loss_grad(&d, &t) {
        Err(RenderError::Backend(m)) => assert!(m.contains("lost") || m.contains("GPU"), "{m}"),
        Ok(_) => panic!("a destroyed device still rendered"),
        Err(e) => panic!("unexpected error {e}"),
    }
    assert!(g.is_lost());
    let cpu = CpuRenderer::new().loss_grad(&d, &t).unwrap();
    let after = g.loss_grad(&d, &t).expect("CPU fallback");
    assert_eq!(after.loss, cpu.loss);
}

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
