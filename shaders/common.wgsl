// common.wgsl: the structs shared with Rust (src/engine/render/gpu/layout.rs mirrors them, and a
// test checks sizes and offsets) and the helpers every kernel uses. Prepended to each kernel,
// after the model constants that layout.rs generates from the Rust ones (ALPHA_MAX, F_MIN,
// F_MAX, EDGE_EXTENT, SIGMA_*, INTERIOR_SIGMA, EDGE_ROWS, BAND_*, SAMPLE_*).

// One Gaussian in f32, with its ±3σ pixel box [x0, x1) × [y0, y1) computed on the CPU by the
// same rule as the reference (render::cpu::pixel_range), in the job's own pixel coordinates,
// packed as u16 pairs: xs = x0 | x1 << 16, ys = y0 | y1 << 16 (box_of unpacks them; tile_span
// gives the tiles the box meets).
struct Gaussian {
    x: f32,
    y: f32,
    sigma: f32,
    opacity: f32,
    xs: u32,
    ys: u32,
}

// The Gaussian's box as (x0, x1, y0, y1).
fn box_of(g: Gaussian) -> vec4<u32> {
    return vec4<u32>(g.xs & 0xffffu, g.xs >> 16u, g.ys & 0xffffu, g.ys >> 16u);
}

// A TILE × TILE block of one job's image; its Gaussians are entries[start..end]. Written on
// the device by bin.wgsl.
struct Tile {
    job: u32,
    px0: u32,
    py0: u32,
    start: u32,
    end: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// One drawing of the batch: its canvas, where its pixels start in the packed images, the
// constants of its loss (ink, paper - ink, 1 / pixel count), where its Gaussians and tiles
// start in the batch's arrays (its tiles are tiles_x wide, row-major), and its density ρ.
struct Job {
    width: u32,
    height: u32,
    pix_offset: u32,
    target_offset: u32,
    ink: f32,
    span: f32,
    inv_n: f32,
    gauss_offset: u32,
    tile_offset: u32,
    tiles_x: u32,
    rho: f32,
    _pad1: u32,
}

// One (Gaussian, tile) overlap. Entries are sorted by tile, then by Gaussian index (the
// reference's compositing order).
struct Entry {
    gauss: u32,
    tile: u32,
}

// Counts of the batch, and the x extent of each kernel's 2D dispatch grid (a grid is 2D only
// because one dimension holds at most 65535 workgroups): groups_x_tiles for one workgroup per
// tile, groups_x_tiles_1d for one invocation per tile.
struct Params {
    n_tiles: u32,
    n_entries: u32,
    n_gauss: u32,
    n_samples: u32,
    groups_x_tiles: u32,
    groups_x_entries: u32,
    groups_x_gauss: u32,
    groups_x_samples: u32,
    n_jobs: u32,
    groups_x_tiles_1d: u32,
    n_strokes: u32,
    groups_x_strokes: u32,
}

// One centerline sample of the batch (layout.rs GpuSample; stroke: its stroke, whose
// StrokeRef names its job and table): its rows are Gaussians first .. first + rows, made
// from it by rows.wgsl and pulled back to it by adjoint.wgsl (which evaluate its frame, band
// extent and texture lookup from its Frame and its stroke's current parameters:
// expansion.wgsl's sample_frame, sample_extent, sample_mass, tex_along). code: the row
// count, the band and SAMPLE_ALONG in one word (sample_rows, sample_band, sample_along);
// with SAMPLE_ALONG each row reads the stroke's texture at its own across-coordinate,
// without it every row reads the value at the centerline. cell: the length of centerline
// the sample stands for, px.
struct Sample {
    first: u32,
    code: u32,
    stroke: u32,
    cell: f32,
}

fn sample_rows(smp: Sample) -> u32 {
    return smp.code & SAMPLE_ROWS;
}

fn sample_band(smp: Sample) -> u32 {
    return (smp.code >> SAMPLE_BAND_SHIFT) & 3u;
}

fn sample_along(smp: Sample) -> bool {
    return (smp.code & SAMPLE_ALONG) != 0u;
}

// Where a sample sits on its stroke (layout.rs GpuFrame): seg is the segment of a body
// sample, or on caps FRAME_CAP (| FRAME_AT_END) | the end tangent's other control point (the
// end point itself where there is no tangent); t the Bézier parameter (caps: the distance u
// past the end); t_norm the normalised arc length (0 or 1 on caps).
struct Frame {
    seg: u32,
    t: f32,
    t_norm: f32,
}

// One stroke of the batch (layout.rs GpuStroke): its samples, where its gradient goes
// (2 points + widths + cells + 3 floats), its table in `tex` (rows, cols, then as f32 bits
// k, d, the width coefficients and the cells' opacity) and its first control point in the
// batch's points.
struct StrokeRef {
    sample_start: u32,
    sample_end: u32,
    grad: u32,
    points: u32,
    widths: u32,
    tex: u32,
    first_point: u32,
    job: u32,
}

const TILE: u32 = 8u;

// Linear workgroup index of a 2D dispatch grid `groups_x` workgroups wide.
fn group_index(wg: vec3<u32>, groups_x: u32) -> u32 {
    return wg.x + wg.y * groups_x;
}

// The tiles a Gaussian's box meets, [tx0, tx1) × [ty0, ty1) in its job's tile grid, as
// (tx0, tx1, ty0, ty1); all zero for an empty box (render::gpu::reference::tile_span has the same
// rule).
fn tile_span(g: Gaussian) -> vec4<u32> {
    let b = box_of(g);
    if b.x >= b.y || b.z >= b.w {
        return vec4<u32>(0u);
    }
    return vec4<u32>(b.x / TILE, (b.y - 1u) / TILE + 1u, b.z / TILE, (b.w - 1u) / TILE + 1u);
}

// Whether pixel (px, py) lies inside the Gaussian's box.
fn in_box(g: Gaussian, px: u32, py: u32) -> bool {
    let b = box_of(g);
    return px >= b.x && px < b.y && py >= b.z && py < b.w;
}

// exp(-r² / 2σ²) at the centre of pixel (px, py): the Gaussian's weight before opacity.
fn weight(g: Gaussian, px: u32, py: u32) -> f32 {
    let dx = f32(px) + 0.5 - g.x;
    let dy = f32(py) + 0.5 - g.y;
    return exp(-(dx * dx + dy * dy) / (2.0 * g.sigma * g.sigma));
}
