// adjoint.wgsl: the per-row and per-sample halves of the expansion's adjoint (CPU models:
// splat::device::row_adjoint_reference for the rows, splat's sample_adjoint for the rest).
// One invocation per sample walks the sample's rows, pulls each Gaussian's gradient
// (gauss_grad, from reduce.wgsl: ∂L/∂(opacity, x, y, σ)) back to what the rows share (frame,
// band extent, shared texture value, density), then that to the control points of the
// sample's segment (Bernstein weights and the derivatives of the frame in B', B''; on caps,
// the end point and the end tangent's two points) and to the width. The frame is
// expansion.wgsl's sample_frame, evaluated from the stroke's control points as rows.wgsl
// evaluates it. It writes three vec4:
// the four control-point contributions (caps: the end point's, the tangent's other point's,
// zero, zero), then (∂L/∂w at the sample, shared texture value, density, 0), which
// stroke_grad.wgsl sums per stroke. Rows of a texture of several rows read their own cells:
// they also write their texture-value gradient to row_tex[gaussian] (zero where the row had
// no gradient). Every invocation writes only its own slots: no atomics. The row geometry and
// texture lookups are expansion.wgsl's, which rows.wgsl (the forward half) shares.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(12) var<storage, read> gauss_grad: array<vec4<f32>>;
@group(0) @binding(13) var<storage, read> samples: array<Sample>;
@group(0) @binding(15) var<storage, read_write> sample_grad: array<vec4<f32>>;
@group(0) @binding(16) var<storage, read_write> row_tex: array<f32>;
@group(0) @binding(4) var<storage, read> jobs: array<Job>;

// The gradient of a unit vector d / |d| pulled back to d.
fn unit_adjoint(dir: vec2<f32>, len: f32, g: vec2<f32>) -> vec2<f32> {
    return (g - dir * dot(dir, g)) / len;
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
    let fr = frames[i];
    let st = strokes[smp.stroke];
    let sf = sample_frame(fr, st);
    let n = sf.normal;
    let curvature = sf.curvature;
    let along = sample_along(smp);
    let n_rows = sample_rows(smp);
    let band = sample_band(smp);
    let rho = jobs[st.job].rho;
    let ext_a = sample_extent(fr, st);
    let a = ext_a.x;
    let mass = sample_mass(smp, a) * rho * rho;
    let ta = tex_along(st, fr.t_norm);
    // (Rows of SAMPLE_ALONG samples look up their own value; the shared one is not read.)
    var shared_tv = vec2<f32>(0.0);
    if !along {
        shared_tv.x = texture_at(st, ta, 0.0).x;
    }
    let sig = sigma_for(band, a);
    var g_origin = vec2<f32>(0.0);
    var g_n = vec2<f32>(0.0);
    var g_kappa = 0.0;
    var g_a = 0.0;
    var g_tex_shared = 0.0;
    var g_density = 0.0;
    for (var r = 0u; r < n_rows; r++) {
        let gi = smp.first + r;
        let dg = gauss_grad[gi];
        if along {
            row_tex[gi] = 0.0;
        }
        if all(dg == vec4<f32>(0.0)) {
            continue;
        }
        let geom = row_geom(band, a, r, n_rows);
        let f_raw = 1.0 - geom.y * curvature;
        let f = clamp(f_raw, F_MIN, F_MAX);
        var tv = shared_tv;
        if along {
            tv = texture_at(st, ta, geom.s);
        }
        // opacity = tex (1 - exp(-m)), m = mass f h (unless clamped at ALPHA_MAX)
        let m1 = mass * f;
        let ext = exp(-m1 * geom.h);
        let o_raw = tv.x * (1.0 - ext);
        let go = select(0.0, dg.x, o_raw < ALPHA_MAX);
        let m = m1 * geom.h;
        let g_tex = go * (1.0 - ext);
        let g_m = go * tv.x * ext;
        g_a += g_m * m1 * geom.dh_da;
        var g_y = 0.0;
        var g_sig = -g_m * 2.0 * m / sig.x;
        let g_f = select(g_m * geom.h * mass, g_m * m / f, f > 0.0);
        g_density += g_m * 2.0 * m / rho;
        // sigma = σ_a / ρ
        g_sig += dg.w / rho;
        g_density -= dg.w * (sig.x / rho) / rho;
        g_a += g_sig * sig.y;
        if f == f_raw {
            g_y -= g_f * curvature;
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
    // The per-sample half (splat's sample_adjoint). The tangent from the normal n = (-t_y, t_x).
    var g_t = vec2<f32>(g_n.y, -g_n.x);
    var c01 = vec4<f32>(0.0);
    var c23 = vec4<f32>(0.0);
    if (fr.seg & FRAME_CAP) == 0u {
        let bw = bernstein(fr.t);
        let d1 = sf.d1;
        let d2 = sf.d2;
        var g_d1 = vec2<f32>(0.0);
        var g_d2 = vec2<f32>(0.0);
        let len = length(d1);
        if len > MIN_SPEED {
            g_d1 += unit_adjoint(d1 / len, len, g_t);
            // κ = (d1 × d2) / |d1|³
            let c = d1.x * d2.y - d1.y * d2.x;
            let l3 = len * len * len;
            g_d1 += (vec2<f32>(d2.y, -d2.x) / l3 - d1 * (3.0 * c / (l3 * len * len))) * g_kappa;
            g_d2 += vec2<f32>(-d1.y, d1.x) / l3 * g_kappa;
        }
        let c0 = g_origin * bw[0].x + g_d1 * bw[1].x + g_d2 * bw[2].x;
        let c1 = g_origin * bw[0].y + g_d1 * bw[1].y + g_d2 * bw[2].y;
        let c2 = g_origin * bw[0].z + g_d1 * bw[1].z + g_d2 * bw[2].z;
        let c3 = g_origin * bw[0].w + g_d1 * bw[1].w + g_d2 * bw[2].w;
        c01 = vec4<f32>(c0, c1);
        c23 = vec4<f32>(c2, c3);
    } else {
        // origin = end ± tangent · u; the tangent is (p_to - p_from) / |p_to - p_from|, with
        // the end point as `to` at the end and as `from` at the start.
        let at_end = (fr.seg & FRAME_AT_END) != 0u;
        g_t += g_origin * select(-fr.t, fr.t, at_end);
        // (sample_frame's d1 on caps: p_to - p_from, zero without a tangent.)
        var g_diff = vec2<f32>(0.0);
        let len = length(sf.d1);
        if len > 0.0 {
            g_diff = unit_adjoint(sf.d1 / len, len, g_t);
        }
        let sign = select(-1.0, 1.0, at_end);
        c01 = vec4<f32>(g_origin + sign * g_diff, -sign * g_diff);
    }
    sample_grad[3u * i] = c01;
    sample_grad[3u * i + 1u] = c23;
    sample_grad[3u * i + 2u] = vec4<f32>(g_a * ext_a.y, g_tex_shared, g_density, 0.0);
}
