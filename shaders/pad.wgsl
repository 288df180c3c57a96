// Padding of NCHW f32 tensors along H and W (PyTorch F.pad modes). One invocation per output
// element; linear index = (wid.y * num_workgroups.x + wid.x) * WG_SIZE + lid (see ops::grid_1d).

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
