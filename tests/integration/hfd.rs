//! The HFD-Teacher student (issue 11; `weights-format/depthc_models/hfd.py`): Depth Anything V2's
//! ViT-S encoder and DPT head with a second patch stem for the sparse depth, exported by the
//! generic exporter with seeded random weights (the stem's included, so the fixture checks it),
//! matches its float64 PyTorch module: relative L2 ≤ 1e-4 (issue 11's bar for the ViT networks).

use crate::common;

use depthc::testing::gpu;
use depthc::Model;

/// What every student model file must say about its inputs and output.
fn check_conventions(model: &Model) {
    assert_eq!(model.spatial_multiple(), Some(14));
    let conv = model.provenance()["input_conventions"].clone();
    assert_eq!(conv["rgb_required"], true, "{conv}");
    assert_eq!(conv["units"], "metres", "{conv}");
}

/// `weights-format/tools/hfd.py --fixtures` at `size` (HxW, multiples of 14), then the model on the
/// device against the float64 module.
fn student_matches(size: &str, batch: usize, timeout_s: u64) {
    common::network_fixture_matches(
        "weights-format/tools/hfd.py",
        "hfd_vits",
        size,
        batch,
        timeout_s,
        |path| {
            let ctx = gpu();
            check_conventions(&Model::load(&ctx, path).expect("the fixture's model loads"));
            common::check_network_fixture(&ctx, path)
        },
    );
}

#[test]
fn hfd_student_vits_matches_pytorch_56x84_batch_2() {
    student_matches("56x84", 2, 900);
}

/// The KITTI crop rounded to multiples of 14 (2150 patch tokens):
/// `cargo test --release --test integration -- --ignored --nocapture hfd::`
#[test]
#[ignore = "350x1204: minutes of float64 PyTorch and lavapipe; run with --ignored"]
fn hfd_student_vits_matches_pytorch_350x1204() {
    student_matches("350x1204", 1, 1800);
}
