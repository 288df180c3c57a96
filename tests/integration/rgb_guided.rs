//! The RGB-guided networks (issue 8): ENet, PENet (`weights-format/depthc_models/penet.py`) and NNNet
//! (`reference/nnnet.py`), exported by the generic exporter with seeded random weights, match their
//! float64 PyTorch modules; a PENet checkpoint-shaped state dict converts with `convert.py`
//! without renaming; the converted model reproduces the authors' own PENet_C2 and ENet
//! (`tests/fixtures/penet_authors_*.safetensors`, made by `weights-format/tools/penet_authors_fixture.py`).

use crate::common;

use depthc::inputs::place_named;
use depthc::io::crop::{crop, Crop, Window};
use depthc::testing::{gpu, with_timeout};
use depthc::{Context, Model, Session, Tensor};
use std::path::Path;
use std::sync::Arc;

const ARCHS: [(&str, &[&str]); 3] = [
    ("enet", &["depth", "rgb_depth", "d_depth"]),
    ("penet", &["depth"]),
    ("nnnet", &["depth", "normals"]),
];

/// Runs `model` on `inputs` the way `depthc run` does (the input layer pads the images to the
/// model's `spatial_multiple`, the outputs are cropped back to the frame).
fn run_placed(model: &Arc<Model>, inputs: Vec<(String, Tensor)>) -> depthc::Result<common::Ran> {
    let (placed, p) = place_named(inputs, Crop::None, model.spatial_multiple())?;
    let named: Vec<(&str, &Tensor)> = placed.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let mut session = Session::for_inputs(model, &named)?;
    let mut outs = session.run(&named)?;
    if let Some(p) = p {
        let (h, w) = p.cropped();
        outs = outs
            .into_iter()
            .map(|(n, t)| Ok((n, crop(t, &Window::full(h, w))?)))
            .collect::<depthc::Result<_>>()?;
    }
    Ok(common::Ran::new(&session, outs))
}

/// A whole-network fixture through the input layer: (failures, report lines). With
/// `every_variant`, also every kernel variant the tuner could pick (`common::check_every_variant`).
fn check_placed(
    ctx: &Arc<Context>,
    path: &Path,
    every_variant: bool,
) -> (Vec<String>, Vec<String>) {
    let name = path.file_stem().unwrap().to_string_lossy().to_string();
    let tol = common::fixture_tolerance(path);
    let inputs = common::tensors_with_prefix(path, "fixture.input.");
    let expected = common::tensors_with_prefix(path, "fixture.expected.");
    let load = |ctx: &Arc<Context>| {
        let model = Model::load(ctx, path)?;
        assert_eq!(
            model.spatial_multiple(),
            Some(32),
            "{name}: spatial_multiple"
        );
        Ok(model)
    };
    match load(ctx).and_then(|m| run_placed(&m, inputs.clone())) {
        Err(e) => (vec![format!("{name}: {e}")], vec![]),
        Ok(ran) => {
            let (mut failures, report) =
                common::compare_outputs(&name, &ran.outputs, &expected, tol);
            if every_variant {
                // One frame of the batch (common::first_item).
                let (one_in, one_expected) =
                    (common::first_item(&inputs), common::first_item(&expected));
                failures.extend(common::check_every_variant(
                    &name,
                    &common::first_item(&ran.outputs),
                    load,
                    |m| run_placed(m, one_in.clone()),
                    |label, outs| {
                        let (f, r) = common::compare_outputs(label, outs, &one_expected, tol);
                        eprintln!("{}", r.join("\n"));
                        f
                    },
                ));
            }
            (failures, report)
        }
    }
}

/// `every_variant`: also every kernel variant, at the first of `sizes`.
fn networks_match(sizes: &str, batch: usize, every_variant: bool, timeout_s: u64) {
    let dir = common::tmp_dir(&format!("rgb_guided_{}", sizes.replace(',', "_")));
    let (dir_s, batch_s) = (dir.to_string_lossy().to_string(), batch.to_string());
    let log = common::python(&[
        "weights-format/tools/rgb_guided.py",
        "--fixtures",
        &dir_s,
        "--sizes",
        sizes,
        "--batch",
        &batch_s,
    ]);
    eprintln!("{log}");
    let mut files = Vec::new();
    for (arch, outputs) in ARCHS {
        for (k, s) in sizes.split(',').enumerate() {
            let f = dir.join(format!("{arch}__{s}.safetensors"));
            assert!(f.exists(), "{} missing", f.display());
            let expected = common::tensors_with_prefix(&f, "fixture.expected.");
            for o in outputs {
                assert!(
                    expected.iter().any(|(n, _)| n == o),
                    "{}: no expected '{o}'",
                    f.display()
                );
            }
            // The variant sweep at the first size only (the others are padded to it), on PENet
            // (ENet, its backbone, is all in it) and NNNet.
            files.push((f, every_variant && k == 0 && arch != "enet"));
        }
    }
    let (failures, report) = with_timeout(timeout_s, move || {
        let ctx = gpu();
        let (mut failures, mut report) = (Vec::new(), Vec::new());
        for (p, every_variant) in &files {
            let (f, r) = check_placed(&ctx, p, *every_variant);
            failures.extend(f);
            report.extend(r);
        }
        (failures, report)
    });
    eprintln!("{}", report.join("\n"));
    assert!(
        failures.is_empty(),
        "{} outputs differ from PyTorch (files kept in {}):\n{}",
        failures.len(),
        dir.display(),
        failures.join("\n")
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// ENet, PENet and NNNet, batch 2, at 64×96 and 50×70 (padded to 64×96 by the input layer, the
/// outputs cropped back), against the float64 modules: rel L2 ≤ 1e-5 for every output; PENet and
/// NNNet at 64×96 with every kernel variant the tuner could pick, too (the first frame of the
/// batch; this is the one variant sweep of PENet and ENet, the converted checkpoints' tests
/// below rely on it).
#[test]
fn rgb_guided_networks_match_pytorch() {
    networks_match("64x96,50x70", 2, true, 1800);
}

/// The same at the KITTI size, batch 1:
/// `cargo test --release --test integration -- --ignored rgb_guided::rgb_guided_networks_match_pytorch_full_size --nocapture`
/// (measured 2026-12-16, 221 s: rel L2 ENet 2.5e-7 / 3.8e-7 / 2.2e-7 for depth / rgb_depth /
/// d_depth, PENet 2.8e-7, NNNet 2.0e-7 / 2.6e-7 for depth / normals).
#[test]
#[ignore = "352x1216: minutes of float64 PyTorch and lavapipe"]
fn rgb_guided_networks_match_pytorch_full_size() {
    networks_match("352x1216", 1, false, 3600);
}

/// `convert.py` on a checkpoint shaped like the authors' release (`rgb_guided.py --authors-check`:
/// every key of `weights-format/depthc_models/penet_keys.json` — for PENet the training class's 12
/// extra tensors and the int64 step counters too — holding the weights of the fixture made by
/// running the authors' own module), then the converted model on that fixture's inputs in
/// depthc's conventions (rgb / 255, cy − 11.5): within 1e-5 of the authors' float64 output (the
/// variants are swept on PENet in `rgb_guided_networks_match_pytorch`).
fn reproduces_the_authors_module(arch: &str, outputs: &[&str]) {
    let dir = common::tmp_dir(&format!("authors_{arch}"));
    let d = dir.to_string_lossy().to_string();
    eprintln!(
        "{}",
        common::python(&[
            "weights-format/tools/rgb_guided.py",
            "--authors-check",
            &d,
            "--arch",
            arch
        ])
    );
    let model_path = dir.join("model.safetensors");
    let log = common::python(&[
        "weights-format/tools/convert.py",
        &format!("{d}/checkpoint.pth.tar"),
        "-o",
        &model_path.to_string_lossy(),
    ]);
    eprintln!("{log}");
    assert!(
        log.contains(&format!(": {arch}, ")),
        "convert.py recognised {arch}: {log}"
    );
    if arch == "penet" {
        assert!(
            log.contains("ignoring 12 tensors of the training class (att_12, dimhalf_s2)"),
            "{log}"
        );
    }
    let inputs = depthc::io::tensors::read_safetensors(&dir.join("inputs.safetensors")).unwrap();
    let expected =
        depthc::io::tensors::read_safetensors(&dir.join("expected.safetensors")).unwrap();
    for o in outputs {
        assert!(expected.iter().any(|(n, _)| n == o), "no expected {o}");
    }
    let name = arch.to_string();
    let (failures, report) = with_timeout(1800, move || {
        let ctx = gpu();
        let model = Model::load(&ctx, &model_path).expect("converted model loads");
        assert_eq!(model.spatial_multiple(), Some(32));
        let conv = model.provenance()["input_conventions"].clone();
        assert_eq!(conv["rgb_required"], true, "{conv}");
        assert_eq!(conv["intrinsics_required"], true, "{conv}");
        assert!(
            conv["notes"].as_str().is_some_and(|n| n.contains("11.5")),
            "{conv}"
        );
        let outs = run_placed(&model, inputs.clone()).expect("the converted model runs");
        // The kernel variants are swept on this graph in rgb_guided_networks_match_pytorch
        // (PENet, whose backbone is ENet, with seeded weights): a variant's correctness does not
        // depend on the weights, and each sweep of PENet took about 4 minutes.
        common::compare_outputs(&name, &outs.outputs, &expected, 1e-5)
    });
    eprintln!("{}", report.join("\n"));
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn converted_penet_checkpoint_reproduces_the_authors_penet_c2() {
    reproduces_the_authors_module("penet", &["depth"]);
}

#[test]
fn converted_enet_checkpoint_reproduces_the_authors_enet() {
    reproduces_the_authors_module("enet", &["depth", "rgb_depth", "d_depth"]);
}
