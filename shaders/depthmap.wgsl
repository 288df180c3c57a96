// Small depth-map ops: `invert_valid`, `select` and `column_fill_up` (see ops::depthmap).
// Per-element kernels: linear index = (wid.y * num_workgroups.x + wid.x) * WG_SIZE + lid
// (see ops::grid_1d). The column kernel runs one invocation per column, index = plane * w + x.

// Invocations per workgroup, set by the Rust side per kernel (ops::depthmap::WG, WG_COLS).
override WG_SIZE: u32;

// ---- invert_valid: x > threshold -> max - x, else x -------------------------------------------
struct InvertParams {
    n: u32,
    threshold: f32,
    max_value: f32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> iv: InvertParams;
@group(0) @binding(1) var<storage, read> iv_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> iv_y: array<f32>;

@compute @workgroup_size(WG_SIZE)
fn invert_valid_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                    @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= iv.n) {
        return;
    }
    let x = iv_x[i];
    iv_y[i] = select(x, iv.max_value - x, x > iv.threshold);
}

// Four elements per invocation with 16-byte loads and stores, used when the element count is a
// multiple of 4 (ops::depthmap): index i counts vec4s.
@group(0) @binding(1) var<storage, read> iv4_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> iv4_y: array<vec4<f32>>;

@compute @workgroup_size(WG_SIZE)
fn invert_valid_x4_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= iv.n) {
        return;
    }
    let x = iv4_x[i];
    iv4_y[i] = select(x, vec4<f32>(iv.max_value) - x, x > vec4<f32>(iv.threshold));
}

// ---- select: y where the test on cond holds (and mask != 0), else x ----------------------------
struct SelectParams {
    n: u32,
    mode: u32,      // 0 fill_empty: cond < threshold; 1 replace_valid: cond > threshold
    threshold: f32,
    use_mask: u32,  // 0: the mask binding is a placeholder
}

@group(0) @binding(0) var<uniform> sp: SelectParams;
@group(0) @binding(1) var<storage, read> sp_x: array<f32>;
@group(0) @binding(2) var<storage, read> sp_y: array<f32>;
@group(0) @binding(3) var<storage, read> sp_cond: array<f32>;
@group(0) @binding(4) var<storage, read> sp_mask: array<f32>;
@group(0) @binding(5) var<storage, read_write> sp_out: array<f32>;

@compute @workgroup_size(WG_SIZE)
fn select_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= sp.n) {
        return;
    }
    let c = sp_cond[i];
    var take = select((c < sp.threshold), (c > sp.threshold), sp.mode == 1u);
    if (sp.use_mask != 0u) {
        take = take && sp_mask[i] != 0.0;
    }
    sp_out[i] = select(sp_x[i], sp_y[i], take);
}

// Four elements per invocation (16-byte loads and stores) when the element count is a multiple
// of 4; sp.n counts vec4s.
@group(0) @binding(1) var<storage, read> sp4_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> sp4_y: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> sp4_cond: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> sp4_mask: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read_write> sp4_out: array<vec4<f32>>;

@compute @workgroup_size(WG_SIZE)
fn select_x4_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= sp.n) {
        return;
    }
    let c = sp4_cond[i];
    let t = vec4<f32>(sp.threshold);
    var take = select((c < t), (c > t), sp.mode == 1u);
    if (sp.use_mask != 0u) {
        take = take & (sp4_mask[i] != vec4<f32>(0.0));
    }
    sp4_out[i] = select(sp4_x[i], sp4_y[i], take);
}

// ---- column_fill_up: per column, find the top-most x > threshold -------------------------------
struct ColumnParams {
    columns: u32, // N * C * W
    h: u32,
    w: u32,
    mode: u32,    // 0: copy the top-most valid value upwards; 1: mask (0 above it, 1 elsewhere)
    threshold: f32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<uniform> cf: ColumnParams;
@group(0) @binding(1) var<storage, read> cf_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> cf_y: array<f32>;

@compute @workgroup_size(WG_SIZE)
fn column_fill_up_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                      @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= cf.columns) {
        return;
    }
    let w = cf.w;
    let col = (i / w) * cf.h * w + i % w;
    // Top-most valid row; h when the column has none (then nothing lies above it).
    var top = cf.h;
    var value = 0.0;
    for (var y = 0u; y < cf.h; y++) {
        let v = cf_x[col + y * w];
        if (v > cf.threshold) {
            top = y;
            value = v;
            break;
        }
    }
    if (top == cf.h) {
        top = 0u;
    }
    for (var y = 0u; y < cf.h; y++) {
        let above = y < top;
        if (cf.mode == 1u) {
            cf_y[col + y * w] = select(1.0, 0.0, above);
        } else {
            cf_y[col + y * w] = select(cf_x[col + y * w], value, above);
        }
    }
}

// Four adjacent columns per invocation (16-byte loads and stores), used when W % 4 == 0; index i
// counts groups of 4 columns, cf.columns counts them too. The search stops once all four have
// found their top-most valid pixel.
@group(0) @binding(1) var<storage, read> cf4_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> cf4_y: array<vec4<f32>>;

@compute @workgroup_size(WG_SIZE)
fn column_fill_up_x4_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                       @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= cf.columns) {
        return;
    }
    let w4 = cf.w / 4u;
    let col = (i / w4) * cf.h * w4 + i % w4;
    let thr = vec4<f32>(cf.threshold);
    var top = vec4<u32>(cf.h);
    var value = vec4<f32>(0.0);
    var found = vec4<bool>(false);
    for (var y = 0u; y < cf.h; y++) {
        let v = cf4_x[col + y * w4];
        let hit = (v > thr) & !found;
        top = select(top, vec4<u32>(y), hit);
        value = select(value, v, hit);
        found = found | hit;
        if (all(found)) {
            break;
        }
    }
    top = select(top, vec4<u32>(0u), top == vec4<u32>(cf.h));
    for (var y = 0u; y < cf.h; y++) {
        let above = vec4<u32>(y) < top;
        let o = col + y * w4;
        if (cf.mode == 1u) {
            cf4_y[o] = select(vec4<f32>(1.0), vec4<f32>(0.0), above);
        } else {
            cf4_y[o] = select(cf4_x[o], value, above);
        }
    }
}
