// Padding of NCHW f32 tensors along H and W (PyTorch F.pad modes). `pad_f32`: one invocation
// per output element; `pad_x4_f32`: four consecutive output columns of one row per invocation with
// vec4 loads and stores (both widths multiples of 4). Linear index = (wid.y * num_workgroups.x
// + wid.x) * WG_SIZE + lid (see ops::grid_1d). (All-zero pads are a buffer copy on the host.)

// Invocations per workgroup, set by the Rust side (ops::pad::WG).
override WG_SIZE: u32;

struct PadParams {
    n: u32,     // output elements
    in_h: u32,
    in_w: u32,
    out_h: u32,
    out_w: u32,
    top: i32,   // rows added above (negative: cropped)
    left: i32,
    value: f32, // constant mode: written outside the input
}

// 0 constant, 1 reflect, 2 replicate, 3 circular.
override PAD_MODE: u32 = 0u;

@group(0) @binding(0) var<uniform> pd: PadParams;
@group(0) @binding(1) var<storage, read> pd_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> pd_y: array<f32>;

// Source index along one axis for output-relative index i = o - pad (may be outside [0, size)).
// reflect: -1 -> 1, size -> size - 2 (pads < size); replicate: clamp; circular: wrap.
fn pad_src(i: i32, size: i32) -> i32 {
    switch PAD_MODE {
        case 1u: {
            var r = i;
            if (r < 0) {
                r = -r;
            }
            if (r >= size) {
                r = 2 * (size - 1) - r;
            }
            return r;
        }
        case 2u: {
            return clamp(i, 0, size - 1);
        }
        case 3u: {
            return ((i % size) + size) % size;
        }
        default: {
            return i;
        }
    }
}

@compute @workgroup_size(WG_SIZE)
fn pad_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= pd.n) {
        return;
    }
    let ow = i % pd.out_w;
    let oh = (i / pd.out_w) % pd.out_h;
    let plane = i / (pd.out_w * pd.out_h);
    let ih = pad_src(i32(oh) - pd.top, i32(pd.in_h));
    let iw = pad_src(i32(ow) - pd.left, i32(pd.in_w));
    var y = pd.value;
    if (ih >= 0 && ih < i32(pd.in_h) && iw >= 0 && iw < i32(pd.in_w)) {
        y = pd_x[(plane * pd.in_h + u32(ih)) * pd.in_w + u32(iw)];
    }
    pd_y[i] = y;
}

// ---- four output columns per invocation: n = output elements / 4, in_w % 4 == 0, out_w % 4 == 0
@group(0) @binding(0) var<uniform> pd4: PadParams;
@group(0) @binding(1) var<storage, read> pd4_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> pd4_y: array<vec4<f32>>;

// Four consecutive inputs from offset `off` (0..3) of a, continuing into b.
fn window4(a: vec4<f32>, b: vec4<f32>, off: u32) -> vec4<f32> {
    switch off {
        case 1u: {
            return vec4<f32>(a.yzw, b.x);
        }
        case 2u: {
            return vec4<f32>(a.zw, b.xy);
        }
        case 3u: {
            return vec4<f32>(a.w, b.xyz);
        }
        default: {
            return a;
        }
    }
}

// Input element `iw` of the row starting at vec4 `r`, or the pad value outside the row.
fn pad4_at(r: u32, iw: i32) -> f32 {
    if (iw < 0 || iw >= i32(pd4.in_w)) {
        return pd4.value;
    }
    return pd4_x[r + u32(iw) / 4u][u32(iw) % 4u];
}

@compute @workgroup_size(WG_SIZE)
fn pad_x4_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
            @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= pd4.n) {
        return;
    }
    let out_w4 = pd4.out_w / 4u;
    let in_w4 = pd4.in_w / 4u;
    let ow = (i % out_w4) * 4u;
    let row = i / out_w4;
    let oh = row % pd4.out_h;
    let plane = row / pd4.out_h;
    let ih = pad_src(i32(oh) - pd4.top, i32(pd4.in_h));
    if (ih < 0 || ih >= i32(pd4.in_h)) {
        pd4_y[i] = vec4<f32>(pd4.value);
        return;
    }
    let r = (plane * pd4.in_h + u32(ih)) * in_w4;
    let s = i32(ow) - pd4.left;
    if (s >= 0 && s + 3 < i32(pd4.in_w)) {
        // Inside the row: the same offset within a vec4 for every invocation (ow is a multiple
        // of 4), so the branch below is uniform.
        let q = u32(s) / 4u;
        let off = u32(s) % 4u;
        let a = pd4_x[r + q];
        if (off == 0u) {
            pd4_y[i] = a;
        } else {
            pd4_y[i] = window4(a, pd4_x[r + q + 1u], off);
        }
        return;
    }
    // At the left or right border: per element, in the op's mode.
    pd4_y[i] = vec4<f32>(pad4_at(r, pad_src(s, i32(pd4.in_w))),
                         pad4_at(r, pad_src(s + 1, i32(pd4.in_w))),
                         pad4_at(r, pad_src(s + 2, i32(pd4.in_w))),
                         pad4_at(r, pad_src(s + 3, i32(pd4.in_w))));
}
