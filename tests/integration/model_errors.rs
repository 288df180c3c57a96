//! Bad model files and bad inputs give clear errors that name the problem, never a panic.

use depthc::testing::{gpu, with_timeout};
use depthc::{Error, Model, Session, Tensor};
use serde_json::{json, Value};
use std::collections::HashMap;

/// A valid two-node model: relu then scale, plus one parameter used by nothing harmful.
fn good_graph() -> Value {
    json!({
        "format": "depthc-graph",
        "format_version": 1,
        "provenance": {"model": "test"},
        "inputs": [{"name": "sparse_depth", "dtype": "f32", "shape": ["N", 1, "H", "W"]}],
        "outputs": [{"name": "depth", "dtype": "f32", "shape": ["N", 2, "H", "W"]}],
        "nodes": [
            {"name": "bn", "op": "batch_norm", "inputs": ["sparse_depth"], "outputs": ["t"],
             "params": {"weight": "g", "bias": "b", "running_mean": "m", "running_var": "v"}},
            {"name": "dup", "op": "concat", "inputs": ["t", "t"], "outputs": ["depth"]}
        ]
    })
}

fn file_bytes(
    graph: &str,
    tensors: &[(&str, Vec<usize>, Vec<f32>)],
    dtype: safetensors::Dtype,
) -> Vec<u8> {
    let bytes: Vec<Vec<u8>> = tensors
        .iter()
        .map(|(_, _, d)| bytemuck::cast_slice(d).to_vec())
        .collect();
    let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
        .iter()
        .zip(&bytes)
        .map(|((n, s, _), b)| {
            let (dt, data): (safetensors::Dtype, &[u8]) =
                if dtype == safetensors::Dtype::F16 && *n == "g" {
                    (dtype, &b[..b.len() / 2])
                } else {
                    (safetensors::Dtype::F32, b)
                };
            (
                n.to_string(),
                safetensors::tensor::TensorView::new(dt, s.clone(), data).unwrap(),
            )
        })
        .collect();
    let meta: HashMap<String, String> = [("depthc.graph".to_string(), graph.to_string())].into();
    safetensors::tensor::serialize(views, Some(meta)).unwrap()
}

fn params() -> Vec<(&'static str, Vec<usize>, Vec<f32>)> {
    vec![
        ("g", vec![1], vec![2.0]),
        ("b", vec![1], vec![0.5]),
        ("m", vec![1], vec![0.0]),
        ("v", vec![1], vec![1.0]),
    ]
}

/// Loads bytes as a model.
fn load(bytes: &[u8]) -> depthc::Result<std::sync::Arc<Model>> {
    load_at(bytes).1
}

/// Loads bytes as a model from a temporary file; returns that file's path too.
fn load_at(bytes: &[u8]) -> (String, depthc::Result<std::sync::Arc<Model>>) {
    let dir = std::env::temp_dir().join(format!("depthc-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!(
        "m{}.safetensors",
        bytes.len() ^ (bytes.iter().map(|&b| b as usize).sum::<usize>() << 8)
    ));
    std::fs::write(&path, bytes).unwrap();
    let r = Model::load(&gpu(), &path);
    let _ = std::fs::remove_file(&path);
    (path.display().to_string(), r)
}

/// The needle that stands for the path of the file loaded.
const FILE: &str = "<the model file>";

fn expect_err(case: &str, bytes: Vec<u8>, needles: &[&str]) {
    let (path, result) = load_at(&bytes);
    let err = match result {
        Ok(_) => panic!("{case}: loaded, expected an error"),
        Err(e) => e.to_string(),
    };
    for &n in needles {
        let n = if n == FILE { path.as_str() } else { n };
        assert!(
            err.contains(n),
            "{case}: error does not mention '{n}': {err}"
        );
    }
    eprintln!("{case}: {err}");
}

fn with(mut g: Value, f: impl FnOnce(&mut Value)) -> String {
    f(&mut g);
    g.to_string()
}

#[test]
fn good_model_loads_and_runs() {
    with_timeout(120, || {
        let model = load(&file_bytes(
            &good_graph().to_string(),
            &params(),
            safetensors::Dtype::F32,
        ))
        .expect("good model");
        let x = Tensor::new(vec![1, 1, 2, 3], vec![0., 1., 2., 3., 4., 5.]).unwrap();
        let mut s = Session::for_inputs(&model, &[("sparse_depth", &x)]).unwrap();
        let out = s.run(&[("sparse_depth", &x)]).unwrap();
        assert_eq!(out[0].0, "depth");
        assert_eq!(out[0].1.shape, vec![1, 2, 2, 3]);
        assert!(
            (out[0].1.data[1] - 2.5).abs() < 1e-4,
            "{}",
            out[0].1.data[1]
        );
    });
}

#[test]
fn bad_model_files_are_reported() {
    with_timeout(120, || {
        let good = file_bytes(
            &good_graph().to_string(),
            &params(),
            safetensors::Dtype::F32,
        );
        expect_err(
            "truncated",
            good[..good.len() - 7].to_vec(),
            &["model file", FILE, "safetensors", "incomplete metadata"],
        );
        expect_err("empty", vec![], &["model file", FILE, "header too small"]);
        expect_err(
            "header only",
            good[..20].to_vec(),
            &["model file", FILE, "invalid header length"],
        );
        expect_err(
            "bad JSON",
            file_bytes(
                "{\"format\": \"depthc-graph\", nodes: [",
                &params(),
                safetensors::Dtype::F32,
            ),
            &["graph JSON does not parse", "line 1 column 28"],
        );
        let no_meta = safetensors::tensor::serialize(
            Vec::<(String, safetensors::tensor::TensorView)>::new(),
            None,
        )
        .unwrap();
        expect_err(
            "no graph metadata",
            no_meta,
            &[FILE, "depthc.graph", "convert.py"],
        );
        expect_err(
            "version",
            file_bytes(
                &with(good_graph(), |g| g["format_version"] = json!(2)),
                &params(),
                safetensors::Dtype::F32,
            ),
            &["format_version", "2", "version 1"],
        );
        expect_err(
            "unknown op",
            file_bytes(
                &with(good_graph(), |g| g["nodes"][1]["op"] = json!("concatenate")),
                &params(),
                safetensors::Dtype::F32,
            ),
            &["dup", "unknown op 'concatenate'"],
        );
        expect_err(
            "unknown attribute",
            file_bytes(
                &with(good_graph(), |g| {
                    g["nodes"][1]["attrs"] = json!({"axes": 1})
                }),
                &params(),
                safetensors::Dtype::F32,
            ),
            &["dup", "unknown attribute 'axes'"],
        );
        expect_err(
            "bad attribute type",
            file_bytes(
                &with(good_graph(), |g| {
                    g["nodes"][0]["attrs"] = json!({"eps": "small"})
                }),
                &params(),
                safetensors::Dtype::F32,
            ),
            &["'bn'", "'eps'", "must be a number"],
        );
        let mut missing = params();
        missing.retain(|(n, _, _)| *n != "v");
        expect_err(
            "missing tensor",
            file_bytes(&good_graph().to_string(), &missing, safetensors::Dtype::F32),
            &["bn", "'v'", "not in the file"],
        );
        let mut wrong = params();
        wrong[1] = ("b", vec![2], vec![0.5, 0.5]);
        expect_err(
            "wrong shape",
            file_bytes(&good_graph().to_string(), &wrong, safetensors::Dtype::F32),
            &["bn", "bias", "[2]"],
        );
        expect_err(
            "f16 parameter",
            file_bytes(
                &good_graph().to_string(),
                &params(),
                safetensors::Dtype::F16,
            ),
            &["bn", "'g'", "F16"],
        );
        expect_err(
            "missing role",
            file_bytes(
                &with(good_graph(), |g| {
                    g["nodes"][0]["params"]
                        .as_object_mut()
                        .unwrap()
                        .remove("running_var");
                }),
                &params(),
                safetensors::Dtype::F32,
            ),
            &["bn", "running_var"],
        );
        expect_err(
            "dangling edge",
            file_bytes(
                &with(good_graph(), |g| {
                    g["nodes"][1]["inputs"][1] = json!("nowhere")
                }),
                &params(),
                safetensors::Dtype::F32,
            ),
            &["dup", "nowhere", "dangling"],
        );
        expect_err(
            "output not produced",
            file_bytes(
                &with(good_graph(), |g| g["outputs"][0]["name"] = json!("dense")),
                &params(),
                safetensors::Dtype::F32,
            ),
            &["dense", "produced by no node"],
        );
        expect_err(
            "produced twice",
            file_bytes(
                &with(good_graph(), |g| g["nodes"][1]["outputs"][0] = json!("t")),
                &params(),
                safetensors::Dtype::F32,
            ),
            &["'t'", "produced twice"],
        );
        let cyclic = with(good_graph(), |g| {
            g["nodes"][0]["inputs"][0] = json!("depth");
            g["nodes"][1]["outputs"][0] = json!("depth");
            g["outputs"][0]["name"] = json!("t");
        });
        expect_err(
            "cycle",
            file_bytes(&cyclic, &params(), safetensors::Dtype::F32),
            &["node 'bn'", "cycle"],
        );
        expect_err(
            "f16 input",
            file_bytes(
                &with(good_graph(), |g| g["inputs"][0]["dtype"] = json!("f16")),
                &params(),
                safetensors::Dtype::F32,
            ),
            &["sparse_depth", "f16"],
        );
        expect_err(
            "bad dim",
            file_bytes(
                &with(good_graph(), |g| g["inputs"][0]["shape"][1] = json!(-1)),
                &params(),
                safetensors::Dtype::F32,
            ),
            &["sparse_depth", "dimension"],
        );
    });
}

#[test]
fn bad_inputs_are_reported() {
    with_timeout(120, || {
        let model = load(&file_bytes(
            &good_graph().to_string(),
            &params(),
            safetensors::Dtype::F32,
        ))
        .unwrap();
        let x = Tensor::zeros(vec![1, 1, 4, 5]);
        let check = |case: &str, r: depthc::Result<()>, needles: &[&str]| {
            let e = r
                .err()
                .unwrap_or_else(|| panic!("{case}: accepted"))
                .to_string();
            for n in needles {
                assert!(e.contains(n), "{case}: '{e}' does not mention '{n}'");
            }
        };
        check(
            "missing input",
            Session::new(&model, &[]).map(|_| ()),
            &["sparse_depth", "missing"],
        );
        check(
            "unknown input",
            Session::new(
                &model,
                &[
                    ("sparse_depth".into(), vec![1, 1, 4, 5]),
                    ("rgb".into(), vec![1, 3, 4, 5]),
                ],
            )
            .map(|_| ()),
            &["rgb", "no such input"],
        );
        check(
            "wrong rank",
            Session::new(&model, &[("sparse_depth".into(), vec![1, 4, 5])]).map(|_| ()),
            &["sparse_depth", "[N, 1, H, W]"],
        );
        check(
            "wrong channels",
            Session::new(&model, &[("sparse_depth".into(), vec![1, 3, 4, 5])]).map(|_| ()),
            &["sparse_depth", "[1, 3, 4, 5]"],
        );
        let mut s = Session::for_inputs(&model, &[("sparse_depth", &x)]).unwrap();
        let other = Tensor::zeros(vec![1, 1, 5, 4]);
        check(
            "wrong size at run",
            s.run(&[("sparse_depth", &other)]).map(|_| ()),
            &["sparse_depth", "[1, 1, 5, 4]", "planned"],
        );
        check(
            "missing at run",
            s.run(&[]).map(|_| ()),
            &["sparse_depth", "missing"],
        );
        // Over the device's binding limit: a clear error naming the largest tensor, its node
        // and the limit (tests/integration/robustness.rs checks the numbers under a forced limit).
        let huge = vec![(
            "sparse_depth".to_string(),
            vec![1usize, 1, 1 << 16, 1 << 16],
        )];
        check(
            "too large",
            Session::new(&model, &huge).map(|_| ()),
            &["65536x65536", "'depth'", "node 'dup'", "limit"],
        );
        // And the session still works after all that.
        assert!(s.run(&[("sparse_depth", &x)]).is_ok());
        check(
            "data not matching the shape",
            Tensor::new(vec![2, 2], vec![1.0]).map(|_| ()),
            &["shape [2, 2] holds 4 values, got 1"],
        );
        let _ = Error::input("x", "y");
    });
}
