//! Buffer planning by tensor lifetime: intermediate tensors share pooled buffers once their last
//! reader has run; graph inputs and outputs keep buffers of their own.

use super::Model;
use crate::graph::TensorId;

/// Where each tensor lives and how much device memory the session needs.
#[derive(Debug, Clone)]
pub struct MemoryPlan {
    /// Buffer index of each tensor (by [`TensorId`]).
    pub buffer_of: Vec<usize>,
    /// Size in bytes of each buffer.
    pub buffer_sizes: Vec<u64>,
    /// Bytes the tensors would take without reuse.
    pub unshared_bytes: u64,
}

impl MemoryPlan {
    /// Planned peak bytes: all buffers of the session (parameters not included).
    pub fn peak_bytes(&self) -> u64 {
        self.buffer_sizes.iter().sum()
    }

    /// Places every tensor of `model` (sizes in bytes by tensor id) in a buffer.
    pub fn new(model: &Model, tensor_bytes: &[u64]) -> MemoryPlan {
        Self::with_aliases(model, tensor_bytes, &vec![None; tensor_bytes.len()])
    }

    /// [`MemoryPlan::new`] where tensor `t` with `alias_of[t] = Some(s)` is `s` unchanged (a
    /// node that passes its input through, [`crate::ops::Op::passes_through`]): it shares `s`'s
    /// buffer, which then lives until the last reader of either. Aliases are intermediate
    /// tensors (the caller does not alias a graph output).
    pub fn with_aliases(
        model: &Model,
        tensor_bytes: &[u64],
        alias_of: &[Option<TensorId>],
    ) -> MemoryPlan {
        let n_tensors = tensor_bytes.len();
        let root = |mut t: usize| {
            while let Some(s) = alias_of[t] {
                t = s.0;
            }
            t
        };
        let mut buffer_of = vec![usize::MAX; n_tensors];
        let mut buffer_sizes: Vec<u64> = Vec::new();
        let dedicated = |t: TensorId| model.input_ids.contains(&t) || model.output_ids.contains(&t);
        for &t in model.input_ids.iter().chain(&model.output_ids) {
            if buffer_of[t.0] == usize::MAX {
                buffer_of[t.0] = buffer_sizes.len();
                buffer_sizes.push(tensor_bytes[t.0]);
            }
        }
        // Last node reading each tensor; a tensor nobody reads dies at its producer.
        let mut last_use = vec![0usize; n_tensors];
        for (i, node) in model.nodes.iter().enumerate() {
            for t in node.outputs.iter().chain(&node.inputs) {
                let r = root(t.0);
                last_use[r] = last_use[r].max(i);
            }
        }
        let mut free: Vec<usize> = Vec::new();
        for (i, node) in model.nodes.iter().enumerate() {
            // Outputs are placed before this node's inputs are released: they never alias.
            for &t in &node.outputs {
                if alias_of[t.0].is_some() {
                    // The source is an input of this node, so it has its buffer already.
                    buffer_of[t.0] = buffer_of[root(t.0)];
                    continue;
                }
                if dedicated(t) || buffer_of[t.0] != usize::MAX {
                    continue;
                }
                let need = tensor_bytes[t.0];
                let best_fit = free
                    .iter()
                    .enumerate()
                    .filter(|(_, &b)| buffer_sizes[b] >= need)
                    .min_by_key(|(_, &b)| buffer_sizes[b])
                    .map(|(k, _)| k);
                let pick = best_fit.or_else(|| {
                    free.iter()
                        .enumerate()
                        .max_by_key(|(_, &b)| buffer_sizes[b])
                        .map(|(k, _)| k)
                });
                let b = match pick {
                    Some(k) => {
                        let b = free.swap_remove(k);
                        buffer_sizes[b] = buffer_sizes[b].max(need);
                        b
                    }
                    None => {
                        buffer_sizes.push(need);
                        buffer_sizes.len() - 1
                    }
                };
                buffer_of[t.0] = b;
            }
            for &t in node.inputs.iter().chain(&node.outputs) {
                if alias_of[t.0].is_none()
                    && !dedicated(t)
                    && last_use[t.0] == i
                    && buffer_of[t.0] != usize::MAX
                    && !free.contains(&buffer_of[t.0])
                {
                    free.push(buffer_of[t.0]);
                }
            }
        }
        // Tensors that no node touches (an unused graph input) still need a buffer index.
        for b in buffer_of.iter_mut().filter(|b| **b == usize::MAX) {
            buffer_sizes.push(4);
            *b = buffer_sizes.len() - 1;
        }
        MemoryPlan {
            buffer_of,
            buffer_sizes,
            unshared_bytes: tensor_bytes.iter().sum(),
        }
    }
}
