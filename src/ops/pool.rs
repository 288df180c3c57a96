//! Pooling (`shaders/pool.wgsl`): `max_pool2d`, `avg_pool2d` and `conf_max_pool2d`, which
//! max-pools a confidence and carries the data value found at the argmax along.
//!
//! All follow PyTorch's CPU kernels: max pooling scans the window row-major and an element
//! replaces the running maximum only when strictly greater (or NaN), so the first maximum wins;
//! average pooling sums the window row-major in f32 and divides by PyTorch's divisor. Output
//! sizes follow PyTorch's `pooling_output_shape`, `ceil_mode` included.
//!
//! `max_pool2d` and `conf_max_pool2d` with 2×2 windows, stride 2 and no padding (the UNet and
//! NCNN downsamplings) take a kernel computing four outputs per invocation from vec4 loads where
//! W % 8 == 0 and every window is whole; other shapes take the one-output kernels.

use super::kernel::uniform_struct;
use super::{grid_1d, nchw, Bind, BuildCtx, KernelDef, Op, Shape, Step, Uniform, UniformDecl};
use crate::device::Kernel;
use crate::error::Result;
use std::sync::Arc;

const FAMILY: &str = "pool";
const WGSL: &str = include_str!("../../shaders/pool.wgsl");
/// Invocations per workgroup of every kernel (the shader's `WG_SIZE`).
const WG: u32 = 256;

uniform_struct! {
    struct PoolParams {
        total: u32,
        h: u32,
        w: u32,
        ho: u32,
        wo: u32,
        kh: u32,
        kw: u32,
        sh: u32,
        sw: u32,
        ph: u32,
        pw: u32,
        scale: f32,
        count_include_pad: u32,
    }
}

static CONF_MAX_POOL2D: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "conf_max_pool2d_f32",
    uniform: UniformDecl::of::<PoolParams>(),
    bindings: 5,
    workgroup_size: WG,
};

static MAX_POOL2D: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "max_pool2d_f32",
    uniform: UniformDecl::of::<PoolParams>(),
    bindings: 3,
    workgroup_size: WG,
};

static AVG_POOL2D: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "avg_pool2d_f32",
    uniform: UniformDecl::of::<PoolParams>(),
    bindings: 3,
    workgroup_size: WG,
};

static CONF_MAX_POOL2D4: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "conf_max_pool2d_x4_f32",
    uniform: UniformDecl::of::<PoolParams>(),
    bindings: 5,
    workgroup_size: WG,
};

static MAX_POOL2D4: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "max_pool2d_x4_f32",
    uniform: UniformDecl::of::<PoolParams>(),
    bindings: 3,
    workgroup_size: WG,
};

pub(crate) static KERNELS: &[&KernelDef] = &[
    &CONF_MAX_POOL2D,
    &MAX_POOL2D,
    &AVG_POOL2D,
    &CONF_MAX_POOL2D4,
    &MAX_POOL2D4,
];

/// PyTorch `pooling_output_shape` for one axis: floor (or, with `ceil`, ceiling) of
/// `(size + 2p − d·(k − 1) − 1) / s` plus one, where in ceil mode the last window must start
/// inside the input or the left padding.
fn pool_out(
    size: usize,
    k: usize,
    s: usize,
    p: usize,
    d: usize,
    ceil: bool,
) -> std::result::Result<usize, String> {
    let (size_i, k_i, s_i, p_i, d_i) = (size as i64, k as i64, s as i64, p as i64, d as i64);
    let span = d_i * (k_i - 1) + 1;
    let num = size_i + 2 * p_i - span + if ceil { s_i - 1 } else { 0 };
    let mut out = num.div_euclid(s_i) + 1;
    if ceil && (out - 1) * s_i >= size_i + p_i {
        out -= 1;
    }
    if out < 1 {
        return Err(format!(
            "input size {size} with padding {p} is smaller than the window {span} (kernel {k}, dilation {d})"
        ));
    }
    Ok(out as usize)
}

/// Window geometry shared by the ops.
struct Window {
    kernel: [usize; 2],
    stride: [usize; 2],
    padding: [usize; 2],
    dilation: [usize; 2],
    ceil_mode: bool,
}

impl Window {
    /// `kernel` [2,2], `stride` (default = kernel), and when `full`, `padding` [0,0] (at most
    /// half the kernel, as PyTorch requires) and `ceil_mode` false; `dilation` [1,1] when
    /// `dilation` is set.
    fn parse(ctx: &BuildCtx, attrs: &super::Attrs, full: bool, dilation: bool) -> Result<Window> {
        let kernel = attrs.pair("kernel", 2, 1)?;
        let s = attrs.usizes("stride", 2, &kernel)?;
        if s[0] == 0 || s[1] == 0 {
            return Err(ctx.err(format!("attribute 'stride' must be at least 1, got {s:?}")));
        }
        let (padding, ceil_mode) = if full {
            (
                attrs.pair("padding", 0, 0)?,
                attrs.bool("ceil_mode", false)?,
            )
        } else {
            ([0, 0], false)
        };
        let dilation = if dilation {
            attrs.pair("dilation", 1, 1)?
        } else {
            [1, 1]
        };
        for axis in 0..2 {
            if padding[axis] > kernel[axis] / 2 {
                return Err(ctx.err(format!(
                    "padding {padding:?} must be at most half the kernel {kernel:?}"
                )));
            }
        }
        Ok(Window {
            kernel,
            stride: [s[0], s[1]],
            padding,
            dilation,
            ceil_mode,
        })
    }

    /// Output `[N, C, Ho, Wo]` for an input `[N, C, H, W]`.
    fn out_shape(&self, x: &Shape, what: &str) -> std::result::Result<Shape, String> {
        let [n, c, h, w] = nchw(x, what)?;
        let axis = |i: usize, size: usize| {
            pool_out(
                size,
                self.kernel[i],
                self.stride[i],
                self.padding[i],
                self.dilation[i],
                self.ceil_mode,
            )
        };
        let ho = axis(0, h).map_err(|e| format!("along H: {e}"))?;
        let wo = axis(1, w).map_err(|e| format!("along W: {e}"))?;
        Ok(vec![n, c, ho, wo])
    }

    /// Whether the window is the one the four-output kernels implement: 2×2, stride 2, no
    /// padding, no dilation.
    fn is_2x2_stride_2(&self) -> bool {
        self.kernel == [2, 2]
            && self.stride == [2, 2]
            && self.padding == [0, 0]
            && self.dilation == [1, 1]
    }

    /// Whether a four-output kernel (built when [`Window::is_2x2_stride_2`]) applies to input
    /// `x` and output `out`: rows of whole vec4s on both sides (W % 8 == 0) and no partial
    /// window at the bottom (ceil mode with an odd H).
    fn vec4_applies(x: &Shape, out: &Shape) -> bool {
        x[3] % 8 == 0 && out[3] * 2 == x[3] && out[2] * 2 <= x[2]
    }

    fn params(&self, x: &Shape, out: &Shape, scale: f32, count_include_pad: bool) -> PoolParams {
        PoolParams {
            total: out.iter().product::<usize>() as u32,
            h: x[2] as u32,
            w: x[3] as u32,
            ho: out[2] as u32,
            wo: out[3] as u32,
            kh: self.kernel[0] as u32,
            kw: self.kernel[1] as u32,
            sh: self.stride[0] as u32,
            sw: self.stride[1] as u32,
            ph: self.padding[0] as u32,
            pw: self.padding[1] as u32,
            scale,
            count_include_pad: count_include_pad as u32,
        }
    }
}

struct ConfMaxPool {
    kernel: Arc<Kernel>,
    /// Four outputs per invocation, for a 2×2 stride-2 window.
    kernel4: Option<Arc<Kernel>>,
    win: Window,
    scale: f32,
}

/// `conf_max_pool2d`: x, c `[N, C, H, W]` → x', c' `[N, C, Ho, Wo]`; attrs `kernel` [2,2],
/// `stride` (default = kernel), `conf_scale` 1.0.
pub fn build_conf_max_pool2d(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(2..=2, 2)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let win = Window::parse(ctx, &attrs, false, false)?;
    let scale = attrs.f32("conf_scale", 1.0)?;
    attrs.finish("conf_max_pool2d")?;
    if !scale.is_finite() {
        return Err(ctx.err(format!("conf_scale must be finite, got {scale}")));
    }
    let kernel = ctx.kernel(&CONF_MAX_POOL2D, &[])?;
    let kernel4 = if win.is_2x2_stride_2() {
        Some(ctx.kernel(&CONF_MAX_POOL2D4, &[])?)
    } else {
        None
    };
    Ok(Box::new(ConfMaxPool {
        kernel,
        kernel4,
        win,
        scale,
    }))
}

impl Op for ConfMaxPool {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        nchw(&inputs[1], "confidence c")?;
        if inputs[0] != inputs[1] {
            return Err(format!(
                "data x {:?} and confidence c {:?} must have the same shape",
                inputs[0], inputs[1]
            ));
        }
        let out = self.win.out_shape(&inputs[0], "data x")?;
        Ok(vec![out.clone(), out])
    }
    fn flops(&self, _: &[Shape], outputs: &[Shape]) -> u64 {
        (outputs[0].iter().product::<usize>() * self.win.kernel[0] * self.win.kernel[1]) as u64
    }
    fn encode(&self, inputs: &[Shape], outputs: &[Shape]) -> Vec<Step> {
        let mut params = self.win.params(&inputs[0], &outputs[0], self.scale, false);
        let kernel = match &self.kernel4 {
            Some(k4) if Window::vec4_applies(&inputs[0], &outputs[0]) => {
                params.total /= 4;
                k4
            }
            _ => &self.kernel,
        };
        vec![Step::Dispatch {
            kernel: kernel.clone(),
            uniform: Uniform::of(&params),
            binds: vec![
                Bind::Input(0),
                Bind::Input(1),
                Bind::Output(0),
                Bind::Output(1),
            ],
            workgroups: grid_1d(params.total as usize, WG),
        }]
    }
}

/// `max_pool2d` and `avg_pool2d`: one input, one output, one kernel.
struct Pool {
    kernel: Arc<Kernel>,
    /// `max_pool2d` with a 2×2 stride-2 window: four outputs per invocation.
    kernel4: Option<Arc<Kernel>>,
    win: Window,
    /// `avg_pool2d`: divide by the whole window, padding included (PyTorch's default).
    count_include_pad: bool,
}

impl Op for Pool {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        Ok(vec![self.win.out_shape(&inputs[0], "input")?])
    }
    fn flops(&self, _: &[Shape], outputs: &[Shape]) -> u64 {
        (outputs[0].iter().product::<usize>() * self.win.kernel[0] * self.win.kernel[1]) as u64
    }
    fn encode(&self, inputs: &[Shape], outputs: &[Shape]) -> Vec<Step> {
        let mut params = self
            .win
            .params(&inputs[0], &outputs[0], 1.0, self.count_include_pad);
        let kernel = match &self.kernel4 {
            Some(k4) if Window::vec4_applies(&inputs[0], &outputs[0]) => {
                params.total /= 4;
                k4
            }
            _ => &self.kernel,
        };
        vec![Step::Dispatch {
            kernel: kernel.clone(),
            uniform: Uniform::of(&params),
            binds: vec![Bind::Input(0), Bind::Output(0)],
            workgroups: grid_1d(params.total as usize, WG),
        }]
    }
}

/// `max_pool2d`: x `[N, C, H, W]` → y; attrs `kernel` [2,2], `stride` (default = kernel),
/// `padding` [0,0] (at most half the kernel; padding reads −∞), `dilation` [1,1],
/// `ceil_mode` false.
pub fn build_max_pool2d(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=1, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let win = Window::parse(ctx, &attrs, true, true)?;
    attrs.finish("max_pool2d")?;
    let dilation = [
        ("MP_DH", win.dilation[0] as f64),
        ("MP_DW", win.dilation[1] as f64),
    ];
    let kernel = ctx.kernel(&MAX_POOL2D, &dilation)?;
    let kernel4 = if win.is_2x2_stride_2() {
        Some(ctx.kernel(&MAX_POOL2D4, &[])?)
    } else {
        None
    };
    Ok(Box::new(Pool {
        kernel,
        kernel4,
        win,
        count_include_pad: false,
    }))
}

/// `avg_pool2d`: x `[N, C, H, W]` → y; attrs `kernel` [2,2], `stride` (default = kernel),
/// `padding` [0,0] (at most half the kernel; padding reads 0), `ceil_mode` false,
/// `count_include_pad` true.
pub fn build_avg_pool2d(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=1, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let win = Window::parse(ctx, &attrs, true, false)?;
    let count_include_pad = attrs.bool("count_include_pad", true)?;
    attrs.finish("avg_pool2d")?;
    let kernel = ctx.kernel(&AVG_POOL2D, &[])?;
    Ok(Box::new(Pool {
        kernel,
        kernel4: None,
        win,
        count_include_pad,
    }))
}

#[cfg(test)]
mod tests {
    use crate::exec::Tensor;
    use crate::testing::{assert_close, dispatched_entries, run_op, Rng};
    use serde_json::json;

    /// PyTorch CPU max pooling with argmax: (value, flat index into the plane) per output.
    /// `d` is the dilation; the output size comes from the caller.
    #[allow(clippy::too_many_arguments)]
    fn pool_ref(
        plane: &[f32],
        h: usize,
        w: usize,
        k: [usize; 2],
        s: [usize; 2],
        p: [usize; 2],
        d: [usize; 2],
        ho: usize,
        wo: usize,
    ) -> Vec<(f32, usize)> {
        let mut out = Vec::with_capacity(ho * wo);
        for oy in 0..ho {
            for ox in 0..wo {
                // As aten/native/cpu/MaxPoolKernel.cpp.
                let mut y0 = (oy * s[0]) as isize - p[0] as isize;
                let mut x0 = (ox * s[1]) as isize - p[1] as isize;
                let ye = (y0 + ((k[0] - 1) * d[0] + 1) as isize).min(h as isize);
                let xe = (x0 + ((k[1] - 1) * d[1] + 1) as isize).min(w as isize);
                while y0 < 0 {
                    y0 += d[0] as isize;
                }
                while x0 < 0 {
                    x0 += d[1] as isize;
                }
                let mut m = f32::NEG_INFINITY;
                let mut best = (y0 * w as isize + x0).max(0) as usize;
                for y in (y0..ye).step_by(d[0]) {
                    for x in (x0..xe).step_by(d[1]) {
                        let at = y as usize * w + x as usize;
                        let v = plane[at];
                        if v > m || v.is_nan() {
                            m = v;
                            best = at;
                        }
                    }
                }
                out.push((m, best));
            }
        }
        out
    }

    /// PyTorch `pooling_output_shape`, written out again for the tests.
    fn out_size(size: usize, k: usize, s: usize, p: usize, d: usize, ceil: bool) -> usize {
        let (size, k, s, p, d) = (size as i64, k as i64, s as i64, p as i64, d as i64);
        let num = size + 2 * p - d * (k - 1) - 1 + if ceil { s - 1 } else { 0 };
        let mut o = num.div_euclid(s) + 1;
        if ceil && (o - 1) * s >= size + p {
            o -= 1;
        }
        assert!(o >= 1, "test case with an empty output");
        o as usize
    }

    /// PyTorch CPU avg pooling (aten/native/cpu/AvgPoolKernel.cpp), in f64.
    #[allow(clippy::too_many_arguments)]
    fn avg_ref(
        plane: &[f32],
        h: usize,
        w: usize,
        k: [usize; 2],
        s: [usize; 2],
        p: [usize; 2],
        count_include_pad: bool,
        ho: usize,
        wo: usize,
    ) -> Vec<f32> {
        let (h, w) = (h as i64, w as i64);
        let mut out = Vec::with_capacity(ho * wo);
        for oy in 0..ho as i64 {
            for ox in 0..wo as i64 {
                let mut y0 = oy * s[0] as i64 - p[0] as i64;
                let mut x0 = ox * s[1] as i64 - p[1] as i64;
                let mut y1 = (y0 + k[0] as i64).min(h + p[0] as i64);
                let mut x1 = (x0 + k[1] as i64).min(w + p[1] as i64);
                let pool_size = (y1 - y0) * (x1 - x0);
                y0 = y0.max(0);
                x0 = x0.max(0);
                y1 = y1.min(h);
                x1 = x1.min(w);
                if y0 >= y1 || x0 >= x1 {
                    out.push(0.0);
                    continue;
                }
                let div = if count_include_pad {
                    pool_size
                } else {
                    (y1 - y0) * (x1 - x0)
                };
                let mut sum = 0f64;
                for y in y0..y1 {
                    for x in x0..x1 {
                        sum += plane[(y * w + x) as usize] as f64;
                    }
                }
                out.push((sum / div as f64) as f32);
            }
        }
        out
    }

    fn same_bits(a: &[f32], b: &[f32]) -> bool {
        a.len() == b.len()
            && a.iter()
                .zip(b)
                .all(|(x, y)| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan()))
    }

    /// Confidences quantised to a few levels with many exact zeros, so ties and all-zero
    /// windows are common.
    fn tied_conf(rng: &mut Rng, n: usize) -> Vec<f32> {
        (0..n)
            .map(|_| {
                if rng.uniform() < 0.6 {
                    0.0
                } else {
                    [0.25, 0.5, 1.0][rng.below(3)]
                }
            })
            .collect()
    }

    #[test]
    fn conf_max_pool2d_matches_reference() {
        let mut rng = Rng::fresh("conf_max_pool2d_matches_reference");
        // (n, c, h, w, kernel, stride attr, conf_scale)
        type Case = (
            usize,
            usize,
            usize,
            usize,
            [usize; 2],
            Option<[usize; 2]>,
            f32,
        );
        let cases: &[Case] = &[
            (2, 1, 13, 17, [2, 2], None, 0.25),
            (2, 2, 13, 17, [2, 2], Some([2, 2]), 1.0),
            (1, 3, 9, 11, [3, 3], None, 0.5),
            (2, 5, 10, 7, [3, 2], Some([1, 2]), 1.0),
            (1, 7, 1, 9, [1, 3], Some([1, 2]), 0.25),
            (1, 2, 5, 5, [5, 5], None, 2.0),
        ];
        for &(n, c, h, w, k, s, scale) in cases {
            let stride = s.unwrap_or(k);
            let ho = (h - k[0]) / stride[0] + 1;
            let wo = (w - k[1]) / stride[1] + 1;
            let x = Tensor::new(vec![n, c, h, w], rng.vec(n * c * h * w, 0.0, 80.0)).unwrap();
            let cf = Tensor::new(vec![n, c, h, w], tied_conf(&mut rng, n * c * h * w)).unwrap();
            let mut attrs = json!({"kernel": k, "conf_scale": scale});
            if let Some(s) = s {
                attrs["stride"] = json!(s);
            }
            let got = run_op(
                "conf_max_pool2d",
                attrs.clone(),
                &[],
                &[x.clone(), cf.clone()],
                2,
            )
            .unwrap();
            let mut want_x = Vec::new();
            let mut want_c = Vec::new();
            for pl in 0..n * c {
                let (xp, cp) = (
                    &x.data[pl * h * w..(pl + 1) * h * w],
                    &cf.data[pl * h * w..(pl + 1) * h * w],
                );
                for (m, at) in pool_ref(cp, h, w, k, stride, [0, 0], [1, 1], ho, wo) {
                    want_x.push(xp[at]);
                    want_c.push(m * scale);
                }
            }
            let case = format!("n{n} c{c} {h}x{w} {attrs}");
            assert_eq!(got[0].shape, vec![n, c, ho, wo], "{case}");
            assert_eq!(got[1].shape, vec![n, c, ho, wo], "{case}");
            assert!(
                same_bits(&got[0].data, &want_x),
                "{case}: x' differs (argmax / tie rule)"
            );
            assert!(same_bits(&got[1].data, &want_c), "{case}: c' differs");
        }
    }

    #[test]
    fn conf_max_pool2d_ties_and_nan_follow_pytorch() {
        // One plane 2x6, kernel 2: windows [[0,0],[0,0]], [[.5,.5],[.5,.5]], [[NaN,1],[NaN,2]].
        let c = vec![
            0.0,
            0.0,
            0.5,
            0.5,
            f32::NAN,
            1.0,
            0.0,
            0.0,
            0.5,
            0.5,
            f32::NAN,
            2.0,
        ];
        let x: Vec<f32> = (0..12).map(|i| 10.0 + i as f32).collect();
        let got = run_op(
            "conf_max_pool2d",
            json!({"conf_scale": 0.25}),
            &[],
            &[
                Tensor::new(vec![1, 1, 2, 6], x).unwrap(),
                Tensor::new(vec![1, 1, 2, 6], c).unwrap(),
            ],
            2,
        )
        .unwrap();
        // All-zero window: top-left; equal values: first; NaN: the last NaN in scan order.
        assert_eq!(got[0].data, vec![10.0, 12.0, 20.0]);
        assert_eq!(&got[1].data[..2], &[0.0, 0.125]);
        assert!(got[1].data[2].is_nan());
    }

    /// One pooling case: (n, c, h, w, kernel, stride attr, padding, dilation, ceil_mode).
    type PoolCase = (
        usize,
        usize,
        usize,
        usize,
        [usize; 2],
        Option<[usize; 2]>,
        [usize; 2],
        [usize; 2],
        bool,
    );

    #[test]
    fn max_pool2d_matches_reference() {
        let mut rng = Rng::fresh("max_pool2d_matches_reference");
        let cases: &[PoolCase] = &[
            (2, 1, 13, 17, [2, 2], None, [0, 0], [1, 1], false),
            (2, 3, 13, 17, [3, 3], Some([2, 2]), [1, 1], [1, 1], false),
            (1, 5, 8, 11, [3, 2], Some([1, 1]), [1, 1], [1, 1], false),
            (2, 7, 9, 10, [5, 3], None, [2, 0], [1, 1], false),
            (1, 2, 1, 7, [1, 3], Some([1, 1]), [0, 1], [1, 1], false),
            (1, 1, 1, 1, [1, 1], None, [0, 0], [1, 1], false),
            // ceil_mode: partial last windows, and the "starts inside" rule (13, k3 s2 p1).
            (2, 3, 13, 17, [2, 2], None, [0, 0], [1, 1], true),
            (1, 5, 13, 10, [3, 3], Some([2, 2]), [1, 1], [1, 1], true),
            (2, 1, 1, 1, [2, 2], None, [0, 0], [1, 1], true),
            (1, 13, 6, 9, [3, 2], Some([3, 3]), [1, 1], [1, 1], true),
            // Dilation, with padding (taps skip into the image) and with ceil_mode.
            (2, 3, 11, 13, [3, 3], Some([1, 1]), [1, 1], [2, 2], false),
            (1, 7, 12, 9, [3, 2], Some([2, 1]), [1, 1], [3, 2], false),
            (2, 1, 9, 14, [3, 3], Some([2, 2]), [1, 1], [2, 3], true),
            (1, 1, 5, 5, [2, 2], Some([2, 2]), [1, 1], [4, 4], true),
        ];
        for &(n, c, h, w, k, s, p, d, ceil) in cases {
            let stride = s.unwrap_or(k);
            let ho = out_size(h, k[0], stride[0], p[0], d[0], ceil);
            let wo = out_size(w, k[1], stride[1], p[1], d[1], ceil);
            // Negative values so that −∞ padding (not 0) matters.
            let x = Tensor::new(vec![n, c, h, w], rng.vec(n * c * h * w, -10.0, -1.0)).unwrap();
            let mut attrs = json!({"kernel": k, "padding": p, "dilation": d, "ceil_mode": ceil});
            if let Some(s) = s {
                attrs["stride"] = json!(s);
            }
            let got = run_op(
                "max_pool2d",
                attrs.clone(),
                &[],
                std::slice::from_ref(&x),
                1,
            )
            .unwrap();
            let mut want = Vec::new();
            for pl in 0..n * c {
                want.extend(
                    pool_ref(
                        &x.data[pl * h * w..(pl + 1) * h * w],
                        h,
                        w,
                        k,
                        stride,
                        p,
                        d,
                        ho,
                        wo,
                    )
                    .into_iter()
                    .map(|(m, _)| m),
                );
            }
            let case = format!("n{n} c{c} {h}x{w} {attrs}");
            assert_eq!(got[0].shape, vec![n, c, ho, wo], "{case}");
            assert!(same_bits(&got[0].data, &want), "{case}: values differ");
        }
    }

    /// Values where the comparison order shows: ties, ±0, −∞ and NaN among negatives.
    fn awkward_values(rng: &mut Rng, n: usize) -> Vec<f32> {
        (0..n)
            .map(|_| match rng.below(10) {
                0 => f32::NAN,
                1 => 0.0,
                2 => -0.0,
                3 => f32::NEG_INFINITY,
                4 => -1.0,
                _ => rng.range(-10.0, -1.0),
            })
            .collect()
    }

    /// The four-output `max_pool2d_x4_f32` (2×2, stride 2, no padding, W % 8 == 0, whole windows)
    /// bit for bit against the reference, with ties, ±0, −∞ and NaN; odd H, batch 2, C = 3 and
    /// 5; and the cases that must take the one-output kernel (W % 8 != 0, a partial ceil-mode
    /// window, another window).
    #[test]
    fn max_pool2d_vec4_matches_reference() {
        let mut rng = Rng::fresh("max_pool2d_vec4_matches_reference");
        let (v4, v1) = ("max_pool2d_x4_f32", "max_pool2d_f32");
        // (n, c, h, w, attrs, kernel expected)
        let cases = [
            (2, 3, 13, 16, json!({}), v4),
            (1, 5, 8, 24, json!({"ceil_mode": true}), v4),
            (
                2,
                5,
                7,
                8,
                json!({"kernel": 2, "stride": 2, "padding": 0, "dilation": 1}),
                v4,
            ),
            (1, 3, 2, 40, json!({}), v4),
            (2, 3, 13, 16, json!({"ceil_mode": true}), v1),
            (1, 5, 6, 12, json!({}), v1),
            (2, 3, 9, 17, json!({}), v1),
            (1, 3, 8, 16, json!({"stride": 1}), v1),
            (
                1,
                3,
                8,
                16,
                json!({"kernel": 3, "stride": 2, "padding": 1}),
                v1,
            ),
        ];
        for (n, c, h, w, attrs, kernel) in cases {
            let mut attrs = attrs;
            if attrs.get("kernel").is_none() {
                attrs["kernel"] = json!([2, 2]);
            }
            let case = format!("n{n} c{c} {h}x{w} {attrs}");
            assert_eq!(
                dispatched_entries("max_pool2d", attrs.clone(), &[vec![n, c, h, w]], 1),
                [kernel],
                "{case}: kernel"
            );
            let x = Tensor::new(vec![n, c, h, w], awkward_values(&mut rng, n * c * h * w)).unwrap();
            let got = run_op(
                "max_pool2d",
                attrs.clone(),
                &[],
                std::slice::from_ref(&x),
                1,
            )
            .unwrap();
            let k = attrs["kernel"].as_u64().map_or([2, 2], |k| [k as usize; 2]);
            let stride = attrs["stride"].as_u64().map_or(k, |s| [s as usize; 2]);
            let p = attrs["padding"]
                .as_u64()
                .map_or([0, 0], |p| [p as usize; 2]);
            let ceil = attrs["ceil_mode"].as_bool().unwrap_or(false);
            let ho = out_size(h, k[0], stride[0], p[0], 1, ceil);
            let wo = out_size(w, k[1], stride[1], p[1], 1, ceil);
            let mut want = Vec::new();
            for pl in 0..n * c {
                let plane = &x.data[pl * h * w..(pl + 1) * h * w];
                let out = pool_ref(plane, h, w, k, stride, p, [1, 1], ho, wo);
                want.extend(out.into_iter().map(|(m, _)| m));
            }
            assert_eq!(got[0].shape, vec![n, c, ho, wo], "{case}");
            assert!(same_bits(&got[0].data, &want), "{case}: values differ");
        }
    }

    /// The four-output `conf_max_pool2d_x4_f32` (2×2, stride 2, W % 8 == 0) bit for bit: the
    /// carried x and the scaled maximum, with tied and NaN confidences; odd H, batch 2, C = 3
    /// and 5; and the shapes and windows that must take the one-output kernel.
    #[test]
    fn conf_max_pool2d_vec4_matches_reference() {
        let mut rng = Rng::fresh("conf_max_pool2d_vec4_matches_reference");
        let (v4, v1) = ("conf_max_pool2d_x4_f32", "conf_max_pool2d_f32");
        // (n, c, h, w, kernel, stride, kernel expected)
        let cases = [
            (2, 3, 13, 16, [2, 2], [2, 2], v4),
            (1, 5, 8, 24, [2, 2], [2, 2], v4),
            (2, 5, 7, 8, [2, 2], [2, 2], v4),
            (1, 3, 22, 152, [2, 2], [2, 2], v4),
            (2, 3, 6, 12, [2, 2], [2, 2], v1),
            (1, 5, 9, 18, [2, 2], [2, 2], v1),
            (1, 3, 8, 16, [2, 2], [1, 2], v1),
            (2, 3, 9, 24, [3, 3], [3, 3], v1),
        ];
        for (n, c, h, w, k, stride, kernel) in cases {
            let attrs = json!({"kernel": k, "stride": stride, "conf_scale": 0.25});
            let case = format!("n{n} c{c} {h}x{w} {attrs}");
            let shape = vec![n, c, h, w];
            assert_eq!(
                dispatched_entries(
                    "conf_max_pool2d",
                    attrs.clone(),
                    &[shape.clone(), shape.clone()],
                    2
                ),
                [kernel],
                "{case}: kernel"
            );
            let len = n * c * h * w;
            let x = Tensor::new(shape.clone(), rng.vec(len, 0.0, 80.0)).unwrap();
            let mut conf = tied_conf(&mut rng, len);
            for v in conf.iter_mut() {
                if rng.below(20) == 0 {
                    *v = f32::NAN;
                }
            }
            let cf = Tensor::new(shape, conf).unwrap();
            let got = run_op(
                "conf_max_pool2d",
                attrs.clone(),
                &[],
                &[x.clone(), cf.clone()],
                2,
            )
            .unwrap();
            let (ho, wo) = ((h - k[0]) / stride[0] + 1, (w - k[1]) / stride[1] + 1);
            let (mut want_x, mut want_c) = (Vec::new(), Vec::new());
            for pl in 0..n * c {
                let span = pl * h * w..(pl + 1) * h * w;
                let (xp, cp) = (&x.data[span.clone()], &cf.data[span]);
                for (m, at) in pool_ref(cp, h, w, k, stride, [0, 0], [1, 1], ho, wo) {
                    want_x.push(xp[at]);
                    want_c.push(m * 0.25);
                }
            }
            assert_eq!(got[0].shape, vec![n, c, ho, wo], "{case}");
            assert!(same_bits(&got[0].data, &want_x), "{case}: x' differs");
            assert!(same_bits(&got[1].data, &want_c), "{case}: c' differs");
        }
    }

    #[test]
    fn avg_pool2d_matches_reference() {
        let mut rng = Rng::fresh("avg_pool2d_matches_reference");
        let cases: &[PoolCase] = &[
            (2, 1, 13, 17, [2, 2], None, [0, 0], [1, 1], false),
            (2, 3, 13, 17, [3, 3], Some([2, 2]), [1, 1], [1, 1], false),
            (1, 5, 8, 11, [3, 2], Some([1, 1]), [1, 1], [1, 1], false),
            (2, 7, 9, 10, [5, 3], None, [2, 0], [1, 1], false),
            (1, 1, 1, 1, [1, 1], None, [0, 0], [1, 1], false),
            (2, 3, 13, 17, [2, 2], None, [0, 0], [1, 1], true),
            (1, 5, 13, 10, [3, 3], Some([2, 2]), [1, 1], [1, 1], true),
            (2, 1, 1, 1, [2, 2], None, [0, 0], [1, 1], true),
            (1, 13, 6, 9, [3, 2], Some([3, 3]), [1, 1], [1, 1], true),
            (2, 3, 7, 7, [7, 7], None, [3, 3], [1, 1], true),
        ];
        for &(n, c, h, w, k, s, p, _, ceil) in cases {
            for count_include_pad in [true, false] {
                let stride = s.unwrap_or(k);
                let ho = out_size(h, k[0], stride[0], p[0], 1, ceil);
                let wo = out_size(w, k[1], stride[1], p[1], 1, ceil);
                let x = Tensor::new(vec![n, c, h, w], rng.vec(n * c * h * w, -2.0, 5.0)).unwrap();
                let mut attrs = json!({"kernel": k, "padding": p, "ceil_mode": ceil,
                    "count_include_pad": count_include_pad});
                if let Some(s) = s {
                    attrs["stride"] = json!(s);
                }
                let got = run_op(
                    "avg_pool2d",
                    attrs.clone(),
                    &[],
                    std::slice::from_ref(&x),
                    1,
                )
                .unwrap();
                let mut want = Vec::new();
                for pl in 0..n * c {
                    want.extend(avg_ref(
                        &x.data[pl * h * w..(pl + 1) * h * w],
                        h,
                        w,
                        k,
                        stride,
                        p,
                        count_include_pad,
                        ho,
                        wo,
                    ));
                }
                let want = Tensor::new(vec![n, c, ho, wo], want).unwrap();
                assert_close(&format!("n{n} c{c} {h}x{w} {attrs}"), &got[0], &want, 1e-6);
            }
        }
    }

    /// Outputs of PyTorch 2.x `F.avg_pool2d` / `F.max_pool2d` on x = arange(1, 31) as 5x6
    /// (max pooling on −x), printed as f32.
    #[test]
    fn pools_match_torch_values() {
        let x: Vec<f32> = (1..=30).map(|v| v as f32).collect();
        let neg: Vec<f32> = x.iter().map(|v| -v).collect();
        #[rustfmt::skip]
        let cases: Vec<(&str, serde_json::Value, [usize; 2], Vec<f32>)> = vec![
            ("avg_pool2d", json!({"kernel": [3, 3], "stride": [2, 2], "padding": [1, 1], "ceil_mode": true}),
                [3, 4], vec![2.0, 4.0, 5.333_333_5, 3.0, 9.0, 15.0, 17.0, 9.0, 10.0, 16.0, 17.333_334, 9.0]),
            ("avg_pool2d", json!({"kernel": 3, "stride": 2, "padding": 1, "ceil_mode": true, "count_include_pad": false}),
                [3, 4], vec![4.5, 6.0, 8.0, 9.0, 13.5, 15.0, 17.0, 18.0, 22.5, 24.0, 26.0, 27.0]),
            ("avg_pool2d", json!({"kernel": [2, 2], "ceil_mode": true}),
                [3, 3], vec![4.5, 6.5, 8.5, 16.5, 18.5, 20.5, 25.5, 27.5, 29.5]),
            ("avg_pool2d", json!({"kernel": [3, 2], "stride": [2, 3], "padding": [1, 1], "ceil_mode": true}),
                [3, 3], vec![1.333_333_4, 4.333_333_5, 3.0, 6.5, 15.5, 9.0, 7.333_333_5, 16.333_334, 9.0]),
            ("max_pool2d", json!({"kernel": [3, 3], "stride": [2, 2], "padding": [1, 1], "dilation": [2, 2], "ceil_mode": true}),
                [2, 3], vec![-8.0, -8.0, -10.0, -8.0, -8.0, -10.0]),
            ("max_pool2d", json!({"kernel": [2, 2], "ceil_mode": true}),
                [3, 3], vec![-1.0, -3.0, -5.0, -13.0, -15.0, -17.0, -25.0, -27.0, -29.0]),
            ("max_pool2d", json!({"kernel": [2, 3], "stride": [3, 2], "padding": [1, 1], "dilation": [2, 1]}),
                [2, 3], vec![-7.0, -8.0, -10.0, -13.0, -14.0, -16.0]),
        ];
        for (op, attrs, [ho, wo], want) in cases {
            let input = if op == "max_pool2d" { &neg } else { &x };
            let t = Tensor::new(vec![1, 1, 5, 6], input.clone()).unwrap();
            let got = run_op(op, attrs.clone(), &[], &[t], 1).unwrap();
            let want = Tensor::new(vec![1, 1, ho, wo], want).unwrap();
            assert_close(&format!("{op} {attrs}"), &got[0], &want, 1e-7);
        }
    }

    fn err(op: &str, attrs: serde_json::Value, shapes: &[&[usize]]) -> String {
        let ins: Vec<Tensor> = shapes.iter().map(|s| Tensor::zeros(s.to_vec())).collect();
        let outputs = if op == "conf_max_pool2d" { 2 } else { 1 };
        match run_op(op, attrs, &[], &ins, outputs) {
            Ok(_) => panic!("{op}: expected an error"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn conf_max_pool2d_rejects_bad_shapes_and_attrs() {
        let e = err(
            "conf_max_pool2d",
            json!({}),
            &[&[1, 2, 6, 6], &[1, 2, 6, 5]],
        );
        assert!(e.contains("same shape"), "{e}");
        let e = err(
            "conf_max_pool2d",
            json!({"kernel": [4, 4]}),
            &[&[1, 1, 3, 8], &[1, 1, 3, 8]],
        );
        assert!(e.contains("smaller than the window"), "{e}");
        let e = err(
            "conf_max_pool2d",
            json!({"padding": [1, 1]}),
            &[&[1, 1, 4, 4], &[1, 1, 4, 4]],
        );
        assert!(e.contains("unknown attribute 'padding'"), "{e}");
        let e = err(
            "conf_max_pool2d",
            json!({"stride": [0, 2]}),
            &[&[1, 1, 4, 4], &[1, 1, 4, 4]],
        );
        assert!(e.contains("stride"), "{e}");
        let e = err(
            "conf_max_pool2d",
            json!({"kernel": "2"}),
            &[&[1, 1, 4, 4], &[1, 1, 4, 4]],
        );
        assert!(e.contains("kernel"), "{e}");
    }

    #[test]
    fn max_pool2d_rejects_bad_shapes_and_attrs() {
        let e = err(
            "max_pool2d",
            json!({"kernel": [3, 3], "padding": [2, 1]}),
            &[&[1, 1, 8, 8]],
        );
        assert!(e.contains("at most half"), "{e}");
        let e = err("max_pool2d", json!({"kernel": [5, 5]}), &[&[1, 1, 8, 4]]);
        assert!(e.contains("smaller than the window"), "{e}");
        let e = err("max_pool2d", json!({"conf_scale": 0.25}), &[&[1, 1, 8, 8]]);
        assert!(e.contains("unknown attribute 'conf_scale'"), "{e}");
        let e = err("max_pool2d", json!({"kernel": [0, 2]}), &[&[1, 1, 8, 8]]);
        assert!(e.contains("kernel"), "{e}");
    }

    #[test]
    fn avg_pool2d_rejects_bad_shapes_and_attrs() {
        let e = err(
            "avg_pool2d",
            json!({"kernel": [3, 3], "padding": [1, 2]}),
            &[&[1, 1, 8, 8]],
        );
        assert!(e.contains("at most half"), "{e}");
        let e = err("avg_pool2d", json!({"kernel": [5, 5]}), &[&[1, 1, 8, 4]]);
        assert!(e.contains("smaller than the window"), "{e}");
        let e = err("avg_pool2d", json!({"dilation": [2, 2]}), &[&[1, 1, 8, 8]]);
        assert!(e.contains("unknown attribute 'dilation'"), "{e}");
        let e = err(
            "avg_pool2d",
            json!({"count_include_pad": 1}),
            &[&[1, 1, 8, 8]],
        );
        assert!(e.contains("count_include_pad"), "{e}");
        let e = err("max_pool2d", json!({"dilation": [0, 1]}), &[&[1, 1, 8, 8]]);
        assert!(e.contains("dilation"), "{e}");
        let e = err("max_pool2d", json!({"ceil_mode": "yes"}), &[&[1, 1, 8, 8]]);
        assert!(e.contains("ceil_mode"), "{e}");
        // Dilation makes the window larger than the padded input: PyTorch's "too small".
        let e = err(
            "max_pool2d",
            json!({"kernel": 3, "stride": 1, "padding": 1, "dilation": 3}),
            &[&[1, 1, 2, 2]],
        );
        assert!(e.contains("smaller than the window 7"), "{e}");
    }
}
