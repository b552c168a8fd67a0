//! What the device refuses and survives: a canvas too large and samples of too many rows are
//! refused before anything is allocated, and a lost device fails the job, which the CPU then
//! runs.

use super::{context, gpu, test_drawing};
use kurbo::Point;
use linesplat::engine::render::cpu::CpuRenderer;
use linesplat::engine::render::gpu::layout::{self};
use linesplat::engine::render::gpu::GpuRenderer;
use linesplat::engine::render::{GrayImage, RenderError, Renderer};
use linesplat::engine::stroke::{Drawing, Stroke};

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
    let fp = |max_rows| linesplat::engine::render::gpu::batch::Footprint {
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
