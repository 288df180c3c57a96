//! Completing a whole dataset (`depthc complete`): a [`Job`] lists the frames, a [`Plan`] binds
//! them to a model and [`Plan::run`] completes them, calling back only to report each frame.
//! The command line parses the options, shows the progress and prints the [`Summary`].
//!
//! Contracts the command line documents and relies on:
//! - **Inputs** ([`inputs`]): files, folders (not entered recursively: only the files directly
//!   in them) and glob patterns whose file-name part holds `*` / `?`. Frames are read as the
//!   `sparse_depth` input kind ([`crate::inputs`]); the model's other inputs come from companion
//!   files with the frame's stem (`rgb`) or from the camera (`intrinsics`). The list is sorted
//!   by file name (then path), so the order does not depend on how folders were spelled or
//!   listed. Outputs are named after the input's file stem, so two inputs with the same stem are
//!   refused before anything runs.
//! - **Shards** ([`shards`]): frame `i` of the sorted list belongs to shard `i mod N`; shard
//!   indices are 0-based. Shards are disjoint and together cover every input, so they never
//!   write the same file.
//! - **Outputs** ([`outputs`]): one file per format, named after the stem, written atomically;
//!   `--resume` skips frames whose files all exist. `--normals` adds the new normal map of the
//!   completed depth ([`normals`]: a one-node model run after the completion model).
//! - **Pipeline** ([`pipeline`](mod@pipeline)): frames are read and decoded on CPU threads
//!   ahead of the GPU, written on others; a frame that fails is reported with its reason and the
//!   rest go on.

pub mod eval;
mod frames;
pub mod inputs;
pub mod normals;
pub mod outputs;
pub mod pipeline;
pub mod scans;
pub mod shards;

pub use frames::{as_depth_map, FrameReport, Status};
pub use inputs::{check_unique_stems, glob_match, is_depth_input, list_inputs, stem};
pub use outputs::{parse_formats, Extras, OutputFormat};
pub use pipeline::{pipeline, PipelineConfig};
pub use shards::{Shard, ShardSource};

use crate::error::{Error, Result};
use crate::exec::Model;
use crate::inputs::{self as kinds, Intrinsics, Supply};
use crate::io::crop::Crop;
use crate::metrics::{mean, FrameMetrics};
use frames::{Feed, Frame, ReadSetup, Sessions};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// The completed-depth output (`weights-format/SPEC.md`); a model with one output may call it
/// otherwise.
pub const DEPTH_OUTPUT: &str = "depth";

/// What to complete and how: `depthc complete`'s options, parsed.
#[derive(Clone, Debug)]
pub struct Options {
    /// Files, folders and patterns of depth frames.
    pub inputs: Vec<String>,
    /// The output folder.
    pub output: PathBuf,
    pub formats: Vec<OutputFormat>,
    pub crop: Crop,
    /// Folders of companion files by input name (`--rgb DIR` = `("rgb", DIR)`).
    pub companions: Vec<(String, PathBuf)>,
    /// The camera of the files on disk (before the crop), for models with `intrinsics`.
    pub intrinsics: Option<Intrinsics>,
    /// Ground truth to score against.
    pub gt: Option<PathBuf>,
    pub preview: bool,
    /// Also write the new normal map of the completed depth (`OUT/normals/STEM.exr`).
    pub normals: bool,
    pub resume: bool,
    pub shard: Shard,
    /// Frames read ahead of the one on the GPU.
    pub prefetch: usize,
}

impl Options {
    /// The files written besides the formats.
    pub fn extras(&self) -> Extras {
        Extras {
            preview: self.preview,
            normals: self.normals,
        }
    }
}

/// The flag a companion folder of input `name` is given with, for messages.
fn companion_flag(name: &str) -> String {
    match kinds::kind(name).map(|k| k.supply) {
        Some(Supply::Companion { flag: Some(f), .. }) => f.to_string(),
        _ => format!("--input {name}=DIR"),
    }
}

/// Options checked and frames listed; no model yet.
pub struct Job {
    options: Options,
    inputs: Vec<PathBuf>,
}

impl Job {
    /// Checks what needs no model — companion folders name input kinds read from folders and
    /// exist, `--gt` is a folder — and lists the frames ([`list_inputs`], unique stems, no output
    /// that would overwrite its own input).
    pub fn new(options: Options) -> Result<Job> {
        for (i, (name, dir)) in options.companions.iter().enumerate() {
            let flag = companion_flag(name);
            match kinds::kind(name) {
                Some(k) if matches!(k.supply, Supply::Companion { .. }) => {}
                Some(k) => {
                    return Err(Error::input(
                        &flag,
                        format!(
                            "'{name}' is not read from a folder of per-frame files: {}",
                            k.how_to_supply()
                        ),
                    ))
                }
                None => {
                    return Err(Error::input(
                        &flag,
                        format!(
                            "'{name}' is not an input kind (known: {})",
                            kinds::known_kinds()
                        ),
                    ))
                }
            }
            if options.companions[..i].iter().any(|(n, _)| n == name) {
                return Err(Error::input(
                    &flag,
                    format!("the folder of '{name}' is given twice"),
                ));
            }
            if !dir.is_dir() {
                return Err(Error::input(
                    &flag,
                    format!("{} is not a folder", dir.display()),
                ));
            }
        }
        if let Some(d) = &options.gt {
            if !d.is_dir() {
                return Err(Error::input(
                    "--gt",
                    format!("{} is not a folder", d.display()),
                ));
            }
        }
        let inputs = list_inputs(&options.inputs)?;
        check_unique_stems(&inputs)?;
        // Never let an output overwrite its own input (e.g. -o pointing at the input folder).
        let out = &options.output;
        for p in &inputs {
            let canon = std::fs::canonicalize(p).map_err(|e| Error::io(p, e))?;
            for o in outputs::output_paths(out, &stem(p), &options.formats, options.extras()) {
                if o.exists() && std::fs::canonicalize(&o).ok().as_ref() == Some(&canon) {
                    return Err(Error::io(
                        &o,
                        "would overwrite its own input: choose another output folder (-o)",
                    ));
                }
            }
        }
        Ok(Job { options, inputs })
    }

    /// Every frame, sorted (all shards).
    pub fn inputs(&self) -> &[PathBuf] {
        &self.inputs
    }

    /// Binds the model's inputs to what the options supply (an error names every input that
    /// cannot be supplied, and how to supply it), picks the output, creates the output folders,
    /// selects this shard, removes `.partial` leftovers and, with `--resume`, skips finished
    /// frames.
    pub fn plan(self, model: &Arc<Model>) -> Result<Plan> {
        let Job { options, inputs } = self;
        let (feeds, notes) = feeds(model, &options)?;
        let output = output_name(model)?;
        let normals_model = if options.normals {
            Some(normals::model(&model.ctx)?)
        } else {
            None
        };
        outputs::create_dirs(&options.output, &options.formats, options.extras())?;
        let total = inputs.len();
        let mut skipped = Vec::new();
        let mut frames = Vec::new();
        let mut stale_partials = 0;
        let out = &options.output;
        for (index, path) in options.shard.select(inputs) {
            let stem = stem(&path);
            let all = outputs::output_paths(out, &stem, &options.formats, options.extras());
            stale_partials += outputs::remove_partials(&all);
            let frame = Frame {
                index,
                outputs: options
                    .formats
                    .iter()
                    .map(|f| outputs::format_path(out, *f, &stem))
                    .collect(),
                preview: options.preview.then(|| outputs::preview_path(out, &stem)),
                normals: options.normals.then(|| outputs::normals_path(out, &stem)),
                path,
                stem,
            };
            if options.resume && outputs::all_exist(&all) {
                skipped.push(FrameReport::new(&frame, Status::Skipped));
            } else {
                frames.push(frame);
            }
        }
        Ok(Plan {
            model: model.clone(),
            normals_model,
            options,
            feeds,
            output,
            notes,
            total,
            skipped,
            frames,
            stale_partials,
        })
    }
}

/// Where each graph input comes from; notes for options the model does not use.
fn feeds(model: &Model, options: &Options) -> Result<(Vec<Feed>, Vec<String>)> {
    let src = model.source();
    let bound = kinds::bind(&model.inputs)?;
    let unknown: Vec<String> = bound
        .iter()
        .filter(|b| b.kind.is_none())
        .map(|b| format!("'{}' {}", b.decl.name, b.decl.shape_string()))
        .collect();
    if !bound
        .iter()
        .any(|b| b.kind.is_some_and(|k| k.supply == Supply::Frames))
    {
        return Err(Error::input(
            "--model",
            format!(
                "{src} has no '{}' input: not a depth-completion model",
                kinds::SPARSE_DEPTH.name
            ),
        ));
    }
    if !unknown.is_empty() {
        return Err(Error::input(
            "--model",
            format!(
                "{src} has input(s) depthc complete cannot supply: {} (known input kinds: {})",
                unknown.join(", "),
                kinds::known_kinds()
            ),
        ));
    }
    let mut feeds = Vec::new();
    let mut missing = Vec::new();
    for b in &bound {
        let Some(k) = b.kind else { continue };
        let feed = match k.supply {
            Supply::Frames => Some(Feed::Frame(k)),
            Supply::Companion { .. } => options
                .companions
                .iter()
                .find(|(n, _)| n == k.name)
                .map(|(_, d)| Feed::Companion(k, d.clone())),
            Supply::Camera => options.intrinsics.map(|c| Feed::Camera(k, c)),
        };
        match feed {
            Some(f) => feeds.push(f),
            None => missing.push(format!(
                "'{}' {}: {}",
                k.name,
                b.decl.shape_string(),
                k.how_to_supply()
            )),
        }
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
    let has = |name: &str| model.inputs.iter().any(|d| d.name == name);
    let mut notes = Vec::new();
    for (name, _) in &options.companions {
        if !has(name) {
            notes.push(format!(
                "the model has no '{name}' input; {} is not used",
                companion_flag(name)
            ));
        }
    }
    if options.intrinsics.is_some() && !has(kinds::INTRINSICS.name) {
        notes.push(
            "the model has no 'intrinsics' input; --intrinsics / --calib are not used".into(),
        );
    }
    Ok((feeds, notes))
}

/// The output written: `depth`, or the only output.
fn output_name(model: &Model) -> Result<String> {
    match model.outputs.iter().find(|o| o.name == DEPTH_OUTPUT) {
        Some(o) => Ok(o.name.clone()),
        None if model.outputs.len() == 1 => Ok(model.outputs[0].name.clone()),
        None => Err(Error::input(
            "--model",
            format!("{} has no '{DEPTH_OUTPUT}' output", model.source()),
        )),
    }
}

/// A job bound to a model, ready to run.
pub struct Plan {
    model: Arc<Model>,
    /// The normal-map model (`--normals`), on the same device.
    normals_model: Option<Arc<Model>>,
    options: Options,
    feeds: Vec<Feed>,
    output: String,
    /// Options the model does not use, for the user.
    pub notes: Vec<String>,
    /// Frames in all shards.
    pub total: usize,
    /// Frames of this shard that `--resume` skips.
    pub skipped: Vec<FrameReport>,
    frames: Vec<Frame>,
    /// `.partial` files of an interrupted run, removed.
    pub stale_partials: usize,
}

impl Plan {
    /// Frames of this shard (done or skipped).
    pub fn in_shard(&self) -> usize {
        self.skipped.len() + self.frames.len()
    }

    /// Frames to complete.
    pub fn to_do(&self) -> usize {
        self.frames.len()
    }

    pub fn shard(&self) -> Shard {
        self.options.shard
    }

    /// Completes every frame to do: read on CPU threads (at most `prefetch` ahead), the model on
    /// the calling thread, written on CPU threads; `on_frame` hears of each frame as soon as it is
    /// finished (done or failed; not in order). Frames sorted by index in the summary.
    pub fn run(self, mut on_frame: impl FnMut(&FrameReport)) -> Summary {
        let Plan {
            model,
            normals_model,
            options,
            feeds,
            output,
            skipped,
            frames,
            total,
            ..
        } = self;
        let start = Instant::now();
        let mut reports = skipped;
        let mut gpu = frames::GpuFrames::new(
            Sessions::new(&model),
            normals_model.as_ref().map(Sessions::new),
            &output,
        );
        let readers = std::thread::available_parallelism()
            .map_or(2, |n| n.get())
            .clamp(1, 4)
            .min(options.prefetch.max(1));
        let cfg = PipelineConfig {
            readers,
            ahead: options.prefetch.max(1),
            writers: 2,
        };
        let setup = ReadSetup {
            crop: options.crop,
            multiple: model.spatial_multiple(),
            feeds: &feeds,
            gt_dir: options.gt.as_deref(),
        };
        let formats = &options.formats;
        pipeline(
            frames,
            cfg,
            |f| frames::read_frame(f, &setup),
            &mut gpu,
            |c| frames::write_frame(c, formats),
            |r| {
                on_frame(&r);
                reports.push(*r);
            },
        );
        let seconds = start.elapsed().as_secs_f64();
        drop(gpu);
        reports.sort_by_key(|r| r.index);
        let count = |s: Status| reports.iter().filter(|r| r.status == s).count();
        let (done, skipped, failed) = (
            count(Status::Done),
            count(Status::Skipped),
            count(Status::Failed),
        );
        let scored: Vec<FrameMetrics> = reports.iter().filter_map(|r| r.metrics.clone()).collect();
        Summary {
            model: model.source().to_string(),
            device: model.ctx.describe(),
            output_dir: options.output.display().to_string(),
            formats: options.formats.iter().map(|f| f.name()).collect(),
            preview: options.preview,
            normals: options.normals,
            crop: options.crop.name(),
            shard: options.shard,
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
        }
    }
}

/// The outcome of a run (`--json` prints it).
#[derive(Clone, Debug, serde::Serialize)]
pub struct Summary {
    pub model: String,
    pub device: String,
    pub output_dir: String,
    pub formats: Vec<&'static str>,
    pub preview: bool,
    pub normals: bool,
    pub crop: Option<&'static str>,
    pub shard: Shard,
    pub inputs_total: usize,
    pub inputs_in_shard: usize,
    pub done: usize,
    pub skipped: usize,
    pub failed: usize,
    pub seconds: f64,
    pub frames_per_second: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean: Option<FrameMetrics>,
    pub frames: Vec<FrameReport>,
}

impl Summary {
    /// An error when a frame failed (the exit status of `depthc complete`).
    pub fn result(&self) -> Result<()> {
        if self.failed > 0 {
            return Err(Error::io(
                Path::new(&self.output_dir),
                format!(
                    "{} of {} frames failed (reasons above)",
                    self.failed, self.inputs_in_shard
                ),
            ));
        }
        Ok(())
    }
}
