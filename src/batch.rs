//! Completing a whole dataset (`depthc complete`): listing the inputs, splitting them into
//! shards, naming and encoding the outputs, resuming, and a three-stage pipeline (CPU readers →
//! the GPU on the calling thread → CPU writers).
//!
//! Contracts the command line documents and relies on:
//! - **Inputs** ([`list_inputs`]): files, folders (not entered recursively: only the files directly
//!   in them) and glob patterns whose file-name part holds `*` / `?` ([`glob_match`]). Depth files
//!   are KITTI uint16 PNG (metres = value / 256), float EXR (metres) and `.safetensors` (tensor
//!   `sparse_depth`, or the only F32 tensor). The list is sorted by file name (then path), so the
//!   order does not depend on how folders were spelled or listed. Outputs are named after the
//!   input's file stem, so two inputs with the same stem are refused before anything runs.
//! - **Shards** ([`Shard`]): frame `i` of the sorted list belongs to shard `i mod N`; shard indices
//!   are 0-based. Shards are disjoint and together cover every input, so they never write the
//!   same file.
//! - **Outputs** ([`OutputFormat`]): `kitti` → `OUT/STEM.png`, every other format in a folder of
//!   its own (`OUT/exr/STEM.exr`, `OUT/ros16/STEM.png`, `OUT/ros32/STEM.exr`) and previews in
//!   `OUT/preview/STEM.png`, so that `OUT/` itself holds only KITTI PNGs (what `depthc eval
//!   --pred OUT` reads). Every file is encoded in memory and written through
//!   [`write_atomic`](crate::io::tensors::write_atomic) (`NAME.partial`, then a rename).

use crate::error::{Error, Result};
use crate::exec::Tensor;
use crate::io::calib::CalibFile;
use crate::io::images::{self, KITTI_DEPTH_SCALE};
use crate::io::tensors;
use std::collections::BTreeMap;
use std::ffi::OsStr;
use std::io::Cursor;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{mpsc, Condvar, Mutex};

/// The name of the depth input of every depth-completion model (`weights-format/SPEC.md`).
pub const SPARSE_INPUT: &str = "sparse_depth";
/// The colour input (`[N, 3, H, W]`, 0–1) of guided models.
pub const RGB_INPUT: &str = "rgb";
/// The camera input (`[N, 4]`: fx, fy, cx, cy in pixels of the input) of models that need it.
pub const INTRINSICS_INPUT: &str = "intrinsics";
/// The completed-depth output.
pub const DEPTH_OUTPUT: &str = "depth";

/// File extensions read as depth inputs (lower case).
pub const INPUT_EXTENSIONS: &[&str] = &["png", "exr", "safetensors"];

fn extension_lower(p: &Path) -> Option<String> {
    p.extension()
        .and_then(OsStr::to_str)
        .map(str::to_ascii_lowercase)
}

/// Whether `p` has one of the [`INPUT_EXTENSIONS`].
pub fn is_depth_input(p: &Path) -> bool {
    extension_lower(p).is_some_and(|e| INPUT_EXTENSIONS.contains(&e.as_str()))
}

/// A minimal glob match of one file name: `*` matches any run of characters (also none), `?`
/// exactly one; every other character matches itself. No character classes, no escapes.
pub fn glob_match(pattern: &str, name: &str) -> bool {
    let (p, n): (Vec<char>, Vec<char>) = (pattern.chars().collect(), name.chars().collect());
    let (mut pi, mut ni) = (0, 0);
    // Where the last `*` was, and the name position it currently swallows up to.
    let mut star: Option<(usize, usize)> = None;
    while ni < n.len() {
        if pi < p.len() && (p[pi] == '?' || p[pi] == n[ni]) {
            pi += 1;
            ni += 1;
        } else if pi < p.len() && p[pi] == '*' {
            star = Some((pi, ni));
            pi += 1;
        } else if let Some((sp, sn)) = star {
            pi = sp + 1;
            ni = sn + 1;
            star = Some((sp, sn + 1));
        } else {
            return false;
        }
    }
    p[pi..].iter().all(|&c| c == '*')
}

fn has_glob(s: &str) -> bool {
    s.contains(['*', '?'])
}

fn list_dir(dir: &Path, keep: impl Fn(&Path) -> bool) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))? {
        let p = entry.map_err(|e| Error::io(dir, e))?.path();
        if p.is_file() && keep(&p) {
            out.push(p);
        }
    }
    Ok(out)
}

/// Expands input specifications (files, folders, glob patterns on the file-name part) into the
/// sorted, de-duplicated list of depth files. Folders and patterns keep only files with a depth
/// extension; a file named explicitly must have one. A folder or pattern that yields nothing, or
/// a missing file, is an error naming it.
pub fn list_inputs<S: AsRef<str>>(specs: &[S]) -> Result<Vec<PathBuf>> {
    let mut all = Vec::new();
    for spec in specs {
        let spec = spec.as_ref();
        let path = Path::new(spec);
        let found = if path.is_dir() {
            let f = list_dir(path, is_depth_input)?;
            if f.is_empty() {
                return Err(Error::io(
                    path,
                    format!(
                        "no depth files (.{}) in this folder (sub-folders are not searched)",
                        INPUT_EXTENSIONS.join(", .")
                    ),
                ));
            }
            f
        } else if path.is_file() {
            if !is_depth_input(path) {
                return Err(Error::io(
                    path,
                    format!(
                        "not a depth input (expected .{})",
                        INPUT_EXTENSIONS.join(", .")
                    ),
                ));
            }
            vec![path.to_path_buf()]
        } else {
            let name = path.file_name().and_then(OsStr::to_str).unwrap_or("");
            if !has_glob(name) {
                return Err(Error::io(path, "no such file or folder"));
            }
            let parent = path
                .parent()
                .filter(|p| !p.as_os_str().is_empty())
                .unwrap_or(Path::new("."));
            if has_glob(&parent.to_string_lossy()) {
                return Err(Error::io(
                    path,
                    "only the file-name part of a pattern may hold * or ?",
                ));
            }
            if !parent.is_dir() {
                return Err(Error::io(
                    parent,
                    "no such folder (in the pattern's folder part)",
                ));
            }
            let f = list_dir(parent, |p| {
                is_depth_input(p)
                    && p.file_name()
                        .and_then(OsStr::to_str)
                        .is_some_and(|n| glob_match(name, n))
            })?;
            if f.is_empty() {
                return Err(Error::io(path, "the pattern matches no depth file"));
            }
            f
        };
        all.extend(found);
    }
    all.sort_by(|a, b| a.file_name().cmp(&b.file_name()).then_with(|| a.cmp(b)));
    all.dedup();
    Ok(all)
}

/// The file stem outputs are named after.
pub fn stem(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Refuses two inputs with the same stem: their outputs would overwrite each other.
pub fn check_unique_stems(inputs: &[PathBuf]) -> Result<()> {
    let mut seen: BTreeMap<String, &PathBuf> = BTreeMap::new();
    for p in inputs {
        if let Some(first) = seen.insert(stem(p), p) {
            return Err(Error::io(
                p,
                format!(
                    "has the same file stem as {}: both would write the same outputs",
                    first.display()
                ),
            ));
        }
    }
    Ok(())
}

/// Where a shard assignment came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ShardSource {
    /// No sharding: one shard holds everything.
    None,
    /// `--shard K/N`.
    Explicit,
    /// A Slurm job array (`SLURM_ARRAY_TASK_ID` etc.).
    Slurm,
    /// A Kubernetes Indexed Job (`JOB_COMPLETION_INDEX` and an explicit count).
    Kubernetes,
}

/// One of `count` disjoint parts of the sorted inputs: frame `i` belongs to shard `i % count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Shard {
    /// 0-based.
    pub index: usize,
    pub count: usize,
    pub source: ShardSource,
}

impl Shard {
    /// Everything in one shard.
    pub const ALL: Shard = Shard {
        index: 0,
        count: 1,
        source: ShardSource::None,
    };

    pub fn new(index: usize, count: usize, source: ShardSource) -> Result<Shard> {
        if count == 0 {
            return Err(Error::input("shard", "the shard count must be at least 1"));
        }
        if index >= count {
            return Err(Error::input(
                "shard",
                format!(
                    "index {index} is out of range for {count} shards (indices are 0-based: 0..{})",
                    count - 1
                ),
            ));
        }
        Ok(Shard {
            index,
            count,
            source,
        })
    }

    /// Parses `K/N` (0-based `K < N`).
    pub fn parse(s: &str) -> Result<Shard> {
        let bad = || {
            Error::input(
                "--shard",
                format!("'{s}' is not K/N (0-based shard K of N, e.g. 0/4)"),
            )
        };
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let (k, n) = (
            k.trim().parse::<usize>().map_err(|_| bad())?,
            n.trim().parse::<usize>().map_err(|_| bad())?,
        );
        Shard::new(k, n, ShardSource::Explicit).map_err(|e| Error::input("--shard", e.to_string()))
    }

    /// The shard to process: `explicit` (`--shard`) if given, else a Slurm job array, else a
    /// Kubernetes Indexed Job (whose count is not in the environment: `count` from
    /// `--shard-count`), else [`Shard::ALL`]. `env` looks up environment variables.
    ///
    /// Slurm: index = (`SLURM_ARRAY_TASK_ID` − `SLURM_ARRAY_TASK_MIN`) / `SLURM_ARRAY_TASK_STEP`
    /// (MIN defaults to 0, STEP to 1), count = `SLURM_ARRAY_TASK_COUNT`. An array whose ids are not
    /// such a regular range (e.g. `--array=1,4,9`) is refused: pass `--shard` then.
    pub fn resolve(
        explicit: Option<&str>,
        count: Option<usize>,
        env: impl Fn(&str) -> Option<String>,
    ) -> Result<Shard> {
        if let Some(s) = explicit {
            if count.is_some() {
                return Err(Error::input("--shard-count", "give either --shard K/N or --shard-count N (with JOB_COMPLETION_INDEX), not both"));
            }
            return Shard::parse(s);
        }
        let num = |var: &str| -> Result<Option<i64>> {
            match env(var) {
                None => Ok(None),
                Some(v) if v.trim().is_empty() => Ok(None),
                Some(v) => v
                    .trim()
                    .parse::<i64>()
                    .map(Some)
                    .map_err(|_| Error::input(var, format!("'{v}' is not an integer"))),
            }
        };
        if let Some(id) = num("SLURM_ARRAY_TASK_ID")? {
            let total = num("SLURM_ARRAY_TASK_COUNT")?.ok_or_else(|| {
                Error::input(
                    "SLURM_ARRAY_TASK_COUNT",
                    "not set, but SLURM_ARRAY_TASK_ID is; pass --shard K/N",
                )
            })?;
            let min = num("SLURM_ARRAY_TASK_MIN")?.unwrap_or(0);
            let step = num("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1).max(1);
            let off = id - min;
            let irregular = || {
                Error::input("SLURM_ARRAY_TASK_ID", format!("task {id} of an array with min {min}, step {step}, {total} tasks is not a regular range; pass --shard K/N"))
            };
            if off < 0 || off % step != 0 || total < 1 || off / step >= total {
                return Err(irregular());
            }
            if let Some(c) = count {
                if c as i64 != total {
                    return Err(Error::input(
                        "--shard-count",
                        format!("{c} disagrees with SLURM_ARRAY_TASK_COUNT={total}"),
                    ));
                }
            }
            return Shard::new((off / step) as usize, total as usize, ShardSource::Slurm);
        }
        if let Some(i) = num("JOB_COMPLETION_INDEX")? {
            let n = count.ok_or_else(|| Error::input("JOB_COMPLETION_INDEX", format!("is {i} (a Kubernetes Indexed Job): give the Job's completions as --shard-count N")))?;
            if i < 0 {
                return Err(Error::input(
                    "JOB_COMPLETION_INDEX",
                    format!("{i} is negative"),
                ));
            }
            return Shard::new(i as usize, n, ShardSource::Kubernetes)
                .map_err(|e| Error::input("JOB_COMPLETION_INDEX", e.to_string()));
        }
        match count {
            Some(_) => Err(Error::input("--shard-count", "needs JOB_COMPLETION_INDEX in the environment (a Kubernetes Indexed Job); otherwise use --shard K/N")),
            None => Ok(Shard::ALL),
        }
    }

    /// Whether frame `i` of the sorted list belongs to this shard.
    pub fn contains(&self, i: usize) -> bool {
        i % self.count == self.index
    }

    /// The `(index in the full list, item)` pairs of this shard.
    pub fn select<T>(&self, items: Vec<T>) -> Vec<(usize, T)> {
        items
            .into_iter()
            .enumerate()
            .filter(|(i, _)| self.contains(*i))
            .collect()
    }
}

/// An output encoding of the completed depth.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum OutputFormat {
    /// KITTI uint16 PNG: round(m · 256), clamped to 65535; 0 = no depth.
    Kitti,
    /// Single-channel float EXR (channel `Z`), metres, the model's values unchanged.
    Exr,
    /// ROS REP 118 `16UC1`: uint16 PNG in millimetres; 0 = invalid (also for depths over 65.535 m).
    Ros16,
    /// ROS REP 118 `32FC1`: float EXR in metres; NaN = invalid (no depth).
    Ros32,
}

impl OutputFormat {
    pub const ALL: [OutputFormat; 4] = [
        OutputFormat::Kitti,
        OutputFormat::Exr,
        OutputFormat::Ros16,
        OutputFormat::Ros32,
    ];

    pub fn name(self) -> &'static str {
        match self {
            OutputFormat::Kitti => "kitti",
            OutputFormat::Exr => "exr",
            OutputFormat::Ros16 => "ros16",
            OutputFormat::Ros32 => "ros32",
        }
    }

    pub fn parse(s: &str) -> Result<OutputFormat> {
        let s = s.trim().to_ascii_lowercase();
        OutputFormat::ALL
            .into_iter()
            .find(|f| f.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = OutputFormat::ALL.iter().map(|f| f.name()).collect();
                Error::input(
                    "--format",
                    format!("unknown format '{s}' (known: {})", names.join(", ")),
                )
            })
    }

    /// Parses a list (each item may itself be comma-separated); duplicates are dropped, the
    /// first-given order kept. Empty → `[Kitti]`.
    pub fn parse_list<S: AsRef<str>>(items: &[S]) -> Result<Vec<OutputFormat>> {
        let mut out = Vec::new();
        for part in items.iter().flat_map(|s| {
            s.as_ref()
                .split(',')
                .map(str::to_string)
                .collect::<Vec<_>>()
        }) {
            if part.trim().is_empty() {
                continue;
            }
            let f = OutputFormat::parse(&part)?;
            if !out.contains(&f) {
                out.push(f);
            }
        }
        if out.is_empty() {
            out.push(OutputFormat::Kitti);
        }
        Ok(out)
    }

    /// The output path for the frame `stem` under `out_dir`.
    pub fn path(self, out_dir: &Path, stem: &str) -> PathBuf {
        match self {
            OutputFormat::Kitti => out_dir.join(format!("{stem}.png")),
            OutputFormat::Exr => out_dir.join("exr").join(format!("{stem}.exr")),
            OutputFormat::Ros16 => out_dir.join("ros16").join(format!("{stem}.png")),
            OutputFormat::Ros32 => out_dir.join("ros32").join(format!("{stem}.exr")),
        }
    }

    /// Encodes a `[1, 1, H, W]` depth map (metres) as the file's bytes.
    pub fn encode(self, depth: &Tensor) -> Result<Vec<u8>> {
        let (h, w) = single_map(depth, self.name())?;
        let valid = |m: f32| m > 0.0 && m.is_finite();
        match self {
            OutputFormat::Kitti => {
                let raw = depth
                    .data
                    .iter()
                    .map(|&m| {
                        if valid(m) {
                            (m * KITTI_DEPTH_SCALE).round().clamp(0.0, 65535.0) as u16
                        } else {
                            0
                        }
                    })
                    .collect();
                png_u16(w, h, raw)
            }
            OutputFormat::Ros16 => {
                let raw = depth
                    .data
                    .iter()
                    .map(|&m| {
                        let mm = (m as f64 * 1000.0).round();
                        if valid(m) && mm <= 65535.0 {
                            mm as u16
                        } else {
                            0
                        }
                    })
                    .collect();
                png_u16(w, h, raw)
            }
            OutputFormat::Exr => exr_f32(w, h, depth.data.clone()),
            OutputFormat::Ros32 => exr_f32(
                w,
                h,
                depth
                    .data
                    .iter()
                    .map(|&m| if valid(m) { m } else { f32::NAN })
                    .collect(),
            ),
        }
    }
}

fn single_map(t: &Tensor, what: &str) -> Result<(usize, usize)> {
    match t.shape.as_slice() {
        [1, 1, h, w] => Ok((*h, *w)),
        s => Err(Error::input(
            what,
            format!("can only encode one depth map [1, 1, H, W], got {s:?}"),
        )),
    }
}

fn png_u16(w: usize, h: usize, raw: Vec<u16>) -> Result<Vec<u8>> {
    let img = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(w as u32, h as u32, raw)
        .ok_or_else(|| Error::input("png", "image buffer size mismatch"))?;
    let mut bytes = Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png)
        .map_err(|e| Error::input("png", format!("cannot encode PNG: {e}")))?;
    Ok(bytes.into_inner())
}

fn exr_f32(w: usize, h: usize, data: Vec<f32>) -> Result<Vec<u8>> {
    use exr::prelude::{
        AnyChannel, AnyChannels, Encoding, FlatSamples, Image, Layer, LayerAttributes,
        WritableImage,
    };
    let channel = AnyChannel::new("Z", FlatSamples::F32(data));
    let layer = Layer::new(
        (w, h),
        LayerAttributes::named("depth"),
        Encoding::FAST_LOSSLESS,
        AnyChannels::sort(std::iter::once(channel).collect()),
    );
    let mut bytes = Cursor::new(Vec::new());
    Image::from_layer(layer)
        .write()
        .to_buffered(&mut bytes)
        .map_err(|e| Error::input("exr", format!("cannot encode EXR: {e}")))?;
    Ok(bytes.into_inner())
}

/// The path of the preview of frame `stem`.
pub fn preview_path(out_dir: &Path, stem: &str) -> PathBuf {
    out_dir.join("preview").join(format!("{stem}.png"))
}

/// Every file written for frame `stem`: one per format, then the preview if asked for.
pub fn output_paths(
    out_dir: &Path,
    stem: &str,
    formats: &[OutputFormat],
    preview: bool,
) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = formats.iter().map(|f| f.path(out_dir, stem)).collect();
    if preview {
        v.push(preview_path(out_dir, stem));
    }
    v
}

/// The temporary name [`tensors::write_atomic`] writes `path` under before the rename.
pub fn partial_path(path: &Path) -> PathBuf {
    path.with_extension(format!(
        "{}.partial",
        path.extension().and_then(OsStr::to_str).unwrap_or("tmp")
    ))
}

/// Whether every one of `paths` exists as a file (outputs are renamed into place complete, so
/// existing means finished).
pub fn all_exist(paths: &[PathBuf]) -> bool {
    paths.iter().all(|p| p.is_file())
}

/// Removes the `.partial` leftovers of `paths` (from an interrupted run); returns how many.
pub fn remove_partials(paths: &[PathBuf]) -> usize {
    paths
        .iter()
        .map(|p| partial_path(p))
        .filter(|p| p.is_file() && std::fs::remove_file(p).is_ok())
        .count()
}

/// Writes `bytes` to `path` atomically ([`tensors::write_atomic`]).
pub fn write_output(path: &Path, bytes: &[u8]) -> Result<()> {
    tensors::write_atomic(path, bytes)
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

/// Checks a sparse depth map: every value finite and non-negative (0 = no measurement).
pub fn validate_depth(t: &Tensor) -> std::result::Result<(), String> {
    let w = t.shape.last().copied().unwrap_or(1).max(1);
    let at = |i: usize| format!("row {}, column {}", i / w, i % w);
    let bad: Vec<usize> = t
        .data
        .iter()
        .enumerate()
        .filter(|(_, v)| !v.is_finite())
        .map(|(i, _)| i)
        .collect();
    if let Some(&first) = bad.first() {
        return Err(format!("{} NaN or infinite depth value(s) (first at {}); depths are finite metres, 0 = no measurement", bad.len(), at(first)));
    }
    let neg: Vec<usize> = t
        .data
        .iter()
        .enumerate()
        .filter(|(_, &v)| v < 0.0)
        .map(|(i, _)| i)
        .collect();
    if let Some(&first) = neg.first() {
        return Err(format!("{} negative depth value(s) (first {} m at {}); depths are metres ≥ 0, 0 = no measurement", neg.len(), t.data[first], at(first)));
    }
    Ok(())
}

/// Reads a sparse depth input by extension — `.png` (KITTI uint16, metres = value / 256), `.exr`
/// (metres) or `.safetensors` (tensor [`SPARSE_INPUT`] or the only F32 one) — as `[1, 1, H, W]`,
/// and validates it ([`validate_depth`]).
pub fn read_sparse_depth(path: &Path) -> Result<Tensor> {
    let t = match extension_lower(path).as_deref() {
        Some("png") => images::read_depth_png(path, KITTI_DEPTH_SCALE)?,
        Some("exr") => images::read_exr(path)?,
        Some("safetensors") => tensors::read_tensor(path, SPARSE_INPUT)?,
        _ => {
            return Err(Error::io(
                path,
                format!(
                    "unsupported input type (use .{})",
                    INPUT_EXTENSIONS.join(", .")
                ),
            ))
        }
    };
    let t = as_depth_map(t, SPARSE_INPUT).map_err(|e| Error::io(path, e))?;
    validate_depth(&t).map_err(|m| Error::io(path, m))?;
    Ok(t)
}

/// The file beside-by-name of `input` in `dir`: the same file name, else the same stem with one
/// of `exts` (in order).
pub fn find_companion(dir: &Path, input: &Path, exts: &[&str]) -> Option<PathBuf> {
    if let Some(name) = input.file_name() {
        let p = dir.join(name);
        if p.is_file() && extension_lower(&p).is_some_and(|e| exts.contains(&e.as_str())) {
            return Some(p);
        }
    }
    let s = stem(input);
    exts.iter()
        .map(|e| dir.join(format!("{s}.{e}")))
        .find(|p| p.is_file())
}

/// A crop applied to every image of a frame (depth, colour, ground truth).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Crop {
    None,
    /// Bottom-centre 352 × 1216 (KITTI's `val_selection_cropped` convention); a frame that is
    /// already 352 × 1216 is left as it is.
    Kitti,
}

impl Crop {
    pub fn parse(s: Option<&str>) -> Result<Crop> {
        match s {
            None => Ok(Crop::None),
            Some("kitti") => Ok(Crop::Kitti),
            Some(other) => Err(Error::input(
                "--crop",
                format!("unknown crop '{other}' (known: kitti)"),
            )),
        }
    }

    pub fn name(self) -> Option<&'static str> {
        match self {
            Crop::None => None,
            Crop::Kitti => Some("kitti"),
        }
    }

    /// The `(top, left, height, width)` window of an `h × w` image.
    pub fn window(
        self,
        h: usize,
        w: usize,
    ) -> std::result::Result<(usize, usize, usize, usize), String> {
        match self {
            Crop::None => Ok((0, 0, h, w)),
            Crop::Kitti => {
                let (ch, cw) = (352, 1216);
                if h < ch || w < cw {
                    return Err(format!(
                        "{h}x{w} (HxW) is smaller than the KITTI crop 352x1216"
                    ));
                }
                Ok((h - ch, (w - cw) / 2, ch, cw))
            }
        }
    }

    /// Crops `[N, C, H, W]`; returns the crop (`t` itself when it already has the crop's size)
    /// and its `(top, left)` offset.
    pub fn apply(self, t: Tensor) -> std::result::Result<(Tensor, (usize, usize)), String> {
        let [h, w] = match t.shape.as_slice() {
            [_, _, h, w] => [*h, *w],
            s => return Err(format!("cannot crop shape {s:?}")),
        };
        let (top, left, ch, cw) = self.window(h, w)?;
        if (ch, cw) == (h, w) {
            return Ok((t, (0, 0)));
        }
        let c = images::crop_bottom_center(&t, ch, cw).map_err(|e| e.to_string())?;
        Ok((c, (top, left)))
    }
}

/// Pinhole intrinsics in pixels of an image: (fx, fy, cx, cy).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// Parses `fx,fy,cx,cy`.
    pub fn parse(s: &str) -> Result<Intrinsics> {
        let v: Vec<f64> = s
            .split(',')
            .map(|p| p.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| {
                Error::input(
                    "--intrinsics",
                    format!("'{s}' is not fx,fy,cx,cy (four numbers)"),
                )
            })?;
        match v.as_slice() {
            &[fx, fy, cx, cy] if v.iter().all(|x| x.is_finite()) && fx > 0.0 && fy > 0.0 => {
                Ok(Intrinsics { fx, fy, cx, cy })
            }
            _ => Err(Error::input(
                "--intrinsics",
                format!("'{s}' is not fx,fy,cx,cy (four finite numbers, fx and fy > 0)"),
            )),
        }
    }

    /// From a KITTI calibration file: camera 2's rectified projection, `P_rect_02` (raw-data
    /// `calib_cam_to_cam.txt`) or `P2` (object-benchmark calib): `fx = P[0][0]`, `fy = P[1][1]`,
    /// `cx = P[0][2]`, `cy = P[1][2]`.
    pub fn from_kitti_calib(path: &Path) -> Result<Intrinsics> {
        let f = CalibFile::read(path)?;
        let key = if f.has("P_rect_02") {
            "P_rect_02"
        } else {
            "P2"
        };
        let p = f.mat34(&[key]).map_err(|_| Error::io(path, "no camera-2 projection: neither P_rect_02 (calib_cam_to_cam.txt) nor P2 (object calib) is usable"))?;
        let k = Intrinsics {
            fx: p[0][0],
            fy: p[1][1],
            cx: p[0][2],
            cy: p[1][2],
        };
        if !(k.fx > 0.0 && k.fy > 0.0) {
            return Err(Error::io(
                path,
                format!("{key} has a non-positive focal length"),
            ));
        }
        Ok(k)
    }

    /// The intrinsics of a crop whose top-left corner is `(top, left)`: cx − left, cy − top.
    /// (Padding at the bottom and right changes nothing.)
    pub fn cropped(self, top: usize, left: usize) -> Intrinsics {
        Intrinsics {
            cx: self.cx - left as f64,
            cy: self.cy - top as f64,
            ..self
        }
    }

    /// The `[1, 4]` model input.
    pub fn tensor(self) -> Tensor {
        Tensor {
            shape: vec![1, 4],
            data: vec![
                self.fx as f32,
                self.fy as f32,
                self.cx as f32,
                self.cy as f32,
            ],
        }
    }
}

/// `n` rounded up to a multiple of `m`.
pub fn round_up(n: usize, m: usize) -> usize {
    n.div_ceil(m.max(1)) * m.max(1)
}

/// Zero-pads `[N, C, H, W]` at the bottom and right to `h × w` (at least its own size).
pub fn pad_bottom_right(t: &Tensor, h: usize, w: usize) -> Result<Tensor> {
    let [n, c, ih, iw] = match t.shape.as_slice() {
        [n, c, ih, iw] => [*n, *c, *ih, *iw],
        s => return Err(Error::input("image", format!("cannot pad shape {s:?}"))),
    };
    if ih > h || iw > w {
        return Err(Error::input(
            "image",
            format!("cannot pad {ih}x{iw} to the smaller {h}x{w}"),
        ));
    }
    let mut data = vec![0f32; n * c * h * w];
    for plane in 0..n * c {
        for y in 0..ih {
            let src = plane * ih * iw + y * iw;
            let dst = plane * h * w + y * w;
            data[dst..dst + iw].copy_from_slice(&t.data[src..src + iw]);
        }
    }
    Tensor::new(vec![n, c, h, w], data)
}

/// The top-left `h × w` of `[N, C, H, W]` (undoes [`pad_bottom_right`]; `t` itself when it has
/// that size).
pub fn crop_top_left(t: Tensor, h: usize, w: usize) -> Result<Tensor> {
    let [n, c, ih, iw] = match t.shape.as_slice() {
        [n, c, ih, iw] => [*n, *c, *ih, *iw],
        s => {
            return Err(Error::input(
                "output",
                format!("expected [N, C, H, W], got {s:?}"),
            ))
        }
    };
    if ih < h || iw < w {
        return Err(Error::input(
            "output",
            format!("{ih}x{iw} is smaller than the input {h}x{w}"),
        ));
    }
    if (ih, iw) == (h, w) {
        return Ok(t);
    }
    let mut data = Vec::with_capacity(n * c * h * w);
    for plane in 0..n * c {
        for y in 0..h {
            let row = plane * ih * iw + y * iw;
            data.extend_from_slice(&t.data[row..row + w]);
        }
    }
    Tensor::new(vec![n, c, h, w], data)
}

/// Sizes of the pipeline's stages.
#[derive(Clone, Copy, Debug)]
pub struct PipelineConfig {
    /// Reader threads.
    pub readers: usize,
    /// At most this many frames are read ahead of the one the GPU stage works on.
    pub ahead: usize,
    /// Writer threads.
    pub writers: usize,
}

/// Runs `jobs` through three stages: `read` on `readers` threads (at most `ahead` frames beyond
/// the one being computed), `compute` on the calling thread, in job order (the GPU stage), and
/// `write` on `writers` threads. `compute` returns `Ok` to hand a frame to the writers or `Err`
/// with its final outcome (a failed frame); every outcome — from `compute` or `write` — goes to
/// `done` on the calling thread, as soon as it is known (so not necessarily in job order).
pub fn pipeline<J, A, B, O>(
    jobs: Vec<J>,
    cfg: PipelineConfig,
    read: impl Fn(J) -> A + Sync,
    mut compute: impl FnMut(A) -> std::result::Result<B, O>,
    write: impl Fn(B) -> O + Sync,
    mut done: impl FnMut(O),
) where
    J: Send,
    A: Send,
    B: Send,
    O: Send,
{
    let n = jobs.len();
    let ahead = cfg.ahead.max(1);
    let jobs: Vec<Mutex<Option<J>>> = jobs.into_iter().map(|j| Mutex::new(Some(j))).collect();
    let next = AtomicUsize::new(0);
    // The index the compute stage waits for; readers stay below `wanted + ahead`.
    let wanted = (Mutex::new(0usize), Condvar::new());
    let (read_tx, read_rx) = mpsc::sync_channel::<(usize, A)>(ahead);
    let (write_tx, write_rx) = mpsc::sync_channel::<B>(cfg.writers.max(1));
    let write_rx = Mutex::new(write_rx);
    let (out_tx, out_rx) = mpsc::channel::<O>();
    std::thread::scope(|s| {
        for _ in 0..cfg.readers.max(1).min(n.max(1)) {
            let (read_tx, jobs, next, wanted, read) =
                (read_tx.clone(), &jobs, &next, &wanted, &read);
            s.spawn(move || loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= n {
                    break;
                }
                {
                    let mut w = wanted.0.lock().unwrap_or_else(|p| p.into_inner());
                    while i >= w.saturating_add(ahead) {
                        w = wanted.1.wait(w).unwrap_or_else(|p| p.into_inner());
                    }
                }
                let Some(job) = jobs[i].lock().unwrap_or_else(|p| p.into_inner()).take() else {
                    break;
                };
                if read_tx.send((i, read(job))).is_err() {
                    break;
                }
            });
        }
        drop(read_tx);
        for _ in 0..cfg.writers.max(1) {
            let (write_rx, out_tx, write) = (&write_rx, out_tx.clone(), &write);
            s.spawn(move || loop {
                let job = write_rx.lock().unwrap_or_else(|p| p.into_inner()).recv();
                match job {
                    Ok(b) => {
                        if out_tx.send(write(b)).is_err() {
                            break;
                        }
                    }
                    Err(_) => break,
                }
            });
        }
        drop(out_tx);
        let mut pending: BTreeMap<usize, A> = BTreeMap::new();
        let mut want = 0;
        while want < n {
            let a = match pending.remove(&want) {
                Some(a) => a,
                None => match read_rx.recv() {
                    Ok((i, a)) => {
                        pending.insert(i, a);
                        continue;
                    }
                    // Every reader is gone (one panicked): the scope re-raises the panic.
                    Err(_) => break,
                },
            };
            want += 1;
            *wanted.0.lock().unwrap_or_else(|p| p.into_inner()) = want;
            wanted.1.notify_all();
            match compute(a) {
                Ok(b) => {
                    if write_tx.send(b).is_err() {
                        break;
                    }
                }
                Err(o) => done(o),
            }
            while let Ok(o) = out_rx.try_recv() {
                done(o);
            }
        }
        // Release readers still waiting for their turn (only when the loop stopped early).
        *wanted.0.lock().unwrap_or_else(|p| p.into_inner()) = usize::MAX;
        wanted.1.notify_all();
        drop(read_rx);
        drop(write_tx);
        for o in out_rx.iter() {
            done(o);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    #[test]
    fn glob_match_star_and_question() {
        assert!(glob_match("*.png", "K1.png"));
        assert!(glob_match("K?.png", "K1.png"));
        assert!(!glob_match("K?.png", "K10.png"));
        assert!(glob_match("*", ""));
        assert!(glob_match("a*b*c", "aXXbYYc"));
        assert!(glob_match("a*b*c", "abc"));
        assert!(!glob_match("a*b*c", "acb"));
        assert!(glob_match("*0?.png", "frame_0003.png"));
        assert!(glob_match("**x", "x"));
        assert!(!glob_match("*.png", "K1.exr"));
        assert!(!glob_match("", "a"));
    }

    fn env(vars: &[(&str, &str)]) -> impl Fn(&str) -> Option<String> {
        let m: HashMap<String, String> = vars
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect();
        move |k| m.get(k).cloned()
    }

    #[test]
    fn shard_resolution_from_flags_and_environment() {
        assert_eq!(
            Shard::resolve(Some("1/3"), None, env(&[])).unwrap(),
            Shard {
                index: 1,
                count: 3,
                source: ShardSource::Explicit
            }
        );
        assert!(Shard::resolve(Some("3/3"), None, env(&[])).is_err());
        assert!(Shard::resolve(Some("x"), None, env(&[])).is_err());
        assert!(Shard::resolve(Some("0/0"), None, env(&[])).is_err());
        assert_eq!(Shard::resolve(None, None, env(&[])).unwrap(), Shard::ALL);
        // Slurm, ids 1..=3 (min 1).
        let s = Shard::resolve(
            None,
            None,
            env(&[
                ("SLURM_ARRAY_TASK_ID", "3"),
                ("SLURM_ARRAY_TASK_COUNT", "3"),
                ("SLURM_ARRAY_TASK_MIN", "1"),
            ]),
        )
        .unwrap();
        assert_eq!((s.index, s.count, s.source), (2, 3, ShardSource::Slurm));
        // Slurm with a step: --array=0-8:4 → ids 0, 4, 8.
        let s = Shard::resolve(
            None,
            None,
            env(&[
                ("SLURM_ARRAY_TASK_ID", "4"),
                ("SLURM_ARRAY_TASK_COUNT", "3"),
                ("SLURM_ARRAY_TASK_MIN", "0"),
                ("SLURM_ARRAY_TASK_STEP", "4"),
            ]),
        )
        .unwrap();
        assert_eq!((s.index, s.count), (1, 3));
        // Irregular list --array=1,4,9.
        assert!(Shard::resolve(
            None,
            None,
            env(&[
                ("SLURM_ARRAY_TASK_ID", "9"),
                ("SLURM_ARRAY_TASK_COUNT", "3"),
                ("SLURM_ARRAY_TASK_MIN", "1")
            ])
        )
        .is_err());
        assert!(Shard::resolve(None, None, env(&[("SLURM_ARRAY_TASK_ID", "0")])).is_err());
        // The explicit flag wins over the environment.
        assert_eq!(
            Shard::resolve(
                Some("0/2"),
                None,
                env(&[
                    ("SLURM_ARRAY_TASK_ID", "1"),
                    ("SLURM_ARRAY_TASK_COUNT", "2")
                ])
            )
            .unwrap()
            .index,
            0
        );
        // Kubernetes needs the count.
        let k = Shard::resolve(None, Some(4), env(&[("JOB_COMPLETION_INDEX", "3")])).unwrap();
        assert_eq!(
            (k.index, k.count, k.source),
            (3, 4, ShardSource::Kubernetes)
        );
        assert!(
            Shard::resolve(None, None, env(&[("JOB_COMPLETION_INDEX", "3")]))
                .unwrap_err()
                .to_string()
                .contains("--shard-count")
        );
        assert!(Shard::resolve(None, Some(4), env(&[("JOB_COMPLETION_INDEX", "4")])).is_err());
        assert!(Shard::resolve(None, Some(4), env(&[])).is_err());
        assert!(Shard::resolve(Some("0/2"), Some(2), env(&[])).is_err());
    }

    #[test]
    fn shards_partition_the_inputs() {
        let items: Vec<usize> = (0..10).collect();
        let mut seen = [0; 10];
        for k in 0..3 {
            for (i, v) in Shard::new(k, 3, ShardSource::Explicit)
                .unwrap()
                .select(items.clone())
            {
                assert_eq!(i, v);
                assert_eq!(i % 3, k);
                seen[i] += 1;
            }
        }
        assert!(seen.iter().all(|&c| c == 1));
    }

    #[test]
    fn formats_parse_and_name_their_files() {
        assert_eq!(
            OutputFormat::parse_list(&["kitti,ros16", "exr", "kitti"]).unwrap(),
            vec![OutputFormat::Kitti, OutputFormat::Ros16, OutputFormat::Exr]
        );
        assert_eq!(
            OutputFormat::parse_list::<&str>(&[]).unwrap(),
            vec![OutputFormat::Kitti]
        );
        assert!(OutputFormat::parse_list(&["png"])
            .unwrap_err()
            .to_string()
            .contains("known: kitti, exr, ros16, ros32"));
        let o = Path::new("out");
        let paths = output_paths(o, "K1", &OutputFormat::ALL, true);
        let want = [
            "out/K1.png",
            "out/exr/K1.exr",
            "out/ros16/K1.png",
            "out/ros32/K1.exr",
            "out/preview/K1.png",
        ];
        assert_eq!(paths, want.iter().map(PathBuf::from).collect::<Vec<_>>());
        assert_eq!(
            partial_path(Path::new("out/K1.png")),
            PathBuf::from("out/K1.png.partial")
        );
    }

    #[test]
    fn intrinsics_parse_crop_and_pad() {
        let k = Intrinsics::parse("721.5377, 721.5377,609.5593,172.854").unwrap();
        let c = k.cropped(23, 13);
        assert!((c.cx - 596.5593).abs() < 1e-9 && (c.cy - 149.854).abs() < 1e-9 && c.fx == k.fx);
        assert!(Intrinsics::parse("1,2,3").is_err());
        assert!(Intrinsics::parse("0,1,2,3").is_err());
        assert_eq!(Crop::Kitti.window(375, 1242).unwrap(), (23, 13, 352, 1216));
        assert!(Crop::Kitti.window(300, 1242).is_err());
        assert_eq!(round_up(37, 8), 40);
        assert_eq!(round_up(40, 8), 40);
        let t = Tensor::new(vec![1, 1, 2, 3], vec![1., 2., 3., 4., 5., 6.]).unwrap();
        let p = pad_bottom_right(&t, 4, 4).unwrap();
        assert_eq!(p.shape, vec![1, 1, 4, 4]);
        assert_eq!(&p.data[..8], &[1., 2., 3., 0., 4., 5., 6., 0.]);
        assert!(p.data[8..].iter().all(|&v| v == 0.0));
        assert_eq!(crop_top_left(p, 2, 3).unwrap(), t);
        assert!(pad_bottom_right(&t, 1, 3).is_err());
    }

    #[test]
    fn validate_depth_names_the_problem() {
        let t = |d: Vec<f32>| Tensor::new(vec![1, 1, 2, 2], d).unwrap();
        assert!(validate_depth(&t(vec![0., 1., 2., 3.])).is_ok());
        let e = validate_depth(&t(vec![0., f32::NAN, 2., f32::INFINITY])).unwrap_err();
        assert!(
            e.contains("2 NaN or infinite") && e.contains("row 0, column 1"),
            "{e}"
        );
        let e = validate_depth(&t(vec![0., 1., -2., 3.])).unwrap_err();
        assert!(
            e.contains("negative") && e.contains("row 1, column 0"),
            "{e}"
        );
    }

    #[test]
    fn encodings_round_trip() {
        let d = Tensor::new(vec![1, 1, 1, 5], vec![0.0, 1.5, 300.0, 70.0, f32::NAN]).unwrap();
        let png = OutputFormat::Kitti.encode(&d).unwrap();
        let img = image::load_from_memory(&png).unwrap().to_luma16();
        assert_eq!(img.into_raw(), vec![0, 384, 65535, 70 * 256, 0]);
        let png = OutputFormat::Ros16.encode(&d).unwrap();
        let img = image::load_from_memory(&png).unwrap().to_luma16();
        assert_eq!(img.into_raw(), vec![0, 1500, 0, 0, 0]);
    }

    #[test]
    fn pipeline_keeps_order_and_reports_everything() {
        let jobs: Vec<usize> = (0..50).collect();
        let mut computed = Vec::new();
        let mut outcomes = Vec::new();
        pipeline(
            jobs,
            PipelineConfig {
                readers: 3,
                ahead: 2,
                writers: 2,
            },
            |j| {
                std::thread::sleep(std::time::Duration::from_micros(
                    ((j * 7919) % 13) as u64 * 100,
                ));
                j
            },
            |a| {
                computed.push(a);
                if a % 10 == 3 {
                    Err(format!("fail {a}"))
                } else {
                    Ok(a)
                }
            },
            |b| format!("ok {b}"),
            |o| outcomes.push(o),
        );
        assert_eq!(computed, (0..50).collect::<Vec<_>>());
        assert_eq!(outcomes.len(), 50);
        assert_eq!(outcomes.iter().filter(|o| o.starts_with("fail")).count(), 5);
    }
}
