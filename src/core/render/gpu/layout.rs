//! The structs shared with WGSL (shaders/common.wgsl) and the shader sources.
//!
//! Each struct is `#[repr(C)]`, `bytemuck::Pod`, and made only of 4-byte scalars padded to a
//! multiple of 16 bytes where WGSL needs it, so its Rust layout equals the WGSL layout; the
//! `layout_matches_wgsl` test checks every size and field offset against naga's layouter.

use bytemuck::{Pod, Zeroable};

/// One Gaussian in f32 with its pixel box (WGSL `Gaussian`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuGaussian {
    pub x: f32,
    pub y: f32,
    pub sigma: f32,
    pub opacity: f32,
    pub x0: u32,
    pub x1: u32,
    pub y0: u32,
    pub y1: u32,
}

/// A tile of one job's image and its entry range (WGSL `Tile`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuTile {
    pub job: u32,
    pub px0: u32,
    pub py0: u32,
    pub start: u32,
    pub end: u32,
    pub _pad0: u32,
    pub _pad1: u32,
    pub _pad2: u32,
}

/// One drawing of a batch (WGSL `Job`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuJob {
    pub width: u32,
    pub height: u32,
    pub pix_offset: u32,
    pub _pad0: u32,
    pub ink: f32,
    pub span: f32,
    pub inv_n: f32,
    pub _pad1: f32,
}

/// One (Gaussian, tile) overlap (WGSL `Entry`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuEntry {
    pub gauss: u32,
    pub tile: u32,
}

/// Counts and dispatch grid widths (WGSL `Params`, a uniform).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuParams {
    pub n_tiles: u32,
    pub n_entries: u32,
    pub n_gauss: u32,
    pub _pad0: u32,
    pub groups_x_tiles: u32,
    pub groups_x_entries: u32,
    pub groups_x_gauss: u32,
    pub _pad1: u32,
}

/// Tile edge in pixels (WGSL `TILE`).
pub const TILE: u32 = 8;
/// Invocations per workgroup of the 1D kernels (backward, reduce).
pub const GROUP_1D: u32 = 64;

/// The shared WGSL helpers, prepended to every kernel.
pub const COMMON_WGSL: &str = include_str!("../../../../shaders/common.wgsl");

/// The kernels: (name, source without the common part).
pub const KERNELS: [(&str, &str); 4] = [
    ("forward", include_str!("../../../../shaders/forward.wgsl")),
    ("loss", include_str!("../../../../shaders/loss.wgsl")),
    (
        "backward",
        include_str!("../../../../shaders/backward.wgsl"),
    ),
    ("reduce", include_str!("../../../../shaders/reduce.wgsl")),
];

/// Full source of a kernel: the common file, then the kernel.
pub fn kernel_source(kernel: &str) -> String {
    format!("{COMMON_WGSL}\n{kernel}")
}
