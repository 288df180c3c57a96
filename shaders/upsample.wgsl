// Spatial resampling of NCHW f32 tensors: nearest (any output size) and bilinear (PyTorch
// `interpolate`). One invocation per output element; linear index
// = (wid.y * num_workgroups.x + wid.x) * WG_SIZE + lid (see ops::grid_1d).

// Invocations per workgroup, set by the Rust side (ops::upsample::WG).
override WG_SIZE: u32;

// ---- nearest ---------------------------------------------------------------------------------
struct NearestParams {
    n: u32,       // output elements
    in_h: u32,
    in_w: u32,
    out_h: u32,
    out_w: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<uniform> nn: NearestParams;
@group(0) @binding(1) var<storage, read> nn_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> nn_y: array<f32>;

// SPEC rule: src = floor(dst * in / out) in exact integer arithmetic (the host checks that
// (out - 1) * in fits in u32). dst < out makes src < in.
fn nearest_src(dst: u32, size: u32, out: u32) -> u32 {
    return (dst * size) / out;
}

@compute @workgroup_size(WG_SIZE)
fn upsample_nearest_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                        @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= nn.n) {
        return;
    }
    let ow = i % nn.out_w;
    let oh = (i / nn.out_w) % nn.out_h;
    let plane = i / (nn.out_w * nn.out_h);
    let ih = nearest_src(oh, nn.in_h, nn.out_h);
    let iw = nearest_src(ow, nn.in_w, nn.out_w);
    nn_y[i] = nn_x[(plane * nn.in_h + ih) * nn.in_w + iw];
}

// ---- bilinear --------------------------------------------------------------------------------
struct BilinearParams {
    n: u32,       // output elements
    in_h: u32,
    in_w: u32,
    out_h: u32,
    out_w: u32,
    ratio_h: f32, // align_corners: (in-1)/(out-1) (0 when out == 1); else 1/scale
    ratio_w: f32,
    align_corners: u32,
}

@group(0) @binding(0) var<uniform> bl: BilinearParams;
@group(0) @binding(1) var<storage, read> bl_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> bl_y: array<f32>;

struct Taps {
    i0: u32,
    i1: u32,
    l1: f32, // weight of i1; i0 gets 1 - l1
}

// PyTorch area_pixel_compute_source_index + guard_index_and_lambda, in f32.
fn bilinear_taps(dst: u32, ratio: f32, size: u32) -> Taps {
    var src: f32;
    if (bl.align_corners != 0u) {
        src = ratio * f32(dst);
    } else {
        src = max(ratio * (f32(dst) + 0.5) - 0.5, 0.0);
    }
    let i0 = min(u32(floor(src)), size - 1u);
    let l1 = clamp(src - f32(i0), 0.0, 1.0);
    let i1 = select(i0, i0 + 1u, i0 < size - 1u);
    return Taps(i0, i1, l1);
}

@compute @workgroup_size(WG_SIZE)
fn upsample_bilinear_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                         @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= bl.n) {
        return;
    }
    let ow = i % bl.out_w;
    let oh = (i / bl.out_w) % bl.out_h;
    let plane = i / (bl.out_w * bl.out_h);
    let th = bilinear_taps(oh, bl.ratio_h, bl.in_h);
    let tw = bilinear_taps(ow, bl.ratio_w, bl.in_w);
    let base = plane * bl.in_h * bl.in_w;
    let r0 = base + th.i0 * bl.in_w;
    let r1 = base + th.i1 * bl.in_w;
    let lw0 = 1.0 - tw.l1;
    let lh0 = 1.0 - th.l1;
    // Same order as PyTorch's CPU kernel: interpolate along W within each row, then along H.
    let top = bl_x[r0 + tw.i0] * lw0 + bl_x[r0 + tw.i1] * tw.l1;
    let bot = bl_x[r1 + tw.i0] * lw0 + bl_x[r1 + tw.i1] * tw.l1;
    bl_y[i] = top * lh0 + bot * th.l1;
}
