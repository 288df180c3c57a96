//! `depthc project`: hand-made points and calibration with known pixels and depths, both
//! calibration layouts, error messages, and the density of the real KITTI scans in ../shared.

use crate::common;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("project-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn project(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_depthc"))
        .arg("project")
        .args(args)
        .output()
        .expect("run depthc project")
}

fn write_bin(path: &Path, points: &[[f32; 4]]) {
    let bytes: Vec<u8> = points
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    std::fs::write(path, bytes).unwrap();
}

/// (width, height, raw uint16 values).
fn read_png(path: &Path) -> (u32, u32, Vec<u16>) {
    let img = image::open(path).unwrap().to_luma16();
    (img.width(), img.height(), img.into_raw())
}

// Camera: f = 100, principal point (50, 20); LiDAR axes (x forward, y left, z up) turned into
// camera axes (x right, y down, z forward), same origin. Image 100x40.
const P2: &str = "100 0 50 0 0 100 20 0 0 0 1 0";
const R0: &str = "1 0 0 0 1 0 0 0 1";
const TR: &str = "0 -1 0 0 0 0 -1 0 1 0 0 0";

/// Points (LiDAR frame) and where they must land: camera (x, y, z) = (−y, −z, x),
/// pixel = (round(50 + 100 x/z), round(20 + 100 y/z)).
fn points() -> Vec<[f32; 4]> {
    vec![
        [20.0, 0.0, 0.0, 0.5],   // (50, 20) at 20 m — loses to the next point
        [10.0, 0.0, 0.0, 0.5],   // (50, 20) at 10 m — nearest wins
        [-5.0, 0.0, 0.0, 0.5],   // behind the camera: x/z would also give (50, 20)
        [5.0, -1.0, 0.5, 0.5],   // cam (1, -0.5, 5): (70, 10) at 5 m
        [8.0, -1.0, 0.0, 0.5],   // cam (1, 0, 8): (62.5 -> 63, 20) at 8 m
        [4.0, 0.0, -0.5, 0.5],   // cam (0, 0.5, 4): (50, 32.5 -> 33) at 4 m
        [4.0, 0.0, 0.0, 0.5],    // (50, 20) at 4 m: arrives last, is nearer: wins
        [10.0, -10.0, 0.0, 0.5], // cam x = 10: u = 150, outside
        [10.0, 0.0, 2.5, 0.5],   // v = 20 - 25 < 0, outside
        [2.0, 0.5, 0.0, 0.5],    // cam (-0.5, 0, 2): (25, 20) at 2 m
        [2.0, 0.0, -0.3, 0.5],   // v = 20 + 15 = 35 at 2 m
    ]
}

fn expected() -> Vec<(u32, u32, u16)> {
    vec![
        (50, 20, 4 * 256),
        (70, 10, 5 * 256),
        (63, 20, 8 * 256),
        (50, 33, 4 * 256),
        (25, 20, 2 * 256),
        (50, 35, 2 * 256),
    ]
}

fn check_map(path: &Path) {
    let (w, h, raw) = read_png(path);
    assert_eq!((w, h), (100, 40));
    let want = expected();
    for (u, v, d) in &want {
        assert_eq!(raw[(v * w + u) as usize], *d, "pixel ({u}, {v})");
    }
    let nonzero = raw.iter().filter(|&&d| d > 0).count();
    assert_eq!(nonzero, want.len(), "only the expected pixels have depth");
}

#[test]
fn project_hand_made_points_object_calib() {
    let dir = tmp("object");
    let (scan, calib, out) = (
        dir.join("scan.bin"),
        dir.join("calib.txt"),
        dir.join("sparse.png"),
    );
    write_bin(&scan, &points());
    std::fs::write(
        &calib,
        format!("P0: {P2}\nP2: {P2}\nR0_rect: {R0}\nTr_velo_to_cam: {TR}\n"),
    )
    .unwrap();
    let o = project(&[
        scan.to_str().unwrap(),
        "--calib",
        calib.to_str().unwrap(),
        "--image-size",
        "100x40",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("11 points, 10 in front of the camera, 8 in the image, 6 pixels"),
        "{stdout}"
    );
    check_map(&out);
}

#[test]
fn project_hand_made_points_raw_calib_pair() {
    let dir = tmp("raw");
    let (scan, v2c, c2c, out) = (
        dir.join("scan.bin"),
        dir.join("calib_velo_to_cam.txt"),
        dir.join("calib_cam_to_cam.txt"),
        dir.join("sparse.png"),
    );
    write_bin(&scan, &points());
    std::fs::write(
        &v2c,
        "calib_time: 15-Mar-2012 11:37:16\nR: 0 -1 0 0 0 -1 1 0 0\nT: 0 0 0\ndelta_f: 0 0\n",
    )
    .unwrap();
    std::fs::write(&c2c, format!("calib_time: 09-Jan-2012 13:57:47\nS_rect_02: 100 40\nR_rect_00: {R0}\nP_rect_02: {P2}\n")).unwrap();
    // Image size from S_rect_02.
    let o = project(&[
        scan.to_str().unwrap(),
        "--calib",
        v2c.to_str().unwrap(),
        "--calib-cam",
        c2c.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    check_map(&out);
    // Without the camera file: an error that says what is missing.
    let o = project(&[
        scan.to_str().unwrap(),
        "--calib",
        v2c.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--calib-cam"));
}

#[test]
fn project_rejects_bad_scan_and_missing_key() {
    let dir = tmp("errors");
    let (scan, calib, out) = (
        dir.join("broken.bin"),
        dir.join("calib.txt"),
        dir.join("sparse.png"),
    );
    std::fs::write(&scan, [0u8; 17]).unwrap();
    std::fs::write(
        &calib,
        format!("P2: {P2}\nR0_rect: {R0}\nTr_velo_to_cam: {TR}\n"),
    )
    .unwrap();
    let o = project(&[
        scan.to_str().unwrap(),
        "--calib",
        calib.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("broken.bin") && e.contains("multiple of 16"),
        "{e}"
    );

    write_bin(&scan, &points());
    std::fs::write(&calib, format!("P2: {P2}\nR0_rect: {R0}\n")).unwrap();
    let o = project(&[
        scan.to_str().unwrap(),
        "--calib",
        calib.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("calib.txt") && e.contains("'Tr_velo_to_cam'") && e.contains("missing"),
        "{e}"
    );

    std::fs::write(
        &calib,
        "P2: 1 2 3\nR0_rect: 1 0 0 0 1 0 0 0 1\nTr_velo_to_cam: 0 -1 0 0 0 0 -1 0 1 0 0 0\n",
    )
    .unwrap();
    let o = project(&[
        scan.to_str().unwrap(),
        "--calib",
        calib.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("'P2' has 3 values, expected 12"), "{e}");

    std::fs::write(
        &calib,
        format!("P2: {P2}\nR0_rect: {R0}\nTr_velo_to_cam: {TR}\n"),
    )
    .unwrap();
    let o = project(&[
        scan.to_str().unwrap(),
        "--calib",
        calib.to_str().unwrap(),
        "--image-size",
        "100",
        "-o",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--image-size"));
}

#[test]
fn project_real_kitti_scans_density() {
    let Some(shared) = common::shared_or_skip(&[
        "data/lidar/velodyne/000003.bin",
        "data/lidar/velodyne/000006.bin",
        "data/lidar/calib",
        "data/lidar/image_2",
    ]) else {
        return;
    };
    let lidar = shared.join("data/lidar");
    let dir = tmp("real");
    for (name, size) in [("000003", (1242, 375)), ("000006", (1238, 374))] {
        let out = dir.join(format!("{name}.png"));
        let calib = lidar.join(format!("calib/{name}.txt"));
        let scan = lidar.join(format!("velodyne/{name}.bin"));
        let o = project(&[
            scan.to_str().unwrap(),
            "--calib",
            calib.to_str().unwrap(),
            "-o",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let (w, h, raw) = read_png(&out);
        // Size from image_2/<name>.png beside calib/.
        assert_eq!((w, h), size, "{name}: image size");
        let valid: Vec<f64> = raw
            .iter()
            .filter(|&&d| d > 0)
            .map(|&d| d as f64 / 256.0)
            .collect();
        let density = valid.len() as f64 / (w * h) as f64;
        eprintln!(
            "{name}: density {:.2}% ({} pixels)",
            100.0 * density,
            valid.len()
        );
        assert!((0.02..0.08).contains(&density), "{name}: density {density}");
        // Plausible depths: a street scene, nothing nearer than the front of the car.
        let (lo, hi) = valid
            .iter()
            .fold((f64::MAX, 0f64), |(lo, hi), &d| (lo.min(d), hi.max(d)));
        assert!(lo > 1.0 && hi < 120.0, "{name}: depths {lo}..{hi}");
        // LiDAR rows: nothing in the upper part of the image (the top beam is +2°).
        let top_rows = raw[..(w * h / 4) as usize]
            .iter()
            .filter(|&&d| d > 0)
            .count();
        assert!(
            top_rows * 100 < valid.len(),
            "{name}: {top_rows} points in the top quarter"
        );
    }
}
