//! `concat` along channels. NCHW makes each input's block per batch item contiguous in the
//! output, so the op is a list of buffer copies and needs no shader.

use super::{nchw, numel, Bind, BuildCtx, Op, Shape, Step};
use crate::error::Result;

struct Concat;

/// `concat`: inputs `[N, Cᵢ, H, W]` → `[N, ΣCᵢ, H, W]`; attribute `axis` must be 1.
pub fn build_concat(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=64, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let axis = attrs.usize("axis", 1)?;
    attrs.finish("concat")?;
    if axis != 1 {
        return Err(ctx.err(format!("only axis 1 (channels) is supported, got {axis}")));
    }
    Ok(Box::new(Concat))
}

impl Op for Concat {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        let [n, _, h, w] = nchw(&inputs[0], "input 0")?;
        let mut c = 0;
        for (i, s) in inputs.iter().enumerate() {
            let [ni, ci, hi, wi] = nchw(s, &format!("input {i}"))?;
            if (ni, hi, wi) != (n, h, w) {
                return Err(format!(
                    "input {i} is {s:?} but input 0 is {:?}: N, H and W must agree",
                    inputs[0]
                ));
            }
            c += ci;
        }
        Ok(vec![vec![n, c, h, w]])
    }

    fn encode(&self, inputs: &[Shape], outputs: &[Shape]) -> Vec<Step> {
        let [n, c_total, h, w] = [outputs[0][0], outputs[0][1], outputs[0][2], outputs[0][3]];
        let plane = (h * w * 4) as u64;
        let mut steps = Vec::new();
        for b in 0..n {
            let mut c_off = 0;
            for (i, s) in inputs.iter().enumerate() {
                let ci = s[1];
                if numel(s) > 0 {
                    steps.push(Step::Copy {
                        src: Bind::Input(i),
                        src_offset: (b * ci) as u64 * plane,
                        dst: Bind::Output(0),
                        dst_offset: (b * c_total + c_off) as u64 * plane,
                        size: ci as u64 * plane,
                    });
                }
                c_off += ci;
            }
        }
        steps
    }
}

#[cfg(test)]
mod tests {
    use crate::exec::Tensor;
    use crate::testing::{run_op, Rng};
    use serde_json::json;

    #[test]
    fn concat_matches_reference() {
        let mut rng = Rng::fresh("concat_matches_reference");
        let (n, h, w) = (2, 3, 5);
        let chans = [1, 2, 5];
        let ins: Vec<Tensor> = chans
            .iter()
            .map(|&c| Tensor::new(vec![n, c, h, w], rng.vec(n * c * h * w, -1.0, 1.0)).unwrap())
            .collect();
        let got = run_op("concat", json!({"axis": 1}), &[], &ins, 1).unwrap();
        let mut want = Vec::new();
        for b in 0..n {
            for (t, &c) in ins.iter().zip(&chans) {
                want.extend_from_slice(&t.data[b * c * h * w..(b + 1) * c * h * w]);
            }
        }
        assert_eq!(got[0].shape, vec![n, 8, h, w]);
        assert_eq!(got[0].data, want, "concat is a copy: exact");
    }
}
