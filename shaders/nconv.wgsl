// Normalised convolution (Eldesokey et al.): one pass computes both convolutions,
//   den = conv(c, W), num = conv(x * c, W),
//   x' = num / (den + eps) + b[o],  c' = den / sum(W[o, ...]).
//
// Each invocation computes OT (<= 4) output channels for 4 (or, WIDE, 8) consecutive output
// pixels along W, so every loaded input and its product x * c serve OT * 4 (or 8) outputs.
// The pixels are the lanes of vec4 accumulators held in private variables and the output
// channels are unrolled by hand: no accumulator is indexed dynamically, so nothing depends on
// the driver unrolling loops (naga's loop bounding keeps lavapipe from it). With SW = DW = 1
// (SLIDE) the input window slides along the row in registers: one new load per kernel column.
//
// Grid: x, y linear over (oy, xblock) as in ops::grid_1d with WG_SIZE lanes; z = n * otiles +
// tile (uniform per workgroup, so weight loads are uniform too).
// Per accumulator the terms are added in the natural order (ci, ky, kx), in f32.

struct NconvParams {
    c: u32,       // input channels
    h: u32,
    w: u32,
    ho: u32,
    wo: u32,
    xblocks: u32, // ceil(wo / pixels per invocation)
    otiles: u32,  // ceil(o / OT)
    o: u32,       // output channels
    total: u32,   // ho * xblocks invocations per z
    eps: f32,
    _pad0: u32,
    _pad1: u32,
}

// Invocations per workgroup, set by the Rust side (ops::nconv::WG).
override WG_SIZE: u32;
override KH: u32 = 3u;
override KW: u32 = 3u;
override SH: u32 = 1u;
override SW: u32 = 1u;
override PH: u32 = 0u;
override PW: u32 = 0u;
override DH: u32 = 1u;
override DW: u32 = 1u;
// Output channels per invocation, 1 to 4.
override OT: u32 = 1u;
// 8 pixels per invocation instead of 4.
override WIDE: bool = false;
// Slide a register window along the row (requires SW == 1 and DW == 1).
override SLIDE: bool = true;

@group(0) @binding(0) var<uniform> nc: NconvParams;
@group(0) @binding(1) var<storage, read> nc_x: array<f32>;
@group(0) @binding(2) var<storage, read> nc_c: array<f32>;
// Weights regrouped as [otiles, C, KH, KW, OT] (zero-padded past o).
@group(0) @binding(3) var<storage, read> nc_w: array<f32>;
@group(0) @binding(4) var<storage, read> nc_bias: array<f32>;
// Per output channel sum of the weights (the divisor of c').
@group(0) @binding(5) var<storage, read> nc_wsum: array<f32>;
@group(0) @binding(6) var<storage, read_write> nc_xo: array<f32>;
@group(0) @binding(7) var<storage, read_write> nc_co: array<f32>;

// Accumulators: num and den for output channel j of the tile, pixels 0-3 (a) and 4-7 (b).
var<private> n0a: vec4<f32>;
var<private> n0b: vec4<f32>;
var<private> n1a: vec4<f32>;
var<private> n1b: vec4<f32>;
var<private> n2a: vec4<f32>;
var<private> n2b: vec4<f32>;
var<private> n3a: vec4<f32>;
var<private> n3b: vec4<f32>;
var<private> d0a: vec4<f32>;
var<private> d0b: vec4<f32>;
var<private> d1a: vec4<f32>;
var<private> d1b: vec4<f32>;
var<private> d2a: vec4<f32>;
var<private> d2b: vec4<f32>;
var<private> d3a: vec4<f32>;
var<private> d3b: vec4<f32>;

// (c, x * c) at column ix of the row starting at `row`; zero outside the image.
fn tap(row: u32, ix: i32) -> vec2<f32> {
    let inside = ix >= 0 && ix < i32(nc.w);
    let j = row + u32(clamp(ix, 0, i32(nc.w) - 1));
    let cv = nc_c[j];
    let xcv = nc_x[j] * cv;
    return select(vec2<f32>(0.0), vec2<f32>(cv, xcv), inside);
}

// Adds one kernel tap (weights at wi.., one per output channel) for the 4 or 8 pixels.
fn accumulate(wi: u32, ca: vec4<f32>, xa: vec4<f32>, cb: vec4<f32>, xb: vec4<f32>) {
    let w0 = nc_w[wi];
    n0a += xa * w0;
    d0a += ca * w0;
    if (WIDE) {
        n0b += xb * w0;
        d0b += cb * w0;
    }
    if (OT > 1u) {
        let w1 = nc_w[wi + 1u];
        n1a += xa * w1;
        d1a += ca * w1;
        if (WIDE) {
            n1b += xb * w1;
            d1b += cb * w1;
        }
    }
    if (OT > 2u) {
        let w2 = nc_w[wi + 2u];
        n2a += xa * w2;
        d2a += ca * w2;
        if (WIDE) {
            n2b += xb * w2;
            d2b += cb * w2;
        }
    }
    if (OT > 3u) {
        let w3 = nc_w[wi + 3u];
        n3a += xa * w3;
        d3a += ca * w3;
        if (WIDE) {
            n3b += xb * w3;
            d3b += cb * w3;
        }
    }
}

// Writes x' and c' of output channel oc for 4 pixels starting at column ox0.
fn store4(oc: u32, base: u32, ox0: u32, num: vec4<f32>, den: vec4<f32>) {
    if (oc >= nc.o) {
        return;
    }
    let b = nc_bias[oc];
    let s = nc_wsum[oc];
    let xo = num / (den + nc.eps) + b;
    let co = den / s;
    for (var p = 0u; p < 4u; p++) {
        if (ox0 + p < nc.wo) {
            nc_xo[base + ox0 + p] = xo[p];
            nc_co[base + ox0 + p] = co[p];
        }
    }
}

@compute @workgroup_size(WG_SIZE)
fn nconv2d_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= nc.total) {
        return;
    }
    let xb = i % nc.xblocks;
    let oy = i / nc.xblocks;
    let tile = wid.z % nc.otiles;
    let nb = wid.z / nc.otiles;
    let npx = select(4u, 8u, WIDE);
    let ox0 = xb * npx;

    let iy0 = i32(oy * SH) - i32(PH);
    let ix0 = i32(ox0 * SW) - i32(PW);
    for (var ci = 0u; ci < nc.c; ci++) {
        let plane = (nb * nc.c + ci) * nc.h * nc.w;
        for (var ky = 0u; ky < KH; ky++) {
            let iy = iy0 + i32(ky * DH);
            if (iy < 0 || iy >= i32(nc.h)) {
                continue; // a padded row adds nothing
            }
            let row = plane + u32(iy) * nc.w;
            let wrow = ((tile * nc.c + ci) * KH + ky) * KW * OT;
            var ca = vec4<f32>(0.0);
            var xa = vec4<f32>(0.0);
            var cb = vec4<f32>(0.0);
            var xb4 = vec4<f32>(0.0);
            if (SLIDE) {
                // Window one column left of kx = 0; each step shifts in the next column.
                let t0 = tap(row, ix0);
                let t1 = tap(row, ix0 + 1);
                let t2 = tap(row, ix0 + 2);
                ca = vec4<f32>(0.0, t0.x, t1.x, t2.x);
                xa = vec4<f32>(0.0, t0.y, t1.y, t2.y);
                if (WIDE) {
                    let t3 = tap(row, ix0 + 3);
                    let t4 = tap(row, ix0 + 4);
                    let t5 = tap(row, ix0 + 5);
                    let t6 = tap(row, ix0 + 6);
                    cb = vec4<f32>(t3.x, t4.x, t5.x, t6.x);
                    xb4 = vec4<f32>(t3.y, t4.y, t5.y, t6.y);
                }
                for (var kx = 0u; kx < KW; kx++) {
                    let t = tap(row, ix0 + i32(kx + npx - 1u));
                    if (WIDE) {
                        ca = vec4<f32>(ca.yzw, cb.x);
                        xa = vec4<f32>(xa.yzw, xb4.x);
                        cb = vec4<f32>(cb.yzw, t.x);
                        xb4 = vec4<f32>(xb4.yzw, t.y);
                    } else {
                        ca = vec4<f32>(ca.yzw, t.x);
                        xa = vec4<f32>(xa.yzw, t.y);
                    }
                    accumulate(wrow + kx * OT, ca, xa, cb, xb4);
                }
            } else {
                for (var kx = 0u; kx < KW; kx++) {
                    let ix = ix0 + i32(kx * DW);
                    let s = i32(SW);
                    let t0 = tap(row, ix);
                    let t1 = tap(row, ix + s);
                    let t2 = tap(row, ix + 2 * s);
                    let t3 = tap(row, ix + 3 * s);
                    ca = vec4<f32>(t0.x, t1.x, t2.x, t3.x);
                    xa = vec4<f32>(t0.y, t1.y, t2.y, t3.y);
                    if (WIDE) {
                        let t4 = tap(row, ix + 4 * s);
                        let t5 = tap(row, ix + 5 * s);
                        let t6 = tap(row, ix + 6 * s);
                        let t7 = tap(row, ix + 7 * s);
                        cb = vec4<f32>(t4.x, t5.x, t6.x, t7.x);
                        xb4 = vec4<f32>(t4.y, t5.y, t6.y, t7.y);
                    }
                    accumulate(wrow + kx * OT, ca, xa, cb, xb4);
                }
            }
        }
    }

    let oc0 = tile * OT;
    let plane_o = nc.ho * nc.wo;
    let base = (nb * nc.o + oc0) * plane_o + oy * nc.wo;
    store4(oc0, base, ox0, n0a, d0a);
    if (WIDE) {
        store4(oc0, base, ox0 + 4u, n0b, d0b);
    }
    if (OT > 1u) {
        store4(oc0 + 1u, base + plane_o, ox0, n1a, d1a);
        if (WIDE) {
            store4(oc0 + 1u, base + plane_o, ox0 + 4u, n1b, d1b);
        }
    }
    if (OT > 2u) {
        store4(oc0 + 2u, base + 2u * plane_o, ox0, n2a, d2a);
        if (WIDE) {
            store4(oc0 + 2u, base + 2u * plane_o, ox0 + 4u, n2b, d2b);
        }
    }
    if (OT > 3u) {
        store4(oc0 + 3u, base + 3u * plane_o, ox0, n3a, d3a);
        if (WIDE) {
            store4(oc0 + 3u, base + 3u * plane_o, ox0 + 4u, n3b, d3b);
        }
    }
}
