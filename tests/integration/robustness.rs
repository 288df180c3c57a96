//! The engine under hostile conditions: inputs over the device's storage-binding limit (forced
//! small with `ContextOptions::max_binding_bytes` / `DEPTHC_MAX_BINDING_BYTES`), a lost device,
//! an allocation failure, and bad values given to the public entry points. Every failure is an
//! `Error` naming the problem, and a new `Context` runs correctly afterwards.

use crate::common;

use depthc::device::storage::Storage;
use depthc::device::{ContextOptions, TuneMode, TuneOptions};
use depthc::testing::{gpu, with_timeout};
use depthc::{models, Context, Error, Input, Intrinsics, Model, Session, Tensor};
use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::Arc;

/// The binding limit the tests force: 256 KiB.
const LIMIT: u64 = 256 * 1024;

/// Tuner off, as on [`gpu`]: the default variants on both, so outputs compare bit for bit
/// (a tuning context could pick Winograd or GEMM, which sum in another order, and would write
/// the user's tuning cache).
fn untuned() -> TuneOptions {
    TuneOptions {
        mode: TuneMode::Off,
        ..TuneOptions::default()
    }
}

fn forced(limit: u64) -> Arc<Context> {
    let ctx = Context::with_options(&ContextOptions {
        max_binding_bytes: Some(limit),
        tune: untuned(),
        ..ContextOptions::default()
    })
    .expect("a device with a forced binding limit");
    assert_eq!(ctx.limits.max_storage_buffer_binding_size, limit);
    ctx
}

fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("robustness-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Deterministic values in [-0.5, 0.5).
fn values(n: usize, seed: u32) -> Vec<f32> {
    let mut s = seed.wrapping_mul(2654435761).max(1);
    (0..n)
        .map(|_| {
            s ^= s << 13;
            s ^= s >> 17;
            s ^= s << 5;
            (s >> 8) as f32 / (1 << 24) as f32 - 0.5
        })
        .collect()
}

/// `sparse_depth [N, 1, H, W]` → conv 3x3 to `c` channels (`wide`, the largest tensor:
/// `[N, c, H, W]`) → relu → conv 1x1 back to one channel (`depth`); H and W multiples of 4.
fn widening_graph(c: usize) -> (Value, Vec<(&'static str, Vec<usize>, Vec<f32>)>) {
    let graph = json!({
        "format": "depthc-graph", "format_version": 1,
        "provenance": {"model": "widening test", "input_conventions": {"spatial_multiple": 4}},
        "inputs": [{"name": "sparse_depth", "dtype": "f32", "shape": ["N", 1, "H", "W"]}],
        "outputs": [{"name": "depth", "dtype": "f32", "shape": ["N", 1, "H", "W"]}],
        "nodes": [
            {"name": "widen", "op": "conv2d", "inputs": ["sparse_depth"], "outputs": ["wide"],
             "attrs": {"padding": [1, 1], "activation": "relu"},
             "params": {"weight": "w1", "bias": "b1"}},
            {"name": "narrow", "op": "conv2d", "inputs": ["wide"], "outputs": ["depth"],
             "params": {"weight": "w2", "bias": "b2"}}
        ]
    });
    let params = vec![
        ("w1", vec![c, 1, 3, 3], values(c * 9, 1)),
        ("b1", vec![c], values(c, 2)),
        ("w2", vec![1, c, 1, 1], values(c, 3)),
        ("b2", vec![1], vec![0.25]),
    ];
    (graph, params)
}

fn load_model(
    ctx: &Arc<Context>,
    dir: &Path,
    name: &str,
    graph: &Value,
    params: &[(&str, Vec<usize>, Vec<f32>)],
) -> depthc::Result<Arc<Model>> {
    let path = common::model_file(&dir.join(format!("{name}.safetensors")), graph, params);
    Model::load(ctx, &path)
}

fn run(model: &Arc<Model>, h: usize, w: usize) -> depthc::Result<Vec<f32>> {
    let mut s = Session::for_size(model, 1, h, w)?;
    let input: Vec<f32> = values(h * w, 7).iter().map(|v| v.abs() * 80.0).collect();
    let mut out = vec![0f32; h * w];
    s.run_into(
        &[("sparse_depth", Input::F32(&input))],
        &mut [("depth", &mut out)],
    )?;
    Ok(out)
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

#[test]
fn an_input_over_the_forced_binding_limit_is_refused_with_the_numbers_and_the_largest_size_runs() {
    with_timeout(300, || {
        let d = tmp("limit");
        let (graph, params) = widening_graph(8);
        let small = forced(LIMIT);
        let model = load_model(&small, &d, "widening", &graph, &params).unwrap();

        // 64x256: `wide` is [1, 8, 64, 256], 524288 bytes > 262144.
        let e = Session::for_size(&model, 1, 64, 256)
            .err()
            .expect("refused");
        let msg = e.to_string();
        let Error::TooLarge(t) = e else {
            panic!("expected Error::TooLarge, got {msg}")
        };
        assert_eq!(t.tensor, "wide", "{msg}");
        assert_eq!(t.node, Some(("widen".into(), "conv2d".into())), "{msg}");
        assert_eq!(t.shape, [1, 8, 64, 256]);
        assert_eq!((t.needed, t.limit), (524288, LIMIT));
        assert_eq!(t.requested, Some((64, 256)));
        // Worked by hand: 8·64·w·4 ≤ 262144 → w ≤ 128 (a multiple of 4). At the aspect ratio
        // 1:4, h = 4k, w = 16k: 8·4k·16k·4 ≤ 262144 → k ≤ 11.3 → 44x176.
        assert_eq!(t.at_height, Some((64, 128)), "{msg}");
        assert_eq!(t.at_aspect, Some((44, 176)), "{msg}");
        for needle in [
            "64x256",
            "'wide'",
            "conv2d node 'widen'",
            "[1, 8, 64, 256]",
            "524288 bytes",
            "262144 bytes",
            "max_storage_buffer_binding_size",
            "64x128 at height 64",
            "44x176 at the same aspect ratio",
            "bands",
        ] {
            assert!(msg.contains(needle), "'{needle}' missing: {msg}");
        }

        // The sizes it names run, and give what the unrestricted device gives; one step more
        // (the next multiple of 4) is refused.
        let big = load_model(&gpu(), &d, "widening", &graph, &params).unwrap();
        for (h, w) in [(64, 128), (44, 176)] {
            let got = run(&model, h, w).unwrap_or_else(|e| panic!("{h}x{w}: {e}"));
            let want = run(&big, h, w).unwrap();
            assert_eq!(bits(&got), bits(&want), "{h}x{w}");
        }
        for (h, w) in [(64, 132), (48, 192)] {
            assert!(
                matches!(Session::for_size(&model, 1, h, w), Err(Error::TooLarge(_))),
                "{h}x{w} must be refused"
            );
        }
        // The device is still usable after the refusals.
        run(&model, 8, 16).unwrap();
    });
}

/// In f16 storage a tensor's buffer holds 2 bytes a value, so the limit admits twice the
/// values: the size refused above in f32 fits, and the refusal of a larger one counts 2 bytes.
#[test]
fn the_binding_limit_counts_the_bytes_of_f16_storage() {
    with_timeout(300, || {
        let d = tmp("limit-f16");
        let (graph, params) = widening_graph(8);
        let small = Context::with_options(&ContextOptions {
            max_binding_bytes: Some(LIMIT),
            storage: Storage::F16,
            tune: untuned(),
            ..ContextOptions::default()
        })
        .expect("a device with f16 storage and a forced binding limit");
        let model = load_model(&small, &d, "widening", &graph, &params).unwrap();
        // 64x256: `wide` is [1, 8, 64, 256], 2 · 131072 = 262144 bytes: at the limit, so it runs.
        let out = run(&model, 64, 256).unwrap_or_else(|e| panic!("64x256 in f16: {e}"));
        assert!(out.iter().all(|v| v.is_finite()));
        // 64x512: 524288 bytes. The largest that fit, worked by hand: 8·64·w·2 ≤ 262144 → w ≤
        // 256; at the aspect ratio 1:8, h = 4k, w = 32k: 8·4k·32k·2 ≤ 262144 → k ≤ 11.3 → 44x352.
        let e = Session::for_size(&model, 1, 64, 512)
            .err()
            .expect("refused");
        let msg = e.to_string();
        let Error::TooLarge(t) = e else {
            panic!("expected Error::TooLarge, got {msg}")
        };
        assert_eq!(
            (t.tensor.as_str(), t.needed, t.limit),
            ("wide", 524288, LIMIT),
            "{msg}"
        );
        assert_eq!(t.at_height, Some((64, 256)), "{msg}");
        assert_eq!(t.at_aspect, Some((44, 352)), "{msg}");
        run(&model, 44, 352).unwrap_or_else(|e| panic!("44x352 in f16: {e}"));
    });
}

#[test]
fn parameters_over_the_forced_limit_are_refused_and_chunked_conv_weights_are_not_bound_whole() {
    with_timeout(300, || {
        let d = tmp("params");
        let small = forced(LIMIT);
        // nconv2d binds its weights as one storage buffer: 64·64·5·5 f32 = 409600 bytes.
        let graph = json!({
            "format": "depthc-graph", "format_version": 1, "provenance": {"model": "big nconv"},
            "inputs": [{"name": "x", "dtype": "f32", "shape": ["N", 64, "H", "W"]},
                       {"name": "c", "dtype": "f32", "shape": ["N", 64, "H", "W"]}],
            "outputs": [{"name": "y", "dtype": "f32", "shape": ["N", 64, "H", "W"]},
                        {"name": "cy", "dtype": "f32", "shape": ["N", 64, "H", "W"]}],
            "nodes": [{"name": "big_nconv", "op": "nconv2d", "inputs": ["x", "c"], "outputs": ["y", "cy"],
                       "attrs": {"padding": [2, 2]}, "params": {"weight": "w", "bias": "b"}}]
        });
        let params = [
            ("w", vec![64, 64, 5, 5], vec![0.01f32; 64 * 64 * 25]),
            ("b", vec![64], vec![0.0; 64]),
        ];
        let e = load_model(&small, &d, "nconv", &graph, &params)
            .err()
            .expect("refused");
        let msg = e.to_string();
        match &e {
            Error::Limit {
                what,
                needed,
                limit,
            } => {
                assert!(what.contains("big_nconv/weight"), "{msg}");
                assert!(*needed >= 409600, "{msg}");
                assert_eq!(*limit, LIMIT, "{msg}");
            }
            _ => panic!("expected Error::Limit, got {msg}"),
        }
        assert!(msg.contains("262144"), "{msg}");

        // conv2d keeps its weights in 64 KiB uniform chunks: 32·32·5·5 f32 = 409600 bytes of
        // weights load and run under the 256 KiB limit, as on the unrestricted device.
        let c = 32;
        let graph = json!({
            "format": "depthc-graph", "format_version": 1, "provenance": {"model": "big conv"},
            "inputs": [{"name": "sparse_depth", "dtype": "f32", "shape": ["N", 1, "H", "W"]}],
            "outputs": [{"name": "depth", "dtype": "f32", "shape": ["N", 1, "H", "W"]}],
            "nodes": [
                {"name": "up", "op": "conv2d", "inputs": ["sparse_depth"], "outputs": ["a"],
                 "params": {"weight": "w0"}},
                {"name": "big", "op": "conv2d", "inputs": ["a"], "outputs": ["b"],
                 "attrs": {"padding": [2, 2]}, "params": {"weight": "w1", "bias": "b1"}},
                {"name": "down", "op": "conv2d", "inputs": ["b"], "outputs": ["depth"],
                 "params": {"weight": "w2"}}
            ]
        });
        let params = [
            ("w0", vec![c, 1, 1, 1], values(c, 4)),
            ("w1", vec![c, c, 5, 5], values(c * c * 25, 5)),
            ("b1", vec![c], values(c, 6)),
            ("w2", vec![1, c, 1, 1], values(c, 8)),
        ];
        let got = run(
            &load_model(&small, &d, "conv", &graph, &params).unwrap(),
            16,
            20,
        )
        .unwrap();
        let want = run(
            &load_model(&gpu(), &d, "conv", &graph, &params).unwrap(),
            16,
            20,
        )
        .unwrap();
        assert_eq!(bits(&got), bits(&want));
    });
}

fn depthc(args: &[&str], limit: u64) -> Output {
    Command::new(env!("CARGO_BIN_EXE_depthc"))
        .args(args)
        .env("DEPTHC_MAX_BINDING_BYTES", limit.to_string())
        .output()
        .expect("run depthc")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// IP-Basic's tensors are all `[1, 1, H, W]`: under a 1000000-byte limit the largest width at
/// height 352 is ⌊1000000 / (4·352)⌋ = 710, and at 1216:352 the largest height is 269
/// (269 × ⌊269·1216/352⌋ = 269 × 929, 999604 bytes; 270 × 932 is 1006560).
const IPBASIC_REFUSAL: [&str; 5] = [
    "input 352x1216 (HxW) is too large",
    "1712128 bytes",
    "limit of 1000000 bytes",
    "352x710 at height 352",
    "269x929 at the same aspect ratio",
];

#[test]
fn the_cli_shows_the_refusal_under_depthc_max_binding_bytes() {
    with_timeout(300, || {
        let d = tmp("cli");
        let o = depthc(&["info", "ipbasic-fast", "--size", "352x1216"], 1_000_000);
        assert!(!o.status.success(), "{}", text(&o));
        for n in IPBASIC_REFUSAL {
            assert!(text(&o).contains(n), "info: '{n}' missing:\n{}", text(&o));
        }
        // The size it names plans.
        let o = depthc(&["info", "ipbasic-fast", "--size", "352x710"], 1_000_000);
        assert!(o.status.success(), "{}", text(&o));
        // A value that is not a byte count is refused by name.
        let bad = Command::new(env!("CARGO_BIN_EXE_depthc"))
            .args(["info", "ipbasic-fast"])
            .env("DEPTHC_MAX_BINDING_BYTES", "lots")
            .output()
            .unwrap();
        assert!(!bad.status.success());
        assert!(
            text(&bad).contains("DEPTHC_MAX_BINDING_BYTES=lots"),
            "{}",
            text(&bad)
        );

        // `run` and `complete` on a 352x1216 KITTI frame.
        let frame = d.join("f.png");
        image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_pixel(
            1216,
            352,
            image::Luma([2560]),
        )
        .save(&frame)
        .unwrap();
        let input = format!("sparse_depth={}", frame.display());
        let out = d.join("out.safetensors");
        let o = depthc(
            &[
                "run",
                "ipbasic-fast",
                "--input",
                &input,
                "-o",
                out.to_str().unwrap(),
            ],
            1_000_000,
        );
        assert!(!o.status.success(), "{}", text(&o));
        for n in IPBASIC_REFUSAL {
            assert!(text(&o).contains(n), "run: '{n}' missing:\n{}", text(&o));
        }
        let o = depthc(
            &[
                "complete",
                frame.to_str().unwrap(),
                "-o",
                d.join("done").to_str().unwrap(),
                "--model",
                "ipbasic-fast",
            ],
            1_000_000,
        );
        assert!(!o.status.success(), "{}", text(&o));
        let all = text(&o);
        assert!(
            all.lines()
                .any(|l| l.contains("f.png") && IPBASIC_REFUSAL.iter().all(|n| l.contains(n))),
            "complete: the frame's line lacks the refusal:\n{all}"
        );
    });
}

/// The default model on a 16x32 frame with a few depths, from a fresh session.
fn default_model_output(ctx: &Arc<Context>) -> depthc::Result<Vec<f32>> {
    let model = models::resolve(ctx, models::DEFAULT_MODEL)?;
    let mut s = Session::for_size(&model, 1, 16, 32)?;
    let mut frame = vec![0u16; 16 * 32];
    for (i, v) in frame.iter_mut().enumerate().step_by(7) {
        *v = 256 * (5 + (i % 40) as u16);
    }
    let mut depth = vec![0f32; 16 * 32];
    s.run_into(
        &[("sparse_depth", Input::KittiDepth(&frame))],
        &mut [("depth", &mut depth)],
    )?;
    Ok(depth)
}

#[test]
fn a_lost_device_is_an_error_and_a_new_context_runs_correctly() {
    with_timeout(300, || {
        let want = default_model_output(&gpu()).unwrap();
        let ctx = Context::with_options(&ContextOptions::default()).unwrap();
        let model = models::resolve(&ctx, models::DEFAULT_MODEL).unwrap();
        let mut s = Session::for_size(&model, 1, 16, 32).unwrap();
        let zeros = vec![0f32; 16 * 32];
        let mut out = vec![0f32; 16 * 32];
        s.run_into(
            &[("sparse_depth", Input::F32(&zeros))],
            &mut [("depth", &mut out)],
        )
        .unwrap();

        // A real loss: wgpu reports it through the device-lost callback only.
        ctx.device.destroy();
        let lost = |what: &str, r: depthc::Result<()>| match r {
            Err(Error::DeviceLost { reason }) => eprintln!("{what}: device lost: {reason}"),
            Err(e) => panic!("{what}: expected Error::DeviceLost, got {e}"),
            Ok(()) => panic!("{what}: succeeded on a destroyed device"),
        };
        lost(
            "run",
            s.run_into(
                &[("sparse_depth", Input::F32(&zeros))],
                &mut [("depth", &mut out)],
            ),
        );
        lost(
            "new session",
            Session::for_size(&model, 1, 16, 32).map(|_| ()),
        );
        lost("load", models::resolve(&ctx, "ipbasic-fast").map(|_| ()));
        let e = Session::for_size(&model, 1, 16, 32)
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("device lost") && e.contains("new Context"),
            "{e}"
        );
        drop((s, model, ctx));

        // A new context on the same adapter computes what the untouched one does.
        let again = Context::with_options(&ContextOptions::default()).unwrap();
        assert_eq!(bits(&default_model_output(&again).unwrap()), bits(&want));
    });
}

#[test]
fn an_allocation_failure_is_an_error_and_the_context_goes_on() {
    with_timeout(300, || {
        let want = default_model_output(&gpu()).unwrap();
        // The 3rd buffer of this context fails: the default model has no parameters, so the
        // session's tensors are the first buffers.
        let ctx = Context::with_options(&ContextOptions {
            fail_buffer_creation: Some(3),
            ..ContextOptions::default()
        })
        .unwrap();
        match default_model_output(&ctx) {
            Err(Error::OutOfMemory { what, bytes }) => {
                assert!(what.contains("buffer 'tensor/"), "{what}");
                assert!(bytes.is_some_and(|b| b >= 16 * 32 * 4), "{what}: {bytes:?}");
            }
            Err(e) => panic!("expected Error::OutOfMemory, got {e}"),
            Ok(_) => panic!("the injected failure did not fire"),
        }
        // The same context, then a new one, run correctly.
        assert_eq!(bits(&default_model_output(&ctx).unwrap()), bits(&want));
        let again = Context::new().unwrap();
        assert_eq!(bits(&default_model_output(&again).unwrap()), bits(&want));
    });
}

/// `sparse_depth`, `rgb` and `intrinsics` in, each copied out (relu of the valid values).
fn three_input_model() -> Arc<Model> {
    let node = |n: &str| json!({"name": format!("copy_{n}"), "op": "relu", "inputs": [n], "outputs": [format!("{n}_out")]});
    let graph = json!({
        "format": "depthc-graph", "format_version": 1, "provenance": {"model": "three inputs"},
        "inputs": [{"name": "sparse_depth", "dtype": "f32", "shape": ["N", 1, "H", "W"]},
                   {"name": "rgb", "dtype": "f32", "shape": ["N", 3, "H", "W"]},
                   {"name": "intrinsics", "dtype": "f32", "shape": ["N", 4]}],
        "outputs": [{"name": "sparse_depth_out", "dtype": "f32", "shape": ["N", 1, "H", "W"]},
                    {"name": "rgb_out", "dtype": "f32", "shape": ["N", 3, "H", "W"]},
                    {"name": "intrinsics_out", "dtype": "f32", "shape": ["N", 4]}],
        "nodes": [node("sparse_depth"), node("rgb"), node("intrinsics")]
    });
    let graph = depthc::graph::Graph::from_json(&graph.to_string()).unwrap();
    Model::from_graph(&gpu(), graph, "three inputs").unwrap()
}

#[test]
fn bad_values_are_refused_naming_the_input_the_count_and_the_first() {
    with_timeout(120, || {
        let model = three_input_model();
        let (h, w) = (4, 6);
        let mut s = Session::for_size(&model, 1, h, w).unwrap();
        let depth = vec![1.5f32; h * w];
        let rgb = vec![0.5f32; 3 * h * w];
        let k = [Intrinsics::new(100.0, 100.0, 3.0, 2.0).unwrap()];
        let mut out = vec![0f32; h * w];
        let mut run = |d: Input, c: Input, k: Input| {
            s.run_into(
                &[("sparse_depth", d), ("rgb", c), ("intrinsics", k)],
                &mut [("sparse_depth_out", &mut out)],
            )
            .map_err(|e| e.to_string())
        };
        let refused = |r: Result<(), String>, needles: &[&str]| {
            let e = r.expect_err("accepted");
            for n in needles {
                assert!(e.contains(n), "'{n}' missing: {e}");
            }
            eprintln!("refused: {e}");
        };
        let mut nan = depth.clone();
        nan[9] = f32::NAN;
        nan[20] = f32::INFINITY;
        refused(
            run(Input::F32(&nan), Input::F32(&rgb), Input::Intrinsics(&k)),
            &[
                "input 'sparse_depth'",
                "2 NaN or infinite of 24 values",
                "index 9 [0, 0, 1, 3]",
                "NaN",
                "finite metres",
            ],
        );
        let mut neg = depth.clone();
        neg[13] = -0.25;
        neg[14] = -3.0;
        neg[15] = f32::NEG_INFINITY;
        refused(
            run(Input::F32(&neg), Input::F32(&rgb), Input::Intrinsics(&k)),
            &[
                "'sparse_depth'",
                "1 NaN or infinite and 2 negative of 24 values",
                "index 13 [0, 0, 2, 1]",
                "-0.25",
                "≥ 0",
            ],
        );
        // Colour may be negative (normalised), not infinite.
        let mut c = rgb.clone();
        c[0] = -1.0;
        run(Input::F32(&depth), Input::F32(&c), Input::Intrinsics(&k)).unwrap();
        c[70] = f32::INFINITY;
        refused(
            run(Input::F32(&depth), Input::F32(&c), Input::Intrinsics(&k)),
            &[
                "input 'rgb'",
                "1 NaN or infinite of 72 values",
                "index 70 [0, 2, 3, 4]",
                "inf",
                "must be finite",
            ],
        );
        // u16 depth is for depth inputs only.
        let raw = vec![0u16; 3 * h * w];
        refused(
            run(
                Input::F32(&depth),
                Input::KittiDepth(&raw),
                Input::Intrinsics(&k),
            ),
            &[
                "input 'rgb'",
                "KITTI u16 depth values",
                "[N, 3, H, W]",
                "give f32",
            ],
        );
        let raw4 = vec![0u16; 4];
        refused(
            run(
                Input::F32(&depth),
                Input::F32(&rgb),
                Input::Millimetres(&raw4),
            ),
            &["input 'intrinsics'", "u16 millimetre depth", "[N, 4]"],
        );
        // Intrinsics built without `Intrinsics::new`.
        let bad_k = [Intrinsics {
            fx: 0.0,
            fy: 100.0,
            cx: 3.0,
            cy: f64::NAN,
        }];
        refused(
            run(
                Input::F32(&depth),
                Input::F32(&rgb),
                Input::Intrinsics(&bad_k),
            ),
            &["input 'intrinsics'", "camera 0", "fx=0", "fx and fy > 0"],
        );
        let mut kf = [100f32, 100.0, 3.0, 2.0];
        kf[3] = f32::NAN;
        refused(
            run(Input::F32(&depth), Input::F32(&rgb), Input::F32(&kf)),
            &[
                "input 'intrinsics'",
                "1 NaN or infinite of 4 values",
                "index 3 [0, 3]",
            ],
        );
        // The session still runs, and `Session::run` checks the same way.
        run(Input::F32(&depth), Input::F32(&rgb), Input::Intrinsics(&k)).unwrap();
        drop(run);
        let t = |shape: Vec<usize>, data: Vec<f32>| Tensor::new(shape, data).unwrap();
        let e = s
            .run(&[
                ("sparse_depth", &t(vec![1, 1, h, w], nan.clone())),
                ("rgb", &t(vec![1, 3, h, w], rgb.clone())),
                ("intrinsics", &t(vec![1, 4], vec![100.0, 100.0, 3.0, 2.0])),
            ])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("'sparse_depth'") && e.contains("2 NaN or infinite"),
            "{e}"
        );
    });
}

#[test]
fn files_that_are_not_models_are_refused_by_name() {
    with_timeout(120, || {
        let d = tmp("not-models");
        let png = d.join("frame.png");
        image::GrayImage::from_pixel(8, 4, image::Luma([9]))
            .save(&png)
            .unwrap();
        let missing = d.join("nowhere.safetensors");
        for (path, why) in [(&png, "safetensors"), (&missing, "")] {
            let e = match Model::load(&gpu(), path) {
                Ok(_) => panic!("{}: loaded", path.display()),
                Err(e) => e.to_string(),
            };
            assert!(
                e.contains(&path.display().to_string()) && e.contains(why),
                "{e}"
            );
        }
        // A built-in name that is not one says which exist.
        let e = models::resolve(&gpu(), "ipbasic-nonesuch")
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.contains("ipbasic-nonesuch") && e.contains(models::DEFAULT_MODEL),
            "{e}"
        );
    });
}

/// Float EXR frames can hold what a KITTI PNG (uint16) cannot: `complete` reports such a frame
/// by name with its reason and completes the others.
#[test]
fn exr_frames_with_infinite_or_negative_depth_are_reported_and_the_others_complete() {
    with_timeout(300, || {
        let d = tmp("exr");
        let inp = d.join("in");
        std::fs::create_dir_all(&inp).unwrap();
        let frame = |edit: &dyn Fn(&mut Vec<f32>)| {
            let mut t = Tensor::zeros(vec![1, 1, 32, 48]);
            for i in (0..t.data.len()).step_by(5) {
                t.data[i] = 10.0;
            }
            edit(&mut t.data);
            t
        };
        let write =
            |name: &str, t: &Tensor| depthc::io::depth::write_exr(&inp.join(name), t).unwrap();
        write("a_good.exr", &frame(&|_| {}));
        write("b_negative.exr", &frame(&|v| v[50] = -4.0));
        write("c_infinite.exr", &frame(&|v| v[7] = f32::INFINITY));
        write("d_good.exr", &frame(&|_| {}));
        let out = d.join("out");
        let o = Command::new(env!("CARGO_BIN_EXE_depthc"))
            .args([
                "complete",
                inp.to_str().unwrap(),
                "-o",
                out.to_str().unwrap(),
            ])
            .output()
            .unwrap();
        let all = text(&o);
        assert!(
            !o.status.success(),
            "a failed frame must fail the run:\n{all}"
        );
        for (name, why) in [
            (
                "b_negative.exr",
                "1 negative depth value(s) (first -4 m at row 1, column 2)",
            ),
            (
                "c_infinite.exr",
                "1 NaN or infinite depth value(s) (first at row 0, column 7)",
            ),
        ] {
            assert!(
                all.lines().any(|l| l.contains(name) && l.contains(why)),
                "{name}: '{why}' not reported:\n{all}"
            );
        }
        assert!(all.contains("done 2, skipped 0, failed 2"), "{all}");
        for n in ["a_good.png", "d_good.png"] {
            assert!(out.join(n).is_file(), "{n} missing:\n{all}");
        }
        assert!(!out.join("b_negative.png").exists() && !out.join("c_infinite.png").exists());
    });
}

/// wgpu's default for an error outside an error scope is a panic; depthc keeps it and returns it
/// from the next call on the context, which then goes on working.
#[test]
fn an_error_outside_any_scope_is_returned_not_panicked() {
    with_timeout(120, || {
        let ctx = Context::with_options(&ContextOptions::default()).unwrap();
        let model = models::resolve(&ctx, models::DEFAULT_MODEL).unwrap();
        // Straight to wgpu, past depthc's checks and scopes: over max_buffer_size is invalid.
        let _invalid = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("deliberately invalid"),
            size: ctx.limits.max_buffer_size + 4,
            usage: wgpu::BufferUsages::STORAGE,
            mapped_at_creation: false,
        });
        let e = match Session::for_size(&model, 1, 16, 32) {
            Err(Error::Gpu(m)) => m,
            Err(e) => panic!("expected Error::Gpu, got {e}"),
            Ok(_) => panic!("the uncaptured error was lost"),
        };
        assert!(
            e.contains("outside an error scope") && e.contains("deliberately invalid"),
            "{e}"
        );
        // Reported once; the context works.
        assert_eq!(
            bits(&default_model_output(&ctx).unwrap()),
            bits(&default_model_output(&gpu()).unwrap())
        );
    });
}
