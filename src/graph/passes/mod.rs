//! Graph rewrites run at load, in order. Each pass is one file.

mod fold_batch_norm;
mod fuse_activation;
mod fuse_conv_input;
mod fuse_elementwise;

use super::Graph;
use crate::error::Result;

pub use fold_batch_norm::fold_batch_norm;
pub use fuse_activation::fuse_activation;
pub use fuse_conv_input::{fuse_conv_input, Absorb};
pub use fuse_elementwise::fuse_elementwise;

/// The passes every model goes through after validation, in order.
pub fn run_all(graph: &mut Graph) -> Result<()> {
    fold_batch_norm(graph)?;
    fuse_activation(graph)?;
    fuse_conv_input(graph, Absorb::Concat)?;
    fuse_elementwise(graph)?;
    Ok(())
}

/// The `conv2d` or `conv_transpose2d` node producing `tensor`, if only one node reads it, it is
/// no graph output, and the conv has no activation yet: the conditions under which a following
/// op may be merged in.
pub(super) fn sole_plain_conv_producer(graph: &Graph, tensor: &str) -> Option<usize> {
    let i = graph
        .nodes
        .iter()
        .position(|n| n.outputs.iter().any(|t| t == tensor))?;
    let conv = &graph.nodes[i];
    let activation = conv
        .attrs
        .get("activation")
        .and_then(|v| v.as_str())
        .unwrap_or("none");
    (matches!(conv.op.as_str(), "conv2d" | "conv_transpose2d")
        && activation == "none"
        && conv.outputs.len() == 1
        && graph.readers(tensor) == 1)
        .then_some(i)
}
