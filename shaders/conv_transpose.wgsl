// conv_transpose2d: transposed convolution in gather form, split by output phase, register-tiled
// like conv.wgsl (read that first: the same lavapipe constraints shape this kernel).
//
// Gather form: output (oy, ox) sums x[iy, ix] · W[ci, oc, ky, kx] over the taps with
// oy + pad = iy·S + ky·D (and the same along W). Whether a tap contributes depends only on the
// output's phase oy mod S, so ops::conv_transpose dispatches each phase (a, b) apart. Within a
// phase, output row q (oy = q·S + a) reads input rows q + off + j·DH for its j = 0 .. nh − 1 taps
// (DH = D / gcd(S, D), the taps' spacing in input rows), and the same along W: a stride-1
// correlation over the input with a per-phase compacted, reordered kernel. No lane spends work on
// taps that do not divide, and consecutive outputs of a phase read consecutive input columns, so
// one loaded span of input serves every tap and every pixel of the tile.
//
// Each invocation computes OT = 4 * OV output channels x RT phase rows x PT consecutive phase
// columns, accumulating each input channel's taps in a second tile before adding them up (see
// conv.wgsl's merge, for precision).
//
// Kernels (ops::conv_transpose picks one per phase):
//   conv_transpose2d_r2_f32     RT = 2: NH (<= 3) taps along H at spacing DH = 1, so the two phase
//                               rows read NR = NH + 1 input rows, each loaded once for both.
//   conv_transpose2d_f32        RT = 1, NW (<= 7) taps along W unrolled, the span in registers.
//   conv_transpose2d_direct_f32 any window: loops over both tap axes, PT loads per tap.
//
// Weight chunk layout (built once per phase in ops::conv_transpose): for channel tile `tl` of the
// chunk, input channel `cl` of its range and phase tap (jy, jx), the OT weights are contiguous,
// zero past the group's channel count:
//   cw[(((tl * cp.cic + cl) * cp.nh + jy) * cp.nw + jx) * OV + v] = channels 4v .. 4v+3.
// As in conv.wgsl, later chunks of a group's input channels add to the output (`first` 0) and
// the last one (`last` 1) adds the bias and applies the activation. A phase without taps is one
// chunk of no input channels: bias and activation only.
//
// Grid: x (and the part of z above N) = pixel tiles of the phase, y = channel tile within the
// chunk, z = batch item * zsplit.

struct ConvTParams {
    c: u32,       // input channels (all groups)
    h: u32,
    w: u32,
    hout: u32,
    wout: u32,
    cg: u32,      // input channels per group
    og: u32,      // output channels per group
    o: u32,       // output channels (all groups)
    tpg: u32,     // channel tiles per group: ceil(og / OT)
    qh: u32,      // rows of this phase: output rows oy with oy mod S_h = ph
    qw: u32,      // columns of this phase
    xtiles: u32,  // pixel tiles per phase row: ceil(qw / PT)
    ntiles: u32,  // pixel tiles per image: ceil(qh / RT) * xtiles
    zsplit: u32,  // z workgroups per batch item
    ph: u32,      // the phase: output row = q * SH + ph
    pw: u32,      // output column = q * SW + pw
    off_h: i32,   // input row of phase row 0's first tap
    off_w: i32,
    nh: u32,      // taps of this phase along H
    nw: u32,      // taps along W (the register kernel has it as NW too)
    ct0: u32,     // first channel tile of this chunk (global over groups)
    ci0: u32,     // first input channel of this chunk, within the group
    cic: u32,     // input channels in this chunk
    flags: u32,   // bit 0: first chunk (overwrite), bit 1: last chunk (bias + activation)
    beta: f32,      // softplus beta
    threshold: f32, // softplus threshold
    pad0: u32,
    pad1: u32,
}

// Taps along W of this phase (the register kernels unroll them; 1 ..= 7), and along H
// (conv_transpose2d_r2_f32 unrolls them; 1 ..= 3).
override NW: u32 = 3u;
override NH: u32 = 3u;
// Spacing of consecutive taps in input rows / columns: D / gcd(S, D).
override DH: u32 = 1u;
override DW: u32 = 1u;
// Output strides: a phase's consecutive outputs are S apart.
override SH: u32 = 2u;
override SW: u32 = 2u;
// Register tile: OT = 4 * OV output channels (OV <= 2) x RT phase rows (RT <= 2) x PT consecutive
// phase columns (PT <= 8).
override OV: u32 = 2u;
override PT: u32 = 8u;
override RT: u32 = 1u;
// Fused epilogue: 0 none, 1 relu, 2 sigmoid, 3 softplus.
override ACT: u32 = 0u;
// Invocations per workgroup, set by the Rust side (ops::conv_transpose::WG).
override WG_SIZE: u32;

// Input columns one invocation reads in one input row (register kernel; SPAN <= XS_MAX).
override SPAN: u32 = PT + (NW - 1u) * DW;
const XS_MAX: u32 = 32u;
const ACC_MAX: u32 = 32u;
// Input rows a tile of conv_transpose2d_r2_f32 reads per input channel.
override NR: u32 = NH + RT - 1u;

@group(0) @binding(0) var<uniform> cp: ConvTParams;
@group(0) @binding(1) var<storage, read> cx: array<f32>;
@group(0) @binding(2) var<uniform> cw: array<vec4<f32>, 4096>;
@group(0) @binding(3) var<storage, read> cb: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> cy: array<f32>;

// activate, sigmoid_f32 and the rest: shaders/activation.wgsl (prepended).

// Where an invocation works, in phase coordinates; `ok` is false past the last pixel tile (it
// computes a clamped tile and stores nothing).
struct Tile {
    n: u32,
    tl: u32,   // channel tile within the chunk
    ct: u32,   // global channel tile
    g: u32,    // group
    oc0: u32,  // first output channel of the tile within the group
    qy: u32,   // first of the RT phase rows
    qx0: u32,  // first phase column
    ok: bool,
}

fn locate(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) -> Tile {
    var t: Tile;
    t.n = wid.z / cp.zsplit;
    let pg = (wid.z % cp.zsplit) * nwg.x + wid.x;
    let tile = pg * WG_SIZE + lid;
    t.ok = tile < cp.ntiles;
    let tl = min(tile, cp.ntiles - 1u);
    t.qy = (tl / cp.xtiles) * RT;
    t.qx0 = (tl % cp.xtiles) * PT;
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

// acc[i][p][v] += span[o + p] * w for the PT pixels of tile row i (all indices constant after
// inlining).
fn tap(acc: ptr<function, Acc>, xs: ptr<function, Span>, i: u32, o: u32, w: vec4<f32>, v: u32) {
    let a = i * PT * OV + v;
    (*acc)[a] = fma(xs_at(xs, o), w, (*acc)[a]);
    if (PT > 1u) { (*acc)[a + OV] = fma(xs_at(xs, o + 1u), w, (*acc)[a + OV]); }
    if (PT > 2u) { (*acc)[a + 2u * OV] = fma(xs_at(xs, o + 2u), w, (*acc)[a + 2u * OV]); }
    if (PT > 3u) { (*acc)[a + 3u * OV] = fma(xs_at(xs, o + 3u), w, (*acc)[a + 3u * OV]); }
    if (PT > 4u) { (*acc)[a + 4u * OV] = fma(xs_at(xs, o + 4u), w, (*acc)[a + 4u * OV]); }
    if (PT > 5u) { (*acc)[a + 5u * OV] = fma(xs_at(xs, o + 5u), w, (*acc)[a + 5u * OV]); }
    if (PT > 6u) { (*acc)[a + 6u * OV] = fma(xs_at(xs, o + 6u), w, (*acc)[a + 6u * OV]); }
    if (PT > 7u) { (*acc)[a + 7u * OV] = fma(xs_at(xs, o + 7u), w, (*acc)[a + 7u * OV]); }
}

// The OV weight vec4s at b .. b + OV against span elements o + p, tile row i.
fn tap_all(acc: ptr<function, Acc>, xs: ptr<function, Span>, i: u32, o: u32, b: u32) {
    tap(acc, xs, i, o, cw[b], 0u);
    if (OV > 1u) { tap(acc, xs, i, o, cw[b + 1u], 1u); }
}

// One input row against the NW (<= 7) taps of one (ci, jy) for tile row i; weights from wb.
fn row_taps(acc: ptr<function, Acc>, xs: ptr<function, Span>, i: u32, wb: u32) {
    tap_all(acc, xs, i, 0u, wb);
    if (NW > 1u) { tap_all(acc, xs, i, DW, wb + OV); }
    if (NW > 2u) { tap_all(acc, xs, i, 2u * DW, wb + 2u * OV); }
    if (NW > 3u) { tap_all(acc, xs, i, 3u * DW, wb + 3u * OV); }
    if (NW > 4u) { tap_all(acc, xs, i, 4u * DW, wb + 4u * OV); }
    if (NW > 5u) { tap_all(acc, xs, i, 5u * DW, wb + 5u * OV); }
    if (NW > 6u) { tap_all(acc, xs, i, 6u * DW, wb + 6u * OV); }
}

// conv_transpose2d_r2_f32: input row r (of NR) of the tile against tile row i, as its tap
// jy = r - i when that is one (r, i constant after inlining); wci: the input channel's weights.
fn tile_row_out(acc: ptr<function, Acc>, xs: ptr<function, Span>, r: u32, i: u32, wci: u32) {
    if (i < RT && r >= i && r - i < NH) {
        row_taps(acc, xs, i, wci + (r - i) * NW * OV);
    }
}

fn tile_row(acc: ptr<function, Acc>, xs: ptr<function, Span>, r: u32, wci: u32) {
    tile_row_out(acc, xs, r, 0u, wci);
    tile_row_out(acc, xs, r, 1u, wci);
}

// Input column `col` of the row at `rowbase` (flat index of its column 0); 0 outside.
fn xload(rowbase: i32, col: i32, rv: bool) -> f32 {
    let ok = rv && col >= 0 && col < i32(cp.w);
    return select(0.0, cx[select(0, rowbase + col, ok)], ok);
}

// Four consecutive span elements 4k .. 4k + 3 starting at column s0, the ones past SPAN left 0.
fn xload_4(rowbase: i32, s0: i32, k: u32, rv: bool) -> vec4<f32> {
    let c = s0 + 4 * i32(k);
    var q = vec4<f32>(0.0);
    q.x = xload(rowbase, c, rv);
    if (SPAN > 4u * k + 1u) { q.y = xload(rowbase, c + 1, rv); }
    if (SPAN > 4u * k + 2u) { q.z = xload(rowbase, c + 2, rv); }
    if (SPAN > 4u * k + 3u) { q.w = xload(rowbase, c + 3, rv); }
    return q;
}

// The span of one row: element j = column s0 + j.
fn load_span(xs: ptr<function, Span>, rowbase: i32, s0: i32, rv: bool) {
    (*xs)[0] = xload_4(rowbase, s0, 0u, rv);
    if (SPAN > 4u) { (*xs)[1] = xload_4(rowbase, s0, 1u, rv); }
    if (SPAN > 8u) { (*xs)[2] = xload_4(rowbase, s0, 2u, rv); }
    if (SPAN > 12u) { (*xs)[3] = xload_4(rowbase, s0, 3u, rv); }
    if (SPAN > 16u) { (*xs)[4] = xload_4(rowbase, s0, 4u, rv); }
    if (SPAN > 20u) { (*xs)[5] = xload_4(rowbase, s0, 5u, rv); }
    if (SPAN > 24u) { (*xs)[6] = xload_4(rowbase, s0, 6u, rv); }
    if (SPAN > 28u) { (*xs)[7] = xload_4(rowbase, s0, 7u, rv); }
}

// Adds one input channel's partial sums to the accumulators and clears them (conv.wgsl's merge:
// summing each channel's taps apart keeps the rounding error of long sums down).
fn merge(acc: ptr<function, Acc>, part: ptr<function, Acc>) {
    for (var k = 0u; k < RT * PT * OV; k++) {
        (*acc)[k] += (*part)[k];
        (*part)[k] = vec4<f32>(0.0);
    }
}

// Stores channels 4v .. 4v + 3 of pixel 0 of tile row i at output column ox: bias (last
// chunk), plus the partial sum of earlier chunks (unless first), activation (last chunk).
fn store_px0(t: Tile, acc: ptr<function, Acc>, ox: u32, i: u32, v: u32) {
    if (i >= RT || v >= OV || t.qy + i >= cp.qh) {
        return;
    }
    let oy = (t.qy + i) * SH + cp.ph;
    let first = (cp.flags & 1u) != 0u;
    let last = (cp.flags & 2u) != 0u;
    let val = (*acc)[i * PT * OV + v] + select(vec4<f32>(0.0), cb[t.ct * OV + v], last);
    let oc = t.oc0 + 4u * v;
    let plane = cp.hout * cp.wout;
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

// Guarded stores of the tile, one output column at a time (see conv.wgsl's store_tile): phase
// column q goes to output column q * SW + pw, phase row to row qy * SH + ph.
fn store_tile(t: Tile, acc: ptr<function, Acc>) {
    if (!t.ok) {
        return;
    }
    let np = min(PT, cp.qw - t.qx0);
    for (var p = 0u; p < np; p++) {
        let ox = (t.qx0 + p) * SW + cp.pw;
        store_px0(t, acc, ox, 0u, 0u);
        store_px0(t, acc, ox, 0u, 1u);
        store_px0(t, acc, ox, 1u, 0u);
        store_px0(t, acc, ox, 1u, 1u);
        shift_px(acc);
    }
}

// RT = 2 (NH <= 3 taps along H at spacing 1): for each input channel, the NR input rows of the
// two phase rows, each loaded once and applied to every (tile row, tap) pair it belongs to.
@compute @workgroup_size(WG_SIZE)
fn conv_transpose2d_r2_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                           @builtin(local_invocation_index) lid: u32) {
    let t = locate(wid, nwg, lid);
    var acc: Acc;
    var part: Acc;
    let s0 = i32(t.qx0) + cp.off_w;
    let iy0 = i32(t.qy) + cp.off_h;
    let cin0 = t.n * cp.c + t.g * cp.cg + cp.ci0;
    let h = i32(cp.h);
    let w = i32(cp.w);
    for (var ci = 0u; ci < cp.cic; ci++) {
        let plane = i32((cin0 + ci) * cp.h);
        let wci = (t.tl * cp.cic + ci) * NH * NW * OV;
        var xs: Span;
        load_span(&xs, (plane + iy0) * w, s0, iy0 >= 0 && iy0 < h);
        tile_row(&part, &xs, 0u, wci);
        if (NR > 1u) { load_span(&xs, (plane + iy0 + 1) * w, s0, iy0 + 1 >= 0 && iy0 + 1 < h); tile_row(&part, &xs, 1u, wci); }
        if (NR > 2u) { load_span(&xs, (plane + iy0 + 2) * w, s0, iy0 + 2 >= 0 && iy0 + 2 < h); tile_row(&part, &xs, 2u, wci); }
        if (NR > 3u) { load_span(&xs, (plane + iy0 + 3) * w, s0, iy0 + 3 >= 0 && iy0 + 3 < h); tile_row(&part, &xs, 3u, wci); }
        merge(&acc, &part);
    }
    store_tile(t, &acc);
}

// RT = 1: a loop over the phase's taps along H, its NW taps along W unrolled.
@compute @workgroup_size(WG_SIZE)
fn conv_transpose2d_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                        @builtin(local_invocation_index) lid: u32) {
    let t = locate(wid, nwg, lid);
    var acc: Acc;
    var part: Acc;
    let s0 = i32(t.qx0) + cp.off_w;
    let iy0 = i32(t.qy) + cp.off_h;
    let cin0 = t.n * cp.c + t.g * cp.cg + cp.ci0;
    for (var ci = 0u; ci < cp.cic; ci++) {
        let plane = i32((cin0 + ci) * cp.h);
        for (var jy = 0u; jy < cp.nh; jy++) {
            let iy = iy0 + i32(jy * DH);
            var xs: Span;
            load_span(&xs, (plane + iy) * i32(cp.w), s0, iy >= 0 && iy < i32(cp.h));
            row_taps(&part, &xs, 0u, ((t.tl * cp.cic + ci) * cp.nh + jy) * NW * OV);
        }
        merge(&acc, &part);
    }
    store_tile(t, &acc);
}

// Any window: dynamic loops over the phase's taps along H and W, each tap loading its PT input
// columns directly (more than 7 taps along W, or a span wider than the registers).
@compute @workgroup_size(WG_SIZE)
fn conv_transpose2d_direct_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                               @builtin(local_invocation_index) lid: u32) {
    let t = locate(wid, nwg, lid);
    var acc: Acc;
    var part: Acc;
    let s0 = i32(t.qx0) + cp.off_w;
    let iy0 = i32(t.qy) + cp.off_h;
    let cin0 = t.n * cp.c + t.g * cp.cg + cp.ci0;
    for (var ci = 0u; ci < cp.cic; ci++) {
        let plane = i32((cin0 + ci) * cp.h);
        for (var jy = 0u; jy < cp.nh; jy++) {
            let iy = iy0 + i32(jy * DH);
            let rv = iy >= 0 && iy < i32(cp.h);
            let rowbase = (plane + iy) * i32(cp.w);
            let wrow = ((t.tl * cp.cic + ci) * cp.nh + jy) * cp.nw * OV;
            for (var jx = 0u; jx < cp.nw; jx++) {
                let c = s0 + i32(jx * DW);
                var xs: Span;
                xs[0].x = xload(rowbase, c, rv);
                if (PT > 1u) { xs[0].y = xload(rowbase, c + 1, rv); }
                if (PT > 2u) { xs[0].z = xload(rowbase, c + 2, rv); }
                if (PT > 3u) { xs[0].w = xload(rowbase, c + 3, rv); }
                if (PT > 4u) { xs[1].x = xload(rowbase, c + 4, rv); }
                if (PT > 5u) { xs[1].y = xload(rowbase, c + 5, rv); }
                if (PT > 6u) { xs[1].z = xload(rowbase, c + 6, rv); }
                if (PT > 7u) { xs[1].w = xload(rowbase, c + 7, rv); }
                tap_all(&part, &xs, 0u, 0u, wrow + jx * OV);
            }
        }
        merge(&acc, &part);
    }
    store_tile(t, &acc);
}
