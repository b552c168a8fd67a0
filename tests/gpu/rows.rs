//! The device's rows (rows.wgsl) against the f64 expansion: the Gaussians' centres, scales,
//! opacities and pixel boxes, within tolerances named here.

use super::{context, shapes_drawing, star, test_drawing};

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
    use linesplat::engine::render::gpu::{
        batch::Batch, pack::JobPack, reference::reference_gaussians,
    };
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
