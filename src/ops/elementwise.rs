//! Elementwise ops (`shaders/elementwise.wgsl`): unary maps (`relu`, `sigmoid`, `softplus`,
//! `greater`, `scale`), binary ops with numpy broadcasting (`add`, `sub`, `mul`, `div`) and
//! `batch_norm` when it could not be folded into a convolution.

use super::{fbits, grid_1d, numel, Bind, BuildCtx, Op, Shape, Step};
use crate::device::Kernel;
use crate::error::Result;
use std::sync::Arc;

const FAMILY: &str = "elementwise";
const WGSL: &str = include_str!("../../shaders/elementwise.wgsl");

struct Unary {
    kernel: Arc<Kernel>,
    a: f32,
    b: f32,
}

/// `relu`, `sigmoid`, `softplus` (beta, threshold), `greater` (value), `scale` (factor, offset).
pub fn build_unary(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=1, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let (code, a, b) = match ctx.node.op.as_str() {
        "relu" => (0, 0.0, 0.0),
        "sigmoid" => (1, 0.0, 0.0),
        "softplus" => {
            let beta = attrs.f32("beta", 1.0)?;
            if beta == 0.0 {
                return Err(ctx.err("softplus beta must not be 0"));
            }
            (2, beta, attrs.f32("threshold", 20.0)?)
        }
        "greater" => (3, attrs.f32("value", 0.0)?, 0.0),
        _ => (4, attrs.f32("factor", 1.0)?, attrs.f32("offset", 0.0)?),
    };
    attrs.finish(&ctx.node.op)?;
    let kernel = ctx.kernel(FAMILY, WGSL, "unary_f32", &[("UNARY_OP", code as f64)])?;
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
        vec![Step::Dispatch {
            kernel: self.kernel.clone(),
            uniform: vec![n as u32, fbits(self.a), fbits(self.b), 0],
            binds: vec![Bind::Input(0), Bind::Output(0)],
            workgroups: grid_1d(n, 256),
        }]
    }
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
    let kernel = ctx.kernel(FAMILY, WGSL, "binary_f32", &[("BINARY_OP", code as f64)])?;
    Ok(Box::new(Binary { kernel }))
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
        let (a, b) = (&inputs[0], &inputs[1]);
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
        Ok(vec![out])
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
        let mut uniform = vec![n as u32, 0, 0, 0];
        uniform.extend_from_slice(&dims);
        uniform.extend_from_slice(&broadcast_strides(&inputs[0], out));
        uniform.extend_from_slice(&broadcast_strides(&inputs[1], out));
        vec![Step::Dispatch {
            kernel: self.kernel.clone(),
            uniform,
            binds: vec![Bind::Input(0), Bind::Input(1), Bind::Output(0)],
            workgroups: grid_1d(n, 256),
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
        kernel: ctx.kernel(FAMILY, WGSL, "channel_affine_f32", &[])?,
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
        vec![Step::Dispatch {
            kernel: self.kernel.clone(),
            uniform: vec![n as u32, self.channels as u32, plane.max(1) as u32, 0],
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

#[cfg(test)]
mod tests {
    use crate::exec::Tensor;
    use crate::graph::ParamTensor;
    use crate::testing::{assert_close, run_op, Rng};
    use serde_json::json;

    fn softplus_ref(x: f32, beta: f32, threshold: f32) -> f32 {
        let z = x as f64 * beta as f64;
        if z > threshold as f64 {
            x
        } else {
            (z.exp().ln_1p() / beta as f64) as f32
        }
    }

    #[test]
    fn unary_matches_reference() {
        let mut rng = Rng::fresh("unary_matches_reference");
        let shape = vec![2, 3, 7, 13];
        let x = Tensor::new(shape.clone(), rng.vec(2 * 3 * 7 * 13, -4.0, 4.0)).unwrap();
        let cases: Vec<(&str, serde_json::Value, Box<dyn Fn(f32) -> f32>)> = vec![
            ("relu", json!({}), Box::new(|v: f32| v.max(0.0))),
            (
                "sigmoid",
                json!({}),
                Box::new(|v: f32| (1.0 / (1.0 + (-(v as f64)).exp())) as f32),
            ),
            (
                "softplus",
                json!({"beta": 10.0, "threshold": 20.0}),
                Box::new(|v| softplus_ref(v, 10.0, 20.0)),
            ),
            (
                "softplus",
                json!({}),
                Box::new(|v| softplus_ref(v, 1.0, 20.0)),
            ),
            (
                "greater",
                json!({"value": 0.5}),
                Box::new(|v| if v > 0.5 { 1.0 } else { 0.0 }),
            ),
            (
                "scale",
                json!({"factor": 0.25, "offset": -1.0}),
                Box::new(|v| v * 0.25 - 1.0),
            ),
        ];
        for (op, attrs, f) in cases {
            let got = run_op(op, attrs.clone(), &[], std::slice::from_ref(&x), 1).unwrap();
            let want = Tensor::new(shape.clone(), x.data.iter().map(|&v| f(v)).collect()).unwrap();
            assert_close(&format!("{op} {attrs}"), &got[0], &want, 1e-6);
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
