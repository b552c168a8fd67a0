// backward.wgsl: the gather per Gaussian. One invocation per (Gaussian, tile) entry sums, over
// the pixels of the Gaussian's box inside the tile, with q = ∂L/∂α = -G / (1 - α):
// (Σ q·e, Σ q·α·dx / σ², Σ q·α·dy / σ², Σ q·α·r² / σ³) = ∂L/∂(opacity, x, y, σ).
// Each entry writes its own slot, so no atomics: reduce.wgsl adds the slots per Gaussian.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> gauss: array<Gaussian>;
@group(0) @binding(2) var<storage, read> entries: array<Entry>;
@group(0) @binding(3) var<storage, read> tiles: array<Tile>;
@group(0) @binding(4) var<storage, read> jobs: array<Job>;
@group(0) @binding(7) var<storage, read> g_img: array<f32>;
@group(0) @binding(9) var<storage, read_write> partial: array<vec4<f32>>;
// The binning's scanned tile counts: tile_count[n_tiles] is the number of entries (the
// buffers hold an upper bound of it).
@group(0) @binding(17) var<storage, read> tile_count: array<u32>;

@compute @workgroup_size(64, 1, 1)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let idx = group_index(wg, params.groups_x_entries) * 64u + li;
    if idx >= min(params.n_entries, tile_count[params.n_tiles]) {
        return;
    }
    let e = entries[idx];
    let g = gauss[e.gauss];
    let tile = tiles[e.tile];
    let job = jobs[tile.job];
    let b = box_of(g);
    let x0 = max(b.x, tile.px0);
    let x1 = min(b.y, tile.px0 + TILE);
    let y0 = max(b.z, tile.py0);
    let y1 = min(b.w, tile.py0 + TILE);
    let s2 = g.sigma * g.sigma;
    let inv = 1.0 / (2.0 * s2);
    var s = vec4<f32>(0.0);
    for (var py = y0; py < y1; py++) {
        let dy = f32(py) + 0.5 - g.y;
        let row = job.pix_offset + py * job.width;
        for (var px = x0; px < x1; px++) {
            let dx = f32(px) + 0.5 - g.x;
            let r2 = dx * dx + dy * dy;
            let w = exp(-r2 * inv);
            let a = g.opacity * w;
            let q = g_img[row + px] / (a - 1.0);
            let qa = q * a;
            s += vec4<f32>(q * w, qa * dx, qa * dy, qa * r2);
        }
    }
    partial[idx] = vec4<f32>(s.x, s.y / s2, s.z / s2, s.w / (s2 * g.sigma));
}
