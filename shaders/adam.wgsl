// adam.wgsl: one Adam step (src/engine/optim.rs, the CPU version this kernel is held to) of
// every parameter a fit trains, in place on the device. The parameters sit in the layout of
// the strokes' gradients that stroke_grad.wgsl writes (per stroke: the control points' x and
// y, the width coefficients (Bernstein ones where ADAM_BERNSTEIN says the width is stepped in
// that basis), the texture logits, k, d, and one float the step does not use),
// then three floats per drawing: ink, paper and density. The moments m and v sit beside them,
// float for float; a width stepped in the Bernstein basis keeps its moments in that basis, as
// the CPU does.
//
// Three entry points. `main` steps: one invocation per entry (a stroke, or a drawing's three
// global floats), its gradient read at `grad` (the batch's stroke gradients, or the caller's
// array laid out as the values) times `scale` (the fit steps on the loss times the pixel
// count). Within a chain of iterations on the device (GpuContext::chain) two more run around
// it: `globals` before (per job: the loss and the gradients of ink and paper from the loss
// kernel's tile sums, the density's from the strokes' shares, into the gradient array after
// the strokes'), `write` after every step but the chain's last, whose writes nothing would
// read (the stepped values into what the next iteration's kernels
// read: control points, the stroke tables' k, d, width monomials and cell opacities, the
// jobs' ink, span and density), and then makes the kept sample layout follow the stepped
// stroke as the CPU's does (splat's follow_stroke: body samples to where their normalised arc
// length now is, on an arc-length walk of ARC_SAMPLES_PER_SEGMENT chords per segment, cells
// scaled by the stroke's length over its length at the chain's start; the samples' rows follow
// the stepped widths in rows.wgsl, within the Gaussian slots the chain's pack gave them).
//
// In `main` an entry's floats are
// stepped in order, so the closed strokes' tie of first and last point, the Bernstein change of
// basis and the clamps need no second pass. Written per entry, not per float, because a stroke
// has at most a few hundred floats and a fit has tens to hundreds of strokes: the step is a
// small share of an iteration either way.
//
// Limits: the arc-length walk of `write` is serial per stroke (three passes over its chords:
// the length, the body samples, the interior ones), like the rest of an entry's work;
// f32 throughout (the CPU steps in f64); a gradient below about 1e-19 squares to a
// denormal the device may flush, so its step differs from the CPU's; a width is stepped in the
// Bernstein basis only up to degree 8 (layout.rs BERNSTEIN_MAX_COEFFS; the Rust side refuses
// a higher one: the gradient's change of basis sums terms of C(m, k)·C(k, i), which f32
// loses beyond).

struct AdamParams {
    n_entries: u32,
    groups_x: u32,
    // Added to every entry's step count (the steps run since the entries were written); in a
    // chain, the iteration (which row of `rates` the step reads, of `losses` `globals` writes).
    step: u32,
    n_jobs: u32,
}

// The learning rates of one job at one step (rates[step · n_jobs + job]).
struct Rates {
    points: f32,
    width: f32,
    texture: f32,
    kd: f32,
    levels: f32,
    density: f32,
    _pad0: u32,
    _pad1: u32,
}

// A stroke, or a drawing's globals (ADAM_GLOBAL): its values and moments start at `start`,
// its gradient at `grad`, scaled by `scale`; `t` is its Adam step count at this step (with
// params.step added); `first_point` is its first control point in point_frozen; `owner` is
// the stroke (batch numbering) or job whose tables `write` fills; `job` picks its rates.
struct AdamEntry {
    start: u32,
    grad: u32,
    n_points: u32,
    n_widths: u32,
    n_cells: u32,
    flags: u32,
    t: u32,
    first_point: u32,
    scale: f32,
    owner: u32,
    job: u32,
    _pad1: u32,
}

// One job of a chain: where `globals` writes its three gradients (ink, paper, density), its
// strokes (batch numbering) and its tiles' count.
struct ChainJob {
    grad: u32,
    first_stroke: u32,
    n_strokes: u32,
    n_tiles: u32,
}

@group(0) @binding(0) var<uniform> ap: AdamParams;
@group(0) @binding(1) var<storage, read> entries: array<AdamEntry>;
@group(0) @binding(2) var<storage, read_write> values: array<f32>;
@group(0) @binding(3) var<storage, read> grads: array<f32>;
@group(0) @binding(4) var<storage, read_write> mom_m: array<f32>;
@group(0) @binding(5) var<storage, read_write> mom_v: array<f32>;
@group(0) @binding(6) var<storage, read> point_frozen: array<u32>;
@group(0) @binding(7) var<storage, read> rates: array<Rates>;

// The rates of the entry `main` steps.
var<private> lr: Rates;

// In `globals` and `write`:
@group(0) @binding(11) var<storage, read> chain_jobs: array<ChainJob>;
@group(0) @binding(12) var<storage, read> jobs: array<Job>;
@group(0) @binding(13) var<storage, read> tile_sums: array<vec4<f32>>;
@group(0) @binding(14) var<storage, read> strokes: array<StrokeRef>;
@group(0) @binding(15) var<storage, read> tex: array<u32>;
@group(0) @binding(16) var<storage, read_write> grads_out: array<f32>;
@group(0) @binding(17) var<storage, read_write> losses: array<f32>;
@group(0) @binding(18) var<storage, read_write> points_out: array<vec2<f32>>;
@group(0) @binding(19) var<storage, read_write> tex_out: array<u32>;
@group(0) @binding(20) var<storage, read_write> jobs_out: array<Job>;
// In `write`, for the kept layout to follow its strokes (splat's follow_stroke): the batch's
// frames and samples, and what of them the chain started with (each entry's stroke length,
// each sample's cell), which `write` keeps at the chain's first iteration.
@group(0) @binding(21) var<storage, read_write> frames_out: array<Frame>;
@group(0) @binding(22) var<storage, read_write> samples_out: array<Sample>;
@group(0) @binding(23) var<storage, read_write> laid_len: array<f32>;
@group(0) @binding(24) var<storage, read_write> laid_cell: array<f32>;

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
// respect to the monomials at grads[gw..gw + n], pulled to the Bernstein coefficients.
fn step_bernstein(w: u32, gw: u32, n: u32, scale: f32, c1: f32, c2: f32) {
    let m = n - 1u;
    for (var i = 0u; i < n; i++) {
        // The transpose of the map from Bernstein coefficients to monomials.
        var gb = 0.0;
        for (var k = i; k < n; k++) {
            gb += binom(m, k) * alternating(k, i) * binom(k, i) * grads[gw + k];
        }
        let x = values[w + i] - lr.width * adam1(w + i, gb * scale, c1, c2);
        values[w + i] = max(x, MIN_HALF_WIDTH);
    }
}

fn step_stroke(e: AdamEntry, c1: f32, c2: f32) {
    let s = e.start;
    let gs = e.grad;
    let sc = e.scale;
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
            var g = vec2<f32>(grads[gs + 2u * i], grads[gs + 2u * i + 1u]);
            if closed && i == 0u {
                // The first and last point are one: their gradients add.
                g += vec2<f32>(grads[gs + last], grads[gs + last + 1u]);
            }
            let x = s + 2u * i;
            values[x] -= lr.points * adam1(x, g.x * sc, c1, c2);
            values[x + 1u] -= lr.points * adam1(x + 1u, g.y * sc, c1, c2);
        }
        if closed && point_frozen[e.first_point] == 0u {
            values[s + last] = values[s];
            values[s + last + 1u] = values[s + 1u];
        }
    }
    let w = s + 2u * n;
    let gw = gs + 2u * n;
    if (e.flags & ADAM_WIDTH) != 0u && e.n_widths > 0u {
        if (e.flags & ADAM_BERNSTEIN) != 0u {
            step_bernstein(w, gw, e.n_widths, sc, c1, c2);
        } else {
            // A constant width, or a polynomial too high for the basis change: the monomials
            // as they are, the constant one kept at MIN_HALF_WIDTH or more.
            for (var k = 0u; k < e.n_widths; k++) {
                values[w + k] -= lr.width * adam1(w + k, grads[gw + k] * sc, c1, c2);
            }
            values[w] = max(values[w], MIN_HALF_WIDTH);
        }
    }
    if (e.flags & ADAM_TEXTURE) != 0u {
        let l = w + e.n_widths;
        let gl = gw + e.n_widths;
        for (var i = 0u; i < e.n_cells; i++) {
            let x = values[l + i] - lr.texture * adam1(l + i, grads[gl + i] * sc, c1, c2);
            values[l + i] = clamp(x, -LOGIT_LIMIT, LOGIT_LIMIT);
        }
        let k = l + e.n_cells;
        let gk = gl + e.n_cells;
        let dk = adam1(k, grads[gk] * sc, c1, c2);
        let dd = adam1(k + 1u, grads[gk + 1u] * sc, c1, c2);
        values[k] = max(values[k] - lr.kd * dk, K_MIN);
        values[k + 1u] -= lr.kd * dd;
    }
}

fn step_globals(e: AdamEntry, c1: f32, c2: f32) {
    let s = e.start;
    let gs = e.grad;
    if (e.flags & ADAM_LEVELS) != 0u {
        for (var i = 0u; i < 2u; i++) {
            let x = values[s + i] - lr.levels * adam1(s + i, grads[gs + i] * e.scale, c1, c2);
            values[s + i] = clamp(x, 0.0, 1.0);
        }
    }
    if (e.flags & ADAM_DENSITY) != 0u {
        let i = s + 2u;
        let x = values[i] - lr.density * adam1(i, grads[gs + 2u] * e.scale, c1, c2);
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
    lr = rates[ap.step * ap.n_jobs + e.job];
    let t = f32(e.t + ap.step);
    let c1 = bias_correction(ADAM_LN_BETA1, t);
    let c2 = bias_correction(ADAM_LN_BETA2, t);
    if (e.flags & ADAM_GLOBAL) != 0u {
        step_globals(e, c1, c2);
    } else {
        step_stroke(e, c1, c2);
    }
}

// Per job of a chain: its loss at this iteration (Σ r² · 1/n, the tiles in order) into
// losses[step · n_jobs + job], and the gradients of ink and paper (the tile sums) and of the
// density (its strokes' shares, in order) into grads_out[grad..grad + 3]: as the CPU adds the
// read-back tile sums and the shares (GpuRenderer::finish, pack::unpack_grad), in f32.
@compute @workgroup_size(64, 1, 1)
fn globals(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let j = group_index(wg, ap.groups_x) * 64u + li;
    if j >= ap.n_jobs {
        return;
    }
    let cj = chain_jobs[j];
    let job = jobs[j];
    var sums = vec4<f32>(0.0);
    for (var t = job.tile_offset; t < job.tile_offset + cj.n_tiles; t++) {
        sums += tile_sums[t];
    }
    var density = 0.0;
    for (var k = cj.first_stroke; k < cj.first_stroke + cj.n_strokes; k++) {
        let sr = strokes[k];
        let cells = tex[sr.tex] * tex[sr.tex + 1u];
        density += grads_out[sr.grad + 2u * sr.points + sr.widths + cells + 2u];
    }
    grads_out[cj.grad] = sums.y;
    grads_out[cj.grad + 1u] = sums.z;
    grads_out[cj.grad + 2u] = density;
    losses[ap.step * ap.n_jobs + j] = sums.x * job.inv_n;
}

// Per entry of a chain: its stepped values into the buffers the next iteration reads (every
// value, trained or not: the untrained ones are the f32 the pack uploaded).
@compute @workgroup_size(64, 1, 1)
fn write(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let ei = group_index(wg, ap.groups_x) * 64u + li;
    if ei >= ap.n_entries {
        return;
    }
    let e = entries[ei];
    let s = e.start;
    if (e.flags & ADAM_GLOBAL) != 0u {
        var job = jobs_out[e.owner];
        job.ink = values[s];
        job.span = values[s + 1u] - values[s];
        job.rho = values[s + 2u];
        jobs_out[e.owner] = job;
        return;
    }
    let sr = strokes[e.owner];
    keep_laid(ei, sr);
    for (var i = 0u; i < e.n_points; i++) {
        points_out[sr.first_point + i] = vec2<f32>(values[s + 2u * i], values[s + 2u * i + 1u]);
    }
    let w = s + 2u * e.n_points;
    let n = e.n_widths;
    let table = sr.tex;
    for (var k = 0u; k < n; k++) {
        var a = values[w + k];
        if (e.flags & ADAM_BERNSTEIN) != 0u {
            // Back to the monomials the tables hold (fit/bernstein.rs to_monomial); only the
            // drawing goes back in f64.
            let m = n - 1u;
            var sum = 0.0;
            for (var i = 0u; i <= k; i++) {
                sum += alternating(k, i) * binom(k, i) * values[w + i];
            }
            a = binom(m, k) * sum;
        }
        tex_out[table + TABLE_HEAD + k] = bitcast<u32>(a);
    }
    let l = w + n;
    tex_out[table + 2u] = bitcast<u32>(values[l + e.n_cells]);
    tex_out[table + 3u] = bitcast<u32>(values[l + e.n_cells + 1u]);
    for (var i = 0u; i < e.n_cells; i++) {
        let o = 1.0 / (1.0 + exp(-values[l + i]));
        tex_out[table + TABLE_HEAD + n + i] = bitcast<u32>(o);
    }
    follow_stroke(ei, sr);
}

// Where the arc-length walk along a stroke stands (stroke.rs ArcLengthTable, whose entries
// it visits in order without storing them): at entry `idx` (segment idx / (N + 1), chord end
// idx % (N + 1) of N = ARC_SAMPLES_PER_SEGMENT), with the cumulative length there (c1) and at
// the entry before (c0), and the point there relative to its segment's first control point.
struct Walk {
    idx: u32,
    c0: f32,
    c1: f32,
    p: vec2<f32>,
}

// Point of the stroke's segment `seg` at t, relative to the segment's first point (as
// expansion.wgsl's frame, so the f32 sums are over the segment's extent).
fn segment_point(sr: StrokeRef, seg: u32, t: f32) -> vec2<f32> {
    let p = sr.first_point + 3u * seg;
    let p0 = points_out[p];
    let mt = 1.0 - t;
    return 3.0 * mt * mt * t * (points_out[p + 1u] - p0) + 3.0 * mt * t * t
        * (points_out[p + 2u] - p0) + t * t * t * (points_out[p + 3u] - p0);
}

fn walk_next(w: Walk, sr: StrokeRef) -> Walk {
    let idx = w.idx + 1u;
    let j = idx % (ARC_SAMPLES_PER_SEGMENT + 1u);
    if j == 0u {
        // A segment's first entry is its start, where the last one ended: no chord.
        return Walk(idx, w.c1, w.c1, vec2<f32>(0.0));
    }
    let t = f32(j) / f32(ARC_SAMPLES_PER_SEGMENT);
    let p = segment_point(sr, idx / (ARC_SAMPLES_PER_SEGMENT + 1u), t);
    return Walk(idx, w.c1, w.c1 + length(p - w.p), p);
}

// Entries of the stroke's arc-length table (none: no segment, or no samples to follow).
fn table_entries(sr: StrokeRef) -> u32 {
    if sr.points < 4u || sr.sample_end <= sr.sample_start {
        return 0u;
    }
    return (sr.points - 1u) / 3u * (ARC_SAMPLES_PER_SEGMENT + 1u);
}

// At the chain's first iteration, before its step is written: what entry ei's stroke was
// laid out with (the layout packed is the one of the stroke as it is now), its length and
// its samples' cells, for follow_stroke to scale from.
fn keep_laid(ei: u32, sr: StrokeRef) {
    let entries = table_entries(sr);
    if ap.step != 0u || entries == 0u {
        return;
    }
    laid_len[ei] = stroke_length(sr, entries);
    for (var i = sr.sample_start; i < sr.sample_end; i++) {
        laid_cell[i] = samples_out[i].cell;
    }
}

// The stroke's centerline length (the table's last entry).
fn stroke_length(sr: StrokeRef, entries: u32) -> f32 {
    var w = Walk(0u, 0.0, 0.0, vec2<f32>(0.0));
    while w.idx + 1u < entries {
        w = walk_next(w, sr);
    }
    return w.c1;
}

// The kept layout of entry ei's stroke follows the values `write` just wrote (splat's
// follow_stroke, the CPU version this is held to): each body sample goes to where its
// normalised arc length now is, its cell scaled by the stroke's length now over its length
// when the chain started; caps, rows and bands stay. The samples are in runs of increasing T
// (the body's, then the interior's): the walk goes on within a run and starts again where T
// goes back.
fn follow_stroke(ei: u32, sr: StrokeRef) {
    let entries = table_entries(sr);
    if entries == 0u {
        return;
    }
    let len = stroke_length(sr, entries);
    let laid = laid_len[ei];
    let ratio = select(1.0, len / laid, laid > MIN_LAID_LEN);
    var w = Walk(0u, 0.0, 0.0, vec2<f32>(0.0));
    for (var i = sr.sample_start; i < sr.sample_end; i++) {
        var fr = frames_out[i];
        if (fr.seg & FRAME_CAP) != 0u {
            continue;
        }
        let at = clamp(fr.t_norm, 0.0, 1.0) * len;
        if w.idx > 0u && w.c0 >= at {
            w = Walk(0u, 0.0, 0.0, vec2<f32>(0.0));
        }
        while w.c1 < at && w.idx + 1u < entries {
            w = walk_next(w, sr);
        }
        let j = w.idx % (ARC_SAMPLES_PER_SEGMENT + 1u);
        var t = 0.0;
        if j > 0u {
            let frac = select(0.0, (at - w.c0) / (w.c1 - w.c0), w.c1 > w.c0);
            t = (f32(j - 1u) + frac) / f32(ARC_SAMPLES_PER_SEGMENT);
        }
        fr.seg = w.idx / (ARC_SAMPLES_PER_SEGMENT + 1u);
        fr.t = t;
        frames_out[i] = fr;
        samples_out[i].cell = max(laid_cell[i] * ratio, MIN_CELL);
    }
}
