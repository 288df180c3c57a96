use super::parse_size;
use depthc::device::ceiling::{self, CeilingKind, CeilingOptions};
use depthc::io::crop::round_up;
use depthc::{Context, Model, Profile, ProfileClock, Result, Session, Tensor};
use std::time::Instant;

#[derive(clap::Args)]
pub struct BenchArgs {
    #[command(flatten)]
    storage: super::StorageArg,
    /// Model file or built-in model name (not with --ceiling).
    #[arg(required_unless_present = "ceiling", conflicts_with = "ceiling")]
    model: Option<String>,
    /// Input size HxW.
    #[arg(long, default_value = "352x1216")]
    size: String,
    /// Timed runs after one warm-up run.
    #[arg(long, default_value_t = 5)]
    iters: usize,
    /// Also time every node: with GPU timestamps inside one submission where the device has
    /// them, else one submission per node.
    #[arg(long)]
    per_op: bool,
    /// Write the per-node times of one run as Chrome trace JSON (chrome://tracing, Perfetto);
    /// implies --per-op.
    #[arg(long, value_name = "FILE")]
    trace: Option<std::path::PathBuf>,
    /// Instead of a model, the device's own ceiling: an FMA loop, sgemm and a copy kernel in a
    /// few variants each (GFLOP/s, GB/s); --iters timed repetitions, the median.
    #[arg(long, conflicts_with_all = ["per_op", "trace"])]
    ceiling: bool,
    /// With --ceiling: small sizes, a smoke test (the figures mean nothing).
    #[arg(long, requires = "ceiling")]
    quick: bool,
}

pub fn main(args: BenchArgs) -> Result<()> {
    let (h0, w0) = parse_size(&args.size)?;
    let ctx = args.storage.context()?;
    println!("device: {}", ctx.describe());
    let Some(model_name) = args.model.as_deref() else {
        return ceiling(&ctx, &args);
    };
    let t_load = Instant::now();
    let model = depthc::models::resolve(&ctx, model_name)?;
    let load = t_load.elapsed();
    depthc::inputs::bind(model.inputs())?;
    // Padded as `run` and `complete` pad a frame of this size.
    let m = model.spatial_multiple().unwrap_or(1);
    let (h, w) = (round_up(h0, m), round_up(w0, m));
    if (h, w) != (h0, w0) {
        println!("inputs padded to {h}x{w} (multiples of {m})");
    }
    let shapes = model.input_shapes_for(1, h, w)?;
    let inputs: Vec<(String, Tensor)> = depthc::inputs::synthetic_inputs(&shapes, (h, w));
    let named: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let t_session = Instant::now();
    let mut session = Session::new(&model, &shapes)?;
    let planned = t_session.elapsed();
    let flops = model.flops(&shapes)?;
    let t_first = Instant::now();
    session.run(&named)?;
    let first = t_first.elapsed();
    let tuner = ctx.tuner();
    // Nodes offering two or more variants at these shapes, and how many of them run one other
    // than their op's default (the first offered). `Session::variants` also lists nodes whose
    // op's own default needs the device (the deep kernel), so its length counts neither.
    let options = session.variant_options();
    let running = session.variants();
    let off_default = options
        .iter()
        .filter(|(node, offered)| {
            running
                .iter()
                .any(|(n, v)| n == node && Some(*v) != offered.first().map(String::as_str))
        })
        .count();
    println!(
        "model loaded in {:.0} ms, session created in {:.0} ms (kernel variants: DEPTHC_TUNE={}{}, nodes with a choice {}, off their default {}; cache {}), first run {:.0} ms",
        load.as_secs_f64() * 1e3,
        planned.as_secs_f64() * 1e3,
        tuner.mode().name(),
        tuner.forced().map(|v| format!(", forced {v}")).unwrap_or_default(),
        options.len(),
        off_default,
        tuner
            .cache_path()
            .map_or("none".to_string(), |p| p.display().to_string()),
        first.as_secs_f64() * 1e3
    );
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
        model_name,
        flops as f64 / 1e9,
        median * 1e3,
        times.len(),
        times[0] * 1e3,
        flops as f64 / median / 1e9
    );
    if args.per_op || args.trace.is_some() {
        let all = model.infer_shapes(&shapes)?;
        let node_flops = model.node_flops_public(&all);
        let node_bytes = model.node_bytes(&all);
        // As many profiled runs as timed ones: each node's median time, and the trace of the run
        // whose sum is the median.
        let mut runs = (0..args.iters.max(1))
            .map(|_| session.profile(&named))
            .collect::<Result<Vec<_>>>()?;
        runs.sort_by_key(|p| p.total());
        let mut prof = runs[runs.len() / 2].clone();
        let trace_run = prof.clone();
        for (k, t) in prof.nodes.iter_mut().enumerate() {
            let mut d: Vec<_> = runs.iter().map(|r| r.nodes[k].duration).collect();
            d.sort();
            t.duration = d[d.len() / 2];
        }
        let total = prof.total().as_secs_f64();
        println!(
            "{:<28} {:<18} {:>10} {:>9} {:>9} {:>9}  variant",
            "node", "op", "ms", "GFLOP/s", "GB/s", "share"
        );
        for t in &prof.nodes {
            let n = &model.nodes[t.node];
            let s = t.duration.as_secs_f64().max(1e-9);
            println!(
                "{:<28} {:<18} {:>10.2} {:>9.2} {:>9.2} {:>8.1}%  {}",
                n.name,
                n.op_name,
                s * 1e3,
                node_flops[t.node] as f64 / s / 1e9,
                node_bytes[t.node] as f64 / s / 1e9,
                100.0 * s / total.max(1e-9),
                session.node_variant(t.node).unwrap_or("")
            );
        }
        match prof.clock {
            ProfileClock::GpuTimestamps => println!(
                "sum of per-node medians {:.1} ms = {:.0}% of the median whole run (GPU timestamps between the nodes of one submission, {} runs)",
                total * 1e3,
                100.0 * total / median,
                runs.len()
            ),
            ProfileClock::WallPerSubmission => println!(
                "sum of per-node medians {:.1} ms = {:.0}% of the median whole run (no timestamp queries on this device: one submission per node, wall clock, {} runs)",
                total * 1e3,
                100.0 * total / median,
                runs.len()
            ),
        }
        if let Some(path) = &args.trace {
            let json = chrome_trace(&model, &trace_run, &node_flops, &node_bytes);
            std::fs::write(path, serde_json::to_string_pretty(&json).expect("JSON"))
                .map_err(|e| depthc::Error::io(path, e))?;
            println!("wrote {}", path.display());
        }
    }
    Ok(())
}

/// `depthc bench --ceiling`: every row as it is measured, then the best of each kernel and shape.
fn ceiling(ctx: &Context, args: &BenchArgs) -> Result<()> {
    let mut opts = if args.quick {
        CeilingOptions::quick()
    } else {
        CeilingOptions::default()
    };
    opts.reps = args.iters.max(1);
    println!(
        "{:<6} {:<26} {:<24} {:>10} {:>10}",
        "kernel", "variant", "size", "ms", "rate"
    );
    let kind = |k: CeilingKind| match k {
        CeilingKind::Fma => "fma",
        CeilingKind::Sgemm => "sgemm",
        CeilingKind::Copy => "copy",
    };
    let report = ceiling::measure(ctx, &opts, |m| {
        println!(
            "{:<6} {:<26} {:<24} {:>10.3} {:>10.2} {}",
            kind(m.kind),
            m.variant,
            m.size,
            m.median.as_secs_f64() * 1e3,
            m.rate(),
            m.unit()
        );
    })?;
    println!(
        "{} ({} repetitions, median)",
        match report.clock {
            ProfileClock::GpuTimestamps => "GPU timestamps between the runs of one submission",
            ProfileClock::WallPerSubmission => "wall clock, one submission per run",
        },
        opts.reps
    );
    let mut best: Vec<(CeilingKind, Option<String>)> = vec![(CeilingKind::Fma, None)];
    best.extend(
        opts.gemm_shapes
            .iter()
            .map(|(m, n, k)| (CeilingKind::Sgemm, Some(format!("{m}x{n}x{k}")))),
    );
    for (k, size) in best {
        if let Some(m) = report.best(k, size.as_deref()) {
            println!(
                "best {}{}: {:.2} {} ({})",
                kind(k),
                size.map(|s| format!(" {s}")).unwrap_or_default(),
                m.rate(),
                m.unit(),
                m.variant
            );
        }
    }
    for m in report.rows.iter().filter(|m| m.kind == CeilingKind::Copy) {
        println!(
            "copy {}: {:.2} {} ({})",
            m.variant,
            m.rate(),
            m.unit(),
            m.size
        );
    }
    Ok(())
}

/// Chrome's trace-event format ("X" complete events, microseconds): one event per node on one
/// track, its op as the category, FLOPs and bytes as arguments.
pub fn chrome_trace(
    model: &Model,
    prof: &Profile,
    node_flops: &[u64],
    node_bytes: &[u64],
) -> serde_json::Value {
    let events: Vec<serde_json::Value> = prof
        .nodes
        .iter()
        .map(|t| {
            let n = &model.nodes[t.node];
            serde_json::json!({
                "name": n.name,
                "cat": n.op_name,
                "ph": "X",
                "ts": t.start.as_secs_f64() * 1e6,
                "dur": t.duration.as_secs_f64() * 1e6,
                "pid": 1,
                "tid": 1,
                "args": {"op": n.op_name, "flops": node_flops[t.node], "bytes": node_bytes[t.node]},
            })
        })
        .collect();
    serde_json::json!({
        "traceEvents": events,
        "displayTimeUnit": "ms",
        "otherData": {
            "device": model.context().describe(),
            "clock": match prof.clock {
                ProfileClock::GpuTimestamps => "gpu-timestamps",
                ProfileClock::WallPerSubmission => "wall-per-submission",
            },
        },
    })
}
