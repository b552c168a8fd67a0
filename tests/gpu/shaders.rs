//! The WGSL kernels without a device: every kernel parses and validates with naga and has
//! its entry point, and the Rust structs shared with WGSL have naga's sizes and offsets.

use super::parse;
use linesplat::engine::render::gpu::layout::{self, kernel_source, KERNELS};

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
