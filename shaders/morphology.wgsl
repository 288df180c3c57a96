// Grey-scale dilation (maximum) and erosion (minimum) over a footprint, OpenCV semantics:
// anchor at the centre, pixels outside the image ignored (a pixel whose footprint lies wholly
// outside gets -inf for dilation, +inf for erosion).
// Per-pixel kernels run on a row grid (ops::morphology::grid_rows): WG_SIZE pixels of one row per
// workgroup, x = wid.x * WG_SIZE + lid, y = wid.y, plane = wid.z. The column kernel runs one
// invocation per column: index = (wid.y * num_workgroups.x + wid.x) * WG_SIZE + lid
// (ops::grid_1d) = plane * w + x.

// Invocations per workgroup, set by the Rust side (ops::morphology::WG).
override WG_SIZE: u32;

// true: dilate (max), false: erode (min).
override MORPH_MAX: bool = true;

struct MorphParams {
    total: u32, // pixels (direct) or columns (cols)
    h: u32,
    w: u32,
    arg: u32,   // direct: number of offsets; cols: radius along H
    rh: u32,    // direct: footprint radius along H
    rw: u32,    // along W
    _p0: u32,
    _p1: u32,
}

fn morph_identity() -> f32 {
    if (MORPH_MAX) {
        return bitcast<f32>(0xff800000u); // -inf
    }
    return bitcast<f32>(0x7f800000u);     // +inf
}

fn morph_op(a: f32, b: f32) -> f32 {
    if (MORPH_MAX) {
        return max(a, b);
    }
    return min(a, b);
}

// ---- direct: any footprint, as a list of (dy, dx) offsets --------------------------------------
@group(0) @binding(0) var<uniform> md: MorphParams;
@group(0) @binding(1) var<storage, read> md_x: array<f32>;
@group(0) @binding(2) var<storage, read> md_offsets: array<vec2<i32>>;
@group(0) @binding(3) var<storage, read_write> md_y: array<f32>;

@compute @workgroup_size(WG_SIZE)
fn morph_direct_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    if (wid.x * WG_SIZE + lid >= md.w) {
        return;
    }
    let x = i32(wid.x * WG_SIZE + lid);
    let y = i32(wid.y);
    let base = wid.z * md.h * md.w;
    let i = base + u32(y) * md.w + u32(x);
    let h = i32(md.h);
    let w = i32(md.w);
    var m = morph_identity();
    let rh = i32(md.rh);
    let rw = i32(md.rw);
    if (y >= rh && y + rh < h && x >= rw && x + rw < w) {
        // Interior: the whole footprint lies in the image.
        for (var k = 0u; k < md.arg; k++) {
            let o = md_offsets[k];
            m = morph_op(m, md_x[u32(i32(i) + o.x * w + o.y)]);
        }
    } else {
        for (var k = 0u; k < md.arg; k++) {
            let o = md_offsets[k];
            let yy = y + o.x;
            let xx = x + o.y;
            if (yy >= 0 && yy < h && xx >= 0 && xx < w) {
                m = morph_op(m, md_x[base + u32(yy * w + xx)]);
            }
        }
    }
    md_y[i] = m;
}

// ---- direct, row spans: footprints whose rows are each one contiguous run (diamond, cross, and
// the row pass of a full rectangle, one run [-r, r]) -------------------------------------------
const MAX_SPANS: u32 = 64u;

struct SpanParams {
    total: u32,
    h: u32,
    w: u32,
    rows: u32,                           // spans in use
    _rh: u32,
    rw: u32,                             // along W
    _p0: u32,
    _p1: u32,
    spans: array<vec4<i32>, MAX_SPANS>,  // (dy, dx0, dx1, 0): the row dy covers dx0..=dx1
}

@group(0) @binding(0) var<uniform> ms: SpanParams;
@group(0) @binding(1) var<storage, read> ms_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> ms_y: array<f32>;

// Each invocation computes 4 consecutive pixels of a row (x0 .. x0 + 3), so a run of length L is
// read once as L + 3 values shared by the 4 outputs instead of 4 L reads (ops::morphology::SPAN_PX).
// Workgroups of WG_SIZE invocations cover 4 WG_SIZE pixels: x0 = (wid.x * WG_SIZE + lid) * 4,
// y = wid.y, plane = wid.z.
@compute @workgroup_size(WG_SIZE)
fn morph_spans_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let x0 = i32((wid.x * WG_SIZE + lid) * 4u);
    let w = i32(ms.w);
    let h = i32(ms.h);
    if (x0 >= w) {
        return;
    }
    let y = i32(wid.y);
    let base = i32(wid.z * ms.h * ms.w);
    let id = morph_identity();
    var m0 = id;
    var m1 = id;
    var m2 = id;
    var m3 = id;
    let inside = x0 >= i32(ms.rw) && x0 + 3 + i32(ms.rw) < w;
    for (var k = 0u; k < ms.rows; k++) {
        let s = ms.spans[k];
        let yy = y + s.x;
        if (yy < 0 || yy >= h) {
            continue;
        }
        let row = base + yy * w + x0 + s.y; // position of j = 0
        let len = s.z - s.y;                // output p reads j in [p, p + len]
        for (var j = 0; j <= len + 3; j++) {
            var v: f32;
            if (inside) {
                v = ms_x[u32(row + j)];
            } else {
                let xx = x0 + s.y + j;
                v = select(id, ms_x[u32(row + j - xx + clamp(xx, 0, w - 1))], xx >= 0 && xx < w);
            }
            if (j <= len) {
                m0 = morph_op(m0, v);
            }
            if (j >= 1 && j <= len + 1) {
                m1 = morph_op(m1, v);
            }
            if (j >= 2 && j <= len + 2) {
                m2 = morph_op(m2, v);
            }
            if (j >= 3) {
                m3 = morph_op(m3, v);
            }
        }
    }
    let o = u32(base + y * w + x0);
    ms_y[o] = m0;
    if (x0 + 1 < w) {
        ms_y[o + 1u] = m1;
    }
    if (x0 + 2 < w) {
        ms_y[o + 2u] = m2;
    }
    if (x0 + 3 < w) {
        ms_y[o + 3u] = m3;
    }
}

// ---- separable full rectangle, column pass in place. [-r, r] is done as the window [0, r] and
// then [-r, 0] (clipped windows compose, so this is exact). A window [0, L) is grown 4-fold per
// walk: with v covering [y, y + p), one top-to-bottom walk v[y] = op(v[y], v[y + o1], v[y + o2],
// v[y + o3]) (offsets at most p apart, the last at most L - p) makes it cover [y, y + p + o3);
// each row reads itself and rows below, not yet overwritten in this walk. [-r, 0] likewise with
// bottom-to-top walks. One invocation per column. ----------------------------------------------
@group(0) @binding(0) var<uniform> mc: MorphParams;
@group(0) @binding(1) var<storage, read_write> mc_y: array<f32>;

@compute @workgroup_size(WG_SIZE)
fn morph_cols_inplace_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                          @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= mc.total) {
        return;
    }
    let x = i % mc.w;
    let col = (i / mc.w) * mc.h * mc.w + x;
    let w = mc.w;
    let h = mc.h;
    let len = mc.arg + 1u; // window length r + 1 each way
    // Downwards: v[y] covers [y, y + p) (max over what lies in the image).
    for (var p = 1u; p < len;) {
        let o1 = min(p, len - p);
        let o2 = min(2u * p, len - p);
        let o3 = min(3u * p, len - p);
        for (var y = 0u; y < h; y++) {
            let idx = col + y * w;
            var m = mc_y[idx];
            if (y + o3 < h) {
                m = morph_op(morph_op(m, mc_y[idx + o1 * w]), morph_op(mc_y[idx + o2 * w], mc_y[idx + o3 * w]));
            } else {
                if (y + o1 < h) {
                    m = morph_op(m, mc_y[idx + o1 * w]);
                }
                if (y + o2 < h) {
                    m = morph_op(m, mc_y[idx + o2 * w]);
                }
            }
            mc_y[idx] = m;
        }
        p += o3;
    }
    // Upwards: v[y] covers (y - p, y].
    for (var p = 1u; p < len;) {
        let o1 = min(p, len - p);
        let o2 = min(2u * p, len - p);
        let o3 = min(3u * p, len - p);
        for (var y = h; y > 0u; y--) {
            let yy = y - 1u;
            let idx = col + yy * w;
            var m = mc_y[idx];
            if (yy >= o3) {
                m = morph_op(morph_op(m, mc_y[idx - o1 * w]), morph_op(mc_y[idx - o2 * w], mc_y[idx - o3 * w]));
            } else {
                if (yy >= o1) {
                    m = morph_op(m, mc_y[idx - o1 * w]);
                }
                if (yy >= o2) {
                    m = morph_op(m, mc_y[idx - o2 * w]);
                }
            }
            mc_y[idx] = m;
        }
        p += o3;
    }
}

// ---- four-wide variants (16-byte loads and stores), used when W % 4 == 0 so that every row
// starts on a vec4 boundary (ops::morphology picks them) --------------------------------------

fn morph_identity4() -> vec4<f32> {
    return vec4<f32>(morph_identity());
}

fn morph_op4(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    if (MORPH_MAX) {
        return max(a, b);
    }
    return min(a, b);
}

@group(0) @binding(1) var<storage, read> ms4_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> ms4_y: array<vec4<f32>>;

// Output pixel p of the 4 at x0 (p = 0..3, the components of one vec4) takes the element at
// x0 + dx0 + j of a run iff p <= j <= p + (dx1 - dx0).
fn morph_span_take(m: vec4<f32>, v: f32, j: i32, len: i32) -> vec4<f32> {
    let p = vec4<i32>(0, 1, 2, 3);
    let jv = vec4<i32>(j);
    return select(m, morph_op4(m, vec4<f32>(v)), (jv >= p) & (jv <= p + vec4<i32>(len)));
}

// The vec4 q of a row, the identity outside it (with W % 4 == 0 a vec4 lies wholly inside or
// outside the row).
fn morph_load4(row: i32, q: i32, w4: i32) -> vec4<f32> {
    return select(morph_identity4(), ms4_x[u32(row + clamp(q, 0, w4 - 1))], q >= 0 && q < w4);
}

// The 4 elements of v, at j .. j + 3 of the run, into the outputs whose window holds them.
fn morph_take4(m: vec4<f32>, v: vec4<f32>, j: i32, len: i32) -> vec4<f32> {
    var r = morph_span_take(m, v.x, j, len);
    r = morph_span_take(r, v.y, j + 1, len);
    r = morph_span_take(r, v.z, j + 2, len);
    return morph_span_take(r, v.w, j + 3, len);
}

// As morph_spans_f32, 4 pixels of a row per invocation, but each run is read as the aligned
// vec4s that cover it (out-of-image vec4s are the identity: with W % 4 == 0 a vec4 lies wholly
// inside or outside the row), so a run of length L costs about L / 4 + 2 loads instead of L + 3.
@compute @workgroup_size(WG_SIZE)
fn morph_spans_x4_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) lid: u32) {
    let q0 = i32(wid.x * WG_SIZE + lid); // vec4 index in the row: pixels 4 q0 .. 4 q0 + 3
    let w4 = i32(ms.w / 4u);
    let h = i32(ms.h);
    if (q0 >= w4) {
        return;
    }
    let y = i32(wid.y);
    let base4 = i32(wid.z * ms.h) * w4;
    let id = morph_identity4();
    var m = id;
    for (var k = 0u; k < ms.rows; k++) {
        let s = ms.spans[k];
        let yy = y + s.x;
        if (yy < 0 || yy >= h) {
            continue;
        }
        let row = base4 + yy * w4;
        let len = s.z - s.y;
        let shift = s.y & 3;              // position of j = 0 in the first vec4
        let qa = q0 + (s.y >> 2);         // floor((4 q0 + dx0) / 4)
        let qb = q0 + ((s.z + 3) >> 2);   // the vec4 holding 4 q0 + 3 + dx1
        // The vec4s whose 4 elements all lie in every output's run (3 <= j, j + 3 <= len) fold
        // into one shared value at 3 operations per vec4; the vec4s at the two ends go element by
        // element. Three loops with uniform bounds rather than a branch, which llvmpipe would run
        // both sides of.
        let mid_lo = qa + (shift + 6) / 4;              // first q with j >= 3
        let mid_hi = qa + (len - 3 + shift + 4) / 4 - 1; // last q with j + 3 <= len
        var c = morph_identity();
        for (var q = qa; q < min(mid_lo, qb + 1); q++) {
            m = morph_take4(m, morph_load4(row, q, w4), (q - qa) * 4 - shift, len);
        }
        for (var q = mid_lo; q <= mid_hi; q++) {
            let v = morph_load4(row, q, w4);
            c = morph_op(c, morph_op(morph_op(v.x, v.y), morph_op(v.z, v.w)));
        }
        for (var q = max(mid_hi + 1, mid_lo); q <= qb; q++) {
            m = morph_take4(m, morph_load4(row, q, w4), (q - qa) * 4 - shift, len);
        }
        m = morph_op4(m, vec4<f32>(c));
    }
    ms4_y[u32(base4 + y * w4 + q0)] = m;
}

@group(0) @binding(1) var<storage, read_write> mc4_y: array<vec4<f32>>;

// As morph_cols_inplace_f32 on 4 adjacent columns per invocation (one vec4 per row); mc.total
// counts groups of 4 columns.
@compute @workgroup_size(WG_SIZE)
fn morph_cols_inplace_x4_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                           @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= mc.total) {
        return;
    }
    let w = mc.w / 4u;
    let h = mc.h;
    let col = (i / w) * h * w + i % w;
    let len = mc.arg + 1u;
    for (var p = 1u; p < len;) {
        let o1 = min(p, len - p);
        let o2 = min(2u * p, len - p);
        let o3 = min(3u * p, len - p);
        for (var y = 0u; y < h; y++) {
            let idx = col + y * w;
            var m = mc4_y[idx];
            if (y + o3 < h) {
                m = morph_op4(morph_op4(m, mc4_y[idx + o1 * w]), morph_op4(mc4_y[idx + o2 * w], mc4_y[idx + o3 * w]));
            } else {
                if (y + o1 < h) {
                    m = morph_op4(m, mc4_y[idx + o1 * w]);
                }
                if (y + o2 < h) {
                    m = morph_op4(m, mc4_y[idx + o2 * w]);
                }
            }
            mc4_y[idx] = m;
        }
        p += o3;
    }
    for (var p = 1u; p < len;) {
        let o1 = min(p, len - p);
        let o2 = min(2u * p, len - p);
        let o3 = min(3u * p, len - p);
        for (var y = h; y > 0u; y--) {
            let yy = y - 1u;
            let idx = col + yy * w;
            var m = mc4_y[idx];
            if (yy >= o3) {
                m = morph_op4(morph_op4(m, mc4_y[idx - o1 * w]), morph_op4(mc4_y[idx - o2 * w], mc4_y[idx - o3 * w]));
            } else {
                if (yy >= o1) {
                    m = morph_op4(m, mc4_y[idx - o1 * w]);
                }
                if (yy >= o2) {
                    m = morph_op4(m, mc4_y[idx - o2 * w]);
                }
            }
            mc4_y[idx] = m;
        }
        p += o3;
    }
}
