// adjoint.wgsl: the per-row half of the expansion's adjoint (its CPU model is
// splat::device::row_adjoint_reference, the f64 code in splat::rows_adjoint). One invocation
// per sample walks the sample's rows, pulls each Gaussian's gradient (gauss_grad, from
// reduce.wgsl: ∂L/∂(opacity, x, y, σ)) back to what the rows share, and writes one
// SampleGrad as two vec4: (origin.x, origin.y, normal.x, normal.y) and (curvature, band
// extent, shared texture value, density). Rows of a texture of several rows read their own
// cells: they also write their texture-value gradient to row_tex[gaussian] (zero where the
// row had no gradient) for the CPU to scatter into the cells. Every invocation writes only its
// own slots: no atomics.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(12) var<storage, read> gauss_grad: array<vec4<f32>>;
@group(0) @binding(13) var<storage, read> samples: array<Sample>;
@group(0) @binding(14) var<storage, read> tex: array<u32>;
@group(0) @binding(15) var<storage, read_write> sample_grad: array<vec4<f32>>;
@group(0) @binding(16) var<storage, read_write> row_tex: array<f32>;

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

// Opacity of cell (i, j) of the sample's texture table.
fn cell(smp: Sample, cols: u32, i: u32, j: u32) -> f32 {
    return bitcast<f32>(tex[smp.tex + 2u + i * cols + j]);
}

// Bilinear texture value at across-coordinate s and its derivative in s (zero where the
// row coordinate is clamped), for a sample with a texture of several rows
// (splat::sample_texture_at).
fn texture_at(smp: Sample, s: f32) -> vec2<f32> {
    let rows = tex[smp.tex];
    let cols = tex[smp.tex + 1u];
    let j0 = smp.j0;
    let j1 = (j0 + 1u) % cols;
    let fv_raw = (s + 1.0) * 0.5 * f32(rows) - 0.5;
    let fv = clamp(fv_raw, 0.0, f32(rows - 1u));
    let i0 = min(u32(fv), rows - 1u);
    let i1 = min(i0 + 1u, rows - 1u);
    let wv = fv - f32(i0);
    let wu = smp.tex_value;
    let o00 = cell(smp, cols, i0, j0);
    let o01 = cell(smp, cols, i0, j1);
    let o10 = cell(smp, cols, i1, j0);
    let o11 = cell(smp, cols, i1, j1);
    let value = (1.0 - wv) * (1.0 - wu) * o00 + (1.0 - wv) * wu * o01
        + wv * (1.0 - wu) * o10 + wv * wu * o11;
    var d_s = 0.0;
    if fv == fv_raw {
        d_s = ((1.0 - wu) * (o10 - o00) + wu * (o11 - o01)) * 0.5 * f32(rows);
    }
    return vec2<f32>(value, d_s);
}

@compute @workgroup_size(64, 1, 1)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = group_index(wg, params.groups_x_samples) * 64u + li;
    if i >= params.n_samples {
        return;
    }
    let smp = samples[i];
    let n = vec2<f32>(smp.nx, smp.ny);
    let along = smp.tex != NO_TEX;
    let rho = smp.rho;
    let sig = sigma_for(smp.band, smp.extent);
    var g_origin = vec2<f32>(0.0);
    var g_n = vec2<f32>(0.0);
    var g_kappa = 0.0;
    var g_a = 0.0;
    var g_tex_shared = 0.0;
    var g_density = 0.0;
    for (var r = 0u; r < smp.rows; r++) {
        let gi = smp.first + r;
        let dg = gauss_grad[gi];
        if along {
            row_tex[gi] = 0.0;
        }
        if all(dg == vec4<f32>(0.0)) {
            continue;
        }
        let geom = row_geom(smp.band, smp.extent, r, smp.rows);
        let f_raw = 1.0 - geom.y * smp.curvature;
        let f = clamp(f_raw, F_MIN, F_MAX);
        var tv = vec2<f32>(smp.tex_value, 0.0);
        if along {
            tv = texture_at(smp, geom.s);
        }
        // opacity = tex (1 - exp(-m)), m = mass f h (unless clamped at ALPHA_MAX)
        let m1 = smp.mass * f;
        let ext = exp(-m1 * geom.h);
        let o_raw = tv.x * (1.0 - ext);
        let go = select(0.0, dg.x, o_raw < ALPHA_MAX);
        let m = m1 * geom.h;
        let g_tex = go * (1.0 - ext);
        let g_m = go * tv.x * ext;
        g_a += g_m * m1 * geom.dh_da;
        var g_y = 0.0;
        var g_sig = -g_m * 2.0 * m / sig.x;
        let g_f = select(g_m * geom.h * smp.mass, g_m * m / f, f > 0.0);
        g_density += g_m * 2.0 * m / rho;
        // sigma = σ_a / ρ
        g_sig += dg.w / rho;
        g_density -= dg.w * (sig.x / rho) / rho;
        g_a += g_sig * sig.y;
        if f == f_raw {
            g_y -= g_f * smp.curvature;
            g_kappa -= g_f * geom.y;
        }
        // centre = origin + y n
        let gm = dg.yz;
        g_origin += gm;
        g_y += dot(gm, n);
        g_n += gm * geom.y;
        // y(a), and the texture coordinate s(a) of split rows
        g_a += g_y * geom.dy_da + g_tex * tv.y * geom.ds_da;
        if along {
            row_tex[gi] = g_tex;
        } else {
            g_tex_shared += g_tex;
        }
    }
    sample_grad[2u * i] = vec4<f32>(g_origin, g_n);
    sample_grad[2u * i + 1u] = vec4<f32>(g_kappa, g_a, g_tex_shared, g_density);
}
