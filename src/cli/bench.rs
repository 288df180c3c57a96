use super::parse_size;
use depthc::{Context, Result, Session, Tensor};
use std::time::Instant;

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Model file or built-in model name.
    model: String,
    /// Input size HxW.
    #[arg(long, default_value = "352x1216")]
    size: String,
    /// Timed runs after one warm-up run.
    #[arg(long, default_value_t = 5)]
    iters: usize,
    /// Also time every node on its own (one submission per node).
    #[arg(long)]
    per_op: bool,
}

/// Synthetic input: sparse depth with about 5 % valid pixels in 1–80 m, other inputs mid-range.
fn synthetic(shape: &[usize], name: &str) -> Tensor {
    let mut t = Tensor::zeros(shape.to_vec());
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    for v in t.data.iter_mut() {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        let u = (state >> 40) as f32 / (1u64 << 24) as f32;
        *v = if name == "sparse_depth" {
            if u < 0.05 {
                1.0 + 79.0 * (u / 0.05)
            } else {
                0.0
            }
        } else {
            u
        };
    }
    t
}

pub fn main(args: BenchArgs) -> Result<()> {
    let (h, w) = parse_size(&args.size)?;
    let ctx = Context::new()?;
    println!("device: {}", ctx.describe());
    let model = depthc::models::resolve(&ctx, &args.model)?;
    let shapes = model.input_shapes_for(1, h, w)?;
    let inputs: Vec<(String, Tensor)> = shapes
        .iter()
        .map(|(n, s)| (n.clone(), synthetic(s, n)))
        .collect();
    let named: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let mut session = Session::new(&model, &shapes)?;
    let flops = model.flops(&shapes)?;
    session.run(&named)?;
    let mut times = Vec::new();
    for _ in 0..args.iters.max(1) {
        let t0 = Instant::now();
        session.run(&named)?;
        times.push(t0.elapsed().as_secs_f64());
    }
    times.sort_by(|a, b| a.total_cmp(b));
    let median = times[times.len() / 2];
    println!(
        "{}: {h}x{w}, {:.2} GFLOP, median {:.1} ms over {} runs (min {:.1}), {:.2} GFLOP/s",
        args.model,
        flops as f64 / 1e9,
        median * 1e3,
        times.len(),
        times[0] * 1e3,
        flops as f64 / median / 1e9
    );
    if args.per_op {
        let all = model.infer_shapes(&shapes)?;
        let node_flops = model.node_flops_public(&all);
        let prof = session.profile(&named)?;
        let total: f64 = prof.iter().map(|(_, d)| d.as_secs_f64()).sum();
        println!(
            "{:<28} {:<18} {:>10} {:>9} {:>9}",
            "node", "op", "ms", "GFLOP/s", "share"
        );
        for (node, d) in prof {
            let n = &model.nodes[node];
            let s = d.as_secs_f64();
            println!(
                "{:<28} {:<18} {:>10.2} {:>9.2} {:>8.1}%",
                n.name,
                n.op_name,
                s * 1e3,
                node_flops[node] as f64 / s / 1e9,
                100.0 * s / total
            );
        }
        println!(
            "sum of per-node times {:.1} ms (one submission per node)",
            total * 1e3
        );
    }
    Ok(())
}
