//! Depth Anything V2 (issue 11; `weights-format/depthc_models/dav2.py`), exported by the generic
//! exporter: ViT-S with seeded random weights under the public checkpoint's keys matches its
//! float64 PyTorch module (relative L2 ≤ 1e-4), and a checkpoint-shaped
//! `depth_anything_v2_vits.pth` converted by `convert.py` without renaming reproduces the authors'
//! own module (`tests/fixtures/authors/dav2_vits_authors.safetensors`, made by
//! `weights-format/tools/dav2_authors_fixture.py`) within 1e-4. Measured (lavapipe, debug build): rel L2
//! 1.3e-6 at 2x84x112, 1.4e-6 / 1.0e-6 on the authors' 2x70x98 / 1x56x84 cases, 1.6e-5 at
//! 1x350x1204 (float32 PyTorch is as far: 1.6e-6, 1.6e-5).
//!
//! The HFD student (the same encoder and head with a sparse-depth stem, `reference/hfd.py`) is
//! checked the same way in `tests/integration/hfd.rs`.

use crate::common;

use depthc::testing::{gpu, with_timeout};
use depthc::{Model, Session, Tensor};
use std::path::Path;

const TOLERANCE: f64 = 1e-4;

fn run(model: &std::sync::Arc<Model>, inputs: &[(String, Tensor)]) -> depthc::Result<common::Ran> {
    let named: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let mut session = Session::for_inputs(model, &named)?;
    let outputs = session.run(&named)?;
    Ok(common::Ran::new(&session, outputs))
}

/// Checks what every Depth Anything V2 model file must say about its input and output.
fn check_conventions(model: &Model) {
    assert_eq!(model.spatial_multiple(), Some(14));
    assert_eq!(
        model.input_resize(),
        Some(depthc::io::resize::ResizeRule {
            multiple_of: 14,
            lower_bound: 518
        }),
        "depthc run resizes as the authors' image2tensor"
    );
    let conv = model.provenance()["input_conventions"].clone();
    assert_eq!(conv["rgb_required"], true, "{conv}");
    assert!(
        conv["units"]
            .as_str()
            .is_some_and(|u| u.contains("inverse depth")),
        "{conv}"
    );
}

/// `weights-format/tools/dav2.py --fixtures` at `size` (HxW, multiples of 14), then the model on the
/// device against the float64 module.
fn random_weights_match(size: &str, batch: usize, timeout_s: u64) {
    common::network_fixture_matches(
        "weights-format/tools/dav2.py",
        "dav2_vits",
        size,
        batch,
        timeout_s,
        |path| {
            let ctx = gpu();
            check_conventions(&Model::load(&ctx, path).expect("the fixture's model loads"));
            common::check_network_fixture(&ctx, path)
        },
    );
}

#[test]
fn dav2_vits_matches_pytorch_84x112_batch_2() {
    random_weights_match("84x112", 2, 900);
}

/// The KITTI crop rounded to multiples of 14 (25x86 = 2150 patch tokens):
/// `cargo test --test integration -- --ignored --nocapture dav2::` (121 s on the shared 2-core machine, most of
/// it the float64 PyTorch reference and the export)
#[test]
#[ignore = "350x1204: minutes of float64 PyTorch and lavapipe; run with --ignored"]
fn dav2_vits_matches_pytorch_350x1204() {
    random_weights_match("350x1204", 1, 1800);
}

/// `weights-format/tools/dav2.py --authors-check` writes `depth_anything_v2_vits.pth` (a plain state dict
/// with every key of `reference/dav2_keys.json`, the release's layout, holding the weights of the
/// fixture made by running the authors' module) and that fixture's inputs and float64 outputs;
/// `convert.py` converts the file (recognised by its tensor names, nothing renamed) and the model
/// reproduces the authors' output on both cases (the first also with every kernel variant the
/// tuner could pick).
#[test]
fn converted_dav2_checkpoint_reproduces_the_authors_module() {
    let dir = common::tmp_dir("dav2_authors");
    let d = dir.to_string_lossy().to_string();
    eprintln!(
        "{}",
        common::python(&["weights-format/tools/dav2.py", "--authors-check", &d])
    );
    let model_path = dir.join("model.safetensors");
    let log = common::python(&[
        "weights-format/tools/convert.py",
        &format!("{d}/depth_anything_v2_vits.pth"),
        "-o",
        &model_path.to_string_lossy(),
    ]);
    eprintln!("{log}");
    assert!(
        log.contains(": dav2_vits, "),
        "convert.py recognised dav2_vits: {log}"
    );
    let cases: Vec<(String, Vec<(String, Tensor)>, Vec<(String, Tensor)>)> =
        ["b2_70x98", "b1_56x84"]
            .iter()
            .map(|c| {
                let read = |p: &Path| depthc::io::tensors::read_safetensors(p).unwrap();
                (
                    c.to_string(),
                    read(&dir.join(format!("inputs_{c}.safetensors"))),
                    read(&dir.join(format!("expected_{c}.safetensors"))),
                )
            })
            .collect();
    let path = model_path.clone();
    let (failures, report) = with_timeout(1800, move || {
        let ctx = gpu();
        let model = Model::load(&ctx, &path).expect("converted model loads");
        check_conventions(&model);
        // the release's file name makes it the official ViT-S checkpoint, Apache-2.0
        assert_eq!(model.provenance()["licence"], "Apache-2.0");
        let (mut failures, mut report) = (Vec::new(), Vec::new());
        for (k, (case, inputs, expected)) in cases.iter().enumerate() {
            match run(&model, inputs) {
                Err(e) => failures.push(format!("{case}: {e}")),
                Ok(ran) => {
                    let (f, r) = common::compare_outputs(case, &ran.outputs, expected, TOLERANCE);
                    failures.extend(f);
                    report.extend(r);
                    // The first case also with every kernel variant the tuner could pick.
                    if k == 0 {
                        failures.extend(common::check_every_variant(
                            case,
                            &ran.outputs,
                            |ctx| Model::load(ctx, &path),
                            |m| run(m, inputs),
                            |label, outs| {
                                let (f, r) =
                                    common::compare_outputs(label, outs, expected, TOLERANCE);
                                eprintln!("{}", r.join("\n"));
                                f
                            },
                        ));
                    }
                }
            }
        }
        (failures, report)
    });
    eprintln!("{}", report.join("\n"));
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    infer_image_matches_the_authors(&dir, &dir.join("model.safetensors"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Every tensor of a safetensors file (u8, f32 or f64) as f64 values with its shape.
fn read_as_f64(path: &Path) -> Vec<(String, (Vec<f64>, Vec<usize>))> {
    use safetensors::{Dtype, SafeTensors};
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let st = SafeTensors::deserialize(&bytes).unwrap();
    st.tensors()
        .into_iter()
        .map(|(name, v)| {
            let d = v.data();
            let values: Vec<f64> = match v.dtype() {
                Dtype::U8 => d.iter().map(|&b| b as f64).collect(),
                Dtype::F32 => d
                    .chunks_exact(4)
                    .map(|b| f32::from_le_bytes(b.try_into().unwrap()) as f64)
                    .collect(),
                Dtype::F64 => d
                    .chunks_exact(8)
                    .map(|b| f64::from_le_bytes(b.try_into().unwrap()))
                    .collect(),
                other => panic!("{name}: unexpected dtype {other:?}"),
            };
            (name, (values, v.shape().to_vec()))
        })
        .collect()
}

/// The whole inference path against the authors' `infer_image` (their `image2tensor` resize to
/// multiples of 14 with the shorter side at `input_size`, bicubic, ImageNet normalisation; the
/// forward; the output resized back bilinearly with align_corners) on two seeded uint8 images
/// (`dav2_authors_fixture.py --pipeline`): `depthc run MODEL --input rgb=IMAGE.png --input-size
/// N` reproduces it, and the input layer's resize of the image alone reproduces their network
/// input. Their pipeline runs the module in float32, as here.
fn infer_image_matches_the_authors(dir: &Path, model: &Path) {
    let fixture =
        common::repo().join("tests/fixtures/authors/dav2_vits_authors_infer_image.safetensors");
    let tensors = read_as_f64(&fixture);
    let mean = [0.485f32, 0.456, 0.406];
    let std = [0.229f32, 0.224, 0.225];
    for (case, size) in [("up_45x61_s56", 56), ("down_120x90_s42", 42)] {
        let get = |k: &str| {
            tensors
                .iter()
                .find(|(n, _)| n == &format!("{case}.{k}"))
                .unwrap_or_else(|| panic!("{case}.{k} in the fixture"))
                .1
                .clone()
        };
        let (image, shape) = get("image");
        let (h, w) = (shape[0], shape[1]);
        let png = dir.join(format!("{case}.png"));
        let bytes: Vec<u8> = image.iter().map(|&v| v as u8).collect();
        image::RgbImage::from_raw(w as u32, h as u32, bytes)
            .unwrap()
            .save(&png)
            .unwrap();
        // The input layer's resize and the graph's normalisation vs their network input.
        let (net_input, ni_shape) = get("net_input");
        let rgb = depthc::inputs::read_named("rgb", &png).unwrap();
        let resized = depthc::io::resize::resize_bicubic(&rgb, ni_shape[2], ni_shape[3]).unwrap();
        let plane = ni_shape[2] * ni_shape[3];
        let normalised: Vec<f32> = resized
            .data
            .iter()
            .enumerate()
            .map(|(i, v)| (v - mean[i / plane]) / std[i / plane])
            .collect();
        let theirs: Vec<f32> = net_input.iter().map(|&v| v as f32).collect();
        let (_, max) = common::abs_diff(&normalised, &theirs);
        eprintln!(
            "{case}: input {h}x{w} -> {}x{}: max |Δ| of the network input {max:.2e}",
            ni_shape[2], ni_shape[3]
        );
        assert!(max < 1e-5, "{case}: network input max |Δ| {max:.3e}");
        // The CLI end to end.
        let out = dir.join(format!("{case}_out.safetensors"));
        let run = std::process::Command::new(env!("CARGO_BIN_EXE_depthc"))
            .args(["run", &model.to_string_lossy(), "--input"])
            .arg(format!("rgb={}", png.display()))
            .args([
                "--input-size",
                &size.to_string(),
                "-o",
                &out.to_string_lossy(),
            ])
            .output()
            .unwrap();
        let text = format!(
            "{}{}",
            String::from_utf8_lossy(&run.stdout),
            String::from_utf8_lossy(&run.stderr)
        );
        assert!(run.status.success(), "{text}");
        assert!(
            text.contains(&format!(
                "inputs resized from {h}x{w} to {}x{}",
                ni_shape[2], ni_shape[3]
            )),
            "{text}"
        );
        let ours = &common::tensors_with_prefix(&out, "")[0].1;
        let (depth, d_shape) = get("depth");
        assert_eq!(
            ours.shape, d_shape,
            "{case}: output resized back to the image"
        );
        let (num, den) = ours
            .data
            .iter()
            .zip(&depth)
            .fold((0f64, 0f64), |(n, d), (&a, &b)| {
                (n + (a as f64 - b).powi(2), d + b * b)
            });
        let rel = (num / den).sqrt();
        eprintln!("{case}: depthc run vs their infer_image: rel L2 {rel:.2e}");
        assert!(rel <= TOLERANCE, "{case}: rel L2 {rel:.3e}");
    }
}
