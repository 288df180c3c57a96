//! Convolutions with many weights and few output pixels (`shaders/conv_deep.wgsl`): an
//! implementation of `conv2d` and `conv_transpose2d` (plain, one group) for their deep layers,
//! e.g. PENet's 1024-channel convolutions at 1/32 scale.
//!
//! The register-tiled kernels (`ops::conv`, `ops::conv_transpose`) give a workgroup one tile of 8
//! output channels and the pixels, and stream the weights through 64 KiB uniform chunks, one
//! dispatch per chunk: a 1024 → 1024 3×3 layer is 640 dispatches, and over 2×3 (or 11×38) pixels
//! each is one mostly idle workgroup (0.05–0.1 GFLOP/s on lavapipe, the 64×96 PENet frame 18 s).
//! Here the lanes run along the output channels (every lane on the same pixels: workgroup-uniform
//! input loads), the weights are one storage buffer read once per pixel group, and a conv2d is
//! one dispatch (a conv_transpose2d one per output phase).
//!
//! The weights are laid out on first use (the variant is picked per session, by output size), on
//! the device, from the tiled kernels' uniform chunks (`conv_deep_relayout_f32`, one dispatch per
//! chunk), so no host copy is kept for it; they are stored as f32 bits in u32 words, so f16
//! storage leaves them f32. Sums run per input channel as in `ops::conv` (each channel's taps first), but
//! over all channels in one pass, so the result differs from the chunked kernels' (whose chunks'
//! sums are added separately) by rounding only.

use super::conv::Chunk;
use super::kernel::uniform_struct;
use super::{compile, Bind, KernelDef, Shape, Step, Uniform, UniformDecl};
use crate::device::tune::source_hash;
use crate::device::Context;
use crate::error::{Error, Result};
use crate::graph::ParamTensor;
use std::sync::{Arc, Mutex};

const FAMILY: &str = "conv_deep";
const WGSL: &str = concat!(
    include_str!("../../shaders/activation.wgsl"),
    include_str!("../../shaders/conv_deep.wgsl")
);

/// Invocations per workgroup (the shader's `WG_SIZE`).
const WG: u32 = 64;

uniform_struct! {
    struct DeepParams {
        c: u32,
        c0: u32,
        h: u32,
        w: u32,
        o: u32,
        o4: u32,
        qh: u32,
        qw: u32,
        hout: u32,
        wout: u32,
        oys: u32,
        oya: u32,
        oxs: u32,
        oxa: u32,
        iys: u32,
        ixs: u32,
        ny: u32,
        nx: u32,
        y0: i32,
        x0: i32,
        ystep: i32,
        xstep: i32,
        woff: u32,
        zsplit: u32,
        beta: f32,
        threshold: f32,
        _p0: u32,
        _p1: u32,
    }
}

uniform_struct! {
    struct RelayoutParams {
        taps: u32,
        o4: u32,
        ov: u32,
        ct0: u32,
        ci0: u32,
        cic: u32,
        woff: u32,
        total: u32,
    }
}

static CONV_DEEP: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "conv_deep_f32",
    uniform: UniformDecl::of::<DeepParams>(),
    bindings: 6,
    workgroup_size: WG,
};

/// The weight layout built from the tiled kernels' chunks (bindings: the uniform, a chunk, the
/// deep weights).
static CONV_DEEP_RELAYOUT: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "conv_deep_relayout_f32",
    uniform: UniformDecl::of::<RelayoutParams>(),
    bindings: 3,
    workgroup_size: WG,
};

pub(crate) static KERNELS: &[&KernelDef] = &[&CONV_DEEP, &CONV_DEEP_RELAYOUT];

/// One register tile: OT = 4 · `ov` output channels × `pt` pixels.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
struct DeepTile {
    ov: usize,
    pt: usize,
}

impl DeepTile {
    fn name(self) -> String {
        format!("deep_o{}p{}", 4 * self.ov, self.pt)
    }
}

/// The tiles offered: 8 channels × 4 pixels (each input load serves two weight vec4s) and
/// 4 × 4 (twice the invocations, for a few more pixels). Tuner timings on lavapipe (PENet at
/// 64×96, BENCHMARKS.md "Deep layers"): 8 × 4 is fastest up to 32 output pixels, 4 × 4 at
/// 128; 4 × 1 never won and is not offered.
const TILES: [DeepTile; 2] = [DeepTile { ov: 2, pt: 4 }, DeepTile { ov: 1, pt: 4 }];

/// Output pixels per image up to which a tile is the default: 8 × 4 up to 64, 4 × 4 up to 160,
/// then the tiled kernels (which won at 512 pixels and above in the same timings, and tied at
/// 128 for 3×3 convs of 256 channels).
const DEFAULT_MAX_PIXELS: [usize; 2] = [64, 160];

/// The layers this is for: at least 512 KiB of weights (8 of the tiled kernels' 64 KiB chunks,
/// one dispatch each), e.g. 3x3 128 -> 128 or 1x1 256 -> 512.
pub(crate) fn worth_it(weights: usize) -> bool {
    weights >= 1 << 17
}

/// One axis of an output grid: output index `q · out_step + out_offset` reads input
/// `q · in_step + first + j · tap_step` with kernel index `taps[j]`.
#[derive(Clone, Debug)]
pub(crate) struct Axis {
    pub out_step: usize,
    pub out_offset: usize,
    pub in_step: usize,
    pub first: i64,
    pub tap_step: i64,
    pub taps: Vec<usize>,
}

impl Axis {
    /// A conv2d axis: the whole output, stride, padding, dilation, kernel size `k`.
    pub(crate) fn conv(k: usize, stride: usize, padding: usize, dilation: usize) -> Axis {
        Axis {
            out_step: 1,
            out_offset: 0,
            in_step: stride,
            first: -(padding as i64),
            tap_step: dilation as i64,
            taps: (0..k).collect(),
        }
    }

    /// Outputs of this grid along an output axis of `size`.
    fn count(&self, size: usize) -> usize {
        size.saturating_sub(self.out_offset).div_ceil(self.out_step)
    }
}

/// One dispatch's output grid (conv2d: the whole output; conv_transpose2d: one phase).
#[derive(Clone, Debug)]
pub(crate) struct Grid {
    pub rows: Axis,
    pub cols: Axis,
}

/// The buffers once laid out: weights (all grids back to back) and bias.
struct Built {
    weights: Arc<wgpu::Buffer>,
    bias: Arc<wgpu::Buffer>,
    /// First weight vec4 of each grid.
    woff: Vec<usize>,
}

/// The deep implementation of one conv2d or conv_transpose2d node.
pub(crate) struct ConvDeep {
    node: String,
    c: usize,
    o: usize,
    /// Weight vec4s per (input channel, tap): ceil(O / 4), rounded up to a multiple of 2.
    o4: usize,
    grids: Vec<Grid>,
    /// Each grid's weights as the tiled kernels hold them: uniform chunks of channel tiles of
    /// 4 · `chunk_ov` channels, the taps in the grid's order.
    chunks: Vec<Vec<Chunk>>,
    chunk_ov: usize,
    /// The activation's `ACT` code (`conv::activation_code`).
    act: u32,
    beta: f32,
    threshold: f32,
    /// The bias, `4 * o4` values (kept to lay out again after a release).
    bias: Vec<f32>,
    built: Mutex<Option<Arc<Built>>>,
}

/// The shader's hash, for the tuning cache's key of the convolutions that offer it.
pub(crate) fn shader_hash() -> u32 {
    source_hash(WGSL)
}

impl ConvDeep {
    /// The deep implementation of a conv with `c` input and `o` output channels, one group,
    /// over `grids`, whose weights are in `chunks` (one list per grid, channel tiles of
    /// 4 · `chunk_ov` channels); `None` when its weights would not fit one storage binding of
    /// `gpu`.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn new(
        gpu: &Context,
        node: &str,
        [c, o]: [usize; 2],
        chunks: Vec<Vec<Chunk>>,
        chunk_ov: usize,
        bias: Option<&ParamTensor>,
        grids: Vec<Grid>,
        act: u32,
        beta: f32,
        threshold: f32,
    ) -> Option<ConvDeep> {
        let o4 = o.div_ceil(4).next_multiple_of(2);
        let vec4s: usize = grids
            .iter()
            .map(|g| c * g.rows.taps.len() * g.cols.taps.len() * o4)
            .sum();
        if (vec4s.max(1) * 16) as u64 > gpu.binding_limit() || chunks.len() != grids.len() {
            return None;
        }
        let mut b = vec![0f32; 4 * o4];
        if let Some(bias) = bias {
            b[..o].copy_from_slice(&bias.data);
        }
        Some(ConvDeep {
            node: node.to_string(),
            c,
            o,
            o4,
            grids,
            chunks,
            chunk_ov,
            act,
            beta,
            threshold,
            bias: b,
            built: Mutex::new(None),
        })
    }

    /// Drops the laid-out weights unless `chosen` is one of this kernel's variants (the tuner
    /// picked another); returns their bytes. A later use lays them out again.
    pub(crate) fn release_unless(&self, chosen: &str) -> u64 {
        if TILES.iter().any(|t| t.name() == chosen) {
            return 0;
        }
        let mut state = self.built.lock().unwrap_or_else(|p| p.into_inner());
        state.take().map_or(0, |b| b.weights.size() + b.bias.size())
    }

    /// The variant names, `default` (one of them) first.
    pub(crate) fn names(&self, default: Option<&str>) -> Vec<String> {
        let mut names: Vec<String> = TILES.iter().map(|t| t.name()).collect();
        names.sort_by_key(|n| Some(n.as_str()) != default);
        names
    }

    /// The variant to run by default for output `[N, O, H, W]`: deep where the output is small.
    pub(crate) fn default_for(&self, output: &Shape) -> Option<String> {
        let pixels = output.get(2..4).map_or(usize::MAX, |s| s[0] * s[1]);
        let k = DEFAULT_MAX_PIXELS.iter().position(|&m| pixels <= m)?;
        Some(TILES[k].name())
    }

    /// The buffers, laid out on the device on first use: one relayout dispatch per chunk,
    /// submitted ahead of anything that reads them (the queue keeps the order).
    fn built(&self, gpu: &Context) -> Result<Arc<Built>> {
        let mut state = self.built.lock().unwrap_or_else(|p| p.into_inner());
        if let Some(b) = &*state {
            return Ok(b.clone());
        }
        let bias = &self.bias;
        let mut woff = Vec::with_capacity(self.grids.len());
        let mut vec4s = 0;
        for g in &self.grids {
            woff.push(vec4s);
            vec4s += self.c * g.rows.taps.len() * g.cols.taps.len() * self.o4;
        }
        // Zero-initialised (wgpu clears new buffers): the vec4s past O stay 0.
        let weights = gpu.create_buffer(
            &format!("{}/deep_weight", self.node),
            (vec4s.max(1) * 16) as u64,
            wgpu::BufferUsages::STORAGE,
        )?;
        let kernel = compile(gpu, &CONV_DEEP_RELAYOUT, &[])?;
        let mut uniforms = Vec::new();
        let mut dispatches = Vec::new();
        for ((g, chunks), &off) in self.grids.iter().zip(&self.chunks).zip(&woff) {
            let taps = g.rows.taps.len() * g.cols.taps.len();
            for ch in chunks {
                let total = ch.tiles * ch.cic * taps * self.chunk_ov;
                if total == 0 {
                    continue;
                }
                let params = RelayoutParams {
                    taps: taps as u32,
                    o4: self.o4 as u32,
                    ov: self.chunk_ov as u32,
                    ct0: ch.ct0 as u32,
                    ci0: ch.ci0 as u32,
                    cic: ch.cic as u32,
                    woff: off as u32,
                    total: total as u32,
                };
                let u = gpu.create_buffer(
                    &format!("{}/deep_relayout", self.node),
                    std::mem::size_of::<RelayoutParams>() as u64,
                    wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
                )?;
                gpu.queue.write_buffer(&u, 0, bytemuck::bytes_of(&params));
                let bind_group = gpu.device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some(&kernel.label),
                    layout: &kernel.layout,
                    entries: &[
                        wgpu::BindGroupEntry {
                            binding: 0,
                            resource: u.as_entire_binding(),
                        },
                        wgpu::BindGroupEntry {
                            binding: 1,
                            resource: ch.buffer.as_entire_binding(),
                        },
                        wgpu::BindGroupEntry {
                            binding: 2,
                            resource: weights.as_entire_binding(),
                        },
                    ],
                });
                dispatches.push((bind_group, total.div_ceil(WG as usize) as u32));
                uniforms.push(u);
            }
        }
        let mut encoder = gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some(&format!("{}/deep_relayout", self.node)),
            });
        {
            let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some(&kernel.label),
                timestamp_writes: None,
            });
            pass.set_pipeline(&kernel.pipeline);
            for (bind_group, x) in &dispatches {
                pass.set_bind_group(0, bind_group, &[]);
                pass.dispatch_workgroups(*x, 1, 1);
            }
        }
        // Nothing to read back or wait for: the session's submissions come after it.
        let _ = gpu.submit(encoder.finish(), &[])?;
        let built = Arc::new(Built {
            weights: Arc::new(weights),
            bias: super::upload_f32(gpu, &format!("{}/deep_bias", self.node), bias)?,
            woff,
        });
        *state = Some(built.clone());
        Ok(built)
    }

    /// The dispatches of variant `variant` for input `[N, C, H, W]` and output
    /// `[N, O, Ho, Wo]` (checked by the op); `None` when `variant` is not one of these. With
    /// `concat`, the input is the concat along channels of the node's inputs 0 and 1 (of
    /// `concat` channels first), `inputs[0]` its shape.
    pub(crate) fn encode(
        &self,
        gpu: &Context,
        variant: &str,
        inputs: &[Shape],
        outputs: &[Shape],
        concat: Option<usize>,
    ) -> Option<Result<Vec<Step>>> {
        let tile = *TILES.iter().find(|t| t.name() == variant)?;
        Some(self.encode_tile(gpu, tile, inputs, outputs, concat))
    }

    fn encode_tile(
        &self,
        gpu: &Context,
        tile: DeepTile,
        inputs: &[Shape],
        outputs: &[Shape],
        concat: Option<usize>,
    ) -> Result<Vec<Step>> {
        let (x, y) = (&inputs[0], &outputs[0]);
        if x.len() != 4
            || y.len() != 4
            || x[1] != self.c
            || y[1] != self.o
            || x[0] != y[0]
            || concat.is_some_and(|c0| c0 > self.c)
        {
            return Err(Error::Gpu(format!(
                "{}: the deep kernel computes [N, {}, H, W] -> [N, {}, Ho, Wo], asked for {x:?} -> {y:?}",
                self.node, self.c, self.o
            )));
        }
        let built = self.built(gpu)?;
        let kernel = compile(
            gpu,
            &CONV_DEEP,
            &[
                ("OV", tile.ov as f64),
                ("PT", tile.pt as f64),
                ("ACT", self.act as f64),
            ],
        )?;
        let (n, h, w, ho, wo) = (x[0], x[2], x[3], y[2], y[3]);
        let gx = self.o4.div_ceil(tile.ov).div_ceil(WG as usize) as u32;
        let mut steps = Vec::new();
        for (g, &woff) in self.grids.iter().zip(&built.woff) {
            let (qh, qw) = (g.rows.count(ho), g.cols.count(wo));
            if qh * qw == 0 {
                continue;
            }
            let groups_px = (qh * qw).div_ceil(tile.pt);
            let gy = groups_px.min(65535);
            let zsplit = groups_px.div_ceil(gy);
            let params = DeepParams {
                c: self.c as u32,
                c0: concat.unwrap_or(self.c) as u32,
                h: h as u32,
                w: w as u32,
                o: self.o as u32,
                o4: self.o4 as u32,
                qh: qh as u32,
                qw: qw as u32,
                hout: ho as u32,
                wout: wo as u32,
                oys: g.rows.out_step as u32,
                oya: g.rows.out_offset as u32,
                oxs: g.cols.out_step as u32,
                oxa: g.cols.out_offset as u32,
                iys: g.rows.in_step as u32,
                ixs: g.cols.in_step as u32,
                ny: g.rows.taps.len() as u32,
                nx: g.cols.taps.len() as u32,
                y0: g.rows.first as i32,
                x0: g.cols.first as i32,
                ystep: g.rows.tap_step as i32,
                xstep: g.cols.tap_step as i32,
                woff: woff as u32,
                zsplit: zsplit as u32,
                beta: self.beta,
                threshold: self.threshold,
                _p0: 0,
                _p1: 0,
            };
            steps.push(Step::Dispatch {
                kernel: kernel.clone(),
                uniform: Uniform::of(&params),
                binds: vec![
                    Bind::Input(0),
                    Bind::Input(usize::from(concat.is_some())),
                    Bind::Param(built.weights.clone()),
                    Bind::Param(built.bias.clone()),
                    Bind::Output(0),
                ],
                workgroups: [gx, gy as u32, (n * zsplit) as u32],
            });
        }
        Ok(steps)
    }
}

#[cfg(test)]
mod tests {
    use super::{DEFAULT_MAX_PIXELS, TILES};
    use crate::device::Context;
    use crate::exec::Tensor;
    use crate::graph::ParamTensor;
    use crate::testing::{self, assert_close, forcing, rel_l2, Rng};
    use serde_json::json;
    use std::sync::Arc;

    /// A convolution case: conv2d (weight `[O, C, kh, kw]`) or conv_transpose2d (`[C, O, kh,
    /// kw]`), one group.
    #[derive(Clone, Debug)]
    struct Case {
        transposed: bool,
        n: usize,
        c: usize,
        h: usize,
        w: usize,
        o: usize,
        k: [usize; 2],
        stride: [usize; 2],
        padding: [usize; 2],
        dilation: [usize; 2],
        output_padding: [usize; 2],
        act: &'static str,
        /// conv2d: the input is a fused concat of two tensors, this many channels first.
        concat: Option<usize>,
    }

    fn conv(n: usize, c: usize, h: usize, w: usize, o: usize, k: usize) -> Case {
        Case {
            transposed: false,
            n,
            c,
            h,
            w,
            o,
            k: [k, k],
            stride: [1, 1],
            padding: [k / 2, k / 2],
            dilation: [1, 1],
            output_padding: [0, 0],
            act: "none",
            concat: None,
        }
    }

    /// f64 reference (PyTorch semantics): the output shape and values.
    fn reference(cs: &Case, x: &[f32], w: &[f32], b: &[f32]) -> Tensor {
        let (kh, kw) = (cs.k[0], cs.k[1]);
        let out = |a: usize, size: usize| {
            let span = cs.dilation[a] * (cs.k[a] - 1);
            if cs.transposed {
                (size - 1) * cs.stride[a] + span + 1 + cs.output_padding[a] - 2 * cs.padding[a]
            } else {
                (size + 2 * cs.padding[a] - span - 1) / cs.stride[a] + 1
            }
        };
        let (ho, wo) = (out(0, cs.h), out(1, cs.w));
        let mut y = vec![0f64; cs.n * cs.o * ho * wo];
        for n in 0..cs.n {
            for oc in 0..cs.o {
                for ci in 0..cs.c {
                    for ky in 0..kh {
                        for kx in 0..kw {
                            let wv = if cs.transposed {
                                w[((ci * cs.o + oc) * kh + ky) * kw + kx]
                            } else {
                                w[((oc * cs.c + ci) * kh + ky) * kw + kx]
                            } as f64;
                            for iy in 0..cs.h {
                                for ix in 0..cs.w {
                                    let xv = x[((n * cs.c + ci) * cs.h + iy) * cs.w + ix] as f64;
                                    // Which output this (input, tap) pair reaches, if any.
                                    let at = |a: usize, i: usize, k: usize| -> Option<usize> {
                                        let (s, p, d) =
                                            (cs.stride[a], cs.padding[a] as i64, cs.dilation[a]);
                                        let size = if a == 0 { ho } else { wo };
                                        let o = if cs.transposed {
                                            (i * s + k * d) as i64 - p
                                        } else {
                                            let t = i as i64 + p - (k * d) as i64;
                                            if t < 0 || t % s as i64 != 0 {
                                                return None;
                                            }
                                            t / s as i64
                                        };
                                        (o >= 0 && (o as usize) < size).then_some(o as usize)
                                    };
                                    if let (Some(oy), Some(ox)) = (at(0, iy, ky), at(1, ix, kx)) {
                                        y[((n * cs.o + oc) * ho + oy) * wo + ox] += wv * xv;
                                    }
                                }
                            }
                        }
                    }
                }
                for k in 0..ho * wo {
                    let i = (n * cs.o + oc) * ho * wo + k;
                    y[i] = testing::activation_ref(cs.act, y[i] + b[oc] as f64, 1.0, 20.0);
                }
            }
        }
        Tensor::new(
            vec![cs.n, cs.o, ho, wo],
            y.into_iter().map(|v| v as f32).collect(),
        )
        .unwrap()
    }

    /// Runs the case on `ctx` (fresh random weights and input): (output, reference, variants
    /// the session ran).
    fn run(cs: &Case, ctx: &Arc<Context>, rng: &mut Rng) -> (Tensor, Tensor, Vec<String>) {
        let taps = cs.k[0] * cs.k[1];
        let bound = 1.0 / ((cs.c * taps) as f32).sqrt();
        let wshape = if cs.transposed {
            vec![cs.c, cs.o, cs.k[0], cs.k[1]]
        } else {
            vec![cs.o, cs.c, cs.k[0], cs.k[1]]
        };
        let w = rng.vec(cs.c * cs.o * taps, -bound, bound);
        let b = rng.vec(cs.o, -0.5, 0.5);
        let x = rng.vec(cs.n * cs.c * cs.h * cs.w, -1.0, 1.0);
        let mut attrs = json!({
            "stride": cs.stride, "padding": cs.padding, "dilation": cs.dilation,
            "activation": cs.act,
        });
        if cs.transposed {
            attrs["output_padding"] = json!(cs.output_padding);
        }
        let inputs = match cs.concat {
            None => vec![Tensor::new(vec![cs.n, cs.c, cs.h, cs.w], x.clone()).unwrap()],
            Some(c0) => {
                attrs["fused_input"] = json!({});
                let plane = cs.h * cs.w;
                let (mut a, mut bb) = (Vec::new(), Vec::new());
                for n in 0..cs.n {
                    let img = &x[n * cs.c * plane..(n + 1) * cs.c * plane];
                    a.extend_from_slice(&img[..c0 * plane]);
                    bb.extend_from_slice(&img[c0 * plane..]);
                }
                vec![
                    Tensor::new(vec![cs.n, c0, cs.h, cs.w], a).unwrap(),
                    Tensor::new(vec![cs.n, cs.c - c0, cs.h, cs.w], bb).unwrap(),
                ]
            }
        };
        let op = if cs.transposed {
            "conv_transpose2d"
        } else {
            "conv2d"
        };
        let params = [
            (
                "weight",
                ParamTensor {
                    shape: wshape,
                    data: w.clone(),
                },
            ),
            (
                "bias",
                ParamTensor {
                    shape: vec![cs.o],
                    data: b.clone(),
                },
            ),
        ];
        let graph = testing::one_node_graph(op, inputs.len(), 1, attrs, &params);
        let (mut out, ran) =
            testing::run_graph_on(ctx, graph, &inputs).unwrap_or_else(|e| panic!("{cs:?}: {e}"));
        let want = reference(cs, &x, &w, &b);
        (
            out.remove(0),
            want,
            ran.into_iter().map(|(_, v)| v).collect(),
        )
    }

    fn cases() -> Vec<Case> {
        let mut out = Vec::new();
        // 3x3, batch 2, odd sizes, channels not a multiple of 4.
        let mut c = conv(2, 131, 5, 7, 130, 3);
        c.act = "relu";
        out.push(c);
        // Strided, fewer output channels than a workgroup's.
        let mut c = conv(1, 257, 7, 9, 61, 3);
        c.stride = [2, 2];
        out.push(c);
        // A 3x5 window, dilated along H, asymmetric padding.
        let mut c = conv(1, 150, 6, 5, 101, 3);
        c.k = [3, 5];
        c.dilation = [2, 1];
        c.padding = [2, 1];
        c.act = "sigmoid";
        out.push(c);
        // 1x1.
        let mut c = conv(2, 515, 3, 4, 258, 1);
        c.padding = [0, 0];
        out.push(c);
        // A fused concat (PENet's geometry: the features, then 3 coordinate channels).
        let mut c = conv(2, 131, 3, 5, 259, 3);
        c.concat = Some(128);
        c.act = "relu";
        out.push(c);
        // conv_transpose2d: PENet's decoder (k5 s2 p2 op1), batch 2.
        let mut c = conv(2, 200, 3, 4, 30, 5);
        c.transposed = true;
        c.stride = [2, 2];
        c.padding = [2, 2];
        c.output_padding = [1, 1];
        c.act = "relu";
        out.push(c);
        // Stride 3, dilation 2 (phases with taps spaced by the dilation), output padding on H.
        let mut c = conv(1, 260, 4, 3, 57, 3);
        c.transposed = true;
        c.stride = [3, 3];
        c.padding = [1, 2];
        c.dilation = [2, 2];
        c.output_padding = [1, 0];
        out.push(c);
        out
    }

    /// Every deep variant, forced, on every case (and the default, which is deep at these
    /// sizes): within 1e-5 relative L2 of the f64 reference.
    #[test]
    fn conv_deep_matches_reference() {
        let mut rng = Rng::fresh("conv_deep_matches_reference");
        let mut worst = 0f64;
        for tile in TILES {
            let name = tile.name();
            let ctx = forcing(Some(&name));
            for cs in cases() {
                let (got, want, ran) = run(&cs, &ctx, &mut rng);
                assert_eq!(ran, [name.clone()], "{cs:?}: ran {ran:?}");
                assert_close(&format!("{name} {cs:?}"), &got, &want, 1e-5);
                worst = worst.max(rel_l2(&got.data, &want.data));
            }
        }
        eprintln!("conv_deep_matches_reference: worst relative L2 error {worst:.2e}");
    }

    /// What the tuner does after timing a node where the deep kernel lost: its laid-out weights
    /// go (not when deep won), a session already running it is unaffected, and a later one lays
    /// them out again with the same result; conv2d and conv_transpose2d alike.
    #[test]
    fn released_deep_weights_are_laid_out_again_on_next_use() {
        use crate::exec::{Model, Session};
        let mut rng = Rng::fresh("released_deep_weights_are_laid_out_again_on_next_use");
        let ctx = forcing(None);
        let (c, o) = (128, 130);
        for (op, other) in [("conv2d", "o8p8r1"), ("conv_transpose2d", "tiled")] {
            let wshape = if op == "conv2d" {
                [o, c, 3, 3]
            } else {
                [c, o, 3, 3]
            };
            let w = ParamTensor {
                shape: wshape.to_vec(),
                data: rng.vec(c * o * 9, -0.1, 0.1),
            };
            let graph =
                testing::one_node_graph(op, 1, 1, json!({"padding": [1, 1]}), &[("weight", w)]);
            let model = Model::from_graph(&ctx, graph, "deep release test").unwrap();
            let x = Tensor::new(vec![1, c, 4, 4], rng.vec(c * 16, -1.0, 1.0)).unwrap();
            let node = &model.nodes[0].op;
            assert_eq!(
                node.release_unchosen(other),
                0,
                "{op}: nothing was laid out yet"
            );
            let mut first = Session::for_inputs(&model, &[("in0", &x)]).unwrap();
            assert_eq!(first.variants()[0].1, TILES[0].name(), "{op}");
            let want = first.run(&[("in0", &x)]).unwrap().remove(0).1;
            assert_eq!(node.release_unchosen(&TILES[1].name()), 0, "{op}: deep won");
            let released = node.release_unchosen(other);
            assert!(
                released >= (c * o * 9 * 4) as u64,
                "{op}: released {released} bytes"
            );
            assert_eq!(node.release_unchosen(other), 0, "{op}: released twice");
            let again = first.run(&[("in0", &x)]).unwrap().remove(0).1;
            assert_eq!(
                again.data, want.data,
                "{op}: the running session lost its buffers"
            );
            let mut later = Session::for_inputs(&model, &[("in0", &x)]).unwrap();
            let relaid = later.run(&[("in0", &x)]).unwrap().remove(0).1;
            assert_eq!(relaid.data, want.data, "{op}: laid out again, it differs");
            assert!(node.release_unchosen(other) > 0, "{op}: not laid out again");
        }
    }

    /// The default: deep (8 x 4, then 4 x 4) at few output pixels, the tiled kernels beyond.
    #[test]
    fn conv_deep_is_the_default_at_few_pixels_only() {
        let mut rng = Rng::fresh("conv_deep_is_the_default_at_few_pixels_only");
        let ctx = forcing(None);
        for (h, w, want) in [
            (4, 4, Some(TILES[0].name())),
            (8, 16, Some(TILES[1].name())),
            (17, 13, None),
        ] {
            assert!(h * w <= DEFAULT_MAX_PIXELS[1] || want.is_none());
            for transposed in [false, true] {
                let mut cs = conv(1, 128, h, w, 130, 3);
                if transposed {
                    // Stride 1: the output is the input's size.
                    cs.transposed = true;
                }
                let (got, want_t, ran) = run(&cs, &ctx, &mut rng);
                assert_close(&format!("{cs:?}"), &got, &want_t, 1e-5);
                match &want {
                    Some(v) => assert_eq!(&ran, &[v.clone()], "{cs:?}"),
                    None => assert!(
                        !ran.iter().any(|v| v.starts_with("deep")),
                        "{cs:?}: {ran:?}"
                    ),
                }
            }
        }
    }
}
