//! Spatial resampling (`shaders/upsample.wgsl`): `upsample_nearest` to an explicit size, a
//! reference tensor's size or an integer scale, and `upsample_bilinear` to an explicit size, a
//! reference tensor's size or any scale. Bilinear follows PyTorch's `F.interpolate` arithmetic,
//! f32 rounding included;
//! nearest uses the SPEC's exact integer rule `src = floor(dst·in/out)`, which equals PyTorch's
//! f32 formula except at rare size pairs (e.g. 26→22 at dst 11, where PyTorch gives one less).
//!
//! Each op has a one-output-per-invocation kernel (any shape) and a four-columns-per-invocation
//! one with vec4 loads and stores (`<op>4_f32`), picked per shape: both widths multiples of 4 and
//! upsampling along W (bilinear: W ratio at most 0.75, or 1), so that the taps of four outputs
//! lie in two aligned input vec4s. Both do the same arithmetic in the same order.

use super::kernel::uniform_struct;
use super::{
    grid_1d, nchw, numel, Bind, BuildCtx, InputTransform, KernelDef, Op, Shape, Step, Uniform,
    UniformDecl,
};
use crate::device::Kernel;
use crate::error::Result;
use std::sync::Arc;

const FAMILY: &str = "upsample";
const WGSL: &str = include_str!("../../shaders/upsample.wgsl");
/// Invocations per workgroup of every kernel (the shader's `WG_SIZE`).
const WG: u32 = 256;
/// Invocations per workgroup of the four-column kernels, which give each output row one
/// workgroup (its invocations stride along the row's vec4 columns).
const ROW_WG: u32 = 64;

uniform_struct! {
    struct NearestParams {
        n: u32,
        in_h: u32,
        in_w: u32,
        out_h: u32,
        out_w: u32,
        _p0: u32,
        _p1: u32,
        _p2: u32,
    }
}

uniform_struct! {
    struct BilinearParams {
        n: u32,
        in_h: u32,
        in_w: u32,
        out_h: u32,
        out_w: u32,
        ratio_h: f32,
        ratio_w: f32,
        align_corners: u32,
    }
}

static UPSAMPLE_NEAREST: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "upsample_nearest_f32",
    uniform: UniformDecl::of::<NearestParams>(),
    bindings: 3,
    workgroup_size: WG,
};

static UPSAMPLE_BILINEAR: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "upsample_bilinear_f32",
    uniform: UniformDecl::of::<BilinearParams>(),
    bindings: 3,
    workgroup_size: WG,
};

static UPSAMPLE_NEAREST4: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "upsample_nearest_x4_f32",
    uniform: UniformDecl::of::<NearestParams>(),
    bindings: 3,
    workgroup_size: ROW_WG,
};

static UPSAMPLE_BILINEAR4: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "upsample_bilinear_x4_f32",
    uniform: UniformDecl::of::<BilinearParams>(),
    bindings: 3,
    workgroup_size: ROW_WG,
};

pub(crate) static KERNELS: &[&KernelDef] = &[
    &UPSAMPLE_NEAREST,
    &UPSAMPLE_BILINEAR,
    &UPSAMPLE_NEAREST4,
    &UPSAMPLE_BILINEAR4,
];

/// Largest output W of the vec4 bilinear kernel: below it the f32 source coordinates of four
/// neighbouring outputs are exact enough that a W ratio ≤ 0.75 keeps their taps within eight
/// inputs (the rounding error is far below the 0.75 of slack).
const MAX_VEC4_BILINEAR_W: usize = 1 << 20;

/// Whether the vec4 bilinear kernel applies to input width `w`, output width `ow` and the f32
/// W ratio the kernels use: four outputs' taps span at most 3·ratio + 2 inputs from the first
/// (≤ 5 from the vec4 holding it when ratio ≤ 0.75; exactly 4 when ratio is 1).
fn bilinear_vec4(w: usize, ow: usize, ratio_w: f32) -> bool {
    w % 4 == 0 && ow % 4 == 0 && ow <= MAX_VEC4_BILINEAR_W && (ratio_w <= 0.75 || ratio_w == 1.0)
}

/// Whether the vec4 nearest kernel applies: with w ≤ ow, four consecutive outputs read at most
/// four consecutive inputs (exact integer rule).
fn nearest_vec4(w: usize, ow: usize) -> bool {
    w % 4 == 0 && ow % 4 == 0 && w <= ow
}

/// Largest output H or W: the kernels turn destination indices into f32, exact below 2^24.
const MAX_SIDE: usize = 1 << 24;

/// Checks that a shape's element count can be indexed with u32 in the kernels.
fn check_u32(s: &[usize], what: &str) -> std::result::Result<(), String> {
    if numel(s) > u32::MAX as usize {
        return Err(format!("{what} {s:?} has more than 2^32 - 1 elements"));
    }
    Ok(())
}

/// `out = [h, w]` checked for emptiness and size limits.
fn check_out(h: usize, w: usize) -> std::result::Result<(), String> {
    if h == 0 || w == 0 {
        return Err(format!("output size {h}x{w} is empty"));
    }
    if h > MAX_SIDE || w > MAX_SIDE {
        return Err(format!(
            "output size {h}x{w} exceeds {MAX_SIDE} along an axis"
        ));
    }
    Ok(())
}

/// How `upsample_nearest` gets its output size.
#[derive(Clone, Copy, Debug)]
enum SizeRule {
    /// The second input's H, W.
    Like,
    /// Attribute `size` [h, w].
    Size([usize; 2]),
    /// Attribute `scale` [sh, sw]: H·sh, W·sw.
    Scale([usize; 2]),
}

struct Nearest {
    kernel: Arc<Kernel>,
    /// Four columns per invocation, where [`nearest_vec4`] allows.
    kernel4: Arc<Kernel>,
    rule: SizeRule,
}

/// `upsample_nearest`: x [, like] → y. Exactly one of `like`, `size`, `scale` sets the size.
pub fn build_upsample_nearest(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=2, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let size = if attrs.has("size") {
        Some(attrs.pair("size", 1, 1)?)
    } else {
        None
    };
    let scale = if attrs.has("scale") {
        Some(attrs.pair("scale", 1, 1)?)
    } else {
        None
    };
    attrs.finish("upsample_nearest")?;
    let like = ctx.node.inputs.len() == 2;
    let rule = match (like, size, scale) {
        (true, None, None) => SizeRule::Like,
        (false, Some(s), None) => SizeRule::Size(s),
        (false, None, Some(s)) => SizeRule::Scale(s),
        (false, None, None) => {
            return Err(ctx.err("no output size: give a second input (like), attribute 'size' [h, w] or attribute 'scale' [sh, sw]"))
        }
        _ => {
            let mut given = Vec::new();
            if like {
                given.push("a second input (like)");
            }
            if size.is_some() {
                given.push("attribute 'size'");
            }
            if scale.is_some() {
                given.push("attribute 'scale'");
            }
            return Err(ctx.err(format!("the output size is set by {}: give exactly one of like, size, scale", given.join(" and "))));
        }
    };
    let kernel = ctx.kernel(&UPSAMPLE_NEAREST, &[])?;
    let kernel4 = ctx.kernel(&UPSAMPLE_NEAREST4, &[])?;
    Ok(Box::new(Nearest {
        kernel,
        kernel4,
        rule,
    }))
}

impl Op for Nearest {
    fn input_transform(&self, _inputs: &[Shape]) -> Option<InputTransform> {
        Some(InputTransform::Nearest)
    }

    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        let [n, c, h, w] = nchw(&inputs[0], "input x")?;
        let (oh, ow) = match self.rule {
            SizeRule::Like => {
                let [_, _, lh, lw] = nchw(&inputs[1], "input like")?;
                (lh, lw)
            }
            SizeRule::Size([sh, sw]) => (sh, sw),
            SizeRule::Scale([sh, sw]) => match (h.checked_mul(sh), w.checked_mul(sw)) {
                (Some(a), Some(b)) => (a, b),
                _ => return Err(format!("scale [{sh}, {sw}] of {h}x{w} overflows")),
            },
        };
        check_out(oh, ow)?;
        // The kernel computes dst·in in u32.
        for (size, out) in [(h, oh), (w, ow)] {
            if (out - 1)
                .checked_mul(size)
                .is_none_or(|p| p > u32::MAX as usize)
            {
                return Err(format!("resizing {size} to {out} is too large for the integer index rule ((out - 1)·in must fit in 32 bits)"));
            }
        }
        let out = vec![n, c, oh, ow];
        check_u32(&inputs[0], "input")?;
        check_u32(&out, "output")?;
        Ok(vec![out])
    }

    fn encode(&self, inputs: &[Shape], outputs: &[Shape]) -> Vec<Step> {
        let (h, w) = (inputs[0][2], inputs[0][3]);
        let (oh, ow) = (outputs[0][2], outputs[0][3]);
        // (kernel, its `n`, workgroups): output rows for the four-column kernel, else elements
        let n = numel(&outputs[0]);
        let (kernel, count, workgroups) = if nearest_vec4(w, ow) {
            (&self.kernel4, n / ow, grid_1d(n / ow, 1))
        } else {
            (&self.kernel, n, grid_1d(n, WG))
        };
        let params = NearestParams {
            n: count as u32,
            in_h: h as u32,
            in_w: w as u32,
            out_h: oh as u32,
            out_w: ow as u32,
            _p0: 0,
            _p1: 0,
            _p2: 0,
        };
        vec![Step::Dispatch {
            kernel: kernel.clone(),
            uniform: Uniform::of(&params),
            binds: vec![Bind::Input(0), Bind::Output(0)],
            workgroups,
        }]
    }
}

/// How `upsample_bilinear` gets its output size, and with it the source-index ratio.
#[derive(Clone, Copy, Debug)]
enum BilinearSize {
    /// The second input's H, W; ratio in/out.
    Like,
    /// Attribute `size` [h, w]; ratio in/out.
    Size([usize; 2]),
    /// Attribute `scale` [sh, sw]: floor(H·sh), floor(W·sw); ratio 1/scale (PyTorch with
    /// `scale_factor` and `recompute_scale_factor` unset).
    Scale([f64; 2]),
}

struct Bilinear {
    kernel: Arc<Kernel>,
    /// Four columns per invocation, where [`bilinear_vec4`] allows.
    kernel4: Arc<Kernel>,
    size: BilinearSize,
    align_corners: bool,
}

/// `upsample_bilinear`: x [, like] → y. At most one of `like`, `size` [h, w] and `scale`
/// [sh, sw] (positive numbers; default [2, 2]) sets the size; `align_corners` (default false).
pub fn build_upsample_bilinear(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=2, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let size = if attrs.has("size") {
        Some(attrs.pair("size", 1, 1)?)
    } else {
        None
    };
    let scale = if attrs.has("scale") {
        Some(attrs.f64s("scale", 2, &[2.0, 2.0])?)
    } else {
        None
    };
    let align_corners = attrs.bool("align_corners", false)?;
    attrs.finish("upsample_bilinear")?;
    if let Some(s) = &scale {
        if s.iter().any(|v| !(v.is_finite() && *v > 0.0)) {
            return Err(ctx.err(format!(
                "attribute 'scale' must be positive numbers, got {s:?}"
            )));
        }
    }
    let like = ctx.node.inputs.len() == 2;
    let size = match (like, size, &scale) {
        (true, None, None) => BilinearSize::Like,
        (false, Some(s), None) => BilinearSize::Size(s),
        (false, None, Some(s)) => BilinearSize::Scale([s[0], s[1]]),
        (false, None, None) => BilinearSize::Scale([2.0, 2.0]),
        _ => {
            let mut given = Vec::new();
            if like {
                given.push("a second input (like)");
            }
            if size.is_some() {
                given.push("attribute 'size'");
            }
            if scale.is_some() {
                given.push("attribute 'scale'");
            }
            return Err(ctx.err(format!(
                "the output size is set by {}: give at most one of like, size, scale",
                given.join(" and ")
            )));
        }
    };
    let kernel = ctx.kernel(&UPSAMPLE_BILINEAR, &[])?;
    let kernel4 = ctx.kernel(&UPSAMPLE_BILINEAR4, &[])?;
    Ok(Box::new(Bilinear {
        kernel,
        kernel4,
        size,
        align_corners,
    }))
}

impl Bilinear {
    /// PyTorch `area_pixel_compute_scale` for axis `axis` (0 = H), in f32.
    fn ratio(&self, axis: usize, size: usize, out: usize) -> f32 {
        if self.align_corners {
            if out > 1 {
                (size - 1) as f32 / (out - 1) as f32
            } else {
                0.0
            }
        } else {
            match self.size {
                BilinearSize::Scale(s) => (1.0 / s[axis]) as f32,
                _ => size as f32 / out as f32,
            }
        }
    }
}

impl Op for Bilinear {
    fn input_transform(&self, inputs: &[Shape]) -> Option<InputTransform> {
        let out = self.output_shapes(inputs).ok()?.pop()?;
        let (h, w) = (inputs[0][2], inputs[0][3]);
        Some(InputTransform::Bilinear {
            ratio: [self.ratio(0, h, out[2]), self.ratio(1, w, out[3])],
            align_corners: self.align_corners,
        })
    }

    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        let [n, c, h, w] = nchw(&inputs[0], "input x")?;
        let (oh, ow) = match self.size {
            BilinearSize::Like => {
                let [_, _, lh, lw] = nchw(&inputs[1], "input like")?;
                (lh, lw)
            }
            BilinearSize::Size([sh, sw]) => (sh, sw),
            BilinearSize::Scale([sh, sw]) => {
                // PyTorch: floor(float(in) * scale), in double.
                let (oh, ow) = ((h as f64 * sh).floor(), (w as f64 * sw).floor());
                if oh > MAX_SIDE as f64 || ow > MAX_SIDE as f64 {
                    return Err(format!("scale [{sh}, {sw}] of {h}x{w} gives {oh}x{ow}, which exceeds {MAX_SIDE} along an axis"));
                }
                if oh < 1.0 || ow < 1.0 {
                    return Err(format!(
                        "scale [{sh}, {sw}] of {h}x{w} gives an empty output {oh}x{ow}"
                    ));
                }
                (oh as usize, ow as usize)
            }
        };
        check_out(oh, ow)?;
        let out = vec![n, c, oh, ow];
        check_u32(&inputs[0], "input")?;
        check_u32(&out, "output")?;
        Ok(vec![out])
    }

    fn flops(&self, _: &[Shape], outputs: &[Shape]) -> u64 {
        // Three lerps per output, a multiply-add pair each.
        6 * numel(&outputs[0]) as u64
    }

    fn encode(&self, inputs: &[Shape], outputs: &[Shape]) -> Vec<Step> {
        let (h, w) = (inputs[0][2], inputs[0][3]);
        let (oh, ow) = (outputs[0][2], outputs[0][3]);
        let ratio_w = self.ratio(1, w, ow);
        let n = numel(&outputs[0]);
        let (kernel, count, workgroups) = if bilinear_vec4(w, ow, ratio_w) {
            (&self.kernel4, n / ow, grid_1d(n / ow, 1))
        } else {
            (&self.kernel, n, grid_1d(n, WG))
        };
        let params = BilinearParams {
            n: count as u32,
            in_h: h as u32,
            in_w: w as u32,
            out_h: oh as u32,
            out_w: ow as u32,
            ratio_h: self.ratio(0, h, oh),
            ratio_w,
            align_corners: self.align_corners as u32,
        };
        vec![Step::Dispatch {
            kernel: kernel.clone(),
            uniform: Uniform::of(&params),
            binds: vec![Bind::Input(0), Bind::Output(0)],
            workgroups,
        }]
    }
}

#[cfg(test)]
mod tests {
    use crate::exec::Tensor;
    use crate::graph::Dim;
    use crate::testing::{
        assert_close, dispatched_entries, one_node_graph, run_graph, run_op, Rng,
    };
    use serde_json::{json, Value};

    /// The SPEC's nearest source index, exact.
    fn nearest_index(dst: usize, size: usize, out: usize) -> usize {
        dst * size / out
    }

    fn nearest_ref(x: &Tensor, oh: usize, ow: usize) -> Tensor {
        let [n, c, h, w] = [x.shape[0], x.shape[1], x.shape[2], x.shape[3]];
        let mut y = Tensor::zeros(vec![n, c, oh, ow]);
        for p in 0..n * c {
            for i in 0..oh {
                let si = nearest_index(i, h, oh);
                for j in 0..ow {
                    let sj = nearest_index(j, w, ow);
                    y.data[(p * oh + i) * ow + j] = x.data[(p * h + si) * w + sj];
                }
            }
        }
        y
    }

    /// How a test case's bilinear ratio is formed (PyTorch `area_pixel_compute_scale`).
    #[derive(Clone, Copy, Debug)]
    enum Ratio {
        /// `scale_factor` given: 1/scale.
        Scale(f64),
        /// An output size: in/out.
        Size,
    }

    /// PyTorch bilinear taps for one axis: (i0, i1, lambda1), computed in f32 like PyTorch.
    fn bilinear_axis(
        size: usize,
        out: usize,
        ratio: Ratio,
        align_corners: bool,
    ) -> Vec<(usize, usize, f64)> {
        let ratio: f32 = if align_corners {
            if out > 1 {
                (size - 1) as f32 / (out - 1) as f32
            } else {
                0.0
            }
        } else {
            match ratio {
                Ratio::Scale(s) => (1.0 / s) as f32,
                Ratio::Size => size as f32 / out as f32,
            }
        };
        (0..out)
            .map(|d| {
                let src = if align_corners {
                    ratio * d as f32
                } else {
                    (ratio * (d as f32 + 0.5) - 0.5).max(0.0)
                };
                let i0 = (src.floor() as usize).min(size - 1);
                let l1 = (src - i0 as f32).clamp(0.0, 1.0);
                let i1 = if i0 < size - 1 { i0 + 1 } else { i0 };
                (i0, i1, l1 as f64)
            })
            .collect()
    }

    fn bilinear_ref(x: &Tensor, out: [usize; 2], ratio: [Ratio; 2], align_corners: bool) -> Tensor {
        let [n, c, h, w] = [x.shape[0], x.shape[1], x.shape[2], x.shape[3]];
        let (ah, aw) = (
            bilinear_axis(h, out[0], ratio[0], align_corners),
            bilinear_axis(w, out[1], ratio[1], align_corners),
        );
        let (oh, ow) = (ah.len(), aw.len());
        let mut y = Tensor::zeros(vec![n, c, oh, ow]);
        let at = |p: usize, i: usize, j: usize| x.data[(p * h + i) * w + j] as f64;
        for p in 0..n * c {
            for (i, &(h0, h1, lh)) in ah.iter().enumerate() {
                for (j, &(w0, w1, lw)) in aw.iter().enumerate() {
                    let top = at(p, h0, w0) * (1.0 - lw) + at(p, h0, w1) * lw;
                    let bot = at(p, h1, w0) * (1.0 - lw) + at(p, h1, w1) * lw;
                    y.data[(p * oh + i) * ow + j] = (top * (1.0 - lh) + bot * lh) as f32;
                }
            }
        }
        y
    }

    /// The integer-scale reference of the original op.
    fn bilinear_scale_ref(x: &Tensor, scale: [usize; 2], align_corners: bool) -> Tensor {
        bilinear_ref(
            x,
            [x.shape[2] * scale[0], x.shape[3] * scale[1]],
            [Ratio::Scale(scale[0] as f64), Ratio::Scale(scale[1] as f64)],
            align_corners,
        )
    }

    fn random(rng: &mut Rng, shape: [usize; 4]) -> Tensor {
        Tensor::new(shape.to_vec(), rng.vec(shape.iter().product(), -2.0, 2.0)).unwrap()
    }

    #[test]
    fn upsample_nearest_matches_reference() {
        let mut rng = Rng::fresh("upsample_nearest_matches_reference");
        // (x shape, attrs, like shape, output H, W)
        type Case = ([usize; 4], Value, Option<[usize; 4]>, [usize; 2]);
        let cases: Vec<Case> = vec![
            ([2, 3, 5, 7], json!({"size": [13, 16]}), None, [13, 16]),
            ([2, 5, 57, 38], json!({}), Some([1, 1, 114, 76]), [114, 76]),
            ([1, 7, 13, 16], json!({"size": [5, 7]}), None, [5, 7]),
            ([2, 13, 3, 5], json!({"scale": [2, 3]}), None, [6, 15]),
            ([1, 1, 1, 9], json!({"scale": [3, 1]}), None, [3, 9]),
            ([2, 1, 6, 4], json!({}), Some([3, 2, 9, 1]), [9, 1]),
        ];
        for (shape, attrs, like, [oh, ow]) in cases {
            let x = random(&mut rng, shape);
            let mut ins = vec![x.clone()];
            if let Some(l) = like {
                ins.push(random(&mut rng, l));
            }
            let got = run_op("upsample_nearest", attrs.clone(), &[], &ins, 1).unwrap();
            let want = nearest_ref(&x, oh, ow);
            assert_eq!(
                got[0].shape, want.shape,
                "{shape:?} {attrs} like {like:?}: shape"
            );
            assert_eq!(
                got[0].data, want.data,
                "{shape:?} {attrs} like {like:?}: nearest is a gather, must be exact"
            );
        }
    }

    /// Index lists produced by PyTorch 2.x `F.interpolate(x, size=..., mode="nearest")` on an
    /// arange input, for non-integer ratios (including the network's odd `floor(n/2) → n`).
    /// Where PyTorch's f32 arithmetic differs from the SPEC's exact rule, `torch_differs` lists
    /// (dst, PyTorch's index): we follow the SPEC there, one above PyTorch.
    #[test]
    fn upsample_nearest_matches_torch_indices() {
        let runs = |counts: &[usize]| -> Vec<f32> {
            counts
                .iter()
                .enumerate()
                .flat_map(|(v, &k)| std::iter::repeat_n(v as f32, k))
                .collect()
        };
        #[rustfmt::skip]
        type Case = (usize, usize, Vec<f32>, Vec<(usize, f32)>);
        let cases: Vec<Case> = vec![
            (
                5,
                13,
                vec![0., 0., 0., 1., 1., 1., 2., 2., 3., 3., 3., 4., 4.],
                vec![],
            ),
            (57, 28, (0..28).map(|i| (2 * i) as f32).collect(), vec![]),
            (7, 3, vec![0., 2., 4.], vec![]),
            (13, 5, vec![0., 2., 5., 7., 10.], vec![]),
            (16, 7, vec![0., 2., 4., 6., 9., 11., 13.], vec![]),
            (
                9,
                19,
                vec![
                    0., 0., 0., 1., 1., 2., 2., 3., 3., 4., 4., 5., 5., 6., 6., 7., 7., 8., 8.,
                ],
                vec![],
            ),
            (2, 82, runs(&[42, 40]), vec![(41, 0.)]),
            (3, 123, runs(&[42, 41, 40]), vec![(41, 0.), (82, 1.)]),
            (
                26,
                22,
                vec![
                    0., 1., 2., 3., 4., 5., 7., 8., 9., 10., 11., 12., 14., 15., 16., 17., 18.,
                    20., 21., 22., 23., 24.,
                ],
                vec![(11, 12.)],
            ),
        ];
        for (size, out, torch, differs) in cases {
            let mut want = torch.clone();
            for &(d, t) in &differs {
                assert_eq!(torch[d], t, "{size} -> {out}: table");
                want[d] = t + 1.0;
            }
            let exact: Vec<f32> = (0..out)
                .map(|d| nearest_index(d, size, out) as f32)
                .collect();
            assert_eq!(exact, want, "{size} -> {out}: reference vs torch table");
            let data: Vec<f32> = (0..size).map(|v| v as f32).collect();
            // Along W and along H.
            let xw = Tensor::new(vec![1, 1, 1, size], data.clone()).unwrap();
            let got = run_op("upsample_nearest", json!({"size": [1, out]}), &[], &[xw], 1).unwrap();
            assert_eq!(got[0].data, want, "W {size} -> {out}");
            let xh = Tensor::new(vec![1, 1, size, 1], data).unwrap();
            let got = run_op("upsample_nearest", json!({"size": [out, 1]}), &[], &[xh], 1).unwrap();
            assert_eq!(got[0].data, want, "H {size} -> {out}");
        }
    }

    #[test]
    fn upsample_bilinear_matches_reference() {
        let mut rng = Rng::fresh("upsample_bilinear_matches_reference");
        let cases: Vec<([usize; 4], Option<[usize; 2]>)> = vec![
            ([2, 3, 1, 1], None),
            ([2, 5, 3, 5], None),
            ([2, 3, 28, 38], None),
            ([1, 5, 7, 1], Some([3, 2])),
            ([2, 3, 5, 9], Some([1, 4])),
            ([1, 1, 4, 6], Some([1, 1])),
        ];
        for (shape, scale) in cases {
            for align_corners in [false, true] {
                let x = random(&mut rng, shape);
                let mut attrs = json!({"align_corners": align_corners});
                if let Some(s) = scale {
                    attrs["scale"] = json!(s);
                }
                let got = run_op(
                    "upsample_bilinear",
                    attrs.clone(),
                    &[],
                    std::slice::from_ref(&x),
                    1,
                )
                .unwrap();
                let want = bilinear_scale_ref(&x, scale.unwrap_or([2, 2]), align_corners);
                assert_close(&format!("bilinear {shape:?} {attrs}"), &got[0], &want, 1e-6);
            }
        }
    }

    /// The four-column `upsample_nearest_x4_f32` where both widths are multiples of 4 and W does
    /// not shrink (the network's `like` ×2 included), the one-output kernel elsewhere: odd H,
    /// batch 2, C = 3 and 5, W ratios 1, 1/2, 1/3, 3/5; each case states the kernel it expects.
    #[test]
    fn upsample_nearest_vec4_matches_reference() {
        let mut rng = Rng::fresh("upsample_nearest_vec4_matches_reference");
        let (v4, v1) = ("upsample_nearest_x4_f32", "upsample_nearest_f32");
        // (x shape, attrs, like shape, output H, W, expected kernel)
        type Case = (
            [usize; 4],
            Value,
            Option<[usize; 4]>,
            [usize; 2],
            &'static str,
        );
        let cases: Vec<Case> = vec![
            ([2, 3, 5, 8], json!({}), Some([1, 1, 10, 16]), [10, 16], v4),
            ([1, 5, 7, 4], json!({"scale": [2, 2]}), None, [14, 8], v4),
            ([2, 5, 3, 12], json!({"size": [9, 20]}), None, [9, 20], v4),
            ([1, 3, 5, 4], json!({"scale": [1, 3]}), None, [5, 12], v4),
            ([2, 3, 4, 8], json!({"size": [5, 8]}), None, [5, 8], v4),
            (
                [1, 3, 22, 76],
                json!({}),
                Some([1, 1, 44, 152]),
                [44, 152],
                v4,
            ),
            // W shrinks, or a width is not a multiple of 4: one output per invocation
            ([2, 3, 5, 8], json!({"size": [10, 4]}), None, [10, 4], v1),
            ([1, 5, 5, 6], json!({"scale": [2, 2]}), None, [10, 12], v1),
            ([2, 3, 5, 4], json!({"size": [7, 10]}), None, [7, 10], v1),
        ];
        for (shape, attrs, like, [oh, ow], kernel) in cases {
            let case = format!("{shape:?} {attrs} like {like:?}");
            let x = random(&mut rng, shape);
            let mut ins = vec![x.clone()];
            if let Some(l) = like {
                ins.push(random(&mut rng, l));
            }
            let shapes: Vec<Vec<usize>> = ins.iter().map(|t| t.shape.clone()).collect();
            assert_eq!(
                dispatched_entries("upsample_nearest", attrs.clone(), &shapes, 1),
                [kernel],
                "{case}: kernel"
            );
            let got = run_op("upsample_nearest", attrs.clone(), &[], &ins, 1).unwrap();
            let want = nearest_ref(&x, oh, ow);
            assert_eq!(got[0].shape, want.shape, "{case}: shape");
            assert_eq!(got[0].data, want.data, "{case}: a gather, must be exact");
        }
    }

    /// The four-column `upsample_bilinear_x4_f32` (both widths multiples of 4, W ratio ≤ 0.75 or
    /// 1) against the reference, both corner conventions: the networks' ×2 (and the NCNN-conf
    /// decoder's 22×76 → 44×152 level), ×3, ×4, size and `like` targets, ratio exactly 1 and
    /// 0.75, odd H, batch 2, C = 3 and 5; and the shapes that must take the one-output kernel
    /// (ratio 0.8, W shrinking, a width not a multiple of 4).
    #[test]
    fn upsample_bilinear_vec4_matches_reference() {
        let mut rng = Rng::fresh("upsample_bilinear_vec4_matches_reference");
        let (v4, v1) = ("upsample_bilinear_x4_f32", "upsample_bilinear_f32");
        let (sz, sc) = (Ratio::Size, Ratio::Scale);
        // (x shape, attrs, like shape, output H, W, ratios, expected kernel)
        type Case = (
            [usize; 4],
            Value,
            Option<[usize; 4]>,
            [usize; 2],
            [Ratio; 2],
            &'static str,
        );
        let cases: Vec<Case> = vec![
            (
                [2, 3, 5, 8],
                json!({}),
                None,
                [10, 16],
                [sc(2.0), sc(2.0)],
                v4,
            ),
            (
                [1, 5, 22, 76],
                json!({"scale": [2, 2]}),
                None,
                [44, 152],
                [sc(2.0), sc(2.0)],
                v4,
            ),
            (
                [2, 5, 7, 4],
                json!({"scale": [3, 3]}),
                None,
                [21, 12],
                [sc(3.0), sc(3.0)],
                v4,
            ),
            (
                [1, 3, 3, 4],
                json!({"scale": [1, 4]}),
                None,
                [3, 16],
                [sc(1.0), sc(4.0)],
                v4,
            ),
            (
                [2, 3, 9, 8],
                json!({"scale": [2, 1]}),
                None,
                [18, 8],
                [sc(2.0), sc(1.0)],
                v4,
            ),
            (
                [1, 5, 4, 12],
                json!({"size": [7, 16]}),
                None,
                [7, 16],
                [sz, sz],
                v4,
            ),
            (
                [2, 3, 5, 4],
                json!({}),
                Some([1, 1, 9, 20]),
                [9, 20],
                [sz, sz],
                v4,
            ),
            (
                [1, 3, 6, 8],
                json!({"size": [3, 12]}),
                None,
                [3, 12],
                [sz, sz],
                v4,
            ),
            // ratio 0.8, W shrinking, widths not multiples of 4
            (
                [2, 3, 5, 16],
                json!({"size": [10, 20]}),
                None,
                [10, 20],
                [sz, sz],
                v1,
            ),
            (
                [1, 5, 5, 8],
                json!({"size": [10, 4]}),
                None,
                [10, 4],
                [sz, sz],
                v1,
            ),
            (
                [2, 3, 5, 6],
                json!({}),
                None,
                [10, 12],
                [sc(2.0), sc(2.0)],
                v1,
            ),
            (
                [1, 3, 5, 4],
                json!({"size": [9, 10]}),
                None,
                [9, 10],
                [sz, sz],
                v1,
            ),
        ];
        for (shape, attrs, like, out, ratio, kernel) in cases {
            for align_corners in [false, true] {
                let x = random(&mut rng, shape);
                let mut ins = vec![x.clone()];
                if let Some(l) = like {
                    ins.push(random(&mut rng, l));
                }
                let mut attrs = attrs.clone();
                attrs["align_corners"] = json!(align_corners);
                let case = format!("{shape:?} {attrs} like {like:?}");
                let shapes: Vec<Vec<usize>> = ins.iter().map(|t| t.shape.clone()).collect();
                assert_eq!(
                    dispatched_entries("upsample_bilinear", attrs.clone(), &shapes, 1),
                    [kernel],
                    "{case}: kernel"
                );
                let got = run_op("upsample_bilinear", attrs.clone(), &[], &ins, 1).unwrap();
                let want = bilinear_ref(&x, out, ratio, align_corners);
                assert_close(&case, &got[0], &want, 1e-6);
            }
        }
    }

    /// Outputs of PyTorch 2.x `F.interpolate(x, scale_factor=s, mode="bilinear", align_corners=a)`
    /// for x = [[0, 1, 4], [9, 16, 25]], printed as f32.
    #[test]
    fn upsample_bilinear_matches_torch_values() {
        let x = Tensor::new(vec![1, 1, 2, 3], vec![0., 1., 4., 9., 16., 25.]).unwrap();
        #[rustfmt::skip]
        let cases: Vec<(bool, [usize; 2], Vec<f64>)> = vec![
            (false, [2, 2], vec![0.0, 0.25, 0.75, 1.75, 3.25, 4.0, 2.25, 2.875, 4.125, 5.875, 8.125, 9.25,
                6.75, 8.125, 10.875, 14.125, 17.875, 19.75, 9.0, 10.75, 14.25, 18.25, 22.75, 25.0]),
            (false, [3, 2], vec![0.0, 0.25, 0.75, 1.75, 3.25, 4.0,
                1.341104507446289e-07, 0.25000014901161194, 0.7500002384185791, 1.7500003576278687, 3.250000238418579, 4.000000476837158,
                3.000000476837158, 3.750000476837158, 5.250000476837158, 7.250000476837158, 9.750000953674316, 11.000000953674316,
                6.0, 7.25, 9.75, 12.75, 16.25, 18.0, 9.0, 10.75, 14.25, 18.25, 22.75, 25.0, 9.0, 10.75, 14.25, 18.25, 22.75, 25.0]),
            (true, [2, 2], vec![0.0, 0.4000000059604645, 0.800000011920929, 1.6000001430511475, 2.8000001907348633, 4.0,
                3.0, 4.200000286102295, 5.400000095367432, 7.0, 9.0, 11.0, 6.0, 8.0, 10.0, 12.399999618530273, 15.200000762939453, 18.0,
                9.0, 11.800000190734863, 14.600000381469727, 17.799999237060547, 21.400001525878906, 25.0]),
            (true, [3, 2], vec![0.0, 0.4000000059604645, 0.800000011920929, 1.6000001430511475, 2.8000001907348633, 4.0,
                1.8000000715255737, 2.6800003051757812, 3.56000018119812, 4.840000629425049, 6.519999980926514, 8.199999809265137,
                3.6000001430511475, 4.960000038146973, 6.320000648498535, 8.080000877380371, 10.239999771118164, 12.40000057220459,
                5.400000095367432, 7.240000247955322, 9.079999923706055, 11.320000648498535, 13.960000038146973, 16.600000381469727,
                7.200000286102295, 9.520000457763672, 11.84000015258789, 14.5600004196167, 17.68000030517578, 20.80000114440918,
                9.0, 11.800000190734863, 14.600000381469727, 17.799999237060547, 21.400001525878906, 25.0]),
        ];
        for (align_corners, scale, want) in cases {
            let attrs = json!({"scale": scale, "align_corners": align_corners});
            let got = run_op(
                "upsample_bilinear",
                attrs.clone(),
                &[],
                std::slice::from_ref(&x),
                1,
            )
            .unwrap();
            let want = Tensor::new(
                vec![1, 1, 2 * scale[0], 3 * scale[1]],
                want.iter().map(|&v| v as f32).collect(),
            )
            .unwrap();
            assert_close(&format!("torch {attrs}"), &got[0], &want, 1e-6);
            // Our own reference agrees with torch as well.
            assert_close(
                &format!("reference vs torch {attrs}"),
                &bilinear_scale_ref(&x, scale, align_corners),
                &want,
                1e-6,
            );
        }
    }

    /// Any output size: from `size`, from `like`, or from a non-integer `scale` (output
    /// floor(in·scale), ratio 1/scale), up and down, both corner conventions.
    #[test]
    fn upsample_bilinear_any_size_matches_reference() {
        let mut rng = Rng::fresh("upsample_bilinear_any_size_matches_reference");
        // (x shape, attrs, like shape, output H, W, ratios)
        type Case = (
            [usize; 4],
            Value,
            Option<[usize; 4]>,
            [usize; 2],
            [Ratio; 2],
        );
        let (sz, sc) = (Ratio::Size, Ratio::Scale);
        let cases: Vec<Case> = vec![
            (
                [2, 3, 5, 7],
                json!({"size": [13, 4]}),
                None,
                [13, 4],
                [sz, sz],
            ),
            (
                [1, 5, 9, 11],
                json!({"size": [1, 1]}),
                None,
                [1, 1],
                [sz, sz],
            ),
            (
                [2, 1, 1, 1],
                json!({"size": [3, 5]}),
                None,
                [3, 5],
                [sz, sz],
            ),
            (
                [2, 7, 57, 38],
                json!({}),
                Some([1, 1, 114, 76]),
                [114, 76],
                [sz, sz],
            ),
            (
                [1, 13, 6, 4],
                json!({}),
                Some([2, 3, 5, 9]),
                [5, 9],
                [sz, sz],
            ),
            (
                [2, 3, 5, 7],
                json!({"scale": 1.5}),
                None,
                [7, 10],
                [sc(1.5), sc(1.5)],
            ),
            (
                [1, 5, 9, 10],
                json!({"scale": [0.5, 0.7]}),
                None,
                [4, 7],
                [sc(0.5), sc(0.7)],
            ),
            (
                [2, 1, 3, 4],
                json!({"scale": [2.3, 3.0]}),
                None,
                [6, 12],
                [sc(2.3), sc(3.0)],
            ),
            (
                [1, 3, 7, 1],
                json!({"scale": [1.0, 4.5]}),
                None,
                [7, 4],
                [sc(1.0), sc(4.5)],
            ),
        ];
        for (shape, attrs, like, out, ratio) in cases {
            for align_corners in [false, true] {
                let x = random(&mut rng, shape);
                let mut ins = vec![x.clone()];
                if let Some(l) = like {
                    ins.push(random(&mut rng, l));
                }
                let mut attrs = attrs.clone();
                attrs["align_corners"] = json!(align_corners);
                let got = run_op("upsample_bilinear", attrs.clone(), &[], &ins, 1).unwrap();
                let want = bilinear_ref(&x, out, ratio, align_corners);
                assert_close(
                    &format!("bilinear {shape:?} {attrs} like {like:?}"),
                    &got[0],
                    &want,
                    1e-6,
                );
            }
        }
    }

    /// Outputs of PyTorch 2.x `F.interpolate(x, mode="bilinear", ...)` for
    /// x = [[0, 1, 4], [9, 16, 25]] with sizes and non-integer scale factors, printed as f32.
    #[test]
    fn upsample_bilinear_any_size_matches_torch_values() {
        let x = Tensor::new(vec![1, 1, 2, 3], vec![0., 1., 4., 9., 16., 25.]).unwrap();
        #[rustfmt::skip]
        let cases: Vec<(Value, [usize; 2], Vec<f64>)> = vec![
            (json!({"scale": 1.5}), [3, 4], vec![0.0, 0.5, 1.500000238418579, 3.5, 4.5, 6.5, 9.5, 13.5, 9.0, 12.5, 17.5, 23.5]),
            (json!({"scale": [2.5, 1.7]}), [5, 5], vec![0.0, 0.3823529779911041, 0.9705883264541626, 2.6764707565307617, 4.0,
                0.9000000953674316, 1.5117648839950562, 2.452941417694092, 4.511765003204346, 6.100000381469727,
                4.5, 6.029412269592285, 8.382352828979492, 11.852941513061523, 14.5,
                8.100000381469727, 10.547060012817383, 14.311766624450684, 19.19411849975586, 22.899999618530273,
                9.0, 11.676470756530762, 15.79411792755127, 21.02941131591797, 25.000001907348633]),
            (json!({"scale": [0.5, 0.7]}), [1, 2], vec![5.357142925262451, 12.35714340209961]),
            (json!({"size": [1, 2]}), [1, 2], vec![5.5, 13.0]),
            (json!({"size": [5, 4]}), [5, 4], vec![0.0, 0.625, 2.125, 4.0, 0.9000000953674316, 1.9000000953674316,
                3.8499999046325684, 6.099999904632568, 4.5, 7.0, 10.75, 14.5, 8.100000381469727, 12.100000381469727,
                17.649999618530273, 22.899999618530273, 9.0, 13.375, 19.374998092651367, 25.0]),
            (json!({"size": [5, 4], "align_corners": true}), [5, 4], vec![0.0, 0.6666666865348816, 2.0, 4.0,
                2.25, 3.9166667461395264, 6.25, 9.25, 4.5, 7.1666669845581055, 10.5, 14.5,
                6.75, 10.416666030883789, 14.750000953674316, 19.75, 9.0, 13.666666984558105, 19.0, 25.0]),
            (json!({"scale": 2.3, "align_corners": true}), [4, 6], vec![0.0, 0.4000000059604645, 0.800000011920929,
                1.6000001430511475, 2.8000001907348633, 4.0, 3.0, 4.200000286102295, 5.400000095367432, 7.0, 9.0, 11.0,
                6.0, 8.0, 10.0, 12.399999618530273, 15.200000762939453, 18.0,
                9.0, 11.800000190734863, 14.600000381469727, 17.799999237060547, 21.400001525878906, 25.0]),
        ];
        for (attrs, [oh, ow], want) in cases {
            let got = run_op(
                "upsample_bilinear",
                attrs.clone(),
                &[],
                std::slice::from_ref(&x),
                1,
            )
            .unwrap();
            let want =
                Tensor::new(vec![1, 1, oh, ow], want.iter().map(|&v| v as f32).collect()).unwrap();
            assert_close(&format!("torch {attrs}"), &got[0], &want, 1e-6);
        }
    }

    fn expect_err(op: &str, attrs: Value, inputs: &[Tensor], words: &[&str]) {
        match run_op(op, attrs.clone(), &[], inputs, 1) {
            Ok(_) => panic!("{op} {attrs}: accepted, expected an error mentioning {words:?}"),
            Err(e) => {
                let msg = e.to_string();
                for w in words {
                    assert!(
                        msg.contains(w),
                        "{op} {attrs}: error {msg:?} does not mention {w:?}"
                    );
                }
            }
        }
    }

    /// Like `run_op`, but declares each graph input with the rank of the tensor given for it.
    fn run_any_rank(op: &str, attrs: Value, inputs: &[Tensor]) -> crate::Result<Vec<Tensor>> {
        let mut g = one_node_graph(op, inputs.len(), 1, attrs, &[]);
        for (i, (decl, t)) in g.inputs.iter_mut().zip(inputs).enumerate() {
            decl.shape = (0..t.shape.len())
                .map(|d| Dim::Sym(format!("r{i}d{d}")))
                .collect();
        }
        run_graph(g, inputs)
    }

    #[test]
    fn upsample_rejects_non_4d_inputs() {
        let x = Tensor::zeros(vec![1, 2, 3, 4]);
        for (op, attrs, ins, what) in [
            (
                "upsample_nearest",
                json!({}),
                vec![x.clone(), Tensor::zeros(vec![6, 8, 1])],
                "like",
            ),
            (
                "upsample_nearest",
                json!({"scale": 2}),
                vec![Tensor::zeros(vec![2, 3, 4])],
                "x",
            ),
            (
                "upsample_bilinear",
                json!({}),
                vec![Tensor::zeros(vec![2, 3, 4])],
                "x",
            ),
            (
                "upsample_bilinear",
                json!({}),
                vec![x.clone(), Tensor::zeros(vec![6, 8, 1])],
                "like",
            ),
        ] {
            match run_any_rank(op, attrs.clone(), &ins) {
                Ok(_) => panic!("{op} {attrs}: a non-4-D input was accepted"),
                Err(e) => {
                    let msg = e.to_string();
                    assert!(
                        msg.contains(&format!("input {what} must be 4-D")),
                        "{op} {attrs}: error {msg:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn upsample_nearest_rejects_missing_or_conflicting_size() {
        let x = Tensor::zeros(vec![1, 2, 3, 4]);
        let like = Tensor::zeros(vec![1, 2, 6, 8]);
        expect_err(
            "upsample_nearest",
            json!({}),
            std::slice::from_ref(&x),
            &["no output size"],
        );
        expect_err(
            "upsample_nearest",
            json!({"size": [6, 8]}),
            &[x.clone(), like.clone()],
            &["like", "size", "exactly one"],
        );
        expect_err(
            "upsample_nearest",
            json!({"scale": [2, 2]}),
            &[x.clone(), like.clone()],
            &["like", "scale", "exactly one"],
        );
        expect_err(
            "upsample_nearest",
            json!({"size": [6, 8], "scale": [2, 2]}),
            std::slice::from_ref(&x),
            &["size", "scale", "exactly one"],
        );
        expect_err(
            "upsample_nearest",
            json!({"size": [0, 8]}),
            std::slice::from_ref(&x),
            &["size"],
        );
        expect_err(
            "upsample_nearest",
            json!({"scale": [1.5, 2]}),
            std::slice::from_ref(&x),
            &["scale"],
        );
        expect_err(
            "upsample_nearest",
            json!({"size": [1, 70000]}),
            &[Tensor::zeros(vec![1, 1, 1, 70000])],
            &["too large"],
        );
    }

    #[test]
    fn upsample_rejects_unknown_attribute() {
        let x = Tensor::zeros(vec![1, 2, 3, 4]);
        expect_err(
            "upsample_nearest",
            json!({"scale": [2, 2], "mode": "nearest"}),
            std::slice::from_ref(&x),
            &["unknown attribute 'mode'"],
        );
        expect_err(
            "upsample_bilinear",
            json!({"scale_factor": 2}),
            std::slice::from_ref(&x),
            &["unknown attribute 'scale_factor'"],
        );
    }

    #[test]
    fn upsample_bilinear_rejects_bad_attributes_and_inputs() {
        let x = Tensor::zeros(vec![1, 2, 3, 4]);
        let one = std::slice::from_ref(&x);
        expect_err(
            "upsample_bilinear",
            json!({"scale": [0, 2]}),
            one,
            &["scale", "positive"],
        );
        expect_err(
            "upsample_bilinear",
            json!({"scale": [-1.5, 2]}),
            one,
            &["scale", "positive"],
        );
        expect_err("upsample_bilinear", json!({"scale": "2"}), one, &["scale"]);
        expect_err(
            "upsample_bilinear",
            json!({"scale": [0.1, 1]}),
            one,
            &["empty"],
        );
        expect_err("upsample_bilinear", json!({"size": [0, 2]}), one, &["size"]);
        expect_err(
            "upsample_bilinear",
            json!({"align_corners": 1}),
            one,
            &["align_corners"],
        );
        expect_err(
            "upsample_bilinear",
            json!({"size": [4, 4], "scale": 2}),
            one,
            &["size", "scale", "at most one"],
        );
        expect_err(
            "upsample_bilinear",
            json!({"size": [4, 4]}),
            &[x.clone(), x.clone()],
            &["like", "size", "at most one"],
        );
        expect_err(
            "upsample_bilinear",
            json!({}),
            &[x.clone(), x.clone(), x.clone()],
            &["inputs"],
        );
    }
}
