// stroke_grad.wgsl: the per-stroke reduction of the expansion's adjoint (CPU model:
// splat::device::adjoint_from_samples). One invocation per stroke walks the stroke's samples
// in order and sums what adjoint.wgsl left per sample into the stroke's gradient: the
// control-point contributions (a body sample's four to its segment's points; a cap's to the
// end point and the end tangent's other point), ∂L/∂w at the sample times T^j into the width
// coefficients, the shared texture value's gradient and each row's own (row_tex, for
// textures of several rows) through the bilinear lookup into the texture logits
// (o (1 - o) per cell) and k, d, and the density share. The layout of a stroke's gradient is
// layout.rs's grad_len: points (x, y), widths, cells, k, d, density.
//
// Serial per stroke, in sample order, so the sums are deterministic without float atomics;
// it is the only writer of its stroke's range. Limits: a stroke is one invocation, so a batch
// of few long strokes runs few invocations (the per-sample work is in adjoint.wgsl, in
// parallel; what is left here is additions).

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(13) var<storage, read> samples: array<Sample>;
@group(0) @binding(15) var<storage, read> sample_grad: array<vec4<f32>>;
@group(0) @binding(16) var<storage, read> row_tex: array<f32>;
@group(0) @binding(21) var<storage, read_write> stroke_grad: array<f32>;

fn add_point(st: StrokeRef, p: u32, g: vec2<f32>) {
    let at = st.grad + 2u * p;
    stroke_grad[at] += g.x;
    stroke_grad[at + 1u] += g.y;
}

// The adjoint of one texture lookup of value gradient g at normalised arc length t_norm
// (splat's texture_adjoint): into the cells' logits, and through frac(kT + d) into k and d.
fn texture_adjoint(st: StrokeRef, l: TexLookup, t_norm: f32, g: f32) {
    let cells = st.grad + 2u * st.points + st.widths;
    let kd = cells + l.rows * l.cols;
    let idx = vec4<u32>(
        l.i0 * l.cols + l.j0,
        l.i0 * l.cols + l.j1,
        l.i1 * l.cols + l.j0,
        l.i1 * l.cols + l.j1,
    );
    let wu = l.wu;
    let wv = l.wv;
    let w = vec4<f32>((1.0 - wv) * (1.0 - wu), (1.0 - wv) * wu, wv * (1.0 - wu), wv * wu);
    var o = vec4<f32>(0.0);
    for (var q = 0u; q < 4u; q++) {
        o[q] = bitcast<f32>(tex[cells_start(st) + idx[q]]);
        stroke_grad[cells + idx[q]] += g * w[q] * o[q] * (1.0 - o[q]);
    }
    let d_fu = (1.0 - wv) * (o.y - o.x) + wv * (o.w - o.z);
    let g_fu = g * d_fu * f32(l.cols);
    stroke_grad[kd] += g_fu * t_norm;
    stroke_grad[kd + 1u] += g_fu;
}

@compute @workgroup_size(64, 1, 1)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let k = group_index(wg, params.groups_x_strokes) * 64u + li;
    if k >= params.n_strokes {
        return;
    }
    let st = strokes[k];
    let cells = tex[st.tex] * tex[st.tex + 1u];
    let len = 2u * st.points + st.widths + cells + 3u;
    for (var j = 0u; j < len; j++) {
        stroke_grad[st.grad + j] = 0.0;
    }
    let widths = st.grad + 2u * st.points;
    var density = 0.0;
    for (var i = st.sample_start; i < st.sample_end; i++) {
        let fr = frames[i];
        let c01 = sample_grad[3u * i];
        let c23 = sample_grad[3u * i + 1u];
        let rest = sample_grad[3u * i + 2u];
        if (fr.seg & FRAME_CAP) == 0u {
            let p = 3u * (fr.seg & FRAME_INDEX);
            add_point(st, p, c01.xy);
            add_point(st, p + 1u, c01.zw);
            add_point(st, p + 2u, c23.xy);
            add_point(st, p + 3u, c23.zw);
        } else {
            let end = select(0u, st.points - 1u, (fr.seg & FRAME_AT_END) != 0u);
            let other = fr.seg & FRAME_INDEX;
            add_point(st, end, c01.xy);
            if other != end {
                add_point(st, other, c01.zw);
            }
        }
        var pw = 1.0;
        for (var j = 0u; j < st.widths; j++) {
            stroke_grad[widths + j] += rest.x * pw;
            pw *= fr.t_norm;
        }
        density += rest.z;
        let smp = samples[i];
        let along = sample_along(smp);
        if rest.y == 0.0 && !along {
            continue;
        }
        // The same lookup rows.wgsl and adjoint.wgsl made.
        let ta = tex_along(st, fr.t_norm);
        if rest.y != 0.0 {
            texture_adjoint(st, tex_lookup(st.tex, ta.j0, ta.wu, 0.0), fr.t_norm, rest.y);
        }
        if along {
            let n_rows = sample_rows(smp);
            let a = sample_extent(fr, st).x;
            for (var r = 0u; r < n_rows; r++) {
                let g = row_tex[smp.first + r];
                if g != 0.0 {
                    let s = row_geom(sample_band(smp), a, r, n_rows).s;
                    texture_adjoint(st, tex_lookup(st.tex, ta.j0, ta.wu, s), fr.t_norm, g);
                }
            }
        }
    }
    stroke_grad[st.grad + len - 1u] = density;
}
