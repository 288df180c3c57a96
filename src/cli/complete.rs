//! `depthc complete`: completes a whole dataset — every sparse depth file given — into an output
//! folder, with a progress bar, resumable, shardable over Slurm job arrays and Kubernetes Indexed
//! Jobs, and optionally scored against ground truth. Listing, sharding, output naming and the
//! read → GPU → write pipeline are in `depthc::batch`.

use depthc::batch::{self, Crop, Intrinsics, OutputFormat, PipelineConfig, Shard, ShardSource};
use depthc::io::{images, preview};
use depthc::metrics::{frame_metrics, mean, FrameMetrics};
use depthc::{Context, Error, Model, Result, Session, Tensor};
use std::borrow::Cow;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct CompleteArgs {
    /// Sparse depth inputs: files, folders (the files directly inside; sub-folders are not
    /// searched) or patterns with `*` / `?` in the file-name part (quote them: 'data/*.png').
    /// KITTI uint16 PNG (metres = value / 256), float EXR (metres) or .safetensors (tensor
    /// `sparse_depth`, or the only one). Processed in file-name order.
    #[arg(required = true, value_name = "INPUT")]
    inputs: Vec<String>,
    /// Output folder. Files are named after the input's stem: OUT/STEM.png (kitti),
    /// OUT/exr/STEM.exr, OUT/ros16/STEM.png, OUT/ros32/STEM.exr, OUT/preview/STEM.png.
    #[arg(short = 'o', long, value_name = "DIR")]
    output: PathBuf,
    /// A model file, or the name of a built-in model.
    #[arg(short = 'm', long, default_value = depthc::models::DEFAULT_MODEL)]
    model: String,
    /// Folder of colour images (PNG with the same file stem as the depth file), for models with
    /// an `rgb` input.
    #[arg(long, value_name = "DIR")]
    rgb: Option<PathBuf>,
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
    /// Ground-truth folder (KITTI depth PNGs with the same file name, or the same stem): score
    /// every completed frame (KITTI metrics; the same --crop applies).
    #[arg(long, value_name = "DIR")]
    gt: Option<PathBuf>,
    /// Skip frames whose outputs (every requested format, and the preview) already exist.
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
}

/// How many sessions (one per distinct padded input size) are kept.
const SESSION_CACHE: usize = 4;

struct Job {
    index: usize,
    path: PathBuf,
    stem: String,
    /// One per format, in the order of the formats.
    outputs: Vec<PathBuf>,
    preview: Option<PathBuf>,
}

struct Prepared {
    job: Job,
    sparse: Tensor,
    rgb: Option<Tensor>,
    gt: Option<Tensor>,
    intrinsics: Option<Intrinsics>,
}

struct Computed {
    job: Job,
    sparse: Tensor,
    gt: Option<Tensor>,
    pred: Tensor,
    gpu_s: f64,
    intrinsics: Option<Intrinsics>,
}

#[derive(Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
enum Status {
    Done,
    Skipped,
    Failed,
}

#[derive(serde::Serialize)]
struct FrameReport {
    index: usize,
    input: String,
    status: Status,
    outputs: Vec<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    error: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    gpu_seconds: Option<f64>,
    /// The intrinsics given to the model (after the crop), for models that take them.
    #[serde(skip_serializing_if = "Option::is_none")]
    intrinsics: Option<Intrinsics>,
    #[serde(skip_serializing_if = "Option::is_none")]
    metrics: Option<FrameMetrics>,
    /// Why a completed frame could not be scored.
    #[serde(skip_serializing_if = "Option::is_none")]
    score_error: Option<String>,
}

impl FrameReport {
    fn new(job: &Job, status: Status) -> FrameReport {
        FrameReport {
            index: job.index,
            input: job.path.display().to_string(),
            status,
            outputs: job
                .outputs
                .iter()
                .chain(&job.preview)
                .map(|p| p.display().to_string())
                .collect(),
            error: None,
            gpu_seconds: None,
            intrinsics: None,
            metrics: None,
            score_error: None,
        }
    }
    fn failed(job: &Job, reason: String) -> Box<FrameReport> {
        Box::new(FrameReport {
            error: Some(reason),
            ..FrameReport::new(job, Status::Failed)
        })
    }
    fn name(&self) -> String {
        file_name(Path::new(&self.input))
    }
}

#[derive(serde::Serialize)]
struct Summary {
    model: String,
    device: String,
    output_dir: String,
    formats: Vec<&'static str>,
    preview: bool,
    crop: Option<&'static str>,
    shard: Shard,
    inputs_total: usize,
    inputs_in_shard: usize,
    done: usize,
    skipped: usize,
    failed: usize,
    seconds: f64,
    frames_per_second: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    mean: Option<FrameMetrics>,
    frames: Vec<FrameReport>,
}

fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}

/// An error as a per-frame reason: without the path when it is the frame's own input (the report
/// names the frame already).
fn reason(e: Error, input: &Path) -> String {
    match e {
        Error::Io { path, msg } if path == input.display().to_string() => msg,
        e => e.to_string(),
    }
}

fn mkdir(p: &Path) -> Result<()> {
    std::fs::create_dir_all(p).map_err(|e| Error::io(p, e))
}

/// What the model needs besides `sparse_depth`, checked before any frame is read.
struct Needs {
    rgb: bool,
    intrinsics: bool,
    output: String,
}

fn check_model(model: &Model, args: &CompleteArgs, have_intrinsics: bool) -> Result<Needs> {
    let mut missing = Vec::new();
    let mut unknown = Vec::new();
    let mut needs = Needs {
        rgb: false,
        intrinsics: false,
        output: String::new(),
    };
    let mut has_sparse = false;
    for d in &model.inputs {
        match d.name.as_str() {
            batch::SPARSE_INPUT => has_sparse = true,
            batch::RGB_INPUT => {
                needs.rgb = true;
                if args.rgb.is_none() {
                    missing.push(format!(
                        "'rgb' {}: give --rgb DIR (colour PNGs named like the depth files)",
                        d.shape_string()
                    ));
                }
            }
            batch::INTRINSICS_INPUT => {
                needs.intrinsics = true;
                if !have_intrinsics {
                    missing.push(format!(
                        "'intrinsics' {}: give --intrinsics fx,fy,cx,cy or --calib FILE",
                        d.shape_string()
                    ));
                }
            }
            other => unknown.push(format!("'{other}' {}", d.shape_string())),
        }
    }
    let src = &model.source;
    if !has_sparse {
        return Err(Error::input(
            "--model",
            format!(
                "{src} has no '{}' input: not a depth-completion model",
                batch::SPARSE_INPUT
            ),
        ));
    }
    if !unknown.is_empty() {
        return Err(Error::input("--model", format!("{src} has input(s) depthc complete cannot supply: {} (it supplies sparse_depth, rgb, intrinsics)", unknown.join(", "))));
    }
    if !missing.is_empty() {
        return Err(Error::input(
            "--model",
            format!(
                "{src} needs input(s) that were not given: {}",
                missing.join("; ")
            ),
        ));
    }
    needs.output = match model.outputs.iter().find(|o| o.name == batch::DEPTH_OUTPUT) {
        Some(o) => o.name.clone(),
        None if model.outputs.len() == 1 => model.outputs[0].name.clone(),
        None => {
            return Err(Error::input(
                "--model",
                format!("{src} has no '{}' output", batch::DEPTH_OUTPUT),
            ))
        }
    };
    if args.rgb.is_some() && !needs.rgb {
        eprintln!("note: the model has no 'rgb' input; --rgb is not used");
    }
    if have_intrinsics && !needs.intrinsics {
        eprintln!("note: the model has no 'intrinsics' input; --intrinsics / --calib are not used");
    }
    Ok(needs)
}

/// Reads one frame on a reader thread: depth, colour, ground truth, cropped; intrinsics adjusted.
fn read_frame(
    job: Job,
    crop: Crop,
    rgb_dir: Option<&Path>,
    gt_dir: Option<&Path>,
    intrinsics: Option<Intrinsics>,
) -> std::result::Result<Prepared, Box<FrameReport>> {
    let fail = |job: &Job, why: String| FrameReport::failed(job, why);
    let raw = match batch::read_sparse_depth(&job.path) {
        Ok(t) => t,
        Err(e) => {
            let r = reason(e, &job.path);
            return Err(fail(&job, r));
        }
    };
    let (h, w) = (raw.shape[2], raw.shape[3]);
    let (sparse, (top, left)) = match crop.apply(raw) {
        Ok(c) => c,
        Err(e) => return Err(fail(&job, format!("--crop: {e}"))),
    };
    let rgb = match rgb_dir {
        None => None,
        Some(dir) => {
            let Some(p) = batch::find_companion(dir, &job.path, &["png"]) else {
                return Err(fail(
                    &job,
                    format!("no colour image {}.png in {}", job.stem, dir.display()),
                ));
            };
            let img = match images::read_rgb(&p) {
                Ok(t) => t,
                Err(e) => return Err(fail(&job, format!("colour image: {e}"))),
            };
            if (img.shape[2], img.shape[3]) != (h, w) {
                return Err(fail(
                    &job,
                    format!(
                        "colour image {} is {}x{} (HxW), the depth {h}x{w}",
                        p.display(),
                        img.shape[2],
                        img.shape[3]
                    ),
                ));
            }
            match crop.apply(img) {
                Ok((c, _)) => Some(c),
                Err(e) => return Err(fail(&job, format!("colour image: --crop: {e}"))),
            }
        }
    };
    let gt = match gt_dir {
        None => None,
        Some(dir) => {
            let Some(p) = batch::find_companion(dir, &job.path, &["png", "exr"]) else {
                return Err(fail(
                    &job,
                    format!(
                        "no ground truth {} (or {}.png) in {}",
                        file_name(&job.path),
                        job.stem,
                        dir.display()
                    ),
                ));
            };
            let read = if p.extension().is_some_and(|e| e.eq_ignore_ascii_case("exr")) {
                images::read_exr(&p)
            } else {
                images::read_depth_png(&p, images::KITTI_DEPTH_SCALE)
            };
            let g = match read.and_then(|t| batch::as_depth_map(t, "ground truth")) {
                Ok(t) => t,
                Err(e) => return Err(fail(&job, format!("ground truth: {e}"))),
            };
            let g = match crop.apply(g) {
                Ok((c, _)) => c,
                Err(e) => {
                    return Err(fail(
                        &job,
                        format!("ground truth {}: --crop: {e}", p.display()),
                    ))
                }
            };
            if g.shape != sparse.shape {
                return Err(fail(
                    &job,
                    format!(
                        "ground truth {} is {}x{} (HxW) after the crop, the depth {}x{}",
                        p.display(),
                        g.shape[2],
                        g.shape[3],
                        sparse.shape[2],
                        sparse.shape[3]
                    ),
                ));
            }
            Some(g)
        }
    };
    Ok(Prepared {
        intrinsics: intrinsics.map(|k| k.cropped(top, left)),
        job,
        sparse,
        rgb,
        gt,
    })
}

/// Sessions by padded input size, the most recently used last.
struct Sessions<'m> {
    model: &'m Model,
    cache: Vec<((usize, usize), std::result::Result<Session<'m>, String>)>,
}

impl<'m> Sessions<'m> {
    fn get(
        &mut self,
        shapes: &[(String, Vec<usize>)],
        key: (usize, usize),
    ) -> std::result::Result<&mut Session<'m>, String> {
        let pos = match self.cache.iter().position(|(k, _)| *k == key) {
            Some(p) => p,
            None => {
                if self.cache.len() >= SESSION_CACHE {
                    let (_, _evicted) = self.cache.remove(0);
                }
                let s = Session::new(self.model, shapes)
                    .map_err(|e| format!("no session for {}x{} (HxW): {e}", key.0, key.1));
                self.cache.push((key, s));
                self.cache.len() - 1
            }
        };
        let entry = self.cache.remove(pos);
        self.cache.push(entry);
        match self.cache.last_mut() {
            Some((_, Ok(s))) => Ok(s),
            Some((_, Err(e))) => Err(e.clone()),
            None => Err("session cache is empty".into()),
        }
    }
}

/// The GPU stage: pad to the model's spatial multiple, run, crop back.
fn compute_frame(
    p: Prepared,
    sessions: &mut Sessions,
    multiple: Option<usize>,
    output: &str,
) -> std::result::Result<Computed, Box<FrameReport>> {
    let Prepared {
        job,
        sparse,
        rgb,
        gt,
        intrinsics,
    } = p;
    let (h, w) = (sparse.shape[2], sparse.shape[3]);
    let (ph, pw) = multiple.map_or((h, w), |m| (batch::round_up(h, m), batch::round_up(w, m)));
    let pad = |t: &Tensor| -> std::result::Result<Option<Tensor>, Box<FrameReport>> {
        if (ph, pw) == (h, w) {
            return Ok(None);
        }
        batch::pad_bottom_right(t, ph, pw)
            .map(Some)
            .map_err(|e| FrameReport::failed(&job, format!("padding: {e}")))
    };
    let (sparse_padded, rgb_padded) = (pad(&sparse)?, rgb.as_ref().map(pad).transpose()?.flatten());
    let mut inputs: Vec<(&str, Cow<Tensor>)> = vec![(
        batch::SPARSE_INPUT,
        sparse_padded.map_or(Cow::Borrowed(&sparse), Cow::Owned),
    )];
    if let Some(rgb) = &rgb {
        inputs.push((
            batch::RGB_INPUT,
            rgb_padded.map_or(Cow::Borrowed(rgb), Cow::Owned),
        ));
    }
    if let Some(k) = intrinsics {
        inputs.push((batch::INTRINSICS_INPUT, Cow::Owned(k.tensor())));
    }
    let shapes: Vec<(String, Vec<usize>)> = inputs
        .iter()
        .map(|(n, t)| (n.to_string(), t.shape.clone()))
        .collect();
    let t0 = Instant::now();
    let session = match sessions.get(&shapes, (ph, pw)) {
        Ok(s) => s,
        Err(e) => return Err(FrameReport::failed(&job, e)),
    };
    let named: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (*n, t.as_ref())).collect();
    let outs = match session.run(&named) {
        Ok(o) => o,
        Err(e) => return Err(FrameReport::failed(&job, format!("running the model: {e}"))),
    };
    let gpu_s = t0.elapsed().as_secs_f64();
    let Some((_, out)) = outs.into_iter().find(|(n, _)| n == output) else {
        return Err(FrameReport::failed(
            &job,
            format!("the model produced no '{output}'"),
        ));
    };
    let pred = match batch::crop_top_left(out, h, w).and_then(|t| batch::as_depth_map(t, output)) {
        Ok(t) => t,
        Err(e) => return Err(FrameReport::failed(&job, format!("output: {e}"))),
    };
    Ok(Computed {
        job,
        sparse,
        gt,
        pred,
        gpu_s,
        intrinsics,
    })
}

/// The writer stage: every format and the preview, each through a `.partial` file and a rename;
/// then the metrics.
fn write_frame(c: Computed, formats: &[OutputFormat]) -> Box<FrameReport> {
    let Computed {
        job,
        sparse,
        gt,
        pred,
        gpu_s,
        intrinsics,
    } = c;
    for (f, path) in formats.iter().zip(&job.outputs) {
        if let Err(e) = f.encode(&pred).and_then(|b| batch::write_output(path, &b)) {
            return FrameReport::failed(&job, format!("writing {}: {e}", f.name()));
        }
    }
    if let Some(path) = &job.preview {
        if let Err(e) = preview::preview_png(&sparse, &pred, gt.as_ref())
            .and_then(|b| batch::write_output(path, &b))
        {
            return FrameReport::failed(&job, format!("writing the preview: {e}"));
        }
    }
    let mut r = FrameReport::new(&job, Status::Done);
    r.gpu_seconds = Some(gpu_s);
    r.intrinsics = intrinsics;
    if let Some(g) = &gt {
        match frame_metrics(&pred, g, true) {
            Ok(m) => r.metrics = Some(m),
            Err(e) => r.score_error = Some(e.to_string()),
        }
    }
    Box::new(r)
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

pub fn main(args: CompleteArgs) -> Result<()> {
    let formats = OutputFormat::parse_list(&args.format)?;
    let crop = Crop::parse(args.crop.as_deref())?;
    let shard = Shard::resolve(args.shard.as_deref(), args.shard_count, |k| {
        std::env::var(k).ok()
    })?;
    let intrinsics = match (&args.intrinsics, &args.calib) {
        (Some(s), _) => Some(Intrinsics::parse(s)?),
        (None, Some(c)) => Some(Intrinsics::from_kitti_calib(c)?),
        (None, None) => None,
    };
    for (dir, flag) in [(&args.rgb, "--rgb"), (&args.gt, "--gt")] {
        if let Some(d) = dir {
            if !d.is_dir() {
                return Err(Error::input(
                    flag,
                    format!("{} is not a folder", d.display()),
                ));
            }
        }
    }
    let inputs = batch::list_inputs(&args.inputs)?;
    batch::check_unique_stems(&inputs)?;
    let out = &args.output;
    // Never let an output overwrite its own input (e.g. -o pointing at the input folder).
    for p in &inputs {
        let stem = batch::stem(p);
        let canon = std::fs::canonicalize(p).map_err(|e| Error::io(p, e))?;
        for o in batch::output_paths(out, &stem, &formats, args.preview) {
            if o.exists() && std::fs::canonicalize(&o).ok().as_ref() == Some(&canon) {
                return Err(Error::io(
                    &o,
                    "would overwrite its own input: choose another output folder (-o)",
                ));
            }
        }
    }

    let ctx = Context::new()?;
    eprintln!("device: {}", ctx.describe());
    let model = depthc::models::resolve(&ctx, &args.model)?;
    let needs = check_model(&model, &args, intrinsics.is_some())?;
    let multiple = model.spatial_multiple();
    eprintln!(
        "model: {}{}",
        model.source,
        multiple
            .map(|m| format!(" (inputs padded to multiples of {m})"))
            .unwrap_or_default()
    );

    mkdir(out)?;
    for f in &formats {
        if let Some(dir) = f.path(out, "x").parent() {
            mkdir(dir)?;
        }
    }
    if args.preview {
        if let Some(dir) = batch::preview_path(out, "x").parent() {
            mkdir(dir)?;
        }
    }

    let total = inputs.len();
    let selected = shard.select(inputs);
    if shard.source != ShardSource::None {
        eprintln!(
            "shard {}/{}: {} of {total} inputs",
            shard.index,
            shard.count,
            selected.len()
        );
    }
    let mut reports: Vec<FrameReport> = Vec::with_capacity(selected.len());
    let mut jobs = Vec::new();
    let mut stale = 0;
    for (index, path) in selected {
        let stem = batch::stem(&path);
        let all = batch::output_paths(out, &stem, &formats, args.preview);
        stale += batch::remove_partials(&all);
        let preview = args.preview.then(|| batch::preview_path(out, &stem));
        let job = Job {
            index,
            path,
            outputs: formats.iter().map(|f| f.path(out, &stem)).collect(),
            preview,
            stem,
        };
        if args.resume && batch::all_exist(&all) {
            reports.push(FrameReport::new(&job, Status::Skipped));
        } else {
            jobs.push(job);
        }
    }
    if stale > 0 {
        eprintln!("removed {stale} leftover .partial file(s) of an interrupted run");
    }
    if args.resume {
        eprintln!(
            "resume: {} of {} frames already complete, {} to do",
            reports.len(),
            reports.len() + jobs.len(),
            jobs.len()
        );
    }

    let start = Instant::now();
    let mut progress = Progress::new(jobs.len());
    let mut sessions = Sessions {
        model: &model,
        cache: Vec::new(),
    };
    let readers = std::thread::available_parallelism()
        .map_or(2, |n| n.get())
        .clamp(1, 4)
        .min(args.prefetch.max(1));
    let cfg = PipelineConfig {
        readers,
        ahead: args.prefetch.max(1),
        writers: 2,
    };
    let (rgb_dir, gt_dir) = (
        needs.rgb.then_some(args.rgb.as_deref()).flatten(),
        args.gt.as_deref(),
    );
    let intrinsics = if needs.intrinsics { intrinsics } else { None };
    batch::pipeline(
        jobs,
        cfg,
        |job| read_frame(job, crop, rgb_dir, gt_dir, intrinsics),
        |prepared| match prepared {
            Ok(p) => compute_frame(p, &mut sessions, multiple, &needs.output),
            Err(r) => Err(r),
        },
        |c| write_frame(c, &formats),
        |r| {
            progress.frame(&r);
            reports.push(*r);
        },
    );
    progress.finish();
    let seconds = start.elapsed().as_secs_f64();
    drop(sessions);
    reports.sort_by_key(|r| r.index);
    let count = |s: Status| reports.iter().filter(|r| r.status == s).count();
    let (done, skipped, failed) = (
        count(Status::Done),
        count(Status::Skipped),
        count(Status::Failed),
    );
    let scored: Vec<FrameMetrics> = reports.iter().filter_map(|r| r.metrics.clone()).collect();
    let summary = Summary {
        model: model.source.clone(),
        device: ctx.describe(),
        output_dir: out.display().to_string(),
        formats: formats.iter().map(|f| f.name()).collect(),
        preview: args.preview,
        crop: crop.name(),
        shard,
        inputs_total: total,
        inputs_in_shard: reports.len(),
        done,
        skipped,
        failed,
        seconds,
        frames_per_second: if seconds > 0.0 {
            done as f64 / seconds
        } else {
            0.0
        },
        mean: mean(&scored),
        frames: reports,
    };
    if args.json {
        let text = serde_json::to_string_pretty(&summary)
            .map_err(|e| Error::input("--json", e.to_string()))?;
        println!("{text}");
    } else {
        print_summary(&summary);
    }
    if failed > 0 {
        return Err(Error::io(
            out,
            format!(
                "{failed} of {} frames failed (reasons above)",
                summary.inputs_in_shard
            ),
        ));
    }
    Ok(())
}
