//! Elementwise ops (`shaders/elementwise.wgsl`): unary maps (`relu`, `sigmoid`, `softplus`,
//! `greater`, `scale`, `leaky_relu`, `elu`, `tanh`, `gelu`, `abs`, `exp`, `sqrt`, `clamp`),
//! binary ops with numpy broadcasting (`add`, `sub`, `mul`, `div`), `batch_norm` when it
//! could not be folded into a convolution, and `elementwise_chain` (several of the unary and
//! binary ops in one pass, made at load by `graph::passes::fuse_elementwise`).

use super::kernel::uniform_struct;
use super::{grid_1d, numel, Bind, BuildCtx, KernelDef, Op, Shape, Step, Uniform, UniformDecl};
use crate::device::Kernel;
use crate::error::Result;
use std::sync::Arc;

const FAMILY: &str = "elementwise";
// The shared activation functions first (shaders/activation.wgsl).
const WGSL: &str = concat!(
    include_str!("../../shaders/activation.wgsl"),
    include_str!("../../shaders/elementwise.wgsl")
);
/// Invocations per workgroup of every kernel (the shader's `WG_SIZE`).
const WG: u32 = 256;

uniform_struct! {
    struct UnaryParams {
        n: u32,
        a: f32,
        b: f32,
        _pad: u32,
    }
}

uniform_struct! {
    struct BinaryParams {
        n: u32,
        _p0: u32,
        _p1: u32,
        _p2: u32,
        dims: [u32; 4],
        a_strides: [u32; 4],
        b_strides: [u32; 4],
    }
}

uniform_struct! {
    struct AffineParams {
        n: u32,
        channels: u32,
        plane: u32,
        _pad: u32,
    }
}

static UNARY: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "unary_f32",
    uniform: UniformDecl::of::<UnaryParams>(),
    bindings: 3,
    workgroup_size: WG,
};

static BINARY: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "binary_f32",
    uniform: UniformDecl::of::<BinaryParams>(),
    bindings: 4,
    workgroup_size: WG,
};

static CHANNEL_AFFINE: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "channel_affine_f32",
    uniform: UniformDecl::of::<AffineParams>(),
    bindings: 5,
    workgroup_size: WG,
};

uniform_struct! {
    struct ChainParams {
        n: u32,
        _p0: u32,
        _p1: u32,
        _p2: u32,
        dims: [u32; 4],
        strides: [[u32; 4]; CHAIN_MAX_INPUTS],
        args: [[f32; 4]; CHAIN_MAX_STEPS],
    }
}

static ELEMENTWISE_CHAIN: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "elementwise_chain_f32",
    uniform: UniformDecl::of::<ChainParams>(),
    bindings: 2 + CHAIN_MAX_INPUTS as u32,
    workgroup_size: WG,
};

pub(crate) static KERNELS: &[&KernelDef] = &[&UNARY, &BINARY, &CHANNEL_AFFINE, &ELEMENTWISE_CHAIN];

struct Unary {
    kernel: Arc<Kernel>,
    a: f32,
    b: f32,
}

/// `relu`, `sigmoid`, `softplus` (beta, threshold), `greater` (value), `scale` (factor, offset),
/// `leaky_relu` (negative_slope), `elu` (alpha), `tanh`, `gelu` (approximate), `abs`, `exp`,
/// `sqrt`, `clamp` (min, max).
pub fn build_unary(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=1, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let (code, a, b) = unary_code(ctx.node.op.as_str(), &attrs, &|m| ctx.err(m))?;
    attrs.finish(&ctx.node.op)?;
    let kernel = ctx.kernel(&UNARY, &[("UNARY_OP", code as f64)])?;
    Ok(Box::new(Unary { kernel, a, b }))
}

impl Op for Unary {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        Ok(vec![inputs[0].clone()])
    }
    fn flops(&self, inputs: &[Shape], _: &[Shape]) -> u64 {
        numel(&inputs[0]) as u64
    }
    fn encode(&self, inputs: &[Shape], _: &[Shape]) -> Vec<Step> {
        let n = numel(&inputs[0]);
        let params = UnaryParams {
            n: n as u32,
            a: self.a,
            b: self.b,
            _pad: 0,
        };
        vec![Step::Dispatch {
            kernel: self.kernel.clone(),
            uniform: Uniform::of(&params),
            binds: vec![Bind::Input(0), Bind::Output(0)],
            workgroups: grid_1d(n, WG),
        }]
    }
}

/// The unary ops, by JSON name (`unary_f32`'s `UNARY_OP` codes are [`unary_code`]'s).
pub(crate) const UNARY_OPS: &[&str] = &[
    "relu",
    "sigmoid",
    "softplus",
    "greater",
    "scale",
    "leaky_relu",
    "elu",
    "tanh",
    "gelu",
    "abs",
    "exp",
    "sqrt",
    "clamp",
];
/// The binary ops, by JSON name, in `BINARY_OP` code order.
pub(crate) const BINARY_OPS: &[&str] = &["add", "sub", "mul", "div"];

/// `unary_f32`'s `UNARY_OP` code of `op` and its two attributes, read from `attrs`.
fn unary_code(
    op: &str,
    attrs: &super::Attrs,
    err: &dyn Fn(String) -> crate::error::Error,
) -> Result<(u32, f32, f32)> {
    Ok(match op {
        "relu" => (0, 0.0, 0.0),
        "sigmoid" => (1, 0.0, 0.0),
        "softplus" => {
            let beta = attrs.f32("beta", 1.0)?;
            if beta == 0.0 {
                return Err(err("softplus beta must not be 0".into()));
            }
            (2, beta, attrs.f32("threshold", 20.0)?)
        }
        "greater" => (3, attrs.f32("value", 0.0)?, 0.0),
        "scale" => (4, attrs.f32("factor", 1.0)?, attrs.f32("offset", 0.0)?),
        "leaky_relu" => (5, attrs.f32("negative_slope", 0.01)?, 0.0),
        "elu" => (6, attrs.f32("alpha", 1.0)?, 0.0),
        "tanh" => (7, 0.0, 0.0),
        "gelu" => match attrs.choice("approximate", &["none", "tanh"], "none")? {
            "none" => (8, 0.0, 0.0),
            _ => (9, 0.0, 0.0),
        },
        "abs" => (10, 0.0, 0.0),
        "exp" => (11, 0.0, 0.0),
        "sqrt" => (12, 0.0, 0.0),
        "clamp" => {
            let (lo, hi) = (attrs.opt_f32("min")?, attrs.opt_f32("max")?);
            if lo.is_none() && hi.is_none() {
                return Err(err("clamp needs attribute 'min', 'max' or both".into()));
            }
            (
                13,
                lo.unwrap_or(f32::NEG_INFINITY),
                hi.unwrap_or(f32::INFINITY),
            )
        }
        other => return Err(err(format!("'{other}' is not a unary elementwise op"))),
    })
}

struct Binary {
    kernel: Arc<Kernel>,
}

/// `add`, `sub`, `mul`, `div` with numpy broadcasting of size-1 dims; inputs of equal rank ≤ 4.
pub fn build_binary(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(2..=2, 1)?;
    ctx.expect_params(&[], &[])?;
    ctx.attrs().finish(&ctx.node.op)?;
    let code = match ctx.node.op.as_str() {
        "add" => 0,
        "sub" => 1,
        "mul" => 2,
        _ => 3,
    };
    let kernel = ctx.kernel(&BINARY, &[("BINARY_OP", code as f64)])?;
    Ok(Box::new(Binary { kernel }))
}

/// The binary ops' shape rule: numpy broadcasting of size-1 dims, equal ranks 1 to 4.
fn broadcast_shape(a: &Shape, b: &Shape) -> std::result::Result<Shape, String> {
    if a.len() != b.len() || a.is_empty() || a.len() > 4 {
        return Err(format!(
            "operands must have the same rank (1 to 4), got {a:?} and {b:?}"
        ));
    }
    let mut out = Vec::with_capacity(a.len());
    for (i, (&x, &y)) in a.iter().zip(b.iter()).enumerate() {
        out.push(match (x, y) {
            _ if x == y => x,
            (1, _) => y,
            (_, 1) => x,
            _ => return Err(format!("dim {i} does not broadcast: {a:?} and {b:?}")),
        });
    }
    Ok(out)
}

/// Contiguous strides of `shape` padded to rank 4, with 0 where the dim broadcasts.
fn broadcast_strides(shape: &[usize], out: &[usize]) -> [u32; 4] {
    let pad = 4 - shape.len();
    let mut strides = [0u32; 4];
    let mut acc = 1usize;
    for i in (0..shape.len()).rev() {
        strides[pad + i] = if shape[i] == 1 && out[i] != 1 {
            0
        } else {
            acc as u32
        };
        acc *= shape[i];
    }
    strides
}

impl Op for Binary {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        Ok(vec![broadcast_shape(&inputs[0], &inputs[1])?])
    }
    fn flops(&self, _: &[Shape], outputs: &[Shape]) -> u64 {
        numel(&outputs[0]) as u64
    }
    fn encode(&self, inputs: &[Shape], outputs: &[Shape]) -> Vec<Step> {
        let out = &outputs[0];
        let n = numel(out);
        let mut dims = [1u32; 4];
        for (i, &d) in out.iter().enumerate() {
            dims[4 - out.len() + i] = d as u32;
        }
        let params = BinaryParams {
            n: n as u32,
            _p0: 0,
            _p1: 0,
            _p2: 0,
            dims,
            a_strides: broadcast_strides(&inputs[0], out),
            b_strides: broadcast_strides(&inputs[1], out),
        };
        vec![Step::Dispatch {
            kernel: self.kernel.clone(),
            uniform: Uniform::of(&params),
            binds: vec![Bind::Input(0), Bind::Input(1), Bind::Output(0)],
            workgroups: grid_1d(n, WG),
        }]
    }
}

struct ChannelAffine {
    kernel: Arc<Kernel>,
    channels: usize,
    scale: Arc<wgpu::Buffer>,
    shift: Arc<wgpu::Buffer>,
}

/// Inference-mode `batch_norm` on `[N, C, ...]` (normally folded into the preceding conv2d).
pub fn build_batch_norm(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=1, 1)?;
    ctx.expect_params(&["weight", "bias", "running_mean", "running_var"], &[])?;
    let attrs = ctx.attrs();
    let eps = attrs.f32("eps", 1e-5)? as f64;
    attrs.finish("batch_norm")?;
    let (_, gamma) = ctx
        .param("weight")
        .ok_or_else(|| ctx.err("missing weight"))?;
    let c = gamma.data.len();
    let get = |role: &str| -> Result<Vec<f32>> {
        Ok(ctx
            .param_shaped(role, &[Some(c)])?
            .map(|p| p.data.clone())
            .unwrap_or_default())
    };
    let (gamma, beta, mean, var) = (
        get("weight")?,
        get("bias")?,
        get("running_mean")?,
        get("running_var")?,
    );
    let scale: Vec<f32> = (0..c)
        .map(|i| (gamma[i] as f64 / (var[i] as f64 + eps).sqrt()) as f32)
        .collect();
    let shift: Vec<f32> = (0..c)
        .map(|i| (beta[i] as f64 - mean[i] as f64 * scale[i] as f64) as f32)
        .collect();
    Ok(Box::new(ChannelAffine {
        kernel: ctx.kernel(&CHANNEL_AFFINE, &[])?,
        channels: c,
        scale: ctx.upload("scale", &scale)?,
        shift: ctx.upload("shift", &shift)?,
    }))
}

impl Op for ChannelAffine {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        let x = &inputs[0];
        if x.len() < 2 || x[1] != self.channels {
            return Err(format!("input {x:?} must be [N, {}, ...]", self.channels));
        }
        Ok(vec![x.clone()])
    }
    fn flops(&self, inputs: &[Shape], _: &[Shape]) -> u64 {
        2 * numel(&inputs[0]) as u64
    }
    fn encode(&self, inputs: &[Shape], _: &[Shape]) -> Vec<Step> {
        let x = &inputs[0];
        let n = numel(x);
        let plane: usize = x[2..].iter().product();
        let params = AffineParams {
            n: n as u32,
            channels: self.channels as u32,
            plane: plane.max(1) as u32,
            _pad: 0,
        };
        vec![Step::Dispatch {
            kernel: self.kernel.clone(),
            uniform: Uniform::of(&params),
            binds: vec![
                Bind::Input(0),
                Bind::Param(self.scale.clone()),
                Bind::Param(self.shift.clone()),
                Bind::Output(0),
            ],
            workgroups: grid_1d(n, 256),
        }]
    }
}

/// Inputs an `elementwise_chain` reads at most (the kernel's input bindings).
pub(crate) const CHAIN_MAX_INPUTS: usize = 4;
/// Steps an `elementwise_chain` holds at most (the kernel's uniform arrays).
pub(crate) const CHAIN_MAX_STEPS: usize = 8;
/// The kernel's operand reference for the previous step's result (`CHAIN_VALUE`, also the
/// unused right operand of a unary step).
const CHAIN_VALUE: u32 = 255;
/// The kernel's first binary op code (`BINARY_BASE`).
const BINARY_BASE: u32 = 32;

/// One step: op code (unary below [`BINARY_BASE`]), operand references, a unary op's attributes.
struct ChainStep {
    code: u32,
    operands: [u32; 2],
    args: [f32; 2],
}

struct ElementwiseChain {
    kernel: Arc<Kernel>,
    steps: Vec<ChainStep>,
}

/// `elementwise_chain` (made at load by `graph::passes::fuse_elementwise`, never read from a
/// model file: `ops::PASS_OPS`): elementwise ops applied in turn in one pass over the output, the
/// intermediate values never written. Attribute `steps`: 1 to 8 objects
/// `{"op": NAME, "operands": [REF, ...], "attrs": {...}}`, NAME a unary op (one operand, its
/// attributes in `attrs`) or `add`/`sub`/`mul`/`div` (two operands, no attributes); REF is an
/// input index or -1, the previous step's result. The first step reads inputs only, every later
/// one the previous result exactly once. 1 to 4 inputs, broadcast as the binary ops do; the
/// output is the last step's result.
pub fn build_elementwise_chain(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=CHAIN_MAX_INPUTS, 1)?;
    ctx.expect_params(&[], &[])?;
    if let Some(k) = ctx.node.attrs.keys().find(|k| *k != "steps") {
        return Err(ctx.err(format!("unknown attribute '{k}' (known: [\"steps\"])")));
    }
    let list = match ctx.node.attrs.get("steps") {
        Some(serde_json::Value::Array(l)) if (1..=CHAIN_MAX_STEPS).contains(&l.len()) => l,
        other => {
            return Err(ctx.err(format!(
                "attribute 'steps' must be a list of 1 to {CHAIN_MAX_STEPS} steps, got {}",
                other.map_or("nothing".to_string(), |v| v.to_string())
            )))
        }
    };
    let n_in = ctx.node.inputs.len() as i64;
    let empty = serde_json::Map::new();
    let mut steps = Vec::with_capacity(list.len());
    for (s, step) in list.iter().enumerate() {
        let bad = |m: String| ctx.err(format!("step {s} ({step}): {m}"));
        let Some(obj) = step.as_object() else {
            return Err(bad("must be an object".into()));
        };
        if let Some(k) = obj
            .keys()
            .find(|k| !["op", "operands", "attrs"].contains(&k.as_str()))
        {
            return Err(bad(format!("unknown key '{k}'")));
        }
        let op = obj.get("op").and_then(|v| v.as_str()).unwrap_or("");
        let attrs_map = match obj.get("attrs") {
            None => &empty,
            Some(serde_json::Value::Object(m)) => m,
            Some(_) => return Err(bad("'attrs' must be an object".into())),
        };
        let refs: Vec<i64> = obj
            .get("operands")
            .and_then(|v| v.as_array())
            .map(|a| a.iter().map(|r| r.as_i64().unwrap_or(i64::MIN)).collect())
            .unwrap_or_default();
        let (code, args, arity) = if let Some(b) = BINARY_OPS.iter().position(|b| *b == op) {
            if !attrs_map.is_empty() {
                return Err(bad(format!("{op} takes no attributes")));
            }
            (BINARY_BASE + b as u32, [0.0, 0.0], 2)
        } else if UNARY_OPS.contains(&op) {
            let attrs = super::Attrs::new(&ctx.node.name, attrs_map);
            let (code, a, b) = unary_code(op, &attrs, &bad)?;
            attrs.finish(op)?;
            (code, [a, b], 1)
        } else {
            return Err(bad(format!(
                "'{op}' is not an elementwise op (known: {UNARY_OPS:?}, {BINARY_OPS:?})"
            )));
        };
        let chained = refs.iter().filter(|r| **r == -1).count();
        if refs.len() != arity
            || refs.iter().any(|r| *r != -1 && !(0..n_in).contains(r))
            || chained != usize::from(s > 0)
        {
            return Err(bad(format!(
                "'operands' must be {arity} of: input indices 0 .. {} and -1 (the previous step's result), -1 exactly once in every step but the first, never in the first",
                n_in - 1
            )));
        }
        let r = |r: i64| if r < 0 { CHAIN_VALUE } else { r as u32 };
        steps.push(ChainStep {
            code,
            operands: [r(refs[0]), refs.get(1).map_or(CHAIN_VALUE, |x| r(*x))],
            args,
        });
    }
    // The steps are the pipeline's override constants (one pipeline per distinct chain).
    const OP: [&str; CHAIN_MAX_STEPS] = ["OP0", "OP1", "OP2", "OP3", "OP4", "OP5", "OP6", "OP7"];
    const LHS: [&str; CHAIN_MAX_STEPS] = [
        "LHS0", "LHS1", "LHS2", "LHS3", "LHS4", "LHS5", "LHS6", "LHS7",
    ];
    const RHS: [&str; CHAIN_MAX_STEPS] = [
        "RHS0", "RHS1", "RHS2", "RHS3", "RHS4", "RHS5", "RHS6", "RHS7",
    ];
    let mut constants = vec![("NSTEPS", steps.len() as f64)];
    for (s, st) in steps.iter().enumerate() {
        constants.extend([
            (OP[s], st.code as f64),
            (LHS[s], st.operands[0] as f64),
            (RHS[s], st.operands[1] as f64),
        ]);
    }
    Ok(Box::new(ElementwiseChain {
        kernel: ctx.kernel(&ELEMENTWISE_CHAIN, &constants)?,
        steps,
    }))
}

impl Op for ElementwiseChain {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        let mut value: Shape = Vec::new();
        for (s, st) in self.steps.iter().enumerate() {
            let operand = |r: u32| {
                if r == CHAIN_VALUE {
                    &value
                } else {
                    &inputs[r as usize]
                }
            };
            let shape = if st.code >= BINARY_BASE {
                broadcast_shape(operand(st.operands[0]), operand(st.operands[1]))
                    .map_err(|e| format!("step {s}: {e}"))?
            } else {
                operand(st.operands[0]).clone()
            };
            if shape.is_empty() || shape.len() > 4 {
                return Err(format!(
                    "step {s}: operands must have rank 1 to 4, got {shape:?}"
                ));
            }
            value = shape;
        }
        Ok(vec![value])
    }
    fn flops(&self, _: &[Shape], outputs: &[Shape]) -> u64 {
        (numel(&outputs[0]) * self.steps.len()) as u64
    }
    fn encode(&self, inputs: &[Shape], outputs: &[Shape]) -> Vec<Step> {
        let out = &outputs[0];
        let n = numel(out);
        let mut dims = [1u32; 4];
        for (i, &d) in out.iter().enumerate() {
            dims[4 - out.len() + i] = d as u32;
        }
        let mut strides = [[0u32; 4]; CHAIN_MAX_INPUTS];
        for (k, shape) in inputs.iter().enumerate() {
            strides[k] = broadcast_strides(shape, out);
        }
        let mut args = [[0f32; 4]; CHAIN_MAX_STEPS];
        for (s, st) in self.steps.iter().enumerate() {
            args[s] = [st.args[0], st.args[1], 0.0, 0.0];
        }
        let params = ChainParams {
            n: n as u32,
            _p0: 0,
            _p1: 0,
            _p2: 0,
            dims,
            strides,
            args,
        };
        // Unused input bindings repeat input 0 (never read).
        let binds = (0..CHAIN_MAX_INPUTS)
            .map(|k| Bind::Input(if k < inputs.len() { k } else { 0 }))
            .chain([Bind::Output(0)])
            .collect();
        vec![Step::Dispatch {
            kernel: self.kernel.clone(),
            uniform: Uniform::of(&params),
            binds,
            workgroups: grid_1d(n, WG),
        }]
    }
}

#[cfg(test)]
mod tests {
    use crate::exec::Tensor;
    use crate::graph::ParamTensor;
    use crate::ops::numel;
    use crate::testing::{assert_close, assert_refused, run_op, Rng};
    use serde_json::json;

    /// PyTorch's float32 softplus: `x·beta` rounded to f32 as PyTorch computes it (at z = −40 that
    /// rounding alone moves exp(z) by 2e-6 relative), the rest in f64.
    fn softplus_ref(x: f32, beta: f32, threshold: f32) -> f32 {
        let z = (x * beta) as f64;
        if z > threshold as f64 {
            x
        } else {
            (z.exp().ln_1p() / beta as f64) as f32
        }
    }

    fn gelu_ref(x: f64) -> f64 {
        x * 0.5 * (1.0 + libm::erf(x / std::f64::consts::SQRT_2))
    }

    fn gelu_tanh_ref(x: f64) -> f64 {
        let k = (2.0 / std::f64::consts::PI).sqrt();
        0.5 * x * (1.0 + (k * (x + 0.044715 * x * x * x)).tanh())
    }

    /// (op, attrs, input range, f64 reference, relative L2 tolerance).
    type UnaryCase = (
        &'static str,
        serde_json::Value,
        (f32, f32),
        Box<dyn Fn(f64) -> f64>,
        f64,
    );

    fn unary_cases() -> Vec<UnaryCase> {
        let f = |v: f32| v as f64;
        vec![
            (
                "relu",
                json!({}),
                (-4.0, 4.0),
                Box::new(|v: f64| v.max(0.0)),
                1e-6,
            ),
            (
                "sigmoid",
                json!({}),
                (-4.0, 4.0),
                Box::new(|v: f64| 1.0 / (1.0 + (-v).exp())),
                1e-6,
            ),
            (
                "softplus",
                json!({"beta": 10.0, "threshold": 20.0}),
                (-4.0, 4.0),
                Box::new(|v| softplus_ref(v as f32, 10.0, 20.0) as f64),
                1e-6,
            ),
            (
                "softplus",
                json!({}),
                (-4.0, 4.0),
                Box::new(|v| softplus_ref(v as f32, 1.0, 20.0) as f64),
                1e-6,
            ),
            (
                "greater",
                json!({"value": 0.5}),
                (-4.0, 4.0),
                Box::new(|v| if v > 0.5 { 1.0 } else { 0.0 }),
                1e-6,
            ),
            (
                "scale",
                json!({"factor": 0.25, "offset": -1.0}),
                (-4.0, 4.0),
                Box::new(|v| v * 0.25 - 1.0),
                1e-6,
            ),
            (
                "leaky_relu",
                json!({}),
                (-4.0, 4.0),
                Box::new(move |v| if v > 0.0 { v } else { v * f(0.01) }),
                1e-6,
            ),
            (
                "leaky_relu",
                json!({"negative_slope": 0.2}),
                (-4.0, 4.0),
                Box::new(move |v| if v > 0.0 { v } else { v * f(0.2) }),
                1e-6,
            ),
            (
                "elu",
                json!({}),
                (-4.0, 4.0),
                Box::new(|v| if v > 0.0 { v } else { libm::expm1(v) }),
                1e-6,
            ),
            (
                "elu",
                json!({"alpha": 0.5}),
                (-1.0, 1.0),
                Box::new(|v| if v > 0.0 { v } else { 0.5 * libm::expm1(v) }),
                1e-6,
            ),
            ("tanh", json!({}), (-6.0, 6.0), Box::new(libm::tanh), 1e-6),
            (
                "gelu",
                json!({}),
                (-6.0, 6.0),
                Box::new(gelu_ref),
                // Tiny outputs for x near −6 (single elements on the 1×1 shape): the erfc tail's
                // exp(−z²) is good to ~z²·eps relative.
                3e-6,
            ),
            (
                "gelu",
                json!({"approximate": "none"}),
                (-1.5, 1.5),
                Box::new(gelu_ref),
                1e-6,
            ),
            (
                "gelu",
                json!({"approximate": "tanh"}),
                (-6.0, 6.0),
                Box::new(gelu_tanh_ref),
                // x / (1 + exp(-2u)): exp's ~|2u|·eps relative error, |2u| up to 25 here.
                3e-6,
            ),
            ("abs", json!({}), (-4.0, 4.0), Box::new(f64::abs), 1e-6),
            ("exp", json!({}), (-4.0, 4.0), Box::new(f64::exp), 1e-6),
            ("sqrt", json!({}), (0.0, 9.0), Box::new(f64::sqrt), 1e-6),
            (
                "clamp",
                json!({"min": -0.5, "max": 1.25}),
                (-4.0, 4.0),
                Box::new(|v| v.clamp(-0.5, 1.25)),
                1e-6,
            ),
            (
                "clamp",
                json!({"min": 0.0}),
                (-4.0, 4.0),
                Box::new(|v| v.max(0.0)),
                1e-6,
            ),
            (
                "clamp",
                json!({"max": -1.0}),
                (-4.0, 4.0),
                Box::new(|v| v.min(-1.0)),
                1e-6,
            ),
            // min > max: PyTorch's min(max(x, min), max) is max everywhere.
            (
                "clamp",
                json!({"min": 2.0, "max": 1.0}),
                (-4.0, 4.0),
                Box::new(|_| 1.0),
                1e-6,
            ),
        ]
    }

    /// softplus keeps its relative accuracy where the result is tiny: lavapipe's `log` just above
    /// 1 was off by up to 98 % (softplus(-15)) before log1p took the series for small arguments.
    #[test]
    fn softplus_is_accurate_per_element_for_negative_inputs() {
        let n = 1001;
        let xs: Vec<f32> = (0..n)
            .map(|i| -25.0 + 33.0 * i as f32 / (n - 1) as f32)
            .collect();
        let x = Tensor::new(vec![1, 1, 1, n], xs.clone()).unwrap();
        for beta in [1.0f32, 2.0] {
            let got = run_op(
                "softplus",
                json!({"beta": beta}),
                &[],
                std::slice::from_ref(&x),
                1,
            )
            .unwrap();
            for (i, &v) in xs.iter().enumerate() {
                let want = softplus_ref(v, beta, 20.0) as f64;
                let rel = (got[0].data[i] as f64 - want).abs() / want.abs();
                assert!(
                    rel < 5e-6,
                    "softplus({v}, beta {beta}) = {}, want {want} (rel {rel:.2e})",
                    got[0].data[i]
                );
            }
        }
    }

    /// Every unary op against an f64 reference (libm for erf, expm1, tanh), relative L2 1e-6
    /// (gelu: 3e-6), including single elements.
    #[test]
    fn unary_matches_reference() {
        let mut rng = Rng::fresh("unary_matches_reference");
        let shapes: [&[usize]; 4] = [&[2, 3, 7, 13], &[1, 1, 1, 1], &[2, 5, 1, 9], &[1, 13, 3, 1]];
        for (op, attrs, (lo, hi), f, tol) in unary_cases() {
            for shape in shapes {
                let x = Tensor::new(shape.to_vec(), rng.vec(numel(shape), lo, hi)).unwrap();
                let got = run_op(op, attrs.clone(), &[], std::slice::from_ref(&x), 1).unwrap();
                let want = Tensor::new(
                    shape.to_vec(),
                    x.data.iter().map(|&v| f(v as f64) as f32).collect(),
                )
                .unwrap();
                assert_close(&format!("{op} {attrs} {shape:?}"), &got[0], &want, tol);
            }
        }
    }

    fn run_unary(op: &str, attrs: serde_json::Value, xs: &[f32]) -> Vec<f32> {
        let x = Tensor::new(vec![1, 1, 1, xs.len()], xs.to_vec()).unwrap();
        run_op(op, attrs, &[], &[x], 1).unwrap().remove(0).data
    }

    /// Per-element relative error of `got` against `want` (f64), with NaN matching NaN.
    fn check_rel(case: &str, xs: &[f32], got: &[f32], want: impl Fn(f64) -> f64, tol: f64) {
        for (&x, &g) in xs.iter().zip(got) {
            let w = want(x as f64);
            if w.is_nan() {
                assert!(g.is_nan(), "{case}({x}) = {g}, expected NaN");
                continue;
            }
            let err = if w == 0.0 {
                (g as f64).abs()
            } else {
                ((g as f64 - w) / w).abs()
            };
            assert!(
                err <= tol,
                "{case}({x:e}) = {g:e}, expected {w:e} (rel {err:.2e})"
            );
        }
    }

    /// Stable forms: tanh saturates instead of overflowing and keeps its relative accuracy near
    /// 0, elu's expm1 has no cancellation near 0, NaN propagates.
    #[test]
    fn unary_special_values_follow_pytorch() {
        let mut xs: Vec<f32> = vec![
            1e-30, 1e-7, 1e-5, 1e-3, 0.1, 0.3, 0.49, 0.51, 1.0, 3.0, 9.0, 20.0, 44.0, 89.0, 100.0,
            1e4, 1e30,
        ];
        xs.extend(xs.clone().iter().map(|v| -v));
        xs.extend([0.0, f32::INFINITY, f32::NEG_INFINITY, f32::NAN]);
        let got = run_unary("tanh", json!({}), &xs);
        check_rel("tanh", &xs, &got, libm::tanh, 5e-7);
        let neg: Vec<f32> = xs
            .iter()
            .copied()
            .filter(|v| v.is_nan() || *v <= 0.0)
            .collect();
        let got = run_unary("elu", json!({}), &neg);
        check_rel("elu", &neg, &got, libm::expm1, 5e-7);
        let small: Vec<f32> = xs.iter().copied().filter(|v| v.abs() <= 3.0).collect();
        let got = run_unary("gelu", json!({"approximate": "tanh"}), &small);
        check_rel("gelu_tanh", &small, &got, gelu_tanh_ref, 1e-6);
        // Saturated ends of gelu: exactly x above, 0 (not NaN) far below.
        let got = run_unary("gelu", json!({}), &[20.0, 1e30, -20.0, -1e30, f32::NAN]);
        assert_eq!(&got[..2], &[20.0, 1e30]);
        assert!(got[2].abs() < 1e-30 && got[3].abs() < 1e-30, "{got:?}");
        assert!(got[4].is_nan());
        let got = run_unary(
            "clamp",
            json!({"min": 0.0, "max": 1.0}),
            &[f32::NAN, -1.0, 2.0],
        );
        assert!(got[0].is_nan(), "clamp keeps NaN, as PyTorch");
        assert_eq!(&got[1..], &[0.0, 1.0]);
    }

    /// gelu's erf: over a dense sweep, the error it implies in erf (|got − want| / |x/2|) stays
    /// within 2.5e-7 (erf itself ~1e-7 plus the rounding of the f32 product).
    #[test]
    fn gelu_erf_is_accurate() {
        let xs: Vec<f32> = (-8000..=8000).map(|i| i as f32 * 1e-3).collect();
        let got = run_unary("gelu", json!({}), &xs);
        let mut worst = (0.0f64, 0.0f32);
        for (&x, &g) in xs.iter().zip(&got) {
            if x.abs() < 0.05 {
                assert!(
                    (g as f64 - gelu_ref(x as f64)).abs() <= 1e-8,
                    "gelu({x}) = {g}"
                );
                continue;
            }
            let e = (g as f64 - gelu_ref(x as f64)).abs() / (0.5 * x.abs() as f64);
            if e > worst.0 {
                worst = (e, x);
            }
        }
        eprintln!(
            "gelu: worst implied erf error {:.2e} at x = {}",
            worst.0, worst.1
        );
        assert!(
            worst.0 <= 2.5e-7,
            "erf error implied by gelu {:.2e} at x = {}",
            worst.0,
            worst.1
        );
    }

    #[test]
    fn unary_rejects_bad_attributes() {
        let x = Tensor::zeros(vec![1, 1, 2, 2]);
        for (op, attrs, words) in [
            ("clamp", json!({}), &["min", "max"][..]),
            ("clamp", json!({"min": "0"}), &["min"][..]),
            ("gelu", json!({"approximate": "erf"}), &["approximate"][..]),
            (
                "elu",
                json!({"negative_slope": 0.1}),
                &["unknown attribute 'negative_slope'"][..],
            ),
            (
                "tanh",
                json!({"alpha": 1.0}),
                &["unknown attribute 'alpha'"][..],
            ),
        ] {
            assert_refused(op, &attrs, std::slice::from_ref(&x), 1, words);
        }
    }

    #[test]
    fn binary_broadcast_matches_reference() {
        let mut rng = Rng::fresh("binary_broadcast_matches_reference");
        let a = Tensor::new(vec![2, 5, 3, 7], rng.vec(210, -2.0, 2.0)).unwrap();
        let b = Tensor::new(vec![2, 1, 3, 7], rng.vec(42, 0.5, 2.0)).unwrap();
        for (op, f) in [
            ("add", (|x, y| x + y) as fn(f32, f32) -> f32),
            ("sub", |x, y| x - y),
            ("mul", |x, y| x * y),
            ("div", |x, y| x / y),
        ] {
            let got = run_op(op, json!({}), &[], &[a.clone(), b.clone()], 1).unwrap();
            let mut want = Tensor::zeros(vec![2, 5, 3, 7]);
            for n in 0..2 {
                for c in 0..5 {
                    for p in 0..21 {
                        want.data[(n * 5 + c) * 21 + p] =
                            f(a.data[(n * 5 + c) * 21 + p], b.data[n * 21 + p]);
                    }
                }
            }
            assert_close(op, &got[0], &want, 1e-6);
        }
    }

    #[test]
    fn standalone_batch_norm_matches_reference() {
        let mut rng = Rng::fresh("standalone_batch_norm_matches_reference");
        let c = 5;
        let p = |rng: &mut Rng, lo, hi| ParamTensor {
            shape: vec![c],
            data: rng.vec(c, lo, hi),
        };
        let (g, b, m, v) = (
            p(&mut rng, 0.5, 2.0),
            p(&mut rng, -1.0, 1.0),
            p(&mut rng, -1.0, 1.0),
            p(&mut rng, 0.1, 3.0),
        );
        let x = Tensor::new(vec![2, c, 3, 5], rng.vec(2 * c * 15, -3.0, 3.0)).unwrap();
        let got = run_op(
            "batch_norm",
            json!({}),
            &[
                ("weight", g.clone()),
                ("bias", b.clone()),
                ("running_mean", m.clone()),
                ("running_var", v.clone()),
            ],
            &[x.clone()],
            1,
        )
        .unwrap();
        let mut want = x.clone();
        for (i, w) in want.data.iter_mut().enumerate() {
            let ch = (i / 15) % c;
            *w = ((x.data[i] as f64 - m.data[ch] as f64) / (v.data[ch] as f64 + 1e-5).sqrt()
                * g.data[ch] as f64
                + b.data[ch] as f64) as f32;
        }
        assert_close("batch_norm", &got[0], &want, 1e-6);
    }
}
