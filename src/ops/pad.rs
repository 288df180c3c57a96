//! `pad` (`shaders/pad.wgsl`): constant padding along H and W, by explicit amounts or up to the
//! size of a second input (as UNets do before concatenating an upsampled map with a skip).

use super::{fbits, grid_1d, nchw, numel, Bind, BuildCtx, Op, Shape, Step};
use crate::device::Kernel;
use crate::error::Result;
use std::sync::Arc;

const FAMILY: &str = "pad";
const WGSL: &str = include_str!("../../shaders/pad.wgsl");

/// Where the padding amounts come from.
#[derive(Clone, Copy, Debug)]
enum Pads {
    /// Attribute `pads` [top, bottom, left, right].
    Fixed([usize; 4]),
    /// Centre `x` in the second input's H, W (extra row/column at the bottom/right).
    Like,
}

struct Pad {
    kernel: Arc<Kernel>,
    pads: Pads,
    value: f32,
}

/// `pad`: x [, like] → y, attributes `pads` [top, bottom, left, right] (absent with `like`;
/// default all 0) and `value` (default 0.0).
pub fn build_pad(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=2, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let has_pads = attrs.has("pads");
    let p = attrs.usizes("pads", 4, &[0, 0, 0, 0])?;
    let value = attrs.f32("value", 0.0)?;
    attrs.finish("pad")?;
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
    let kernel = ctx.kernel(FAMILY, WGSL, "pad_f32", &[])?;
    Ok(Box::new(Pad {
        kernel,
        pads,
        value,
    }))
}

impl Pad {
    /// [top, bottom, left, right] for these input shapes.
    fn amounts(&self, inputs: &[Shape]) -> std::result::Result<[usize; 4], String> {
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
                let (dh, dw) = (lh - h, lw - w);
                Ok([dh / 2, dh - dh / 2, dw / 2, dw - dw / 2])
            }
        }
    }
}

impl Op for Pad {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        let [n, c, h, w] = nchw(&inputs[0], "input x")?;
        let [t, b, l, r] = self.amounts(inputs)?;
        let (Some(oh), Some(ow)) = (
            h.checked_add(t).and_then(|v| v.checked_add(b)),
            w.checked_add(l).and_then(|v| v.checked_add(r)),
        ) else {
            return Err(format!("pads [{t}, {b}, {l}, {r}] overflow"));
        };
        let out = vec![n, c, oh, ow];
        if numel(&out) > u32::MAX as usize || oh > u32::MAX as usize || ow > u32::MAX as usize {
            return Err(format!("output {out:?} has more than 2^32 - 1 elements"));
        }
        Ok(vec![out])
    }

    fn encode(&self, inputs: &[Shape], outputs: &[Shape]) -> Vec<Step> {
        let (h, w) = (inputs[0][2], inputs[0][3]);
        let (oh, ow) = (outputs[0][2], outputs[0][3]);
        // Shapes were checked by output_shapes.
        let [t, _, l, _] = self.amounts(inputs).unwrap_or([0; 4]);
        let n = numel(&outputs[0]);
        vec![Step::Dispatch {
            kernel: self.kernel.clone(),
            uniform: vec![
                n as u32,
                h as u32,
                w as u32,
                oh as u32,
                ow as u32,
                t as u32,
                l as u32,
                fbits(self.value),
            ],
            binds: vec![Bind::Input(0), Bind::Output(0)],
            workgroups: grid_1d(n, 256),
        }]
    }
}

#[cfg(test)]
mod tests {
    use crate::exec::Tensor;
    use crate::testing::{run_op, Rng};
    use serde_json::{json, Value};

    fn pad_ref(x: &Tensor, [t, b, l, r]: [usize; 4], value: f32) -> Tensor {
        let [n, c, h, w] = [x.shape[0], x.shape[1], x.shape[2], x.shape[3]];
        let (oh, ow) = (h + t + b, w + l + r);
        let mut y = Tensor::new(vec![n, c, oh, ow], vec![value; n * c * oh * ow]).unwrap();
        for p in 0..n * c {
            for i in 0..h {
                for j in 0..w {
                    y.data[(p * oh + i + t) * ow + j + l] = x.data[(p * h + i) * w + j];
                }
            }
        }
        y
    }

    #[test]
    fn pad_matches_reference() {
        let mut rng = Rng::fresh("pad_matches_reference");
        // (x shape, attrs, like shape, expected [top, bottom, left, right], value)
        type Case = ([usize; 4], Value, Option<[usize; 4]>, [usize; 4], f32);
        let cases: Vec<Case> = vec![
            (
                [2, 3, 5, 7],
                json!({"pads": [1, 2, 0, 3]}),
                None,
                [1, 2, 0, 3],
                0.0,
            ),
            (
                [1, 5, 4, 6],
                json!({"pads": [2, 0, 3, 1], "value": 1.5}),
                None,
                [2, 0, 3, 1],
                1.5,
            ),
            ([2, 1, 1, 9], json!({"pads": 2}), None, [2, 2, 2, 2], 0.0),
            ([1, 7, 3, 3], json!({}), None, [0, 0, 0, 0], 0.0),
            // Pad to like: odd differences put the extra row/column at the bottom/right.
            (
                [2, 13, 5, 7],
                json!({}),
                Some([1, 1, 8, 12]),
                [1, 2, 2, 3],
                0.0,
            ),
            (
                [2, 3, 5, 7],
                json!({"value": 1.5}),
                Some([2, 5, 6, 7]),
                [0, 1, 0, 0],
                1.5,
            ),
            (
                [1, 3, 1, 1],
                json!({"value": -2.0}),
                Some([1, 3, 4, 5]),
                [1, 2, 2, 2],
                -2.0,
            ),
            (
                [1, 2, 4, 4],
                json!({}),
                Some([1, 2, 4, 4]),
                [0, 0, 0, 0],
                0.0,
            ),
        ];
        for (shape, attrs, like, amounts, value) in cases {
            let x =
                Tensor::new(shape.to_vec(), rng.vec(shape.iter().product(), -2.0, 2.0)).unwrap();
            let mut ins = vec![x.clone()];
            if let Some(l) = like {
                ins.push(Tensor::new(l.to_vec(), rng.vec(l.iter().product(), -2.0, 2.0)).unwrap());
            }
            let got = run_op("pad", attrs.clone(), &[], &ins, 1).unwrap();
            let want = pad_ref(&x, amounts, value);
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
        expect_err(
            json!({"pads": [1, 1, 1, 1], "mode": "reflect"}),
            std::slice::from_ref(&x),
            &["unknown attribute 'mode'"],
        );
        expect_err(
            json!({"pads": [1, -1, 1, 1]}),
            std::slice::from_ref(&x),
            &["pads"],
        );
        expect_err(json!({"pads": [1, 1]}), std::slice::from_ref(&x), &["pads"]);
        expect_err(
            json!({"pads": [1, 1, 1, 1], "value": "zero"}),
            std::slice::from_ref(&x),
            &["value"],
        );
    }
}
