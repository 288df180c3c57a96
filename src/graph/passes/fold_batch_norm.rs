//! Folds inference-mode `batch_norm` into the `conv2d` that feeds it:
//! `W'[o] = W[o]·s[o]`, `b'[o] = (b[o] − mean[o])·s[o] + beta[o]`, `s = gamma / sqrt(var + eps)`.
//! New parameter tensors are created (the originals may be shared with other nodes).

use super::sole_plain_conv_producer;
use crate::error::{Error, Result};
use crate::graph::{Graph, ParamTensor};

pub fn fold_batch_norm(graph: &mut Graph) -> Result<()> {
    loop {
        let found = graph.nodes.iter().enumerate().find_map(|(bi, n)| {
            if n.op != "batch_norm" || n.inputs.len() != 1 {
                return None;
            }
            sole_plain_conv_producer(graph, &n.inputs[0]).map(|ci| (bi, ci))
        });
        let Some((bi, ci)) = found else { return Ok(()) };
        let bn = graph.nodes[bi].clone();
        let conv = graph.nodes[ci].clone();
        let param = |node: &crate::graph::NodeSpec, role: &str| -> Result<ParamTensor> {
            let name = node
                .params
                .get(role)
                .ok_or_else(|| Error::graph(&node.name, format!("missing parameter '{role}'")))?;
            graph.params.get(name).cloned().ok_or_else(|| {
                Error::graph_tensor(Some(&node.name), name, "parameter tensor not in file")
            })
        };
        let eps = match bn.attrs.get("eps") {
            None => 1e-5,
            Some(v) => v
                .as_f64()
                .ok_or_else(|| Error::graph(&bn.name, "attribute 'eps' must be a number"))?,
        };
        let w = param(&conv, "weight")?;
        let (gamma, beta, mean, var) = (
            param(&bn, "weight")?,
            param(&bn, "bias")?,
            param(&bn, "running_mean")?,
            param(&bn, "running_var")?,
        );
        let out_ch = w.shape.first().copied().unwrap_or(0);
        for (role, p) in [
            ("weight", &gamma),
            ("bias", &beta),
            ("running_mean", &mean),
            ("running_var", &var),
        ] {
            if p.shape != [out_ch] {
                return Err(Error::graph(
                    &bn.name,
                    format!(
                        "parameter '{role}' has shape {:?}, expected [{out_ch}] (channels of '{}')",
                        p.shape, conv.name
                    ),
                ));
            }
        }
        let bias = match conv.params.get("bias") {
            Some(_) => param(&conv, "bias")?.data,
            None => vec![0.0; out_ch],
        };
        if bias.len() != out_ch || out_ch == 0 || w.data.len() % out_ch != 0 {
            return Err(Error::graph(
                &conv.name,
                format!(
                    "weight {:?} and bias [{}] do not agree",
                    w.shape,
                    bias.len()
                ),
            ));
        }
        let per_out = w.data.len() / out_ch;
        let mut new_w = w.data.clone();
        let mut new_b = vec![0f32; out_ch];
        for o in 0..out_ch {
            let s = gamma.data[o] as f64 / (var.data[o] as f64 + eps).sqrt();
            for v in &mut new_w[o * per_out..(o + 1) * per_out] {
                *v = (*v as f64 * s) as f32;
            }
            new_b[o] = ((bias[o] as f64 - mean.data[o] as f64) * s + beta.data[o] as f64) as f32;
        }
        let w_name = format!("{}/weight+{}", conv.name, bn.name);
        let b_name = format!("{}/bias+{}", conv.name, bn.name);
        graph.params.insert(
            w_name.clone(),
            ParamTensor {
                shape: w.shape.clone(),
                data: new_w,
            },
        );
        graph.params.insert(
            b_name.clone(),
            ParamTensor {
                shape: vec![out_ch],
                data: new_b,
            },
        );
        let c = &mut graph.nodes[ci];
        c.params.insert("weight".into(), w_name);
        c.params.insert("bias".into(), b_name);
        c.outputs = bn.outputs.clone();
        graph.nodes.remove(bi);
    }
}
