// expansion.wgsl: what the kernels of the stroke → Gaussian expansion on the device share
// (rows.wgsl, the forward half; adjoint.wgsl and stroke_grad.wgsl, its adjoint): where a row
// sits across its band, the Gaussian scale of a band, and the bilinear texture lookup.
// Prepended (after common.wgsl) to those kernels only, since it declares the texture tables'
// binding.

@group(0) @binding(14) var<storage, read> tex: array<u32>;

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

// The bilinear texture lookup at column j0 (weight 1 - wu; column j0 + 1 modulo the columns
// has wu) and across-coordinate s in the table at `table` (splat::sample_texture_at): the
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

// Index in `tex` of cell (i, j) of the table at `table` (its opacity as f32 bits).
fn cell_index(table: u32, cols: u32, i: u32, j: u32) -> u32 {
    return table + 2u + i * cols + j;
}

fn cell_at(table: u32, cols: u32, i: u32, j: u32) -> f32 {
    return bitcast<f32>(tex[cell_index(table, cols, i, j)]);
}

// Bilinear texture value at across-coordinate s and its derivative in s (zero where the
// row coordinate is clamped), for a sample with a texture of several rows
// (splat::sample_texture_at).
fn texture_at(smp: Sample, s: f32) -> vec2<f32> {
    let l = tex_lookup(smp.tex, smp.j0, smp.wu, s);
    let o00 = cell_at(smp.tex, l.cols, l.i0, l.j0);
    let o01 = cell_at(smp.tex, l.cols, l.i0, l.j1);
    let o10 = cell_at(smp.tex, l.cols, l.i1, l.j0);
    let o11 = cell_at(smp.tex, l.cols, l.i1, l.j1);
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
