//! `depthc complete` on raw scans with a range-image model (issue 10): a small M²G-Net (seeded
//! random weights, width 8) over `depthc synth --range-image` frames. Outside the dynamic mask
//! every value of the completed range image is the projected scan's, bit for bit; under it the
//! values are the model's outputs; the PLY holds the completed image's points; a corrupt `.bin` is
//! reported by name and skipped while the other frames complete.

use crate::common;

use depthc::io::lidar::read_velodyne_bin;
use depthc::io::range_image::{
    parse_boxes, project_range, rasterise_boxes, RangeImage, RangeProjection, INTENSITY, MASK, X,
};
use depthc::testing::gpu;
use depthc::{Model, Session, Tensor};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const H: usize = 32;
const W: usize = 512;

fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("complete-scans-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn depthc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_depthc"))
        .args(args)
        .env(
            "XDG_RUNTIME_DIR",
            std::env::var("XDG_RUNTIME_DIR").unwrap_or("/tmp".into()),
        )
        .output()
        .expect("run depthc")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn proj() -> RangeProjection {
    RangeProjection {
        height: H,
        width: W,
        ..Default::default()
    }
}

fn read_image(p: &Path) -> RangeImage {
    RangeImage::decode_exr(&std::fs::read(p).unwrap(), &p.display().to_string()).unwrap()
}

fn mask_png(p: &Path) -> Vec<f32> {
    image::open(p)
        .unwrap()
        .to_luma8()
        .into_raw()
        .into_iter()
        .map(|v| f32::from(v > 0))
        .collect()
}

/// The model's own outputs for (image, mask), from a session run in the test.
fn model_outputs(
    model: &std::sync::Arc<Model>,
    image: &RangeImage,
    mask: &[f32],
) -> (Vec<f32>, Vec<f32>) {
    let ri = Tensor::new(vec![1, 6, H, W], image.planes.concat()).unwrap();
    let dm = Tensor::new(vec![1, 1, H, W], mask.to_vec()).unwrap();
    let named = [("range_image", &ri), ("dynamic_mask", &dm)];
    let mut s = Session::for_inputs(model, &named).unwrap();
    let out = s.run(&named).unwrap();
    let get = |n: &str| out.iter().find(|(k, _)| k == n).unwrap().1.data.clone();
    (get("xyz"), get("intensity"))
}

/// Checks one completed frame against its scan and mask; returns the masked pixel count.
fn check_frame(
    model: &std::sync::Arc<Model>,
    scan: &Path,
    exr: &Path,
    ply: &Path,
    mask: &[f32],
) -> usize {
    let (input, _, _) = project_range(&read_velodyne_bin(scan).unwrap(), None, &proj()).unwrap();
    let out = read_image(exr);
    let (xyz, intensity) = model_outputs(model, &input, mask);
    let plane = H * W;
    let mut masked = 0;
    for px in 0..plane {
        if mask[px] > 0.5 {
            masked += 1;
            for c in 0..3 {
                assert_eq!(
                    out.planes[X + c][px].to_bits(),
                    xyz[c * plane + px].to_bits(),
                    "pixel {px}"
                );
            }
            assert_eq!(out.planes[INTENSITY][px].to_bits(), intensity[px].to_bits());
            assert_eq!(out.planes[MASK][px], 1.0);
        } else {
            for c in 0..6 {
                assert_eq!(
                    out.planes[c][px].to_bits(),
                    input.planes[c][px].to_bits(),
                    "pixel {px} channel {c}"
                );
            }
        }
    }
    let bytes = std::fs::read(ply).unwrap();
    let points = out.planes[MASK].iter().filter(|&&m| m > 0.5).count();
    let header = format!("element vertex {points}\n");
    assert!(
        bytes.windows(header.len()).any(|w| w == header.as_bytes()),
        "{}",
        ply.display()
    );
    let end = b"end_header\n";
    let at = bytes.windows(end.len()).position(|w| w == end).unwrap() + end.len();
    assert_eq!(bytes.len() - at, 16 * points);
    masked
}

#[test]
fn scans_complete_only_under_the_mask_and_bad_scans_are_skipped() {
    let dir = tmp("masks");
    let model_path = dir.join("m2g8.safetensors");
    common::python(&[
        "weights-format/tools/m2g.py",
        "-o",
        model_path.to_str().unwrap(),
        "--cnum",
        "8",
    ]);
    let data = dir.join("data");
    let o = depthc(&[
        "synth",
        "--range-image",
        "-o",
        data.to_str().unwrap(),
        "--frames",
        "3",
        "--seed",
        "4",
        "--range-size",
        "32x512",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    std::fs::write(data.join("velodyne/000009.bin"), [0u8; 17]).unwrap();
    let out = dir.join("out");
    let o = depthc(&[
        "complete",
        data.join("velodyne").to_str().unwrap(),
        "--model",
        model_path.to_str().unwrap(),
        "--masks",
        data.join("masks").to_str().unwrap(),
        "--range-size",
        "32x512",
        "-o",
        out.to_str().unwrap(),
        "--json",
    ]);
    assert!(!o.status.success(), "a failed frame makes the run fail");
    let summary: serde_json::Value =
        serde_json::from_slice(&o.stdout).unwrap_or_else(|e| panic!("{e}: {}", text(&o)));
    assert_eq!(
        (summary["done"].as_u64(), summary["failed"].as_u64()),
        (Some(3), Some(1)),
        "{summary:#}"
    );
    let bad = summary["frames"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["status"] == "failed")
        .unwrap();
    let why = bad["error"].as_str().unwrap();
    assert!(
        bad["input"].as_str().unwrap().ends_with("000009.bin")
            && why.contains("17 bytes")
            && why.contains("multiple of 16"),
        "{why}"
    );
    let model = Model::load(&gpu(), &model_path).unwrap();
    let mut total = 0;
    for k in 0..3 {
        let name = format!("00000{k}");
        let mask = mask_png(&data.join(format!("masks/{name}.png")));
        total += check_frame(
            &model,
            &data.join(format!("velodyne/{name}.bin")),
            &out.join(format!("{name}.exr")),
            &out.join(format!("{name}.ply")),
            &mask,
        );
    }
    assert!(total > 0, "the synthetic frames hide some pixels");

    // Boxes instead of mask images: the rasterised silhouettes are the mask.
    let out2 = dir.join("out-boxes");
    let o = depthc(&[
        "complete",
        data.join("velodyne/000001.bin").to_str().unwrap(),
        "--model",
        model_path.to_str().unwrap(),
        "--mask-boxes",
        data.join("boxes").to_str().unwrap(),
        "--range-size",
        "32x512",
        "-o",
        out2.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let boxes_file = data.join("boxes/000001.txt");
    let boxes = parse_boxes(&std::fs::read_to_string(&boxes_file).unwrap(), &boxes_file).unwrap();
    let mask = rasterise_boxes(&proj(), &boxes);
    let n = check_frame(
        &model,
        &data.join("velodyne/000001.bin"),
        &out2.join("000001.exr"),
        &out2.join("000001.ply"),
        &mask,
    );
    assert!(
        n >= mask_png(&data.join("masks/000001.png"))
            .iter()
            .filter(|&&m| m > 0.0)
            .count()
    );

    // Resume skips what is there.
    let o = depthc(&[
        "complete",
        data.join("velodyne/000001.bin").to_str().unwrap(),
        "--model",
        model_path.to_str().unwrap(),
        "--mask-boxes",
        data.join("boxes").to_str().unwrap(),
        "--range-size",
        "32x512",
        "-o",
        out2.to_str().unwrap(),
        "--resume",
    ]);
    assert!(
        o.status.success() && text(&o).contains("skipped 1"),
        "{}",
        text(&o)
    );

    // Refusals that name the problem.
    let o = depthc(&[
        "complete",
        data.join("velodyne").to_str().unwrap(),
        "--model",
        model_path.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--range-size",
        "32x512",
    ]);
    assert!(
        !o.status.success() && text(&o).contains("--masks DIR and/or --mask-boxes"),
        "{}",
        text(&o)
    );
    let o = depthc(&[
        "complete",
        data.join("velodyne").to_str().unwrap(),
        "--model",
        model_path.to_str().unwrap(),
        "--masks",
        data.join("masks").to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(
        !o.status.success() && text(&o).contains("mask is 512x32, the range image 2048x64"),
        "{}",
        text(&o)
    );
    let o = depthc(&[
        "complete",
        data.join("velodyne").to_str().unwrap(),
        "--masks",
        data.join("masks").to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(
        !o.status.success() && text(&o).contains("not a range-image model"),
        "{}",
        text(&o)
    );
}
