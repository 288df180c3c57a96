//! Winograd F(m x m, 3x3), m = 2 or 4 (`shaders/winograd.wgsl`): an implementation of `conv2d`
//! for 3x3, stride-1, dilation-1, ungrouped convolutions with any padding and any of conv2d's
//! activations. `ops::conv` builds it in place of the direct kernel where [`applies`] says it can.
//!
//! The filters are transformed once, here, at load (U = G g G^T in f64, stored f32) and laid
//! out into 64 KiB uniform chunks as `ops::conv` does; the input and output transforms are fused
//! into the kernel, so no transformed tensor is ever written. An invocation computes two
//! horizontally adjacent m x m tiles for 8 output channels. Per output and input channel, F2
//! does 4 multiply-adds and F4 2.25 against the direct kernel's 9; F4's transforms have larger
//! coefficients (up to 8 and 1/24) and so more rounding error (the error table per model and the
//! timings: BENCHMARKS.md, "Winograd").

use super::conv::{upload_chunks, Chunk, SourceGeometry};
use super::kernel::uniform_struct;
use super::{
    compile, nchw, upload_f32, window_out_2d, Bind, KernelDef, Op, Shape, Step, Uniform,
    UniformDecl,
};
use crate::device::{Context, Kernel};
use crate::error::{Error, Result};
use crate::graph::ParamTensor;
use std::sync::Arc;

const FAMILY: &str = "winograd";
const WGSL: &str = concat!(
    include_str!("../../shaders/activation.wgsl"),
    include_str!("../../shaders/winograd.wgsl")
);

/// Invocations per workgroup (the shader's `WG_SIZE`).
const WG: u32 = 64;

uniform_struct! {
    struct WinogradParams {
        c: u32,
        h: u32,
        w: u32,
        hout: u32,
        wout: u32,
        o: u32,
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
        _p1: u32,
        _p2: u32,
    }
}

static CONV2D_WINOGRAD: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "conv2d_winograd_f32",
    uniform: UniformDecl::of::<WinogradParams>(),
    bindings: 5,
    workgroup_size: WG,
};

pub(crate) static KERNELS: &[&KernelDef] = &[&CONV2D_WINOGRAD];

/// Whether Winograd F(m x m, 3x3) can compute this conv2d: a 3x3 window, stride 1, dilation 1,
/// one group, a plain (not gated) convolution. Any padding and activation.
pub(crate) fn applies(
    k: [usize; 2],
    stride: [usize; 2],
    dilation: [usize; 2],
    groups: usize,
    plain: bool,
) -> bool {
    plain && k == [3, 3] && stride == [1, 1] && dilation == [1, 1] && groups == 1
}

/// G (T x 3) of F(m, 3) for the interpolation points 0, ±1 (m = 2) and 0, ±1, ±2 (m = 4),
/// both with the point at infinity (Lavin & Gray's matrices).
fn g_matrix(m: usize) -> Vec<[f64; 3]> {
    if m == 2 {
        vec![
            [1.0, 0.0, 0.0],
            [0.5, 0.5, 0.5],
            [0.5, -0.5, 0.5],
            [0.0, 0.0, 1.0],
        ]
    } else {
        vec![
            [0.25, 0.0, 0.0],
            [-1.0 / 6.0, -1.0 / 6.0, -1.0 / 6.0],
            [-1.0 / 6.0, 1.0 / 6.0, -1.0 / 6.0],
            [1.0 / 24.0, 1.0 / 12.0, 1.0 / 6.0],
            [1.0 / 24.0, -1.0 / 12.0, 1.0 / 6.0],
            [0.0, 0.0, 1.0],
        ]
    }
}

/// U = G g G^T of one 3x3 filter, row-major T x T, in f64.
fn transform_filter(g: &[f32], gm: &[[f64; 3]]) -> Vec<f64> {
    let t = gm.len();
    // G g: T x 3.
    let mut gg = vec![[0f64; 3]; t];
    for (r, row) in gm.iter().enumerate() {
        for c in 0..3 {
            gg[r][c] = (0..3).map(|k| row[k] * g[k * 3 + c] as f64).sum();
        }
    }
    let mut u = vec![0f64; t * t];
    for r in 0..t {
        for (c, gc) in gm.iter().enumerate() {
            u[r * t + c] = (0..3).map(|k| gg[r][k] * gc[k]).sum();
        }
    }
    u
}

/// One uniform buffer of transformed filters: channel tiles `ct0 .. ct0 + tiles`, input channels
/// `ci0 .. ci0 + cic`.
pub(crate) struct Winograd {
    kernel: Arc<Kernel>,
    /// The kernel's override constants (a fused source's kernel adds FUSE).
    constants: Vec<(&'static str, f64)>,
    chunks: Vec<Chunk>,
    bias: Arc<wgpu::Buffer>,
    /// Output tile side.
    m: usize,
    /// Output tiles per invocation along W.
    tx: usize,
    c: usize,
    o: usize,
    padding: [usize; 2],
    beta: f32,
    threshold: f32,
}

/// Builds the op of conv2d node `node` for the filter `weight` `[O, C, 3, 3]` (and `bias`
/// `[O]`); `act` is conv2d's activation code (`conv::activation_code`, with `beta` and
/// `threshold`). `ops::conv` calls it on the variant's first use, not at load.
#[allow(clippy::too_many_arguments)]
pub(crate) fn build(
    gpu: &Context,
    node: &str,
    m: usize,
    weight: &ParamTensor,
    bias: Option<&ParamTensor>,
    padding: [usize; 2],
    act: u32,
    beta: f32,
    threshold: f32,
) -> Result<Winograd> {
    let err = |msg: String| Error::graph(node, format!("conv2d: {msg}"));
    if m != 2 && m != 4 {
        return Err(err(format!(
            "Winograd F(m x m, 3x3) needs m = 2 or 4, got {m}"
        )));
    }
    if weight.shape.len() != 4 || weight.shape[2..] != [3, 3] {
        return Err(err(format!(
            "Winograd F({m}x{m}, 3x3) needs a 3x3 weight [O, C, 3, 3], got {:?}",
            weight.shape
        )));
    }
    if act as usize >= super::conv::ACTIVATIONS.len() {
        return Err(err(format!("Winograd: unknown activation code {act}")));
    }
    let [o, c] = [weight.shape[0], weight.shape[1]];
    let t = m + 2;
    let ov = if o <= 4 { 1 } else { 2 };
    // Two tiles per invocation share each filter read: on lavapipe, where a uniform read at a
    // dynamic offset is a gather, F2 and F4 ran 1.5x faster than with one (BENCHMARKS.md).
    let tx = 2;
    let ot = 4 * ov;
    let tiles = o.div_ceil(ot);

    let gm = g_matrix(m);
    // U = G g G^T per (output, input) channel pair, laid out as a [O, C, T, T] weight in
    // conv's uniform chunks (the kernel reads them the way conv reads its taps).
    let u = ParamTensor {
        shape: vec![o, c, t, t],
        data: (0..o * c)
            .flat_map(|k| transform_filter(&weight.data[k * 9..k * 9 + 9], &gm))
            .map(|v| v as f32)
            .collect(),
    };
    let label = format!("{node}/wino{m}");
    let chunks = upload_chunks(gpu, &label, &u, 1, tiles, ov)?;
    let mut bt = vec![0f32; tiles * ot];
    if let Some(b) = bias {
        bt[..o].copy_from_slice(&b.data);
    }
    let constants = vec![
        ("M", m as f64),
        ("OV", ov as f64),
        ("TX", tx as f64),
        ("ACT", act as f64),
    ];
    let kernel = compile(gpu, &CONV2D_WINOGRAD, &constants)?;
    Ok(Winograd {
        kernel,
        constants,
        chunks,
        bias: upload_f32(gpu, &format!("{label}/bias"), &bt)?,
        m,
        tx,
        c,
        o,
        padding,
        beta,
        threshold,
    })
}

impl Op for Winograd {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        let [n, c, h, w] = nchw(&inputs[0], "input")?;
        if c != self.c {
            return Err(format!(
                "input has {c} channels, but weight [{}, {}, 3, 3] needs {}",
                self.o, self.c, self.c
            ));
        }
        let [ho, wo] = window_out_2d([h, w], [3, 3], [1, 1], self.padding, [1, 1])?;
        Ok(vec![vec![n, self.o, ho, wo]])
    }

    /// The direct convolution's count (what the layer computes), not the transformed one.
    fn flops(&self, _: &[Shape], outputs: &[Shape]) -> u64 {
        2 * outputs[0].iter().product::<usize>() as u64 * (self.c * 9) as u64
    }

    fn encode(&self, inputs: &[Shape], outputs: &[Shape]) -> Vec<Step> {
        self.encode_range(&inputs[0], outputs, 0, 0, inputs[0][1], None)
    }
}

impl Winograd {
    /// Bytes of the transformed filters and the bias on the device.
    pub(crate) fn weight_bytes(&self) -> u64 {
        self.chunks.iter().map(|c| c.buffer.size()).sum::<u64>() + self.bias.size()
    }

    /// The kernel reading a fused input's transformed source (`FUSE` = `mode`: 1 nearest, 2
    /// bilinear), compiled on first use.
    pub(crate) fn fused_kernel(&self, gpu: &Context, mode: u32) -> Result<Arc<Kernel>> {
        let mut c = self.constants.clone();
        c.push(("FUSE", mode as f64));
        compile(gpu, &CONV2D_WINOGRAD, &c)
    }

    /// The dispatches summing input channels `start .. start + len` (of the conv's `input`
    /// `[N, C, H, W]`), read from the node's input `bind`, which holds just those channels
    /// (ops::conv's fused input; the whole input: 0, 0, C). Chunks are split where they straddle
    /// `start` or `start + len` (see `shaders/conv.wgsl`, "Fused input"). `fused`: the bound
    /// tensor is a transformed source, read with that kernel ([`Winograd::fused_kernel`]).
    pub(crate) fn encode_range(
        &self,
        input: &Shape,
        outputs: &[Shape],
        bind: usize,
        start: usize,
        len: usize,
        fused: Option<(&Arc<Kernel>, &SourceGeometry)>,
    ) -> Vec<Step> {
        let kernel = fused.map_or(&self.kernel, |f| f.0);
        let g = fused.map_or(SourceGeometry::default(), |f| *f.1);
        let [n, h, w] = [input[0], input[2], input[3]];
        let [ho, wo] = [outputs[0][2], outputs[0][3]];
        let xtiles = wo.div_ceil(self.m * self.tx);
        let ntiles = ho.div_ceil(self.m) * xtiles;
        let groups_px = ntiles.div_ceil(WG as usize).max(1);
        let gx = groups_px.min(65535);
        let zsplit = groups_px.div_ceil(gx);
        let end = start + len;
        self.chunks
            .iter()
            .filter(|ch| ch.ci0 < end && ch.ci0 + ch.cic > start)
            .map(|ch| {
                let (lo, hi) = (start.max(ch.ci0), end.min(ch.ci0 + ch.cic));
                let flags = u32::from(lo == 0) | (u32::from(hi >= self.c) << 1);
                let params = WinogradParams {
                    c: len as u32,
                    h: h as u32,
                    w: w as u32,
                    hout: ho as u32,
                    wout: wo as u32,
                    o: self.o as u32,
                    xtiles: xtiles as u32,
                    ntiles: ntiles as u32,
                    zsplit: zsplit as u32,
                    pad_h: self.padding[0] as i32,
                    pad_w: self.padding[1] as i32,
                    beta: self.beta,
                    threshold: self.threshold,
                    ct0: ch.ct0 as u32,
                    // Relative to the bound tensor's first channel; wraps below 0 (cl0 undoes it).
                    ci0: (ch.ci0 as u32).wrapping_sub(start as u32),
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
                    _p1: 0,
                    _p2: 0,
                };
                Step::Dispatch {
                    kernel: kernel.clone(),
                    uniform: Uniform::of(&params),
                    binds: vec![
                        Bind::Input(bind),
                        Bind::Param(ch.buffer.clone()),
                        Bind::Param(self.bias.clone()),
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
    use super::CONV2D_WINOGRAD;
    use crate::device::Context;
    use crate::exec::{Model, Session, Tensor};
    use crate::graph::ParamTensor;
    use crate::ops::Step;
    use crate::testing::{self, rel_l2, Rng};
    use serde_json::json;
    use std::sync::{Arc, OnceLock};

    /// A device whose 3x3 stride-1 conv2d nodes run F(m x m, 3x3) (the tuner's variant
    /// `wino{m}` forced).
    fn winograd_gpu(m: usize) -> Arc<Context> {
        static F2: OnceLock<Arc<Context>> = OnceLock::new();
        static F4: OnceLock<Arc<Context>> = OnceLock::new();
        let cell = if m == 2 { &F2 } else { &F4 };
        cell.get_or_init(|| testing::forcing(Some(&format!("wino{m}"))))
            .clone()
    }

    #[derive(Clone, Copy)]
    struct Case {
        n: usize,
        c: usize,
        h: usize,
        w: usize,
        o: usize,
        padding: [usize; 2],
        bias: bool,
        act: &'static str,
        beta: f64,
        threshold: f64,
    }

    fn case(n: usize, c: usize, h: usize, w: usize, o: usize, p: usize) -> Case {
        Case {
            n,
            c,
            h,
            w,
            o,
            padding: [p, p],
            bias: true,
            act: "none",
            beta: 1.0,
            threshold: 20.0,
        }
    }

    /// Plain f64 3x3 convolution (PyTorch semantics), then the activation.
    fn reference(cs: &Case, x: &[f32], w: &[f32], b: Option<&[f32]>) -> Vec<f32> {
        let (ho, wo) = (cs.h + 2 * cs.padding[0] - 2, cs.w + 2 * cs.padding[1] - 2);
        let mut y = vec![0f32; cs.n * cs.o * ho * wo];
        for n in 0..cs.n {
            for oc in 0..cs.o {
                for oy in 0..ho {
                    for ox in 0..wo {
                        let mut s = b.map_or(0.0, |b| b[oc] as f64);
                        for ci in 0..cs.c {
                            for ky in 0..3 {
                                let iy = (oy + ky) as isize - cs.padding[0] as isize;
                                if iy < 0 || iy >= cs.h as isize {
                                    continue;
                                }
                                for kx in 0..3 {
                                    let ix = (ox + kx) as isize - cs.padding[1] as isize;
                                    if ix < 0 || ix >= cs.w as isize {
                                        continue;
                                    }
                                    let xv = x[((n * cs.c + ci) * cs.h + iy as usize) * cs.w
                                        + ix as usize]
                                        as f64;
                                    s += xv * w[((oc * cs.c + ci) * 3 + ky) * 3 + kx] as f64;
                                }
                            }
                        }
                        let v = testing::activation_ref(cs.act, s, cs.beta, cs.threshold);
                        y[((n * cs.o + oc) * ho + oy) * wo + ox] = v as f32;
                    }
                }
            }
        }
        y
    }

    /// Runs `cs` as F(m x m, 3x3) on inputs in ±`x_range`, checks that the node really is the
    /// Winograd kernel, and returns its relative L2 error against the f64 reference.
    fn run_case(m: usize, cs: &Case, rng: &mut Rng, x_range: f32) -> f64 {
        let bound = 1.0 / ((cs.c * 9) as f32).sqrt();
        let w = ParamTensor {
            shape: vec![cs.o, cs.c, 3, 3],
            data: rng.vec(cs.o * cs.c * 9, -bound, bound),
        };
        let b = ParamTensor {
            shape: vec![cs.o],
            data: rng.vec(cs.o, -0.5, 0.5),
        };
        let mut params = vec![("weight", w.clone())];
        if cs.bias {
            params.push(("bias", b.clone()));
        }
        let mut attrs = json!({"padding": cs.padding, "activation": cs.act});
        if cs.act == "softplus" {
            attrs["softplus_beta"] = json!(cs.beta);
            attrs["softplus_threshold"] = json!(cs.threshold);
        }
        let graph = testing::one_node_graph("conv2d", 1, 1, attrs, &params);
        let model = Model::from_graph(&winograd_gpu(m), graph, "winograd test").unwrap();
        let shape = vec![cs.n, cs.c, cs.h, cs.w];
        let x = Tensor::new(
            shape.clone(),
            rng.vec(cs.n * cs.c * cs.h * cs.w, -x_range, x_range),
        )
        .unwrap();
        let out_shape = model.nodes[0].op.output_shapes(&[shape.clone()]).unwrap();
        let mut session = Session::for_inputs(&model, &[("in0", &x)]).unwrap();
        let want_variant = format!("wino{m}");
        assert!(
            session.variants().iter().any(|(_, v)| *v == want_variant),
            "the conv2d node did not run {want_variant}: {:?}",
            session.variants()
        );
        let steps = model.nodes[0]
            .op
            .encode_variant(&winograd_gpu(m), &[shape], &out_shape, &want_variant)
            .unwrap();
        assert!(
            steps.iter().all(|s| matches!(s, Step::Dispatch { kernel, .. } if std::ptr::eq(kernel.def, &CONV2D_WINOGRAD))),
            "variant {want_variant} is not the Winograd kernel"
        );
        let got = session.run(&[("in0", &x)]).unwrap().remove(0).1;
        let want = reference(cs, &x.data, &w.data, cs.bias.then_some(&b.data[..]));
        assert_eq!(got.shape, out_shape[0]);
        rel_l2(&got.data, &want)
    }

    /// Declared tolerances (relative L2 against f64): F2's transforms are exact in binary
    /// (0, ±1, ±1/2), F4's (up to 8 and 1/24) round more; measured at most 2.7e-7 and 1.6e-6.
    fn tolerance(m: usize) -> f64 {
        if m == 2 {
            2e-6
        } else {
            1e-5
        }
    }

    fn check_all(test: &str, cases: &[Case], x_range: f32) {
        for m in [2, 4] {
            let mut rng = Rng::fresh(&format!("{test} F{m}"));
            let mut worst = 0f64;
            for cs in cases {
                let e = run_case(m, cs, &mut rng, x_range);
                assert!(
                    e <= tolerance(m),
                    "F{m} N{} C{} {}x{} O{} p{:?} bias {} {}: relative L2 error {e:.3e} > {:.0e}",
                    cs.n,
                    cs.c,
                    cs.h,
                    cs.w,
                    cs.o,
                    cs.padding,
                    cs.bias,
                    cs.act,
                    tolerance(m)
                );
                worst = worst.max(e);
            }
            eprintln!(
                "{test} F{m}: {} cases, worst relative L2 error {worst:.2e}",
                cases.len()
            );
        }
    }

    /// Odd H and W, W not a multiple of 4 or of m, batch 2, channel counts not multiples of 4
    /// (one and several channel tiles, one output channel), padding 0, 1, 2 and mixed.
    #[test]
    fn conv2d_winograd_matches_reference() {
        let mut cases = Vec::new();
        for (n, c, h, w, o, p) in [
            (1, 3, 9, 13, 5, 1),
            (2, 3, 7, 10, 5, 1),
            (2, 37, 11, 17, 29, 1),
            (1, 5, 8, 8, 1, 0),
            (1, 6, 5, 7, 9, 2),
            (2, 1, 3, 3, 4, 0),
            (1, 2, 1, 1, 3, 1),
            (1, 32, 12, 21, 32, 1),
        ] {
            cases.push(case(n, c, h, w, o, p));
        }
        let mut cs = case(1, 5, 9, 11, 7, 0);
        cs.padding = [2, 1];
        cs.bias = false;
        cases.push(cs);
        check_all("conv2d_winograd_matches_reference", &cases, 1.0);
    }

    /// What the tuner does after timing a node whose Winograd variant lost: the built filters
    /// go (and their bytes are counted), a session already running the variant keeps its
    /// buffers, and a later session builds it again with the same result.
    #[test]
    fn a_released_winograd_variant_is_rebuilt_on_next_use() {
        let gpu = winograd_gpu(4);
        let mut rng = Rng::fresh("a_released_winograd_variant_is_rebuilt_on_next_use");
        let (c, o) = (5, 7);
        let w = ParamTensor {
            shape: vec![o, c, 3, 3],
            data: rng.vec(o * c * 9, -0.3, 0.3),
        };
        let graph =
            testing::one_node_graph("conv2d", 1, 1, json!({"padding": [1, 1]}), &[("weight", w)]);
        let model = Model::from_graph(&gpu, graph, "winograd release test").unwrap();
        let x = Tensor::new(vec![1, c, 9, 13], rng.vec(c * 9 * 13, -1.0, 1.0)).unwrap();
        let op = &model.nodes[0].op;
        assert_eq!(op.release_unchosen("o8p4r1"), 0, "nothing was built yet");
        let mut first = Session::for_inputs(&model, &[("in0", &x)]).unwrap();
        assert_eq!(first.variants()[0].1, "wino4");
        let want = first.run(&[("in0", &x)]).unwrap().remove(0).1;
        assert_eq!(op.release_unchosen("wino4"), 0, "the chosen variant stays");
        let released = op.release_unchosen("o8p4r1");
        // At least the filters U = G g G^T: 36 values per (output, input) channel pair.
        assert!(
            released >= (36 * o * c * 4) as u64,
            "released {released} bytes"
        );
        assert_eq!(op.release_unchosen("o8p4r1"), 0, "released twice");
        let again = first.run(&[("in0", &x)]).unwrap().remove(0).1;
        assert_eq!(
            again.data, want.data,
            "the running session lost its buffers"
        );
        let mut later = Session::for_inputs(&model, &[("in0", &x)]).unwrap();
        let rebuilt = later.run(&[("in0", &x)]).unwrap().remove(0).1;
        assert_eq!(rebuilt.data, want.data, "the rebuilt variant differs");
        assert!(
            op.release_unchosen("o8p4r1") > 0,
            "the later session did not rebuild it"
        );
    }

    /// Every activation conv2d fuses, with outputs on both sides of softplus's threshold.
    #[test]
    fn conv2d_winograd_activations_match_reference() {
        let mut cases = Vec::new();
        for (act, beta, threshold) in [
            ("relu", 1.0, 20.0),
            ("sigmoid", 1.0, 20.0),
            ("softplus", 1.0, 2.0),
            ("softplus", 10.0, 20.0),
        ] {
            let mut cs = case(2, 5, 7, 13, 9, 1);
            cs.act = act;
            cs.beta = beta;
            cs.threshold = threshold;
            cases.push(cs);
        }
        check_all("conv2d_winograd_activations_match_reference", &cases, 6.0);
    }

    /// Filters too large for one uniform chunk: input channels split over chunks (later ones
    /// add to the output), several channel tiles per chunk.
    #[test]
    fn conv2d_winograd_chunked_channels_match_reference() {
        let mut cases = Vec::new();
        for (c, o) in [(130, 12), (300, 8), (64, 64)] {
            let mut cs = case(1, c, 9, 14, o, 1);
            cs.act = "relu";
            cases.push(cs);
        }
        check_all(
            "conv2d_winograd_chunked_channels_match_reference",
            &cases,
            1.0,
        );
    }

    /// What `applies` refuses is built by the direct kernels.
    #[test]
    fn conv2d_winograd_applies_only_to_3x3_stride_1() {
        use super::applies;
        assert!(applies([3, 3], [1, 1], [1, 1], 1, true));
        assert!(!applies([3, 3], [2, 2], [1, 1], 1, true));
        assert!(!applies([3, 3], [1, 1], [2, 2], 1, true));
        assert!(!applies([3, 3], [1, 1], [1, 1], 2, true));
        assert!(!applies([5, 5], [1, 1], [1, 1], 1, true));
        assert!(!applies([1, 1], [1, 1], [1, 1], 1, true));
        assert!(!applies([3, 3], [1, 1], [1, 1], 1, false));
        let w = ParamTensor {
            shape: vec![4, 2, 3, 3],
            data: vec![0.1; 72],
        };
        let graph = testing::one_node_graph(
            "conv2d",
            1,
            1,
            json!({"stride": [2, 2], "padding": [1, 1]}),
            &[("weight", w)],
        );
        let model = Model::from_graph(&winograd_gpu(2), graph, "t").unwrap();
        let shape = vec![1, 2, 8, 8];
        let out = model.nodes[0].op.output_shapes(&[shape.clone()]).unwrap();
        assert_eq!(out[0], vec![1, 4, 4, 4]);
        for s in model.nodes[0].op.encode(&[shape], &out) {
            if let Step::Dispatch { kernel, .. } = s {
                assert!(!std::ptr::eq(kernel.def, &CONV2D_WINOGRAD));
            }
        }
    }

    /// F4's filter transform of a delta at the centre tap: U = G e G^T, rows of G's middle column.
    #[test]
    fn winograd_filter_transform_is_g_g_gt() {
        let mut g = [0f32; 9];
        g[4] = 1.0;
        let gm = super::g_matrix(4);
        let u = super::transform_filter(&g, &gm);
        for r in 0..6 {
            for c in 0..6 {
                let want = gm[r][1] * gm[c][1];
                assert!(
                    (u[r * 6 + c] - want).abs() < 1e-15,
                    "U[{r}][{c}] = {}, want {want}",
                    u[r * 6 + c]
                );
            }
        }
    }
}
