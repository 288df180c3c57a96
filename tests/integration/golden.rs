//! The official checkpoints, converted by `weights-format/tools/convert.py`, reproduce the outputs
//! of the original PyTorch implementations stored in `../shared/golden/official/`.

use crate::common;

use depthc::io::crop::Crop;
use depthc::io::depth::{read_depth_png, KITTI_DEPTH_SCALE};
use depthc::testing::{gpu, with_timeout};
use depthc::{Context, Model, Session, Tensor};
use std::path::Path;
use std::sync::Arc;

/// The acceptance bounds: depth within 2 mm max and 2e-5 m mean, confidences within 1e-4.
const PRED_MAX_M: f64 = 2e-3;
const PRED_MEAN_M: f64 = 2e-5;
const CONF_MAX: f64 = 1e-4;

/// The golden file of `model` on `frame`, relative to `../shared`.
fn golden(model: &str, frame: &str) -> String {
    format!("golden/official/{model}__{frame}.safetensors")
}

/// The golden's tensors each model output is compared with: (our output, the golden's tensor, max
/// and mean tolerance). `pred` is required (a golden without it would check nothing); the
/// confidences are compared where the golden has them (the unguided model's lacks `input_conf`).
fn expected_of(
    path: &Path,
    golden: &[(String, Tensor)],
) -> Result<Vec<(&'static str, Tensor, f64, f64)>, String> {
    let pairs: &[(&str, &str, bool, f64, f64)] = &[
        ("depth", "pred", true, PRED_MAX_M, PRED_MEAN_M),
        ("confidence", "pred_conf", false, CONF_MAX, CONF_MAX),
        ("input_confidence", "input_conf", false, CONF_MAX, CONF_MAX),
    ];
    let mut out = Vec::new();
    for &(ours, theirs, required, max_tol, mean_tol) in pairs {
        match golden.iter().find(|(k, _)| k == theirs) {
            Some((_, t)) => out.push((ours, t.clone(), max_tol, mean_tol)),
            None if required => {
                return Err(format!(
                    "{}: golden has no '{theirs}' tensor (has: {:?})",
                    path.display(),
                    golden.iter().map(|(k, _)| k.as_str()).collect::<Vec<_>>()
                ))
            }
            None => {}
        }
    }
    Ok(out)
}

fn check_model(checkpoint: &str, prefix: &str, frames: &[&str]) {
    check_model_on(&gpu(), checkpoint, prefix, frames, None);
}

/// [`check_model`] on `ctx`; with `variant`, also fails unless some node ran that kernel variant
/// (the context forces it).
fn check_model_on(
    ctx: &Arc<Context>,
    checkpoint: &str,
    prefix: &str,
    frames: &[&str],
    variant: Option<&str>,
) {
    let weights = format!("weights/official/{checkpoint}");
    let goldens: Vec<String> = frames.iter().map(|f| golden(prefix, f)).collect();
    let needs: Vec<&str> = std::iter::once(weights.as_str())
        .chain(goldens.iter().map(String::as_str))
        .collect();
    let Some(shared) = common::shared_or_skip(&needs) else {
        return;
    };
    let model_path = common::converted_model(&shared, checkpoint);
    let model = Model::load(ctx, &model_path).unwrap_or_else(|e| panic!("{checkpoint}: {e}"));
    let mut failures = Vec::new();
    for frame in frames {
        let path = shared.join(golden(prefix, frame));
        let g = common::tensors_with_prefix(&path, "");
        let get = |n: &str| g.iter().find(|(k, _)| k == n).map(|(_, t)| t.clone());
        let input = get("sparse_depth")
            .unwrap_or_else(|| panic!("{}: golden has no 'sparse_depth'", path.display()));
        let expected = match expected_of(&path, &g) {
            Ok(e) => e,
            Err(e) => {
                failures.push(e);
                continue;
            }
        };
        let mut session = Session::for_inputs(&model, &[("sparse_depth", &input)]).unwrap();
        if let Some(v) = variant {
            assert!(
                session.variants().iter().any(|(_, ran)| *ran == v),
                "{prefix} {frame}: no node ran the forced variant {v}"
            );
        }
        let out = session
            .run(&[("sparse_depth", &input)])
            .unwrap_or_else(|e| panic!("{prefix} {frame}: {e}"));
        for (_, t) in &out {
            assert!(
                t.data.iter().all(|v| v.is_finite()),
                "{prefix} {frame}: non-finite output"
            );
        }
        let out_of = |n: &str| {
            out.iter()
                .find(|(k, _)| k == n)
                .map(|(_, t)| t.clone())
                .unwrap_or_else(|| panic!("model has no output '{n}'"))
        };
        for (ours, want, max_tol, mean_tol) in expected {
            let got = out_of(ours);
            assert_eq!(got.shape, want.shape, "{prefix} {frame} {ours}");
            let (mean, max) = common::abs_diff(&got.data, &want.data);
            eprintln!("{prefix} {frame} {ours}: max |diff| {max:.3e}, mean {mean:.3e}");
            if max > max_tol || mean > mean_tol {
                failures.push(format!("{prefix} {frame} {ours}: max {max:.3e} (tol {max_tol:.0e}), mean {mean:.3e} (tol {mean_tol:.0e})"));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

/// A golden that lost its `pred` is a failure naming the file, not a frame silently skipped.
#[test]
fn a_golden_without_pred_fails_naming_the_file() {
    let path = Path::new("golden/official/model__K9.safetensors");
    let t = Tensor::zeros(vec![1, 1, 2, 2]);
    let without: Vec<(String, Tensor)> = ["sparse_depth", "pred_conf"]
        .iter()
        .map(|n| (n.to_string(), t.clone()))
        .collect();
    let e = expected_of(path, &without).expect_err("a golden without pred was accepted");
    assert!(
        e.contains("model__K9.safetensors") && e.contains("'pred'"),
        "{e}"
    );
    // with pred, the confidences are compared only where present
    let mut with = without;
    with.push(("pred".into(), t));
    let names: Vec<&str> = expected_of(path, &with)
        .unwrap()
        .iter()
        .map(|(ours, ..)| *ours)
        .collect();
    assert_eq!(names, ["depth", "confidence"]);
}

#[test]
fn ncnn_unguided_kitti_matches_original() {
    with_timeout(900, || {
        check_model(
            "ncnn_unguided_kitti_ep3.state_dict.safetensors",
            "ncnn_unguided_kitti",
            &["K1", "K3"],
        )
    });
}

#[test]
fn ncnn_conf_l1_kitti_matches_original() {
    with_timeout(900, || {
        check_model(
            "ncnn_conf_l1_kitti.state_dict.safetensors",
            "ncnn_conf_l1_kitti",
            &["K1", "K3"],
        )
    });
}

#[test]
fn ncnn_conf_l2_kitti_matches_original() {
    with_timeout(900, || {
        check_model(
            "ncnn_conf_l2_kitti.state_dict.safetensors",
            "ncnn_conf_l2_kitti",
            &["K1", "K3"],
        )
    });
}

#[test]
fn ncnn_conf_l1_nyu_matches_original() {
    with_timeout(900, || {
        check_model(
            "ncnn_conf_l1_nyu.state_dict.safetensors",
            "ncnn_conf_l1_nyu",
            &["N1", "N2", "N3"],
        )
    });
}

/// Every kernel variant the tuner can pick for `checkpoint` at its golden size (listed on
/// `list_frame`), forced in turn, keeps `frames` within the golden bounds (the default variant is
/// the plain test). NCNN unguided has no `conv2d`, so nothing to force.
fn check_every_variant(checkpoint: &str, prefix: &str, list_frame: &str, frames: &[&str]) {
    let weights = format!("weights/official/{checkpoint}");
    let input = golden(prefix, list_frame);
    let Some(shared) = common::shared_or_skip(&[&weights, &input]) else {
        return;
    };
    let g = common::tensors_with_prefix(&shared.join(&input), "");
    let x = &g
        .iter()
        .find(|(k, _)| k == "sparse_depth")
        .expect("sparse_depth")
        .1;
    // Forcing the default variant uploads the weight layouts every variant needs.
    let names = {
        let lister = common::forcing("o8p8r2");
        let model = Model::load(&lister, &common::converted_model(&shared, checkpoint)).unwrap();
        let session = Session::for_inputs(&model, &[("sparse_depth", x)]).unwrap();
        let mut names: Vec<String> = Vec::new();
        for (_, offered) in session.variant_options() {
            for v in offered.into_iter().skip(1) {
                if !names.contains(&v) {
                    names.push(v);
                }
            }
        }
        names
    };
    assert!(
        names.len() >= 3,
        "{prefix}: too few variants offered: {names:?}"
    );
    for v in &names {
        eprintln!("{prefix} variant {v}:");
        check_model_on(&common::forcing(v), checkpoint, prefix, frames, Some(v));
    }
}

#[test]
fn ncnn_conf_l1_kitti_matches_original_with_every_kernel_variant() {
    with_timeout(1800, || {
        check_every_variant(
            "ncnn_conf_l1_kitti.state_dict.safetensors",
            "ncnn_conf_l1_kitti",
            "K1",
            &["K1", "K3"],
        )
    });
}

#[test]
fn ncnn_conf_l2_kitti_matches_original_with_every_kernel_variant() {
    with_timeout(1800, || {
        check_every_variant(
            "ncnn_conf_l2_kitti.state_dict.safetensors",
            "ncnn_conf_l2_kitti",
            "K3",
            &["K3"],
        )
    });
}

#[test]
fn ncnn_conf_l1_nyu_matches_original_with_every_kernel_variant() {
    with_timeout(1800, || {
        check_every_variant(
            "ncnn_conf_l1_nyu.state_dict.safetensors",
            "ncnn_conf_l1_nyu",
            "N1",
            &["N1"],
        )
    });
}

/// `depthc run` end to end: the CLI on the golden K1 input, scored against the KITTI ground
/// truth (same crop), lands within 0.5 mm of the original's MAE of 179.8 mm.
#[test]
fn cli_run_ncnn_conf_l1_kitti_mae_matches_original() {
    with_timeout(900, || {
        let checkpoint = "ncnn_conf_l1_kitti.state_dict.safetensors";
        let input = golden("ncnn_conf_l1_kitti", "K1");
        let gt_png = "data/kitti/groundtruth/K1.png";
        let weights = format!("weights/official/{checkpoint}");
        let Some(shared) = common::shared_or_skip(&[&weights, &input, gt_png]) else {
            return;
        };
        let model = common::converted_model(&shared, checkpoint);
        let input = shared.join(input);
        let out =
            std::env::temp_dir().join(format!("depthc-golden-{}.safetensors", std::process::id()));
        let status = std::process::Command::new(env!("CARGO_BIN_EXE_depthc"))
            .args(["run", model.to_str().unwrap(), "--input"])
            .arg(format!("sparse_depth={}", input.display()))
            .arg("-o")
            .arg(&out)
            .output()
            .expect("run depthc");
        let stdout = String::from_utf8_lossy(&status.stdout);
        assert!(
            status.status.success(),
            "depthc run failed: {}\n{}",
            stdout,
            String::from_utf8_lossy(&status.stderr)
        );
        assert!(
            stdout.contains("run") && stdout.contains("ms"),
            "prints wall time: {stdout}"
        );
        let depth = depthc::io::tensors::read_tensor(&out, "depth").unwrap();
        let _ = std::fs::remove_file(&out);
        let gt = read_depth_png(&shared.join(gt_png), KITTI_DEPTH_SCALE).unwrap();
        let (gt, _): (Tensor, _) = Crop::Kitti.apply(gt).unwrap();
        let (mut sum, mut n) = (0f64, 0usize);
        for (&p, &g) in depth.data.iter().zip(&gt.data) {
            if g > 0.0 {
                sum += (p as f64 - g as f64).abs();
                n += 1;
            }
        }
        let mae_mm = sum / n as f64 * 1000.0;
        eprintln!("NCNN-conf L1 KITTI on K1 via depthc run: MAE {mae_mm:.2} mm over {n} pixels (original 179.8)");
        assert!(
            (mae_mm - 179.8).abs() <= 0.5,
            "MAE {mae_mm:.2} mm, original 179.8 mm"
        );
    });
}
