// loss.wgsl: per-pixel loss and the gradient image. One workgroup per tile: residual
// r = ink + span·T - target (the job's target sits at its own offset in the buffer of
// resident targets; a job without one reads 0), G = ∂L/∂I · span · T with ∂L/∂I = 2r/n, and the tile's sums of
// (r², ∂L/∂ink, ∂L/∂paper) by a tree reduction in workgroup memory (fixed order: the result
// does not depend on scheduling). The CPU adds the tiles' sums in f64.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(3) var<storage, read> tiles: array<Tile>;
@group(0) @binding(4) var<storage, read> jobs: array<Job>;
@group(0) @binding(5) var<storage, read> t_img: array<f32>;
@group(0) @binding(6) var<storage, read> target_img: array<f32>;
@group(0) @binding(7) var<storage, read_write> g_img: array<f32>;
@group(0) @binding(8) var<storage, read_write> tile_sums: array<vec4<f32>>;

var<workgroup> red: array<vec4<f32>, 64>;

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
    var v = vec4<f32>(0.0);
    if px < job.width && py < job.height {
        let i = job.pix_offset + py * job.width + px;
        let t = t_img[i];
        var tgt = 0.0;
        if job.target_offset != NO_TARGET {
            tgt = target_img[job.target_offset + py * job.width + px];
        }
        let r = job.ink + job.span * t - tgt;
        let di = 2.0 * r * job.inv_n;
        g_img[i] = di * job.span * t;
        v = vec4<f32>(r * r, di * (1.0 - t), di * t, 0.0);
    }
    red[li] = v;
    workgroupBarrier();
    for (var s = 32u; s > 0u; s >>= 1u) {
        if li < s {
            red[li] += red[li + s];
        }
        workgroupBarrier();
    }
    if li == 0u {
        tile_sums[ti] = red[0];
    }
}
