//! `depthc bench --per-op` / `--trace`: GPU timestamps inside one submission where the device has
//! them (lavapipe does), the wall-clock fallback otherwise, and the Chrome trace's format.

use depthc::testing::with_timeout;
use depthc::{Context, ContextOptions, ProfileClock, Session};
use std::process::Command;

/// The fields Chrome's trace-event format needs of a complete ("X") event, and one track whose
/// events follow each other without overlapping.
fn check_chrome_trace(json: &serde_json::Value, nodes: usize) {
    let events = json["traceEvents"].as_array().expect("traceEvents array");
    assert_eq!(events.len(), nodes, "one event per node");
    assert_eq!(json["displayTimeUnit"], "ms");
    let mut end = 0f64;
    for e in events {
        assert!(e["name"].as_str().is_some_and(|n| !n.is_empty()), "{e}");
        assert!(e["cat"].as_str().is_some(), "{e}");
        assert_eq!(e["ph"], "X", "{e}");
        let (ts, dur) = (e["ts"].as_f64().unwrap(), e["dur"].as_f64().unwrap());
        assert!(ts >= 0.0 && dur >= 0.0, "{e}");
        assert!(ts + 1e-3 >= end, "events overlap: {e} starts before {end}");
        end = ts + dur;
        assert!(e["pid"].is_u64() && e["tid"].is_u64(), "{e}");
        assert!(
            e["args"]["flops"].is_u64() && e["args"]["bytes"].is_u64(),
            "{e}"
        );
    }
}

#[test]
fn per_op_uses_timestamps_and_writes_a_chrome_trace() {
    with_timeout(300, || {
        let dir = std::env::temp_dir().join(format!("depthc-trace-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let trace = dir.join("trace.json");
        let out = Command::new(env!("CARGO_BIN_EXE_depthc"))
            .args([
                "bench",
                "ipbasic-fast",
                "--size",
                "48x80",
                "--iters",
                "1",
                "--trace",
            ])
            .arg(&trace)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        assert!(
            out.status.success(),
            "{text}{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let ctx = Context::new().unwrap();
        let model = depthc::models::resolve(&ctx, "ipbasic-fast").unwrap();
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&trace).unwrap()).unwrap();
        check_chrome_trace(&json, model.nodes.len());
        let clock = json["otherData"]["clock"].as_str().unwrap();
        if ctx.has_timestamps() {
            assert_eq!(clock, "gpu-timestamps");
            assert!(
                text.contains("GPU timestamps between the nodes of one submission"),
                "{text}"
            );
        } else {
            assert_eq!(clock, "wall-per-submission");
        }
        std::fs::remove_dir_all(&dir).ok();
    });
}

#[test]
fn profile_without_timestamps_falls_back_to_one_submission_per_node() {
    with_timeout(300, || {
        let ctx = Context::with_options(&ContextOptions {
            no_timestamps: true,
            ..ContextOptions::default()
        })
        .unwrap();
        assert!(!ctx.has_timestamps());
        let model = depthc::models::resolve(&ctx, "ipbasic-fast").unwrap();
        let shapes = model.input_shapes_for(1, 40, 56).unwrap();
        let inputs = depthc::inputs::synthetic_inputs(&shapes, (40, 56));
        let named: Vec<(&str, &depthc::Tensor)> =
            inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
        let mut session = Session::new(&model, &shapes).unwrap();
        let prof = session.profile(&named).unwrap();
        assert_eq!(prof.clock, ProfileClock::WallPerSubmission);
        assert_eq!(prof.nodes.len(), model.nodes.len());
        // The profiled run computed what a plain run computes.
        let a = session.run(&named).unwrap();
        assert!(a[0].1.data.iter().all(|v| v.is_finite()));
        // With timestamps (where the adapter has them) every node is timed too, in order.
        let ctx = Context::new().unwrap();
        if ctx.has_timestamps() {
            let model = depthc::models::resolve(&ctx, "ipbasic-fast").unwrap();
            let mut session = Session::new(&model, &shapes).unwrap();
            let prof = session.profile(&named).unwrap();
            assert_eq!(prof.clock, ProfileClock::GpuTimestamps);
            let order: Vec<usize> = prof.nodes.iter().map(|t| t.node).collect();
            assert_eq!(order, (0..model.nodes.len()).collect::<Vec<_>>());
            assert!(prof.total().as_nanos() > 0);
        }
    });
}

/// `depthc bench`'s summary counts the nodes that offer a choice of kernel variants and those
/// running one other than their default, whatever made the choice (it once printed the length
/// of `Session::variants`, which counted a forced default as no choice at all).
#[test]
fn bench_counts_the_nodes_with_a_choice_of_variants() {
    with_timeout(300, || {
        // One 3x3 stride-1 conv2d: it offers register tiles (and, built for tuning, Winograd);
        // with the tuner off it runs its default.
        let model = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/fixtures/conv2d__k3_pad1_batch2.safetensors"
        );
        for (tune, variant, want) in [
            ("off", None, "nodes with a choice 1, off their default 0"),
            (
                "off",
                Some("default"),
                "nodes with a choice 1, off their default 0",
            ),
            (
                "off",
                Some("wino2"),
                "nodes with a choice 1, off their default 1",
            ),
        ] {
            let mut cmd = Command::new(env!("CARGO_BIN_EXE_depthc"));
            cmd.args(["bench", model, "--size", "16x24", "--iters", "1"])
                .env("DEPTHC_TUNE", tune)
                .env_remove("DEPTHC_TUNE_VARIANT");
            if let Some(v) = variant {
                cmd.env("DEPTHC_TUNE_VARIANT", v);
            }
            let out = cmd.output().unwrap();
            let text = String::from_utf8_lossy(&out.stdout).into_owned();
            assert!(
                out.status.success() && text.contains(want),
                "DEPTHC_TUNE={tune} DEPTHC_TUNE_VARIANT={variant:?}: want '{want}' in\n{text}{}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
    });
}
