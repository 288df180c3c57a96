use crate::device::Context;
use crate::error::{Error, Result};
use crate::graph::{passes, Dim, Graph, TensorId, ValueInfo};
use crate::inputs::InputKind;
use crate::io::resize::ResizeRule;
use crate::ops::{self, BuildCtx, Op, Shape};
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

/// A node with its op built and its tensors resolved to ids.
pub struct ModelNode {
    /// The node's name in the graph (used in every message and GPU label).
    pub name: String,
    /// The op it runs (`conv2d`, `nconv2d`, …).
    pub op_name: String,
    /// The built op.
    pub op: Box<dyn Op>,
    /// Input tensors, by id.
    pub inputs: Vec<TensorId>,
    /// Output tensors, by id.
    pub outputs: Vec<TensorId>,
}

/// A graph input or output as the model declares it: name, dtype, shape with symbols
/// (`[N, 1, H, W]`), and for an input the kind depthc knows it as, matched by name
/// (`sparse_depth`, `rgb`, `intrinsics`; see [`crate::inputs`]).
#[derive(Debug, Clone)]
pub struct TensorDecl {
    /// The graph name, which [`crate::Session::run_into`] takes.
    pub name: String,
    /// The element type; version 1 of the format has only `f32`.
    pub dtype: String,
    /// The declared shape: numbers and symbols bound per session.
    pub shape: Vec<Dim>,
    /// The input kind of that name; `None` for outputs and for inputs of other names.
    pub kind: Option<&'static InputKind>,
}

impl TensorDecl {
    fn input(v: &ValueInfo) -> TensorDecl {
        TensorDecl {
            kind: crate::inputs::kind(&v.name),
            ..TensorDecl::output(v)
        }
    }

    fn output(v: &ValueInfo) -> TensorDecl {
        TensorDecl {
            name: v.name.clone(),
            dtype: v.dtype.clone(),
            shape: v.shape.clone(),
            kind: None,
        }
    }

    /// `[N, 1, H, W]`.
    pub fn shape_string(&self) -> String {
        let d: Vec<String> = self.shape.iter().map(|d| d.to_string()).collect();
        format!("[{}]", d.join(", "))
    }
}

impl From<&ValueInfo> for TensorDecl {
    /// The declaration of a graph input (its kind looked up by name).
    fn from(v: &ValueInfo) -> TensorDecl {
        TensorDecl::input(v)
    }
}

/// What a model says its inputs mean (`provenance.input_conventions`, `weights-format/SPEC.md`);
/// fields the model does not state are `None`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct InputConventions {
    /// The depth unit, e.g. `metres`.
    pub units: Option<String>,
    /// The crop the model was trained on, e.g. `KITTI bottom-centre 352x1216`.
    pub crop: Option<String>,
    /// Whether the model needs camera intrinsics.
    pub intrinsics_required: Option<bool>,
    /// Whether the model needs a colour image.
    pub rgb_required: Option<bool>,
    /// H and W must be multiples of this (1 when the model does not say).
    pub spatial_multiple: usize,
    /// A free-form description, when given.
    pub description: Option<String>,
    /// How the frame is resized before the model sees it (`resize`), when the model says.
    pub resize: Option<ResizeRule>,
}

/// A loaded model: validated graph, ops built, pipelines compiled, parameters on the device.
///
/// Loading returns an `Arc<Model>`: sessions ([`crate::Session`]) hold a clone, so a model is
/// shared by any number of sessions on any threads (`Model` is `Send + Sync`).
pub struct Model {
    pub(crate) ctx: Arc<Context>,
    provenance: serde_json::Value,
    pub(crate) inputs: Vec<TensorDecl>,
    pub(crate) outputs: Vec<TensorDecl>,
    /// The nodes in topological order.
    pub nodes: Vec<ModelNode>,
    /// Tensor names indexed by [`TensorId`].
    pub tensor_names: Vec<String>,
    pub(crate) input_ids: Vec<TensorId>,
    pub(crate) output_ids: Vec<TensorId>,
    /// Parameter scalars actually used by nodes (after passes).
    pub param_count: usize,
    source: String,
    /// `provenance.input_conventions.resize`, parsed (and checked) at load.
    input_resize: Option<ResizeRule>,
}

impl Model {
    /// Loads a model file onto `ctx`.
    pub fn load(ctx: &Arc<Context>, path: &Path) -> Result<Arc<Model>> {
        let graph = crate::io::model::read_graph(path)?;
        Self::from_graph(ctx, graph, &path.display().to_string())
    }

    /// Validates `graph`, runs the load-time passes and builds every op (inside an error scope:
    /// a failed parameter upload is an error, not a panic).
    pub fn from_graph(ctx: &Arc<Context>, mut graph: Graph, source: &str) -> Result<Arc<Model>> {
        graph.validate_and_sort()?;
        if let Some(n) = graph
            .nodes
            .iter()
            .find(|n| crate::ops::PASS_OPS.iter().any(|(op, _)| *op == n.op))
        {
            return Err(crate::error::Error::graph(
                &n.name,
                format!(
                    "op '{}' is made by the load-time passes from other ops, not read from model files",
                    n.op
                ),
            ));
        }
        passes::run_all(&mut graph)?;
        ctx.scoped(&format!("loading model {source}"), || {
            Self::build(ctx, graph, source)
        })
    }

    /// Builds the ops of a validated, transformed graph.
    fn build(ctx: &Arc<Context>, graph: Graph, source: &str) -> Result<Arc<Model>> {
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
        let input_resize = match graph
            .provenance
            .get("input_conventions")
            .and_then(|c| c.get("resize"))
        {
            Some(v) => Some(ResizeRule::from_json(v).map_err(|m| Error::ModelFile {
                path: source.to_string(),
                msg: format!("provenance.input_conventions.resize: {m}"),
            })?),
            None => None,
        };
        let param_count = used_params
            .iter()
            .filter_map(|p| graph.params.get(*p))
            .map(|p| p.data.len())
            .sum();
        Ok(Arc::new(Model {
            ctx: ctx.clone(),
            provenance: graph.provenance,
            inputs: graph.inputs.iter().map(TensorDecl::input).collect(),
            outputs: graph.outputs.iter().map(TensorDecl::output).collect(),
            nodes,
            tensor_names,
            input_ids,
            output_ids,
            param_count,
            source: source.to_string(),
            input_resize,
        }))
    }

    /// The device context the model lives on.
    pub fn context(&self) -> &Arc<Context> {
        &self.ctx
    }

    /// The graph inputs, in declaration order.
    pub fn inputs(&self) -> &[TensorDecl] {
        &self.inputs
    }

    /// The graph outputs, in declaration order.
    pub fn outputs(&self) -> &[TensorDecl] {
        &self.outputs
    }

    /// The declaration of input `name`, if the model has one.
    pub fn input(&self, name: &str) -> Option<&TensorDecl> {
        self.inputs.iter().find(|d| d.name == name)
    }

    /// Where the model came from, as its file states it (`model`, `source`, `licence`,
    /// `training_data`, `input_conventions`, …; free-form JSON).
    pub fn provenance(&self) -> &serde_json::Value {
        &self.provenance
    }

    /// One string field of the provenance (`model`, `licence`, …), when present.
    pub fn provenance_str(&self, key: &str) -> Option<&str> {
        self.provenance.get(key)?.as_str()
    }

    /// What the model says its inputs mean (`provenance.input_conventions`).
    pub fn input_conventions(&self) -> InputConventions {
        let c = self.provenance.get("input_conventions");
        let text = |k: &str| c.and_then(|c| c.get(k)?.as_str()).map(str::to_string);
        let flag = |k: &str| c.and_then(|c| c.get(k)?.as_bool());
        InputConventions {
            units: text("units"),
            crop: text("crop"),
            intrinsics_required: flag("intrinsics_required"),
            rgb_required: flag("rgb_required"),
            spatial_multiple: self.spatial_multiple().unwrap_or(1),
            description: text("description"),
            resize: self.input_resize,
        }
    }

    /// How the model wants its frame resized (`provenance.input_conventions.resize`): Depth
    /// Anything V2 takes each side a multiple of 14, the shorter at least 518.
    pub fn input_resize(&self) -> Option<ResizeRule> {
        self.input_resize
    }

    /// Where it was loaded from: the file path, or `built-in NAME`.
    pub fn source(&self) -> &str {
        &self.source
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

    /// Bytes each node must move at least, for the shapes `all`: its input and output tensors
    /// read or written once (in the context's storage, 4 or 2 bytes a value; parameters not
    /// counted) — the GB/s of `depthc bench --per-op`.
    pub fn node_bytes(&self, all: &[Shape]) -> Vec<u64> {
        let bytes = self.ctx.storage().bytes();
        self.nodes
            .iter()
            .map(|n| {
                n.inputs
                    .iter()
                    .chain(&n.outputs)
                    .map(|t| bytes * all[t.0].iter().product::<usize>() as u64)
                    .sum()
            })
            .collect()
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

    /// The input H × W of `shapes` (the dimensions declared `H` and `W`), if the model has them.
    pub(crate) fn input_hw(&self, shapes: &[(String, Shape)]) -> Option<(usize, usize)> {
        let mut hw = (None, None);
        for (decl, (_, s)) in self.inputs.iter().zip(self.ordered(shapes)?) {
            for (d, &v) in decl.shape.iter().zip(s) {
                match d {
                    Dim::Sym(n) if n == "H" => hw.0 = hw.0.or(Some(v)),
                    Dim::Sym(n) if n == "W" => hw.1 = hw.1.or(Some(v)),
                    _ => {}
                }
            }
        }
        Some((hw.0?, hw.1?))
    }

    /// `shapes` with the dimensions declared `H` and `W` set to `h` and `w`.
    pub(crate) fn shapes_at(
        &self,
        shapes: &[(String, Shape)],
        h: usize,
        w: usize,
    ) -> Option<Vec<(String, Shape)>> {
        let ordered = self.ordered(shapes)?;
        Some(
            self.inputs
                .iter()
                .zip(ordered)
                .map(|(decl, (name, s))| {
                    let s = decl
                        .shape
                        .iter()
                        .zip(s)
                        .map(|(d, &v)| match d {
                            Dim::Sym(n) if n == "H" => h,
                            Dim::Sym(n) if n == "W" => w,
                            _ => v,
                        })
                        .collect();
                    (name.clone(), s)
                })
                .collect(),
        )
    }

    /// `shapes` in declaration order, when there is one per input of matching rank.
    fn ordered<'s>(&self, shapes: &'s [(String, Shape)]) -> Option<Vec<&'s (String, Shape)>> {
        self.inputs
            .iter()
            .map(|d| {
                shapes
                    .iter()
                    .find(|(n, s)| *n == d.name && s.len() == d.shape.len())
            })
            .collect()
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
    decl: &TensorDecl,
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
