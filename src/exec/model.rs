use crate::device::Context;
use crate::error::{Error, Result};
use crate::graph::{passes, Dim, Graph, TensorId, ValueInfo};
use crate::ops::{self, BuildCtx, Op, Shape};
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

/// A node with its op built and its tensors resolved to ids.
pub struct ModelNode {
    pub name: String,
    pub op_name: String,
    pub op: Box<dyn Op>,
    pub inputs: Vec<TensorId>,
    pub outputs: Vec<TensorId>,
}

/// A loaded model: validated graph, ops built, pipelines compiled, parameters on the device.
pub struct Model {
    pub(crate) ctx: Arc<Context>,
    pub provenance: serde_json::Value,
    pub inputs: Vec<ValueInfo>,
    pub outputs: Vec<ValueInfo>,
    pub nodes: Vec<ModelNode>,
    /// Tensor names indexed by [`TensorId`].
    pub tensor_names: Vec<String>,
    pub(crate) input_ids: Vec<TensorId>,
    pub(crate) output_ids: Vec<TensorId>,
    /// Parameter scalars actually used by nodes (after passes).
    pub param_count: usize,
    pub source: String,
}

impl Model {
    /// Loads a model file onto `ctx`.
    pub fn load(ctx: &Arc<Context>, path: &Path) -> Result<Model> {
        let graph = crate::io::model::read_graph(path)?;
        Self::from_graph(ctx, graph, &path.display().to_string())
    }

    /// Validates `graph`, runs the load-time passes and builds every op.
    pub fn from_graph(ctx: &Arc<Context>, mut graph: Graph, source: &str) -> Result<Model> {
        graph.validate_and_sort()?;
        passes::run_all(&mut graph)?;
        let mut ids: HashMap<String, TensorId> = HashMap::new();
        let mut tensor_names = Vec::new();
        let mut id_of = |name: &str, ids: &mut HashMap<String, TensorId>| -> TensorId {
            *ids.entry(name.to_string()).or_insert_with(|| {
                tensor_names.push(name.to_string());
                TensorId(tensor_names.len() - 1)
            })
        };
        let input_ids: Vec<TensorId> = graph
            .inputs
            .iter()
            .map(|v| id_of(&v.name, &mut ids))
            .collect();
        let mut nodes = Vec::with_capacity(graph.nodes.len());
        let mut used_params: std::collections::HashSet<&str> = Default::default();
        for spec in &graph.nodes {
            let op = ops::build(&BuildCtx {
                node: spec,
                graph: &graph,
                gpu: ctx,
            })?;
            used_params.extend(spec.params.values().map(String::as_str));
            nodes.push(ModelNode {
                name: spec.name.clone(),
                op_name: spec.op.clone(),
                op,
                inputs: spec.inputs.iter().map(|t| id_of(t, &mut ids)).collect(),
                outputs: spec.outputs.iter().map(|t| id_of(t, &mut ids)).collect(),
            });
        }
        let output_ids = graph
            .outputs
            .iter()
            .map(|v| id_of(&v.name, &mut ids))
            .collect();
        let param_count = used_params
            .iter()
            .filter_map(|p| graph.params.get(*p))
            .map(|p| p.data.len())
            .sum();
        Ok(Model {
            ctx: ctx.clone(),
            provenance: graph.provenance,
            inputs: graph.inputs,
            outputs: graph.outputs,
            nodes,
            tensor_names,
            input_ids,
            output_ids,
            param_count,
            source: source.to_string(),
        })
    }

    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }

    /// Binds the declared input shapes' symbols to `shapes` (one per graph input, in order) and
    /// infers every tensor's shape.
    pub fn infer_shapes(&self, shapes: &[(String, Shape)]) -> Result<Vec<Shape>> {
        let mut symbols: HashMap<String, usize> = HashMap::new();
        let mut tensor_shapes: Vec<Option<Shape>> = vec![None; self.tensor_names.len()];
        for (decl, id) in self.inputs.iter().zip(&self.input_ids) {
            let shape = shapes
                .iter()
                .find(|(n, _)| n == &decl.name)
                .map(|(_, s)| s.clone())
                .ok_or_else(|| {
                    Error::input(
                        &decl.name,
                        format!("missing: the model needs it, shape {}", decl.shape_string()),
                    )
                })?;
            bind_dims(decl, &shape, &mut symbols)?;
            tensor_shapes[id.0] = Some(shape);
        }
        for (name, _) in shapes {
            if !self.inputs.iter().any(|d| &d.name == name) {
                let known: Vec<&str> = self.inputs.iter().map(|d| d.name.as_str()).collect();
                return Err(Error::input(
                    name,
                    format!("the model has no such input (inputs: {})", known.join(", ")),
                ));
            }
        }
        if let Some(m) = self.spatial_multiple() {
            for (decl, id) in self.inputs.iter().zip(&self.input_ids) {
                if let Some(s) = &tensor_shapes[id.0] {
                    if s.len() == 4 && (s[2] % m != 0 || s[3] % m != 0) {
                        return Err(Error::input(
                            &decl.name,
                            format!("H and W must be multiples of {m}, got {}x{}", s[2], s[3]),
                        ));
                    }
                }
            }
        }
        for node in &self.nodes {
            let ins: Vec<Shape> = node
                .inputs
                .iter()
                .map(|t| tensor_shapes[t.0].clone().unwrap_or_default())
                .collect();
            let outs = node.op.output_shapes(&ins).map_err(|msg| Error::Shape {
                node: node.name.clone(),
                op: node.op_name.clone(),
                msg: format!("{msg} (inputs {})", self.describe_inputs(node, &ins)),
            })?;
            if outs.len() != node.outputs.len() {
                return Err(Error::Shape {
                    node: node.name.clone(),
                    op: node.op_name.clone(),
                    msg: format!(
                        "produces {} outputs, the graph names {}",
                        outs.len(),
                        node.outputs.len()
                    ),
                });
            }
            for (t, s) in node.outputs.iter().zip(outs) {
                if s.contains(&0) {
                    return Err(Error::Shape {
                        node: node.name.clone(),
                        op: node.op_name.clone(),
                        msg: format!("output '{}' would be empty: {s:?}", self.tensor_names[t.0]),
                    });
                }
                tensor_shapes[t.0] = Some(s);
            }
        }
        for (decl, id) in self.outputs.iter().zip(&self.output_ids) {
            let got = tensor_shapes[id.0].clone().unwrap_or_default();
            bind_dims(decl, &got, &mut symbols).map_err(|_| {
                Error::graph_tensor(
                    None,
                    &decl.name,
                    format!(
                        "graph output has shape {got:?}, declared {}",
                        decl.shape_string()
                    ),
                )
            })?;
        }
        Ok(tensor_shapes
            .into_iter()
            .map(Option::unwrap_or_default)
            .collect())
    }

    fn describe_inputs(&self, node: &ModelNode, shapes: &[Shape]) -> String {
        let parts: Vec<String> = node
            .inputs
            .iter()
            .zip(shapes)
            .map(|(t, s)| format!("'{}' {s:?}", self.tensor_names[t.0]))
            .collect();
        parts.join(", ")
    }

    /// `provenance.input_conventions.spatial_multiple`, when the model declares one.
    pub fn spatial_multiple(&self) -> Option<usize> {
        self.provenance
            .get("input_conventions")?
            .get("spatial_multiple")?
            .as_u64()
            .map(|m| m as usize)
            .filter(|&m| m > 1)
    }

    /// Total FLOPs of one run at the given input shapes.
    pub fn flops(&self, shapes: &[(String, Shape)]) -> Result<u64> {
        let all = self.infer_shapes(shapes)?;
        Ok(self.node_flops(&all).iter().sum())
    }

    /// FLOPs of each node for the shapes `all` (from [`Model::infer_shapes`]).
    pub fn node_flops_public(&self, all: &[Shape]) -> Vec<u64> {
        self.node_flops(all)
    }

    pub(crate) fn node_flops(&self, all: &[Shape]) -> Vec<u64> {
        self.nodes
            .iter()
            .map(|n| {
                let i: Vec<Shape> = n.inputs.iter().map(|t| all[t.0].clone()).collect();
                let o: Vec<Shape> = n.outputs.iter().map(|t| all[t.0].clone()).collect();
                n.op.flops(&i, &o)
            })
            .collect()
    }

    /// Op name → node count.
    pub fn op_counts(&self) -> Vec<(String, usize)> {
        let mut m: std::collections::BTreeMap<String, usize> = Default::default();
        for n in &self.nodes {
            *m.entry(n.op_name.clone()).or_default() += 1;
        }
        m.into_iter().collect()
    }

    /// The shapes of the graph inputs for a `[N, ·, H, W]` request, from their declarations.
    pub fn input_shapes_for(&self, n: usize, h: usize, w: usize) -> Result<Vec<(String, Shape)>> {
        self.inputs
            .iter()
            .map(|d| {
                let s = d
                    .shape
                    .iter()
                    .map(|dim| match dim {
                        Dim::Fixed(v) => Ok(*v),
                        Dim::Sym(s) if s == "N" => Ok(n),
                        Dim::Sym(s) if s == "H" => Ok(h),
                        Dim::Sym(s) if s == "W" => Ok(w),
                        Dim::Sym(s) => Err(Error::input(
                            &d.name,
                            format!("dimension '{s}' cannot be derived from N, H, W"),
                        )),
                    })
                    .collect::<Result<Shape>>()?;
                Ok((d.name.clone(), s))
            })
            .collect()
    }
}

fn bind_dims(
    decl: &ValueInfo,
    shape: &[usize],
    symbols: &mut HashMap<String, usize>,
) -> Result<()> {
    if decl.shape.len() != shape.len() {
        return Err(Error::input(
            &decl.name,
            format!(
                "has shape {shape:?}, the model expects {}",
                decl.shape_string()
            ),
        ));
    }
    for (d, &v) in decl.shape.iter().zip(shape) {
        match d {
            Dim::Fixed(f) if *f != v => {
                return Err(Error::input(
                    &decl.name,
                    format!(
                        "has shape {shape:?}, the model expects {}",
                        decl.shape_string()
                    ),
                ))
            }
            Dim::Sym(s) => {
                if v == 0 {
                    return Err(Error::input(
                        &decl.name,
                        format!("dimension '{s}' is 0 in {shape:?}"),
                    ));
                }
                match symbols.get(s) {
                    Some(&bound) if bound != v => {
                        return Err(Error::input(
                            &decl.name,
                            format!("dimension '{s}' is {v} here but {bound} in another input"),
                        ))
                    }
                    _ => {
                        symbols.insert(s.clone(), v);
                    }
                }
            }
            _ => {}
        }
    }
    Ok(())
}
