//! Merges chains of elementwise nodes (`ops::elementwise`'s unary and binary ops) into one
//! `elementwise_chain` node, evaluated in one kernel pass, so that the tensors between them are
//! never written: a node whose one output is read once, by the first step of an elementwise
//! node (or chain), and is no graph output, becomes the start of that node's chain. Runs after
//! `fuse_activation`, so an activation that a convolution can take stays in the convolution.

use crate::error::Result;
use crate::graph::{Graph, NodeSpec};
use crate::ops::elementwise::{BINARY_OPS, CHAIN_MAX_INPUTS, CHAIN_MAX_STEPS, UNARY_OPS};
use serde_json::{json, Map, Value};

/// A node as a chain: its steps (`elementwise_chain`'s `steps`), or `None` if it is no
/// elementwise node (or a chain whose attributes the op itself will refuse).
fn as_chain(n: &NodeSpec) -> Option<Vec<Value>> {
    if n.outputs.len() != 1 || !n.params.is_empty() {
        return None;
    }
    match n.op.as_str() {
        "elementwise_chain" if n.attrs.len() == 1 => n.attrs.get("steps")?.as_array().cloned(),
        op if UNARY_OPS.contains(&op) && n.inputs.len() == 1 => {
            Some(vec![json!({"op": op, "operands": [0], "attrs": n.attrs})])
        }
        op if BINARY_OPS.contains(&op) && n.inputs.len() == 2 && n.attrs.is_empty() => {
            Some(vec![json!({"op": op, "operands": [0, 1]})])
        }
        _ => None,
    }
}

fn operands(step: &Value) -> Vec<i64> {
    step["operands"]
        .as_array()
        .map(|a| a.iter().filter_map(Value::as_i64).collect())
        .unwrap_or_default()
}

/// The chain of producer `p` followed by consumer `c`, which reads `p`'s output as its input
/// `k` in its first step only; `None` past the chain kernel's limits.
fn merge(p: &NodeSpec, ps: &[Value], c: &NodeSpec, cs: &[Value], k: usize) -> Option<NodeSpec> {
    if ps.len() + cs.len() > CHAIN_MAX_STEPS {
        return None;
    }
    // The consumer's inputs other than k, after the producer's (each tensor bound once).
    let mut inputs = p.inputs.clone();
    let mut map = vec![-1i64; c.inputs.len()];
    for (j, t) in c.inputs.iter().enumerate() {
        if j == k {
            continue;
        }
        map[j] = match inputs.iter().position(|u| u == t) {
            Some(at) => at as i64,
            None => {
                inputs.push(t.clone());
                inputs.len() as i64 - 1
            }
        };
    }
    if inputs.len() > CHAIN_MAX_INPUTS {
        return None;
    }
    let mut steps = ps.to_vec();
    for step in cs {
        let mut step = step.clone();
        let refs: Vec<i64> = operands(&step)
            .into_iter()
            .map(|r| if r < 0 { -1 } else { map[r as usize] })
            .collect();
        step["operands"] = json!(refs);
        steps.push(step);
    }
    let mut attrs = Map::new();
    attrs.insert("steps".into(), Value::Array(steps));
    Some(NodeSpec {
        name: format!("{}+{}", p.name, c.name),
        op: "elementwise_chain".into(),
        inputs,
        outputs: c.outputs.clone(),
        attrs,
        params: Default::default(),
    })
}

pub fn fuse_elementwise(graph: &mut Graph) -> Result<()> {
    loop {
        let found = graph.nodes.iter().enumerate().find_map(|(ci, c)| {
            let cs = as_chain(c)?;
            let first = operands(cs.first()?);
            first.iter().find_map(|&k| {
                let k = usize::try_from(k).ok()?;
                let t = c.inputs.get(k)?;
                // Read once (by this step) and no graph output; no later step reads it.
                if graph.readers(t) != 1
                    || cs[1..].iter().any(|s| operands(s).contains(&(k as i64)))
                {
                    return None;
                }
                let pi = graph
                    .nodes
                    .iter()
                    .position(|n| n.outputs.iter().any(|o| o == t))?;
                let p = &graph.nodes[pi];
                let ps = as_chain(p)?;
                merge(p, &ps, c, &cs, k).map(|m| (pi, ci, m))
            })
        });
        let Some((pi, ci, merged)) = found else {
            return Ok(());
        };
        graph.nodes[ci] = merged;
        graph.nodes.remove(pi);
    }
}

#[cfg(test)]
mod tests {
    use crate::exec::{Model, Session, Tensor};
    use crate::graph::{passes, Graph};
    use crate::testing::{self, assert_close, run_op, Rng};
    use serde_json::{json, Value};

    fn graph(inputs: Value, outputs: &[&str], nodes: Value) -> Graph {
        let outs: Vec<Value> = outputs
            .iter()
            .map(|o| json!({"name": o, "dtype": "f32", "shape": ["N", 3, "H", "W"]}))
            .collect();
        let doc = json!({
            "format": "depthc-graph", "format_version": 1, "provenance": {},
            "inputs": inputs, "outputs": outs, "nodes": nodes,
        });
        let mut g = Graph::from_json(&doc.to_string()).unwrap();
        g.validate_and_sort().unwrap();
        g
    }

    fn node(name: &str, op: &str, inputs: &[&str], output: &str, attrs: Value) -> Value {
        json!({"name": name, "op": op, "inputs": inputs, "outputs": [output], "attrs": attrs})
    }

    fn xyg() -> Value {
        json!([
            {"name": "x", "dtype": "f32", "shape": ["N", 3, "H", "W"]},
            {"name": "y", "dtype": "f32", "shape": ["N", 3, "H", "W"]},
            {"name": "g", "dtype": "f32", "shape": [1, 3, 1, 1]},
            {"name": "h", "dtype": "f32", "shape": ["N", 1, "H", "W"]},
        ])
    }

    /// scale → mul(·, g) → add(y, ·) → relu → sub(·, x), and mul(g, h) → sigmoid → div(x, ·):
    /// chains with the chained value on either side, broadcasting operands.
    fn chains() -> Graph {
        graph(
            xyg(),
            &["out1", "out2"],
            json!([
                node(
                    "a",
                    "scale",
                    &["x"],
                    "t1",
                    json!({"factor": 2.0, "offset": 1.0})
                ),
                node("b", "mul", &["t1", "g"], "t2", json!({})),
                node("c", "add", &["y", "t2"], "t3", json!({})),
                node("d", "relu", &["t3"], "t4", json!({})),
                node("e", "sub", &["t4", "x"], "out1", json!({})),
                node("f", "mul", &["g", "h"], "u1", json!({})),
                node("k", "sigmoid", &["u1"], "u2", json!({})),
                node("m", "div", &["x", "u2"], "out2", json!({})),
            ]),
        )
    }

    fn ops(g: &Graph) -> Vec<(String, String)> {
        g.nodes
            .iter()
            .map(|n| (n.name.clone(), n.op.clone()))
            .collect()
    }

    #[test]
    fn fuse_elementwise_merges_chains() {
        let mut g = chains();
        passes::run_all(&mut g).unwrap();
        assert_eq!(
            ops(&g),
            [
                ("a+b+c+d+e".to_string(), "elementwise_chain".to_string()),
                ("f+k+m".to_string(), "elementwise_chain".to_string())
            ]
        );
        let n = &g.nodes[0];
        assert_eq!(n.inputs, ["x", "g", "y"]);
        let refs: Vec<Value> = n.attrs["steps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| json!([s["op"], s["operands"]]))
            .collect();
        assert_eq!(
            refs,
            [
                json!(["scale", [0]]),
                json!(["mul", [-1, 1]]),
                json!(["add", [2, -1]]),
                json!(["relu", [-1]]),
                json!(["sub", [-1, 0]]),
            ]
        );
        assert_eq!(
            n.attrs["steps"][0]["attrs"],
            json!({"factor": 2.0, "offset": 1.0})
        );
        assert_eq!(g.nodes[1].inputs, ["g", "h", "x"]);
    }

    /// Not merged: a tensor read twice, a graph output, a non-elementwise producer; chains stop
    /// at the kernel's step and input limits.
    #[test]
    fn fuse_elementwise_leaves_what_it_must() {
        let mut g = graph(
            xyg(),
            &["out1", "out2", "mid", "out3", "out4"],
            json!([
                // s1 is read twice: sigmoid stays; abs → exp merge.
                node("s", "sigmoid", &["x"], "s1", json!({})),
                node("p", "mul", &["s1", "y"], "out1", json!({})),
                node("q", "abs", &["s1"], "s2", json!({})),
                node("r", "exp", &["s2"], "out2", json!({})),
                // mid is a graph output: tanh and sqrt stay apart.
                node("t", "tanh", &["y"], "mid", json!({})),
                node("u", "sqrt", &["mid"], "out3", json!({})),
                // not elementwise: the pad stays, the relu after it alone.
                node("v", "pad", &["x"], "pd", json!({"pads": [0, 0, 0, 0]})),
                node("w", "relu", &["pd"], "out4", json!({})),
            ]),
        );
        passes::run_all(&mut g).unwrap();
        let names: Vec<String> = g.nodes.iter().map(|n| n.name.clone()).collect();
        assert_eq!(names, ["s", "p", "q+r", "t", "u", "v", "w"]);

        // Ten relus: one chain of 8 steps, then one of 2.
        let mut nodes = Vec::new();
        for i in 0..10 {
            let input = if i == 0 {
                "x".to_string()
            } else {
                format!("r{}", i - 1)
            };
            let output = if i == 9 {
                "out1".to_string()
            } else {
                format!("r{i}")
            };
            nodes.push(node(
                &format!("n{i}"),
                "relu",
                &[&input],
                &output,
                json!({}),
            ));
        }
        let mut g = graph(xyg(), &["out1"], Value::Array(nodes));
        passes::run_all(&mut g).unwrap();
        let steps: Vec<usize> = g
            .nodes
            .iter()
            .map(|n| n.attrs["steps"].as_array().unwrap().len())
            .collect();
        assert_eq!(steps, [8, 2]);

        // Five inputs: the fifth does not join.
        let mut g = graph(
            json!([
                {"name": "x", "dtype": "f32", "shape": ["N", 3, "H", "W"]},
                {"name": "x1", "dtype": "f32", "shape": ["N", 3, "H", "W"]},
                {"name": "x2", "dtype": "f32", "shape": ["N", 3, "H", "W"]},
                {"name": "x3", "dtype": "f32", "shape": ["N", 3, "H", "W"]},
                {"name": "x4", "dtype": "f32", "shape": ["N", 3, "H", "W"]},
            ]),
            &["out1"],
            json!([
                node("a", "add", &["x", "x1"], "t1", json!({})),
                node("b", "add", &["t1", "x2"], "t2", json!({})),
                node("c", "add", &["t2", "x3"], "t3", json!({})),
                node("d", "add", &["t3", "x4"], "out1", json!({})),
            ]),
        );
        passes::run_all(&mut g).unwrap();
        let names: Vec<String> = g.nodes.iter().map(|n| n.name.clone()).collect();
        assert_eq!(names, ["a+b+c", "d"]);
    }

    /// `elementwise_chain` is no file-format op: a graph naming it is refused before the passes.
    #[test]
    fn elementwise_chain_in_a_model_file_is_refused() {
        let g = graph(
            xyg(),
            &["out1"],
            json!([node(
                "c",
                "elementwise_chain",
                &["x"],
                "out1",
                json!({"steps": [{"op": "relu", "operands": [0]}]})
            )]),
        );
        let e = Model::from_graph(&testing::gpu(), g, "file")
            .err()
            .expect("refused");
        assert!(e.to_string().contains("load-time passes"), "{e}");
    }

    /// The fused chains equal the unfused nodes run one at a time (to a few ulp), on odd sizes,
    /// batch 2, 3 channels and broadcast operands; the session runs two dispatches.
    #[test]
    fn elementwise_chain_matches_unfused_nodes() {
        let mut rng = Rng::fresh("elementwise_chain_matches_unfused_nodes");
        let (n, h, w) = (2, 5, 7);
        let t = |rng: &mut Rng, shape: Vec<usize>| {
            let len = shape.iter().product();
            Tensor::new(shape, rng.vec(len, -2.0, 2.0)).unwrap()
        };
        let x = t(&mut rng, vec![n, 3, h, w]);
        let y = t(&mut rng, vec![n, 3, h, w]);
        let g = t(&mut rng, vec![1, 3, 1, 1]);
        let hh = t(&mut rng, vec![n, 1, h, w]);
        let one = |op: &str, attrs: Value, ins: &[&Tensor]| {
            let ins: Vec<Tensor> = ins.iter().map(|t| (*t).clone()).collect();
            run_op(op, attrs, &[], &ins, 1).unwrap().remove(0)
        };
        let t1 = one("scale", json!({"factor": 2.0, "offset": 1.0}), &[&x]);
        let t2 = one("mul", json!({}), &[&t1, &g]);
        let t3 = one("add", json!({}), &[&y, &t2]);
        let t4 = one("relu", json!({}), &[&t3]);
        let out1 = one("sub", json!({}), &[&t4, &x]);
        let u1 = one("mul", json!({}), &[&g, &hh]);
        let u2 = one("sigmoid", json!({}), &[&u1]);
        let out2 = one("div", json!({}), &[&x, &u2]);

        let model = Model::from_graph(&testing::gpu(), chains(), "chains").unwrap();
        assert_eq!(model.nodes.len(), 2);
        let inputs = [("x", &x), ("y", &y), ("g", &g), ("h", &hh)];
        let mut session = Session::for_inputs(&model, &inputs).unwrap();
        let got = session.run(&inputs).unwrap();
        // The same f32 operations, but one pipeline: the compiler may rewrite across steps
        // (measured on lavapipe: out1 bit for bit, out2 a few ulp from the unfused nodes).
        for ((name, got), want) in got.iter().zip([&out1, &out2]) {
            let worst = got
                .data
                .iter()
                .zip(&want.data)
                .map(|(a, b)| ((a - b).abs() / b.abs().max(1e-6)) as f64)
                .fold(0f64, f64::max);
            eprintln!("{name}: largest relative difference {worst:.2e} from the unfused nodes");
            assert_close(name, got, want, 1e-6);
            assert!(
                worst <= 2e-6,
                "{name}: an element {worst:.2e} from the unfused nodes"
            );
        }
    }
}
