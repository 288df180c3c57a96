use super::{human_bytes, parse_size};
use depthc::{Result, Session};

#[derive(clap::Args)]
pub struct InfoArgs {
    #[command(flatten)]
    storage: super::StorageArg,
    /// Model file (.safetensors with a depthc graph) or a built-in model name.
    model: String,
    /// Input size HxW for FLOPs and planned memory.
    #[arg(long, default_value = "352x1216")]
    size: String,
    /// Batch size.
    #[arg(long, default_value_t = 1)]
    batch: usize,
}

pub fn main(args: InfoArgs) -> Result<()> {
    let (h, w) = parse_size(&args.size)?;
    let ctx = args.storage.context()?;
    let model = depthc::models::resolve(&ctx, &args.model)?;
    println!("model: {}", args.model);
    if let Some(p) = model.provenance().as_object() {
        for (k, v) in p {
            match v {
                serde_json::Value::String(s) => println!("  {k}: {s}"),
                other => println!("  {k}: {other}"),
            }
        }
    }
    println!("inputs:");
    for v in model.inputs() {
        let kind = match depthc::inputs::kind(&v.name) {
            Some(k) => k.description.to_string(),
            None => "not a known input kind: `run` reads it as a raw tensor, `complete` cannot supply it".into(),
        };
        println!("  {} {} {} ({kind})", v.name, v.dtype, v.shape_string());
    }
    println!("outputs:");
    for v in model.outputs() {
        println!("  {} {} {}", v.name, v.dtype, v.shape_string());
    }
    println!(
        "nodes: {} (after load-time folding and fusion)",
        model.nodes.len()
    );
    for (op, n) in model.op_counts() {
        println!("  {op}: {n}");
    }
    println!(
        "parameters: {} ({})",
        model.param_count,
        human_bytes(model.param_count as u64 * 4)
    );
    let shapes = model.input_shapes_for(args.batch, h, w)?;
    let flops = model.flops(&shapes)?;
    println!(
        "at {}: {:.2} GFLOP per run",
        input_sizes(&shapes),
        flops as f64 / 1e9
    );
    let session = Session::new(&model, &shapes)?;
    println!(
        "planned activation memory ({} storage): {} peak ({} bytes; {} without reuse), {} dispatches per run",
        ctx.storage().name(),
        human_bytes(session.plan.peak_bytes()),
        session.plan.peak_bytes(),
        human_bytes(session.plan.unshared_bytes),
        session.dispatch_count()
    );
    // The tuner's choices (made while creating the session above, or read from its cache).
    let tuner = ctx.tuner();
    let chosen = session.variants();
    if !chosen.is_empty() {
        let mut counts: std::collections::BTreeMap<&str, usize> = Default::default();
        for (_, v) in &chosen {
            *counts.entry(v).or_default() += 1;
        }
        let summary: Vec<String> = counts.iter().map(|(v, n)| format!("{v} x{n}")).collect();
        println!(
            "kernel variants (DEPTHC_TUNE={}{}; cache {}): {}",
            tuner.mode().name(),
            tuner
                .forced()
                .map(|v| format!(", forced {v}"))
                .unwrap_or_default(),
            tuner
                .cache_path()
                .map_or("none".to_string(), |p| p.display().to_string()),
            summary.join(", ")
        );
        for (node, v) in chosen {
            println!("  {node}: {v}");
        }
    }
    // Every variant some node offers (what `DEPTHC_TUNE_VARIANT` can force, one at a time).
    let mut offered: Vec<String> = Vec::new();
    for (_, variants) in session.variant_options() {
        for v in variants {
            if !offered.contains(&v) {
                offered.push(v);
            }
        }
    }
    if !offered.is_empty() {
        println!("kernel variants offered: {}", offered.join(", "));
    }
    Ok(())
}

/// The planned input shapes as `NxCxHxW`, named when there are several:
/// `1x1x352x1216`, or `sparse_depth 1x1x352x1216, rgb 1x3x352x1216`.
fn input_sizes(shapes: &[(String, Vec<usize>)]) -> String {
    let dims = |s: &[usize]| s.iter().map(usize::to_string).collect::<Vec<_>>().join("x");
    match shapes {
        [(_, s)] => dims(s),
        _ => shapes
            .iter()
            .map(|(n, s)| format!("{n} {}", dims(s)))
            .collect::<Vec<_>>()
            .join(", "),
    }
}

#[cfg(test)]
mod tests {
    use super::input_sizes;

    #[test]
    fn input_sizes_print_every_dimension() {
        let one = [("sparse_depth".to_string(), vec![1, 1, 352, 1216])];
        assert_eq!(input_sizes(&one), "1x1x352x1216");
        let two = [
            ("sparse_depth".to_string(), vec![2, 1, 64, 96]),
            ("rgb".to_string(), vec![2, 3, 64, 96]),
            ("intrinsics".to_string(), vec![2, 4]),
        ];
        assert_eq!(
            input_sizes(&two),
            "sparse_depth 2x1x64x96, rgb 2x3x64x96, intrinsics 2x4"
        );
    }
}
