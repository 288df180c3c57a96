//! The f16-storage error table (BENCHMARKS.md, "f16 storage"): each model run with f32 and with
//! f16 storage on the same inputs, the max / mean absolute difference of every output, and the
//! median time of each, runs interleaved.
//!
//! `cargo run --release --example f16_error_table -- [--iters N] MODEL[@HxW] ...`
//!
//! MODEL is a built-in name or a model file. Its `sparse_depth` is the KITTI frame K1 (cropped
//! 352x1216, from `../shared/golden/official/ncnn_conf_l1_kitti__K1.safetensors`) at 352x1216,
//! or N1 (228x304, from the NYU golden) with `@nyu`; with `@HxW`, or for inputs other than
//! `sparse_depth`, the synthetic inputs of `depthc bench` at that size.

use depthc::device::{ContextOptions, Storage};
use depthc::io::tensors::read_safetensors;
use depthc::{Context, Model, Session, Tensor};
use std::sync::Arc;
use std::time::Instant;

fn context(storage: Storage) -> depthc::Result<Arc<Context>> {
    let mut options = ContextOptions::from_env()?;
    options.storage = storage;
    Context::with_options(&options)
}

/// `sparse_depth` of a golden file under `../shared`.
fn golden_depth(name: &str) -> Option<Tensor> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/golden/official")
        .join(name);
    read_safetensors(&path)
        .ok()?
        .into_iter()
        .find(|(n, _)| n == "sparse_depth")
        .map(|(_, t)| t)
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> depthc::Result<()> {
    let mut args: Vec<String> = std::env::args().skip(1).collect();
    let mut iters = 3;
    if let Some(i) = args.iter().position(|a| a == "--iters") {
        iters = args
            .get(i + 1)
            .and_then(|v| v.parse().ok())
            .unwrap_or(iters);
        args.drain(i..(i + 2).min(args.len()));
    }
    let (c32, c16) = (context(Storage::F32)?, context(Storage::F16)?);
    println!("device: {}", c32.describe());
    println!(
        "| model | input | output | max abs err | mean abs err | f32 ms | f16 ms | f16 / f32 |"
    );
    println!("|---|---|---|---:|---:|---:|---:|---:|");
    for spec in &args {
        let (name, at) = spec.split_once('@').unwrap_or((spec, ""));
        let m32 = depthc::models::resolve(&c32, name)?;
        let m16 = match depthc::models::resolve(&c16, name) {
            Ok(m) => m,
            Err(e) => {
                println!("| {name} | | | refused: {e} | | | | |");
                continue;
            }
        };
        let real = match at {
            "" => golden_depth("ncnn_conf_l1_kitti__K1.safetensors").map(|t| ("KITTI K1", t)),
            "nyu" => golden_depth("ncnn_conf_l1_nyu__N1.safetensors").map(|t| ("NYU N1", t)),
            _ => None,
        };
        let (h, w) = match (&real, at.split_once('x')) {
            (Some((_, t)), _) => (t.shape[2], t.shape[3]),
            (None, Some((h, w))) => (h.parse().unwrap_or(352), w.parse().unwrap_or(1216)),
            (None, None) => (352, 1216),
        };
        let m = m32.spatial_multiple().unwrap_or(1);
        let (h, w) = (h.div_ceil(m) * m, w.div_ceil(m) * m);
        let shapes = m32.input_shapes_for(1, h, w)?;
        let mut inputs = depthc::inputs::synthetic_inputs(&shapes, (h, w));
        let mut source = format!("synthetic {h}x{w}");
        if let Some((label, t)) = real.filter(|(_, t)| t.shape[2] == h && t.shape[3] == w) {
            for (n, x) in inputs.iter_mut() {
                if n == "sparse_depth" {
                    *x = t.clone();
                    source = format!("{label} {h}x{w}");
                }
            }
        }
        let named: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
        let run = |model: &Arc<Model>| -> depthc::Result<(Session, Vec<(String, Tensor)>)> {
            let mut s = Session::new(model, &shapes)?;
            let out = s.run(&named)?;
            Ok((s, out))
        };
        let (mut s32, o32) = run(&m32)?;
        let (mut s16, o16) = match run(&m16) {
            Ok(r) => r,
            Err(e) => {
                println!("| {name} | {source} | | refused: {e} | | | | |");
                continue;
            }
        };
        let (mut t32, mut t16) = (Vec::new(), Vec::new());
        for _ in 0..iters {
            for (s, t) in [(&mut s32, &mut t32), (&mut s16, &mut t16)] {
                let t0 = Instant::now();
                s.run(&named)?;
                t.push(t0.elapsed().as_secs_f64() * 1e3);
            }
        }
        let (ms32, ms16) = (median(t32), median(t16));
        for ((out, a), (_, b)) in o32.iter().zip(&o16) {
            let n = a.data.len().max(1) as f64;
            let (mut max, mut sum, mut nonfinite) = (0f64, 0f64, 0usize);
            for (x, y) in a.data.iter().zip(&b.data) {
                let d = (*x as f64 - *y as f64).abs();
                if d.is_finite() {
                    max = max.max(d);
                    sum += d;
                } else {
                    nonfinite += 1;
                }
            }
            let note = match nonfinite {
                0 => String::new(),
                k => format!(" ({k} non-finite)"),
            };
            println!(
                "| {name} | {source} | {out} | {max:.3e}{note} | {:.3e} | {ms32:.0} | {ms16:.0} | {:.2} |",
                sum / n,
                ms16 / ms32
            );
        }
    }
    Ok(())
}
