//! The frame resize of models with a resize rule (Depth Anything V2) against OpenCV's
//! `cv2.resize(INTER_CUBIC)` (weights-format/tools/resize_cv2.py).

use crate::common;

use depthc::io::resize::resize_bicubic;

#[test]
fn bicubic_resize_matches_opencv() {
    let dir = std::env::temp_dir().join(format!("depthc-resize-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("resize_cv2.safetensors");
    common::python(&["weights-format/tools/resize_cv2.py", out.to_str().unwrap()]);
    let inputs = common::tensors_with_prefix(&out, "");
    let mut cases = 0;
    for (name, input) in inputs.iter().filter(|(n, _)| n.ends_with(".input")) {
        let key = name.trim_end_matches(".input");
        let expected = &inputs
            .iter()
            .find(|(n, _)| n == &format!("{key}.expected"))
            .unwrap()
            .1;
        let got = resize_bicubic(input, expected.shape[2], expected.shape[3]).unwrap();
        assert_eq!(got.shape, expected.shape, "case {key}");
        let (_, max_abs) = common::abs_diff(&got.data, &expected.data);
        // OpenCV keeps its coefficients in f32 and sums in f64; ours sums in f32.
        assert!(
            max_abs < 2e-6,
            "case {key} {:?}: max |Δ| {max_abs:.3e}",
            input.shape
        );
        cases += 1;
    }
    assert_eq!(cases, 5);
    std::fs::remove_dir_all(&dir).ok();
}

/// The NYU colour frames are JPEG: read as the `rgb` input kind, they agree with Pillow's
/// (libjpeg's) decode within a few levels (the IDCTs and chroma upsampling differ).
#[test]
fn nyu_jpeg_reads_like_pillow() {
    let Some(shared) = common::shared_or_skip(&["data/nyu/rgb_00000.jpg"]) else {
        return;
    };
    let jpg = shared.join("data/nyu/rgb_00000.jpg");
    let ours = depthc::inputs::read_named("rgb", &jpg).unwrap();
    let dir = std::env::temp_dir().join(format!("depthc-jpeg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("pillow.safetensors");
    let script =
        "import sys, numpy as np; from PIL import Image; from safetensors.numpy import save_file; \
        a = np.asarray(Image.open(sys.argv[1]).convert('RGB'), dtype=np.float32) / 255; \
        save_file({'rgb': np.ascontiguousarray(a.transpose(2, 0, 1)[None])}, sys.argv[2])";
    common::python(&["-c", script, jpg.to_str().unwrap(), out.to_str().unwrap()]);
    let pillow = &common::tensors_with_prefix(&out, "")[0].1;
    assert_eq!(ours.shape, pillow.shape);
    let (mean, max) = common::abs_diff(&ours.data, &pillow.data);
    eprintln!(
        "rgb_00000.jpg vs Pillow: mean |Δ| {:.3} levels, max {:.0}",
        mean * 255.0,
        max * 255.0
    );
    // Measured: mean 0.25 levels, max 4 (chroma upsampling and IDCT rounding differ).
    assert!(
        max <= 6.0 / 255.0 + 1e-6 && mean < 0.5 / 255.0,
        "mean {mean:.2e} max {max:.2e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
