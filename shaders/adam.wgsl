// adam.wgsl: one Adam step (src/core/fit/adam.rs, the CPU version this kernel is held to) of
// every parameter a fit trains, in place on the device. The parameters sit in the layout of
// the strokes' gradients that stroke_grad.wgsl writes (per stroke: the control points' x and
// y, the width coefficients (Bernstein ones where ADAM_BERNSTEIN says the width is stepped in
// that basis), the texture logits, k, d, and one float the step does not use),
// then three floats per drawing: ink, paper and density. The moments m and v sit beside them,
// float for float; a width stepped in the Bernstein basis keeps its moments in that basis, as
// the CPU does.
//
// One invocation per entry (a stroke, or a drawing's three global floats): its floats are
// stepped in order, so the closed strokes' tie of first and last point, the Bernstein change of
// basis and the clamps need no second pass. Written per entry, not per float, because a stroke
// has at most a few hundred floats and a fit has tens to hundreds of strokes: the step is a
// small share of an iteration either way.
//
// Limits: f32 throughout (the CPU steps in f64); a gradient below about 1e-19 squares to a
// denormal the device may flush, so its step differs from the CPU's; a width is stepped in the
// Bernstein basis only up to degree 8 (layout.rs BERNSTEIN_MAX_COEFFS; the Rust side refuses
// a higher one: the gradient's change of basis sums terms of C(m, k)·C(k, i), which f32
// loses beyond).

struct AdamParams {
    lr_points: f32,
    lr_width: f32,
    lr_texture: f32,
    lr_kd: f32,
    lr_levels: f32,
    lr_density: f32,
    n_entries: u32,
    groups_x: u32,
    // Added to every entry's step count (the steps run since the entries were written).
    step: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// A stroke, or a drawing's globals (ADAM_GLOBAL): its floats start at `start`; `t` is its
// Adam step count at this step (with params.step added); `first_point` is its first control
// point in point_frozen.
struct AdamEntry {
    start: u32,
    n_points: u32,
    n_widths: u32,
    n_cells: u32,
    flags: u32,
    t: u32,
    first_point: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> ap: AdamParams;
@group(0) @binding(1) var<storage, read> entries: array<AdamEntry>;
@group(0) @binding(2) var<storage, read_write> values: array<f32>;
@group(0) @binding(3) var<storage, read> grads: array<f32>;
@group(0) @binding(4) var<storage, read_write> mom_m: array<f32>;
@group(0) @binding(5) var<storage, read_write> mom_v: array<f32>;
@group(0) @binding(6) var<storage, read> point_frozen: array<u32>;

// The moments of float i updated with gradient g; returns the step to subtract (before the
// learning rate). c1, c2: the bias corrections 1 - β₁ᵗ, 1 - β₂ᵗ.
fn adam1(i: u32, g: f32, c1: f32, c2: f32) -> f32 {
    let m = ADAM_BETA1 * mom_m[i] + (1.0 - ADAM_BETA1) * g;
    let v = ADAM_BETA2 * mom_v[i] + (1.0 - ADAM_BETA2) * g * g;
    mom_m[i] = m;
    mom_v[i] = v;
    return (m / c1) / (sqrt(v / c2) + ADAM_EPS);
}

// The bias correction 1 - βᵗ from ln β, accurate in f32 (1 - pow(β, t) loses to
// cancellation: at β₂ = 0.999 and small t, 3e-5 of it, which moved the points by 1e-4 px
// in six steps): 1 - exp(y) directly where exp(y) is far from 1, else -expm1(y) by its series
// (terms to y⁹/9!, under 1e-8 relative at |y| ≤ 0.5).
fn bias_correction(ln_beta: f32, t: f32) -> f32 {
    let y = t * ln_beta;
    if y < -0.5 {
        return 1.0 - exp(y);
    }
    var acc = 1.0;
    for (var k = 9u; k >= 2u; k--) {
        acc = 1.0 + y * acc / f32(k);
    }
    return -y * acc;
}

// Binomial coefficient C(n, k), exact in f32 for the degrees stepped here.
fn binom(n: u32, k: u32) -> f32 {
    var c = 1.0;
    for (var j = 0u; j < k; j++) {
        c = c * f32(n - j) / f32(j + 1u);
    }
    return c;
}

// (-1)^(k - i) for i ≤ k.
fn alternating(k: u32, i: u32) -> f32 {
    return select(-1.0, 1.0, (k - i) % 2u == 0u);
}

// The width of one stroke in the Bernstein basis of its degree, where the values hold it
// (fit/bernstein.rs: the step there, written out; the values keep the Bernstein
// coefficients, so no change of basis runs in f32 from one step to the next): gradient with
// respect to the monomials at grads[w..w + n], pulled to the Bernstein coefficients.
fn step_bernstein(w: u32, n: u32, c1: f32, c2: f32) {
    let m = n - 1u;
    for (var i = 0u; i < n; i++) {
        // The transpose of the map from Bernstein coefficients to monomials.
        var gb = 0.0;
        for (var k = i; k < n; k++) {
            gb += binom(m, k) * alternating(k, i) * binom(k, i) * grads[w + k];
        }
        values[w + i] = max(values[w + i] - ap.lr_width * adam1(w + i, gb, c1, c2), MIN_HALF_WIDTH);
    }
}

fn step_stroke(e: AdamEntry, c1: f32, c2: f32) {
    let s = e.start;
    let n = e.n_points;
    if (e.flags & ADAM_POINTS) != 0u {
        // A closed stroke's last point is its first: never stepped, it follows the first.
        let ring = (e.flags & ADAM_CLOSED) != 0u;
        let closed = ring && n > 1u;
        let last = 2u * (n - 1u);
        for (var i = 0u; i < n; i++) {
            if point_frozen[e.first_point + i] != 0u || (ring && i == n - 1u) {
                continue;
            }
            var g = vec2<f32>(grads[s + 2u * i], grads[s + 2u * i + 1u]);
            if closed && i == 0u {
                // The first and last point are one: their gradients add.
                g += vec2<f32>(grads[s + last], grads[s + last + 1u]);
            }
            let x = s + 2u * i;
            values[x] -= ap.lr_points * adam1(x, g.x, c1, c2);
            values[x + 1u] -= ap.lr_points * adam1(x + 1u, g.y, c1, c2);
        }
        if closed && point_frozen[e.first_point] == 0u {
            values[s + last] = values[s];
            values[s + last + 1u] = values[s + 1u];
        }
    }
    let w = s + 2u * n;
    if (e.flags & ADAM_WIDTH) != 0u && e.n_widths > 0u {
        if (e.flags & ADAM_BERNSTEIN) != 0u {
            step_bernstein(w, e.n_widths, c1, c2);
        } else {
            // A constant width, or a polynomial too high for the basis change: the monomials
            // as they are, the constant one kept at MIN_HALF_WIDTH or more.
            for (var k = 0u; k < e.n_widths; k++) {
                values[w + k] -= ap.lr_width * adam1(w + k, grads[w + k], c1, c2);
            }
            values[w] = max(values[w], MIN_HALF_WIDTH);
        }
    }
    if (e.flags & ADAM_TEXTURE) != 0u {
        let l = w + e.n_widths;
        for (var i = 0u; i < e.n_cells; i++) {
            let x = values[l + i] - ap.lr_texture * adam1(l + i, grads[l + i], c1, c2);
            values[l + i] = clamp(x, -LOGIT_LIMIT, LOGIT_LIMIT);
        }
        let k = l + e.n_cells;
        let dk = adam1(k, grads[k], c1, c2);
        let dd = adam1(k + 1u, grads[k + 1u], c1, c2);
        values[k] = max(values[k] - ap.lr_kd * dk, K_MIN);
        values[k + 1u] -= ap.lr_kd * dd;
    }
}

fn step_globals(e: AdamEntry, c1: f32, c2: f32) {
    let s = e.start;
    if (e.flags & ADAM_LEVELS) != 0u {
        for (var i = s; i < s + 2u; i++) {
            values[i] = clamp(values[i] - ap.lr_levels * adam1(i, grads[i], c1, c2), 0.0, 1.0);
        }
    }
    if (e.flags & ADAM_DENSITY) != 0u {
        let i = s + 2u;
        let x = values[i] - ap.lr_density * adam1(i, grads[i], c1, c2);
        values[i] = clamp(x, DENSITY_MIN, DENSITY_MAX);
    }
}

@compute @workgroup_size(64, 1, 1)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let ei = group_index(wg, ap.groups_x) * 64u + li;
    if ei >= ap.n_entries {
        return;
    }
    let e = entries[ei];
    let t = f32(e.t + ap.step);
    let c1 = bias_correction(ADAM_LN_BETA1, t);
    let c2 = bias_correction(ADAM_LN_BETA2, t);
    if (e.flags & ADAM_GLOBAL) != 0u {
        step_globals(e, c1, c2);
    } else {
        step_stroke(e, c1, c2);
    }
}
