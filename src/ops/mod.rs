//! Ops: one family per module, each owning its WGSL (`shaders/<family>.wgsl`), attribute
//! parsing, shape rule, dispatch and reference test. [`REGISTRY`] maps JSON op names to builders.
//!
//! Life of an op: `build` (parse attributes, check and upload parameters, create pipelines) when
//! the model is loaded; `output_shapes` and `encode` when a session is created for an input size.

pub mod attention;
pub mod attrs;
pub mod colour;
pub mod concat;
pub mod conv;
pub mod conv_deep;
pub mod conv_gemm;
pub mod conv_transpose;
pub mod convert;
pub mod depthmap;
pub mod elementwise;
pub mod filters;
pub mod geometry;
pub mod kernel;
pub mod linear;
pub mod morphology;
pub mod nconv;
pub mod norm;
pub mod pad;
pub mod pool;
pub mod propagation;
pub mod reduce;
pub mod shape;
pub mod ssim;
pub mod tokens;
pub mod upsample;
pub mod wavelet;
pub mod winograd;

pub use attrs::Attrs;
pub use kernel::{KernelDef, Uniform, UniformDecl, UniformStruct, WG_SIZE};

use crate::device::{Context, Kernel, Storage};
use crate::error::{Error, Result};
use crate::graph::{Graph, NodeSpec, ParamTensor};
use std::sync::Arc;

/// A tensor shape (NCHW for images).
pub type Shape = Vec<usize>;

/// What a dispatch binds, in binding order after the uniform at binding 0.
#[derive(Clone)]
pub enum Bind {
    /// The node's i-th input tensor.
    Input(usize),
    /// The node's i-th output tensor.
    Output(usize),
    /// A parameter buffer the op uploaded at build time.
    Param(Arc<wgpu::Buffer>),
}

/// One unit of GPU work recorded for a node.
pub enum Step {
    /// A compute dispatch: `uniform` at binding 0, `binds` at 1, 2, …; both must match the
    /// kernel's [`KernelDef`] (checked when the session is created).
    Dispatch {
        kernel: Arc<Kernel>,
        uniform: Uniform,
        binds: Vec<Bind>,
        workgroups: [u32; 3],
    },
    /// A buffer-to-buffer copy, in bytes. `src` may be a parameter; `dst` is a tensor.
    Copy {
        src: Bind,
        src_offset: u64,
        dst: Bind,
        dst_offset: u64,
        size: u64,
    },
}

/// An op instance built from one node.
pub trait Op: Send + Sync {
    /// The shape rule: checks the input shapes and gives the output shapes. Messages need not
    /// name the node; the caller adds it.
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String>;
    /// Multiply-adds ×2 (or comparable arithmetic) for the given shapes, for `depthc info`.
    fn flops(&self, _inputs: &[Shape], _outputs: &[Shape]) -> u64 {
        0
    }
    /// The GPU work for the given (already checked) shapes.
    fn encode(&self, inputs: &[Shape], outputs: &[Shape]) -> Vec<Step>;
    /// The input that output 0 equals, unchanged, at these shapes (e.g. a `pad` by nothing),
    /// if any: the session then gives the output that input's buffer and records nothing for
    /// the node (unless the output is a graph output: then `encode` copies). Default: none.
    fn passes_through(&self, _inputs: &[Shape]) -> Option<usize> {
        None
    }
    /// The implementations ("variants") the tuner may choose between for these shapes
    /// ([`crate::device::tune`]), the op's default first; names are short and stable (they are
    /// stored in the tuning cache). Empty (the default): one implementation, `encode`.
    fn variants(&self, _inputs: &[Shape]) -> Vec<String> {
        Vec::new()
    }
    /// The tuning cache's key for these shapes: what the best variant depends on, including a
    /// hash of the op family's WGSL. Only asked when [`Op::variants`] offers two or more.
    fn tune_class(&self, _inputs: &[Shape]) -> String {
        String::new()
    }
    /// [`Op::encode`] with the variant named `variant` (one of [`Op::variants`]), compiling its
    /// kernels on first use.
    fn encode_variant(
        &self,
        _gpu: &Context,
        inputs: &[Shape],
        outputs: &[Shape],
        _variant: &str,
    ) -> Result<Vec<Step>> {
        Ok(self.encode(inputs, outputs))
    }
    /// The tuner has timed this node's variants and `chosen` won: what was built on first use
    /// only to be timed (Winograd's filters, the other channel-tile width's layout, the deep
    /// kernel's weights) may go; a later session that picks
    /// it builds it again. Sessions already running one keep its buffers alive. Default:
    /// nothing to drop. Returns the bytes of device memory let go.
    fn release_unchosen(&self, _chosen: &str) -> u64 {
        0
    }
    /// The variant [`Op::encode_variant`] runs when the tuner chooses none (tuning off, or no
    /// choice cached yet), where that is not [`Op::encode`]'s: an implementation that needs the
    /// device to build (e.g. `ops::conv_deep`'s weights, laid out on first use). Default: none.
    fn default_variant(&self, _inputs: &[Shape]) -> Option<String> {
        None
    }
    /// What this op does to its input 0, at these shapes, if a convolution can apply it on the
    /// fly while reading (`graph::passes::fuse_conv_input` moves such nodes into `conv2d`):
    /// an upsampling, or a zero padding. Default: none.
    fn input_transform(&self, _inputs: &[Shape]) -> Option<InputTransform> {
        None
    }
}

/// An op a convolution applies to one of its inputs while reading it ([`Op::input_transform`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum InputTransform {
    /// `upsample_nearest`: source index floor(dst·in/out), exact.
    Nearest,
    /// `upsample_bilinear`: the source-index ratios (H, W) the upsample kernel uses.
    Bilinear {
        ratio: [f32; 2],
        align_corners: bool,
    },
    /// `pad` with zeros (constant mode, value 0, no cropping) by these top and left amounts.
    ZeroPad { top: usize, left: usize },
}

/// What a builder gets: the node, its parameters, and the device.
pub struct BuildCtx<'a> {
    pub node: &'a NodeSpec,
    pub graph: &'a Graph,
    pub gpu: &'a Context,
}

impl<'a> BuildCtx<'a> {
    pub fn attrs(&self) -> Attrs<'a> {
        Attrs::new(&self.node.name, &self.node.attrs)
    }

    pub fn err(&self, msg: impl Into<String>) -> Error {
        Error::graph(&self.node.name, format!("{}: {}", self.node.op, msg.into()))
    }

    /// Fails unless the node has exactly these parameter roles (optional ones may be absent).
    pub fn expect_params(&self, required: &[&str], optional: &[&str]) -> Result<()> {
        for r in required {
            if !self.node.params.contains_key(*r) {
                return Err(self.err(format!("missing parameter '{r}'")));
            }
        }
        for role in self.node.params.keys() {
            if !required.contains(&role.as_str()) && !optional.contains(&role.as_str()) {
                return Err(self.err(format!("unknown parameter role '{role}' (expected {required:?}, optional {optional:?})")));
            }
        }
        Ok(())
    }

    /// Fails unless the node has `n` inputs (or a count in `range`) and `m` outputs.
    pub fn expect_arity(
        &self,
        inputs: std::ops::RangeInclusive<usize>,
        outputs: usize,
    ) -> Result<()> {
        if !inputs.contains(&self.node.inputs.len()) {
            return Err(self.err(format!(
                "takes {inputs:?} inputs, got {}",
                self.node.inputs.len()
            )));
        }
        if self.node.outputs.len() != outputs {
            return Err(self.err(format!(
                "has {outputs} outputs, got {}",
                self.node.outputs.len()
            )));
        }
        Ok(())
    }

    /// The parameter tensor for `role`, if the node names one.
    pub fn param(&self, role: &str) -> Option<(&'a str, &'a ParamTensor)> {
        let name = self.node.params.get(role)?;
        self.graph.params.get(name).map(|p| (name.as_str(), p))
    }

    /// The parameter for `role`, checked against `shape` (`None` entries match any size).
    pub fn param_shaped(
        &self,
        role: &str,
        shape: &[Option<usize>],
    ) -> Result<Option<&'a ParamTensor>> {
        let Some((name, p)) = self.param(role) else {
            return Ok(None);
        };
        let ok = p.shape.len() == shape.len()
            && p.shape
                .iter()
                .zip(shape)
                .all(|(a, b)| b.is_none_or(|b| *a == b));
        if !ok {
            let want: Vec<String> = shape
                .iter()
                .map(|d| d.map_or("?".into(), |d| d.to_string()))
                .collect();
            return Err(Error::graph_tensor(
                Some(&self.node.name),
                name,
                format!(
                    "parameter '{role}' has shape {:?}, expected [{}]",
                    p.shape,
                    want.join(", ")
                ),
            ));
        }
        Ok(Some(p))
    }

    /// Uploads f32 data as a read-only storage buffer labelled `<node>/<what>`, in the
    /// context's storage (f16 refused, naming it, for values that do not fit: [`upload_f32`]).
    pub fn upload(&self, what: &str, data: &[f32]) -> Result<Arc<wgpu::Buffer>> {
        upload_f32(self.gpu, &format!("{}/{}", self.node.name, what), data)
    }

    /// Uploads 32-bit words (integer tables) labelled `<node>/<what>`, unchanged by storage.
    pub fn upload_words(&self, what: &str, data: &[u32]) -> Result<Arc<wgpu::Buffer>> {
        upload_words(self.gpu, &format!("{}/{}", self.node.name, what), data)
    }

    /// The kernel `def` with these `override` constants, plus its `WG_SIZE`.
    pub fn kernel(
        &self,
        def: &'static KernelDef,
        constants: &[(&str, f64)],
    ) -> Result<Arc<Kernel>> {
        if !kernels().iter().any(|k| std::ptr::eq(*k, def)) {
            return Err(self.err(format!(
                "kernel {}/{} is missing from ops::kernels(), so no test checks its contract",
                def.family, def.entry
            )));
        }
        compile(self.gpu, def, constants)
    }
}

/// The kernel `def` with these `override` constants, plus its `WG_SIZE`, from the context's
/// pipeline cache (what [`BuildCtx::kernel`] and the variants an op compiles on first use get).
pub(crate) fn compile(
    gpu: &Context,
    def: &'static KernelDef,
    constants: &[(&str, f64)],
) -> Result<Arc<Kernel>> {
    if !kernels().iter().any(|k| std::ptr::eq(*k, def)) {
        return Err(Error::Gpu(format!(
            "kernel {}/{} is missing from ops::kernels(), so no test checks its contract",
            def.family, def.entry
        )));
    }
    let mut all: Vec<(&str, f64)> = constants.to_vec();
    all.push((WG_SIZE, def.workgroup_size as f64));
    gpu.pipelines.get(gpu, def, &all)
}

/// Uploads parameter values as a read-only storage buffer in the context's storage
/// ([`crate::device::storage`]): f32 as given, or f16 after checking that they fit (a value over
/// 65504, or non-zero values that would all flush to 0, is an error naming `label`).
pub(crate) fn upload_f32(gpu: &Context, label: &str, data: &[f32]) -> Result<Arc<wgpu::Buffer>> {
    match gpu.storage() {
        Storage::F32 => upload_bytes(gpu, label, bytemuck::cast_slice(data)),
        Storage::F16 => {
            crate::device::storage::check_f16_range(data).map_err(|m| {
                let (node, role) = label.rsplit_once('/').unwrap_or(("", label));
                Error::graph_tensor(
                    (!node.is_empty()).then_some(node),
                    role,
                    format!("parameter does not fit f16 storage: {m}; use f32 storage"),
                )
            })?;
            let mut bits = Vec::new();
            crate::device::storage::f16_bytes_into(data, &mut bits);
            upload_bytes(gpu, label, bytemuck::cast_slice(&bits))
        }
    }
}

/// Uploads 32-bit words (`u32` / `i32` tables a shader reads as words, not floats) as a
/// read-only storage buffer: the same in every storage mode.
pub(crate) fn upload_words(gpu: &Context, label: &str, data: &[u32]) -> Result<Arc<wgpu::Buffer>> {
    upload_bytes(gpu, label, bytemuck::cast_slice(data))
}

fn upload_bytes(gpu: &Context, label: &str, bytes: &[u8]) -> Result<Arc<wgpu::Buffer>> {
    let size = (bytes.len().max(4) as u64).div_ceil(4) * 4;
    // `create_buffer` refuses a storage buffer over the binding limit, naming it.
    let buf = gpu.create_buffer(
        label,
        size,
        // COPY_SRC: `constant` copies its parameter into a tensor.
        wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC,
    )?;
    if !bytes.is_empty() {
        gpu.queue.write_buffer(&buf, 0, bytes);
    }
    Ok(Arc::new(buf))
}

type BuildFn = fn(&BuildCtx) -> Result<Box<dyn Op>>;

/// JSON op name → builder. Adding an op: write its module, add a line here.
pub const REGISTRY: &[(&str, BuildFn)] = &[
    ("conv2d", conv::build_conv2d),
    ("gated_conv2d", conv::build_gated_conv2d),
    ("gated_deconv2d", conv::build_gated_deconv2d),
    ("conv_transpose2d", conv_transpose::build_conv_transpose2d),
    ("batch_norm", elementwise::build_batch_norm),
    ("nconv2d", nconv::build_nconv2d),
    ("conf_max_pool2d", pool::build_conf_max_pool2d),
    ("max_pool2d", pool::build_max_pool2d),
    ("avg_pool2d", pool::build_avg_pool2d),
    ("upsample_nearest", upsample::build_upsample_nearest),
    ("upsample_bilinear", upsample::build_upsample_bilinear),
    ("pad", pad::build_pad),
    ("concat", concat::build_concat),
    ("constant", shape::build_constant),
    ("reshape", shape::build_reshape),
    ("slice", shape::build_slice),
    ("reduce_mean", reduce::build_reduce),
    ("reduce_sum", reduce::build_reduce),
    ("reduce_max", reduce::build_reduce),
    ("softmax", reduce::build_softmax),
    ("add", elementwise::build_binary),
    ("sub", elementwise::build_binary),
    ("mul", elementwise::build_binary),
    ("div", elementwise::build_binary),
    ("relu", elementwise::build_unary),
    ("sigmoid", elementwise::build_unary),
    ("softplus", elementwise::build_unary),
    ("greater", elementwise::build_unary),
    ("scale", elementwise::build_unary),
    ("leaky_relu", elementwise::build_unary),
    ("elu", elementwise::build_unary),
    ("tanh", elementwise::build_unary),
    ("gelu", elementwise::build_unary),
    ("abs", elementwise::build_unary),
    ("exp", elementwise::build_unary),
    ("sqrt", elementwise::build_unary),
    ("clamp", elementwise::build_unary),
    ("dilate", morphology::build_morphology),
    ("erode", morphology::build_morphology),
    ("median_blur", filters::build_median_blur),
    ("gaussian_blur", filters::build_gaussian_blur),
    ("bilateral_filter", filters::build_bilateral_filter),
    ("invert_valid", depthmap::build_invert_valid),
    ("select", depthmap::build_select),
    ("column_fill_up", depthmap::build_column_fill_up),
    ("affinity_normalize", propagation::build_affinity_normalize),
    ("kernel_trans", propagation::build_kernel_trans),
    ("cspn", propagation::build_cspn),
    ("nlspn", propagation::build_nlspn),
    ("geometry_xyz", geometry::build_geometry_xyz),
    ("new_normals", geometry::build_new_normals),
    ("hsv_to_rgb", colour::build_hsv_to_rgb),
    ("ssim_structure", ssim::build_ssim_structure),
    ("dwt2", wavelet::build_dwt2),
    ("idwt2", wavelet::build_idwt2),
    ("extract_blocks", wavelet::build_extract_blocks),
    ("alwt_levels", wavelet::build_alwt_levels),
    ("stitch_blocks", wavelet::build_stitch_blocks),
    ("map_to_tokens", tokens::build_map_to_tokens),
    ("tokens_to_map", tokens::build_tokens_to_map),
    ("prepend_token", tokens::build_prepend_token),
    ("pos_embed_interpolate", tokens::build_pos_embed_interpolate),
    // transformer ops (tokens [N, T, C])
    ("linear", linear::build_linear),
    ("layer_norm", norm::build_layer_norm),
    ("attention", attention::build_attention),
];

/// Ops that only the load-time passes (`graph::passes`) create: built like the others but no
/// part of the file format (`Model::from_graph` refuses them in a model file), so they have no
/// exporter lowering or PyTorch fixture of their own; their tests compare them with the nodes
/// they replace.
pub const PASS_OPS: &[(&str, BuildFn)] =
    &[("elementwise_chain", elementwise::build_elementwise_chain)];

/// Builds the op for `node`, or says the op is unknown.
pub fn build(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    match REGISTRY
        .iter()
        .chain(PASS_OPS)
        .find(|(name, _)| *name == ctx.node.op)
    {
        Some((_, f)) => f(ctx),
        None => {
            let known: Vec<&str> = REGISTRY.iter().map(|(n, _)| *n).collect();
            Err(Error::graph(
                &ctx.node.name,
                format!("unknown op '{}' (known: {})", ctx.node.op, known.join(", ")),
            ))
        }
    }
}

/// Every kernel definition the ops dispatch, by family: what `tests/integration/shader_contracts.rs` checks
/// against the shaders.
pub fn kernels() -> Vec<&'static KernelDef> {
    let families: &[&[&KernelDef]] = &[
        elementwise::KERNELS,
        pool::KERNELS,
        reduce::KERNELS,
        shape::KERNELS,
        upsample::KERNELS,
        pad::KERNELS,
        depthmap::KERNELS,
        filters::KERNELS,
        morphology::KERNELS,
        nconv::KERNELS,
        conv::KERNELS,
        conv_deep::KERNELS,
        conv_gemm::KERNELS,
        conv_transpose::KERNELS,
        propagation::KERNELS,
        geometry::KERNELS,
        convert::KERNELS,
        colour::KERNELS,
        ssim::KERNELS,
        wavelet::KERNELS,
        wavelet::BLOCK_KERNELS,
        tokens::KERNELS,
        linear::KERNELS,
        norm::KERNELS,
        attention::KERNELS,
        crate::device::ceiling::KERNELS,
        winograd::KERNELS,
    ];
    families.iter().flat_map(|f| f.iter().copied()).collect()
}

/// Workgroup counts covering `threads` invocations of a 1-D kernel with `wg` lanes (its
/// `KernelDef::workgroup_size`), spread over x and y because one dimension is limited to 65535
/// groups. Kernels rebuild the linear index as `(wid.y * num_workgroups.x + wid.x) * WG_SIZE +
/// lid.x` and return when it is past the end.
pub fn grid_1d(threads: usize, wg: u32) -> [u32; 3] {
    let groups = threads.div_ceil(wg as usize).max(1);
    let x = groups.min(65535);
    let y = groups.div_ceil(x);
    [x as u32, y as u32, 1]
}

/// Number of elements of a shape.
pub fn numel(s: &[usize]) -> usize {
    s.iter().product()
}

/// Checks an NCHW shape and returns its four dims.
pub fn nchw(s: &Shape, what: &str) -> std::result::Result<[usize; 4], String> {
    match s.as_slice() {
        [n, c, h, w] => Ok([*n, *c, *h, *w]),
        _ => Err(format!("{what} must be 4-D [N, C, H, W], got {s:?}")),
    }
}

/// Output size of a sliding window along one axis (PyTorch floor rule), or an error.
pub fn window_out(
    size: usize,
    k: usize,
    s: usize,
    p: usize,
    d: usize,
) -> std::result::Result<usize, String> {
    let span = d * (k - 1) + 1;
    let padded = size + 2 * p;
    if padded < span {
        return Err(format!("input size {size} with padding {p} is smaller than the window {span} (kernel {k}, dilation {d})"));
    }
    Ok((padded - span) / s + 1)
}

/// Output H, W of a 2-D sliding window (`window_out` per axis), errors naming the axis.
pub fn window_out_2d(
    hw: [usize; 2],
    k: [usize; 2],
    stride: [usize; 2],
    padding: [usize; 2],
    dilation: [usize; 2],
) -> std::result::Result<[usize; 2], String> {
    let ho = window_out(hw[0], k[0], stride[0], padding[0], dilation[0])
        .map_err(|e| format!("along H: {e}"))?;
    let wo = window_out(hw[1], k[1], stride[1], padding[1], dilation[1])
        .map_err(|e| format!("along W: {e}"))?;
    Ok([ho, wo])
}
