//! Built-in models: graphs shipped inside the binary (as JSON, like any model file's graph), so
//! `depthc complete` works with no model file. [`resolve`] takes a built-in name or a file path.

use crate::device::Context;
use crate::error::{Error, Result};
use crate::exec::Model;
use crate::graph::Graph;
use std::path::Path;
use std::sync::Arc;

/// The default model of `depthc complete`.
pub const DEFAULT_MODEL: &str = "ipbasic-gaussian-extrapolate";

/// Built-in name → graph JSON (weights-free graphs; see `weights-format/SPEC.md`).
///
/// IP-Basic (Ku et al., CRV 2018), written from the paper as graphs of the image-processing ops;
/// `weights-format/tools/ipbasic.py` is the step-by-step reference they are checked against.
pub const BUILTINS: &[(&str, &str)] = &[
    // fill_in_fast(max_depth=100, extrapolate=False, blur_type='bilateral')
    ("ipbasic-fast", include_str!("ipbasic_fast.json")),
    // fill_in_fast(max_depth=100, extrapolate=True, blur_type='gaussian'): the paper's KITTI setup
    (
        "ipbasic-gaussian-extrapolate",
        include_str!("ipbasic_gaussian_extrapolate.json"),
    ),
    // fill_in_multiscale(max_depth=100, extrapolate=False, blur_type='bilateral')
    (
        "ipbasic-multiscale",
        include_str!("ipbasic_multiscale.json"),
    ),
];

/// The graph of a built-in model.
pub fn builtin_graph(name: &str) -> Option<Result<Graph>> {
    BUILTINS
        .iter()
        .find(|(n, _)| *n == name)
        .map(|(_, json)| Graph::from_json(json))
}

/// Loads `name_or_path`: a built-in model name, or a model file.
pub fn resolve(ctx: &Arc<Context>, name_or_path: &str) -> Result<Arc<Model>> {
    if let Some(graph) = builtin_graph(name_or_path) {
        return Model::from_graph(ctx, graph?, &format!("built-in {name_or_path}"));
    }
    let path = Path::new(name_or_path);
    if !path.exists() {
        let names: Vec<&str> = BUILTINS.iter().map(|(n, _)| *n).collect();
        return Err(Error::io(
            path,
            format!(
                "no such model file, and not a built-in model (built-ins: {})",
                names.join(", ")
            ),
        ));
    }
    Model::load(ctx, path)
}
