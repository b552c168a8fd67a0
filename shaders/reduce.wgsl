// reduce.wgsl: per-Gaussian gradients. One invocation per Gaussian adds its entries' partial
// sums (listed in gauss_entries[gauss_start[i]..gauss_start[i + 1]], in tile order), so the
// result is deterministic and needs no float atomics.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(9) var<storage, read> partial: array<vec4<f32>>;
@group(0) @binding(10) var<storage, read> gauss_start: array<u32>;
@group(0) @binding(11) var<storage, read> gauss_entries: array<u32>;
@group(0) @binding(12) var<storage, read_write> gauss_grad: array<vec4<f32>>;

@compute @workgroup_size(64, 1, 1)
fn main(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = group_index(wg, params.groups_x_gauss) * 64u + li;
    if i >= params.n_gauss {
        return;
    }
    var s = vec4<f32>(0.0);
    for (var k = gauss_start[i]; k < gauss_start[i + 1u]; k++) {
        s += partial[gauss_entries[k]];
    }
    gauss_grad[i] = s;
}
