//! `pad` (`shaders/pad.wgsl`): padding along H and W by explicit amounts or up to the size of a
//! second input (as UNets do before concatenating an upsampled map with a skip), in PyTorch's
//! `F.pad` modes `constant`, `reflect`, `replicate` and `circular`. Negative amounts crop
//! (constant mode only).
//!
//! Kernels, picked per shape: all-zero amounts (a UNet's `like` pad when the sizes already
//! agree) are one buffer copy; where both widths are multiples of 4, `pad_x4_f32` writes four
//! columns per invocation from vec4 loads; otherwise `pad_f32`, one element per invocation.

use super::kernel::uniform_struct;
use super::{
    grid_1d, nchw, numel, Bind, BuildCtx, InputTransform, KernelDef, Op, Shape, Step, Uniform,
    UniformDecl,
};
use crate::device::Kernel;
use crate::error::Result;
use std::sync::Arc;

const FAMILY: &str = "pad";
const WGSL: &str = include_str!("../../shaders/pad.wgsl");
/// Invocations per workgroup (the shader's `WG_SIZE`).
const WG: u32 = 256;

/// Where the padding amounts come from.
#[derive(Clone, Copy, Debug)]
enum Pads {
    /// Attribute `pads` [top, bottom, left, right]; negative crops.
    Fixed([i64; 4]),
    /// Centre `x` in the second input's H, W (extra row/column at the bottom/right).
    Like,
}

/// PyTorch `F.pad` modes, in the shader's `PAD_MODE` order.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Mode {
    Constant,
    Reflect,
    Replicate,
    Circular,
}

struct Pad {
    kernel: Arc<Kernel>,
    /// Four columns per invocation (both widths multiples of 4).
    kernel4: Arc<Kernel>,
    pads: Pads,
    mode: Mode,
    value: f32,
}

uniform_struct! {
    struct PadParams {
        n: u32,
        in_h: u32,
        in_w: u32,
        out_h: u32,
        out_w: u32,
        top: i32,
        left: i32,
        value: f32,
    }
}

static PAD: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "pad_f32",
    uniform: UniformDecl::of::<PadParams>(),
    bindings: 3,
    workgroup_size: WG,
};

static PAD4: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "pad_x4_f32",
    uniform: UniformDecl::of::<PadParams>(),
    bindings: 3,
    workgroup_size: WG,
};

pub(crate) static KERNELS: &[&KernelDef] = &[&PAD, &PAD4];

/// `pad`: x [, like] → y, attributes `pads` [top, bottom, left, right] (absent with `like`;
/// default all 0; negative crops, constant mode only), `mode` (`"constant"`, `"reflect"`,
/// `"replicate"`, `"circular"`; default constant) and `value` (default 0.0, constant mode).
pub fn build_pad(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=2, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let has_pads = attrs.has("pads");
    let p = attrs.i64s("pads", Some(4), &[0, 0, 0, 0])?;
    let mode = match attrs.choice(
        "mode",
        &["constant", "reflect", "replicate", "circular"],
        "constant",
    )? {
        "constant" => Mode::Constant,
        "reflect" => Mode::Reflect,
        "replicate" => Mode::Replicate,
        _ => Mode::Circular,
    };
    let has_value = attrs.has("value");
    let value = attrs.f32("value", 0.0)?;
    attrs.finish("pad")?;
    if has_value && mode != Mode::Constant {
        return Err(ctx.err(format!(
            "attribute 'value' only applies to mode \"constant\", not {mode:?}"
        )));
    }
    if mode != Mode::Constant && p.iter().any(|&v| v < 0) {
        return Err(ctx.err(format!(
            "pads {p:?}: negative pads (cropping) are only supported in mode \"constant\""
        )));
    }
    if p.iter().any(|v| v.unsigned_abs() > i32::MAX as u64) {
        return Err(ctx.err(format!("pads {p:?} do not fit in 32 bits")));
    }
    let pads = if ctx.node.inputs.len() == 2 {
        if has_pads {
            return Err(ctx.err(
                "attribute 'pads' must be absent when a second input (like) gives the target size",
            ));
        }
        Pads::Like
    } else {
        Pads::Fixed([p[0], p[1], p[2], p[3]])
    };
    let code = match mode {
        Mode::Constant => 0,
        Mode::Reflect => 1,
        Mode::Replicate => 2,
        Mode::Circular => 3,
    };
    let kernel = ctx.kernel(&PAD, &[("PAD_MODE", code as f64)])?;
    let kernel4 = ctx.kernel(&PAD4, &[("PAD_MODE", code as f64)])?;
    Ok(Box::new(Pad {
        kernel,
        kernel4,
        pads,
        mode,
        value,
    }))
}

impl Pad {
    /// [top, bottom, left, right] for these input shapes.
    fn amounts(&self, inputs: &[Shape]) -> std::result::Result<[i64; 4], String> {
        let [_, _, h, w] = nchw(&inputs[0], "input x")?;
        match self.pads {
            Pads::Fixed(p) => Ok(p),
            Pads::Like => {
                let [_, _, lh, lw] = nchw(&inputs[1], "input like")?;
                if lh < h || lw < w {
                    return Err(format!(
                        "input like is {lh}x{lw}, smaller than x ({h}x{w}): pad cannot crop"
                    ));
                }
                let (dh, dw) = ((lh - h) as i64, (lw - w) as i64);
                Ok([dh / 2, dh - dh / 2, dw / 2, dw - dw / 2])
            }
        }
    }
}

impl Op for Pad {
    /// Padding by nothing (a UNet's skip already the upsampled size) is the input itself.
    fn passes_through(&self, inputs: &[Shape]) -> Option<usize> {
        (self.amounts(inputs).ok()? == [0; 4]).then_some(0)
    }

    fn input_transform(&self, inputs: &[Shape]) -> Option<InputTransform> {
        let [t, b, l, r] = self.amounts(inputs).ok()?;
        (self.mode == Mode::Constant && self.value == 0.0 && t.min(b).min(l).min(r) >= 0).then_some(
            InputTransform::ZeroPad {
                top: t as usize,
                left: l as usize,
            },
        )
    }

    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        let [n, c, h, w] = nchw(&inputs[0], "input x")?;
        let [t, b, l, r] = self.amounts(inputs)?;
        for (axis, size, lo, hi) in [("H", h, t, b), ("W", w, l, r)] {
            let size = size as i64;
            match self.mode {
                Mode::Reflect if lo >= size || hi >= size => {
                    return Err(format!(
                        "reflect padding needs pads smaller than the padded size: pads [{lo}, {hi}] along {axis} of size {size}"
                    ))
                }
                Mode::Circular if lo > size || hi > size => {
                    return Err(format!(
                        "circular padding wraps around at most once: pads [{lo}, {hi}] along {axis} of size {size}"
                    ))
                }
                _ => {}
            }
        }
        let (oh, ow) = (h as i64 + t + b, w as i64 + l + r);
        if oh < 1 || ow < 1 {
            return Err(format!(
                "pads [{t}, {b}, {l}, {r}] crop the {h}x{w} input to nothing ({oh}x{ow})"
            ));
        }
        let out = vec![n, c, oh as usize, ow as usize];
        if numel(&out) > u32::MAX as usize
            || oh > i32::MAX as i64
            || ow > i32::MAX as i64
            || numel(&inputs[0]) > u32::MAX as usize
        {
            return Err(format!(
                "output {out:?} has more than 2^31 - 1 elements along an axis or 2^32 - 1 in all"
            ));
        }
        Ok(vec![out])
    }

    fn encode(&self, inputs: &[Shape], outputs: &[Shape]) -> Vec<Step> {
        let (h, w) = (inputs[0][2], inputs[0][3]);
        let (oh, ow) = (outputs[0][2], outputs[0][3]);
        // Shapes were checked by output_shapes.
        let pads = self.amounts(inputs).unwrap_or([0; 4]);
        let n = numel(&outputs[0]);
        if pads == [0; 4] {
            return vec![Step::Copy {
                src: Bind::Input(0),
                src_offset: 0,
                dst: Bind::Output(0),
                dst_offset: 0,
                size: 4 * n as u64,
            }];
        }
        let [t, _, l, _] = pads;
        let (kernel, threads) = if w % 4 == 0 && ow % 4 == 0 {
            (&self.kernel4, n / 4)
        } else {
            (&self.kernel, n)
        };
        let params = PadParams {
            n: threads as u32,
            in_h: h as u32,
            in_w: w as u32,
            out_h: oh as u32,
            out_w: ow as u32,
            top: t as i32,
            left: l as i32,
            value: self.value,
        };
        vec![Step::Dispatch {
            kernel: kernel.clone(),
            uniform: Uniform::of(&params),
            binds: vec![Bind::Input(0), Bind::Output(0)],
            workgroups: grid_1d(threads, WG),
        }]
    }
}

#[cfg(test)]
mod tests {
    use crate::exec::Tensor;
    use crate::testing::{dispatched_entries, run_op, Rng};
    use serde_json::{json, Value};

    /// PyTorch `F.pad` on the last two dims, written per mode; negative pads crop.
    fn pad_ref(x: &Tensor, [t, b, l, r]: [i64; 4], mode: &str, value: f32) -> Tensor {
        let [n, c, h, w] = [x.shape[0], x.shape[1], x.shape[2], x.shape[3]];
        let (oh, ow) = ((h as i64 + t + b) as usize, (w as i64 + l + r) as usize);
        let src = |i: i64, size: usize| -> Option<usize> {
            let s = size as i64;
            let j = match mode {
                "reflect" => {
                    let j = i.abs();
                    if j >= s {
                        2 * (s - 1) - j
                    } else {
                        j
                    }
                }
                "replicate" => i.clamp(0, s - 1),
                "circular" => i.rem_euclid(s),
                _ => i,
            };
            (0..s).contains(&j).then_some(j as usize)
        };
        let mut y = Tensor::zeros(vec![n, c, oh, ow]);
        for p in 0..n * c {
            for i in 0..oh {
                for j in 0..ow {
                    let v = match (src(i as i64 - t, h), src(j as i64 - l, w)) {
                        (Some(si), Some(sj)) => x.data[(p * h + si) * w + sj],
                        _ => value,
                    };
                    y.data[(p * oh + i) * ow + j] = v;
                }
            }
        }
        y
    }

    #[test]
    fn pad_matches_reference() {
        let mut rng = Rng::fresh("pad_matches_reference");
        // (x shape, attrs, like shape, expected [top, bottom, left, right], mode, value)
        type Case = (
            [usize; 4],
            Value,
            Option<[usize; 4]>,
            [i64; 4],
            &'static str,
            f32,
        );
        let cases: Vec<Case> = vec![
            (
                [2, 3, 5, 7],
                json!({"pads": [1, 2, 0, 3]}),
                None,
                [1, 2, 0, 3],
                "constant",
                0.0,
            ),
            (
                [1, 5, 4, 6],
                json!({"pads": [2, 0, 3, 1], "value": 1.5}),
                None,
                [2, 0, 3, 1],
                "constant",
                1.5,
            ),
            (
                [2, 1, 1, 9],
                json!({"pads": 2}),
                None,
                [2, 2, 2, 2],
                "constant",
                0.0,
            ),
            ([1, 7, 3, 3], json!({}), None, [0, 0, 0, 0], "constant", 0.0),
            // Negative pads crop (constant mode), also mixed with padding.
            (
                [2, 3, 5, 7],
                json!({"pads": [-1, -2, 1, -3], "mode": "constant", "value": -1.0}),
                None,
                [-1, -2, 1, -3],
                "constant",
                -1.0,
            ),
            (
                [1, 1, 4, 4],
                json!({"pads": [-3, 0, 0, -3]}),
                None,
                [-3, 0, 0, -3],
                "constant",
                0.0,
            ),
            // Pad to like: odd differences put the extra row/column at the bottom/right.
            (
                [2, 13, 5, 7],
                json!({}),
                Some([1, 1, 8, 12]),
                [1, 2, 2, 3],
                "constant",
                0.0,
            ),
            (
                [2, 3, 5, 7],
                json!({"value": 1.5}),
                Some([2, 5, 6, 7]),
                [0, 1, 0, 0],
                "constant",
                1.5,
            ),
            (
                [1, 3, 1, 1],
                json!({"value": -2.0}),
                Some([1, 3, 4, 5]),
                [1, 2, 2, 2],
                "constant",
                -2.0,
            ),
            (
                [1, 2, 4, 4],
                json!({}),
                Some([1, 2, 4, 4]),
                [0, 0, 0, 0],
                "constant",
                0.0,
            ),
            // reflect: up to size - 1 on each side.
            (
                [2, 3, 5, 7],
                json!({"pads": [4, 4, 6, 6], "mode": "reflect"}),
                None,
                [4, 4, 6, 6],
                "reflect",
                0.0,
            ),
            (
                [1, 5, 3, 2],
                json!({"pads": [1, 2, 0, 1], "mode": "reflect"}),
                None,
                [1, 2, 0, 1],
                "reflect",
                0.0,
            ),
            (
                [1, 1, 1, 5],
                json!({"pads": [0, 0, 2, 3], "mode": "reflect"}),
                None,
                [0, 0, 2, 3],
                "reflect",
                0.0,
            ),
            (
                [2, 7, 5, 7],
                json!({"mode": "reflect"}),
                Some([1, 1, 8, 10]),
                [1, 2, 1, 2],
                "reflect",
                0.0,
            ),
            // replicate: any amount.
            (
                [2, 3, 5, 7],
                json!({"pads": [9, 1, 0, 12], "mode": "replicate"}),
                None,
                [9, 1, 0, 12],
                "replicate",
                0.0,
            ),
            (
                [1, 13, 1, 1],
                json!({"pads": 3, "mode": "replicate"}),
                None,
                [3, 3, 3, 3],
                "replicate",
                0.0,
            ),
            // circular: up to the size on each side.
            (
                [2, 3, 5, 7],
                json!({"pads": [5, 2, 7, 1], "mode": "circular"}),
                None,
                [5, 2, 7, 1],
                "circular",
                0.0,
            ),
            (
                [1, 1, 1, 3],
                json!({"pads": [1, 1, 3, 3], "mode": "circular"}),
                None,
                [1, 1, 3, 3],
                "circular",
                0.0,
            ),
        ];
        for (shape, attrs, like, amounts, mode, value) in cases {
            let x =
                Tensor::new(shape.to_vec(), rng.vec(shape.iter().product(), -2.0, 2.0)).unwrap();
            let mut ins = vec![x.clone()];
            if let Some(l) = like {
                ins.push(Tensor::new(l.to_vec(), rng.vec(l.iter().product(), -2.0, 2.0)).unwrap());
            }
            let got = run_op("pad", attrs.clone(), &[], &ins, 1).unwrap();
            let want = pad_ref(&x, amounts, mode, value);
            assert_eq!(
                got[0].shape, want.shape,
                "{shape:?} {attrs} like {like:?}: shape"
            );
            assert_eq!(
                got[0].data, want.data,
                "{shape:?} {attrs} like {like:?}: padding is a copy, must be exact"
            );
        }
    }

    /// The kernel each shape gets, and its output: `pad_x4_f32` where both widths are multiples
    /// of 4 (every mode; left pads 0 to 3 mod 4, so every offset within a vec4; negative and
    /// asymmetric pads; odd H, batch 2, C = 3 and 5), a buffer copy for all-zero pads, `pad_f32`
    /// for other widths.
    #[test]
    fn pad_vec4_and_copy_match_reference() {
        let mut rng = Rng::fresh("pad_vec4_and_copy_match_reference");
        let (v4, v1, copy) = ("pad_x4_f32", "pad_f32", "copy");
        // (x shape, attrs, like shape, expected [top, bottom, left, right], mode, value, kernel)
        type Case = (
            [usize; 4],
            Value,
            Option<[usize; 4]>,
            [i64; 4],
            &'static str,
            f32,
            &'static str,
        );
        let c = "constant";
        let cases: Vec<Case> = vec![
            (
                [2, 3, 5, 8],
                json!({"pads": [1, 2, 0, 4]}),
                None,
                [1, 2, 0, 4],
                c,
                0.0,
                v4,
            ),
            (
                [1, 5, 3, 8],
                json!({"pads": [2, 0, 1, 3], "value": 1.5}),
                None,
                [2, 0, 1, 3],
                c,
                1.5,
                v4,
            ),
            (
                [2, 3, 7, 4],
                json!({"pads": [0, 1, 2, 2]}),
                None,
                [0, 1, 2, 2],
                c,
                0.0,
                v4,
            ),
            (
                [1, 3, 5, 12],
                json!({"pads": [1, 1, 3, 1]}),
                None,
                [1, 1, 3, 1],
                c,
                0.0,
                v4,
            ),
            (
                [2, 5, 5, 12],
                json!({"pads": [-1, -2, -1, -3], "value": -1.0}),
                None,
                [-1, -2, -1, -3],
                c,
                -1.0,
                v4,
            ),
            (
                [1, 3, 6, 8],
                json!({"pads": [-2, 1, -4, 4]}),
                None,
                [-2, 1, -4, 4],
                c,
                0.0,
                v4,
            ),
            (
                [2, 3, 5, 8],
                json!({"pads": [4, 4, 2, 6], "mode": "reflect"}),
                None,
                [4, 4, 2, 6],
                "reflect",
                0.0,
                v4,
            ),
            (
                [1, 5, 3, 4],
                json!({"pads": [5, 1, 3, 9], "mode": "replicate"}),
                None,
                [5, 1, 3, 9],
                "replicate",
                0.0,
                v4,
            ),
            (
                [2, 3, 5, 8],
                json!({"pads": [5, 2, 7, 1], "mode": "circular"}),
                None,
                [5, 2, 7, 1],
                "circular",
                0.0,
                v4,
            ),
            (
                [2, 3, 5, 4],
                json!({}),
                Some([1, 1, 8, 12]),
                [1, 2, 4, 4],
                c,
                0.0,
                v4,
            ),
            (
                [2, 5, 5, 8],
                json!({"value": 2.0}),
                Some([1, 1, 7, 12]),
                [1, 1, 2, 2],
                c,
                2.0,
                v4,
            ),
            // all-zero pads: one copy, whatever the width
            (
                [2, 3, 5, 7],
                json!({"pads": [0, 0, 0, 0]}),
                None,
                [0, 0, 0, 0],
                c,
                0.0,
                copy,
            ),
            (
                [2, 5, 3, 8],
                json!({}),
                Some([1, 1, 3, 8]),
                [0, 0, 0, 0],
                c,
                0.0,
                copy,
            ),
            (
                [1, 3, 3, 5],
                json!({"mode": "reflect"}),
                Some([1, 1, 3, 5]),
                [0, 0, 0, 0],
                "reflect",
                0.0,
                copy,
            ),
            // a width not a multiple of 4
            (
                [2, 3, 5, 8],
                json!({"pads": [0, 0, 1, 2]}),
                None,
                [0, 0, 1, 2],
                c,
                0.0,
                v1,
            ),
            (
                [1, 3, 5, 6],
                json!({"pads": [1, 0, 1, 1], "mode": "replicate"}),
                None,
                [1, 0, 1, 1],
                "replicate",
                0.0,
                v1,
            ),
        ];
        for (shape, attrs, like, amounts, mode, value, kernel) in cases {
            let case = format!("{shape:?} {attrs} like {like:?}");
            let x =
                Tensor::new(shape.to_vec(), rng.vec(shape.iter().product(), -2.0, 2.0)).unwrap();
            let mut ins = vec![x.clone()];
            if let Some(l) = like {
                ins.push(Tensor::new(l.to_vec(), rng.vec(l.iter().product(), -2.0, 2.0)).unwrap());
            }
            let shapes: Vec<Vec<usize>> = ins.iter().map(|t| t.shape.clone()).collect();
            assert_eq!(
                dispatched_entries("pad", attrs.clone(), &shapes, 1),
                [kernel],
                "{case}: kernel"
            );
            let got = run_op("pad", attrs.clone(), &[], &ins, 1).unwrap();
            let want = pad_ref(&x, amounts, mode, value);
            assert_eq!(got[0].shape, want.shape, "{case}: shape");
            assert_eq!(
                got[0].data, want.data,
                "{case}: padding is a copy, must be exact"
            );
        }
    }

    /// Outputs of PyTorch 2.x `F.pad(x, (left, right, top, bottom), mode)` for
    /// x = arange(6) as 2x3.
    #[test]
    fn pad_matches_torch_values() {
        let x = Tensor::new(vec![1, 1, 2, 3], (0..6).map(|v| v as f32).collect()).unwrap();
        #[rustfmt::skip]
        let cases: Vec<(Value, [usize; 2], Vec<f32>)> = vec![
            (json!({"pads": [1, 0, 2, 1], "mode": "reflect"}), [3, 6],
                vec![5., 4., 3., 4., 5., 4., 2., 1., 0., 1., 2., 1., 5., 4., 3., 4., 5., 4.]),
            (json!({"pads": [1, 1, 1, 2], "mode": "replicate"}), [4, 6],
                vec![0., 0., 1., 2., 2., 2., 0., 0., 1., 2., 2., 2., 3., 3., 4., 5., 5., 5., 3., 3., 4., 5., 5., 5.]),
            (json!({"pads": [2, 1, 3, 1], "mode": "circular"}), [5, 7],
                vec![0., 1., 2., 0., 1., 2., 0., 3., 4., 5., 3., 4., 5., 3., 0., 1., 2., 0., 1., 2., 0.,
                     3., 4., 5., 3., 4., 5., 3., 0., 1., 2., 0., 1., 2., 0.]),
            (json!({"pads": [0, -1, -1, 1], "value": 9.0}), [1, 3], vec![1., 2., 9.]),
        ];
        for (attrs, [oh, ow], want) in cases {
            let got = run_op("pad", attrs.clone(), &[], std::slice::from_ref(&x), 1).unwrap();
            assert_eq!(got[0].shape, vec![1, 1, oh, ow], "{attrs}");
            assert_eq!(got[0].data, want, "{attrs}");
        }
    }

    fn expect_err(attrs: Value, inputs: &[Tensor], words: &[&str]) {
        match run_op("pad", attrs.clone(), &[], inputs, 1) {
            Ok(_) => panic!("pad {attrs}: accepted, expected an error mentioning {words:?}"),
            Err(e) => {
                let msg = e.to_string();
                for w in words {
                    assert!(
                        msg.contains(w),
                        "pad {attrs}: error {msg:?} does not mention {w:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn pad_rejects_like_smaller_than_input() {
        let x = Tensor::zeros(vec![1, 2, 5, 7]);
        expect_err(
            json!({}),
            &[x.clone(), Tensor::zeros(vec![1, 2, 4, 9])],
            &["smaller"],
        );
        expect_err(
            json!({}),
            &[x.clone(), Tensor::zeros(vec![1, 2, 6, 6])],
            &["smaller"],
        );
    }

    #[test]
    fn pad_rejects_pads_with_like() {
        let x = Tensor::zeros(vec![1, 2, 5, 7]);
        expect_err(
            json!({"pads": [0, 0, 0, 0]}),
            &[x.clone(), Tensor::zeros(vec![1, 2, 6, 8])],
            &["pads", "like"],
        );
    }

    #[test]
    fn pad_rejects_bad_attributes() {
        let x = Tensor::zeros(vec![1, 2, 5, 7]);
        let one = std::slice::from_ref(&x);
        expect_err(
            json!({"pads": [1, 1, 1, 1], "mode": "symmetric"}),
            one,
            &["mode"],
        );
        expect_err(
            json!({"pads": [1, 1, 1, 1], "fill": 0}),
            one,
            &["unknown attribute 'fill'"],
        );
        expect_err(json!({"pads": [1, 1]}), one, &["pads"]);
        expect_err(json!({"pads": [1, 1.5, 1, 1]}), one, &["pads"]);
        expect_err(
            json!({"pads": [1, 1, 1, 1], "value": "zero"}),
            one,
            &["value"],
        );
        expect_err(
            json!({"pads": [1, 1, 1, 1], "mode": "reflect", "value": 0.0}),
            one,
            &["value", "constant"],
        );
        for mode in ["reflect", "replicate", "circular"] {
            expect_err(
                json!({"pads": [1, -1, 1, 1], "mode": mode}),
                one,
                &["negative", "constant"],
            );
        }
        // reflect needs pad < size, circular pad <= size.
        expect_err(
            json!({"pads": [5, 0, 0, 0], "mode": "reflect"}),
            one,
            &["reflect", "along H of size 5"],
        );
        expect_err(
            json!({"pads": [0, 0, 1, 7], "mode": "reflect"}),
            one,
            &["reflect", "along W of size 7"],
        );
        expect_err(
            json!({"pads": [6, 0, 0, 0], "mode": "circular"}),
            one,
            &["circular", "along H"],
        );
        // Cropping everything away.
        expect_err(json!({"pads": [-3, -2, 0, 0]}), one, &["crop", "nothing"]);
    }

    /// A `pad` like a same-sized input passes x through: in the middle of a graph the session
    /// records nothing for it and later nodes read x's buffer (which must live long enough);
    /// as a graph output it is still written.
    #[test]
    fn pad_by_nothing_passes_through_without_a_dispatch() {
        use crate::exec::{Model, Session};
        use crate::graph::{Graph, NodeSpec};
        let mut rng = Rng::new(11);
        let x = Tensor::new(vec![2, 3, 5, 7], rng.vec(2 * 3 * 5 * 7, -1.0, 1.0)).unwrap();
        let like = Tensor::new(vec![2, 3, 5, 7], rng.vec(2 * 3 * 5 * 7, -1.0, 1.0)).unwrap();
        let node = |name: &str, op: &str, ins: &[&str], out: &str| NodeSpec {
            name: name.into(),
            op: op.into(),
            inputs: ins.iter().map(|s| s.to_string()).collect(),
            outputs: vec![out.into()],
            attrs: json!({}).as_object().cloned().unwrap(),
            params: Default::default(),
        };
        let base = crate::testing::one_node_graph("pad", 2, 1, json!({}), &[]);
        // in0 -relu-> r -pad(like in1)-> p -add(r)-> s -relu-> out0; also p itself as out1.
        for p_is_output in [false, true] {
            let mut g: Graph = base.clone();
            g.nodes = vec![
                node("first", "relu", &["in0"], "r"),
                node("pad_by_nothing", "pad", &["r", "in1"], "p"),
                node("sum", "add", &["p", "r"], "s"),
                node("last", "relu", &["s"], "out0"),
            ];
            if p_is_output {
                let mut o1 = g.outputs[0].clone();
                o1.name = "p".into();
                g.outputs.push(o1);
            }
            let model = Model::from_graph(&crate::testing::gpu(), g, "test graph").unwrap();
            let named = [("in0", &x), ("in1", &like)];
            let mut session = Session::for_inputs(&model, &named).unwrap();
            // Two one-step nodes (relu; add and relu, one chain: graph::passes::fuse_elementwise),
            // plus the pad's copy where it is a graph output.
            assert_eq!(
                session.step_nodes().len(),
                if p_is_output { 3 } else { 2 },
                "steps recorded (pad as graph output: {p_is_output})"
            );
            let out = session.run(&named).unwrap();
            let relu: Vec<f32> = x.data.iter().map(|v| v.max(0.0)).collect();
            let want: Vec<f32> = relu.iter().map(|v| (2.0 * v).max(0.0)).collect();
            assert_eq!(out[0].1.data, want);
            if p_is_output {
                assert_eq!(out[1].1.data, relu);
            }
        }
    }
}
