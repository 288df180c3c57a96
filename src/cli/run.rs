//! `depthc run`: one model run on input files, every output written to a safetensors file.
//! Inputs are read through the input table (`depthc::inputs`): known kinds with their readers,
//! other graph inputs as raw tensors.

use depthc::inputs;
use depthc::io::crop::{crop_top_left, Crop};
use depthc::io::resize::resize_bilinear_align_corners;
use depthc::io::tensors;
use depthc::{Error, Result, Session, Tensor};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    storage: super::StorageArg,
    /// Model file (.safetensors with a depthc graph) or a built-in model name.
    model: String,
    /// NAME=FILE, once per model input. sparse_depth: KITTI uint16 depth PNG (metres =
    /// value/256), float .exr or .safetensors; rgb: RGB PNG or JPEG (0–1) or .safetensors; intrinsics:
    /// KITTI calibration .txt (P_rect_02 / P2) or .safetensors [N, 4]. Other inputs: .safetensors
    /// (the tensor NAME, or its only tensor), .exr, or PNG (16-bit = depth, 8-bit = RGB).
    #[arg(long = "input", short = 'i', value_name = "NAME=FILE", required = true)]
    inputs: Vec<String>,
    /// Output safetensors file; every model output is written under its name.
    #[arg(short = 'o', long)]
    output: PathBuf,
    /// Crop image inputs: `kitti` = bottom-centre 352x1216; intrinsics follow (cx − left,
    /// cy − top).
    #[arg(long)]
    crop: Option<String>,
    /// For a model that resizes its frame (input_conventions.resize, e.g. Depth Anything V2):
    /// the lower bound of the shorter side instead of the model's (DAv2's `--input-size`, 518).
    #[arg(long, value_name = "N")]
    input_size: Option<usize>,
}

pub fn main(args: RunArgs) -> Result<()> {
    let crop = Crop::parse(args.crop.as_deref())?;
    let ctx = args.storage.context()?;
    eprintln!("device: {}", ctx.describe());
    let model = depthc::models::resolve(&ctx, &args.model)?;
    inputs::bind(model.inputs())?;
    let mut read: Vec<(String, Tensor)> = Vec::new();
    for spec in &args.inputs {
        let (name, file) = spec
            .split_once('=')
            .ok_or_else(|| Error::input(spec, "expected NAME=FILE"))?;
        if read.iter().any(|(n, _)| n == name) {
            return Err(Error::input(name, "given twice"));
        }
        read.push((name.to_string(), inputs::read_named(name, Path::new(file))?));
    }
    for d in model.inputs() {
        if !read.iter().any(|(n, _)| n == &d.name) {
            let files = inputs::kind(&d.name)
                .map(|k| format!(" ({}: {})", k.description, k.files))
                .unwrap_or_default();
            return Err(Error::input(
                &d.name,
                format!(
                    "not given: the model needs it, shape {}; pass --input {}=FILE{files}",
                    d.shape_string(),
                    d.name
                ),
            ));
        }
    }
    // A model with a resize rule (DAv2) gets its frame resized, not padded; its outputs are
    // resized back to the frame (bilinear, align_corners, as DAv2's own inference does).
    let rule = match (model.input_resize(), args.input_size) {
        (_, Some(0)) => return Err(Error::input("--input-size", "must be at least 1")),
        (None, Some(_)) => {
            return Err(Error::input(
                "--input-size",
                "the model does not resize its frame (no input_conventions.resize)",
            ))
        }
        (Some(rule), Some(n)) => Some(depthc::io::resize::ResizeRule {
            lower_bound: n,
            ..rule
        }),
        (rule, None) => rule,
    };
    let multiple = if rule.is_some() {
        None
    } else {
        model.spatial_multiple()
    };
    let (placed, placement) = inputs::place_named(read, crop, multiple)?;
    let resized = match (rule, placement) {
        (Some(rule), Some(p)) => {
            Some((p.cropped(), rule.target(p.cropped().0, p.cropped().1), rule))
        }
        _ => None,
    };
    let placed =
        match resized {
            Some((from, to, rule)) if from != to => {
                eprintln!(
                "inputs resized from {}x{} to {}x{} (the model's rule: {}); outputs resized back",
                from.0, from.1, to.0, to.1, rule.describe()
            );
                inputs::resize_named(placed, from, to)?
            }
            _ => placed,
        };
    if let Some(p) = placement.filter(|p| p.is_padded()) {
        eprintln!(
            "inputs padded from {}x{} to {}x{} (the model's spatial multiple); outputs cropped back",
            p.window.height, p.window.width, p.padded.0, p.padded.1
        );
    }
    let named: Vec<(&str, &Tensor)> = placed.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let t0 = Instant::now();
    let mut session = Session::for_inputs(&model, &named)?;
    let planned = t0.elapsed();
    let t1 = Instant::now();
    let mut outputs = session.run(&named)?;
    let ran = t1.elapsed();
    if let Some(p) = placement.filter(|p| p.is_padded()) {
        let (h, w) = p.cropped();
        for (_, t) in outputs.iter_mut() {
            if t.shape.len() == 4 && (t.shape[2], t.shape[3]) == p.padded {
                *t = crop_top_left(std::mem::replace(t, Tensor::zeros(vec![0])), h, w)?;
            }
        }
    }
    if let Some((from, to, _)) = resized.filter(|(from, to, _)| from != to) {
        for (_, t) in outputs.iter_mut() {
            if t.shape.len() == 4 && (t.shape[2], t.shape[3]) == to {
                *t = resize_bilinear_align_corners(t, from.0, from.1)?;
            }
        }
    }
    tensors::write_safetensors(&args.output, &outputs, None)?;
    let names: Vec<&str> = outputs.iter().map(|(n, _)| n.as_str()).collect();
    println!(
        "wrote {} ({}); session setup {:.1} ms, run {:.1} ms",
        args.output.display(),
        names.join(", "),
        planned.as_secs_f64() * 1e3,
        ran.as_secs_f64() * 1e3
    );
    Ok(())
}
