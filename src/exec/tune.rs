//! The tuner's session side: which variant each node of a new session runs
//! ([`crate::device::tune`] has the options, the order of the rules and the cache).
//!
//! A variant is timed on a slice of the node's real shapes (batch 1, at least [`MIN_ROWS`] rows,
//! as many as give about [`TIMED_FLOP`] of work), in the session's own buffers, which are
//! allocated by then and large enough for the slice: the first run compiles and warms up, then enough runs to
//! fill about [`TIMED_SPAN`] are recorded into one submission, and the variants are timed in
//! rounds (each round visits every variant once) so that load from elsewhere hits them alike;
//! the median of the rounds counts.

use super::session::record_steps;
use super::{MemoryPlan, Model};
use crate::device::tune::{TuneEntry, TuneMode};
use crate::error::Result;
use crate::ops::{Op, Shape};
use std::time::{Duration, Instant};

/// Work of the slice a variant is timed on (multiply-adds x 2).
const TIMED_FLOP: u64 = 100_000_000;
/// Rows the slice keeps at least: shorter slices mis-ranked the conv variants (BENCHMARKS.md,
/// "The tuner's slice").
const MIN_ROWS: usize = 32;
/// About how long one timed submission of one variant runs.
const TIMED_SPAN: Duration = Duration::from_millis(20);
/// Timed rounds over all variants (the median counts).
const ROUNDS: usize = 3;

/// The variant of every node (`None`: the op's own `encode`).
pub(super) fn choose_variants(
    model: &Model,
    shapes: &[Shape],
    plan: &MemoryPlan,
    buffers: &[wgpu::Buffer],
) -> Result<Vec<Option<String>>> {
    let tuner = model.ctx.tuner();
    let started = Instant::now();
    let mut out = Vec::with_capacity(model.nodes.len());
    for (i, node) in model.nodes.iter().enumerate() {
        let ins: Vec<Shape> = node.inputs.iter().map(|t| shapes[t.0].clone()).collect();
        let variants = node.op.variants(&ins);
        if variants.len() < 2 {
            out.push(None);
            continue;
        }
        if let Some(v) = tuner.forced().filter(|f| variants.iter().any(|v| v == f)) {
            out.push(Some(v));
            continue;
        }
        if tuner.mode() == TuneMode::Off {
            out.push(None);
            continue;
        }
        let class = format!("{} {}", node.op_name, node.op.tune_class(&ins));
        if let Some(e) = tuner
            .lookup(&class)
            .filter(|e| variants.contains(&e.variant))
        {
            out.push(Some(e.variant));
            continue;
        }
        if started.elapsed() > tuner.budget() {
            out.push(None); // budget spent: the default, timed by a later session
            continue;
        }
        let ms = time_variants(model, i, &ins, &variants, plan, buffers)?;
        let best = ms
            .iter()
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(v, _)| v.clone())
            .unwrap_or_else(|| variants[0].clone());
        tuner.record(
            &class,
            TuneEntry {
                variant: best.clone(),
                ms,
            },
        );
        // The losers' first-use builds (up to 4x the weights for Winograd) would otherwise stay
        // for the model's life.
        node.op.release_unchosen(&best);
        out.push(Some(best));
    }
    Ok(out)
}

/// The slice of `ins` a variant is timed on: batch 1 and fewer rows (4-D inputs only; other
/// shapes are timed whole).
fn timed_slice(op: &dyn Op, ins: &[Shape]) -> Option<(Vec<Shape>, Vec<Shape>)> {
    let outs = op.output_shapes(ins).ok()?;
    let flop = op.flops(ins, &outs).max(1);
    let rows = ins.first().filter(|s| s.len() == 4).map_or(0, |s| s[2]);
    let batch = ins.first().map_or(1, |s| s[0].max(1)) as u64;
    let keep = if rows == 0 {
        rows
    } else {
        let per_row = flop / batch / rows as u64;
        ((TIMED_FLOP / per_row.max(1)) as usize).clamp(MIN_ROWS.min(rows), rows)
    };
    let sliced: Vec<Shape> = ins
        .iter()
        .map(|s| match s.len() {
            4 if rows > 0 && s[2] == rows => vec![1, s[1], keep, s[3]],
            4 if rows > 0 => vec![1, s[1], s[2], s[3]],
            _ => s.clone(),
        })
        .collect();
    let outs = op.output_shapes(&sliced).ok()?;
    Some((sliced, outs))
}

/// Median ms per run of each variant on the timed slice.
fn time_variants(
    model: &Model,
    node: usize,
    ins: &[Shape],
    variants: &[String],
    plan: &MemoryPlan,
    buffers: &[wgpu::Buffer],
) -> Result<Vec<(String, f64)>> {
    let ctx = &model.ctx;
    let op = model.nodes[node].op.as_ref();
    let Some((ins, outs)) = timed_slice(op, ins) else {
        return Ok(Vec::new());
    };
    let mut recorded = Vec::with_capacity(variants.len());
    let mut reps = Vec::with_capacity(variants.len());
    for v in variants {
        let steps = op.encode_variant(ctx, &ins, &outs, v)?;
        let steps = record_steps(
            model,
            plan,
            buffers,
            steps.into_iter().map(|s| (node, s)).collect(),
        )?;
        // Warm-up (first use of the pipeline), which also sizes the timed submissions.
        let once = run(model, &steps, buffers, 1)?;
        let n = (TIMED_SPAN.as_secs_f64() / once.as_secs_f64().max(1e-6)).ceil() as usize;
        reps.push(n.clamp(1, 50));
        recorded.push(steps);
    }
    let mut times: Vec<Vec<f64>> = vec![Vec::new(); variants.len()];
    for _ in 0..ROUNDS {
        for (k, steps) in recorded.iter().enumerate() {
            let t = run(model, steps, buffers, reps[k])?;
            times[k].push(t.as_secs_f64() * 1e3 / reps[k] as f64);
        }
    }
    Ok(variants
        .iter()
        .zip(times)
        .map(|(v, mut t)| {
            t.sort_by(f64::total_cmp);
            (v.clone(), t[t.len() / 2])
        })
        .collect())
}

/// Wall time of one submission holding `reps` copies of `steps`.
fn run(
    model: &Model,
    steps: &super::session::RecordedSteps,
    buffers: &[wgpu::Buffer],
    reps: usize,
) -> Result<Duration> {
    let ctx = &model.ctx;
    let mut encoder = ctx
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("depthc/tune"),
        });
    for _ in 0..reps {
        steps.record(&mut encoder, buffers);
    }
    let t0 = Instant::now();
    ctx.submit_and_wait(encoder.finish(), &[])?;
    Ok(t0.elapsed())
}
