// conv_deep: convolution for layers with many weights and few output pixels (ops::conv_deep),
// e.g. PENet's 1024-channel layers at 1/32 scale (2x3 pixels in a 64x96 frame, 11x38 at KITTI
// size). The register-tiled kernels (conv.wgsl) run one channel tile per workgroup and stream the
// weights through 64 KiB uniform chunks, one dispatch each: such a layer needs 640 dispatches of
// one mostly idle workgroup. Here the lanes run along the output channels instead, every weight is
// read once per pixel group from one storage buffer, and a layer is one dispatch.
//
// Each invocation computes OT = 4 * OV (OV <= 2) consecutive output channels x PT (<= 4) output
// pixels, consecutive in the dispatch's flattened output grid (rows wrap). Every lane of a
// workgroup works on the same pixels, so the input loads have workgroup-uniform addresses
// (lavapipe loads those once, not lane by lane); the weight loads are consecutive vec4s across
// the lanes. As in conv.wgsl, each input channel's taps are summed in a second tile before they
// are added to the accumulators, for precision; the bias is added after the last channel, then
// the activation.
//
// One dispatch computes one output grid: output row qy * oys + oya, column qx * oxs + oxa, for
// qy < qh, qx < qw; tap (ty, tx) reads input row qy * iys + y0 + ty * ystep, column
// qx * ixs + x0 + tx * xstep (zero outside the input). conv2d: the whole output, iys = stride,
// y0 = -padding, ystep = dilation. conv_transpose2d: one output phase (oys = stride, oya = the
// phase), iys = 1, y0 and ystep from the phase's taps (ops::conv_transpose).
//
// Weights (laid out once, on the device, from the tiled kernels' uniform chunks by
// conv_deep_relayout_f32 below), held as f32 bits in u32 words so that f16 storage
// (device::storage) leaves them f32, like the chunks:
//   dw[woff + ((ci * ny + ty) * nx + tx) * o4 + k] = output channels 4k .. 4k + 3 at that tap,
// zero past O; o4 is a multiple of OV.
//
// Grid: x = channel groups of WG_SIZE * OV vec4s, y (and the part of z above N) = pixel groups,
// z = batch item * zsplit.

struct DeepParams {
    c: u32,       // input channels
    c0: u32,      // of which in dx (the rest in dx1: a fused concat's second source)
    h: u32,       // input size
    w: u32,
    o: u32,       // output channels
    o4: u32,      // weight vec4s per (ci, tap)
    qh: u32,      // this dispatch's output grid
    qw: u32,
    hout: u32,    // the output tensor's size
    wout: u32,
    oys: u32,     // output row = qy * oys + oya
    oya: u32,
    oxs: u32,
    oxa: u32,
    iys: u32,     // input row = qy * iys + y0 + ty * ystep
    ixs: u32,
    ny: u32,      // taps along H and W
    nx: u32,
    y0: i32,
    x0: i32,
    ystep: i32,
    xstep: i32,
    woff: u32,    // this dispatch's first weight vec4
    zsplit: u32,  // z workgroups per batch item
    beta: f32,      // softplus beta, elu alpha, leaky_relu slope
    threshold: f32, // softplus threshold
    _p0: u32,
    _p1: u32,
}

// Output channels (4 * OV) and pixels (PT) per invocation.
override OV: u32 = 1u;
override PT: u32 = 4u;
// Fused epilogue: 0 none, 1 relu, 2 sigmoid, 3 softplus, 4 elu, 5 leaky_relu (conv.wgsl's codes).
override ACT: u32 = 0u;
// Invocations per workgroup, set by the Rust side (ops::conv_deep::WG).
override WG_SIZE: u32;

@group(0) @binding(0) var<uniform> dp: DeepParams;
// A fused input (graph::passes::fuse_conv_input, a concat without transforms) is the concat of
// dx (channels 0 .. c0) and dx1 (c0 .. c); an unfused one binds its input as both.
@group(0) @binding(1) var<storage, read> dx: array<f32>;
@group(0) @binding(2) var<storage, read> dx1: array<f32>;
@group(0) @binding(3) var<storage, read> dw: array<vec4<u32>>;
@group(0) @binding(4) var<storage, read> db: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read_write> dy: array<f32>;

// activate, sigmoid_f32 and the rest: shaders/activation.wgsl (prepended).

// [v * 4 + p]: channels 4v .. 4v + 3 at pixel p (constant indices only once inlined).
alias DeepTile = array<vec4<f32>, 8>;

// One input element of dx, or of dx1 when `second`.
fn deep_x(second: bool, k: i32) -> f32 {
    if (second) {
        return dx1[k];
    }
    return dx[k];
}

// The input at the PT pixels of one tap (rows iy, columns ix), 0 outside.
fn deep_load(second: bool, base: i32, iy: vec4<i32>, ix: vec4<i32>) -> vec4<f32> {
    let ok = (iy >= vec4<i32>(0)) & (iy < vec4<i32>(i32(dp.h))) & (ix >= vec4<i32>(0))
        & (ix < vec4<i32>(i32(dp.w)));
    let k = select(vec4<i32>(0), vec4<i32>(base) + iy * i32(dp.w) + ix, ok);
    var q = vec4<f32>(0.0);
    q.x = select(0.0, deep_x(second, k.x), ok.x);
    if (PT > 1u) { q.y = select(0.0, deep_x(second, k.y), ok.y); }
    if (PT > 2u) { q.z = select(0.0, deep_x(second, k.z), ok.z); }
    if (PT > 3u) { q.w = select(0.0, deep_x(second, k.w), ok.w); }
    return q;
}

// s[v][p] += x[p] * w for the OV weight vec4s wv0, wv1.
fn deep_tap(s: ptr<function, DeepTile>, q: vec4<f32>, w0: vec4<f32>, w1: vec4<f32>) {
    (*s)[0] = fma(vec4<f32>(q.x), w0, (*s)[0]);
    if (PT > 1u) { (*s)[1] = fma(vec4<f32>(q.y), w0, (*s)[1]); }
    if (PT > 2u) { (*s)[2] = fma(vec4<f32>(q.z), w0, (*s)[2]); }
    if (PT > 3u) { (*s)[3] = fma(vec4<f32>(q.w), w0, (*s)[3]); }
    if (OV > 1u) {
        (*s)[4] = fma(vec4<f32>(q.x), w1, (*s)[4]);
        if (PT > 1u) { (*s)[5] = fma(vec4<f32>(q.y), w1, (*s)[5]); }
        if (PT > 2u) { (*s)[6] = fma(vec4<f32>(q.z), w1, (*s)[6]); }
        if (PT > 3u) { (*s)[7] = fma(vec4<f32>(q.w), w1, (*s)[7]); }
    }
}

// Stores channels 4v .. 4v + 3 of pixel p (bias, activation); `q` is the pixel's grid index.
fn deep_store(n: u32, k4: u32, v: u32, q: u32, val: vec4<f32>) {
    if (q >= dp.qh * dp.qw) {
        return;
    }
    let oy = (q / dp.qw) * dp.oys + dp.oya;
    let ox = (q % dp.qw) * dp.oxs + dp.oxa;
    let b = val + db[k4 + v];
    let oc = 4u * (k4 + v);
    let plane = dp.hout * dp.wout;
    let base = ((n * dp.o + oc) * dp.hout + oy) * dp.wout + ox;
    for (var j = 0u; j < 4u; j++) {
        if (oc + j < dp.o) {
            dy[base + j * plane] = activate(b[j], ACT, dp.beta, dp.threshold);
        }
    }
}

@compute @workgroup_size(WG_SIZE)
fn conv_deep_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let n = wid.z / dp.zsplit;
    let pg = (wid.z % dp.zsplit) * nwg.y + wid.y;
    let q0 = pg * PT;
    // First weight vec4 of this invocation's channels (may lie past o4: loads are clamped, the
    // stores skip channels past O).
    let k4 = (wid.x * WG_SIZE + lid) * OV;
    let live = k4 < dp.o4;
    let kw = select(0u, k4, live);
    // Each pixel's input row and column at tap (0, 0); a pixel past the grid reads nothing.
    let qv = vec4<u32>(q0, q0 + 1u, q0 + 2u, q0 + 3u);
    let inside = qv < vec4<u32>(dp.qh * dp.qw);
    let iy0 = select(vec4<i32>(-0x40000000), vec4<i32>((qv / dp.qw) * dp.iys) + dp.y0, inside);
    let ix0 = vec4<i32>((qv % dp.qw) * dp.ixs) + dp.x0;
    var acc: DeepTile;
    var s: DeepTile;
    let taps = dp.ny * dp.nx;
    for (var ci = 0u; ci < dp.c; ci++) {
        let second = ci >= dp.c0;
        let plane = select(n * dp.c0 + ci, n * (dp.c - dp.c0) + ci - dp.c0, second);
        let base = i32(plane * dp.h * dp.w);
        var wi = dp.woff + ci * taps * dp.o4 + kw;
        for (var ty = 0u; ty < dp.ny; ty++) {
            let iy = iy0 + vec4<i32>(i32(ty) * dp.ystep);
            for (var tx = 0u; tx < dp.nx; tx++) {
                let ix = ix0 + vec4<i32>(i32(tx) * dp.xstep);
                let q = deep_load(second, base, iy, ix);
                let w0 = bitcast<vec4<f32>>(dw[wi]);
                var w1 = vec4<f32>(0.0);
                if (OV > 1u) { w1 = bitcast<vec4<f32>>(dw[wi + 1u]); }
                deep_tap(&s, q, w0, w1);
                wi += dp.o4;
            }
        }
        for (var k = 0u; k < 4u * OV; k++) {
            acc[k] += s[k];
            s[k] = vec4<f32>(0.0);
        }
    }
    if (!live) {
        return;
    }
    deep_store(n, k4, 0u, q0, acc[0]);
    if (PT > 1u) { deep_store(n, k4, 0u, q0 + 1u, acc[1]); }
    if (PT > 2u) { deep_store(n, k4, 0u, q0 + 2u, acc[2]); }
    if (PT > 3u) { deep_store(n, k4, 0u, q0 + 3u, acc[3]); }
    if (OV > 1u) {
        deep_store(n, k4, 1u, q0, acc[4]);
        if (PT > 1u) { deep_store(n, k4, 1u, q0 + 1u, acc[5]); }
        if (PT > 2u) { deep_store(n, k4, 1u, q0 + 2u, acc[6]); }
        if (PT > 3u) { deep_store(n, k4, 1u, q0 + 3u, acc[7]); }
    }
}

// conv_deep_relayout_f32: builds the weight buffer above from the tiled kernels' uniform chunks
// (ops::conv::upload_chunks, ops::conv_transpose), once, on the device, so that no host copy of
// the weights has to be kept for it. One dispatch per chunk; invocation i copies the chunk's vec4
// i = ((tl * cic + cl) * taps + k) * ov + v (channel tile ct0 + tl, input channel ci0 + cl, tap
// k, vec4 v of the tile) to its place in the deep layout, skipping vec4s past o4.

struct RelayoutParams {
    taps: u32,
    o4: u32,
    ov: u32,      // vec4s per channel tile in the chunk
    ct0: u32,     // the chunk's first channel tile
    ci0: u32,     // its first input channel
    cic: u32,     // its input channels
    woff: u32,    // the grid's first vec4 in the deep layout
    total: u32,   // vec4s to copy: tiles * cic * taps * ov
}

@group(0) @binding(0) var<uniform> rp: RelayoutParams;
@group(0) @binding(1) var<uniform> rchunk: array<vec4<f32>, 4096>;
@group(0) @binding(2) var<storage, read_write> rout: array<vec4<u32>>;

@compute @workgroup_size(WG_SIZE)
fn conv_deep_relayout_f32(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if (i >= rp.total) {
        return;
    }
    let v = i % rp.ov;
    let k = (i / rp.ov) % rp.taps;
    let cl = (i / (rp.ov * rp.taps)) % rp.cic;
    let tl = i / (rp.ov * rp.taps * rp.cic);
    let k4 = (rp.ct0 + tl) * rp.ov + v;
    if (k4 >= rp.o4) {
        return;
    }
    rout[rp.woff + ((rp.ci0 + cl) * rp.taps + k) * rp.o4 + k4] = bitcast<vec4<u32>>(rchunk[i]);
}
