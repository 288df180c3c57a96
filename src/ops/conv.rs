//! `conv2d` (`shaders/conv.wgsl`): direct convolution with any kernel size, stride, padding,
//! dilation and groups, optional bias and a fused activation epilogue (relu, sigmoid, softplus;
//! `batch_norm` and activations that follow are folded in at load by `graph::passes`).
//!
//! Each invocation computes a register tile of OT output channels (8, or 4 when a group has at
//! most 4) x RT output rows x PT consecutive output columns (8, fewer for very wide strided
//! windows). The weights are re-laid out here, once, into 64 KiB uniform buffers ("chunks") so
//! that the OT weights of a channel tile at one (ci, ky, kx) are contiguous vec4s, zero-padded
//! past the group's channels; a workgroup works on one channel tile, so its weight reads are
//! workgroup-uniform (on lavapipe still a gather, but much cheaper than a storage-buffer read,
//! which there is a loop over the SIMD lanes). A node is one dispatch per chunk; when one
//! channel tile's input channels do not fit a chunk, later chunks add to the partial sums of
//! earlier ones.
//!
//! Kernels, chosen at build time from the window and per session from the input width (see the
//! shader for what each one does): `conv2d_r2_f32` (RT = 2, the fast path: W a multiple of 4 and
//! two output rows needing at most 4 input rows, e.g. 3x3 / 2x2 / 1x1 at vertical stride 1),
//! `conv2d_x4_f32` (RT = 1, other windows with W a multiple of 4), `conv2d_f32` (any W) and
//! `conv2d_direct_f32` (windows wider than 7 columns or than the register span).
//!
//! Precision: each invocation sums the taps of one input channel in a second register tile and
//! then adds the channel sums up (instead of one running f32 sum over all `C·kh·kw` taps, whose
//! rounding errors, the same at every pixel of a flat region, acted as per-channel offsets that
//! the NCNN-conf UNet amplified past its golden bounds); on that network's layers the error is
//! then below that of PyTorch's f32 CPU convolution.
//!
//! Fused input (`graph::passes::fuse_conv_input`, attribute `fused_input`): the input is a
//! virtual concat of the node's inputs 0 and 1, one of them possibly upsampled (nearest or
//! bilinear) and zero-padded on the fly, so a decoder's concatenated, upsampled and padded
//! tensors are never written. The upsample and pad are built as ops from their own attributes
//! and say what they compute (`Op::input_transform`); the kernels repeat `upsample.wgsl`'s
//! arithmetic. Each source's input channels are summed by their own dispatches (a weight chunk
//! straddling the boundary is dispatched once per side, `cl0 .. cl1`): a plain source with the
//! kernel the node or tuner picks (vec4 kernels or any tile), the transformed one with the scalar
//! kernel (`FUSE` 1 nearest, 2 bilinear) at the same channel tile and columns; the Winograd
//! variants run Winograd on both, the transformed source read with the same `FUSE` loads. The
//! result differs from the unfused graph only in the order the two sources' sums are added.
//!
//! Measured on lavapipe (2 cores), 3x3, padding 1, relu: 32->32 at 176x608 ~ 33 GFLOP/s and
//! 64->64 at 88x304 ~ 35 GFLOP/s (`conv2d_r2_f32`), against ~19 for the RT = 1 kernels.

use super::kernel::uniform_struct;
use super::{
    compile, nchw, window_out_2d, Bind, BuildCtx, InputTransform, KernelDef, Op, Shape, Step,
    Uniform, UniformDecl,
};
use crate::device::tune::{source_hash, TuneMode};
use crate::device::{Context, Kernel};
use crate::error::{Error, Result};
use crate::graph::{NodeSpec, ParamTensor};
use serde_json::Value;
use std::collections::BTreeMap;
use std::sync::Arc;

const FAMILY: &str = "conv";
// The shared activation functions first (shaders/activation.wgsl).
const WGSL: &str = concat!(
    include_str!("../../shaders/activation.wgsl"),
    include_str!("../../shaders/conv.wgsl")
);

/// Invocations per workgroup (the shader's `WG_SIZE`).
const WG: u32 = 64;
/// Span elements an invocation holds in registers (`XS_MAX` in the shader).
const XS_MAX: usize = 32;
/// Kernel columns the register kernels unroll (`row_taps` in the shader).
const KW_MAX: usize = 7;
/// Input rows per input channel `conv2d_r2_f32` unrolls.
const R2_ROWS: usize = 4;
/// Tile shapes offered to the tuner per kernel kind (each is compiled and timed once per shape
/// class and device).
const MAX_TILE_VARIANTS: usize = 3;
/// vec4s in one uniform-buffer weight chunk (64 KiB, the shader's `cw` array).
const CHUNK_VEC4: usize = 4096;
/// Most bytes of transformed filters ((m + 2)^2 per 3x3 filter, f32) a Winograd variant may
/// have. A conv with more channels than that (1024 -> 1024 for F(4x4): 151 MB; PENet's
/// backbone has seven) runs at its network's coarsest scale, where a Winograd tile is mostly
/// padding, and building and holding 1.8-4x its weights cost more than the variant could win
/// (forced on PENet, its filters alone took minutes to build in a debug build).
const WINOGRAD_FILTERS_MAX: usize = 64 << 20;

uniform_struct! {
    struct ConvParams {
        c: u32,
        h: u32,
        w: u32,
        hout: u32,
        wout: u32,
        cg: u32,
        og: u32,
        o: u32,
        tpg: u32,
        xtiles: u32,
        ntiles: u32,
        zsplit: u32,
        pad_h: i32,
        pad_w: i32,
        beta: f32,
        threshold: f32,
        ct0: u32,
        ci0: u32,
        cic: u32,
        flags: u32,
        cl0: u32,
        cl1: u32,
        src_h: u32,
        src_w: u32,
        up_h: u32,
        up_w: u32,
        pad_t: i32,
        pad_l: i32,
        ratio_h: f32,
        ratio_w: f32,
        align: u32,
        _p0: u32,
    }
}

/// The four kernels share their bindings: the uniform, x, a weight chunk, the bias, y.
const fn conv_kernel(entry: &'static str) -> KernelDef {
    KernelDef {
        family: FAMILY,
        wgsl: WGSL,
        entry,
        uniform: UniformDecl::of::<ConvParams>(),
        bindings: 5,
        workgroup_size: WG,
    }
}

static CONV2D_R2: KernelDef = conv_kernel("conv2d_r2_f32");
static CONV2D_X4: KernelDef = conv_kernel("conv2d_x4_f32");
static CONV2D: KernelDef = conv_kernel("conv2d_f32");
static CONV2D_DIRECT: KernelDef = conv_kernel("conv2d_direct_f32");

pub(crate) static KERNELS: &[&KernelDef] = &[&CONV2D_R2, &CONV2D_X4, &CONV2D, &CONV2D_DIRECT];

/// One uniform buffer of weights: channel tiles `ct0 .. ct0 + tiles` (global over groups),
/// input channels `ci0 .. ci0 + cic` of each tile's group (also ops::winograd's filters,
/// ops::conv_transpose's phases, and what ops::conv_deep lays its weights out from).
#[derive(Clone)]
pub(crate) struct Chunk {
    pub buffer: Arc<wgpu::Buffer>,
    pub ct0: usize,
    pub tiles: usize,
    pub ci0: usize,
    pub cic: usize,
}

/// A kernel and the output rows each of its invocations computes.
struct Tiling {
    kernel: Arc<Kernel>,
    rt: usize,
}

/// The weights and bias laid out for one channel-tile width (OT = 4 * ov).
#[derive(Clone)]
struct Layout {
    ov: usize,
    /// Channel tiles per group.
    tpg: usize,
    chunks: Vec<Chunk>,
    bias: Arc<wgpu::Buffer>,
}

/// Bytes of a layout's weights and bias on the device.
fn layout_bytes(l: &Layout) -> u64 {
    l.chunks.iter().map(|c| c.buffer.size()).sum::<u64>() + l.bias.size()
}

/// A plain (ungated) convolution's weights `[O, cg, kh, kw]` and bias laid out for channel tiles
/// of 4 * `ov`, in `groups` groups.
fn plain_layout(
    gpu: &Context,
    node: &str,
    w: &ParamTensor,
    bias: Option<&[f32]>,
    groups: usize,
    ov: usize,
) -> Result<Layout> {
    let (ot, og) = (4 * ov, w.shape[0] / groups);
    let tpg = og.div_ceil(ot);
    let mut bt = vec![0f32; groups * tpg * ot];
    if let Some(b) = bias {
        for g in 0..groups {
            for oc in 0..og {
                bt[(g * tpg + oc / ot) * ot + oc % ot] = b[g * og + oc];
            }
        }
    }
    Ok(Layout {
        ov,
        tpg,
        chunks: upload_chunks(gpu, node, w, groups, tpg, ov)?,
        bias: super::upload_f32(gpu, &format!("{node}/bias_o{ot}"), &bt)?,
    })
}

/// Where the implementations a plain conv builds on first use (the other tile width's layout,
/// Winograd's filters) find its weights: the default layout's chunks, read back from the device,
/// so that tuning keeps no host copy of them (PENet's weights are 528 MB).
struct WeightSource {
    node: String,
    /// `[O, cg, kh, kw]`.
    shape: [usize; 4],
    groups: usize,
    layout: Layout,
    /// The bias, small enough to keep.
    bias: Option<Vec<f32>>,
}

impl WeightSource {
    fn weights(&self, gpu: &Context) -> Result<ParamTensor> {
        read_chunks(
            gpu,
            &self.node,
            &self.layout.chunks,
            self.shape,
            self.groups,
            self.layout.tpg,
            self.layout.ov,
        )
    }
}

/// The other channel-tile width's layout (for the tile variants of that width), laid out the
/// first time a session times or runs one of them.
struct AltLayout {
    ov: usize,
    source: Arc<WeightSource>,
    built: std::sync::Mutex<Option<Layout>>,
}

impl AltLayout {
    fn get(&self, gpu: &Context) -> Result<Layout> {
        let mut built = self.built.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(l) = &*built {
            return Ok(l.clone());
        }
        let src = &self.source;
        let w = src.weights(gpu)?;
        let l = plain_layout(gpu, &src.node, &w, src.bias.as_deref(), src.groups, self.ov)?;
        *built = Some(l.clone());
        Ok(l)
    }

    /// Drops the layout; returns its bytes.
    fn release(&self) -> u64 {
        let mut built = self.built.lock().unwrap_or_else(|p| p.into_inner());
        built.take().map_or(0, |l| layout_bytes(&l))
    }
}

/// One register-tile shape the tuner may pick: OT = 4 * ov channels x pt columns x rt rows.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
struct TileShape {
    ov: usize,
    pt: usize,
    rt: usize,
}

impl TileShape {
    fn name(self) -> String {
        format!("o{}p{}r{}", 4 * self.ov, self.pt, self.rt)
    }
}

struct Conv2d {
    /// Scalar input loads (any W), or the direct kernel.
    kernel: Tiling,
    /// vec4 input loads, used when W is a multiple of 4.
    kernel_x4: Option<Tiling>,
    /// The weights for the default channel-tile width.
    layout: Layout,
    /// The other width's, when the tuner may pick tiles of that width.
    alt_layout: Option<AltLayout>,
    /// Channels of the output tensor (gated: half the weight's).
    out_channels: usize,
    groups: usize,
    /// Input channels per group.
    cg: usize,
    k: [usize; 2],
    stride: [usize; 2],
    padding: [usize; 2],
    dilation: [usize; 2],
    /// Nearest-upsampling factor applied to the input on the fly (gated_deconv2d).
    up: usize,
    gated: bool,
    /// Output columns per invocation (default tile).
    pt: usize,
    beta: f32,
    threshold: f32,
    /// Tile shapes offered to the tuner for W % 4 == 0 (vec4 kernels) and for other W (scalar
    /// kernel); the default first. Empty: the op's one kernel.
    tiles_x4: Vec<TileShape>,
    tiles_scalar: Vec<TileShape>,
    /// The override constants other than PW, OV, PT and RT.
    constants: Vec<(&'static str, f64)>,
    /// Winograd implementations the tuner may pick (`wino4`, `wino2`), built on first use.
    winograd: Option<Winograds>,
    /// The input is a virtual concat of the node's inputs (`fused_input`), if set.
    fused: Option<Fused>,
    /// 1x1 GEMM implementations the tuner may pick (`gemm_*`, ops::conv_gemm); none for a
    /// fused input (the GEMM reads one source).
    gemm: Vec<super::conv_gemm::Conv1x1Gemm>,
    /// The deep-layer kernel (ops::conv_deep: many weights, few pixels), the default at small
    /// outputs and offered to the tuner; weights laid out on first use.
    deep: Option<super::conv_deep::ConvDeep>,
}

/// A fused input (`graph::passes::fuse_conv_input`): the conv's input is the concat along
/// channels of inputs 0 and 1, one of them (`transformed`) possibly read through an upsampling
/// and a zero padding; inputs from 2 on are only reference sizes for those.
struct Fused {
    transformed: Option<Transformed>,
}

struct Transformed {
    /// Which of inputs 0, 1.
    source: usize,
    /// The upsample op and the input giving its `like` size, if any.
    upsample: (Box<dyn Op>, Option<usize>),
    /// The pad op and its `like` input, if any.
    pad: Option<(Box<dyn Op>, Option<usize>)>,
    /// The shader's FUSE constant: 1 nearest, 2 bilinear.
    mode: u32,
    /// The scalar kernel reading it, default tile.
    kernel: Arc<Kernel>,
}

/// Where the transformed source lies in the virtual input (ConvParams' FUSE fields).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct SourceGeometry {
    pub src: [usize; 2],
    pub up: [usize; 2],
    pub pad: [usize; 2],
    pub ratio: [f32; 2],
    pub align: bool,
}

/// One source's share of the (virtual) input channels.
#[derive(Clone, Copy, Debug)]
struct Segment {
    /// The node input holding it.
    input: usize,
    start: usize,
    len: usize,
    /// Read through the transform.
    transformed: bool,
}

/// The conv's input as the kernels see it: its shape, the segments, the transform's geometry.
struct InputView {
    shape: Shape,
    segments: Vec<Segment>,
    geometry: SourceGeometry,
}

/// The sub-op `op` of a fused input, built from its attributes as its own node would be.
fn build_sub_op(ctx: &BuildCtx, op: &str, attrs: &Value, inputs: usize) -> Result<Box<dyn Op>> {
    let attrs = match attrs {
        Value::Object(m) => m.clone(),
        Value::Null => Default::default(),
        _ => return Err(ctx.err(format!("fused_input: '{op}' attrs must be an object"))),
    };
    let node = NodeSpec {
        name: format!("{}/{op}", ctx.node.name),
        op: op.to_string(),
        inputs: (0..inputs).map(|i| format!("in{i}")).collect(),
        outputs: vec!["out".into()],
        attrs,
        params: BTreeMap::new(),
    };
    super::build(&BuildCtx {
        node: &node,
        graph: ctx.graph,
        gpu: ctx.gpu,
    })
}

/// `fused_input` → the transformed source, if any (its kernel compiled by the caller).
#[allow(clippy::type_complexity)]
fn parse_fused(
    ctx: &BuildCtx,
    v: &Value,
) -> Result<
    Option<(
        usize,
        (Box<dyn Op>, Option<usize>),
        Option<(Box<dyn Op>, Option<usize>)>,
        u32,
    )>,
> {
    let obj = v
        .as_object()
        .ok_or_else(|| ctx.err("attribute 'fused_input' must be an object"))?;
    let n_in = ctx.node.inputs.len();
    for k in obj.keys() {
        if !["transformed", "upsample", "pad"].contains(&k.as_str()) {
            return Err(ctx.err(format!("fused_input: unknown key '{k}'")));
        }
    }
    let like = |o: &Value| -> Result<Option<usize>> {
        match o.get("like") {
            None | Some(Value::Null) => Ok(None),
            Some(i) => match i.as_u64() {
                Some(i) if (i as usize) < n_in => Ok(Some(i as usize)),
                _ => Err(ctx.err(format!(
                    "fused_input: 'like' {i} is not an input index (the node has {n_in})"
                ))),
            },
        }
    };
    let Some(t) = obj.get("transformed") else {
        if obj.contains_key("upsample") || obj.contains_key("pad") {
            return Err(ctx.err("fused_input: 'upsample' and 'pad' need 'transformed'"));
        }
        return Ok(None);
    };
    let source = match t.as_u64() {
        Some(k @ (0 | 1)) => k as usize,
        _ => {
            return Err(ctx.err(format!(
                "fused_input: 'transformed' must be 0 or 1, got {t}"
            )))
        }
    };
    let up = obj
        .get("upsample")
        .ok_or_else(|| ctx.err("fused_input: 'transformed' needs 'upsample'"))?;
    let op = up.get("op").and_then(Value::as_str).unwrap_or("");
    let mode = match op {
        "upsample_nearest" => 1,
        "upsample_bilinear" => 2,
        _ => {
            return Err(ctx.err(format!(
                "fused_input: upsample op must be upsample_nearest or upsample_bilinear, got '{op}'"
            )))
        }
    };
    let up_like = like(up)?;
    let up_op = build_sub_op(
        ctx,
        op,
        up.get("attrs").unwrap_or(&Value::Null),
        1 + usize::from(up_like.is_some()),
    )?;
    let pad = match obj.get("pad") {
        None | Some(Value::Null) => None,
        Some(p) => {
            let l = like(p)?;
            let pad_op = build_sub_op(
                ctx,
                "pad",
                p.get("attrs").unwrap_or(&Value::Null),
                1 + usize::from(l.is_some()),
            )?;
            Some((pad_op, l))
        }
    };
    Ok(Some((source, (up_op, up_like), pad, mode)))
}

/// The Winograd variants of one conv2d node, each built (weights read back, filters transformed
/// and uploaded, kernel compiled) the first time a session times or runs it, and dropped when
/// the tuner picks another: most nodes end up on a register tile, and building both at load
/// nearly doubled the load time of a tuned NCNN-conf.
struct Winograds {
    source: Arc<WeightSource>,
    padding: [usize; 2],
    act: u32,
    beta: f32,
    threshold: f32,
    /// (variant name, output tile side m, the op once built).
    ops: Vec<(
        String,
        usize,
        std::sync::Mutex<Option<super::winograd::Winograd>>,
    )>,
}

impl Winograds {
    fn names(&self) -> impl Iterator<Item = &String> {
        self.ops.iter().map(|(n, _, _)| n)
    }

    /// Drops every built variant but `keep`; returns their weights' bytes.
    fn release_except(&self, keep: &str) -> u64 {
        let mut bytes = 0;
        for (name, _, cell) in &self.ops {
            if name != keep {
                let mut op = cell.lock().unwrap_or_else(|p| p.into_inner());
                bytes += op.take().map_or(0, |op| op.weight_bytes());
            }
        }
        bytes
    }

    /// `f` applied to variant `variant`, built first if need be; `None` when it is not one of
    /// these.
    fn with<T>(
        &self,
        gpu: &Context,
        variant: &str,
        f: impl FnOnce(&super::winograd::Winograd) -> Result<T>,
    ) -> Option<Result<T>> {
        let (_, m, cell) = self.ops.iter().find(|(n, _, _)| n == variant)?;
        let mut op = cell.lock().unwrap_or_else(|p| p.into_inner());
        if op.is_none() {
            let src = &self.source;
            let built = src.weights(gpu).and_then(|weight| {
                let bias = src.bias.as_ref().map(|b| ParamTensor {
                    shape: vec![b.len()],
                    data: b.clone(),
                });
                super::winograd::build(
                    gpu,
                    &src.node,
                    *m,
                    &weight,
                    bias.as_ref(),
                    self.padding,
                    self.act,
                    self.beta,
                    self.threshold,
                )
            });
            match built {
                Ok(built) => *op = Some(built),
                Err(e) => return Some(Err(e)),
            }
        }
        op.as_ref().map(f)
    }
}

/// Input columns spanned by `pt` outputs of a window of `k` taps.
fn span(pt: usize, k: usize, s: usize, d: usize) -> usize {
    (pt - 1) * s + (k - 1) * d + 1
}

/// What a node computes from the convolution's output channels.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Mode {
    /// `conv2d`: act(conv(x)).
    Plain,
    /// `gated_conv2d` (`up` = 1) and `gated_deconv2d`: DeepFill v2's gated convolution of x
    /// nearest-upsampled by `up`: the weight's 2C output channels split into features f and
    /// gates g, y = act(f) · sigmoid(g), C channels.
    Gated { up: usize },
}

/// The fused activations of the conv family, indexed by their `ACT` code: the one table for
/// every conv family shader (`activate` in shaders/activation.wgsl).
pub(crate) const ACTIVATIONS: [&str; 6] =
    ["none", "relu", "sigmoid", "softplus", "elu", "leaky_relu"];

/// The `ACT` code of a fused activation (its index in [`ACTIVATIONS`]); `None` for a name it
/// does not know.
pub(crate) fn activation_code(name: &str) -> Option<u32> {
    ACTIVATIONS
        .iter()
        .position(|a| *a == name)
        .map(|i| i as u32)
}

/// `conv2d`: x `[N, C, H, W]`, weight `[O, C/groups, kh, kw]`, optional bias `[O]`.
pub fn build_conv2d(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    build(ctx, Mode::Plain)
}

/// `gated_conv2d`: x `[N, C, H, W]`, weight `[2·O, C, kh, kw]`, optional bias `[2·O]` →
/// `[N, O, H', W']` = act(features) · sigmoid(gates), features the first O output channels.
pub fn build_gated_conv2d(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    build(ctx, Mode::Gated { up: 1 })
}

/// `gated_deconv2d`: `gated_conv2d` of x nearest-upsampled by `scale` (DeepFill v2's gated
/// "deconvolution"), the upsampled tensor never written.
pub fn build_gated_deconv2d(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    let up = ctx.attrs().usize("scale", 2)?;
    if !(1..=8).contains(&up) {
        return Err(ctx.err(format!("attribute 'scale' must be 1 to 8, got {up}")));
    }
    build(ctx, Mode::Gated { up })
}

fn build(ctx: &BuildCtx, mode: Mode) -> Result<Box<dyn Op>> {
    let op = ctx.node.op.as_str();
    let attrs = ctx.attrs();
    let fused_attr = match mode {
        Mode::Plain => attrs.raw("fused_input"),
        Mode::Gated { .. } => None,
    };
    if fused_attr.is_some() {
        ctx.expect_arity(2..=4, 1)?;
    } else {
        ctx.expect_arity(1..=1, 1)?;
    }
    ctx.expect_params(&["weight"], &["bias"])?;
    let stride = attrs.pair("stride", 1, 1)?;
    let padding = attrs.pair("padding", 0, 0)?;
    let dilation = attrs.pair("dilation", 1, 1)?;
    let (groups, activation, beta, threshold) = match mode {
        Mode::Plain => {
            let groups = attrs.usize("groups", 1)?;
            let activation = attrs.choice(
                "activation",
                &["none", "relu", "sigmoid", "softplus"],
                "none",
            )?;
            let beta = attrs.f32("softplus_beta", 1.0)?;
            let threshold = attrs.f32("softplus_threshold", 20.0)?;
            (groups, activation, beta, threshold)
        }
        Mode::Gated { .. } => {
            let activation = attrs.choice(
                "activation",
                &["elu", "relu", "leaky_relu", "sigmoid", "none"],
                "elu",
            )?;
            let alpha = attrs.f32("alpha", 1.0)?;
            let slope = attrs.f32("negative_slope", 0.2)?;
            if op == "gated_deconv2d" {
                attrs.usize("scale", 2)?; // read by build_gated_deconv2d
            }
            (
                1,
                activation,
                if activation == "elu" { alpha } else { slope },
                20.0,
            )
        }
    };
    attrs.finish(op)?;
    if groups == 0 {
        return Err(ctx.err("attribute 'groups' must be at least 1"));
    }
    let fused_parts = match fused_attr {
        Some(v) if groups != 1 => {
            return Err(ctx.err(format!(
                "fused_input needs groups = 1, got {groups} (and {v})"
            )))
        }
        Some(v) => Some(parse_fused(ctx, v)?),
        None => None,
    };
    if activation == "softplus" && beta == 0.0 {
        return Err(ctx.err("softplus_beta must not be 0"));
    }

    let w = ctx
        .param_shaped("weight", &[None, None, None, None])?
        .ok_or_else(|| ctx.err("missing parameter 'weight'"))?;
    let [o, cg, kh, kw] = [w.shape[0], w.shape[1], w.shape[2], w.shape[3]];
    let weight_err = |msg: String| {
        let name = ctx
            .node
            .params
            .get("weight")
            .map(String::as_str)
            .unwrap_or("weight");
        Error::graph_tensor(
            Some(&ctx.node.name),
            name,
            format!("{op}: parameter 'weight' {msg}"),
        )
    };
    if o == 0 || cg == 0 || kh == 0 || kw == 0 {
        return Err(weight_err(format!(
            "has shape {:?}; every dim must be at least 1",
            w.shape
        )));
    }
    if o % groups != 0 {
        return Err(weight_err(format!(
            "has {o} output channels, not divisible by groups = {groups}"
        )));
    }
    if matches!(mode, Mode::Gated { .. }) && o % 2 != 0 {
        return Err(weight_err(format!(
            "has {o} output channels: a gated convolution's weight holds features and gates, an even number"
        )));
    }
    let bias = ctx.param_shaped("bias", &[Some(o)])?;
    let og = o / groups;

    // Channel tile: 8, or 4 when a group has at most 4 channels (or the kernel is so large that
    // one input channel of an 8-channel tile would not fit a chunk). Gated: 4 features and their
    // 4 gates, all input channels in one chunk.
    let mut ov = if og <= 4 && mode == Mode::Plain { 1 } else { 2 };
    if kh * kw * ov > CHUNK_VEC4 && mode == Mode::Plain {
        ov = 1;
    }
    if kh * kw * ov > CHUNK_VEC4 {
        return Err(weight_err(format!(
            "kernel {kh}x{kw} is too large (at most {} taps)",
            CHUNK_VEC4 / ov
        )));
    }
    if matches!(mode, Mode::Gated { .. }) && cg * kh * kw * ov > CHUNK_VEC4 {
        return Err(weight_err(format!(
            "has {cg} input channels x {kh}x{kw} taps = {}; a gated convolution takes at most {} (its features and gates are summed in one 64 KiB weight chunk)",
            cg * kh * kw,
            CHUNK_VEC4 / ov
        )));
    }
    let up = match mode {
        Mode::Plain => 1,
        Mode::Gated { up } => up,
    };

    // Pixels per invocation and kernel choice. The register kernels hold the span of PT
    // outputs in registers; halve PT until it fits (strided wide windows).
    let mut pt = 8;
    while pt > 1 && span(pt, kw, stride[1], dilation[1]) > XS_MAX {
        pt /= 2;
    }
    let registers = kw <= KW_MAX && span(pt, kw, stride[1], dilation[1]) <= XS_MAX;
    if !registers {
        pt = 8;
    }
    // vec4 loads need each span to start at a fixed offset within its first aligned vec4, and
    // an input that is not upsampled on the fly.
    let xm = (4 - padding[1] % 4) % 4;
    let x4_ok = |pt: usize| {
        up == 1 && (pt * stride[1]) % 4 == 0 && xm + span(pt, kw, stride[1], dilation[1]) <= XS_MAX
    };
    let x4 = registers && x4_ok(pt);
    let r2 = x4 && stride[0] + (kh - 1) * dilation[0] < R2_ROWS;

    // What the tuner may pick instead (register kernels only): the other channel-tile width
    // (plain convolutions with more than 4 channels per group), 4 columns, 1 row.
    // The other width needs its own weight layout: uploaded only where a variant may use it.
    let tuning = ctx.gpu.tuner().mode() != TuneMode::Off || ctx.gpu.tuner().forced().is_some();
    let ovs: Vec<usize> = match mode {
        Mode::Plain if tuning && og > 4 && 2 * kh * kw <= CHUNK_VEC4 => vec![ov, 3 - ov],
        _ => vec![ov],
    };
    let mut tiles_x4 = Vec::new();
    let mut tiles_scalar = Vec::new();
    if registers {
        for &o in &ovs {
            for p in [pt, 4] {
                if p > pt {
                    continue;
                }
                tiles_scalar.push(TileShape {
                    ov: o,
                    pt: p,
                    rt: 1,
                });
                if x4_ok(p) {
                    if r2 {
                        tiles_x4.push(TileShape {
                            ov: o,
                            pt: p,
                            rt: 2,
                        });
                    }
                    tiles_x4.push(TileShape {
                        ov: o,
                        pt: p,
                        rt: 1,
                    });
                }
            }
        }
        // Measured on lavapipe (tune caches of NCNN-conf at 352x1216, AVX-512 and AVX2):
        // smaller tiles lose everywhere but at few output channels, so only the largest few
        // are worth compiling and timing; the default first.
        let default_rt = if r2 { 2 } else { 1 };
        for (tiles, rt) in [(&mut tiles_x4, default_rt), (&mut tiles_scalar, 1)] {
            tiles.sort_by_key(|t| {
                (
                    *t != TileShape { ov, pt, rt },
                    std::cmp::Reverse(t.ov * t.pt * t.rt),
                )
            });
            tiles.dedup();
            tiles.truncate(MAX_TILE_VARIANTS);
        }
    }
    let alt_ov = tiles_x4.iter().chain(&tiles_scalar).any(|t| t.ov != ov);

    let act = activation_code(activation)
        .ok_or_else(|| ctx.err(format!("no fused activation '{activation}'")))?;
    let layout = match mode {
        Mode::Plain => {
            let bias = bias.map(|b| &b.data[..]);
            plain_layout(ctx.gpu, &ctx.node.name, w, bias, groups, ov)?
        }
        Mode::Gated { .. } => {
            // Virtual channel 8t + j: feature 4t + j (j < 4) or gate 4t + j - 4; zero past C.
            let c = o / 2;
            let tpg = c.div_ceil(4);
            let taps = cg * kh * kw;
            let mut vw = vec![0f32; 8 * tpg * taps];
            let mut bt = vec![0f32; 8 * tpg];
            for oc in 0..c {
                for (half, src) in [(0, oc), (4, c + oc)] {
                    let v = 8 * (oc / 4) + half + oc % 4;
                    vw[v * taps..(v + 1) * taps]
                        .copy_from_slice(&w.data[src * taps..(src + 1) * taps]);
                    bt[v] = bias.map_or(0.0, |b| b.data[src]);
                }
            }
            let virtual_weight = ParamTensor {
                shape: vec![8 * tpg, cg, kh, kw],
                data: vw,
            };
            Layout {
                ov,
                tpg,
                chunks: upload_chunks(ctx.gpu, &ctx.node.name, &virtual_weight, 1, tpg, ov)?,
                bias: ctx.upload(&format!("bias_o{}", 4 * ov), &bt)?,
            }
        }
    };
    let winograd_applies = tuning
        && registers
        && super::winograd::applies([kh, kw], stride, dilation, groups, mode == Mode::Plain);
    // Both first-use builds read the default layout back; neither exists for gated convs.
    let source = (mode == Mode::Plain && (alt_ov || winograd_applies)).then(|| {
        Arc::new(WeightSource {
            node: ctx.node.name.clone(),
            shape: [o, cg, kh, kw],
            groups,
            layout: layout.clone(),
            bias: bias.map(|b| b.data.clone()),
        })
    });
    let alt_layout = match (&source, alt_ov) {
        (Some(source), true) => Some(AltLayout {
            ov: 3 - ov,
            source: source.clone(),
            built: std::sync::Mutex::new(None),
        }),
        _ => None,
    };
    // Winograd F(4x4, 3x3) and F(2x2, 3x3) (ops::winograd) for 3x3 stride-1 convolutions: fewer
    // multiply-adds, a little more rounding (every golden holds with either: BENCHMARKS.md,
    // "Winograd"); offered to the tuner, which keeps them where they are faster.
    let winograd = source
        .as_ref()
        .filter(|_| winograd_applies)
        .map(|source| Winograds {
            source: source.clone(),
            padding,
            act,
            beta,
            threshold,
            ops: [4, 2]
                .into_iter()
                .filter(|m| (m + 2) * (m + 2) * o * cg * 4 <= WINOGRAD_FILTERS_MAX)
                .map(|m| (format!("wino{m}"), m, std::sync::Mutex::new(None)))
                .collect(),
        })
        .filter(|wino| !wino.ops.is_empty());
    // 1x1 convolutions as a matrix product (ops::conv_gemm), offered to the tuner likewise;
    // not for a fused input, since the GEMM reads one source.
    let gemm = if tuning
        && fused_parts.is_none()
        && super::conv_gemm::applies([kh, kw], stride, padding, groups, mode == Mode::Plain, up)
    {
        super::conv_gemm::build(ctx, w, bias, activation, beta, threshold)?
    } else {
        Vec::new()
    };
    // Output channels of the node.
    let out_channels = match mode {
        Mode::Plain => o,
        Mode::Gated { .. } => o / 2,
    };

    // Layers with many weights (ops::conv_deep), read as one input or a plain fused concat.
    let deep = if registers
        && mode == Mode::Plain
        && groups == 1
        && up == 1
        && matches!(fused_parts, None | Some(None))
        && super::conv_deep::worth_it(o * cg * kh * kw)
    {
        use super::conv_deep::{Axis, ConvDeep, Grid};
        let grid = Grid {
            rows: Axis::conv(kh, stride[0], padding[0], dilation[0]),
            cols: Axis::conv(kw, stride[1], padding[1], dilation[1]),
        };
        ConvDeep::new(
            ctx.gpu,
            &ctx.node.name,
            [cg, o],
            vec![layout.chunks.clone()],
            layout.ov,
            bias,
            vec![grid],
            act,
            beta,
            threshold,
        )
    } else {
        None
    };
    let gate = u32::from(matches!(mode, Mode::Gated { .. }));
    let constants: Vec<(&'static str, f64)> = vec![
        ("KH", kh as f64),
        ("KW", kw as f64),
        ("SH", stride[0] as f64),
        ("SW", stride[1] as f64),
        ("DH", dilation[0] as f64),
        ("DW", dilation[1] as f64),
        ("ACT", act as f64),
        ("GATE", gate as f64),
        ("UP", up as f64),
    ];
    let tile_constants = |pw: usize, t: TileShape| {
        let mut c = constants.clone();
        c.extend([
            ("PW", pw as f64),
            ("OV", t.ov as f64),
            ("PT", t.pt as f64),
            ("RT", t.rt as f64),
        ]);
        c
    };
    let def = if registers { &CONV2D } else { &CONV2D_DIRECT };
    let kernel = Tiling {
        kernel: ctx.kernel(def, &tile_constants(0, TileShape { ov, pt, rt: 1 }))?,
        rt: 1,
    };
    let fused = match fused_parts {
        None => None,
        Some(None) => Some(Fused { transformed: None }),
        Some(Some((source, upsample, pad, fmode))) => {
            let mut c = tile_constants(0, TileShape { ov, pt, rt: 1 });
            c.push(("FUSE", fmode as f64));
            Some(Fused {
                transformed: Some(Transformed {
                    source,
                    upsample,
                    pad,
                    mode: fmode,
                    kernel: ctx.kernel(def, &c)?,
                }),
            })
        }
    };
    let kernel_x4 = match (x4, r2) {
        (true, true) => Some(Tiling {
            kernel: ctx.kernel(
                &CONV2D_R2,
                &tile_constants(padding[1], TileShape { ov, pt, rt: 2 }),
            )?,
            rt: 2,
        }),
        (true, false) => Some(Tiling {
            kernel: ctx.kernel(
                &CONV2D_X4,
                &tile_constants(padding[1], TileShape { ov, pt, rt: 1 }),
            )?,
            rt: 1,
        }),
        _ => None,
    };
    Ok(Box::new(Conv2d {
        kernel,
        kernel_x4,
        layout,
        alt_layout,
        out_channels,
        groups,
        cg,
        k: [kh, kw],
        stride,
        padding,
        dilation,
        up,
        gated: gate == 1,
        pt,
        beta,
        threshold,
        tiles_x4,
        tiles_scalar,
        constants,
        winograd,
        fused,
        gemm,
        deep,
    }))
}

/// Re-lays the weights `[O, cg, kh, kw]` out into 64 KiB uniform chunks: whole channel tiles
/// while they fit, else one tile and a range of its input channels. Within a chunk:
/// `[tile][ci][ky][kx][OT]`, zero past the group's channels.
pub(crate) fn upload_chunks(
    gpu: &Context,
    node: &str,
    w: &ParamTensor,
    groups: usize,
    tpg: usize,
    ov: usize,
) -> Result<Vec<Chunk>> {
    let [o, cg, kh, kw] = [w.shape[0], w.shape[1], w.shape[2], w.shape[3]];
    let (og, ot, taps) = (o / groups, 4 * ov, kh * kw);
    let per_ci = taps * ov;
    let (tiles_per_chunk, cic) = if cg * per_ci <= CHUNK_VEC4 {
        (CHUNK_VEC4 / (cg * per_ci), cg)
    } else {
        (1, CHUNK_VEC4 / per_ci)
    };
    let total_tiles = groups * tpg;
    // As many chunks as needed, balanced.
    let tiles_per_chunk = total_tiles.div_ceil(total_tiles.div_ceil(tiles_per_chunk));
    let limit = gpu.limits.max_uniform_buffer_binding_size;
    if limit < (CHUNK_VEC4 * 16) as u64 {
        return Err(Error::Limit {
            what: format!("uniform buffer for the weights of '{node}'"),
            needed: (CHUNK_VEC4 * 16) as u64,
            limit,
        });
    }
    let mut chunks = Vec::new();
    for ct0 in (0..total_tiles).step_by(tiles_per_chunk) {
        let tiles = tiles_per_chunk.min(total_tiles - ct0);
        for ci0 in (0..cg).step_by(cic) {
            let cn = cic.min(cg - ci0);
            let mut data = vec![0f32; CHUNK_VEC4 * 4];
            for tl in 0..tiles {
                let (g, t) = ((ct0 + tl) / tpg, (ct0 + tl) % tpg);
                for j in 0..ot.min(og - t * ot) {
                    let oc = g * og + t * ot + j;
                    for cl in 0..cn {
                        let src = (oc * cg + ci0 + cl) * taps;
                        for (k, &v) in w.data[src..src + taps].iter().enumerate() {
                            data[((tl * cn + cl) * taps + k) * ot + j] = v;
                        }
                    }
                }
            }
            let buffer = gpu.create_buffer(
                &format!("{node}/weight{}", chunks.len()),
                (CHUNK_VEC4 * 16) as u64,
                // COPY_SRC: read back by read_chunks for the layouts built on first use.
                wgpu::BufferUsages::UNIFORM
                    | wgpu::BufferUsages::COPY_DST
                    | wgpu::BufferUsages::COPY_SRC,
            )?;
            gpu.queue
                .write_buffer(&buffer, 0, bytemuck::cast_slice(&data));
            chunks.push(Chunk {
                buffer: Arc::new(buffer),
                ct0,
                tiles,
                ci0,
                cic: cn,
            });
        }
    }
    Ok(chunks)
}

/// The weights `[O, cg, kh, kw]` that [`upload_chunks`] laid out into `chunks` (with `groups`,
/// `tpg`, `ov`), read back from the device: one copy into one staging buffer, one wait.
pub(crate) fn read_chunks(
    gpu: &Context,
    node: &str,
    chunks: &[Chunk],
    shape: [usize; 4],
    groups: usize,
    tpg: usize,
    ov: usize,
) -> Result<ParamTensor> {
    let [o, cg, kh, kw] = shape;
    let (og, ot, taps) = (o / groups, 4 * ov, kh * kw);
    let chunk_bytes = (CHUNK_VEC4 * 16) as u64;
    let staging = gpu.create_buffer(
        &format!("{node}/weights_read_back"),
        chunk_bytes * chunks.len().max(1) as u64,
        wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
    )?;
    let mut encoder = gpu
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some(&format!("{node}/weights_read_back")),
        });
    for (i, ch) in chunks.iter().enumerate() {
        encoder.copy_buffer_to_buffer(&ch.buffer, 0, &staging, i as u64 * chunk_bytes, chunk_bytes);
    }
    gpu.submit_and_wait(encoder.finish(), std::slice::from_ref(&staging))?;
    let mut data = vec![0f32; o * cg * taps];
    {
        // The chunks hold f32 whatever the storage (uniforms are not converted).
        let mapped = staging
            .get_mapped_range(..)
            .map_err(|e| Error::Gpu(format!("reading the weights of '{node}' back: {e}")))?;
        let all: &[f32] = bytemuck::cast_slice(&mapped[..]);
        for (i, ch) in chunks.iter().enumerate() {
            let chunk = &all[i * CHUNK_VEC4 * 4..(i + 1) * CHUNK_VEC4 * 4];
            for tl in 0..ch.tiles {
                let (g, t) = ((ch.ct0 + tl) / tpg, (ch.ct0 + tl) % tpg);
                for j in 0..ot.min(og - t * ot) {
                    let oc = g * og + t * ot + j;
                    for cl in 0..ch.cic {
                        let dst = (oc * cg + ch.ci0 + cl) * taps;
                        for k in 0..taps {
                            data[dst + k] = chunk[((tl * ch.cic + cl) * taps + k) * ot + j];
                        }
                    }
                }
            }
        }
    }
    staging.unmap();
    Ok(ParamTensor {
        shape: shape.to_vec(),
        data,
    })
}

impl Conv2d {
    fn out_hw(&self, h: usize, w: usize) -> std::result::Result<[usize; 2], String> {
        let [ho, wo] = window_out_2d([h, w], self.k, self.stride, self.padding, self.dilation)?;
        Ok([ho, wo])
    }

    /// The input as the kernels see it (the node's input 0, or the fused virtual concat), its
    /// segments and the transformed source's geometry; checks the fused sources' shapes.
    fn input_view(&self, inputs: &[Shape]) -> std::result::Result<InputView, String> {
        let Some(fused) = &self.fused else {
            let c = inputs[0].get(1).copied().unwrap_or(0);
            return Ok(InputView {
                shape: inputs[0].clone(),
                segments: vec![Segment {
                    input: 0,
                    start: 0,
                    len: c,
                    transformed: false,
                }],
                geometry: SourceGeometry::default(),
            });
        };
        let mut shapes = [inputs[0].clone(), inputs[1].clone()];
        let mut geometry = SourceGeometry::default();
        if let Some(t) = &fused.transformed {
            let [_, _, sh, sw] = nchw(&inputs[t.source], "fused source")?;
            let mut up_in = vec![inputs[t.source].clone()];
            up_in.extend(t.upsample.1.map(|i| inputs[i].clone()));
            let up_shape = t
                .upsample
                .0
                .output_shapes(&up_in)
                .map_err(|e| format!("fused upsample: {e}"))?
                .remove(0);
            let (ratio, align) = match t.upsample.0.input_transform(&up_in) {
                Some(InputTransform::Bilinear {
                    ratio,
                    align_corners,
                }) => (ratio, align_corners),
                _ => ([0.0; 2], false),
            };
            let mut out = up_shape.clone();
            let mut pad = [0, 0];
            if let Some((p, like)) = &t.pad {
                let mut pad_in = vec![up_shape.clone()];
                pad_in.extend(like.map(|i| inputs[i].clone()));
                out = p
                    .output_shapes(&pad_in)
                    .map_err(|e| format!("fused pad: {e}"))?
                    .remove(0);
                match p.input_transform(&pad_in) {
                    Some(InputTransform::ZeroPad { top, left }) => pad = [top, left],
                    _ => return Err("the fused pad is not a zero padding".into()),
                }
            }
            geometry = SourceGeometry {
                src: [sh, sw],
                up: [up_shape[2], up_shape[3]],
                pad,
                ratio,
                align,
            };
            shapes[t.source] = out;
        }
        let [n, c0, h, w] = nchw(&shapes[0], "fused input 0")?;
        let [n1, c1, h1, w1] = nchw(&shapes[1], "fused input 1")?;
        if (n, h, w) != (n1, h1, w1) {
            return Err(format!(
                "fused concat: its inputs are {:?} and {:?}: N, H and W must agree",
                shapes[0], shapes[1]
            ));
        }
        let tr = fused.transformed.as_ref().map(|t| t.source);
        Ok(InputView {
            shape: vec![n, c0 + c1, h, w],
            segments: vec![
                Segment {
                    input: 0,
                    start: 0,
                    len: c0,
                    transformed: tr == Some(0),
                },
                Segment {
                    input: 1,
                    start: c0,
                    len: c1,
                    transformed: tr == Some(1),
                },
            ],
            geometry,
        })
    }

    /// The virtual input's shape (checked by `output_shapes` before any other use).
    fn virtual_shape(&self, inputs: &[Shape]) -> Shape {
        self.input_view(inputs)
            .map(|v| v.shape)
            .unwrap_or_else(|_| inputs[0].clone())
    }

    /// The deep kernel's variant, where it is the default at these shapes.
    fn deep_default(&self, inputs: &[Shape]) -> Option<String> {
        let deep = self.deep.as_ref()?;
        let out = self.output_shapes(inputs).ok()?;
        deep.default_for(&out[0])
    }

    /// The transformed source's kernel for tile `t` (its default tile: the one built at load).
    fn fused_kernel(&self, gpu: Option<&Context>, t: TileShape) -> Result<Option<Arc<Kernel>>> {
        let Some(tr) = self.fused.as_ref().and_then(|f| f.transformed.as_ref()) else {
            return Ok(None);
        };
        let gpu = match gpu {
            Some(g) if (t.ov, t.pt) != (self.layout.ov, self.pt) => g,
            _ => return Ok(Some(tr.kernel.clone())),
        };
        // Tile variants exist for the register kernels only.
        let def = &CONV2D;
        let mut constants = self.constants.clone();
        constants.extend([
            ("PW", 0.0),
            ("OV", t.ov as f64),
            ("PT", t.pt as f64),
            ("RT", 1.0),
            ("FUSE", tr.mode as f64),
        ]);
        Ok(Some(compile(gpu, def, &constants)?))
    }
}

impl Op for Conv2d {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        let view = self.input_view(inputs)?;
        let [n, c, h, w] = nchw(&view.shape, "input")?;
        if c != self.cg * self.groups {
            return Err(format!(
                "input has {c} channels, but weight [{}, {}, {}, {}] with groups = {} needs {}",
                self.out_channels,
                self.cg,
                self.k[0],
                self.k[1],
                self.groups,
                self.cg * self.groups
            ));
        }
        let [ho, wo] = self.out_hw(h * self.up, w * self.up)?;
        Ok(vec![vec![n, self.out_channels, ho, wo]])
    }

    fn flops(&self, _: &[Shape], outputs: &[Shape]) -> u64 {
        let out = &outputs[0];
        // Gated: features and gates, two sums per output.
        let sums = if self.gated { 2 } else { 1 };
        2 * sums * out.iter().product::<usize>() as u64 * (self.cg * self.k[0] * self.k[1]) as u64
    }

    fn encode(&self, inputs: &[Shape], outputs: &[Shape]) -> Vec<Step> {
        let w = self.virtual_shape(inputs)[3] * self.up;
        let tiling = match &self.kernel_x4 {
            Some(k) if w % 4 == 0 => k,
            _ => &self.kernel,
        };
        let fused = self
            .fused
            .as_ref()
            .and_then(|f| f.transformed.as_ref())
            .map(|t| t.kernel.clone());
        self.encode_with(
            &tiling.kernel,
            fused.as_ref(),
            tiling.rt,
            self.pt,
            &self.layout,
            inputs,
            outputs,
        )
    }

    fn variants(&self, inputs: &[Shape]) -> Vec<String> {
        let tiles = match self.virtual_shape(inputs)[3] * self.up % 4 {
            0 if self.kernel_x4.is_some() => &self.tiles_x4,
            _ => &self.tiles_scalar,
        };
        let mut names: Vec<String> = tiles.iter().map(|t| t.name()).collect();
        if let (false, Some(wino)) = (names.is_empty(), &self.winograd) {
            names.extend(wino.names().cloned());
        }
        if !names.is_empty() {
            names.extend(self.gemm.iter().map(|g| g.name()));
            if let Some(d) = &self.deep {
                let default = self.deep_default(inputs);
                let deep = d.names(default.as_deref());
                if default.is_some() {
                    names.splice(0..0, deep);
                } else {
                    names.extend(deep);
                }
            }
        }
        names
    }

    fn default_variant(&self, inputs: &[Shape]) -> Option<String> {
        self.deep_default(inputs)
    }

    fn release_unchosen(&self, chosen: &str) -> u64 {
        let wino = self
            .winograd
            .as_ref()
            .map_or(0, |wino| wino.release_except(chosen));
        let alt = match &self.alt_layout {
            Some(alt)
                if !self
                    .tiles_x4
                    .iter()
                    .chain(&self.tiles_scalar)
                    .any(|t| t.ov == alt.ov && t.name() == chosen) =>
            {
                alt.release()
            }
            _ => 0,
        };
        let deep = self.deep.as_ref().map_or(0, |d| d.release_unless(chosen));
        wino + alt + deep
    }

    fn tune_class(&self, inputs: &[Shape]) -> String {
        // What the best tile depends on: the window, the channels, the row width (rounded up to
        // a power of two; W % 4 picks the kernel kind), a fused input's make-up and the
        // kernels' source.
        let view = self.input_view(inputs).ok();
        let w = view.as_ref().map_or(inputs[0][3], |v| v.shape[3]) * self.up;
        let fused = match (&self.fused, &view) {
            (None, _) | (_, None) => String::new(),
            (Some(f), Some(v)) => {
                let seg: Vec<String> = v
                    .segments
                    .iter()
                    .map(|s| {
                        let m = match (&f.transformed, s.transformed) {
                            (Some(t), true) => ["", "n", "b"][t.mode as usize],
                            _ => "",
                        };
                        format!("{m}{}", s.len)
                    })
                    .collect();
                format!(" cat{}", seg.join("+"))
            }
        };
        format!(
            "c{} o{} g{} k{}x{} s{}x{} d{}x{} up{} w{}{}{} conv@{:08x}{}",
            self.cg * self.groups,
            self.out_channels,
            self.groups,
            self.k[0],
            self.k[1],
            self.stride[0],
            self.stride[1],
            self.dilation[0],
            self.dilation[1],
            self.up,
            w.next_power_of_two(),
            if w % 4 == 0 { "/4" } else { "" },
            fused,
            source_hash(WGSL),
            // The GEMM and deep variants' kernels: their shaders (and the row count's alignment).
            match &self.deep {
                // Its speed depends on the pixel count, so the rows count too.
                Some(_) => format!(
                    " deep@{:08x} h{}",
                    super::conv_deep::shader_hash(),
                    inputs[0][2].next_power_of_two()
                ),
                None => String::new(),
            } + &if self.gemm.is_empty() {
                String::new()
            } else {
                format!(
                    " gemm@{:08x} hw{}",
                    super::conv_gemm::shader_hash(),
                    if inputs[0][2] * w % 4 == 0 { "/4" } else { "" }
                )
            }
        )
    }

    fn encode_variant(
        &self,
        gpu: &Context,
        inputs: &[Shape],
        outputs: &[Shape],
        variant: &str,
    ) -> Result<Vec<Step>> {
        if let Some(steps) = self.winograd.as_ref().and_then(|wino| {
            wino.with(gpu, variant, |op| {
                self.encode_winograd(gpu, op, inputs, outputs)
            })
        }) {
            return steps;
        }
        if let Some(g) = self.gemm.iter().find(|g| g.name() == variant) {
            return g.encode(gpu, inputs, outputs);
        }
        if let Some(deep) = &self.deep {
            // A fused input here is a plain concat of inputs 0 and 1 (no transform).
            let view = self.input_view(inputs).map_err(Error::Gpu)?;
            let concat = self.fused.is_some().then(|| view.segments[0].len);
            if let Some(steps) = deep.encode(gpu, variant, &[view.shape], outputs, concat) {
                return steps;
            }
        }
        let w = self.virtual_shape(inputs)[3] * self.up;
        let x4 = w % 4 == 0 && self.kernel_x4.is_some();
        let tiles = if x4 {
            &self.tiles_x4
        } else {
            &self.tiles_scalar
        };
        let Some(&t) = tiles.iter().find(|t| t.name() == variant) else {
            return Err(Error::Gpu(format!(
                "conv2d has no kernel variant '{variant}' for input {:?} (it has {:?})",
                inputs[0],
                tiles.iter().map(|t| t.name()).collect::<Vec<_>>()
            )));
        };
        let layout = match &self.alt_layout {
            _ if t.ov == self.layout.ov => self.layout.clone(),
            Some(alt) if alt.ov == t.ov => alt.get(gpu)?,
            _ => {
                return Err(Error::Gpu(format!(
                    "conv2d variant '{variant}': no weights laid out for {} channels",
                    4 * t.ov
                )))
            }
        };
        let (def, pw) = match (x4, t.rt) {
            (true, 2) => (&CONV2D_R2, self.padding[1]),
            (true, _) => (&CONV2D_X4, self.padding[1]),
            (false, _) => (&CONV2D, 0),
        };
        let mut constants = self.constants.clone();
        constants.extend([
            ("PW", pw as f64),
            ("OV", t.ov as f64),
            ("PT", t.pt as f64),
            ("RT", t.rt as f64),
        ]);
        let kernel = compile(gpu, def, &constants)?;
        let fused = self.fused_kernel(Some(gpu), t)?;
        Ok(self.encode_with(
            &kernel,
            fused.as_ref(),
            t.rt,
            t.pt,
            &layout,
            inputs,
            outputs,
        ))
    }
}

impl Conv2d {
    /// The steps of Winograd variant `op`: for a fused input, one range of dispatches per
    /// source, a transformed one read through its transform.
    fn encode_winograd(
        &self,
        gpu: &Context,
        op: &super::winograd::Winograd,
        inputs: &[Shape],
        outputs: &[Shape],
    ) -> Result<Vec<Step>> {
        if self.fused.is_none() {
            return Ok(op.encode(inputs, outputs));
        }
        let view = self.input_view(inputs).map_err(Error::Gpu)?;
        let fused = match self.fused.as_ref().and_then(|f| f.transformed.as_ref()) {
            Some(t) => Some(op.fused_kernel(gpu, t.mode)?),
            None => None,
        };
        let mut steps = Vec::new();
        for seg in &view.segments {
            let f = match (&fused, seg.transformed) {
                (Some(k), true) => Some((k, &view.geometry)),
                _ => None,
            };
            steps.extend(op.encode_range(&view.shape, outputs, seg.input, seg.start, seg.len, f));
        }
        Ok(steps)
    }

    /// The dispatches of `kernel` (a tile of `rt` rows x `pt` columns) over `layout`'s chunks;
    /// a fused input's transformed source with `fused` (same tile, one row), segment by segment.
    #[allow(clippy::too_many_arguments)]
    fn encode_with(
        &self,
        kernel: &Arc<Kernel>,
        fused: Option<&Arc<Kernel>>,
        rt: usize,
        pt: usize,
        layout: &Layout,
        inputs: &[Shape],
        outputs: &[Shape],
    ) -> Vec<Step> {
        // Shapes were checked by output_shapes.
        let Ok(view) = self.input_view(inputs) else {
            return Vec::new();
        };
        let mut steps = Vec::new();
        for seg in &view.segments {
            match (seg.transformed, fused) {
                (true, Some(k)) => {
                    steps.extend(self.segment_steps(k, 1, pt, layout, &view, seg, outputs))
                }
                _ => steps.extend(self.segment_steps(kernel, rt, pt, layout, &view, seg, outputs)),
            }
        }
        steps
    }

    /// The dispatches summing segment `seg`'s input channels: every chunk of `layout` holding
    /// some of them, restricted to those (`cl0 .. cl1`). Segments run in channel order, so the
    /// chunk that overwrites (channel 0) comes first and the one that finishes (the last
    /// channel) last for every output tile.
    #[allow(clippy::too_many_arguments)]
    fn segment_steps(
        &self,
        kernel: &Arc<Kernel>,
        rt: usize,
        pt: usize,
        layout: &Layout,
        view: &InputView,
        seg: &Segment,
        outputs: &[Shape],
    ) -> Vec<Step> {
        let [n, c] = [view.shape[0], view.shape[1]];
        let [h, w] = [view.shape[2] * self.up, view.shape[3] * self.up];
        let [ho, wo] = [outputs[0][2], outputs[0][3]];
        let og = self.out_channels / self.groups;
        let tpg = layout.tpg;
        let xtiles = wo.div_ceil(pt);
        let ntiles = ho.div_ceil(rt) * xtiles;
        let groups_px = ntiles.div_ceil(WG as usize).max(1);
        let gx = groups_px.min(65535);
        let zsplit = groups_px.div_ceil(gx);
        let g = view.geometry;
        // Unfused: the one segment is all channels of input 0, and this is the plain dispatch.
        let (end, unfused) = (seg.start + seg.len, self.fused.is_none());
        layout
            .chunks
            .iter()
            .filter(|ch| unfused || (ch.ci0 < end && ch.ci0 + ch.cic > seg.start))
            .map(|ch| {
                let (lo, hi) = if unfused {
                    (ch.ci0, ch.ci0 + ch.cic)
                } else {
                    (seg.start.max(ch.ci0), end.min(ch.ci0 + ch.cic))
                };
                let flags = u32::from(lo == 0) | (u32::from(hi >= self.cg) << 1);
                let params = ConvParams {
                    c: if unfused { c } else { seg.len } as u32,
                    h: h as u32,
                    w: w as u32,
                    hout: ho as u32,
                    wout: wo as u32,
                    cg: self.cg as u32,
                    og: og as u32,
                    o: self.out_channels as u32,
                    tpg: tpg as u32,
                    xtiles: xtiles as u32,
                    ntiles: ntiles as u32,
                    zsplit: zsplit as u32,
                    pad_h: self.padding[0] as i32,
                    pad_w: self.padding[1] as i32,
                    beta: self.beta,
                    threshold: self.threshold,
                    ct0: ch.ct0 as u32,
                    // Relative to the bound tensor's first channel; wraps below 0 (cl0 undoes
                    // it).
                    ci0: (ch.ci0 as u32).wrapping_sub(seg.start as u32),
                    cic: ch.cic as u32,
                    flags,
                    cl0: (lo - ch.ci0) as u32,
                    cl1: (hi - ch.ci0) as u32,
                    src_h: g.src[0] as u32,
                    src_w: g.src[1] as u32,
                    up_h: g.up[0] as u32,
                    up_w: g.up[1] as u32,
                    pad_t: g.pad[0] as i32,
                    pad_l: g.pad[1] as i32,
                    ratio_h: g.ratio[0],
                    ratio_w: g.ratio[1],
                    align: u32::from(g.align),
                    _p0: 0,
                };
                Step::Dispatch {
                    kernel: kernel.clone(),
                    uniform: Uniform::of(&params),
                    binds: vec![
                        Bind::Input(seg.input),
                        Bind::Param(ch.buffer.clone()),
                        Bind::Param(layout.bias.clone()),
                        Bind::Output(0),
                    ],
                    workgroups: [gx as u32, ch.tiles as u32, (n * zsplit) as u32],
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use crate::exec::{Model, Tensor};
    use crate::graph::{passes, Dim, Graph, NodeSpec, ParamTensor, ValueInfo};
    use crate::testing::{self, assert_close, rel_l2, run_op, Rng};
    use serde_json::json;

    /// What the layouts built on first use start from: every weight comes back in its place,
    /// bit for bit, for one and several groups, channel tiles past O and input channels split
    /// over chunks (300 channels x 9 taps x 8 lanes > one 64 KiB chunk).
    #[test]
    fn weights_read_back_from_chunks_are_the_uploaded_ones() {
        let gpu = testing::gpu();
        let mut rng = Rng::fresh("weights_read_back_from_chunks_are_the_uploaded_ones");
        for (o, cg, k, groups) in [(13, 5, 3, 1), (10, 3, 1, 2), (8, 300, 3, 1), (1, 2, 5, 1)] {
            for ov in [1, 2] {
                let w = ParamTensor {
                    shape: vec![o, cg, k, k],
                    data: rng.vec(o * cg * k * k, -1.0, 1.0),
                };
                let tpg = (o / groups).div_ceil(4 * ov);
                let chunks = super::upload_chunks(&gpu, "t", &w, groups, tpg, ov).unwrap();
                let back =
                    super::read_chunks(&gpu, "t", &chunks, [o, cg, k, k], groups, tpg, ov).unwrap();
                assert_eq!(back.shape, w.shape);
                assert!(
                    back.data == w.data,
                    "O{o} cg{cg} {k}x{k} groups {groups} ov {ov}: {} chunks read back differ",
                    chunks.len()
                );
            }
        }
    }

    #[derive(Clone, Debug)]
    struct Case {
        n: usize,
        c: usize,
        h: usize,
        w: usize,
        o: usize,
        k: [usize; 2],
        stride: [usize; 2],
        padding: [usize; 2],
        dilation: [usize; 2],
        groups: usize,
        bias: bool,
        act: &'static str,
        beta: f64,
        threshold: f64,
    }

    fn case(n: usize, c: usize, h: usize, w: usize, o: usize, k: usize) -> Case {
        Case {
            n,
            c,
            h,
            w,
            o,
            k: [k, k],
            stride: [1, 1],
            padding: [0, 0],
            dilation: [1, 1],
            groups: 1,
            bias: true,
            act: "none",
            beta: 1.0,
            threshold: 20.0,
        }
    }

    /// Plain f64 convolution (PyTorch semantics), then the activation.
    fn reference(cs: &Case, x: &Tensor, w: &ParamTensor, b: Option<&ParamTensor>) -> Tensor {
        let [n, c, h, wd] = [x.shape[0], x.shape[1], x.shape[2], x.shape[3]];
        let (o, cg, kh, kw) = (cs.o, c / cs.groups, cs.k[0], cs.k[1]);
        let og = o / cs.groups;
        let out = |size: usize, a: usize| {
            (size + 2 * cs.padding[a] - cs.dilation[a] * (cs.k[a] - 1) - 1) / cs.stride[a] + 1
        };
        let (ho, wo) = (out(h, 0), out(wd, 1));
        let mut y = Tensor::zeros(vec![n, o, ho, wo]);
        for b_ in 0..n {
            for oc in 0..o {
                let g = oc / og;
                for oy in 0..ho {
                    for ox in 0..wo {
                        let mut s = b.map_or(0.0, |b| b.data[oc] as f64);
                        for ci in 0..cg {
                            for ky in 0..kh {
                                let iy = (oy * cs.stride[0] + ky * cs.dilation[0]) as isize
                                    - cs.padding[0] as isize;
                                if iy < 0 || iy >= h as isize {
                                    continue;
                                }
                                for kx in 0..kw {
                                    let ix = (ox * cs.stride[1] + kx * cs.dilation[1]) as isize
                                        - cs.padding[1] as isize;
                                    if ix < 0 || ix >= wd as isize {
                                        continue;
                                    }
                                    let xv = x.data[((b_ * c + g * cg + ci) * h + iy as usize) * wd
                                        + ix as usize]
                                        as f64;
                                    let wv = w.data[((oc * cg + ci) * kh + ky) * kw + kx] as f64;
                                    s += xv * wv;
                                }
                            }
                        }
                        let v = testing::activation_ref(cs.act, s, cs.beta, cs.threshold);
                        y.data[((b_ * o + oc) * ho + oy) * wo + ox] = v as f32;
                    }
                }
            }
        }
        y
    }

    fn attrs_of(cs: &Case) -> serde_json::Value {
        let mut a = json!({
            "stride": cs.stride, "padding": cs.padding, "dilation": cs.dilation, "groups": cs.groups, "activation": cs.act,
        });
        if cs.act == "softplus" {
            a["softplus_beta"] = json!(cs.beta);
            a["softplus_threshold"] = json!(cs.threshold);
        }
        a
    }

    fn params_of(cs: &Case, rng: &mut Rng) -> (ParamTensor, Option<ParamTensor>) {
        let cg = cs.c / cs.groups;
        let fan_in = (cg * cs.k[0] * cs.k[1]) as f32;
        let bound = 1.0 / fan_in.sqrt();
        let w = ParamTensor {
            shape: vec![cs.o, cg, cs.k[0], cs.k[1]],
            data: rng.vec(cs.o * cg * cs.k[0] * cs.k[1], -bound, bound),
        };
        let b = cs.bias.then(|| ParamTensor {
            shape: vec![cs.o],
            data: rng.vec(cs.o, -0.5, 0.5),
        });
        (w, b)
    }

    /// Runs `cs` on random inputs in ±`x_range` at its width and, when that is not a multiple
    /// of 4, at the next multiple of 4 too (the vec4 kernels); returns the worst relative L2
    /// error after asserting it is within `tol`. `inspect` sees each reference output.
    fn check_with(
        cs: &Case,
        rng: &mut Rng,
        x_range: f32,
        tol: f64,
        inspect: &mut dyn FnMut(&Tensor),
    ) -> f64 {
        let (w, b) = params_of(cs, rng);
        let mut params = vec![("weight", w.clone())];
        if let Some(b) = &b {
            params.push(("bias", b.clone()));
        }
        let mut worst = 0f64;
        let mut widths = vec![cs.w];
        if cs.w % 4 != 0 {
            widths.push(cs.w.next_multiple_of(4));
        }
        for wd in widths {
            let cs = Case {
                w: wd,
                ..cs.clone()
            };
            let x = Tensor::new(
                vec![cs.n, cs.c, cs.h, cs.w],
                rng.vec(cs.n * cs.c * cs.h * cs.w, -x_range, x_range),
            )
            .unwrap();
            let label = format!(
                "N{} C{} {}x{} O{} k{:?} s{:?} p{:?} d{:?} g{} bias {} {}",
                cs.n,
                cs.c,
                cs.h,
                cs.w,
                cs.o,
                cs.k,
                cs.stride,
                cs.padding,
                cs.dilation,
                cs.groups,
                cs.bias,
                cs.act
            );
            let got = run_op(
                "conv2d",
                attrs_of(&cs),
                &params,
                std::slice::from_ref(&x),
                1,
            )
            .unwrap_or_else(|e| panic!("{label}: {e}"));
            let want = reference(&cs, &x, &w, b.as_ref());
            inspect(&want);
            assert_close(&label, &got[0], &want, tol);
            worst = worst.max(rel_l2(&got[0].data, &want.data));
        }
        worst
    }

    fn check(cs: &Case, rng: &mut Rng, tol: f64) -> f64 {
        check_with(cs, rng, 1.0, tol, &mut |_| {})
    }

    fn check_all(test: &str, cases: &[Case], rng: &mut Rng) {
        let mut worst = 0f64;
        for cs in cases {
            worst = worst.max(check(cs, rng, 1e-5));
        }
        eprintln!(
            "{test}: {} cases, worst relative L2 error {worst:.2e}",
            cases.len()
        );
    }

    /// Every tile shape the tuner can pick, forced in turn (`TuneOptions::force_variant`) on
    /// awkward shapes: each offered variant must run (the session reports it) and match the
    /// reference; widths that are and are not multiples of 4 reach both kernel kinds.
    #[test]
    fn conv2d_every_tile_variant_matches_reference() {
        let mut rng = Rng::fresh("conv2d_every_tile_variant_matches_reference");
        let mut cases = Vec::new();
        for (c, o, k, p) in [
            (5, 13, 3, 1),
            (3, 3, 3, 1),
            (37, 29, 3, 1),
            (6, 9, 1, 0),
            (4, 10, 5, 2),
        ] {
            let mut cs = case(2, c, 9, 23, o, k);
            cs.padding = [p, p];
            cs.act = "relu";
            cases.push(cs);
        }
        let mut strided = case(1, 7, 11, 29, 12, 3);
        strided.stride = [2, 2];
        strided.padding = [1, 1];
        cases.push(strided);
        let names = [
            "o8p8r2", "o8p4r2", "o8p8r1", "o4p8r2", "o4p4r2", "o4p8r1", "o4p4r1", "o8p4r1",
        ];
        let mut ran = std::collections::BTreeSet::new();
        for name in names {
            let ctx = testing::forcing(Some(name));
            for cs in &cases {
                let (w, b) = params_of(cs, &mut rng);
                let mut params = vec![("weight", w.clone())];
                if let Some(b) = &b {
                    params.push(("bias", b.clone()));
                }
                for wd in [cs.w, cs.w + 1, cs.w.next_multiple_of(4)] {
                    let cs = Case {
                        w: wd,
                        ..cs.clone()
                    };
                    let x = Tensor::new(
                        vec![cs.n, cs.c, cs.h, cs.w],
                        rng.vec(cs.n * cs.c * cs.h * cs.w, -1.0, 1.0),
                    )
                    .unwrap();
                    let graph = testing::one_node_graph("conv2d", 1, 1, attrs_of(&cs), &params);
                    let (got, variants) =
                        testing::run_graph_on(&ctx, graph, std::slice::from_ref(&x))
                            .unwrap_or_else(|e| panic!("{name} {cs:?}: {e}"));
                    let label = format!(
                        "{name} N{} C{} {}x{} O{} k{:?} s{:?}",
                        cs.n, cs.c, cs.h, cs.w, cs.o, cs.k, cs.stride
                    );
                    assert_close(&label, &got[0], &reference(&cs, &x, &w, b.as_ref()), 1e-5);
                    if variants.iter().any(|(_, v)| v == name) {
                        ran.insert(name);
                    }
                }
            }
        }
        // Every name here is offered somewhere above: forcing it must have run it.
        assert_eq!(
            ran.len(),
            names.len(),
            "variants that never ran: {:?}",
            names
                .iter()
                .filter(|n| !ran.contains(*n))
                .collect::<Vec<_>>()
        );
    }

    #[derive(Clone, Copy, PartialEq, Debug)]
    enum Absorb {
        None,
        Concat,
        Transforms,
    }

    /// A fused decoder input (`graph::passes::fuse_conv_input`) against the same graph with the
    /// fusion blocked (the concat also a graph output, so every node runs as its own).
    struct FusedCase {
        n: usize,
        /// Channels of the plain source and of the transformed one.
        c: [usize; 2],
        /// The conv's (virtual) input size, and the transformed source's stored size.
        hw: [usize; 2],
        src: [usize; 2],
        /// upsample op and attributes; whether it takes the skip as `like`.
        up: (&'static str, serde_json::Value, bool),
        /// Pad the upsampled map to the skip's size (`like`), if set.
        pad: bool,
        /// The transformed source comes first in the concat.
        first: bool,
        o: usize,
        k: usize,
    }

    /// The case's graph: `Absorb::None` with the fusion blocked, `Concat` as loaded (the pass
    /// absorbs the concat), `Transforms` with the upsample and pad absorbed too.
    fn fused_graph(fc: &FusedCase, fuse: Absorb) -> Graph {
        let sym = |n: &str| ValueInfo {
            name: n.into(),
            dtype: "f32".into(),
            shape: (0..4).map(|i| Dim::Sym(format!("{n}{i}"))).collect(),
        };
        let node = |name: &str, op: &str, inputs: Vec<&str>, attrs: serde_json::Value| NodeSpec {
            name: name.into(),
            op: op.into(),
            inputs: inputs.into_iter().map(String::from).collect(),
            outputs: vec![name.into()],
            attrs: attrs.as_object().cloned().unwrap_or_default(),
            params: Default::default(),
        };
        let (up_op, up_attrs, up_like) = &fc.up;
        let mut up_in = vec!["x"];
        if *up_like {
            up_in.push("skip");
        }
        let mut nodes = vec![node("up", up_op, up_in, up_attrs.clone())];
        let mut t = "up";
        if fc.pad {
            nodes.push(node("pad", "pad", vec!["up", "skip"], json!({})));
            t = "pad";
        }
        let cat_in = if fc.first {
            vec![t, "skip"]
        } else {
            vec!["skip", t]
        };
        nodes.push(node("cat", "concat", cat_in, json!({})));
        let mut conv = node(
            "conv",
            "conv2d",
            vec!["cat"],
            json!({"padding": [fc.k / 2, fc.k / 2], "activation": "relu"}),
        );
        conv.params = [
            ("weight".to_string(), "w".to_string()),
            ("bias".to_string(), "b".to_string()),
        ]
        .into();
        nodes.push(conv);
        let mut outputs = vec![sym("conv")];
        if fuse == Absorb::None {
            outputs.push(sym("cat"));
        }
        let mut rng = Rng::new(7);
        let ct = fc.c[0] + fc.c[1];
        let taps = ct * fc.k * fc.k;
        let bound = 1.0 / (taps as f32).sqrt();
        let mut g = Graph {
            provenance: serde_json::Value::Null,
            inputs: vec![sym("skip"), sym("x")],
            outputs,
            nodes,
            params: [
                (
                    "w".to_string(),
                    ParamTensor {
                        shape: vec![fc.o, ct, fc.k, fc.k],
                        data: rng.vec(fc.o * taps, -bound, bound),
                    },
                ),
                (
                    "b".to_string(),
                    ParamTensor {
                        shape: vec![fc.o],
                        data: rng.vec(fc.o, -0.5, 0.5),
                    },
                ),
            ]
            .into(),
        };
        g.validate_and_sort().unwrap();
        if fuse == Absorb::Transforms {
            // Model::from_graph absorbs the concat only.
            passes::fuse_conv_input(&mut g, passes::Absorb::Transforms).unwrap();
        }
        g
    }

    fn fused_cases() -> Vec<FusedCase> {
        let bl = |ac: bool| {
            (
                "upsample_bilinear",
                json!({"align_corners": ac, "scale": [2, 2]}),
                false,
            )
        };
        let like_bl = |ac: bool| ("upsample_bilinear", json!({"align_corners": ac}), true);
        let nn_like = ("upsample_nearest", json!({}), true);
        let nn_scale = ("upsample_nearest", json!({"scale": [2, 2]}), false);
        let fc = |n, c, hw, src, up, pad, first, o, k| FusedCase {
            n,
            c,
            hw,
            src,
            up,
            pad,
            first,
            o,
            k,
        };
        vec![
            // NCNN-conf's UNet step, W a multiple of 4 (the vec4 kernels read the skip).
            fc(1, [8, 8], [12, 16], [6, 8], bl(true), true, false, 8, 3),
            // Real pads (odd sizes: the extra row and column at the bottom/right), batch 2,
            // channels not multiples of 4, odd W.
            fc(2, [5, 3], [13, 19], [5, 8], bl(true), true, false, 7, 3),
            fc(2, [3, 6], [11, 23], [4, 10], bl(false), true, true, 9, 3),
            // Bilinear to the skip's size (no pad), both corner rules.
            fc(
                1,
                [4, 5],
                [9, 14],
                [4, 5],
                like_bl(true),
                false,
                false,
                6,
                3,
            ),
            fc(
                2,
                [7, 2],
                [10, 17],
                [3, 6],
                like_bl(false),
                false,
                true,
                5,
                1,
            ),
            // NCNN's decoders: nearest to the skip's size, either order.
            fc(
                2,
                [2, 2],
                [11, 29],
                [5, 14],
                nn_like.clone(),
                false,
                false,
                2,
                3,
            ),
            fc(1, [2, 2], [12, 32], [6, 16], nn_like, false, true, 2, 3),
            fc(2, [6, 5], [14, 23], [6, 10], nn_scale, true, false, 12, 5),
        ]
    }

    /// The fused conv equals the unfused graph within float rounding (the channel sum split
    /// between the sources is the only change of order), for every kernel variant the tuner
    /// may pick; and the pass fired: one node, no concat, upsample or pad left.
    #[test]
    fn conv2d_fused_input_matches_unfused_graph() {
        let mut rng = Rng::fresh("conv2d_fused_input_matches_unfused_graph");
        let variants = [
            None,
            Some("o8p8r2"),
            Some("o8p4r1"),
            Some("o4p8r2"),
            Some("o4p8r1"),
            Some("wino4"),
            Some("wino2"),
        ];
        let mut ran = std::collections::BTreeSet::new();
        for v in variants {
            let ctx = match v {
                None => testing::gpu(),
                Some(_) => testing::forcing(v),
            };
            for (i, fc) in fused_cases().into_iter().enumerate() {
                // Forced variants on three cases (W a multiple of 4 and not, bilinear with real
                // pads, nearest first), for test time; the default on all.
                if v.is_some() && ![0, 2, 6].contains(&i) {
                    continue;
                }
                let [h, w] = fc.hw;
                let skip = Tensor::new(
                    vec![fc.n, fc.c[0], h, w],
                    rng.vec(fc.n * fc.c[0] * h * w, -1.0, 1.0),
                )
                .unwrap();
                let x = Tensor::new(
                    vec![fc.n, fc.c[1], fc.src[0], fc.src[1]],
                    rng.vec(fc.n * fc.c[1] * fc.src[0] * fc.src[1], -1.0, 1.0),
                )
                .unwrap();
                let label = format!(
                    "{v:?} N{} C{:?} {:?} from {:?} {} {} pad {} first {} k{}",
                    fc.n, fc.c, fc.hw, fc.src, fc.up.0, fc.up.1, fc.pad, fc.first, fc.k
                );
                let inputs = [skip, x];
                let (plain, _) =
                    testing::run_graph_on(&ctx, fused_graph(&fc, Absorb::None), &inputs)
                        .unwrap_or_else(|e| panic!("{label} (unfused): {e}"));
                for fuse in [Absorb::Concat, Absorb::Transforms] {
                    let label = format!("{label} {fuse:?}");
                    let model = Model::from_graph(&ctx, fused_graph(&fc, fuse), "fused").unwrap();
                    let ops: Vec<&str> = model.nodes.iter().map(|n| n.op_name.as_str()).collect();
                    let want: &[&str] = match (fuse, fc.pad) {
                        (Absorb::Concat, true) => &[fc.up.0, "pad", "conv2d"],
                        (Absorb::Concat, false) => &[fc.up.0, "conv2d"],
                        _ => &["conv2d"],
                    };
                    assert_eq!(ops, want, "{label}: the pass did not fire as it should");
                    let (fused, ran_variants) =
                        testing::run_graph_on(&ctx, fused_graph(&fc, fuse), &inputs)
                            .unwrap_or_else(|e| panic!("{label}: {e}"));
                    // Winograd's transforms scale the rounding of the reordered sum (1.01e-6
                    // seen on one seed), so its bound is looser; a wiring fault is O(1) either way.
                    let tol = match v {
                        Some(name) if name.starts_with("wino") => 1e-5,
                        _ => 1e-6,
                    };
                    assert_close(&label, &fused[0], &plain[0], tol);
                    if let Some(name) = v {
                        if ran_variants.iter().any(|(_, r)| r == name) {
                            ran.insert(name);
                        }
                    }
                }
            }
        }
        assert_eq!(
            ran.len(),
            variants.len() - 1,
            "variants that never ran: {ran:?}"
        );
    }

    /// Kernel sizes 1 to 7 and channel counts 1 to 33 both ways, batch 2, with and without bias.
    #[test]
    fn conv2d_matches_reference() {
        let mut rng = Rng::fresh("conv2d_matches_reference");
        let mut cases = Vec::new();
        for (k, p) in [(1, 0), (3, 1), (5, 2), (7, 3)] {
            let mut cs = case(1, 5, 13, 31, 7, k);
            cs.padding = [p, p];
            cases.push(cs);
        }
        for (c, o) in [(1, 33), (33, 1), (3, 13), (13, 5), (7, 3), (1, 1)] {
            let mut cs = case(2, c, 7, 13, o, 3);
            cs.padding = [1, 1];
            cs.bias = c != 13 && c != 1;
            cases.push(cs);
        }
        check_all("conv2d_matches_reference", &cases, &mut rng);
    }

    /// Padding 0 to 3 (each start offset within the vec4 loads) and asymmetric, stride 2,
    /// dilation 2, mixed per-axis strides and dilations.
    #[test]
    fn conv2d_strided_dilated_padded_match_reference() {
        let mut rng = Rng::fresh("conv2d_strided_dilated_padded_match_reference");
        let mut cases = Vec::new();
        for p in [[0, 0], [1, 2], [2, 1], [3, 3]] {
            let mut cs = case(1, 3, 9, 13, 5, 3);
            cs.padding = p;
            cases.push(cs);
        }
        let mut cs = case(1, 3, 13, 31, 13, 3);
        cs.stride = [2, 2];
        cs.padding = [1, 1];
        cases.push(cs.clone());
        cs.padding = [0, 0];
        cs.k = [5, 5];
        cases.push(cs);
        let mut cs = case(1, 5, 13, 31, 7, 3);
        cs.dilation = [2, 2];
        cs.padding = [2, 2];
        cases.push(cs.clone());
        cs.dilation = [1, 2];
        cs.padding = [1, 2];
        cases.push(cs.clone());
        cs.k = [3, 5];
        cs.stride = [1, 2];
        cs.padding = [0, 3];
        cases.push(cs.clone());
        cs.stride = [2, 1];
        cs.dilation = [2, 1];
        cs.padding = [2, 1];
        cases.push(cs);
        check_all(
            "conv2d_strided_dilated_padded_match_reference",
            &cases,
            &mut rng,
        );
    }

    /// Groups 2 (several channel tiles per group) and depthwise; 1x1 inputs, outputs narrower
    /// than the pixel tile, single rows; windows too wide for the register span.
    #[test]
    fn conv2d_groups_and_odd_shapes_match_reference() {
        let mut rng = Rng::fresh("conv2d_groups_and_odd_shapes_match_reference");
        let mut cases = Vec::new();
        let mut cs = case(2, 6, 13, 7, 20, 3);
        cs.groups = 2;
        cs.padding = [1, 1];
        cases.push(cs.clone());
        cs.c = 13;
        cs.o = 13;
        cs.groups = 13;
        cases.push(cs.clone());
        cs.o = 26;
        cs.bias = false;
        cases.push(cs);
        let mut cs = case(1, 3, 1, 1, 5, 1);
        cases.push(cs.clone());
        cs.k = [3, 3];
        cs.padding = [1, 1];
        cases.push(cs.clone());
        cs.h = 1;
        cs.w = 31;
        cases.push(cs.clone());
        cs.h = 7;
        cs.w = 5;
        cs.padding = [0, 0];
        cases.push(cs);
        let mut cs = case(1, 3, 13, 31, 5, 3);
        cs.dilation = [3, 11];
        cs.padding = [3, 11];
        cases.push(cs.clone());
        cs.k = [9, 9];
        cs.dilation = [1, 1];
        cs.padding = [4, 4];
        cases.push(cs.clone());
        // Fewer pixels per invocation for a strided wide window; a dilation too wide for any.
        cs.k = [3, 7];
        cs.stride = [1, 4];
        cs.padding = [1, 3];
        cases.push(cs.clone());
        cs.k = [3, 3];
        cs.stride = [1, 1];
        cs.dilation = [1, 16];
        cs.padding = [1, 16];
        cases.push(cs);
        check_all(
            "conv2d_groups_and_odd_shapes_match_reference",
            &cases,
            &mut rng,
        );
    }

    #[test]
    fn conv2d_activations_match_reference() {
        let mut rng = Rng::fresh("conv2d_activations_match_reference");
        let mut worst = 0f64;
        for (act, beta, threshold) in [
            ("relu", 1.0, 20.0),
            ("sigmoid", 1.0, 20.0),
            ("softplus", 1.0, 2.0),
            ("softplus", 10.0, 20.0),
        ] {
            let mut cs = case(2, 5, 7, 13, 9, 3);
            cs.padding = [1, 1];
            cs.act = act;
            cs.beta = beta;
            cs.threshold = threshold;
            // Inputs large enough that beta * y falls on both sides of the threshold.
            let (mut above, mut below) = (0, 0);
            worst = worst.max(check_with(&cs, &mut rng, 6.0, 1e-5, &mut |want| {
                for &y in &want.data {
                    if y as f64 * beta > cs.threshold {
                        above += 1;
                    } else {
                        below += 1;
                    }
                }
            }));
            if act == "softplus" {
                assert!(above > 0 && below > 0, "softplus beta {beta}: {above} outputs above the threshold {threshold}, {below} below");
            }
        }
        eprintln!("conv2d_activations_match_reference: worst relative L2 error {worst:.2e}");
    }

    /// Layer sizes of the NCNN-conf UNet (32 and 64 channels), and weights too large for one
    /// uniform chunk: several channel-tile chunks, and input channels split over chunks.
    #[test]
    fn conv2d_large_channels_match_reference() {
        let mut rng = Rng::fresh("conv2d_large_channels_match_reference");
        let mut worst = 0f64;
        for (c, o, groups) in [(32, 32, 1), (64, 40, 1), (240, 8, 1), (300, 20, 2)] {
            let mut cs = case(1, c, 9, 20, o, 3);
            cs.padding = [1, 1];
            cs.groups = groups;
            cs.act = "relu";
            worst = worst.max(check(&cs, &mut rng, 1e-5));
        }
        eprintln!("conv2d_large_channels_match_reference: worst relative L2 error {worst:.2e}");
    }

    /// Long sums that cancel: 64 input channels whose contributions are large, positive for the
    /// first half and negative for the second, ending near 0 (as with BatchNorm folded in). One
    /// running f32 sum over all 576 taps rounds every product against a total that climbs to
    /// hundreds; summing each channel's taps apart keeps the error about 3x lower.
    #[test]
    fn conv2d_cancelling_channel_sums_stay_precise() {
        let mut rng = Rng::fresh("conv2d_cancelling_channel_sums_stay_precise");
        let (c, o) = (64, 8);
        for w in [32, 30] {
            let mut cs = case(1, c, 12, w, o, 3);
            cs.padding = [1, 1];
            cs.bias = false;
            let mut wt = ParamTensor {
                shape: vec![o, c, 3, 3],
                data: rng.vec(o * c * 9, 0.5, 1.0),
            };
            for (i, v) in wt.data.iter_mut().enumerate() {
                if (i / 9) % c >= c / 2 {
                    *v = -*v;
                }
            }
            let x = Tensor::new(vec![1, c, 12, w], rng.vec(c * 12 * w, 0.5, 1.5)).unwrap();
            let got = run_op(
                "conv2d",
                attrs_of(&cs),
                &[("weight", wt.clone())],
                std::slice::from_ref(&x),
                1,
            )
            .unwrap();
            let want = reference(&cs, &x, &wt, None);
            // The rms error in units of f32::EPSILON x the mean sum of the products' magnitudes
            // (x > 0): about 0.5 summing per channel, 1.4 with one running sum.
            let wabs = ParamTensor {
                shape: wt.shape.clone(),
                data: wt.data.iter().map(|v| v.abs()).collect(),
            };
            let mags = reference(&cs, &x, &wabs, None);
            let n = want.data.len() as f64;
            let rms = (got[0]
                .data
                .iter()
                .zip(&want.data)
                .map(|(&g, &r)| (g as f64 - r as f64).powi(2))
                .sum::<f64>()
                / n)
                .sqrt();
            let unit = mags.data.iter().map(|&v| v as f64).sum::<f64>() / n * f32::EPSILON as f64;
            eprintln!("conv2d_cancelling_channel_sums_stay_precise W {w}: rms error {rms:.3e} = {:.2} units", rms / unit);
            assert!(
                rms / unit < 0.8,
                "W {w}: rms error {rms:.3e} is {:.2} x eps x mean sum |w x| (want < 0.8)",
                rms / unit
            );
        }
    }

    #[test]
    fn conv2d_rejects_wrong_weight_shape() {
        let mut rng = Rng::fresh("conv2d_rejects_wrong_weight_shape");
        let x = Tensor::new(vec![1, 4, 5, 5], rng.vec(100, -1.0, 1.0)).unwrap();
        // Input channels do not match the weight's.
        let w = ParamTensor {
            shape: vec![2, 3, 3, 3],
            data: vec![0.1; 54],
        };
        let e = run_op(
            "conv2d",
            json!({}),
            &[("weight", w)],
            std::slice::from_ref(&x),
            1,
        )
        .expect_err("channel mismatch accepted");
        assert!(e.to_string().contains("weight"), "{e}");
        // Not 4-D.
        let w = ParamTensor {
            shape: vec![2, 4, 3],
            data: vec![0.1; 24],
        };
        let e = run_op(
            "conv2d",
            json!({}),
            &[("weight", w)],
            std::slice::from_ref(&x),
            1,
        )
        .expect_err("3-D weight accepted");
        assert!(e.to_string().contains("weight"), "{e}");
        // Bias of the wrong length.
        let w = ParamTensor {
            shape: vec![2, 4, 3, 3],
            data: vec![0.1; 72],
        };
        let b = ParamTensor {
            shape: vec![3],
            data: vec![0.0; 3],
        };
        let e = run_op(
            "conv2d",
            json!({}),
            &[("weight", w.clone()), ("bias", b)],
            std::slice::from_ref(&x),
            1,
        )
        .expect_err("bad bias accepted");
        assert!(e.to_string().contains("bias"), "{e}");
        // Window larger than the padded input.
        let x = Tensor::new(vec![1, 4, 2, 5], rng.vec(40, -1.0, 1.0)).unwrap();
        let e = run_op(
            "conv2d",
            json!({}),
            &[("weight", w.clone())],
            std::slice::from_ref(&x),
            1,
        )
        .expect_err("window larger than input accepted");
        assert!(e.to_string().contains("window"), "{e}");
        // Input not 4-D.
        let mut g = testing::one_node_graph("conv2d", 1, 1, json!({}), &[("weight", w)]);
        g.inputs[0].shape.truncate(3);
        let x3 = Tensor::new(vec![4, 5, 5], rng.vec(100, -1.0, 1.0)).unwrap();
        let e = testing::run_graph(g, &[x3]).expect_err("3-D input accepted");
        assert!(e.to_string().contains("4-D"), "{e}");
    }

    #[test]
    fn gated_conv2d_refuses_what_it_cannot_run() {
        let mut rng = Rng::fresh("gated_conv2d_refuses_what_it_cannot_run");
        let weight = |o: usize, c: usize, k: usize| ParamTensor {
            shape: vec![o, c, k, k],
            data: vec![0.01; o * c * k * k],
        };
        let run = |op: &str, attrs: serde_json::Value, w: ParamTensor, c: usize| {
            let x = Tensor::new(vec![1, c, 5, 6], vec![0.5; c * 30]).unwrap();
            run_op(op, attrs, &[("weight", w)], &[x], 1)
        };
        // Features and gates: an even number of weight channels.
        let e = run("gated_conv2d", json!({}), weight(5, 3, 3), 3)
            .unwrap_err()
            .to_string();
        assert!(e.contains("5 output channels") && e.contains("even"), "{e}");
        // All input channels in one weight chunk: 228 x 3x3 is one too many.
        let e = run(
            "gated_conv2d",
            json!({"padding": [1, 1]}),
            weight(2, 228, 3),
            228,
        )
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("228 input channels") && e.contains("at most 2048"),
            "{e}"
        );
        run(
            "gated_conv2d",
            json!({"padding": [1, 1]}),
            weight(2, 227, 3),
            227,
        )
        .unwrap();
        // Attributes: conv2d's groups and softplus are not gated_conv2d's; scale is the deconv's.
        for (op, attrs, what) in [
            ("gated_conv2d", json!({"groups": 2}), "groups"),
            (
                "gated_conv2d",
                json!({"activation": "softplus"}),
                "activation",
            ),
            ("gated_conv2d", json!({"scale": 2}), "scale"),
            ("gated_deconv2d", json!({"scale": 0}), "scale"),
        ] {
            let e = run(op, attrs, weight(4, 3, 3), 3).unwrap_err().to_string();
            assert!(e.contains(what), "{op} {what}: {e}");
        }
        // The deconvolution's output is the gated convolution's over the upsampled size.
        let x = Tensor::new(vec![2, 3, 5, 6], rng.vec(180, -1.0, 1.0)).unwrap();
        let y = run_op(
            "gated_deconv2d",
            json!({"padding": [1, 1], "scale": 3}),
            &[("weight", weight(4, 3, 3))],
            &[x],
            1,
        )
        .unwrap();
        assert_eq!(y[0].shape, vec![2, 2, 15, 18]);
    }

    #[test]
    fn conv2d_rejects_bad_attributes() {
        let x = Tensor::new(vec![1, 4, 5, 5], vec![0.5; 100]).unwrap();
        let w = ParamTensor {
            shape: vec![2, 4, 3, 3],
            data: vec![0.1; 72],
        };
        let e = run_op(
            "conv2d",
            json!({"kernel_size": [3, 3]}),
            &[("weight", w.clone())],
            std::slice::from_ref(&x),
            1,
        )
        .expect_err("unknown attribute accepted");
        assert!(e.to_string().contains("kernel_size"), "{e}");
        let e = run_op(
            "conv2d",
            json!({"activation": "tanh"}),
            &[("weight", w.clone())],
            std::slice::from_ref(&x),
            1,
        )
        .expect_err("unknown activation accepted");
        assert!(e.to_string().contains("activation"), "{e}");
        let e = run_op(
            "conv2d",
            json!({"stride": [0, 1]}),
            &[("weight", w.clone())],
            std::slice::from_ref(&x),
            1,
        )
        .expect_err("stride 0 accepted");
        assert!(e.to_string().contains("stride"), "{e}");
        // Groups not dividing the output channels (3 of 2) or the input channels (4 of 3).
        let e = run_op(
            "conv2d",
            json!({"groups": 3}),
            &[(
                "weight",
                ParamTensor {
                    shape: vec![2, 1, 3, 3],
                    data: vec![0.1; 18],
                },
            )],
            std::slice::from_ref(&x),
            1,
        )
        .expect_err("groups not dividing O accepted");
        assert!(e.to_string().contains("groups"), "{e}");
        let e = run_op(
            "conv2d",
            json!({"groups": 3}),
            &[(
                "weight",
                ParamTensor {
                    shape: vec![3, 1, 3, 3],
                    data: vec![0.1; 27],
                },
            )],
            std::slice::from_ref(&x),
            1,
        )
        .expect_err("groups not dividing C accepted");
        assert!(e.to_string().contains("groups"), "{e}");
        let e = run_op(
            "conv2d",
            json!({"groups": 0}),
            &[("weight", w.clone())],
            std::slice::from_ref(&x),
            1,
        )
        .expect_err("groups 0 accepted");
        assert!(e.to_string().contains("groups"), "{e}");
        let e = run_op(
            "conv2d",
            json!({}),
            &[("weight", w.clone()), ("scale", w.clone())],
            std::slice::from_ref(&x),
            1,
        )
        .expect_err("unknown param accepted");
        assert!(e.to_string().contains("scale"), "{e}");
    }

    /// `conv2d -> batch_norm -> relu`, built by hand, folds into one node and matches the
    /// reference computed from the unfolded parameters.
    #[test]
    fn conv2d_batch_norm_relu_folds_and_matches_reference() {
        let mut rng = Rng::fresh("conv2d_batch_norm_relu_folds_and_matches_reference");
        let mut cs = case(2, 5, 9, 13, 7, 3);
        cs.padding = [1, 1];
        let (w, b) = params_of(&cs, &mut rng);
        let b = b.unwrap();
        let o = cs.o;
        let p = |rng: &mut Rng, lo, hi| ParamTensor {
            shape: vec![o],
            data: rng.vec(o, lo, hi),
        };
        let (gamma, beta, mean, var) = (
            p(&mut rng, 0.5, 2.0),
            p(&mut rng, -1.0, 1.0),
            p(&mut rng, -1.0, 1.0),
            p(&mut rng, 0.1, 3.0),
        );
        let sym = |s: &str| Dim::Sym(s.into());
        let vi = |name: &str| ValueInfo {
            name: name.into(),
            dtype: "f32".into(),
            shape: vec![
                sym("N"),
                sym(&format!("{name}_c")),
                sym(&format!("{name}_h")),
                sym(&format!("{name}_w")),
            ],
        };
        let node = |name: &str,
                    op: &str,
                    i: &str,
                    o: &str,
                    attrs: serde_json::Value,
                    params: &[(&str, &str)]| NodeSpec {
            name: name.into(),
            op: op.into(),
            inputs: vec![i.into()],
            outputs: vec![o.into()],
            attrs: attrs.as_object().cloned().unwrap_or_default(),
            params: params
                .iter()
                .map(|(r, t)| (r.to_string(), t.to_string()))
                .collect(),
        };
        let graph = Graph {
            provenance: serde_json::Value::Null,
            inputs: vec![vi("x")],
            outputs: vec![vi("y")],
            nodes: vec![
                node(
                    "conv",
                    "conv2d",
                    "x",
                    "t0",
                    json!({"padding": [1, 1]}),
                    &[("weight", "conv.w"), ("bias", "conv.b")],
                ),
                node(
                    "bn",
                    "batch_norm",
                    "t0",
                    "t1",
                    json!({}),
                    &[
                        ("weight", "bn.g"),
                        ("bias", "bn.b"),
                        ("running_mean", "bn.m"),
                        ("running_var", "bn.v"),
                    ],
                ),
                node("act", "relu", "t1", "y", json!({}), &[]),
            ],
            params: [
                ("conv.w", w.clone()),
                ("conv.b", b.clone()),
                ("bn.g", gamma.clone()),
                ("bn.b", beta.clone()),
                ("bn.m", mean.clone()),
                ("bn.v", var.clone()),
            ]
            .into_iter()
            .map(|(n, t)| (n.to_string(), t))
            .collect(),
        };
        let model = Model::from_graph(&testing::gpu(), graph.clone(), "t").unwrap();
        assert_eq!(
            model.nodes.len(),
            1,
            "conv2d -> batch_norm -> relu should fold into one node"
        );
        assert_eq!(model.nodes[0].op_name, "conv2d");

        let x = Tensor::new(
            vec![cs.n, cs.c, cs.h, cs.w],
            rng.vec(cs.n * cs.c * cs.h * cs.w, -1.0, 1.0),
        )
        .unwrap();
        let got = testing::run_graph(graph, std::slice::from_ref(&x)).unwrap();
        let mut want = reference(&cs, &x, &w, Some(&b));
        let plane = want.shape[2] * want.shape[3];
        for (i, v) in want.data.iter_mut().enumerate() {
            let ch = (i / plane) % o;
            let s = gamma.data[ch] as f64 / (var.data[ch] as f64 + 1e-5).sqrt();
            *v = ((*v as f64 - mean.data[ch] as f64) * s + beta.data[ch] as f64).max(0.0) as f32;
        }
        assert_close("conv2d -> batch_norm -> relu", &got[0], &want, 1e-5);
    }

    #[test]
    fn conv2d_flops() {
        let x = Tensor::new(vec![2, 4, 5, 5], vec![0.5; 200]).unwrap();
        let w = ParamTensor {
            shape: vec![6, 2, 3, 3],
            data: vec![0.1; 108],
        };
        let g = testing::one_node_graph(
            "conv2d",
            1,
            1,
            json!({"groups": 2, "padding": [1, 1]}),
            &[("weight", w)],
        );
        let model = Model::from_graph(&testing::gpu(), g, "t").unwrap();
        let f = model.flops(&[("in0".into(), x.shape.clone())]).unwrap();
        assert_eq!(f, 2 * 2 * 6 * 25 * 2 * 9);
    }
}
