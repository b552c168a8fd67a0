//! The device's Adam step (`shaders/adam.wgsl`) held to the CPU's (`optim::Adam::step`):
//! several steps on random gradients with decaying learning rates, for the groups of both
//! stages, on strokes of every kind the step treats apart (open, closed with a frozen point,
//! a degree-8 width stepped in the Bernstein basis with a texture, a frozen stroke).

use super::{context, gpu, noise, noisy_target, parse, shapes_drawing, test_drawing};
use kurbo::{Point, Vec2};
use linesplat::engine::bernstein;
use linesplat::engine::optim::{Adam, Groups, LearningRates, LOGIT_LIMIT, MIN_HALF_WIDTH};
use linesplat::engine::render::gpu::adam_pack::AdamPack;
use linesplat::engine::render::gpu::context::GpuContext;
use linesplat::engine::render::gpu::layout::{self, kernel_source, KERNELS};
use linesplat::engine::render::gpu::pack::JobPack;
use linesplat::engine::render::gpu::targets::SharedTarget;
use linesplat::engine::render::gpu::GpuRenderer;
use linesplat::engine::render::{KeptLayout, Renderer};
use linesplat::engine::splat::{self, DrawingGrad};
use linesplat::engine::stroke::{Drawing, Stroke, Texture};

/// Largest difference of a stepped parameter, device vs CPU (px for points and widths): the
/// device steps in f32; on llvmpipe the differences are below 1e-5.
const STEP_TOL: f64 = 1e-4;
/// Steps of each run.
const STEPS: usize = 6;
/// Iterations of a chain on the device.
const CHAIN: usize = 4;
/// Relative difference of a chain's loss at each iteration from the loss of the same
/// iteration run one call at a time (the chain adds the tile sums in f32, the CPU in f64).
const CHAIN_LOSS_RTOL: f64 = 1e-4;
/// Largest difference of a parameter after a chain from the same iterations one call at a
/// time with the CPU's Adam step (px for points and widths).
const CHAIN_TOL: f64 = 1e-3;

fn drawing() -> Drawing {
    let mut d = Drawing::new(64, 48);
    d.ink = 0.1;
    d.paper = 0.9;
    d.density = 1.2;
    let pts = |xy: &[(f64, f64)]| xy.iter().map(|&(x, y)| Point::new(x, y)).collect();
    d.push(Stroke::new(
        0,
        pts(&[(4.0, 4.0), (12.0, 6.0), (20.0, 3.0), (30.0, 8.0)]),
        3.0,
    ));
    let mut ring = Stroke::new(
        1,
        pts(&[
            (40.0, 10.0),
            (50.0, 12.0),
            (52.0, 24.0),
            (42.0, 26.0),
            (40.0, 10.0),
        ]),
        4.0,
    );
    ring.closed = true;
    ring.freeze.control_points.insert(2);
    d.push(ring);
    let mut brush = Stroke::new(
        2,
        pts(&[(6.0, 30.0), (20.0, 40.0), (34.0, 28.0), (58.0, 42.0)]),
        2.4,
    );
    brush.width = vec![1.2, 0.4, -0.3, 0.2, 0.1, -0.05, 0.02, 0.01, -0.01];
    let mut logits: Vec<f64> = noise(7, 4 * 8).iter().map(|x| 3.0 * x).collect();
    // Pushed past the clamp by its gradient below.
    logits[0] = LOGIT_LIMIT - 0.05;
    brush.texture = Texture {
        rows: 4,
        cols: 8,
        logits,
        k: 2.0,
        d: 0.1,
    };
    d.push(brush);
    let mut frozen = Stroke::new(3, pts(&[(10.0, 20.0), (30.0, 22.0)]), 2.0);
    frozen.freeze.stroke = true;
    d.push(frozen);
    d
}

/// The groups of the two stages of a fit (geometry, texture), by name.
fn stages() -> [(&'static str, Groups); 2] {
    let geometry = Groups {
        points: true,
        width: true,
        levels: true,
        ..Groups::default()
    };
    let texture = Groups {
        width: true,
        texture: true,
        density: true,
        levels: true,
        ..Groups::default()
    };
    [("geometry", geometry), ("texture", texture)]
}

/// A random gradient shaped like `d` (seeded), of a few units per parameter.
fn gradient(d: &Drawing, seed: u64) -> DrawingGrad {
    let mut g = DrawingGrad::zeros(d);
    let mut r = noise(seed, 4096).into_iter().map(|x| 40.0 * x);
    let mut next = || r.next().expect("enough noise");
    for sg in &mut g.strokes {
        for p in &mut sg.points {
            *p = Vec2::new(next(), next());
        }
        sg.width.iter_mut().for_each(|w| *w = next());
        sg.logits.iter_mut().for_each(|l| *l = next());
        sg.k = next();
        sg.d = next();
    }
    g.strokes[2].logits[0] = -5.0;
    g.ink = next();
    g.paper = next();
    g.density = next();
    g
}

/// Every parameter of `d` as (name, value), strokes in order.
fn parameters(d: &Drawing) -> Vec<(String, f64)> {
    let mut out = vec![
        ("ink".to_string(), d.ink),
        ("paper".into(), d.paper),
        ("density".into(), d.density),
    ];
    for s in &d.strokes {
        let id = s.id;
        for (i, p) in s.points.iter().enumerate() {
            out.push((format!("stroke {id} point {i} x"), p.x));
            out.push((format!("stroke {id} point {i} y"), p.y));
        }
        // A polynomial width as the step sees it, in the Bernstein basis: its monomials
        // come back from the device's change of basis in f32 with errors of about 1e-5 of
        // their size (tens of px at degree 8), which the width itself does not have.
        let width = match s.width.len() {
            1 => s.width.clone(),
            _ => bernstein::from_monomial(&s.width),
        };
        for (i, w) in width.iter().enumerate() {
            out.push((format!("stroke {id} width {i}"), *w));
        }
        for (i, l) in s.texture.logits.iter().enumerate() {
            out.push((format!("stroke {id} logit {i}"), *l));
        }
        out.push((format!("stroke {id} k"), s.texture.k));
        out.push((format!("stroke {id} d"), s.texture.d));
    }
    out
}

/// Holds `got` (from `what`) to the reference `want`, both from `d0`: every parameter the
/// reference moved within `tol`, at least `min_moved` of them, every one it left alone bit
/// for bit.
fn compare(
    stage: &str,
    what: &str,
    d0: &Drawing,
    want: &Drawing,
    got: &Drawing,
    tol: f64,
    min_moved: usize,
) {
    let (before, want, got) = (parameters(d0), parameters(want), parameters(got));
    let (mut moved, mut largest) = (0, 0f64);
    for ((name, b), ((_, w), (_, g))) in before.iter().zip(want.iter().zip(&got)) {
        if w == b {
            // What the CPU leaves alone (frozen, or not trained) stays bit for bit.
            assert_eq!(g.to_bits(), b.to_bits(), "{stage}: {name} moved ({what})");
            continue;
        }
        moved += 1;
        largest = largest.max((g - w).abs());
        assert!(
            (g - w).abs() <= tol,
            "{stage}: {name}: {what} {g}, reference {w} (from {b})"
        );
    }
    assert!(moved >= min_moved, "{stage}: only {moved} parameters moved");
    eprintln!("{stage}: {moved} parameters moved, {what} vs reference at most {largest:.2e}");
}

#[test]
fn device_adam_steps_as_the_cpu_does() {
    let Some(mut ctx) = context() else { return };
    for (stage, on) in stages() {
        let d0 = drawing();
        let steps: Vec<(DrawingGrad, LearningRates)> = (0..STEPS)
            .map(|i| {
                let lr = LearningRates::default().scaled(0.9f64.powi(i as i32));
                (gradient(&d0, 100 + i as u64), lr)
            })
            .collect();
        let mut cpu = d0.clone();
        let mut adam = Adam::new();
        for (g, lr) in &steps {
            adam.step(&mut cpu, g, lr, on);
        }
        let pack = AdamPack::new(&d0, on, &Adam::new()).expect("packs");
        let device_steps: Vec<(Vec<f32>, LearningRates)> =
            steps.iter().map(|(g, lr)| (pack.grads(g), *lr)).collect();
        let state = ctx.adam_steps(&pack, &device_steps).expect("device steps");
        let mut gpu = d0.clone();
        pack.apply(&mut gpu, &state.values);
        compare(stage, "device", &d0, &cpu, &gpu, STEP_TOL, 20);
        // The clamps held: the logit pushed up stops at the limit, every Bernstein
        // coefficient of the brush's width at the floor or above.
        if on.texture {
            assert_eq!(gpu.strokes[2].texture.logits[0], LOGIT_LIMIT);
        }
        let b = bernstein::from_monomial(&gpu.strokes[2].width);
        assert!(
            b.iter().all(|&c| c >= MIN_HALF_WIDTH - STEP_TOL),
            "{stage}: {b:?}"
        );
        // A closed stroke's ends stay one point.
        let ring = &gpu.strokes[1].points;
        assert_eq!(ring[0], ring[ring.len() - 1], "{stage}");
    }
}

/// Chains of iterations on the device end where the same iterations end one call at a time
/// (the backend's `loss_grad_kept` on a layout kept as long as each chain, the CPU's Adam
/// step), with the same loss at every iteration, for the groups of both stages; a chain
/// continues the optimiser state the one before it handed back.
#[test]
fn a_chain_on_the_device_runs_the_iterations_of_single_calls() {
    let (Some(mut ctx), Some(backend)) = (context(), gpu()) else {
        return;
    };
    // shapes_drawing: the kept layout follows split bands (interior samples), a closed
    // stroke and several segments on the device too. Without its dot: once the first step
    // has moved a dot's control points apart (Adam moves each by about its rate), the frames
    // of that curve of a tenth of a pixel differ in f32 and f64 enough to move the loss of
    // the next iteration by 1e-3 (with or without the layout following it).
    let mut shapes = shapes_drawing();
    shapes.strokes.pop();
    for (name, d0) in [("plain", test_drawing(96, 80)), ("shapes", shapes)] {
        chain_matches_single_calls(&mut ctx, &backend, name, d0);
    }
}

fn chain_matches_single_calls(
    ctx: &mut GpuContext,
    backend: &GpuRenderer,
    name: &str,
    d0: Drawing,
) {
    let mut shifted = d0.clone();
    for s in &mut shifted.strokes {
        s.points.iter_mut().for_each(|p| *p += Vec2::new(0.7, -0.4));
    }
    let target = noisy_target(&shifted, 3);
    let npix = (d0.width * d0.height) as f64;
    let lrs: Vec<LearningRates> = (0..CHAIN)
        .map(|i| LearningRates::default().scaled(0.9f64.powi(i as i32)))
        .collect();
    for (stage, on) in stages() {
        let stage = &format!("{name} {stage}");
        let mut want = d0.clone();
        let mut adam = Adam::new();
        let mut kept = KeptLayout::new(CHAIN as u32 / 2);
        let mut want_losses = Vec::new();
        for lr in &lrs {
            let mut lg = backend
                .loss_grad_kept(&want, &target, &mut kept)
                .expect("one call");
            want_losses.push(lg.loss);
            // As the fit steps: on the loss times the pixel count.
            lg.grad.scale(npix);
            adam.step(&mut want, &lg.grad, lr, on);
        }
        // Two chains of half the iterations, each on a layout of its own and the second
        // continuing the optimiser the first handed back.
        let mut got = d0.clone();
        let mut got_adam = Adam::new();
        let mut losses = Vec::new();
        for half in lrs.chunks(CHAIN / 2) {
            let mut layout = splat::Splats::default();
            splat::expand_samples_into(&got, &mut layout);
            let pack = JobPack::new_chain(&got, &layout, Some(SharedTarget::new(&target.data)));
            let adam_pack = AdamPack::new(&got, on, &got_adam).expect("packs");
            let chain = ctx.chain(&pack, &adam_pack, half).expect("chain");
            adam_pack.finish(&mut got, &mut got_adam, &chain.state, half.len() as u32);
            losses.extend(chain.losses);
        }
        assert_eq!(losses.len(), CHAIN);
        for (i, (&g, &w)) in losses.iter().zip(&want_losses).enumerate() {
            let rel = (g as f64 - w).abs() / w;
            assert!(
                rel <= CHAIN_LOSS_RTOL,
                "{stage}, iteration {i}: chain loss {g}, single calls {w}"
            );
        }
        assert!(
            want_losses[CHAIN - 1] < want_losses[0],
            "{stage}: the iterations fit ({want_losses:?})"
        );
        compare(stage, "chain", &d0, &want, &got, CHAIN_TOL, 10);
    }
}

/// Chains of two drawings in one batch (their own learning rates) give what each gives
/// alone: the same parameters, moments and losses.
#[test]
fn chains_batched_together_give_what_each_gives_alone() {
    let Some(mut ctx) = context() else { return };
    let on = stages()[0].1;
    let drawings = [test_drawing(96, 80), test_drawing(70, 45)];
    let jobs: Vec<(JobPack, AdamPack, Vec<LearningRates>)> = drawings
        .iter()
        .enumerate()
        .map(|(j, d)| {
            let mut shifted = d.clone();
            for s in &mut shifted.strokes {
                s.points
                    .iter_mut()
                    .for_each(|p| *p += Vec2::new(0.5, 0.3 * j as f64));
            }
            let target = noisy_target(&shifted, 5 + j as u64);
            let mut layout = splat::Splats::default();
            splat::expand_samples_into(d, &mut layout);
            let pack = JobPack::new_chain(d, &layout, Some(SharedTarget::new(&target.data)));
            let adam = AdamPack::new(d, on, &Adam::new()).expect("packs");
            let lrs = (0..3)
                .map(|i| LearningRates::default().scaled(0.8f64.powi(i + j as i32)))
                .collect();
            (pack, adam, lrs)
        })
        .collect();
    let refs: Vec<(&JobPack, &AdamPack, &[LearningRates])> =
        jobs.iter().map(|(p, a, l)| (p, a, l.as_slice())).collect();
    let together = ctx.chains(&refs).expect("chains together");
    assert_eq!(together.len(), 2);
    for (j, (p, a, l)) in refs.iter().enumerate() {
        let alone = ctx.chain(p, a, l).expect("chain alone");
        let t = &together[j];
        assert_eq!(t.losses.len(), 3);
        for (x, y) in t.losses.iter().zip(&alone.losses) {
            assert!((x - y).abs() <= 1e-6 * y.abs(), "job {j}: loss {x} vs {y}");
        }
        for (name, x, y) in [
            ("values", &t.state.values, &alone.state.values),
            ("m", &t.state.m, &alone.state.m),
            ("v", &t.state.v, &alone.state.v),
        ] {
            assert_eq!(x.len(), y.len(), "job {j}: {name}");
            for (i, (a, b)) in x.iter().zip(y).enumerate() {
                assert!(
                    (a - b).abs() <= 1e-6 * (1.0 + b.abs()),
                    "job {j}: {name}[{i}] {a} vs {b}"
                );
            }
        }
        assert_ne!(t.state.values, a.values, "job {j} moved");
    }
    // Chains of different lengths are not one batch.
    let short = [refs[0], (refs[1].0, refs[1].1, &refs[1].2[..2])];
    assert!(ctx.chains(&short).is_err());
}

#[test]
fn adam_structs_match_wgsl() {
    use std::mem::{offset_of, size_of};
    let src = KERNELS
        .iter()
        .find(|k| k.0 == "adam")
        .expect("adam kernel")
        .1;
    let module = parse(&kernel_source(src));
    let find = |name: &str| {
        let ty = module
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("WGSL struct {name} missing"))
            .1;
        let naga::TypeInner::Struct { members, span } = &ty.inner else {
            panic!("{name} is not a struct");
        };
        let offsets: Vec<usize> = members.iter().map(|m| m.offset as usize).collect();
        (*span as usize, offsets)
    };
    type P = layout::GpuAdamParams;
    type E = layout::GpuAdamEntry;
    assert_eq!(
        find("AdamParams"),
        (
            size_of::<P>(),
            vec![
                offset_of!(P, n_entries),
                offset_of!(P, groups_x),
                offset_of!(P, step),
                offset_of!(P, n_jobs),
            ]
        )
    );
    type R = layout::GpuRates;
    assert_eq!(
        find("Rates"),
        (
            size_of::<R>(),
            vec![
                offset_of!(R, points),
                offset_of!(R, width),
                offset_of!(R, texture),
                offset_of!(R, kd),
                offset_of!(R, levels),
                offset_of!(R, density),
                offset_of!(R, _pad0),
                offset_of!(R, _pad1),
            ]
        )
    );
    assert_eq!(
        find("AdamEntry"),
        (
            size_of::<E>(),
            vec![
                offset_of!(E, start),
                offset_of!(E, grad),
                offset_of!(E, n_points),
                offset_of!(E, n_widths),
                offset_of!(E, n_cells),
                offset_of!(E, flags),
                offset_of!(E, t),
                offset_of!(E, first_point),
                offset_of!(E, scale),
                offset_of!(E, owner),
                offset_of!(E, job),
                offset_of!(E, _pad1),
            ]
        )
    );
    type J = layout::GpuChainJob;
    assert_eq!(
        find("ChainJob"),
        (
            size_of::<J>(),
            vec![
                offset_of!(J, grad),
                offset_of!(J, first_stroke),
                offset_of!(J, n_strokes),
                offset_of!(J, n_tiles),
            ]
        )
    );
    assert_eq!(size_of::<P>() % 16, 0, "a uniform");
}
