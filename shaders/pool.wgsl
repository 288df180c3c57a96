// Max pooling, PyTorch CPU semantics (floor mode): the window is scanned in row-major order
// and an element replaces the running maximum when `v > max || isnan(v)`, starting from −∞ at
// the window's first in-bounds element. So the first maximum wins, and NaN propagates.
// One invocation per output element; linear index = (wid.y * num_workgroups.x + wid.x) * 256 + lid
// (see ops::grid_1d), decomposed as (plane * ho + oy) * wo + ox with plane = n * C + c.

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
    ph: u32,    // max_pool2d only; conf_max_pool2d has no padding
    pw: u32,
    scale: f32, // conf_max_pool2d: c' = max * scale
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

@compute @workgroup_size(256)
fn conf_max_pool2d_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                       @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * 256u + lid;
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

// ---- max_pool2d with −∞ padding -----------------------------------------------------------
@group(0) @binding(0) var<uniform> mp: PoolParams;
@group(0) @binding(1) var<storage, read> mp_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> mp_y: array<f32>;

@compute @workgroup_size(256)
fn max_pool2d_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                  @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * 256u + lid;
    if (i >= mp.total) {
        return;
    }
    let ox = i % mp.wo;
    let oy = (i / mp.wo) % mp.ho;
    let plane = i / (mp.wo * mp.ho);
    // Window [y0, y0 + kh) in padded coordinates, clipped to the image (padding never wins).
    let y0 = i32(oy * mp.sh) - i32(mp.ph);
    let x0 = i32(ox * mp.sw) - i32(mp.pw);
    let ys = u32(max(y0, 0));
    let xs = u32(max(x0, 0));
    let ye = u32(min(y0 + i32(mp.kh), i32(mp.h)));
    let xe = u32(min(x0 + i32(mp.kw), i32(mp.w)));
    let base = plane * mp.h * mp.w;
    var m = neg_inf();
    for (var y = ys; y < ye; y++) {
        let row = base + y * mp.w;
        for (var x = xs; x < xe; x++) {
            let v = mp_x[row + x];
            if (v > m || is_nan(v)) {
                m = v;
            }
        }
    }
    mp_y[i] = m;
}
