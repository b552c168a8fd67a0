//! CPU renderers: a plain f64 [`reference`](mod@reference) that defines the model, and a [`fast`] path
//! (f32, image bands per thread, separable exponentials) held to the reference by tests.
//!
//! Both evaluate each Gaussian over the pixel centres inside its `±3σ` box ([`pixel_range`]):
//! the truncation is part of the model, shared by every backend.

pub mod fast;
pub mod reference;

pub use fast::CpuRenderer;
pub use reference::ReferenceRenderer;

use crate::engine::splat::profile::BOX_SIGMAS;

/// Pixel index range `[lo, hi)` whose centres `i + 0.5` lie within `±3σ` of `c`, clipped to
/// `[0, n)`. Empty when the box misses the canvas, and where `c ± 3σ` is NaN.
///
/// Rounded with truncating casts of values already clipped to `[0, n]`, where truncation is
/// the floor: `f64::ceil` and `floor` are libm calls on baseline x86-64 (no SSE4.1 rounding
/// instruction), and this runs once per Gaussian and axis in every renderer and in the GPU
/// pack. Equal to the `ceil` / `floor` form for every input but NaN (test below).
#[inline]
pub fn pixel_range(c: f64, sigma: f64, n: u32) -> (usize, usize) {
    let r = BOX_SIGMAS * sigma;
    let (lo, hi) = (c - r - 0.5, c + r - 0.5);
    let nf = f64::from(n);
    // (Written so that NaN takes this branch: comparisons with NaN are false.)
    if n == 0 || !(hi >= 0.0 && lo < nf) {
        return (0, 0);
    }
    // ceil(lo), clamped at 0: lo < n here.
    let lo_c = if lo <= 0.0 {
        0
    } else {
        let t = lo as u32;
        t + u32::from(f64::from(t) < lo)
    };
    // floor(hi) + 1, clamped at n: hi ≥ 0 here.
    let hi_f = hi.min(nf - 1.0) as u32 + 1;
    if lo_c >= hi_f {
        (0, 0)
    } else {
        (lo_c as usize, hi_f as usize)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::render::{GrayImage, KeptLayout, RenderError, Renderer};
    use crate::engine::stroke::{Drawing, Stroke};
    use kurbo::Point;

    /// A canvas of 10¹⁰ pixels (40 GB a raster) is refused by every entry point of both CPU
    /// renderers before anything of its size is allocated; it aborted the process before.
    #[test]
    fn a_canvas_over_the_limit_is_refused_not_allocated() {
        let mut d = Drawing::new(100_000, 100_000);
        let pts = [(10., 10.), (20., 20.), (30., 20.), (40., 10.)];
        d.push(Stroke::new(
            0,
            pts.map(|(x, y)| Point::new(x, y)).to_vec(),
            2.0,
        ));
        // The canvas is checked before the target's size: a small target is enough.
        let t = GrayImage {
            width: 1,
            height: 1,
            data: vec![1.0],
        };
        let refused = |what: &str, r: Result<(), RenderError>| match r {
            Err(RenderError::InvalidDrawing(m)) => assert!(
                m.contains("the canvas is 100000x100000") && m.contains("268435456 pixels"),
                "{what}: {m}"
            ),
            other => panic!("{what}: expected the canvas refused, got {other:?}"),
        };
        let fast = CpuRenderer::new();
        for r in [&fast as &dyn Renderer, &ReferenceRenderer] {
            refused("render", r.render(&d).map(|_| ()));
            refused("loss_grad", r.loss_grad(&d, &t).map(|_| ()));
            let mut kept = KeptLayout::new(4);
            refused(
                "loss_grad_kept",
                r.loss_grad_kept(&d, &t, &mut kept).map(|_| ()),
            );
            refused("render_batch", r.render_batch(&[&d]).remove(0).map(|_| ()));
            let batch = r.loss_grad_batch(&[(&d, &t)]).remove(0);
            refused("loss_grad_batch", batch.map(|_| ()));
        }
    }

    /// The rule as first written, with libm's rounding.
    fn pixel_range_libm(c: f64, sigma: f64, n: u32) -> (usize, usize) {
        let r = BOX_SIGMAS * sigma;
        let lo = (c - r - 0.5).ceil().max(0.0);
        let hi = ((c + r - 0.5).floor() + 1.0).min(n as f64);
        if lo >= hi || lo.is_nan() || hi.is_nan() {
            return (0, 0);
        }
        (lo as usize, hi as usize)
    }

    #[test]
    fn pixel_range_equals_the_ceil_floor_form() {
        let specials = [
            0.0,
            -0.0,
            0.5,
            -0.5,
            1.0,
            -1.0,
            1e-300,
            -1e-300,
            1e300,
            -1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            f64::MAX,
            f64::MIN_POSITIVE,
        ];
        let mut cases = Vec::new();
        for &c in &specials {
            for &s in &specials {
                cases.push((c, s));
            }
        }
        // Box ends on and around pixel centres (integers and halves: where rounding turns).
        for i in -40..=1100 {
            for &s in &[0.0, 1.0 / 6.0, 0.5 / 3.0, 1.0 / 3.0, 0.55, 2.5] {
                let c = i as f64 * 0.5;
                for dc in [-1e-12, 0.0, 1e-12] {
                    cases.push((c + dc, s));
                }
            }
        }
        // Random boxes in and around the canvas.
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..200_000 {
            cases.push((next() * 1200.0 - 100.0, next() * next() * 40.0));
        }
        for n in [0, 1, 2, 7, 512, 1000] {
            for &(c, s) in &cases {
                if (c - BOX_SIGMAS * s).is_nan() || (c + BOX_SIGMAS * s).is_nan() {
                    // The first form lost NaN in `max` / `min` and gave (0, n) for some;
                    // a Gaussian at NaN covers no pixel (as in the fast renderer).
                    assert_eq!(pixel_range(c, s, n), (0, 0), "c {c}, sigma {s}, n {n}");
                    continue;
                }
                assert_eq!(
                    pixel_range(c, s, n),
                    pixel_range_libm(c, s, n),
                    "c {c}, sigma {s}, n {n}"
                );
            }
        }
    }
}
