//! Model files: one safetensors file, parameters as tensors, the graph as JSON in
//! `__metadata__["depthc.graph"]` (see `weights-format/SPEC.md`).

use crate::error::{Error, Result};
use crate::graph::{Graph, ParamTensor, METADATA_KEY};
use safetensors::{Dtype, SafeTensors};
use std::collections::HashMap;
use std::path::Path;

/// Reads and parses a model file into an unvalidated [`Graph`] with its parameters.
pub fn read_graph(path: &Path) -> Result<Graph> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    graph_from_bytes(&bytes, &path.display().to_string())
}

/// Parses model-file bytes; `label` names the source in errors.
pub fn graph_from_bytes(bytes: &[u8], label: &str) -> Result<Graph> {
    let file_err = |msg: String| Error::ModelFile {
        path: label.to_string(),
        msg,
    };
    let (_, meta) = SafeTensors::read_metadata(bytes)
        .map_err(|e| file_err(format!("not a readable safetensors file ({e})")))?;
    let text = meta
        .metadata()
        .as_ref()
        .and_then(|m| m.get(METADATA_KEY))
        .ok_or_else(|| file_err(format!("no '{METADATA_KEY}' entry in the metadata: not a depthc model file (convert checkpoints with weights-format/tools/convert.py)")))?
        .clone();
    let tensors = SafeTensors::deserialize(bytes)
        .map_err(|e| file_err(format!("tensor data unreadable ({e})")))?;
    let mut graph = Graph::from_json(&text)?;
    let mut other_dtypes: HashMap<String, Dtype> = HashMap::new();
    for (name, view) in tensors.tensors() {
        if view.dtype() != Dtype::F32 {
            other_dtypes.insert(name, view.dtype());
            continue;
        }
        let data: Vec<f32> = view
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        graph.params.insert(
            name,
            ParamTensor {
                shape: view.shape().to_vec(),
                data,
            },
        );
    }
    for node in &graph.nodes {
        for (role, t) in &node.params {
            if let Some(dt) = other_dtypes.get(t) {
                return Err(Error::graph_tensor(
                    Some(&node.name),
                    t,
                    format!("parameter '{role}' is {dt:?}; version 1 reads F32 only"),
                ));
            }
        }
    }
    Ok(graph)
}
