use super::tune;
use super::{MemoryPlan, Model};
use crate::device::storage::{self, Storage, F16_MAX};
use crate::device::Kernel;
use crate::error::{Error, Result, TooLarge};
use crate::inputs::{InputKind, Intrinsics, SPARSE_DEPTH};
use crate::io::depth::{KITTI_DEPTH_SCALE, ROS16_SCALE};
use crate::ops::{convert, grid_1d, numel, Bind, Shape, Step};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// wgpu's limit on the queries of one query set.
const MAX_QUERIES: usize = 4096;

/// How [`Session::profile`] timed the nodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ProfileClock {
    /// GPU timestamps between the nodes of one submission: the real run.
    GpuTimestamps,
    /// The host's clock around one submission per node (no timestamp queries on the device).
    WallPerSubmission,
}

/// One node's time in a [`Profile`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NodeTime {
    /// The index into [`Model::nodes`].
    pub node: usize,
    /// When it started, from the start of the first node.
    pub start: Duration,
    /// How long it ran.
    pub duration: Duration,
}

/// The nodes of one run with their times, in execution order ([`Session::profile`]).
#[derive(Clone, Debug)]
pub struct Profile {
    /// How the times were taken.
    pub clock: ProfileClock,
    /// One entry per node, in execution order.
    pub nodes: Vec<NodeTime>,
}

impl Profile {
    /// The sum of the nodes' times.
    pub fn total(&self) -> Duration {
        self.nodes.iter().map(|n| n.duration).sum()
    }
}

/// A host tensor: f32 values in row-major order.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    /// Dimensions, outermost first (NCHW for images).
    pub shape: Vec<usize>,
    /// `shape`'s product of values, row-major.
    pub data: Vec<f32>,
}

impl Tensor {
    /// A tensor of `shape` holding `data`; refused unless the lengths agree.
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
    /// A tensor of `shape` filled with 0.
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

/// One input of [`Session::run_into`], read straight from the caller's memory: no copy into a
/// host tensor is made. Lengths must be the element count of the shape the session was planned
/// for.
#[derive(Clone, Copy, Debug)]
pub enum Input<'a> {
    /// f32 values in the model's units, row-major, uploaded as they are.
    F32(&'a [f32]),
    /// KITTI depth, uint16 with metres = value / 256 (0 = no measurement), converted on the GPU.
    KittiDepth(&'a [u16]),
    /// ROS REP 118 `16UC1` depth, uint16 millimetres (0 = invalid), converted on the GPU to
    /// metres.
    Millimetres(&'a [u16]),
    /// Pinhole intrinsics, one per batch item, for an `[N, 4]` input (fx, fy, cx, cy as f32).
    Intrinsics(&'a [Intrinsics]),
}

impl<'a> From<&'a [f32]> for Input<'a> {
    fn from(v: &'a [f32]) -> Input<'a> {
        Input::F32(v)
    }
}

impl<'a> From<&'a Tensor> for Input<'a> {
    /// The tensor's values (the session checks their count, not the tensor's shape).
    fn from(t: &'a Tensor) -> Input<'a> {
        Input::F32(&t.data)
    }
}

impl<'a> From<&'a Intrinsics> for Input<'a> {
    /// One camera, for an input of shape `[1, 4]`.
    fn from(k: &'a Intrinsics) -> Input<'a> {
        Input::Intrinsics(std::slice::from_ref(k))
    }
}

impl Input<'_> {
    /// Values the caller gave (intrinsics count four per camera).
    fn len(&self) -> usize {
        match self {
            Input::F32(v) => v.len(),
            Input::KittiDepth(v) | Input::Millimetres(v) => v.len(),
            Input::Intrinsics(k) => k.len() * 4,
        }
    }

    fn describe(&self) -> &'static str {
        match self {
            Input::F32(_) => "f32 values",
            Input::KittiDepth(_) => "KITTI u16 depth values",
            Input::Millimetres(_) => "u16 millimetre depth values",
            Input::Intrinsics(_) => "intrinsics values (4 per camera)",
        }
    }
}

/// Whether input `p` holds depth (metres ≥ 0): the `sparse_depth` kind.
fn is_depth(p: &PlannedTensor) -> bool {
    p.kind.is_some_and(|k| k.name == SPARSE_DEPTH.name)
}

/// Refuses what an input cannot hold, naming it, the count and the first bad value: NaN or
/// infinity in f32 values of a known kind (`sparse_depth`, `rgb`, `intrinsics`), negative depth
/// in a depth input, u16 depth for a known input that is
/// not depth, intrinsics that [`Intrinsics::new`] would refuse. One pass over the values, no
/// allocation unless it fails.
fn check_values(p: &PlannedTensor, input: &Input) -> Result<()> {
    match *input {
        // An input of no known kind is a raw tensor with the model's own meaning (NaN may mark
        // "no value", as in ROS `32FC1`): passed as given.
        Input::F32(_) if p.kind.is_none() => Ok(()),
        Input::F32(v) => {
            let depth = is_depth(p);
            // Branch-free, so the common all-good pass vectorises: NaN fails every comparison.
            let good = |x: f32| match depth {
                true => (0.0..f32::INFINITY).contains(&x),
                false => x.abs() < f32::INFINITY,
            };
            if v.iter().fold(true, |ok, &x| ok & good(x)) {
                return Ok(());
            }
            let non_finite = v.iter().filter(|x| !x.is_finite()).count();
            let negative = v.iter().filter(|&&x| x < 0.0 && x.is_finite()).count();
            let first = v.iter().position(|&x| !good(x)).unwrap_or(0);
            let mut counts = Vec::new();
            if non_finite > 0 {
                counts.push(format!("{non_finite} NaN or infinite"));
            }
            if depth && negative > 0 {
                counts.push(format!("{negative} negative"));
            }
            let rule = match depth {
                true => "depths are finite metres ≥ 0, 0 = no measurement",
                false => "values must be finite",
            };
            Err(Error::input(
                &p.name,
                format!(
                    "{} of {} values (first at index {first} {:?} of shape {:?}: {}); {rule}",
                    counts.join(" and "),
                    v.len(),
                    unravel(first, &p.shape),
                    p.shape,
                    v[first]
                ),
            ))
        }
        Input::KittiDepth(_) | Input::Millimetres(_) => match p.kind {
            Some(k) if k.name != SPARSE_DEPTH.name => Err(Error::input(
                &p.name,
                format!(
                    "{} given, but '{}' is {} ({}): u16 depth converts only into depth inputs; give f32 values",
                    input.describe(),
                    k.name,
                    k.layout.describe(),
                    k.description
                ),
            )),
            _ => Ok(()),
        },
        Input::Intrinsics(ks) => {
            for (i, k) in ks.iter().enumerate() {
                Intrinsics::new(k.fx, k.fy, k.cx, k.cy)
                    .map_err(|m| Error::input(&p.name, format!("camera {i}: {m}")))?;
            }
            Ok(())
        }
    }
}

/// With f16 storage: refuses an f32 input with a value beyond ±[`F16_MAX`] (it would be
/// stored as infinity), naming the input, the count, the first such value and the limit. u16
/// depth (at most 65535 / 256 or / 1000 metres) and intrinsics rows are not checked: they fit.
fn check_f16_input(p: &PlannedTensor, input: &Input) -> Result<()> {
    let Input::F32(v) = *input else {
        return Ok(());
    };
    // NaN fails the comparison: it passes as NaN, as in f32 storage.
    if v.iter().fold(true, |ok, &x| ok & !(x.abs() > F16_MAX)) {
        return Ok(());
    }
    let over = v.iter().filter(|x| x.abs() > F16_MAX).count();
    let first = v.iter().position(|x| x.abs() > F16_MAX).unwrap_or(0);
    Err(Error::input(
        &p.name,
        format!(
            "{over} of {} values are beyond the f16 range ±{F16_MAX} (first at index {first} {:?} of shape {:?}: {}); f16 storage cannot hold them: use f32 storage",
            v.len(),
            unravel(first, &p.shape),
            p.shape,
            v[first]
        ),
    ))
}

/// The position of flat index `i` in `shape`, outermost first.
fn unravel(mut i: usize, shape: &[usize]) -> Vec<usize> {
    let mut at = vec![0; shape.len()];
    for (a, &d) in at.iter_mut().zip(shape).rev() {
        *a = i % d.max(1);
        i /= d.max(1);
    }
    at
}

/// Bytes of the largest tensor's buffer at `shapes` (in the context's storage type), or `None`
/// when the model refuses them.
fn peak_tensor_bytes(model: &Model, shapes: &[(String, Shape)]) -> Option<u64> {
    let all = model.infer_shapes(shapes).ok()?;
    let storage = model.ctx.storage();
    all.iter().map(|s| storage.buffer_bytes(numel(s))).max()
}

/// The largest `k` in `1..=max_k` for which `probe(k)` fits (`Some(true)`), given that `probe`
/// is over the limit (`Some(false)`) at `max_k` and that being over is monotone in `k`; `None`
/// marks a size the model refuses. Binary search for the first size over, then down from it.
fn largest_fitting(max_k: usize, probe: impl Fn(usize) -> Option<bool>) -> Option<usize> {
    let (mut lo, mut hi) = (0, max_k);
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        match probe(mid) {
            Some(false) => hi = mid,
            _ => lo = mid,
        }
    }
    (1..=lo).rev().take(64).find(|&k| probe(k) == Some(true))
}

/// When a tensor's buffer at `input_shapes` (inferred as `shapes`) is over `limit` bytes: the
/// largest tensor, and the largest input sizes that fit at the same height and at the same
/// aspect ratio (multiples of the model's spatial multiple), found by shape inference. Buffers
/// are sized in the context's storage type (f16 storage: 2 bytes a value).
fn too_large(
    model: &Model,
    input_shapes: &[(String, Shape)],
    shapes: &[Shape],
    limit: u64,
) -> Option<TooLarge> {
    let storage = model.ctx.storage();
    let bytes = |s: &Shape| storage.buffer_bytes(numel(s));
    // The largest tensor (the first of equals): the one that bounds the sizes that fit.
    let (t, peak) =
        shapes.iter().map(bytes).enumerate().fold(
            (0, 0),
            |best, (t, b)| if b > best.1 { (t, b) } else { best },
        );
    if peak <= limit {
        return None;
    }
    let node = model
        .nodes
        .iter()
        .find(|n| n.outputs.iter().any(|o| o.0 == t))
        .map(|n| (n.name.clone(), n.op_name.clone()));
    let hw = model.input_hw(input_shapes);
    let m = model.spatial_multiple().unwrap_or(1);
    let fits = |h: usize, w: usize| {
        let at = model.shapes_at(input_shapes, h, w)?;
        peak_tensor_bytes(model, &at).map(|b| b <= limit)
    };
    let (at_height, at_aspect) = match hw {
        Some((h, w)) if h >= m && w >= m => {
            let at_height = largest_fitting(w / m, |k| fits(h, k * m)).map(|k| (h, k * m));
            let width_at = |k: usize| (k * m * w / h) / m * m;
            let at_aspect = largest_fitting(h / m, |k| match width_at(k) {
                0 => None,
                w2 => fits(k * m, w2),
            })
            .map(|k| (k * m, width_at(k)));
            (at_height, at_aspect)
        }
        _ => (None, None),
    };
    Some(TooLarge {
        tensor: model.tensor_names[t].clone(),
        node,
        shape: shapes[t].clone(),
        needed: bytes(&shapes[t]),
        limit,
        requested: hw,
        at_height,
        at_aspect,
    })
}

/// A graph input or output of a session: its name, the shape the session was planned for and,
/// for an input, its kind (see [`crate::inputs`]).
#[derive(Debug, Clone)]
pub struct PlannedTensor {
    /// The graph name.
    pub name: String,
    /// The shape of this session.
    pub shape: Vec<usize>,
    /// The input kind of that name; `None` for outputs and inputs of other names.
    pub kind: Option<&'static InputKind>,
}

impl PlannedTensor {
    /// Elements: the product of the shape (the length of the slice it is read from or into).
    pub fn len(&self) -> usize {
        numel(&self.shape)
    }

    /// Whether the tensor has no elements (never, for a planned session).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The buffers that take one input as u16 words and the bind groups converting them into its
/// f32 tensor (created on the first u16 run of that input).
struct U16Upload {
    words: wgpu::Buffer,
    /// Two uniform slots: KITTI (÷256) at 0, millimetres (÷1000) at the offset alignment.
    _uniforms: wgpu::Buffer,
    kitti: wgpu::BindGroup,
    millimetres: wgpu::BindGroup,
    workgroups: [u32; 3],
}

/// Which conversion an input needs in the current run.
#[derive(Clone, Copy, Debug, PartialEq)]
enum U16Scale {
    Kitti,
    Millimetres,
}

/// A model planned for fixed input shapes. Creating it allocates every buffer, writes every
/// dispatch's uniforms and creates every bind group; [`Session::run_into`] then only uploads
/// inputs, records one command buffer, submits once and copies the outputs into the caller's
/// slices.
///
/// A session owns what it needs (an `Arc` of its model, its buffers), so it is `'static` and
/// `Send`: sessions of one model can run on several threads. Their submissions are serialised by
/// the context ([`crate::Context::submit_and_wait`], the device's one poller).
///
/// ```
/// use depthc::{models, Context, Input, Session};
/// let ctx = Context::new()?;
/// let model = models::resolve(&ctx, models::DEFAULT_MODEL)?;
/// let mut session = Session::for_size(&model, 1, 16, 32)?;
/// assert_eq!(session.inputs()[0].name, "sparse_depth");
/// let kitti = vec![0u16; 16 * 32]; // a KITTI depth PNG's pixels: metres = value / 256
/// let mut depth = vec![0f32; 16 * 32];
/// session.run_into(&[("sparse_depth", Input::KittiDepth(&kitti))], &mut [("depth", &mut depth)])?;
/// # Ok::<(), depthc::Error>(())
/// ```
pub struct Session {
    model: Arc<Model>,
    /// Shape of every tensor, by id.
    pub shapes: Vec<Shape>,
    /// Where each tensor lives.
    pub plan: MemoryPlan,
    buffers: Vec<wgpu::Buffer>,
    staging: Vec<wgpu::Buffer>,
    steps: Vec<Recorded>,
    _uniforms: Option<wgpu::Buffer>,
    /// The kernel variant each node runs (`None`: its op has one), by node index.
    variants: Vec<Option<String>>,
    /// Node index of each recorded dispatch range, for profiling.
    node_ranges: Vec<(usize, std::ops::Range<usize>)>,
    inputs: Vec<PlannedTensor>,
    outputs: Vec<PlannedTensor>,
    depth_u16: Arc<Kernel>,
    /// By model input: its u16 upload, once one was made.
    u16_uploads: Vec<Option<U16Upload>>,
    /// By model input: the conversion the current run records (reused, so runs allocate nothing).
    u16_pending: Vec<Option<U16Scale>>,
    /// The run [`Session::start`] submitted, until [`Session::finish_into`] waits for it.
    in_flight: Option<crate::device::Submitted>,
    /// How tensors are stored (the context's [`Storage`]).
    storage: Storage,
    /// With f16 storage: f16 bits of the input being uploaded (reused, so runs do not allocate).
    f16_scratch: Vec<u16>,
}

fn in_flight_error() -> Error {
    Error::Gpu("this session has a started run: finish it before running again".into())
}

/// Sessions move to, and models are shared between, threads.
const _: () = {
    const fn send_sync<T: Send + Sync + 'static>() {}
    send_sync::<Session>();
    send_sync::<Model>();
    send_sync::<crate::Context>();
};

/// A session's recorded work: its steps, the step range of each node, and the uniform buffer
/// they bind.
pub(super) struct RecordedSteps {
    steps: Vec<Recorded>,
    node_ranges: Vec<(usize, std::ops::Range<usize>)>,
    uniforms: Option<wgpu::Buffer>,
}

impl RecordedSteps {
    /// Records every step into `encoder` (the tuner times variants this way).
    pub(super) fn record(&self, encoder: &mut wgpu::CommandEncoder, buffers: &[wgpu::Buffer]) {
        record_range(encoder, &self.steps, buffers, 0..self.steps.len());
    }
}

/// Checks every dispatch's contract, writes the uniforms into one buffer at aligned offsets and
/// creates the bind groups of `encoded` (node index, step) over the session's `buffers`.
pub(super) fn record_steps(
    model: &Model,
    plan: &MemoryPlan,
    buffers: &[wgpu::Buffer],
    encoded: Vec<(usize, Step)>,
) -> Result<RecordedSteps> {
    let ctx = &model.ctx;
    let device = &ctx.device;
    let align = ctx.limits.min_uniform_buffer_offset_alignment.max(16) as usize;
    let encoded = match ctx.storage() {
        Storage::F32 => encoded,
        Storage::F16 => f16_copies(model, encoded)?,
    };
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
    let uniforms = match uniform_bytes.is_empty() {
        true => None,
        false => {
            let b = ctx.create_buffer(
                "uniforms",
                uniform_bytes.len() as u64,
                wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            )?;
            ctx.queue.write_buffer(&b, 0, &uniform_bytes);
            Some(b)
        }
    };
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
                if let (Some(Some((off, size))), Some(u)) = (uniform_iter.next(), uniforms.as_ref())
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
                    let tensor = matches!(b, Bind::Input(_) | Bind::Output(_));
                    let binding = k as u32 + 1;
                    if tensor
                        && (kernel.storage != ctx.storage()
                            || kernel.word_bindings.contains(&binding))
                    {
                        return Err(Error::Gpu(format!(
                            "node '{name}' ({}): kernel {} reads binding {binding} as 32-bit words (or in {} storage), so it cannot take {} tensors; use f32 storage",
                            model.nodes[node].op_name,
                            kernel.label,
                            kernel.storage.name(),
                            ctx.storage().name()
                        )));
                    }
                    let buffer: &wgpu::Buffer = match b {
                        Bind::Param(p) => p,
                        other => match buf_index(node, other) {
                            Some(i) => &buffers[i],
                            None => {
                                return Err(Error::Gpu(format!(
                                "node '{name}': binding {} names a tensor the node does not have",
                                k + 1
                            )))
                            }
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
    Ok(RecordedSteps {
        steps,
        node_ranges,
        uniforms,
    })
}

/// `encoded` for f16 storage: every tensor copy's byte offsets and size (which ops give for f32)
/// halved, or, where that puts one off the 4-byte grid buffer copies need, a value-copy
/// dispatch ([`convert::copy_values_step`]) instead.
fn f16_copies(model: &Model, encoded: Vec<(usize, Step)>) -> Result<Vec<(usize, Step)>> {
    encoded
        .into_iter()
        .map(|(node, step)| {
            let Step::Copy {
                src,
                src_offset,
                dst,
                dst_offset,
                size,
            } = step
            else {
                return Ok((node, step));
            };
            if (src_offset | dst_offset | size) % 4 != 0 {
                return Err(Error::Gpu(format!(
                    "node '{}': a copy of {size} bytes at offsets {src_offset}, {dst_offset} is not in whole f32 values",
                    model.nodes[node].name
                )));
            }
            let (so, d, n) = (src_offset / 2, dst_offset / 2, size / 2);
            if (so | d | n) % 4 == 0 {
                return Ok((
                    node,
                    Step::Copy {
                        src,
                        src_offset: so,
                        dst,
                        dst_offset: d,
                        size: n,
                    },
                ));
            }
            let value = |b: u64| (b / 4) as usize;
            let step = convert::copy_values_step(
                &model.ctx,
                src,
                value(src_offset),
                dst,
                value(dst_offset),
                value(size),
            )?;
            Ok((node, step))
        })
        .collect()
}

/// Records `steps[range]` into `encoder`, consecutive dispatches in one compute pass.
fn record_range(
    encoder: &mut wgpu::CommandEncoder,
    steps: &[Recorded],
    buffers: &[wgpu::Buffer],
    range: std::ops::Range<usize>,
) {
    let mut i = range.start;
    while i < range.end {
        match &steps[i] {
            Recorded::Copy {
                src,
                src_offset,
                dst,
                dst_offset,
                size,
            } => {
                let src = match src {
                    CopySrc::Tensor(i) => &buffers[*i],
                    CopySrc::Param(p) => p.as_ref(),
                };
                encoder.copy_buffer_to_buffer(src, *src_offset, &buffers[*dst], *dst_offset, *size);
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
                    } = &steps[i]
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

impl Session {
    /// Plans `model` for the given input shapes (name → shape, one per graph input). A size
    /// at which a tensor would exceed the device's storage-binding limit is refused with
    /// [`Error::TooLarge`], which names the largest input sizes that fit.
    pub fn new(model: &Arc<Model>, input_shapes: &[(String, Shape)]) -> Result<Session> {
        let ctx = model.ctx.clone();
        let depth_u16 = convert::depth_u16_kernel(&ctx)?;
        ctx.scoped("creating the session", || {
            Self::create(model, input_shapes, depth_u16)
        })
    }

    /// A session for `[n, ·, h, w]`: every input's shape from its declaration (symbols `N`, `H`,
    /// `W`), as [`Model::input_shapes_for`] gives them.
    pub fn for_size(model: &Arc<Model>, n: usize, h: usize, w: usize) -> Result<Session> {
        Session::new(model, &model.input_shapes_for(n, h, w)?)
    }

    fn create(
        model: &Arc<Model>,
        input_shapes: &[(String, Shape)],
        depth_u16: Arc<Kernel>,
    ) -> Result<Session> {
        let ctx = model.ctx.clone();
        let shapes = model.infer_shapes(input_shapes)?;
        let storage = ctx.storage();
        let tensor_bytes: Vec<u64> = shapes
            .iter()
            .map(|s| storage.buffer_bytes(numel(s)))
            .collect();
        let limit = ctx.binding_limit();
        if let Some(refusal) = too_large(model, input_shapes, &shapes, limit) {
            return Err(Error::TooLarge(Box::new(refusal)));
        }
        // Nodes that pass an input through at these shapes record nothing; their output shares
        // the input's buffer (graph outputs keep buffers of their own).
        let mut alias_of = vec![None; shapes.len()];
        for node in &model.nodes {
            let ins: Vec<Shape> = node.inputs.iter().map(|t| shapes[t.0].clone()).collect();
            if let (Some(k), [out]) = (node.op.passes_through(&ins), node.outputs.as_slice()) {
                if let Some(src) = node.inputs.get(k) {
                    if !model.output_ids.contains(out) && shapes[src.0] == shapes[out.0] {
                        alias_of[out.0] = Some(*src);
                    }
                }
            }
        }
        let plan = MemoryPlan::with_aliases(model, &tensor_bytes, &alias_of);
        let planned = |decls: &[super::TensorDecl], ids: &[crate::graph::TensorId]| {
            decls
                .iter()
                .zip(ids)
                .map(|(d, id)| PlannedTensor {
                    name: d.name.clone(),
                    shape: shapes[id.0].clone(),
                    kind: d.kind,
                })
                .collect::<Vec<_>>()
        };
        let inputs = planned(&model.inputs, &model.input_ids);
        let outputs = planned(&model.outputs, &model.output_ids);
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
                ctx.create_buffer(&format!("tensor/{}", names.join("+")), size, usage)
            })
            .collect::<Result<_>>()?;
        let staging: Vec<wgpu::Buffer> = model
            .output_ids
            .iter()
            .map(|t| {
                ctx.create_buffer(
                    &format!("readback/{}", model.tensor_names[t.0]),
                    tensor_bytes[t.0],
                    wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                )
            })
            .collect::<Result<_>>()?;

        // Every node encoded with its kernel variant (the tuner's choice, or the op's own).
        let mut variants = tune::choose_variants(model, &shapes, &plan, &buffers)?;
        let mut encoded: Vec<(usize, Step)> = Vec::new();
        for (i, node) in model.nodes.iter().enumerate() {
            if node.outputs.iter().any(|t| alias_of[t.0].is_some()) {
                continue; // passed through: nothing to record
            }
            let ins: Vec<Shape> = node.inputs.iter().map(|t| shapes[t.0].clone()).collect();
            if variants[i].is_none() {
                variants[i] = node.op.default_variant(&ins);
            }
            let outs: Vec<Shape> = node.outputs.iter().map(|t| shapes[t.0].clone()).collect();
            let steps = match &variants[i] {
                Some(v) => node.op.encode_variant(&ctx, &ins, &outs, v)?,
                None => node.op.encode(&ins, &outs),
            };
            encoded.extend(steps.into_iter().map(|s| (i, s)));
        }
        let RecordedSteps {
            steps,
            node_ranges,
            uniforms,
        } = record_steps(model, &plan, &buffers, encoded)?;
        let n_inputs = model.inputs.len();
        Ok(Session {
            model: model.clone(),
            shapes,
            plan,
            buffers,
            staging,
            steps,
            _uniforms: uniforms,
            variants,
            node_ranges,
            inputs,
            outputs,
            depth_u16,
            u16_uploads: (0..n_inputs).map(|_| None).collect(),
            u16_pending: vec![None; n_inputs],
            in_flight: None,
            storage,
            f16_scratch: Vec::new(),
        })
    }

    /// Convenience: a session for the shapes of `inputs`.
    pub fn for_inputs(model: &Arc<Model>, inputs: &[(&str, &Tensor)]) -> Result<Session> {
        let shapes: Vec<(String, Shape)> = inputs
            .iter()
            .map(|(n, t)| (n.to_string(), t.shape.clone()))
            .collect();
        Session::new(model, &shapes)
    }

    /// The model this session runs.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    /// The graph inputs with this session's shapes, in declaration order.
    pub fn inputs(&self) -> &[PlannedTensor] {
        &self.inputs
    }

    /// The graph outputs with this session's shapes, in declaration order.
    pub fn outputs(&self) -> &[PlannedTensor] {
        &self.outputs
    }

    /// Creates input `k`'s u16 upload buffers the first time it is given as u16.
    fn u16_upload(&mut self, k: usize) -> Result<&U16Upload> {
        if self.u16_uploads[k].is_none() {
            let upload = self.new_u16_upload(k)?;
            self.u16_uploads[k] = Some(upload);
        }
        self.u16_uploads[k]
            .as_ref()
            .ok_or_else(|| Error::Gpu("u16 upload buffers missing".into()))
    }

    fn new_u16_upload(&self, k: usize) -> Result<U16Upload> {
        let ctx = &self.model.ctx;
        let id = self.model.input_ids[k];
        let n = numel(&self.shapes[id.0]);
        let target = &self.buffers[self.plan.buffer_of[id.0]];
        let kernel = &self.depth_u16;
        let device = &ctx.device;
        let name = &self.model.inputs[k].name;
        let words = ctx.create_buffer(
            &format!("u16 words/{name}"),
            (n.div_ceil(2) * 4) as u64,
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST,
        )?;
        let align = ctx.limits.min_uniform_buffer_offset_alignment.max(16) as u64;
        let uniforms = ctx.create_buffer(
            &format!("u16 scales/{name}"),
            align + 16,
            wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        )?;
        ctx.queue.write_buffer(
            &uniforms,
            0,
            &convert::depth_u16_uniform(n as u32, KITTI_DEPTH_SCALE),
        );
        ctx.queue.write_buffer(
            &uniforms,
            align,
            &convert::depth_u16_uniform(n as u32, ROS16_SCALE),
        );
        let group = |offset: u64| {
            device.create_bind_group(&wgpu::BindGroupDescriptor {
                label: Some(&format!("u16 to f32/{name}")),
                layout: &kernel.layout,
                entries: &[
                    wgpu::BindGroupEntry {
                        binding: 0,
                        resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                            buffer: &uniforms,
                            offset,
                            size: wgpu::BufferSize::new(16),
                        }),
                    },
                    wgpu::BindGroupEntry {
                        binding: 1,
                        resource: words.as_entire_binding(),
                    },
                    wgpu::BindGroupEntry {
                        binding: 2,
                        resource: target.as_entire_binding(),
                    },
                ],
            })
        };
        Ok(U16Upload {
            kitti: group(0),
            millimetres: group(align),
            words,
            _uniforms: uniforms,
            workgroups: grid_1d(n, convert::WG),
        })
    }

    /// Writes every graph input into its buffer (u16 depth into its words, for the conversion
    /// [`Session::record_conversions`] adds). Allocates nothing unless it fails.
    fn upload_inputs(&mut self, inputs: &[(&str, Input)]) -> Result<()> {
        let m = self.model.clone();
        for (name, _) in inputs {
            if m.input(name).is_none() {
                let known: Vec<&str> = m.inputs.iter().map(|d| d.name.as_str()).collect();
                return Err(Error::input(
                    *name,
                    format!("the model has no such input (inputs: {})", known.join(", ")),
                ));
            }
        }
        for k in 0..m.inputs.len() {
            self.u16_pending[k] = None;
            let planned = &self.inputs[k];
            let input = inputs
                .iter()
                .find(|(n, _)| *n == planned.name)
                .map(|(_, i)| *i)
                .ok_or_else(|| {
                    Error::input(
                        &planned.name,
                        format!("missing: this session needs shape {:?}", planned.shape),
                    )
                })?;
            let want = planned.len();
            if input.len() != want {
                return Err(Error::input(
                    &planned.name,
                    format!(
                        "got {} {}, this session was planned for shape {:?} ({want} values)",
                        input.len(),
                        input.describe(),
                        planned.shape
                    ),
                ));
            }
            check_values(planned, &input)?;
            if self.storage == Storage::F16 {
                check_f16_input(planned, &input)?;
            }
            let id = m.input_ids[k];
            let buffer = &self.buffers[self.plan.buffer_of[id.0]];
            match input {
                Input::F32(v) if self.storage == Storage::F16 => {
                    storage::f16_bytes_into(v, &mut self.f16_scratch);
                    m.ctx
                        .queue
                        .write_buffer(buffer, 0, bytemuck::cast_slice(&self.f16_scratch));
                }
                Input::F32(v) => m.ctx.queue.write_buffer(buffer, 0, bytemuck::cast_slice(v)),
                Input::Intrinsics(ks) => {
                    if !matches!(planned.shape.as_slice(), [n, 4] if *n == ks.len()) {
                        return Err(Error::input(
                            &planned.name,
                            format!(
                                "{} intrinsics given for an input of shape {:?} (intrinsics are [N, 4])",
                                ks.len(),
                                planned.shape
                            ),
                        ));
                    }
                    for (i, k) in ks.iter().enumerate() {
                        let row = [k.fx as f32, k.fy as f32, k.cx as f32, k.cy as f32];
                        if self.storage == Storage::F16 {
                            storage::f16_bytes_into(&row, &mut self.f16_scratch);
                            m.ctx.queue.write_buffer(
                                buffer,
                                i as u64 * 8,
                                bytemuck::cast_slice(&self.f16_scratch),
                            );
                        } else {
                            m.ctx.queue.write_buffer(
                                buffer,
                                i as u64 * 16,
                                bytemuck::cast_slice(&row),
                            );
                        }
                    }
                }
                Input::KittiDepth(v) | Input::Millimetres(v) => {
                    let scale = if matches!(input, Input::KittiDepth(_)) {
                        U16Scale::Kitti
                    } else {
                        U16Scale::Millimetres
                    };
                    let words = &self.u16_upload(k)?.words;
                    // Buffer writes are whole u32 words: an odd last value goes with a 0 beside it.
                    let even = v.len() & !1;
                    if even > 0 {
                        m.ctx
                            .queue
                            .write_buffer(words, 0, bytemuck::cast_slice(&v[..even]));
                    }
                    if even < v.len() {
                        let last = [v[even], 0u16];
                        m.ctx.queue.write_buffer(
                            words,
                            even as u64 * 2,
                            bytemuck::cast_slice(&last),
                        );
                    }
                    self.u16_pending[k] = Some(scale);
                }
            }
        }
        Ok(())
    }

    /// The u16 → f32 conversions of this run's u16 inputs, before the model's first node.
    fn record_conversions(&self, encoder: &mut wgpu::CommandEncoder) {
        if self.u16_pending.iter().all(Option::is_none) {
            return;
        }
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("depthc/u16 inputs"),
            timestamp_writes: None,
        });
        pass.set_pipeline(&self.depth_u16.pipeline);
        for (scale, upload) in self.u16_pending.iter().zip(&self.u16_uploads) {
            let (Some(scale), Some(u)) = (scale, upload) else {
                continue;
            };
            let group = match scale {
                U16Scale::Kitti => &u.kitti,
                U16Scale::Millimetres => &u.millimetres,
            };
            pass.set_bind_group(0, group, &[]);
            pass.dispatch_workgroups(u.workgroups[0], u.workgroups[1], u.workgroups[2]);
        }
    }

    fn record(&self, encoder: &mut wgpu::CommandEncoder, range: std::ops::Range<usize>) {
        record_range(encoder, &self.steps, &self.buffers, range);
    }

    /// Checks that every slice of `outputs` names a graph output and has its length.
    fn check_outputs(&self, outputs: &[(&str, &mut [f32])]) -> Result<()> {
        for (name, dst) in outputs {
            let Some(o) = self.outputs.iter().find(|o| o.name == *name) else {
                let known: Vec<&str> = self.outputs.iter().map(|o| o.name.as_str()).collect();
                return Err(Error::input(
                    *name,
                    format!(
                        "the model has no such output (outputs: {})",
                        known.join(", ")
                    ),
                ));
            };
            if dst.len() != o.len() {
                return Err(Error::input(
                    *name,
                    format!(
                        "output slice holds {} f32 values, this session's output has shape {:?} ({} values)",
                        dst.len(),
                        o.shape,
                        o.len()
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Copies the mapped readbacks into `outputs`, then unmaps every readback.
    fn read_outputs_into(&self, outputs: &mut [(&str, &mut [f32])]) -> Result<()> {
        let mut result = Ok(());
        for (name, dst) in outputs.iter_mut() {
            let Some(k) = self.outputs.iter().position(|o| o.name == *name) else {
                continue;
            };
            match self.staging[k].get_mapped_range(..) {
                Ok(view) if self.storage == Storage::F16 => {
                    let bits: &[u16] = bytemuck::cast_slice(&view[..dst.len() * 2]);
                    storage::f16_to_f32(bits, dst);
                }
                Ok(view) => {
                    dst.copy_from_slice(bytemuck::cast_slice(&view[..dst.len() * 4]));
                }
                Err(e) => {
                    result = Err(Error::Gpu(format!("reading output '{name}': {e:?}")));
                    break;
                }
            }
        }
        for staging in &self.staging {
            staging.unmap();
        }
        result
    }

    /// Runs the model on inputs read from the caller's memory and writes outputs into the
    /// caller's slices: one upload per input (u16 depth converted on the GPU), one command
    /// buffer, one submission, one readback. `outputs` may name any of the graph outputs (each
    /// slice exactly its shape's length); every graph input must be given. Values are checked
    /// first: NaN or infinity in an f32 input of a known kind, negative `sparse_depth`, u16
    /// depth for a non-depth input or bad intrinsics are an [`Error::Input`] naming the input,
    /// the count and the first bad value.
    ///
    /// Nothing of depthc's own is allocated per call once the session has run with the same
    /// kinds of input (the u16 upload buffers are made on the first u16 run); wgpu allocates for
    /// each submission (`tests/steady_state_alloc.rs` measures it).
    pub fn run_into(
        &mut self,
        inputs: &[(&str, Input)],
        outputs: &mut [(&str, &mut [f32])],
    ) -> Result<()> {
        self.check_outputs(outputs)?;
        if self.in_flight.is_some() {
            return Err(in_flight_error());
        }
        let ctx = self.model.ctx.clone();
        ctx.scoped("running the model", || {
            let commands = self.record_run(inputs)?;
            ctx.submit_and_wait(commands, &self.staging)
        })?;
        self.read_outputs_into(outputs)
    }

    /// Uploads `inputs` and records one whole run with its readback copies.
    fn record_run(&mut self, inputs: &[(&str, Input)]) -> Result<wgpu::CommandBuffer> {
        let ctx = self.model.ctx.clone();
        self.upload_inputs(inputs)?;
        let mut encoder = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("depthc/run"),
            });
        self.record_conversions(&mut encoder);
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
        Ok(encoder.finish())
    }

    /// Starts a run and returns without waiting for it: the inputs are checked and uploaded
    /// (so the caller's slices may be reused at once) and the work is submitted;
    /// [`Session::finish_into`] / [`Session::finish`] wait for it and read the outputs. Another
    /// session's run (e.g. the next frame's, on a second session of the same model) can be
    /// started meanwhile, so that upload, compute and readback of consecutive frames overlap
    /// (`depthc complete` does this). One run at a time per session.
    pub fn start(&mut self, inputs: &[(&str, Input)]) -> Result<()> {
        if self.in_flight.is_some() {
            return Err(in_flight_error());
        }
        let ctx = self.model.ctx.clone();
        let submitted = ctx.scoped("starting a run of the model", || {
            let commands = self.record_run(inputs)?;
            ctx.submit(commands, &self.staging)
        })?;
        self.in_flight = Some(submitted);
        Ok(())
    }

    /// [`Session::start`] with host tensors (their shapes checked).
    pub fn start_tensors(&mut self, inputs: &[(&str, &Tensor)]) -> Result<()> {
        let inputs = self.tensor_inputs(inputs)?;
        self.start(&inputs)
    }

    /// Waits for the run [`Session::start`] began and writes the outputs into the caller's
    /// slices (as [`Session::run_into`] does).
    pub fn finish_into(&mut self, outputs: &mut [(&str, &mut [f32])]) -> Result<()> {
        let Some(submitted) = self.in_flight.take() else {
            return Err(Error::Gpu(
                "finish: no run of this session was started".into(),
            ));
        };
        let checked = self.check_outputs(outputs);
        let ctx = self.model.ctx.clone();
        let waited = ctx.scoped("waiting for a run of the model", || ctx.wait(submitted));
        if let Err(e) = checked.and(waited) {
            // The readbacks may be mapped: unmap them so the session stays usable.
            for staging in &self.staging {
                staging.unmap();
            }
            return Err(e);
        }
        self.read_outputs_into(outputs)
    }

    /// [`Session::finish_into`] returning every output under its graph name.
    pub fn finish(&mut self) -> Result<Vec<(String, Tensor)>> {
        let mut out = self.output_tensors();
        let mut slices: Vec<(&str, &mut [f32])> = out
            .iter_mut()
            .map(|(n, t)| (n.as_str(), t.data.as_mut_slice()))
            .collect();
        self.finish_into(&mut slices)?;
        Ok(out)
    }

    /// Zeroed host tensors for every output, in declaration order.
    fn output_tensors(&self) -> Vec<(String, Tensor)> {
        self.outputs
            .iter()
            .map(|o| (o.name.clone(), Tensor::zeros(o.shape.clone())))
            .collect()
    }

    /// Checks host tensors against the planned shapes and views them as [`Input::F32`].
    fn tensor_inputs<'a>(
        &self,
        inputs: &[(&'a str, &'a Tensor)],
    ) -> Result<Vec<(&'a str, Input<'a>)>> {
        for (name, t) in inputs {
            if let Some(p) = self.inputs.iter().find(|p| p.name == *name) {
                if t.shape != p.shape || t.data.len() != p.len() {
                    return Err(Error::input(
                        *name,
                        format!(
                            "has shape {:?}, this session was planned for {:?}",
                            t.shape, p.shape
                        ),
                    ));
                }
            }
        }
        Ok(inputs.iter().map(|(n, t)| (*n, Input::from(*t))).collect())
    }

    /// Runs the model on host tensors ([`Session::run_into`] with [`Input::F32`]) and returns
    /// every output under its graph name, in declaration order.
    pub fn run(&mut self, inputs: &[(&str, &Tensor)]) -> Result<Vec<(String, Tensor)>> {
        let inputs = self.tensor_inputs(inputs)?;
        let mut out = self.output_tensors();
        let mut slices: Vec<(&str, &mut [f32])> = out
            .iter_mut()
            .map(|(n, t)| (n.as_str(), t.data.as_mut_slice()))
            .collect();
        self.run_into(&inputs, &mut slices)?;
        Ok(out)
    }

    /// Times every node of one run. Where the device has timestamp queries
    /// ([`crate::Context::has_timestamps`]) the run is the real one — one command buffer, one
    /// submission — with a GPU timestamp written between nodes ([`ProfileClock::GpuTimestamps`]);
    /// otherwise each node is submitted and waited for on its own and timed on the wall clock
    /// ([`ProfileClock::WallPerSubmission`]: the waits make small nodes look slower). For
    /// benchmarks only.
    pub fn profile(&mut self, inputs: &[(&str, &Tensor)]) -> Result<Profile> {
        if self.in_flight.is_some() {
            return Err(in_flight_error());
        }
        let inputs = self.tensor_inputs(inputs)?;
        let ctx = self.model.ctx.clone();
        ctx.scoped("profiling the model", || {
            self.upload_inputs(&inputs)?;
            if ctx.has_timestamps() {
                return self.profile_timestamps();
            }
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            self.record_conversions(&mut encoder);
            ctx.submit_and_wait(encoder.finish(), &[])?;
            let mut nodes = Vec::new();
            let run_start = Instant::now();
            for (node, range) in self.node_ranges.clone() {
                let mut encoder =
                    ctx.device
                        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                            label: Some("depthc/profile"),
                        });
                self.record(&mut encoder, range);
                let t0 = Instant::now();
                ctx.submit_and_wait(encoder.finish(), &[])?;
                nodes.push(NodeTime {
                    node,
                    start: t0 - run_start,
                    duration: t0.elapsed(),
                });
            }
            Ok(Profile {
                clock: ProfileClock::WallPerSubmission,
                nodes,
            })
        })
    }

    /// [`Session::profile`] with timestamps: `k + 1` timestamps around the `k` node ranges of one
    /// recorded run, resolved and read back with it.
    fn profile_timestamps(&mut self) -> Result<Profile> {
        let ctx = self.model.ctx.clone();
        let stamps = self.node_ranges.len() + 1;
        let sets: Vec<wgpu::QuerySet> = (0..stamps.div_ceil(MAX_QUERIES))
            .map(|k| {
                ctx.device.create_query_set(&wgpu::QuerySetDescriptor {
                    label: Some("depthc/profile timestamps"),
                    ty: wgpu::QueryType::Timestamp,
                    count: (stamps - k * MAX_QUERIES).min(MAX_QUERIES) as u32,
                })
            })
            .collect();
        let bytes = (stamps * 8) as u64;
        let resolved = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("depthc/profile resolved"),
            size: bytes,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let readback = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("depthc/profile readback"),
            size: bytes,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let stamp = |encoder: &mut wgpu::CommandEncoder, k: usize| {
            encoder.write_timestamp(&sets[k / MAX_QUERIES], (k % MAX_QUERIES) as u32);
        };
        let mut encoder = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("depthc/profile"),
            });
        self.record_conversions(&mut encoder);
        for (k, (_, range)) in self.node_ranges.iter().enumerate() {
            stamp(&mut encoder, k);
            self.record(&mut encoder, range.clone());
        }
        stamp(&mut encoder, stamps - 1);
        for (k, set) in sets.iter().enumerate() {
            let n = (stamps - k * MAX_QUERIES).min(MAX_QUERIES);
            encoder.resolve_query_set(set, 0..n as u32, &resolved, (k * MAX_QUERIES * 8) as u64);
        }
        encoder.copy_buffer_to_buffer(&resolved, 0, &readback, 0, bytes);
        ctx.submit_and_wait(encoder.finish(), std::slice::from_ref(&readback))?;
        let ticks: Vec<u64> = match readback.get_mapped_range(..) {
            Ok(view) => bytemuck::cast_slice(&view[..]).to_vec(),
            Err(e) => {
                return Err(Error::Gpu(format!(
                    "reading the profile's timestamps: {e:?}"
                )))
            }
        };
        readback.unmap();
        let period_ns = ctx.queue.get_timestamp_period() as f64;
        let at = |k: usize| {
            Duration::from_secs_f64(ticks[k].saturating_sub(ticks[0]) as f64 * period_ns * 1e-9)
        };
        let nodes = self
            .node_ranges
            .iter()
            .enumerate()
            .map(|(k, (node, _))| NodeTime {
                node: *node,
                start: at(k),
                duration: at(k + 1).saturating_sub(at(k)),
            })
            .collect();
        Ok(Profile {
            clock: ProfileClock::GpuTimestamps,
            nodes,
        })
    }

    /// The kernel variant of every node that has a choice of them (node name, variant), as the
    /// tuner or [`crate::device::TuneOptions::force_variant`] chose it ([`crate::device::tune`]),
    /// or the op's [`crate::ops::Op::default_variant`] where neither did.
    pub fn variants(&self) -> Vec<(&str, &str)> {
        self.variants
            .iter()
            .enumerate()
            .filter_map(|(i, v)| Some((self.model.nodes[i].name.as_str(), v.as_deref()?)))
            .collect()
    }

    /// The kernel variants every node with a choice offers at this session's shapes (node name,
    /// variants, the op's default first): what the tuner chose among.
    pub fn variant_options(&self) -> Vec<(&str, Vec<String>)> {
        self.model
            .nodes
            .iter()
            .filter_map(|node| {
                let ins: Vec<Shape> = node
                    .inputs
                    .iter()
                    .map(|t| self.shapes[t.0].clone())
                    .collect();
                let v = node.op.variants(&ins);
                (v.len() > 1).then_some((node.name.as_str(), v))
            })
            .collect()
    }

    /// The kernel variant node `node` runs, if its op has a choice.
    pub fn node_variant(&self, node: usize) -> Option<&str> {
        self.variants.get(node)?.as_deref()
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
