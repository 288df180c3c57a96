//! `depthc hf`: the high-frequency maps of the real KITTI and NYU frames in ../shared agree with
//! PyWavelets (weights-format/tools/hf_pywt.py: `wavedec2`, the deepest LL zeroed, `waverec2`,
//! cropped) for both wavelets, all three modes and levels 1–3, and `--levels adaptive` (ALWT) agrees
//! with its PyTorch reference (`depthc_torch.semantics.alwt`); bad arguments are refused by name.

use crate::common;

use depthc::io::depth::read_exr;
use depthc::io::tensors::read_safetensors;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("hf-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn depthc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_depthc"))
        .arg("hf")
        .args(args)
        .env(
            "XDG_RUNTIME_DIR",
            std::env::var("XDG_RUNTIME_DIR").unwrap_or("/tmp".into()),
        )
        .output()
        .expect("run depthc hf")
}

fn text(out: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

#[test]
fn hf_maps_of_real_frames_match_pywavelets_and_alwt_its_reference() {
    let Some(shared) =
        common::shared_or_skip(&["data/kitti/groundtruth/K1.png", "data/nyu/depth_00000.png"])
    else {
        return;
    };
    let kitti = shared.join("data/kitti/groundtruth/K1.png");
    let nyu = shared.join("data/nyu/depth_00000.png");
    // (name, file, format, scale, levels (0: adaptive), wavelet, mode): every wavelet × mode once,
    // levels 1–3.
    let cases: &[(&str, &Path, &str, u32, u32, &str, &str)] = &[
        (
            "k1_bior33_sym_3",
            &kitti,
            "kitti",
            256,
            3,
            "bior3.3",
            "symmetric",
        ),
        (
            "k1_haar_per_2",
            &kitti,
            "kitti",
            256,
            2,
            "haar",
            "periodization",
        ),
        (
            "k1_bior33_zero_1",
            &kitti,
            "kitti",
            256,
            1,
            "bior3.3",
            "zero",
        ),
        (
            "nyu0_bior33_per_3",
            &nyu,
            "ros16",
            1000,
            3,
            "bior3.3",
            "periodization",
        ),
        (
            "nyu0_haar_sym_1",
            &nyu,
            "ros16",
            1000,
            1,
            "haar",
            "symmetric",
        ),
        ("nyu0_haar_zero_2", &nyu, "ros16", 1000, 2, "haar", "zero"),
        // ALWT against the PyTorch reference (PyWavelets has no ALWT).
        (
            "k1_alwt_bior33_sym",
            &kitti,
            "kitti",
            256,
            0,
            "bior3.3",
            "symmetric",
        ),
        (
            "nyu0_alwt_bior33_sym",
            &nyu,
            "ros16",
            1000,
            0,
            "bior3.3",
            "symmetric",
        ),
        (
            "nyu0_alwt_haar_per",
            &nyu,
            "ros16",
            1000,
            0,
            "haar",
            "periodization",
        ),
    ];
    let dir = tmp("real");
    let mut specs = Vec::new();
    for (name, file, format, scale, levels, wavelet, mode) in cases {
        let exr = dir.join(format!("{name}.exr"));
        let levels = if *levels == 0 {
            "adaptive".to_string()
        } else {
            levels.to_string()
        };
        let out = depthc(&[
            file.to_str().unwrap(),
            "-o",
            exr.to_str().unwrap(),
            "--format",
            format,
            "--levels",
            &levels,
            "--wavelet",
            wavelet,
            "--mode",
            mode,
        ]);
        assert!(
            out.status.success(),
            "{name}: depthc hf failed:\n{}",
            text(&out)
        );
        assert!(exr.with_extension("png").exists(), "{name}: no preview PNG");
        specs.push(format!(
            "{name}={}:{scale}:{levels}:{wavelet}:{mode}",
            file.display()
        ));
    }
    let reference = dir.join("pywt.safetensors");
    let mut args = vec![
        "weights-format/tools/hf_pywt.py",
        reference.to_str().unwrap(),
    ];
    args.extend(specs.iter().map(String::as_str));
    common::python(&args);
    let expected = read_safetensors(&reference).unwrap();
    for (name, file, ..) in cases {
        let got = read_exr(&dir.join(format!("{name}.exr"))).unwrap();
        let (_, exp) = expected.iter().find(|(n, _)| n == name).unwrap();
        let input = depthc::io::depth::read_depth(file).unwrap();
        assert_eq!(
            got.shape, input.shape,
            "{name}: the map has the input's size"
        );
        assert_eq!(&got.shape[2..], &exp.shape[..], "{name}");
        let scale = exp.data.iter().fold(0.0f64, |m, v| m.max(v.abs() as f64));
        let worst = got
            .data
            .iter()
            .zip(&exp.data)
            .fold(0.0f64, |m, (g, e)| m.max((*g as f64 - *e as f64).abs()));
        let range = input.data.iter().fold(0.0f32, |m, v| m.max(*v)) as f64;
        eprintln!(
            "{name}: max |hf| {scale:.3} m, max abs error {worst:.2e} m (input range {range:.1} m)"
        );
        let (num, den) = got
            .data
            .iter()
            .zip(&exp.data)
            .fold((0.0f64, 0.0f64), |(n, d), (g, e)| {
                let (g, e) = (*g as f64, *e as f64);
                (n + (g - e) * (g - e), d + e * e)
            });
        let rel_l2 = (num / den).sqrt();
        eprintln!("{name}: rel L2 {rel_l2:.2e}");
        assert!(rel_l2 <= 1e-5, "{name}: rel L2 {rel_l2:e} > 1e-5");
        assert!(scale > 0.1, "{name}: the map is nearly zero ({scale})");
        assert!(
            worst <= 1e-5 * scale,
            "{name}: max abs error {worst:e} > 1e-5 × max |hf| {scale}"
        );
    }
}

#[test]
fn hf_refuses_bad_arguments_by_name() {
    let dir = tmp("bad");
    let exr = dir.join("x.exr");
    let png = dir.join("depth.png");
    let depth =
        depthc::exec::Tensor::new(vec![1, 1, 6, 7], (0..42).map(|v| v as f32).collect()).unwrap();
    depthc::io::depth::write_depth_png(&png, &depth, 256.0).unwrap();
    for (args, what) in [
        (vec!["-o", dir.join("x.png").to_str().unwrap()], "exr"),
        (vec!["-o", exr.to_str().unwrap(), "--levels", "4"], "levels"),
        (
            vec!["-o", exr.to_str().unwrap(), "--wavelet", "db2"],
            "wavelet",
        ),
        (
            vec!["-o", exr.to_str().unwrap(), "--mode", "reflect"],
            "mode",
        ),
        (
            vec!["-o", exr.to_str().unwrap(), "--format", "tiff"],
            "format",
        ),
    ] {
        let mut all = vec![png.to_str().unwrap()];
        all.extend(args);
        let out = depthc(&all);
        assert!(!out.status.success(), "{all:?} should fail");
        assert!(text(&out).contains(what), "{all:?}: {}", text(&out));
    }
    let nan = dir.join("nan.exr");
    let mut bad = depth.clone();
    bad.data[9] = f32::NAN;
    depthc::io::depth::write_exr(&nan, &bad).unwrap();
    let out = depthc(&[nan.to_str().unwrap(), "-o", exr.to_str().unwrap()]);
    assert!(
        !out.status.success() && text(&out).contains("pixel (1, 2) is not a finite depth"),
        "{}",
        text(&out)
    );
    // A tiny map decomposed to 3 levels of bior3.3 still has the input's size.
    let out = depthc(&[
        png.to_str().unwrap(),
        "-o",
        exr.to_str().unwrap(),
        "--levels",
        "3",
    ]);
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(read_exr(&exr).unwrap().shape, vec![1, 1, 6, 7]);
}
