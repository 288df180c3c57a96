//! M²G-Net (issue 10; `weights-format/depthc_models/m2g.py`), exported by the generic exporter with
//! seeded random weights, matches its float64 PyTorch module: relative L2 ≤ 1e-5 for `xyz` and
//! `intensity` over the dynamic-mask pixels (where the network predicts; elsewhere the output is
//! the input, compared exactly).

use crate::common;

use depthc::testing::gpu;
use depthc::{Context, Model, Tensor};
use std::path::Path;
use std::sync::Arc;

fn rel_l2(got: &[f64], want: &[f64]) -> f64 {
    let num: f64 = got.iter().zip(want).map(|(a, b)| (a - b) * (a - b)).sum();
    let den: f64 = want.iter().map(|b| b * b).sum();
    (num / den.max(1e-300)).sqrt()
}

/// Runs one fixture, then again with every kernel variant the tuner could pick
/// (`common::check_every_variant`); returns the failures, printing the figures.
fn check(path: &Path) -> Vec<String> {
    let name = path.file_stem().unwrap().to_string_lossy().to_string();
    let tol = common::fixture_tolerance(path);
    let inputs = common::tensors_with_prefix(path, "fixture.input.");
    let expected = common::tensors_with_prefix(path, "fixture.expected.");
    let get = |list: &[(String, Tensor)], n: &str| {
        list.iter().find(|(k, _)| k == n).map(|(_, t)| t.clone())
    };
    let (scan, mask) = (
        get(&inputs, "range_image").unwrap(),
        get(&inputs, "dynamic_mask").unwrap(),
    );
    let named: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let load = |ctx: &Arc<Context>| Model::load(ctx, path);
    let run = |model: &Arc<Model>| common::run_session(model, &named);
    let outputs = run(&load(&gpu()).unwrap()).unwrap().outputs;
    let mut failures = check_outputs(&name, &outputs, &expected, &scan, &mask, tol);
    // The sweep on the first frame of the batch (common::first_item).
    let one = |list: &[(String, Tensor)]| common::first_item(list);
    let (one_inputs, one_expected) = (one(&inputs), one(&expected));
    let one_named: Vec<(&str, &Tensor)> = one_inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let (one_scan, one_mask) = (
        get(&one_inputs, "range_image").unwrap(),
        get(&one_inputs, "dynamic_mask").unwrap(),
    );
    failures.extend(common::check_every_variant(
        &name,
        &one(&outputs),
        load,
        |model| common::run_session(model, &one_named),
        |name, outputs| check_outputs(name, outputs, &one_expected, &one_scan, &one_mask, tol),
    ));
    failures
}

/// `outputs` against `expected` under the dynamic mask, and equal to the scan outside it.
fn check_outputs(
    name: &str,
    outputs: &[(String, Tensor)],
    expected: &[(String, Tensor)],
    scan: &Tensor,
    mask: &Tensor,
    tol: f64,
) -> Vec<String> {
    let get = |list: &[(String, Tensor)], n: &str| {
        list.iter().find(|(k, _)| k == n).map(|(_, t)| t.clone())
    };
    let [n, _, h, w] = [scan.shape[0], scan.shape[1], scan.shape[2], scan.shape[3]];
    let plane = h * w;
    let mut failures = Vec::new();
    for (out, first_channel) in [("xyz", 1), ("intensity", 4)] {
        let got = get(outputs, out).unwrap();
        let want = get(expected, out).unwrap();
        assert_eq!(got.shape, want.shape, "{name}/{out}");
        let c = got.shape[1];
        let (mut g_in, mut w_in, mut passed, mut outside) =
            (Vec::new(), Vec::new(), 0usize, 0usize);
        for b in 0..n {
            for ch in 0..c {
                for p in 0..plane {
                    let k = (b * c + ch) * plane + p;
                    if mask.data[b * plane + p] > 0.5 {
                        g_in.push(got.data[k] as f64);
                        w_in.push(want.data[k] as f64);
                    } else {
                        outside += 1;
                        let input = scan.data[(b * 6 + first_channel + ch) * plane + p];
                        // Equal as numbers: an empty pixel's -0.0 (the synthetic scan's x·0 of a
                        // negative x) comes back as x·1 + p·0 = +0.0. `depthc complete` copies
                        // the scan's own values outside the mask, bit for bit.
                        passed += usize::from(got.data[k] == input);
                    }
                }
            }
        }
        let e = rel_l2(&g_in, &w_in);
        let all = rel_l2(
            &got.data.iter().map(|&v| v as f64).collect::<Vec<_>>(),
            &want.data.iter().map(|&v| v as f64).collect::<Vec<_>>(),
        );
        // Random weights can saturate the output clamps; the comparison means something only
        // where the prediction varies.
        let distinct = {
            let mut v: Vec<u32> = g_in.iter().map(|&x| (x as f32).to_bits()).collect();
            v.sort_unstable();
            v.dedup();
            v.len()
        };
        eprintln!(
            "{name}/{out}: rel L2 {e:.2e} over the {} masked values ({distinct} distinct), {all:.2e} over all; {passed}/{outside} outside the mask equal to the input (tol {tol:.0e})",
            g_in.len()
        );
        if !(e <= tol) {
            failures.push(format!(
                "{name}/{out}: rel L2 {e:.3e} under the mask > {tol:.0e}"
            ));
        }
        if passed != outside {
            failures.push(format!(
                "{name}/{out}: {} values outside the mask differ from the input",
                outside - passed
            ));
        }
        if distinct < g_in.len() / 4 {
            failures.push(format!(
                "{name}/{out}: only {distinct} distinct predicted values of {}: saturated",
                g_in.len()
            ));
        }
    }
    failures
}

fn network_matches(size: &str, batch: usize, timeout_s: u64) {
    common::network_fixture_matches(
        "weights-format/tools/m2g.py",
        "m2g",
        size,
        batch,
        timeout_s,
        |path| check(path),
    );
}

#[test]
fn m2g_net_matches_pytorch_64x512_batch_2() {
    network_matches("64x512", 2, 1800);
}

/// The sensor's full width: `cargo test --test integration -- --ignored m2g::` (writes the figures).
#[test]
#[ignore = "64x2048: minutes of float64 PyTorch and lavapipe; run with --ignored"]
fn m2g_net_matches_pytorch_64x2048() {
    network_matches("64x2048", 1, 1800);
}
