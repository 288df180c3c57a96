//! Max pooling (`shaders/pool.wgsl`): `max_pool2d` and `conf_max_pool2d`, which max-pools a
//! confidence and carries the data value found at the argmax along.
//!
//! Both follow PyTorch's CPU `max_pool2d` (floor mode): the window is scanned row-major and
//! an element replaces the running maximum only when strictly greater (or NaN), so the first
//! maximum wins.

use super::{fbits, grid_1d, nchw, window_out, Bind, BuildCtx, Op, Shape, Step};
use crate::device::Kernel;
use crate::error::Result;
use std::sync::Arc;

const FAMILY: &str = "pool";
const WGSL: &str = include_str!("../../shaders/pool.wgsl");
const WG: u32 = 256;

/// Window geometry shared by both ops.
struct Window {
    kernel: [usize; 2],
    stride: [usize; 2],
    padding: [usize; 2],
}

impl Window {
    fn parse(ctx: &BuildCtx, attrs: &super::Attrs, with_padding: bool) -> Result<Window> {
        let kernel = attrs.pair("kernel", 2, 1)?;
        let s = attrs.usizes("stride", 2, &kernel)?;
        if s[0] == 0 || s[1] == 0 {
            return Err(ctx.err(format!("attribute 'stride' must be at least 1, got {s:?}")));
        }
        let padding = if with_padding {
            attrs.pair("padding", 0, 0)?
        } else {
            [0, 0]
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
        })
    }

    /// Output `[N, C, Ho, Wo]` for an input `[N, C, H, W]`.
    fn out_shape(&self, x: &Shape, what: &str) -> std::result::Result<Shape, String> {
        let [n, c, h, w] = nchw(x, what)?;
        let ho = window_out(h, self.kernel[0], self.stride[0], self.padding[0], 1)
            .map_err(|e| format!("along H: {e}"))?;
        let wo = window_out(w, self.kernel[1], self.stride[1], self.padding[1], 1)
            .map_err(|e| format!("along W: {e}"))?;
        Ok(vec![n, c, ho, wo])
    }

    fn uniform(&self, x: &Shape, out: &Shape, scale: f32) -> (Vec<u32>, usize) {
        let total = out.iter().product::<usize>();
        let u = vec![
            total as u32,
            x[2] as u32,
            x[3] as u32,
            out[2] as u32,
            out[3] as u32,
            self.kernel[0] as u32,
            self.kernel[1] as u32,
            self.stride[0] as u32,
            self.stride[1] as u32,
            self.padding[0] as u32,
            self.padding[1] as u32,
            fbits(scale),
        ];
        (u, total)
    }
}

struct ConfMaxPool {
    kernel: Arc<Kernel>,
    win: Window,
    scale: f32,
}

/// `conf_max_pool2d`: x, c `[N, C, H, W]` → x', c' `[N, C, Ho, Wo]`; attrs `kernel` [2,2],
/// `stride` (default = kernel), `conf_scale` 1.0.
pub fn build_conf_max_pool2d(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(2..=2, 2)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let win = Window::parse(ctx, &attrs, false)?;
    let scale = attrs.f32("conf_scale", 1.0)?;
    attrs.finish("conf_max_pool2d")?;
    if !scale.is_finite() {
        return Err(ctx.err(format!("conf_scale must be finite, got {scale}")));
    }
    let kernel = ctx.kernel(FAMILY, WGSL, "conf_max_pool2d_f32", &[])?;
    Ok(Box::new(ConfMaxPool { kernel, win, scale }))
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
        let (uniform, total) = self.win.uniform(&inputs[0], &outputs[0], self.scale);
        vec![Step::Dispatch {
            kernel: self.kernel.clone(),
            uniform,
            binds: vec![
                Bind::Input(0),
                Bind::Input(1),
                Bind::Output(0),
                Bind::Output(1),
            ],
            workgroups: grid_1d(total, WG),
        }]
    }
}

struct MaxPool {
    kernel: Arc<Kernel>,
    win: Window,
}

/// `max_pool2d`: x `[N, C, H, W]` → y; attrs `kernel` [2,2], `stride` (default = kernel),
/// `padding` [0,0] (at most half the kernel; padding reads −∞).
pub fn build_max_pool2d(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=1, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let win = Window::parse(ctx, &attrs, true)?;
    attrs.finish("max_pool2d")?;
    let kernel = ctx.kernel(FAMILY, WGSL, "max_pool2d_f32", &[])?;
    Ok(Box::new(MaxPool { kernel, win }))
}

impl Op for MaxPool {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        Ok(vec![self.win.out_shape(&inputs[0], "input")?])
    }
    fn flops(&self, _: &[Shape], outputs: &[Shape]) -> u64 {
        (outputs[0].iter().product::<usize>() * self.win.kernel[0] * self.win.kernel[1]) as u64
    }
    fn encode(&self, inputs: &[Shape], outputs: &[Shape]) -> Vec<Step> {
        let (uniform, total) = self.win.uniform(&inputs[0], &outputs[0], 1.0);
        vec![Step::Dispatch {
            kernel: self.kernel.clone(),
            uniform,
            binds: vec![Bind::Input(0), Bind::Output(0)],
            workgroups: grid_1d(total, WG),
        }]
    }
}

#[cfg(test)]
mod tests {
    use crate::exec::Tensor;
    use crate::testing::{run_op, Rng};
    use serde_json::json;

    /// PyTorch CPU max pooling with argmax: (value, flat index into the plane) per output.
    #[allow(clippy::too_many_arguments)]
    fn pool_ref(
        plane: &[f32],
        h: usize,
        w: usize,
        k: [usize; 2],
        s: [usize; 2],
        p: [usize; 2],
        ho: usize,
        wo: usize,
    ) -> Vec<(f32, usize)> {
        let mut out = Vec::with_capacity(ho * wo);
        for oy in 0..ho {
            for ox in 0..wo {
                let y0 = (oy * s[0]) as isize - p[0] as isize;
                let x0 = (ox * s[1]) as isize - p[1] as isize;
                let (ys, xs) = (y0.max(0) as usize, x0.max(0) as usize);
                let (ye, xe) = (
                    ((y0 + k[0] as isize) as usize).min(h),
                    ((x0 + k[1] as isize) as usize).min(w),
                );
                let mut m = f32::NEG_INFINITY;
                let mut best = ys * w + xs;
                for y in ys..ye {
                    for x in xs..xe {
                        let v = plane[y * w + x];
                        if v > m || v.is_nan() {
                            m = v;
                            best = y * w + x;
                        }
                    }
                }
                out.push((m, best));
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
                for (m, at) in pool_ref(cp, h, w, k, stride, [0, 0], ho, wo) {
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

    #[test]
    fn max_pool2d_matches_reference() {
        let mut rng = Rng::fresh("max_pool2d_matches_reference");
        // (n, c, h, w, kernel, stride attr, padding)
        type Case = (
            usize,
            usize,
            usize,
            usize,
            [usize; 2],
            Option<[usize; 2]>,
            [usize; 2],
        );
        let cases: &[Case] = &[
            (2, 1, 13, 17, [2, 2], None, [0, 0]),
            (2, 3, 13, 17, [3, 3], Some([2, 2]), [1, 1]),
            (1, 5, 8, 11, [3, 2], Some([1, 1]), [1, 1]),
            (2, 7, 9, 10, [5, 3], None, [2, 0]),
            (1, 2, 1, 7, [1, 3], Some([1, 1]), [0, 1]),
            (1, 1, 1, 1, [1, 1], None, [0, 0]),
        ];
        for &(n, c, h, w, k, s, p) in cases {
            let stride = s.unwrap_or(k);
            let ho = (h + 2 * p[0] - k[0]) / stride[0] + 1;
            let wo = (w + 2 * p[1] - k[1]) / stride[1] + 1;
            // Negative values so that −∞ padding (not 0) matters.
            let x = Tensor::new(vec![n, c, h, w], rng.vec(n * c * h * w, -10.0, -1.0)).unwrap();
            let mut attrs = json!({"kernel": k, "padding": p});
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

    fn err(op: &str, attrs: serde_json::Value, shapes: &[&[usize]]) -> String {
        let ins: Vec<Tensor> = shapes.iter().map(|s| Tensor::zeros(s.to_vec())).collect();
        match run_op(op, attrs, &[], &ins, if op == "max_pool2d" { 1 } else { 2 }) {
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
}
