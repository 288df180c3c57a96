// Elementwise ops: unary maps, broadcasting binary ops, per-channel affine (batch norm) and chains
// of unary and binary maps in one pass (elementwise_chain_f32).
// Linear index = (wid.y * num_workgroups.x + wid.x) * WG_SIZE + lid (see ops::grid_1d).

// Invocations per workgroup, set by the Rust side (ops::elementwise::WG).
override WG_SIZE: u32;

// ---- unary ----------------------------------------------------------------------------------
struct UnaryParams {
    n: u32,
    a: f32,   // softplus beta, greater threshold, scale factor, leaky_relu slope, elu alpha, clamp min
    b: f32,   // softplus threshold, scale offset, clamp max
    _pad: u32,
}

// Which map: 0 relu, 1 sigmoid, 2 softplus, 3 greater, 4 scale, 5 leaky_relu, 6 elu, 7 tanh,
// 8 gelu (erf), 9 gelu (tanh approximation), 10 abs, 11 exp, 12 sqrt, 13 clamp.
override UNARY_OP: u32 = 0u;

@group(0) @binding(0) var<uniform> un: UnaryParams;
@group(0) @binding(1) var<storage, read> un_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> un_y: array<f32>;

// log1p_f32, exp_reduced_f32, expm1_f32, softplus_f32, sigmoid_f32: shaders/activation.wgsl (prepended).

// tanh from expm1 of -2|x| (which never overflows): tanh|x| = -e / (2 + e), e = expm1(-2|x|).
fn tanh_f32(x: f32) -> f32 {
    let e = expm1_f32(-2.0 * abs(x));
    let t = -e / (2.0 + e);
    return select(t, -t, x < 0.0);
}

// erf pieces after FreeBSD's s_erff.c (Sun fdlibm: "Permission to use, copy, modify, and
// distribute this software is freely granted, provided that this notice is preserved"), with its
// coefficients; errors below 1 ulp there, about 1e-7 absolute here with lavapipe's exp.

// erf(z) = z + z·P(z²)/Q(z²) for |z| < 0.84375.
fn erf_small_f32(z: f32) -> f32 {
    let s = z * z;
    let p = 1.2837916613e-01 + s * (-3.2504209876e-01 + s * (-2.8481749818e-02
        + s * (-5.7702702470e-03 + s * -2.3763017452e-05)));
    let q = 1.0 + s * (3.9791721106e-01 + s * (6.5022252500e-02 + s * (5.0813062117e-03
        + s * (1.3249473704e-04 + s * -3.9602282413e-06))));
    return z + z * (p / q);
}

const ERF_ERX: f32 = 8.4506291151e-01;

// erf(a) - ERF_ERX = P(a - 1)/Q(a - 1) for 0.84375 <= a < 1.25.
fn erf_mid_f32(a: f32) -> f32 {
    let s = a - 1.0;
    let p = -2.3621185683e-03 + s * (4.1485610604e-01 + s * (-3.7220788002e-01
        + s * (3.1834661961e-01 + s * (-1.1089469492e-01 + s * (3.5478305072e-02
        + s * -2.1663755178e-03)))));
    let q = 1.0 + s * (1.0642088205e-01 + s * (5.4039794207e-01 + s * (7.1828655899e-02
        + s * (1.2617121637e-01 + s * (1.3637083583e-02 + s * 1.1984500103e-02)))));
    return p / q;
}

// erfc(a) for 1.25 <= a < 10 (the caller saturates beyond).
fn erfc_tail_f32(a: f32) -> f32 {
    let s = 1.0 / (a * a);
    var r: f32;
    var big_s: f32;
    if (a < 1.0 / 0.35) {
        r = -9.8649440333e-03 + s * (-6.9385856390e-01 + s * (-1.0558626175e+01
            + s * (-6.2375331879e+01 + s * (-1.6239666748e+02 + s * (-1.8460508728e+02
            + s * (-8.1287437439e+01 + s * -9.8143291473e+00))))));
        big_s = 1.0 + s * (1.9651271820e+01 + s * (1.3765776062e+02 + s * (4.3456588745e+02
            + s * (6.4538726807e+02 + s * (4.2900814819e+02 + s * (1.0863500214e+02
            + s * (6.5702495575e+00 + s * -6.0424413532e-02)))))));
    } else {
        r = -9.8649431020e-03 + s * (-7.9928326607e-01 + s * (-1.7757955551e+01
            + s * (-1.6063638306e+02 + s * (-6.3756646729e+02 + s * (-1.0250950928e+03
            + s * -4.8351919556e+02)))));
        big_s = 1.0 + s * (3.0338060379e+01 + s * (3.2579251099e+02 + s * (1.5367296143e+03
            + s * (3.1998581543e+03 + s * (2.5530502930e+03 + s * (4.7452853394e+02
            + s * -2.2440952301e+01))))));
    }
    // z: a with its low 13 mantissa bits cleared, so that z·z is exact.
    let z = bitcast<f32>(bitcast<u32>(a) & 0xffffe000u);
    return exp(-z * z - 0.5625) * exp((z - a) * (z + a) + r / big_s) / a;
}

// PyTorch gelu(approximate="none"): h (1 + erf(x / sqrt 2)), h = x/2, with 1 + erf of a
// negative argument as erfc (no cancellation) and h + h·erf near 0 (no rounding of 1 + erf).
fn gelu_f32(x: f32) -> f32 {
    let h = 0.5 * x;
    let z = x * 0.7071067811865476;
    let a = abs(z);
    if (a < 0.84375) {
        return h + h * erf_small_f32(z);
    }
    if (a < 1.25) {
        let pq = erf_mid_f32(a);
        return h * select((1.0 - ERF_ERX) - pq, (1.0 + ERF_ERX) + pq, z > 0.0);
    }
    if (a >= 10.0) {
        return select(0.0 * x, x, z > 0.0); // erfc(10) < 3e-45
    }
    let c = erfc_tail_f32(a);
    return h * select(c, 2.0 - c, z > 0.0);
}

// PyTorch gelu(approximate="tanh"): x/2 (1 + tanh(u)), u = sqrt(2/pi) (x + 0.044715 x^3),
// written as x sigmoid(2u) = x / (1 + exp(-2u)) so that it neither cancels nor overflows.
fn gelu_tanh_f32(x: f32) -> f32 {
    let u = 0.7978845608028654 * (x + 0.044715 * x * x * x);
    return x / (1.0 + exp(-2.0 * u));
}

// Unary map `code` (UNARY_OP's codes) of x with attributes a, b; a constant code folds to one
// case.
fn unary_map(code: u32, x: f32, a: f32, b: f32) -> f32 {
    switch code {
        case 0u: { return max(x, 0.0); }
        case 1u: { return sigmoid_f32(x); }
        case 2u: { return softplus_f32(x, a, b); }
        case 3u: { return select(0.0, 1.0, x > a); }
        case 4u: { return x * a + b; }
        case 5u: { return select(x * a, x, x > 0.0); }
        case 6u: { return select(a * expm1_f32(x), x, x > 0.0); }
        case 7u: { return tanh_f32(x); }
        case 8u: { return gelu_f32(x); }
        case 9u: { return gelu_tanh_f32(x); }
        case 10u: { return abs(x); }
        case 11u: { return exp(x); }
        case 12u: { return sqrt(x); }
        default: {
            // clamp: comparisons leave NaN as it is; min > max gives max everywhere (PyTorch).
            let y = select(x, a, x < a);
            return select(y, b, y > b);
        }
    }
}

@compute @workgroup_size(WG_SIZE)
fn unary_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= un.n) {
        return;
    }
    un_y[i] = unary_map(UNARY_OP, un_x[i], un.a, un.b);
}

// ---- binary with broadcasting ---------------------------------------------------------------
struct BinaryParams {
    n: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
    dims: vec4<u32>,      // output shape, rank padded to 4 at the front
    a_strides: vec4<u32>, // 0 where a broadcasts
    b_strides: vec4<u32>,
}

// 0 add, 1 sub, 2 mul, 3 div.
override BINARY_OP: u32 = 0u;

@group(0) @binding(0) var<uniform> bin: BinaryParams;
@group(0) @binding(1) var<storage, read> bin_a: array<f32>;
@group(0) @binding(2) var<storage, read> bin_b: array<f32>;
@group(0) @binding(3) var<storage, read_write> bin_y: array<f32>;

@compute @workgroup_size(WG_SIZE)
fn binary_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= bin.n) {
        return;
    }
    let d = bin.dims;
    let i3 = i % d.w;
    let i2 = (i / d.w) % d.z;
    let i1 = (i / (d.w * d.z)) % d.y;
    let i0 = i / (d.w * d.z * d.y);
    let idx = vec4<u32>(i0, i1, i2, i3);
    let a = bin_a[dot(idx, bin.a_strides)];
    let b = bin_b[dot(idx, bin.b_strides)];
    bin_y[i] = binary_map(BINARY_OP, a, b);
}

// Binary op `code` (BINARY_OP's codes).
fn binary_map(code: u32, a: f32, b: f32) -> f32 {
    switch code {
        case 0u: { return a + b; }
        case 1u: { return a - b; }
        case 2u: { return a * b; }
        default: { return a / b; }
    }
}

// Coordinates of output element i in `dims` (rank padded to 4 at the front).
fn coords4(i: u32, d: vec4<u32>) -> vec4<u32> {
    return vec4<u32>(i / (d.w * d.z * d.y), (i / (d.w * d.z)) % d.y, (i / d.w) % d.z, i % d.w);
}

// ---- per-channel affine: y = x * scale[c] + shift[c] (batch norm not folded into a conv) ------
struct AffineParams {
    n: u32,
    channels: u32,
    plane: u32, // H * W
    _pad: u32,
}

@group(0) @binding(0) var<uniform> aff: AffineParams;
@group(0) @binding(1) var<storage, read> aff_x: array<f32>;
@group(0) @binding(2) var<storage, read> aff_scale: array<f32>;
@group(0) @binding(3) var<storage, read> aff_shift: array<f32>;
@group(0) @binding(4) var<storage, read_write> aff_y: array<f32>;

@compute @workgroup_size(WG_SIZE)
fn channel_affine_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                      @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= aff.n) {
        return;
    }
    let c = (i / aff.plane) % aff.channels;
    aff_y[i] = aff_x[i] * aff_scale[c] + aff_shift[c];
}

// ---- elementwise chains (graph::passes::fuse_elementwise) -----------------------------------
// One pass over the output for a chain of unary and binary maps, the intermediate values kept
// in a register: step s applies op OPs to operands LHSs (and RHSs for a binary op), each an
// input (0 .. 3, read at the output element's broadcast index) or CHAIN_VALUE (the previous
// step's result). Codes below BINARY_BASE are unary_map's, from BINARY_BASE on binary_map's;
// args[s] holds a unary step's attributes a, b. The steps are override constants, so each
// chain's pipeline folds to its own ops (a switch on a uniform value would run every case on
// lavapipe, which does not know the value is the same in all lanes).
struct ChainParams {
    n: u32,
    _p0: u32,
    _p1: u32,
    _p2: u32,
    dims: vec4<u32>,                 // output shape, rank padded to 4 at the front
    strides: array<vec4<u32>, 4>,    // per input, 0 where it broadcasts
    args: array<vec4<f32>, 8>,
}

const CHAIN_VALUE: u32 = 255u;
const BINARY_BASE: u32 = 32u;

override NSTEPS: u32 = 1u;
override OP0: u32 = 0u;
override OP1: u32 = 0u;
override OP2: u32 = 0u;
override OP3: u32 = 0u;
override OP4: u32 = 0u;
override OP5: u32 = 0u;
override OP6: u32 = 0u;
override OP7: u32 = 0u;
override LHS0: u32 = 0u;
override LHS1: u32 = 255u;
override LHS2: u32 = 255u;
override LHS3: u32 = 255u;
override LHS4: u32 = 255u;
override LHS5: u32 = 255u;
override LHS6: u32 = 255u;
override LHS7: u32 = 255u;
override RHS0: u32 = 255u;
override RHS1: u32 = 255u;
override RHS2: u32 = 255u;
override RHS3: u32 = 255u;
override RHS4: u32 = 255u;
override RHS5: u32 = 255u;
override RHS6: u32 = 255u;
override RHS7: u32 = 255u;

@group(0) @binding(0) var<uniform> ch: ChainParams;
@group(0) @binding(1) var<storage, read> ch_x0: array<f32>;
@group(0) @binding(2) var<storage, read> ch_x1: array<f32>;
@group(0) @binding(3) var<storage, read> ch_x2: array<f32>;
@group(0) @binding(4) var<storage, read> ch_x3: array<f32>;
@group(0) @binding(5) var<storage, read_write> ch_y: array<f32>;

fn chain_operand(r: u32, idx: vec4<u32>, v: f32) -> f32 {
    switch r {
        case 0u: { return ch_x0[dot(idx, ch.strides[0])]; }
        case 1u: { return ch_x1[dot(idx, ch.strides[1])]; }
        case 2u: { return ch_x2[dot(idx, ch.strides[2])]; }
        case 3u: { return ch_x3[dot(idx, ch.strides[3])]; }
        default: { return v; }
    }
}

// Step s (all arguments constant after inlining but v and idx).
fn chain_step(s: u32, op: u32, lhs: u32, rhs: u32, idx: vec4<u32>, v: f32) -> f32 {
    let a = chain_operand(lhs, idx, v);
    if (op < BINARY_BASE) {
        return unary_map(op, a, ch.args[s].x, ch.args[s].y);
    }
    return binary_map(op - BINARY_BASE, a, chain_operand(rhs, idx, v));
}

@compute @workgroup_size(WG_SIZE)
fn elementwise_chain_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                         @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= ch.n) {
        return;
    }
    let idx = coords4(i, ch.dims);
    var v = chain_step(0u, OP0, LHS0, RHS0, idx, 0.0);
    if (NSTEPS > 1u) { v = chain_step(1u, OP1, LHS1, RHS1, idx, v); }
    if (NSTEPS > 2u) { v = chain_step(2u, OP2, LHS2, RHS2, idx, v); }
    if (NSTEPS > 3u) { v = chain_step(3u, OP3, LHS3, RHS3, idx, v); }
    if (NSTEPS > 4u) { v = chain_step(4u, OP4, LHS4, RHS4, idx, v); }
    if (NSTEPS > 5u) { v = chain_step(5u, OP5, LHS5, RHS5, idx, v); }
    if (NSTEPS > 6u) { v = chain_step(6u, OP6, LHS6, RHS6, idx, v); }
    if (NSTEPS > 7u) { v = chain_step(7u, OP7, LHS7, RHS7, idx, v); }
    ch_y[i] = v;
}
