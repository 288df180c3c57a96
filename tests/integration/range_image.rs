//! `depthc range-image`: the real scans in ../shared projected by the CLI agree with an independent
//! numpy projection (weights-format/tools/range_image_numpy.py), the PLY written back holds every
//! projected point (read by `plyfile`, an independent reader), and bad input is refused by name.

use crate::common;

use depthc::io::range_image::{RangeImage, RangeProjection, INTENSITY, MASK, RANGE, X, Y, Z};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("range-image-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn depthc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_depthc"))
        .arg("range-image")
        .args(args)
        .output()
        .expect("run depthc range-image")
}

fn ok(out: Output) -> String {
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "depthc range-image failed:\n{text}");
    text
}

fn failure(out: Output) -> String {
    assert!(!out.status.success(), "expected a failure");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

fn f32s(t: &safetensors::tensor::TensorView) -> Vec<f32> {
    bytemuck::pod_collect_to_vec(t.data())
}

fn i32s(t: &safetensors::tensor::TensorView) -> Vec<i32> {
    bytemuck::pod_collect_to_vec(t.data())
}

#[test]
fn real_scans_match_numpy_and_round_trip_through_ply() {
    let Some(shared) = common::shared_or_skip(&["data/lidar/velodyne"]) else {
        return;
    };
    let dir = tmp("real");
    let mut scans: Vec<PathBuf> = std::fs::read_dir(shared.join("data/lidar/velodyne"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "bin"))
        .collect();
    scans.sort();
    assert!(
        !scans.is_empty(),
        "no .bin scans in ../shared/data/lidar/velodyne"
    );
    let proj = RangeProjection::default();
    for scan in &scans {
        let stem = scan.file_stem().unwrap().to_string_lossy().to_string();
        let exr = dir.join(format!("{stem}.exr"));
        let ply = dir.join(format!("{stem}.ply"));
        let reference = dir.join(format!("{stem}.ref.safetensors"));
        ok(depthc(&[
            scan.to_str().unwrap(),
            "-o",
            exr.to_str().unwrap(),
        ]));
        assert!(
            exr.with_extension("png").is_file(),
            "no preview beside {}",
            exr.display()
        );
        ok(depthc(&[
            exr.to_str().unwrap(),
            "-o",
            ply.to_str().unwrap(),
        ]));
        common::python(&[
            "weights-format/tools/range_image_numpy.py",
            scan.to_str().unwrap(),
            ply.to_str().unwrap(),
            reference.to_str().unwrap(),
        ]);
        let bytes = std::fs::read(&reference).unwrap();
        let refs = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let (ref_row, ref_col) = (
            i32s(&refs.tensor("row").unwrap()),
            i32s(&refs.tensor("col").unwrap()),
        );
        let (ref_range, ref_mask) = (
            f32s(&refs.tensor("range").unwrap()),
            f32s(&refs.tensor("mask").unwrap()),
        );
        let ply_points = f32s(&refs.tensor("ply").unwrap());

        // Per point: the pixel the engine's rule gives vs numpy's.
        let points = depthc::io::lidar::read_velodyne_bin(scan).unwrap();
        let same_pixel = points
            .iter()
            .zip(ref_row.iter().zip(&ref_col))
            .filter(|(p, (&r, &c))| {
                let [x, y, z] = [p[0] as f64, p[1] as f64, p[2] as f64];
                let range = (x * x + y * y + z * z).sqrt();
                r >= 0 && proj.row(z, range) == r as usize && proj.column(x, y) == c as usize
            })
            .count();
        let point_share = same_pixel as f64 / points.len() as f64;

        // Per pixel: the image written by the CLI vs numpy's image.
        let img = RangeImage::decode_exr(&std::fs::read(&exr).unwrap(), "exr").unwrap();
        assert_eq!((img.height, img.width), (64, 2048));
        let pixels = img.height * img.width;
        let agree = (0..pixels)
            .filter(|&px| {
                img.planes[MASK][px] == ref_mask[px]
                    && (img.planes[RANGE][px] - ref_range[px]).abs() <= 1e-3
            })
            .count();
        let pixel_share = agree as f64 / pixels as f64;
        eprintln!(
            "{stem}: {} points, same pixel {:.4}%; {} pixels filled, mask and range (≤ 1 mm) agree on {:.4}% of {pixels}",
            points.len(),
            100.0 * point_share,
            img.planes[MASK].iter().filter(|&&m| m > 0.5).count(),
            100.0 * pixel_share
        );
        assert!(
            point_share >= 0.999,
            "{stem}: same pixel for {:.4}% of points",
            100.0 * point_share
        );
        assert!(
            pixel_share >= 0.999,
            "{stem}: images agree on {:.4}% of pixels",
            100.0 * pixel_share
        );

        // The PLY holds every projected point (each filled pixel's), read by plyfile.
        let want: Vec<[f32; 4]> = (0..pixels)
            .filter(|&px| img.planes[MASK][px] > 0.5)
            .map(|px| {
                [
                    img.planes[X][px],
                    img.planes[Y][px],
                    img.planes[Z][px],
                    img.planes[INTENSITY][px],
                ]
            })
            .collect();
        assert_eq!(ply_points.len(), 4 * want.len(), "{stem}: PLY point count");
        let worst = want
            .iter()
            .flatten()
            .zip(&ply_points)
            .map(|(a, b)| (a - b).abs())
            .fold(0f32, f32::max);
        assert!(worst <= 1e-6, "{stem}: PLY coordinates differ by {worst}");
        // And each of them is a point of the scan, bit for bit.
        let scan_points: std::collections::HashSet<[u32; 4]> =
            points.iter().map(|p| p.map(f32::to_bits)).collect();
        assert!(want
            .iter()
            .all(|p| scan_points.contains(&p.map(f32::to_bits))));
        // A scan straight to PLY gives the same file.
        let direct = dir.join(format!("{stem}.direct.ply"));
        ok(depthc(&[
            scan.to_str().unwrap(),
            "-o",
            direct.to_str().unwrap(),
        ]));
        assert_eq!(
            std::fs::read(&direct).unwrap(),
            std::fs::read(&ply).unwrap()
        );
    }
}

fn write_f32s(path: &Path, values: &[f32]) {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(path, bytes).unwrap();
}

#[test]
fn rings_and_options() {
    let dir = tmp("rings");
    // Two points straight ahead at 10 m on rings 0 and 3 of a 4-row image, one on ring 9 (dropped).
    let scan = dir.join("ring.bin");
    write_f32s(
        &scan,
        &[
            10.0, 0.0, 0.0, 0.5, 0.0, 10.0, 0.0, 1.0, 0.25, 3.0, 10.0, 0.0, 0.0, 0.1, 9.0,
        ],
    );
    let exr = dir.join("ring.exr");
    let text = ok(depthc(&[
        scan.to_str().unwrap(),
        "-o",
        exr.to_str().unwrap(),
        "--rings",
        "--height",
        "4",
        "--width",
        "16",
        "--no-preview",
    ]));
    assert!(text.contains("1 with a ring ≥ 4"), "{text}");
    assert!(!exr.with_extension("png").exists());
    let img = RangeImage::decode_exr(&std::fs::read(&exr).unwrap(), "exr").unwrap();
    // Straight ahead is column W/2 = 8; ring 0 is the bottom row, ring 3 the top.
    assert_eq!(img.planes[MASK][3 * 16 + 8], 1.0);
    assert_eq!(img.planes[INTENSITY][3 * 16 + 8], 0.5);
    assert_eq!(img.planes[INTENSITY][8], 0.25);
    assert_eq!(img.planes[MASK].iter().sum::<f32>(), 2.0);
    // The same records read as 16-byte Velodyne records do not divide: named, refused.
    let err = failure(depthc(&[
        scan.to_str().unwrap(),
        "-o",
        exr.to_str().unwrap(),
    ]));
    assert!(
        err.contains("ring.bin") && err.contains("not a multiple of 16"),
        "{err}"
    );
}

#[test]
fn bad_input_is_refused_by_name() {
    let dir = tmp("bad");
    let scan = dir.join("s.bin");
    write_f32s(&scan, &[1.0, 2.0, 3.0, 0.5]);
    let s = scan.to_str().unwrap();
    let out = |name: &str| dir.join(name).to_str().unwrap().to_string();
    let err = failure(depthc(&[s, "-o", &out("x.png")]));
    assert!(
        err.contains("x.png") && err.contains(".exr") && err.contains(".ply"),
        "{err}"
    );
    let err = failure(depthc(&[s, "-o", &out("x.exr"), "--fov-up", "-30"]));
    assert!(
        err.contains("fov_up -30") && err.contains("fov_down -25"),
        "{err}"
    );
    let err = failure(depthc(&[s, "-o", &out("x.exr"), "--height", "0"]));
    assert!(err.contains("0x2048"), "{err}");
    let err = failure(depthc(&[&out("missing.bin"), "-o", &out("x.exr")]));
    assert!(err.contains("missing.bin"), "{err}");
    // A depth EXR is not a range image.
    let depth = dir.join("depth.exr");
    depthc::io::depth::write_exr(
        &depth,
        &depthc::Tensor::new(vec![1, 1, 2, 2], vec![1.0; 4]).unwrap(),
    )
    .unwrap();
    let err = failure(depthc(&[depth.to_str().unwrap(), "-o", &out("x.ply")]));
    assert!(
        err.contains("depth.exr") && err.contains("no channel 'range'"),
        "{err}"
    );
    let err = failure(depthc(&[depth.to_str().unwrap(), "-o", &out("x.exr")]));
    assert!(err.contains("written as a point cloud (.ply)"), "{err}");
}
