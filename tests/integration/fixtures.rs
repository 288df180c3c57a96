//! Every fixture in `tests/fixtures/` (made by `weights-format/tools/make_fixtures.py` from the
//! PyTorch reference) is a model file plus `fixture.input.*` and `fixture.expected.*`
//! tensors: load it, run it on the device, compare with the declared tolerance.

use crate::common;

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

/// Writes a safetensors file holding only `depthc.fixture` metadata with this tolerance.
fn fixture_declaring(dir: &std::path::Path, stem: &str, tol: f64) -> std::path::PathBuf {
    let meta = serde_json::json!({
        "depthc.fixture": serde_json::json!({"tolerance_rel_l2": tol, "description": "test"})
            .to_string()
    });
    let header = serde_json::json!({ "__metadata__": meta }).to_string();
    let mut bytes = (header.len() as u64).to_le_bytes().to_vec();
    bytes.extend(header.as_bytes());
    let path = dir.join(format!("{stem}.safetensors"));
    std::fs::write(&path, bytes).unwrap();
    path
}

/// A fixture cannot loosen its own test: a declared tolerance above 1e-5 fails (naming the file)
/// unless the file is on the commented allow-list; the fixture set itself stays within the cap.
#[test]
fn fixture_tolerances_are_capped() {
    let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("fixture-tolerance-cap");
    std::fs::create_dir_all(&dir).unwrap();
    let strict = fixture_declaring(&dir, "strict", 1e-6);
    assert_eq!(common::checked_fixture_tolerance(&strict), Ok(1e-6));
    let at_cap = fixture_declaring(&dir, "at_cap", 1e-5);
    assert_eq!(common::checked_fixture_tolerance(&at_cap), Ok(1e-5));
    for (stem, tol) in [("loose", 1e-3), ("negative", -1.0)] {
        let path = fixture_declaring(&dir, stem, tol);
        let e = common::checked_fixture_tolerance(&path)
            .expect_err(&format!("{stem}: tolerance {tol} accepted"));
        assert!(
            e.contains(&format!("{stem}.safetensors")) && e.contains("cap"),
            "{e}"
        );
        // and check_fixture reports it as a failure of that file rather than comparing loosely
        let failures = common::check_fixture(&gpu(), &path);
        assert!(
            failures.len() == 1 && failures[0].contains(&format!("{stem}.safetensors")),
            "{failures:?}"
        );
    }
    for (name, tol, why) in common::LOOSE_FIXTURES {
        assert!(
            *tol > common::FIXTURE_TOLERANCE_CAP && !why.trim().is_empty(),
            "LOOSE_FIXTURES entry {name}: needs a tolerance above the cap and a reason"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
