// conv2d: direct convolution, register-tiled. Each invocation computes a tile of OT = 4 * OV
// output channels x RT output rows x PT consecutive output columns, accumulating in registers.
//
// Written for lavapipe (llvmpipe) first, where a storage-buffer load is a loop over the SIMD
// lanes (cost per lane and per component), a uniform-buffer load is a gather (a cheap scalar
// load only at constant offsets) and fma() is a multiply and an add. So: the weights live in
// uniform buffers (64 KiB chunks); the input columns an invocation needs from one input row (its
// "span") are loaded once, as vec4s where the row layout allows, and reused by every tap and
// every output row they contribute to; and every register index is a constant once the override
// constants are applied: loops over taps, pixels and tile rows are unrolled by hand, guarded by
// the overrides (dead branches fold away), and the epilogue stores one column at a time,
// shifting the tile through registers, instead of indexing the accumulators dynamically (which
// would put them in memory and compile very slowly). Each input channel's taps are summed in a
// second tile before they are added to the accumulators (see merge), for precision.
//
// Kernels (ops::conv picks one per node, and per session by W):
//   conv2d_r2_f32     RT = 2, input rows unrolled (NR <= 4), vec4 loads: W % 4 == 0.
//   conv2d_x4_f32     RT = 1, loop over kernel rows, vec4 loads: W % 4 == 0.
//   conv2d_f32        RT = 1, loop over kernel rows, scalar loads: any W.
//   conv2d_direct_f32 RT = 1, loops over kernel rows and columns: any window.
// The first three need KW <= 7 and the span within XS_MAX.
//
// Weight chunk layout (built once in ops::conv): for channel tile `tl` of the chunk, input
// channel `cl` of the chunk's input-channel range and tap (ky, kx), the OT weights are
// contiguous, zero past the group's channel count:
//   cw[(((tl * cp.cic + cl) * KH + ky) * KW + kx) * OV + v] = channels 4v .. 4v+3 of the tile.
// A chunk covers channel tiles `ct0 ..` and input channels `ci0 .. ci0 + cic` of each group;
// when a group's input channels need several chunks, later chunks add to the output (`first`
// is 0) and only the last one (`last` 1) adds the bias and applies the activation.
//
// Grid: x (and the part of z above N) = pixel tiles, y = channel tile within the chunk,
// z = batch item * zsplit. A pixel tile is RT output rows x PT consecutive columns.
//
// Gated convolution (GATE = 1; DeepFill v2, ops::conv::build_gated_conv2d): the weight's 2C
// output channels are features [0, C) and gates [C, 2C); a tile (OV = 2) holds features
// 4t .. 4t+3 in v = 0 and the matching gates in v = 1, so the epilogue stores
// act(feature) * sigmoid(gate) for 4 real output channels (cp.og, cp.o count real channels).
// All input channels are in one chunk (nothing to carry between dispatches). UP > 1 (the scalar
// kernels only) reads the input as if nearest-upsampled by UP: cp.h, cp.w are the upsampled
// size, the buffer holds the (cp.h / UP) x (cp.w / UP) original.
//
// Fused input (graph::passes::fuse_conv_input; ops::conv "Fused input"): the node's input is a
// virtual concat of two sources along channels, one of them possibly upsampled (nearest or
// bilinear, as ops::upsample computes it) and zero-padded. The host dispatches each source's
// share of a chunk's input channels apart (cp.cl0 .. cp.cl1 of the chunk's cp.cic, the rest of
// the chunk's weights skipped), binding that source as cx, with cp.c its channel count and
// cp.ci0 the chunk's first channel relative to the source (u32 arithmetic wraps back to it).
// A plain source runs any kernel; the transformed one a scalar kernel with FUSE = 1 (nearest)
// or 2 (bilinear): it reads row iy, column ix of the virtual input as the upsampled source at
// (iy - cp.pad_t, ix - cp.pad_l), zero outside its cp.up_h x cp.up_w; the buffer holds
// cp.src_h x cp.src_w.

struct ConvParams {
    c: u32,       // input channels (all groups)
    h: u32,
    w: u32,
    hout: u32,
    wout: u32,
    cg: u32,      // input channels per group
    og: u32,      // output channels per group
    o: u32,       // output channels (all groups)
    tpg: u32,     // channel tiles per group: ceil(og / OT)
    xtiles: u32,  // pixel tiles per output row: ceil(wout / PT)
    ntiles: u32,  // pixel tiles per image: ceil(hout / RT) * xtiles
    zsplit: u32,  // z workgroups per batch item
    pad_h: i32,
    pad_w: i32,
    beta: f32,      // softplus beta, elu alpha, leaky_relu slope
    threshold: f32, // softplus threshold
    ct0: u32,     // first channel tile of this chunk (global over groups)
    ci0: u32,     // first input channel of this chunk, within the group
    cic: u32,     // input channels in this chunk
    flags: u32,   // bit 0: first chunk (overwrite), bit 1: last chunk (bias + activation)
    cl0: u32,     // channels cl0 .. cl1 of the chunk's cic are summed by this dispatch
    cl1: u32,
    src_h: u32,   // FUSE: the source's stored size,
    src_w: u32,
    up_h: u32,    // its upsampled size,
    up_w: u32,
    pad_t: i32,   // and where that lies in the virtual input
    pad_l: i32,
    ratio_h: f32, // FUSE = 2: ops::upsample's source-index ratios
    ratio_w: f32,
    align: u32,   // FUSE = 2: align_corners
    _p0: u32,
}

override KH: u32 = 3u;
override KW: u32 = 3u;
override SH: u32 = 1u;
override SW: u32 = 1u;
override DH: u32 = 1u;
override DW: u32 = 1u;
// Padding along W, as a constant for the vec4 kernels (to place the span in its vec4s).
override PW: u32 = 1u;
// Register tile: OT = 4 * OV output channels (OV <= 2) x RT output rows (RT <= 2) x PT
// consecutive output columns (PT <= 8).
override OV: u32 = 2u;
override PT: u32 = 8u;
override RT: u32 = 1u;
// Fused epilogue: 0 none, 1 relu, 2 sigmoid, 3 softplus, 4 elu, 5 leaky_relu.
override ACT: u32 = 0u;
// 1: gated epilogue (see above); 0: plain.
override GATE: u32 = 0u;
// Nearest-upsampling factor of the input (scalar kernels).
override UP: u32 = 1u;
// Fused input transform of the bound source (scalar kernels): 0 none, 1 nearest, 2 bilinear.
override FUSE: u32 = 0u;
// Invocations per workgroup, set by the Rust side (ops::conv::WG).
override WG_SIZE: u32;

// Input columns one invocation reads in one input row, relative to its first one.
override SPAN: u32 = (PT - 1u) * SW + (KW - 1u) * DW + 1u;
// The register span: element j at xs[j / 4][j % 4]; SPAN <= XS_MAX (scalar loads) or
// XM + SPAN <= XS_MAX (vec4 loads).
const XS_MAX: u32 = 32u;
const ACC_MAX: u32 = 32u;
// Input rows one tile reads per input channel (conv2d_r2_f32: NR <= 4).
override NR: u32 = (RT - 1u) * SH + (KH - 1u) * DH + 1u;
// vec4 kernels: the span starts XM columns into its first aligned vec4 and covers NX4 of them.
override XM: u32 = (4u - PW % 4u) % 4u;
override NX4: u32 = (XM + SPAN + 3u) / 4u;

@group(0) @binding(0) var<uniform> cp: ConvParams;
@group(0) @binding(1) var<storage, read> cx: array<f32>;
// The same input viewed as vec4s (the vec4 kernels, when W is a multiple of 4).
@group(0) @binding(1) var<storage, read> cx4: array<vec4<f32>>;
@group(0) @binding(2) var<uniform> cw: array<vec4<f32>, 4096>;
@group(0) @binding(3) var<storage, read> cb: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> cy: array<f32>;

// activate, sigmoid_f32 and the rest: shaders/activation.wgsl (prepended).

// Where an invocation works; `ok` is false past the last pixel tile (it computes a clamped
// tile and stores nothing).
struct Tile {
    n: u32,
    tl: u32,   // channel tile within the chunk
    ct: u32,   // global channel tile
    g: u32,    // group
    oc0: u32,  // first output channel of the tile within the group
    oy: u32,   // first of the RT output rows
    ox0: u32,
    ok: bool,
}

fn locate(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) -> Tile {
    var t: Tile;
    t.n = wid.z / cp.zsplit;
    let pg = (wid.z % cp.zsplit) * nwg.x + wid.x;
    let tile = pg * WG_SIZE + lid;
    t.ok = tile < cp.ntiles;
    let tl = min(tile, cp.ntiles - 1u);
    t.oy = (tl / cp.xtiles) * RT;
    t.ox0 = (tl % cp.xtiles) * PT;
    t.tl = wid.y;
    t.ct = cp.ct0 + wid.y;
    t.g = t.ct / cp.tpg;
    t.oc0 = (t.ct % cp.tpg) * (4u * OV);
    return t;
}

alias Acc = array<vec4<f32>, ACC_MAX>;
alias Span = array<vec4<f32>, 8>;

// Element j of the span.
fn xs_at(xs: ptr<function, Span>, j: u32) -> vec4<f32> {
    return vec4<f32>((*xs)[j / 4u][j % 4u]);
}

// acc[i][p][v] += span[o + p * s] * w for the PT pixels of output row i (all indices constant
// after inlining).
fn tap(acc: ptr<function, Acc>, xs: ptr<function, Span>, i: u32, o: u32, s: u32, w: vec4<f32>, v: u32) {
    let a = i * PT * OV + v;
    (*acc)[a] = fma(xs_at(xs, o), w, (*acc)[a]);
    if (PT > 1u) { (*acc)[a + OV] = fma(xs_at(xs, o + s), w, (*acc)[a + OV]); }
    if (PT > 2u) { (*acc)[a + 2u * OV] = fma(xs_at(xs, o + 2u * s), w, (*acc)[a + 2u * OV]); }
    if (PT > 3u) { (*acc)[a + 3u * OV] = fma(xs_at(xs, o + 3u * s), w, (*acc)[a + 3u * OV]); }
    if (PT > 4u) { (*acc)[a + 4u * OV] = fma(xs_at(xs, o + 4u * s), w, (*acc)[a + 4u * OV]); }
    if (PT > 5u) { (*acc)[a + 5u * OV] = fma(xs_at(xs, o + 5u * s), w, (*acc)[a + 5u * OV]); }
    if (PT > 6u) { (*acc)[a + 6u * OV] = fma(xs_at(xs, o + 6u * s), w, (*acc)[a + 6u * OV]); }
    if (PT > 7u) { (*acc)[a + 7u * OV] = fma(xs_at(xs, o + 7u * s), w, (*acc)[a + 7u * OV]); }
}

// The OV weight vec4s at b .. b + OV against span elements o + p * s, output row i.
fn tap_all(acc: ptr<function, Acc>, xs: ptr<function, Span>, i: u32, o: u32, s: u32, b: u32) {
    tap(acc, xs, i, o, s, cw[b], 0u);
    if (OV > 1u) { tap(acc, xs, i, o, s, cw[b + 1u], 1u); }
}

// One input row against the KW (<= 7) taps of one (ci, ky) for output row i; weights from wb;
// the span's column 0 is element o0.
fn row_taps(acc: ptr<function, Acc>, xs: ptr<function, Span>, i: u32, o0: u32, wb: u32) {
    tap_all(acc, xs, i, o0, SW, wb);
    if (KW > 1u) { tap_all(acc, xs, i, o0 + DW, SW, wb + OV); }
    if (KW > 2u) { tap_all(acc, xs, i, o0 + 2u * DW, SW, wb + 2u * OV); }
    if (KW > 3u) { tap_all(acc, xs, i, o0 + 3u * DW, SW, wb + 3u * OV); }
    if (KW > 4u) { tap_all(acc, xs, i, o0 + 4u * DW, SW, wb + 4u * OV); }
    if (KW > 5u) { tap_all(acc, xs, i, o0 + 5u * DW, SW, wb + 5u * OV); }
    if (KW > 6u) { tap_all(acc, xs, i, o0 + 6u * DW, SW, wb + 6u * OV); }
}

// Input row r (of NR) of the tile against output row i, as kernel row ky = (r - i * SH) / DH
// when that is one; wci is the weight offset of the input channel.
fn tile_row_out(acc: ptr<function, Acc>, xs: ptr<function, Span>, r: u32, i: u32, o0: u32, wci: u32) {
    if (i < RT && r >= i * SH) {
        let d = r - i * SH;
        if (d % DH == 0u && d / DH < KH) {
            row_taps(acc, xs, i, o0, wci + (d / DH) * KW * OV);
        }
    }
}

// Input row r of the tile against both output rows (r constant after inlining).
fn tile_row(acc: ptr<function, Acc>, xs: ptr<function, Span>, r: u32, o0: u32, wci: u32) {
    tile_row_out(acc, xs, r, 0u, o0, wci);
    tile_row_out(acc, xs, r, 1u, o0, wci);
}

// Flat index of column 0 of input row `iy` (of the upsampled input) of channel plane `cin`.
fn row_base(cin: u32, iy: i32) -> i32 {
    return (i32(cin * (cp.h / UP)) + iy / i32(UP)) * i32(cp.w / UP);
}

// One input row of the scalar kernels: where it starts (b0; bilinear: the two source rows b0,
// b1 and the weight lh of b1) and whether it is inside the input.
struct Row {
    b0: i32,
    b1: i32,
    lh: f32,
    ok: bool,
}

struct Taps {
    i0: u32,
    i1: u32,
    l1: f32, // weight of i1; i0 gets 1 - l1
}

// ops::upsample's bilinear_taps (shaders/upsample.wgsl), the same f32 arithmetic: PyTorch
// area_pixel_compute_source_index + guard_index_and_lambda.
fn conv_bilinear_taps(dst: u32, ratio: f32, size: u32, align_corners: u32) -> Taps {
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

// Row `iy` (of the upsampled or virtual input) of channel plane `cin` of the bound source.
fn row_at(cin: u32, iy: i32) -> Row {
    var r: Row;
    r.ok = iy >= 0 && iy < i32(cp.h);
    if (FUSE == 0u) {
        r.b0 = row_base(cin, iy);
        return r;
    }
    let sy = iy - cp.pad_t;
    r.ok = r.ok && sy >= 0 && sy < i32(cp.up_h);
    let y = u32(max(sy, 0));
    if (FUSE == 1u) {
        r.b0 = i32((cin * cp.src_h + (y * cp.src_h) / cp.up_h) * cp.src_w);
    } else {
        let t = conv_bilinear_taps(y, cp.ratio_h, cp.src_h, cp.align);
        r.b0 = i32((cin * cp.src_h + t.i0) * cp.src_w);
        r.b1 = i32((cin * cp.src_h + t.i1) * cp.src_w);
        r.lh = t.l1;
    }
    return r;
}

// Input column `col` (of the upsampled or virtual input) of row `r`; 0 outside.
fn xload(r: Row, col: i32) -> f32 {
    if (FUSE == 0u) {
        let ok = r.ok && col >= 0 && col < i32(cp.w);
        return select(0.0, cx[select(0, r.b0 + col / i32(UP), ok)], ok);
    }
    let sx = col - cp.pad_l;
    let ok = r.ok && col >= 0 && col < i32(cp.w) && sx >= 0 && sx < i32(cp.up_w);
    let x = u32(max(sx, 0));
    if (FUSE == 1u) {
        return select(0.0, cx[select(0, r.b0 + i32((x * cp.src_w) / cp.up_w), ok)], ok);
    }
    let t = conv_bilinear_taps(x, cp.ratio_w, cp.src_w, cp.align);
    let j0 = i32(t.i0);
    let j1 = i32(t.i1);
    let lw0 = 1.0 - t.l1;
    // As upsample_bilinear_f32: along W within each row, then along H.
    let top = cx[select(0, r.b0 + j0, ok)] * lw0 + cx[select(0, r.b0 + j1, ok)] * t.l1;
    let bot = cx[select(0, r.b1 + j0, ok)] * lw0 + cx[select(0, r.b1 + j1, ok)] * t.l1;
    return select(0.0, top * (1.0 - r.lh) + bot * r.lh, ok);
}

// Four consecutive span elements 4k .. 4k + 3 starting at column s0, scalar loads, the ones
// past `n` left 0.
fn xload_4(r: Row, s0: i32, k: u32, n: u32) -> vec4<f32> {
    let c = s0 + 4 * i32(k);
    var q = vec4<f32>(0.0);
    q.x = xload(r, c);
    if (n > 4u * k + 1u) { q.y = xload(r, c + 1); }
    if (n > 4u * k + 2u) { q.z = xload(r, c + 2); }
    if (n > 4u * k + 3u) { q.w = xload(r, c + 3); }
    return q;
}

// The span of one row with scalar loads (any W): element j = column s0 + j.
fn load_span(xs: ptr<function, Span>, r: Row, s0: i32) {
    (*xs)[0] = xload_4(r, s0, 0u, SPAN);
    if (SPAN > 4u) { (*xs)[1] = xload_4(r, s0, 1u, SPAN); }
    if (SPAN > 8u) { (*xs)[2] = xload_4(r, s0, 2u, SPAN); }
    if (SPAN > 12u) { (*xs)[3] = xload_4(r, s0, 3u, SPAN); }
    if (SPAN > 16u) { (*xs)[4] = xload_4(r, s0, 4u, SPAN); }
    if (SPAN > 20u) { (*xs)[5] = xload_4(r, s0, 5u, SPAN); }
    if (SPAN > 24u) { (*xs)[6] = xload_4(r, s0, 6u, SPAN); }
    if (SPAN > 28u) { (*xs)[7] = xload_4(r, s0, 7u, SPAN); }
}

// Aligned vec4 of columns c .. c + 3 (c a multiple of 4); with W a multiple of 4 it lies wholly
// inside or wholly outside the row.
fn xload4(rowbase: i32, c: i32, rv: bool) -> vec4<f32> {
    let ok = rv && c >= 0 && c < i32(cp.w);
    return select(vec4<f32>(0.0), cx4[select(0, (rowbase + c) / 4, ok)], ok);
}

// The first aligned vec4 of the span: only its components XM .. 3 are used, loaded alone
// when there are at most two of them (a load costs per component and per lane on lavapipe).
fn xload4_head(rowbase: i32, c: i32, rv: bool) -> vec4<f32> {
    let ok = rv && c >= 0 && c < i32(cp.w);
    let k = select(0, (rowbase + c) / 4, ok);
    if (XM == 3u) {
        return vec4<f32>(0.0, 0.0, 0.0, select(0.0, cx4[k].w, ok));
    }
    if (XM == 2u) {
        return vec4<f32>(0.0, 0.0, select(0.0, cx4[k].z, ok), select(0.0, cx4[k].w, ok));
    }
    return select(vec4<f32>(0.0), cx4[k], ok);
}

// The span of one row from aligned vec4 loads: element j = column a + j, a = s0 - XM.
fn load_span4(xs: ptr<function, Span>, rowbase: i32, a: i32, rv: bool) {
    (*xs)[0] = xload4_head(rowbase, a, rv);
    if (NX4 > 1u) { (*xs)[1] = xload4(rowbase, a + 4, rv); }
    if (NX4 > 2u) { (*xs)[2] = xload4(rowbase, a + 8, rv); }
    if (NX4 > 3u) { (*xs)[3] = xload4(rowbase, a + 12, rv); }
    if (NX4 > 4u) { (*xs)[4] = xload4(rowbase, a + 16, rv); }
    if (NX4 > 5u) { (*xs)[5] = xload4(rowbase, a + 20, rv); }
    if (NX4 > 6u) { (*xs)[6] = xload4(rowbase, a + 24, rv); }
    if (NX4 > 7u) { (*xs)[7] = xload4(rowbase, a + 28, rv); }
}

// Adds the partial sums of one input channel (`part`) to the tile's accumulators and clears
// them. Each input channel's KH * KW taps are summed apart and the channel sums then added up,
// instead of one running sum over all C * KH * KW taps, so that most products are rounded
// against the sum of one channel rather than against the running total, which (BatchNorm folded
// in) often grows far larger than the result it cancels down to. This matters more than its
// size suggests: in the flat regions of a sparse-depth input every pixel makes the same rounding
// errors, a per-channel offset that later layers amplify (about 2.5x less error than one
// running sum, at no measurable cost on lavapipe).
fn merge(acc: ptr<function, Acc>, part: ptr<function, Acc>) {
    for (var k = 0u; k < RT * PT * OV; k++) {
        (*acc)[k] += (*part)[k];
        (*part)[k] = vec4<f32>(0.0);
    }
}

// Stores channels 4v .. 4v + 3 of pixel 0 of tile row i at output column ox: bias (last
// chunk), plus the partial sum of earlier chunks (unless first), activation (last chunk).
fn store_px0(t: Tile, acc: ptr<function, Acc>, ox: u32, i: u32, v: u32) {
    if (i >= RT || v >= OV) {
        return;
    }
    let oy = t.oy + i;
    if (oy >= cp.hout) {
        return;
    }
    let plane = cp.hout * cp.wout;
    if (GATE == 1u) {
        // v = 0 stores features and gates together; the whole sum is in this chunk.
        if (v != 0u) {
            return;
        }
        let f = (*acc)[i * PT * OV] + cb[t.ct * OV];
        let g = (*acc)[i * PT * OV + 1u] + cb[t.ct * OV + 1u];
        let oc = (t.ct % cp.tpg) * 4u;
        let k = ((t.n * cp.o + t.g * cp.og + oc) * cp.hout + oy) * cp.wout + ox;
        for (var j = 0u; j < 4u; j++) {
            if (oc + j < cp.og) {
                cy[k + j * plane] = activate(f[j], ACT, cp.beta, cp.threshold) * sigmoid_f32(g[j]);
            }
        }
        return;
    }
    let first = (cp.flags & 1u) != 0u;
    let last = (cp.flags & 2u) != 0u;
    let val = (*acc)[i * PT * OV + v] + select(vec4<f32>(0.0), cb[t.ct * OV + v], last);
    let oc = t.oc0 + 4u * v;
    let k = ((t.n * cp.o + t.g * cp.og + oc) * cp.hout + oy) * cp.wout + ox;
    for (var j = 0u; j < 4u; j++) {
        if (oc + j < cp.og) {
            let kj = k + j * plane;
            var s = val[j];
            if (!first) {
                s += cy[kj];
            }
            if (last) {
                s = activate(s, ACT, cp.beta, cp.threshold);
            }
            cy[kj] = s;
        }
    }
}

// Moves every row of the tile one pixel to the left (constant indices only).
fn shift_px(acc: ptr<function, Acc>) {
    for (var i = 0u; i < RT; i++) {
        for (var p = 0u; p + 1u < PT; p++) {
            for (var v = 0u; v < OV; v++) {
                let k = (i * PT + p) * OV + v;
                (*acc)[k] = (*acc)[k + OV];
            }
        }
    }
}

// Guarded stores of the tile, one output column at a time: the loop's trip count is dynamic so
// that it stays a loop (small code), and the accumulators are indexed by constants only (a
// dynamically indexed accumulator array would leave registers and compile slowly).
fn store_tile(t: Tile, acc: ptr<function, Acc>) {
    if (!t.ok) {
        return;
    }
    let np = min(PT, cp.wout - t.ox0);
    for (var p = 0u; p < np; p++) {
        let ox = t.ox0 + p;
        store_px0(t, acc, ox, 0u, 0u);
        store_px0(t, acc, ox, 0u, 1u);
        store_px0(t, acc, ox, 1u, 0u);
        store_px0(t, acc, ox, 1u, 1u);
        shift_px(acc);
    }
}

// RT = 2, vec4 loads: for each input channel, the NR (<= 4) input rows of the two output rows,
// each loaded once and applied to every (output row, kernel row) pair it belongs to.
@compute @workgroup_size(WG_SIZE)
fn conv2d_r2_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let t = locate(wid, nwg, lid);
    var acc: Acc;
    var part: Acc;
    let a = i32(t.ox0 * SW) - i32(PW) - i32(XM);
    let iy0 = i32(t.oy * SH) - cp.pad_h;
    let cin0 = t.n * cp.c + t.g * cp.cg + cp.ci0;
    let h = i32(cp.h);
    let w = i32(cp.w);
    for (var ci = cp.cl0; ci < cp.cl1; ci++) {
        let plane = i32((cin0 + ci) * cp.h);
        let wci = (t.tl * cp.cic + ci) * KH * KW * OV;
        var xs: Span;
        load_span4(&xs, (plane + iy0) * w, a, iy0 >= 0 && iy0 < h);
        tile_row(&part, &xs, 0u, XM, wci);
        if (NR > 1u) { load_span4(&xs, (plane + iy0 + 1) * w, a, iy0 + 1 >= 0 && iy0 + 1 < h); tile_row(&part, &xs, 1u, XM, wci); }
        if (NR > 2u) { load_span4(&xs, (plane + iy0 + 2) * w, a, iy0 + 2 >= 0 && iy0 + 2 < h); tile_row(&part, &xs, 2u, XM, wci); }
        if (NR > 3u) { load_span4(&xs, (plane + iy0 + 3) * w, a, iy0 + 3 >= 0 && iy0 + 3 < h); tile_row(&part, &xs, 3u, XM, wci); }
        merge(&acc, &part);
    }
    store_tile(t, &acc);
}

// RT = 1, vec4 loads, a loop over the kernel rows.
@compute @workgroup_size(WG_SIZE)
fn conv2d_x4_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let t = locate(wid, nwg, lid);
    var acc: Acc;
    var part: Acc;
    let a = i32(t.ox0 * SW) - i32(PW) - i32(XM);
    let iy0 = i32(t.oy * SH) - cp.pad_h;
    let cin0 = t.n * cp.c + t.g * cp.cg + cp.ci0;
    for (var ci = cp.cl0; ci < cp.cl1; ci++) {
        let plane = i32((cin0 + ci) * cp.h);
        for (var ky = 0u; ky < KH; ky++) {
            let iy = iy0 + i32(ky * DH);
            var xs: Span;
            load_span4(&xs, (plane + iy) * i32(cp.w), a, iy >= 0 && iy < i32(cp.h));
            row_taps(&part, &xs, 0u, XM, ((t.tl * cp.cic + ci) * KH + ky) * KW * OV);
        }
        merge(&acc, &part);
    }
    store_tile(t, &acc);
}

// RT = 1, scalar loads (any W), a loop over the kernel rows.
@compute @workgroup_size(WG_SIZE)
fn conv2d_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let t = locate(wid, nwg, lid);
    var acc: Acc;
    var part: Acc;
    let s0 = i32(t.ox0 * SW) - cp.pad_w;
    let iy0 = i32(t.oy * SH) - cp.pad_h;
    let cin0 = t.n * cp.c + t.g * cp.cg + cp.ci0;
    for (var ci = cp.cl0; ci < cp.cl1; ci++) {
        for (var ky = 0u; ky < KH; ky++) {
            let iy = iy0 + i32(ky * DH);
            var xs: Span;
            load_span(&xs, row_at(cin0 + ci, iy), s0);
            row_taps(&part, &xs, 0u, 0u, ((t.tl * cp.cic + ci) * KH + ky) * KW * OV);
        }
        merge(&acc, &part);
    }
    store_tile(t, &acc);
}

// Any window (RT = 1): dynamic loops over kernel rows and columns, each tap loading its PT
// input columns directly (tall or wide kernels, wide dilations).
@compute @workgroup_size(WG_SIZE)
fn conv2d_direct_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let t = locate(wid, nwg, lid);
    var acc: Acc;
    var part: Acc;
    let s0 = i32(t.ox0 * SW) - cp.pad_w;
    let iy0 = i32(t.oy * SH) - cp.pad_h;
    let cin0 = t.n * cp.c + t.g * cp.cg + cp.ci0;
    for (var ci = cp.cl0; ci < cp.cl1; ci++) {
        for (var ky = 0u; ky < KH; ky++) {
            let iy = iy0 + i32(ky * DH);
            let row = row_at(cin0 + ci, iy);
            let wrow = ((t.tl * cp.cic + ci) * KH + ky) * KW * OV;
            for (var kx = 0u; kx < KW; kx++) {
                let c = s0 + i32(kx * DW);
                var xs: Span;
                xs[0].x = xload(row, c);
                if (PT > 1u) { xs[0].y = xload(row, c + i32(SW)); }
                if (PT > 2u) { xs[0].z = xload(row, c + 2 * i32(SW)); }
                if (PT > 3u) { xs[0].w = xload(row, c + 3 * i32(SW)); }
                if (PT > 4u) { xs[1].x = xload(row, c + 4 * i32(SW)); }
                if (PT > 5u) { xs[1].y = xload(row, c + 5 * i32(SW)); }
                if (PT > 6u) { xs[1].z = xload(row, c + 6 * i32(SW)); }
                if (PT > 7u) { xs[1].w = xload(row, c + 7 * i32(SW)); }
                tap_all(&part, &xs, 0u, 0u, 1u, wrow + kx * OV);
            }
        }
        merge(&acc, &part);
    }
    store_tile(t, &acc);
}
