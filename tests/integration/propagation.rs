//! The spatial-propagation refinements (exported by `weights-format/tools/export_propagation.py` from the
//! PyTorch reference modules of `weights-format/depthc_models/refine.py`, random weights) at reduced
//! sizes on the test device, plus what the fixture runner does not check: that each propagation is one
//! node recording one dispatch per iteration inside the single submission of a run, that the CSPN++
//! model refuses sizes its half-resolution stage cannot take, and both CSPN kernels (W % 4 == 0 or not).
//! The CSPN++ model comes in two forms: stage one's half-resolution guidance upsampled by
//! `upsample_nearest` nodes (`cspnpp_refine__b2_*`), or read directly by `cspn` with
//! `guidance_scale: 2` (`cspnpp_refine__half_b2_*`, what export_propagation.py writes now).

use crate::common;

use depthc::testing::{gpu, rel_l2, with_timeout};
use depthc::{Model, Session, Tensor};

fn fixture(name: &str) -> std::path::PathBuf {
    common::repo()
        .join("tests/fixtures")
        .join(format!("{name}.safetensors"))
}

/// Runs a refinement fixture; returns (rel L2 of `depth`, dispatches per node op).
fn run_refinement(name: &str) -> (f64, Vec<(String, usize)>) {
    let ctx = gpu();
    let path = fixture(name);
    let model = Model::load(&ctx, &path).unwrap_or_else(|e| panic!("{name}: {e}"));
    let model = &model;
    let inputs = common::tensors_with_prefix(&path, "fixture.input.");
    let expected = common::tensors_with_prefix(&path, "fixture.expected.");
    let named: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let mut session = Session::for_inputs(model, &named).unwrap();
    let out = session.run(&named).unwrap();
    let (_, got) = out
        .iter()
        .find(|(n, _)| n == "depth")
        .expect("depth output");
    let (_, want) = expected
        .iter()
        .find(|(n, _)| n == "depth")
        .expect("expected depth");
    assert_eq!(got.shape, want.shape);
    assert!(
        got.data.iter().all(|v| v.is_finite()),
        "{name}: non-finite output"
    );
    let e = rel_l2(&got.data, &want.data);
    let nodes = session.step_nodes();
    let per_op: Vec<(String, usize)> = model
        .nodes
        .iter()
        .enumerate()
        .filter(|(_, n)| n.op_name == "cspn" || n.op_name == "nlspn")
        .map(|(i, n)| (n.op_name.clone(), nodes.iter().filter(|&&s| s == i).count()))
        .collect();
    (e, per_op)
}

fn cspn_dispatches(iterations: usize) -> usize {
    if std::env::var("DEPTHC_PROPAGATION_KERNEL").is_ok_and(|v| v == "fused") {
        let f: usize = std::env::var("DEPTHC_PROPAGATION_FUSE")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(2)
            .max(1);
        iterations.div_ceil(f)
    } else {
        iterations
    }
}

#[test]
fn cspnpp_refinement_matches_pytorch() {
    with_timeout(300, || {
        for name in [
            "cspnpp_refine__b2_46x62",
            "cspnpp_refine__b2_30x64",
            "cspnpp_refine__half_b2_46x62",
            "cspnpp_refine__half_b2_30x64",
        ] {
            let (e, per_op) = run_refinement(name);
            eprintln!("{name}: rel L2 {e:.2e}");
            assert!(e <= 1e-5, "{name}: rel L2 {e:.3e} > 1e-5");
            // two cspn nodes (half-resolution stage, full-resolution stage), 6 dispatches each
            // (fewer with the benchmarking knob DEPTHC_PROPAGATION_KERNEL=fused)
            let d = cspn_dispatches(6);
            assert_eq!(
                per_op,
                vec![("cspn".to_string(), d), ("cspn".to_string(), d)],
                "{name}"
            );
        }
    });
}

/// The half-resolution form has no upsampling nodes; its first `cspn` reads the maps at half size.
#[test]
fn cspnpp_half_resolution_form_reads_guidance_at_half_size() {
    let ctx = gpu();
    for (name, upsamples, scale) in [
        ("cspnpp_refine__b2_46x62", 6, None),
        ("cspnpp_refine__half_b2_46x62", 0, Some(2)),
    ] {
        let path = fixture(name);
        let model = Model::load(&ctx, &path).unwrap();
        let count = |op: &str| model.nodes.iter().filter(|n| n.op_name == op).count();
        assert_eq!(count("upsample_nearest"), upsamples, "{name}");
        let bytes = std::fs::read(&path).unwrap();
        let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
        let graph: serde_json::Value =
            serde_json::from_str(&meta.metadata().as_ref().unwrap()["depthc.graph"]).unwrap();
        let first_cspn = graph["nodes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|n| n["op"] == "cspn")
            .expect("a cspn node");
        assert_eq!(
            first_cspn["attrs"]["guidance_scale"].as_u64(),
            scale,
            "{name}: stage one's guidance_scale"
        );
    }
}

#[test]
fn nlspn_refinement_matches_pytorch() {
    with_timeout(300, || {
        for name in ["nlspn_refine__b2_45x61", "nlspn_refine__b2_30x64"] {
            let (e, per_op) = run_refinement(name);
            eprintln!("{name}: rel L2 {e:.2e}");
            assert!(e <= 1e-5, "{name}: rel L2 {e:.3e} > 1e-5");
            assert_eq!(per_op, vec![("nlspn".to_string(), 18)], "{name}");
        }
    });
}

#[test]
fn cspnpp_refinement_rejects_odd_sizes() {
    let ctx = gpu();
    let model = Model::load(&ctx, &fixture("cspnpp_refine__b2_46x62")).unwrap();
    let shapes = model.input_shapes_for(1, 45, 61).unwrap();
    let e = match Session::new(&model, &shapes) {
        Ok(_) => panic!("a 45x61 session of the CSPN++ model was accepted"),
        Err(e) => e.to_string(),
    };
    // names the input, the rule and the size refused
    for needle in ["'sparse_depth'", "multiples of 2", "45x61"] {
        assert!(e.contains(needle), "{e:?} lacks {needle:?}");
    }
}

/// The refinements at the full KITTI size 352×1216 (files from
/// `python3 weights-format/tools/make_propagation_fixtures.py --full-size DIR`, too large for the repository):
/// `DEPTHC_PROPAGATION_FULL=DIR cargo test --release --test integration -- --ignored propagation::`.
#[test]
#[ignore = "needs 352x1216 files made outside the repository (DEPTHC_PROPAGATION_FULL=DIR), minutes on lavapipe"]
fn full_size_refinements_match_pytorch() {
    let dir = std::path::PathBuf::from(
        std::env::var("DEPTHC_PROPAGATION_FULL").expect("set DEPTHC_PROPAGATION_FULL"),
    );
    with_timeout(600, move || {
        let ctx = gpu();
        for name in ["cspnpp_refine__352x1216", "nlspn_refine__352x1216"] {
            let path = dir.join(format!("{name}.safetensors"));
            let model = Model::load(&ctx, &path).unwrap_or_else(|e| panic!("{name}: {e}"));
            let inputs = common::tensors_with_prefix(&path, "fixture.input.");
            let expected = common::tensors_with_prefix(&path, "fixture.expected.");
            let named: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
            let out = Session::for_inputs(&model, &named)
                .unwrap()
                .run(&named)
                .unwrap();
            let e = rel_l2(&out[0].1.data, &expected[0].1.data);
            eprintln!("{name}: rel L2 {e:.2e}");
            assert!(e <= 1e-5, "{name}: rel L2 {e:.3e} > 1e-5");
        }
    });
}
