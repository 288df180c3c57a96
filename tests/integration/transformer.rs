//! The transformer ops (`linear`, `layer_norm`, `attention`) on the device: attention's memory
//! is O(T) (`depthc info`'s planned bytes of an attention model at two token counts), and per-op
//! timings (ignored: `cargo test --test integration -- --ignored --nocapture transformer::`).

use crate::common;

use depthc::graph::{Dim, ParamTensor};
use depthc::testing::{gpu, one_node_graph, with_timeout, Rng};
use depthc::{Model, Session, Tensor};
use serde_json::json;

/// ViT-S's attention: x [N, T, 384] → qkv Linear → `attention` (6 heads of 64) → proj Linear,
/// with T the `H` of `depthc info --size HxW` (W is the fixed 384).
fn attention_model(dir: &std::path::Path) -> std::path::PathBuf {
    let c = 384;
    let mut rng = Rng::new(3);
    let graph = json!({
        "format": "depthc-graph",
        "format_version": 1,
        "provenance": {"model": "ViT-S attention (tests/integration/transformer.rs)"},
        "inputs": [{"name": "x", "dtype": "f32", "shape": ["N", "H", c]}],
        "outputs": [{"name": "y", "dtype": "f32", "shape": ["N", "H", c]}],
        "nodes": [
            {"name": "qkv", "op": "linear", "inputs": ["x"], "outputs": ["qkv"],
             "params": {"weight": "qkv.weight", "bias": "qkv.bias"}},
            {"name": "attn", "op": "attention", "inputs": ["qkv"], "outputs": ["a"],
             "attrs": {"heads": 6}},
            {"name": "proj", "op": "linear", "inputs": ["a"], "outputs": ["y"],
             "params": {"weight": "proj.weight"}}
        ]
    });
    common::model_file(
        &dir.join("vits_attention.safetensors"),
        &graph,
        &[
            (
                "qkv.weight",
                vec![3 * c, c],
                rng.vec(3 * c * c, -0.05, 0.05),
            ),
            ("qkv.bias", vec![3 * c], rng.vec(3 * c, -0.1, 0.1)),
            ("proj.weight", vec![c, c], rng.vec(c * c, -0.05, 0.05)),
        ],
    )
}

/// `depthc info MODEL --size SIZE`: the planned peak bytes it prints.
fn planned_bytes(model: &std::path::Path, size: &str) -> u64 {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_depthc"))
        .args(["info", &model.to_string_lossy(), "--size", size])
        .env(
            "XDG_RUNTIME_DIR",
            std::env::var("XDG_RUNTIME_DIR").unwrap_or("/tmp".into()),
        )
        .output()
        .expect("run depthc info");
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "depthc info failed: {text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = text
        .lines()
        .find(|l| l.starts_with("planned activation memory"))
        .unwrap_or_else(|| panic!("no planned memory line in:\n{text}"));
    line.split(" peak (")
        .nth(1)
        .and_then(|r| r.split(" bytes").next())
        .and_then(|b| b.parse().ok())
        .unwrap_or_else(|| panic!("no byte count in {line:?}"))
}

/// Attention keeps no T × T tensor: the planned memory of the ViT-S attention model is its four
/// token tensors (x, qkv, the attention output, y: 4·T·(C + 3C + C + C) bytes) at T = 197
/// (ViT at 224²) and at T = 2151 (DINOv2 at 350×1204 + the class token), so it grows by
/// T's ratio, not its square's.
#[test]
fn attention_memory_is_linear_in_the_token_count() {
    with_timeout(300, || {
        let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("attention-memory");
        std::fs::create_dir_all(&dir).unwrap();
        let model = attention_model(&dir);
        let c = 384u64;
        let mut bytes = Vec::new();
        for t in [197u64, 2151] {
            let b = planned_bytes(&model, &format!("{t}x{c}"));
            assert_eq!(b, 4 * t * (c + 3 * c + c + c), "T = {t}: planned {b} bytes");
            bytes.push(b);
        }
        let ratio = bytes[1] as f64 / bytes[0] as f64;
        assert!(
            (ratio - 2151.0 / 197.0).abs() < 1e-9,
            "bytes grow {ratio:.3}x for 10.92x the tokens"
        );
        let _ = std::fs::remove_dir_all(&dir);
    });
}

/// Median time of `op` on `inputs` (`Session::profile`: GPU timestamps where the device has them,
/// else one submission per run; after one warm-up), and its FLOPs as `depthc info` counts them.
fn time_op(
    op: &str,
    attrs: serde_json::Value,
    params: &[(&str, ParamTensor)],
    inputs: &[Tensor],
    out_rank: usize,
    runs: usize,
) -> (f64, u64) {
    let ctx = gpu();
    let mut graph = one_node_graph(op, inputs.len(), 1, attrs, params);
    for (i, (decl, t)) in graph.inputs.iter_mut().zip(inputs).enumerate() {
        decl.shape = (0..t.shape.len())
            .map(|d| Dim::Sym(format!("i{i}d{d}")))
            .collect();
    }
    graph.outputs[0].shape = (0..out_rank).map(|d| Dim::Sym(format!("o{d}"))).collect();
    let names: Vec<String> = graph.inputs.iter().map(|v| v.name.clone()).collect();
    let model = Model::from_graph(&ctx, graph, op).unwrap();
    let named: Vec<(&str, &Tensor)> = names.iter().map(String::as_str).zip(inputs).collect();
    let shapes: Vec<(String, Vec<usize>)> = named
        .iter()
        .map(|(n, t)| (n.to_string(), t.shape.clone()))
        .collect();
    let flops = model.flops(&shapes).unwrap();
    let mut s = Session::new(&model, &shapes).unwrap();
    s.profile(&named).unwrap();
    let mut times: Vec<(f64, f64)> = (0..runs)
        .map(|_| {
            let c0 = cpu_seconds();
            let wall = s.profile(&named).unwrap().total().as_secs_f64();
            (wall, cpu_seconds() - c0)
        })
        .collect();
    times.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (wall, cpu) = times[times.len() / 2];
    println!(
        "    ({op}: wall {:.1} ms, process CPU {:.1} ms)",
        wall * 1e3,
        cpu * 1e3
    );
    (wall, flops)
}

/// User + system CPU time of this process (all threads, lavapipe's included), in seconds.
fn cpu_seconds() -> f64 {
    let stat = std::fs::read_to_string("/proc/self/stat").unwrap_or_default();
    let after = stat.rsplit(')').next().unwrap_or_default();
    let f: Vec<f64> = after
        .split_whitespace()
        .map(|v| v.parse().unwrap_or(0.0))
        .collect();
    // fields 14 and 15 of stat (utime, stime) are 11 and 12 after the command name
    (f.get(11).unwrap_or(&0.0) + f.get(12).unwrap_or(&0.0)) / 100.0
}

#[test]
#[ignore = "timings: cargo test --test integration -- --ignored --nocapture transformer::"]
fn transformer_op_timings() {
    with_timeout(1200, || {
        println!("device: {}", gpu().describe());
        let mut rng = Rng::new(5);
        let filter = std::env::var("DEPTHC_TIMING_FILTER").unwrap_or_default();
        let (t, c) = (2151, 384);
        if "linear".contains(&filter) {
            for (k, o) in [(384, 1536), (1536, 384), (384, 1152)] {
                let x = Tensor::new(vec![1, t, k], rng.vec(t * k, -1.0, 1.0)).unwrap();
                let w = ParamTensor {
                    shape: vec![o, k],
                    data: rng.vec(o * k, -0.1, 0.1),
                };
                let b = ParamTensor {
                    shape: vec![o],
                    data: rng.vec(o, -0.1, 0.1),
                };
                let (s, f) = time_op(
                    "linear",
                    json!({}),
                    &[("weight", w), ("bias", b)],
                    &[x],
                    3,
                    3,
                );
                println!(
                    "linear {t}x{k} -> {o}: {:.1} ms, {:.2} GFLOP/s",
                    s * 1e3,
                    f as f64 / s / 1e9
                );
            }
        }
        if "layer_norm".contains(&filter) {
            let x = Tensor::new(vec![1, t, c], rng.vec(t * c, -1.0, 1.0)).unwrap();
            let p = |v: f32| ParamTensor {
                shape: vec![c],
                data: vec![v; c],
            };
            let (s, _) = time_op(
                "layer_norm",
                json!({"eps": 1e-6}),
                &[("weight", p(1.0)), ("bias", p(0.0))],
                &[x],
                3,
                3,
            );
            println!("layer_norm {t}x{c}: {:.1} ms", s * 1e3);
        }
        if "attention".contains(&filter) {
            for (n, t, c, heads) in [(1, t, c, 6), (1, 197, c, 6), (2, 197, 64, 2)] {
                let qkv =
                    Tensor::new(vec![n, t, 3 * c], rng.vec(n * t * 3 * c, -1.0, 1.0)).unwrap();
                let t0 = std::time::Instant::now();
                let (s, f) = time_op("attention", json!({"heads": heads}), &[], &[qkv], 3, 3);
                println!(
                    "attention N={n} T={t} C={c} heads {heads}: {:.1} ms, {:.2} GFLOP/s ({:.1} s in all)",
                    s * 1e3,
                    f as f64 / s / 1e9,
                    t0.elapsed().as_secs_f64()
                );
            }
        }
    });
}
