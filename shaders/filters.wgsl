// Smoothing filters, OpenCV semantics: `median_blur` (cv2.medianBlur, border replicate),
// `gaussian_blur` (cv2.GaussianBlur with a separable kernel, border reflect-101) and
// `bilateral_filter` (cv2.bilateralFilter, border reflect-101, exact exp for the range weight
// where OpenCV interpolates a 4096-bin table).
// One invocation per output element, on a row grid (ops::morphology::grid_rows): WG_SIZE pixels
// of one row per workgroup, x = wid.x * WG_SIZE + lid, y = wid.y, plane = wid.z (= n * C + c).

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
    var v0 = mb_x[r0 + c0]; var v1 = mb_x[r0 + c1]; var v2 = mb_x[r0 + c2]; var v3 = mb_x[r0 + c3];
    var v4 = mb_x[r0 + c4]; var v5 = mb_x[r1 + c0]; var v6 = mb_x[r1 + c1]; var v7 = mb_x[r1 + c2];
    var v8 = mb_x[r1 + c3]; var v9 = mb_x[r1 + c4]; var v10 = mb_x[r2 + c0]; var v11 = mb_x[r2 + c1];
    var v12 = mb_x[r2 + c2]; var v13 = mb_x[r2 + c3]; var v14 = mb_x[r2 + c4]; var v15 = mb_x[r3 + c0];
    var v16 = mb_x[r3 + c1]; var v17 = mb_x[r3 + c2]; var v18 = mb_x[r3 + c3]; var v19 = mb_x[r3 + c4];
    var v20 = mb_x[r4 + c0]; var v21 = mb_x[r4 + c1]; var v22 = mb_x[r4 + c2]; var v23 = mb_x[r4 + c3];
    var v24 = mb_x[r4 + c4];
    var t: f32;
    t = min(v0, v1); v1 = max(v0, v1); v0 = t; t = min(v2, v3); v3 = max(v2, v3); v2 = t;
    t = min(v4, v5); v5 = max(v4, v5); v4 = t; t = min(v6, v7); v7 = max(v6, v7); v6 = t;
    t = min(v8, v9); v9 = max(v8, v9); v8 = t; t = min(v10, v11); v11 = max(v10, v11); v10 = t;
    t = min(v12, v13); v13 = max(v12, v13); v12 = t; t = min(v14, v15); v15 = max(v14, v15); v14 = t;
    t = min(v16, v17); v17 = max(v16, v17); v16 = t; t = min(v18, v19); v19 = max(v18, v19); v18 = t;
    t = min(v20, v21); v21 = max(v20, v21); v20 = t; t = min(v22, v23); v23 = max(v22, v23); v22 = t;
    t = min(v0, v2); v2 = max(v0, v2); v0 = t; t = min(v1, v3); v3 = max(v1, v3); v1 = t;
    t = min(v4, v6); v6 = max(v4, v6); v4 = t; t = min(v5, v7); v7 = max(v5, v7); v5 = t;
    t = min(v8, v10); v10 = max(v8, v10); v8 = t; t = min(v9, v11); v11 = max(v9, v11); v9 = t;
    t = min(v12, v14); v14 = max(v12, v14); v12 = t; t = min(v13, v15); v15 = max(v13, v15); v13 = t;
    t = min(v16, v18); v18 = max(v16, v18); v16 = t; t = min(v17, v19); v19 = max(v17, v19); v17 = t;
    t = min(v20, v22); v22 = max(v20, v22); v20 = t; t = min(v21, v23); v23 = max(v21, v23); v21 = t;
    t = min(v1, v2); v2 = max(v1, v2); v1 = t; t = min(v5, v6); v6 = max(v5, v6); v5 = t;
    t = min(v9, v10); v10 = max(v9, v10); v9 = t; t = min(v13, v14); v14 = max(v13, v14); v13 = t;
    t = min(v17, v18); v18 = max(v17, v18); v17 = t; t = min(v21, v22); v22 = max(v21, v22); v21 = t;
    t = min(v0, v4); v4 = max(v0, v4); v0 = t; t = min(v1, v5); v5 = max(v1, v5); v1 = t;
    t = min(v2, v6); v6 = max(v2, v6); v2 = t; t = min(v3, v7); v7 = max(v3, v7); v3 = t;
    t = min(v8, v12); v12 = max(v8, v12); v8 = t; t = min(v9, v13); v13 = max(v9, v13); v9 = t;
    t = min(v10, v14); v14 = max(v10, v14); v10 = t; t = min(v11, v15); v15 = max(v11, v15); v11 = t;
    t = min(v16, v20); v20 = max(v16, v20); v16 = t; t = min(v17, v21); v21 = max(v17, v21); v17 = t;
    t = min(v18, v22); v22 = max(v18, v22); v18 = t; t = min(v19, v23); v23 = max(v19, v23); v19 = t;
    t = min(v2, v4); v4 = max(v2, v4); v2 = t; t = min(v3, v5); v5 = max(v3, v5); v3 = t;
    t = min(v10, v12); v12 = max(v10, v12); v10 = t; t = min(v11, v13); v13 = max(v11, v13); v11 = t;
    t = min(v18, v20); v20 = max(v18, v20); v18 = t; t = min(v19, v21); v21 = max(v19, v21); v19 = t;
    t = min(v1, v2); v2 = max(v1, v2); v1 = t; t = min(v3, v4); v4 = max(v3, v4); v3 = t;
    t = min(v5, v6); v6 = max(v5, v6); v5 = t; t = min(v9, v10); v10 = max(v9, v10); v9 = t;
    t = min(v11, v12); v12 = max(v11, v12); v11 = t; t = min(v13, v14); v14 = max(v13, v14); v13 = t;
    t = min(v17, v18); v18 = max(v17, v18); v17 = t; t = min(v19, v20); v20 = max(v19, v20); v19 = t;
    t = min(v21, v22); v22 = max(v21, v22); v21 = t; t = min(v0, v8); v8 = max(v0, v8); v0 = t;
    t = min(v1, v9); v9 = max(v1, v9); v1 = t; t = min(v2, v10); v10 = max(v2, v10); v2 = t;
    t = min(v3, v11); v11 = max(v3, v11); v3 = t; t = min(v4, v12); v12 = max(v4, v12); v4 = t;
    t = min(v5, v13); v13 = max(v5, v13); v5 = t; t = min(v6, v14); v14 = max(v6, v14); v6 = t;
    v7 = min(v7, v15); t = min(v16, v24); v24 = max(v16, v24); v16 = t;
    t = min(v4, v8); v8 = max(v4, v8); v4 = t; t = min(v5, v9); v9 = max(v5, v9); v5 = t;
    t = min(v6, v10); v10 = max(v6, v10); v6 = t; t = min(v7, v11); v11 = max(v7, v11); v7 = t;
    t = min(v20, v24); v24 = max(v20, v24); v20 = t; t = min(v2, v4); v4 = max(v2, v4); v2 = t;
    t = min(v3, v5); v5 = max(v3, v5); v3 = t; t = min(v6, v8); v8 = max(v6, v8); v6 = t;
    t = min(v7, v9); v9 = max(v7, v9); v7 = t; t = min(v10, v12); v12 = max(v10, v12); v10 = t;
    t = min(v11, v13); v13 = max(v11, v13); v11 = t; t = min(v18, v20); v20 = max(v18, v20); v18 = t;
    t = min(v19, v21); v21 = max(v19, v21); v19 = t; t = min(v22, v24); v24 = max(v22, v24); v22 = t;
    t = min(v1, v2); v2 = max(v1, v2); v1 = t; t = min(v3, v4); v4 = max(v3, v4); v3 = t;
    t = min(v5, v6); v6 = max(v5, v6); v5 = t; t = min(v7, v8); v8 = max(v7, v8); v7 = t;
    t = min(v9, v10); v10 = max(v9, v10); v9 = t; t = min(v11, v12); v12 = max(v11, v12); v11 = t;
    v13 = min(v13, v14); t = min(v17, v18); v18 = max(v17, v18); v17 = t;
    t = min(v19, v20); v20 = max(v19, v20); v19 = t; t = min(v21, v22); v22 = max(v21, v22); v21 = t;
    t = min(v23, v24); v24 = max(v23, v24); v23 = t; v16 = max(v0, v16); v17 = max(v1, v17);
    v18 = max(v2, v18); v19 = max(v3, v19); v20 = max(v4, v20); v21 = max(v5, v21); v6 = min(v6, v22);
    v7 = min(v7, v23); v8 = min(v8, v24); v16 = max(v8, v16); v17 = max(v9, v17); v10 = min(v10, v18);
    v11 = min(v11, v19); v12 = min(v12, v20); v13 = min(v13, v21); v10 = max(v6, v10);
    v11 = max(v7, v11); v12 = min(v12, v16); v13 = min(v13, v17); v12 = max(v10, v12);
    v11 = min(v11, v13); v12 = max(v11, v12);
    mb_y[i] = v12;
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
