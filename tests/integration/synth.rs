//! `depthc synth`: determinism (same seed → byte-identical files), seeds matter, the sparse LiDAR
//! depth agrees with the dense ground truth, plausible densities, and calib.txt + velodyne .bin
//! reproduce the sparse map through `depthc project`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("synth-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn depthc(args: &[&str]) -> Output {
    let o = Command::new(env!("CARGO_BIN_EXE_depthc"))
        .args(args)
        .output()
        .expect("run depthc");
    assert!(
        o.status.success(),
        "depthc {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

fn synth(dir: &Path, seed: u64, frames: u64, extra: &[&str]) {
    let (seed, frames) = (seed.to_string(), frames.to_string());
    let mut args = vec![
        "synth",
        "-o",
        dir.to_str().unwrap(),
        "--frames",
        &frames,
        "--seed",
        &seed,
    ];
    args.extend_from_slice(extra);
    depthc(&args);
}

/// Every file under `dir`, relative path → bytes, sorted.
fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(dir).unwrap().display().to_string(),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}

fn depth(path: &Path) -> (usize, usize, Vec<f64>) {
    let img = image::open(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .to_luma16();
    let (w, h) = (img.width() as usize, img.height() as usize);
    (
        w,
        h,
        img.into_raw()
            .into_iter()
            .map(|v| v as f64 / 256.0)
            .collect(),
    )
}

const SMALL: &[&str] = &["--size", "310x94"];

#[test]
fn synth_same_seed_is_byte_identical_and_seeds_differ() {
    let (a, b, c) = (tmp("a"), tmp("b"), tmp("c"));
    synth(&a, 7, 2, SMALL);
    synth(&b, 7, 2, SMALL);
    synth(&c, 8, 2, SMALL);
    let (fa, fb, fc) = (files(&a), files(&b), files(&c));
    let names: Vec<&str> = fa.iter().map(|(n, _)| n.as_str()).collect();
    for want in [
        "calib.txt",
        "groundtruth/000000.png",
        "groundtruth/000001.png",
        "image/000001.png",
        "velodyne_raw/000001.png",
    ] {
        assert!(names.contains(&want), "{want} missing from {names:?}");
    }
    assert_eq!(fa.len(), 7);
    for ((na, da), (nb, db)) in fa.iter().zip(&fb) {
        assert_eq!(na, nb);
        assert!(da == db, "{na} differs between two runs with the same seed");
    }
    for ((na, da), (_, dc)) in fa.iter().zip(&fc) {
        if na != "calib.txt" {
            assert!(da != dc, "{na} is the same for seeds 7 and 8");
        }
    }
    // Frames of one sequence differ too.
    let get = |f: &[(String, Vec<u8>)], n: &str| f.iter().find(|(m, _)| m == n).unwrap().1.clone();
    assert!(get(&fa, "image/000000.png") != get(&fa, "image/000001.png"));
    let (w, h, _) = depth(&a.join("groundtruth/000000.png"));
    assert_eq!((w, h), (310, 94));
}

/// Agreement statistics of a sparse map with the ground truth where both have depth.
fn agreement(dir: &Path, frame: &str) -> (f64, f64, f64, usize) {
    let (w, h, sparse) = depth(&dir.join(format!("velodyne_raw/{frame}.png")));
    let (gw, gh, gt) = depth(&dir.join(format!("groundtruth/{frame}.png")));
    assert_eq!((w, h), (gw, gh));
    let both: Vec<(f64, f64)> = sparse
        .iter()
        .zip(&gt)
        .filter(|(s, g)| **s > 0.0 && **g > 0.0)
        .map(|(&s, &g)| (s, g))
        .collect();
    let sparse_valid = sparse.iter().filter(|&&s| s > 0.0).count();
    let density = sparse_valid as f64 / (w * h) as f64;
    // Range noise σ = 2 cm: 4σ plus the PNG step.
    let close = both
        .iter()
        .filter(|(s, g)| (s - g).abs() <= 0.08 + 1.0 / 256.0)
        .count() as f64
        / both.len() as f64;
    // The point lands anywhere in its pixel, the ground truth is at the pixel centre: on slanted
    // surfaces the true depth at the point lies between the neighbouring centres' depths.
    let mut bracketed = 0usize;
    for v in 0..h {
        for u in 0..w {
            let s = sparse[v * w + u];
            if s <= 0.0 || gt[v * w + u] <= 0.0 {
                continue;
            }
            let (mut lo, mut hi) = (f64::MAX, f64::MIN);
            for y in v.saturating_sub(1)..(v + 2).min(h) {
                for x in u.saturating_sub(1)..(u + 2).min(w) {
                    let g = gt[y * w + x];
                    if g > 0.0 {
                        lo = lo.min(g);
                        hi = hi.max(g);
                    }
                }
            }
            if s >= lo - 0.08 - 1.0 / 256.0 && s <= hi + 0.08 + 1.0 / 256.0 {
                bracketed += 1;
            }
        }
    }
    (
        density,
        close,
        bracketed as f64 / both.len() as f64,
        both.len(),
    )
}

#[test]
fn synth_sparse_agrees_with_ground_truth_small() {
    let dir = tmp("small");
    synth(&dir, 3, 2, SMALL);
    for frame in ["000000", "000001"] {
        let (density, close, bracketed, n) = agreement(&dir, frame);
        eprintln!("310x94 {frame}: density {:.2}%, {n} pixels with both, {:.1}% within 4σ, {:.1}% within 4σ of the 3x3 range", 100.0 * density, 100.0 * close, 100.0 * bracketed);
        assert!(n > 1000, "{frame}: only {n} pixels with both");
        // Occlusion seen from the LiDAR's viewpoint (0.27 m behind the camera) accounts for the rest.
        assert!(bracketed >= 0.96, "{frame}: {bracketed}");
        // The resampled camera keeps the LiDAR's 64 beams: denser than at full size.
        assert!((0.08..0.3).contains(&density), "{frame}: density {density}");
    }
    let calib = std::fs::read_to_string(dir.join("calib.txt")).unwrap();
    assert!(
        calib.contains("S_rect_02: 310 94") && calib.contains("\nfx: ") && calib.contains("\ncy: "),
        "{calib}"
    );
}

#[test]
fn synth_full_size_density_agreement_and_project_roundtrip() {
    let dir = tmp("full");
    synth(&dir, 11, 1, &["--velodyne"]);
    let (density, close, bracketed, n) = agreement(&dir, "000000");
    eprintln!("1242x375: density {:.2}%, {n} pixels with both, {:.1}% within 4σ, {:.1}% within 4σ of the 3x3 range", 100.0 * density, 100.0 * close, 100.0 * bracketed);
    let (w, h, gt) = depth(&dir.join("groundtruth/000000.png"));
    assert_eq!((w, h), (1242, 375));
    let gt_density = gt.iter().filter(|&&g| g > 0.0).count() as f64 / gt.len() as f64;
    eprintln!("ground truth density {:.1}%", 100.0 * gt_density);
    assert!((0.03..0.06).contains(&density), "sparse density {density}");
    assert!(
        close >= 0.88 && bracketed >= 0.97,
        "agreement {close} {bracketed}"
    );
    assert!(gt_density > 0.5, "ground truth density {gt_density}");
    let calib = std::fs::read_to_string(dir.join("calib.txt")).unwrap();
    for line in [
        "fx: 721.5377",
        "fy: 721.5377",
        "cx: 609.5593",
        "cy: 172.854",
        "S_rect_02: 1242 375",
    ] {
        assert!(
            calib.lines().any(|l| l == line),
            "calib.txt lacks '{line}':\n{calib}"
        );
    }
    // The written calibration and scan reproduce the sparse map exactly.
    let out = dir.join("projected.png");
    depthc(&[
        "project",
        dir.join("velodyne/000000.bin").to_str().unwrap(),
        "--calib",
        dir.join("calib.txt").to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(
        std::fs::read(&out).unwrap() == std::fs::read(dir.join("velodyne_raw/000000.png")).unwrap()
    );
}
