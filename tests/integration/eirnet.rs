//! EIR-Net (issue 9, `weights-format/depthc_models/eirnet.py`): every configuration exported by the
//! generic exporter matches the float64 PyTorch module; the model initialised from the official
//! NCNN-conf KITTI L1 checkpoint carries its tensors bit for bit and completes a KITTI frame.
//! The per-op parity of the re-aggregation is in `tests/fixtures/reaggregation__*` (every fixture
//! runs in `tests/integration/fixtures.rs`; made by `weights-format/tools/eirnet.py --op-fixtures tests/fixtures`).

use crate::common;

use depthc::inputs::Placement;
use depthc::io::crop::{crop, pad_bottom_right, Crop, Window};
use depthc::testing::{gpu, with_timeout};
use depthc::{Context, Model, Session, Tensor};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// The configurations of `reference.eirnet.CONFIGS`.
const CONFIGS: [&str; 8] = [
    "final",
    "reagg_none",
    "reagg_as",
    "reagg_tc",
    "dpf_none",
    "dpf1",
    "no_folding",
    "baseline",
];

/// Runs a whole-network fixture the way `depthc complete` / `run` do: the input zero-padded at the
/// bottom/right to the model's `spatial_multiple`, the outputs cropped back; compares every
/// expected output. Returns the failures and the worst relative L2 error per output name.
/// With `every_variant`, also every kernel variant the tuner could pick
/// (`common::check_every_variant`).
fn check_padded(
    ctx: &Arc<Context>,
    path: &Path,
    every_variant: bool,
) -> (Vec<String>, Vec<String>) {
    let name = path.file_stem().unwrap().to_string_lossy().to_string();
    let tol = common::fixture_tolerance(path);
    let inputs = common::tensors_with_prefix(path, "fixture.input.");
    let expected = common::tensors_with_prefix(path, "fixture.expected.");
    let mut failures = Vec::new();
    let mut report = Vec::new();
    let load = |ctx: &Arc<Context>| -> depthc::Result<Arc<Model>> {
        let model = Model::load(ctx, path)?;
        assert_eq!(
            model.spatial_multiple(),
            Some(8),
            "{name}: spatial_multiple"
        );
        Ok(model)
    };
    let run_on = |model: &Arc<Model>, inputs: &[(String, Tensor)]| -> depthc::Result<common::Ran> {
        let (_, x) = &inputs[0];
        let (h, w) = (x.shape[2], x.shape[3]);
        let p = Placement::new(h, w, Crop::None, model.spatial_multiple())?;
        let padded = pad_bottom_right(x.clone(), p.padded.0, p.padded.1, 0.0)?;
        let named = [("sparse_depth", &padded)];
        let mut session = Session::for_inputs(model, &named)?;
        let outs = session.run(&named)?;
        let outs = outs
            .into_iter()
            .map(|(n, t)| Ok((n, crop(t, &Window::full(h, w))?)))
            .collect::<depthc::Result<_>>()?;
        Ok(common::Ran::new(&session, outs))
    };
    match load(ctx).and_then(|m| run_on(&m, &inputs)) {
        Err(e) => failures.push(format!("{name}: {e}")),
        Ok(ran) => {
            let (f, r) = common::compare_outputs(&name, &ran.outputs, &expected, tol);
            failures.extend(f);
            report.extend(r);
            if every_variant {
                // The sweep on the first frame of the batch (common::first_item).
                let (one_in, one_expected) =
                    (common::first_item(&inputs), common::first_item(&expected));
                failures.extend(common::check_every_variant(
                    &name,
                    &common::first_item(&ran.outputs),
                    load,
                    |m| run_on(m, &one_in),
                    |label, outs| {
                        let (f, r) = common::compare_outputs(label, outs, &one_expected, tol);
                        eprintln!("{}", r.join("\n"));
                        f
                    },
                ));
            }
            for needed in ["depth", "confidence"] {
                if !expected.iter().any(|(n, _)| n == needed) {
                    failures.push(format!("{name}: no expected '{needed}'"));
                }
            }
        }
    }
    (failures, report)
}

/// `extra`: more `eirnet.py --fixtures` arguments; `every_variant`: also every kernel variant, at
/// the first of `sizes`.
fn variants_match(sizes: &str, batch: usize, extra: &[&str], every_variant: bool, timeout_s: u64) {
    let dir = common::tmp_dir(&format!("eirnet_{}", sizes.replace(',', "_")));
    let dir_s = dir.to_string_lossy().to_string();
    let batch_s = batch.to_string();
    let mut args = vec![
        "weights-format/tools/eirnet.py",
        "--fixtures",
        &dir_s,
        "--sizes",
        sizes,
        "--batch",
        &batch_s,
    ];
    args.extend_from_slice(extra);
    let log = common::python(&args);
    eprintln!("{log}");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("eirnet.py wrote its folder")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    files.sort();
    let n_sizes = sizes.split(',').count();
    assert_eq!(files.len(), CONFIGS.len() * n_sizes, "{files:?}");
    for c in CONFIGS {
        for s in sizes.split(',') {
            let f = dir.join(format!("eirnet__{c}__{s}.safetensors"));
            assert!(f.exists(), "{} missing", f.display());
        }
    }
    let first_size = format!("__{}.safetensors", sizes.split(',').next().unwrap_or(""));
    let (failures, report) = with_timeout(timeout_s, move || {
        let ctx = gpu();
        let mut failures = Vec::new();
        let mut report = Vec::new();
        for p in &files {
            let sweep = every_variant && p.to_string_lossy().ends_with(&first_size);
            let (f, r) = check_padded(&ctx, p, sweep);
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

/// All 8 configurations, batch 2, at 40×56 (multiples of 8) and 37×53 (padded to 40×56 by the
/// input layer, outputs cropped back), against the float64 module: rel L2 ≤ 1e-5; at 40×56 with
/// every kernel variant the tuner could pick, too.
#[test]
fn eirnet_variants_match_pytorch() {
    variants_match("40x56,37x53", 2, &[], true, 900);
}

/// The same at the KITTI size, batch 1, on the K1 frame (`--crop kitti`'s window) with the
/// NCNN-conf-shaped layers from the official KITTI L1 checkpoint (random UNet weights over a whole
/// KITTI frame leave float32 PyTorch itself over 1e-5 from float64 where the confidence underflows):
/// `cargo test --test integration -- --ignored eirnet::eirnet_variants_match_pytorch_full_size --nocapture`
#[test]
#[ignore = "352x1216, every configuration: minutes of float64 PyTorch on the CPU"]
fn eirnet_variants_match_pytorch_full_size() {
    let ckpt = "weights/official/ncnn_conf_l1_kitti.state_dict.safetensors";
    let k1 = "data/kitti/velodyne_raw/K1.png";
    let Some(shared) = common::shared_or_skip(&[ckpt, k1]) else {
        return;
    };
    let (ckpt, k1) = (shared.join(ckpt), shared.join(k1));
    let (ckpt, k1) = (ckpt.to_string_lossy(), k1.to_string_lossy());
    let extra = ["--init-from", &ckpt, "--input-png", &k1, "--gate", "0.5"];
    variants_match("352x1216", 1, &extra, false, 3600);
}

/// `eirnet.py --init-from` the official NCNN-conf KITTI L1 state dict: every tensor the EIR-Net
/// shares with NCNN-conf by name and shape (the whole confidence UNet, nconv2..7) is bit-identical
/// to the one in the NCNN-conf model converted by `convert.py`; the file loads and completes K1
/// through `depthc complete --crop kitti`.
#[test]
fn eirnet_init_from_ncnn_conf_is_bit_identical_and_completes_k1() {
    let checkpoint = "ncnn_conf_l1_kitti.state_dict.safetensors";
    let k1 = "data/kitti/velodyne_raw/K1.png";
    let Some(shared) = common::shared_or_skip(&[&format!("weights/official/{checkpoint}"), k1])
    else {
        return;
    };
    let ncnn = common::converted_model(&shared, checkpoint);
    let dir = common::tmp_dir("eirnet_init");
    let model = dir.join("eirnet_final_init_ncnn_conf_l1_kitti.safetensors");
    let ckpt = shared.join("weights/official").join(checkpoint);
    let log = common::python(&[
        "weights-format/tools/eirnet.py",
        "-o",
        &model.to_string_lossy(),
        "--config",
        "final",
        "--init-from",
        &ckpt.to_string_lossy(),
    ]);
    eprintln!("{log}");
    let theirs = depthc::io::tensors::read_safetensors(&ncnn).expect("converted NCNN-conf");
    let ours = depthc::io::tensors::read_safetensors(&model).expect("EIR-Net file");
    let mut same = Vec::new();
    for (name, t) in &theirs {
        let Some((_, o)) = ours.iter().find(|(n, _)| n == name) else {
            continue;
        };
        if o.shape != t.shape {
            continue;
        }
        let bits_equal = o
            .data
            .iter()
            .zip(&t.data)
            .all(|(a, b)| a.to_bits() == b.to_bits());
        assert!(
            bits_equal,
            "{name}: not bit-identical to the converted NCNN-conf"
        );
        same.push(name.clone());
    }
    eprintln!("{} tensors bit-identical: {same:?}", same.len());
    let unet = theirs
        .iter()
        .filter(|(n, _)| n.starts_with("conf_estimator."))
        .count();
    assert!(
        unet >= 40,
        "the converted NCNN-conf has {unet} UNet tensors"
    );
    for (name, _) in theirs
        .iter()
        .filter(|(n, _)| n.starts_with("conf_estimator."))
    {
        assert!(same.contains(name), "{name} was not initialised");
    }
    for i in 2..=7 {
        for role in ["weight", "bias"] {
            let name = format!("nconv.nconv{i}.{role}");
            assert!(same.contains(&name), "{name} was not initialised");
        }
    }
    // nconv1 is 2 -> 2 with re-aggregation (NCNN-conf: 1 -> 2): its weight is not shared
    assert!(!same.contains(&"nconv.nconv1.weight".to_string()));

    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    std::fs::copy(shared.join(k1), frames.join("K1.png")).expect("copy K1.png");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_depthc"))
        .arg("complete")
        .arg(&frames)
        .arg("-o")
        .arg(dir.join("out"))
        .arg("--model")
        .arg(&model)
        .args(["--crop", "kitti"])
        .output()
        .expect("run depthc complete");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "depthc complete failed:\n{text}");
    let png = image::open(dir.join("out/K1.png"))
        .expect("completed K1.png")
        .into_luma16();
    assert_eq!((png.width(), png.height()), (1216, 352), "{text}");
    let valid = png.pixels().filter(|p| p[0] > 0).count();
    eprintln!("{text}\nK1 completed: {valid} of {} pixels > 0", 352 * 1216);
    assert!(valid > 352 * 1216 / 2, "only {valid} pixels completed");
    let _ = std::fs::remove_dir_all(&dir);
}
