// Smoothing filters, OpenCV semantics: `median_blur` (cv2.medianBlur, border replicate),
// `gaussian_blur` (cv2.GaussianBlur with a separable kernel, border reflect-101) and
// `bilateral_filter` (cv2.bilateralFilter, border reflect-101, exact exp for the range weight
// where OpenCV interpolates a 4096-bin table).
// One invocation per output element, on a row grid (ops::morphology::grid_rows): WG_SIZE pixels
// of one row per workgroup, x = wid.x * WG_SIZE + lid, y = wid.y, plane = wid.z (= n * C + c).
// The `_x4` variants (W % 4 == 0) take 4 pixels per invocation on the same grid in groups of 4:
// q = wid.x * WG_SIZE + lid is the vec4 index in the row.

// Invocations per workgroup, set by the Rust side (ops::filters::WG).
override WG_SIZE: u32;

// OpenCV borderInterpolate for BORDER_REFLECT_101 (gfedcb|abcdefgh|gfedcba), any overshoot.
fn reflect101(p: i32, n: i32) -> i32 {
    if (n == 1) {
        return 0;
    }
    var q = p;
    loop {
        if (q >= 0 && q < n) {
            break;
        }
        if (q < 0) {
            q = -q;
        } else {
            q = 2 * n - 2 - q;
        }
    }
    return q;
}

// ---- median_blur ------------------------------------------------------------------------------
// The median of the k x k window is found by a selection network: Batcher's odd-even merge sort
// for 16 (k = 3) or 32 (k = 5) inputs, restricted to the k*k real inputs and pruned to the
// compare-exchanges that reach the middle output (one-sided where only min or max is used);
// checked exhaustively on all 0/1 inputs (0-1 principle). 24 steps for 3x3, 113 for 5x5.

struct MedianParams {
    total: u32,
    h: u32,
    w: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> mb: MedianParams;
@group(0) @binding(1) var<storage, read> mb_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> mb_y: array<f32>;

// Border replicate: clamp to the image.
fn clamp_row(y: u32, d: i32, h: u32) -> u32 {
    return u32(clamp(i32(y) + d, 0, i32(h) - 1));
}

fn clamp_col(x: u32, d: i32, w: u32) -> u32 {
    return u32(clamp(i32(x) + d, 0, i32(w) - 1));
}

@compute @workgroup_size(WG_SIZE)
fn median_blur3_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let w = mb.w;
    let h = mb.h;
    let x = wid.x * WG_SIZE + lid;
    let y = wid.y;
    if (x >= w) {
        return;
    }
    let base = wid.z * h * w;
    let i = base + y * w + x;
    let r0 = base + clamp_row(y, -1, h) * w;
    let r1 = base + clamp_row(y, 0, h) * w;
    let r2 = base + clamp_row(y, 1, h) * w;
    let c0 = clamp_col(x, -1, w);
    let c1 = clamp_col(x, 0, w);
    let c2 = clamp_col(x, 1, w);
    var v0 = mb_x[r0 + c0]; var v1 = mb_x[r0 + c1]; var v2 = mb_x[r0 + c2]; var v3 = mb_x[r1 + c0];
    var v4 = mb_x[r1 + c1]; var v5 = mb_x[r1 + c2]; var v6 = mb_x[r2 + c0]; var v7 = mb_x[r2 + c1];
    var v8 = mb_x[r2 + c2];
    var t: f32;
    t = min(v0, v1); v1 = max(v0, v1); v0 = t; t = min(v2, v3); v3 = max(v2, v3); v2 = t;
    t = min(v4, v5); v5 = max(v4, v5); v4 = t; t = min(v6, v7); v7 = max(v6, v7); v6 = t;
    t = min(v0, v2); v2 = max(v0, v2); v0 = t; t = min(v1, v3); v3 = max(v1, v3); v1 = t;
    t = min(v4, v6); v6 = max(v4, v6); v4 = t; t = min(v5, v7); v7 = max(v5, v7); v5 = t;
    t = min(v1, v2); v2 = max(v1, v2); v1 = t; t = min(v5, v6); v6 = max(v5, v6); v5 = t;
    t = min(v0, v4); v4 = max(v0, v4); v0 = t; t = min(v1, v5); v5 = max(v1, v5); v1 = t;
    t = min(v2, v6); v6 = max(v2, v6); v2 = t; v3 = min(v3, v7);
    t = min(v2, v4); v4 = max(v2, v4); v2 = t; t = min(v3, v5); v5 = max(v3, v5); v3 = t;
    v2 = max(v1, v2); t = min(v3, v4); v4 = max(v3, v4); v3 = t; v5 = min(v5, v6); v8 = max(v0, v8);
    v4 = min(v4, v8); v4 = max(v2, v4); v3 = min(v3, v5); v4 = max(v3, v4);
    mb_y[i] = v4;
}

// The selection network of median_blur5 on the 25 values of a 5x5 window, row-major; returns
// the middle one (a[12] after the network).
fn median25(window: array<f32, 25>) -> f32 {
    var a = window;
    var t: f32;
    t = min(a[0], a[1]); a[1] = max(a[0], a[1]); a[0] = t; t = min(a[2], a[3]); a[3] = max(a[2], a[3]); a[2] = t;
    t = min(a[4], a[5]); a[5] = max(a[4], a[5]); a[4] = t; t = min(a[6], a[7]); a[7] = max(a[6], a[7]); a[6] = t;
    t = min(a[8], a[9]); a[9] = max(a[8], a[9]); a[8] = t; t = min(a[10], a[11]); a[11] = max(a[10], a[11]); a[10] = t;
    t = min(a[12], a[13]); a[13] = max(a[12], a[13]); a[12] = t; t = min(a[14], a[15]); a[15] = max(a[14], a[15]); a[14] = t;
    t = min(a[16], a[17]); a[17] = max(a[16], a[17]); a[16] = t; t = min(a[18], a[19]); a[19] = max(a[18], a[19]); a[18] = t;
    t = min(a[20], a[21]); a[21] = max(a[20], a[21]); a[20] = t; t = min(a[22], a[23]); a[23] = max(a[22], a[23]); a[22] = t;
    t = min(a[0], a[2]); a[2] = max(a[0], a[2]); a[0] = t; t = min(a[1], a[3]); a[3] = max(a[1], a[3]); a[1] = t;
    t = min(a[4], a[6]); a[6] = max(a[4], a[6]); a[4] = t; t = min(a[5], a[7]); a[7] = max(a[5], a[7]); a[5] = t;
    t = min(a[8], a[10]); a[10] = max(a[8], a[10]); a[8] = t; t = min(a[9], a[11]); a[11] = max(a[9], a[11]); a[9] = t;
    t = min(a[12], a[14]); a[14] = max(a[12], a[14]); a[12] = t; t = min(a[13], a[15]); a[15] = max(a[13], a[15]); a[13] = t;
    t = min(a[16], a[18]); a[18] = max(a[16], a[18]); a[16] = t; t = min(a[17], a[19]); a[19] = max(a[17], a[19]); a[17] = t;
    t = min(a[20], a[22]); a[22] = max(a[20], a[22]); a[20] = t; t = min(a[21], a[23]); a[23] = max(a[21], a[23]); a[21] = t;
    t = min(a[1], a[2]); a[2] = max(a[1], a[2]); a[1] = t; t = min(a[5], a[6]); a[6] = max(a[5], a[6]); a[5] = t;
    t = min(a[9], a[10]); a[10] = max(a[9], a[10]); a[9] = t; t = min(a[13], a[14]); a[14] = max(a[13], a[14]); a[13] = t;
    t = min(a[17], a[18]); a[18] = max(a[17], a[18]); a[17] = t; t = min(a[21], a[22]); a[22] = max(a[21], a[22]); a[21] = t;
    t = min(a[0], a[4]); a[4] = max(a[0], a[4]); a[0] = t; t = min(a[1], a[5]); a[5] = max(a[1], a[5]); a[1] = t;
    t = min(a[2], a[6]); a[6] = max(a[2], a[6]); a[2] = t; t = min(a[3], a[7]); a[7] = max(a[3], a[7]); a[3] = t;
    t = min(a[8], a[12]); a[12] = max(a[8], a[12]); a[8] = t; t = min(a[9], a[13]); a[13] = max(a[9], a[13]); a[9] = t;
    t = min(a[10], a[14]); a[14] = max(a[10], a[14]); a[10] = t; t = min(a[11], a[15]); a[15] = max(a[11], a[15]); a[11] = t;
    t = min(a[16], a[20]); a[20] = max(a[16], a[20]); a[16] = t; t = min(a[17], a[21]); a[21] = max(a[17], a[21]); a[17] = t;
    t = min(a[18], a[22]); a[22] = max(a[18], a[22]); a[18] = t; t = min(a[19], a[23]); a[23] = max(a[19], a[23]); a[19] = t;
    t = min(a[2], a[4]); a[4] = max(a[2], a[4]); a[2] = t; t = min(a[3], a[5]); a[5] = max(a[3], a[5]); a[3] = t;
    t = min(a[10], a[12]); a[12] = max(a[10], a[12]); a[10] = t; t = min(a[11], a[13]); a[13] = max(a[11], a[13]); a[11] = t;
    t = min(a[18], a[20]); a[20] = max(a[18], a[20]); a[18] = t; t = min(a[19], a[21]); a[21] = max(a[19], a[21]); a[19] = t;
    t = min(a[1], a[2]); a[2] = max(a[1], a[2]); a[1] = t; t = min(a[3], a[4]); a[4] = max(a[3], a[4]); a[3] = t;
    t = min(a[5], a[6]); a[6] = max(a[5], a[6]); a[5] = t; t = min(a[9], a[10]); a[10] = max(a[9], a[10]); a[9] = t;
    t = min(a[11], a[12]); a[12] = max(a[11], a[12]); a[11] = t; t = min(a[13], a[14]); a[14] = max(a[13], a[14]); a[13] = t;
    t = min(a[17], a[18]); a[18] = max(a[17], a[18]); a[17] = t; t = min(a[19], a[20]); a[20] = max(a[19], a[20]); a[19] = t;
    t = min(a[21], a[22]); a[22] = max(a[21], a[22]); a[21] = t; t = min(a[0], a[8]); a[8] = max(a[0], a[8]); a[0] = t;
    t = min(a[1], a[9]); a[9] = max(a[1], a[9]); a[1] = t; t = min(a[2], a[10]); a[10] = max(a[2], a[10]); a[2] = t;
    t = min(a[3], a[11]); a[11] = max(a[3], a[11]); a[3] = t; t = min(a[4], a[12]); a[12] = max(a[4], a[12]); a[4] = t;
    t = min(a[5], a[13]); a[13] = max(a[5], a[13]); a[5] = t; t = min(a[6], a[14]); a[14] = max(a[6], a[14]); a[6] = t;
    a[7] = min(a[7], a[15]); t = min(a[16], a[24]); a[24] = max(a[16], a[24]); a[16] = t;
    t = min(a[4], a[8]); a[8] = max(a[4], a[8]); a[4] = t; t = min(a[5], a[9]); a[9] = max(a[5], a[9]); a[5] = t;
    t = min(a[6], a[10]); a[10] = max(a[6], a[10]); a[6] = t; t = min(a[7], a[11]); a[11] = max(a[7], a[11]); a[7] = t;
    t = min(a[20], a[24]); a[24] = max(a[20], a[24]); a[20] = t; t = min(a[2], a[4]); a[4] = max(a[2], a[4]); a[2] = t;
    t = min(a[3], a[5]); a[5] = max(a[3], a[5]); a[3] = t; t = min(a[6], a[8]); a[8] = max(a[6], a[8]); a[6] = t;
    t = min(a[7], a[9]); a[9] = max(a[7], a[9]); a[7] = t; t = min(a[10], a[12]); a[12] = max(a[10], a[12]); a[10] = t;
    t = min(a[11], a[13]); a[13] = max(a[11], a[13]); a[11] = t; t = min(a[18], a[20]); a[20] = max(a[18], a[20]); a[18] = t;
    t = min(a[19], a[21]); a[21] = max(a[19], a[21]); a[19] = t; t = min(a[22], a[24]); a[24] = max(a[22], a[24]); a[22] = t;
    t = min(a[1], a[2]); a[2] = max(a[1], a[2]); a[1] = t; t = min(a[3], a[4]); a[4] = max(a[3], a[4]); a[3] = t;
    t = min(a[5], a[6]); a[6] = max(a[5], a[6]); a[5] = t; t = min(a[7], a[8]); a[8] = max(a[7], a[8]); a[7] = t;
    t = min(a[9], a[10]); a[10] = max(a[9], a[10]); a[9] = t; t = min(a[11], a[12]); a[12] = max(a[11], a[12]); a[11] = t;
    a[13] = min(a[13], a[14]); t = min(a[17], a[18]); a[18] = max(a[17], a[18]); a[17] = t;
    t = min(a[19], a[20]); a[20] = max(a[19], a[20]); a[19] = t; t = min(a[21], a[22]); a[22] = max(a[21], a[22]); a[21] = t;
    t = min(a[23], a[24]); a[24] = max(a[23], a[24]); a[23] = t; a[16] = max(a[0], a[16]); a[17] = max(a[1], a[17]);
    a[18] = max(a[2], a[18]); a[19] = max(a[3], a[19]); a[20] = max(a[4], a[20]); a[21] = max(a[5], a[21]); a[6] = min(a[6], a[22]);
    a[7] = min(a[7], a[23]); a[8] = min(a[8], a[24]); a[16] = max(a[8], a[16]); a[17] = max(a[9], a[17]); a[10] = min(a[10], a[18]);
    a[11] = min(a[11], a[19]); a[12] = min(a[12], a[20]); a[13] = min(a[13], a[21]); a[10] = max(a[6], a[10]);
    a[11] = max(a[7], a[11]); a[12] = min(a[12], a[16]); a[13] = min(a[13], a[17]); a[12] = max(a[10], a[12]);
    a[11] = min(a[11], a[13]); a[12] = max(a[11], a[12]);
    return a[12];
}

@compute @workgroup_size(WG_SIZE)
fn median_blur5_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let w = mb.w;
    let h = mb.h;
    let x = wid.x * WG_SIZE + lid;
    let y = wid.y;
    if (x >= w) {
        return;
    }
    let base = wid.z * h * w;
    let i = base + y * w + x;
    let r0 = base + clamp_row(y, -2, h) * w;
    let r1 = base + clamp_row(y, -1, h) * w;
    let r2 = base + clamp_row(y, 0, h) * w;
    let r3 = base + clamp_row(y, 1, h) * w;
    let r4 = base + clamp_row(y, 2, h) * w;
    let c0 = clamp_col(x, -2, w);
    let c1 = clamp_col(x, -1, w);
    let c2 = clamp_col(x, 0, w);
    let c3 = clamp_col(x, 1, w);
    let c4 = clamp_col(x, 2, w);
    var a: array<f32, 25>;
    a[0] = mb_x[r0 + c0]; a[1] = mb_x[r0 + c1]; a[2] = mb_x[r0 + c2]; a[3] = mb_x[r0 + c3];
    a[4] = mb_x[r0 + c4]; a[5] = mb_x[r1 + c0]; a[6] = mb_x[r1 + c1]; a[7] = mb_x[r1 + c2];
    a[8] = mb_x[r1 + c3]; a[9] = mb_x[r1 + c4]; a[10] = mb_x[r2 + c0]; a[11] = mb_x[r2 + c1];
    a[12] = mb_x[r2 + c2]; a[13] = mb_x[r2 + c3]; a[14] = mb_x[r2 + c4]; a[15] = mb_x[r3 + c0];
    a[16] = mb_x[r3 + c1]; a[17] = mb_x[r3 + c2]; a[18] = mb_x[r3 + c3]; a[19] = mb_x[r3 + c4];
    a[20] = mb_x[r4 + c0]; a[21] = mb_x[r4 + c1]; a[22] = mb_x[r4 + c2]; a[23] = mb_x[r4 + c3];
    a[24] = mb_x[r4 + c4];
    mb_y[i] = median25(a);
}

// ---- four-wide variants: 4 pixels of a row per invocation, the rows read as aligned vec4s (so
// W % 4 == 0: ops::filters picks them there), each loaded value shared by the 4 outputs --------

@group(0) @binding(1) var<storage, read> mb4_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> mb4_y: array<vec4<f32>>;

// Columns x0 - 2 .. x0 + 5 of a row (x0 = 4 q), border replicate: the vec4s q - 1, q, q + 1, the
// outer two clamped into the row and replaced by the edge pixel when outside it.
fn mb4_row8(row: u32, q: u32, w4: u32) -> array<f32, 8> {
    let b = mb4_x[row + q];
    var l = mb4_x[row + max(q, 1u) - 1u].zw;
    var r = mb4_x[row + min(q + 1u, w4 - 1u)].xy;
    if (q == 0u) {
        l = vec2<f32>(b.x);
    }
    if (q + 1u == w4) {
        r = vec2<f32>(b.w);
    }
    return array<f32, 8>(l.x, l.y, b.x, b.y, b.z, b.w, r.x, r.y);
}

@compute @workgroup_size(WG_SIZE)
fn median_blur5_x4_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let w4 = mb.w / 4u;
    let h = mb.h;
    let q = wid.x * WG_SIZE + lid;
    let y = wid.y;
    if (q >= w4) {
        return;
    }
    let base = wid.z * h * w4;
    // Straight-line, so every array index is a constant.
    let r0 = mb4_row8(base + clamp_row(y, -2, h) * w4, q, w4);
    let r1 = mb4_row8(base + clamp_row(y, -1, h) * w4, q, w4);
    let r2 = mb4_row8(base + clamp_row(y, 0, h) * w4, q, w4);
    let r3 = mb4_row8(base + clamp_row(y, 1, h) * w4, q, w4);
    let r4 = mb4_row8(base + clamp_row(y, 2, h) * w4, q, w4);
    var out: vec4<f32>;
    out.x = median25(array<f32, 25>(
        r0[0], r0[1], r0[2], r0[3], r0[4], r1[0], r1[1], r1[2], r1[3], r1[4], r2[0], r2[1], r2[2],
        r2[3], r2[4], r3[0], r3[1], r3[2], r3[3], r3[4], r4[0], r4[1], r4[2], r4[3], r4[4]));
    out.y = median25(array<f32, 25>(
        r0[1], r0[2], r0[3], r0[4], r0[5], r1[1], r1[2], r1[3], r1[4], r1[5], r2[1], r2[2], r2[3],
        r2[4], r2[5], r3[1], r3[2], r3[3], r3[4], r3[5], r4[1], r4[2], r4[3], r4[4], r4[5]));
    out.z = median25(array<f32, 25>(
        r0[2], r0[3], r0[4], r0[5], r0[6], r1[2], r1[3], r1[4], r1[5], r1[6], r2[2], r2[3], r2[4],
        r2[5], r2[6], r3[2], r3[3], r3[4], r3[5], r3[6], r4[2], r4[3], r4[4], r4[5], r4[6]));
    out.w = median25(array<f32, 25>(
        r0[3], r0[4], r0[5], r0[6], r0[7], r1[3], r1[4], r1[5], r1[6], r1[7], r2[3], r2[4], r2[5],
        r2[6], r2[7], r3[3], r3[4], r3[5], r3[6], r3[7], r4[3], r4[4], r4[5], r4[6], r4[7]));
    mb4_y[base + y * w4 + q] = out;
}

// ---- gaussian_blur: separable weights, rows first as OpenCV's sepFilter2D --------------------
// The radii are compile-time constants so the loops can be unrolled.
override GB_RH: u32 = 2u; // kernel radius along H (ky has 2 rh + 1 weights)
override GB_RW: u32 = 2u; // along W

struct GaussParams {
    total: u32,
    h: u32,
    w: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> gb: GaussParams;
@group(0) @binding(1) var<storage, read> gb_x: array<f32>;
@group(0) @binding(2) var<storage, read> gb_k: array<f32>; // ky (2 rh + 1), then kx (2 rw + 1)
@group(0) @binding(3) var<storage, read_write> gb_y: array<f32>;

@compute @workgroup_size(WG_SIZE)
fn gaussian_blur_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    if (wid.x * WG_SIZE + lid >= gb.w) {
        return;
    }
    let w = i32(gb.w);
    let h = i32(gb.h);
    let x = i32(wid.x * WG_SIZE + lid);
    let y = i32(wid.y);
    let base = wid.z * gb.h * gb.w;
    let i = base + u32(y * w + x);
    let rh = i32(GB_RH);
    let rw = i32(GB_RW);
    let kx0 = 2u * GB_RH + 1u;
    var acc = 0.0;
    if (y >= rh && y + rh < h && x >= rw && x + rw < w) {
        // Interior: no border handling.
        let corner = i - GB_RH * gb.w - GB_RW;
        for (var ky = 0u; ky < 2u * GB_RH + 1u; ky++) {
            let row = corner + ky * gb.w;
            var s = 0.0;
            for (var kx = 0u; kx < 2u * GB_RW + 1u; kx++) {
                s += gb_k[kx0 + kx] * gb_x[row + kx];
            }
            acc += gb_k[ky] * s;
        }
    } else {
        for (var dy = -rh; dy <= rh; dy++) {
            let row = base + u32(reflect101(y + dy, h) * w);
            var s = 0.0;
            for (var dx = -rw; dx <= rw; dx++) {
                s += gb_k[kx0 + u32(dx + rw)] * gb_x[row + u32(reflect101(x + dx, w))];
            }
            acc += gb_k[u32(dy + rh)] * s;
        }
    }
    gb_y[i] = acc;
}

// Four pixels of a row per invocation (W % 4 == 0, GB_RW <= 4): in the interior each kernel row
// is read as the 3 vec4s q - 1, q, q + 1 and the four outputs are summed as one vec4, each
// component in the order of gaussian_blur_f32 (so the results are the same); near a border the
// four pixels are done one by one as there.
@group(0) @binding(1) var<storage, read> gb4_x: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> gb4_y: array<vec4<f32>>;

fn gb4_at(i: u32) -> f32 {
    return gb4_x[i >> 2u][i & 3u];
}

// The 4 values that start `o` (0..8) after the first of a: a, b, c are 12 consecutive values.
fn gb_shift(a: vec4<f32>, b: vec4<f32>, c: vec4<f32>, o: u32) -> vec4<f32> {
    switch (o) {
        case 0u: { return a; }
        case 1u: { return vec4<f32>(a.yzw, b.x); }
        case 2u: { return vec4<f32>(a.zw, b.xy); }
        case 3u: { return vec4<f32>(a.w, b.xyz); }
        case 4u: { return b; }
        case 5u: { return vec4<f32>(b.yzw, c.x); }
        case 6u: { return vec4<f32>(b.zw, c.xy); }
        case 7u: { return vec4<f32>(b.w, c.xyz); }
        default: { return c; }
    }
}

@compute @workgroup_size(WG_SIZE)
fn gaussian_blur_x4_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let w4 = gb.w / 4u;
    let q = wid.x * WG_SIZE + lid;
    if (q >= w4) {
        return;
    }
    let w = i32(gb.w);
    let h = i32(gb.h);
    let y = i32(wid.y);
    let base = wid.z * gb.h * gb.w;
    let rh = i32(GB_RH);
    let rw = i32(GB_RW);
    let kx0 = 2u * GB_RH + 1u;
    var out = vec4<f32>(0.0);
    if (y >= rh && y + rh < h && q >= 1u && q + 1u < w4) {
        let top = (base + u32(y - rh) * gb.w) / 4u + q;
        for (var ky = 0u; ky < 2u * GB_RH + 1u; ky++) {
            let row = top + ky * w4;
            let a = gb4_x[row - 1u];
            let b = gb4_x[row];
            let c = gb4_x[row + 1u];
            var s = vec4<f32>(0.0);
            for (var kx = 0u; kx < 2u * GB_RW + 1u; kx++) {
                s += gb_k[kx0 + kx] * gb_shift(a, b, c, 4u - GB_RW + kx);
            }
            out += gb_k[ky] * s;
        }
    } else {
        for (var p = 0u; p < 4u; p++) {
            let x = i32(q * 4u + p);
            var acc = 0.0;
            for (var dy = -rh; dy <= rh; dy++) {
                let row = base + u32(reflect101(y + dy, h) * w);
                var s = 0.0;
                for (var dx = -rw; dx <= rw; dx++) {
                    s += gb_k[kx0 + u32(dx + rw)] * gb4_at(row + u32(reflect101(x + dx, w)));
                }
                acc += gb_k[u32(dy + rh)] * s;
            }
            out[p] = acc;
        }
    }
    gb4_y[base / 4u + u32(y) * w4 + q] = out;
}

// ---- bilateral_filter ----------------------------------------------------------------------
// Taps are the window offsets with dy² + dx² <= r² (r a compile-time constant so the loops can
// be unrolled), row-major, each with its spatial weight from a (2r + 1)² table. The range
// distance is the L1 distance over all channels of the pixel (OpenCV's rule for 1 and 3
// channels); every channel is averaged with the same weights.
override BF_R: i32 = 2;
// Whether the range distance sums over several channels (C > 1).
override BF_MULTI: bool = false;

struct BilateralParams {
    total: u32,
    c: u32,
    h: u32,
    w: u32,
    color_coeff: f32, // -0.5 / sigma_color²
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<uniform> bf: BilateralParams;
@group(0) @binding(1) var<storage, read> bf_x: array<f32>;
@group(0) @binding(2) var<storage, read> bf_space: array<f32>; // (2r + 1)², row-major
@group(0) @binding(3) var<storage, read_write> bf_y: array<f32>;

// exp(-delta² / (2 sigma_color²)) between pixel `q` and the centre `pixel`; `own` is the
// channel being filtered (its centre value given), `img` the image's channel 0.
fn range_weight(img: u32, own: u32, pixel: u32, q: u32, plane: u32, centre: f32) -> f32 {
    var dist = abs(bf_x[own + q] - centre);
    if (BF_MULTI) {
        // In channel order, as OpenCV sums |b - b0| + |g - g0| + |r - r0|.
        dist = 0.0;
        for (var cc = 0u; cc < bf.c; cc++) {
            dist += abs(bf_x[img + cc * plane + q] - bf_x[img + cc * plane + pixel]);
        }
    }
    return exp(dist * dist * bf.color_coeff);
}

@compute @workgroup_size(WG_SIZE)
fn bilateral_filter_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    if (wid.x * WG_SIZE + lid >= bf.w) {
        return;
    }
    let w = i32(bf.w);
    let h = i32(bf.h);
    let plane = bf.h * bf.w;
    let x = i32(wid.x * WG_SIZE + lid);
    let y = i32(wid.y);
    let ch = wid.z % bf.c;
    let pixel = u32(y * w + x);
    let img = (wid.z - ch) * plane; // start of this image's channel 0
    let own = wid.z * plane;
    let i = own + pixel;
    let centre = bf_x[own + pixel];
    var sum = 0.0;
    var wsum = 0.0;
    if (y >= BF_R && y + BF_R < h && x >= BF_R && x + BF_R < w) {
        // Interior: no border handling.
        for (var dy = -BF_R; dy <= BF_R; dy++) {
            for (var dx = -BF_R; dx <= BF_R; dx++) {
                if (dy * dy + dx * dx <= BF_R * BF_R) {
                    let q = u32(i32(pixel) + dy * w + dx);
                    let wt = bf_space[u32((dy + BF_R) * (2 * BF_R + 1) + dx + BF_R)] * range_weight(img, own, pixel, q, plane, centre);
                    sum += bf_x[own + q] * wt;
                    wsum += wt;
                }
            }
        }
    } else {
        for (var dy = -BF_R; dy <= BF_R; dy++) {
            for (var dx = -BF_R; dx <= BF_R; dx++) {
                if (dy * dy + dx * dx <= BF_R * BF_R) {
                    let q = u32(reflect101(y + dy, h) * w + reflect101(x + dx, w));
                    let wt = bf_space[u32((dy + BF_R) * (2 * BF_R + 1) + dx + BF_R)] * range_weight(img, own, pixel, q, plane, centre);
                    sum += bf_x[own + q] * wt;
                    wsum += wt;
                }
            }
        }
    }
    bf_y[i] = sum / wsum;
}
