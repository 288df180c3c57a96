//! The PyTorch exporter (`weights-format/depthc_torch`): its own Python tests, its op table
//! against the engine's registry, and a property test — random networks from the supported layer
//! set, exported and run on the device, must match PyTorch.

use crate::common;

use depthc::testing::{gpu, with_timeout};
use std::collections::BTreeSet;

#[test]
fn python_exporter_tests_pass() {
    // refusals (module path, op, source line), op coverage of lowerings and layers, round trips
    let out = common::python(&[
        "-m",
        "unittest",
        "discover",
        "-s",
        "weights-format/tests",
        "-v",
    ]);
    eprintln!("{out}");
    assert!(out.contains("OK"), "unittest did not report OK:\n{out}");
}

#[test]
fn op_table_matches_the_registry() {
    let out = common::python(&[
        "-c",
        "import json; \
         from depthc_torch.optable import OPS; print(json.dumps(sorted(OPS)))",
    ]);
    let line = out.lines().last().unwrap_or_default();
    let table: BTreeSet<String> = serde_json::from_str(line).expect("op list as JSON");
    let registry: BTreeSet<String> = depthc::ops::REGISTRY
        .iter()
        .map(|(n, _)| n.to_string())
        .collect();
    let only_table: Vec<_> = table.difference(&registry).collect();
    let only_registry: Vec<_> = registry.difference(&table).collect();
    assert!(
        only_table.is_empty() && only_registry.is_empty(),
        "op table (weights-format/depthc_torch/optable.py) and REGISTRY (src/ops/mod.rs) differ: \
         only in the table {only_table:?}, only in the registry {only_registry:?}"
    );
}

/// Seed: `DEPTHC_TEST_SEED` when set (to reproduce a failure), else fresh per run, printed.
fn seed() -> u64 {
    std::env::var("DEPTHC_TEST_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_secs() % 100_000)
                .unwrap_or(1)
        })
}

#[test]
fn random_exported_networks_match_pytorch() {
    let seed = seed();
    eprintln!("random_exported_networks_match_pytorch: DEPTHC_TEST_SEED={seed}");
    let dir = common::repo()
        .join("target/tmp")
        .join(format!("random_nets_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let dir_s = dir.to_string_lossy().to_string();
    let log = common::python(&[
        "weights-format/tools/random_nets.py",
        "--out",
        &dir_s,
        "--count",
        "24",
        "--seed",
        &seed.to_string(),
    ]);
    eprintln!("{log}");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .expect("random_nets.py wrote its directory")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .collect();
    files.sort();
    assert!(
        files.len() >= 20,
        "expected 24 networks, got {}",
        files.len()
    );
    let failures = with_timeout(600, move || {
        let ctx = gpu();
        files
            .iter()
            .flat_map(|p| common::check_fixture(&ctx, p))
            .collect::<Vec<_>>()
    });
    assert!(
        failures.is_empty(),
        "seed {seed}: {} outputs differ from PyTorch (files kept in {}):\n{}",
        failures.len(),
        dir.display(),
        failures.join("\n")
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// An exported guided model with `sparse_depth`, `rgb` and `intrinsics` completes a folder through
/// `depthc complete --rgb DIR --calib FILE --crop kitti`; its output away from measurements is
/// `1e-4·fx + 0.01·cx + 0.001·cy + 0.1·mean(rgb)`, so the intrinsics the model saw (after the crop)
/// are checked against a hand computation.
#[test]
fn exported_guided_model_completes_a_folder_with_crop_and_calib() {
    use depthc::io::depth::write_depth_png;
    use depthc::Tensor;
    let calib = "data/kitti/calib/calib_cam_to_cam_2011_09_26.txt";
    let Some(shared) = common::shared_or_skip(&[calib]) else {
        return;
    };
    let calib = shared.join(calib);
    let dir = common::repo()
        .join("target/tmp")
        .join(format!("guided_complete_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    for sub in ["sparse", "rgb"] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
    }
    let model = dir.join("probe.safetensors");
    common::python(&[
        "weights-format/tests/probe_models.py",
        "intrinsics",
        &model.to_string_lossy(),
    ]);
    // one 1242x375 frame: a single measurement (10 m) near the bottom centre, a flat colour image
    let (w, h) = (1242usize, 375usize);
    let mut depth = vec![0f32; w * h];
    depth[300 * w + 621] = 10.0;
    let frame = Tensor::new(vec![1, 1, h, w], depth).unwrap();
    write_depth_png(&dir.join("sparse/f0.png"), &frame, 256.0).unwrap();
    let rgb = image::RgbImage::from_pixel(w as u32, h as u32, image::Rgb([64, 128, 192]));
    rgb.save(dir.join("rgb/f0.png")).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_depthc"))
        .arg("complete")
        .arg(dir.join("sparse"))
        .arg("-o")
        .arg(dir.join("out"))
        .arg("--model")
        .arg(&model)
        .arg("--rgb")
        .arg(dir.join("rgb"))
        .arg("--calib")
        .arg(&calib)
        .args(["--crop", "kitti"])
        .output()
        .expect("run depthc complete");
    let log = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "depthc complete failed:\n{log}");
    let png = image::open(dir.join("out/f0.png")).unwrap().into_luma16();
    assert_eq!((png.width(), png.height()), (1216, 352), "{log}");
    // P_rect_02 of that calibration: fx = fy = 721.5377, cx = 609.5593, cy = 172.854; the KITTI crop
    // keeps rows 23..375 and columns 13..1229, so cx' = cx - 13, cy' = cy - 23.
    let (fx, cx, cy) = (721.5377f64, 609.5593 - 13.0, 172.854 - 23.0);
    let mean_rgb = (64.0 + 128.0 + 192.0) / 3.0 / 255.0;
    let expected = 1e-4 * fx + 0.01 * cx + 0.001 * cy + 0.1 * mean_rgb;
    let got = png.get_pixel(5, 5)[0] as f64 / 256.0;
    assert!(
        (got - expected).abs() <= 0.5 / 256.0 + 1e-6,
        "completed depth {got} m, hand computation {expected} m (uncropped intrinsics would give {})\n{log}",
        1e-4 * fx + 0.01 * 609.5593 + 0.001 * 172.854 + 0.1 * mean_rgb
    );
    // the measurement, moved by the crop to (277, 608), dominates its 3x3 neighbourhood
    let peak = png.get_pixel(608, 277)[0] as f64 / 256.0;
    assert!(
        (peak - (10.0 + expected)).abs() <= 1.0 / 256.0,
        "peak {peak}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// The float64 interpreter (`run_graph.py`, the op table's semantics) reproduces every fixture;
/// with `fixtures_cover_every_registered_op` this means it covers every registered op.
#[test]
fn interpreter_reproduces_every_fixture() {
    let mut files: Vec<String> = std::fs::read_dir(common::repo().join("tests/fixtures"))
        .expect("tests/fixtures")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "safetensors"))
        .map(|p| p.to_string_lossy().to_string())
        .collect();
    files.sort();
    let mut args = vec!["weights-format/tools/run_graph.py", "--fixtures"];
    args.extend(files.iter().map(String::as_str));
    let out = common::python(&args);
    let last = out.lines().last().unwrap_or_default().to_string();
    assert_eq!(
        last,
        format!("{}/{} fixtures ok", files.len(), files.len()),
        "{out}"
    );
}

/// Rank-3 tensors through the planner, sessions at sizes other than the example's, and `depthc
/// info`: the exported ViT token path (fixture `vit_tokens__m5_57x30`, made by make_fixtures.py)
/// declares its output `[N, T, 8]`, T = 1 + (H/14)·(W/14), and matches the fixture at its own size.
#[test]
fn exported_token_model_runs_at_other_sizes() {
    use depthc::{Model, Session, Tensor};
    let path = common::repo().join("tests/fixtures/vit_tokens__m5_57x30.safetensors");
    let p = path.clone();
    with_timeout(300, move || {
        let ctx = gpu();
        let model = Model::load(&ctx, &p).unwrap();
        assert_eq!(model.outputs()[0].shape_string(), "[N, T, 8]");
        for (n, h, w) in [(1, 70, 98), (2, 350, 1204), (1, 518, 518)] {
            let x = Tensor::new(vec![n, 3, h, w], vec![0.5; n * 3 * h * w]).unwrap();
            let mut session = Session::for_inputs(&model, &[("x", &x)]).unwrap();
            let out = session.run(&[("x", &x)]).unwrap();
            let y = &out[0].1;
            assert_eq!(
                y.shape,
                vec![n, 1 + (h / 14) * (w / 14), 8],
                "{n}x3x{h}x{w}"
            );
            assert!(y.data.iter().all(|v| v.is_finite()), "{n}x3x{h}x{w}");
        }
        assert!(common::check_fixture(&ctx, &p).is_empty());
    });
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_depthc"))
        .args([
            "info",
            &path.to_string_lossy(),
            "--size",
            "350x1204",
            "--batch",
            "2",
        ])
        .output()
        .expect("run depthc info");
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        text.contains("y f32 [N, T, 8]") && text.contains("at 2x3x350x1204"),
        "{text}"
    );
}
