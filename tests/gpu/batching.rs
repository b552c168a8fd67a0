//! The scheduler: concurrent callers get the results of separate calls, gathered into one
//! submission, and targets are uploaded once and kept apart on the device.

use super::{flat, gpu, noise, test_drawing, LOSS_RTOL};
use linesplat::engine::render::cpu::{CpuRenderer, ReferenceRenderer};
use linesplat::engine::render::gpu::GpuRenderer;
use linesplat::engine::render::{GrayImage, KeptLayout, Renderer};
use linesplat::engine::stroke::Drawing;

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
