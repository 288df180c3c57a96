// conv2d by Winograd's minimal filtering F(M x M, 3 x 3) (Lavin & Gray, 2016), M = 2 or 4: a
// 3x3, stride-1, dilation-1, ungrouped convolution with any padding (ops::winograd).
//
// Each invocation computes TX horizontally adjacent output tiles of M x M pixels for OT = 4 * OV
// output channels. For every input channel it loads the T x (M * TX + 2) input patch (T = M + 2)
// once, transforms each tile's T x T part (V = B^T d B, adds only for M = 2), and multiplies V
// elementwise with the pre-transformed filters U = G g G^T (built once at load, in f64), adding
// into T x T accumulators per tile and channel; after the last input channel, Y = A^T m A gives
// the M x M outputs. The input transform is fused, so nothing but the output is written: no
// transformed-input buffer (which, for a 64-channel full-resolution layer, would exceed a
// 128 MiB storage binding). Per output, F(2x2) does 16 / 4 = 4 multiply-adds per input channel
// and F(4x4) 36 / 16 = 2.25, against 9 for the direct kernel.
//
// As in shaders/conv.wgsl (read its header): the filters live in 64 KiB uniform chunks, every
// register index is a constant once the override constants are applied (all loops have
// constant trip counts and unroll), and when a channel tile's input channels do not fit one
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
    _pad: u32,
}

// Output tile side: 2 or 4.
override M: u32 = 2u;
// OT = 4 * OV output channels per invocation (OV <= 2).
override OV: u32 = 2u;
// Output tiles per invocation along W (TX <= 4; T * NC <= PATCH_MAX, TX * T * T * OV <= ACC_MAX).
override TX: u32 = 1u;
// Fused epilogue: 0 none, 1 relu, 2 sigmoid, 3 softplus (conv2d's codes).
override ACT: u32 = 0u;
// Invocations per workgroup, set by the Rust side (ops::winograd::WG).
override WG_SIZE: u32;

// Transformed tile side and the patch's columns.
override T: u32 = M + 2u;
override NC: u32 = M * TX + 2u;
const PATCH_MAX: u32 = 64u;
const V_MAX: u32 = 72u;
const ACC_MAX: u32 = 144u;

@group(0) @binding(0) var<uniform> wp: WinogradParams;
@group(0) @binding(1) var<storage, read> wx: array<f32>;
@group(0) @binding(2) var<uniform> ww: array<vec4<f32>, 4096>;
@group(0) @binding(3) var<storage, read> wb: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> wy: array<f32>;

// sigmoid_f32, softplus_f32: shaders/activation.wgsl (prepended). The same codes as conv.wgsl's
// `activate` (plain convolutions only).
fn activate(v: f32) -> f32 {
    switch ACT {
        case 1u: { return max(v, 0.0); }
        case 2u: { return sigmoid_f32(v); }
        case 3u: { return softplus_f32(v, wp.beta, wp.threshold); }
        default: { return v; }
    }
}

alias Six = array<f32, 6>;
alias Six4 = array<vec4<f32>, 6>;

// B^T a for the T values of one patch row or column.
fn bt(a: Six) -> Six {
    var r: Six;
    if (M == 2u) {
        r[0] = a[0] - a[2];
        r[1] = a[1] + a[2];
        r[2] = a[2] - a[1];
        r[3] = a[1] - a[3];
    } else {
        r[0] = 4.0 * a[0] - 5.0 * a[2] + a[4];
        r[1] = (a[3] + a[4]) - 4.0 * (a[1] + a[2]);
        r[2] = 4.0 * (a[1] - a[2]) + (a[4] - a[3]);
        r[3] = 2.0 * (a[3] - a[1]) + (a[4] - a[2]);
        r[4] = 2.0 * (a[1] - a[3]) + (a[4] - a[2]);
        r[5] = 4.0 * a[1] - 5.0 * a[3] + a[5];
    }
    return r;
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

// Input value at (iy, ix) of the channel plane starting at `plane`; 0 outside.
fn xload(plane: u32, iy: i32, ix: i32) -> f32 {
    let ok = iy >= 0 && iy < i32(wp.h) && ix >= 0 && ix < i32(wp.w);
    let k = select(0u, plane + u32(iy) * wp.w + u32(ix), ok);
    return select(0.0, wx[k], ok);
}

@compute @workgroup_size(WG_SIZE)
fn conv2d_winograd_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                       @builtin(local_invocation_index) lid: u32) {
    let n = wid.z / wp.zsplit;
    let pg = (wid.z % wp.zsplit) * nwg.x + wid.x;
    let tile = pg * WG_SIZE + lid;
    let ok = tile < wp.ntiles;
    let tc = min(tile, wp.ntiles - 1u);
    let oy0 = (tc / wp.xtiles) * M;
    let ox0 = (tc % wp.xtiles) * (M * TX);
    let iy0 = i32(oy0) - wp.pad_h;
    let ix0 = i32(ox0) - wp.pad_w;
    let tt = T * T;

    var acc: array<vec4<f32>, ACC_MAX>;
    for (var ci = 0u; ci < wp.cic; ci++) {
        let plane = (n * wp.c + wp.ci0 + ci) * wp.h * wp.w;
        // The patch, then B^T along its columns (in place).
        var d: array<f32, PATCH_MAX>;
        for (var r = 0u; r < T; r++) {
            for (var c = 0u; c < NC; c++) {
                d[r * NC + c] = xload(plane, iy0 + i32(r), ix0 + i32(c));
            }
        }
        for (var c = 0u; c < NC; c++) {
            var col: Six;
            for (var r = 0u; r < T; r++) {
                col[r] = d[r * NC + c];
            }
            let tcol = bt(col);
            for (var r = 0u; r < T; r++) {
                d[r * NC + c] = tcol[r];
            }
        }
        // B^T along each tile's rows: v[tx * T * T + r * T + c].
        var v: array<f32, V_MAX>;
        for (var tx = 0u; tx < TX; tx++) {
            for (var r = 0u; r < T; r++) {
                var row: Six;
                for (var c = 0u; c < T; c++) {
                    row[c] = d[r * NC + tx * M + c];
                }
                let trow = bt(row);
                for (var c = 0u; c < T; c++) {
                    v[(tx * T + r) * T + c] = trow[c];
                }
            }
        }
        // Each filter vec4 once, against every tile.
        let wci = (wid.y * wp.cic + ci) * tt * OV;
        for (var e = 0u; e < tt; e++) {
            for (var k = 0u; k < OV; k++) {
                let u = ww[wci + e * OV + k];
                for (var tx = 0u; tx < TX; tx++) {
                    let a = (tx * tt + e) * OV + k;
                    acc[a] = fma(vec4<f32>(v[tx * tt + e]), u, acc[a]);
                }
            }
        }
    }
    if (!ok) {
        return;
    }

    let first = (wp.flags & 1u) != 0u;
    let last = (wp.flags & 2u) != 0u;
    let ct = wp.ct0 + wid.y;
    let plane_out = wp.hout * wp.wout;
    for (var tx = 0u; tx < TX; tx++) {
        for (var k = 0u; k < OV; k++) {
            // A^T along the columns, then along the rows: y[i * M + j].
            var cols: array<vec4<f32>, 24>;
            for (var c = 0u; c < T; c++) {
                var col: Six4;
                for (var r = 0u; r < T; r++) {
                    col[r] = acc[(tx * tt + r * T + c) * OV + k];
                }
                let tcol = at(col);
                for (var i = 0u; i < M; i++) {
                    cols[i * T + c] = tcol[i];
                }
            }
            let bias = select(vec4<f32>(0.0), wb[ct * OV + k], last);
            let oc = ct * 4u * OV + 4u * k;
            for (var i = 0u; i < M; i++) {
                var row: Six4;
                for (var c = 0u; c < T; c++) {
                    row[c] = cols[i * T + c];
                }
                let y = at(row);
                let oy = oy0 + i;
                for (var j = 0u; j < M; j++) {
                    let ox = ox0 + tx * M + j;
                    if (oy < wp.hout && ox < wp.wout) {
                        let val = y[j] + bias;
                        let base = ((n * wp.o + oc) * wp.hout + oy) * wp.wout + ox;
                        for (var q = 0u; q < 4u; q++) {
                            if (oc + q < wp.o) {
                                let kq = base + q * plane_out;
                                var s = val[q];
                                if (!first) {
                                    s += wy[kq];
                                }
                                if (last) {
                                    s = activate(s);
                                }
                                wy[kq] = s;
                            }
                        }
                    }
                }
            }
        }
    }
}
