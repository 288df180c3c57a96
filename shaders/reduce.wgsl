// Reductions of NCHW f32 tensors, keepdim: over the channels of each pixel (reduce_*_channels,
// softmax_channels; one invocation per pixel, linear index = (wid.y * num_workgroups.x + wid.x)
// * WG_SIZE + lid as in ops::grid_1d) and over each H x W plane (reduce_plane; one workgroup
// per plane, plane = wid.y * num_workgroups.x + wid.x).
//
// Sums are pairwise: each invocation sums its values in blocks of 8 and merges the block sums
// like a binary counter (a block sum is added to one of equal size), so the rounding error grows
// with log(n), not n; the plane kernel then adds the WG_SIZE partial sums as a tree.

// Invocations per workgroup, set by the Rust side (ops::reduce::WG; a power of two).
override WG_SIZE: u32;

struct ReduceParams {
    outer: u32, // channel reductions: N * H * W pixels; plane reduction: N * C planes
    len: u32,   // values reduced per output: C, or H * W
    plane: u32, // channel reductions: H * W (the channel stride)
    _pad: u32,
}

// 0 sum, 1 mean, 2 max.
override REDUCE_OP: u32 = 0u;

fn is_nan(v: f32) -> bool {
    return (bitcast<u32>(v) & 0x7fffffffu) > 0x7f800000u;
}

// PyTorch amax: NaN wins.
fn max_nan(a: f32, b: f32) -> f32 {
    return select(a, b, b > a || is_nan(b));
}

// ---- pairwise summation ----------------------------------------------------------------------
// levels[k] holds the sum of 2^k blocks; `count` blocks have been pushed so far.
struct Pairwise {
    levels: array<f32, 32>,
    count: u32,
    block: f32,
    in_block: u32,
}

fn pw_new() -> Pairwise {
    var p: Pairwise;
    p.count = 0u;
    p.block = 0.0;
    p.in_block = 0u;
    return p;
}

fn pw_add(p: ptr<function, Pairwise>, v: f32) {
    (*p).block += v;
    (*p).in_block += 1u;
    if ((*p).in_block < 8u) {
        return;
    }
    var s = (*p).block;
    var c = (*p).count;
    var level = 0u;
    while ((c & 1u) != 0u) {
        s = (*p).levels[level] + s;
        c = c >> 1u;
        level += 1u;
    }
    (*p).levels[level] = s;
    (*p).count += 1u;
    (*p).block = 0.0;
    (*p).in_block = 0u;
}

fn pw_total(p: ptr<function, Pairwise>) -> f32 {
    var total = (*p).block;
    var c = (*p).count;
    var level = 0u;
    while (c != 0u) {
        if ((c & 1u) != 0u) {
            total += (*p).levels[level];
        }
        c = c >> 1u;
        level += 1u;
    }
    return total;
}

fn finish(s: f32, len: u32) -> f32 {
    if (REDUCE_OP == 1u) {
        return s / f32(len);
    }
    return s;
}

// ---- over channels: x [N, C, H, W] -> y [N, 1, H, W] --------------------------------------------
@group(0) @binding(0) var<uniform> rc: ReduceParams;
@group(0) @binding(1) var<storage, read> rc_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> rc_y: array<f32>;

@compute @workgroup_size(WG_SIZE)
fn reduce_channels_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                       @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= rc.outer) {
        return;
    }
    let n = i / rc.plane;
    let base = n * rc.len * rc.plane + i % rc.plane;
    if (REDUCE_OP == 2u) {
        var m = rc_x[base];
        for (var c = 1u; c < rc.len; c++) {
            m = max_nan(m, rc_x[base + c * rc.plane]);
        }
        rc_y[i] = m;
        return;
    }
    var acc = pw_new();
    for (var c = 0u; c < rc.len; c++) {
        pw_add(&acc, rc_x[base + c * rc.plane]);
    }
    rc_y[i] = finish(pw_total(&acc), rc.len);
}

// ---- softmax over channels: exp(x - max) / sum, per pixel ----------------------------------------
@group(0) @binding(0) var<uniform> sm: ReduceParams;
@group(0) @binding(1) var<storage, read> sm_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> sm_y: array<f32>;

@compute @workgroup_size(WG_SIZE)
fn softmax_channels_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                        @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= sm.outer) {
        return;
    }
    let n = i / sm.plane;
    let base = n * sm.len * sm.plane + i % sm.plane;
    var m = sm_x[base];
    for (var c = 1u; c < sm.len; c++) {
        m = max_nan(m, sm_x[base + c * sm.plane]);
    }
    var acc = pw_new();
    for (var c = 0u; c < sm.len; c++) {
        pw_add(&acc, exp(sm_x[base + c * sm.plane] - m));
    }
    let s = pw_total(&acc);
    for (var c = 0u; c < sm.len; c++) {
        let at = base + c * sm.plane;
        sm_y[at] = exp(sm_x[at] - m) / s;
    }
}

// ---- over H x W: x [N, C, H, W] -> y [N, C, 1, 1] ----------------------------------------------
@group(0) @binding(0) var<uniform> rp: ReduceParams;
@group(0) @binding(1) var<storage, read> rp_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> rp_y: array<f32>;

var<workgroup> rp_part: array<f32, WG_SIZE>;

@compute @workgroup_size(WG_SIZE)
fn reduce_plane_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                    @builtin(local_invocation_index) lid: u32) {
    let plane = wid.y * nwg.x + wid.x;
    if (plane >= rp.outer) {
        return; // the whole workgroup: plane is uniform
    }
    let base = plane * rp.len;
    if (REDUCE_OP == 2u) {
        var m = bitcast<f32>(0xff800000u);
        for (var j = lid; j < rp.len; j += WG_SIZE) {
            m = max_nan(m, rp_x[base + j]);
        }
        rp_part[lid] = m;
    } else {
        var acc = pw_new();
        for (var j = lid; j < rp.len; j += WG_SIZE) {
            pw_add(&acc, rp_x[base + j]);
        }
        rp_part[lid] = pw_total(&acc);
    }
    workgroupBarrier();
    for (var half = WG_SIZE / 2u; half > 0u; half = half >> 1u) {
        if (lid < half) {
            let a = rp_part[lid];
            let b = rp_part[lid + half];
            if (REDUCE_OP == 2u) {
                rp_part[lid] = max_nan(a, b);
            } else {
                rp_part[lid] = a + b;
            }
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        rp_y[plane] = finish(rp_part[0], rp.len);
    }
}
