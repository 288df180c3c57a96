//! Every fixture in `tests/fixtures/` (made by `weights-format/make_fixtures.py` from the
//! PyTorch reference) is a model file plus `fixture.input.*` and `fixture.expected.*`
//! tensors: load it, run it on the device, compare with the declared tolerance.

mod common;

use depthc::testing::{gpu, with_timeout};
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
            failures.extend(common::check_fixture(&ctx, path));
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
