//! The embedding API: the examples run, u16 depth converts on the GPU exactly as the CPU readers
//! do, intrinsics and caller slices go in and out, names and conventions are readable, bad
//! inputs are refused by name, and sessions of one model on several threads agree bit for bit.

#[path = "../../examples/frame_loop.rs"]
mod frame_loop;
#[path = "../../examples/ros_callback.rs"]
mod ros_callback;

use crate::common;

use depthc::graph::Graph;
use depthc::testing::{gpu, with_timeout, Rng};
use depthc::{models, Input, Intrinsics, Model, Session, Tensor};
use std::sync::Arc;

#[test]
fn frame_loop_example_runs() {
    let means = with_timeout(300, || frame_loop::run(4, 32, 96).expect("frame loop"));
    assert_eq!(means.len(), 4);
    assert!(means.iter().all(|m| m.is_finite() && *m > 1.0), "{means:?}");
}

#[test]
fn ros_callback_example_runs() {
    let out = with_timeout(300, || ros_callback::run(3, 32, 96).expect("ros callback"));
    let stamps: Vec<u64> = out.iter().map(|o| o.stamp_ns).collect();
    assert_eq!(stamps, [0, 1, 2]);
    // The node's output is the model's on the same frame given as f32 metres.
    let ctx = gpu();
    let model = models::resolve(&ctx, models::DEFAULT_MODEL).unwrap();
    let mut s = Session::for_size(&model, 1, 32, 96).unwrap();
    for o in &out {
        let msg = ros_callback::synthetic_frame(o.stamp_ns, 32, 96);
        let metres: Vec<f32> = msg.data.iter().map(|&v| v as f32 / 1000.0).collect();
        let want = run_f32(&mut s, &metres);
        assert!(bits_equal(&o.data, &want), "stamp {}", o.stamp_ns);
    }
}

fn run_f32(s: &mut Session, depth: &[f32]) -> Vec<f32> {
    let mut out = vec![0f32; s.outputs()[0].len()];
    s.run_into(
        &[("sparse_depth", Input::F32(depth))],
        &mut [("depth", &mut out)],
    )
    .unwrap();
    out
}

fn bits_equal(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// A model whose output is its input (`relu` of non-negative values), to see conversions.
fn identity(inputs: &[(&str, serde_json::Value)]) -> Arc<Model> {
    let decls: Vec<_> = inputs
        .iter()
        .map(|(n, s)| serde_json::json!({"name": n, "dtype": "f32", "shape": s}))
        .collect();
    let outs: Vec<_> = inputs
        .iter()
        .map(|(n, s)| serde_json::json!({"name": format!("{n}_out"), "dtype": "f32", "shape": s}))
        .collect();
    let nodes: Vec<_> = inputs
        .iter()
        .map(|(n, _)| {
            serde_json::json!({"name": format!("copy_{n}"), "op": "relu",
                               "inputs": [n], "outputs": [format!("{n}_out")]})
        })
        .collect();
    let graph = serde_json::json!({
        "format": "depthc-graph", "format_version": 1,
        "provenance": {"model": "identity", "licence": "MIT",
                       "input_conventions": {"units": "metres", "spatial_multiple": 2,
                                             "intrinsics_required": true}},
        "inputs": decls, "outputs": outs, "nodes": nodes,
    });
    let graph = Graph::from_json(&graph.to_string()).unwrap();
    Model::from_graph(&gpu(), graph, "identity test graph").unwrap()
}

#[test]
fn u16_depth_converts_on_the_gpu_like_the_cpu_readers() {
    with_timeout(120, || {
        let model = identity_plain();
        // An odd element count (11·13) checks the last, half-filled u32 word.
        let mut s = Session::new(&model, &[("sparse_depth".into(), vec![1, 1, 11, 13])]).unwrap();
        let mut rng = Rng::new(7);
        let raw: Vec<u16> = (0..143)
            .map(|i| match i {
                0 => 0,
                1 => 65535,
                2 => 1,
                _ => (rng.next_u64() % 65536) as u16,
            })
            .collect();
        let mut out = vec![0f32; 143];
        for (input, divisor) in [
            (Input::KittiDepth(&raw), 256f32),
            (Input::Millimetres(&raw), 1000f32),
            (Input::KittiDepth(&raw), 256f32),
        ] {
            s.run_into(
                &[("sparse_depth", input)],
                &mut [("sparse_depth_out", &mut out)],
            )
            .unwrap();
            let want: Vec<f32> = raw.iter().map(|&v| v as f32 / divisor).collect();
            let bad = out
                .iter()
                .zip(&want)
                .position(|(a, b)| a.to_bits() != b.to_bits());
            assert!(
                bad.is_none(),
                "divisor {divisor}: element {bad:?}: {} from the GPU, {} on the CPU (raw {})",
                out[bad.unwrap()],
                want[bad.unwrap()],
                raw[bad.unwrap()]
            );
        }
        // Back to f32 after u16 runs: the conversion is not recorded any more.
        let f: Vec<f32> = (0..143).map(|i| i as f32 * 0.5).collect();
        s.run_into(
            &[("sparse_depth", Input::F32(&f))],
            &mut [("sparse_depth_out", &mut out)],
        )
        .unwrap();
        assert_eq!(out, f);
    });
}

/// `identity` with no spatial multiple.
fn identity_plain() -> Arc<Model> {
    let graph = serde_json::json!({
        "format": "depthc-graph", "format_version": 1, "provenance": {"model": "identity"},
        "inputs": [{"name": "sparse_depth", "dtype": "f32", "shape": ["N", 1, "H", "W"]}],
        "outputs": [{"name": "sparse_depth_out", "dtype": "f32", "shape": ["N", 1, "H", "W"]}],
        "nodes": [{"name": "copy", "op": "relu", "inputs": ["sparse_depth"], "outputs": ["sparse_depth_out"]}],
    });
    Model::from_graph(
        &gpu(),
        Graph::from_json(&graph.to_string()).unwrap(),
        "identity",
    )
    .unwrap()
}

#[test]
fn intrinsics_go_in_as_a_struct_and_names_and_conventions_are_readable() {
    with_timeout(120, || {
        let model = identity(&[
            ("sparse_depth", serde_json::json!(["N", 1, "H", "W"])),
            ("intrinsics", serde_json::json!(["N", 4])),
        ]);
        let names: Vec<(&str, Option<&str>)> = model
            .inputs()
            .iter()
            .map(|d| (d.name.as_str(), d.kind.map(|k| k.name)))
            .collect();
        assert_eq!(
            names,
            [
                ("sparse_depth", Some("sparse_depth")),
                ("intrinsics", Some("intrinsics"))
            ]
        );
        assert_eq!(model.inputs()[0].shape_string(), "[N, 1, H, W]");
        assert_eq!(model.outputs()[1].name, "intrinsics_out");
        assert_eq!(model.provenance_str("licence"), Some("MIT"));
        let c = model.input_conventions();
        assert_eq!(c.units.as_deref(), Some("metres"));
        assert_eq!(c.spatial_multiple, 2);
        assert_eq!(c.intrinsics_required, Some(true));
        assert_eq!(c.rgb_required, None);
        assert_eq!(model.source(), "identity test graph");

        let mut s = Session::for_size(&model, 2, 4, 6).unwrap();
        let planned: Vec<(&str, &[usize])> = s
            .inputs()
            .iter()
            .map(|p| (p.name.as_str(), p.shape.as_slice()))
            .collect();
        assert_eq!(
            planned,
            [
                ("sparse_depth", &[2, 1, 4, 6][..]),
                ("intrinsics", &[2, 4][..])
            ]
        );
        let ks = [
            Intrinsics::new(721.5, 721.5, 609.6, 172.9).unwrap(),
            Intrinsics::new(100.0, 90.0, 3.0, 2.0).unwrap(),
        ];
        let depth = vec![1.0f32; 48];
        let mut k_out = [0f32; 8];
        s.run_into(
            &[
                ("sparse_depth", Input::F32(&depth)),
                ("intrinsics", Input::Intrinsics(&ks)),
            ],
            &mut [("intrinsics_out", &mut k_out)],
        )
        .unwrap();
        assert_eq!(k_out, [721.5, 721.5, 609.6, 172.9, 100.0, 90.0, 3.0, 2.0]);

        // One camera for a batch of two is refused, naming the input and the shape.
        let e = s
            .run_into(
                &[
                    ("sparse_depth", Input::F32(&depth)),
                    ("intrinsics", Input::from(&ks[0])),
                ],
                &mut [],
            )
            .unwrap_err()
            .to_string();
        assert!(e.contains("'intrinsics'") && e.contains("[2, 4]"), "{e}");
    });
}

#[test]
fn bad_inputs_and_outputs_are_refused_by_name() {
    with_timeout(120, || {
        let model = identity_plain();
        let mut s = Session::for_size(&model, 1, 4, 4).unwrap();
        let good = vec![0f32; 16];
        let mut out = vec![0f32; 16];
        let err = |s: &mut Session, i: &[(&str, Input)], o: &mut [(&str, &mut [f32])]| {
            s.run_into(i, o).unwrap_err().to_string()
        };
        let e = err(
            &mut s,
            &[("sparse_depth", Input::F32(&good[..15]))],
            &mut [],
        );
        assert!(
            e.contains("'sparse_depth'") && e.contains("15") && e.contains("[1, 1, 4, 4]"),
            "{e}"
        );
        let raw = vec![0u16; 17];
        let e = err(
            &mut s,
            &[("sparse_depth", Input::KittiDepth(&raw))],
            &mut [],
        );
        assert!(e.contains("17 KITTI u16") && e.contains("16 values"), "{e}");
        let e = err(&mut s, &[], &mut []);
        assert!(e.contains("'sparse_depth'") && e.contains("missing"), "{e}");
        let e = err(
            &mut s,
            &[
                ("sparse_depth", Input::F32(&good)),
                ("rgb", Input::F32(&good)),
            ],
            &mut [],
        );
        assert!(e.contains("'rgb'") && e.contains("no such input"), "{e}");
        let e = err(
            &mut s,
            &[("sparse_depth", Input::F32(&good))],
            &mut [("depth", &mut out)],
        );
        assert!(
            e.contains("'depth'") && e.contains("sparse_depth_out"),
            "{e}"
        );
        let e = err(
            &mut s,
            &[("sparse_depth", Input::F32(&good))],
            &mut [("sparse_depth_out", &mut out[..3])],
        );
        assert!(e.contains("holds 3") && e.contains("16 values"), "{e}");
        // The session still runs after refusals.
        s.run_into(
            &[("sparse_depth", Input::F32(&good))],
            &mut [("sparse_depth_out", &mut out)],
        )
        .unwrap();
    });
}

/// 4 threads × 2 sessions each of one NCNN-conf model, all on one input: every output is bit
/// for bit the single-threaded one.
#[test]
fn sessions_on_several_threads_match_a_single_threaded_run() {
    let checkpoint = "ncnn_conf_l1_kitti.state_dict.safetensors";
    let Some(shared) = common::shared_or_skip(&[&format!("weights/official/{checkpoint}")]) else {
        return;
    };
    let path = common::converted_model(&shared, checkpoint);
    with_timeout(900, move || {
        let ctx = gpu();
        let model = Model::load(&ctx, &path).expect("NCNN-conf loads");
        let (h, w) = (64, 192);
        let mut rng = Rng::new(13);
        let depth: Vec<f32> = (0..h * w)
            .map(|_| {
                if rng.next_u64() % 20 == 0 {
                    1.0 + (rng.next_u64() % 8000) as f32 / 100.0
                } else {
                    0.0
                }
            })
            .collect();
        let single = {
            let mut s = Session::for_size(&model, 1, h, w).unwrap();
            run_f32(&mut s, &depth)
        };
        assert!(single.iter().any(|&d| d > 0.0) && single.iter().all(|d| d.is_finite()));
        let depth = Arc::new(depth);
        let threads: Vec<_> = (0..4)
            .map(|t| {
                let (model, depth) = (model.clone(), depth.clone());
                std::thread::spawn(move || {
                    let mut sessions = [
                        Session::for_size(&model, 1, h, w).unwrap(),
                        Session::for_size(&model, 1, h, w).unwrap(),
                    ];
                    // Two rounds, so runs of different threads interleave with both sessions.
                    let mut outs = Vec::new();
                    for round in 0..2 {
                        for (k, s) in sessions.iter_mut().enumerate() {
                            outs.push((
                                format!("thread {t} session {k} round {round}"),
                                run_f32(s, &depth),
                            ));
                        }
                    }
                    outs
                })
            })
            .collect();
        let mut runs = 0;
        for th in threads {
            for (what, out) in th.join().expect("thread") {
                assert!(
                    bits_equal(&out, &single),
                    "{what} differs from the single-threaded run"
                );
                runs += 1;
            }
        }
        assert_eq!(runs, 16);
        // Sessions move between threads, too.
        let mut s = Session::for_size(&model, 1, h, w).unwrap();
        let depth2 = depth.clone();
        let out = std::thread::spawn(move || run_f32(&mut s, &depth2))
            .join()
            .unwrap();
        assert!(bits_equal(&out, &single));
        let _ = Tensor::zeros(vec![1]);
    });
}
