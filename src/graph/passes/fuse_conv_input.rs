//! Fuses a decoder's input into the `conv2d` that reads it: `conv2d(concat(a, b))` where one
//! of `a`, `b` may be `[pad(]upsample_nearest|upsample_bilinear(x)[)]` becomes one `conv2d`
//! whose input is read from `a` and `x` directly (virtual concat, upsampling and zero padding on
//! the fly), so the concatenated, upsampled and padded tensors are never written.
//!
//! The conv node gets inputs `[a', b', like...]` (`a'`, `b'` the concat's sources with the
//! transformed one replaced by `x`; then the upsample's and pad's reference tensors, if they
//! are not already listed) and the attribute `fused_input` (SPEC.md, "conv2d"):
//! `{"transformed": k, "upsample": {"op", "attrs", "like"}, "pad": {"attrs", "like"}}`, `k` the
//! index of the transformed source, `like` an index into the conv's inputs; a plain virtual
//! concat is `{}`. The conv builds the upsample and pad ops from these and asks them
//! (`Op::input_transform`) what to compute, so the arithmetic stays theirs.
//!
//! What is absorbed is a choice ([`Absorb`]): [`run_all`](super::run_all) absorbs the concat only
//! (`Absorb::Concat`). Measured on lavapipe (BENCHMARKS.md, "Fused decoder inputs"), reading an
//! upsampled source through the transform inside the conv costs far more than it saves: every
//! input element is interpolated again for each output channel tile and each window row that
//! reads it (four gathered loads each, where lavapipe loads a storage buffer lane by lane), and
//! the source runs the scalar kernel instead of the vec4 ones; NCNN-conf's full-resolution
//! decoder conv took 3.4x as long. `Absorb::Transforms` (the kernels, tested) is for devices
//! where loads are cheap.
//!
//! Fires only where nothing else can see the removed tensors: the concat and every node of the
//! chain have one reader and are no graph output; the concat joins exactly two tensors along
//! channels; the pad is constant-zero without cropping; the conv is a plain ungrouped `conv2d`
//! without a fused input yet.

use crate::error::Result;
use crate::graph::{Graph, NodeSpec};
use serde_json::{json, Map, Value};

/// The node producing `tensor`, if it is `op` (one of), has one output, one reader and is no
/// graph output.
fn sole_producer(graph: &Graph, tensor: &str, ops: &[&str]) -> Option<usize> {
    let i = graph
        .nodes
        .iter()
        .position(|n| n.outputs.iter().any(|t| t == tensor))?;
    let n = &graph.nodes[i];
    (ops.contains(&n.op.as_str()) && n.outputs.len() == 1 && graph.readers(tensor) == 1)
        .then_some(i)
}

/// A pad the conv can apply: zeros (mode constant, value 0) and no negative amount.
fn zero_pad(node: &NodeSpec) -> bool {
    let keys_ok = node
        .attrs
        .keys()
        .all(|k| ["pads", "mode", "value"].contains(&k.as_str()));
    let mode_ok = node
        .attrs
        .get("mode")
        .is_none_or(|m| m.as_str() == Some("constant"));
    let value_ok = node
        .attrs
        .get("value")
        .is_none_or(|v| v.as_f64() == Some(0.0));
    let pads_ok = match node.attrs.get("pads") {
        None => true,
        Some(Value::Number(n)) => n.as_i64().is_some_and(|v| v >= 0),
        Some(Value::Array(a)) => a.iter().all(|v| v.as_i64().is_some_and(|v| v >= 0)),
        Some(_) => false,
    };
    keys_ok && mode_ok && value_ok && pads_ok && (1..=2).contains(&node.inputs.len())
}

/// What one concat source is made of: (pad node, upsample node), either absent.
fn chain(graph: &Graph, tensor: &str) -> (Option<usize>, Option<usize>) {
    let pad = sole_producer(graph, tensor, &["pad"]).filter(|&i| zero_pad(&graph.nodes[i]));
    let up_tensor = pad.map_or(tensor, |i| graph.nodes[i].inputs[0].as_str());
    let up = sole_producer(graph, up_tensor, &["upsample_nearest", "upsample_bilinear"])
        .filter(|&i| (1..=2).contains(&graph.nodes[i].inputs.len()));
    match up {
        // A pad alone is no upsampling: leave it (it passes through or runs as its own node).
        None => (None, None),
        Some(u) => (pad, Some(u)),
    }
}

/// What [`fuse_conv_input`] moves into the conv.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Absorb {
    /// The concat only: the conv reads the two tensors it joined.
    Concat,
    /// The concat and one source's upsample and zero pad.
    Transforms,
}

/// One rewrite: (conv, nodes to remove, new conv inputs, fused_input attribute).
fn find(graph: &Graph, absorb: Absorb) -> Option<(usize, Vec<usize>, Vec<String>, Value)> {
    graph.nodes.iter().enumerate().find_map(|(ci, conv)| {
        if conv.op != "conv2d"
            || conv.inputs.len() != 1
            || conv.attrs.contains_key("fused_input")
            || conv
                .attrs
                .get("groups")
                .is_some_and(|g| g.as_u64() != Some(1))
        {
            return None;
        }
        let cat = sole_producer(graph, &conv.inputs[0], &["concat"])?;
        let cat_node = &graph.nodes[cat];
        if cat_node.inputs.len() != 2
            || cat_node.attrs.keys().any(|k| k != "axis")
            || cat_node
                .attrs
                .get("axis")
                .is_some_and(|a| a.as_u64() != Some(1))
        {
            return None;
        }
        let chains: Vec<_> = cat_node
            .inputs
            .iter()
            .map(|t| match absorb {
                Absorb::Concat => (None, None),
                Absorb::Transforms => chain(graph, t),
            })
            .collect();
        let transformed: Vec<usize> = (0..2).filter(|&k| chains[k].1.is_some()).collect();
        let mut inputs = cat_node.inputs.clone();
        let mut remove = vec![cat];
        let fused = match transformed.as_slice() {
            [] => json!({}),
            [k] => {
                let k = *k;
                let (pad, up) = chains[k];
                let up = up?;
                let up_node = &graph.nodes[up];
                inputs[k] = up_node.inputs[0].clone();
                let mut like_index = |t: Option<&String>| -> Value {
                    match t {
                        None => Value::Null,
                        Some(t) => {
                            let i = inputs.iter().position(|x| x == t).unwrap_or_else(|| {
                                inputs.push(t.clone());
                                inputs.len() - 1
                            });
                            json!(i)
                        }
                    }
                };
                let mut f = Map::new();
                f.insert("transformed".into(), json!(k));
                let up_like = like_index(up_node.inputs.get(1));
                f.insert(
                    "upsample".into(),
                    json!({"op": up_node.op, "attrs": up_node.attrs, "like": up_like}),
                );
                remove.push(up);
                if let Some(p) = pad {
                    let pad_node = &graph.nodes[p];
                    let pad_like = like_index(pad_node.inputs.get(1));
                    f.insert(
                        "pad".into(),
                        json!({"attrs": pad_node.attrs, "like": pad_like}),
                    );
                    remove.push(p);
                }
                Value::Object(f)
            }
            // Two transformed sources: the conv reads one at most.
            _ => return None,
        };
        Some((ci, remove, inputs, fused))
    })
}

pub fn fuse_conv_input(graph: &mut Graph, absorb: Absorb) -> Result<()> {
    while let Some((ci, mut remove, inputs, fused)) = find(graph, absorb) {
        let conv = &mut graph.nodes[ci];
        conv.inputs = inputs;
        conv.attrs.insert("fused_input".into(), fused);
        // Highest index first, so the others stay valid. The conv follows every removed node
        // (it reads their results), so the order stays topological.
        remove.sort_unstable();
        for i in remove.into_iter().rev() {
            graph.nodes.remove(i);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{fuse_conv_input, Absorb};
    use crate::graph::{Dim, Graph, NodeSpec, ValueInfo};
    use serde_json::{json, Value};

    fn node(name: &str, op: &str, inputs: &[&str], attrs: Value) -> NodeSpec {
        NodeSpec {
            name: name.into(),
            op: op.into(),
            inputs: inputs.iter().map(|s| s.to_string()).collect(),
            outputs: vec![name.into()],
            attrs: attrs.as_object().cloned().unwrap_or_default(),
            params: Default::default(),
        }
    }

    fn info(name: &str) -> ValueInfo {
        ValueInfo {
            name: name.into(),
            dtype: "f32".into(),
            shape: (0..4).map(|i| Dim::Sym(format!("{name}{i}"))).collect(),
        }
    }

    /// A UNet decoder step: conv(concat(skip, pad(upsample_bilinear(x), like skip))).
    fn decoder(outputs: &[&str]) -> Graph {
        let mut g = Graph {
            provenance: Value::Null,
            inputs: vec![info("skip"), info("x")],
            outputs: outputs.iter().map(|o| info(o)).collect(),
            nodes: vec![
                node(
                    "up",
                    "upsample_bilinear",
                    &["x"],
                    json!({"align_corners": true}),
                ),
                node("pad", "pad", &["up", "skip"], json!({})),
                node("cat", "concat", &["skip", "pad"], json!({})),
                node("conv", "conv2d", &["cat"], json!({"padding": [1, 1]})),
            ],
            params: Default::default(),
        };
        g.validate_and_sort().unwrap();
        g
    }

    fn ops(g: &Graph) -> Vec<&str> {
        g.nodes.iter().map(|n| n.op.as_str()).collect()
    }

    #[test]
    fn fuse_conv_input_fires_on_a_decoder_step() {
        let mut g = decoder(&["conv"]);
        fuse_conv_input(&mut g, Absorb::Transforms).unwrap();
        assert_eq!(ops(&g), ["conv2d"]);
        let conv = &g.nodes[0];
        assert_eq!(conv.inputs, ["skip", "x"]);
        let f = &conv.attrs["fused_input"];
        assert_eq!(f["transformed"], json!(1));
        assert_eq!(f["upsample"]["op"], json!("upsample_bilinear"));
        assert_eq!(f["upsample"]["attrs"], json!({"align_corners": true}));
        assert_eq!(f["upsample"]["like"], Value::Null);
        // The pad's reference is the skip, conv input 0.
        assert_eq!(f["pad"]["like"], json!(0));
        for t in ["up", "pad", "cat"] {
            assert_eq!(g.readers(t), 0, "{t} still read");
        }
    }

    #[test]
    fn fuse_conv_input_keeps_what_others_read() {
        // The concat is a graph output: nothing fuses.
        let mut g = decoder(&["conv", "cat"]);
        fuse_conv_input(&mut g, Absorb::Transforms).unwrap();
        assert_eq!(ops(&g), ["upsample_bilinear", "pad", "concat", "conv2d"]);
        // The concat read by another node: nothing fuses.
        let mut g = decoder(&["conv"]);
        g.nodes.push(node("other", "relu", &["cat"], json!({})));
        g.outputs.push(info("other"));
        g.validate_and_sort().unwrap();
        fuse_conv_input(&mut g, Absorb::Transforms).unwrap();
        assert_eq!(
            ops(&g),
            ["upsample_bilinear", "pad", "concat", "conv2d", "relu"]
        );
        // The upsampled tensor is a graph output: the concat still goes (a virtual concat of
        // the skip and the pad's output), the upsample and pad stay.
        let mut g = decoder(&["conv", "up"]);
        fuse_conv_input(&mut g, Absorb::Transforms).unwrap();
        assert_eq!(ops(&g), ["upsample_bilinear", "pad", "conv2d"]);
        assert_eq!(g.nodes[2].inputs, ["skip", "pad"]);
        assert_eq!(g.nodes[2].attrs["fused_input"], json!({}));
    }

    #[test]
    fn fuse_conv_input_refuses_what_the_conv_cannot_read() {
        // A pad by a non-zero value, a reflect pad: the conv reads the pad's output as it is.
        for attrs in [json!({"value": 1.0}), json!({"mode": "reflect"})] {
            let mut g = decoder(&["conv"]);
            g.nodes[1].attrs = attrs.as_object().cloned().unwrap();
            fuse_conv_input(&mut g, Absorb::Transforms).unwrap();
            assert_eq!(ops(&g), ["upsample_bilinear", "pad", "conv2d"], "{attrs}");
            assert_eq!(g.nodes[2].inputs, ["skip", "pad"]);
        }
        // Grouped convs, gated convs and three-way concats are left alone.
        let mut g = decoder(&["conv"]);
        g.nodes[3].attrs.insert("groups".into(), json!(2));
        fuse_conv_input(&mut g, Absorb::Transforms).unwrap();
        assert_eq!(ops(&g).len(), 4);
        let mut g = decoder(&["conv"]);
        g.nodes[3].op = "gated_conv2d".into();
        fuse_conv_input(&mut g, Absorb::Transforms).unwrap();
        assert_eq!(ops(&g).len(), 4);
        let mut g = decoder(&["conv"]);
        g.nodes[2].inputs.push("skip".into());
        fuse_conv_input(&mut g, Absorb::Transforms).unwrap();
        assert_eq!(ops(&g).len(), 4);
        // Two upsampled sources: the conv reads at most one through a transform.
        let mut g = Graph {
            provenance: Value::Null,
            inputs: vec![info("a"), info("b"), info("like")],
            outputs: vec![info("conv")],
            nodes: vec![
                node("ua", "upsample_nearest", &["a", "like"], json!({})),
                node("ub", "upsample_nearest", &["b", "like"], json!({})),
                node("cat", "concat", &["ua", "ub"], json!({})),
                node("conv", "conv2d", &["cat"], json!({})),
            ],
            params: Default::default(),
        };
        g.validate_and_sort().unwrap();
        fuse_conv_input(&mut g, Absorb::Transforms).unwrap();
        assert_eq!(ops(&g).len(), 4);
    }

    #[test]
    fn fuse_conv_input_absorbs_the_concat_only_by_default() {
        let mut g = decoder(&["conv"]);
        fuse_conv_input(&mut g, Absorb::Concat).unwrap();
        assert_eq!(ops(&g), ["upsample_bilinear", "pad", "conv2d"]);
        assert_eq!(g.nodes[2].inputs, ["skip", "pad"]);
        assert_eq!(g.nodes[2].attrs["fused_input"], json!({}));
        assert_eq!(g.readers("cat"), 0);
    }

    #[test]
    fn fuse_conv_input_nearest_first_with_like() {
        // NCNN's decoders: concat(upsample_nearest(x, like), skip), the like tensor the skip.
        let mut g = Graph {
            provenance: Value::Null,
            inputs: vec![info("x"), info("skip")],
            outputs: vec![info("conv")],
            nodes: vec![
                node("up", "upsample_nearest", &["x", "skip"], json!({})),
                node("cat", "concat", &["up", "skip"], json!({})),
                node("conv", "conv2d", &["cat"], json!({})),
            ],
            params: Default::default(),
        };
        g.validate_and_sort().unwrap();
        fuse_conv_input(&mut g, Absorb::Transforms).unwrap();
        assert_eq!(ops(&g), ["conv2d"]);
        assert_eq!(g.nodes[0].inputs, ["x", "skip"]);
        let f = &g.nodes[0].attrs["fused_input"];
        assert_eq!(f["transformed"], json!(0));
        assert_eq!(f["upsample"]["like"], json!(1));
        assert!(f.get("pad").is_none());
    }
}
