//! Shared by the integration tests: paths, fixture and golden loading.
#![allow(dead_code)]

use depthc::io::tensors::read_safetensors;
use depthc::Tensor;
use std::path::{Path, PathBuf};

pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// `../shared` beside the repository. Tests that need it fail loudly when it is missing.
pub fn shared() -> PathBuf {
    let p = repo().join("../shared");
    assert!(
        p.join("README.md").exists(),
        "../shared is missing: these tests read real data and golden outputs from it"
    );
    p
}

/// Tensors of a file whose names start with `prefix`, with the prefix stripped.
pub fn tensors_with_prefix(path: &Path, prefix: &str) -> Vec<(String, Tensor)> {
    read_safetensors(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .into_iter()
        .filter_map(|(n, t)| n.strip_prefix(prefix).map(|s| (s.to_string(), t)))
        .collect()
}

/// Converts an official checkpoint with `weights-format/convert.py` into `target/models/`
/// (cached by name). Needs python3 with numpy and safetensors (`.ci/run` installs them).
pub fn converted_model(checkpoint: &str) -> PathBuf {
    // Tests run on several threads of one process: convert one checkpoint at a time.
    static CONVERTING: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _guard = CONVERTING.lock().unwrap_or_else(|p| p.into_inner());
    let src = shared().join("weights/official").join(checkpoint);
    let out_dir = repo().join("target/models");
    std::fs::create_dir_all(&out_dir).expect("create target/models");
    let stem = checkpoint.split('.').next().unwrap_or(checkpoint);
    let dst = out_dir.join(format!("{stem}.safetensors"));
    let script = repo().join("weights-format/convert.py");
    let fresh = dst.exists()
        && std::fs::metadata(&dst).and_then(|m| m.modified()).ok()
            >= std::fs::metadata(&script).and_then(|m| m.modified()).ok();
    if !fresh {
        let tmp = out_dir.join(format!("{stem}.{}.tmp.safetensors", std::process::id()));
        let out = std::process::Command::new("python3")
            .arg(&script)
            .arg(&src)
            .arg("-o")
            .arg(&tmp)
            .output()
            .expect("run python3 weights-format/convert.py (is python3 installed?)");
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
