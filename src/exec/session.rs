use super::{MemoryPlan, Model};
use crate::error::{Error, Result};
use crate::ops::{numel, Bind, Shape, Step};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A host tensor: f32 values in row-major order.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
}

impl Tensor {
    pub fn new(shape: Vec<usize>, data: Vec<f32>) -> Result<Tensor> {
        if numel(&shape) != data.len() {
            return Err(Error::input(
                "tensor",
                format!(
                    "shape {shape:?} holds {} values, got {}",
                    numel(&shape),
                    data.len()
                ),
            ));
        }
        Ok(Tensor { shape, data })
    }
    pub fn zeros(shape: Vec<usize>) -> Tensor {
        let n = numel(&shape);
        Tensor {
            shape,
            data: vec![0.0; n],
        }
    }
}

/// Checks a dispatch against its kernel's definition: the uniform struct and the number of
/// bindings (the uniform plus `binds`).
fn check_contract(
    node: &str,
    kernel: &crate::device::Kernel,
    uniform: &crate::ops::Uniform,
    binds: usize,
) -> Result<()> {
    let def = kernel.def;
    if uniform.name() != def.uniform.name || uniform.bytes().len() != def.uniform.size {
        return Err(Error::Gpu(format!(
            "node '{node}': {}/{} takes uniform {} ({} bytes), the op gave {} ({} bytes)",
            def.family,
            def.entry,
            def.uniform.name,
            def.uniform.size,
            uniform.name(),
            uniform.bytes().len()
        )));
    }
    if binds + 1 != def.bindings as usize {
        return Err(Error::Gpu(format!(
            "node '{node}': {}/{} uses {} bindings, the op bound {} (uniform + {binds})",
            def.family,
            def.entry,
            def.bindings,
            binds + 1
        )));
    }
    Ok(())
}

/// Where a recorded copy reads from.
enum CopySrc {
    /// A session buffer, by index.
    Tensor(usize),
    /// A parameter buffer the op uploaded at build time.
    Param(Arc<wgpu::Buffer>),
}

enum Recorded {
    Dispatch {
        node: usize,
        kernel: Arc<crate::device::Kernel>,
        bind_group: wgpu::BindGroup,
        workgroups: [u32; 3],
    },
    Copy {
        src: CopySrc,
        src_offset: u64,
        dst: usize,
        dst_offset: u64,
        size: u64,
    },
}

/// A model planned for fixed input shapes. Creating it allocates every buffer, writes every
/// dispatch's uniforms and creates every bind group; [`Session::run`] then only uploads inputs,
/// records one command buffer, submits once and reads the outputs back.
pub struct Session<'m> {
    model: &'m Model,
    /// Shape of every tensor, by id.
    pub shapes: Vec<Shape>,
    pub plan: MemoryPlan,
    buffers: Vec<wgpu::Buffer>,
    staging: Vec<wgpu::Buffer>,
    steps: Vec<Recorded>,
    _uniforms: Option<wgpu::Buffer>,
    /// Node index of each recorded dispatch range, for profiling.
    node_ranges: Vec<(usize, std::ops::Range<usize>)>,
}

impl<'m> Session<'m> {
    /// Plans `model` for the given input shapes (name → shape, one per graph input).
    pub fn new(model: &'m Model, input_shapes: &[(String, Shape)]) -> Result<Session<'m>> {
        let ctx = model.ctx.clone();
        ctx.scoped("creating the session", || Self::create(model, input_shapes))
    }

    fn create(model: &'m Model, input_shapes: &[(String, Shape)]) -> Result<Session<'m>> {
        let ctx = model.ctx.clone();
        let shapes = model.infer_shapes(input_shapes)?;
        let tensor_bytes: Vec<u64> = shapes
            .iter()
            .map(|s| (numel(s).max(1) * 4) as u64)
            .collect();
        let binding_limit = ctx.limits.max_storage_buffer_binding_size as u64;
        let buffer_limit = ctx.limits.max_buffer_size;
        for (t, &b) in tensor_bytes.iter().enumerate() {
            if b > binding_limit.min(buffer_limit) {
                return Err(Error::Limit {
                    what: format!(
                        "tensor '{}' of shape {:?}",
                        model.tensor_names[t], shapes[t]
                    ),
                    needed: b,
                    limit: binding_limit.min(buffer_limit),
                });
            }
        }
        let plan = MemoryPlan::new(model, &tensor_bytes);
        let device = &ctx.device;
        let usage = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::COPY_DST;
        let buffers: Vec<wgpu::Buffer> = plan
            .buffer_sizes
            .iter()
            .enumerate()
            .map(|(i, &size)| {
                let names: Vec<&str> = plan
                    .buffer_of
                    .iter()
                    .enumerate()
                    .filter(|(_, &b)| b == i)
                    .map(|(t, _)| model.tensor_names[t].as_str())
                    .take(3)
                    .collect();
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(&format!("tensor/{}", names.join("+"))),
                    size,
                    usage,
                    mapped_at_creation: false,
                })
            })
            .collect();
        let staging: Vec<wgpu::Buffer> = model
            .output_ids
            .iter()
            .map(|t| {
                device.create_buffer(&wgpu::BufferDescriptor {
                    label: Some(&format!("readback/{}", model.tensor_names[t.0])),
                    size: tensor_bytes[t.0],
                    usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                    mapped_at_creation: false,
                })
            })
            .collect();

        // Encode every node, collecting uniforms into one buffer at aligned offsets.
        let align = ctx.limits.min_uniform_buffer_offset_alignment.max(16) as usize;
        let mut encoded: Vec<(usize, Step)> = Vec::new();
        for (i, node) in model.nodes.iter().enumerate() {
            let ins: Vec<Shape> = node.inputs.iter().map(|t| shapes[t.0].clone()).collect();
            let outs: Vec<Shape> = node.outputs.iter().map(|t| shapes[t.0].clone()).collect();
            encoded.extend(node.op.encode(&ins, &outs).into_iter().map(|s| (i, s)));
        }
        for (node, step) in &encoded {
            if let Step::Dispatch {
                kernel,
                uniform,
                binds,
                ..
            } = step
            {
                check_contract(&model.nodes[*node].name, kernel, uniform, binds.len())?;
            }
        }
        let mut uniform_bytes: Vec<u8> = Vec::new();
        let mut uniform_offsets = Vec::new();
        for (_, step) in &encoded {
            let bytes: &[u8] = match step {
                Step::Dispatch { uniform, .. } => uniform.bytes(),
                Step::Copy { .. } => continue,
            };
            if bytes.is_empty() {
                uniform_offsets.push(None);
                continue;
            }
            let off = uniform_bytes.len().div_ceil(align) * align;
            let size = bytes.len().div_ceil(16) * 16;
            uniform_bytes.resize(off, 0);
            uniform_bytes.extend_from_slice(bytes);
            uniform_bytes.resize(off + size, 0);
            uniform_offsets.push(Some((off as u64, size as u64)));
        }
        let uniforms = (!uniform_bytes.is_empty()).then(|| {
            let b = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("uniforms"),
                size: uniform_bytes.len() as u64,
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
            ctx.queue.write_buffer(&b, 0, &uniform_bytes);
            b
        });
        let buf_index = |node: usize, bind: &Bind| -> Option<usize> {
            let n = &model.nodes[node];
            match bind {
                Bind::Input(k) => n.inputs.get(*k).map(|t| plan.buffer_of[t.0]),
                Bind::Output(k) => n.outputs.get(*k).map(|t| plan.buffer_of[t.0]),
                Bind::Param(_) => None,
            }
        };
        let mut steps = Vec::with_capacity(encoded.len());
        let mut node_ranges: Vec<(usize, std::ops::Range<usize>)> = Vec::new();
        let mut uniform_iter = uniform_offsets.into_iter();
        for (node, step) in encoded {
            let name = &model.nodes[node].name;
            match step {
                Step::Dispatch {
                    kernel,
                    binds,
                    workgroups,
                    ..
                } => {
                    let mut entries = Vec::new();
                    if let (Some(Some((off, size))), Some(u)) =
                        (uniform_iter.next(), uniforms.as_ref())
                    {
                        entries.push(wgpu::BindGroupEntry {
                            binding: 0,
                            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                                buffer: u,
                                offset: off,
                                size: wgpu::BufferSize::new(size),
                            }),
                        });
                    }
                    for (k, b) in binds.iter().enumerate() {
                        let buffer: &wgpu::Buffer = match b {
                            Bind::Param(p) => p,
                            other => match buf_index(node, other) {
                                Some(i) => &buffers[i],
                                None => return Err(Error::Gpu(format!("node '{name}': binding {} names a tensor the node does not have", k + 1))),
                            },
                        };
                        entries.push(wgpu::BindGroupEntry {
                            binding: k as u32 + 1,
                            resource: buffer.as_entire_binding(),
                        });
                    }
                    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
                        label: Some(&format!("{name}/{}", kernel.label)),
                        layout: &kernel.layout,
                        entries: &entries,
                    });
                    steps.push(Recorded::Dispatch {
                        node,
                        kernel,
                        bind_group,
                        workgroups,
                    });
                }
                Step::Copy {
                    src,
                    src_offset,
                    dst,
                    dst_offset,
                    size,
                } => {
                    let s = match &src {
                        Bind::Param(p) => Some(CopySrc::Param(p.clone())),
                        other => buf_index(node, other).map(CopySrc::Tensor),
                    };
                    let (Some(s), Some(d)) = (s, buf_index(node, &dst)) else {
                        return Err(Error::Gpu(format!(
                            "node '{name}': a copy names a tensor the node does not have"
                        )));
                    };
                    steps.push(Recorded::Copy {
                        src: s,
                        src_offset,
                        dst: d,
                        dst_offset,
                        size,
                    });
                }
            }
            match node_ranges.last_mut() {
                Some((n, r)) if *n == node => r.end = steps.len(),
                _ => node_ranges.push((node, steps.len() - 1..steps.len())),
            }
        }
        Ok(Session {
            model,
            shapes,
            plan,
            buffers,
            staging,
            steps,
            _uniforms: uniforms,
            node_ranges,
        })
    }

    /// Convenience: a session for the shapes of `inputs`.
    pub fn for_inputs(model: &'m Model, inputs: &[(&str, &Tensor)]) -> Result<Session<'m>> {
        let shapes: Vec<(String, Shape)> = inputs
            .iter()
            .map(|(n, t)| (n.to_string(), t.shape.clone()))
            .collect();
        Session::new(model, &shapes)
    }

    pub fn model(&self) -> &Model {
        self.model
    }

    fn upload_inputs(&self, inputs: &[(&str, &Tensor)]) -> Result<()> {
        let m = self.model;
        for (name, _) in inputs {
            if !m.inputs.iter().any(|d| d.name == *name) {
                return Err(Error::input(*name, "the model has no such input"));
            }
        }
        for (decl, id) in m.inputs.iter().zip(&m.input_ids) {
            let t = inputs
                .iter()
                .find(|(n, _)| *n == decl.name)
                .map(|(_, t)| *t)
                .ok_or_else(|| Error::input(&decl.name, "missing"))?;
            let want = &self.shapes[id.0];
            if &t.shape != want || t.data.len() != numel(want) {
                return Err(Error::input(
                    &decl.name,
                    format!(
                        "has shape {:?}, this session was planned for {want:?}",
                        t.shape
                    ),
                ));
            }
            m.ctx.queue.write_buffer(
                &self.buffers[self.plan.buffer_of[id.0]],
                0,
                bytemuck::cast_slice(&t.data),
            );
        }
        Ok(())
    }

    fn record(&self, encoder: &mut wgpu::CommandEncoder, range: std::ops::Range<usize>) {
        let mut i = range.start;
        while i < range.end {
            match &self.steps[i] {
                Recorded::Copy {
                    src,
                    src_offset,
                    dst,
                    dst_offset,
                    size,
                } => {
                    let src = match src {
                        CopySrc::Tensor(i) => &self.buffers[*i],
                        CopySrc::Param(p) => p.as_ref(),
                    };
                    encoder.copy_buffer_to_buffer(
                        src,
                        *src_offset,
                        &self.buffers[*dst],
                        *dst_offset,
                        *size,
                    );
                    i += 1;
                }
                Recorded::Dispatch { .. } => {
                    let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some("depthc"),
                        timestamp_writes: None,
                    });
                    while i < range.end {
                        let Recorded::Dispatch {
                            kernel,
                            bind_group,
                            workgroups,
                            ..
                        } = &self.steps[i]
                        else {
                            break;
                        };
                        pass.set_pipeline(&kernel.pipeline);
                        pass.set_bind_group(0, bind_group, &[]);
                        pass.dispatch_workgroups(workgroups[0], workgroups[1], workgroups[2]);
                        i += 1;
                    }
                }
            }
        }
    }

    fn read_outputs(&self) -> Result<Vec<(String, Tensor)>> {
        let m = self.model;
        let mut out = Vec::with_capacity(self.staging.len());
        for ((decl, id), staging) in m.outputs.iter().zip(&m.output_ids).zip(&self.staging) {
            let n = numel(&self.shapes[id.0]);
            let data = {
                let view = staging
                    .get_mapped_range(..)
                    .map_err(|e| Error::Gpu(format!("reading '{}': {e:?}", decl.name)))?;
                bytemuck::cast_slice::<u8, f32>(&view[..n * 4]).to_vec()
            };
            staging.unmap();
            out.push((
                decl.name.clone(),
                Tensor {
                    shape: self.shapes[id.0].clone(),
                    data,
                },
            ));
        }
        Ok(out)
    }

    /// Runs the model: one upload per input, one command buffer, one submission, one readback.
    /// Outputs come back under their graph names, in declaration order.
    pub fn run(&mut self, inputs: &[(&str, &Tensor)]) -> Result<Vec<(String, Tensor)>> {
        let ctx = self.model.ctx.clone();
        ctx.scoped("running the model", || {
            self.upload_inputs(inputs)?;
            let mut encoder = ctx
                .device
                .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                    label: Some("depthc/run"),
                });
            self.record(&mut encoder, 0..self.steps.len());
            for (id, staging) in self.model.output_ids.iter().zip(&self.staging) {
                encoder.copy_buffer_to_buffer(
                    &self.buffers[self.plan.buffer_of[id.0]],
                    0,
                    staging,
                    0,
                    staging.size(),
                );
            }
            let readbacks: Vec<&wgpu::Buffer> = self.staging.iter().collect();
            ctx.submit_and_wait(encoder.finish(), &readbacks)
        })?;
        self.read_outputs()
    }

    /// Runs node by node, one submission each, and returns each node's wall time. For
    /// benchmarks only: the per-node waits make the total slower than [`Session::run`].
    pub fn profile(&mut self, inputs: &[(&str, &Tensor)]) -> Result<Vec<(usize, Duration)>> {
        let ctx = self.model.ctx.clone();
        ctx.scoped("profiling the model", || {
            self.upload_inputs(inputs)?;
            ctx.submit_and_wait(
                ctx.device
                    .create_command_encoder(&Default::default())
                    .finish(),
                &[],
            )?;
            let mut times = Vec::new();
            for (node, range) in self.node_ranges.clone() {
                let mut encoder =
                    ctx.device
                        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                            label: Some("depthc/profile"),
                        });
                self.record(&mut encoder, range);
                let t0 = Instant::now();
                ctx.submit_and_wait(encoder.finish(), &[])?;
                times.push((node, t0.elapsed()));
            }
            Ok(times)
        })
    }

    /// The dispatch count of one run.
    pub fn dispatch_count(&self) -> usize {
        self.steps
            .iter()
            .filter(|s| matches!(s, Recorded::Dispatch { .. }))
            .count()
    }

    /// Which node each recorded step belongs to (for diagnostics).
    pub fn step_nodes(&self) -> Vec<usize> {
        self.steps
            .iter()
            .map(|s| match s {
                Recorded::Dispatch { node, .. } => *node,
                Recorded::Copy { .. } => usize::MAX,
            })
            .collect()
    }
}
