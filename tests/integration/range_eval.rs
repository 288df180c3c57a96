//! `depthc eval --range-images`: every metric of synthetic frames (odd sizes, empty pixels,
//! predictions at the origin, masks as 8- and 16-bit PNG and as EXR) agrees within 1e-6 relative
//! with an independent numpy / scikit-image computation
//! (weights-format/tools/range_metrics_numpy.py), an empty pixel set is marked "no pixels",
//! and a frame without ground truth or of the wrong size is reported by name while the others are
//! scored.

use crate::common;

use depthc::io::range_image::{RangeImage, INTENSITY, MASK, RANGE, X, Y, Z};
use depthc::Tensor;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("range-eval-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    for sub in ["pred", "gt", "masks", "src"] {
        std::fs::create_dir_all(d.join(sub)).unwrap();
    }
    d
}

/// xorshift64*: uniform in [0, 1).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, lo: f64, hi: f64) -> f32 {
        (lo + (hi - lo) * self.next()) as f32
    }
}

fn empty(h: usize, w: usize) -> RangeImage {
    RangeImage {
        height: h,
        width: w,
        planes: std::array::from_fn(|_| vec![0.0; h * w]),
    }
}

/// A ground truth with about 30 % empty pixels, a prediction near it (about 5 % of the pixels at
/// the origin, i.e. nothing predicted), and a dynamic-object mask of three boxes.
fn frame(h: usize, w: usize, seed: u64) -> (RangeImage, RangeImage, Vec<bool>) {
    let mut rng = Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
    let (mut gt, mut pred) = (empty(h, w), empty(h, w));
    for i in 0..h * w {
        if rng.next() < 0.7 {
            let xyz = [
                rng.range(-40.0, 40.0),
                rng.range(-40.0, 40.0),
                rng.range(-3.0, 2.0),
            ];
            for (p, v) in [X, Y, Z].into_iter().zip(xyz) {
                gt.planes[p][i] = v;
            }
            gt.planes[RANGE][i] = xyz.iter().map(|v| v * v).sum::<f32>().sqrt();
            gt.planes[INTENSITY][i] = rng.range(0.0, 1.0);
            gt.planes[MASK][i] = 1.0;
        }
        let unpredicted = rng.next() < 0.05;
        for p in [X, Y, Z] {
            pred.planes[p][i] = if unpredicted {
                0.0
            } else if gt.planes[MASK][i] > 0.5 {
                gt.planes[p][i] * rng.range(0.9, 1.1) + rng.range(-0.2, 0.2)
            } else {
                rng.range(-30.0, 30.0)
            };
        }
        pred.planes[INTENSITY][i] =
            (gt.planes[INTENSITY][i] + rng.range(-0.35, 0.35)).clamp(0.0, 1.0);
        pred.planes[MASK][i] = 1.0;
    }
    let mut masked = vec![false; h * w];
    for _ in 0..3 {
        let (bh, bw) = (
            1 + (rng.next() * h as f64 / 2.0) as usize,
            1 + (rng.next() * w as f64 / 3.0) as usize,
        );
        let (v0, u0) = (
            (rng.next() * (h - bh) as f64) as usize,
            (rng.next() * (w - bw) as f64) as usize,
        );
        for v in v0..v0 + bh {
            masked[v * w + u0..v * w + u0 + bw].fill(true);
        }
    }
    (pred, gt, masked)
}

enum MaskFile {
    Png8,
    Png16,
    /// Single channel, 0.3 / 0.7.
    ExrSingle,
    /// A range-image EXR whose `mask` channel is the mask.
    ExrNamed,
}

fn write_mask(dir: &Path, name: &str, h: usize, w: usize, masked: &[bool], form: MaskFile) {
    let masks = dir.join("masks");
    match form {
        MaskFile::Png8 => {
            let px = masked
                .iter()
                .enumerate()
                .map(|(i, &m)| if m { 1 + (i % 255) as u8 } else { 0 });
            image::GrayImage::from_raw(w as u32, h as u32, px.collect())
                .unwrap()
                .save(masks.join(format!("{name}.png")))
                .unwrap();
        }
        MaskFile::Png16 => {
            let px = masked.iter().map(|&m| if m { 65535u16 } else { 0 });
            image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(
                w as u32,
                h as u32,
                px.collect(),
            )
            .unwrap()
            .save(masks.join(format!("{name}.png")))
            .unwrap();
        }
        MaskFile::ExrSingle => {
            let v = masked.iter().map(|&m| if m { 0.7 } else { 0.3 }).collect();
            depthc::io::depth::write_exr(
                &masks.join(format!("{name}.exr")),
                &Tensor::new(vec![1, 1, h, w], v).unwrap(),
            )
            .unwrap();
        }
        MaskFile::ExrNamed => {
            let mut img = empty(h, w);
            img.planes[MASK] = masked.iter().map(|&m| m as u8 as f32).collect();
            std::fs::write(masks.join(format!("{name}.exr")), img.encode_exr().unwrap()).unwrap();
        }
    }
}

/// Writes a frame's files for the CLI and its source arrays for the reference script.
fn write_frame(
    dir: &Path,
    name: &str,
    h: usize,
    w: usize,
    seed: u64,
    form: MaskFile,
    mask_none: bool,
) {
    let (pred, gt, mut masked) = frame(h, w, seed);
    if mask_none {
        masked.fill(false);
    }
    for (sub, img) in [("pred", &pred), ("gt", &gt)] {
        std::fs::write(
            dir.join(sub).join(format!("{name}.exr")),
            img.encode_exr().unwrap(),
        )
        .unwrap();
    }
    write_mask(dir, name, h, w, &masked, form);
    let planes = |img: &RangeImage| Tensor::new(vec![6, h, w], img.planes.concat()).unwrap();
    let m = Tensor::new(vec![h, w], masked.iter().map(|&m| m as u8 as f32).collect()).unwrap();
    depthc::io::tensors::write_safetensors(
        &dir.join("src").join(format!("{name}.safetensors")),
        &[
            ("pred".into(), planes(&pred)),
            ("gt".into(), planes(&gt)),
            ("masked".into(), m),
        ],
        None,
    )
    .unwrap();
}

fn eval(dir: &Path, json: bool) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_depthc"));
    cmd.args(["eval", "--range-images", "--pred"])
        .arg(dir.join("pred"))
        .arg("--gt")
        .arg(dir.join("gt"))
        .arg("--masks")
        .arg(dir.join("masks"));
    if json {
        cmd.arg("--json");
    }
    cmd.output().expect("run depthc eval")
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// Every field of the reference set `want` (a JSON object, or null) against `got`; the count of
/// figures compared, and the largest relative difference is kept in `worst`.
fn compare(what: &str, got: &Value, want: &Value, worst: &mut f64) -> usize {
    if want.is_null() {
        assert_eq!(got["pixels"], 0, "{what}: {got}");
        assert_eq!(got["note"], "no pixels", "{what}: {got}");
        return 0;
    }
    let want = want.as_object().unwrap();
    for (key, w) in want {
        let g = &got[key];
        match (w.as_f64(), g.as_f64()) {
            _ if w.is_null() => {
                assert!(g.is_null(), "{what}.{key}: {g} but the reference has none")
            }
            (Some(w), Some(g)) if key == "pixels" || key == "unpredicted" || key == "frames" => {
                assert_eq!(g, w, "{what}.{key}")
            }
            (Some(w), Some(g)) => {
                let rel = (g - w).abs() / w.abs();
                *worst = worst.max(rel);
                assert!(
                    rel <= 1e-6,
                    "{what}.{key}: depthc {g}, numpy {w} (relative {rel:.2e})"
                )
            }
            _ => panic!("{what}.{key}: depthc {g}, numpy {w}"),
        }
    }
    want.len()
}

#[test]
fn range_eval_matches_numpy_and_scikit_image() {
    let dir = tmp("match");
    write_frame(&dir, "a_13x37", 13, 37, 1, MaskFile::Png8, false);
    write_frame(&dir, "b_64x128", 64, 128, 2, MaskFile::Png16, false);
    write_frame(&dir, "c_11x20", 11, 20, 3, MaskFile::ExrSingle, false);
    write_frame(&dir, "d_16x23", 16, 23, 4, MaskFile::ExrNamed, false);
    write_frame(&dir, "e_no_mask", 12, 12, 5, MaskFile::Png8, true);
    let out = eval(&dir, true);
    assert!(out.status.success(), "depthc eval failed:\n{}", text(&out));
    let got: Value = serde_json::from_slice(&out.stdout).unwrap();

    let reference = dir.join("reference.json");
    common::python(&[
        "weights-format/tools/range_metrics_numpy.py",
        dir.join("src").to_str().unwrap(),
        "-o",
        reference.to_str().unwrap(),
    ]);
    let want: Value = serde_json::from_slice(&std::fs::read(&reference).unwrap()).unwrap();

    assert_eq!(
        (got["scored"].as_u64(), got["failed"].as_u64()),
        (Some(5), Some(0)),
        "{got}"
    );
    let frames = got["frames"].as_array().unwrap();
    let (mut checked, mut worst) = (0, 0f64);
    for f in frames {
        let name = f["name"].as_str().unwrap();
        for set in ["masked", "valid"] {
            checked += compare(
                &format!("{name}/{set}"),
                &f[set],
                &want["frames"][name][set],
                &mut worst,
            );
        }
    }
    for set in ["masked", "valid"] {
        checked += compare(
            &format!("mean/{set}"),
            &got["mean"][set],
            &want["mean"][set],
            &mut worst,
        );
    }
    eprintln!("{checked} figures, largest relative difference {worst:.2e}");
    // 4 frames x 2 sets + e's valid set, 10 figures each; the two means add `frames`.
    assert_eq!(checked, 9 * 10 + 2 * 11);
    assert_eq!(
        frames.iter().find(|f| f["name"] == "e_no_mask").unwrap()["masked"]["note"],
        "no pixels"
    );
    // Predictions at the origin and the box masks are really exercised.
    assert!(want["mean"]["valid"]["unpredicted"].as_u64().unwrap() > 10);
    assert!(want["mean"]["masked"]["pixels"].as_u64().unwrap() > 100);

    let table = eval(&dir, false);
    assert!(table.status.success(), "{}", text(&table));
    let t = text(&table);
    assert!(
        t.contains("mean of 5 frames") && t.contains("no pixels"),
        "{t}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn range_eval_reports_failed_frames_by_name_and_scores_the_rest() {
    let dir = tmp("errors");
    write_frame(&dir, "good", 13, 17, 7, MaskFile::Png8, false);
    write_frame(&dir, "no_gt", 13, 17, 8, MaskFile::Png8, false);
    std::fs::remove_file(dir.join("gt/no_gt.exr")).unwrap();
    write_frame(&dir, "small", 13, 17, 9, MaskFile::Png8, false);
    let (_, gt, _) = frame(12, 17, 9);
    std::fs::write(dir.join("gt/small.exr"), gt.encode_exr().unwrap()).unwrap();
    write_frame(&dir, "no_mask", 13, 17, 10, MaskFile::Png8, false);
    std::fs::remove_file(dir.join("masks/no_mask.png")).unwrap();
    std::fs::write(dir.join("pred/broken.exr"), b"not an exr").unwrap();

    let out = eval(&dir, false);
    assert!(!out.status.success(), "a failed frame must fail the run");
    let t = text(&out);
    assert!(
        t.contains("error: no_gt:") && t.contains("no ground truth no_gt.exr"),
        "{t}"
    );
    assert!(
        t.contains("error: small:") && t.contains("13x17") && t.contains("12x17"),
        "{t}"
    );
    assert!(
        t.contains("error: no_mask:") && t.contains("no mask no_mask.png or no_mask.exr"),
        "{t}"
    );
    assert!(
        t.contains("error: broken:") && t.contains("broken.exr"),
        "{t}"
    );
    assert!(t.contains("4 of 5 frames could not be scored"), "{t}");
    assert!(t.contains("good ") && t.contains("mean of 1 frames"), "{t}");

    let out = eval(&dir, true);
    assert!(!out.status.success());
    let got: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (got["scored"].as_u64(), got["failed"].as_u64()),
        (Some(1), Some(4))
    );
    for f in got["frames"].as_array().unwrap() {
        let failed = f["name"] != "good";
        assert_eq!(f["error"].is_string(), failed, "{f}");
        assert_eq!(
            f["valid"]["pixels"].as_u64().is_some_and(|n| n > 0),
            !failed,
            "{f}"
        );
    }

    // Three files instead of three folders: that one frame.
    let out = Command::new(env!("CARGO_BIN_EXE_depthc"))
        .args(["eval", "--range-images", "--json", "--pred"])
        .arg(dir.join("pred/good.exr"))
        .arg("--gt")
        .arg(dir.join("gt/good.exr"))
        .arg("--masks")
        .arg(dir.join("masks/good.png"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let one: Value = serde_json::from_slice(&out.stdout).unwrap();
    let good = got["frames"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["name"] == "good")
        .unwrap();
    assert_eq!(one["frames"][0]["valid"], good["valid"], "{one}");
    assert_eq!(one["frames"][0]["masked"], good["masked"], "{one}");
    let _ = std::fs::remove_dir_all(&dir);
}
