//! Fuses an activation node (`relu`, `sigmoid`, `softplus`) into the epilogue of the `conv2d`
//! that feeds it, saving one pass over the tensor.

use super::sole_plain_conv_producer;
use crate::error::Result;
use crate::graph::Graph;
use serde_json::Value;

pub fn fuse_activation(graph: &mut Graph) -> Result<()> {
    loop {
        let found = graph.nodes.iter().enumerate().find_map(|(ai, n)| {
            if !matches!(n.op.as_str(), "relu" | "sigmoid" | "softplus")
                || n.inputs.len() != 1
                || n.outputs.len() != 1
            {
                return None;
            }
            // Leave a node with attributes we do not know to the op itself, which reports them.
            if n.attrs.keys().any(|k| k != "beta" && k != "threshold")
                || (n.op != "softplus" && !n.attrs.is_empty())
            {
                return None;
            }
            sole_plain_conv_producer(graph, &n.inputs[0]).map(|ci| (ai, ci))
        });
        let Some((ai, ci)) = found else { return Ok(()) };
        let act = graph.nodes[ai].clone();
        let conv = &mut graph.nodes[ci];
        conv.attrs
            .insert("activation".into(), Value::String(act.op.clone()));
        if act.op == "softplus" {
            for (from, to) in [
                ("beta", "softplus_beta"),
                ("threshold", "softplus_threshold"),
            ] {
                if let Some(v) = act.attrs.get(from) {
                    conv.attrs.insert(to.into(), v.clone());
                }
            }
        }
        conv.outputs = act.outputs.clone();
        graph.nodes.remove(ai);
    }
}
