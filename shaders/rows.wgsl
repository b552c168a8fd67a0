// rows.wgsl: the second half of the stroke → Gaussian expansion on the device (its f64 model
// is splat::reexpand's eval_row). The CPU lays out the centerline samples (segment and t,
// band, rows, cell); one invocation per sample evaluates its frame from the stroke's control
// points (expansion.wgsl's sample_frame: origin, normal, curvature), its band extent from
// the stroke's width (sample_extent), its mass (sample_mass) and texture lookup (tex_along,
// texture_at) and writes its rows'
// Gaussians: centre origin + y·n, scale σ_a / ρ, opacity
// tex · (1 - exp(-mass · f · h)) clamped at ALPHA_MAX, and the ±3σ pixel box by the rule of
// render::cpu::pixel_range, in f32. A sample packed for a chain (SAMPLE_SLOTTED, pack.rs
// JobPack::refill_chain) owns the Gaussian slots up to the next sample's first: its row count
// follows its band extent within them (splat's rows_at, as the CPU's kept layout's rows do in
// follow_stroke) and is written back into the sample for the adjoint kernels; the slots it
// leaves empty get a Gaussian of no pixel. Limits: the box is computed from the f32 centre, so a
// Gaussian whose box edge c ± 3σ lies within f32 rounding of a pixel centre can take one
// pixel column or row more or less than the f64 reference gives it (tests/gpu/ names the
// tolerance); inputs are finite (a drawing is validated, and its expansion budgeted, first);
// a band extent within f32 rounding of a row-count step can give a chain's sample one row
// more or less than the f64 layout would.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read_write> gauss: array<Gaussian>;
@group(0) @binding(4) var<storage, read> jobs: array<Job>;
// Written only for samples packed for a chain (SAMPLE_SLOTTED): their rows follow the band.
@group(0) @binding(13) var<storage, read_write> samples: array<Sample>;

// The rows a sample of band `band` has at band extent a (on caps the half chord), as the
// CPU's layout gives them (splat's rows_at): ceil(2a / ROW_PITCH_MAX) on full bands (at
// least one), ceil(2(a - EDGE_EXTENT) / INTERIOR_PITCH) interior rows (none where the band
// is not split), 2 · EDGE_ROWS on edge bands.
fn rows_at(band: u32, a: f32) -> u32 {
    if band == BAND_EDGE {
        return 2u * EDGE_ROWS;
    }
    if band == BAND_INTERIOR {
        let b = a - EDGE_EXTENT;
        if b > 0.0 {
            return max(u32(ceil(2.0 * b / INTERIOR_PITCH)), 1u);
        }
        return 0u;
    }
    return max(u32(ceil(2.0 * a / ROW_PITCH_MAX)), 1u);
}

// Pixel index range [lo, hi) whose centres i + 0.5 lie within ±3σ of c, clipped to [0, n)
// (render::cpu::pixel_range).
fn pixel_range(c: f32, sigma: f32, n: u32) -> vec2<u32> {
    let r = BOX_SIGMAS * sigma;
    let lo = c - r - 0.5;
    let hi = c + r - 0.5;
    let nf = f32(n);
    if n == 0u || !(hi >= 0.0 && lo < nf) {
        return vec2<u32>(0u);
    }
    var lo_c = 0u;
    if lo > 0.0 {
        lo_c = u32(ceil(lo));
    }
    let hi_f = u32(floor(min(hi, nf - 1.0))) + 1u;
    if lo_c >= hi_f {
        return vec2<u32>(0u);
    }
    return vec2<u32>(lo_c, hi_f);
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
    let st = strokes[smp.stroke];
    let job = jobs[st.job];
    let fr = frames[i];
    let sf = sample_frame(fr, st);
    let n = sf.normal;
    let origin = sf.origin;
    let along = sample_along(smp);
    let band = sample_band(smp);
    let a = sample_extent(fr, st).x;
    // In a chain (SAMPLE_SLOTTED) the sample's Gaussians run to the next sample's first,
    // and its rows follow its band extent within them, as the CPU's kept layout's do
    // (splat's follow_stroke); the slots they leave hold Gaussians of no pixel.
    var n_rows = sample_rows(smp);
    var slots = n_rows;
    if (smp.code & SAMPLE_SLOTTED) != 0u {
        var end = params.n_gauss;
        if i + 1u < params.n_samples {
            end = samples[i + 1u].first;
        }
        slots = end - smp.first;
        n_rows = min(rows_at(band, a), slots);
        samples[i].code = (smp.code & ~SAMPLE_ROWS) | n_rows;
    }
    let mass = sample_mass(smp, a) * job.rho * job.rho;
    let ta = tex_along(st, fr.t_norm);
    // Without SAMPLE_ALONG every row has the value at the centerline (with it, each row
    // looks up its own, and the shared value is not read).
    var shared_tv = 0.0;
    if !along {
        shared_tv = texture_at(st, ta, 0.0).x;
    }
    let sigma = sigma_for(band, a).x / job.rho;
    for (var r = 0u; r < n_rows; r++) {
        let geom = row_geom(band, a, r, n_rows);
        let f = clamp(1.0 - geom.y * sf.curvature, F_MIN, F_MAX);
        var tv = shared_tv;
        if along {
            tv = texture_at(st, ta, geom.s).x;
        }
        let ext = exp(-mass * f * geom.h);
        let c = origin + n * geom.y;
        let xs = pixel_range(c.x, sigma, job.width);
        let ys = pixel_range(c.y, sigma, job.height);
        gauss[smp.first + r] = Gaussian(
            c.x,
            c.y,
            sigma,
            min(tv * (1.0 - ext), ALPHA_MAX),
            xs.x | (xs.y << 16u),
            ys.x | (ys.y << 16u),
        );
    }
    for (var r = n_rows; r < slots; r++) {
        gauss[smp.first + r] = Gaussian(0.0, 0.0, 1.0, 0.0, 0u, 0u);
    }
}
