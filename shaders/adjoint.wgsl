// adjoint.wgsl: the per-row half of the expansion's adjoint (its CPU model is
// splat::device::row_adjoint_reference, the f64 code in splat::rows_adjoint). One invocation
// per sample walks the sample's rows, pulls each Gaussian's gradient (gauss_grad, from
// reduce.wgsl: ∂L/∂(opacity, x, y, σ)) back to what the rows share, and writes one
// SampleGrad as two vec4: (origin.x, origin.y, normal.x, normal.y) and (curvature, band
// extent, shared texture value, density). Rows of a texture of several rows read their own
// cells: they also write their texture-value gradient to row_tex[gaussian] (zero where the
// row had no gradient) for the CPU to scatter into the cells. Every invocation writes only its
// own slots: no atomics. The row geometry and texture lookups are expansion.wgsl's, which
// rows.wgsl (the forward half) shares.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(12) var<storage, read> gauss_grad: array<vec4<f32>>;
@group(0) @binding(13) var<storage, read> samples: array<Sample>;
@group(0) @binding(15) var<storage, read_write> sample_grad: array<vec4<f32>>;
@group(0) @binding(16) var<storage, read_write> row_tex: array<f32>;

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
