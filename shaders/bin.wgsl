// bin.wgsl: tile binning on the device, a counting sort of the (Gaussian, tile) overlaps by
// tile (render::gpu::reference::reference_bins is the same algorithm on the CPU, and a test
// holds the two equal). Entry points, in dispatch order:
//   count   (per Gaussian) its tile count into gauss_start[i], +1 per tile it meets into
//           tile_count; then scan.wgsl turns both into offsets (exclusive prefix sums);
//   tiles   (per tile) the Tile: job, pixel origin, entry range from the scanned counts;
//   scatter (per Gaussian) one Entry per tile it meets, at its tile's next free slot;
//   sort    (per tile) the tile's entries by Gaussian index: the reference's compositing order,
//           so the images and gradients do not depend on the order the scatter ran in;
//   csr     (per entry) its slot into the Gaussian's list gauss_entries, in tile order, for
//           reduce.wgsl.
// The entry buffers are sized by an upper bound from the CPU (render::gpu::bound::entry_bound;
// params.n_entries is that bound); the real count is tile_count[n_tiles] after the scan, and the
// per-entry passes stop there.
// Atomics, and why: count adds integers (exact in any order); scatter takes a slot with
// atomicAdd (the order they come out in is undone by sort). No float atomics.

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> gauss: array<Gaussian>;
@group(0) @binding(2) var<storage, read_write> entries: array<Entry>;
@group(0) @binding(3) var<storage, read_write> tiles: array<Tile>;
@group(0) @binding(4) var<storage, read> jobs: array<Job>;
@group(0) @binding(10) var<storage, read_write> gauss_start: array<u32>;
@group(0) @binding(11) var<storage, read_write> gauss_entries: array<u32>;
@group(0) @binding(17) var<storage, read_write> tile_count: array<atomic<u32>>;
@group(0) @binding(18) var<storage, read_write> tile_fill: array<atomic<u32>>;

// Keys a tile sorts in workgroup memory; longer lists are sorted in place in storage.
const SORT_SHARED: u32 = 2048u;
const SORT_GROUP: u32 = 64u;
const NO_KEY: u32 = 0xffffffffu;

var<workgroup> keys: array<u32, SORT_SHARED>;
var<workgroup> sort_len: u32;

// The job holding Gaussian i (by_tile false) or tile i (by_tile true): the last job whose
// first Gaussian (tile) is at most i. A job without Gaussians shares its offset with the next
// one, which then wins; every job has at least one tile.
fn job_of(i: u32, by_tile: bool) -> u32 {
    var lo = 0u;
    var hi = params.n_jobs;
    while hi - lo > 1u {
        let mid = (lo + hi) / 2u;
        let first = select(jobs[mid].gauss_offset, jobs[mid].tile_offset, by_tile);
        if first <= i {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    return lo;
}

@compute @workgroup_size(64, 1, 1)
fn count(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = group_index(wg, params.groups_x_gauss) * 64u + li;
    if i >= params.n_gauss {
        return;
    }
    let job = jobs[job_of(i, false)];
    let s = tile_span(gauss[i]);
    gauss_start[i] = (s.y - s.x) * (s.w - s.z);
    for (var ty = s.z; ty < s.w; ty++) {
        for (var tx = s.x; tx < s.y; tx++) {
            atomicAdd(&tile_count[job.tile_offset + ty * job.tiles_x + tx], 1u);
        }
    }
}

@compute @workgroup_size(64, 1, 1)
fn make_tiles(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let t = group_index(wg, params.groups_x_tiles_1d) * 64u + li;
    if t >= params.n_tiles {
        return;
    }
    let j = job_of(t, true);
    let job = jobs[j];
    let local = t - job.tile_offset;
    var tile: Tile;
    tile.job = j;
    tile.px0 = (local % job.tiles_x) * TILE;
    tile.py0 = (local / job.tiles_x) * TILE;
    tile.start = atomicLoad(&tile_count[t]);
    tile.end = atomicLoad(&tile_count[t + 1u]);
    tiles[t] = tile;
}

@compute @workgroup_size(64, 1, 1)
fn scatter(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let i = group_index(wg, params.groups_x_gauss) * 64u + li;
    if i >= params.n_gauss {
        return;
    }
    let job = jobs[job_of(i, false)];
    let s = tile_span(gauss[i]);
    for (var ty = s.z; ty < s.w; ty++) {
        for (var tx = s.x; tx < s.y; tx++) {
            let t = job.tile_offset + ty * job.tiles_x + tx;
            let slot = tiles[t].start + atomicAdd(&tile_fill[t], 1u);
            // (The buffers hold the CPU's upper bound of the entries; the scheduler checks
            // the real count, tile_count[n_tiles], against it after the batch.)
            if slot < params.n_entries {
                entries[slot] = Entry(i, t);
            }
        }
    }
}

// The compare-exchange pair of pair index p in one step of a bitonic sorting network whose
// comparators all put the smaller key first: the first step of merging blocks of size k pairs
// mirror positions (flip), the later ones positions j apart.
fn pair(p: u32, k: u32, j: u32, flip: bool) -> vec2<u32> {
    if flip {
        let half = k / 2u;
        let base = (p / half) * k;
        return vec2<u32>(base + p % half, base + k - 1u - p % half);
    }
    let a = (p / j) * 2u * j + p % j;
    return vec2<u32>(a, a + j);
}

@compute @workgroup_size(64, 1, 1)
fn sort(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let ti = group_index(wg, params.groups_x_tiles);
    if ti >= params.n_tiles {
        return;
    }
    let start = tiles[ti].start;
    if li == 0u {
        sort_len = tiles[ti].end - start;
    }
    let n = workgroupUniformLoad(&sort_len);
    if n < 2u {
        return;
    }
    // Padded to a power of two; keys past n are NO_KEY, which no comparator moves.
    let m = 1u << (32u - countLeadingZeros(n - 1u));
    if m <= SORT_SHARED {
        for (var p = li; p < m; p += SORT_GROUP) {
            keys[p] = select(NO_KEY, entries[start + p].gauss, p < n);
        }
        workgroupBarrier();
        for (var k = 2u; k <= m; k <<= 1u) {
            var j = k;
            var flip = true;
            while j >= 2u {
                for (var p = li; p < m / 2u; p += SORT_GROUP) {
                    let ab = pair(p, k, j / 2u, flip);
                    let x = keys[ab.x];
                    let y = keys[ab.y];
                    if x > y {
                        keys[ab.x] = y;
                        keys[ab.y] = x;
                    }
                }
                workgroupBarrier();
                flip = false;
                j /= 2u;
            }
        }
        for (var p = li; p < n; p += SORT_GROUP) {
            entries[start + p].gauss = keys[p];
        }
        return;
    }
    // A long list (a tile under thousands of Gaussians): the same network in storage, where
    // the padding is implicit (a comparator reaching past n has nothing to move).
    for (var k = 2u; k <= m; k <<= 1u) {
        var j = k;
        var flip = true;
        while j >= 2u {
            for (var p = li; p < m / 2u; p += SORT_GROUP) {
                let ab = pair(p, k, j / 2u, flip);
                if ab.y < n {
                    let x = entries[start + ab.x].gauss;
                    let y = entries[start + ab.y].gauss;
                    if x > y {
                        entries[start + ab.x].gauss = y;
                        entries[start + ab.y].gauss = x;
                    }
                }
            }
            storageBarrier();
            flip = false;
            j /= 2u;
        }
    }
}

@compute @workgroup_size(64, 1, 1)
fn csr(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(local_invocation_index) li: u32,
) {
    let slot = group_index(wg, params.groups_x_entries) * 64u + li;
    if slot >= min(params.n_entries, atomicLoad(&tile_count[params.n_tiles])) {
        return;
    }
    let e = entries[slot];
    let s = tile_span(gauss[e.gauss]);
    let tile = tiles[e.tile];
    let tx = tile.px0 / TILE;
    let ty = tile.py0 / TILE;
    let k = (ty - s.z) * (s.y - s.x) + (tx - s.x);
    gauss_entries[gauss_start[e.gauss] + k] = slot;
}
