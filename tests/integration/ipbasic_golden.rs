//! The IP-Basic built-ins reproduce the outputs of the original OpenCV implementation stored in
//! `../shared/golden/official/ipbasic_*`: at least 99 % of the pixels within 1 cm, and MAE / RMSE
//! against the KITTI ground truth within 1 % of the original's. As a regression guard, no pixel
//! may differ by more than 1 mm (measured: 0 for the Gaussian variant, which is bit-exact, and
//! about 0.05 mm for the bilateral ones, where OpenCV interpolates its range-weight table).

use crate::common;

use depthc::io::crop::Crop;
use depthc::io::depth::{read_depth_png, KITTI_DEPTH_SCALE};
use depthc::io::tensors::read_safetensors;
use depthc::testing::{gpu, with_timeout};
use depthc::{Session, Tensor};

const WITHIN_M: f64 = 0.01;
const MIN_FRACTION_WITHIN: f64 = 0.99;
const METRIC_REL_TOL: f64 = 0.01;
const MAX_DIFF_M: f64 = 1e-3;

/// MAE and RMSE in mm over the pixels with ground truth.
fn scores(pred: &[f32], gt: &[f32]) -> (f64, f64) {
    let (mut abs, mut sq, mut n) = (0f64, 0f64, 0usize);
    for (&p, &g) in pred.iter().zip(gt) {
        if g > 0.0 {
            let e = p as f64 - g as f64;
            abs += e.abs();
            sq += e * e;
            n += 1;
        }
    }
    (abs / n as f64 * 1e3, (sq / n as f64).sqrt() * 1e3)
}

fn check_builtin(builtin: &str, golden_prefix: &str) {
    let goldens = ["K1", "K3"].map(|f| format!("golden/official/{golden_prefix}__{f}.safetensors"));
    let gts = ["K1", "K3"].map(|f| format!("data/kitti/groundtruth/{f}.png"));
    let needs: Vec<&str> = goldens.iter().chain(&gts).map(String::as_str).collect();
    let Some(shared) = common::shared_or_skip(&needs) else {
        return;
    };
    let ctx = gpu();
    let model = depthc::models::resolve(&ctx, builtin).unwrap_or_else(|e| panic!("{builtin}: {e}"));
    let mut failures = Vec::new();
    for frame in ["K1", "K3"] {
        let path = shared.join(format!(
            "golden/official/{golden_prefix}__{frame}.safetensors"
        ));
        let g = read_safetensors(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let get = |n: &str| {
            g.iter()
                .find(|(k, _)| k == n)
                .map(|(_, t)| t.clone())
                .unwrap_or_else(|| panic!("{} has no '{n}'", path.display()))
        };
        let (input, want) = (get("sparse_depth"), get("pred"));
        let mut session = Session::for_inputs(&model, &[("sparse_depth", &input)]).unwrap();
        let out = session
            .run(&[("sparse_depth", &input)])
            .unwrap_or_else(|e| panic!("{builtin} {frame}: {e}"));
        let got = &out
            .iter()
            .find(|(n, _)| n == "depth")
            .expect("output 'depth'")
            .1;
        assert_eq!(got.shape, want.shape, "{builtin} {frame}: shape");
        assert!(
            got.data.iter().all(|v| v.is_finite()),
            "{builtin} {frame}: non-finite output"
        );

        let diffs: Vec<f64> = got
            .data
            .iter()
            .zip(&want.data)
            .map(|(&a, &b)| (a as f64 - b as f64).abs())
            .collect();
        let within = diffs.iter().filter(|&&d| d <= WITHIN_M).count() as f64 / diffs.len() as f64;
        let max = diffs.iter().cloned().fold(0.0, f64::max);
        let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;

        let gt = read_depth_png(
            &shared.join(format!("data/kitti/groundtruth/{frame}.png")),
            KITTI_DEPTH_SCALE,
        )
        .unwrap();
        let (gt, _): (Tensor, _) = Crop::Kitti.apply(gt).unwrap();
        let (mae, rmse) = scores(&got.data, &gt.data);
        let (mae0, rmse0) = scores(&want.data, &gt.data);
        eprintln!(
            "{builtin} {frame}: {:.4}% of pixels within 1 cm of the original (max |diff| {max:.3e} m, mean {mean:.3e} m); \
             vs ground truth: MAE {mae:.2} mm (original {mae0:.2}), RMSE {rmse:.2} mm (original {rmse0:.2})",
            within * 100.0
        );
        if max > MAX_DIFF_M {
            failures.push(format!(
                "{builtin} {frame}: max |diff| {max:.3e} m > {MAX_DIFF_M:.0e} m"
            ));
        }
        if within < MIN_FRACTION_WITHIN {
            failures.push(format!(
                "{builtin} {frame}: only {:.3}% of pixels within 1 cm",
                within * 100.0
            ));
        }
        for (what, ours, theirs) in [("MAE", mae, mae0), ("RMSE", rmse, rmse0)] {
            if (ours - theirs).abs() > METRIC_REL_TOL * theirs {
                failures.push(format!("{builtin} {frame}: {what} {ours:.2} mm vs original {theirs:.2} mm (more than 1% apart)"));
            }
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn ipbasic_fast_matches_original() {
    with_timeout(600, || {
        check_builtin("ipbasic-fast", "ipbasic_fast_bilateral")
    });
}

#[test]
fn ipbasic_gaussian_extrapolate_matches_original() {
    with_timeout(600, || {
        check_builtin(
            "ipbasic-gaussian-extrapolate",
            "ipbasic_fast_gaussian_extrapolate",
        )
    });
}

#[test]
fn ipbasic_multiscale_matches_original() {
    with_timeout(600, || {
        check_builtin("ipbasic-multiscale", "ipbasic_multiscale_bilateral")
    });
}

/// The default of `depthc complete` is a built-in, and every built-in loads and runs on an
/// awkward size with batch 2.
#[test]
fn builtins_load_and_run_on_odd_sizes() {
    with_timeout(600, || {
        let ctx = gpu();
        assert!(
            depthc::models::BUILTINS
                .iter()
                .any(|(n, _)| *n == depthc::models::DEFAULT_MODEL),
            "default model is not a built-in"
        );
        let mut rng = depthc::testing::Rng::new(7);
        let input =
            Tensor::new(vec![2, 1, 37, 53], rng.sparse(2 * 37 * 53, 0.05, 1.0, 80.0)).unwrap();
        for (name, _) in depthc::models::BUILTINS {
            let model =
                depthc::models::resolve(&ctx, name).unwrap_or_else(|e| panic!("{name}: {e}"));
            let mut session = Session::for_inputs(&model, &[("sparse_depth", &input)]).unwrap();
            let out = session
                .run(&[("sparse_depth", &input)])
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            let depth = &out
                .iter()
                .find(|(n, _)| n == "depth")
                .unwrap_or_else(|| panic!("{name}: no output 'depth'"))
                .1;
            assert_eq!(depth.shape, input.shape, "{name}");
            assert!(
                depth.data.iter().all(|v| v.is_finite() && *v >= 0.0),
                "{name}: non-finite or negative depth"
            );
        }
    });
}
