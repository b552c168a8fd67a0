// scan.wgsl: exclusive prefix sum of u32 counts, in place, in three passes (the binning's
// counts → offsets; bin.wgsl). `blocks`: each workgroup scans SCAN_BLOCK = 1024 counts (256
// invocations × 4) and writes its block's total to `sums`; `sums`: one workgroup scans the
// block totals in chunks of SCAN_BLOCK, carrying the running total; `add`: every count gets its
// block's offset. Sums are integers, so the result is exact and the same on every device.
// Limits: totals wrap past 2³² (the batch's size check refuses such batches before upload).

struct ScanParams {
    n: u32,
    n_blocks: u32,
    groups_x: u32,
    _pad: u32,
}

const SCAN_GROUP: u32 = 256u;
const SCAN_BLOCK: u32 = 1024u;

@group(0) @binding(0) var<uniform> sp: ScanParams;
@group(0) @binding(1) var<storage, read_write> data: array<u32>;
@group(0) @binding(2) var<storage, read_write> sums: array<u32>;

var<workgroup> part: array<u32, SCAN_GROUP>;

// Exclusive scan of `v` (one value per invocation) across the workgroup, with the total in
// part[SCAN_GROUP - 1] afterwards (Hillis-Steele over workgroup memory).
fn scan_group(li: u32, v: u32) -> u32 {
    part[li] = v;
    workgroupBarrier();
    for (var d = 1u; d < SCAN_GROUP; d <<= 1u) {
        var add = 0u;
        if li >= d {
            add = part[li - d];
        }
        workgroupBarrier();
        part[li] += add;
        workgroupBarrier();
    }
    return part[li] - v;
}

@compute @workgroup_size(256, 1, 1)
fn blocks(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let block = group_index(wg, sp.groups_x);
    if block >= sp.n_blocks {
        return;
    }
    let base = block * SCAN_BLOCK + li * 4u;
    var v = vec4<u32>(0u);
    for (var k = 0u; k < 4u; k++) {
        if base + k < sp.n {
            v[k] = data[base + k];
        }
    }
    let own = v.x + v.y + v.z + v.w;
    let before = scan_group(li, own);
    var run = before;
    for (var k = 0u; k < 4u; k++) {
        if base + k < sp.n {
            data[base + k] = run;
        }
        run += v[k];
    }
    if li == SCAN_GROUP - 1u {
        sums[block] = before + own;
    }
}

@compute @workgroup_size(256, 1, 1)
fn scan_sums(@builtin(local_invocation_index) li: u32) {
    var carry = 0u;
    for (var base = 0u; base < sp.n_blocks; base += SCAN_BLOCK) {
        let at = base + li * 4u;
        var v = vec4<u32>(0u);
        for (var k = 0u; k < 4u; k++) {
            if at + k < sp.n_blocks {
                v[k] = sums[at + k];
            }
        }
        let own = v.x + v.y + v.z + v.w;
        var run = carry + scan_group(li, own);
        for (var k = 0u; k < 4u; k++) {
            if at + k < sp.n_blocks {
                sums[at + k] = run;
            }
            run += v[k];
        }
        carry += part[SCAN_GROUP - 1u];
        // Every invocation has read the chunk's total before the next chunk overwrites it.
        workgroupBarrier();
    }
}

@compute @workgroup_size(256, 1, 1)
fn add(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let block = group_index(wg, sp.groups_x);
    if block >= sp.n_blocks {
        return;
    }
    let offset = sums[block];
    let base = block * SCAN_BLOCK + li * 4u;
    for (var k = 0u; k < 4u; k++) {
        if base + k < sp.n {
            data[base + k] += offset;
        }
    }
}
