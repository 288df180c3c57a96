// Activation functions shared by the conv family's shaders (conv, conv_gemm, conv_deep,
// conv_transpose, winograd) and the elementwise shader, prepended to each (`concat!` in their
// modules; WGSL has no includes), so that one fix reaches all.

// log(1 + e) for e >= 0, as PyTorch's log1p. lavapipe's log has an absolute error of about 1e-7
// just above 1 (98 % relative error in softplus(-15); 2e-6 relative for u = 1.07), so e < 1 takes
// the atanh series; for u >= 2 log's relative error is small, with Goldberg's correction.
fn log1p_f32(e: f32) -> f32 {
    if (e < 1.0) {
        // log1p(e) = 2 atanh(s), s = e / (2 + e) <= 1/3: the odd series to s^17 (truncation < 2e-10)
        let s = e / (2.0 + e);
        let s2 = s * s;
        return 2.0 * s * (1.0 + s2 * (0.33333334 + s2 * (0.2 + s2 * (0.14285715 + s2 * (0.11111111
            + s2 * (0.09090909 + s2 * (0.07692308 + s2 * (0.06666667 + s2 * 0.05882353))))))));
    }
    let u = 1.0 + e;
    return log(u) * (e / (u - 1.0));
}

// exp(z) with Cody–Waite range reduction: lavapipe's exp(z) is exp2(z·log2 e) in f32, whose
// rounding of the product costs a relative error of about |z|·1e-7 (2e-6 at z = −20); here
// z = k·ln 2 + r with |r| ≤ ln 2 / 2 and ln 2 split so that k·ln2_hi is exact; ldexp, because
// LLVM folds exp(r)·exp2(k) back into one exp2 of the rounded sum.
fn exp_reduced_f32(z: f32) -> f32 {
    let k = clamp(round(z * 1.442695), -126.0, 127.0);
    let r = (z - k * 0.693145751953125) - k * 1.4286068e-6;
    return ldexp(exp(r), i32(k));
}

// exp(x) - 1 without the cancellation near 0: the Taylor series through x^9 for |x| < 0.5
// (truncation below 3e-10 there), exp(x) - 1 beyond.
fn expm1_f32(x: f32) -> f32 {
    if (abs(x) < 0.5) {
        return x * (1.0 + x * (1.0 / 2.0 + x * (1.0 / 6.0 + x * (1.0 / 24.0 + x * (1.0 / 120.0
            + x * (1.0 / 720.0 + x * (1.0 / 5040.0 + x * (1.0 / 40320.0 + x * (1.0 / 362880.0)))))))));
    }
    return exp(x) - 1.0;
}

// PyTorch softplus: linear above the threshold, log1p(exp(beta x)) / beta below.
fn softplus_f32(x: f32, beta: f32, threshold: f32) -> f32 {
    let z = x * beta;
    if (z > threshold) {
        return x;
    }
    return log1p_f32(exp_reduced_f32(z)) / beta;
}

fn sigmoid_f32(x: f32) -> f32 {
    return 1.0 / (1.0 + exp(-x));
}

// The activation a convolution fuses into its output, by code (the conv modules'
// `conv::activation_code`): 0 none, 1 relu, 2 sigmoid, 3 softplus(beta, threshold),
// 4 elu(alpha = beta), 5 leaky_relu(slope = beta). Shaders pass their `ACT` override, so the
// switch folds to one case when the pipeline is built.
fn activate(v: f32, act: u32, beta: f32, threshold: f32) -> f32 {
    switch act {
        case 1u: { return max(v, 0.0); }
        case 2u: { return sigmoid_f32(v); }
        case 3u: { return softplus_f32(v, beta, threshold); }
        case 4u: { return select(beta * expm1_f32(v), v, v > 0.0); }
        case 5u: { return select(v * beta, v, v > 0.0); }
        default: { return v; }
    }
}
