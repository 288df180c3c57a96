// Spatial resampling of NCHW f32 tensors: nearest (any output size) and bilinear (PyTorch
// `interpolate`). `<op>_f32`: one invocation per output element, linear index
// = (wid.y * num_workgroups.x + wid.x) * WG_SIZE + lid (see ops::grid_1d). `<op>4_f32`: four
// consecutive output columns per step with vec4 loads and stores, one workgroup per output row
// (the host picks it when both widths are multiples of 4 and four outputs' taps lie in two
// aligned input vec4s).

// Invocations per workgroup, set by the Rust side (ops::upsample::WG, ROW_WG).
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
fn bilinear_taps(dst: u32, ratio: f32, size: u32, align_corners: u32) -> Taps {
    var src: f32;
    if (align_corners != 0u) {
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
    let th = bilinear_taps(oh, bl.ratio_h, bl.in_h, bl.align_corners);
    let tw = bilinear_taps(ow, bl.ratio_w, bl.in_w, bl.align_corners);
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

// ---- four output columns per invocation ------------------------------------------------------
// Element k (0..3) of a, and (0..7) of the eight consecutive inputs a, b (by selects, not a
// lane-varying vector index).
fn pick4(a: vec4<f32>, k: u32) -> f32 {
    return select(select(a.x, a.y, k == 1u), select(a.z, a.w, k == 3u), k >= 2u);
}

fn pick8(a: vec4<f32>, b: vec4<f32>, k: u32) -> f32 {
    return select(pick4(a, k & 3u), pick4(b, k & 3u), k >= 4u);
}

// One workgroup per output row (row = wid.y * nwg.x + wid.x, n = N * C * out_h rows); its
// invocations take the row's vec4 columns lid, lid + WG_SIZE, ... So the row's coordinates and
// H taps are found once per row: lavapipe divides integers lane by lane, and four per output
// vec4 cost more than its loads.

// nearest: out_w % 4 == 0, in_w % 4 == 0, in_w <= out_w (so four consecutive destinations
// read at most four consecutive sources, within two vec4s).
@group(0) @binding(0) var<uniform> nn4: NearestParams;
@group(0) @binding(1) var<storage, read> nn4_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> nn4_y: array<vec4<f32>>;

// floor(t / out) for t < 4·out.
fn nearest_steps(t: u32, out: u32) -> u32 {
    return u32(t >= out) + u32(t >= 2u * out) + u32(t >= 3u * out);
}

@compute @workgroup_size(WG_SIZE)
fn upsample_nearest_x4_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                         @builtin(local_invocation_index) lid: u32) {
    let row = wid.y * nwg.x + wid.x;
    if (row >= nn4.n) {
        return;
    }
    let out_w4 = nn4.out_w / 4u;
    let in_w4 = nn4.in_w / 4u;
    let oh = row % nn4.out_h;
    let plane = row / nn4.out_h;
    let r = (plane * nn4.in_h + nearest_src(oh, nn4.in_h, nn4.out_h)) * in_w4;
    let y0 = row * out_w4;
    for (var c = lid; c < out_w4; c += WG_SIZE) {
        // Sources of ow + k: s0 + floor((rem + k·in_w) / out_w), rem + 3·in_w < 4·out_w.
        let t = c * 4u * nn4.in_w;
        let s0 = t / nn4.out_w;
        let rem = t - s0 * nn4.out_w;
        let q = s0 / 4u;
        let a = nn4_x[r + q];
        let b = nn4_x[r + min(q + 1u, in_w4 - 1u)];
        let k0 = s0 - q * 4u;
        nn4_y[y0 + c] = vec4<f32>(
            pick4(a, k0),
            pick8(a, b, k0 + nearest_steps(rem + nn4.in_w, nn4.out_w)),
            pick8(a, b, k0 + nearest_steps(rem + 2u * nn4.in_w, nn4.out_w)),
            pick8(a, b, k0 + nearest_steps(rem + 3u * nn4.in_w, nn4.out_w)));
    }
}

// bilinear: out_w % 4 == 0, in_w % 4 == 0 and ratio_w <= 0.75 or == 1 (the host checks), so
// the W taps of four consecutive outputs span at most eight inputs from the vec4 holding the
// first one's: each input row's share is two vec4 loads.
@group(0) @binding(0) var<uniform> bl4: BilinearParams;
@group(0) @binding(1) var<storage, read> bl4_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> bl4_y: array<vec4<f32>>;

// The W interpolation of one output from the row held in (a, b), which starts at column base.
fn lerp_w(a: vec4<f32>, b: vec4<f32>, base: u32, t: Taps) -> f32 {
    return pick8(a, b, t.i0 - base) * (1.0 - t.l1) + pick8(a, b, t.i1 - base) * t.l1;
}

@compute @workgroup_size(WG_SIZE)
fn upsample_bilinear_x4_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                          @builtin(local_invocation_index) lid: u32) {
    let row = wid.y * nwg.x + wid.x;
    if (row >= bl4.n) {
        return;
    }
    let out_w4 = bl4.out_w / 4u;
    let in_w4 = bl4.in_w / 4u;
    let oh = row % bl4.out_h;
    let plane = row / bl4.out_h;
    let th = bilinear_taps(oh, bl4.ratio_h, bl4.in_h, bl4.align_corners);
    let r0 = (plane * bl4.in_h + th.i0) * in_w4;
    let r1 = (plane * bl4.in_h + th.i1) * in_w4;
    let y0 = row * out_w4;
    for (var c = lid; c < out_w4; c += WG_SIZE) {
        let ow = c * 4u;
        let t0 = bilinear_taps(ow, bl4.ratio_w, bl4.in_w, bl4.align_corners);
        let t1 = bilinear_taps(ow + 1u, bl4.ratio_w, bl4.in_w, bl4.align_corners);
        let t2 = bilinear_taps(ow + 2u, bl4.ratio_w, bl4.in_w, bl4.align_corners);
        let t3 = bilinear_taps(ow + 3u, bl4.ratio_w, bl4.in_w, bl4.align_corners);
        let q = t0.i0 / 4u;
        let q1 = min(q + 1u, in_w4 - 1u);
        let a0 = bl4_x[r0 + q];
        let b0 = bl4_x[r0 + q1];
        let a1 = bl4_x[r1 + q];
        let b1 = bl4_x[r1 + q1];
        let base = q * 4u;
        // As upsample_bilinear_f32: along W within each row, then along H.
        let top = vec4<f32>(lerp_w(a0, b0, base, t0), lerp_w(a0, b0, base, t1),
                            lerp_w(a0, b0, base, t2), lerp_w(a0, b0, base, t3));
        let bot = vec4<f32>(lerp_w(a1, b1, base, t0), lerp_w(a1, b1, base, t1),
                            lerp_w(a1, b1, base, t2), lerp_w(a1, b1, base, t3));
        bl4_y[y0 + c] = top * (1.0 - th.l1) + bot * th.l1;
    }
}
