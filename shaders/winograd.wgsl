// conv2d by Winograd's minimal filtering F(M x M, 3 x 3) (Lavin & Gray, 2016), M = 2 or 4: a
// 3x3, stride-1, dilation-1, ungrouped convolution with any padding (ops::winograd).
//
// Each invocation computes TX (<= 2) horizontally adjacent output tiles of M x M pixels for
// OT = 4 * OV output channels. For every input channel it loads each tile's T x T input patch
// (T = M + 2), transforms it (V = B^T d B, adds only for M = 2), and multiplies V
// elementwise with the pre-transformed filters U = G g G^T (built once at load, in f64), adding
// into T x T accumulators per tile and channel; after the last input channel, Y = A^T m A gives
// the M x M outputs. The input transform is fused, so nothing but the output is written: no
// transformed-input buffer (which, for a 64-channel full-resolution layer, would exceed a
// 128 MiB storage binding). Per output, F(2x2) does 16 / 4 = 4 multiply-adds per input channel
// and F(4x4) 36 / 16 = 2.25, against 9 for the direct kernel.
//
// As in shaders/conv.wgsl (read its header): the filters live in 64 KiB uniform chunks, every
// register index is a constant once the override constants are applied (the per-element work is
// written out, guarded by the overrides, rather than looped: an accumulator indexed dynamically
// anywhere would live in memory, and lavapipe does not unroll every loop), and when a channel tile's input channels do not fit one
// chunk, later chunks add to the output of earlier ones (flags: bit 0 first chunk, bit 1 last
// chunk: bias and activation). Each input channel adds one product per accumulator, so the
// running sums are over the C input channels, not over C * 9 taps (cf. conv's precision note).
//
// Chunk layout: for channel tile `tl` of the chunk, input channel `cl` of its range and
// transformed-tile element e (row-major, T x T), the OT filter values are contiguous:
//   ww[((tl * wp.cic + cl) * T * T + e) * OV + v] = channels 4v .. 4v+3 of the tile.
//
// Grid: x (and the part of z above N) = pixel tiles (M rows x M * TX columns), y = channel
// tile within the chunk, z = batch item * zsplit.

struct WinogradParams {
    c: u32,       // input channels
    h: u32,
    w: u32,
    hout: u32,
    wout: u32,
    o: u32,       // output channels
    xtiles: u32,  // pixel tiles per output row: ceil(wout / (M * TX))
    ntiles: u32,  // pixel tiles per image: ceil(hout / M) * xtiles
    zsplit: u32,  // z workgroups per batch item
    pad_h: i32,
    pad_w: i32,
    beta: f32,      // softplus beta
    threshold: f32, // softplus threshold
    ct0: u32,     // first channel tile of this chunk
    ci0: u32,     // first input channel of this chunk
    cic: u32,     // input channels in this chunk
    flags: u32,   // bit 0: first chunk (overwrite), bit 1: last chunk (bias + activation)
    cl0: u32,     // channels cl0 .. cl1 of the chunk's cic are summed by this dispatch
    cl1: u32,
    src_h: u32,   // FUSE: the bound source's stored size, its upsampled size, where that lies
    src_w: u32,   // in the virtual input, and (bilinear) the source-index ratios and
    up_h: u32,    // align_corners: as shaders/conv.wgsl's ConvParams
    up_w: u32,
    pad_t: i32,
    pad_l: i32,
    ratio_h: f32,
    ratio_w: f32,
    align: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

// Output tile side: 2 or 4.
override M: u32 = 2u;
// OT = 4 * OV output channels per invocation (OV <= 2).
override OV: u32 = 2u;
// Fused epilogue: 0 none, 1 relu, 2 sigmoid, 3 softplus (conv2d's codes).
override ACT: u32 = 0u;
// Invocations per workgroup, set by the Rust side (ops::winograd::WG).
override WG_SIZE: u32;
// Fused input transform of the bound source (ops::conv, "Fused input"; shaders/conv.wgsl):
// 0 none, 1 nearest, 2 bilinear.
override FUSE: u32 = 0u;

// Output tiles per invocation along W (1 or 2): each filter read serves TX tiles.
override TX: u32 = 1u;
// Transformed tile side, and one tile's accumulators.
override T: u32 = M + 2u;
override TA: u32 = T * T * OV;
const ACC_MAX: u32 = 144u;

@group(0) @binding(0) var<uniform> wp: WinogradParams;
@group(0) @binding(1) var<storage, read> wx: array<f32>;
@group(0) @binding(2) var<uniform> ww: array<vec4<f32>, 4096>;
@group(0) @binding(3) var<storage, read> wb: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> wy: array<f32>;

// activate, sigmoid_f32 and the rest: shaders/activation.wgsl (prepended).

// One patch row or transformed row of T (<= 6) values: columns 0-3 in a, 4-5 in b.
struct Row {
    a: vec4<f32>,
    b: vec2<f32>,
}

alias Acc = array<vec4<f32>, ACC_MAX>;
alias Six4 = array<vec4<f32>, 6>;

// Input value at (iy, ix) of the channel plane starting at `plane`; 0 outside.
fn xload(plane: u32, iy: i32, ix: i32) -> f32 {
    let ok = iy >= 0 && iy < i32(wp.h) && ix >= 0 && ix < i32(wp.w);
    let k = select(0u, plane + u32(iy) * wp.w + u32(ix), ok);
    return select(0.0, wx[k], ok);
}

struct Taps {
    i0: u32,
    i1: u32,
    l1: f32,
}

// ops::upsample's bilinear_taps (shaders/upsample.wgsl), the same f32 arithmetic.
fn wino_bilinear_taps(dst: u32, ratio: f32, size: u32, align_corners: u32) -> Taps {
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

// A fused source's row: its start(s) in the source and the weight of the second (bilinear).
struct SrcRow {
    b0: u32,
    b1: u32,
    lh: f32,
    ok: bool,
}

fn src_row(cin: u32, iy: i32) -> SrcRow {
    var r: SrcRow;
    let sy = iy - wp.pad_t;
    r.ok = iy >= 0 && iy < i32(wp.h) && sy >= 0 && sy < i32(wp.up_h);
    let y = u32(max(sy, 0));
    if (FUSE == 1u) {
        r.b0 = (cin * wp.src_h + (y * wp.src_h) / wp.up_h) * wp.src_w;
    } else {
        let t = wino_bilinear_taps(y, wp.ratio_h, wp.src_h, wp.align);
        r.b0 = (cin * wp.src_h + t.i0) * wp.src_w;
        r.b1 = (cin * wp.src_h + t.i1) * wp.src_w;
        r.lh = t.l1;
    }
    return r;
}

// Column ix of the virtual input in row r of a fused source; 0 outside.
fn src_load(r: SrcRow, ix: i32) -> f32 {
    let sx = ix - wp.pad_l;
    let ok = r.ok && ix >= 0 && ix < i32(wp.w) && sx >= 0 && sx < i32(wp.up_w);
    let x = u32(max(sx, 0));
    if (FUSE == 1u) {
        return select(0.0, wx[select(0u, r.b0 + (x * wp.src_w) / wp.up_w, ok)], ok);
    }
    let t = wino_bilinear_taps(x, wp.ratio_w, wp.src_w, wp.align);
    let lw0 = 1.0 - t.l1;
    // As upsample_bilinear_f32: along W within each row, then along H.
    let top = wx[select(0u, r.b0 + t.i0, ok)] * lw0 + wx[select(0u, r.b0 + t.i1, ok)] * t.l1;
    let bot = wx[select(0u, r.b1 + t.i0, ok)] * lw0 + wx[select(0u, r.b1 + t.i1, ok)] * t.l1;
    return select(0.0, top * (1.0 - r.lh) + bot * r.lh, ok);
}

// Row iy, columns ix0 .. ix0 + T - 1 of input channel `cin` (of the bound tensor).
fn load_row(cin: u32, iy: i32, ix0: i32) -> Row {
    var r: Row;
    if (FUSE != 0u) {
        let s = src_row(cin, iy);
        r.a = vec4<f32>(src_load(s, ix0), src_load(s, ix0 + 1), src_load(s, ix0 + 2),
                        src_load(s, ix0 + 3));
        if (M == 4u) {
            r.b = vec2<f32>(src_load(s, ix0 + 4), src_load(s, ix0 + 5));
        }
        return r;
    }
    let plane = cin * wp.h * wp.w;
    r.a = vec4<f32>(xload(plane, iy, ix0), xload(plane, iy, ix0 + 1), xload(plane, iy, ix0 + 2),
                    xload(plane, iy, ix0 + 3));
    if (M == 4u) {
        r.b = vec2<f32>(xload(plane, iy, ix0 + 4), xload(plane, iy, ix0 + 5));
    }
    return r;
}

fn row_add(x: Row, y: Row) -> Row { return Row(x.a + y.a, x.b + y.b); }
fn row_sub(x: Row, y: Row) -> Row { return Row(x.a - y.a, x.b - y.b); }
fn row_scale(s: f32, x: Row) -> Row { return Row(s * x.a, s * x.b); }

// B^T along one row's values.
fn bt_row(x: Row) -> Row {
    var r: Row;
    if (M == 2u) {
        r.a = vec4<f32>(x.a.x - x.a.z, x.a.y + x.a.z, x.a.z - x.a.y, x.a.y - x.a.w);
    } else {
        let d0 = x.a.x; let d1 = x.a.y; let d2 = x.a.z; let d3 = x.a.w; let d4 = x.b.x; let d5 = x.b.y;
        r.a = vec4<f32>(4.0 * d0 - 5.0 * d2 + d4,
                        (d3 + d4) - 4.0 * (d1 + d2),
                        4.0 * (d1 - d2) + (d4 - d3),
                        2.0 * (d3 - d1) + (d4 - d2));
        r.b = vec2<f32>(2.0 * (d1 - d3) + (d4 - d2), 4.0 * d1 - 5.0 * d3 + d5);
    }
    return r;
}

// Transformed element e (constant) of both tiles (x, y; y unused when TX = 1) times its OV filter vec4s, into the
// accumulators.
fn mac(acc: ptr<function, Acc>, e: u32, x: f32, y: f32, wci: u32) {
    let i = e * OV;
    let u0 = ww[wci + i];
    (*acc)[i] = fma(vec4<f32>(x), u0, (*acc)[i]);
    if (TX > 1u) { (*acc)[TA + i] = fma(vec4<f32>(y), u0, (*acc)[TA + i]); }
    if (OV > 1u) {
        let u1 = ww[wci + i + 1u];
        (*acc)[i + 1u] = fma(vec4<f32>(x), u1, (*acc)[i + 1u]);
        if (TX > 1u) { (*acc)[TA + i + 1u] = fma(vec4<f32>(y), u1, (*acc)[TA + i + 1u]); }
    }
}

// Transformed row r (constant) of both tiles' patches, into the accumulators.
fn mac_row(acc: ptr<function, Acc>, r: u32, v: Row, w: Row, wci: u32) {
    let b = r * T;
    mac(acc, b, v.a.x, w.a.x, wci);
    mac(acc, b + 1u, v.a.y, w.a.y, wci);
    mac(acc, b + 2u, v.a.z, w.a.z, wci);
    mac(acc, b + 3u, v.a.w, w.a.w, wci);
    if (M == 4u) {
        mac(acc, b + 4u, v.b.x, w.b.x, wci);
        mac(acc, b + 5u, v.b.y, w.b.y, wci);
    }
}

// B^T d B of the patch whose rows are d0 .. d5: transformed row r (constant).
fn bt_patch(r: u32, d0: Row, d1: Row, d2: Row, d3: Row, d4: Row, d5: Row) -> Row {
    if (M == 2u) {
        switch r {
            case 0u: { return bt_row(row_sub(d0, d2)); }
            case 1u: { return bt_row(row_add(d1, d2)); }
            case 2u: { return bt_row(row_sub(d2, d1)); }
            default: { return bt_row(row_sub(d1, d3)); }
        }
    }
    switch r {
        case 0u: { return bt_row(row_add(row_sub(row_scale(4.0, d0), row_scale(5.0, d2)), d4)); }
        case 1u: { return bt_row(row_sub(row_add(d3, d4), row_scale(4.0, row_add(d1, d2)))); }
        case 2u: { return bt_row(row_add(row_scale(4.0, row_sub(d1, d2)), row_sub(d4, d3))); }
        case 3u: { return bt_row(row_add(row_scale(2.0, row_sub(d3, d1)), row_sub(d4, d2))); }
        case 4u: { return bt_row(row_add(row_scale(2.0, row_sub(d1, d3)), row_sub(d4, d2))); }
        default: { return bt_row(row_add(row_sub(row_scale(4.0, d1), row_scale(5.0, d3)), d5)); }
    }
}

// A^T m for the T accumulators of one row or column (M results).
fn at(m: Six4) -> Six4 {
    var r: Six4;
    if (M == 2u) {
        r[0] = m[0] + m[1] + m[2];
        r[1] = m[1] - m[2] - m[3];
    } else {
        let p12 = m[1] + m[2];
        let m12 = m[1] - m[2];
        let p34 = m[3] + m[4];
        let m34 = m[3] - m[4];
        r[0] = m[0] + p12 + p34;
        r[1] = m12 + 2.0 * m34;
        r[2] = p12 + 4.0 * p34;
        r[3] = m12 + 8.0 * m34 + m[5];
    }
    return r;
}

// A^T along accumulator column c (constant) for channel vec4 k (constant).
fn at_col(acc: ptr<function, Acc>, t: u32, c: u32, k: u32) -> Six4 {
    let b = t * TA + k;
    var m: Six4;
    m[0] = (*acc)[b + c * OV];
    m[1] = (*acc)[b + (T + c) * OV];
    m[2] = (*acc)[b + (2u * T + c) * OV];
    m[3] = (*acc)[b + (3u * T + c) * OV];
    if (M == 4u) {
        m[4] = (*acc)[b + (4u * T + c) * OV];
        m[5] = (*acc)[b + (5u * T + c) * OV];
    }
    return at(m);
}

struct Where {
    n: u32,
    oy0: u32,
    ox0: u32,
    ct: u32,
}

// Output row i of the tile from the column-transformed accumulators, channels 4k .. 4k + 3:
// bias (last chunk), plus the partial sum of earlier chunks (unless first), activation (last).
fn store_row(p: Where, k: u32, i: u32, c0: Six4, c1: Six4, c2: Six4, c3: Six4, c4: Six4, c5: Six4) {
    let oy = p.oy0 + i;
    if (oy >= wp.hout) {
        return;
    }
    var m: Six4;
    m[0] = c0[i]; m[1] = c1[i]; m[2] = c2[i]; m[3] = c3[i]; m[4] = c4[i]; m[5] = c5[i];
    let y = at(m);
    let first = (wp.flags & 1u) != 0u;
    let last = (wp.flags & 2u) != 0u;
    let bias = select(vec4<f32>(0.0), wb[p.ct * OV + k], last);
    let oc = p.ct * 4u * OV + 4u * k;
    let plane_out = wp.hout * wp.wout;
    for (var j = 0u; j < M; j++) {
        let ox = p.ox0 + j;
        if (ox < wp.wout) {
            let val = y[j] + bias;
            let base = ((p.n * wp.o + oc) * wp.hout + oy) * wp.wout + ox;
            for (var q = 0u; q < 4u; q++) {
                if (oc + q < wp.o) {
                    let kq = base + q * plane_out;
                    var s = val[q];
                    if (!first) {
                        s += wy[kq];
                    }
                    if (last) {
                        s = activate(s, ACT, wp.beta, wp.threshold);
                    }
                    wy[kq] = s;
                }
            }
        }
    }
}

// The M x M outputs of tile t and channel vec4 k (both constant).
fn store_k(q: Where, acc: ptr<function, Acc>, t: u32, k: u32) {
    var p = q;
    p.ox0 += t * M;
    let c0 = at_col(acc, t, 0u, k);
    let c1 = at_col(acc, t, 1u, k);
    let c2 = at_col(acc, t, 2u, k);
    let c3 = at_col(acc, t, 3u, k);
    var c4: Six4;
    var c5: Six4;
    if (M == 4u) {
        c4 = at_col(acc, t, 4u, k);
        c5 = at_col(acc, t, 5u, k);
    }
    store_row(p, k, 0u, c0, c1, c2, c3, c4, c5);
    store_row(p, k, 1u, c0, c1, c2, c3, c4, c5);
    if (M == 4u) {
        store_row(p, k, 2u, c0, c1, c2, c3, c4, c5);
        store_row(p, k, 3u, c0, c1, c2, c3, c4, c5);
    }
}

@compute @workgroup_size(WG_SIZE)
fn conv2d_winograd_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                       @builtin(local_invocation_index) lid: u32) {
    var p: Where;
    p.n = wid.z / wp.zsplit;
    let pg = (wid.z % wp.zsplit) * nwg.x + wid.x;
    let tile = pg * WG_SIZE + lid;
    let ok = tile < wp.ntiles;
    let tc = min(tile, wp.ntiles - 1u);
    p.oy0 = (tc / wp.xtiles) * M;
    p.ox0 = (tc % wp.xtiles) * M * TX;
    p.ct = wp.ct0 + wid.y;
    let iy0 = i32(p.oy0) - wp.pad_h;
    let ix0 = i32(p.ox0) - wp.pad_w;

    var acc: Acc;
    for (var ci = wp.cl0; ci < wp.cl1; ci++) {
        let cin = p.n * wp.c + wp.ci0 + ci;
        let wci = (wid.y * wp.cic + ci) * T * T * OV;
        let d0 = load_row(cin, iy0, ix0);
        let d1 = load_row(cin, iy0 + 1, ix0);
        let d2 = load_row(cin, iy0 + 2, ix0);
        let d3 = load_row(cin, iy0 + 3, ix0);
        var d4: Row;
        var d5: Row;
        if (M == 4u) {
            d4 = load_row(cin, iy0 + 4, ix0);
            d5 = load_row(cin, iy0 + 5, ix0);
        }
        // The second tile's patch (TX = 2).
        var e0: Row;
        var e1: Row;
        var e2: Row;
        var e3: Row;
        var e4: Row;
        var e5: Row;
        if (TX > 1u) {
            let jx = ix0 + i32(M);
            e0 = load_row(cin, iy0, jx);
            e1 = load_row(cin, iy0 + 1, jx);
            e2 = load_row(cin, iy0 + 2, jx);
            e3 = load_row(cin, iy0 + 3, jx);
            if (M == 4u) {
                e4 = load_row(cin, iy0 + 4, jx);
                e5 = load_row(cin, iy0 + 5, jx);
            }
        }
        mac_row(&acc, 0u, bt_patch(0u, d0, d1, d2, d3, d4, d5), bt_patch(0u, e0, e1, e2, e3, e4, e5), wci);
        mac_row(&acc, 1u, bt_patch(1u, d0, d1, d2, d3, d4, d5), bt_patch(1u, e0, e1, e2, e3, e4, e5), wci);
        mac_row(&acc, 2u, bt_patch(2u, d0, d1, d2, d3, d4, d5), bt_patch(2u, e0, e1, e2, e3, e4, e5), wci);
        mac_row(&acc, 3u, bt_patch(3u, d0, d1, d2, d3, d4, d5), bt_patch(3u, e0, e1, e2, e3, e4, e5), wci);
        if (M == 4u) {
            mac_row(&acc, 4u, bt_patch(4u, d0, d1, d2, d3, d4, d5), bt_patch(4u, e0, e1, e2, e3, e4, e5), wci);
            mac_row(&acc, 5u, bt_patch(5u, d0, d1, d2, d3, d4, d5), bt_patch(5u, e0, e1, e2, e3, e4, e5), wci);
        }
    }
    if (!ok) {
        return;
    }
    store_k(p, &acc, 0u, 0u);
    if (OV > 1u) { store_k(p, &acc, 0u, 1u); }
    if (TX > 1u) {
        store_k(p, &acc, 1u, 0u);
        if (OV > 1u) { store_k(p, &acc, 1u, 1u); }
    }
}
