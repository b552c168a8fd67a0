//! The device's tile binning (bin.wgsl, scan.wgsl) against the CPU's counting sort, and an
//! entry bound that does not hold failing with an error that names it.

use super::{context, same, star, test_drawing};
use linesplat::engine::stroke::Drawing;

/// The device's tile binning (bin.wgsl, scan.wgsl) equals the CPU's counting sort, array for
/// array: alone and batched, with a job of no Gaussians, boxes clipped at the canvas, tiles
/// of one, of hundreds and of thousands of entries, and canvases that are no multiple of
/// the tile.
#[test]
fn device_binning_equals_the_reference() {
    use linesplat::engine::render::gpu::{batch::Batch, pack::JobPack, reference::reference_bins};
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
    use linesplat::engine::render::gpu::targets::SharedTarget;
    use linesplat::engine::render::gpu::{batch::Batch, pack::JobPack, reference::reference_bins};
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
