//! The tuner end to end on a small convolution graph: a new session times the variants and
//! caches its choice; a later context reads the cache instead of timing; the timing budget
//! bounds the work; `off` times and reads nothing.

use depthc::device::{ContextOptions, TuneMode, TuneOptions};
use depthc::graph::ParamTensor;
use depthc::testing::{one_node_graph, with_timeout, Rng};
use depthc::{Context, Model, Session, Tensor};
use serde_json::json;
use std::time::Duration;

fn context(
    mode: TuneMode,
    cache: &std::path::Path,
    budget: Option<Duration>,
) -> std::sync::Arc<Context> {
    Context::with_options(&ContextOptions {
        tune: TuneOptions {
            mode,
            cache: Some(cache.to_path_buf()),
            force_variant: None,
            budget,
        },
        ..ContextOptions::default()
    })
    .unwrap()
}

/// Variants chosen for a 3x3 conv 12 -> 16 at 2x12x40x64, and the output.
fn run(ctx: &std::sync::Arc<Context>) -> (Vec<(String, String)>, Vec<f32>) {
    let mut rng = Rng::new(3);
    let w = ParamTensor {
        shape: vec![16, 12, 3, 3],
        data: rng.vec(16 * 12 * 9, -0.2, 0.2),
    };
    let g = one_node_graph("conv2d", 1, 1, json!({"padding": [1, 1]}), &[("weight", w)]);
    let model = Model::from_graph(ctx, g, "tune test").unwrap();
    let x = Tensor::new(vec![2, 12, 40, 64], rng.vec(2 * 12 * 40 * 64, -1.0, 1.0)).unwrap();
    let mut s = Session::for_inputs(&model, &[("in0", &x)]).unwrap();
    let v = s
        .variants()
        .iter()
        .map(|(n, v)| (n.to_string(), v.to_string()))
        .collect();
    let out = s.run(&[("in0", &x)]).unwrap().remove(0).1.data;
    (v, out)
}

#[test]
fn tuner_times_caches_reuses_and_keeps_to_its_budget() {
    with_timeout(300, || {
        let dir = std::env::temp_dir().join(format!("depthc-tune-e2e-{}", std::process::id()));
        let cache = dir.join("tune.json");
        let _ = std::fs::remove_dir_all(&dir);

        // No budget: nothing is timed or cached, the default runs.
        let (v, reference) = run(&context(TuneMode::Cached, &cache, Some(Duration::ZERO)));
        assert!(v.is_empty(), "{v:?}");
        assert!(!cache.exists());

        // Timed and cached: one entry, naming the variant the session ran, with every time.
        let (v, out) = run(&context(TuneMode::Cached, &cache, None));
        assert_eq!(v.len(), 1, "{v:?}");
        assert_eq!(out, reference, "every variant sums in the same order");
        let text = std::fs::read_to_string(&cache).unwrap();
        let j: serde_json::Value = serde_json::from_str(&text).unwrap();
        let devices = j["devices"].as_object().unwrap();
        assert_eq!(devices.len(), 1);
        let classes = devices.values().next().unwrap().as_object().unwrap();
        assert_eq!(classes.len(), 1, "{text}");
        let (class, entry) = classes.iter().next().unwrap();
        assert!(class.starts_with("conv2d c12 o16 g1 k3x3"), "{class}");
        assert_eq!(entry["variant"], v[0].1.as_str());
        assert!(entry["ms"].as_object().unwrap().len() >= 2, "{text}");

        // A later context reads the cache: an edited entry is obeyed (so it was not re-timed).
        let other = if v[0].1 == "o8p4r2" {
            "o8p8r2"
        } else {
            "o8p4r2"
        };
        std::fs::write(
            &cache,
            text.replace(
                &format!("\"variant\": \"{}\"", v[0].1),
                &format!("\"variant\": \"{other}\""),
            ),
        )
        .unwrap();
        let (v2, out2) = run(&context(TuneMode::Cached, &cache, None));
        assert_eq!(v2[0].1, other);
        assert_eq!(out2, reference);
        // force times again and overwrites it; off neither reads nor writes.
        let before = std::fs::read_to_string(&cache).unwrap();
        let (v3, _) = run(&context(TuneMode::Off, &cache, None));
        assert!(v3.is_empty());
        assert_eq!(std::fs::read_to_string(&cache).unwrap(), before);
        run(&context(TuneMode::Force, &cache, None));
        assert_ne!(
            std::fs::read_to_string(&cache).unwrap(),
            before,
            "force rewrote the entry (times change)"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    });
}
