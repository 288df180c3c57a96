//! Helpers shared by unit and integration tests: the test device, one-node graphs, a seeded
//! random generator, error metrics and a timeout so a GPU hang fails instead of stalling CI.

use crate::device::tune::TUNE_VAR;
use crate::device::{Context, ContextOptions, TuneMode};
use crate::exec::{Model, Session, Tensor};
use crate::graph::{Dim, Graph, NodeSpec, ParamTensor, ValueInfo};
use std::collections::BTreeSet;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;

/// The device tests run on. Fails loudly when there is none: in CI lavapipe must exist.
/// Kernels run their default variants (no tuning, so results do not depend on timing) unless
/// `DEPTHC_TUNE` is set; the tuner's own tests force each variant on contexts of their own.
pub fn gpu() -> Arc<Context> {
    static CTX: OnceLock<Arc<Context>> = OnceLock::new();
    let open = || {
        let mut options = ContextOptions::from_env()?;
        if std::env::var_os(TUNE_VAR).is_none() {
            options.tune.mode = TuneMode::Off;
        }
        Context::with_options(&options)
    };
    CTX.get_or_init(|| match open() {
        Ok(c) => c,
        Err(e) => panic!("tests need a Vulkan device (lavapipe in CI): {e}"),
    })
    .clone()
}

/// A fresh context on the test device whose nodes run kernel variant `variant` wherever they
/// offer it (`None`: every node its default), nothing timed: for the variants' own tests.
pub fn forcing(variant: Option<&str>) -> Arc<Context> {
    Context::with_options(&ContextOptions {
        tune: crate::device::TuneOptions {
            mode: TuneMode::Off,
            cache: None,
            force_variant: variant.map(str::to_string),
            budget: None,
        },
        ..ContextOptions::default()
    })
    .unwrap_or_else(|e| panic!("tests need a Vulkan device (lavapipe in CI): {e}"))
}

/// Runs `f` on another thread and fails the test if it takes longer than `secs`.
/// The thread carries the test's name, so [`shared_or_skip`] inside `f` names the test.
pub fn with_timeout<T: Send + 'static>(secs: u64, f: impl FnOnce() -> T + Send + 'static) -> T {
    let (tx, rx) = std::sync::mpsc::channel();
    let mut worker = std::thread::Builder::new();
    if let Some(name) = std::thread::current().name() {
        worker = worker.name(name.to_string());
    }
    worker
        .spawn(move || {
            let _ = tx.send(std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)));
        })
        .expect("spawn the test's worker thread");
    match rx.recv_timeout(Duration::from_secs(secs)) {
        Ok(Ok(v)) => v,
        Ok(Err(p)) => std::panic::resume_unwind(p),
        Err(_) => panic!("timed out after {secs} s (GPU hang?)"),
    }
}

/// Set to `1` (`.ci/run` does), a test whose `../shared` data is missing fails instead of skipping.
pub const REQUIRE_SHARED_VAR: &str = "DEPTHC_REQUIRE_SHARED";

/// The start of the line a skipped test prints, for `grep`.
pub const SKIP_MARK: &str = "skipped: ";

/// `../shared` beside the repository (real KITTI/NYU data, the authors' checkpoints and outputs:
/// not in the repository for licence reasons), when it holds every path of `needs` (relative to it).
///
/// Without `../shared` the test is skipped: this prints `skipped: TEST: needs ../shared/PATH …`
/// once per test on stderr and returns `None`, and the caller returns (the Rust harness has no
/// "skipped" status, so the test shows as passed). It panics instead when `DEPTHC_REQUIRE_SHARED=1`,
/// or when `../shared` exists but lacks one of `needs`: a half-present `../shared` is a setup error.
pub fn shared_or_skip(needs: &[&str]) -> Option<PathBuf> {
    let shared = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared");
    let test = std::thread::current()
        .name()
        .unwrap_or("(unnamed test thread)")
        .to_string();
    let wanted = needs
        .iter()
        .map(|p| format!("../shared/{p}"))
        .collect::<Vec<_>>()
        .join(", ");
    if shared.is_dir() {
        let missing: Vec<_> = needs.iter().filter(|p| !shared.join(p).exists()).collect();
        assert!(
            missing.is_empty(),
            "{test}: ../shared exists ({}) but lacks {missing:?}: a half-present ../shared is a \
             setup error (restore it from the original, or move it away to skip the tests that need it)",
            shared.display()
        );
        return Some(shared);
    }
    let required = std::env::var(REQUIRE_SHARED_VAR).is_ok_and(|v| !v.is_empty() && v != "0");
    assert!(
        !required,
        "{test}: needs {wanted}, but there is no ../shared beside the repository ({}); \
         {REQUIRE_SHARED_VAR}=1 makes that a failure instead of a skip",
        shared.display()
    );
    // Once per test, however often it asks; written to stderr directly because the harness
    // captures `eprintln!` of passing tests.
    static REPORTED: Mutex<BTreeSet<String>> = Mutex::new(BTreeSet::new());
    let first = REPORTED
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .insert(test.clone());
    if first {
        let _ = writeln!(
            std::io::stderr().lock(),
            "{SKIP_MARK}{test}: needs {wanted} (no ../shared beside the repository; \
             {REQUIRE_SHARED_VAR}=1 makes this a failure)"
        );
    }
    None
}

/// A small deterministic generator (xorshift64*), so tests need no extra crate.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    /// A seed that differs per run, for "fresh random inputs"; printed so failures reproduce.
    pub fn fresh(test: &str) -> Rng {
        let seed = std::env::var("DEPTHC_TEST_SEED")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or_else(|| {
                std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map(|d| d.as_nanos() as u64)
                    .unwrap_or(1)
            });
        eprintln!("{test}: DEPTHC_TEST_SEED={seed}");
        Rng::new(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
    }
    pub fn range(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * self.uniform()
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
    pub fn vec(&mut self, n: usize, lo: f32, hi: f32) -> Vec<f32> {
        (0..n).map(|_| self.range(lo, hi)).collect()
    }
    /// Values in [lo, hi) where a fraction `density` is non-zero, the rest exactly 0.
    pub fn sparse(&mut self, n: usize, density: f32, lo: f32, hi: f32) -> Vec<f32> {
        (0..n)
            .map(|_| {
                if self.uniform() < density {
                    self.range(lo, hi)
                } else {
                    0.0
                }
            })
            .collect()
    }
}

/// ‖a − b‖₂ / ‖b‖₂ (b the reference); ‖a − b‖₂ when b is all zeros.
pub fn rel_l2(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    let (mut num, mut den) = (0f64, 0f64);
    for (&x, &y) in a.iter().zip(b) {
        num += (x as f64 - y as f64).powi(2);
        den += (y as f64).powi(2);
    }
    if den == 0.0 {
        num.sqrt()
    } else {
        (num / den).sqrt()
    }
}

/// A graph of one node, inputs named `in0..`, outputs `out0..`, shapes left fully symbolic.
pub fn one_node_graph(
    op: &str,
    n_inputs: usize,
    n_outputs: usize,
    attrs: serde_json::Value,
    params: &[(&str, ParamTensor)],
) -> Graph {
    let sym = |p: &str, rank: usize| -> Vec<Dim> {
        (0..rank).map(|i| Dim::Sym(format!("{p}{i}"))).collect()
    };
    let inputs: Vec<ValueInfo> = (0..n_inputs)
        .map(|i| ValueInfo {
            name: format!("in{i}"),
            dtype: "f32".into(),
            shape: sym(&format!("i{i}d"), 4),
        })
        .collect();
    let outputs: Vec<ValueInfo> = (0..n_outputs)
        .map(|i| ValueInfo {
            name: format!("out{i}"),
            dtype: "f32".into(),
            shape: sym(&format!("o{i}d"), 4),
        })
        .collect();
    let node = NodeSpec {
        name: format!("{op}_under_test"),
        op: op.into(),
        inputs: inputs.iter().map(|v| v.name.clone()).collect(),
        outputs: outputs.iter().map(|v| v.name.clone()).collect(),
        attrs: attrs.as_object().cloned().unwrap_or_default(),
        params: params
            .iter()
            .map(|(role, _)| (role.to_string(), format!("p.{role}")))
            .collect(),
    };
    Graph {
        provenance: serde_json::Value::Null,
        inputs,
        outputs,
        nodes: vec![node],
        params: params
            .iter()
            .map(|(role, t)| (format!("p.{role}"), t.clone()))
            .collect(),
    }
}

/// Builds `graph` on the test device and runs it once on `inputs` (in graph-input order).
pub fn run_graph(graph: Graph, inputs: &[Tensor]) -> crate::Result<Vec<Tensor>> {
    Ok(run_graph_on(&gpu(), graph, inputs)?.0)
}

/// [`run_graph`] on the context `ctx`; also gives the kernel variants the session ran
/// ([`Session::variants`]: node name, variant).
pub fn run_graph_on(
    ctx: &Arc<Context>,
    graph: Graph,
    inputs: &[Tensor],
) -> crate::Result<(Vec<Tensor>, Vec<(String, String)>)> {
    let names: Vec<String> = graph.inputs.iter().map(|v| v.name.clone()).collect();
    let model = Model::from_graph(ctx, graph, "test graph")?;
    let named: Vec<(&str, &Tensor)> = names
        .iter()
        .map(String::as_str)
        .zip(inputs.iter())
        .collect();
    let mut session = Session::for_inputs(&model, &named)?;
    let variants = session
        .variants()
        .into_iter()
        .map(|(n, v)| (n.to_string(), v.to_string()))
        .collect();
    let out = session.run(&named)?.into_iter().map(|(_, t)| t).collect();
    Ok((out, variants))
}

/// Runs `op` and fails unless it is refused with a message containing every one of `words`.
pub fn assert_refused(
    op: &str,
    attrs: &serde_json::Value,
    inputs: &[Tensor],
    n_outputs: usize,
    words: &[&str],
) {
    match run_op(op, attrs.clone(), &[], inputs, n_outputs) {
        Ok(_) => panic!("{op} {attrs}: accepted"),
        Err(e) => {
            let msg = e.to_string();
            for w in words {
                assert!(msg.contains(w), "{op} {attrs}: {msg:?} lacks {w:?}");
            }
        }
    }
}

/// One op on the test device: `run_graph(one_node_graph(...))`.
pub fn run_op(
    op: &str,
    attrs: serde_json::Value,
    params: &[(&str, ParamTensor)],
    inputs: &[Tensor],
    n_outputs: usize,
) -> crate::Result<Vec<Tensor>> {
    run_graph(
        one_node_graph(op, inputs.len(), n_outputs, attrs, params),
        inputs,
    )
}

/// Like [`run_op`], but declares each graph input with the rank of the tensor given for it and
/// the outputs with the ranks `out_ranks` (one per output), for ops that are not 4-D.
pub fn run_op_ranks(
    op: &str,
    attrs: serde_json::Value,
    params: &[(&str, ParamTensor)],
    inputs: &[Tensor],
    out_ranks: &[usize],
) -> crate::Result<Vec<Tensor>> {
    let mut g = one_node_graph(op, inputs.len(), out_ranks.len(), attrs, params);
    for (i, (decl, t)) in g.inputs.iter_mut().zip(inputs).enumerate() {
        decl.shape = (0..t.shape.len())
            .map(|d| Dim::Sym(format!("i{i}d{d}")))
            .collect();
    }
    for (i, (decl, &rank)) in g.outputs.iter_mut().zip(out_ranks).enumerate() {
        decl.shape = (0..rank).map(|d| Dim::Sym(format!("o{i}d{d}"))).collect();
    }
    run_graph(g, inputs)
}

/// The entry points `op` dispatches for these input shapes, in order (`"copy"` for a buffer
/// copy), from a one-node model built on the test device: a test of a kernel chosen by shape (a
/// vec4 variant where W % 4 == 0, say) checks with it that the path it means to reach ran.
pub fn dispatched_entries(
    op: &str,
    attrs: serde_json::Value,
    inputs: &[Vec<usize>],
    n_outputs: usize,
) -> Vec<&'static str> {
    let graph = one_node_graph(op, inputs.len(), n_outputs, attrs.clone(), &[]);
    let model = Model::from_graph(&gpu(), graph, "test graph")
        .unwrap_or_else(|e| panic!("{op} {attrs}: {e}"));
    let op_ = &model.nodes[0].op;
    let outputs = op_
        .output_shapes(inputs)
        .unwrap_or_else(|e| panic!("{op} {attrs} {inputs:?}: {e}"));
    op_.encode(inputs, &outputs)
        .iter()
        .map(|s| match s {
            crate::ops::Step::Dispatch { kernel, .. } => kernel.def.entry,
            crate::ops::Step::Copy { .. } => "copy",
        })
        .collect()
}

/// Asserts relative L2 ≤ `tol`, with a message naming the case.
/// f64 reference of the conv family's fused activations (PyTorch semantics), by attribute name;
/// `beta` is softplus's beta, elu's alpha or leaky_relu's negative slope.
pub fn activation_ref(name: &str, v: f64, beta: f64, threshold: f64) -> f64 {
    match name {
        "none" => v,
        "relu" => v.max(0.0),
        "sigmoid" => 1.0 / (1.0 + (-v).exp()),
        "softplus" if v * beta > threshold => v,
        "softplus" => (v * beta).exp().ln_1p() / beta,
        "elu" if v > 0.0 => v,
        "elu" => beta * v.exp_m1(),
        "leaky_relu" if v > 0.0 => v,
        "leaky_relu" => beta * v,
        other => panic!("no reference for activation '{other}'"),
    }
}

pub fn assert_close(case: &str, got: &Tensor, want: &Tensor, tol: f64) {
    assert_eq!(got.shape, want.shape, "{case}: shape");
    let e = rel_l2(&got.data, &want.data);
    assert!(e <= tol, "{case}: relative L2 error {e:.3e} > {tol:.1e}");
}

pub mod fuzz;
