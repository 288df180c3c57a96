//! Python bindings: the module `depthc` (feature `python`; `pip install .` builds it with maturin
//! from `pyproject.toml`). Numpy arrays in and out; every engine error is raised as
//! `depthc.DepthcError` with the engine's message; the GIL is released while a model loads or
//! runs. `tests/python/test_bindings.py` is its test suite (run by `tests/integration/python_bindings.rs`).
//!
//! - `Model(path_or_builtin)`: [`crate::models::resolve`] on a device shared by the module;
//!   `model.run(**inputs)` plans one [`Session`] per distinct set of input shapes, keeps the last
//!   few, and runs from the arrays' memory ([`Session::run_into`]).
//! - `complete_folder(...)` / `eval(...)`: [`crate::batch`]'s `Job` → `Plan` → `Summary` and
//!   [`crate::batch::eval::evaluate`], the code `depthc complete` and `depthc eval` call; they
//!   return the `--json` document as a dict.

use crate::batch::{self, Options, Shard};
use crate::device::Context;
use crate::error::Error;
use crate::exec::{Input, Model, Session, Tensor, TensorDecl};
use crate::graph::Dim;
use crate::inputs::{self as kinds, Intrinsics};
use crate::io::crop::{crop_top_left, Crop};
use numpy::{PyArrayDyn, PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods};
use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

pyo3::create_exception!(
    depthc,
    DepthcError,
    PyRuntimeError,
    "An error of the depthc engine or of the arguments given to it; the message names the file, input, node, shape or limit at fault."
);

/// Sessions (one per distinct set of input shapes) a `Model` keeps, the most recently used last.
const SESSIONS_KEPT: usize = 4;

fn to_py(e: Error) -> PyErr {
    DepthcError::new_err(e.to_string())
}

/// An error of `complete_folder` / `eval`, its option named as the keyword (`formats`) rather
/// than the command's flag (`--format`).
fn option_err(e: Error) -> PyErr {
    const KEYWORDS: &[(&str, &str)] = &[
        ("--format", "formats"),
        ("--crop", "crop"),
        ("--shard", "shard"),
        ("--shard-count", "shard_count"),
        ("--intrinsics", "intrinsics"),
        ("--calib", "calib"),
        ("--rgb", "rgb"),
        ("--gt", "gt"),
        ("--model", "model"),
        ("--pred/--gt", "pred/gt"),
    ];
    match e {
        Error::Input { name, msg } => {
            let name = match KEYWORDS.iter().find(|(flag, _)| *flag == name) {
                Some((_, keyword)) => keyword.to_string(),
                None if name.starts_with("--input") => "companions".to_string(),
                None => name,
            };
            to_py(Error::Input { name, msg })
        }
        e => to_py(e),
    }
}

fn input_err(name: &str, msg: impl Into<String>) -> PyErr {
    to_py(Error::input(name, msg))
}

/// The device every model of the process runs on, created on first use (a failure is not kept:
/// the next call tries again).
fn context() -> Result<Arc<Context>, Error> {
    static CONTEXT: Mutex<Option<Arc<Context>>> = Mutex::new(None);
    let mut slot = CONTEXT.lock().unwrap_or_else(|p| p.into_inner());
    if let Some(c) = slot.as_ref() {
        return Ok(c.clone());
    }
    let c = Context::new()?;
    *slot = Some(c.clone());
    Ok(c)
}

/// A Python object through `json`: the `--json` documents as dicts.
fn json_to_py<'py>(py: Python<'py>, v: &impl serde::Serialize) -> PyResult<Bound<'py, PyAny>> {
    let text = serde_json::to_string(v).map_err(|e| DepthcError::new_err(e.to_string()))?;
    py.import("json")?.call_method1("loads", (text,))
}

fn dims<'py>(py: Python<'py>, shape: &[Dim]) -> PyResult<Bound<'py, PyList>> {
    let list = PyList::empty(py);
    for d in shape {
        match d {
            Dim::Fixed(n) => list.append(*n)?,
            Dim::Sym(s) => list.append(s)?,
        }
    }
    Ok(list)
}

/// `{"name", "shape", "dtype", "kind", "description"}` of a declared input or output; symbolic
/// dimensions (`N`, `H`, `W`) as strings.
fn decl_dict<'py>(py: Python<'py>, d: &TensorDecl) -> PyResult<Bound<'py, PyDict>> {
    let dict = PyDict::new(py);
    dict.set_item("name", &d.name)?;
    dict.set_item("shape", dims(py, &d.shape)?)?;
    dict.set_item("dtype", &d.dtype)?;
    dict.set_item("kind", d.kind.map(|k| k.name))?;
    dict.set_item("description", d.kind.map(|k| k.description))?;
    Ok(dict)
}

/// The values of one input, borrowed from a numpy array or converted from a Python value.
enum Values<'py> {
    F32(numpy::PyReadonlyArrayDyn<'py, f32>),
    U16(numpy::PyReadonlyArrayDyn<'py, u16>),
    /// A non-contiguous array, copied into C order.
    OwnedF32(Vec<f32>),
    OwnedU16(Vec<u16>),
    Cameras(Vec<Intrinsics>),
}

/// How `model.run` reads uint16 depth.
#[derive(Clone, Copy)]
enum U16Depth {
    /// KITTI: metres = value / 256.
    Kitti,
    /// ROS REP 118 `16UC1`: millimetres.
    Millimetres,
}

impl U16Depth {
    fn parse(s: &str) -> PyResult<U16Depth> {
        match s {
            "kitti" => Ok(U16Depth::Kitti),
            "mm" => Ok(U16Depth::Millimetres),
            other => Err(input_err(
                "depth_format",
                format!("'{other}' is not a uint16 depth format (known: 'kitti' = value / 256 m, 'mm' = millimetres)"),
            )),
        }
    }
}

struct Prepared<'py> {
    name: String,
    shape: Vec<usize>,
    values: Values<'py>,
}

/// The shape an array of `given` dimensions is run as for `decl`: as it is, or with leading 1s
/// when it has fewer dimensions than declared (`[H, W]` → `[1, 1, H, W]`).
fn run_shape(decl: &TensorDecl, given: &[usize]) -> PyResult<Vec<usize>> {
    let rank = decl.shape.len();
    if given.len() > rank {
        return Err(input_err(
            &decl.name,
            format!(
                "array of shape {given:?} has {} dimensions; the model declares {} ({})",
                given.len(),
                rank,
                decl.shape_string()
            ),
        ));
    }
    let mut shape = vec![1; rank - given.len()];
    shape.extend_from_slice(given);
    Ok(shape)
}

fn dtype_name(a: &Bound<'_, PyUntypedArray>) -> String {
    a.dtype()
        .str()
        .map(|s| s.to_string())
        .unwrap_or_else(|_| "?".into())
}

/// Reads one keyword input of `model.run`.
fn prepare<'py>(decl: &TensorDecl, value: &Bound<'py, PyAny>) -> PyResult<Prepared<'py>> {
    let name = decl.name.clone();
    if decl.kind.is_some_and(|k| k.name == kinds::INTRINSICS.name) {
        return prepare_intrinsics(decl, value);
    }
    let Ok(array) = value.cast::<PyUntypedArray>() else {
        let ty = value
            .get_type()
            .name()
            .map(|n| n.to_string())
            .unwrap_or_else(|_| "?".into());
        return Err(input_err(
            &name,
            format!("expected a numpy array {}, got {ty}", decl.shape_string()),
        ));
    };
    let shape = run_shape(decl, array.shape())?;
    if let Ok(a) = array.cast::<PyArrayDyn<f32>>() {
        let values = if a.is_c_contiguous() {
            Values::F32(a.readonly())
        } else {
            Values::OwnedF32(a.to_owned_array().iter().copied().collect())
        };
        return Ok(Prepared {
            name,
            shape,
            values,
        });
    }
    if let Ok(a) = array.cast::<PyArrayDyn<u16>>() {
        if shape.get(1) != Some(&1) {
            return Err(input_err(
                &name,
                format!(
                    "uint16 arrays are read as depth maps (one channel, depth_format='kitti' or 'mm'); this input is {shape:?}: give float32"
                ),
            ));
        }
        let values = if a.is_c_contiguous() {
            Values::U16(a.readonly())
        } else {
            Values::OwnedU16(a.to_owned_array().iter().copied().collect())
        };
        return Ok(Prepared {
            name,
            shape,
            values,
        });
    }
    Err(input_err(
        &name,
        format!(
            "dtype {} is not accepted: give float32 (the model's units{}) or uint16 depth (depth_format='kitti': metres = value / 256, 'mm': millimetres), e.g. array.astype(numpy.float32)",
            dtype_name(array),
            decl.kind.map(|k| format!(": {}", k.description)).unwrap_or_default()
        ),
    ))
}

/// Intrinsics: `(fx, fy, cx, cy)`, or an array / nested sequence of shape `[4]` or `[N, 4]`.
fn prepare_intrinsics<'py>(
    decl: &TensorDecl,
    value: &Bound<'py, PyAny>,
) -> PyResult<Prepared<'py>> {
    let name = &decl.name;
    let bad = |why: String| {
        input_err(
            name,
            format!("{why}: give (fx, fy, cx, cy) in pixels, or an array of shape [4] or [N, 4]"),
        )
    };
    let py = value.py();
    let array = py
        .import("numpy")?
        .call_method1("asarray", (value, "float64"))
        .map_err(|e| bad(format!("not numbers ({e})")))?;
    let array = array
        .cast_into::<PyArrayDyn<f64>>()
        .map_err(|e| bad(e.to_string()))?;
    let shape = array.shape().to_vec();
    let n = match shape.as_slice() {
        [4] => 1,
        [n, 4] => *n,
        s => return Err(bad(format!("shape {s:?}"))),
    };
    let values: Vec<f64> = array.to_owned_array().iter().copied().collect();
    let cameras = values
        .chunks(4)
        .map(|c| Intrinsics::new(c[0], c[1], c[2], c[3]).map_err(|m| input_err(name, m)))
        .collect::<PyResult<Vec<_>>>()?;
    Ok(Prepared {
        name: name.clone(),
        shape: vec![n, 4],
        values: Values::Cameras(cameras),
    })
}

type SessionKey = Vec<(String, Vec<usize>)>;

/// A model loaded on the module's device: `depthc.Model(path_or_builtin)`.
#[pyclass(name = "Model", module = "depthc", frozen)]
struct PyModel {
    model: Arc<Model>,
    sessions: Mutex<Vec<(SessionKey, Session)>>,
}

impl PyModel {
    /// `run` for a model with a spatial multiple the inputs' size is not a multiple of: as
    /// `depthc run` does, the inputs are copied, zero-padded at the bottom and right
    /// ([`kinds::place_named`]) and the outputs cropped back. uint16 depth is converted on the
    /// host (value / 256 or / 1000, as the GPU does).
    fn run_padded<'py>(
        &self,
        py: Python<'py>,
        prepared: &[Prepared<'py>],
        u16_depth: U16Depth,
        multiple: usize,
    ) -> PyResult<Bound<'py, PyDict>> {
        let scale = match u16_depth {
            U16Depth::Kitti => crate::io::depth::KITTI_DEPTH_SCALE,
            U16Depth::Millimetres => crate::io::depth::ROS16_SCALE,
        };
        let from_u16 = |v: &[u16]| v.iter().map(|&x| x as f32 / scale).collect::<Vec<f32>>();
        let mut host: kinds::NamedTensors = Vec::new();
        for p in prepared {
            let data = match &p.values {
                Values::F32(a) => a
                    .as_slice()
                    .map_err(|e| input_err(&p.name, e.to_string()))?
                    .to_vec(),
                Values::U16(a) => from_u16(
                    a.as_slice()
                        .map_err(|e| input_err(&p.name, e.to_string()))?,
                ),
                Values::OwnedF32(v) => v.clone(),
                Values::OwnedU16(v) => from_u16(v),
                Values::Cameras(k) => Intrinsics::to_tensor(k).data,
            };
            let t = Tensor::new(p.shape.clone(), data)
                .map_err(|e| input_err(&p.name, e.to_string()))?;
            host.push((p.name.clone(), t));
        }
        let (placed, placement) =
            kinds::place_named(host, Crop::None, Some(multiple)).map_err(to_py)?;
        let key: SessionKey = placed
            .iter()
            .map(|(n, t)| (n.clone(), t.shape.clone()))
            .collect();
        let inputs: Vec<(&str, Input)> = placed
            .iter()
            .map(|(n, t)| (n.as_str(), Input::F32(&t.data)))
            .collect();
        let outs = py
            .detach(|| self.run_prepared(key, &inputs))
            .map_err(to_py)?;
        let dict = PyDict::new(py);
        for (name, shape, values) in outs {
            let mut t = Tensor {
                shape,
                data: values,
            };
            if let Some(p) = placement.filter(|p| p.is_padded()) {
                if t.shape.len() == 4 && (t.shape[2], t.shape[3]) == p.padded {
                    let (h, w) = p.cropped();
                    t = crop_top_left(t, h, w).map_err(to_py)?;
                }
            }
            let array = numpy::PyArray1::from_vec(py, t.data).reshape(t.shape)?;
            dict.set_item(name, array)?;
        }
        Ok(dict)
    }

    /// Runs on prepared inputs; called without the GIL.
    fn run_prepared(
        &self,
        key: SessionKey,
        inputs: &[(&str, Input)],
    ) -> Result<Vec<(String, Vec<usize>, Vec<f32>)>, Error> {
        let mut cache = self.sessions.lock().unwrap_or_else(|p| p.into_inner());
        let pos = match cache.iter().position(|(k, _)| *k == key) {
            Some(p) => p,
            None => {
                let session = Session::new(&self.model, &key)?;
                if cache.len() >= SESSIONS_KEPT {
                    cache.remove(0);
                }
                cache.push((key, session));
                cache.len() - 1
            }
        };
        let entry = cache.remove(pos);
        cache.push(entry);
        let Some((_, session)) = cache.last_mut() else {
            return Err(Error::Gpu("session cache is empty".into()));
        };
        let mut outs: Vec<(String, Vec<usize>, Vec<f32>)> = session
            .outputs()
            .iter()
            .map(|o| (o.name.clone(), o.shape.clone(), vec![0f32; o.len()]))
            .collect();
        let mut slices: Vec<(&str, &mut [f32])> = outs
            .iter_mut()
            .map(|(n, _, v)| (n.as_str(), v.as_mut_slice()))
            .collect();
        session.run_into(inputs, &mut slices)?;
        Ok(outs)
    }
}

#[pymethods]
impl PyModel {
    /// Loads a model file (a path) or a built-in model (`ipbasic-gaussian-extrapolate`,
    /// `ipbasic-fast`, `ipbasic-multiscale`).
    #[new]
    fn new(py: Python<'_>, path_or_builtin: PathBuf) -> PyResult<PyModel> {
        let spec = path_or_builtin.to_string_lossy().into_owned();
        let model = py
            .detach(|| context().and_then(|ctx| crate::models::resolve(&ctx, &spec)))
            .map_err(to_py)?;
        Ok(PyModel {
            model,
            sessions: Mutex::new(Vec::new()),
        })
    }

    /// The graph inputs: a list of dicts with `name`, `shape` (symbols `N`, `H`, `W` as
    /// strings), `dtype`, `kind` (`sparse_depth`, `rgb`, `intrinsics` or None), `description`.
    #[getter]
    fn inputs<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        self.model
            .inputs()
            .iter()
            .map(|d| decl_dict(py, d))
            .collect()
    }

    /// The graph outputs, as `inputs`.
    #[getter]
    fn outputs<'py>(&self, py: Python<'py>) -> PyResult<Vec<Bound<'py, PyDict>>> {
        self.model
            .outputs()
            .iter()
            .map(|d| decl_dict(py, d))
            .collect()
    }

    /// Where the model came from: `built-in NAME` or the file's path.
    #[getter]
    fn source(&self) -> String {
        self.model.source().to_string()
    }

    /// The model's provenance document (a dict).
    #[getter]
    fn provenance<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, self.model.provenance())
    }

    /// Inputs' heights and widths must be multiples of this (None: any size).
    #[getter]
    fn spatial_multiple(&self) -> Option<usize> {
        self.model.spatial_multiple()
    }

    fn __repr__(&self) -> String {
        let names = |d: &[TensorDecl]| {
            d.iter()
                .map(|t| format!("{} {}", t.name, t.shape_string()))
                .collect::<Vec<_>>()
                .join(", ")
        };
        format!(
            "depthc.Model({}: {} -> {})",
            self.model.source(),
            names(self.model.inputs()),
            names(self.model.outputs())
        )
    }

    /// Runs the model: one keyword per graph input, numpy arrays in the model's layout
    /// (`[N, C, H, W]`; fewer leading dimensions are taken as 1, so a `[H, W]` depth map works).
    /// A model with a spatial multiple gets its inputs zero-padded at the bottom and right to it and
    /// its outputs cropped back (as `depthc run`; the padded inputs are copies).
    /// float32 values are the model's units (depth in metres, 0 = none; colour 0–1); uint16
    /// depth is read as `depth_format`: `'kitti'` (metres = value / 256, the default) or `'mm'`
    /// (ROS `16UC1` millimetres), converted on the GPU. `intrinsics=(fx, fy, cx, cy)` or an
    /// `[N, 4]` array. Returns every output as a float32 array by name.
    #[pyo3(signature = (*, depth_format = "kitti", **inputs))]
    fn run<'py>(
        &self,
        py: Python<'py>,
        depth_format: &str,
        inputs: Option<&Bound<'py, PyDict>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let u16_depth = U16Depth::parse(depth_format)?;
        let decls = self.model.inputs();
        let mut prepared: Vec<Prepared<'py>> = Vec::new();
        if let Some(given) = inputs {
            for (k, v) in given.iter() {
                let name: String = k.extract()?;
                let Some(decl) = decls.iter().find(|d| d.name == name) else {
                    return Err(input_err(
                        &name,
                        format!(
                            "not an input of {} (its inputs: {})",
                            self.model.source(),
                            decls
                                .iter()
                                .map(|d| d.name.as_str())
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    ));
                };
                prepared.push(prepare(decl, &v)?);
            }
        }
        for d in decls {
            if !prepared.iter().any(|p| p.name == d.name) {
                let what = d
                    .kind
                    .map(|k| format!(" ({})", k.description))
                    .unwrap_or_default();
                return Err(input_err(
                    &d.name,
                    format!(
                        "not given: {} needs it, shape {}{what}; pass {}=...",
                        self.model.source(),
                        d.shape_string(),
                        d.name
                    ),
                ));
            }
        }
        if let Some(m) = self.model.spatial_multiple() {
            let unaligned = prepared
                .iter()
                .any(|p| matches!(p.shape.as_slice(), [_, _, h, w] if h % m != 0 || w % m != 0));
            if unaligned {
                return self.run_padded(py, &prepared, u16_depth, m);
            }
        }
        let key: SessionKey = prepared
            .iter()
            .map(|p| (p.name.clone(), p.shape.clone()))
            .collect();
        let run_inputs: Vec<(&str, Input)> = prepared
            .iter()
            .map(|p| {
                let depth_u16 = |v| match u16_depth {
                    U16Depth::Kitti => Input::KittiDepth(v),
                    U16Depth::Millimetres => Input::Millimetres(v),
                };
                let input = match &p.values {
                    Values::F32(a) => Input::F32(
                        a.as_slice()
                            .map_err(|e| input_err(&p.name, e.to_string()))?,
                    ),
                    Values::U16(a) => depth_u16(
                        a.as_slice()
                            .map_err(|e| input_err(&p.name, e.to_string()))?,
                    ),
                    Values::OwnedF32(v) => Input::F32(v),
                    Values::OwnedU16(v) => depth_u16(v),
                    Values::Cameras(k) => Input::Intrinsics(k),
                };
                Ok((p.name.as_str(), input))
            })
            .collect::<PyResult<_>>()?;
        let outs = py
            .detach(|| self.run_prepared(key, &run_inputs))
            .map_err(to_py)?;
        let dict = PyDict::new(py);
        for (name, shape, values) in outs {
            let array = numpy::PyArray1::from_vec(py, values).reshape(shape)?;
            dict.set_item(name, array)?;
        }
        Ok(dict)
    }
}

/// A model argument: a name or path, or a loaded `Model`.
#[derive(FromPyObject)]
enum ModelArg {
    Loaded(Py<PyModel>),
    Spec(PathBuf),
}

/// One path or several.
#[derive(FromPyObject)]
enum Paths {
    One(PathBuf),
    Many(Vec<PathBuf>),
}

/// `fx,fy,cx,cy` as a string (as `--intrinsics`) or four numbers.
#[derive(FromPyObject)]
enum IntrinsicsArg {
    Text(String),
    Numbers((f64, f64, f64, f64)),
}

/// `"K/N"` (as `--shard`) or `(K, N)`.
#[derive(FromPyObject)]
enum ShardArg {
    Text(String),
    Pair((usize, usize)),
}

fn path_str(p: &std::path::Path) -> String {
    p.to_string_lossy().into_owned()
}

/// A DepthcError whose `summary` attribute is the run's report.
fn failed_with<'py>(py: Python<'py>, e: Error, summary: Bound<'py, PyAny>) -> PyErr {
    let err = to_py(e);
    let _ = err.value(py).setattr("summary", summary);
    err
}

/// Completes a dataset as `depthc complete INPUTS -o OUTPUT ...` does (the same library code):
/// every sparse depth file of `inputs` (files, folders, patterns) into `output`, in `formats`
/// (`kitti`, `exr`, `ros16`, `ros32`). Returns the `--json` summary as a dict. A frame that
/// fails is reported in the summary; with `check=True` (the default) any failure then raises
/// DepthcError (as the command's exit status), the summary in its `summary` attribute.
/// Sharding: `shard="K/N"` or `(K, N)`; without it, as the command, from a Slurm job array or
/// a Kubernetes Indexed Job in the environment (`shard_count` for the latter).
#[pyfunction]
#[pyo3(signature = (inputs, output, *, model = None, rgb = None, companions = None, intrinsics = None, calib = None, crop = None, formats = None, preview = false, normals = false, gt = None, resume = false, shard = None, shard_count = None, prefetch = 3, check = true))]
#[allow(clippy::too_many_arguments)]
fn complete_folder<'py>(
    py: Python<'py>,
    inputs: Paths,
    output: PathBuf,
    model: Option<ModelArg>,
    rgb: Option<PathBuf>,
    companions: Option<std::collections::BTreeMap<String, PathBuf>>,
    intrinsics: Option<IntrinsicsArg>,
    calib: Option<PathBuf>,
    crop: Option<String>,
    formats: Option<Vec<String>>,
    preview: bool,
    normals: bool,
    gt: Option<PathBuf>,
    resume: bool,
    shard: Option<ShardArg>,
    shard_count: Option<usize>,
    prefetch: usize,
    check: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let formats = formats.unwrap_or_else(|| vec!["kitti".into()]);
    let formats = batch::parse_formats(&formats).map_err(option_err)?;
    let crop = Crop::parse(crop.as_deref()).map_err(option_err)?;
    let shard = shard.map(|s| match s {
        ShardArg::Text(t) => t,
        ShardArg::Pair((k, n)) => format!("{k}/{n}"),
    });
    let shard = Shard::resolve(shard.as_deref(), shard_count, |k| std::env::var(k).ok())
        .map_err(option_err)?;
    let intrinsics = match (intrinsics, calib) {
        (Some(_), Some(_)) => {
            return Err(input_err(
                "intrinsics",
                "give intrinsics or calib, not both",
            ))
        }
        (Some(IntrinsicsArg::Text(s)), None) => Some(Intrinsics::parse(&s).map_err(option_err)?),
        (Some(IntrinsicsArg::Numbers((fx, fy, cx, cy))), None) => {
            Some(Intrinsics::new(fx, fy, cx, cy).map_err(|m| input_err("intrinsics", m))?)
        }
        (None, Some(c)) => Some(Intrinsics::from_kitti_calib(&c).map_err(option_err)?),
        (None, None) => None,
    };
    let mut companion_dirs: Vec<(String, PathBuf)> = Vec::new();
    if let Some(d) = rgb {
        companion_dirs.push((kinds::RGB.name.to_string(), d));
    }
    companion_dirs.extend(companions.unwrap_or_default());
    let inputs = match inputs {
        Paths::One(p) => vec![path_str(&p)],
        Paths::Many(v) => v.iter().map(|p| path_str(p)).collect(),
    };
    let options = Options {
        inputs,
        output,
        formats,
        crop,
        companions: companion_dirs,
        intrinsics,
        gt,
        preview,
        normals,
        resume,
        shard,
        prefetch,
    };
    let loaded = match &model {
        Some(ModelArg::Loaded(m)) => Some(m.get().model.clone()),
        _ => None,
    };
    let spec = match &model {
        Some(ModelArg::Spec(p)) => path_str(p),
        _ => crate::models::DEFAULT_MODEL.to_string(),
    };
    let (summary, notes) = py
        .detach(|| -> Result<_, Error> {
            let job = batch::Job::new(options)?;
            let model = match loaded {
                Some(m) => m,
                None => crate::models::resolve(&context()?, &spec)?,
            };
            let plan = job.plan(&model)?;
            let notes = plan.notes.clone();
            Ok((plan.run(|_| {}), notes))
        })
        .map_err(option_err)?;
    let doc = json_to_py(py, &summary)?;
    doc.set_item("notes", notes)?;
    if check && summary.failed > 0 {
        let reasons: Vec<String> = summary
            .frames
            .iter()
            .filter_map(|f| f.error.as_ref().map(|r| format!("{}: {r}", f.name())))
            .collect();
        let e = Error::io(
            &summary.output_dir,
            format!(
                "{} of {} frames failed: {}",
                summary.failed,
                summary.inputs_in_shard,
                reasons.join("; ")
            ),
        );
        return Err(failed_with(py, e, doc));
    }
    Ok(doc)
}

/// Scores predictions against ground truth as `depthc eval --pred PRED --gt GT` does (the same
/// library code): folders (paired by name, or by sorted position) or two files; `crop="kitti"`;
/// `fill=False` is `--no-fill`, `edges=True` is `--edges` (the iBims-1 edge errors). Returns the
/// `--json` report as a dict; with `check=True` a pair that could not be scored raises
/// DepthcError, the report in its `summary` attribute.
#[pyfunction]
#[pyo3(signature = (pred, gt, *, crop = None, fill = true, edges = false, check = true))]
fn eval<'py>(
    py: Python<'py>,
    pred: PathBuf,
    gt: PathBuf,
    crop: Option<String>,
    fill: bool,
    edges: bool,
    check: bool,
) -> PyResult<Bound<'py, PyAny>> {
    let opts = batch::eval::EvalOptions {
        crop: Crop::parse(crop.as_deref()).map_err(option_err)?,
        fill,
        edges,
    };
    let report = py
        .detach(|| batch::eval::evaluate_with(&pred, &gt, &opts))
        .map_err(option_err)?;
    let doc = json_to_py(py, &report)?;
    if check {
        if let Err(e) = report.result() {
            return Err(failed_with(py, e, doc));
        }
    }
    Ok(doc)
}

/// A depth file as float32 metres `[H, W]`: KITTI uint16 PNG (value / 256) or float EXR, read by
/// the decoders `depthc complete` uses.
#[pyfunction]
fn read_depth<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyAny>> {
    let t = py
        .detach(|| crate::io::depth::read_depth(&path))
        .map_err(to_py)?;
    let (h, w) = match t.shape.as_slice() {
        [.., h, w] => (*h, *w),
        s => {
            return Err(to_py(Error::io(
                &path,
                format!("not a depth map: shape {s:?}"),
            )))
        }
    };
    Ok(numpy::PyArray1::from_vec(py, t.data)
        .reshape([h, w])?
        .into_any())
}

/// The module `depthc`.
#[pymodule]
fn depthc(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("DEFAULT_MODEL", crate::models::DEFAULT_MODEL)?;
    m.add(
        "BUILTIN_MODELS",
        crate::models::BUILTINS
            .iter()
            .map(|(n, _)| *n)
            .collect::<Vec<_>>(),
    )?;
    m.add("DepthcError", m.py().get_type::<DepthcError>())?;
    m.add_class::<PyModel>()?;
    m.add_function(wrap_pyfunction!(complete_folder, m)?)?;
    m.add_function(wrap_pyfunction!(eval, m)?)?;
    m.add_function(wrap_pyfunction!(read_depth, m)?)?;
    Ok(())
}
