//! `nconv2d`, normalised convolution (`shaders/nconv.wgsl`): data `x` and confidence `c` go
//! through the same non-negative filter in one pass,
//! `x' = conv(x·c, W) / (conv(c, W) + eps) + b`, `c' = conv(c, W) / ΣW[o]`.
//!
//! Channel counts are tiny and images large, so the kernel tiles over pixels: each invocation
//! computes a tile of output channels for several consecutive output pixels along W.

use super::kernel::uniform_struct;
use super::{
    grid_1d, nchw, window_out_2d, Bind, BuildCtx, KernelDef, Op, Shape, Step, Uniform, UniformDecl,
};
use crate::device::Kernel;
use crate::error::{Error, Result};
use std::sync::Arc;

const FAMILY: &str = "nconv";
const WGSL: &str = include_str!("../../shaders/nconv.wgsl");
/// Invocations per workgroup (the shader's `WG_SIZE`).
const WG: u32 = 64;
/// Output channels per invocation at most (the shader's unrolled accumulators).
const MAX_OT: usize = 4;

uniform_struct! {
    struct NconvParams {
        c: u32,
        h: u32,
        w: u32,
        ho: u32,
        wo: u32,
        xblocks: u32,
        otiles: u32,
        o: u32,
        total: u32,
        eps: f32,
        _pad0: u32,
        _pad1: u32,
    }
}

static NCONV2D: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "nconv2d_f32",
    uniform: UniformDecl::of::<NconvParams>(),
    bindings: 8,
    workgroup_size: WG,
};

pub(crate) static KERNELS: &[&KernelDef] = &[&NCONV2D];

struct NConv2d {
    kernel: Arc<Kernel>,
    o: usize,
    c: usize,
    k: [usize; 2],
    stride: [usize; 2],
    padding: [usize; 2],
    dilation: [usize; 2],
    eps: f32,
    ot: usize,
    px: usize,
    weight: Arc<wgpu::Buffer>,
    bias: Arc<wgpu::Buffer>,
    wsum: Arc<wgpu::Buffer>,
}

/// `nconv2d`: inputs x, c `[N, C, H, W]` → x', c' `[N, O, Ho, Wo]`; params `weight`
/// `[O, C, kh, kw]` (non-negative), `bias` `[O]`; attrs `stride`, `padding`, `dilation`, `eps`.
pub fn build_nconv2d(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(2..=2, 2)?;
    ctx.expect_params(&["weight", "bias"], &[])?;
    let attrs = ctx.attrs();
    let stride = attrs.pair("stride", 1, 1)?;
    let padding = attrs.pair("padding", 0, 0)?;
    let dilation = attrs.pair("dilation", 1, 1)?;
    let eps = attrs.f32("eps", 1e-20)?;
    attrs.finish("nconv2d")?;
    if !eps.is_finite() || eps < 0.0 {
        return Err(ctx.err(format!(
            "eps must be a finite non-negative number, got {eps}"
        )));
    }

    let (wname, _) = ctx
        .param("weight")
        .ok_or_else(|| ctx.err("missing parameter 'weight'"))?;
    let weight = ctx
        .param_shaped("weight", &[None, None, None, None])?
        .ok_or_else(|| ctx.err("missing parameter 'weight'"))?;
    let [o, c, kh, kw] = [
        weight.shape[0],
        weight.shape[1],
        weight.shape[2],
        weight.shape[3],
    ];
    if o == 0 || c == 0 || kh == 0 || kw == 0 {
        return Err(Error::graph_tensor(
            Some(&ctx.node.name),
            wname,
            format!("nconv2d weight has an empty dimension: {:?}", weight.shape),
        ));
    }
    let bias = ctx
        .param_shaped("bias", &[Some(o)])?
        .ok_or_else(|| ctx.err("missing parameter 'bias'"))?;
    if let Some(i) = weight.data.iter().position(|v| !v.is_finite() || *v < 0.0) {
        let idx = [i / (c * kh * kw), i / (kh * kw) % c, i / kw % kh, i % kw];
        return Err(Error::graph_tensor(
            Some(&ctx.node.name),
            wname,
            format!(
                "nconv2d weights must be non-negative and finite, but weight{idx:?} = {}",
                weight.data[i]
            ),
        ));
    }
    let per_o = c * kh * kw;
    let sums: Vec<f32> = (0..o)
        .map(|oc| {
            weight.data[oc * per_o..(oc + 1) * per_o]
                .iter()
                .map(|&v| v as f64)
                .sum::<f64>() as f32
        })
        .collect();
    if let Some(oc) = sums.iter().position(|&s| s == 0.0) {
        return Err(Error::graph_tensor(
            Some(&ctx.node.name),
            wname,
            format!("nconv2d weights of output channel {oc} are all zero: its confidence c' = den / ΣW would divide by 0"),
        ));
    }

    // Output-channel tile: at most MAX_OT, spread evenly over the tiles.
    let tiles = o.div_ceil(MAX_OT);
    let ot = o.div_ceil(tiles);
    // 8 output pixels per invocation (4 for 1-wide kernels, which reuse no input along W), and
    // a window sliding along the row in registers when taps are consecutive. On lavapipe this
    // is the fastest of {4, 8} x {slide, no slide} for the NCNN layers (5x5, 3x3, 1x1).
    let wide = kw > 1;
    let px = if wide { 8 } else { 4 };
    let slide = stride[1] == 1 && dilation[1] == 1;
    let o_pad = tiles * ot;
    // Weights regrouped as [tiles, C, kh, kw, OT], zero past o; padded sums are 1 (never written).
    let mut wt = vec![0f32; o_pad * per_o];
    for oc in 0..o {
        let (t, j) = (oc / ot, oc % ot);
        for ci in 0..c {
            for ky in 0..kh {
                for kx in 0..kw {
                    wt[(((t * c + ci) * kh + ky) * kw + kx) * ot + j] =
                        weight.data[((oc * c + ci) * kh + ky) * kw + kx];
                }
            }
        }
    }
    let mut bias_pad = bias.data.clone();
    bias_pad.resize(o_pad, 0.0);
    let mut sums_pad = sums;
    sums_pad.resize(o_pad, 1.0);

    let constants: Vec<(&str, f64)> = vec![
        ("KH", kh as f64),
        ("KW", kw as f64),
        ("SH", stride[0] as f64),
        ("SW", stride[1] as f64),
        ("PH", padding[0] as f64),
        ("PW", padding[1] as f64),
        ("DH", dilation[0] as f64),
        ("DW", dilation[1] as f64),
        ("OT", ot as f64),
        ("WIDE", if wide { 1.0 } else { 0.0 }),
        ("SLIDE", if slide { 1.0 } else { 0.0 }),
    ];
    let kernel = ctx.kernel(&NCONV2D, &constants)?;
    Ok(Box::new(NConv2d {
        kernel,
        o,
        c,
        k: [kh, kw],
        stride,
        padding,
        dilation,
        eps,
        ot,
        px,
        weight: ctx.upload("weight", &wt)?,
        bias: ctx.upload("bias", &bias_pad)?,
        wsum: ctx.upload("weight_sum", &sums_pad)?,
    }))
}

impl Op for NConv2d {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        let [n, c, h, w] = nchw(&inputs[0], "data x")?;
        nchw(&inputs[1], "confidence c")?;
        if inputs[0] != inputs[1] {
            return Err(format!(
                "data x {:?} and confidence c {:?} must have the same shape",
                inputs[0], inputs[1]
            ));
        }
        if c != self.c {
            return Err(format!(
                "input has {c} channels but the weight expects {} (x is {:?})",
                self.c, inputs[0]
            ));
        }
        let [ho, wo] = window_out_2d([h, w], self.k, self.stride, self.padding, self.dilation)?;
        if n * self.o.div_ceil(self.ot) > 65535 {
            return Err(format!(
                "batch {n} is too large (at most {} for {} output channels)",
                65535 / self.o.div_ceil(self.ot),
                self.o
            ));
        }
        let out = vec![n, self.o, ho, wo];
        Ok(vec![out.clone(), out])
    }

    fn flops(&self, inputs: &[Shape], outputs: &[Shape]) -> u64 {
        let out = &outputs[0];
        let macs = (out[0] * out[1] * out[2] * out[3] * self.c * self.k[0] * self.k[1]) as u64;
        2 * 2 * macs + super::numel(&inputs[0]) as u64
    }

    fn encode(&self, inputs: &[Shape], outputs: &[Shape]) -> Vec<Step> {
        let [n, c, h, w] = [inputs[0][0], inputs[0][1], inputs[0][2], inputs[0][3]];
        let [ho, wo] = [outputs[0][2], outputs[0][3]];
        let xblocks = wo.div_ceil(self.px);
        let otiles = self.o.div_ceil(self.ot);
        let total = ho * xblocks;
        if n == 0 || total == 0 {
            return Vec::new();
        }
        let params = NconvParams {
            c: c as u32,
            h: h as u32,
            w: w as u32,
            ho: ho as u32,
            wo: wo as u32,
            xblocks: xblocks.max(1) as u32,
            otiles: otiles as u32,
            o: self.o as u32,
            total: total as u32,
            eps: self.eps,
            _pad0: 0,
            _pad1: 0,
        };
        let [gx, gy, _] = grid_1d(total, WG);
        vec![Step::Dispatch {
            kernel: self.kernel.clone(),
            uniform: Uniform::of(&params),
            binds: vec![
                Bind::Input(0),
                Bind::Input(1),
                Bind::Param(self.weight.clone()),
                Bind::Param(self.bias.clone()),
                Bind::Param(self.wsum.clone()),
                Bind::Output(0),
                Bind::Output(1),
            ],
            workgroups: [gx, gy, (n * otiles).max(1) as u32],
        }]
    }
}

#[cfg(test)]
mod tests {
    use crate::exec::Tensor;
    use crate::graph::ParamTensor;
    use crate::testing::{assert_close, rel_l2, run_op, Rng};
    use serde_json::json;

    struct Geometry {
        stride: [usize; 2],
        padding: [usize; 2],
        dilation: [usize; 2],
        eps: f64,
    }

    /// f64 reference of nconv2d: (x', c').
    fn nconv_ref(
        x: &Tensor,
        c: &Tensor,
        w: &ParamTensor,
        b: &[f32],
        g: &Geometry,
    ) -> (Tensor, Tensor) {
        let [n, ci_n, h, wd] = [x.shape[0], x.shape[1], x.shape[2], x.shape[3]];
        let [o_n, _, kh, kw] = [w.shape[0], w.shape[1], w.shape[2], w.shape[3]];
        let out = |size: usize, k: usize, s: usize, p: usize, d: usize| {
            (size + 2 * p - d * (k - 1) - 1) / s + 1
        };
        let ho = out(h, kh, g.stride[0], g.padding[0], g.dilation[0]);
        let wo = out(wd, kw, g.stride[1], g.padding[1], g.dilation[1]);
        let mut xo = Tensor::zeros(vec![n, o_n, ho, wo]);
        let mut co = Tensor::zeros(vec![n, o_n, ho, wo]);
        for bn in 0..n {
            for (o, &bo) in b.iter().enumerate() {
                let wsum: f64 = w.data[o * ci_n * kh * kw..(o + 1) * ci_n * kh * kw]
                    .iter()
                    .map(|&v| v as f64)
                    .sum();
                for oy in 0..ho {
                    for ox in 0..wo {
                        let (mut num, mut den) = (0f64, 0f64);
                        for ci in 0..ci_n {
                            for ky in 0..kh {
                                let iy = (oy * g.stride[0] + ky * g.dilation[0]) as isize
                                    - g.padding[0] as isize;
                                if iy < 0 || iy >= h as isize {
                                    continue;
                                }
                                for kx in 0..kw {
                                    let ix = (ox * g.stride[1] + kx * g.dilation[1]) as isize
                                        - g.padding[1] as isize;
                                    if ix < 0 || ix >= wd as isize {
                                        continue;
                                    }
                                    let idx =
                                        ((bn * ci_n + ci) * h + iy as usize) * wd + ix as usize;
                                    let wv = w.data[((o * ci_n + ci) * kh + ky) * kw + kx] as f64;
                                    num += x.data[idx] as f64 * c.data[idx] as f64 * wv;
                                    den += c.data[idx] as f64 * wv;
                                }
                            }
                        }
                        let oi = ((bn * o_n + o) * ho + oy) * wo + ox;
                        xo.data[oi] = (num / (den + g.eps) + bo as f64) as f32;
                        co.data[oi] = (den / wsum) as f32;
                    }
                }
            }
        }
        (xo, co)
    }

    fn params(
        rng: &mut Rng,
        o: usize,
        c: usize,
        kh: usize,
        kw: usize,
    ) -> (ParamTensor, ParamTensor) {
        let w = ParamTensor {
            shape: vec![o, c, kh, kw],
            data: rng.vec(o * c * kh * kw, 0.0, 1.0),
        };
        let b = ParamTensor {
            shape: vec![o],
            data: rng.vec(o, -1.0, 1.0),
        };
        (w, b)
    }

    #[test]
    fn nconv2d_matches_reference() {
        let mut rng = Rng::fresh("nconv2d_matches_reference");
        // (n, c, o, h, w, kh, kw, stride, padding, dilation)
        type Case = (
            usize,
            usize,
            usize,
            usize,
            usize,
            usize,
            usize,
            [usize; 2],
            [usize; 2],
            [usize; 2],
        );
        let cases: &[Case] = &[
            (2, 1, 2, 13, 17, 5, 5, [1, 1], [2, 2], [1, 1]),
            (2, 2, 2, 11, 19, 5, 5, [1, 1], [2, 2], [1, 1]),
            (1, 4, 2, 9, 23, 3, 3, [1, 1], [1, 1], [1, 1]),
            (2, 2, 1, 7, 13, 1, 1, [1, 1], [0, 0], [1, 1]),
            (1, 3, 5, 1, 1, 1, 1, [1, 1], [0, 0], [1, 1]),
            (2, 5, 3, 10, 15, 3, 5, [2, 1], [1, 2], [1, 1]),
            (1, 7, 1, 12, 21, 3, 3, [2, 3], [0, 1], [2, 1]),
            (2, 3, 13, 6, 9, 3, 3, [1, 1], [1, 1], [1, 1]),
            (1, 2, 2, 3, 41, 1, 9, [1, 2], [0, 4], [1, 4]),
            (1, 1, 3, 1, 37, 1, 3, [1, 1], [0, 1], [1, 1]),
            (2, 3, 2, 9, 14, 1, 1, [2, 2], [1, 1], [1, 1]),
            (1, 2, 4, 8, 30, 5, 5, [1, 1], [2, 2], [2, 1]),
        ];
        for &(n, c, o, h, w, kh, kw, stride, padding, dilation) in cases {
            let (wt, b) = params(&mut rng, o, c, kh, kw);
            let x = Tensor::new(vec![n, c, h, w], rng.vec(n * c * h * w, 0.0, 80.0)).unwrap();
            // Sparse confidence: many exact zeros, so den = 0 windows occur.
            let cf =
                Tensor::new(vec![n, c, h, w], rng.sparse(n * c * h * w, 0.15, 0.0, 1.0)).unwrap();
            let attrs = json!({"stride": stride, "padding": padding, "dilation": dilation});
            let got = run_op(
                "nconv2d",
                attrs.clone(),
                &[("weight", wt.clone()), ("bias", b.clone())],
                &[x.clone(), cf.clone()],
                2,
            )
            .unwrap();
            let g = Geometry {
                stride,
                padding,
                dilation,
                eps: 1e-20f32 as f64,
            };
            let (want_x, want_c) = nconv_ref(&x, &cf, &wt, &b.data, &g);
            let case = format!("n{n} c{c} o{o} {h}x{w} k{kh}x{kw} {attrs}");
            eprintln!(
                "{case}: rel L2 x' {:.1e}, c' {:.1e}",
                rel_l2(&got[0].data, &want_x.data),
                rel_l2(&got[1].data, &want_c.data)
            );
            assert_close(&format!("{case} x'"), &got[0], &want_x, 1e-5);
            assert_close(&format!("{case} c'"), &got[1], &want_c, 1e-5);
            // Where no confidence reaches a window, x' is exactly the bias and c' exactly 0.
            let plane = want_x.shape[2] * want_x.shape[3];
            for (i, (&gx, &gc)) in got[0].data.iter().zip(&got[1].data).enumerate() {
                if want_c.data[i] == 0.0 {
                    let oc = (i / plane) % o;
                    assert_eq!((gx, gc), (b.data[oc], 0.0), "{case}: den = 0 at output {i}");
                }
            }
        }
    }

    #[test]
    fn nconv2d_full_confidence_matches_reference() {
        // Dense confidence with a custom eps: plain weighted averaging.
        let mut rng = Rng::fresh("nconv2d_full_confidence_matches_reference");
        let (n, c, o, h, w) = (2, 2, 2, 16, 29);
        let (wt, b) = params(&mut rng, o, c, 5, 5);
        let x = Tensor::new(vec![n, c, h, w], rng.vec(n * c * h * w, -5.0, 5.0)).unwrap();
        let cf = Tensor::new(vec![n, c, h, w], rng.vec(n * c * h * w, 0.01, 1.0)).unwrap();
        let got = run_op(
            "nconv2d",
            json!({"padding": 2, "eps": 1e-3}),
            &[("weight", wt.clone()), ("bias", b.clone())],
            &[x.clone(), cf.clone()],
            2,
        )
        .unwrap();
        let g = Geometry {
            stride: [1, 1],
            padding: [2, 2],
            dilation: [1, 1],
            eps: 1e-3f32 as f64,
        };
        let (want_x, want_c) = nconv_ref(&x, &cf, &wt, &b.data, &g);
        assert_close("x'", &got[0], &want_x, 1e-5);
        assert_close("c'", &got[1], &want_c, 1e-5);
    }

    fn err_of(
        attrs: serde_json::Value,
        w: ParamTensor,
        b: ParamTensor,
        x_shape: &[usize],
        c_shape: &[usize],
    ) -> String {
        let x = Tensor::zeros(x_shape.to_vec());
        let c = Tensor::zeros(c_shape.to_vec());
        match run_op("nconv2d", attrs, &[("weight", w), ("bias", b)], &[x, c], 2) {
            Ok(_) => panic!("expected an error"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn nconv2d_rejects_negative_weight() {
        let mut w = ParamTensor {
            shape: vec![2, 1, 3, 3],
            data: vec![0.5; 18],
        };
        w.data[13] = -0.1;
        let b = ParamTensor {
            shape: vec![2],
            data: vec![0.0; 2],
        };
        let e = err_of(json!({}), w, b, &[1, 1, 5, 5], &[1, 1, 5, 5]);
        assert!(
            e.contains("non-negative") && e.contains("p.weight") && e.contains("[1, 0, 1, 1]"),
            "{e}"
        );
    }

    #[test]
    fn nconv2d_rejects_bad_shapes_and_attrs() {
        let w = || ParamTensor {
            shape: vec![2, 3, 3, 3],
            data: vec![0.5; 54],
        };
        let b = || ParamTensor {
            shape: vec![2],
            data: vec![0.0; 2],
        };
        let e = err_of(json!({}), w(), b(), &[1, 3, 6, 6], &[1, 3, 6, 7]);
        assert!(e.contains("same shape"), "{e}");
        let e = err_of(json!({}), w(), b(), &[1, 2, 6, 6], &[1, 2, 6, 6]);
        assert!(e.contains("channels"), "{e}");
        let e = err_of(json!({}), w(), b(), &[1, 3, 2, 6], &[1, 3, 2, 6]);
        assert!(e.contains("smaller than the window"), "{e}");
        let e = err_of(json!({"groups": 1}), w(), b(), &[1, 3, 6, 6], &[1, 3, 6, 6]);
        assert!(e.contains("unknown attribute 'groups'"), "{e}");
        let e = err_of(
            json!({"stride": [0, 1]}),
            w(),
            b(),
            &[1, 3, 6, 6],
            &[1, 3, 6, 6],
        );
        assert!(e.contains("stride"), "{e}");
        let e = err_of(
            json!({}),
            w(),
            ParamTensor {
                shape: vec![3],
                data: vec![0.0; 3],
            },
            &[1, 3, 6, 6],
            &[1, 3, 6, 6],
        );
        assert!(e.contains("bias") && e.contains("[3]"), "{e}");
        let zero = ParamTensor {
            shape: vec![2, 3, 3, 3],
            data: (0..54).map(|i| if i < 27 { 0.5 } else { 0.0 }).collect(),
        };
        let e = err_of(json!({}), zero, b(), &[1, 3, 6, 6], &[1, 3, 6, 6]);
        assert!(e.contains("all zero"), "{e}");
    }
}
