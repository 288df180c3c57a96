//! `depthc run` through the input table: the known kinds read by their readers (KITTI depth PNG,
//! colour PNG, KITTI calibration), cropped and padded together, the intrinsics following the crop
//! and the outputs cropped back; other graph inputs read as raw tensors; inputs that are missing
//! or do not fit are named with the problem.

use crate::common;

use common::model_file;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("run-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_depthc"))
        .arg("run")
        .args(args)
        .output()
        .expect("run depthc run")
}

fn text(o: &Output) -> String {
    format!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// depth = sparse_depth + conv1x1(rgb, [1, 0, 0]) (the red channel); camera = intrinsics, passed
/// through; H and W must be multiples of 64, so the KITTI crop (352 rows) is padded to 384.
fn guided_model(dir: &Path) -> PathBuf {
    let graph = json!({
        "format": "depthc-graph", "format_version": 1,
        "provenance": {"model": "guided run test", "input_conventions": {"spatial_multiple": 64}},
        "inputs": [
            {"name": "sparse_depth", "dtype": "f32", "shape": ["N", 1, "H", "W"]},
            {"name": "rgb", "dtype": "f32", "shape": ["N", 3, "H", "W"]},
            {"name": "intrinsics", "dtype": "f32", "shape": ["N", 4]}
        ],
        "outputs": [
            {"name": "depth", "dtype": "f32", "shape": ["N", 1, "H", "W"]},
            {"name": "camera", "dtype": "f32", "shape": ["N", 4]}
        ],
        "nodes": [
            {"name": "red", "op": "conv2d", "inputs": ["rgb"], "outputs": ["r"], "params": {"weight": "w"}},
            {"name": "sum", "op": "add", "inputs": ["sparse_depth", "r"], "outputs": ["depth"]},
            {"name": "cam", "op": "scale", "inputs": ["intrinsics"], "outputs": ["camera"]}
        ]
    });
    model_file(
        &dir.join("guided.safetensors"),
        &graph,
        &[("w", vec![1, 3, 1, 1], vec![1.0, 0.0, 0.0])],
    )
}

/// The real KITTI frame K1 (sparse depth, colour image, the calibration of its day) through
/// `--crop kitti` and padding to the model's multiple of 64.
#[test]
fn real_kitti_frame_with_colour_and_calibration() {
    let Some(shared) = common::shared_or_skip(&[
        "data/kitti/velodyne_raw/K1.png",
        "data/kitti/image/K1.png",
        "data/kitti/calib/calib_cam_to_cam_2011_09_26.txt",
    ]) else {
        return;
    };
    let kitti = shared.join("data/kitti");
    let d = tmp("kitti");
    let model = guided_model(&d);
    let out = d.join("out.safetensors");
    let sparse = kitti.join("velodyne_raw/K1.png");
    let rgb = kitti.join("image/K1.png");
    let calib = kitti.join("calib/calib_cam_to_cam_2011_09_26.txt");
    let o = run(&[
        s(&model),
        "--input",
        &format!("sparse_depth={}", s(&sparse)),
        "--input",
        &format!("rgb={}", s(&rgb)),
        "--input",
        &format!("intrinsics={}", s(&calib)),
        "--crop",
        "kitti",
        "-o",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("padded from 352x1216 to 384x1216"),
        "{}",
        text(&o)
    );
    let depth = depthc::io::tensors::read_tensor(&out, "depth").unwrap();
    assert_eq!(depth.shape, vec![1, 1, 352, 1216], "cropped back");
    let camera = depthc::io::tensors::read_tensor(&out, "camera").unwrap();
    // P_rect_02: fx = fy = 721.5377, cx = 609.5593, cy = 172.854; the crop: cx − 13, cy − 23.
    let want = [721.5377, 721.5377, 609.5593 - 13.0, 172.854 - 23.0];
    for (g, w) in camera.data.iter().zip(want) {
        assert!(
            (*g as f64 - w).abs() < 1e-3,
            "{:?} vs {want:?}",
            camera.data
        );
    }
    let raw = image::open(&sparse).unwrap().to_luma16();
    let img = image::open(&rgb).unwrap().to_rgb8();
    assert_eq!((raw.width(), raw.height()), (1242, 375));
    for (y, x) in [(0, 0), (100, 500), (200, 1000), (351, 1215)] {
        let (sy, sx) = (y as u32 + 23, x as u32 + 13);
        let want =
            raw.get_pixel(sx, sy)[0] as f32 / 256.0 + img.get_pixel(sx, sy)[0] as f32 / 255.0;
        let got = depth.data[y * 1216 + x];
        assert!(
            (got - want).abs() < 1e-4,
            "pixel ({y}, {x}): {got} vs {want}"
        );
    }
}

/// A graph input that is not a known kind is read as a raw tensor and cropped like an image;
/// a missing one, or a colour input that is grey, is named with the problem.
#[test]
fn custom_inputs_are_raw_tensors_and_problems_are_named() {
    let d = tmp("custom");
    let graph = json!({
        "format": "depthc-graph", "format_version": 1, "provenance": {"model": "custom input"},
        "inputs": [
            {"name": "sparse_depth", "dtype": "f32", "shape": ["N", 1, "H", "W"]},
            {"name": "guide", "dtype": "f32", "shape": ["N", 1, "H", "W"]}
        ],
        "outputs": [{"name": "depth", "dtype": "f32", "shape": ["N", 1, "H", "W"]}],
        "nodes": [{"name": "sum", "op": "add", "inputs": ["sparse_depth", "guide"], "outputs": ["depth"]}]
    });
    let model = model_file(&d.join("custom.safetensors"), &graph, &[]);
    let (h, w) = (375, 1242);
    let sparse = depthc::Tensor::new(
        vec![1, 1, h, w],
        (0..h * w).map(|i| (i % 97) as f32 / 4.0).collect(),
    )
    .unwrap();
    let sp = d.join("sparse.png");
    depthc::io::depth::write_depth_png(&sp, &sparse, depthc::io::depth::KITTI_DEPTH_SCALE).unwrap();
    let guide =
        depthc::Tensor::new(vec![1, 1, h, w], (0..h * w).map(|i| i as f32).collect()).unwrap();
    let gp = d.join("guide.safetensors");
    depthc::io::tensors::write_safetensors(&gp, &[("guide".into(), guide.clone())], None).unwrap();
    let out = d.join("out.safetensors");
    let sp_arg = format!("sparse_depth={}", s(&sp));
    let o = run(&[
        s(&model),
        "-i",
        &sp_arg,
        "-i",
        &format!("guide={}", s(&gp)),
        "--crop",
        "kitti",
        "-o",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let depth = depthc::io::tensors::read_tensor(&out, "depth").unwrap();
    assert_eq!(depth.shape, vec![1, 1, 352, 1216]);
    for (y, x) in [(0, 0), (351, 1215)] {
        let i = (y + 23) * w + x + 13;
        assert_eq!(depth.data[y * 1216 + x], sparse.data[i] + guide.data[i]);
    }
    // The input the model needs but was not given.
    let o = run(&[s(&model), "-i", &sp_arg, "-o", s(&out)]);
    assert!(
        !o.status.success() && text(&o).contains("input 'guide': not given"),
        "{}",
        text(&o)
    );
    // A custom input of another size than the frame, with a crop.
    let small = d.join("small.safetensors");
    depthc::io::tensors::write_safetensors(
        &small,
        &[("guide".into(), depthc::Tensor::zeros(vec![1, 1, 10, 10]))],
        None,
    )
    .unwrap();
    let o = run(&[
        s(&model),
        "-i",
        &sp_arg,
        "-i",
        &format!("guide={}", s(&small)),
        "--crop",
        "kitti",
        "-o",
        s(&out),
    ]);
    assert!(
        !o.status.success() && text(&o).contains("10x10") && text(&o).contains("375x1242"),
        "{}",
        text(&o)
    );
    // A grey image given as the colour input of the guided model: the file and the channels.
    let grey = d.join("grey.png");
    image::GrayImage::from_pixel(w as u32, h as u32, image::Luma([50]))
        .save(&grey)
        .unwrap();
    // (with a valid calibration, the real one in ../shared, so that only the image is wrong)
    let calib = "data/kitti/calib/calib_cam_to_cam_2011_09_26.txt";
    let Some(shared) = common::shared_or_skip(&[calib]) else {
        return;
    };
    let calib = shared.join(calib);
    let guided = guided_model(&d);
    let o = run(&[
        s(&guided),
        "-i",
        &sp_arg,
        "-i",
        &format!("rgb={}", s(&grey)),
        "-i",
        &format!("intrinsics={}", s(&calib)),
        "-o",
        s(&out),
    ]);
    assert!(
        !o.status.success()
            && text(&o).contains(s(&grey))
            && text(&o).contains("expected a colour (RGB) image, got 1 channel(s)"),
        "{}",
        text(&o)
    );
}

/// `depthc info` prints the planned size with every dimension (it printed `at 1x·x…`).
#[test]
fn info_prints_the_planned_input_size() {
    let model = common::repo().join("tests/fixtures/ncnn_unguided__16x16.safetensors");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_depthc"))
        .args([
            "info",
            model.to_str().unwrap(),
            "--size",
            "32x48",
            "--batch",
            "2",
        ])
        .output()
        .expect("run depthc info");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "depthc info failed: {stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let line = stdout
        .lines()
        .find(|l| l.starts_with("at "))
        .unwrap_or_else(|| panic!("no 'at ...' line:\n{stdout}"));
    assert!(
        line.starts_with("at 2x1x32x48: ") && line.ends_with(" GFLOP per run"),
        "{line:?}"
    );
}

/// `depthc info MODEL | head` with a reader that has already gone: the CLI exits quietly (status
/// 141, a shell's code for a process SIGPIPE ended) instead of panicking in `println!`. The read
/// end is closed before the process writes, so every write fails with EPIPE.
#[test]
fn cli_exits_quietly_when_stdout_is_a_closed_pipe() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_depthc"))
        .args(["info", "ipbasic-gaussian-extrapolate"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("run depthc info");
    drop(child.stdout.take());
    let out = child.wait_with_output().expect("wait for depthc info");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !stderr.contains("panicked") && !stderr.contains("Broken pipe"),
        "{stderr}"
    );
    assert_eq!(out.status.code(), Some(141), "{stderr}");
}
