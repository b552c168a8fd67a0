//! The structs shared with WGSL (shaders/common.wgsl) and the shader sources.
//!
//! Each struct is `#[repr(C)]`, `bytemuck::Pod`, and made only of 4-byte scalars padded to a
//! multiple of 16 bytes where WGSL needs it, so its Rust layout equals the WGSL layout; the
//! `layout_matches_wgsl` test checks every size and field offset against naga's layouter.

use bytemuck::{Pod, Zeroable};

/// One Gaussian in f32 with its pixel box (WGSL `Gaussian`), 24 bytes: the box's ends are
/// u16 pairs (`x0 | x1 << 16`), so canvases are at most [`MAX_SIDE`] px a side.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuGaussian {
    pub x: f32,
    pub y: f32,
    pub sigma: f32,
    pub opacity: f32,
    /// `x0 | x1 << 16`: the box's columns `[x0, x1)`.
    pub xs: u32,
    /// `y0 | y1 << 16`: the box's rows `[y0, y1)`.
    pub ys: u32,
}

/// Largest canvas side the GPU backend draws (the box ends are u16).
pub const MAX_SIDE: u32 = u16::MAX as u32;

impl GpuGaussian {
    /// Packs a box end pair (each clamped to [`MAX_SIDE`]: the renderer refuses larger
    /// canvases before packing).
    pub fn pair(lo: u32, hi: u32) -> u32 {
        lo.min(MAX_SIDE) | hi.min(MAX_SIDE) << 16
    }

    /// The box's columns `[x0, x1)`.
    pub fn x_range(&self) -> (u32, u32) {
        (self.xs & 0xffff, self.xs >> 16)
    }

    /// The box's rows `[y0, y1)`.
    pub fn y_range(&self) -> (u32, u32) {
        (self.ys & 0xffff, self.ys >> 16)
    }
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
    /// Offset of the job's target in the device's target buffer ([`super::targets`]), or
    /// [`NO_TARGET`].
    pub target_offset: u32,
    pub ink: f32,
    pub span: f32,
    pub inv_n: f32,
    /// The job's first Gaussian and first tile in the batch; its tile grid's width.
    pub gauss_offset: u32,
    pub tile_offset: u32,
    pub tiles_x: u32,
    /// The drawing's Gaussian density ρ.
    pub rho: f32,
    pub _pad1: u32,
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
    pub n_samples: u32,
    pub groups_x_tiles: u32,
    pub groups_x_entries: u32,
    pub groups_x_gauss: u32,
    pub groups_x_samples: u32,
    pub n_jobs: u32,
    /// Grid width of the kernels with one invocation (not one workgroup) per tile.
    pub groups_x_tiles_1d: u32,
    pub n_strokes: u32,
    pub groups_x_strokes: u32,
}

/// One centerline sample (WGSL `Sample`, 16 bytes): what the layout fixed of it (its first
/// Gaussian, rows, band, texture kind, stroke and the length of centerline it stands for);
/// with its [`GpuFrame`], where it sits on its stroke, the device evaluates everything else
/// from the stroke's current parameters (`shaders/expansion.wgsl`'s `sample_frame` and
/// `sample_eval`): the frame from the control points, the band extent from the width
/// polynomial and the band calibration, the mass coefficient, the texture lookup from `k`,
/// `d` and the texture table (all in the stroke's table, [`GpuStroke::tex`]). Its job is its
/// stroke's ([`GpuStroke::job`]). `shaders/rows.wgsl` makes its rows' Gaussians from it,
/// `adjoint.wgsl` pulls their gradients back to it. It is what goes up per sample every
/// iteration, so it holds only what the layout fixes, in four words: the job and the texture
/// table come from the stroke, rows, band and texture kind share one code word, and the
/// extent, mass and texture lookup, which follow the parameters, are evaluated on the device.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuSample {
    /// First Gaussian (batch numbering).
    pub first: u32,
    /// The row count (bits under [`SAMPLE_BAND_SHIFT`]), the band ([`BAND_FULL`],
    /// [`BAND_EDGE`] or [`BAND_INTERIOR`], from bit [`SAMPLE_BAND_SHIFT`]) and
    /// [`SAMPLE_ALONG`] where the rows read the stroke's texture table (a texture of
    /// several rows), not one value per sample: [`GpuSample::encode`] / [`GpuSample::rows`];
    /// [`SAMPLE_SLOTTED`] in a chain.
    pub code: u32,
    /// The sample's stroke (batch numbering: an index in the strokes, [`GpuStroke`]).
    pub stroke: u32,
    /// Length of centerline the sample stands for, px (the mass coefficient's `along`).
    pub cell: f32,
}

/// [`GpuSample::code`]: the band sits from this bit (two bits) ...
pub const SAMPLE_BAND_SHIFT: u32 = 28;
/// ... this bit says the rows read the texture table (a texture of several rows) ...
pub const SAMPLE_ALONG: u32 = 1 << 30;
/// ... and the row count is the bits under the band: at most this many rows per sample.
pub const SAMPLE_ROWS: u32 = (1 << SAMPLE_BAND_SHIFT) - 1;
/// [`GpuSample::code`] bit of a sample packed for a chain
/// ([`super::pack::JobPack::refill_chain`]): its Gaussian slots run up to the next sample's
/// `first` (the batch's Gaussian count after the last sample), and `shaders/rows.wgsl` sets
/// its row count from its band extent within them each iteration (splat's `follow_stroke`).
pub const SAMPLE_SLOTTED: u32 = 1 << 31;

impl GpuSample {
    /// [`GpuSample::code`] of `rows` rows of `band`, reading the texture table when `along`.
    /// The row count saturates at [`SAMPLE_ROWS`]: a batch with a sample of more rows is
    /// refused before anything is sent (`Footprint::max_rows`, checked by
    /// `GpuContext::check_fits`), so a saturated code never reaches the device.
    pub fn encode(rows: usize, band: u32, along: bool) -> u32 {
        let rows = u32::try_from(rows).map_or(SAMPLE_ROWS, |r| r.min(SAMPLE_ROWS));
        rows | band << SAMPLE_BAND_SHIFT | if along { SAMPLE_ALONG } else { 0 }
    }

    /// The sample's row count.
    pub fn rows(&self) -> u32 {
        self.code & SAMPLE_ROWS
    }

    /// The sample's band code.
    pub fn band(&self) -> u32 {
        (self.code >> SAMPLE_BAND_SHIFT) & 3
    }

    /// Whether its rows read the stroke's texture table.
    pub fn along(&self) -> bool {
        self.code & SAMPLE_ALONG != 0
    }
}

/// [`GpuJob::target_offset`] of a job without a target (a forward-only render).
pub const NO_TARGET: u32 = u32::MAX;
/// [`GpuSample::band`] codes.
pub const BAND_FULL: u32 = 0;
pub const BAND_EDGE: u32 = 1;
pub const BAND_INTERIOR: u32 = 2;

/// Where one sample sits on its stroke (WGSL `Frame`, 12 bytes), from which the kernels
/// evaluate its frame and the frame's derivatives (`shaders/expansion.wgsl`'s
/// `sample_frame`, from the batch's control points), its width and texture lookup
/// (`sample_eval`), and `shaders/adjoint.wgsl` pulls its gradient back to the control points
/// and the width (the CPU model is `sample_adjoint` in [`crate::engine::splat`]).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuFrame {
    /// Body samples: the segment. Caps: [`FRAME_CAP`], with
    /// [`FRAME_AT_END`] at the end, and the index of the end tangent's other control point
    /// (the end point's own where the stroke has no tangent).
    pub seg: u32,
    /// Body: the Bézier parameter. Caps: the distance `u` beyond the end, px.
    pub t: f32,
    pub t_norm: f32,
}

/// [`GpuFrame::seg`] flags, and the mask of its index.
pub const FRAME_CAP: u32 = 1 << 31;
pub const FRAME_AT_END: u32 = 1 << 30;
pub const FRAME_INDEX: u32 = FRAME_AT_END - 1;
/// Most control points of a stroke the GPU backend takes ([`GpuFrame::seg`] holds an index
/// up to [`FRAME_INDEX`]).
pub const MAX_POINTS: usize = FRAME_INDEX as usize;

/// One stroke of a batch (WGSL `StrokeRef`, 32 bytes): where `shaders/stroke_grad.wgsl`
/// finds its samples and texture and writes its gradient ([`grad_len`] floats: the control
/// points' x and y, the width coefficients, the texture logits, then k, d and the stroke's
/// share of the density gradient).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuStroke {
    /// The stroke's samples `[sample_start, sample_end)` (batch numbering).
    pub sample_start: u32,
    pub sample_end: u32,
    /// First float of the stroke's gradient in the batch's gradient array.
    pub grad: u32,
    pub points: u32,
    pub widths: u32,
    /// Offset of the stroke's table in the batch's texture array: the texture's rows and
    /// cols, then as f32 bits its `k` and `d`, the `widths` width coefficients and the cells'
    /// opacity (row-major); [`STROKE_TABLE_HEAD`] words before the width coefficients.
    pub tex: u32,
    /// Index of the stroke's first control point in the batch's points (x, y in f32).
    pub first_point: u32,
    /// The stroke's job in the batch.
    pub job: u32,
}

/// Words of a stroke's table ([`GpuStroke::tex`]) before its width coefficients: rows, cols,
/// `k`, `d` (WGSL `TABLE_HEAD`).
pub const STROKE_TABLE_HEAD: u32 = 4;

/// Floats of a stroke's gradient on the device ([`GpuStroke`]): `points` control points,
/// `widths` width coefficients, `cells` texture cells.
pub fn grad_len(points: usize, widths: usize, cells: usize) -> usize {
    2 * points + widths + cells + 3
}

/// Tile edge in pixels (WGSL `TILE`).
pub const TILE: u32 = 8;
/// Invocations per workgroup of the 1D kernels (backward, reduce, adjoint, the binning's
/// per-Gaussian, per-tile and per-entry passes).
pub const GROUP_1D: u32 = 64;
/// Counts one workgroup of shaders/scan.wgsl scans.
pub const SCAN_BLOCK: u32 = 1024;

/// The shared WGSL helpers, prepended to every kernel.
pub const COMMON_WGSL: &str = include_str!("../../../../shaders/common.wgsl");

const BIN_WGSL: &str = include_str!("../../../../shaders/bin.wgsl");
const SCAN_WGSL: &str = include_str!("../../../../shaders/scan.wgsl");
/// The row kernels, each after the expansion helpers they share (expansion.wgsl).
const ROWS_WGSL: &str = concat!(
    include_str!("../../../../shaders/expansion.wgsl"),
    include_str!("../../../../shaders/rows.wgsl")
);
const ADJOINT_WGSL: &str = concat!(
    include_str!("../../../../shaders/expansion.wgsl"),
    include_str!("../../../../shaders/adjoint.wgsl")
);
const ADAM_WGSL: &str = include_str!("../../../../shaders/adam.wgsl");
const STROKE_GRAD_WGSL: &str = concat!(
    include_str!("../../../../shaders/expansion.wgsl"),
    include_str!("../../../../shaders/stroke_grad.wgsl")
);

/// The kernels: (pipeline name, source without the common part, entry point), in the order
/// [`Kernel`] numbers them.
pub const KERNELS: [(&str, &str, &str); 18] = [
    ("rows", ROWS_WGSL, "main"),
    ("bin_count", BIN_WGSL, "count"),
    ("scan_blocks", SCAN_WGSL, "blocks"),
    ("scan_sums", SCAN_WGSL, "scan_sums"),
    ("scan_add", SCAN_WGSL, "add"),
    ("bin_tiles", BIN_WGSL, "make_tiles"),
    ("bin_scatter", BIN_WGSL, "scatter"),
    ("bin_sort", BIN_WGSL, "sort"),
    ("bin_csr", BIN_WGSL, "csr"),
    (
        "forward",
        include_str!("../../../../shaders/forward.wgsl"),
        "main",
    ),
    (
        "loss",
        include_str!("../../../../shaders/loss.wgsl"),
        "main",
    ),
    (
        "backward",
        include_str!("../../../../shaders/backward.wgsl"),
        "main",
    ),
    (
        "reduce",
        include_str!("../../../../shaders/reduce.wgsl"),
        "main",
    ),
    ("adjoint", ADJOINT_WGSL, "main"),
    ("stroke_grad", STROKE_GRAD_WGSL, "main"),
    ("adam", ADAM_WGSL, "main"),
    ("adam_globals", ADAM_WGSL, "globals"),
    ("adam_write", ADAM_WGSL, "write"),
];

/// Index of each pipeline in [`KERNELS`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    Rows,
    BinCount,
    ScanBlocks,
    ScanSums,
    ScanAdd,
    BinTiles,
    BinScatter,
    BinSort,
    BinCsr,
    Forward,
    Loss,
    Backward,
    Reduce,
    Adjoint,
    StrokeGrad,
    Adam,
    AdamGlobals,
    AdamWrite,
}

/// The counts of one Adam step on the device (WGSL `AdamParams` of shaders/adam.wgsl, a
/// uniform).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuAdamParams {
    pub n_entries: u32,
    pub groups_x: u32,
    /// Added to every entry's step count: the steps run since the entries were written (in
    /// a chain, the iteration: the row of the rates the step reads).
    pub step: u32,
    /// Jobs of the rates' rows (of a chain: `globals`).
    pub n_jobs: u32,
}

/// The learning rates of one job at one step (WGSL `Rates`: `rates[step · n_jobs + job]`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuRates {
    pub points: f32,
    pub width: f32,
    pub texture: f32,
    pub kd: f32,
    pub levels: f32,
    pub density: f32,
    pub _pad0: u32,
    pub _pad1: u32,
}

impl GpuRates {
    pub fn of(lr: &crate::engine::optim::LearningRates) -> Self {
        GpuRates {
            points: lr.points as f32,
            width: lr.width as f32,
            texture: lr.texture as f32,
            kd: lr.kd as f32,
            levels: lr.levels as f32,
            density: lr.density as f32,
            ..GpuRates::default()
        }
    }
}

/// One stroke, or one drawing's three global floats (ink, paper, density;
/// [`ADAM_GLOBAL`]), of a device Adam step (WGSL `AdamEntry`): its values and moments start
/// at `start`, its gradient at `grad` (times `scale`), and `t` is its step count at the
/// first step.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuAdamEntry {
    pub start: u32,
    pub grad: u32,
    pub n_points: u32,
    pub n_widths: u32,
    pub n_cells: u32,
    pub flags: u32,
    pub t: u32,
    /// The entry's first control point in the per-point freeze flags.
    pub first_point: u32,
    /// The gradient's factor (the fit steps on the loss times the pixel count).
    pub scale: f32,
    /// The stroke (batch numbering) or, for the globals, the job whose tables a chain's
    /// `write` fills.
    pub owner: u32,
    /// The entry's job (which of a step's rates it reads).
    pub job: u32,
    pub _pad1: u32,
}

/// One job of a chain of iterations on the device (WGSL `ChainJob`): where its three global
/// gradients go in the gradient array, its strokes and its tiles' count.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuChainJob {
    pub grad: u32,
    pub first_stroke: u32,
    pub n_strokes: u32,
    pub n_tiles: u32,
}

/// [`GpuAdamEntry::flags`] (WGSL `ADAM_*`): which groups the step trains, the stroke's
/// kind, and whether the entry is a drawing's globals.
pub const ADAM_POINTS: u32 = 1;
pub const ADAM_WIDTH: u32 = 2;
pub const ADAM_TEXTURE: u32 = 4;
pub const ADAM_CLOSED: u32 = 8;
/// The width is stepped in the Bernstein basis ([`crate::engine::bernstein`]).
pub const ADAM_BERNSTEIN: u32 = 16;
pub const ADAM_GLOBAL: u32 = 32;
pub const ADAM_LEVELS: u32 = 64;
pub const ADAM_DENSITY: u32 = 128;
/// Most width coefficients the device steps in the Bernstein basis (degree 8, what the
/// texture stage fits): the gradient's change of basis sums terms of `C(m, k)·C(k, i)`, up
/// to 3⁸ times the gradient at degree 8 and growing like 3ᵐ, which f32 loses beyond.
pub const BERNSTEIN_MAX_COEFFS: usize = 9;

/// Parameters of one prefix sum (WGSL `ScanParams` of shaders/scan.wgsl, a uniform).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuScanParams {
    /// Counts to scan, and blocks of [`SCAN_BLOCK`] they make.
    pub n: u32,
    pub n_blocks: u32,
    pub groups_x: u32,
    pub _pad: u32,
}

/// The model constants the kernels use, as WGSL, generated from the Rust ones so the two
/// cannot drift apart.
pub fn constants_wgsl() -> String {
    use crate::engine::optim as adam;
    use crate::engine::splat::{self, profile};
    let f = |name: &str, v: f64| format!("const {name}: f32 = {:?};\n", v as f32);
    let u = |name: &str, v: u32| format!("const {name}: u32 = {v}u;\n");
    [
        f("ALPHA_MAX", profile::ALPHA_MAX),
        f("BOX_SIGMAS", profile::BOX_SIGMAS),
        f("F_MIN", splat::F_MIN),
        f("F_MAX", splat::F_MAX),
        f("EDGE_EXTENT", profile::EDGE_EXTENT),
        f("SIGMA_PX", profile::SIGMA_PX),
        f("SIGMA_THIN", profile::SIGMA_THIN),
        f("SIGMA_RAMP", profile::SIGMA_RAMP),
        f("INTERIOR_SIGMA", profile::INTERIOR_SIGMA),
        u("EDGE_ROWS", profile::EDGE_ROWS as u32),
        u("NO_TARGET", NO_TARGET),
        u("BAND_FULL", BAND_FULL),
        u("BAND_EDGE", BAND_EDGE),
        u("BAND_INTERIOR", BAND_INTERIOR),
        u("SAMPLE_BAND_SHIFT", SAMPLE_BAND_SHIFT),
        u("SAMPLE_ALONG", SAMPLE_ALONG),
        u("SAMPLE_SLOTTED", SAMPLE_SLOTTED),
        f("ROW_PITCH_MAX", profile::ROW_PITCH_MAX),
        f("INTERIOR_PITCH", profile::INTERIOR_PITCH),
        u("SAMPLE_ROWS", SAMPLE_ROWS),
        u("FRAME_CAP", FRAME_CAP),
        u("FRAME_AT_END", FRAME_AT_END),
        u("FRAME_INDEX", FRAME_INDEX),
        u("TABLE_HEAD", STROKE_TABLE_HEAD),
        f("MIN_SPEED", splat::MIN_SPEED),
        f("MIN_LAID_LEN", splat::MIN_LAID_LEN),
        f("MIN_CELL", splat::MIN_CELL),
        u(
            "ARC_SAMPLES_PER_SEGMENT",
            crate::engine::stroke::ARC_SAMPLES_PER_SEGMENT as u32,
        ),
        f("DEPTH_K", profile::DEPTH_K),
        f("INTERIOR_DEPTH", profile::INTERIOR_DEPTH),
        f("ADAM_BETA1", adam::BETA1),
        f("ADAM_BETA2", adam::BETA2),
        f("ADAM_LN_BETA1", adam::BETA1.ln()),
        f("ADAM_LN_BETA2", adam::BETA2.ln()),
        f("ADAM_EPS", adam::EPS),
        f("MIN_HALF_WIDTH", adam::MIN_HALF_WIDTH),
        f("LOGIT_LIMIT", adam::LOGIT_LIMIT),
        f("K_MIN", adam::K_MIN),
        f("DENSITY_MIN", crate::engine::stroke::DENSITY_MIN),
        f("DENSITY_MAX", crate::engine::stroke::DENSITY_MAX),
        u("ADAM_POINTS", ADAM_POINTS),
        u("ADAM_WIDTH", ADAM_WIDTH),
        u("ADAM_TEXTURE", ADAM_TEXTURE),
        u("ADAM_CLOSED", ADAM_CLOSED),
        u("ADAM_BERNSTEIN", ADAM_BERNSTEIN),
        u("ADAM_GLOBAL", ADAM_GLOBAL),
        u("ADAM_LEVELS", ADAM_LEVELS),
        u("ADAM_DENSITY", ADAM_DENSITY),
        calibration_wgsl(),
    ]
    .concat()
}

/// The band calibration's scalars ([`profile::BandCalibration`]) as WGSL constants: the step
/// and end of its table, the slope past the end, and the table's length. The table itself,
/// which `shaders/expansion.wgsl`'s `band_extent` inverts as
/// [`profile::BandCalibration::extent`] does, is [`calibration_table`], in a buffer of its
/// own (naga's output copies a WGSL constant array indexed at run time once per lookup; a
/// storage buffer is read in place).
fn calibration_wgsl() -> String {
    use crate::engine::splat::profile;
    let cal = profile::BandCalibration::get();
    format!(
        "const TABLE_STEP: f32 = {:?};\nconst TABLE_MAX: f32 = {:?};\n\
         const END_SLOPE: f32 = {:?};\nconst HALF_INK_LEN: u32 = {}u;\n",
        profile::TABLE_STEP as f32,
        profile::TABLE_MAX as f32,
        cal.end_slope() as f32,
        cal.half_ink().len(),
    )
}

/// The band calibration's half ink at `a = i · TABLE_STEP` in f32 (WGSL `half_ink`, binding
/// 23, uploaded once per device).
pub fn calibration_table() -> Vec<f32> {
    let cal = crate::engine::splat::profile::BandCalibration::get();
    cal.half_ink().iter().map(|&v| v as f32).collect()
}

/// Full source of a kernel: the model constants, the common file, then the kernel.
pub fn kernel_source(kernel: &str) -> String {
    format!("{}{COMMON_WGSL}\n{kernel}", constants_wgsl())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A sample's row count, band and texture kind come back out of its code word as they
    /// went in, up to the most rows the word holds; more saturate.
    #[test]
    fn sample_code_round_trips() {
        for rows in [0, 1, 7, 4096, SAMPLE_ROWS as usize] {
            for band in [BAND_FULL, BAND_EDGE, BAND_INTERIOR] {
                for along in [false, true] {
                    let code = GpuSample::encode(rows, band, along);
                    let s = GpuSample {
                        code,
                        ..GpuSample::default()
                    };
                    assert_eq!(
                        (s.rows() as usize, s.band(), s.along()),
                        (rows, band, along)
                    );
                }
            }
        }
        // More rows saturate (such a batch is refused before it is sent).
        for rows in [SAMPLE_ROWS as usize + 1, usize::MAX] {
            let s = GpuSample {
                code: GpuSample::encode(rows, BAND_INTERIOR, true),
                ..GpuSample::default()
            };
            assert_eq!(
                (s.rows(), s.band(), s.along()),
                (SAMPLE_ROWS, BAND_INTERIOR, true)
            );
        }
        assert_eq!(size_of::<GpuSample>(), 16);
        assert_eq!(size_of::<GpuFrame>(), 12);
    }
}
