//! Shared by the integration tests: paths, fixture and golden loading.
#![allow(dead_code)]

use depthc::device::{Context, ContextOptions, TuneMode, TuneOptions};
use depthc::io::tensors::read_safetensors;
use depthc::testing::rel_l2;
use depthc::{Model, Session, Tensor};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A fresh, empty `target/tmp/NAME_PID` (removed first if a killed run left it).
pub fn tmp_dir(name: &str) -> PathBuf {
    let dir = repo()
        .join("target/tmp")
        .join(format!("{name}_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create the test folder");
    dir
}

/// The whole-network fixture pattern: `python3 SCRIPT --fixtures DIR --sizes SIZE --batch N`
/// writes `DIR/STEM__bN_SIZE.safetensors` (model, inputs, float64 expectations); `check` runs it
/// on the device (under a `timeout_s` limit) and returns the failures, which fail the test. The
/// folder is removed either way.
pub fn network_fixture_matches(
    script: &str,
    stem: &str,
    size: &str,
    batch: usize,
    timeout_s: u64,
    check: impl FnOnce(&Path) -> Vec<String> + Send + 'static,
) {
    let dir = tmp_dir(&format!("{stem}_{size}"));
    let (d, b) = (dir.to_string_lossy().to_string(), batch.to_string());
    eprintln!(
        "{}",
        python(&[script, "--fixtures", &d, "--sizes", size, "--batch", &b])
    );
    let path = dir.join(format!("{stem}__b{batch}_{size}.safetensors"));
    let failures = depthc::testing::with_timeout(timeout_s, move || check(&path));
    let _ = std::fs::remove_dir_all(&dir);
    assert!(failures.is_empty(), "{failures:#?}");
}

/// `../shared`, or `None` after printing that the calling test is skipped (see
/// [`depthc::testing::shared_or_skip`]): `let Some(shared) = common::shared_or_skip(&[..]) else { return };`
#[allow(unused_imports)] // not every test file needs ../shared
pub use depthc::testing::shared_or_skip;

/// Tensors of a file whose names start with `prefix`, with the prefix stripped.
pub fn tensors_with_prefix(path: &Path, prefix: &str) -> Vec<(String, Tensor)> {
    read_safetensors(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .into_iter()
        .filter_map(|(n, t)| n.strip_prefix(prefix).map(|s| (s.to_string(), t)))
        .collect()
}

/// Converts an official checkpoint with `weights-format/tools/convert.py` into `target/models/`
/// (cached by name). `shared` is what [`shared_or_skip`] returned for `weights/official/CHECKPOINT`.
/// Needs python3 with torch, numpy and safetensors (`.ci/setup` installs them).
pub fn converted_model(shared: &Path, checkpoint: &str) -> PathBuf {
    // Tests run on several threads of one process: convert one checkpoint at a time.
    static CONVERTING: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _guard = CONVERTING.lock().unwrap_or_else(|p| p.into_inner());
    let src = shared.join("weights/official").join(checkpoint);
    let out_dir = repo().join("target/models");
    std::fs::create_dir_all(&out_dir).expect("create target/models");
    let stem = checkpoint.split('.').next().unwrap_or(checkpoint);
    let dst = out_dir.join(format!("{stem}.safetensors"));
    let script = repo().join("weights-format/tools/convert.py");
    // Stale when any exporter source (tools/, depthc_torch/, depthc_models/) is newer.
    let fresh = dst.exists()
        && std::fs::metadata(&dst).and_then(|m| m.modified()).ok()
            >= newest_mtime(&repo().join("weights-format"));
    if !fresh {
        let tmp = out_dir.join(format!("{stem}.{}.tmp.safetensors", std::process::id()));
        let out = python_command()
            .arg(&script)
            .arg(&src)
            .arg("-o")
            .arg(&tmp)
            .output()
            .expect("run python3 weights-format/tools/convert.py (is python3 installed?)");
        assert!(
            out.status.success(),
            "convert.py {checkpoint} failed:\n{}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        std::fs::rename(&tmp, &dst).expect("move converted model into place");
    }
    dst
}

/// The newest modification time of the `.py` files under `dir` (recursively).
pub fn newest_mtime(dir: &std::path::Path) -> Option<std::time::SystemTime> {
    let mut newest = None;
    for entry in std::fs::read_dir(dir).ok()?.flatten() {
        let p = entry.path();
        let t = if p.is_dir() {
            newest_mtime(&p)
        } else if p.extension().is_some_and(|e| e == "py") {
            entry.metadata().and_then(|m| m.modified()).ok()
        } else {
            None
        };
        newest = newest.max(t);
    }
    newest
}

/// Mean and max absolute difference.
pub fn abs_diff(a: &[f32], b: &[f32]) -> (f64, f64) {
    assert_eq!(a.len(), b.len());
    let mut sum = 0f64;
    let mut max = 0f64;
    for (&x, &y) in a.iter().zip(b) {
        let d = (x as f64 - y as f64).abs();
        sum += d;
        max = max.max(if d.is_nan() { f64::INFINITY } else { d });
    }
    (sum / a.len().max(1) as f64, max)
}

/// The loosest relative L2 error a fixture may declare: the parity bar of SPEC.md. A fixture's own
/// `tolerance_rel_l2` can only tighten it, so a regenerated file cannot quietly loosen a test.
pub const FIXTURE_TOLERANCE_CAP: f64 = 1e-5;

/// Fixtures allowed to declare a tolerance above [`FIXTURE_TOLERANCE_CAP`]: (file stem, the most
/// they may declare, why). Every other fixture made by `weights-format/` declares 1e-5. An entry
/// needs a reason a reviewer can check (e.g. an op whose PyTorch reference is itself float32).
pub const LOOSE_FIXTURES: &[(&str, f64, &str)] = &[
    // Depth Anything V2 (tests/integration/dav2.rs, weights-format/tools/dav2.py): issue 11 sets 1e-4 for the ViT
    // networks; float32 PyTorch itself is 1.6e-6 (2x84x112) and 1.6e-5 (1x350x1204) from float64.
    (
        "dav2_vits__b2_84x112",
        1e-4,
        "issue 11's ViT bar; float32 PyTorch is 1.6e-6 from float64",
    ),
    (
        "dav2_vits__b1_350x1204",
        1e-4,
        "issue 11's ViT bar; float32 PyTorch is 1.6e-5 from float64",
    ),
    // The HFD student (tests/integration/hfd.rs, weights-format/tools/hfd.py): the same bar; float32 PyTorch is
    // 1.4e-7 (2x56x84) and 1.4e-6 (1x350x1204) from float64.
    (
        "hfd_vits__b2_56x84",
        1e-4,
        "issue 11's ViT bar; float32 PyTorch is 1.4e-7 from float64",
    ),
    (
        "hfd_vits__b1_350x1204",
        1e-4,
        "issue 11's ViT bar; float32 PyTorch is 1.4e-6 from float64",
    ),
];

/// The `tolerance_rel_l2` of a fixture file (SPEC.md, "Test fixtures"), checked against
/// [`FIXTURE_TOLERANCE_CAP`] and [`LOOSE_FIXTURES`]; the error names the file and the numbers.
pub fn checked_fixture_tolerance(path: &Path) -> Result<f64, String> {
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default();
    let bytes = std::fs::read(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes)
        .map_err(|e| format!("{}: fixture header: {e}", path.display()))?;
    let text = meta
        .metadata()
        .as_ref()
        .and_then(|m| m.get("depthc.fixture"))
        .cloned()
        .ok_or_else(|| format!("{}: no depthc.fixture metadata", path.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| format!("{}: depthc.fixture is not JSON: {e}", path.display()))?;
    let tol = v["tolerance_rel_l2"]
        .as_f64()
        .ok_or_else(|| format!("{}: no numeric tolerance_rel_l2", path.display()))?;
    let allowed = LOOSE_FIXTURES
        .iter()
        .find(|(n, _, _)| *n == name)
        .map_or(FIXTURE_TOLERANCE_CAP, |&(_, t, _)| t);
    if !(0.0..=allowed).contains(&tol) {
        return Err(format!(
            "{}: declares tolerance_rel_l2 {tol:e}, above the cap {allowed:e} \
             (add it to LOOSE_FIXTURES in tests/integration/common/mod.rs with the reason, or fix the fixture)",
            path.display()
        ));
    }
    Ok(tol)
}

/// [`checked_fixture_tolerance`], panicking with its message.
pub fn fixture_tolerance(path: &Path) -> f64 {
    checked_fixture_tolerance(path).unwrap_or_else(|e| panic!("{e}"))
}

/// Runs a fixture (model + `fixture.input.*`) on the device and compares every
/// `fixture.expected.*` output with the declared tolerance, then does the same with every kernel
/// variant the tuner could pick ([`check_every_variant`]); returns the failures.
pub fn check_fixture(ctx: &Arc<Context>, path: &Path) -> Vec<String> {
    check_fixture_sweeping(ctx, path, false)
}

/// [`check_fixture`] for a whole network at batch > 1: the variant sweep runs its first frame
/// ([`first_item`]). Op fixtures keep the whole batch in their sweep (their batch-2 cases are
/// there to check the variants' batch indexing).
pub fn check_network_fixture(ctx: &Arc<Context>, path: &Path) -> Vec<String> {
    check_fixture_sweeping(ctx, path, true)
}

fn check_fixture_sweeping(ctx: &Arc<Context>, path: &Path, one_frame: bool) -> Vec<String> {
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_default();
    let tol = match checked_fixture_tolerance(path) {
        Ok(t) => t,
        Err(e) => return vec![e],
    };
    let inputs = tensors_with_prefix(path, "fixture.input.");
    let expected = tensors_with_prefix(path, "fixture.expected.");
    let (sweep_inputs, sweep_expected) = if one_frame {
        (first_item(&inputs), first_item(&expected))
    } else {
        (inputs.clone(), expected.clone())
    };
    let named: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let sweep_named: Vec<(&str, &Tensor)> =
        sweep_inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let load = |ctx: &Arc<Context>| Model::load(ctx, path);
    let check = |label: &str, outputs: &[(String, Tensor)], expected: &[(String, Tensor)]| {
        let (failures, report) = compare_outputs(label, outputs, expected, tol);
        for line in report {
            eprintln!("{line}");
        }
        failures
    };
    match load(ctx).and_then(|m| run_session(&m, &named)) {
        Err(e) => vec![format!("{name}: {e}")],
        Ok(ran) => {
            let mut failures = check(&name, &ran.outputs, &expected);
            if expected.is_empty() {
                failures.push(format!("{name}: no expected outputs"));
            }
            let default = if one_frame {
                first_item(&ran.outputs)
            } else {
                ran.outputs
            };
            failures.extend(check_every_variant(
                &name,
                &default,
                load,
                |m| run_session(m, &sweep_named),
                |label, outs| check(label, outs, &sweep_expected),
            ));
            failures
        }
    }
}

/// What one session of a model gave: its outputs and the kernel variants it offered and ran.
pub struct Ran {
    pub outputs: Vec<(String, Tensor)>,
    /// Every variant some node offered other than its default (`Session::variant_options`).
    pub offered: Vec<String>,
    /// Every variant some node ran (`Session::variants`).
    pub ran: Vec<String>,
}

impl Ran {
    /// `outputs`, with what `session` offered and ran.
    pub fn new(session: &Session, outputs: Vec<(String, Tensor)>) -> Ran {
        let mut offered: Vec<String> = Vec::new();
        for (_, variants) in session.variant_options() {
            for v in variants.into_iter().skip(1) {
                if !offered.contains(&v) {
                    offered.push(v);
                }
            }
        }
        let mut ran: Vec<String> = session
            .variants()
            .iter()
            .map(|(_, v)| v.to_string())
            .collect();
        ran.sort();
        ran.dedup();
        Ran {
            outputs,
            offered,
            ran,
        }
    }
}

/// One session of `model` at `named`'s shapes, run once.
pub fn run_session(model: &Arc<Model>, named: &[(&str, &Tensor)]) -> depthc::Result<Ran> {
    let mut session = Session::for_inputs(model, named)?;
    let outputs = session.run(named)?;
    Ok(Ran::new(&session, outputs))
}

/// The variant [`check_every_variant`] forces to list the others: no op offers it, so every node
/// runs its default kernel, but the model is built as for tuning (every weight layout, every
/// variant's kernels), and so offers every variant.
pub const LISTING_VARIANT: &str = "default";

/// The one context on the test device on which the variant sweeps run, forcing `variant`
/// wherever a node offers it (nothing timed; other nodes run their defaults), held until the
/// returned guard drops: sweeps take turns, and a model loaded on it serves every variant (see
/// [`check_every_variant`]). Do not take it twice on one thread (it would wait for itself).
pub fn forcing(variant: &str) -> Forced {
    static SWEEP: OnceLock<Mutex<Arc<Context>>> = OnceLock::new();
    let ctx = SWEEP
        .get_or_init(|| {
            let ctx = Context::with_options(&ContextOptions {
                tune: TuneOptions {
                    mode: TuneMode::Off,
                    cache: None,
                    force_variant: None,
                    budget: None,
                },
                ..ContextOptions::default()
            })
            .unwrap_or_else(|e| panic!("tests need a Vulkan device (lavapipe in CI): {e}"));
            Mutex::new(ctx)
        })
        .lock()
        .unwrap_or_else(|p| p.into_inner());
    ctx.tuner().set_forced(Some(variant));
    Forced(ctx)
}

/// The sweep context of [`forcing`], while it is this thread's turn.
pub struct Forced(std::sync::MutexGuard<'static, Arc<Context>>);

impl std::ops::Deref for Forced {
    type Target = Arc<Context>;
    fn deref(&self) -> &Arc<Context> {
        &self.0
    }
}

/// The first frame of every tensor of a batch (dimension 0). The variant sweeps run one frame: a
/// variant's kernels treat the frames of a batch alike, batch > 1 is the default run's check, and
/// forced variants run at 0.3 to 4 GFLOP/s on lavapipe (PENet at 2x64x96: 6 to 39 s a variant).
pub fn first_item(tensors: &[(String, Tensor)]) -> Vec<(String, Tensor)> {
    tensors
        .iter()
        .map(|(n, t)| {
            let per = t.data.len() / t.shape.first().copied().unwrap_or(1).max(1);
            let mut shape = t.shape.clone();
            if let Some(b) = shape.first_mut() {
                *b = 1;
            }
            (
                n.clone(),
                Tensor::new(shape, t.data[..per].to_vec()).expect("one frame"),
            )
        })
        .collect()
}

/// Whether `variant` sums in another order than the default kernel (Winograd: transformed tiles;
/// the deep-layer kernel: all input channels in one pass, not chunk by chunk), so that its outputs
/// are only close to the default's, not equal.
pub fn reorders_sums(variant: &str) -> bool {
    variant.starts_with("wino") || variant.starts_with("deep")
}

/// Done-when 2 of issue 12: every kernel variant the tuner can pick for a model, forced in turn.
/// `load` loads the model on the context it is given and `run` runs it the way the test does;
/// `default` is what it gave on the test device (tuner off); `check` compares outputs with the
/// test's reference and returns the failures. The model is loaded once, on the sweep context
/// ([`forcing`]) with the variants' weight layouts, and every variant is a new session of it
/// (sessions choose variants; reloading a 528 MB PENet per variant was most of a sweep's time).
/// The register-tile variants sum in the default's order, so their outputs equal `default` bit
/// for bit, except where a tile of the other channel width splits the input channels into
/// weight chunks elsewhere: those, and the variants that reorder sums ([`reorders_sums`]), go
/// through `check`. Each forced variant must have run on some node. Returns the failures, each
/// naming `name` and the variant.
pub fn check_every_variant(
    name: &str,
    default: &[(String, Tensor)],
    load: impl Fn(&Arc<Context>) -> depthc::Result<Arc<Model>>,
    run: impl Fn(&Arc<Model>) -> depthc::Result<Ran>,
    check: impl Fn(&str, &[(String, Tensor)]) -> Vec<String>,
) -> Vec<String> {
    let mut failures = Vec::new();
    let sweep = forcing(LISTING_VARIANT);
    let listed = match load(&sweep).and_then(|m| Ok((run(&m)?, m))) {
        Ok(r) => r,
        Err(e) => return vec![format!("{name} [built for tuning, default kernels]: {e}")],
    };
    let (listed, model) = listed;
    // Built for tuning, the default kernels must still give the default's bits.
    failures.extend(bit_differences(
        &format!("{name} [built for tuning]"),
        &listed.outputs,
        default,
    ));
    for v in &listed.offered {
        let label = format!("{name} [variant {v}]");
        sweep.tuner().set_forced(Some(v));
        let started = std::time::Instant::now();
        let ran = match run(&model) {
            Ok(r) => r,
            Err(e) => {
                failures.push(format!("{label}: {e}"));
                continue;
            }
        };
        if !ran.ran.contains(v) {
            failures.push(format!("{label}: no node ran it (ran: {:?})", ran.ran));
        }
        eprintln!("{label}: ran in {:.1} s", started.elapsed().as_secs_f64());
        let differences = bit_differences(&label, &ran.outputs, default);
        if reorders_sums(v) {
            failures.extend(check(&label, &ran.outputs));
        } else if !differences.is_empty() {
            // A tile of the other channel width has its own weight layout, whose chunks split
            // the input channels elsewhere when they do not fit one chunk (NNNet's 1027-channel
            // convs): the partial sums then associate differently. Within the reference's
            // tolerance, then.
            eprintln!("{label}: not bit-identical to the default kernels: {differences:?}");
            failures.extend(check(&label, &ran.outputs));
        }
    }
    if !listed.offered.is_empty() {
        eprintln!(
            "{name}: {} kernel variants forced: {}",
            listed.offered.len(),
            listed.offered.join(", ")
        );
    }
    failures
}

/// Where `got` differs from `want` in names, shapes or any bit.
pub fn bit_differences(
    label: &str,
    got: &[(String, Tensor)],
    want: &[(String, Tensor)],
) -> Vec<String> {
    let mut failures = Vec::new();
    for (n, w) in want {
        let Some((_, g)) = got.iter().find(|(k, _)| k == n) else {
            failures.push(format!("{label}: output '{n}' missing"));
            continue;
        };
        if g.shape != w.shape {
            failures.push(format!(
                "{label}/{n}: shape {:?}, the default's {:?}",
                g.shape, w.shape
            ));
            continue;
        }
        let differ = g
            .data
            .iter()
            .zip(&w.data)
            .filter(|(a, b)| a.to_bits() != b.to_bits())
            .count();
        if differ > 0 {
            failures.push(format!(
                "{label}/{n}: {differ} of {} values differ from the default kernels' (rel L2 {:.2e})",
                w.data.len(),
                rel_l2(&g.data, &w.data)
            ));
        }
    }
    failures
}

/// Compares every expected output with the one of that name: shape, finiteness and relative L2
/// within `tol`. Returns (failures, one report line per compared output).
pub fn compare_outputs(
    name: &str,
    outputs: &[(String, Tensor)],
    expected: &[(String, Tensor)],
    tol: f64,
) -> (Vec<String>, Vec<String>) {
    let (mut failures, mut report) = (Vec::new(), Vec::new());
    for (out_name, want) in expected {
        let Some((_, got)) = outputs.iter().find(|(n, _)| n == out_name) else {
            failures.push(format!("{name}: output '{out_name}' missing"));
            continue;
        };
        if got.shape != want.shape {
            failures.push(format!(
                "{name}/{out_name}: shape {:?}, expected {:?}",
                got.shape, want.shape
            ));
            continue;
        }
        let e = rel_l2(&got.data, &want.data);
        let finite = got.data.iter().all(|v| v.is_finite());
        report.push(format!("{name}/{out_name}: rel L2 {e:.2e} (tol {tol:.0e})"));
        if e.is_nan() || e > tol || !finite {
            failures.push(format!(
                "{name}/{out_name}: rel L2 {e:.3e} > {tol:.0e} (finite: {finite})"
            ));
        }
    }
    (failures, report)
}

/// Runs `python3 ARGS...` from the repository root; panics with its output when it fails.
pub fn python(args: &[&str]) -> String {
    let out = python_command()
        .args(args)
        .output()
        .expect("run python3 (is it installed? .ci/setup installs torch, numpy, safetensors)");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "python3 {args:?} failed:\n{text}");
    text
}

/// `python3` in the repository root with this checkout's `weights-format` first on PYTHONPATH, so
/// the tests exercise the packages `depthc_torch` and `depthc_models` of the tree under test even
/// where another checkout's copy is installed (`.ci/setup` installs it; `tests/integration/training.rs` checks
/// the install itself in a fresh venv).
pub fn python_command() -> std::process::Command {
    let mut cmd = std::process::Command::new("python3");
    let package = repo().join("weights-format");
    let path = match std::env::var_os("PYTHONPATH") {
        Some(old) if !old.is_empty() => {
            let mut p = package.into_os_string();
            p.push(":");
            p.push(old);
            p
        }
        _ => package.into_os_string(),
    };
    cmd.current_dir(repo()).env("PYTHONPATH", path);
    cmd
}

/// A model file holding `graph` and `params`.
pub fn model_file(
    path: &Path,
    graph: &serde_json::Value,
    params: &[(&str, Vec<usize>, Vec<f32>)],
) -> PathBuf {
    let bytes: Vec<Vec<u8>> = params
        .iter()
        .map(|(_, _, d)| bytemuck::cast_slice(d).to_vec())
        .collect();
    let views: Vec<(String, safetensors::tensor::TensorView)> = params
        .iter()
        .zip(&bytes)
        .map(|((n, shape, _), b)| {
            (
                n.to_string(),
                safetensors::tensor::TensorView::new(safetensors::Dtype::F32, shape.clone(), b)
                    .unwrap(),
            )
        })
        .collect();
    let meta: std::collections::HashMap<String, String> =
        [("depthc.graph".to_string(), graph.to_string())].into();
    std::fs::write(
        path,
        safetensors::tensor::serialize(views, Some(meta)).unwrap(),
    )
    .unwrap();
    path.to_path_buf()
}
