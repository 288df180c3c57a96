//! `conv_transpose2d` (`shaders/conv_transpose.wgsl`): transposed convolution (PyTorch's
//! `conv_transpose2d`) with any kernel size, stride, padding, output padding, dilation and groups,
//! optional bias and conv2d's fused activation epilogue (`batch_norm` and activations that follow
//! are folded in at load by `graph::passes`).
//!
//! Gather form, split by output phase: whether tap `k` reaches output `o` along an axis depends
//! only on `o mod stride`, so each phase `(oy mod sh, ox mod sw)` is its own dispatch, a stride-1
//! correlation over the input with the taps of that phase only (compacted and reordered here, at
//! load, into the chunk layout of `ops::conv`: 64 KiB uniform buffers, the OT weights of a channel
//! tile at one (ci, tap) contiguous). No lane spends work on a tap that does not divide, and
//! consecutive outputs of a phase read consecutive input columns, so each loaded input span
//! serves every tap and pixel of the register tile (OT = 8, or 4 for groups of at most 4 output
//! channels, x PT = 8 consecutive phase columns).
//!
//! Kernels per phase: `conv_transpose2d_r2_f32` (two phase rows per invocation, sharing their input
//! rows: at most 3 taps along H at input spacing 1, e.g. k5 s2 and k3 s1), `conv_transpose2d_f32`
//! (one row; both take the phase's taps along W unrolled, at most 7, and the span in registers)
//! and `conv_transpose2d_direct_f32` (any window).

use super::conv::Chunk;
use super::kernel::uniform_struct;
use super::{nchw, Bind, BuildCtx, KernelDef, Op, Shape, Step, Uniform, UniformDecl};
use crate::device::tune::source_hash;
use crate::device::{Context, Kernel};
use crate::error::{Error, Result};
use crate::graph::ParamTensor;
use std::sync::Arc;

const FAMILY: &str = "conv_transpose";
// The shared activation functions first (shaders/activation.wgsl).
const WGSL: &str = concat!(
    include_str!("../../shaders/activation.wgsl"),
    include_str!("../../shaders/conv_transpose.wgsl")
);

/// Invocations per workgroup (the shader's `WG_SIZE`).
const WG: u32 = 64;
/// Span elements an invocation holds in registers (`XS_MAX` in the shader).
const XS_MAX: usize = 32;
/// Taps along W the register kernels unroll (`row_taps` in the shader).
const NW_MAX: usize = 7;
/// Taps along H `conv_transpose2d_r2_f32` unrolls (its 2 rows read at most 4 input rows).
const NH_R2_MAX: usize = 3;
/// vec4s in one uniform-buffer weight chunk (64 KiB, the shader's `cw` array).
const CHUNK_VEC4: usize = 4096;

uniform_struct! {
    struct ConvTParams {
        c: u32,
        h: u32,
        w: u32,
        hout: u32,
        wout: u32,
        cg: u32,
        og: u32,
        o: u32,
        tpg: u32,
        qh: u32,
        qw: u32,
        xtiles: u32,
        ntiles: u32,
        zsplit: u32,
        ph: u32,
        pw: u32,
        off_h: i32,
        off_w: i32,
        nh: u32,
        nw: u32,
        ct0: u32,
        ci0: u32,
        cic: u32,
        flags: u32,
        beta: f32,
        threshold: f32,
        pad0: u32,
        pad1: u32,
    }
}

/// The two kernels share their bindings: the uniform, x, a weight chunk, the bias, y.
const fn conv_t_kernel(entry: &'static str) -> KernelDef {
    KernelDef {
        family: FAMILY,
        wgsl: WGSL,
        entry,
        uniform: UniformDecl::of::<ConvTParams>(),
        bindings: 5,
        workgroup_size: WG,
    }
}

static CONV_T_R2: KernelDef = conv_t_kernel("conv_transpose2d_r2_f32");
static CONV_T: KernelDef = conv_t_kernel("conv_transpose2d_f32");
static CONV_T_DIRECT: KernelDef = conv_t_kernel("conv_transpose2d_direct_f32");

pub(crate) static KERNELS: &[&KernelDef] = &[&CONV_T_R2, &CONV_T, &CONV_T_DIRECT];

/// The taps of one output phase along one axis: output `q·s + a` reads input `q + off + j·step`
/// with kernel index `taps[j]`.
#[derive(Clone, Debug, PartialEq)]
struct AxisPhase {
    off: i64,
    taps: Vec<usize>,
}

/// The phases `a = 0 .. s` of one axis of kernel size `k`, padding `p`, dilation `d`: tap `kk`
/// reaches output `o` when `o + p − kk·d` is a multiple of `s`, from input `(o + p − kk·d) / s`.
/// Listed by descending `kk`, consecutive taps are `s / gcd(s, d)` kernel indices and
/// `d / gcd(s, d)` input indices apart.
fn axis_phases(k: usize, s: usize, p: usize, d: usize) -> Vec<AxisPhase> {
    (0..s)
        .map(|a| {
            let rel = |kk: usize| a as i64 + p as i64 - (kk * d) as i64;
            let taps: Vec<usize> = (0..k)
                .rev()
                .filter(|&kk| rel(kk).rem_euclid(s as i64) == 0)
                .collect();
            let off = taps.first().map_or(0, |&kk| rel(kk).div_euclid(s as i64));
            AxisPhase { off, taps }
        })
        .collect()
}

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

/// One output phase: output rows `q·sh + a[0]`, columns `q·sw + a[1]`.
struct Phase {
    a: [usize; 2],
    off: [i64; 2],
    /// Taps along H and W.
    n: [usize; 2],
    kernel: Arc<Kernel>,
    /// Phase rows per invocation.
    rt: usize,
    chunks: Vec<Chunk>,
}

struct ConvTranspose2d {
    phases: Vec<Phase>,
    bias: Arc<wgpu::Buffer>,
    /// Input channels (all groups), weight dim 0.
    in_channels: usize,
    out_channels: usize,
    groups: usize,
    k: [usize; 2],
    stride: [usize; 2],
    padding: [usize; 2],
    output_padding: [usize; 2],
    dilation: [usize; 2],
    /// Output channels (4 · OV) and phase columns per invocation.
    ot: usize,
    pt: usize,
    beta: f32,
    threshold: f32,
    /// The deep-layer kernel (ops::conv_deep: many weights, few pixels), the default at small
    /// outputs and offered to the tuner; weights laid out on first use.
    deep: Option<super::conv_deep::ConvDeep>,
}

/// The tuner's name of the phase kernels above (the default where `deep` is not).
const TILED: &str = "tiled";

/// `conv_transpose2d`: x `[N, C, H, W]`, weight `[C, O/groups, kh, kw]`, optional bias `[O]`.
pub fn build_conv_transpose2d(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=1, 1)?;
    ctx.expect_params(&["weight"], &["bias"])?;
    let attrs = ctx.attrs();
    let stride = attrs.pair("stride", 1, 1)?;
    let padding = attrs.pair("padding", 0, 0)?;
    let output_padding = attrs.pair("output_padding", 0, 0)?;
    let dilation = attrs.pair("dilation", 1, 1)?;
    let groups = attrs.usize("groups", 1)?;
    let activation = attrs.choice(
        "activation",
        &["none", "relu", "sigmoid", "softplus"],
        "none",
    )?;
    let beta = attrs.f32("softplus_beta", 1.0)?;
    let threshold = attrs.f32("softplus_threshold", 20.0)?;
    attrs.finish("conv_transpose2d")?;
    if groups == 0 {
        return Err(ctx.err("attribute 'groups' must be at least 1"));
    }
    if activation == "softplus" && beta == 0.0 {
        return Err(ctx.err("softplus_beta must not be 0"));
    }
    for (axis, name) in ["H", "W"].iter().enumerate() {
        let limit = stride[axis].max(dilation[axis]);
        if output_padding[axis] >= limit {
            return Err(ctx.err(format!(
                "attribute 'output_padding' {output_padding:?} must be smaller than \
                 max(stride, dilation) = {limit} along {name} (PyTorch's rule)"
            )));
        }
    }

    let w = ctx
        .param_shaped("weight", &[None, None, None, None])?
        .ok_or_else(|| ctx.err("missing parameter 'weight'"))?;
    let [c, og, kh, kw] = [w.shape[0], w.shape[1], w.shape[2], w.shape[3]];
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
            format!("conv_transpose2d: parameter 'weight' {msg}"),
        )
    };
    if c == 0 || og == 0 || kh == 0 || kw == 0 {
        return Err(weight_err(format!(
            "has shape {:?}; every dim must be at least 1",
            w.shape
        )));
    }
    if c % groups != 0 {
        return Err(weight_err(format!(
            "has {c} input channels (dim 0 of [C_in, C_out/groups, kh, kw]), not divisible by \
             groups = {groups}"
        )));
    }
    let o = og * groups;
    let bias = ctx.param_shaped("bias", &[Some(o)])?;
    let cg = c / groups;

    let rows = axis_phases(kh, stride[0], padding[0], dilation[0]);
    let cols = axis_phases(kw, stride[1], padding[1], dilation[1]);
    let step = [
        dilation[0] / gcd(stride[0], dilation[0]),
        dilation[1] / gcd(stride[1], dilation[1]),
    ];
    let most_taps = |ph: &[AxisPhase]| ph.iter().map(|p| p.taps.len()).max().unwrap_or(0);
    let (nh_max, nw_max) = (most_taps(&rows), most_taps(&cols));

    // Channel tile: 8, or 4 when a group has at most 4 channels (or one input channel of an
    // 8-channel tile's phase taps would not fit a chunk).
    let mut ov = if og <= 4 { 1 } else { 2 };
    if nh_max * nw_max * ov > CHUNK_VEC4 {
        ov = 1;
    }
    if nh_max * nw_max * ov > CHUNK_VEC4 {
        return Err(weight_err(format!(
            "kernel {kh}x{kw} has too many taps per output phase (at most {CHUNK_VEC4})"
        )));
    }
    let ot = 4 * ov;
    let tpg = og.div_ceil(ot);

    // Pixels per invocation: halve until the widest phase's span fits the registers (wide
    // dilations); past that, or with more than NW_MAX taps, the direct kernel.
    let span = |pt: usize| pt + nw_max.saturating_sub(1) * step[1];
    let mut pt = 8;
    while pt > 1 && span(pt) > XS_MAX {
        pt /= 2;
    }
    let registers = nw_max <= NW_MAX && span(pt) <= XS_MAX;
    if !registers {
        pt = 8;
    }

    let act = super::conv::activation_code(activation)
        .ok_or_else(|| ctx.err(format!("no fused activation '{activation}'")))?;
    let limit = ctx.gpu.limits.max_uniform_buffer_binding_size;
    if limit < (CHUNK_VEC4 * 16) as u64 {
        return Err(Error::Limit {
            what: format!("uniform buffer for the weights of '{}'", ctx.node.name),
            needed: (CHUNK_VEC4 * 16) as u64,
            limit,
        });
    }
    let layout = Layout {
        groups,
        cg,
        og,
        tpg,
        ov,
    };
    let mut phases = Vec::new();
    for (a, rp) in rows.iter().enumerate() {
        for (b, cp) in cols.iter().enumerate() {
            let n = [rp.taps.len(), cp.taps.len()];
            let r2 = registers && step[0] == 1 && (1..=NH_R2_MAX).contains(&n[0]);
            let rt = if r2 { 2 } else { 1 };
            let constants = [
                ("NW", n[1].clamp(1, NW_MAX) as f64),
                ("NH", n[0].clamp(1, NH_R2_MAX) as f64),
                ("RT", rt as f64),
                ("DH", step[0] as f64),
                ("DW", step[1] as f64),
                ("SH", stride[0] as f64),
                ("SW", stride[1] as f64),
                ("OV", ov as f64),
                ("PT", pt as f64),
                ("ACT", act as f64),
            ];
            let def = match (r2, registers) {
                (true, _) => &CONV_T_R2,
                (false, true) => &CONV_T,
                (false, false) => &CONV_T_DIRECT,
            };
            phases.push(Phase {
                a: [a, b],
                off: [rp.off, cp.off],
                n,
                kernel: ctx.kernel(def, &constants)?,
                rt,
                chunks: upload_phase_chunks(ctx, w, &layout, &rp.taps, &cp.taps, phases.len())?,
            });
        }
    }

    let mut bt = vec![0f32; groups * tpg * ot];
    if let Some(b) = bias {
        for g in 0..groups {
            for oc in 0..og {
                bt[(g * tpg + oc / ot) * ot + oc % ot] = b.data[g * og + oc];
            }
        }
    }
    // Layers with many weights (ops::conv_deep): its grids are the phases.
    let deep = if groups == 1 && super::conv_deep::worth_it(c * og * kh * kw) {
        use super::conv_deep::{Axis, ConvDeep, Grid};
        let axis = |a: usize, ph: &AxisPhase, s: usize, step: usize| Axis {
            out_step: s,
            out_offset: a,
            in_step: 1,
            first: ph.off,
            tap_step: step as i64,
            taps: ph.taps.clone(),
        };
        // In the phases' order (rows, then columns), as `phases` holds their chunks.
        let mut grids = Vec::new();
        for (a, rp) in rows.iter().enumerate() {
            for (b, cp) in cols.iter().enumerate() {
                grids.push(Grid {
                    rows: axis(a, rp, stride[0], step[0]),
                    cols: axis(b, cp, stride[1], step[1]),
                });
            }
        }
        ConvDeep::new(
            ctx.gpu,
            &ctx.node.name,
            [c, o],
            phases.iter().map(|p| p.chunks.clone()).collect(),
            ov,
            bias,
            grids,
            act,
            beta,
            threshold,
        )
    } else {
        None
    };
    Ok(Box::new(ConvTranspose2d {
        phases,
        bias: ctx.upload("bias", &bt)?,
        in_channels: c,
        out_channels: o,
        groups,
        k: [kh, kw],
        stride,
        padding,
        output_padding,
        dilation,
        ot,
        pt,
        beta,
        threshold,
        deep,
    }))
}

/// How the channels are tiled: `tpg` tiles of `4·ov` output channels per group.
struct Layout {
    groups: usize,
    cg: usize,
    og: usize,
    tpg: usize,
    ov: usize,
}

/// Re-lays the weights `[C, og, kh, kw]` of one phase (kernel rows `ty`, columns `tx`, in tap
/// order) out into 64 KiB uniform chunks: whole channel tiles while they fit, else one tile and a
/// range of its input channels. Within a chunk: `[tile][ci][jy][jx][OT]`, zero past the group's
/// channels. A phase without taps gets one chunk of no input channels (bias only).
fn upload_phase_chunks(
    ctx: &BuildCtx,
    w: &ParamTensor,
    l: &Layout,
    ty: &[usize],
    tx: &[usize],
    phase: usize,
) -> Result<Vec<Chunk>> {
    let [kh, kw] = [w.shape[2], w.shape[3]];
    let (ot, taps) = (4 * l.ov, ty.len() * tx.len());
    let total_tiles = l.groups * l.tpg;
    let per_ci = taps * l.ov;
    let (tiles_per_chunk, cic) = if per_ci == 0 {
        (total_tiles, 0)
    } else if l.cg * per_ci <= CHUNK_VEC4 {
        (CHUNK_VEC4 / (l.cg * per_ci), l.cg)
    } else {
        (1, CHUNK_VEC4 / per_ci)
    };
    // As many chunks as needed, balanced.
    let tiles_per_chunk = total_tiles.div_ceil(total_tiles.div_ceil(tiles_per_chunk));
    let mut chunks = Vec::new();
    for ct0 in (0..total_tiles).step_by(tiles_per_chunk) {
        let tiles = tiles_per_chunk.min(total_tiles - ct0);
        let ci_starts: Vec<usize> = if cic == 0 {
            vec![0]
        } else {
            (0..l.cg).step_by(cic).collect()
        };
        for ci0 in ci_starts {
            let cn = cic.min(l.cg - ci0);
            let mut data = vec![0f32; CHUNK_VEC4 * 4];
            for tl in 0..tiles {
                let (g, t) = ((ct0 + tl) / l.tpg, (ct0 + tl) % l.tpg);
                for j in 0..ot.min(l.og - t * ot) {
                    let oc = t * ot + j;
                    for cl in 0..cn {
                        let ci = g * l.cg + ci0 + cl;
                        for (jy, &ky) in ty.iter().enumerate() {
                            for (jx, &kx) in tx.iter().enumerate() {
                                let src = ((ci * l.og + oc) * kh + ky) * kw + kx;
                                let dst = ((tl * cn + cl) * taps + jy * tx.len() + jx) * ot + j;
                                data[dst] = w.data[src];
                            }
                        }
                    }
                }
            }
            let buffer = ctx.gpu.create_buffer(
                &format!("{}/weight.phase{phase}.{}", ctx.node.name, chunks.len()),
                (CHUNK_VEC4 * 16) as u64,
                wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            )?;
            ctx.gpu
                .queue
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

impl ConvTranspose2d {
    /// PyTorch's output size per axis: `(in − 1)·s − 2p + d·(k − 1) + output_padding + 1`.
    fn out_hw(&self, h: usize, w: usize) -> std::result::Result<[usize; 2], String> {
        let mut out = [0; 2];
        for (axis, (size, name)) in [(h, "H"), (w, "W")].into_iter().enumerate() {
            let v = (size as i64 - 1) * self.stride[axis] as i64 - 2 * self.padding[axis] as i64
                + (self.dilation[axis] * (self.k[axis] - 1)) as i64
                + self.output_padding[axis] as i64
                + 1;
            if size == 0 || v < 1 {
                return Err(format!(
                    "along {name}: input size {size} gives output size {v} (stride {}, padding {}, \
                     dilation {}, kernel {}, output_padding {}); it must be at least 1",
                    self.stride[axis],
                    self.padding[axis],
                    self.dilation[axis],
                    self.k[axis],
                    self.output_padding[axis]
                ));
            }
            out[axis] = v as usize;
        }
        Ok(out)
    }

    /// The deep kernel's variant, where it is the default at these shapes.
    fn deep_default(&self, inputs: &[Shape]) -> Option<String> {
        let deep = self.deep.as_ref()?;
        let out = self.output_shapes(inputs).ok()?;
        deep.default_for(&out[0])
    }
}

impl Op for ConvTranspose2d {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        let [n, c, h, w] = nchw(&inputs[0], "input")?;
        if c != self.in_channels {
            return Err(format!(
                "input has {c} channels, but weight [{}, {}, {}, {}] (groups = {}) needs {}",
                self.in_channels,
                self.out_channels / self.groups,
                self.k[0],
                self.k[1],
                self.groups,
                self.in_channels
            ));
        }
        let [ho, wo] = self.out_hw(h, w)?;
        Ok(vec![vec![n, self.out_channels, ho, wo]])
    }

    /// Multiply-adds x2 over the taps that land inside the output.
    fn flops(&self, inputs: &[Shape], outputs: &[Shape]) -> u64 {
        let (x, y) = (&inputs[0], &outputs[0]);
        // Taps per axis: pairs (input index, kernel index) whose output lies in range.
        let axis_taps = |axis: usize, size: usize, out: usize| -> u64 {
            let mut n = 0u64;
            for i in 0..size {
                for kk in 0..self.k[axis] {
                    let o = (i * self.stride[axis] + kk * self.dilation[axis]) as i64
                        - self.padding[axis] as i64;
                    if o >= 0 && (o as usize) < out {
                        n += 1;
                    }
                }
            }
            n
        };
        let taps = axis_taps(0, x[2], y[2]) * axis_taps(1, x[3], y[3]);
        let og = (self.out_channels / self.groups) as u64;
        2 * (x[0] * x[1]) as u64 * og * taps
    }

    fn variants(&self, inputs: &[Shape]) -> Vec<String> {
        let Some(deep) = &self.deep else {
            return Vec::new();
        };
        let default = self.deep_default(inputs);
        let mut names = deep.names(default.as_deref());
        match default {
            Some(_) => names.push(TILED.to_string()),
            None => names.insert(0, TILED.to_string()),
        }
        names
    }

    fn default_variant(&self, inputs: &[Shape]) -> Option<String> {
        self.deep_default(inputs)
    }

    fn release_unchosen(&self, chosen: &str) -> u64 {
        self.deep.as_ref().map_or(0, |d| d.release_unless(chosen))
    }

    fn tune_class(&self, inputs: &[Shape]) -> String {
        // What the best kernel depends on: the window, the channels and the input's size
        // (rounded up to powers of two), and both kernels' sources.
        format!(
            "c{} o{} k{}x{} s{}x{} p{}x{} d{}x{} h{} w{} conv_transpose@{:08x} deep@{:08x}",
            self.in_channels,
            self.out_channels,
            self.k[0],
            self.k[1],
            self.stride[0],
            self.stride[1],
            self.padding[0],
            self.padding[1],
            self.dilation[0],
            self.dilation[1],
            inputs[0][2].next_power_of_two(),
            inputs[0][3].next_power_of_two(),
            source_hash(WGSL),
            super::conv_deep::shader_hash()
        )
    }

    fn encode_variant(
        &self,
        gpu: &Context,
        inputs: &[Shape],
        outputs: &[Shape],
        variant: &str,
    ) -> Result<Vec<Step>> {
        if variant == TILED {
            return Ok(self.encode(inputs, outputs));
        }
        match self
            .deep
            .as_ref()
            .and_then(|d| d.encode(gpu, variant, inputs, outputs, None))
        {
            Some(steps) => steps,
            None => Err(Error::Gpu(format!(
                "conv_transpose2d has no kernel variant '{variant}' (it has {:?})",
                self.variants(inputs)
            ))),
        }
    }

    fn encode(&self, inputs: &[Shape], outputs: &[Shape]) -> Vec<Step> {
        let [n, c, h, w] = [inputs[0][0], inputs[0][1], inputs[0][2], inputs[0][3]];
        let [ho, wo] = [outputs[0][2], outputs[0][3]];
        let og = self.out_channels / self.groups;
        let tpg = og.div_ceil(self.ot);
        let cg = c / self.groups;
        let mut steps = Vec::new();
        for ph in &self.phases {
            // Output rows (columns) of this phase: a, a + s, … below the output size.
            let count = |out: usize, a: usize, s: usize| {
                if a < out {
                    (out - a).div_ceil(s)
                } else {
                    0
                }
            };
            let qh = count(ho, ph.a[0], self.stride[0]);
            let qw = count(wo, ph.a[1], self.stride[1]);
            if qh == 0 || qw == 0 {
                continue;
            }
            let xtiles = qw.div_ceil(self.pt);
            let ntiles = qh.div_ceil(ph.rt) * xtiles;
            let groups_px = ntiles.div_ceil(WG as usize).max(1);
            let gx = groups_px.min(65535);
            let zsplit = groups_px.div_ceil(gx);
            for ch in &ph.chunks {
                // A chunk of no input channels (a phase without taps) is first and last.
                let last = ch.cic == 0 || ch.ci0 + ch.cic >= cg;
                let flags = u32::from(ch.ci0 == 0) | (u32::from(last) << 1);
                let params = ConvTParams {
                    c: c as u32,
                    h: h as u32,
                    w: w as u32,
                    hout: ho as u32,
                    wout: wo as u32,
                    cg: cg as u32,
                    og: og as u32,
                    o: self.out_channels as u32,
                    tpg: tpg as u32,
                    qh: qh as u32,
                    qw: qw as u32,
                    xtiles: xtiles as u32,
                    ntiles: ntiles as u32,
                    zsplit: zsplit as u32,
                    ph: ph.a[0] as u32,
                    pw: ph.a[1] as u32,
                    off_h: ph.off[0] as i32,
                    off_w: ph.off[1] as i32,
                    nh: ph.n[0] as u32,
                    nw: ph.n[1] as u32,
                    ct0: ch.ct0 as u32,
                    ci0: ch.ci0 as u32,
                    cic: ch.cic as u32,
                    flags,
                    beta: self.beta,
                    threshold: self.threshold,
                    pad0: 0,
                    pad1: 0,
                };
                steps.push(Step::Dispatch {
                    kernel: ph.kernel.clone(),
                    uniform: Uniform::of(&params),
                    binds: vec![
                        Bind::Input(0),
                        Bind::Param(ch.buffer.clone()),
                        Bind::Param(self.bias.clone()),
                        Bind::Output(0),
                    ],
                    workgroups: [gx as u32, ch.tiles as u32, (n * zsplit) as u32],
                });
            }
        }
        steps
    }
}

#[cfg(test)]
mod tests {
    use super::axis_phases;
    use crate::exec::{Model, Tensor};
    use crate::graph::{Dim, Graph, NodeSpec, ParamTensor, ValueInfo};
    use crate::testing::{self, assert_close, rel_l2, run_op, Rng};
    use serde_json::json;

    #[derive(Clone)]
    struct Case {
        n: usize,
        c: usize,
        h: usize,
        w: usize,
        o: usize,
        k: [usize; 2],
        stride: [usize; 2],
        padding: [usize; 2],
        output_padding: [usize; 2],
        dilation: [usize; 2],
        groups: usize,
        bias: bool,
        act: &'static str,
    }

    fn case(n: usize, c: usize, h: usize, w: usize, o: usize, k: usize, s: usize) -> Case {
        Case {
            n,
            c,
            h,
            w,
            o,
            k: [k, k],
            stride: [s, s],
            padding: [0, 0],
            output_padding: [0, 0],
            dilation: [1, 1],
            groups: 1,
            bias: true,
            act: "none",
        }
    }

    fn out_size(cs: &Case, size: usize, a: usize) -> usize {
        (size - 1) * cs.stride[a] + cs.dilation[a] * (cs.k[a] - 1) + cs.output_padding[a] + 1
            - 2 * cs.padding[a]
    }

    /// Plain f64 transposed convolution in scatter form (the definition: every input pixel adds
    /// its weighted kernel to the output at `i·s − p + k·d`), then the activation.
    fn reference(cs: &Case, x: &Tensor, w: &ParamTensor, b: Option<&ParamTensor>) -> Tensor {
        let [n, c, h, wd] = [x.shape[0], x.shape[1], x.shape[2], x.shape[3]];
        let (cg, og, kh, kw) = (c / cs.groups, cs.o / cs.groups, cs.k[0], cs.k[1]);
        let (ho, wo) = (out_size(cs, h, 0), out_size(cs, wd, 1));
        let mut acc = vec![0f64; n * cs.o * ho * wo];
        for b_ in 0..n {
            for ci in 0..c {
                let g = ci / cg;
                for iy in 0..h {
                    for ix in 0..wd {
                        let xv = x.data[((b_ * c + ci) * h + iy) * wd + ix] as f64;
                        for j in 0..og {
                            let oc = g * og + j;
                            for ky in 0..kh {
                                let oy = (iy * cs.stride[0] + ky * cs.dilation[0]) as isize
                                    - cs.padding[0] as isize;
                                if oy < 0 || oy >= ho as isize {
                                    continue;
                                }
                                for kx in 0..kw {
                                    let ox = (ix * cs.stride[1] + kx * cs.dilation[1]) as isize
                                        - cs.padding[1] as isize;
                                    if ox < 0 || ox >= wo as isize {
                                        continue;
                                    }
                                    let wv = w.data[((ci * og + j) * kh + ky) * kw + kx] as f64;
                                    acc[((b_ * cs.o + oc) * ho + oy as usize) * wo
                                        + ox as usize] += xv * wv;
                                }
                            }
                        }
                    }
                }
            }
        }
        let plane = ho * wo;
        let data = acc
            .iter()
            .enumerate()
            .map(|(i, &s)| {
                let s = s + b.map_or(0.0, |b| b.data[(i / plane) % cs.o] as f64);
                testing::activation_ref(cs.act, s, 1.0, 20.0) as f32
            })
            .collect();
        Tensor::new(vec![n, cs.o, ho, wo], data).unwrap()
    }

    fn attrs_of(cs: &Case) -> serde_json::Value {
        json!({
            "stride": cs.stride, "padding": cs.padding, "output_padding": cs.output_padding,
            "dilation": cs.dilation, "groups": cs.groups, "activation": cs.act,
        })
    }

    fn params_of(cs: &Case, rng: &mut Rng) -> (ParamTensor, Option<ParamTensor>) {
        let og = cs.o / cs.groups;
        let fan = (cs.c / cs.groups * cs.k[0] * cs.k[1]) as f32;
        let bound = 1.0 / fan.sqrt();
        let w = ParamTensor {
            shape: vec![cs.c, og, cs.k[0], cs.k[1]],
            data: rng.vec(cs.c * og * cs.k[0] * cs.k[1], -bound, bound),
        };
        let b = cs.bias.then(|| ParamTensor {
            shape: vec![cs.o],
            data: rng.vec(cs.o, -0.5, 0.5),
        });
        (w, b)
    }

    fn label(cs: &Case) -> String {
        format!(
            "N{} C{} {}x{} O{} k{:?} s{:?} p{:?} op{:?} d{:?} g{} bias {} {}",
            cs.n,
            cs.c,
            cs.h,
            cs.w,
            cs.o,
            cs.k,
            cs.stride,
            cs.padding,
            cs.output_padding,
            cs.dilation,
            cs.groups,
            cs.bias,
            cs.act
        )
    }

    /// Runs `cs` on fresh random inputs; asserts relative L2 ≤ `tol`, returns it.
    fn check(cs: &Case, rng: &mut Rng, tol: f64) -> f64 {
        let (w, b) = params_of(cs, rng);
        let mut params = vec![("weight", w.clone())];
        if let Some(b) = &b {
            params.push(("bias", b.clone()));
        }
        let x = Tensor::new(
            vec![cs.n, cs.c, cs.h, cs.w],
            rng.vec(cs.n * cs.c * cs.h * cs.w, -1.0, 1.0),
        )
        .unwrap();
        let label = label(cs);
        let got = run_op(
            "conv_transpose2d",
            attrs_of(cs),
            &params,
            std::slice::from_ref(&x),
            1,
        )
        .unwrap_or_else(|e| panic!("{label}: {e}"));
        let want = reference(cs, &x, &w, b.as_ref());
        assert_close(&label, &got[0], &want, tol);
        rel_l2(&got[0].data, &want.data)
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

    /// The phase split against a brute-force listing of which taps reach which outputs.
    #[test]
    fn conv_transpose2d_phases_list_exactly_the_dividing_taps() {
        for (k, s, p, d) in [
            (5, 2, 2, 1),
            (3, 1, 1, 1),
            (3, 3, 0, 2),
            (4, 2, 1, 2),
            (1, 3, 0, 1),
        ] {
            let phases = axis_phases(k, s, p, d);
            for o in 0..20usize {
                let ph = &phases[o % s];
                let q = (o / s) as i64;
                // (kernel index, input index) pairs, by brute force over the input.
                let mut want: Vec<(usize, i64)> = Vec::new();
                for kk in (0..k).rev() {
                    for i in -10i64..30 {
                        if i * s as i64 + (kk * d) as i64 - p as i64 == o as i64 {
                            want.push((kk, i));
                        }
                    }
                }
                // consecutive dividing taps are s / gcd(s, d) kernel steps and d / gcd(s, d)
                // input steps apart (gcd by subtraction here, not the engine's)
                let (mut a, mut b) = (s, d);
                while a != b {
                    if a > b {
                        a -= b
                    } else {
                        b -= a
                    }
                }
                let step = (d / a) as i64;
                let got: Vec<(usize, i64)> = ph
                    .taps
                    .iter()
                    .enumerate()
                    .map(|(j, &kk)| (kk, q + ph.off + j as i64 * step))
                    .collect();
                assert_eq!(got, want, "k {k} s {s} p {p} d {d}, output {o}");
            }
        }
    }

    /// PENet/ENet's decoder layer (k5 s2 p2 op1) and its k3 s1 p1 layer, odd sizes, batch 2,
    /// channel counts not multiples of 4, bias and none, fused relu.
    #[test]
    fn conv_transpose2d_matches_reference() {
        let mut rng = Rng::fresh("conv_transpose2d_matches_reference");
        let mut cases = Vec::new();
        for (c, o) in [(3, 5), (7, 13), (13, 7), (1, 1)] {
            let mut cs = case(2, c, 7, 11, o, 5, 2);
            cs.padding = [2, 2];
            cs.output_padding = [1, 1];
            cs.bias = c != 13;
            cases.push(cs);
        }
        let mut cs = case(1, 5, 9, 13, 7, 3, 1);
        cs.padding = [1, 1];
        cases.push(cs.clone());
        cs.act = "relu";
        cases.push(cs.clone());
        cs.act = "sigmoid";
        cs.bias = false;
        cases.push(cs);
        let mut cs = case(2, 5, 7, 11, 3, 5, 2);
        cs.padding = [2, 2];
        cs.act = "relu";
        cases.push(cs);
        check_all("conv_transpose2d_matches_reference", &cases, &mut rng);
    }

    /// Strides 1 to 3 (kernels smaller than the stride: phases without taps), output padding 0
    /// and 1, dilation 2 (with stride 2: taps 1 kernel index apart), mixed per-axis attributes,
    /// groups 2 and depthwise, 1x1 and single-row inputs, outputs narrower than a pixel tile.
    #[test]
    fn conv_transpose2d_strided_dilated_grouped_match_reference() {
        let mut rng = Rng::fresh("conv_transpose2d_strided_dilated_grouped_match_reference");
        let mut cases = Vec::new();
        for (k, s, p, op) in [
            (3, 3, 1, 2),
            (2, 3, 0, 0),
            (1, 2, 0, 1),
            (4, 2, 1, 0),
            (3, 2, 1, 1),
        ] {
            let mut cs = case(1, 5, 7, 9, 7, k, s);
            cs.padding = [p, p];
            cs.output_padding = [op, op];
            cases.push(cs);
        }
        let mut cs = case(1, 3, 7, 9, 5, 3, 1);
        cs.dilation = [2, 2];
        cs.padding = [1, 2];
        cases.push(cs.clone());
        cs.stride = [2, 2];
        cs.output_padding = [1, 1];
        cases.push(cs.clone());
        cs.k = [3, 5];
        cs.stride = [2, 3];
        cs.dilation = [1, 2];
        cs.padding = [1, 3];
        cs.output_padding = [1, 0];
        cases.push(cs);
        let mut cs = case(2, 6, 7, 9, 10, 5, 2);
        cs.groups = 2;
        cs.padding = [2, 2];
        cs.output_padding = [1, 1];
        cases.push(cs.clone());
        cs.c = 13;
        cs.o = 13;
        cs.groups = 13;
        cs.bias = false;
        cases.push(cs.clone());
        cs.o = 26;
        cases.push(cs);
        let mut cs = case(2, 3, 1, 1, 5, 3, 2);
        cases.push(cs.clone());
        cs.h = 1;
        cs.w = 13;
        cs.padding = [1, 1];
        cases.push(cs);
        // Wide dilation (span past the registers) and more than 7 taps along W: the direct kernel.
        let mut cs = case(1, 3, 5, 9, 5, 3, 1);
        cs.dilation = [3, 13];
        cases.push(cs.clone());
        cs.k = [1, 9];
        cs.dilation = [1, 1];
        cs.padding = [0, 4];
        cases.push(cs);
        check_all(
            "conv_transpose2d_strided_dilated_grouped_match_reference",
            &cases,
            &mut rng,
        );
    }

    /// Decoder-sized channel counts: several channel-tile chunks, and input channels split over
    /// chunks (96 -> 40 at k5 has 96 x 9 x 2 vec4s per tile in its largest phase).
    #[test]
    fn conv_transpose2d_large_channels_match_reference() {
        let mut rng = Rng::fresh("conv_transpose2d_large_channels_match_reference");
        let mut worst = 0f64;
        for (c, o, groups, h, w) in [(96, 40, 1, 5, 9), (300, 16, 1, 3, 5), (64, 32, 2, 4, 7)] {
            let mut cs = case(1, c, h, w, o, 5, 2);
            cs.padding = [2, 2];
            cs.output_padding = [1, 1];
            cs.groups = groups;
            cs.act = "relu";
            worst = worst.max(check(&cs, &mut rng, 1e-5));
        }
        eprintln!(
            "conv_transpose2d_large_channels_match_reference: worst relative L2 error {worst:.2e}"
        );
    }

    /// Runs `conv_transpose2d` and fails unless it is refused with every one of `words`.
    fn assert_refused_with(
        attrs: serde_json::Value,
        params: &[(&str, ParamTensor)],
        x: &Tensor,
        words: &[&str],
    ) {
        match run_op(
            "conv_transpose2d",
            attrs.clone(),
            params,
            std::slice::from_ref(x),
            1,
        ) {
            Ok(_) => panic!("conv_transpose2d {attrs}: accepted"),
            Err(e) => {
                let msg = e.to_string();
                for w in words {
                    assert!(msg.contains(w), "{attrs}: {msg:?} lacks {w:?}");
                }
            }
        }
    }

    fn weight(shape: &[usize]) -> ParamTensor {
        ParamTensor {
            shape: shape.to_vec(),
            data: vec![0.1; shape.iter().product()],
        }
    }

    #[test]
    fn conv_transpose2d_rejects_bad_attributes() {
        let x = Tensor::new(vec![1, 4, 5, 5], vec![0.5; 100]).unwrap();
        let w = [("weight", weight(&[4, 2, 3, 3]))];
        let node = "conv_transpose2d_under_test";
        for (attrs, words) in [
            (
                json!({"stride": 2, "output_padding": 2}),
                vec![node, "output_padding", "max(stride, dilation) = 2"],
            ),
            (
                json!({"output_padding": [0, 1]}),
                vec![node, "output_padding", "along W"],
            ),
            (json!({"stride": [0, 1]}), vec![node, "stride"]),
            (json!({"dilation": 0}), vec![node, "dilation"]),
            (json!({"groups": 0}), vec![node, "groups"]),
            (
                json!({"groups": 3}),
                vec![node, "groups", "4 input channels"],
            ),
            (json!({"activation": "tanh"}), vec![node, "activation"]),
            (json!({"output_size": [9, 9]}), vec![node, "output_size"]),
            (
                json!({"output_padding": [1, 2, 3]}),
                vec![node, "output_padding"],
            ),
        ] {
            assert_refused_with(attrs, &w, &x, &words);
        }
        // Output padding up to max(stride, dilation) - 1 is accepted: stride 1, dilation 2.
        let got = run_op(
            "conv_transpose2d",
            json!({"dilation": 2, "output_padding": 1}),
            &w,
            std::slice::from_ref(&x),
            1,
        )
        .unwrap();
        assert_eq!(got[0].shape, vec![1, 2, 10, 10]);
    }

    #[test]
    fn conv_transpose2d_rejects_wrong_weight_shape() {
        let mut rng = Rng::fresh("conv_transpose2d_rejects_wrong_weight_shape");
        let x = Tensor::new(vec![1, 4, 5, 5], rng.vec(100, -1.0, 1.0)).unwrap();
        let node = "conv_transpose2d_under_test";
        // Weight dim 0 is the input channels: [2, 4, ...] is conv2d's layout for this input.
        assert_refused_with(
            json!({}),
            &[("weight", weight(&[2, 4, 3, 3]))],
            &x,
            &[node, "input has 4 channels", "needs 2"],
        );
        assert_refused_with(
            json!({}),
            &[("weight", weight(&[4, 2, 3]))],
            &x,
            &[node, "weight", "[4, 2, 3]"],
        );
        assert_refused_with(
            json!({}),
            &[("weight", weight(&[4, 0, 3, 3]))],
            &x,
            &[node, "weight", "at least 1"],
        );
        assert_refused_with(
            json!({}),
            &[("weight", weight(&[4, 2, 3, 3])), ("bias", weight(&[4]))],
            &x,
            &[node, "bias", "[4]", "expected [2]"],
        );
        assert_refused_with(json!({}), &[], &x, &[node, "weight"]);
        assert_refused_with(
            json!({}),
            &[("weight", weight(&[4, 2, 3, 3])), ("scale", weight(&[2]))],
            &x,
            &[node, "scale"],
        );
        // Padding larger than the output: (5 - 1) + 3 - 2·4 = -1.
        assert_refused_with(
            json!({"padding": 4}),
            &[("weight", weight(&[4, 2, 3, 3]))],
            &x,
            &[node, "along H", "output size -1"],
        );
        // Input not 4-D.
        let g = testing::one_node_graph(
            "conv_transpose2d",
            1,
            1,
            json!({}),
            &[("weight", weight(&[4, 2, 3, 3]))],
        );
        let mut g3 = g.clone();
        g3.inputs[0].shape.truncate(3);
        let x3 = Tensor::new(vec![4, 5, 5], rng.vec(100, -1.0, 1.0)).unwrap();
        let e = testing::run_graph(g3, &[x3]).expect_err("3-D input accepted");
        assert!(
            e.to_string().contains("4-D") && e.to_string().contains(node),
            "{e}"
        );
    }

    /// `conv_transpose2d -> batch_norm -> relu`, built by hand (groups 2, so the folding must
    /// scale weight dim 1 within each group), folds into one node and matches the reference
    /// computed from the unfolded parameters.
    #[test]
    fn conv_transpose2d_batch_norm_relu_folds_and_matches_reference() {
        let mut rng = Rng::fresh("conv_transpose2d_batch_norm_relu_folds_and_matches_reference");
        let mut cs = case(2, 6, 7, 9, 10, 5, 2);
        cs.padding = [2, 2];
        cs.output_padding = [1, 1];
        cs.groups = 2;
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
                    "deconv",
                    "conv_transpose2d",
                    "x",
                    "t0",
                    json!({"stride": 2, "padding": 2, "output_padding": 1, "groups": 2}),
                    &[("weight", "deconv.w"), ("bias", "deconv.b")],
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
                ("deconv.w", w.clone()),
                ("deconv.b", b.clone()),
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
            "conv_transpose2d -> batch_norm -> relu should fold into one node"
        );
        assert_eq!(model.nodes[0].op_name, "conv_transpose2d");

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
        assert_close(
            "conv_transpose2d -> batch_norm -> relu",
            &got[0],
            &want,
            1e-5,
        );
    }

    #[test]
    fn conv_transpose2d_flops_count_the_taps_inside_the_output() {
        // 1-D view: input 3, k 3, s 2, p 1 -> output 5; taps (i, k) landing in 0..5:
        // i=0: k=1,2 (o=0,1); i=1: k=0,1,2 (o=1,2,3); i=2: k=0,1,2 (o=3,4,5 -> 5 is out) = 7.
        let w = ParamTensor {
            shape: vec![4, 3, 3, 3],
            data: vec![0.1; 108],
        };
        let g = testing::one_node_graph(
            "conv_transpose2d",
            1,
            1,
            json!({"stride": 2, "padding": 1}),
            &[("weight", w)],
        );
        let model = Model::from_graph(&testing::gpu(), g, "t").unwrap();
        let f = model.flops(&[("in0".into(), vec![2, 4, 3, 3])]).unwrap();
        assert_eq!(f, 2 * 2 * 4 * 3 * 7 * 7);
    }
}
