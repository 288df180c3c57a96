//! Every fixture in `tests/fixtures/` (made by `weights-format/make_fixtures.py` from the
//! PyTorch reference) is a model file plus `fixture.input.*` and `fixture.expected.*`
//! tensors: load it, run it on the device, compare with the declared tolerance.

mod common;

use depthc::testing::{gpu, rel_l2, with_timeout};
use depthc::{Model, Session, Tensor};
use std::collections::BTreeSet;

fn fixture_files() -> Vec<std::path::PathBuf> {
    let dir = common::repo().join("tests/fixtures");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .expect("tests/fixtures exists")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "safetensors"))
        .collect();
    files.sort();
    files
}

fn tolerance(path: &std::path::Path) -> f64 {
    let bytes = std::fs::read(path).expect("read fixture");
    let (_, meta) = safetensors::SafeTensors::read_metadata(&bytes).expect("fixture header");
    let text = meta
        .metadata()
        .as_ref()
        .and_then(|m| m.get("depthc.fixture"))
        .cloned()
        .expect("fixture has depthc.fixture metadata");
    let v: serde_json::Value = serde_json::from_str(&text).expect("fixture metadata is JSON");
    v["tolerance_rel_l2"].as_f64().expect("tolerance_rel_l2")
}

#[test]
fn every_fixture_matches_pytorch_reference() {
    with_timeout(600, || {
        let ctx = gpu();
        let files = fixture_files();
        assert!(
            files.len() >= 20,
            "expected the fixture set, found {} files",
            files.len()
        );
        let mut failures = Vec::new();
        for path in &files {
            let name = path
                .file_stem()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_default();
            let tol = tolerance(path);
            let inputs = common::tensors_with_prefix(path, "fixture.input.");
            let expected = common::tensors_with_prefix(path, "fixture.expected.");
            let result = (|| -> depthc::Result<Vec<(String, Tensor)>> {
                let model = Model::load(&ctx, path)?;
                let named: Vec<(&str, &Tensor)> =
                    inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
                let mut session = Session::for_inputs(&model, &named)?;
                session.run(&named)
            })();
            match result {
                Err(e) => failures.push(format!("{name}: {e}")),
                Ok(outputs) => {
                    assert!(!expected.is_empty(), "{name}: no expected outputs");
                    for (out_name, want) in &expected {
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
                        eprintln!("{name}/{out_name}: rel L2 {e:.2e} (tol {tol:.0e})");
                        if !(e <= tol) || !finite {
                            failures.push(format!(
                                "{name}/{out_name}: rel L2 {e:.3e} > {tol:.0e} (finite: {finite})"
                            ));
                        }
                    }
                }
            }
        }
        assert!(
            failures.is_empty(),
            "{} of {} fixtures failed:\n{}",
            failures.len(),
            files.len(),
            failures.join("\n")
        );
    });
}

/// A fixture set that silently lost an op would still pass the test above; this one fails.
#[test]
fn fixtures_cover_every_registered_op() {
    let covered: BTreeSet<String> = fixture_files()
        .iter()
        .filter_map(|p| {
            let g = depthc::io::model::read_graph(p).ok()?;
            Some(g.nodes.into_iter().map(|n| n.op).collect::<Vec<_>>())
        })
        .flatten()
        .collect();
    let missing: Vec<&str> = depthc::ops::REGISTRY
        .iter()
        .map(|(n, _)| *n)
        .filter(|n| !covered.contains(*n))
        .collect();
    assert!(
        missing.is_empty(),
        "ops without a PyTorch fixture: {missing:?}"
    );
}
