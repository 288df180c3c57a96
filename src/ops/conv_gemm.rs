//! 1x1 convolutions as a matrix product (`shaders/conv_gemm.wgsl`): an implementation of
//! `conv2d` for 1x1, stride-1, unpadded, undilated, ungrouped plain convolutions with any of
//! conv2d's activations. Per image, X `[C, H·W]` is a matrix and Y `[O, H·W]` = W `[O, C]` · X,
//! plus the bias, then the activation. `ops::conv` offers it to the tuner (variants `gemm_*`)
//! where [`applies`] says it can; the tuner times it against the direct tiles.
//!
//! An invocation computes OT output channels × PT pixels (PT / 4 vec4s, each next to the
//! neighbouring lanes' ones, rows ignored), and keeps no per-input-channel partial sums (a 1x1 window has one tap per channel), so its
//! registers all hold outputs. The weights are laid out by [`super::conv::upload_chunks`]; the
//! products are summed in input-channel order as the direct kernel sums them, so on lavapipe the
//! outputs are bit-identical to `conv2d`'s (tested) as long as both fit the input channels in
//! one weight chunk (up to 4096 / (OT / 4) channels; beyond, the chunks' sums are added in
//! another grouping: one rounding per chunk boundary).

use super::conv::{upload_chunks, Chunk};
use super::kernel::uniform_struct;
use super::{compile, Bind, BuildCtx, KernelDef, Shape, Step, Uniform, UniformDecl};
use crate::device::tune::source_hash;
use crate::device::Context;
use crate::error::{Error, Result};
use crate::graph::ParamTensor;
use std::sync::Arc;

const FAMILY: &str = "conv_gemm";
const WGSL: &str = concat!(
    include_str!("../../shaders/activation.wgsl"),
    include_str!("../../shaders/conv_gemm.wgsl")
);

/// Invocations per workgroup (the shader's `WG_SIZE`).
const WG: u32 = 64;

uniform_struct! {
    struct GemmParams {
        c: u32,
        hw: u32,
        o: u32,
        nslots: u32,
        zsplit: u32,
        beta: f32,
        threshold: f32,
        ct0: u32,
        ci0: u32,
        cic: u32,
        flags: u32,
        _pad: u32,
    }
}

const fn gemm_kernel(entry: &'static str) -> KernelDef {
    KernelDef {
        family: FAMILY,
        wgsl: WGSL,
        entry,
        uniform: UniformDecl::of::<GemmParams>(),
        bindings: 5,
        workgroup_size: WG,
    }
}

/// vec4 loads and stores along the pixels: H·W a multiple of 4.
static CONV1X1_GEMM_X4: KernelDef = gemm_kernel("conv1x1_gemm_x4_f32");
/// Scalar loads and stores: any H·W.
static CONV1X1_GEMM: KernelDef = gemm_kernel("conv1x1_gemm_f32");

pub(crate) static KERNELS: &[&KernelDef] = &[&CONV1X1_GEMM_X4, &CONV1X1_GEMM];

/// Whether the GEMM kernel can compute this conv2d: a 1x1 window, stride 1, no padding,
/// dilation 1 (irrelevant for 1x1 but kept exact), one group, a plain (not gated) convolution
/// of an input that is not upsampled on the fly.
pub(crate) fn applies(
    k: [usize; 2],
    stride: [usize; 2],
    padding: [usize; 2],
    groups: usize,
    plain: bool,
    up: usize,
) -> bool {
    plain && k == [1, 1] && stride == [1, 1] && padding == [0, 0] && groups == 1 && up == 1
}

/// One register tile: OT = 4 · `ov` output channels × PT = 4 · `pv` pixels.
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
struct GemmTile {
    ov: usize,
    pv: usize,
}

impl GemmTile {
    fn name(self) -> String {
        format!("gemm_o{}p{}", 4 * self.ov, 4 * self.pv)
    }
}

/// The tiles offered for `o` output channels, the likeliest first: as many channels as the
/// layer has up to 16, at 32 to 64 f32 accumulators per invocation (lavapipe keeps one f32 of
/// each of 8 invocations per 256-bit register), and one with twice the pixels.
fn tiles_for(o: usize) -> Vec<GemmTile> {
    match o {
        0..=4 => vec![GemmTile { ov: 1, pv: 4 }, GemmTile { ov: 1, pv: 2 }],
        5..=8 => vec![GemmTile { ov: 2, pv: 2 }, GemmTile { ov: 2, pv: 4 }],
        _ => vec![
            GemmTile { ov: 4, pv: 2 },
            GemmTile { ov: 2, pv: 4 },
            GemmTile { ov: 4, pv: 1 },
        ],
    }
}

/// The weights and bias laid out for one channel-tile width.
struct GemmLayout {
    ov: usize,
    chunks: Vec<Chunk>,
    bias: Arc<wgpu::Buffer>,
}

/// One variant: a tile shape over its weight layout (shared by the variants of its width).
pub(crate) struct Conv1x1Gemm {
    tile: GemmTile,
    layout: Arc<GemmLayout>,
    c: usize,
    o: usize,
    /// The activation's `ACT` code (`conv::activation_code`).
    act: u32,
    beta: f32,
    threshold: f32,
}

/// The variants for the 1x1 `weight` `[O, C, 1, 1]` (and `bias` `[O]`), `activation` one of
/// conv2d's plain ones. Kernels are compiled on first use ([`Conv1x1Gemm::encode`]).
pub(crate) fn build(
    ctx: &BuildCtx,
    weight: &ParamTensor,
    bias: Option<&ParamTensor>,
    activation: &str,
    beta: f32,
    threshold: f32,
) -> Result<Vec<Conv1x1Gemm>> {
    if weight.shape.len() != 4 || weight.shape[2..] != [1, 1] {
        return Err(ctx.err(format!(
            "the 1x1 GEMM kernel needs a weight [O, C, 1, 1], got {:?}",
            weight.shape
        )));
    }
    let act = super::conv::activation_code(activation).ok_or_else(|| {
        ctx.err(format!(
            "the 1x1 GEMM kernel has no activation '{activation}'"
        ))
    })?;
    let [o, c] = [weight.shape[0], weight.shape[1]];
    let tiles = tiles_for(o);
    let mut layouts: Vec<Arc<GemmLayout>> = Vec::new();
    let mut out = Vec::with_capacity(tiles.len());
    for tile in tiles {
        let layout = match layouts.iter().find(|l| l.ov == tile.ov) {
            Some(l) => l.clone(),
            None => {
                let ot = 4 * tile.ov;
                let tpg = o.div_ceil(ot);
                let mut bt = vec![0f32; tpg * ot];
                if let Some(b) = bias {
                    bt[..o].copy_from_slice(&b.data);
                }
                let l = Arc::new(GemmLayout {
                    ov: tile.ov,
                    chunks: upload_chunks(ctx.gpu, &ctx.node.name, weight, 1, tpg, tile.ov)?,
                    bias: ctx.upload(&format!("gemm_bias_o{ot}"), &bt)?,
                });
                layouts.push(l.clone());
                l
            }
        };
        out.push(Conv1x1Gemm {
            tile,
            layout,
            c,
            o,
            act,
            beta,
            threshold,
        });
    }
    Ok(out)
}

/// The shader's hash, for the tuning cache's key of the convolutions that offer it.
pub(crate) fn shader_hash() -> u32 {
    source_hash(WGSL)
}

impl Conv1x1Gemm {
    /// The tuner's name of this variant (`gemm_o16p8`: 16 channels × 8 pixels).
    pub(crate) fn name(&self) -> String {
        self.tile.name()
    }

    /// The dispatches for input `[N, C, H, W]` and output `[N, O, H, W]` (shapes checked by
    /// conv2d), compiling the kernel for this tile and H·W's alignment on first use.
    pub(crate) fn encode(
        &self,
        gpu: &Context,
        inputs: &[Shape],
        outputs: &[Shape],
    ) -> Result<Vec<Step>> {
        let [n, c, h, w] = [inputs[0][0], inputs[0][1], inputs[0][2], inputs[0][3]];
        if c != self.c || outputs[0] != [n, self.o, h, w] {
            return Err(Error::Gpu(format!(
                "conv2d variant '{}' computes [N, {}, H, W] -> [N, {}, H, W], asked for {:?} -> {:?}",
                self.name(),
                self.c,
                self.o,
                inputs[0],
                outputs[0]
            )));
        }
        let hw = h * w;
        let def = if hw % 4 == 0 {
            &CONV1X1_GEMM_X4
        } else {
            &CONV1X1_GEMM
        };
        let kernel = compile(
            gpu,
            def,
            &[
                ("OV", self.tile.ov as f64),
                ("PV", self.tile.pv as f64),
                ("ACT", self.act as f64),
            ],
        )?;
        // Pixels in vec4 slots; a workgroup covers WG · PV of them (see the shader).
        let nslots = hw.div_ceil(4);
        let groups_px = nslots.div_ceil(WG as usize * self.tile.pv).max(1);
        let gx = groups_px.min(65535);
        let zsplit = groups_px.div_ceil(gx);
        Ok(self
            .layout
            .chunks
            .iter()
            .map(|ch| {
                let flags = u32::from(ch.ci0 == 0) | (u32::from(ch.ci0 + ch.cic >= self.c) << 1);
                let params = GemmParams {
                    c: c as u32,
                    hw: hw as u32,
                    o: self.o as u32,
                    nslots: nslots as u32,
                    zsplit: zsplit as u32,
                    beta: self.beta,
                    threshold: self.threshold,
                    ct0: ch.ct0 as u32,
                    ci0: ch.ci0 as u32,
                    cic: ch.cic as u32,
                    flags,
                    _pad: 0,
                };
                Step::Dispatch {
                    kernel: kernel.clone(),
                    uniform: Uniform::of(&params),
                    binds: vec![
                        Bind::Input(0),
                        Bind::Param(ch.buffer.clone()),
                        Bind::Param(self.layout.bias.clone()),
                        Bind::Output(0),
                    ],
                    workgroups: [gx as u32, ch.tiles as u32, (n * zsplit) as u32],
                }
            })
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::{tiles_for, CONV1X1_GEMM, CONV1X1_GEMM_X4};
    use crate::device::Context;
    use crate::exec::{Model, Session, Tensor};
    use crate::graph::ParamTensor;
    use crate::ops::Step;
    use crate::testing::{self, forcing, Rng};
    use serde_json::json;
    use std::sync::Arc;

    #[derive(Clone, Copy, Debug)]
    struct Case {
        n: usize,
        c: usize,
        h: usize,
        w: usize,
        o: usize,
        bias: bool,
        act: &'static str,
    }

    fn case(n: usize, c: usize, h: usize, w: usize, o: usize) -> Case {
        Case {
            n,
            c,
            h,
            w,
            o,
            bias: true,
            act: "none",
        }
    }

    fn params_of(cs: &Case, rng: &mut Rng) -> Vec<(&'static str, ParamTensor)> {
        let bound = 1.0 / (cs.c as f32).sqrt();
        let mut p = vec![(
            "weight",
            ParamTensor {
                shape: vec![cs.o, cs.c, 1, 1],
                data: rng.vec(cs.o * cs.c, -bound, bound),
            },
        )];
        if cs.bias {
            p.push((
                "bias",
                ParamTensor {
                    shape: vec![cs.o],
                    data: rng.vec(cs.o, -0.5, 0.5),
                },
            ));
        }
        p
    }

    /// f64 1x1 convolution, then the activation (softplus with beta 1, threshold 20); and per
    /// output the sum of its terms' magnitudes (|bias| + Σ |x·w|), which bounds f32's rounding.
    fn reference(cs: &Case, x: &Tensor, params: &[(&str, ParamTensor)]) -> (Tensor, Vec<f32>) {
        let hw = cs.h * cs.w;
        let w = &params[0].1.data;
        let mut y = Tensor::zeros(vec![cs.n, cs.o, cs.h, cs.w]);
        let mut terms = vec![0f32; y.data.len()];
        for n in 0..cs.n {
            for oc in 0..cs.o {
                for p in 0..hw {
                    let mut s = params.get(1).map_or(0.0, |b| b.1.data[oc] as f64);
                    let mut t = s.abs();
                    for ci in 0..cs.c {
                        let xw = x.data[(n * cs.c + ci) * hw + p] as f64 * w[oc * cs.c + ci] as f64;
                        s += xw;
                        t += xw.abs();
                    }
                    let v = testing::activation_ref(cs.act, s, 1.0, 20.0);
                    y.data[(n * cs.o + oc) * hw + p] = v as f32;
                    terms[(n * cs.o + oc) * hw + p] = t as f32;
                }
            }
        }
        (y, terms)
    }

    /// `got` against [`reference`]: ‖got − want‖₂ / ‖terms‖₂ within `tol`. Relative to the
    /// terms, not to `want`, so that a sum that nearly cancels (one output, x·w ≈ −bias: 1.9e-5
    /// "relative" error on one CI seed) does not fail a correct kernel; a wrong one is still off
    /// by about the terms' size.
    fn assert_matches(label: &str, got: &Tensor, (want, terms): &(Tensor, Vec<f32>), tol: f64) {
        assert_eq!(got.shape, want.shape, "{label}: shape");
        let norm = |v: &mut dyn Iterator<Item = f64>| v.map(|d| d * d).sum::<f64>().sqrt();
        let diff = norm(
            &mut got
                .data
                .iter()
                .zip(&want.data)
                .map(|(&a, &b)| a as f64 - b as f64),
        );
        let scale = norm(&mut terms.iter().map(|&t| t as f64));
        let err = if scale > 0.0 { diff / scale } else { diff };
        assert!(
            err <= tol,
            "{label}: error {err:.3e} of the terms' size > {tol:.1e}"
        );
    }

    /// Runs `cs` on `ctx`; the output and the variant its node ran (None: the default).
    fn run(
        ctx: &Arc<Context>,
        cs: &Case,
        params: &[(&str, ParamTensor)],
        x: &Tensor,
    ) -> (Tensor, Option<String>) {
        let graph = testing::one_node_graph("conv2d", 1, 1, json!({"activation": cs.act}), params);
        let (mut out, variants) = testing::run_graph_on(ctx, graph, std::slice::from_ref(x))
            .unwrap_or_else(|e| panic!("{cs:?}: {e}"));
        (out.remove(0), variants.into_iter().next().map(|(_, v)| v))
    }

    /// C and O not multiples of 4 (one and several channel tiles, fewer channels than a tile),
    /// odd H·W, H·W a multiple of 4 with W not, batch 2.
    fn awkward_cases() -> Vec<Case> {
        let mut cases = Vec::new();
        for (n, c, h, w, o) in [
            (2, 5, 9, 23, 13),
            (1, 3, 4, 7, 3),
            (2, 37, 5, 11, 29),
            (1, 6, 3, 12, 7),
            (1, 1, 1, 1, 1),
            (2, 13, 7, 9, 16),
            (1, 32, 6, 14, 1),
        ] {
            cases.push(case(n, c, h, w, o));
        }
        let mut cs = case(1, 9, 5, 13, 10);
        cs.bias = false;
        cases.push(cs);
        for act in ["relu", "sigmoid", "softplus"] {
            let mut cs = case(2, 7, 3, 5, 9);
            cs.act = act;
            cases.push(cs);
        }
        cases
    }

    /// Every GEMM tile shape, forced in turn, on awkward shapes: the node runs it (the session
    /// reports it and its steps are the GEMM kernels, vec4 where H·W % 4 == 0), it matches the
    /// f64 reference, and it is bit-identical to the direct kernel (the default) on lavapipe.
    #[test]
    fn conv1x1_gemm_matches_reference() {
        let mut rng = Rng::fresh("conv1x1_gemm_matches_reference");
        let direct = forcing(None);
        let cases = awkward_cases();
        let mut names: Vec<String> = Vec::new();
        for o in [1, 8, 16] {
            for t in tiles_for(o) {
                if !names.contains(&t.name()) {
                    names.push(t.name());
                }
            }
        }
        let mut ran = std::collections::BTreeSet::new();
        for name in &names {
            let ctx = forcing(Some(name));
            for cs in &cases {
                let params = params_of(cs, &mut rng);
                let x = Tensor::new(
                    vec![cs.n, cs.c, cs.h, cs.w],
                    rng.vec(cs.n * cs.c * cs.h * cs.w, -1.0, 1.0),
                )
                .unwrap();
                let (got, variant) = run(&ctx, cs, &params, &x);
                let label = format!("{name} {cs:?}");
                assert_matches(&label, &got, &reference(cs, &x, &params), 1e-5);
                let (want, default) = run(&direct, cs, &params, &x);
                assert_eq!(default, None, "{label}: the default context tuned");
                if variant.as_deref() != Some(name.as_str()) {
                    continue; // this O is not offered the tile
                }
                ran.insert(name.clone());
                assert!(
                    got.data
                        .iter()
                        .zip(&want.data)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{label}: differs from the direct kernel (same summation order)"
                );
                // The steps really are the GEMM kernels, of the right load width.
                let graph =
                    testing::one_node_graph("conv2d", 1, 1, json!({"activation": cs.act}), &params);
                let model = Model::from_graph(&ctx, graph, "t").unwrap();
                let shape = vec![cs.n, cs.c, cs.h, cs.w];
                let out = model.nodes[0].op.output_shapes(&[shape.clone()]).unwrap();
                let steps = model.nodes[0]
                    .op
                    .encode_variant(&ctx, &[shape], &out, name)
                    .unwrap();
                let want_def = if cs.h * cs.w % 4 == 0 {
                    &CONV1X1_GEMM_X4
                } else {
                    &CONV1X1_GEMM
                };
                assert!(
                    steps.iter().all(|s| matches!(s, Step::Dispatch { kernel, .. } if std::ptr::eq(kernel.def, want_def))),
                    "{label}: not {}",
                    want_def.entry
                );
            }
        }
        assert_eq!(ran.len(), names.len(), "never ran: {names:?} vs {ran:?}");
    }

    /// Input channels over one weight chunk (4096 / 4 = 1024 for 16-channel tiles): the chunks'
    /// sums add to the output; bias and activation once, in the last.
    #[test]
    fn conv1x1_gemm_chunked_channels_match_reference() {
        let mut rng = Rng::fresh("conv1x1_gemm_chunked_channels_match_reference");
        let ctx = forcing(Some("gemm_o16p8"));
        for (c, o, act) in [(1100, 20, "relu"), (2100, 9, "none")] {
            let mut cs = case(2, c, 3, 5, o);
            cs.act = act;
            let params = params_of(&cs, &mut rng);
            let x = Tensor::new(
                vec![cs.n, cs.c, cs.h, cs.w],
                rng.vec(cs.n * cs.c * cs.h * cs.w, -1.0, 1.0),
            )
            .unwrap();
            let (got, variant) = run(&ctx, &cs, &params, &x);
            assert_eq!(variant.as_deref(), Some("gemm_o16p8"), "{cs:?}");
            assert_matches(&format!("{cs:?}"), &got, &reference(&cs, &x, &params), 1e-5);
        }
    }

    /// Nothing but 1x1, stride-1, unpadded, ungrouped plain convolutions offers the GEMM
    /// variants; with the tuner off and nothing forced, none is built.
    #[test]
    fn conv1x1_gemm_offered_only_where_it_applies() {
        use super::applies;
        assert!(applies([1, 1], [1, 1], [0, 0], 1, true, 1));
        assert!(!applies([1, 1], [2, 2], [0, 0], 1, true, 1));
        assert!(!applies([1, 1], [1, 1], [1, 1], 1, true, 1));
        assert!(!applies([1, 1], [1, 1], [0, 0], 2, true, 1));
        assert!(!applies([3, 3], [1, 1], [0, 0], 1, true, 1));
        assert!(!applies([1, 1], [1, 1], [0, 0], 1, false, 1));
        assert!(!applies([1, 1], [1, 1], [0, 0], 1, true, 2));
        let ctx = forcing(Some("gemm_o8p8"));
        let w = |o: usize, c: usize, k: usize| ParamTensor {
            shape: vec![o, c, k, k],
            data: vec![0.1; o * c * k * k],
        };
        for (attrs, weight, offered) in [
            (json!({}), w(8, 4, 1), true),
            (json!({"stride": [2, 2]}), w(8, 4, 1), false),
            (json!({"padding": [1, 1]}), w(8, 4, 1), false),
            (json!({"groups": 2}), w(8, 2, 1), false),
            (json!({"padding": [1, 1]}), w(8, 4, 3), false),
        ] {
            let graph =
                testing::one_node_graph("conv2d", 1, 1, attrs.clone(), &[("weight", weight)]);
            let model = Model::from_graph(&ctx, graph, "t").unwrap();
            let x = Tensor::zeros(vec![1, 4, 8, 8]);
            let session = Session::for_inputs(&model, &[("in0", &x)]).unwrap();
            let names: Vec<String> = session
                .variant_options()
                .into_iter()
                .flat_map(|(_, v)| v)
                .collect();
            assert_eq!(
                names.iter().any(|v| v == "gemm_o8p8"),
                offered,
                "{attrs}: {names:?}"
            );
        }
        let graph = testing::one_node_graph("conv2d", 1, 1, json!({}), &[("weight", w(8, 4, 1))]);
        let model = Model::from_graph(&forcing(None), graph, "t").unwrap();
        let x = Tensor::zeros(vec![1, 4, 8, 8]);
        let session = Session::for_inputs(&model, &[("in0", &x)]).unwrap();
        let names: Vec<String> = session
            .variant_options()
            .into_iter()
            .flat_map(|(_, v)| v)
            .collect();
        assert!(!names.iter().any(|v| v.starts_with("gemm")), "{names:?}");
    }
}
