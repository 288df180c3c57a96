//! `depthc eval --edges`: the iBims-1 depth-boundary errors (ε_acc, ε_comp) of predictions of the
//! NYU frames in ../shared agree with an independent OpenCV computation
//! (weights-format/tools/edges_opencv.py: `cv2.Canny`, `cv2.distanceTransform`) within 0.01 px
//! per frame and metric, and the edge maps agree pixel for pixel; the same comparison against a
//! perturbed reference (another Canny threshold) fails, so the check can fail. So do the edge maps
//! of synthetic frames made to stress Canny's tie and sector rules (no ../shared needed). Then the report's
//! errors on synthetic frames: a ground truth without edges is noted and left out of the edge
//! mean, a frame of another size is reported by name, the others are scored.

use crate::common;

use depthc::io::depth::{read_depth, DepthFormat};
use depthc::metrics::edges::depth_edges;
use depthc::Tensor;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const FRAMES: [&str; 3] = ["depth_00000", "depth_00050", "depth_00100"];
/// The tolerance, pixels.
const TOLERANCE_PX: f64 = 0.01;

fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("edges-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn depthc(args: &[&str]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_depthc"));
    c.args(args).env(
        "XDG_RUNTIME_DIR",
        std::env::var("XDG_RUNTIME_DIR").unwrap_or("/tmp".into()),
    );
    // `complete` would take a shard from these.
    for v in [
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_COUNT",
        "SLURM_ARRAY_TASK_MIN",
        "SLURM_ARRAY_TASK_MAX",
        "SLURM_ARRAY_TASK_STEP",
        "JOB_COMPLETION_INDEX",
    ] {
        c.env_remove(v);
    }
    c.output().expect("run depthc")
}

fn text(o: &Output) -> String {
    format!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn eval_edges_json(pred: &Path, gt: &Path) -> (Value, Output) {
    let out = depthc(&[
        "eval",
        "--edges",
        "--json",
        "--pred",
        pred.to_str().unwrap(),
        "--gt",
        gt.to_str().unwrap(),
    ]);
    let v = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("eval --edges --json printed no JSON ({e}):\n{}", text(&out)));
    (v, out)
}

/// Writes a `[1, 1, H, W]` map of KITTI-scaled values as a uint16 PNG, unchanged.
fn write_png(path: &Path, t: &Tensor) {
    let bytes = DepthFormat::Kitti.encode(t).unwrap();
    std::fs::write(path, bytes).unwrap();
}

fn hw(t: &Tensor) -> (usize, usize) {
    (t.shape[2], t.shape[3])
}

/// The ground truth's pixels on a fixed pseudo-random 5 % subset (the sparse input of a completion).
fn sparsify(gt: &Tensor) -> Tensor {
    let data = gt
        .data
        .iter()
        .enumerate()
        .map(|(i, &d)| {
            let h = (i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
            if (h >> 40) % 20 == 0 {
                d
            } else {
                0.0
            }
        })
        .collect();
    Tensor::new(gt.shape.clone(), data).unwrap()
}

/// The ground truth moved 2 rows down and 1 column right (its holes with it; 0 where uncovered).
fn shifted(gt: &Tensor) -> Tensor {
    let (h, w) = hw(gt);
    let mut data = vec![0f32; h * w];
    for y in 2..h {
        for x in 1..w {
            data[y * w + x] = gt.data[(y - 2) * w + x - 1];
        }
    }
    Tensor::new(gt.shape.clone(), data).unwrap()
}

/// The per-frame edge figures of a `depthc eval --edges --json` report, by stem.
fn engine_frames(report: &Value) -> Vec<(String, Value)> {
    report["frames"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            let stem = Path::new(f["pred"].as_str().unwrap())
                .file_stem()
                .unwrap()
                .to_string_lossy()
                .into_owned();
            (stem, f["edges"].clone())
        })
        .collect()
}

/// The largest |engine − reference| over the frames and both metrics; panics on a frame or
/// count that differs outright.
fn worst_difference(got: &Value, want: &Value, what: &str) -> f64 {
    let mut worst = 0f64;
    for (stem, e) in engine_frames(got) {
        let w = &want["frames"][&stem];
        for k in ["acc_px", "comp_px"] {
            let (a, b) = (e[k].as_f64(), w[k].as_f64());
            let (Some(a), Some(b)) = (a, b) else {
                panic!("{what} {stem}: {k} missing: engine {e}, reference {w}");
            };
            worst = worst.max((a - b).abs());
        }
    }
    worst
}

#[test]
fn edge_errors_of_nyu_predictions_match_opencv() {
    let needs: Vec<String> = FRAMES.iter().map(|f| format!("data/nyu/{f}.png")).collect();
    let needs: Vec<&str> = needs.iter().map(String::as_str).collect();
    let Some(shared) = common::shared_or_skip(&needs) else {
        return;
    };
    let dir = tmp("nyu");
    // The ground truth: the NYU frames (millimetre PNGs; read as KITTI-scaled values, which
    // changes nothing here: each map is normalised over its own valid pixels).
    let gt_dir = dir.join("gt");
    let sparse_dir = dir.join("sparse");
    let shifted_dir = dir.join("shifted");
    for d in [&gt_dir, &sparse_dir, &shifted_dir] {
        std::fs::create_dir_all(d).unwrap();
    }
    for f in FRAMES {
        let gt = read_depth(&shared.join(format!("data/nyu/{f}.png"))).unwrap();
        write_png(&gt_dir.join(format!("{f}.png")), &gt);
        write_png(&sparse_dir.join(format!("{f}.png")), &sparsify(&gt));
        write_png(&shifted_dir.join(format!("{f}.png")), &shifted(&gt));
    }
    // Predictions with realistic edges: the built-in IP-Basic's completion of a 5 % sample.
    let ipbasic_dir = dir.join("ipbasic");
    let out = depthc(&[
        "complete",
        sparse_dir.to_str().unwrap(),
        "-o",
        ipbasic_dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "depthc complete: {}", text(&out));

    let mut figures = Vec::new();
    for (name, pred_dir) in [("ipbasic", &ipbasic_dir), ("shifted", &shifted_dir)] {
        let got = compare_with_opencv(name, pred_dir, &gt_dir, &dir, 3);
        for (stem, e) in engine_frames(&got) {
            // Real edge errors, neither perfect nor the no-edge value (ε_comp is not truncated).
            let (acc, comp) = (
                e["acc_px"].as_f64().unwrap(),
                e["comp_px"].as_f64().unwrap(),
            );
            assert!(acc > 0.05 && acc < 9.0, "{name} {stem}: acc {acc}");
            assert!(comp > 0.05 && comp != 10.0, "{name} {stem}: comp {comp}");
            figures.push(format!(
                "{name} {stem}: acc {:.4} comp {:.4} px",
                e["acc_px"].as_f64().unwrap(),
                e["comp_px"].as_f64().unwrap()
            ));
        }
        let want: Value =
            serde_json::from_slice(&std::fs::read(dir.join(format!("{name}.json"))).unwrap())
                .unwrap();
        let worst = worst_difference(&got, &want, name);

        // The same comparison against a reference with another high threshold (0.25 for 0.2)
        // must fail: the figures depend on the pipeline's details, not only on the data.
        let perturbed = dir.join(format!("{name}-high025.json"));
        common::python(&[
            "weights-format/tools/edges_opencv.py",
            "--pred",
            pred_dir.to_str().unwrap(),
            "--gt",
            gt_dir.to_str().unwrap(),
            "-o",
            perturbed.to_str().unwrap(),
            "--high",
            "0.25",
        ]);
        let off: Value = serde_json::from_slice(&std::fs::read(&perturbed).unwrap()).unwrap();
        let worst_off = worst_difference(&got, &off, name);
        assert!(
            worst_off > TOLERANCE_PX,
            "{name}: a reference with high threshold 0.25 differs by only {worst_off} px"
        );
        figures.push(format!(
            "{name}: worst |engine - OpenCV| {worst:.2e} px; against high = 0.25: {worst_off:.3} px"
        ));
    }
    eprintln!("{}", figures.join("\n"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs `depthc eval --edges --json` and the OpenCV reference (`DIR/NAME.json`, edge maps in
/// `DIR/NAME-maps/`) on `pred_dir` against `gt_dir` and asserts: `frames` frames with edge errors,
/// the same edge counts, ε_acc / ε_comp (per frame and mean) within [`TOLERANCE_PX`], and the
/// engine's edge maps ([`depth_edges`]) equal to OpenCV's pixel for pixel. Returns the report.
fn compare_with_opencv(
    name: &str,
    pred_dir: &Path,
    gt_dir: &Path,
    dir: &Path,
    frames: u64,
) -> Value {
    let (got, out) = eval_edges_json(pred_dir, gt_dir);
    assert!(out.status.success(), "{name}: {}", text(&out));
    assert_eq!(
        got["edges"]["scored"].as_u64(),
        Some(frames),
        "{name}: {got}"
    );
    let maps = dir.join(format!("{name}-maps"));
    let reference = dir.join(format!("{name}.json"));
    common::python(&[
        "weights-format/tools/edges_opencv.py",
        "--pred",
        pred_dir.to_str().unwrap(),
        "--gt",
        gt_dir.to_str().unwrap(),
        "-o",
        reference.to_str().unwrap(),
        "--edges-out",
        maps.to_str().unwrap(),
    ]);
    let want: Value = serde_json::from_slice(&std::fs::read(&reference).unwrap()).unwrap();
    for (stem, e) in engine_frames(&got) {
        let w = &want["frames"][&stem];
        for k in [
            "gt_edge_pixels",
            "pred_edge_pixels",
            "pred_edge_pixels_near_gt",
        ] {
            assert_eq!(e[k], w[k], "{name} {stem}: {k}: engine {e}, OpenCV {w}");
        }
        for k in ["acc_px", "comp_px"] {
            let (a, b) = (e[k].as_f64().unwrap(), w[k].as_f64().unwrap());
            assert!(
                (a - b).abs() <= TOLERANCE_PX,
                "{name} {stem}: {k} {a} vs OpenCV {b}"
            );
        }
        for (which, dir) in [("gt", gt_dir), ("pred", pred_dir)] {
            let ours = depth_edges(&read_depth(&dir.join(format!("{stem}.png"))).unwrap()).unwrap();
            let theirs = image::open(maps.join(format!("{stem}.{which}.png")))
                .unwrap()
                .to_luma8();
            assert_eq!(
                (theirs.height() as usize, theirs.width() as usize),
                (ours.height, ours.width)
            );
            let differ = ours
                .edges
                .iter()
                .zip(theirs.as_raw())
                .filter(|(&a, &b)| a != (b > 0))
                .count();
            assert_eq!(
                differ,
                0,
                "{name} {stem} {which}: {differ} of {} edge pixels differ from OpenCV's",
                ours.count()
            );
        }
    }
    for k in ["acc_px", "comp_px"] {
        let (a, b) = (
            got["edges"]["mean"][k].as_f64().unwrap(),
            want["mean"][k].as_f64().unwrap(),
        );
        assert!((a - b).abs() <= TOLERANCE_PX, "{name} mean {k}: {a} vs {b}");
    }
    got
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
}

/// A synthetic map that stresses Canny's rules: uniform noise (ties and every gradient
/// direction), a few depth levels in random blocks (plateaus, steps, equal maxima, diagonal
/// corners) or smooth waves with 5 % holes; KITTI-scaled values.
fn stress_map(kind: usize, h: usize, w: usize, rng: &mut Rng) -> Tensor {
    let (fy, fx, phase) = (rng.next() * 0.3, rng.next() * 0.3, rng.next() * 6.0);
    let mut blocks = vec![0f32; h.div_ceil(5) * w.div_ceil(7)];
    for b in blocks.iter_mut() {
        *b = (1 + (rng.next() * 7.0) as u32) as f32 * 31.25;
    }
    let data = (0..h * w)
        .map(|i| {
            let (y, x) = ((i / w) as f64, (i % w) as f64);
            match kind {
                0 => (1.0 + rng.next() * 65534.0).floor() as f32 / 256.0,
                1 => blocks[(i / w) / 5 * w.div_ceil(7) + (i % w) / 7],
                _ if rng.next() < 0.05 => 0.0,
                _ => {
                    (20000.0 + 15000.0 * ((fy * y + phase).sin() + (fx * x).cos())).floor() as f32
                        / 256.0
                }
            }
        })
        .collect();
    Tensor::new(vec![1, 1, h, w], data).unwrap()
}

#[test]
fn edge_maps_of_synthetic_stress_frames_match_opencv() {
    // Odd sizes, 12 frames of the three kinds; needs only python3 with OpenCV.
    let dir = tmp("stress");
    let (pred, gt) = (dir.join("pred"), dir.join("gt"));
    std::fs::create_dir_all(&pred).unwrap();
    std::fs::create_dir_all(&gt).unwrap();
    let mut rng = Rng(0x05EE_D0FE_D6E5);
    for i in 0..12 {
        let (h, w) = (
            17 + (rng.next() * 90.0) as usize,
            23 + (rng.next() * 120.0) as usize,
        );
        write_png(
            &gt.join(format!("f{i:02}.png")),
            &stress_map(i % 3, h, w, &mut rng),
        );
        write_png(
            &pred.join(format!("f{i:02}.png")),
            &stress_map(i % 3, h, w, &mut rng),
        );
    }
    let got = compare_with_opencv("stress", &pred, &gt, &dir, 12);
    let edges: u64 = engine_frames(&got)
        .iter()
        .map(|(_, e)| {
            e["gt_edge_pixels"].as_u64().unwrap() + e["pred_edge_pixels"].as_u64().unwrap()
        })
        .sum();
    assert!(
        edges > 10_000,
        "only {edges} edge pixels in the stress frames"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// A 40x48 map: 2 m left of column `step`, 5 m from it on; `holes` zeroes a corner block.
fn step_map(step: usize, holes: bool) -> Tensor {
    let (h, w) = (40, 48);
    let mut d: Vec<f32> = (0..h * w)
        .map(|i| if i % w < step { 2.0 } else { 5.0 })
        .collect();
    if holes {
        for y in 30..36 {
            for x in 2..9 {
                d[y * w + x] = 0.0;
            }
        }
    }
    Tensor::new(vec![1, 1, h, w], d).unwrap()
}

#[test]
fn eval_edges_reports_frames_without_edges_and_of_other_sizes() {
    let dir = tmp("report");
    let (pred, gt) = (dir.join("pred"), dir.join("gt"));
    std::fs::create_dir_all(&pred).unwrap();
    std::fs::create_dir_all(&gt).unwrap();
    // a: the predicted step 3 columns right of the true one.
    write_png(&gt.join("a.png"), &step_map(20, true));
    write_png(&pred.join("a.png"), &step_map(23, false));
    // b: a flat ground truth: no edges, the frame stays out of the edge mean.
    write_png(
        &gt.join("b.png"),
        &Tensor::new(vec![1, 1, 40, 48], vec![3.0; 40 * 48]).unwrap(),
    );
    write_png(&pred.join("b.png"), &step_map(20, false));
    // c: a prediction of another size.
    write_png(&gt.join("c.png"), &step_map(20, false));
    write_png(
        &pred.join("c.png"),
        &Tensor::new(vec![1, 1, 39, 48], vec![2.0; 39 * 48]).unwrap(),
    );

    let (v, out) = eval_edges_json(&pred, &gt);
    assert!(
        !out.status.success(),
        "the size mismatch must fail: {}",
        text(&out)
    );
    let frames = v["frames"].as_array().unwrap();
    let a = &frames[0]["edges"];
    // One edge column each (the left one of the blurred step's two equal maxima: 19 and 22),
    // rows 1..39 of the ground truth except next to the holes; 3 px apart.
    assert_eq!(a["acc_px"].as_f64(), Some(3.0), "{a}");
    assert_eq!(a["comp_px"].as_f64(), Some(3.0), "{a}");
    assert_eq!(a["pred_edge_pixels"].as_u64(), Some(38), "{a}");
    assert_eq!(
        frames[1]["edges"]["note"]
            .as_str()
            .map(|s| s.contains("no ground-truth edges")),
        Some(true),
        "{}",
        frames[1]
    );
    assert!(
        frames[1]["metrics"].is_object(),
        "b's depth metrics still count"
    );
    let c = frames[2]["error"].as_str().unwrap();
    assert!(c.contains("c.png") && c.contains("does not match"), "{c}");
    assert_eq!(v["edges"]["scored"].as_u64(), Some(1), "{v}");
    assert_eq!(v["edges"]["unscored"], serde_json::json!(["b.png"]));
    assert_eq!(v["edges"]["mean"]["acc_px"].as_f64(), Some(3.0));

    // The table: both columns, the note, the error on stderr.
    let out = depthc(&[
        "eval",
        "--edges",
        "--pred",
        pred.to_str().unwrap(),
        "--gt",
        gt.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stdout.contains("acc px") && stdout.contains("comp px"),
        "{stdout}"
    );
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("b.png") && l.contains("no GT edges")),
        "{stdout}"
    );
    assert!(
        stdout.contains("mean of 1 frames; left out, no ground-truth edges: b.png"),
        "{stdout}"
    );
    assert!(stderr.contains("error: c.png"), "{stderr}");
    // Without --edges the report has no edge figures.
    let out = depthc(&[
        "eval",
        "--json",
        "--pred",
        pred.join("a.png").to_str().unwrap(),
        "--gt",
        gt.join("a.png").to_str().unwrap(),
    ]);
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(
        v.get("edges").is_none() && v["frames"][0].get("edges").is_none(),
        "{v}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
