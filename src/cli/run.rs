use depthc::io::{images, tensors};
use depthc::{Context, Error, Result, Session, Tensor};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args)]
pub struct RunArgs {
    /// Model file (.safetensors with a depthc graph) or a built-in model name.
    model: String,
    /// NAME=FILE, once per model input. FILE: .safetensors (the tensor NAME, or its only
    /// tensor), a KITTI uint16 depth PNG (metres = value/256), an 8-bit RGB PNG (0–1), or .exr.
    #[arg(long = "input", short = 'i', value_name = "NAME=FILE", required = true)]
    inputs: Vec<String>,
    /// Output safetensors file; every model output is written under its name.
    #[arg(short = 'o', long)]
    output: PathBuf,
    /// Crop image inputs: `kitti` = bottom-centre 352x1216.
    #[arg(long)]
    crop: Option<String>,
}

fn load_input(name: &str, file: &Path) -> Result<Tensor> {
    let is_st = file
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("safetensors"));
    if is_st {
        tensors::read_tensor(file, name)
    } else {
        images::read_image(file)
    }
}

pub fn main(args: RunArgs) -> Result<()> {
    let ctx = Context::new()?;
    eprintln!("device: {}", ctx.describe());
    let model = depthc::models::resolve(&ctx, &args.model)?;
    let mut inputs: Vec<(String, Tensor)> = Vec::new();
    for spec in &args.inputs {
        let (name, file) = spec
            .split_once('=')
            .ok_or_else(|| Error::input(spec, "expected NAME=FILE"))?;
        let mut t = load_input(name, Path::new(file))?;
        match args.crop.as_deref() {
            None => {}
            Some("kitti") => {
                if t.shape.len() == 4 && (t.shape[2], t.shape[3]) != (352, 1216) {
                    t = images::crop_bottom_center(&t, 352, 1216)?;
                }
            }
            Some(other) => {
                return Err(Error::input(
                    "--crop",
                    format!("unknown crop '{other}' (known: kitti)"),
                ))
            }
        }
        inputs.push((name.to_string(), t));
    }
    let named: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let t0 = Instant::now();
    let mut session = Session::for_inputs(&model, &named)?;
    let planned = t0.elapsed();
    let t1 = Instant::now();
    let outputs = session.run(&named)?;
    let ran = t1.elapsed();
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
