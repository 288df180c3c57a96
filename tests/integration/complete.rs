//! `depthc complete` end to end: failed frames are reported and skipped, `--resume` redoes
//! nothing and leaves no `.partial` file, shards (explicit, Slurm, Kubernetes) partition the
//! inputs, every `--format` decodes back to the right values, the `--json` summary parses, models
//! with a spatial multiple / colour / intrinsics inputs get what they need, and the real KITTI
//! frames complete with the default model and score as `depthc eval` scores them.

use crate::common;

use common::model_file;

use serde_json::{json, Value};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant, SystemTime};

/// The small real network used where the values do not matter (NCNN unguided, random weights).
fn ncnn_fixture() -> PathBuf {
    common::repo().join("tests/fixtures/ncnn_unguided__16x16.safetensors")
}

fn tmp(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("complete-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `depthc complete ARGS` with the sharding variables of the test's own environment removed and
/// `env` set.
fn command(args: &[&str], env: &[(&str, String)]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_depthc"));
    c.arg("complete").args(args);
    for v in [
        "SLURM_ARRAY_TASK_ID",
        "SLURM_ARRAY_TASK_COUNT",
        "SLURM_ARRAY_TASK_MIN",
        "SLURM_ARRAY_TASK_MAX",
        "SLURM_ARRAY_TASK_STEP",
        "JOB_COMPLETION_INDEX",
    ] {
        c.env_remove(v);
    }
    for (k, v) in env {
        c.env(k, v);
    }
    c
}

fn complete_env(args: &[&str], env: &[(&str, String)]) -> Output {
    command(args, env).output().expect("run depthc complete")
}

fn complete(args: &[&str]) -> Output {
    complete_env(args, &[])
}

fn text(o: &Output) -> String {
    format!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn ok(o: Output) -> Output {
    assert!(o.status.success(), "depthc complete failed:\n{}", text(&o));
    o
}

fn json_of(o: &Output) -> Value {
    serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("--json printed no JSON ({e}):\n{}", text(o)))
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Writes raw uint16 values as a KITTI depth PNG.
fn write_u16_png(path: &Path, w: usize, h: usize, raw: Vec<u16>) {
    image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w as u32, h as u32, raw)
        .unwrap()
        .save(path)
        .unwrap();
}

/// A sparse frame: about 10 % of the pixels hold a depth in 2–60 m (a multiple of 1/256 m).
fn sparse_raw(w: usize, h: usize, seed: u64) -> Vec<u16> {
    let mut rng = depthc::testing::Rng::new(seed);
    (0..w * h)
        .map(|_| {
            if rng.uniform() < 0.1 {
                (rng.range(2.0, 60.0) * 256.0) as u16
            } else {
                0
            }
        })
        .collect()
}

fn write_frames(dir: &Path, names: &[&str], w: usize, h: usize) {
    std::fs::create_dir_all(dir).unwrap();
    for (i, n) in names.iter().enumerate() {
        write_u16_png(
            &dir.join(format!("{n}.png")),
            w,
            h,
            sparse_raw(w, h, 1000 + i as u64),
        );
    }
}

fn read_u16_png(path: &Path) -> (usize, usize, Vec<u16>) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(
        matches!(img, image::DynamicImage::ImageLuma16(_)),
        "{} is not a uint16 PNG",
        path.display()
    );
    let img = img.to_luma16();
    (img.width() as usize, img.height() as usize, img.into_raw())
}

/// Every file under `dir` (relative path), recursively.
fn files(dir: &Path) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(dir).unwrap().display().to_string());
            }
        }
    }
    out
}

fn partials(dir: &Path) -> Vec<String> {
    files(dir)
        .into_iter()
        .filter(|f| f.ends_with(".partial"))
        .collect()
}

/// File → (modification time, bytes).
fn snapshot(dir: &Path) -> BTreeMap<String, (SystemTime, Vec<u8>)> {
    files(dir)
        .into_iter()
        .map(|f| {
            let p = dir.join(&f);
            (
                f,
                (
                    std::fs::metadata(&p).unwrap().modified().unwrap(),
                    std::fs::read(&p).unwrap(),
                ),
            )
        })
        .collect()
}

/// `depth = relu(sparse_depth)`: the identity on valid inputs, so outputs can be checked exactly.
fn identity_model(dir: &Path, provenance: Value, shape: Value) -> PathBuf {
    let graph = json!({
        "format": "depthc-graph", "format_version": 1, "provenance": provenance,
        "inputs": [{"name": "sparse_depth", "dtype": "f32", "shape": shape}],
        "outputs": [{"name": "depth", "dtype": "f32", "shape": shape}],
        "nodes": [{"name": "copy", "op": "relu", "inputs": ["sparse_depth"], "outputs": ["depth"]}]
    });
    model_file(&dir.join("identity.safetensors"), &graph, &[])
}

fn frame<'a>(summary: &'a Value, name: &str) -> &'a Value {
    summary["frames"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["input"].as_str().unwrap().ends_with(name))
        .unwrap_or_else(|| panic!("no frame {name} in {summary}"))
}

fn names_with_status(summary: &Value, status: &str) -> BTreeSet<String> {
    summary["frames"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["status"] == status)
        .map(|f| {
            Path::new(f["input"].as_str().unwrap())
                .file_name()
                .unwrap()
                .to_string_lossy()
                .into_owned()
        })
        .collect()
}

#[test]
fn corrupted_and_invalid_frames_are_reported_and_the_rest_complete() {
    let d = tmp("corrupt");
    let (inp, out) = (d.join("in"), d.join("out"));
    write_frames(&inp, &["a", "c", "e"], 96, 64);
    // A frame of another size gets a session of its own.
    write_u16_png(&inp.join("f.png"), 48, 32, sparse_raw(48, 32, 7));
    // A truncated PNG, an 8-bit PNG, an EXR with a NaN, a safetensors map with a negative depth.
    let good = std::fs::read(inp.join("a.png")).unwrap();
    std::fs::write(inp.join("b.png"), &good[..good.len() / 3]).unwrap();
    image::GrayImage::from_pixel(96, 64, image::Luma([9]))
        .save(inp.join("d.png"))
        .unwrap();
    let mut nan = depthc::Tensor::zeros(vec![1, 1, 64, 96]);
    nan.data[5] = f32::NAN;
    depthc::io::depth::write_exr(&inp.join("g.exr"), &nan).unwrap();
    let mut neg = depthc::Tensor::zeros(vec![1, 1, 64, 96]);
    neg.data[100] = -2.0;
    depthc::io::tensors::write_safetensors(
        &inp.join("h.safetensors"),
        &[("sparse_depth".into(), neg)],
        None,
    )
    .unwrap();

    let o = complete(&[s(&inp), "-o", s(&out), "--model", s(&ncnn_fixture())]);
    assert!(
        !o.status.success(),
        "exit status must be non-zero when a frame failed:\n{}",
        text(&o)
    );
    let all = text(&o);
    for (name, why) in [
        ("b.png", "cannot decode PNG"),
        ("d.png", "16-bit"),
        ("g.exr", "NaN"),
        ("h.safetensors", "negative"),
    ] {
        assert!(
            all.lines().any(|l| l.contains(name) && l.contains(why)),
            "{name} with reason '{why}' not reported:\n{all}"
        );
    }
    assert!(all.contains("done 4, skipped 0, failed 4"), "{all}");
    let written = files(&out);
    for n in ["a", "c", "e", "f"] {
        assert!(
            written.contains(&format!("{n}.png")),
            "{n}.png missing: {written:?}"
        );
    }
    assert_eq!(
        written.len(),
        4,
        "failed frames must write nothing: {written:?}"
    );
    assert_eq!(read_u16_png(&out.join("f.png")).0, 48);

    // The same with --json: per-frame status and reason.
    let o = complete(&[
        s(&inp),
        "-o",
        s(&out),
        "--model",
        s(&ncnn_fixture()),
        "--json",
    ]);
    assert!(!o.status.success());
    let v = json_of(&o);
    assert_eq!(
        names_with_status(&v, "failed"),
        ["b.png", "d.png", "g.exr", "h.safetensors"]
            .map(String::from)
            .into()
    );
    assert!(frame(&v, "g.exr")["error"]
        .as_str()
        .unwrap()
        .contains("NaN"));

    // A model planned for one fixed size: a frame of another size fails with the reason.
    let fixed = identity_model(&d, json!({"model": "fixed"}), json!([1, 1, 64, 96]));
    let o = complete(&[
        s(&inp.join("a.png")),
        s(&inp.join("f.png")),
        "-o",
        s(&d.join("out_fixed")),
        "--model",
        s(&fixed),
    ]);
    assert!(!o.status.success());
    let all = text(&o);
    assert!(
        all.lines()
            .any(|l| l.contains("f.png") && l.contains("the model expects [1, 1, 64, 96]")),
        "{all}"
    );
    assert!(d.join("out_fixed/a.png").is_file());
}

#[test]
fn resume_skips_finished_frames_and_clears_partial_files() {
    let d = tmp("resume");
    let (inp, out) = (d.join("in"), d.join("out"));
    let names = ["f0", "f1", "f2", "f3", "f4", "f5"];
    write_frames(&inp, &names, 96, 64);
    let model = ncnn_fixture();
    let args = |extra: &[&str]| -> Vec<String> {
        let mut a: Vec<String> = [
            s(&inp),
            "-o",
            s(&out),
            "--model",
            s(&model),
            "--format",
            "kitti,exr",
            "--preview",
            "--json",
        ]
        .map(String::from)
        .to_vec();
        a.extend(extra.iter().map(|x| x.to_string()));
        a
    };
    let run = |extra: &[&str]| -> Output {
        let a = args(extra);
        complete(&a.iter().map(String::as_str).collect::<Vec<_>>())
    };
    ok(run(&[]));
    // An interrupted second run: f4 lost its EXR, f5 everything; stale .partial files of a
    // frame that is complete (f1) and of one that is not (f4).
    std::fs::remove_file(out.join("exr/f4.exr")).unwrap();
    for f in ["f5.png", "exr/f5.exr", "preview/f5.png"] {
        std::fs::remove_file(out.join(f)).unwrap();
    }
    std::fs::write(out.join("f1.png.partial"), b"half a png").unwrap();
    std::fs::write(out.join("exr/f4.exr.partial"), b"half an exr").unwrap();
    let before = snapshot(&out);
    std::thread::sleep(Duration::from_millis(20));

    let v = json_of(&ok(run(&["--resume"])));
    assert_eq!(
        (
            v["done"].as_u64(),
            v["skipped"].as_u64(),
            v["failed"].as_u64()
        ),
        (Some(2), Some(4), Some(0)),
        "{v}"
    );
    assert_eq!(
        names_with_status(&v, "done"),
        ["f4.png", "f5.png"].map(String::from).into()
    );
    assert!(partials(&out).is_empty(), "left: {:?}", partials(&out));
    let after = snapshot(&out);
    for (f, (mtime, bytes)) in &before {
        if f.ends_with(".partial") || f.contains("f4") {
            continue;
        }
        let (m2, b2) = &after[f];
        assert!(m2 == mtime && b2 == bytes, "{f} was rewritten by --resume");
    }
    for n in names {
        for f in [
            format!("{n}.png"),
            format!("exr/{n}.exr"),
            format!("preview/{n}.png"),
        ] {
            assert!(after.contains_key(&f), "{f} missing after --resume");
        }
    }
    // Nothing left to do.
    let v = json_of(&ok(run(&["--resume"])));
    assert_eq!(
        (v["done"].as_u64(), v["skipped"].as_u64()),
        (Some(0), Some(6))
    );
    assert_eq!(snapshot(&out), after);
}

#[test]
fn resume_after_a_killed_run_redoes_nothing() {
    let d = tmp("kill");
    let (inp, out) = (d.join("in"), d.join("out"));
    let names: Vec<String> = (0..16).map(|i| format!("k{i:02}")).collect();
    write_frames(
        &inp,
        &names.iter().map(String::as_str).collect::<Vec<_>>(),
        192,
        128,
    );
    let model = ncnn_fixture();
    let args = [
        s(&inp),
        "-o",
        s(&out),
        "--model",
        s(&model),
        "--format",
        "kitti,exr,ros16,ros32",
        "--preview",
        "--prefetch",
        "1",
    ];
    let mut child = command(&args, &[])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = Instant::now();
    // Kill it once a few frames are finished (the last file of a frame is its preview).
    while !out.join("preview/k03.png").exists() && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(5));
    }
    // The kill must land mid-run: the run still going, k03 finished (not the 60 s timeout).
    let exited_before_kill = child.try_wait().unwrap();
    let _ = child.kill();
    let _ = child.wait();
    assert!(
        exited_before_kill.is_none(),
        "depthc complete exited ({exited_before_kill:?}) before the kill: nothing was interrupted"
    );
    assert!(
        out.join("preview/k03.png").exists(),
        "no frame finished within 60 s, so the kill did not land mid-run"
    );
    let complete_frames: Vec<&String> = names
        .iter()
        .filter(|n| {
            [
                format!("{n}.png"),
                format!("exr/{n}.exr"),
                format!("ros16/{n}.png"),
                format!("ros32/{n}.exr"),
                format!("preview/{n}.png"),
            ]
            .iter()
            .all(|f| out.join(f).is_file())
        })
        .collect();
    eprintln!(
        "killed with {} of {} frames complete, {} files written",
        complete_frames.len(),
        names.len(),
        files(&out).len()
    );
    // Some frames done and some not at kill time, or --resume below would test nothing.
    assert!(
        !complete_frames.is_empty() && complete_frames.len() < names.len(),
        "killed with {} of {} frames complete: the kill did not land mid-run",
        complete_frames.len(),
        names.len()
    );
    let before = snapshot(&out);

    let mut a = args.to_vec();
    a.extend(["--resume", "--json"]);
    let v = json_of(&ok(complete(&a)));
    assert_eq!(
        v["skipped"].as_u64(),
        Some(complete_frames.len() as u64),
        "{v}"
    );
    assert_eq!(
        v["done"].as_u64(),
        Some((names.len() - complete_frames.len()) as u64)
    );
    assert!(partials(&out).is_empty(), "left: {:?}", partials(&out));
    let after = snapshot(&out);
    for n in &complete_frames {
        for (f, old) in before
            .iter()
            .filter(|(f, _)| Path::new(f).file_stem().unwrap().to_string_lossy() == n.as_str())
        {
            assert!(&after[f] == old, "{f} of a finished frame was rewritten");
        }
    }
    assert_eq!(after.len(), 5 * names.len(), "{after:?}");
}

#[test]
fn shards_cover_every_input_once_and_slurm_and_kubernetes_agree() {
    let d = tmp("shard");
    let inp = d.join("in");
    let names: Vec<String> = (0..7).map(|i| format!("s{i}")).collect();
    write_frames(
        &inp,
        &names.iter().map(String::as_str).collect::<Vec<_>>(),
        64,
        48,
    );
    let model = ncnn_fixture();
    let run = |out: &Path, extra: &[&str], env: &[(&str, String)]| -> BTreeSet<String> {
        let mut a = vec![s(&inp), "-o", s(out), "--model", s(&model), "--json"];
        a.extend_from_slice(extra);
        let v = json_of(&ok(complete_env(&a, env)));
        assert_eq!(v["inputs_total"].as_u64(), Some(7));
        names_with_status(&v, "done")
    };
    let out = d.join("out");
    let explicit: Vec<BTreeSet<String>> = (0..3)
        .map(|k| run(&out, &["--shard", &format!("{k}/3")], &[]))
        .collect();
    let mut union = BTreeSet::new();
    for (k, part) in explicit.iter().enumerate() {
        for other in &explicit[k + 1..] {
            assert!(part.is_disjoint(other), "shards overlap: {explicit:?}");
        }
        union.extend(part.iter().cloned());
    }
    let all: BTreeSet<String> = names.iter().map(|n| format!("{n}.png")).collect();
    assert_eq!(union, all);
    assert_eq!(files(&out), all, "the shards' outputs");
    // Frame i (in sorted order) belongs to shard i mod 3.
    assert_eq!(explicit[1], ["s1.png", "s4.png"].map(String::from).into());

    // A Slurm array --array=1-3 and a Kubernetes Indexed Job with 3 completions give the same split.
    for (k, part) in explicit.iter().enumerate() {
        let slurm = [
            ("SLURM_ARRAY_TASK_ID", (k + 1).to_string()),
            ("SLURM_ARRAY_TASK_COUNT", "3".into()),
            ("SLURM_ARRAY_TASK_MIN", "1".into()),
            ("SLURM_ARRAY_TASK_MAX", "3".into()),
        ];
        assert_eq!(
            run(&d.join(format!("slurm{k}")), &[], &slurm),
            *part,
            "slurm task {}",
            k + 1
        );
        let k8s = [("JOB_COMPLETION_INDEX", k.to_string())];
        assert_eq!(
            run(&d.join(format!("k8s{k}")), &["--shard-count", "3"], &k8s),
            *part,
            "kubernetes index {k}"
        );
    }
    // Kubernetes without the count is refused before anything runs.
    let o = complete_env(
        &[s(&inp), "-o", s(&d.join("nocount")), "--model", s(&model)],
        &[("JOB_COMPLETION_INDEX", "0".into())],
    );
    assert!(
        !o.status.success() && text(&o).contains("--shard-count"),
        "{}",
        text(&o)
    );
}

#[test]
fn formats_decode_back_to_the_completed_depth() {
    let d = tmp("formats");
    let (inp, out) = (d.join("in"), d.join("out"));
    std::fs::create_dir_all(&inp).unwrap();
    let (w, h) = (96, 64);
    let mut raw = sparse_raw(w, h, 42);
    // Edge values: the largest KITTI value, and depths beyond ros16's 65.535 m.
    raw[0] = 65535;
    raw[1] = (70.0 * 256.0) as u16;
    raw[2] = 1;
    write_u16_png(&inp.join("x.png"), w, h, raw.clone());
    let model = identity_model(&d, json!({"model": "identity"}), json!(["N", 1, "H", "W"]));
    let o = ok(complete(&[
        s(&inp),
        "-o",
        s(&out),
        "--model",
        s(&model),
        "--format",
        "kitti,exr",
        "--format",
        "ros16,ros32",
        "--json",
    ]));
    let v = json_of(&o);
    assert_eq!(v["formats"], json!(["kitti", "exr", "ros16", "ros32"]));
    let metres: Vec<f32> = raw.iter().map(|&v| v as f32 / 256.0).collect();

    let (pw, ph, kitti) = read_u16_png(&out.join("x.png"));
    assert_eq!((pw, ph), (w, h));
    assert_eq!(kitti, raw, "kitti: uint16 metres·256");

    let exr = depthc::io::depth::read_exr(&out.join("exr/x.exr")).unwrap();
    assert_eq!(exr.shape, vec![1, 1, h, w]);
    assert_eq!(exr.data, metres, "exr: float metres");

    let (_, _, ros16) = read_u16_png(&out.join("ros16/x.png"));
    let want16: Vec<u16> = metres
        .iter()
        .map(|&m| {
            if m > 0.0 && (m as f64 * 1000.0).round() <= 65535.0 {
                (m as f64 * 1000.0).round() as u16
            } else {
                0
            }
        })
        .collect();
    assert_eq!(ros16, want16, "ros16: uint16 millimetres, 0 = invalid");
    assert_eq!(
        (ros16[0], ros16[1], ros16[2]),
        (0, 0, 4),
        "beyond 65.535 m is invalid; 1/256 m = 3.9 mm"
    );

    let ros32 = depthc::io::depth::read_exr(&out.join("ros32/x.exr")).unwrap();
    for (i, (&got, &m)) in ros32.data.iter().zip(&metres).enumerate() {
        if m > 0.0 {
            assert_eq!(got, m, "ros32 pixel {i}");
        } else {
            assert!(
                got.is_nan(),
                "ros32 pixel {i}: no depth must be NaN, got {got}"
            );
        }
    }
}

#[test]
fn json_summary_has_frames_metrics_and_totals() {
    let d = tmp("json");
    let (inp, gt, out) = (d.join("in"), d.join("gt"), d.join("out"));
    write_frames(&inp, &["j0", "j1"], 96, 64);
    // Ground truth = the input (on its valid pixels) plus 1 m: the identity model is 1 m off there.
    std::fs::create_dir_all(&gt).unwrap();
    for n in ["j0", "j1"] {
        let (w, h, raw) = read_u16_png(&inp.join(format!("{n}.png")));
        write_u16_png(
            &gt.join(format!("{n}.png")),
            w,
            h,
            raw.iter()
                .map(|&v| if v > 0 { v + 256 } else { 0 })
                .collect(),
        );
    }
    let model = identity_model(&d, json!({"model": "identity"}), json!(["N", 1, "H", "W"]));
    let o = ok(complete(&[
        s(&inp),
        "-o",
        s(&out),
        "--model",
        s(&model),
        "--gt",
        s(&gt),
        "--preview",
        "--json",
    ]));
    let v = json_of(&o);
    for k in [
        "model",
        "device",
        "output_dir",
        "formats",
        "shard",
        "inputs_total",
        "inputs_in_shard",
        "done",
        "skipped",
        "failed",
        "seconds",
        "frames_per_second",
        "mean",
        "frames",
    ] {
        assert!(v.get(k).is_some(), "no '{k}' in {v}");
    }
    assert_eq!(
        (
            v["done"].as_u64(),
            v["failed"].as_u64(),
            v["inputs_total"].as_u64()
        ),
        (Some(2), Some(0), Some(2))
    );
    assert!(v["frames_per_second"].as_f64().unwrap() > 0.0);
    assert_eq!(
        v["shard"],
        json!({"index": 0, "count": 1, "source": "none"})
    );
    let f = frame(&v, "j1.png");
    assert_eq!(f["status"], "done");
    assert_eq!(
        f["outputs"].as_array().unwrap().len(),
        2,
        "kitti + preview: {f}"
    );
    assert!(
        (f["metrics"]["mae_mm"].as_f64().unwrap() - 1000.0).abs() < 1e-6,
        "{f}"
    );
    assert!((v["mean"]["rmse_mm"].as_f64().unwrap() - 1000.0).abs() < 1e-6);
    // With ground truth the preview has three panels, each with its legend (which widens it).
    let p = image::open(out.join("preview/j1.png")).unwrap();
    assert_eq!(
        (p.width(), p.height()),
        depthc::io::preview::preview_size(64, 96, true)
    );
    assert!(
        p.width() > 96 && p.height() > 3 * 64,
        "{}x{}",
        p.width(),
        p.height()
    );
    // Without --json the same figures come as a table.
    let o = ok(complete(&[
        s(&inp),
        "-o",
        s(&out),
        "--model",
        s(&model),
        "--gt",
        s(&gt),
    ]));
    let t = String::from_utf8_lossy(&o.stdout);
    assert!(
        t.contains("done 2, skipped 0, failed 0") && t.contains("mean of 2 frames"),
        "{t}"
    );
}

#[test]
fn spatial_multiple_pads_and_crops_back() {
    let d = tmp("multiple");
    let (inp, out) = (d.join("in"), d.join("out"));
    std::fs::create_dir_all(&inp).unwrap();
    let (w, h) = (90, 60);
    let raw = sparse_raw(w, h, 3);
    write_u16_png(&inp.join("m.png"), w, h, raw.clone());
    let model = identity_model(
        &d,
        json!({"model": "identity x8", "input_conventions": {"spatial_multiple": 8}}),
        json!(["N", 1, "H", "W"]),
    );
    let o = ok(complete(&[s(&inp), "-o", s(&out), "--model", s(&model)]));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("padded to multiples of 8"),
        "{}",
        text(&o)
    );
    let (pw, ph, got) = read_u16_png(&out.join("m.png"));
    assert_eq!(
        (pw, ph),
        (w, h),
        "the output is cropped back to the input size"
    );
    assert_eq!(got, raw);
}

#[test]
fn guided_models_get_colour_and_intrinsics_or_a_clear_error() {
    let d = tmp("guided");
    let (inp, rgb, out) = (d.join("in"), d.join("rgb"), d.join("out"));
    // A KITTI-sized frame, so --crop kitti applies: 375x1242 → 352x1216 at (23, 13).
    let (w, h) = (1242, 375);
    write_frames(&inp, &["g"], w, h);
    std::fs::create_dir_all(&rgb).unwrap();
    // Red = column / 5, so depth + red / 255 tells which columns arrived.
    image::RgbImage::from_fn(w as u32, h as u32, |x, _| {
        image::Rgb([(x / 5).min(255) as u8, 7, 9])
    })
    .save(rgb.join("g.png"))
    .unwrap();
    // depth = sparse_depth + conv1x1(rgb, [1, 0, 0]); the intrinsics input is taken but unused.
    let graph = json!({
        "format": "depthc-graph", "format_version": 1, "provenance": {"model": "guided test"},
        "inputs": [
            {"name": "sparse_depth", "dtype": "f32", "shape": ["N", 1, "H", "W"]},
            {"name": "rgb", "dtype": "f32", "shape": ["N", 3, "H", "W"]},
            {"name": "intrinsics", "dtype": "f32", "shape": ["N", 4]}
        ],
        "outputs": [{"name": "depth", "dtype": "f32", "shape": ["N", 1, "H", "W"]}],
        "nodes": [
            {"name": "red", "op": "conv2d", "inputs": ["rgb"], "outputs": ["r"], "params": {"weight": "w"}},
            {"name": "sum", "op": "add", "inputs": ["sparse_depth", "r"], "outputs": ["depth"]}
        ]
    });
    let model = model_file(
        &d.join("guided.safetensors"),
        &graph,
        &[("w", vec![1, 3, 1, 1], vec![1.0, 0.0, 0.0])],
    );
    let base = [
        s(&inp),
        "-o",
        s(&out),
        "--model",
        s(&model),
        "--crop",
        "kitti",
    ];

    // Missing inputs: refused before any frame is read, naming the flags.
    let o = complete(&base);
    assert!(!o.status.success());
    let t = text(&o);
    assert!(
        t.contains("--rgb DIR") && t.contains("--intrinsics") && t.contains("--calib"),
        "{t}"
    );
    assert!(!out.join("g.png").exists());

    // --calib with the real KITTI calibration (this part only with ../shared).
    let calib = "data/kitti/calib/calib_cam_to_cam_2011_09_26.txt";
    if let Some(shared) = common::shared_or_skip(&[calib]) {
        let calib = shared.join(calib);
        let mut a = base.to_vec();
        a.extend(["--rgb", s(&rgb), "--calib", s(&calib), "--json"]);
        let v = json_of(&ok(complete(&a)));
        let k = &frame(&v, "g.png")["intrinsics"];
        let close = |x: &Value, want: f64| (x.as_f64().unwrap() - want).abs() < 1e-6;
        assert!(
            close(&k["fx"], 721.5377)
                && close(&k["cx"], 609.5593 - 13.0)
                && close(&k["cy"], 172.854 - 23.0),
            "{k}"
        );
    }
    // --intrinsics are of the file on disk; the crop moves the principal point.
    let mut a = base.to_vec();
    a.extend([
        "--rgb",
        s(&rgb),
        "--intrinsics",
        "700,701,620,180",
        "--json",
    ]);
    let v = json_of(&ok(complete(&a)));
    assert_eq!(
        frame(&v, "g.png")["intrinsics"],
        json!({"fx": 700.0, "fy": 701.0, "cx": 607.0, "cy": 157.0})
    );
    // The cropped output holds depth + red / 255 of the pixel it came from.
    let (_, _, raw_in) = read_u16_png(&inp.join("g.png"));
    let (pw, ph, got) = read_u16_png(&out.join("g.png"));
    assert_eq!((pw, ph), (1216, 352));
    for (y, x) in [(0, 0), (100, 500), (351, 1215)] {
        let m_in = raw_in[(y + 23) * w + x + 13] as f64 / 256.0;
        let red = ((x + 13) / 5).min(255) as f64 / 255.0;
        let want = ((m_in + red) * 256.0).round();
        assert!(
            (got[y * 1216 + x] as f64 - want).abs() <= 1.0,
            "pixel ({y}, {x}): {} vs {want}",
            got[y * 1216 + x]
        );
    }
}

/// The path a guided model takes on real data: the KITTI frame K1 with its colour image
/// (`--rgb DIR`, or the same through `--input rgb=DIR`) and the calibration of its day
/// (`--calib`), `--crop kitti`, and padding to the model's multiple of 64 (352 → 384 rows) for
/// the depth and the colour image alike.
#[test]
fn guided_model_on_a_real_kitti_frame_with_rgb_calib_and_crop() {
    let Some(shared) = common::shared_or_skip(&[
        "data/kitti/velodyne_raw/K1.png",
        "data/kitti/image/K1.png",
        "data/kitti/calib/calib_cam_to_cam_2011_09_26.txt",
    ]) else {
        return;
    };
    let kitti = shared.join("data/kitti");
    let d = tmp("guided-kitti");
    let (inp, rgb) = (d.join("in"), d.join("rgb"));
    std::fs::create_dir_all(&inp).unwrap();
    std::fs::create_dir_all(&rgb).unwrap();
    std::fs::copy(kitti.join("velodyne_raw/K1.png"), inp.join("K1.png")).unwrap();
    std::fs::copy(kitti.join("image/K1.png"), rgb.join("K1.png")).unwrap();
    // depth = sparse_depth + conv1x1(rgb, [1, 0, 0]): the red channel tells which pixels arrived.
    let graph = json!({
        "format": "depthc-graph", "format_version": 1,
        "provenance": {"model": "guided kitti test", "input_conventions": {"spatial_multiple": 64}},
        "inputs": [
            {"name": "sparse_depth", "dtype": "f32", "shape": ["N", 1, "H", "W"]},
            {"name": "rgb", "dtype": "f32", "shape": ["N", 3, "H", "W"]},
            {"name": "intrinsics", "dtype": "f32", "shape": ["N", 4]}
        ],
        "outputs": [{"name": "depth", "dtype": "f32", "shape": ["N", 1, "H", "W"]}],
        "nodes": [
            {"name": "red", "op": "conv2d", "inputs": ["rgb"], "outputs": ["r"], "params": {"weight": "w"}},
            {"name": "sum", "op": "add", "inputs": ["sparse_depth", "r"], "outputs": ["depth"]}
        ]
    });
    let model = model_file(
        &d.join("guided.safetensors"),
        &graph,
        &[("w", vec![1, 3, 1, 1], vec![1.0, 0.0, 0.0])],
    );
    let calib = kitti.join("calib/calib_cam_to_cam_2011_09_26.txt");
    let raw = image::open(inp.join("K1.png")).unwrap().to_luma16();
    let img = image::open(rgb.join("K1.png")).unwrap().to_rgb8();
    let rgb_input = format!("rgb={}", s(&rgb));
    for (n, flags) in [
        ("out", ["--rgb", s(&rgb)]),
        ("out_input", ["--input", rgb_input.as_str()]),
    ] {
        let out = d.join(n);
        let mut a = vec![
            s(&inp),
            "-o",
            s(&out),
            "--model",
            s(&model),
            "--crop",
            "kitti",
            "--calib",
            s(&calib),
            "--json",
        ];
        a.extend(flags);
        let o = ok(complete(&a));
        assert!(
            String::from_utf8_lossy(&o.stderr).contains("padded to multiples of 64"),
            "{}",
            text(&o)
        );
        let v = json_of(&o);
        let k = &frame(&v, "K1.png")["intrinsics"];
        let close = |x: &Value, want: f64| (x.as_f64().unwrap() - want).abs() < 1e-9;
        assert!(
            close(&k["fx"], 721.5377)
                && close(&k["fy"], 721.5377)
                && close(&k["cx"], 609.5593 - 13.0)
                && close(&k["cy"], 172.854 - 23.0),
            "{k}"
        );
        let (pw, ph, got) = read_u16_png(&out.join("K1.png"));
        assert_eq!(
            (pw, ph),
            (1216, 352),
            "cropped back from the padded 384x1216"
        );
        for (y, x) in [(0, 0), (100, 500), (200, 1000), (351, 1215)] {
            let (sy, sx) = (y as u32 + 23, x as u32 + 13);
            let m =
                raw.get_pixel(sx, sy)[0] as f64 / 256.0 + img.get_pixel(sx, sy)[0] as f64 / 255.0;
            let want = (m * 256.0).round();
            assert!(
                (got[y * 1216 + x] as f64 - want).abs() <= 1.0,
                "{n}: pixel ({y}, {x}): {} vs {want}",
                got[y * 1216 + x]
            );
        }
    }
    // A frame without its colour image fails with the file it looked for; the others complete.
    std::fs::copy(kitti.join("velodyne_raw/K3.png"), inp.join("K3.png")).unwrap();
    let o = complete(&[
        s(&inp),
        "-o",
        s(&d.join("out_missing")),
        "--model",
        s(&model),
        "--crop",
        "kitti",
        "--calib",
        s(&calib),
        "--rgb",
        s(&rgb),
    ]);
    assert!(!o.status.success());
    let t = text(&o);
    assert!(
        t.lines()
            .any(|l| l.contains("K3.png") && l.contains("no colour image K3.png")),
        "{t}"
    );
    assert!(t.contains("done 1, skipped 0, failed 1"), "{t}");
}

#[test]
fn inputs_from_files_globs_and_folders_in_name_order() {
    let d = tmp("listing");
    let (inp, out) = (d.join("in"), d.join("out"));
    write_frames(&inp, &["b1", "a2", "c3"], 64, 48);
    std::fs::write(inp.join("notes.txt"), "not a frame").unwrap();
    std::fs::create_dir_all(inp.join("sub")).unwrap();
    write_frames(&inp.join("sub"), &["z9"], 64, 48);
    let model = identity_model(&d, json!({"model": "identity"}), json!(["N", 1, "H", "W"]));
    let order = |specs: &[&str]| -> Vec<String> {
        let mut a = specs.to_vec();
        a.extend(["-o", s(&out), "--model", s(&model), "--json"]);
        let v = json_of(&ok(complete(&a)));
        v["frames"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| {
                Path::new(f["input"].as_str().unwrap())
                    .file_name()
                    .unwrap()
                    .to_string_lossy()
                    .into_owned()
            })
            .collect()
    };
    assert_eq!(
        order(&[s(&inp)]),
        ["a2.png", "b1.png", "c3.png"],
        "folders are not searched recursively"
    );
    assert_eq!(
        order(&[s(&inp.join("*1.png")), s(&inp.join("c?.png"))]),
        ["b1.png", "c3.png"]
    );
    assert_eq!(
        order(&[s(&inp.join("sub")), s(&inp.join("a2.png"))]),
        ["a2.png", "z9.png"]
    );
    let o = complete(&[s(&inp.join("*.exr")), "-o", s(&out), "--model", s(&model)]);
    assert!(
        !o.status.success() && text(&o).contains("matches no depth file"),
        "{}",
        text(&o)
    );
    // Two inputs with one stem would write the same outputs.
    write_frames(&inp.join("sub"), &["a2"], 64, 48);
    let o = complete(&[
        s(&inp),
        s(&inp.join("sub")),
        "-o",
        s(&out),
        "--model",
        s(&model),
    ]);
    assert!(
        !o.status.success() && text(&o).contains("same file stem"),
        "{}",
        text(&o)
    );
    // Outputs never overwrite the inputs.
    let o = complete(&[s(&inp), "-o", s(&inp), "--model", s(&model)]);
    assert!(
        !o.status.success() && text(&o).contains("overwrite its own input"),
        "{}",
        text(&o)
    );
}

/// The real KITTI frames with the default (built-in) model: uint16 PNGs and previews, the IP-Basic
/// figures, and `depthc eval` agrees on the written files.
#[test]
fn kitti_frames_complete_with_the_default_model() {
    let Some(shared) =
        common::shared_or_skip(&["data/kitti/velodyne_raw", "data/kitti/groundtruth"])
    else {
        return;
    };
    let d = tmp("kitti");
    let out = d.join("out");
    let sparse = shared.join("data/kitti/velodyne_raw");
    let gt = shared.join("data/kitti/groundtruth");
    let o = ok(complete(&[
        s(&sparse),
        "-o",
        s(&out),
        "--crop",
        "kitti",
        "--preview",
        "--gt",
        s(&gt),
        "--json",
    ]));
    let v = json_of(&o);
    assert_eq!(
        v["model"],
        format!("built-in {}", depthc::models::DEFAULT_MODEL)
    );
    assert_eq!(v["done"].as_u64(), Some(2));
    eprintln!(
        "depthc complete on the KITTI frames: {:.2} frames/s",
        v["frames_per_second"].as_f64().unwrap()
    );
    for n in ["K1", "K3"] {
        let (w, h, raw) = read_u16_png(&out.join(format!("{n}.png")));
        assert_eq!((w, h), (1216, 352));
        assert!(
            raw.iter().filter(|&&v| v > 0).count() > w * h / 2,
            "{n}: the completed depth is mostly dense"
        );
        let p = image::open(out.join(format!("preview/{n}.png"))).unwrap();
        assert_eq!(
            (p.width(), p.height()),
            depthc::io::preview::preview_size(352, 1216, true)
        );
        assert!(p.width() == 1216 && p.height() > 3 * 352);
    }
    // IP-Basic fast/gaussian/extrapolate on K1: MAE 268.1 mm, RMSE 1079.8 mm (shared/README.md).
    let m = &frame(&v, "K1.png")["metrics"];
    let mae = m["mae_mm"].as_f64().unwrap();
    if depthc::models::DEFAULT_MODEL == "ipbasic-gaussian-extrapolate" {
        assert!(
            (mae - 268.1).abs() < 0.01 * 268.1
                && (m["rmse_mm"].as_f64().unwrap() - 1079.8).abs() < 0.01 * 1079.8,
            "{m}"
        );
    }
    // depthc eval on the written PNGs (one pair at a time: the ground-truth folder holds a third frame).
    for n in ["K1", "K3"] {
        let e = Command::new(env!("CARGO_BIN_EXE_depthc"))
            .args([
                "eval",
                "--pred",
                s(&out.join(format!("{n}.png"))),
                "--gt",
                s(&gt.join(format!("{n}.png"))),
                "--crop",
                "kitti",
                "--json",
            ])
            .output()
            .unwrap();
        assert!(e.status.success(), "depthc eval: {}", text(&e));
        let ev: Value = serde_json::from_slice(&e.stdout).unwrap();
        let want = frame(&v, &format!("{n}.png"))["metrics"]["mae_mm"]
            .as_f64()
            .unwrap();
        let got = ev["mean"]["mae_mm"].as_f64().unwrap();
        // The PNG holds depth rounded to 1/256 m: at most 2 mm off on average.
        assert!(
            (got - want).abs() < 2.0,
            "{n}: eval MAE {got} vs complete {want}"
        );
    }
}

/// All channels of the first layer of an EXR file: name → (width, height, values).
fn exr_channels(path: &Path) -> BTreeMap<String, (usize, usize, Vec<f32>)> {
    use exr::prelude::{read, ReadChannels, ReadLayers};
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .from_file(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let size = image.layer_data.size;
    image
        .layer_data
        .channel_data
        .list
        .iter()
        .map(|c| {
            (
                c.name.to_string(),
                (
                    size.width(),
                    size.height(),
                    c.sample_data.values_as_f32().collect(),
                ),
            )
        })
        .collect()
}

#[test]
fn normals_are_the_new_normal_map_of_the_completed_depth() {
    let d = tmp("normals");
    let (data, out) = (d.join("synth"), d.join("out"));
    let o = Command::new(env!("CARGO_BIN_EXE_depthc"))
        .args(["synth", "-o", s(&data), "--frames", "1", "--size", "160x48"])
        .output()
        .expect("run depthc synth");
    assert!(o.status.success(), "depthc synth failed:\n{}", text(&o));
    let inputs = data.join("velodyne_raw");
    let args = [
        s(&inputs),
        "-o",
        s(&out),
        "--format",
        "exr",
        "--normals",
        "--json",
    ];
    let v = json_of(&ok(complete(&args)));
    assert_eq!(v["normals"], json!(true));
    let outputs = &frame(&v, "000000.png")["outputs"];
    assert!(
        outputs.as_array().is_some_and(|o| o.iter().any(|p| p
            .as_str()
            .is_some_and(|p| p.ends_with("normals/000000.exr")))),
        "the normal map is not listed among the outputs: {outputs}"
    );

    let depth = depthc::io::depth::read_exr(&out.join("exr/000000.exr")).unwrap();
    let (h, w) = (depth.shape[2], depth.shape[3]);
    let channels = exr_channels(&out.join("normals/000000.exr"));
    let names: Vec<&str> = channels.keys().map(String::as_str).collect();
    assert_eq!(names, ["Z", "normal.X", "normal.Y"], "channel names");
    for (name, (cw, ch, _)) in &channels {
        assert_eq!((*cw, *ch), (w, h), "{name}: size");
    }
    let (z, nx, ny) = (
        &channels["Z"].2,
        &channels["normal.X"].2,
        &channels["normal.Y"].2,
    );

    // The CPU new normal map of the completed depth (g = depth / max, Sobel / 8, reflect-101).
    let m = depth.data.iter().fold(0f64, |m, &v| m.max(v as f64));
    let reflect = |i: isize, n: usize| -> usize {
        let n = n as isize;
        (if i < 0 {
            -i
        } else if i >= n {
            2 * (n - 1) - i
        } else {
            i
        }) as usize
    };
    let g = |i: isize, j: isize| depth.data[reflect(i, h) * w + reflect(j, w)] as f64 / m;
    let mut tilted = 0;
    for i in 0..h as isize {
        for j in 0..w as isize {
            let p = i as usize * w + j as usize;
            let dp = depth.data[p];
            let gx = (g(i - 1, j + 1) + 2.0 * g(i, j + 1) + g(i + 1, j + 1))
                - (g(i - 1, j - 1) + 2.0 * g(i, j - 1) + g(i + 1, j - 1));
            let gy = (g(i + 1, j - 1) + 2.0 * g(i + 1, j) + g(i + 1, j + 1))
                - (g(i - 1, j - 1) + 2.0 * g(i - 1, j) + g(i - 1, j + 1));
            let (gx, gy) = (gx / 8.0, gy / 8.0);
            let len = (gx * gx + gy * gy + 1.0).sqrt();
            let (wx, wy, wz) = if dp > 0.0 {
                (-gx / len, -gy / len, dp)
            } else {
                (0.0, 0.0, 0.0)
            };
            assert_eq!(
                z[p], wz,
                "Z at ({i},{j}) is the completed depth where valid, else 0"
            );
            assert!(
                (nx[p] as f64 - wx).abs() < 1e-5 && (ny[p] as f64 - wy).abs() < 1e-5,
                "normal at ({i},{j}): ({}, {}), want ({wx}, {wy})",
                nx[p],
                ny[p]
            );
            if wx.abs() > 1e-3 || wy.abs() > 1e-3 {
                tilted += 1;
            }
        }
    }
    assert!(
        tilted > 100,
        "only {tilted} tilted normals: the frame is too flat to test anything"
    );

    // --resume counts the normal map among a frame's outputs.
    std::fs::remove_file(out.join("normals/000000.exr")).unwrap();
    let mut again = args.to_vec();
    again.push("--resume");
    let v = json_of(&ok(complete(&again)));
    assert_eq!(
        v["done"],
        json!(1),
        "a frame without its normal map is redone"
    );
    assert!(out.join("normals/000000.exr").is_file());
    let v = json_of(&ok(complete(&again)));
    assert_eq!(v["skipped"], json!(1), "a finished frame is skipped");
}
