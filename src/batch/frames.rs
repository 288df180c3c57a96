//! One frame of `depthc complete` through the three stages: read (every model input through the
//! input table, cropped and padded; the ground truth), compute (the GPU, one session per padded
//! size; with `--normals`, then the normal-map model on the completed depth), write (every format,
//! the preview and the normal map, atomically; the metrics). A frame that fails at
//! any stage ends as a [`FrameReport`] with its reason; the others go on.

use super::normals;
use super::outputs::{write_output, OutputFormat};
use crate::error::{Error, Result};
use crate::exec::{Model, Session, Tensor};
use crate::inputs::{companion_path, InputKind, Intrinsics, Placement, Supply};
use crate::io::crop::{self, Crop};
use crate::io::{depth, preview};
use crate::metrics::{frame_metrics, FrameMetrics};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// How many sessions (one per distinct padded input size) are kept.
const SESSION_CACHE: usize = 4;

/// What became of a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    Done,
    /// `--resume` found every output.
    Skipped,
    Failed,
}

/// The outcome of one frame, as the progress report and the `--json` summary show it.
#[derive(Clone, Debug, serde::Serialize)]
pub struct FrameReport {
    /// Position in the sorted list of all inputs (before sharding).
    pub index: usize,
    pub input: String,
    pub status: Status,
    pub outputs: Vec<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gpu_seconds: Option<f64>,
    /// The intrinsics given to the model (after the crop), for models that take them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub intrinsics: Option<Intrinsics>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub metrics: Option<FrameMetrics>,
    /// Why a completed frame could not be scored.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub score_error: Option<String>,
}

impl FrameReport {
    pub(super) fn new(f: &Frame, status: Status) -> FrameReport {
        FrameReport {
            index: f.index,
            input: f.path.display().to_string(),
            status,
            outputs: f
                .outputs
                .iter()
                .chain(&f.preview)
                .chain(&f.normals)
                .map(|p| p.display().to_string())
                .collect(),
            error: None,
            gpu_seconds: None,
            intrinsics: None,
            metrics: None,
            score_error: None,
        }
    }

    fn failed(f: &Frame, reason: String) -> Box<FrameReport> {
        Box::new(FrameReport {
            error: Some(reason),
            ..FrameReport::new(f, Status::Failed)
        })
    }

    /// The input's file name.
    pub fn name(&self) -> String {
        file_name(Path::new(&self.input))
    }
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

/// The message of an error without its label (for errors of a frame's crop or padding).
fn message(e: Error) -> String {
    match e {
        Error::Input { msg, .. } => msg,
        e => e.to_string(),
    }
}

/// One frame to complete and the files it writes.
pub(super) struct Frame {
    pub index: usize,
    pub path: PathBuf,
    pub stem: String,
    /// One per format, in the order of the formats.
    pub outputs: Vec<PathBuf>,
    pub preview: Option<PathBuf>,
    /// The normal map's file (`--normals`).
    pub normals: Option<PathBuf>,
}

/// Where one graph input of the model comes from, for every frame.
#[derive(Clone, Debug)]
pub(super) enum Feed {
    /// The frame's own file.
    Frame(&'static InputKind),
    /// A file with the frame's stem in a folder.
    Companion(&'static InputKind, PathBuf),
    /// The camera of the files on disk.
    Camera(&'static InputKind, Intrinsics),
}

impl Feed {
    fn kind(&self) -> &'static InputKind {
        match self {
            Feed::Frame(k) | Feed::Companion(k, _) | Feed::Camera(k, _) => k,
        }
    }
}

/// What the reader stage needs besides the frame.
pub(super) struct ReadSetup<'a> {
    pub crop: Crop,
    pub multiple: Option<usize>,
    pub feeds: &'a [Feed],
    pub gt_dir: Option<&'a Path>,
}

/// A frame read, cropped and padded: the model's inputs by name.
pub(super) struct Prepared {
    frame: Frame,
    placement: Placement,
    inputs: Vec<(&'static str, Tensor)>,
    /// The cropped sparse depth, for the preview.
    sparse: Option<Tensor>,
    gt: Option<Tensor>,
    intrinsics: Option<Intrinsics>,
}

/// Checks that a tensor read for a frame holds one frame.
fn one_frame(t: Tensor, k: &InputKind) -> std::result::Result<Tensor, String> {
    if t.shape.first() == Some(&1) {
        Ok(t)
    } else {
        Err(format!(
            "holds {} frames (shape {:?}); depthc complete reads one '{}' per file",
            t.shape.first().copied().unwrap_or(0),
            t.shape,
            k.name
        ))
    }
}

/// The reader stage: every model input of the frame through its kind, placed (cropped, padded);
/// the ground truth cropped alike.
pub(super) fn read_frame(
    frame: Frame,
    setup: &ReadSetup,
) -> std::result::Result<Prepared, Box<FrameReport>> {
    let fail = |f: &Frame, why: String| FrameReport::failed(f, why);
    let Some(depth_kind) = setup.feeds.iter().find_map(|f| match f {
        Feed::Frame(k) => Some(*k),
        _ => None,
    }) else {
        return Err(fail(&frame, "the model takes no depth frames".into()));
    };
    let raw = match depth_kind
        .read_file(&frame.path)
        .map_err(|e| reason(e, &frame.path))
        .and_then(|t| one_frame(t, depth_kind))
    {
        Ok(t) => t,
        Err(r) => return Err(fail(&frame, r)),
    };
    let (h, w) = (raw.shape[2], raw.shape[3]);
    let placement = match Placement::new(h, w, setup.crop, setup.multiple) {
        Ok(p) => p,
        Err(e) => return Err(fail(&frame, format!("--crop: {}", message(e)))),
    };
    // The cropped, unpadded depth is kept for the preview.
    let sparse = match frame.preview {
        None => None,
        Some(_) => match crop::crop(raw.clone(), &placement.window) {
            Ok(t) => Some(t),
            Err(e) => return Err(fail(&frame, format!("--crop: {}", message(e)))),
        },
    };
    let mut raw = Some(raw);
    let mut inputs = Vec::with_capacity(setup.feeds.len());
    let mut intrinsics = None;
    for feed in setup.feeds {
        let k = feed.kind();
        let t = match feed {
            Feed::Frame(_) => match raw.take() {
                Some(t) => k.place(t, &placement).map_err(|m| format!("padding: {m}")),
                None => Err(format!("'{}' is fed twice", k.name)),
            },
            Feed::Companion(_, dir) => read_companion(k, dir, &frame.path, &placement),
            Feed::Camera(_, cam) => {
                let placed = placement.intrinsics(*cam);
                intrinsics = Some(placed);
                Ok(placed.tensor())
            }
        };
        match t {
            Ok(t) => inputs.push((k.name, t)),
            Err(r) => return Err(fail(&frame, r)),
        }
    }
    let gt = match setup.gt_dir {
        None => None,
        Some(dir) => match read_gt(dir, &frame, setup.crop, placement.cropped()) {
            Ok(g) => Some(g),
            Err(r) => return Err(fail(&frame, r)),
        },
    };
    Ok(Prepared {
        frame,
        placement,
        inputs,
        sparse,
        gt,
        intrinsics,
    })
}

/// A companion input of the frame `path`: found in `dir` by stem, read by its kind, placed.
fn read_companion(
    k: &InputKind,
    dir: &Path,
    path: &Path,
    placement: &Placement,
) -> std::result::Result<Tensor, String> {
    let noun = match k.supply {
        Supply::Companion { noun, .. } => noun,
        _ => k.name,
    };
    let p = k.companion(dir, path)?;
    let t = k
        .read_file(&p)
        .map_err(|e| format!("{noun}: {e}"))
        .and_then(|t| one_frame(t, k).map_err(|m| format!("{noun} {}: {m}", p.display())))?;
    k.place(t, placement)
        .map_err(|m| format!("{noun} {} {m}", p.display()))
}

/// The ground truth of `frame` in `dir` (the same file name, or the stem with .png / .exr),
/// cropped; it must then have the depth's size `hw`.
fn read_gt(
    dir: &Path,
    frame: &Frame,
    crop: Crop,
    hw: (usize, usize),
) -> std::result::Result<Tensor, String> {
    let Some(p) = companion_path(dir, &frame.path, &["png", "exr"]) else {
        return Err(format!(
            "no ground truth {} (or {}.png) in {}",
            file_name(&frame.path),
            frame.stem,
            dir.display()
        ));
    };
    let g = depth::read_depth(&p)
        .and_then(|t| as_depth_map(t, "ground truth"))
        .map_err(|e| format!("ground truth: {e}"))?;
    let (g, _) = crop
        .apply(g)
        .map_err(|e| format!("ground truth {}: --crop: {}", p.display(), message(e)))?;
    if (g.shape[2], g.shape[3]) != hw {
        return Err(format!(
            "ground truth {} is {}x{} (HxW) after the crop, the depth {}x{}",
            p.display(),
            g.shape[2],
            g.shape[3],
            hw.0,
            hw.1
        ));
    }
    Ok(g)
}

/// Reshapes `[H, W]`, `[1, H, W]` or `[1, 1, H, W]` to `[1, 1, H, W]`.
pub fn as_depth_map(t: Tensor, what: &str) -> Result<Tensor> {
    let (h, w) = match t.shape.as_slice() {
        [h, w] | [1, h, w] | [1, 1, h, w] => (*h, *w),
        s => {
            return Err(Error::input(
                what,
                format!(
                    "expected one depth map ([1, 1, H, W], [1, H, W] or [H, W]), got shape {s:?}"
                ),
            ))
        }
    };
    Tensor::new(vec![1, 1, h, w], t.data)
}

/// A session's key: padded input height and width, and which of the two sessions of that size
/// (consecutive frames alternate, see [`GpuFrames`]).
pub(super) type SessionKey = (usize, usize, usize);

/// Sessions by padded input size, the most recently used last.
pub(super) struct Sessions {
    model: Arc<Model>,
    cache: Vec<(SessionKey, std::result::Result<Session, String>)>,
}

impl Sessions {
    pub fn new(model: &Arc<Model>) -> Sessions {
        Sessions {
            model: model.clone(),
            cache: Vec::new(),
        }
    }

    /// The session a frame was started on (still cached: at most one other frame starts before
    /// a started one finishes, and the cache holds more than two).
    fn started(&mut self, key: SessionKey) -> std::result::Result<&mut Session, String> {
        match self.cache.iter_mut().find(|(k, _)| *k == key) {
            Some((_, Ok(s))) => Ok(s),
            Some((_, Err(e))) => Err(e.clone()),
            None => Err(format!("no session for {}x{} (HxW)", key.0, key.1)),
        }
    }

    fn get(
        &mut self,
        shapes: &[(String, Vec<usize>)],
        key: SessionKey,
    ) -> std::result::Result<&mut Session, String> {
        let pos = match self.cache.iter().position(|(k, _)| *k == key) {
            Some(p) => p,
            None => {
                if self.cache.len() >= SESSION_CACHE {
                    let (_, _evicted) = self.cache.remove(0);
                }
                let s = Session::new(&self.model, shapes)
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

/// A frame the model has completed.
pub(super) struct Computed {
    frame: Frame,
    sparse: Option<Tensor>,
    gt: Option<Tensor>,
    pred: Tensor,
    /// The new normal map of `pred`, `[1, 3, H, W]` (`--normals`).
    normal_map: Option<Tensor>,
    gpu_s: f64,
    intrinsics: Option<Intrinsics>,
}

/// The GPU stage: run the model on the padded inputs, crop the output back to the crop's size;
/// with `normals` (`--normals`), run the normal-map model on that completed depth. Consecutive
/// frames alternate between two sessions of each size, so that frame i is uploaded and
/// submitted before frame i - 1 is read back (twice the activation memory of one session).
pub(super) struct GpuFrames<'a> {
    pub sessions: Sessions,
    pub normals: Option<Sessions>,
    pub output: &'a str,
    /// Frames started so far (their parity picks the session).
    started: usize,
}

impl<'a> GpuFrames<'a> {
    pub fn new(sessions: Sessions, normals: Option<Sessions>, output: &'a str) -> GpuFrames<'a> {
        GpuFrames {
            sessions,
            normals,
            output,
            started: 0,
        }
    }
}

/// A frame whose model run has been submitted, or its failure.
pub(super) enum StartedFrame {
    Running {
        frame: Frame,
        placement: Placement,
        sparse: Option<Tensor>,
        gt: Option<Tensor>,
        intrinsics: Option<Intrinsics>,
        key: SessionKey,
        t0: Instant,
    },
    Failed(Box<FrameReport>),
}

impl
    super::pipeline::GpuStage<
        std::result::Result<Prepared, Box<FrameReport>>,
        Computed,
        Box<FrameReport>,
    > for GpuFrames<'_>
{
    type Started = StartedFrame;

    fn start(&mut self, p: std::result::Result<Prepared, Box<FrameReport>>) -> StartedFrame {
        let Prepared {
            frame,
            placement,
            inputs,
            sparse,
            gt,
            intrinsics,
        } = match p {
            Ok(p) => p,
            Err(r) => return StartedFrame::Failed(r),
        };
        let shapes: Vec<(String, Vec<usize>)> = inputs
            .iter()
            .map(|(n, t)| (n.to_string(), t.shape.clone()))
            .collect();
        let t0 = Instant::now();
        let key = (placement.padded.0, placement.padded.1, self.started % 2);
        self.started += 1;
        let session = match self.sessions.get(&shapes, key) {
            Ok(s) => s,
            Err(e) => return StartedFrame::Failed(FrameReport::failed(&frame, e)),
        };
        let named: Vec<(&str, &Tensor)> = inputs.iter().map(|(n, t)| (*n, t)).collect();
        if let Err(e) = session.start_tensors(&named) {
            return StartedFrame::Failed(FrameReport::failed(
                &frame,
                format!("running the model: {e}"),
            ));
        }
        StartedFrame::Running {
            frame,
            placement,
            sparse,
            gt,
            intrinsics,
            key,
            t0,
        }
    }

    fn finish(&mut self, s: StartedFrame) -> std::result::Result<Computed, Box<FrameReport>> {
        let (frame, placement, sparse, gt, intrinsics, key, t0) = match s {
            StartedFrame::Failed(r) => return Err(r),
            StartedFrame::Running {
                frame,
                placement,
                sparse,
                gt,
                intrinsics,
                key,
                t0,
            } => (frame, placement, sparse, gt, intrinsics, key, t0),
        };
        let output = self.output;
        let outs = match self
            .sessions
            .started(key)
            .and_then(|s| s.finish().map_err(|e| e.to_string()))
        {
            Ok(o) => o,
            Err(e) => {
                return Err(FrameReport::failed(
                    &frame,
                    format!("running the model: {e}"),
                ))
            }
        };
        let Some((_, out)) = outs.into_iter().find(|(n, _)| n == output) else {
            return Err(FrameReport::failed(
                &frame,
                format!("the model produced no '{output}'"),
            ));
        };
        let (h, w) = placement.cropped();
        let pred = match crop::crop_top_left(out, h, w)
            .map_err(|e| Error::input(output, message(e)))
            .and_then(|t| as_depth_map(t, output))
        {
            Ok(t) => t,
            Err(e) => return Err(FrameReport::failed(&frame, format!("output: {e}"))),
        };
        let normal_map = match self
            .normals
            .as_mut()
            .map(|s| normal_map(s, &pred))
            .transpose()
        {
            Ok(n) => n,
            Err(e) => return Err(FrameReport::failed(&frame, format!("normal map: {e}"))),
        };
        Ok(Computed {
            frame,
            sparse,
            gt,
            pred,
            normal_map,
            gpu_s: t0.elapsed().as_secs_f64(),
            intrinsics,
        })
    }
}

/// The new normal map of the completed depth `pred` `[1, 1, H, W]`, on the device.
fn normal_map(sessions: &mut Sessions, pred: &Tensor) -> std::result::Result<Tensor, String> {
    let shapes = [(normals::INPUT.to_string(), pred.shape.clone())];
    let session = sessions.get(&shapes, (pred.shape[2], pred.shape[3], 0))?;
    let outs = session
        .run(&[(normals::INPUT, pred)])
        .map_err(|e| e.to_string())?;
    outs.into_iter()
        .find(|(n, _)| n == normals::OUTPUT)
        .map(|(_, t)| t)
        .ok_or_else(|| format!("no '{}' output", normals::OUTPUT))
}

/// The writer stage: every format and the preview, each through a `.partial` file and a rename;
/// then the metrics.
pub(super) fn write_frame(c: Computed, formats: &[OutputFormat]) -> Box<FrameReport> {
    let Computed {
        frame,
        sparse,
        gt,
        pred,
        normal_map,
        gpu_s,
        intrinsics,
    } = c;
    for (f, path) in formats.iter().zip(&frame.outputs) {
        if let Err(e) = f.encode(&pred).and_then(|b| write_output(path, &b)) {
            return FrameReport::failed(&frame, format!("writing {}: {e}", f.name()));
        }
    }
    if let (Some(path), Some(sparse)) = (&frame.preview, &sparse) {
        if let Err(e) =
            preview::preview_png(sparse, &pred, gt.as_ref()).and_then(|b| write_output(path, &b))
        {
            return FrameReport::failed(&frame, format!("writing the preview: {e}"));
        }
    }
    if let (Some(path), Some(n)) = (&frame.normals, &normal_map) {
        if let Err(e) = depth::encode_normal_map(n).and_then(|b| write_output(path, &b)) {
            return FrameReport::failed(&frame, format!("writing the normal map: {e}"));
        }
    }
    let mut r = FrameReport::new(&frame, Status::Done);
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
