//! `depthc complete`: completes a whole dataset — every sparse depth file given — into an output
//! folder, with a progress bar, resumable, shardable over Slurm job arrays and Kubernetes Indexed
//! Jobs, and optionally scored against ground truth. This file parses the options, shows the
//! progress and prints the summary; the work is `depthc::batch` (listing, shards, outputs, the
//! pipeline) and the model's inputs come through `depthc::inputs`.

use depthc::batch::{self, FrameReport, Options, ShardSource, Status, Summary};
use depthc::inputs::Intrinsics;
use depthc::io::crop::Crop;
use depthc::metrics::FrameMetrics;
use depthc::{Error, Result};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct CompleteArgs {
    #[command(flatten)]
    storage: super::StorageArg,
    /// Sparse depth inputs: files, folders (the files directly inside; sub-folders are not
    /// searched) or patterns with `*` / `?` in the file-name part (quote them: 'data/*.png').
    /// KITTI uint16 PNG (metres = value / 256), float EXR (metres) or .safetensors (tensor
    /// `sparse_depth`, or the only one). Processed in file-name order.
    #[arg(required = true, value_name = "INPUT")]
    inputs: Vec<String>,
    /// Output folder. Files are named after the input's stem: OUT/STEM.png (kitti),
    /// OUT/exr/STEM.exr, OUT/ros16/STEM.png, OUT/ros32/STEM.exr, OUT/preview/STEM.png,
    /// OUT/normals/STEM.exr.
    #[arg(short = 'o', long, value_name = "DIR")]
    output: PathBuf,
    /// A model file, or the name of a built-in model.
    #[arg(short = 'm', long, default_value = depthc::models::DEFAULT_MODEL)]
    model: String,
    /// Folder of colour images (PNG or .safetensors with the depth file's stem), for models with
    /// an `rgb` input (the same as --input rgb=DIR).
    #[arg(long, value_name = "DIR")]
    rgb: Option<PathBuf>,
    /// NAME=DIR: a folder of per-frame files, with the depth file's stem, for the model input
    /// NAME (an input kind read from such files: rgb, ...).
    #[arg(long = "input", value_name = "NAME=DIR")]
    companions: Vec<String>,
    /// Camera intrinsics of the input files as they are on disk (before --crop), for models with
    /// an `intrinsics` input.
    #[arg(
        long,
        value_name = "FX,FY,CX,CY",
        allow_hyphen_values = true,
        conflicts_with = "calib"
    )]
    intrinsics: Option<String>,
    /// KITTI calibration giving the intrinsics: calib_cam_to_cam.txt (P_rect_02) or an
    /// object-benchmark calib file (P2).
    #[arg(long, value_name = "FILE")]
    calib: Option<PathBuf>,
    /// `kitti`: crop every frame (depth, colour, ground truth) bottom-centre to 352x1216; the
    /// intrinsics follow (cx − left, cy − top).
    #[arg(long)]
    crop: Option<String>,
    /// Output formats, comma-separated: kitti (uint16 PNG, metres·256), exr (float metres),
    /// ros16 (REP 118 16UC1: uint16 millimetres, 0 = invalid), ros32 (REP 118 32FC1: float
    /// metres EXR, NaN = invalid).
    #[arg(long, value_delimiter = ',', default_value = "kitti")]
    format: Vec<String>,
    /// Also write a false-colour preview per frame (OUT/preview/STEM.png): sparse input, completed
    /// depth and, with --gt, the error.
    #[arg(long)]
    preview: bool,
    /// Also write the new normal map (NNNet) of each completed frame (OUT/normals/STEM.exr):
    /// float EXR with channels normal.X, normal.Y (the unit surface normal of the depth scaled
    /// to [0, 1], x right, y down) and Z (the completed depth, metres); 0 where there is no depth.
    #[arg(long)]
    normals: bool,
    /// Ground-truth folder (KITTI depth PNGs with the same file name, or the same stem): score
    /// every completed frame (KITTI metrics; the same --crop applies).
    #[arg(long, value_name = "DIR")]
    gt: Option<PathBuf>,
    /// Skip frames whose outputs (every requested format, the preview and the normal map) already
    /// exist.
    #[arg(long)]
    resume: bool,
    /// Process shard K of N (0-based): the frames i of the sorted inputs with i mod N = K.
    /// Default: from a Slurm job array (SLURM_ARRAY_TASK_ID / _COUNT / _MIN / _STEP) or a
    /// Kubernetes Indexed Job (JOB_COMPLETION_INDEX with --shard-count), else everything.
    #[arg(long, value_name = "K/N")]
    shard: Option<String>,
    /// The number of shards of a Kubernetes Indexed Job (its `completions`); the index comes from
    /// JOB_COMPLETION_INDEX.
    #[arg(long, value_name = "N")]
    shard_count: Option<usize>,
    /// Print a JSON summary (per-frame status, outputs, errors, metrics) on stdout.
    #[arg(long)]
    json: bool,
    /// Frames read and decoded ahead of the one on the GPU.
    #[arg(long, default_value_t = 3, value_name = "FRAMES")]
    prefetch: usize,
    /// Range-image models (M²G-Net): a folder of dynamic-object masks, one per scan with its
    /// stem: PNG (grey, nonzero = hidden by a dynamic object) or EXR (channel `mask`), the
    /// range image's size. The inputs are then Velodyne `.bin` scans, and OUT/STEM.exr (the
    /// completed range image) and OUT/STEM.ply (its points) are written.
    #[arg(long, value_name = "DIR")]
    masks: Option<PathBuf>,
    /// Range-image models: dynamic objects as boxes in the sensor frame, `x y z dx dy dz yaw`
    /// per line (metres, radians; dx along the heading), rasterised into the range image: one
    /// file for every scan, or a folder of STEM.txt.
    #[arg(long, value_name = "FILE|DIR")]
    mask_boxes: Option<PathBuf>,
    /// Range-image models: the range image's size.
    #[arg(long, value_name = "HxW", default_value = "64x2048")]
    range_size: String,
    /// Range-image models: upper edge of the vertical field of view, degrees.
    #[arg(long, default_value_t = 3.0, allow_negative_numbers = true)]
    fov_up: f64,
    /// Range-image models: lower edge of the vertical field of view, degrees.
    #[arg(long, default_value_t = -25.0, allow_negative_numbers = true)]
    fov_down: f64,
    /// Range-image models: scan records of 5 float32 (x, y, z, intensity, ring); the row is the
    /// ring.
    #[arg(long)]
    rings: bool,
}

fn clock(d: Duration) -> String {
    let s = d.as_secs();
    if s >= 3600 {
        format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
    } else {
        format!("{}:{:02}", s / 60, s % 60)
    }
}

/// Progress on stderr: a redrawn bar on a terminal, one line per frame otherwise.
struct Progress {
    tty: bool,
    total: usize,
    finished: usize,
    failed: usize,
    start: Instant,
    last_draw: Option<Instant>,
}

impl Progress {
    fn new(total: usize) -> Progress {
        Progress {
            tty: std::io::stderr().is_terminal(),
            total,
            finished: 0,
            failed: 0,
            start: Instant::now(),
            last_draw: None,
        }
    }

    fn rate_eta(&self) -> (f64, String) {
        let secs = self.start.elapsed().as_secs_f64();
        let rate = if secs > 0.0 {
            self.finished as f64 / secs
        } else {
            0.0
        };
        let eta = if rate > 0.0 {
            clock(Duration::from_secs_f64(
                (self.total - self.finished) as f64 / rate,
            ))
        } else {
            "?".into()
        };
        (rate, eta)
    }

    fn frame(&mut self, r: &FrameReport) {
        self.finished += 1;
        let mut err = std::io::stderr().lock();
        if self.tty {
            if r.status == Status::Failed {
                self.failed += 1;
                let _ = writeln!(
                    err,
                    "\r\x1b[2Kfailed: {}: {}",
                    r.name(),
                    r.error.as_deref().unwrap_or("?")
                );
            }
            if let Some(e) = &r.score_error {
                let _ = writeln!(err, "\r\x1b[2Knot scored: {}: {e}", r.name());
            }
            let due = self
                .last_draw
                .is_none_or(|t| t.elapsed() >= Duration::from_millis(100));
            if due || self.finished == self.total || r.status == Status::Failed {
                self.draw(&mut err);
            }
        } else {
            let (rate, eta) = self.rate_eta();
            let w = self.total.to_string().len();
            let head = format!("[{:>w$}/{}] {}", self.finished, self.total, r.name());
            let _ = match (&r.status, &r.error) {
                (Status::Failed, e) => {
                    self.failed += 1;
                    writeln!(err, "{head}: failed: {}", e.as_deref().unwrap_or("?"))
                }
                _ => writeln!(
                    err,
                    "{head}: done ({:.2} s on the GPU); {rate:.2} frames/s, ETA {eta}",
                    r.gpu_seconds.unwrap_or(0.0)
                ),
            };
            if let Some(e) = &r.score_error {
                let _ = writeln!(err, "{head}: not scored: {e}");
            }
        }
    }

    fn draw(&mut self, err: &mut impl Write) {
        const WIDTH: usize = 30;
        let (rate, eta) = self.rate_eta();
        let filled = (WIDTH * self.finished)
            .checked_div(self.total)
            .unwrap_or(WIDTH);
        let bar: String = (0..WIDTH)
            .map(|i| {
                if i < filled {
                    '='
                } else if i == filled {
                    '>'
                } else {
                    ' '
                }
            })
            .collect();
        let failed = if self.failed > 0 {
            format!(", {} failed", self.failed)
        } else {
            String::new()
        };
        let _ = write!(
            err,
            "\r\x1b[2K{}/{} [{bar}] {rate:.2} frames/s, ETA {eta}{failed}",
            self.finished, self.total
        );
        let _ = err.flush();
        self.last_draw = Some(Instant::now());
    }

    fn finish(&mut self) {
        if self.tty && self.last_draw.is_some() {
            let _ = writeln!(std::io::stderr());
        }
    }
}

fn metrics_row(label: &str, m: &FrameMetrics) -> String {
    format!(
        "{label:<28} {:>8} {:>9.1} {:>9.1} {:>8.3} {:>8.3} {:>7.4} {:>6.4} {:>6.4} {:>6.4}",
        m.pixels,
        m.mae_mm,
        m.rmse_mm,
        m.imae_per_km,
        m.irmse_per_km,
        m.rel,
        m.delta1,
        m.delta2,
        m.delta3
    )
}

fn print_summary(s: &Summary) {
    let shard = match s.shard.source {
        ShardSource::None => String::new(),
        src => format!(
            " in shard {}/{} ({})",
            s.shard.index,
            s.shard.count,
            serde_json::to_value(src)
                .ok()
                .and_then(|v| v.as_str().map(str::to_string))
                .unwrap_or_default()
        ),
    };
    println!(
        "{} frames{shard} of {} inputs: done {}, skipped {}, failed {}; {:.2} s, {:.2} frames/s",
        s.inputs_in_shard,
        s.inputs_total,
        s.done,
        s.skipped,
        s.failed,
        s.seconds,
        s.frames_per_second
    );
    for f in s.frames.iter().filter(|f| f.status == Status::Failed) {
        println!(
            "failed: {}: {}",
            f.name(),
            f.error.as_deref().unwrap_or("?")
        );
    }
    let scored: Vec<&FrameReport> = s.frames.iter().filter(|f| f.metrics.is_some()).collect();
    if !scored.is_empty() {
        println!(
            "{:<28} {:>8} {:>9} {:>9} {:>8} {:>8} {:>7} {:>6} {:>6} {:>6}",
            "frame", "pixels", "MAE mm", "RMSE mm", "iMAE", "iRMSE", "REL", "d1", "d2", "d3"
        );
        for f in &scored {
            if let Some(m) = &f.metrics {
                println!("{}", metrics_row(&f.name(), m));
            }
        }
        if let Some(m) = &s.mean {
            println!(
                "{}",
                metrics_row(&format!("mean of {} frames", scored.len()), m)
            );
        }
        println!("(MAE/RMSE in mm, iMAE/iRMSE in 1/km; missing predictions filled as the KITTI devkit does; skipped frames are not scored)");
    }
}

/// Prints the summary (a table, or `--json`); the run's result (an error when a frame failed).
fn report(summary: &Summary, json: bool) -> Result<()> {
    if json {
        let text = serde_json::to_string_pretty(summary)
            .map_err(|e| Error::input("--json", e.to_string()))?;
        println!("{text}");
    } else {
        print_summary(summary);
    }
    summary.result()
}

pub fn main(args: CompleteArgs) -> Result<()> {
    let formats = batch::parse_formats(&args.format)?;
    let crop = Crop::parse(args.crop.as_deref())?;
    let shard = batch::Shard::resolve(args.shard.as_deref(), args.shard_count, |k| {
        std::env::var(k).ok()
    })?;
    let intrinsics = match (&args.intrinsics, &args.calib) {
        (Some(s), _) => Some(Intrinsics::parse(s)?),
        (None, Some(c)) => Some(Intrinsics::from_kitti_calib(c)?),
        (None, None) => None,
    };
    let mut companions: Vec<(String, PathBuf)> = Vec::new();
    if let Some(d) = &args.rgb {
        companions.push((depthc::inputs::RGB.name.to_string(), d.clone()));
    }
    for spec in &args.companions {
        let (name, dir) = spec
            .split_once('=')
            .ok_or_else(|| Error::input("--input", format!("'{spec}' is not NAME=DIR")))?;
        companions.push((name.to_string(), PathBuf::from(dir)));
    }
    let ctx = args.storage.context()?;
    eprintln!("device: {}", ctx.describe());
    let model = depthc::models::resolve(&ctx, &args.model)?;
    if batch::scans::is_range_image_model(&model) {
        return complete_scans(args, &model);
    }
    if args.masks.is_some() || args.mask_boxes.is_some() {
        return Err(Error::input(
            "--masks",
            format!(
                "{} is not a range-image model (inputs range_image, dynamic_mask): masks apply to scans",
                model.source()
            ),
        ));
    }
    let job = batch::Job::new(Options {
        inputs: args.inputs,
        output: args.output,
        formats,
        crop,
        companions,
        intrinsics,
        gt: args.gt,
        preview: args.preview,
        normals: args.normals,
        resume: args.resume,
        shard,
        prefetch: args.prefetch,
    })?;
    let plan = job.plan(&model)?;
    for n in &plan.notes {
        eprintln!("note: {n}");
    }
    eprintln!(
        "model: {}{}",
        model.source(),
        model
            .spatial_multiple()
            .map(|m| format!(" (inputs padded to multiples of {m})"))
            .unwrap_or_default()
    );
    let shard = plan.shard();
    if shard.source != ShardSource::None {
        eprintln!(
            "shard {}/{}: {} of {} inputs",
            shard.index,
            shard.count,
            plan.in_shard(),
            plan.total
        );
    }
    if plan.stale_partials > 0 {
        eprintln!(
            "removed {} leftover .partial file(s) of an interrupted run",
            plan.stale_partials
        );
    }
    if args.resume {
        eprintln!(
            "resume: {} of {} frames already complete, {} to do",
            plan.skipped.len(),
            plan.in_shard(),
            plan.to_do()
        );
    }

    let mut progress = Progress::new(plan.to_do());
    let summary = plan.run(|r| progress.frame(r));
    progress.finish();
    report(&summary, args.json)
}

/// Range-image models: scans in, completed range images and point clouds out.
fn complete_scans(args: CompleteArgs, model: &std::sync::Arc<depthc::Model>) -> Result<()> {
    let (height, width) = super::parse_size(&args.range_size)?;
    let options = batch::scans::ScanOptions {
        inputs: args.inputs,
        output: args.output,
        masks: args.masks,
        mask_boxes: args.mask_boxes,
        projection: depthc::io::range_image::RangeProjection {
            height,
            width,
            fov_up_deg: args.fov_up,
            fov_down_deg: args.fov_down,
        },
        rings: args.rings,
        resume: args.resume,
    };
    eprintln!(
        "model: {} (range images {height}x{width}, fov +{}°/{}°; only the masked pixels are replaced)",
        model.source(),
        args.fov_up,
        args.fov_down
    );
    let scans = batch::scans::list_scans(&options)?;
    let mut progress = Progress::new(scans.len());
    let summary = batch::scans::complete_scans(model, &options, &scans, |r| progress.frame(r))?;
    progress.finish();
    report(&summary, args.json)
}
