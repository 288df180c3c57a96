//! The graph IR: what a model file describes, validated and topologically sorted.
//!
//! The IR is architecture-agnostic: nodes name an op, tensors by name, attributes by name and
//! parameters by role. Passes (`passes/`) rewrite it before ops are built.

pub mod passes;

use crate::error::{Error, Result};
use serde_json::{Map, Value};
use std::collections::{BTreeMap, HashMap, HashSet};

pub const FORMAT_NAME: &str = "depthc-graph";
pub const FORMAT_VERSION: u64 = 1;
/// The safetensors metadata key holding the graph document.
pub const METADATA_KEY: &str = "depthc.graph";

/// Index of a tensor within a [`Graph`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TensorId(pub usize);

/// Index of a node within [`Graph::nodes`] (topological order).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct NodeId(pub usize);

/// One dimension of a declared shape: a number or a symbol bound per session.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Dim {
    Fixed(usize),
    Sym(String),
}

impl std::fmt::Display for Dim {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Dim::Fixed(n) => write!(f, "{n}"),
            Dim::Sym(s) => write!(f, "{s}"),
        }
    }
}

/// A graph input or output as declared in the model file.
#[derive(Debug, Clone)]
pub struct ValueInfo {
    pub name: String,
    pub dtype: String,
    pub shape: Vec<Dim>,
}

impl ValueInfo {
    pub fn shape_string(&self) -> String {
        let d: Vec<String> = self.shape.iter().map(|d| d.to_string()).collect();
        format!("[{}]", d.join(", "))
    }
}

/// A node as written in the model file, before its op is built.
#[derive(Debug, Clone)]
pub struct NodeSpec {
    pub name: String,
    pub op: String,
    pub inputs: Vec<String>,
    pub outputs: Vec<String>,
    pub attrs: Map<String, Value>,
    /// role → parameter tensor name
    pub params: BTreeMap<String, String>,
}

/// A parameter tensor held on the host until ops upload it.
#[derive(Debug, Clone)]
pub struct ParamTensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

/// A whole model: declared interface, nodes and parameters.
#[derive(Debug, Clone)]
pub struct Graph {
    pub provenance: Value,
    pub inputs: Vec<ValueInfo>,
    pub outputs: Vec<ValueInfo>,
    /// In topological order once [`Graph::validate_and_sort`] has run.
    pub nodes: Vec<NodeSpec>,
    pub params: HashMap<String, ParamTensor>,
}

fn str_field<'a>(obj: &'a Map<String, Value>, key: &str, ctx: &str) -> Result<&'a str> {
    obj.get(key)
        .and_then(Value::as_str)
        .ok_or_else(|| Error::Graph {
            node: None,
            tensor: None,
            msg: format!("{ctx}: field '{key}' must be a string"),
        })
}

fn str_list(obj: &Map<String, Value>, key: &str, node: &str) -> Result<Vec<String>> {
    let arr = obj
        .get(key)
        .and_then(Value::as_array)
        .ok_or_else(|| Error::graph(node, format!("'{key}' must be a list of tensor names")))?;
    arr.iter()
        .map(|v| {
            v.as_str()
                .map(str::to_string)
                .ok_or_else(|| Error::graph(node, format!("'{key}' must hold strings, found {v}")))
        })
        .collect()
}

fn parse_value_info(v: &Value, what: &str) -> Result<ValueInfo> {
    let obj = v.as_object().ok_or_else(|| Error::Graph {
        node: None,
        tensor: None,
        msg: format!("each {what} must be an object"),
    })?;
    let name = str_field(obj, "name", what)?.to_string();
    let dtype = obj
        .get("dtype")
        .and_then(Value::as_str)
        .unwrap_or("f32")
        .to_string();
    let shape_v = obj
        .get("shape")
        .and_then(Value::as_array)
        .ok_or_else(|| Error::graph_tensor(None, &name, format!("{what} needs a 'shape' list")))?;
    let mut shape = Vec::new();
    for d in shape_v {
        shape.push(match d {
            Value::Number(n) if n.as_u64().is_some() => {
                Dim::Fixed(n.as_u64().unwrap_or(0) as usize)
            }
            Value::String(s) if !s.is_empty() => Dim::Sym(s.clone()),
            other => {
                return Err(Error::graph_tensor(
                    None,
                    &name,
                    format!("bad dimension {other} (a number or a symbol)"),
                ))
            }
        });
    }
    Ok(ValueInfo { name, dtype, shape })
}

impl Graph {
    /// Parses the JSON graph document. Parameters are attached by the caller.
    pub fn from_json(text: &str) -> Result<Graph> {
        let doc: Value = serde_json::from_str(text).map_err(|e| Error::Graph {
            node: None,
            tensor: None,
            msg: format!("graph JSON does not parse: {e}"),
        })?;
        let obj = doc.as_object().ok_or_else(|| Error::Graph {
            node: None,
            tensor: None,
            msg: "graph document must be a JSON object".into(),
        })?;
        let format = obj.get("format").and_then(Value::as_str).unwrap_or("");
        if format != FORMAT_NAME {
            return Err(Error::Graph {
                node: None,
                tensor: None,
                msg: format!("'format' is '{format}', expected '{FORMAT_NAME}'"),
            });
        }
        match obj.get("format_version").and_then(Value::as_u64) {
            Some(FORMAT_VERSION) => {}
            other => {
                return Err(Error::Graph {
                    node: None,
                    tensor: None,
                    msg: format!("format_version {other:?} is not supported (this depthc reads version {FORMAT_VERSION})"),
                })
            }
        }
        let list = |key: &str| -> Result<&Vec<Value>> {
            obj.get(key)
                .and_then(Value::as_array)
                .ok_or_else(|| Error::Graph {
                    node: None,
                    tensor: None,
                    msg: format!("'{key}' must be a list"),
                })
        };
        let inputs = list("inputs")?
            .iter()
            .map(|v| parse_value_info(v, "input"))
            .collect::<Result<Vec<_>>>()?;
        let outputs = list("outputs")?
            .iter()
            .map(|v| parse_value_info(v, "output"))
            .collect::<Result<Vec<_>>>()?;
        let mut nodes = Vec::new();
        for (i, v) in list("nodes")?.iter().enumerate() {
            let o = v.as_object().ok_or_else(|| Error::Graph {
                node: None,
                tensor: None,
                msg: format!("node #{i} is not an object"),
            })?;
            let name = str_field(o, "name", &format!("node #{i}"))?.to_string();
            let op = str_field(o, "op", &format!("node '{name}'"))?.to_string();
            let inputs = str_list(o, "inputs", &name)?;
            let outputs = str_list(o, "outputs", &name)?;
            let attrs = match o.get("attrs") {
                None | Some(Value::Null) => Map::new(),
                Some(Value::Object(m)) => m.clone(),
                Some(_) => return Err(Error::graph(&name, "'attrs' must be an object")),
            };
            let mut params = BTreeMap::new();
            match o.get("params") {
                None | Some(Value::Null) => {}
                Some(Value::Object(m)) => {
                    for (role, t) in m {
                        let t = t.as_str().ok_or_else(|| {
                            Error::graph(&name, format!("param '{role}' must name a tensor"))
                        })?;
                        params.insert(role.clone(), t.to_string());
                    }
                }
                Some(_) => return Err(Error::graph(&name, "'params' must be an object")),
            }
            for key in o.keys() {
                if !["name", "op", "inputs", "outputs", "attrs", "params"].contains(&key.as_str()) {
                    return Err(Error::graph(&name, format!("unknown node field '{key}'")));
                }
            }
            nodes.push(NodeSpec {
                name,
                op,
                inputs,
                outputs,
                attrs,
                params,
            });
        }
        let provenance = obj.get("provenance").cloned().unwrap_or(Value::Null);
        Ok(Graph {
            provenance,
            inputs,
            outputs,
            nodes,
            params: HashMap::new(),
        })
    }

    /// Checks edges, names, dtypes and parameters, and sorts nodes topologically.
    pub fn validate_and_sort(&mut self) -> Result<()> {
        for v in self.inputs.iter().chain(&self.outputs) {
            if v.dtype != "f32" {
                return Err(Error::graph_tensor(
                    None,
                    &v.name,
                    format!("dtype '{}' is not supported (version 1 runs f32)", v.dtype),
                ));
            }
        }
        let mut seen_nodes = HashSet::new();
        let mut producer: HashMap<&str, Option<usize>> = HashMap::new();
        for v in &self.inputs {
            if producer.insert(&v.name, None).is_some() {
                return Err(Error::graph_tensor(
                    None,
                    &v.name,
                    "graph input declared twice",
                ));
            }
        }
        for (i, n) in self.nodes.iter().enumerate() {
            if !seen_nodes.insert(n.name.as_str()) {
                return Err(Error::graph(&n.name, "two nodes have this name"));
            }
            if n.outputs.is_empty() {
                return Err(Error::graph(&n.name, "node has no outputs"));
            }
            for t in &n.outputs {
                if producer.insert(t, Some(i)).is_some() {
                    return Err(Error::graph_tensor(
                        Some(&n.name),
                        t,
                        "tensor is produced twice (by a graph input or another node)",
                    ));
                }
            }
            for (role, t) in &n.params {
                if !self.params.contains_key(t) {
                    return Err(Error::graph_tensor(
                        Some(&n.name),
                        t,
                        format!("parameter '{role}' names a tensor that is not in the file"),
                    ));
                }
            }
        }
        for n in &self.nodes {
            for t in &n.inputs {
                if !producer.contains_key(t.as_str()) {
                    return Err(Error::graph_tensor(Some(&n.name), t, "input tensor is produced by no node and is not a graph input (dangling edge)"));
                }
            }
        }
        for v in &self.outputs {
            if !producer.contains_key(v.name.as_str()) {
                return Err(Error::graph_tensor(
                    None,
                    &v.name,
                    "graph output is produced by no node",
                ));
            }
        }
        // Kahn's algorithm, keeping file order among ready nodes so builds are deterministic.
        let n = self.nodes.len();
        let mut indegree = vec![0usize; n];
        let mut users: Vec<Vec<usize>> = vec![Vec::new(); n];
        for (i, node) in self.nodes.iter().enumerate() {
            for t in &node.inputs {
                if let Some(Some(p)) = producer.get(t.as_str()) {
                    indegree[i] += 1;
                    users[*p].push(i);
                }
            }
        }
        let mut ready: std::collections::BTreeSet<usize> =
            (0..n).filter(|&i| indegree[i] == 0).collect();
        let mut order = Vec::with_capacity(n);
        while let Some(&i) = ready.iter().next() {
            ready.remove(&i);
            order.push(i);
            for &u in &users[i] {
                indegree[u] -= 1;
                if indegree[u] == 0 {
                    ready.insert(u);
                }
            }
        }
        if order.len() != n {
            let stuck = (0..n)
                .find(|&i| indegree[i] > 0)
                .map(|i| self.nodes[i].name.clone())
                .unwrap_or_default();
            return Err(Error::graph(
                stuck,
                "the graph has a cycle through this node",
            ));
        }
        let mut old: Vec<Option<NodeSpec>> = std::mem::take(&mut self.nodes)
            .into_iter()
            .map(Some)
            .collect();
        self.nodes = order.into_iter().filter_map(|i| old[i].take()).collect();
        Ok(())
    }

    /// Number of nodes reading `tensor`, plus one if it is a graph output.
    pub fn readers(&self, tensor: &str) -> usize {
        let by_nodes: usize = self
            .nodes
            .iter()
            .map(|n| n.inputs.iter().filter(|t| *t == tensor).count())
            .sum();
        by_nodes + self.outputs.iter().filter(|o| o.name == tensor).count()
    }
}
