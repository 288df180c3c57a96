// conv_gemm: 1x1 stride-1 unpadded ungrouped convolutions as a matrix product (ops::conv_gemm,
// offered by ops::conv to the tuner): each image is a (C x HW) matrix X, the output
// Y (O x HW) = W (O x C) . X, plus the bias, then the activation.
//
// Each invocation computes OT = 4 * OV output channels x PV vec4s of pixels of one image. The
// pixels are counted in vec4 slots (slot s: pixels 4s .. 4s + 3; rows do not matter to a 1x1
// window); workgroup g of an image covers slots g * WG_SIZE * PV .. and its lane `lid` the
// slots g * WG_SIZE * PV + q * WG_SIZE + lid (q < PV), so the 8 lanes lavapipe runs together
// load and store 8 adjacent vec4s (one per lane: on llvmpipe a storage access is a loop over
// the lanes; adjacent lanes touch half the cache lines of lanes 2 vec4s apart).
// Written for lavapipe as conv.wgsl is (read its header): the weights come from a uniform chunk
// laid out by ops::conv::upload_chunks (a workgroup shares its channel tile, so every lane reads
// the same address), X comes from storage as vec4s where HW is a multiple of 4
// (conv1x1_gemm_x4_f32) or one f32 at a time (conv1x1_gemm_f32), and every register index is a
// constant once the overrides are applied (loops with short constant trip counts, which unroll;
// a longer one might not, and a dynamically indexed accumulator array would leave registers).
// Unlike conv2d there is one tap per input channel, so no per-channel partial-sum tile: the
// products are added to the accumulators in input-channel order, which is the direct kernel's
// order (it adds each channel's one product to its running sum); where fma() is a multiply and
// an add, as on lavapipe, the outputs are bit-identical to conv2d's.
//
// Weight chunk layout (tile tl of the chunk, input channel cl of the chunk's range):
//   cw[(tl * cp.cic + cl) * OV + v] = the weights of channels 4v .. 4v+3 of the tile.
// A chunk covers channel tiles ct0 .. and input channels ci0 .. ci0 + cic; later chunks of the
// same tile add to the output (flags bit 0 clear) and only the last (bit 1) adds the bias and
// applies the activation.
//
// Grid: x (and the part of z above N) = slot blocks, y = channel tile within the chunk,
// z = image * zsplit.

struct GemmParams {
    c: u32,       // input channels
    hw: u32,      // pixels per image
    o: u32,       // output channels
    nslots: u32,  // vec4 slots per image: ceil(hw / 4)
    zsplit: u32,  // z workgroups per image
    beta: f32,      // softplus beta
    threshold: f32, // softplus threshold
    ct0: u32,     // first channel tile of this chunk
    ci0: u32,     // first input channel of this chunk
    cic: u32,     // input channels in this chunk
    flags: u32,   // bit 0: first chunk (overwrite), bit 1: last chunk (bias + activation)
    _pad: u32,
}

// Register tile: OT = 4 * OV output channels (OV <= 4) x PV vec4 slots (PV <= 4),
// OV * PV <= 8 (the accumulators, OT * PV vec4s, at most 32 vec4s).
override OV: u32 = 2u;
override PV: u32 = 2u;
// Fused epilogue: 0 none, 1 relu, 2 sigmoid, 3 softplus (conv.wgsl's codes).
override ACT: u32 = 0u;
override WG_SIZE: u32;

const ACC_MAX: u32 = 32u;

@group(0) @binding(0) var<uniform> cp: GemmParams;
@group(0) @binding(1) var<storage, read> cx: array<f32>;
@group(0) @binding(1) var<storage, read> cx4: array<vec4<f32>>;
@group(0) @binding(2) var<uniform> cw: array<vec4<f32>, 4096>;
@group(0) @binding(3) var<storage, read> cb: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> cy: array<f32>;
@group(0) @binding(4) var<storage, read_write> cy4: array<vec4<f32>>;

// activate, sigmoid_f32 and the rest: shaders/activation.wgsl (prepended).

// acc[j * PV + q]: output channel j of the tile, the pixels of slot q.
alias Acc = array<vec4<f32>, ACC_MAX>;
alias Px = array<vec4<f32>, 4>;
alias Wt = array<vec4<f32>, 4>;

struct Tile {
    n: u32,
    tl: u32,   // channel tile within the chunk
    ct: u32,   // global channel tile
    s0: u32,   // slot 0 of the tile; slot q is s0 + q * WG_SIZE
}

fn locate(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) -> Tile {
    var t: Tile;
    t.n = wid.z / cp.zsplit;
    let g = (wid.z % cp.zsplit) * nwg.x + wid.x;
    t.s0 = g * WG_SIZE * PV + lid;
    t.tl = wid.y;
    t.ct = cp.ct0 + wid.y;
    return t;
}

// Slot q of the tile, clamped into the image (past the end: loaded, never stored).
fn slot(t: Tile, q: u32) -> u32 {
    return min(t.s0 + q * WG_SIZE, cp.nslots - 1u);
}

// Channel j (constant after inlining) of the tile: its PV pixel vec4s times weight w.
fn channel(acc: ptr<function, Acc>, x: ptr<function, Px>, j: u32, w: f32) {
    if (j < 4u * OV) {
        let a = j * PV;
        let wv = vec4<f32>(w);
        (*acc)[a] = fma((*x)[0], wv, (*acc)[a]);
        if (PV > 1u) { (*acc)[a + 1u] = fma((*x)[1], wv, (*acc)[a + 1u]); }
        if (PV > 2u) { (*acc)[a + 2u] = fma((*x)[2], wv, (*acc)[a + 2u]); }
        if (PV > 3u) { (*acc)[a + 3u] = fma((*x)[3], wv, (*acc)[a + 3u]); }
    }
}

// One input channel: its PT pixels in x against the OT weights at cw[wb ..].
fn step(acc: ptr<function, Acc>, x: ptr<function, Px>, wb: u32) {
    var w: Wt;
    w[0] = cw[wb];
    if (OV > 1u) { w[1] = cw[wb + 1u]; }
    if (OV > 2u) { w[2] = cw[wb + 2u]; }
    if (OV > 3u) { w[3] = cw[wb + 3u]; }
    channel(acc, x, 0u, w[0].x);
    channel(acc, x, 1u, w[0].y);
    channel(acc, x, 2u, w[0].z);
    channel(acc, x, 3u, w[0].w);
    channel(acc, x, 4u, w[1].x);
    channel(acc, x, 5u, w[1].y);
    channel(acc, x, 6u, w[1].z);
    channel(acc, x, 7u, w[1].w);
    channel(acc, x, 8u, w[2].x);
    channel(acc, x, 9u, w[2].y);
    channel(acc, x, 10u, w[2].z);
    channel(acc, x, 11u, w[2].w);
    channel(acc, x, 12u, w[3].x);
    channel(acc, x, 13u, w[3].y);
    channel(acc, x, 14u, w[3].z);
    channel(acc, x, 15u, w[3].w);
}

// Moves every channel of the tile one down (constant indices only, short loops that unroll).
fn shift_channel(acc: ptr<function, Acc>) {
    for (var j = 0u; j + 1u < 4u * OV; j++) {
        for (var q = 0u; q < PV; q++) {
            (*acc)[j * PV + q] = (*acc)[(j + 1u) * PV + q];
        }
    }
}

// The output from the sum s of this chunk and the output's value so far (read only when this
// chunk is not the first): plus the bias and activated in the last chunk.
fn finish(s0: f32, prev: f32, bias: f32) -> f32 {
    let first = (cp.flags & 1u) != 0u;
    let last = (cp.flags & 2u) != 0u;
    var s = s0 + select(0.0, bias, last);
    if (!first) {
        s += prev;
    }
    if (last) {
        s = activate(s, ACT, cp.beta, cp.threshold);
    }
    return s;
}

// Bias of output channel oc (zero-padded to whole tiles).
fn bias_of(oc: u32) -> f32 {
    return cb[oc / 4u][oc % 4u];
}

// Slot q (constant after inlining) of the tile's channel 0 (accumulator q), `plane` the output
// index of the channel's pixel 0: one vec4 store (HW a multiple of 4).
fn store_q4(t: Tile, acc: ptr<function, Acc>, plane: u32, b: f32, q: u32) {
    let sq = t.s0 + q * WG_SIZE;
    if (q < PV && sq < cp.nslots) {
        let v = (*acc)[q];
        let k = plane / 4u + sq;
        var prev = vec4<f32>(0.0);
        if ((cp.flags & 1u) == 0u) {
            prev = cy4[k];
        }
        cy4[k] = vec4<f32>(finish(v.x, prev.x, b), finish(v.y, prev.y, b),
                           finish(v.z, prev.z, b), finish(v.w, prev.w, b));
    }
}

// The same with scalar stores (any HW), the pixels past the image left out.
fn store_q(t: Tile, acc: ptr<function, Acc>, plane: u32, b: f32, q: u32) {
    let sq = t.s0 + q * WG_SIZE;
    if (q < PV && sq < cp.nslots) {
        let v = (*acc)[q];
        for (var e = 0u; e < 4u; e++) {
            let p = 4u * sq + e;
            if (p < cp.hw) {
                var prev = 0.0;
                if ((cp.flags & 1u) == 0u) {
                    prev = cy[plane + p];
                }
                cy[plane + p] = finish(v[e], prev, b);
            }
        }
    }
}

// The tile's channels, one at a time: loops with a dynamic trip count (small code) that store
// channel 0 and shift the others down, so the accumulators keep constant indices.
fn store_tile4(t: Tile, acc: ptr<function, Acc>) {
    let oc0 = t.ct * 4u * OV;
    for (var j = 0u; j < min(4u * OV, cp.o - oc0); j++) {
        let b = bias_of(oc0 + j);
        let plane = (t.n * cp.o + oc0 + j) * cp.hw;
        store_q4(t, acc, plane, b, 0u);
        store_q4(t, acc, plane, b, 1u);
        store_q4(t, acc, plane, b, 2u);
        store_q4(t, acc, plane, b, 3u);
        shift_channel(acc);
    }
}

fn store_tile(t: Tile, acc: ptr<function, Acc>) {
    let oc0 = t.ct * 4u * OV;
    for (var j = 0u; j < min(4u * OV, cp.o - oc0); j++) {
        let b = bias_of(oc0 + j);
        let plane = (t.n * cp.o + oc0 + j) * cp.hw;
        store_q(t, acc, plane, b, 0u);
        store_q(t, acc, plane, b, 1u);
        store_q(t, acc, plane, b, 2u);
        store_q(t, acc, plane, b, 3u);
        shift_channel(acc);
    }
}

// X as vec4s along the pixels (HW a multiple of 4).
@compute @workgroup_size(WG_SIZE)
fn conv1x1_gemm_x4_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                       @builtin(local_invocation_index) lid: u32) {
    let t = locate(wid, nwg, lid);
    var acc: Acc;
    var x: Px;
    let s0 = slot(t, 0u);
    let s1 = slot(t, 1u);
    let s2 = slot(t, 2u);
    let s3 = slot(t, 3u);
    for (var ci = 0u; ci < cp.cic; ci++) {
        let plane = (t.n * cp.c + cp.ci0 + ci) * cp.nslots;
        x[0] = cx4[plane + s0];
        if (PV > 1u) { x[1] = cx4[plane + s1]; }
        if (PV > 2u) { x[2] = cx4[plane + s2]; }
        if (PV > 3u) { x[3] = cx4[plane + s3]; }
        step(&acc, &x, (t.tl * cp.cic + ci) * OV);
    }
    store_tile4(t, &acc);
}

// Pixels 4s .. 4s + 3 of the plane starting at `plane`, clamped into the image.
fn xload_4(plane: u32, s: u32) -> vec4<f32> {
    let p = 4u * s;
    let last = cp.hw - 1u;
    return vec4<f32>(cx[plane + min(p, last)], cx[plane + min(p + 1u, last)],
                     cx[plane + min(p + 2u, last)], cx[plane + min(p + 3u, last)]);
}

// X one f32 at a time (any HW).
@compute @workgroup_size(WG_SIZE)
fn conv1x1_gemm_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                    @builtin(local_invocation_index) lid: u32) {
    let t = locate(wid, nwg, lid);
    var acc: Acc;
    var x: Px;
    let s0 = slot(t, 0u);
    let s1 = slot(t, 1u);
    let s2 = slot(t, 2u);
    let s3 = slot(t, 3u);
    for (var ci = 0u; ci < cp.cic; ci++) {
        let plane = (t.n * cp.c + cp.ci0 + ci) * cp.hw;
        x[0] = xload_4(plane, s0);
        if (PV > 1u) { x[1] = xload_4(plane, s1); }
        if (PV > 2u) { x[2] = xload_4(plane, s2); }
        if (PV > 3u) { x[3] = xload_4(plane, s3); }
        step(&acc, &x, (t.tl * cp.cic + ci) * OV);
    }
    store_tile(t, &acc);
}
