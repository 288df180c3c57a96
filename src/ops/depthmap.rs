//! Small depth-map ops (`shaders/depthmap.wgsl`) for classical depth completion (IP-Basic):
//! `invert_valid` (`x > threshold → max − x`), `select` (take `y` where a test on a condition
//! tensor holds, else `x`) and `column_fill_up` (per column, copy the top-most valid value to
//! every pixel above it, or give the mask of the pixels at or below it).

use super::kernel::uniform_struct;
use super::{
    grid_1d, nchw, numel, Bind, BuildCtx, KernelDef, Op, Shape, Step, Uniform, UniformDecl,
};
use crate::device::Kernel;
use crate::error::Result;
use std::sync::Arc;

const FAMILY: &str = "depthmap";
const WGSL: &str = include_str!("../../shaders/depthmap.wgsl");
/// Invocations per workgroup of the per-element kernels (the shader's `WG_SIZE`).
const WG: u32 = 256;
/// Invocations per workgroup of the per-column kernel.
const WG_COLS: u32 = 64;

uniform_struct! {
    struct InvertParams {
        n: u32,
        threshold: f32,
        max_value: f32,
        _pad: u32,
    }
}

uniform_struct! {
    struct SelectParams {
        n: u32,
        mode: u32,
        threshold: f32,
        use_mask: u32,
    }
}

uniform_struct! {
    struct ColumnParams {
        columns: u32,
        h: u32,
        w: u32,
        mode: u32,
        threshold: f32,
        _p0: u32,
        _p1: u32,
        _p2: u32,
    }
}

static INVERT_VALID: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "invert_valid_f32",
    uniform: UniformDecl::of::<InvertParams>(),
    bindings: 3,
    workgroup_size: WG,
};

static SELECT: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "select_f32",
    uniform: UniformDecl::of::<SelectParams>(),
    bindings: 6,
    workgroup_size: WG,
};

static COLUMN_FILL_UP: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "column_fill_up_f32",
    uniform: UniformDecl::of::<ColumnParams>(),
    bindings: 3,
    workgroup_size: WG_COLS,
};

/// Four elements per invocation with vec4 loads and stores, where the element count is a
/// multiple of 4.
static INVERT_VALID4: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "invert_valid_x4_f32",
    uniform: UniformDecl::of::<InvertParams>(),
    bindings: 3,
    workgroup_size: WG,
};

/// Four elements per invocation, where the element count is a multiple of 4.
static SELECT4: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "select_x4_f32",
    uniform: UniformDecl::of::<SelectParams>(),
    bindings: 6,
    workgroup_size: WG,
};

/// Four adjacent columns per invocation, where W % 4 == 0.
static COLUMN_FILL_UP4: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "column_fill_up_x4_f32",
    uniform: UniformDecl::of::<ColumnParams>(),
    bindings: 3,
    workgroup_size: WG_COLS,
};

pub(crate) static KERNELS: &[&KernelDef] = &[
    &INVERT_VALID,
    &INVERT_VALID4,
    &SELECT,
    &SELECT4,
    &COLUMN_FILL_UP,
    &COLUMN_FILL_UP4,
];

/// The kernel and its invocation count for a per-element op over `n` elements: the four-element
/// one where `n % 4 == 0`.
fn per_element<'k>(
    one: &'k Arc<Kernel>,
    four: &'k Arc<Kernel>,
    n: usize,
) -> (&'k Arc<Kernel>, usize) {
    if n % 4 == 0 {
        (four, n / 4)
    } else {
        (one, n)
    }
}

fn finite(ctx: &BuildCtx, name: &str, v: f32) -> Result<f32> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(ctx.err(format!("{name} must be a finite number, got {v}")))
    }
}

// ---- invert_valid ------------------------------------------------------------------------------

struct InvertValid {
    kernel: Arc<Kernel>,
    kernel4: Arc<Kernel>,
    threshold: f32,
    max: f32,
}

/// `invert_valid`: x → y, attrs `threshold` 0.1, `max` 100.0: `y = max − x` where
/// `x > threshold`, else `x` (empty pixels stay as they are).
pub fn build_invert_valid(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=1, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let threshold = finite(ctx, "threshold", attrs.f32("threshold", 0.1)?)?;
    let max = finite(ctx, "max", attrs.f32("max", 100.0)?)?;
    attrs.finish("invert_valid")?;
    Ok(Box::new(InvertValid {
        kernel: ctx.kernel(&INVERT_VALID, &[])?,
        kernel4: ctx.kernel(&INVERT_VALID4, &[])?,
        threshold,
        max,
    }))
}

impl Op for InvertValid {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        Ok(vec![inputs[0].clone()])
    }
    fn flops(&self, inputs: &[Shape], _: &[Shape]) -> u64 {
        numel(&inputs[0]) as u64
    }
    fn encode(&self, inputs: &[Shape], _: &[Shape]) -> Vec<Step> {
        let (kernel, n) = per_element(&self.kernel, &self.kernel4, numel(&inputs[0]));
        let params = InvertParams {
            n: n as u32,
            threshold: self.threshold,
            max_value: self.max,
            _pad: 0,
        };
        vec![Step::Dispatch {
            kernel: kernel.clone(),
            uniform: Uniform::of(&params),
            binds: vec![Bind::Input(0), Bind::Output(0)],
            workgroups: grid_1d(n, WG),
        }]
    }
}

// ---- select ------------------------------------------------------------------------------------

struct Select {
    kernel: Arc<Kernel>,
    kernel4: Arc<Kernel>,
    replace_valid: bool,
    threshold: f32,
    n_inputs: usize,
}

/// `select`: x, y [, cond [, mask]] → out, attrs `mode` `"fill_empty"` | `"replace_valid"`
/// (default `"fill_empty"`), `threshold` 0.1. `cond` defaults to `x`. `out = y` where the test
/// holds (`cond < threshold` for fill_empty, `cond > threshold` for replace_valid) and, when a
/// mask is given, `mask ≠ 0`; else `out = x`. All inputs have the same shape.
pub fn build_select(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(2..=4, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let mode = attrs.choice("mode", &["fill_empty", "replace_valid"], "fill_empty")?;
    let threshold = finite(ctx, "threshold", attrs.f32("threshold", 0.1)?)?;
    attrs.finish("select")?;
    Ok(Box::new(Select {
        kernel: ctx.kernel(&SELECT, &[])?,
        kernel4: ctx.kernel(&SELECT4, &[])?,
        replace_valid: mode == "replace_valid",
        threshold,
        n_inputs: ctx.node.inputs.len(),
    }))
}

impl Op for Select {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        const NAMES: [&str; 4] = ["x", "y", "cond", "mask"];
        for (k, s) in inputs.iter().enumerate().skip(1) {
            if *s != inputs[0] {
                return Err(format!(
                    "{} {s:?} must have the shape of x {:?}",
                    NAMES[k], inputs[0]
                ));
            }
        }
        Ok(vec![inputs[0].clone()])
    }
    fn flops(&self, inputs: &[Shape], _: &[Shape]) -> u64 {
        numel(&inputs[0]) as u64
    }
    fn encode(&self, inputs: &[Shape], _: &[Shape]) -> Vec<Step> {
        let (kernel, n) = per_element(&self.kernel, &self.kernel4, numel(&inputs[0]));
        let cond = if self.n_inputs >= 3 {
            Bind::Input(2)
        } else {
            Bind::Input(0)
        };
        let mask = if self.n_inputs == 4 {
            Bind::Input(3)
        } else {
            Bind::Input(0)
        };
        let params = SelectParams {
            n: n as u32,
            mode: self.replace_valid as u32,
            threshold: self.threshold,
            use_mask: (self.n_inputs == 4) as u32,
        };
        vec![Step::Dispatch {
            kernel: kernel.clone(),
            uniform: Uniform::of(&params),
            binds: vec![Bind::Input(0), Bind::Input(1), cond, mask, Bind::Output(0)],
            workgroups: grid_1d(n, WG),
        }]
    }
}

// ---- column_fill_up ----------------------------------------------------------------------------

struct ColumnFillUp {
    kernel: Arc<Kernel>,
    kernel4: Arc<Kernel>,
    mask: bool,
    threshold: f32,
}

/// `column_fill_up`: x `[N, C, H, W]` → y, attrs `threshold` 0.1, `mode` `"value"` |
/// `"mask"`. Per column, the top-most pixel with `x > threshold` is found; `"value"` copies its
/// value to every pixel above it (the rest is `x`), `"mask"` gives 0 above it and 1 elsewhere.
/// A column without such a pixel is unchanged (`"value"`) or all 1 (`"mask"`).
pub fn build_column_fill_up(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=1, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let threshold = finite(ctx, "threshold", attrs.f32("threshold", 0.1)?)?;
    let mode = attrs.choice("mode", &["value", "mask"], "value")?;
    attrs.finish("column_fill_up")?;
    Ok(Box::new(ColumnFillUp {
        kernel: ctx.kernel(&COLUMN_FILL_UP, &[])?,
        kernel4: ctx.kernel(&COLUMN_FILL_UP4, &[])?,
        mask: mode == "mask",
        threshold,
    }))
}

impl Op for ColumnFillUp {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        nchw(&inputs[0], "input")?;
        Ok(vec![inputs[0].clone()])
    }
    fn flops(&self, inputs: &[Shape], _: &[Shape]) -> u64 {
        numel(&inputs[0]) as u64
    }
    fn encode(&self, inputs: &[Shape], _: &[Shape]) -> Vec<Step> {
        let [n, c, h, w] = [inputs[0][0], inputs[0][1], inputs[0][2], inputs[0][3]];
        // W % 4 == 0: four adjacent columns per invocation, `columns` counts the groups.
        let (kernel, columns) = if w % 4 == 0 {
            (&self.kernel4, n * c * w / 4)
        } else {
            (&self.kernel, n * c * w)
        };
        let params = ColumnParams {
            columns: columns as u32,
            h: h as u32,
            w: w as u32,
            mode: self.mask as u32,
            threshold: self.threshold,
            _p0: 0,
            _p1: 0,
            _p2: 0,
        };
        vec![Step::Dispatch {
            kernel: kernel.clone(),
            uniform: Uniform::of(&params),
            binds: vec![Bind::Input(0), Bind::Output(0)],
            workgroups: grid_1d(columns, WG_COLS),
        }]
    }
}

#[cfg(test)]
mod tests {
    use crate::exec::Tensor;
    use crate::testing::{run_op, Rng};
    use serde_json::json;

    /// Element counts not a multiple of 4 (the one-element kernels), then multiples of 4 with
    /// W % 4 == 0 (every four-wide kernel) and W % 4 != 0 (four-element kernels, one-column
    /// `column_fill_up`): odd H, batch 2, channels 3.
    const SHAPES: [[usize; 4]; 8] = [
        [2, 1, 9, 13],
        [1, 3, 7, 5],
        [2, 3, 1, 11],
        [1, 1, 11, 1],
        [2, 1, 5, 8],
        [1, 3, 3, 4],
        [2, 3, 7, 12],
        [2, 1, 3, 6],
    ];

    /// Asserts `op` on inputs of `shape` dispatches `four` where `vec4` holds, else `one`.
    fn assert_entry(
        op: &str,
        attrs: serde_json::Value,
        shapes: &[Vec<usize>],
        vec4: bool,
        four: &str,
        one: &str,
    ) {
        let got = crate::testing::dispatched_entries(op, attrs, shapes, 1);
        let want = if vec4 { four } else { one };
        assert_eq!(got, [want], "{op} on {shapes:?}");
    }

    fn sparse(rng: &mut Rng, shape: &[usize], density: f32) -> Tensor {
        let n: usize = shape.iter().product();
        Tensor::new(shape.to_vec(), rng.sparse(n, density, 0.0, 90.0)).unwrap()
    }

    fn exact(case: &str, got: &Tensor, want: &Tensor) {
        assert_eq!(got.shape, want.shape, "{case}: shape");
        let bad = got
            .data
            .iter()
            .zip(&want.data)
            .position(|(a, b)| a.to_bits() != b.to_bits());
        assert!(
            bad.is_none(),
            "{case}: first mismatch at {} (got {}, want {})",
            bad.unwrap(),
            got.data[bad.unwrap()],
            want.data[bad.unwrap()]
        );
    }

    #[test]
    fn invert_valid_matches_reference() {
        let mut rng = Rng::fresh("invert_valid_matches_reference");
        for shape in SHAPES {
            let x = sparse(&mut rng, &shape, 0.5);
            for (attrs, thr, max) in [
                (json!({}), 0.1f32, 100.0f32),
                (json!({"threshold": 20.0, "max": 80.0}), 20.0, 80.0),
            ] {
                let got = run_op(
                    "invert_valid",
                    attrs.clone(),
                    &[],
                    std::slice::from_ref(&x),
                    1,
                )
                .unwrap();
                let want = Tensor::new(
                    x.shape.clone(),
                    x.data
                        .iter()
                        .map(|&v| if v > thr { max - v } else { v })
                        .collect(),
                )
                .unwrap();
                exact(
                    &format!("invert_valid {attrs} on {shape:?}"),
                    &got[0],
                    &want,
                );
                assert_entry(
                    "invert_valid",
                    attrs,
                    &[shape.to_vec()],
                    x.data.len() % 4 == 0,
                    "invert_valid_x4_f32",
                    "invert_valid_f32",
                );
            }
        }
    }

    #[test]
    fn select_matches_reference() {
        let mut rng = Rng::fresh("select_matches_reference");
        for shape in SHAPES {
            let x = sparse(&mut rng, &shape, 0.5);
            let y = sparse(&mut rng, &shape, 0.9);
            let cond = sparse(&mut rng, &shape, 0.5);
            let n: usize = shape.iter().product();
            let mask = Tensor::new(
                shape.to_vec(),
                (0..n).map(|_| (rng.uniform() < 0.5) as u8 as f32).collect(),
            )
            .unwrap();
            for mode in ["fill_empty", "replace_valid"] {
                for k in 2..=4 {
                    let inputs = [x.clone(), y.clone(), cond.clone(), mask.clone()];
                    let got = run_op(
                        "select",
                        json!({"mode": mode, "threshold": 0.5}),
                        &[],
                        &inputs[..k],
                        1,
                    )
                    .unwrap();
                    let c = if k >= 3 { &cond } else { &x };
                    let want: Vec<f32> = (0..n)
                        .map(|i| {
                            let test = if mode == "fill_empty" {
                                c.data[i] < 0.5
                            } else {
                                c.data[i] > 0.5
                            };
                            if test && (k < 4 || mask.data[i] != 0.0) {
                                y.data[i]
                            } else {
                                x.data[i]
                            }
                        })
                        .collect();
                    exact(
                        &format!("select {mode} with {k} inputs on {shape:?}"),
                        &got[0],
                        &Tensor::new(shape.to_vec(), want).unwrap(),
                    );
                    assert_entry(
                        "select",
                        json!({"mode": mode}),
                        &vec![shape.to_vec(); k],
                        n % 4 == 0,
                        "select_x4_f32",
                        "select_f32",
                    );
                }
            }
        }
        // Default mode is fill_empty with threshold 0.1.
        let x = Tensor::new(vec![1, 1, 1, 3], vec![0.0, 0.05, 2.0]).unwrap();
        let y = Tensor::new(vec![1, 1, 1, 3], vec![7.0, 8.0, 9.0]).unwrap();
        let got = run_op("select", json!({}), &[], &[x, y], 1).unwrap();
        assert_eq!(got[0].data, vec![7.0, 8.0, 2.0]);
    }

    fn column_ref(x: &Tensor, thr: f32, mask: bool) -> Tensor {
        let [n, c, h, w] = [x.shape[0], x.shape[1], x.shape[2], x.shape[3]];
        let mut y = x.clone();
        for p in 0..n * c {
            for j in 0..w {
                let at = |i: usize| p * h * w + i * w + j;
                let top = (0..h).find(|&i| x.data[at(i)] > thr);
                for i in 0..h {
                    let above = top.is_some_and(|t| i < t);
                    y.data[at(i)] = match (mask, above) {
                        (true, a) => (!a) as u8 as f32,
                        (false, true) => x.data[at(top.unwrap_or(0))],
                        (false, false) => x.data[at(i)],
                    };
                }
            }
        }
        y
    }

    #[test]
    fn column_fill_up_matches_reference() {
        let mut rng = Rng::fresh("column_fill_up_matches_reference");
        for shape in SHAPES.iter().chain(&[[1, 1, 33, 7], [1, 2, 33, 16]]) {
            // Sparse enough that some columns are empty; negative values below the threshold too.
            let n: usize = shape.iter().product();
            let x = Tensor::new(shape.to_vec(), rng.sparse(n, 0.15, -1.0, 50.0)).unwrap();
            for (attrs, thr, mask) in [
                (json!({}), 0.1, false),
                (json!({"mode": "mask"}), 0.1, true),
                (json!({"threshold": 10.0}), 10.0, false),
            ] {
                let got = run_op(
                    "column_fill_up",
                    attrs.clone(),
                    &[],
                    std::slice::from_ref(&x),
                    1,
                )
                .unwrap();
                exact(
                    &format!("column_fill_up {attrs} on {shape:?}"),
                    &got[0],
                    &column_ref(&x, thr, mask),
                );
                assert_entry(
                    "column_fill_up",
                    attrs,
                    &[shape.to_vec()],
                    shape[3] % 4 == 0,
                    "column_fill_up_x4_f32",
                    "column_fill_up_f32",
                );
            }
        }
    }

    #[test]
    fn depthmap_ops_reject_bad_attributes_and_shapes() {
        let x = Tensor::zeros(vec![1, 1, 4, 4]);
        let bad = [
            ("invert_valid", json!({"max": "far"}), "max"),
            (
                "invert_valid",
                json!({"maximum": 100.0}),
                "unknown attribute",
            ),
            ("select", json!({"mode": "fill"}), "mode"),
            ("select", json!({"threshold": true}), "threshold"),
            ("column_fill_up", json!({"mode": "down"}), "mode"),
            ("column_fill_up", json!({"value": 1.0}), "unknown attribute"),
        ];
        for (op, attrs, want) in bad {
            let inputs = if op == "select" {
                vec![x.clone(), x.clone()]
            } else {
                vec![x.clone()]
            };
            let e = run_op(op, attrs.clone(), &[], &inputs, 1)
                .err()
                .unwrap_or_else(|| panic!("{op} {attrs} accepted"));
            assert!(
                e.to_string().contains(want),
                "{op} {attrs}: '{e}' does not mention '{want}'"
            );
        }
        let e = run_op("select", json!({}), &[], std::slice::from_ref(&x), 1)
            .expect_err("select with one input accepted");
        assert!(e.to_string().contains("inputs"), "{e}");
        let e = run_op(
            "select",
            json!({}),
            &[],
            &[x.clone(), x.clone(), x.clone(), x.clone(), x.clone()],
            1,
        )
        .expect_err("select with five inputs accepted");
        assert!(e.to_string().contains("inputs"), "{e}");
        let small = Tensor::zeros(vec![1, 1, 4, 3]);
        let e = run_op("select", json!({}), &[], &[x.clone(), small.clone()], 1)
            .expect_err("select of mismatched shapes accepted");
        assert!(e.to_string().contains("shape of x"), "{e}");
        let e = run_op(
            "select",
            json!({}),
            &[],
            &[x.clone(), x.clone(), x.clone(), small],
            1,
        )
        .expect_err("mask of another shape accepted");
        assert!(e.to_string().contains("mask"), "{e}");
    }
}
