// expansion.wgsl: what the kernels of the stroke → Gaussian expansion on the device share
// (rows.wgsl, the forward half; adjoint.wgsl and stroke_grad.wgsl, its adjoint): a sample's
// frame from its stroke's control points, its band extent from the stroke's width polynomial
// and the band calibration, its mass coefficient, where a row sits across its band, the
// Gaussian scale of a band, and the bilinear texture lookup. Prepended (after common.wgsl)
// to those kernels only, since it declares the bindings of the stroke tables, frames,
// strokes and control points. Everything here is evaluated from the strokes' current
// parameters each iteration; what the CPU's layout fixes is in Sample and Frame.

@group(0) @binding(14) var<storage, read> tex: array<u32>;
@group(0) @binding(19) var<storage, read> frames: array<Frame>;
@group(0) @binding(20) var<storage, read> strokes: array<StrokeRef>;
@group(0) @binding(22) var<storage, read> points: array<vec2<f32>>;
// The band calibration's half ink at a = i · TABLE_STEP (layout.rs calibration_table).
@group(0) @binding(23) var<storage, read> half_ink: array<f32>;

// Bernstein weights of a cubic at t (column 0) and of its first and second derivatives.
fn bernstein(t: f32) -> mat3x4<f32> {
    let mt = 1.0 - t;
    return mat3x4<f32>(
        vec4<f32>(mt * mt * mt, 3.0 * mt * mt * t, 3.0 * mt * t * t, t * t * t),
        vec4<f32>(-3.0 * mt * mt, 3.0 * mt * mt - 6.0 * mt * t, 6.0 * mt * t - 3.0 * t * t,
            3.0 * t * t),
        vec4<f32>(6.0 * mt, -12.0 * mt + 6.0 * t, 6.0 * mt - 12.0 * t, 6.0 * t),
    );
}

// A sample's frame, evaluated from its stroke's control points (splat's eval_sample): the
// point its rows are offset from, the normal, the curvature, and B', B''. On caps d1 is the
// end tangent's control-point difference p_to - p_from (zero: no tangent) and d2 zero.
struct SampleFrame {
    origin: vec2<f32>,
    normal: vec2<f32>,
    curvature: f32,
    d1: vec2<f32>,
    d2: vec2<f32>,
}

// The stroke's direction at its start, from the first control point apart from the first
// (splat's end_tangent), or +x: the frame of a sample where |B'| vanishes.
fn start_tangent(st: StrokeRef) -> vec2<f32> {
    let p0 = points[st.first_point];
    for (var j = 1u; j < st.points; j++) {
        let d = points[st.first_point + j] - p0;
        let l = length(d);
        if l > MIN_SPEED {
            return d / l;
        }
    }
    return vec2<f32>(1.0, 0.0);
}

fn sample_frame(fr: Frame, st: StrokeRef) -> SampleFrame {
    if (fr.seg & FRAME_CAP) == 0u {
        // Relative to the segment's first point (the weights of B sum to one, those of B'
        // and B'' to zero), so the f32 sums are over the segment's extent, not the canvas'.
        let p = st.first_point + 3u * (fr.seg & FRAME_INDEX);
        let p0 = points[p];
        let q = mat4x2<f32>(vec2<f32>(0.0), points[p + 1u] - p0, points[p + 2u] - p0,
            points[p + 3u] - p0);
        let bw = bernstein(fr.t);
        let d1 = q * bw[1];
        let d2 = q * bw[2];
        var tangent = vec2<f32>(1.0, 0.0);
        var kappa = 0.0;
        let len = length(d1);
        // Where |B'| is too short to give a direction the frame is fixed (splat's unit;
        // decided here in f32, on B' relative to the segment's first point).
        if len > MIN_SPEED {
            tangent = d1 / len;
            kappa = (d1.x * d2.y - d1.y * d2.x) / (len * len * len);
        } else {
            tangent = start_tangent(st);
        }
        return SampleFrame(p0 + q * bw[0], vec2<f32>(-tangent.y, tangent.x), kappa, d1, d2);
    }
    // Caps: origin = end + out · u, out = ±tangent (outwards), no curvature.
    let at_end = (fr.seg & FRAME_AT_END) != 0u;
    let end = select(0u, st.points - 1u, at_end);
    let other = fr.seg & FRAME_INDEX;
    let pe = points[st.first_point + end];
    var tangent = vec2<f32>(1.0, 0.0);
    var diff = vec2<f32>(0.0);
    if other != end {
        diff = (pe - points[st.first_point + other]) * select(-1.0, 1.0, at_end);
        let l = length(diff);
        if l > 0.0 {
            tangent = diff / l;
        }
    }
    let out = tangent * select(-1.0, 1.0, at_end);
    return SampleFrame(pe + out * fr.t, vec2<f32>(-tangent.y, tangent.x), 0.0, diff,
        vec2<f32>(0.0));
}

// Where a row sits across the band and the cell it stands for (profile::row_geom).
struct RowGeom {
    y: f32,
    dy_da: f32,
    h: f32,
    dh_da: f32,
    s: f32,
    ds_da: f32,
}

// Normalised row offset -1 + (2r + 1) / R (profile::row_offset).
fn row_offset(r: u32, rows: u32) -> f32 {
    return -1.0 + f32(2u * r + 1u) / f32(rows);
}

fn row_geom(band: u32, a: f32, r: u32, rows: u32) -> RowGeom {
    if band == BAND_FULL {
        let s = row_offset(r, rows);
        return RowGeom(a * s, s, 2.0 * a / f32(rows), 2.0 / f32(rows), s, 0.0);
    }
    if band == BAND_EDGE {
        // Rows 0 .. EDGE_ROWS on the -n side, outermost first; the rest mirrored.
        let minus = r < EDGE_ROWS;
        let side = select(1.0, -1.0, minus);
        let k = select(r - EDGE_ROWS, r, minus);
        let h = EDGE_EXTENT / f32(EDGE_ROWS);
        let c = (f32(k) + 0.5) * h;
        let y = side * (a - c);
        var s = 0.0;
        var ds_da = 0.0;
        if a > 0.0 {
            s = y / a;
            ds_da = side * c / (a * a);
        }
        return RowGeom(y, side, h, 0.0, s, ds_da);
    }
    // Interior rows over [-b, b], b = a - EDGE_EXTENT.
    let b = a - EDGE_EXTENT;
    if b <= 0.0 {
        return RowGeom(0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    }
    let s = row_offset(r, rows);
    return RowGeom(b * s, s, 2.0 * b / f32(rows), 2.0 / f32(rows), b * s / a,
        s * EDGE_EXTENT / (a * a));
}

// Gaussian scale at density 1 of a band of half-extent a, and its derivative in a
// (profile::sigma_for; INTERIOR_SIGMA on interior rows).
fn sigma_for(band: u32, a: f32) -> vec2<f32> {
    if band == BAND_INTERIOR {
        return vec2<f32>(INTERIOR_SIGMA, 0.0);
    }
    if a >= SIGMA_RAMP {
        return vec2<f32>(SIGMA_PX, 0.0);
    }
    let slope = (SIGMA_PX - SIGMA_THIN) / SIGMA_RAMP;
    return vec2<f32>(SIGMA_THIN + slope * max(a, 0.0), select(0.0, slope, a > 0.0));
}

// Index in `tex` of the first width coefficient and of the first cell of a stroke's table
// (layout.rs GpuStroke::tex).
fn widths_start(st: StrokeRef) -> u32 {
    return st.tex + TABLE_HEAD;
}

fn cells_start(st: StrokeRef) -> u32 {
    return st.tex + TABLE_HEAD + st.widths;
}

// The stroke's half-width at normalised arc length t_norm (Stroke::half_width: the
// polynomial in t_norm, by Horner's rule).
fn half_width(st: StrokeRef, t_norm: f32) -> f32 {
    let at = widths_start(st);
    var w = 0.0;
    for (var j = st.widths; j > 0u; j--) {
        w = w * t_norm + bitcast<f32>(tex[at + j - 1u]);
    }
    return w;
}

// Band half-extent a for half-width w and da/dw (profile::BandCalibration::extent): the
// piecewise-linear inverse of half_ink, found by bisection (the CPU's bucket index is one
// more table; 7 steps here), extended linearly past its end.
fn band_extent(w: f32) -> vec2<f32> {
    if w <= 0.0 {
        return vec2<f32>(0.0);
    }
    let top = half_ink[HALF_INK_LEN - 1u];
    if w >= top {
        return vec2<f32>(TABLE_MAX + (w - top) / END_SLOPE, 1.0 / END_SLOPE);
    }
    // The first index with half_ink[i] > w (half_ink[0] = 0 < w, half_ink[last] > w).
    var lo = 1u;
    var hi = HALF_INK_LEN - 1u;
    while lo < hi {
        let mid = (lo + hi) / 2u;
        if half_ink[mid] > w {
            hi = mid;
        } else {
            lo = mid + 1u;
        }
    }
    let w0 = half_ink[lo - 1u];
    let w1 = half_ink[lo];
    return vec2<f32>((f32(lo - 1u) + (w - w0) / (w1 - w0)) * TABLE_STEP, TABLE_STEP / (w1 - w0));
}

// A sample's band extent a and da/dw at the stroke's current width (splat's eval_sample):
// the calibrated extent of the half-width at t_norm; on caps the half chord of a disc of
// that radius at distance u past the end.
fn sample_extent(fr: Frame, st: StrokeRef) -> vec2<f32> {
    let aw = band_extent(half_width(st, fr.t_norm));
    if (fr.seg & FRAME_CAP) == 0u {
        return aw;
    }
    let c = sqrt(max(aw.x * aw.x - fr.t * fr.t, 0.0));
    if c > 1e-9 {
        return vec2<f32>(c, aw.x / c * aw.y);
    }
    return vec2<f32>(0.0);
}

// A sample's mass coefficient at density 1 (m = mass · ρ² · f · h) for band extent a
// (profile::mass_coeff with the band's scale; interior_mass_coeff on interior rows).
fn sample_mass(smp: Sample, a: f32) -> f32 {
    let two_pi = 6.283185307179586;
    if sample_band(smp) == BAND_INTERIOR {
        return INTERIOR_DEPTH * smp.cell / (two_pi * INTERIOR_SIGMA * INTERIOR_SIGMA);
    }
    let sig = sigma_for(sample_band(smp), a).x;
    return DEPTH_K * smp.cell / (two_pi * sig * sig);
}

// The along-stroke half of a texture lookup at t_norm (splat's texture_along): column j0
// of the stroke's texture at frac(k T + d), and the weight of column j0 + 1.
struct TexAlong {
    j0: u32,
    wu: f32,
}

fn tex_along(st: StrokeRef, t_norm: f32) -> TexAlong {
    let cols = tex[st.tex + 1u];
    let x = bitcast<f32>(tex[st.tex + 2u]) * t_norm + bitcast<f32>(tex[st.tex + 3u]);
    let fu = (x - floor(x)) * f32(cols) - 0.5;
    let j0f = floor(fu);
    let c = i32(cols);
    return TexAlong(u32(((i32(j0f) % c) + c) % c), fu - j0f);
}

// The bilinear texture lookup at column j0 (weight 1 - wu; column j0 + 1 modulo the columns
// has wu) and across-coordinate s in the stroke table at `table` (splat::sample_texture_at): the
// rows i0, i1 and the weight wv of i1; clamped: whether s lies past the first or last row's
// centre (no derivative in s there).
struct TexLookup {
    rows: u32,
    cols: u32,
    i0: u32,
    i1: u32,
    j0: u32,
    j1: u32,
    wu: f32,
    wv: f32,
    clamped: bool,
}

fn tex_lookup(table: u32, j0: u32, wu: f32, s: f32) -> TexLookup {
    let rows = tex[table];
    let cols = tex[table + 1u];
    let fv_raw = (s + 1.0) * 0.5 * f32(rows) - 0.5;
    let fv = clamp(fv_raw, 0.0, f32(rows - 1u));
    let i0 = min(u32(fv), rows - 1u);
    let i1 = min(i0 + 1u, rows - 1u);
    return TexLookup(rows, cols, i0, i1, j0, (j0 + 1u) % cols, wu, fv - f32(i0), fv != fv_raw);
}

// Index in `tex` of cell (i, j) of a texture whose cells start at `cells` (its opacity as
// f32 bits).
fn cell_index(cells: u32, cols: u32, i: u32, j: u32) -> u32 {
    return cells + i * cols + j;
}

fn cell_at(cells: u32, cols: u32, i: u32, j: u32) -> f32 {
    return bitcast<f32>(tex[cell_index(cells, cols, i, j)]);
}

// Bilinear value of the stroke's texture at column j0 (weight of j0 + 1: wu) and
// across-coordinate s, and its derivative in s (zero where the row coordinate is clamped)
// (splat::sample_texture_at).
fn texture_at(st: StrokeRef, along: TexAlong, s: f32) -> vec2<f32> {
    let l = tex_lookup(st.tex, along.j0, along.wu, s);
    let cells = cells_start(st);
    let o00 = cell_at(cells, l.cols, l.i0, l.j0);
    let o01 = cell_at(cells, l.cols, l.i0, l.j1);
    let o10 = cell_at(cells, l.cols, l.i1, l.j0);
    let o11 = cell_at(cells, l.cols, l.i1, l.j1);
    let wu = l.wu;
    let wv = l.wv;
    let value = (1.0 - wv) * (1.0 - wu) * o00 + (1.0 - wv) * wu * o01
        + wv * (1.0 - wu) * o10 + wv * wu * o11;
    var d_s = 0.0;
    if !l.clamped {
        d_s = ((1.0 - wu) * (o10 - o00) + wu * (o11 - o01)) * 0.5 * f32(l.rows);
    }
    return vec2<f32>(value, d_s);
}
