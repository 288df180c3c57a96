// Elementwise ops: unary maps, broadcasting binary ops and per-channel affine (batch norm).
// Linear index = (wid.y * num_workgroups.x + wid.x) * 256 + lid (see ops::grid_1d).

// ---- unary ----------------------------------------------------------------------------------
struct UnaryParams {
    n: u32,
    a: f32,   // softplus beta, greater threshold, scale factor
    b: f32,   // softplus threshold, scale offset
    _pad: u32,
}

// Which map: 0 relu, 1 sigmoid, 2 softplus, 3 greater, 4 scale.
override UNARY_OP: u32 = 0u;

@group(0) @binding(0) var<uniform> un: UnaryParams;
@group(0) @binding(1) var<storage, read> un_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> un_y: array<f32>;

// log(1 + e) accurate for small e (Goldberg's correction), as PyTorch's log1p.
fn log1p_f32(e: f32) -> f32 {
    let u = 1.0 + e;
    if (u == 1.0) {
        return e;
    }
    return log(u) * (e / (u - 1.0));
}

// PyTorch softplus: linear above the threshold, log1p(exp(beta x)) / beta below.
fn softplus_f32(x: f32, beta: f32, threshold: f32) -> f32 {
    let z = x * beta;
    if (z > threshold) {
        return x;
    }
    return log1p_f32(exp(z)) / beta;
}

fn sigmoid_f32(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-x));
}

@compute @workgroup_size(256)
fn unary_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * 256u + lid;
    if (i >= un.n) {
        return;
    }
    let x = un_x[i];
    var y: f32;
    switch UNARY_OP {
        case 0u: { y = max(x, 0.0); }
        case 1u: { y = sigmoid_f32(x); }
        case 2u: { y = softplus_f32(x, un.a, un.b); }
        case 3u: { y = select(0.0, 1.0, x > un.a); }
        default: { y = x * un.a + un.b; }
    }
    un_y[i] = y;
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

@compute @workgroup_size(256)
fn binary_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * 256u + lid;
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
    var y: f32;
    switch BINARY_OP {
        case 0u: { y = a + b; }
        case 1u: { y = a - b; }
        case 2u: { y = a * b; }
        default: { y = a / b; }
    }
    bin_y[i] = y;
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

@compute @workgroup_size(256)
fn channel_affine_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                      @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * 256u + lid;
    if (i >= aff.n) {
        return;
    }
    let c = (i / aff.plane) % aff.channels;
    aff_y[i] = aff_x[i] * aff_scale[c] + aff_shift[c];
}
