//! f16 storage (`depthc::device::storage`): the derived f16 variant of every shader validates,
//! every per-op fixture matches its PyTorch reference within an f16 bound, values that do not
//! fit f16 are refused naming them, and NCNN-conf KITTI L1 stays within a stated bound of its
//! golden.

use crate::common;

use depthc::device::storage::{f16_storage_wgsl, Storage, F16_MAX};
use depthc::device::{ContextOptions, TuneMode, TuneOptions};
use depthc::testing::{rel_l2, with_timeout};
use depthc::{Context, Error, Model, Session, Tensor};
use std::sync::{Arc, OnceLock};

/// One f16-storage context for the whole file (tuner off: the default variants).
fn f16_gpu() -> Arc<Context> {
    static CTX: OnceLock<Arc<Context>> = OnceLock::new();
    CTX.get_or_init(|| {
        Context::with_options(&ContextOptions {
            storage: Storage::F16,
            tune: TuneOptions {
                mode: TuneMode::Off,
                ..TuneOptions::default()
            },
            ..ContextOptions::default()
        })
        .unwrap_or_else(|e| panic!("f16 storage needs lavapipe with shader-f16: {e}"))
    })
    .clone()
}

/// f16 rounds each stored value by at most 2^-11 of it (relative rms about 2^-11 / √3); a
/// fixture's output carries that of its inputs, its storage-buffer parameters and its own
/// store, and a reduction of length K (accumulated in f32) adds K independent roundings whose
/// sum grows as √K relative to each term. The bound: 2^-11 · (3 + √K), K = the op's FLOPs / 2
/// per output value.
fn f16_tolerance(reduction: f64) -> f64 {
    (3.0 + reduction.max(1.0).sqrt()) / 2048.0
}

/// The source each kernel family is compiled from (`KernelDef::wgsl`: some have the shared
/// activation functions in front), once per family: the f16 variant of each validates.
#[test]
fn every_shader_has_a_valid_f16_storage_variant() {
    let mut families: Vec<(&str, &str)> = Vec::new();
    for def in depthc::ops::kernels() {
        if !families.iter().any(|(f, _)| *f == def.family) {
            families.push((def.family, def.wgsl));
        }
    }
    // every shader file but the activation prelude is a family
    let files = std::fs::read_dir(common::repo().join("shaders"))
        .unwrap()
        .count();
    assert_eq!(families.len(), files - 1, "families {families:?}");
    let mut failures = Vec::new();
    let mut converted = 0;
    for (family, src) in families {
        let name = format!("{family}.wgsl");
        let shader = match f16_storage_wgsl(&src) {
            Ok(s) => s,
            Err(e) => {
                failures.push(format!("{name}: {e}"));
                continue;
            }
        };
        converted += shader.bindings.iter().filter(|b| b.f16).count();
        // Every float storage array of the source is f16 in the variant, nothing else is.
        for b in &shader.bindings {
            let f16_decl = format!("{}: array<f16>", b.name);
            let f16_vec = format!("{}: array<vec", b.name);
            let is_f16 = shader.wgsl.contains(&f16_decl)
                || (shader.wgsl.contains(&f16_vec)
                    && shader
                        .wgsl
                        .lines()
                        .any(|l| l.contains(&f16_vec) && l.contains("f16>>")));
            if is_f16 != b.f16 {
                failures.push(format!(
                    "{name}: binding {} '{}' f16 = {is_f16}, expected {}",
                    b.binding, b.name, b.f16
                ));
            }
        }
        let module = match naga::front::wgsl::parse_str(&shader.wgsl) {
            Ok(m) => m,
            Err(e) => {
                failures.push(format!("{name}: {}", e.emit_to_string(&shader.wgsl)));
                continue;
            }
        };
        if let Err(e) = naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::all(),
        )
        .validate(&module)
        {
            failures.push(format!("{name}: {}", e.emit_to_string(&shader.wgsl)));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
    assert!(converted >= 100, "only {converted} bindings converted");
}

/// The fixture at `path` in f16 storage: its outputs' relative L2 error against the PyTorch
/// reference and the bound for the op's reduction length; failures as messages.
fn check_fixture_f16(ctx: &Arc<Context>, path: &std::path::Path) -> (Vec<String>, Vec<String>) {
    let name = path.file_stem().unwrap().to_string_lossy().to_string();
    let inputs = common::tensors_with_prefix(path, "fixture.input.");
    let expected = common::tensors_with_prefix(path, "fixture.expected.");
    let named: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let result = (|| -> depthc::Result<(Vec<(String, Tensor)>, f64)> {
        let model = Model::load(ctx, path)?;
        let shapes: Vec<(String, Vec<usize>)> = inputs
            .iter()
            .map(|(n, t)| (n.clone(), t.shape.clone()))
            .collect();
        let flops = model.flops(&shapes)? as f64;
        let out_values: usize = expected.iter().map(|(_, t)| t.data.len()).sum();
        let mut session = Session::for_inputs(&model, &named)?;
        Ok((session.run(&named)?, flops / 2.0 / out_values.max(1) as f64))
    })();
    let (outputs, reduction) = match result {
        Ok(r) => r,
        Err(e) => return (vec![format!("{name}: {e}")], vec![]),
    };
    // An expected output beyond the f16 range cannot be stored: activations are not checked
    // (storage module doc), so it must come out as infinity (or NaN from it), never as a wrong
    // finite value.
    let beyond = |t: &Tensor| t.data.iter().any(|v| v.abs() > F16_MAX);
    if expected.iter().any(|(_, t)| beyond(t)) {
        let overflowed = outputs
            .iter()
            .any(|(_, t)| t.data.iter().any(|v| !v.is_finite()));
        return match overflowed {
            true => (
                vec![],
                vec![format!(
                    "{name}: expected output beyond ±{F16_MAX}: overflowed, as documented"
                )],
            ),
            false => (
                vec![format!(
                    "{name}: expected output beyond ±{F16_MAX} but the f16 output is all finite"
                )],
                vec![],
            ),
        };
    }
    let tol = f16_tolerance(reduction);
    let (mut failures, mut report) = (Vec::new(), Vec::new());
    for (out_name, want) in &expected {
        let Some((_, got)) = outputs.iter().find(|(n, _)| n == out_name) else {
            failures.push(format!("{name}: output '{out_name}' missing"));
            continue;
        };
        let e = rel_l2(&got.data, &want.data);
        report.push(format!(
            "{name}/{out_name}: rel L2 {e:.2e} (K {reduction:.0}, tol {tol:.2e}, {:.0}% of it)",
            100.0 * e / tol
        ));
        if e.is_nan() || e > tol || got.shape != want.shape {
            failures.push(format!(
                "{name}/{out_name}: rel L2 {e:.3e} > {tol:.2e} (K {reduction:.0})"
            ));
        }
    }
    if expected.is_empty() {
        failures.push(format!("{name}: no expected outputs"));
    }
    (failures, report)
}

#[test]
fn every_fixture_matches_pytorch_reference_in_f16_storage() {
    with_timeout(900, || {
        let ctx = f16_gpu();
        let dir = common::repo().join("tests/fixtures");
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "safetensors"))
            .collect();
        files.sort();
        assert!(files.len() >= 20, "found {} fixtures", files.len());
        let mut failures = Vec::new();
        for path in &files {
            let (f, report) = check_fixture_f16(&ctx, path);
            for line in report {
                eprintln!("{line}");
            }
            failures.extend(f);
        }
        assert!(
            failures.is_empty(),
            "{} of {} fixtures failed in f16 storage:\n{}",
            failures.len(),
            files.len(),
            failures.join("\n")
        );
    });
}

/// An input beyond ±65504 is refused naming the input and the limit; a parameter that does not
/// fit refuses the model at load, naming the node and the parameter.
#[test]
fn values_beyond_f16_range_are_refused() {
    with_timeout(300, || {
        let ctx = f16_gpu();
        let fixture = common::repo().join("tests/fixtures/abs__odd.safetensors");
        let model = Model::load(&ctx, &fixture).unwrap();
        let inputs = common::tensors_with_prefix(&fixture, "fixture.input.");
        let (name, x) = &inputs[0];
        let mut session = Session::for_inputs(&model, &[(name.as_str(), x)]).unwrap();
        // within range: runs
        session.run(&[(name.as_str(), x)]).unwrap();
        let mut big = x.clone();
        let last = big.data.len() - 1;
        big.data[last] = -70000.0;
        let e = session.run(&[(name.as_str(), &big)]).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, Error::Input { .. }), "{e:?}");
        assert!(
            msg.contains(name.as_str()) && msg.contains("65504") && msg.contains("-70000"),
            "{msg}"
        );
        // the same input in f32 storage runs
        let f32_ctx = depthc::testing::gpu();
        assert_eq!(f32_ctx.storage(), Storage::F32);
        let model32 = Model::load(&f32_ctx, &fixture).unwrap();
        Session::for_inputs(&model32, &[(name.as_str(), &big)])
            .unwrap()
            .run(&[(name.as_str(), &big)])
            .unwrap();

        // A batch_norm whose bias (so its shift) is beyond f16: its storage parameter is refused
        // at load.
        let bn = common::repo().join("tests/fixtures/batch_norm__alone.safetensors");
        let mut graph = depthc::io::model::read_graph(&bn).unwrap();
        let node = graph
            .nodes
            .iter()
            .find(|n| n.op == "batch_norm")
            .unwrap()
            .clone();
        let bias = node.params["bias"].clone();
        graph.params.get_mut(&bias).unwrap().data[0] = 1e6;
        let e = match Model::from_graph(&ctx, graph.clone(), "f16 test") {
            Ok(_) => panic!("a parameter beyond f16 was accepted"),
            Err(e) => e,
        };
        let msg = e.to_string();
        assert!(
            msg.contains(&node.name) && msg.contains("f16") && msg.contains("65504"),
            "{msg}"
        );
        // f32 storage takes it
        Model::from_graph(&f32_ctx, graph, "f32 test").unwrap();
    });
}

/// NCNN-conf KITTI L1 in f16 storage against its golden (the original PyTorch model on KITTI
/// frame K1). Normalised convolution divides two convolutions of the propagated confidence,
/// which falls below the smallest f16 value (2^-24) far from the LiDAR points: there f16 stores
/// 0 and the depth falls to the layer's bias, metres off. So the bound is stated where the
/// golden's output confidence is at least `F16_CONF_FLOOR`: depth within `F16_PRED_MAX_M` max
/// and `F16_PRED_MEAN_M` mean; the confidence within `F16_CONF_MAX` everywhere; and the share
/// of pixels below the floor is printed (f32 storage is held to 2 mm / 2e-5 m / 1e-4 everywhere
/// in tests/integration/golden.rs). Measured figures: BENCHMARKS.md, "f16 storage".
const F16_CONF_FLOOR: f32 = 1e-4;
const F16_PRED_MAX_M: f64 = 0.25;
const F16_PRED_MEAN_M: f64 = 0.01;
const F16_CONF_MAX: f64 = 0.02;

#[test]
fn ncnn_conf_l1_kitti_in_f16_storage_is_within_its_bound() {
    with_timeout(900, || {
        let checkpoint = "ncnn_conf_l1_kitti.state_dict.safetensors";
        let golden = "golden/official/ncnn_conf_l1_kitti__K1.safetensors";
        let weights = format!("weights/official/{checkpoint}");
        let Some(shared) = common::shared_or_skip(&[&weights, golden]) else {
            return;
        };
        let model = Model::load(&f16_gpu(), &common::converted_model(&shared, checkpoint)).unwrap();
        let g = common::tensors_with_prefix(&shared.join(golden), "");
        let get = |n: &str| {
            g.iter()
                .find(|(k, _)| k == n)
                .map(|(_, t)| t.clone())
                .unwrap()
        };
        let x = get("sparse_depth");
        let mut session = Session::for_inputs(&model, &[("sparse_depth", &x)]).unwrap();
        let out = session.run(&[("sparse_depth", &x)]).unwrap();
        let out_of = |n: &str| out.iter().find(|(k, _)| k == n).unwrap().1.clone();
        let (depth, pred, conf) = (out_of("depth"), get("pred"), get("pred_conf"));
        assert!(depth.data.iter().all(|v| v.is_finite()), "non-finite depth");
        let (mean_all, max_all) = common::abs_diff(&depth.data, &pred.data);
        eprintln!("f16 depth, every pixel: max |diff| {max_all:.3e}, mean {mean_all:.3e}");
        for floor in [1e-6f32, 1e-4, 1e-3, 1e-2] {
            let (a, b): (Vec<f32>, Vec<f32>) = depth
                .data
                .iter()
                .zip(&pred.data)
                .zip(&conf.data)
                .filter(|(_, c)| **c >= floor)
                .map(|((a, b), _)| (*a, *b))
                .unzip();
            let (mean, max) = common::abs_diff(&a, &b);
            eprintln!(
                "f16 depth where confidence >= {floor:e} ({:.1}% of pixels): max |diff| {max:.3e}, mean {mean:.3e}",
                100.0 * a.len() as f64 / conf.data.len() as f64
            );
            if floor == F16_CONF_FLOOR {
                assert!(
                    max <= F16_PRED_MAX_M && mean <= F16_PRED_MEAN_M,
                    "depth where confidence >= {floor}: max {max:.3e} (bound {F16_PRED_MAX_M}), mean {mean:.3e} (bound {F16_PRED_MEAN_M})"
                );
            }
        }
        let (mean, max) = common::abs_diff(&out_of("confidence").data, &conf.data);
        eprintln!("f16 confidence: max |diff| {max:.3e}, mean {mean:.3e}");
        assert!(
            max <= F16_CONF_MAX,
            "confidence: max {max:.3e} (bound {F16_CONF_MAX})"
        );
    });
}

/// `depthc info --storage f16` plans half the activation memory of f32 (every tensor's buffer
/// holds 2-byte values, rounded up to 4 bytes), and says which storage it planned for.
#[test]
fn info_storage_flag_halves_planned_memory() {
    with_timeout(300, || {
        let peak = |storage: &str| -> u64 {
            let out = std::process::Command::new(env!("CARGO_BIN_EXE_depthc"))
                .args([
                    "info",
                    "ipbasic-multiscale",
                    "--size",
                    "64x96",
                    "--storage",
                    storage,
                ])
                .output()
                .expect("run depthc info");
            let text = String::from_utf8_lossy(&out.stdout).to_string();
            assert!(
                out.status.success(),
                "{text}{}",
                String::from_utf8_lossy(&out.stderr)
            );
            let line = text
                .lines()
                .find(|l| l.starts_with(&format!("planned activation memory ({storage} storage)")))
                .unwrap_or_else(|| panic!("no planned memory line for {storage} in:\n{text}"));
            line.split(" peak (")
                .nth(1)
                .and_then(|r| r.split(" bytes").next())
                .and_then(|b| b.parse().ok())
                .unwrap_or_else(|| panic!("no byte count in {line:?}"))
        };
        let (p32, p16) = (peak("f32"), peak("f16"));
        assert_eq!(p16 * 2, p32, "f32 {p32} bytes, f16 {p16} bytes");
    });
}

/// u16 depth converted on the GPU into an f16 tensor (the f16 variant of the conversion kernel)
/// gives the same output as the same depths given as f32 metres and rounded on the host: both
/// round the same f32 value to f16. Odd W: the last value of the f16 tensor shares a word.
#[test]
fn u16_depth_input_matches_f32_input_in_f16_storage() {
    with_timeout(300, || {
        let ctx = f16_gpu();
        let model = depthc::models::resolve(&ctx, depthc::models::DEFAULT_MODEL).unwrap();
        let (h, w) = (24, 37);
        let kitti: Vec<u16> = (0..h * w)
            .map(|i| {
                if i % 7 == 0 {
                    (i * 131 % 20000) as u16
                } else {
                    0
                }
            })
            .collect();
        let metres: Vec<f32> = kitti.iter().map(|&v| v as f32 / 256.0).collect();
        let mut session = Session::for_size(&model, 1, h, w).unwrap();
        let (mut a, mut b) = (vec![0f32; h * w], vec![0f32; h * w]);
        session
            .run_into(
                &[("sparse_depth", depthc::Input::KittiDepth(&kitti))],
                &mut [("depth", &mut a)],
            )
            .unwrap();
        session
            .run_into(
                &[("sparse_depth", depthc::Input::F32(&metres))],
                &mut [("depth", &mut b)],
            )
            .unwrap();
        assert!(a.iter().any(|v| *v > 1.0), "the model filled nothing");
        assert_eq!(a, b);
    });
}
