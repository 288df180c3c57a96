//! `depthc eval` against an independent computation of the KITTI metrics on tiny hand-made
//! depth PNGs, and on the real KITTI frame K1 from ../shared.

use crate::common;

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("eval-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Writes metres (rows) as a KITTI uint16 PNG; values must be multiples of 1/256.
fn write_png(path: &Path, rows: &[&[f64]]) {
    let (h, w) = (rows.len(), rows[0].len());
    let raw: Vec<u16> = rows
        .iter()
        .flat_map(|r| r.iter().map(|&m| (m * 256.0) as u16))
        .collect();
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w as u32, h as u32, raw)
        .unwrap()
        .save(path)
        .unwrap();
}

fn eval(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_depthc"))
        .arg("eval")
        .args(args)
        .output()
        .expect("run depthc eval")
}

fn eval_json(pred: &Path, gt: &Path, extra: &[&str]) -> (Value, Output) {
    let mut args = vec![
        "--pred",
        pred.to_str().unwrap(),
        "--gt",
        gt.to_str().unwrap(),
        "--json",
    ];
    args.extend_from_slice(extra);
    let out = eval(&args);
    let v: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "eval --json printed no JSON ({e}):\n{}\n{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        )
    });
    (v, out)
}

/// The metrics, computed here from (prediction, ground truth) pairs of the scored pixels; a
/// prediction of 0 means "nothing predicted": depth error g, inverse error 1/g.
struct Want {
    mae_mm: f64,
    rmse_mm: f64,
    imae: f64,
    irmse: f64,
    rel: f64,
    d: [f64; 3],
}

fn want(pairs: &[(f64, f64)]) -> Want {
    let n = pairs.len() as f64;
    let abs: Vec<f64> = pairs.iter().map(|&(p, g)| (p - g).abs()).collect();
    let inv: Vec<f64> = pairs
        .iter()
        .map(|&(p, g)| {
            if p > 0.0 {
                (1.0 / p - 1.0 / g).abs()
            } else {
                1.0 / g
            }
        })
        .collect();
    let ratio: Vec<f64> = pairs
        .iter()
        .map(|&(p, g)| {
            if p > 0.0 {
                f64::max(p / g, g / p)
            } else {
                f64::INFINITY
            }
        })
        .collect();
    let delta = |t: f64| ratio.iter().filter(|&&r| r < t).count() as f64 / n;
    Want {
        mae_mm: 1000.0 * abs.iter().sum::<f64>() / n,
        rmse_mm: 1000.0 * (abs.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
        imae: 1000.0 * inv.iter().sum::<f64>() / n,
        irmse: 1000.0 * (inv.iter().map(|e| e * e).sum::<f64>() / n).sqrt(),
        rel: pairs
            .iter()
            .zip(&abs)
            .map(|(&(_, g), e)| e / g)
            .sum::<f64>()
            / n,
        d: [delta(1.25), delta(1.25f64.powi(2)), delta(1.25f64.powi(3))],
    }
}

fn check(case: &str, m: &Value, w: &Want, pixels: u64) {
    let close = |k: &str, want: f64| {
        let got = m[k]
            .as_f64()
            .unwrap_or_else(|| panic!("{case}: no '{k}' in {m}"));
        assert!(
            (got - want).abs() <= 1e-9 * want.abs().max(1.0),
            "{case}: {k} = {got}, want {want}"
        );
    };
    assert_eq!(m["pixels"].as_u64(), Some(pixels), "{case}: pixels");
    close("mae_mm", w.mae_mm);
    close("rmse_mm", w.rmse_mm);
    close("imae_per_km", w.imae);
    close("irmse_per_km", w.irmse);
    close("rel", w.rel);
    close("delta1", w.d[0]);
    close("delta2", w.d[1]);
    close("delta3", w.d[2]);
}

// Ground truth and a sparse prediction, 3x4 (metres; 0 = none).
const GT: [&[f64]; 3] = [
    &[0.0, 0.0, 0.0, 0.0],
    &[2.0, 4.0, 0.0, 8.0],
    &[10.0, 0.0, 6.0, 16.0],
];
const PRED: [&[f64]; 3] = [
    &[0.0, 0.0, 0.0, 0.0],
    &[0.0, 3.0, 0.0, 6.0],
    &[9.0, 0.0, 0.0, 4.0],
];

#[test]
fn eval_fills_like_the_devkit_and_matches_hand_computation() {
    let dir = tmp("fill");
    let (p, g) = (dir.join("pred.png"), dir.join("gt.png"));
    write_png(&g, &GT);
    write_png(&p, &PRED);
    // The devkit's fill, by hand: row 1 = [3 (left edge), 3, min(3, 6) = 3, 6];
    // row 2 = [9, min(9, 4) = 4, 4, 4]; row 0 (empty, top) copies row 1.
    // Scored (pred, gt): (3,2) (3,4) (6,8) | (9,10) (4,6) (4,16).
    let pairs = [
        (3.0, 2.0),
        (3.0, 4.0),
        (6.0, 8.0),
        (9.0, 10.0),
        (4.0, 6.0),
        (4.0, 16.0),
    ];
    let w = want(&pairs);
    assert!((w.mae_mm - 19.0 / 6.0 * 1000.0).abs() < 1e-9); // errors 1+1+2+1+2+12 = 19 m over 6 pixels
    assert_eq!(w.d, [1.0 / 6.0, 5.0 / 6.0, 5.0 / 6.0]); // ratios 1.5, 1.33, 1.33, 1.11, 1.5, 4
    let (v, out) = eval_json(&p, &g, &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(v["fill"], Value::Bool(true));
    let m = &v["frames"][0]["metrics"];
    check("filled", m, &w, 6);
    assert!((m["coverage"].as_f64().unwrap() - 4.0 / 6.0).abs() < 1e-12);
    check("mean", &v["mean"], &w, 6);
}

#[test]
fn eval_no_fill_scores_missing_predictions_as_nothing() {
    let dir = tmp("nofill");
    let (p, g) = (dir.join("pred.png"), dir.join("gt.png"));
    write_png(&g, &GT);
    write_png(&p, &PRED);
    // Missing at gt 2 and gt 6: error = g (MAE 24/6 m), inverse error = 1/g.
    let pairs = [
        (0.0, 2.0),
        (3.0, 4.0),
        (6.0, 8.0),
        (9.0, 10.0),
        (0.0, 6.0),
        (4.0, 16.0),
    ];
    let w = want(&pairs);
    assert!((w.mae_mm - 4000.0).abs() < 1e-9);
    let (v, out) = eval_json(&p, &g, &["--no-fill"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(v["fill"], Value::Bool(false));
    check("no-fill", &v["frames"][0]["metrics"], &w, 6);
    assert_eq!(v["frames"][0]["metrics"]["unfilled"].as_u64(), Some(2));
}

#[test]
fn eval_means_over_frames_and_reports_a_size_mismatch_per_frame() {
    let dir = tmp("dirs");
    let (pd, gd) = (dir.join("pred"), dir.join("gt"));
    std::fs::create_dir_all(&pd).unwrap();
    std::fs::create_dir_all(&gd).unwrap();
    // a: 1x2, pred 1 vs gt 2 and 5 vs 4 -> MAE 1 m. b: a size mismatch. c: exact.
    write_png(&gd.join("a.png"), &[&[2.0, 4.0]]);
    write_png(&pd.join("a.png"), &[&[1.0, 5.0]]);
    write_png(&gd.join("b.png"), &[&[2.0, 4.0]]);
    write_png(&pd.join("b.png"), &[&[2.0, 4.0, 1.0]]);
    write_png(&gd.join("c.png"), &[&[8.0], &[8.0]]);
    write_png(&pd.join("c.png"), &[&[8.0], &[8.0]]);
    let (v, out) = eval_json(&pd, &gd, &[]);
    assert!(
        !out.status.success(),
        "a frame failed: the exit status must say so"
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("1 of 3 frames"), "stderr: {stderr}");
    assert_eq!(
        (v["scored"].as_u64(), v["failed"].as_u64()),
        (Some(2), Some(1))
    );
    let frames = v["frames"].as_array().unwrap();
    assert!(frames[0]["pred"].as_str().unwrap().ends_with("a.png"));
    let err = frames[1]["error"].as_str().expect("b.png has an error");
    assert!(
        err.contains("b.png") && err.contains("does not match"),
        "{err}"
    );
    assert!(frames[1].get("metrics").is_none());
    // Plain mean over the two scored frames: MAE (1000 + 0) / 2, RMSE (1000 + 0) / 2.
    let wa = want(&[(1.0, 2.0), (5.0, 4.0)]);
    check("a", &frames[0]["metrics"], &wa, 2);
    assert!((v["mean"]["mae_mm"].as_f64().unwrap() - 500.0).abs() < 1e-9);
    assert!((v["mean"]["rmse_mm"].as_f64().unwrap() - 500.0).abs() < 1e-9);
    assert!((v["mean"]["rel"].as_f64().unwrap() - (0.5 + 0.25) / 2.0 / 2.0).abs() < 1e-12);
    // The table output names the failing frame too.
    let out = eval(&["--pred", pd.to_str().unwrap(), "--gt", gd.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("b.png"));
    assert!(String::from_utf8_lossy(&out.stdout).contains("mean of 2 frames"));
}

#[test]
fn eval_rejects_different_file_counts_and_bad_crop() {
    let dir = tmp("counts");
    let (pd, gd) = (dir.join("pred"), dir.join("gt"));
    std::fs::create_dir_all(&pd).unwrap();
    std::fs::create_dir_all(&gd).unwrap();
    write_png(&gd.join("a.png"), &[&[2.0]]);
    write_png(&gd.join("b.png"), &[&[2.0]]);
    write_png(&pd.join("a.png"), &[&[2.0]]);
    // Paired by name: b has no prediction and is listed, not scored.
    let out = eval(&["--pred", pd.to_str().unwrap(), "--gt", gd.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("have no prediction and are not scored: b")
    );
    // A prediction without ground truth of its name, and counts that differ: an error naming it.
    write_png(&pd.join("c.png"), &[&[2.0]]);
    write_png(&pd.join("d.png"), &[&[2.0]]);
    let out = eval(&["--pred", pd.to_str().unwrap(), "--gt", gd.to_str().unwrap()]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("3 prediction files but 2 ground-truth files")
            && stderr.contains("no ground truth named like c, d"),
        "{stderr}"
    );
    let out = eval(&[
        "--pred",
        pd.to_str().unwrap(),
        "--gt",
        pd.to_str().unwrap(),
        "--crop",
        "nyu",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown crop 'nyu'"));
    // --crop kitti on a frame smaller than 352x1216 is a per-frame error, not a panic.
    let out = eval(&[
        "--pred",
        pd.to_str().unwrap(),
        "--gt",
        pd.to_str().unwrap(),
        "--crop",
        "kitti",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("smaller than the crop"));
}

#[test]
fn eval_real_kitti_frame() {
    let Some(shared) = common::shared_or_skip(&[
        "data/kitti/groundtruth/K1.png",
        "data/kitti/velodyne_raw/K1.png",
    ]) else {
        return;
    };
    let kitti = shared.join("data/kitti");
    let gt = kitti.join("groundtruth/K1.png");
    let (v, out) = eval_json(&gt, &gt, &[]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m = &v["frames"][0]["metrics"];
    for k in ["mae_mm", "rmse_mm", "imae_per_km", "irmse_per_km", "rel"] {
        assert_eq!(m[k].as_f64(), Some(0.0), "K1 vs itself: {k}");
    }
    assert_eq!(m["delta1"].as_f64(), Some(1.0));
    let pixels = m["pixels"].as_u64().unwrap();
    // ~19% of 1242x375 have ground truth.
    assert!(
        (60_000..130_000).contains(&pixels),
        "K1 ground truth pixels {pixels}"
    );

    // The raw LiDAR scan as a "prediction": filled as the devkit does, it is a crude completion.
    let (v, out) = eval_json(
        &kitti.join("velodyne_raw/K1.png"),
        &gt,
        &["--crop", "kitti"],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m = &v["frames"][0]["metrics"];
    let f = |k: &str| m[k].as_f64().unwrap();
    eprintln!("K1 velodyne_raw vs groundtruth (filled, crop kitti): {m}");
    assert_eq!(
        m["pixels"].as_u64(),
        Some(pixels),
        "the crop keeps every K1 ground-truth pixel"
    );
    assert!(
        (1000.0..4000.0).contains(&f("mae_mm")),
        "MAE {}",
        f("mae_mm")
    );
    assert!(
        (f("mae_mm")..12_000.0).contains(&f("rmse_mm")),
        "RMSE {}",
        f("rmse_mm")
    );
    assert!(
        (1.0..20.0).contains(&f("imae_per_km"))
            && (f("imae_per_km")..40.0).contains(&f("irmse_per_km"))
    );
    assert!(
        (0.7..1.0).contains(&f("delta1"))
            && f("delta1") <= f("delta2")
            && f("delta2") <= f("delta3")
    );
    // The scan covers some of the ground-truth pixels (they are mostly the same points).
    assert!(
        (0.05..0.4).contains(&f("coverage")),
        "coverage {}",
        f("coverage")
    );
    // The devkit's fill leaves rows that are empty between non-empty rows empty: a few such
    // pixels exist in K1's scan; they are scored as "nothing predicted".
    assert!(
        m["unfilled"].as_u64().unwrap() * 1000 < pixels,
        "unfilled {}",
        m["unfilled"]
    );

    // Unfilled, the missing 85% count fully: far worse.
    let (v, _) = eval_json(&kitti.join("velodyne_raw/K1.png"), &gt, &["--no-fill"]);
    assert!(v["frames"][0]["metrics"]["mae_mm"].as_f64().unwrap() > 5.0 * f("mae_mm"));
}
