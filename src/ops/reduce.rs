//! Reductions (`shaders/reduce.wgsl`): `reduce_mean`, `reduce_sum`, `reduce_max` over the
//! channels (`axes` [1] → `[N, 1, H, W]`) or over each plane (`axes` [2, 3] → `[N, C, 1, 1]`,
//! PyTorch's `AdaptiveAvgPool2d(1)` / `AdaptiveMaxPool2d(1)`), keepdim; and `softmax` over the
//! channels, max-subtracted.
//!
//! Sums are pairwise (see the shader), so their relative error grows with log(n): a mean over a
//! 352×1216 plane stays within 1e-6 of the exact value. `reduce_max` propagates NaN (`amax`).

use super::kernel::uniform_struct;
use super::{
    grid_1d, nchw, numel, Bind, BuildCtx, KernelDef, Op, Shape, Step, Uniform, UniformDecl,
};
use crate::device::Kernel;
use crate::error::Result;
use std::sync::Arc;

const FAMILY: &str = "reduce";
const WGSL: &str = include_str!("../../shaders/reduce.wgsl");
/// Invocations per workgroup of every kernel (the shader's `WG_SIZE`; the plane kernel's tree is
/// this wide, so a power of two).
const WG: u32 = 256;

uniform_struct! {
    struct ReduceParams {
        outer: u32,
        len: u32,
        plane: u32,
        _pad: u32,
    }
}

static REDUCE_CHANNELS: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "reduce_channels_f32",
    uniform: UniformDecl::of::<ReduceParams>(),
    bindings: 3,
    workgroup_size: WG,
};

static REDUCE_PLANE: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "reduce_plane_f32",
    uniform: UniformDecl::of::<ReduceParams>(),
    bindings: 3,
    workgroup_size: WG,
};

static SOFTMAX_CHANNELS: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "softmax_channels_f32",
    uniform: UniformDecl::of::<ReduceParams>(),
    bindings: 3,
    workgroup_size: WG,
};

pub(crate) static KERNELS: &[&KernelDef] = &[&REDUCE_CHANNELS, &REDUCE_PLANE, &SOFTMAX_CHANNELS];

/// Which axes a reduction runs over.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Axes {
    /// `[1]`: the channels of each pixel.
    Channels,
    /// `[2, 3]`: each H × W plane.
    Plane,
}

struct Reduce {
    kernel: Arc<Kernel>,
    axes: Axes,
}

/// Elements must be addressable with u32 in the kernels.
fn check_u32(x: &Shape) -> std::result::Result<(), String> {
    if numel(x) > u32::MAX as usize {
        return Err(format!("input {x:?} has more than 2^32 - 1 elements"));
    }
    Ok(())
}

/// `reduce_mean`, `reduce_sum`, `reduce_max`: x `[N, C, H, W]` → y, attribute `axes` ([1] or
/// [2, 3]; default [1]).
pub fn build_reduce(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=1, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let mut axes = attrs.i64s("axes", None, &[1])?;
    attrs.finish(&ctx.node.op)?;
    axes.sort_unstable();
    let axes = match axes.as_slice() {
        [1] => Axes::Channels,
        [2, 3] => Axes::Plane,
        _ => {
            return Err(ctx.err(format!(
                "attribute 'axes' must be [1] (channels) or [2, 3] (H and W), got {axes:?}"
            )))
        }
    };
    let code = match ctx.node.op.as_str() {
        "reduce_sum" => 0,
        "reduce_mean" => 1,
        _ => 2,
    };
    let def = match axes {
        Axes::Channels => &REDUCE_CHANNELS,
        Axes::Plane => &REDUCE_PLANE,
    };
    let kernel = ctx.kernel(def, &[("REDUCE_OP", code as f64)])?;
    Ok(Box::new(Reduce { kernel, axes }))
}

impl Op for Reduce {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        let [n, c, h, w] = nchw(&inputs[0], "input")?;
        check_u32(&inputs[0])?;
        Ok(vec![match self.axes {
            Axes::Channels => vec![n, 1, h, w],
            Axes::Plane => vec![n, c, 1, 1],
        }])
    }
    fn flops(&self, inputs: &[Shape], _: &[Shape]) -> u64 {
        numel(&inputs[0]) as u64
    }
    fn encode(&self, inputs: &[Shape], _: &[Shape]) -> Vec<Step> {
        let [n, c, h, w] = [inputs[0][0], inputs[0][1], inputs[0][2], inputs[0][3]];
        let (params, workgroups) = match self.axes {
            Axes::Channels => (
                ReduceParams {
                    outer: (n * h * w) as u32,
                    len: c as u32,
                    plane: (h * w) as u32,
                    _pad: 0,
                },
                grid_1d(n * h * w, WG),
            ),
            Axes::Plane => (
                ReduceParams {
                    outer: (n * c) as u32,
                    len: (h * w) as u32,
                    plane: (h * w) as u32,
                    _pad: 0,
                },
                // One workgroup per plane.
                grid_1d(n * c * WG as usize, WG),
            ),
        };
        vec![Step::Dispatch {
            kernel: self.kernel.clone(),
            uniform: Uniform::of(&params),
            binds: vec![Bind::Input(0), Bind::Output(0)],
            workgroups,
        }]
    }
}

struct Softmax {
    kernel: Arc<Kernel>,
}

/// `softmax`: x `[N, C, H, W]` → y, same shape, over the channels (attribute `axis`, must be 1).
pub fn build_softmax(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=1, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let axis = attrs.i64("axis", 1)?;
    attrs.finish("softmax")?;
    if axis != 1 {
        return Err(ctx.err(format!("only axis 1 (channels) is supported, got {axis}")));
    }
    let kernel = ctx.kernel(&SOFTMAX_CHANNELS, &[])?;
    Ok(Box::new(Softmax { kernel }))
}

impl Op for Softmax {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        nchw(&inputs[0], "input")?;
        check_u32(&inputs[0])?;
        Ok(vec![inputs[0].clone()])
    }
    fn flops(&self, inputs: &[Shape], _: &[Shape]) -> u64 {
        4 * numel(&inputs[0]) as u64
    }
    fn encode(&self, inputs: &[Shape], _: &[Shape]) -> Vec<Step> {
        let [n, c, h, w] = [inputs[0][0], inputs[0][1], inputs[0][2], inputs[0][3]];
        let params = ReduceParams {
            outer: (n * h * w) as u32,
            len: c as u32,
            plane: (h * w) as u32,
            _pad: 0,
        };
        vec![Step::Dispatch {
            kernel: self.kernel.clone(),
            uniform: Uniform::of(&params),
            binds: vec![Bind::Input(0), Bind::Output(0)],
            workgroups: grid_1d(n * h * w, WG),
        }]
    }
}

#[cfg(test)]
mod tests {
    use crate::exec::Tensor;
    use crate::ops::numel;
    use crate::testing::{assert_close, assert_refused, run_op, Rng};
    use serde_json::json;

    /// f64 reduction of `x` [N, C, H, W] over channels (`plane` false) or planes.
    fn reduce_ref(x: &Tensor, op: &str, plane: bool) -> Tensor {
        let [n, c, h, w] = [x.shape[0], x.shape[1], x.shape[2], x.shape[3]];
        let hw = h * w;
        let fold = |vals: &mut dyn Iterator<Item = f32>, len: usize| -> f32 {
            match op {
                "reduce_max" => {
                    vals.fold(
                        f32::NEG_INFINITY,
                        |m, v| {
                            if v > m || v.is_nan() {
                                v
                            } else {
                                m
                            }
                        },
                    )
                }
                "reduce_sum" => vals.map(|v| v as f64).sum::<f64>() as f32,
                _ => (vals.map(|v| v as f64).sum::<f64>() / len as f64) as f32,
            }
        };
        if plane {
            let data = (0..n * c)
                .map(|p| fold(&mut x.data[p * hw..(p + 1) * hw].iter().copied(), hw))
                .collect();
            Tensor::new(vec![n, c, 1, 1], data).unwrap()
        } else {
            let data = (0..n * hw)
                .map(|i| {
                    let (b, p) = (i / hw, i % hw);
                    fold(&mut (0..c).map(|ch| x.data[(b * c + ch) * hw + p]), c)
                })
                .collect();
            Tensor::new(vec![n, 1, h, w], data).unwrap()
        }
    }

    const SHAPES: [[usize; 4]; 7] = [
        [2, 13, 7, 9],
        [2, 1, 1, 1],
        [1, 5, 1, 13],
        [2, 3, 17, 1],
        [1, 7, 33, 29],
        [2, 1, 5, 5],
        [1, 300, 3, 2],
    ];

    #[test]
    fn reduce_matches_reference() {
        let mut rng = Rng::fresh("reduce_matches_reference");
        for op in ["reduce_mean", "reduce_sum", "reduce_max"] {
            for (axes, plane) in [
                (json!([1]), false),
                (json!([2, 3]), true),
                (json!([3, 2]), true),
            ] {
                for shape in SHAPES {
                    let x = Tensor::new(shape.to_vec(), rng.vec(numel(&shape), -3.0, 5.0)).unwrap();
                    let attrs = json!({ "axes": axes });
                    let got = run_op(op, attrs.clone(), &[], std::slice::from_ref(&x), 1).unwrap();
                    let want = reduce_ref(&x, op, plane);
                    let case = format!("{op} {attrs} {shape:?}");
                    if op == "reduce_max" {
                        assert_eq!(got[0].shape, want.shape, "{case}");
                        assert_eq!(got[0].data, want.data, "{case}: max is exact");
                    } else {
                        assert_close(&case, &got[0], &want, 1e-6);
                    }
                }
            }
        }
    }

    /// The default axis is the channels; NaN wins in reduce_max, as in `torch.amax`.
    #[test]
    fn reduce_defaults_and_nan() {
        let mut x = Tensor::new(vec![1, 3, 1, 2], vec![1.0, 2.0, 5.0, -1.0, 3.0, 0.5]).unwrap();
        let got = run_op("reduce_sum", json!({}), &[], std::slice::from_ref(&x), 1).unwrap();
        assert_eq!(got[0].shape, vec![1, 1, 1, 2]);
        assert_eq!(got[0].data, vec![9.0, 1.5]);
        x.data[2] = f32::NAN; // channel 1, pixel 0
        for (axes, at) in [(json!([1]), 0), (json!([2, 3]), 1)] {
            let got = run_op(
                "reduce_max",
                json!({ "axes": axes }),
                &[],
                std::slice::from_ref(&x),
                1,
            )
            .unwrap();
            assert!(got[0].data[at].is_nan(), "{axes}: {:?}", got[0].data);
            assert!(!got[0].data[1 - at].is_nan(), "{axes}: {:?}", got[0].data);
        }
    }

    /// A full KITTI-size plane: the mean (and sum) stay within 1e-6 relative of the f64 value,
    /// for depth-like positive values and for values around a large offset.
    #[test]
    fn reduce_mean_of_a_large_plane_is_accurate() {
        let mut rng = Rng::fresh("reduce_mean_of_a_large_plane_is_accurate");
        let (h, w) = (352, 1216);
        let mut data = rng.vec(h * w, 0.0, 80.0);
        data.extend(rng.vec(h * w, 999.0, 1001.0));
        data.extend(rng.sparse(h * w, 0.05, 1.0, 80.0));
        let x = Tensor::new(vec![1, 3, h, w], data).unwrap();
        for op in ["reduce_mean", "reduce_sum"] {
            let got = run_op(
                op,
                json!({"axes": [2, 3]}),
                &[],
                std::slice::from_ref(&x),
                1,
            )
            .unwrap();
            let want = reduce_ref(&x, op, true);
            for (c, (&g, &e)) in got[0].data.iter().zip(&want.data).enumerate() {
                let rel = ((g as f64 - e as f64) / e as f64).abs();
                eprintln!("{op} channel {c}: rel error {rel:.2e}");
                assert!(rel <= 1e-6, "{op} channel {c}: {g} vs {e} (rel {rel:.2e})");
            }
        }
        // Over many channels too.
        let x = Tensor::new(vec![1, 4096, 1, 3], rng.vec(4096 * 3, 0.0, 80.0)).unwrap();
        let got = run_op(
            "reduce_mean",
            json!({"axes": [1]}),
            &[],
            std::slice::from_ref(&x),
            1,
        )
        .unwrap();
        let want = reduce_ref(&x, "reduce_mean", false);
        for (&g, &e) in got[0].data.iter().zip(&want.data) {
            let rel = ((g as f64 - e as f64) / e as f64).abs();
            assert!(rel <= 1e-6, "channel mean {g} vs {e} (rel {rel:.2e})");
        }
    }

    fn softmax_ref(x: &Tensor) -> Tensor {
        let [n, c, h, w] = [x.shape[0], x.shape[1], x.shape[2], x.shape[3]];
        let hw = h * w;
        let mut y = x.clone();
        for b in 0..n {
            for p in 0..hw {
                let at = |ch: usize| (b * c + ch) * hw + p;
                let m = (0..c)
                    .map(|ch| x.data[at(ch)] as f64)
                    .fold(f64::MIN, f64::max);
                let s: f64 = (0..c).map(|ch| (x.data[at(ch)] as f64 - m).exp()).sum();
                for ch in 0..c {
                    y.data[at(ch)] = ((x.data[at(ch)] as f64 - m).exp() / s) as f32;
                }
            }
        }
        y
    }

    #[test]
    fn softmax_matches_reference() {
        let mut rng = Rng::fresh("softmax_matches_reference");
        for shape in SHAPES {
            for (lo, hi) in [(-3.0, 3.0), (-90.0, 90.0)] {
                let x = Tensor::new(shape.to_vec(), rng.vec(numel(&shape), lo, hi)).unwrap();
                let got = run_op(
                    "softmax",
                    json!({"axis": 1}),
                    &[],
                    std::slice::from_ref(&x),
                    1,
                )
                .unwrap();
                assert_close(
                    &format!("softmax {shape:?} in [{lo}, {hi}]"),
                    &got[0],
                    &softmax_ref(&x),
                    1e-6,
                );
            }
        }
        // Large logits do not overflow: max-subtracted.
        let x = Tensor::new(vec![1, 2, 1, 1], vec![1000.0, 999.0]).unwrap();
        let got = run_op("softmax", json!({}), &[], &[x], 1).unwrap();
        let e = (-1f64).exp();
        assert!(
            (got[0].data[0] as f64 - 1.0 / (1.0 + e)).abs() < 1e-7,
            "{:?}",
            got[0].data
        );
    }

    #[test]
    fn reduce_rejects_bad_attributes_and_shapes() {
        let x = Tensor::zeros(vec![1, 2, 3, 4]);
        for (op, attrs, words) in [
            ("reduce_mean", json!({"axes": [0]}), &["axes", "[2, 3]"][..]),
            ("reduce_sum", json!({"axes": [1, 2]}), &["axes"][..]),
            ("reduce_max", json!({"axes": [2]}), &["axes"][..]),
            ("reduce_mean", json!({"axes": "hw"}), &["axes"][..]),
            (
                "reduce_mean",
                json!({"keepdim": false}),
                &["unknown attribute 'keepdim'"][..],
            ),
            ("softmax", json!({"axis": 3}), &["axis 1"][..]),
            (
                "softmax",
                json!({"dim": 1}),
                &["unknown attribute 'dim'"][..],
            ),
        ] {
            assert_refused(op, &attrs, std::slice::from_ref(&x), 1, words);
        }
    }
}
