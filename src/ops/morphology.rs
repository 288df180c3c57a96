//! Grey-scale morphology (`shaders/morphology.wgsl`): `dilate` (maximum over a footprint) and
//! `erode` (minimum), as OpenCV's `cv2.dilate` / `cv2.erode` with one iteration and the anchor
//! at the footprint's centre. Pixels outside the image are ignored (OpenCV's default border).
//!
//! A full rectangle is computed separably: a row pass (input → output) and then an in-place
//! column pass over the output, one invocation per column: the window `[−r, r]` is done as
//! `[0, r]` by top-to-bottom walks and `[−r, 0]` by bottom-to-top walks, each window grown by
//! doubling, so every walk only reads rows it has not overwritten yet (exact, because clipped
//! windows compose). Footprints whose rows are single runs (diamond, cross, and the row pass)
//! go through a kernel computing 4 pixels of a row per invocation from runs in its uniform; any
//! other footprint through a direct kernel over the list of footprint offsets. Where W % 4 == 0
//! the separable passes have four-wide variants with 16-byte loads and stores: the row pass reads
//! its run as aligned vec4s, the column pass walks 4 adjacent columns per invocation.

use super::kernel::uniform_struct;
use super::{
    grid_1d, nchw, numel, Bind, BuildCtx, KernelDef, Op, Shape, Step, Uniform, UniformDecl,
};
use crate::device::Kernel;
use crate::error::Result;
use serde_json::Value;
use std::sync::Arc;

const FAMILY: &str = "morphology";
const WGSL: &str = include_str!("../../shaders/morphology.wgsl");
/// Invocations per workgroup of every kernel (the shader's `WG_SIZE`): pixels of one row
/// (direct), 4-pixel groups of one row (spans) or columns (column pass).
const WG: u32 = 64;
/// Pixels of a row each invocation of the span kernel computes (its register tile).
const SPAN_PX: usize = 4;
/// Most footprint rows the span kernel takes (its uniform array; shaders/morphology.wgsl).
const MAX_SPANS: usize = 64;

uniform_struct! {
    struct MorphParams {
        total: u32,
        h: u32,
        w: u32,
        arg: u32,
        rh: u32,
        rw: u32,
        _p0: u32,
        _p1: u32,
    }
}

uniform_struct! {
    struct SpanParams {
        total: u32,
        h: u32,
        w: u32,
        rows: u32,
        _rh: u32,
        rw: u32,
        _p0: u32,
        _p1: u32,
        /// (dy, dx0, dx1, 0): the row dy covers dx0..=dx1.
        spans: [[i32; 4]; MAX_SPANS],
    }
}

static MORPH_DIRECT: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "morph_direct_f32",
    uniform: UniformDecl::of::<MorphParams>(),
    bindings: 4,
    workgroup_size: WG,
};

static MORPH_SPANS: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "morph_spans_f32",
    uniform: UniformDecl::of::<SpanParams>(),
    bindings: 3,
    workgroup_size: WG,
};

static MORPH_COLS_INPLACE: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "morph_cols_inplace_f32",
    uniform: UniformDecl::of::<MorphParams>(),
    bindings: 2,
    workgroup_size: WG,
};

/// The span kernel reading aligned vec4s and writing one vec4 per invocation (W % 4 == 0).
static MORPH_SPANS4: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "morph_spans_x4_f32",
    uniform: UniformDecl::of::<SpanParams>(),
    bindings: 3,
    workgroup_size: WG,
};

/// The column pass on 4 adjacent columns per invocation (W % 4 == 0).
static MORPH_COLS_INPLACE4: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "morph_cols_inplace_x4_f32",
    uniform: UniformDecl::of::<MorphParams>(),
    bindings: 2,
    workgroup_size: WG,
};

pub(crate) static KERNELS: &[&KernelDef] = &[
    &MORPH_DIRECT,
    &MORPH_SPANS,
    &MORPH_SPANS4,
    &MORPH_COLS_INPLACE,
    &MORPH_COLS_INPLACE4,
];

/// A kernel with its four-wide variant (vec4 loads and stores), the latter used where W % 4 == 0.
struct Pair {
    one: Arc<Kernel>,
    four: Arc<Kernel>,
}

impl Pair {
    fn build(
        ctx: &BuildCtx,
        one: &'static KernelDef,
        four: &'static KernelDef,
        consts: &[(&str, f64)],
    ) -> Result<Pair> {
        Ok(Pair {
            one: ctx.kernel(one, consts)?,
            four: ctx.kernel(four, consts)?,
        })
    }

    /// The kernel for rows of `w` pixels and whether it is the four-wide one.
    fn pick(&self, w: usize) -> (&Arc<Kernel>, bool) {
        if w % 4 == 0 {
            (&self.four, true)
        } else {
            (&self.one, false)
        }
    }
}
/// Largest footprint side accepted.
const MAX_SIDE: usize = 255;

/// Checks an NCHW image shape for the row-grid kernels of this module and `filters`: one
/// workgroup row per image row (`H` ≤ 65535) and one grid layer per plane (`N·C` ≤ 65535).
pub(crate) fn check_rows_grid(s: &Shape) -> std::result::Result<[usize; 4], String> {
    let [n, c, h, w] = nchw(s, "input")?;
    if h > 65535 || n * c > 65535 {
        return Err(format!(
            "input {s:?}: at most 65535 rows and 65535 planes (N·C) are supported"
        ));
    }
    Ok([n, c, h, w])
}

/// Workgroups for the row-grid kernels: `wg` (the kernel's workgroup size) pixels of one row per
/// group, `[ceil(W / wg), H, N·C]`; kernels read x = `wid.x * WG_SIZE + lid`, y = `wid.y`,
/// plane = `wid.z`.
pub(crate) fn grid_rows(s: &Shape, wg: u32) -> [u32; 3] {
    [
        s[3].div_ceil(wg as usize).max(1) as u32,
        s[2].max(1) as u32,
        (s[0] * s[1]).max(1) as u32,
    ]
}

/// A structuring element: `kh × kw` booleans, both sides odd, anchor at the centre.
#[derive(Debug, Clone, PartialEq)]
pub struct Footprint {
    pub kh: usize,
    pub kw: usize,
    pub cells: Vec<bool>,
}

impl Footprint {
    fn from_fn(kh: usize, kw: usize, f: impl Fn(i64, i64) -> bool) -> Footprint {
        let (rh, rw) = ((kh / 2) as i64, (kw / 2) as i64);
        let cells = (0..kh * kw)
            .map(|k| f((k / kw) as i64 - rh, (k % kw) as i64 - rw))
            .collect();
        Footprint { kh, kw, cells }
    }

    /// A named shape: `full` (all ones), `diamond` (`|i|·rw + |j|·rh ≤ rh·rw`, i.e. `|i| + |j| ≤ r`
    /// when square), `cross` (centre row and column).
    pub fn named(name: &str, kh: usize, kw: usize) -> std::result::Result<Footprint, String> {
        let (rh, rw) = ((kh / 2) as i64, (kw / 2) as i64);
        match name {
            "full" => Ok(Footprint::from_fn(kh, kw, |_, _| true)),
            "diamond" => Ok(Footprint::from_fn(kh, kw, |i, j| {
                i.abs() * rw + j.abs() * rh <= rh * rw
            })),
            "cross" => Ok(Footprint::from_fn(kh, kw, |i, j| i == 0 || j == 0)),
            _ => Err(format!(
                "unknown footprint shape '{name}' (known: full, diamond, cross)"
            )),
        }
    }

    /// Rows of `'0'`/`'1'` characters.
    pub fn from_rows(rows: &[&str]) -> std::result::Result<Footprint, String> {
        let kh = rows.len();
        let kw = rows.first().map_or(0, |r| r.len());
        let mut cells = Vec::with_capacity(kh * kw);
        for (i, r) in rows.iter().enumerate() {
            if r.len() != kw {
                return Err(format!(
                    "footprint row {i} has {} columns, row 0 has {kw}",
                    r.len()
                ));
            }
            for ch in r.chars() {
                cells.push(match ch {
                    '0' => false,
                    '1' => true,
                    _ => {
                        return Err(format!(
                            "footprint row {i} ({r:?}) may only hold '0' and '1'"
                        ))
                    }
                });
            }
        }
        Ok(Footprint { kh, kw, cells })
    }

    fn check(&self) -> std::result::Result<(), String> {
        if self.kh == 0 || self.kw == 0 || self.kh % 2 == 0 || self.kw % 2 == 0 {
            return Err(format!(
                "footprint must have odd height and width (anchor at the centre), got {}x{}",
                self.kh, self.kw
            ));
        }
        if self.kh > MAX_SIDE || self.kw > MAX_SIDE {
            return Err(format!(
                "footprint {}x{} is larger than {MAX_SIDE}x{MAX_SIDE}",
                self.kh, self.kw
            ));
        }
        if !self.cells.iter().any(|&c| c) {
            return Err("footprint has no element set".into());
        }
        Ok(())
    }

    fn is_full(&self) -> bool {
        self.cells.iter().all(|&c| c)
    }

    /// `[dy, dx0, dx1]` of each non-empty row when every row's elements form one run.
    fn row_spans(&self) -> Option<Vec<[i32; 3]>> {
        let (rh, rw) = ((self.kh / 2) as i32, (self.kw / 2) as i32);
        let mut spans = Vec::new();
        for i in 0..self.kh {
            let row = &self.cells[i * self.kw..(i + 1) * self.kw];
            let Some(first) = row.iter().position(|&c| c) else {
                continue;
            };
            let last = row.iter().rposition(|&c| c).unwrap_or(first);
            if row[first..=last].iter().any(|&c| !c) {
                return None;
            }
            spans.push([i as i32 - rh, first as i32 - rw, last as i32 - rw]);
        }
        Some(spans)
    }

    /// `(dy, dx)` of every set element, row-major.
    pub fn offsets(&self) -> Vec<(i32, i32)> {
        let (rh, rw) = ((self.kh / 2) as i32, (self.kw / 2) as i32);
        (0..self.kh * self.kw)
            .filter(|&k| self.cells[k])
            .map(|k| ((k / self.kw) as i32 - rh, (k % self.kw) as i32 - rw))
            .collect()
    }
}

/// Parses `footprint` (a shape name with `size`, or a list of row strings) and `size`.
fn parse_footprint(ctx: &BuildCtx, attrs: &super::Attrs) -> Result<Footprint> {
    // `has` marks both attributes as known; their values are read from the node directly
    // because `footprint` may be a string or a list.
    attrs.has("footprint");
    let has_size = attrs.has("size");
    let fp = match ctx.node.attrs.get("footprint") {
        None | Some(Value::String(_)) => {
            let name = ctx
                .node
                .attrs
                .get("footprint")
                .and_then(Value::as_str)
                .unwrap_or("full");
            let size = attrs.usizes("size", 2, &[3, 3])?;
            Footprint::named(name, size[0], size[1]).map_err(|e| ctx.err(e))?
        }
        Some(Value::Array(rows)) => {
            if has_size {
                return Err(ctx.err("attribute 'size' only goes with a named footprint shape, not with explicit rows"));
            }
            let rows: Option<Vec<&str>> = rows.iter().map(Value::as_str).collect();
            let rows = rows.ok_or_else(|| {
                ctx.err("attribute 'footprint' rows must be strings of '0' and '1'")
            })?;
            Footprint::from_rows(&rows).map_err(|e| ctx.err(e))?
        }
        Some(v) => {
            return Err(ctx.err(format!(
                "attribute 'footprint' must be a shape name or a list of row strings, got {v}"
            )))
        }
    };
    fp.check().map_err(|e| ctx.err(e))?;
    Ok(fp)
}

enum Plan {
    /// Row pass (the span kernel with the single run `[-rw, rw]`, input → output), then the
    /// column pass of radius `rh` in place.
    Separable {
        rows: Pair,
        cols: Pair,
        rw: usize,
        rh: usize,
    },
    /// Footprints whose rows are single runs (diamond, cross, ...), at most `MAX_SPANS` rows:
    /// one pass, the runs in the uniform.
    /// Always the one-pixel span kernel: the four-wide one reads whole aligned vec4s, more
    /// components than short misaligned runs need, and on AVX2 llvmpipe (a load costs per
    /// component fetched) that made the 5x5 diamond slower.
    Spans {
        kernel: Arc<Kernel>,
        spans: Vec<[i32; 3]>,
        rw: usize,
    },
    /// Any footprint: one pass over the offset list.
    Direct {
        kernel: Arc<Kernel>,
        offsets: Arc<wgpu::Buffer>,
        count: usize,
        rh: usize,
        rw: usize,
    },
}

struct Morph {
    plan: Plan,
    taps: usize,
}

/// `dilate` / `erode`: x `[N, C, H, W]` → y, attrs `footprint` (`"full"` | `"diamond"` |
/// `"cross"` with `size` [kh, kw] (default 3), or a list of `"0"`/`"1"` row strings).
pub fn build_morphology(ctx: &BuildCtx) -> Result<Box<dyn Op>> {
    ctx.expect_arity(1..=1, 1)?;
    ctx.expect_params(&[], &[])?;
    let attrs = ctx.attrs();
    let fp = parse_footprint(ctx, &attrs)?;
    attrs.finish(&ctx.node.op)?;
    let is_max = if ctx.node.op == "erode" { 0.0 } else { 1.0 };
    let consts = [("MORPH_MAX", is_max)];
    let taps = fp.cells.iter().filter(|&&c| c).count();
    let plan = if fp.is_full() && fp.kh > 1 && fp.kw > 1 {
        Plan::Separable {
            rows: Pair::build(ctx, &MORPH_SPANS, &MORPH_SPANS4, &consts)?,
            cols: Pair::build(ctx, &MORPH_COLS_INPLACE, &MORPH_COLS_INPLACE4, &consts)?,
            rw: fp.kw / 2,
            rh: fp.kh / 2,
        }
    } else if let Some(spans) = fp.row_spans().filter(|s| s.len() <= MAX_SPANS) {
        Plan::Spans {
            kernel: ctx.kernel(&MORPH_SPANS, &consts)?,
            spans,
            rw: fp.kw / 2,
        }
    } else {
        let offs = fp.offsets();
        let flat: Vec<u32> = offs
            .iter()
            .flat_map(|&(dy, dx)| [dy as u32, dx as u32])
            .collect();
        Plan::Direct {
            kernel: ctx.kernel(&MORPH_DIRECT, &consts)?,
            offsets: ctx.upload_words("offsets", &flat)?,
            count: offs.len(),
            rh: fp.kh / 2,
            rw: fp.kw / 2,
        }
    };
    Ok(Box::new(Morph { plan, taps }))
}

/// A dispatch of the span kernel (either variant): `SPAN_PX` pixels per invocation, `SPAN_PX · WG`
/// per workgroup.
fn spans_step(kernel: &Arc<Kernel>, spans: &[[i32; 3]], rw: usize, x: &Shape) -> Step {
    let mut params = SpanParams {
        total: numel(x) as u32,
        h: x[2] as u32,
        w: x[3] as u32,
        rows: spans.len() as u32,
        _rh: 0,
        rw: rw as u32,
        _p0: 0,
        _p1: 0,
        spans: [[0; 4]; MAX_SPANS],
    };
    for (k, s) in spans.iter().enumerate() {
        params.spans[k] = [s[0], s[1], s[2], 0];
    }
    let [_, y, z] = grid_rows(x, WG);
    Step::Dispatch {
        kernel: kernel.clone(),
        uniform: Uniform::of(&params),
        binds: vec![Bind::Input(0), Bind::Output(0)],
        workgroups: [x[3].div_ceil(SPAN_PX * WG as usize).max(1) as u32, y, z],
    }
}

impl Op for Morph {
    fn output_shapes(&self, inputs: &[Shape]) -> std::result::Result<Vec<Shape>, String> {
        check_rows_grid(&inputs[0])?;
        Ok(vec![inputs[0].clone()])
    }
    fn flops(&self, inputs: &[Shape], _: &[Shape]) -> u64 {
        (numel(&inputs[0]) * self.taps) as u64
    }
    fn encode(&self, inputs: &[Shape], _: &[Shape]) -> Vec<Step> {
        let x = &inputs[0];
        let [n, c, h, w] = [x[0], x[1], x[2], x[3]];
        match &self.plan {
            Plan::Direct {
                kernel,
                offsets,
                count,
                rh,
                rw,
            } => vec![Step::Dispatch {
                kernel: kernel.clone(),
                uniform: Uniform::of(&MorphParams {
                    total: numel(x) as u32,
                    h: h as u32,
                    w: w as u32,
                    arg: *count as u32,
                    rh: *rh as u32,
                    rw: *rw as u32,
                    _p0: 0,
                    _p1: 0,
                }),
                binds: vec![
                    Bind::Input(0),
                    Bind::Param(offsets.clone()),
                    Bind::Output(0),
                ],
                workgroups: grid_rows(x, WG),
            }],
            Plan::Spans { kernel, spans, rw } => vec![spans_step(kernel, spans, *rw, x)],
            Plan::Separable { rows, cols, rw, rh } => {
                let r = *rw as i32;
                // The four-wide column pass counts groups of 4 columns.
                let (cols, four) = cols.pick(w);
                let (rows, _) = rows.pick(w);
                let columns = if four { n * c * w / 4 } else { n * c * w };
                vec![
                    spans_step(rows, &[[0, -r, r]], *rw, x),
                    Step::Dispatch {
                        kernel: cols.clone(),
                        uniform: Uniform::of(&MorphParams {
                            total: columns as u32,
                            h: h as u32,
                            w: w as u32,
                            arg: *rh as u32,
                            rh: 0,
                            rw: 0,
                            _p0: 0,
                            _p1: 0,
                        }),
                        binds: vec![Bind::Output(0)],
                        workgroups: grid_1d(columns, WG),
                    },
                ]
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Footprint;
    use crate::exec::Tensor;
    use crate::testing::{dispatched_entries, run_op, Rng};
    use serde_json::json;

    /// The (dy, dx) of the set elements of `rows` ('0'/'1', anchor at the centre), written here
    /// rather than taken from `Footprint`, so the reference does not share the engine's reading.
    fn offsets_of_rows(rows: &[String]) -> Vec<(i64, i64)> {
        let (rh, rw) = ((rows.len() / 2) as i64, (rows[0].len() / 2) as i64);
        let mut offs = Vec::new();
        for (i, row) in rows.iter().enumerate() {
            for (j, ch) in row.chars().enumerate() {
                if ch == '1' {
                    offs.push((i as i64 - rh, j as i64 - rw));
                }
            }
        }
        offs
    }

    /// SPEC.md's `full` (every element) and `cross` (centre row and column) as rows.
    fn spec_rows(name: &str, kh: usize, kw: usize) -> Vec<String> {
        (0..kh)
            .map(|i| {
                (0..kw)
                    .map(|j| match name {
                        "full" => '1',
                        "cross" if i == kh / 2 || j == kw / 2 => '1',
                        "cross" => '0',
                        _ => panic!("no test footprint '{name}'"),
                    })
                    .collect()
            })
            .collect()
    }

    fn literal(rows: &[&str]) -> Vec<String> {
        rows.iter().map(|r| r.to_string()).collect()
    }

    /// OpenCV semantics in f64: extreme over the in-image footprint elements.
    fn morph_ref(x: &Tensor, offs: &[(i64, i64)], max: bool) -> Tensor {
        let [n, c, h, w] = [x.shape[0], x.shape[1], x.shape[2], x.shape[3]];
        let mut y = Tensor::zeros(x.shape.clone());
        for p in 0..n * c {
            for i in 0..h as i64 {
                for j in 0..w as i64 {
                    let mut m = if max {
                        f64::NEG_INFINITY
                    } else {
                        f64::INFINITY
                    };
                    for &(dy, dx) in offs {
                        let (yy, xx) = (i + dy, j + dx);
                        if yy < 0 || xx < 0 || yy >= h as i64 || xx >= w as i64 {
                            continue;
                        }
                        let v = x.data[p * h * w + yy as usize * w + xx as usize] as f64;
                        m = if max { m.max(v) } else { m.min(v) };
                    }
                    y.data[p * h * w + i as usize * w + j as usize] = m as f32;
                }
            }
        }
        y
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
    fn dilate_erode_match_reference() {
        let mut rng = Rng::fresh("dilate_erode_match_reference");
        let shapes = [
            vec![2, 1, 9, 13],
            vec![1, 3, 7, 5],
            vec![2, 3, 1, 11],
            vec![1, 1, 11, 1],
            vec![1, 1, 71, 9],
            vec![1, 1, 3, 261],
            // W % 4 == 0: the four-wide span and column kernels (W = 4 has both borders in one
            // vec4; 260 is wider than the 31 x 31 window's reach on either side)
            vec![2, 1, 9, 12],
            vec![1, 3, 7, 4],
            vec![2, 3, 1, 8],
            vec![1, 1, 71, 8],
            vec![1, 1, 3, 260],
        ];
        // (attributes, the footprint as rows written out here)
        let cases: Vec<(serde_json::Value, Vec<String>)> = vec![
            (
                json!({"footprint": ["00100", "01110", "11111", "01110", "00100"]}),
                literal(&["00100", "01110", "11111", "01110", "00100"]),
            ),
            (
                json!({"footprint": "diamond", "size": 5}),
                literal(&["00100", "01110", "11111", "01110", "00100"]),
            ),
            (
                json!({"footprint": "full", "size": 5}),
                spec_rows("full", 5, 5),
            ),
            (
                json!({"footprint": "full", "size": [7, 3]}),
                spec_rows("full", 7, 3),
            ),
            (
                json!({"footprint": "full", "size": [1, 5]}),
                spec_rows("full", 1, 5),
            ),
            (
                json!({"footprint": "full", "size": [3, 1]}),
                spec_rows("full", 3, 1),
            ),
            (
                json!({"footprint": "full", "size": 31}),
                spec_rows("full", 31, 31),
            ),
            (
                json!({"footprint": "full", "size": [67, 3]}),
                spec_rows("full", 67, 3),
            ),
            (
                json!({"footprint": "cross", "size": 7}),
                spec_rows("cross", 7, 7),
            ),
            // |i|·rw + |j|·rh ≤ rh·rw with rh 1, rw 2: the centre row and the centre of the others
            (
                json!({"footprint": "diamond", "size": [3, 5]}),
                literal(&["00100", "11111", "00100"]),
            ),
            // Rows that are not single runs, and more rows than the span kernel takes: offset list.
            (
                json!({"footprint": ["010", "000", "101"]}),
                literal(&["010", "000", "101"]),
            ),
            (
                json!({"footprint": "cross", "size": [67, 3]}),
                spec_rows("cross", 67, 3),
            ),
            (json!({}), spec_rows("full", 3, 3)),
        ];
        for shape in &shapes {
            let n: usize = shape.iter().product();
            // Sparse data with ties (many zeros) and negatives.
            let data: Vec<f32> = rng.sparse(n, 0.3, -5.0, 80.0);
            let x = Tensor::new(shape.clone(), data).unwrap();
            for (attrs, rows) in &cases {
                let offs = offsets_of_rows(rows);
                for (op, max) in [("dilate", true), ("erode", false)] {
                    let got = run_op(op, attrs.clone(), &[], std::slice::from_ref(&x), 1).unwrap();
                    let case = format!("{op} {attrs} on {shape:?}");
                    exact(&case, &got[0], &morph_ref(&x, &offs, max));
                    // A full rectangle (separable) dispatches the four-wide row and column kernels
                    // iff W % 4 == 0; other footprints never do.
                    let separable = rows.len() > 1
                        && rows[0].len() > 1
                        && rows.iter().all(|r| !r.contains('0'));
                    let entries =
                        dispatched_entries(op, attrs.clone(), std::slice::from_ref(shape), 1);
                    for e in &entries {
                        let want = separable && shape[3] % 4 == 0;
                        assert_eq!(e.contains('4'), want, "{case}: {entries:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn footprint_shapes_are_as_documented() {
        let d = Footprint::named("diamond", 5, 5).unwrap();
        assert_eq!(
            d,
            Footprint::from_rows(&["00100", "01110", "11111", "01110", "00100"]).unwrap()
        );
        let c = Footprint::named("cross", 5, 5).unwrap();
        assert_eq!(
            c,
            Footprint::from_rows(&["00100", "00100", "11111", "00100", "00100"]).unwrap()
        );
    }

    #[test]
    fn dilate_rejects_bad_footprints_and_shapes() {
        let x = Tensor::zeros(vec![1, 1, 4, 4]);
        let bad = [
            (json!({"footprint": "full", "size": 4}), "odd"),
            (
                json!({"footprint": "disk", "size": 3}),
                "unknown footprint shape",
            ),
            (json!({"footprint": ["0110", "1111"]}), "odd"),
            (json!({"footprint": ["101", "11"]}), "row 1"),
            (json!({"footprint": ["1x1"]}), "'0' and '1'"),
            (json!({"footprint": ["000"]}), "no element"),
            (json!({"footprint": ["1"], "size": 3}), "size"),
            (json!({"footprint": 3}), "shape name"),
            (json!({"footprint": "full", "size": [3, -1]}), "size"),
            (json!({"footprint": "full", "size": 301}), "larger"),
            (
                json!({"footprint": "full", "radius": 3}),
                "unknown attribute",
            ),
        ];
        for (attrs, want) in bad {
            for op in ["dilate", "erode"] {
                let e = run_op(op, attrs.clone(), &[], std::slice::from_ref(&x), 1)
                    .err()
                    .unwrap_or_else(|| panic!("{op} {attrs} accepted"));
                assert!(
                    e.to_string().contains(want),
                    "{op} {attrs}: '{e}' does not mention '{want}'"
                );
            }
        }
        // A 3-D input, through a graph that declares it so (run_op declares 4-D inputs).
        let mut g = crate::testing::one_node_graph("dilate", 1, 1, json!({}), &[]);
        g.inputs[0].shape.truncate(3);
        let e = crate::testing::run_graph(g, &[Tensor::zeros(vec![4, 4, 4])])
            .expect_err("3-D input accepted");
        assert!(e.to_string().contains("4-D"), "{e}");
        let e =
            run_op("dilate", json!({}), &[], &[x.clone(), x], 1).expect_err("two inputs accepted");
        assert!(e.to_string().contains("inputs"), "{e}");
    }
}
