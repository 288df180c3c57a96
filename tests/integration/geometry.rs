//! The geometric-encoding ops on real data: `new_normals` of the KITTI sparse frames in
//! `../shared/data/kitti/velodyne_raw/` against an independent numpy computation
//! (`weights-format/tools/new_normals_numpy.py`: `np.pad(mode="reflect")` and explicit Sobel sums).

use crate::common;

use depthc::io::depth::read_depth_png;
use depthc::testing::{rel_l2, run_op, with_timeout};
use serde_json::json;

#[test]
fn new_normals_match_numpy_on_kitti_frames() {
    with_timeout(300, || {
        let Some(shared) = common::shared_or_skip(&[
            "data/kitti/velodyne_raw/K1.png",
            "data/kitti/velodyne_raw/K3.png",
        ]) else {
            return;
        };
        let raw = shared.join("data/kitti/velodyne_raw");
        let frames = ["K1", "K3"];
        let pngs: Vec<String> = frames
            .iter()
            .map(|f| raw.join(format!("{f}.png")).to_string_lossy().into_owned())
            .collect();
        let out =
            std::env::temp_dir().join(format!("depthc-normals-{}.safetensors", std::process::id()));
        let mut args = vec!["weights-format/tools/new_normals_numpy.py"];
        args.extend(pngs.iter().map(String::as_str));
        let out_s = out.to_string_lossy().into_owned();
        args.extend(["-o", &out_s]);
        common::python(&args);
        let reference = common::tensors_with_prefix(&out, "");
        let _ = std::fs::remove_file(&out);
        let get = |name: &str| {
            reference
                .iter()
                .find(|(n, _)| n == name)
                .map(|(_, t)| t.clone())
                .unwrap_or_else(|| panic!("the numpy reference has no {name}"))
        };
        for (frame, png) in frames.iter().zip(&pngs) {
            let depth = read_depth_png(png.as_ref(), 256.0).expect("read the KITTI frame");
            assert_eq!(
                depth,
                get(&format!("{frame}.depth")),
                "{frame}: the two PNG readers disagree"
            );
            let got = run_op(
                "new_normals",
                json!({}),
                &[],
                std::slice::from_ref(&depth),
                2,
            )
            .expect("run new_normals");
            let want = get(&format!("{frame}.normals"));
            assert_eq!(got[0].shape, want.shape, "{frame}: shape");
            let plane = depth.data.len();
            let (xy_got, xy_want) = (&got[0].data[..2 * plane], &want.data[..2 * plane]);
            let rel_all = rel_l2(&got[0].data, &want.data);
            let rel_xy = rel_l2(xy_got, xy_want);
            let (_, max_xy) = common::abs_diff(xy_got, xy_want);
            let (_, max_z) = common::abs_diff(&got[0].data[2 * plane..], &want.data[2 * plane..]);
            eprintln!(
                "{frame}: rel L2 {rel_all:.2e} (normal channels {rel_xy:.2e}), max abs {max_xy:.2e} \
                 (normal channels), {max_z:.2e} (depth channel)"
            );
            assert!(rel_all <= 1e-5, "{frame}: rel L2 {rel_all:.3e}");
            assert!(
                rel_xy <= 1e-5,
                "{frame}: rel L2 of the normal channels {rel_xy:.3e}"
            );
            assert!(
                max_xy <= 1e-5,
                "{frame}: max abs error of the normals {max_xy:.3e}"
            );
            assert_eq!(
                max_z, 0.0,
                "{frame}: the depth channel is the input where valid"
            );
            // The test means something only if the frame has non-trivial normals.
            let tilted = xy_want.iter().filter(|v| v.abs() > 1e-3).count();
            assert!(tilted > 1000, "{frame}: only {tilted} tilted normals");
        }
    });
}
