// Pooling, PyTorch CPU semantics. Max: the window is scanned in row-major order and an element
// replaces the running maximum when `v > max || isnan(v)`, starting from −∞ at the window's
// first in-bounds element. So the first maximum wins, and NaN propagates. Average: the
// in-bounds elements summed row-major in f32, divided by PyTorch's divisor.
// One invocation per output element; linear index = (wid.y * num_workgroups.x + wid.x) * WG_SIZE
// + lid (see ops::grid_1d), decomposed as (plane * ho + oy) * wo + ox with plane = n * C + c.
// `<op>4_f32` (2×2 windows, stride 2, no padding, W % 8 == 0): four consecutive outputs of a row
// per invocation, from two vec4s of each of the two input rows, the same comparisons in the
// same order as the one-output kernel.

// Invocations per workgroup, set by the Rust side (ops::pool::WG).
override WG_SIZE: u32;

struct PoolParams {
    total: u32, // N * C * ho * wo
    h: u32,
    w: u32,
    ho: u32,
    wo: u32,
    kh: u32,
    kw: u32,
    sh: u32,
    sw: u32,
    ph: u32,    // max_pool2d, avg_pool2d; conf_max_pool2d has no padding
    pw: u32,
    scale: f32, // conf_max_pool2d: c' = max * scale
    count_include_pad: u32, // avg_pool2d: divide by the window clipped to the padded input
}

fn neg_inf() -> f32 {
    return bitcast<f32>(0xff800000u);
}

// NaN test on the bits (WGSL has no isnan and may fold `v != v`).
fn is_nan(v: f32) -> bool {
    return (bitcast<u32>(v) & 0x7fffffffu) > 0x7f800000u;
}

// ---- conf_max_pool2d: max-pool c, carry x from the argmax ---------------------------------
@group(0) @binding(0) var<uniform> cp: PoolParams;
@group(0) @binding(1) var<storage, read> cp_x: array<f32>;
@group(0) @binding(2) var<storage, read> cp_c: array<f32>;
@group(0) @binding(3) var<storage, read_write> cp_xo: array<f32>;
@group(0) @binding(4) var<storage, read_write> cp_co: array<f32>;

@compute @workgroup_size(WG_SIZE)
fn conf_max_pool2d_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                       @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= cp.total) {
        return;
    }
    let ox = i % cp.wo;
    let oy = (i / cp.wo) % cp.ho;
    let plane = i / (cp.wo * cp.ho);
    let y0 = oy * cp.sh;
    let x0 = ox * cp.sw;
    let base = plane * cp.h * cp.w;
    var m = neg_inf();
    var best = base + y0 * cp.w + x0;
    for (var ky = 0u; ky < cp.kh; ky++) {
        let row = base + (y0 + ky) * cp.w + x0;
        for (var kx = 0u; kx < cp.kw; kx++) {
            let v = cp_c[row + kx];
            if (v > m || is_nan(v)) {
                m = v;
                best = row + kx;
            }
        }
    }
    cp_xo[i] = cp_x[best];
    cp_co[i] = m * cp.scale;
}

// ---- max_pool2d with −∞ padding and dilation ------------------------------------------------
// Dilation is specialised (1 for most networks, so the loops are the plain unit-stride ones).
override MP_DH: u32 = 1u;
override MP_DW: u32 = 1u;

@group(0) @binding(0) var<uniform> mp: PoolParams;
@group(0) @binding(1) var<storage, read> mp_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> mp_y: array<f32>;

// First tap of a dilated window starting at `start` (padded coordinates) that is not before
// the image, as PyTorch's `while (ih0 < 0) ih0 += dilation`.
fn first_tap(start: i32, dilation: u32) -> u32 {
    if (start >= 0) {
        return u32(start);
    }
    let d = i32(dilation);
    return u32(start + ((-start + d - 1) / d) * d);
}

@compute @workgroup_size(WG_SIZE)
fn max_pool2d_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= mp.total) {
        return;
    }
    let ox = i % mp.wo;
    let oy = (i / mp.wo) % mp.ho;
    let plane = i / (mp.wo * mp.ho);
    // Taps y0, y0 + dh, ... below y0 + (kh - 1) dh + 1, clipped to the image (padding never
    // wins; a window with no tap in the image gives −∞, as PyTorch).
    let y0 = i32(oy * mp.sh) - i32(mp.ph);
    let x0 = i32(ox * mp.sw) - i32(mp.pw);
    let ys = first_tap(y0, MP_DH);
    let xs = first_tap(x0, MP_DW);
    let ye = u32(max(min(y0 + i32((mp.kh - 1u) * MP_DH + 1u), i32(mp.h)), 0));
    let xe = u32(max(min(x0 + i32((mp.kw - 1u) * MP_DW + 1u), i32(mp.w)), 0));
    let base = plane * mp.h * mp.w;
    var m = neg_inf();
    for (var y = ys; y < ye; y += MP_DH) {
        let row = base + y * mp.w;
        for (var x = xs; x < xe; x += MP_DW) {
            let v = mp_x[row + x];
            if (v > m || is_nan(v)) {
                m = v;
            }
        }
    }
    mp_y[i] = m;
}

// ---- avg_pool2d with zero padding ------------------------------------------------------------
@group(0) @binding(0) var<uniform> ap: PoolParams;
@group(0) @binding(1) var<storage, read> ap_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> ap_y: array<f32>;

@compute @workgroup_size(WG_SIZE)
fn avg_pool2d_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= ap.total) {
        return;
    }
    let ox = i % ap.wo;
    let oy = (i / ap.wo) % ap.ho;
    let plane = i / (ap.wo * ap.ho);
    // PyTorch cpu_avg_pool: the window [y0, y1) clipped to the padded input gives the divisor
    // with count_include_pad (ceil_mode windows can reach past the padding); clipped to the
    // image, the elements summed (and the divisor without count_include_pad).
    let y0 = i32(oy * ap.sh) - i32(ap.ph);
    let x0 = i32(ox * ap.sw) - i32(ap.pw);
    let y1 = min(y0 + i32(ap.kh), i32(ap.h + ap.ph));
    let x1 = min(x0 + i32(ap.kw), i32(ap.w + ap.pw));
    let ys = max(y0, 0);
    let xs = max(x0, 0);
    let ye = min(y1, i32(ap.h));
    let xe = min(x1, i32(ap.w));
    if (ys >= ye || xs >= xe) {
        ap_y[i] = 0.0;
        return;
    }
    var divisor = (ye - ys) * (xe - xs);
    if (ap.count_include_pad != 0u) {
        divisor = (y1 - y0) * (x1 - x0);
    }
    let base = plane * ap.h * ap.w;
    var s = 0.0;
    for (var y = ys; y < ye; y++) {
        let row = base + u32(y) * ap.w;
        for (var x = xs; x < xe; x++) {
            s += ap_x[row + u32(x)];
        }
    }
    ap_y[i] = s / f32(divisor);
}

// ---- 2×2 stride-2 windows, four outputs per invocation (total = N * C * ho * wo / 4) ----------
fn is_nan4(v: vec4<f32>) -> vec4<bool> {
    return (bitcast<vec4<u32>>(v) & vec4<u32>(0x7fffffffu)) > vec4<u32>(0x7f800000u);
}

// Where tap t replaces the running maximum m (per output): `v > max || isnan(v)`.
fn wins4(t: vec4<f32>, m: vec4<f32>) -> vec4<bool> {
    return (t > m) | is_nan4(t);
}

// The four windows' taps from the eight inputs a, b of a row: left (even) and right columns.
fn even4(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(a.xz, b.xz);
}

fn odd4(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(a.yw, b.yw);
}

@group(0) @binding(0) var<uniform> cp4: PoolParams;
@group(0) @binding(1) var<storage, read> cp4_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> cp4_c: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read_write> cp4_xo: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read_write> cp4_co: array<vec4<f32>>;

@compute @workgroup_size(WG_SIZE)
fn conf_max_pool2d_x4_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                        @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= cp4.total) {
        return;
    }
    let wo4 = cp4.wo / 4u;
    let w4 = cp4.w / 4u;
    let ox = (i % wo4) * 4u;
    let row = i / wo4;
    let oy = row % cp4.ho;
    let plane = row / cp4.ho;
    // Input columns 2·ox .. 2·ox + 7 of rows 2·oy and 2·oy + 1: vec4s ox / 2 and ox / 2 + 1.
    let r0 = (plane * cp4.h + 2u * oy) * w4 + ox / 2u;
    let r1 = r0 + w4;
    let c0a = cp4_c[r0];
    let c0b = cp4_c[r0 + 1u];
    let c1a = cp4_c[r1];
    let c1b = cp4_c[r1 + 1u];
    let x0a = cp4_x[r0];
    let x0b = cp4_x[r0 + 1u];
    let x1a = cp4_x[r1];
    let x1b = cp4_x[r1 + 1u];
    // Row-major window order, as conf_max_pool2d_f32; the first tap's x when nothing wins.
    var m = vec4<f32>(neg_inf());
    var best = even4(x0a, x0b);
    var t = even4(c0a, c0b);
    var win = wins4(t, m);
    m = select(m, t, win);
    t = odd4(c0a, c0b);
    win = wins4(t, m);
    m = select(m, t, win);
    best = select(best, odd4(x0a, x0b), win);
    t = even4(c1a, c1b);
    win = wins4(t, m);
    m = select(m, t, win);
    best = select(best, even4(x1a, x1b), win);
    t = odd4(c1a, c1b);
    win = wins4(t, m);
    m = select(m, t, win);
    best = select(best, odd4(x1a, x1b), win);
    cp4_xo[i] = best;
    cp4_co[i] = m * cp4.scale;
}

@group(0) @binding(0) var<uniform> mp4: PoolParams;
@group(0) @binding(1) var<storage, read> mp4_x: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> mp4_y: array<vec4<f32>>;

@compute @workgroup_size(WG_SIZE)
fn max_pool2d_x4_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                   @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= mp4.total) {
        return;
    }
    let wo4 = mp4.wo / 4u;
    let w4 = mp4.w / 4u;
    let ox = (i % wo4) * 4u;
    let row = i / wo4;
    let oy = row % mp4.ho;
    let plane = row / mp4.ho;
    let r0 = (plane * mp4.h + 2u * oy) * w4 + ox / 2u;
    let r1 = r0 + w4;
    let a0 = mp4_x[r0];
    let b0 = mp4_x[r0 + 1u];
    let a1 = mp4_x[r1];
    let b1 = mp4_x[r1 + 1u];
    var m = vec4<f32>(neg_inf());
    var t = even4(a0, b0);
    m = select(m, t, wins4(t, m));
    t = odd4(a0, b0);
    m = select(m, t, wins4(t, m));
    t = even4(a1, b1);
    m = select(m, t, wins4(t, m));
    t = odd4(a1, b1);
    m = select(m, t, wins4(t, m));
    mp4_y[i] = m;
}
