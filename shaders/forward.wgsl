// forward.wgsl: order-independent compositing. One workgroup per tile, one invocation per
// pixel: T = Π (1 - α_g) over the tile's Gaussians, in entry order (no sort, no atomics). The
// tile's Gaussians are staged through workgroup memory in chunks of 64.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> gauss: array<Gaussian>;
@group(0) @binding(2) var<storage, read> entries: array<Entry>;
@group(0) @binding(3) var<storage, read> tiles: array<Tile>;
@group(0) @binding(4) var<storage, read> jobs: array<Job>;
@group(0) @binding(5) var<storage, read_write> t_img: array<f32>;

var<workgroup> chunk: array<Gaussian, 64>;

@compute @workgroup_size(8, 8, 1)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_id) lid: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let ti = group_index(wg, params.groups_x_tiles);
    if ti >= params.n_tiles {
        return;
    }
    let tile = tiles[ti];
    let job = jobs[tile.job];
    let px = tile.px0 + lid.x;
    let py = tile.py0 + lid.y;
    var t = 1.0;
    for (var base = tile.start; base < tile.end; base += 64u) {
        let k = base + li;
        if k < tile.end {
            chunk[li] = gauss[entries[k].gauss];
        }
        workgroupBarrier();
        let n = min(64u, tile.end - base);
        for (var j = 0u; j < n; j++) {
            let g = chunk[j];
            if in_box(g, px, py) {
                t *= 1.0 - g.opacity * weight(g, px, py);
            }
        }
        workgroupBarrier();
    }
    if px < job.width && py < job.height {
        t_img[job.pix_offset + py * job.width + px] = t;
    }
}
