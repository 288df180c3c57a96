//! Shape ops (`shaders/shape.wgsl`): `constant` (a stored tensor as a graph value), `reshape`
//! and `slice`. Contiguous data makes them buffer copies (`Step::Copy`); only a slice with many
//! outer blocks (e.g. along W) runs a gather kernel.

use super::kernel::uniform_struct;
use super::{grid_1d, numel, Bind, BuildCtx, KernelDef, Op, Shape, Step, Uniform, UniformDecl};
use crate::device::Kernel;
use crate::error::Result;
use std::sync::Arc;

const FAMILY: &str = "shape";
const WGSL: &str = include_str!("../../shaders/shape.wgsl");
/// Invocations per workgroup of the slice kernel (the shader's `WG_SIZE`).
const WG: u32 = 256;
/// A slice with at most this many outer blocks is one copy per block; beyond, a dispatch.
const MAX_COPIES: usize = 16;

/// Checks that a shape's element count can be indexed with u32 in the kernels.
fn check_u32(s: &[usize], what: &str) -> std::result::Result<(), String> {
    if numel(s) > u32::MAX as usize {
        return Err(format!("{what} {s:?} has more than 2^32 - 1 elements"));
    }
    Ok(())
}

struct Constant {
    shape: Shape,
    value: Arc<wgpu::Buffer>,
}

/// `constant`: no inputs → y, the parameter `value` (any shape, at least one element).
pub fn build_constant(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(0..=0, 1)?;
    ctx.expect_params(&["value"], &[])?;
    ctx.attrs().finish("constant")?;
    let (_, p) = ctx
        .param("value")
        .ok_or_else(|| ctx.err("missing parameter 'value'"))?;
    if p.data.is_empty() {
        return Err(ctx.err(format!(
            "parameter 'value' has shape {:?}: a constant needs at least one element",
            p.shape
        )));
    }
    Ok(Box::new(Constant {
        shape: p.shape.clone(),
        value: ctx.upload("value", &p.data)?,
    }))
}

impl Op for Constant {
    fn output_shapes(&self, _: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        Ok(vec![self.shape.clone()])
    }
    fn encode(&self, _: &[Shape], outputs: &[Shape]) -> Vec<Step> {
        vec![Step::Copy {
            src: Bind::Param(self.value.clone()),
            src_offset: 0,
            dst: Bind::Output(0),
            dst_offset: 0,
            size: (numel(&outputs[0]) * 4) as u64,
        }]
    }
}

struct Reshape {
    spec: Vec<i64>,
}

/// `reshape`: x → y with the same elements in the same order, attribute `shape`: one entry per
/// output dim, `0` copying the input dim at that position, at most one `-1` inferred.
pub fn build_reshape(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=1, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    if !attrs.has("shape") {
        return Err(ctx.err("attribute 'shape' is required"));
    }
    let spec = attrs.i64s("shape", None, &[])?;
    attrs.finish("reshape")?;
    if spec.is_empty() {
        return Err(ctx.err("attribute 'shape' must have at least one entry"));
    }
    if let Some(bad) = spec.iter().find(|&&d| d < -1) {
        return Err(ctx.err(format!(
            "attribute 'shape' {spec:?}: entry {bad} (dims are ≥ 1, 0 = copy, -1 = infer)"
        )));
    }
    if spec.iter().filter(|&&d| d == -1).count() > 1 {
        return Err(ctx.err(format!("attribute 'shape' {spec:?} has more than one -1")));
    }
    Ok(Box::new(Reshape { spec }))
}

impl Op for Reshape {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        let x = &inputs[0];
        let total = numel(x);
        let mut out = Vec::with_capacity(self.spec.len());
        for (i, &d) in self.spec.iter().enumerate() {
            out.push(match d {
                0 => *x.get(i).ok_or_else(|| {
                    format!(
                        "shape {:?}: entry {i} is 0 (copy) but the input {x:?} has rank {}",
                        self.spec,
                        x.len()
                    )
                })?,
                -1 => 0, // filled in below
                d => d as usize,
            });
        }
        let known: usize = out.iter().filter(|&&d| d != 0).product();
        if let Some(at) = self.spec.iter().position(|&d| d == -1) {
            if total % known != 0 {
                return Err(format!(
                    "cannot reshape {x:?} ({total} elements) to {:?}: {total} is not a multiple of {known}",
                    self.spec
                ));
            }
            out[at] = total / known;
        } else if known != total {
            return Err(format!(
                "cannot reshape {x:?} ({total} elements) to {:?} ({known} elements)",
                self.spec
            ));
        }
        Ok(vec![out])
    }
    fn encode(&self, inputs: &[Shape], _: &[Shape]) -> Vec<Step> {
        vec![Step::Copy {
            src: Bind::Input(0),
            src_offset: 0,
            dst: Bind::Output(0),
            dst_offset: 0,
            size: (numel(&inputs[0]) * 4) as u64,
        }]
    }
}

uniform_struct! {
    struct SliceParams {
        n: u32,
        inner: u32,
        len: u32,
        size: u32,
        start: u32,
        _p0: u32,
        _p1: u32,
        _p2: u32,
    }
}

static SLICE: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "slice_f32",
    uniform: UniformDecl::of::<SliceParams>(),
    bindings: 3,
    workgroup_size: WG,
};

pub(crate) static KERNELS: &[&KernelDef] = &[&SLICE];

struct Slice {
    kernel: Arc<Kernel>,
    axis: i64,
    start: i64,
    end: i64,
}

/// A slice resolved against an input shape: view the input as `[outer, size, inner]`.
struct Resolved {
    axis: usize,
    outer: usize,
    size: usize,
    inner: usize,
    start: usize,
    len: usize,
}

impl Slice {
    fn resolve(&self, x: &Shape) -> std::result::Result<Resolved, String> {
        let rank = x.len() as i64;
        if rank == 0 {
            return Err("input must have rank ≥ 1".into());
        }
        if self.axis < -rank || self.axis >= rank {
            return Err(format!(
                "axis {} is out of range for the input {x:?} (rank {rank})",
                self.axis
            ));
        }
        let axis = self.axis.rem_euclid(rank) as usize;
        let size = x[axis] as i64;
        // Python slice bounds: negative from the end, then clamped to [0, size].
        let bound = |v: i64| {
            if v < 0 {
                (v + size).max(0)
            } else {
                v.min(size)
            }
        };
        let (start, end) = (bound(self.start), bound(self.end));
        if end <= start {
            return Err(format!(
                "slice [{}, {}) of axis {axis} (size {size}) is empty",
                self.start, self.end
            ));
        }
        Ok(Resolved {
            axis,
            outer: x[..axis].iter().product(),
            size: size as usize,
            inner: x[axis + 1..].iter().product(),
            start: start as usize,
            len: (end - start) as usize,
        })
    }
}

/// `slice`: x → y, attributes `axis` (1; negative counts from the end), `start` (0), `end`
/// (exclusive, default the end; both negative from the end and clamped as in Python), `step` (1,
/// the only one supported).
pub fn build_slice(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=1, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let axis = attrs.i64("axis", 1)?;
    let start = attrs.i64("start", 0)?;
    let end = attrs.i64("end", i64::MAX)?;
    let step = attrs.i64("step", 1)?;
    attrs.finish("slice")?;
    if step != 1 {
        return Err(ctx.err(format!("only step 1 is supported, got {step}")));
    }
    let kernel = ctx.kernel(&SLICE, &[])?;
    Ok(Box::new(Slice {
        kernel,
        axis,
        start,
        end,
    }))
}

impl Op for Slice {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        let x = &inputs[0];
        check_u32(x, "input")?;
        let r = self.resolve(x)?;
        let mut out = x.clone();
        out[r.axis] = r.len;
        Ok(vec![out])
    }
    fn encode(&self, inputs: &[Shape], outputs: &[Shape]) -> Vec<Step> {
        let Ok(r) = self.resolve(&inputs[0]) else {
            return Vec::new(); // checked by output_shapes
        };
        let (block_in, block_out) = (r.size * r.inner, r.len * r.inner);
        if r.outer <= MAX_COPIES || r.len == r.size {
            let (outer, block_in, block_out) = if r.len == r.size {
                (1, numel(&inputs[0]), numel(&inputs[0]))
            } else {
                (r.outer, block_in, block_out)
            };
            return (0..outer)
                .map(|o| Step::Copy {
                    src: Bind::Input(0),
                    src_offset: ((o * block_in + r.start * r.inner) * 4) as u64,
                    dst: Bind::Output(0),
                    dst_offset: (o * block_out * 4) as u64,
                    size: (block_out * 4) as u64,
                })
                .collect();
        }
        let n = numel(&outputs[0]);
        let params = SliceParams {
            n: n as u32,
            inner: r.inner as u32,
            len: r.len as u32,
            size: r.size as u32,
            start: r.start as u32,
            _p0: 0,
            _p1: 0,
            _p2: 0,
        };
        vec![Step::Dispatch {
            kernel: self.kernel.clone(),
            uniform: Uniform::of(&params),
            binds: vec![Bind::Input(0), Bind::Output(0)],
            workgroups: grid_1d(n, WG),
        }]
    }
}

#[cfg(test)]
mod tests {
    use crate::exec::Tensor;
    use crate::graph::ParamTensor;
    use crate::ops::numel;
    use crate::testing::{run_op, run_op_ranks, Rng};
    use serde_json::{json, Value};

    fn random(rng: &mut Rng, shape: &[usize]) -> Tensor {
        Tensor::new(shape.to_vec(), rng.vec(numel(shape), -2.0, 2.0)).unwrap()
    }

    #[test]
    fn constant_outputs_its_parameter() {
        let mut rng = Rng::fresh("constant_outputs_its_parameter");
        for shape in [
            vec![1, 3, 1, 1],
            vec![2, 5, 7, 3],
            vec![13],
            vec![1, 1, 1, 1],
        ] {
            let p = ParamTensor {
                shape: shape.clone(),
                data: rng.vec(numel(&shape), -3.0, 3.0),
            };
            let got = run_op_ranks(
                "constant",
                json!({}),
                &[("value", p.clone())],
                &[],
                &[shape.len()],
            )
            .unwrap();
            assert_eq!(got[0].shape, shape);
            assert_eq!(got[0].data, p.data, "constant is a copy: exact");
        }
    }

    /// `constant` feeding a binary op: the exporter's way to use a stored tensor.
    #[test]
    fn constant_feeds_a_binary_op() {
        use crate::graph::{Dim, Graph, NodeSpec, ValueInfo};
        let mut rng = Rng::fresh("constant_feeds_a_binary_op");
        let x = random(&mut rng, &[2, 3, 4, 5]);
        let bias = ParamTensor {
            shape: vec![1, 3, 1, 1],
            data: vec![0.5, -1.0, 2.0],
        };
        let sym = |p: &str| {
            (0..4)
                .map(|i| Dim::Sym(format!("{p}{i}")))
                .collect::<Vec<_>>()
        };
        let node = |name: &str, op: &str, inputs: &[&str], out: &str| NodeSpec {
            name: name.into(),
            op: op.into(),
            inputs: inputs.iter().map(|s| s.to_string()).collect(),
            outputs: vec![out.into()],
            attrs: Default::default(),
            params: if op == "constant" {
                [("value".to_string(), "bias".to_string())].into()
            } else {
                Default::default()
            },
        };
        let g = Graph {
            provenance: Value::Null,
            inputs: vec![ValueInfo {
                name: "x".into(),
                dtype: "f32".into(),
                shape: sym("x"),
            }],
            outputs: vec![ValueInfo {
                name: "y".into(),
                dtype: "f32".into(),
                shape: sym("y"),
            }],
            nodes: vec![
                node("add", "add", &["x", "b"], "y"),
                node("bias", "constant", &[], "b"),
            ],
            params: [("bias".to_string(), bias.clone())].into(),
        };
        let got = crate::testing::run_graph(g, std::slice::from_ref(&x)).unwrap();
        let want: Vec<f32> = x
            .data
            .iter()
            .enumerate()
            .map(|(i, v)| v + bias.data[(i / 20) % 3])
            .collect();
        assert_eq!(got[0].data, want);
    }

    #[test]
    fn constant_rejects_inputs_and_bad_params() {
        let x = Tensor::zeros(vec![1, 1, 2, 2]);
        let p = ParamTensor {
            shape: vec![1],
            data: vec![1.0],
        };
        let e = run_op("constant", json!({}), &[("value", p.clone())], &[x], 1)
            .expect_err("an input is refused")
            .to_string();
        assert!(e.contains("takes 0..=0 inputs"), "{e}");
        let e = run_op_ranks("constant", json!({}), &[("weight", p.clone())], &[], &[1])
            .expect_err("wrong role")
            .to_string();
        assert!(e.contains("value"), "{e}");
        let e = run_op_ranks(
            "constant",
            json!({"shape": [1]}),
            &[("value", p)],
            &[],
            &[1],
        )
        .expect_err("no attributes")
        .to_string();
        assert!(e.contains("unknown attribute 'shape'"), "{e}");
    }

    #[test]
    fn reshape_matches_reference() {
        let mut rng = Rng::fresh("reshape_matches_reference");
        let cases: Vec<(Vec<usize>, Value, Vec<usize>)> = vec![
            (vec![2, 4], json!([0, 4, 1, 1]), vec![2, 4, 1, 1]),
            (vec![2, 4], json!([0, -1, 1, 1]), vec![2, 4, 1, 1]),
            (vec![2, 3, 5, 7], json!([0, -1]), vec![2, 105]),
            (vec![2, 3, 5, 7], json!([2, 15, 7, 1]), vec![2, 15, 7, 1]),
            (vec![1, 13, 1, 1], json!([1, 13]), vec![1, 13]),
            (vec![2, 1, 1, 1], json!([-1]), vec![2]),
            (vec![2, 6, 3, 1], json!([0, 0, -1, 3]), vec![2, 6, 1, 3]),
        ];
        for (shape, spec, out) in cases {
            let x = random(&mut rng, &shape);
            let got = run_op_ranks(
                "reshape",
                json!({ "shape": spec }),
                &[],
                std::slice::from_ref(&x),
                &[out.len()],
            )
            .unwrap();
            assert_eq!(got[0].shape, out, "{shape:?} -> {spec}");
            assert_eq!(got[0].data, x.data, "reshape keeps the data");
        }
    }

    fn expect_err(op: &str, attrs: Value, input: &[usize], out_rank: usize, words: &[&str]) {
        let x = Tensor::zeros(input.to_vec());
        match run_op_ranks(op, attrs.clone(), &[], &[x], &[out_rank]) {
            Ok(_) => panic!("{op} {attrs} on {input:?}: accepted"),
            Err(e) => {
                let msg = e.to_string();
                for w in words {
                    assert!(msg.contains(w), "{op} {attrs}: {msg:?} lacks {w:?}");
                }
            }
        }
    }

    #[test]
    fn reshape_rejects_bad_shapes() {
        expect_err("reshape", json!({}), &[2, 4], 2, &["'shape' is required"]);
        expect_err(
            "reshape",
            json!({"shape": [-1, -1]}),
            &[2, 4],
            2,
            &["more than one -1"],
        );
        expect_err("reshape", json!({"shape": [2, -2]}), &[2, 4], 2, &["-2"]);
        expect_err(
            "reshape",
            json!({"shape": [3, 3]}),
            &[2, 4],
            2,
            &["8 elements", "9 elements"],
        );
        expect_err(
            "reshape",
            json!({"shape": [0, 0, -1, 2]}),
            &[2, 6, 3, 1],
            4,
            &["not a multiple of 24"],
        );
        expect_err(
            "reshape",
            json!({"shape": [0, 0, 0]}),
            &[2, 4],
            3,
            &["rank 2"],
        );
        expect_err(
            "reshape",
            json!({"shape": [8], "order": "C"}),
            &[2, 4],
            1,
            &["unknown attribute 'order'"],
        );
    }

    fn slice_ref(x: &Tensor, axis: usize, start: usize, end: usize) -> Tensor {
        let outer: usize = x.shape[..axis].iter().product();
        let inner: usize = x.shape[axis + 1..].iter().product();
        let size = x.shape[axis];
        let mut data = Vec::new();
        for o in 0..outer {
            data.extend_from_slice(&x.data[(o * size + start) * inner..(o * size + end) * inner]);
        }
        let mut shape = x.shape.clone();
        shape[axis] = end - start;
        Tensor::new(shape, data).unwrap()
    }

    #[test]
    fn slice_matches_reference() {
        let mut rng = Rng::fresh("slice_matches_reference");
        // (input, attrs, resolved axis, start, end)
        let cases: Vec<(Vec<usize>, Value, usize, usize, usize)> = vec![
            (vec![2, 7, 3, 5], json!({"start": 3, "end": 6}), 1, 3, 6),
            (vec![2, 7, 3, 5], json!({"start": -4}), 1, 3, 7),
            (vec![2, 7, 3, 5], json!({"start": 2, "end": -1}), 1, 2, 6),
            (vec![2, 7, 3, 5], json!({"start": 0, "end": 100}), 1, 0, 7),
            (vec![2, 4], json!({"start": 0, "end": 1}), 1, 0, 1),
            (
                vec![2, 4],
                json!({"axis": 1, "start": 3, "end": 4}),
                1,
                3,
                4,
            ),
            (vec![3, 4], json!({"axis": 0, "start": 1}), 0, 1, 3),
            (
                vec![2, 13, 9, 11],
                json!({"axis": 3, "start": 2, "end": 7}),
                3,
                2,
                7,
            ),
            (
                vec![2, 13, 9, 11],
                json!({"axis": -2, "start": -100, "end": 4}),
                2,
                0,
                4,
            ),
            (
                vec![1, 1, 1, 1],
                json!({"axis": 2, "start": 0, "end": 1}),
                2,
                0,
                1,
            ),
            (
                vec![5, 3, 1, 1],
                json!({"axis": 1, "start": 1, "end": 2}),
                1,
                1,
                2,
            ),
            (vec![40, 3], json!({"start": 1, "end": 3}), 1, 1, 3),
        ];
        for (shape, attrs, axis, start, end) in cases {
            let x = random(&mut rng, &shape);
            let got = run_op_ranks(
                "slice",
                attrs.clone(),
                &[],
                std::slice::from_ref(&x),
                &[shape.len()],
            )
            .unwrap();
            let want = slice_ref(&x, axis, start, end);
            assert_eq!(got[0].shape, want.shape, "{shape:?} {attrs}");
            assert_eq!(
                got[0].data, want.data,
                "{shape:?} {attrs}: slice is a copy, must be exact"
            );
        }
    }

    #[test]
    fn slice_rejects_bad_attributes() {
        expect_err(
            "slice",
            json!({"start": 5, "end": 5}),
            &[1, 7, 2, 2],
            4,
            &["empty"],
        );
        expect_err(
            "slice",
            json!({"start": 9}),
            &[1, 7, 2, 2],
            4,
            &["empty", "size 7"],
        );
        expect_err(
            "slice",
            json!({"axis": 4}),
            &[1, 7, 2, 2],
            4,
            &["axis 4", "out of range"],
        );
        expect_err("slice", json!({"step": 2}), &[1, 7, 2, 2], 4, &["step 1"]);
        expect_err("slice", json!({"start": 1.5}), &[1, 7, 2, 2], 4, &["start"]);
        expect_err(
            "slice",
            json!({"dim": 1}),
            &[1, 7, 2, 2],
            4,
            &["unknown attribute 'dim'"],
        );
    }
}
