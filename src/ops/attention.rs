//! `attention` (`shaders/attention.wgsl`): DINOv2's multi-head self-attention core as one fused
//! kernel. `qkv [N, T, 3C]` (the qkv Linear's output, packed `[3][heads][D]` along the last dim)
//! → `[N, T, C]`, heads concatenated: `softmax(scale · q kᵀ) v` per head, the softmax taken online
//! over tiles of keys (running max and sum), so no `T × T` tensor exists and the op needs no
//! memory beyond its input and output — O(T), `tests/integration/transformer.rs` checks it.
//!
//! The head dim D = C / heads is a compile-time constant of the kernel (its registers); the
//! kernel is built at load for each supported D ([`HEAD_DIMS`]), and a session whose qkv has
//! another D is refused with the numbers.

use super::kernel::uniform_struct;
use super::{Bind, BuildCtx, KernelDef, Op, Shape, Step, Uniform, UniformDecl};
use crate::device::Kernel;
use crate::error::Result;
use std::sync::Arc;

const FAMILY: &str = "attention";
const WGSL: &str = include_str!("../../shaders/attention.wgsl");
/// Invocations per workgroup (the shader's `WG_SIZE`).
const WG: u32 = 64;
/// The head dims the kernel is built for (ViT-S/B/L/g: 64).
pub const HEAD_DIMS: &[usize] = &[16, 32, 64, 128];
/// Workgroup memory for one key tile and one value tile, in bytes: the WebGPU default limit, so
/// every device has it.
const TILE_BYTES: usize = 16384;

uniform_struct! {
    struct AttentionParams {
        t: u32,
        c: u32,
        heads: u32,
        scale: f32,
    }
}

static ATTENTION: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "attention_f32",
    uniform: UniformDecl::of::<AttentionParams>(),
    bindings: 3,
    workgroup_size: WG,
};

pub(crate) static KERNELS: &[&KernelDef] = &[&ATTENTION];

/// Queries per invocation for head dim `d`: each loaded key and value serves all of them, and the
/// loads are what costs on lavapipe (2151 tokens, D = 64: 1.86 → 1.26 s of CPU from 2 to 4
/// queries). Their registers (q and the accumulator, 2·QT·d floats) are kept at 512: more than a
/// GPU thread has, which a GPU would spill (it would want a cooperative kernel anyway; none was
/// available to measure).
fn queries_per_invocation(d: usize) -> usize {
    (256 / d).clamp(1, 4)
}

/// Keys per workgroup-memory tile for head dim `d`: keys and values of a tile fill [`TILE_BYTES`].
fn key_tile(d: usize) -> usize {
    TILE_BYTES / (2 * 4 * d)
}

struct Attention {
    /// One kernel per entry of [`HEAD_DIMS`].
    kernels: Vec<Arc<Kernel>>,
    heads: usize,
    scale: Option<f32>,
}

/// `attention`: qkv `[N, T, 3C]` → `[N, T, C]`; attrs `heads` (required), `scale` (default
/// `D^-0.5`, D = C / heads).
pub fn build_attention(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=1, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    if !attrs.has("heads") {
        return Err(ctx.err("missing attribute 'heads'"));
    }
    let heads = attrs.usize("heads", 1)?;
    let scale = attrs.opt_f32("scale")?;
    attrs.finish("attention")?;
    if heads == 0 {
        return Err(ctx.err("heads must be at least 1"));
    }
    if let Some(s) = scale {
        if !s.is_finite() {
            return Err(ctx.err(format!("scale must be a finite number, got {s}")));
        }
    }
    let limit = ctx.gpu.limits.max_compute_workgroup_storage_size as usize;
    if limit < TILE_BYTES {
        return Err(ctx.err(format!(
            "needs {TILE_BYTES} bytes of workgroup memory, the device offers {limit}"
        )));
    }
    let kernels = HEAD_DIMS
        .iter()
        .map(|&d| {
            ctx.kernel(
                &ATTENTION,
                &[
                    ("D4", (d / 4) as f64),
                    ("QT", queries_per_invocation(d) as f64),
                    ("BK", key_tile(d) as f64),
                ],
            )
        })
        .collect::<Result<Vec<_>>>()?;
    Ok(Box::new(Attention {
        kernels,
        heads,
        scale,
    }))
}

impl Attention {
    /// (N, T, C, D) of a qkv shape, or why the kernel cannot take it.
    fn dims(&self, qkv: &Shape) -> std::result::Result<(usize, usize, usize, usize), String> {
        let &[n, t, c3] = qkv.as_slice() else {
            return Err(format!("qkv must be [N, T, 3C], got {qkv:?}"));
        };
        if c3 == 0 || c3 % (3 * self.heads) != 0 {
            return Err(format!(
                "qkv {qkv:?}: the last dim {c3} must be 3 × heads ({}) × head dim",
                self.heads
            ));
        }
        let c = c3 / 3;
        let d = c / self.heads;
        if !HEAD_DIMS.contains(&d) {
            return Err(format!(
                "qkv {qkv:?}: head dim {d} (C {c} / heads {}) is not one the kernel is built for \
                 ({HEAD_DIMS:?})",
                self.heads
            ));
        }
        if t == 0 || n == 0 {
            return Err(format!("qkv {qkv:?} is empty"));
        }
        let tiles = t.div_ceil(WG as usize * queries_per_invocation(d));
        if n > 65535 || tiles > 65535 {
            return Err(format!(
                "qkv {qkv:?}: {n} batch items and {tiles} query tiles, at most 65535 each"
            ));
        }
        Ok((n, t, c, d))
    }
}

impl Op for Attention {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        let (n, t, c, _) = self.dims(&inputs[0])?;
        Ok(vec![vec![n, t, c]])
    }

    /// q·kᵀ and p·v: 2·T·D multiply-adds per query and head.
    fn flops(&self, inputs: &[Shape], _: &[Shape]) -> u64 {
        match self.dims(&inputs[0]) {
            Ok((n, t, c, _)) => (4 * n * t * t * c) as u64,
            Err(_) => 0,
        }
    }

    fn encode(&self, inputs: &[Shape], _: &[Shape]) -> Vec<Step> {
        let Ok((n, t, c, d)) = self.dims(&inputs[0]) else {
            return Vec::new();
        };
        let index = HEAD_DIMS.iter().position(|&h| h == d).unwrap_or(0);
        let params = AttentionParams {
            t: t as u32,
            c: c as u32,
            heads: self.heads as u32,
            scale: self.scale.unwrap_or((d as f32).powf(-0.5)),
        };
        let tiles = t.div_ceil(WG as usize * queries_per_invocation(d));
        vec![Step::Dispatch {
            kernel: self.kernels[index].clone(),
            uniform: Uniform::of(&params),
            binds: vec![Bind::Input(0), Bind::Output(0)],
            workgroups: [tiles as u32, self.heads as u32, n as u32],
        }]
    }
}

#[cfg(test)]
mod tests {
    use super::{key_tile, queries_per_invocation, HEAD_DIMS, WG};
    use crate::exec::Tensor;
    use crate::testing::{assert_close, run_op_ranks, Rng};
    use serde_json::json;

    /// softmax(scale q kᵀ) v per (n, head) in f64, the whole score row at once.
    fn reference(qkv: &Tensor, heads: usize, scale: Option<f64>) -> Tensor {
        let (n, t, c3) = (qkv.shape[0], qkv.shape[1], qkv.shape[2]);
        let (c, d) = (c3 / 3, c3 / 3 / heads);
        let s = scale.unwrap_or((d as f64).powf(-0.5));
        let at = |b: usize, tok: usize, which: usize, h: usize, e: usize| {
            qkv.data[(b * t + tok) * c3 + which * c + h * d + e] as f64
        };
        let mut out = vec![0f32; n * t * c];
        for b in 0..n {
            for h in 0..heads {
                for i in 0..t {
                    let scores: Vec<f64> = (0..t)
                        .map(|j| {
                            (0..d)
                                .map(|e| at(b, i, 0, h, e) * at(b, j, 1, h, e))
                                .sum::<f64>()
                                * s
                        })
                        .collect();
                    let mx = scores.iter().cloned().fold(f64::MIN, f64::max);
                    let w: Vec<f64> = scores.iter().map(|v| (v - mx).exp()).collect();
                    let z: f64 = w.iter().sum();
                    for e in 0..d {
                        let v: f64 = (0..t).map(|j| w[j] * at(b, j, 2, h, e)).sum();
                        out[(b * t + i) * c + h * d + e] = (v / z) as f32;
                    }
                }
            }
        }
        Tensor::new(vec![n, t, c], out).unwrap()
    }

    #[test]
    fn attention_matches_a_direct_softmax_across_tile_edges() {
        let mut rng = Rng::fresh("attention_tiles");
        // T around the query tile (WG·QT) and key tile (BK) sizes and below 4, batch 2, every D
        let qt = WG as usize * queries_per_invocation(64);
        for (n, t, heads, d, scale) in [
            (2, 37, 3, 32, None),
            (1, 1, 2, 64, None),
            (1, 3, 1, 16, Some(0.7)),
            (1, key_tile(64) + 1, 2, 64, None),
            (1, qt + 5, 1, 64, Some(0.05)),
            (1, 19, 2, 128, None),
        ] {
            let c = heads * d;
            let qkv = Tensor::new(vec![n, t, 3 * c], rng.vec(n * t * 3 * c, -2.0, 2.0)).unwrap();
            let attrs = match scale {
                Some(s) => json!({"heads": heads, "scale": s}),
                None => json!({"heads": heads}),
            };
            let got = run_op_ranks("attention", attrs, &[], &[qkv.clone()], &[3]).unwrap();
            let want = reference(&qkv, heads, scale.map(|s: f32| s as f64));
            assert_close(
                &format!("attention n{n} t{t} heads {heads} d{d}"),
                &got[0],
                &want,
                1e-5,
            );
        }
        assert!(HEAD_DIMS.contains(&32) && HEAD_DIMS.contains(&64));
    }

    #[test]
    fn attention_refuses_what_the_kernel_cannot_do_with_the_numbers() {
        let qkv = |c3: usize| Tensor::new(vec![1, 5, c3], vec![0.0; 5 * c3]).unwrap();
        // head dim 48: not built
        let e = run_op_ranks("attention", json!({"heads": 2}), &[], &[qkv(288)], &[3]).unwrap_err();
        assert!(
            e.to_string().contains("head dim 48") && e.to_string().contains("C 96"),
            "{e}"
        );
        // 3C not a multiple of 3 × heads
        let e = run_op_ranks("attention", json!({"heads": 4}), &[], &[qkv(90)], &[3]).unwrap_err();
        assert!(e.to_string().contains("3 × heads (4)"), "{e}");
        let e = run_op_ranks("attention", json!({}), &[], &[qkv(96)], &[3]).unwrap_err();
        assert!(e.to_string().contains("'heads'"), "{e}");
        let e = run_op_ranks("attention", json!({"heads": 0}), &[], &[qkv(96)], &[3]).unwrap_err();
        assert!(e.to_string().contains("at least 1"), "{e}");
        let rank4 = Tensor::new(vec![1, 1, 5, 96], vec![0.0; 480]).unwrap();
        let e = run_op_ranks("attention", json!({"heads": 1}), &[], &[rank4], &[3]).unwrap_err();
        assert!(e.to_string().contains("[N, T, 3C]"), "{e}");
    }
}
