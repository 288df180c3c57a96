//! Tensors in safetensors files (f32), for `depthc run` inputs and outputs.

use crate::error::{Error, Result};
use crate::exec::Tensor;
use safetensors::{Dtype, SafeTensors};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Every F32 tensor in a safetensors file, by name, sorted by name.
pub fn read_safetensors(path: &Path) -> Result<Vec<(String, Tensor)>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| Error::io(path, format!("not a readable safetensors file ({e})")))?;
    let mut out = Vec::new();
    for (name, view) in st.tensors() {
        if view.dtype() != Dtype::F32 {
            continue;
        }
        let data = view
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        out.push((name, Tensor::new(view.shape().to_vec(), data)?));
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

/// One tensor of a safetensors file: `name`, or the only F32 tensor in it.
pub fn read_tensor(path: &Path, name: &str) -> Result<Tensor> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let st = SafeTensors::deserialize(&bytes)
        .map_err(|e| Error::io(path, format!("not a readable safetensors file ({e})")))?;
    let dtypes: Vec<(String, Dtype)> = st
        .tensors()
        .into_iter()
        .map(|(n, v)| (n, v.dtype()))
        .collect();
    let only = if dtypes.len() == 1 {
        dtypes.first()
    } else {
        None
    };
    if let Some((n, dt)) = dtypes.iter().find(|(n, _)| n == name).or(only) {
        if *dt != Dtype::F32 {
            return Err(Error::io(
                path,
                format!("tensor '{n}' is {dt:?}; depthc inputs are F32"),
            ));
        }
    }
    let all = read_safetensors(path)?;
    let names: Vec<String> = all.iter().map(|(n, _)| n.clone()).collect();
    if let Some(pos) = all.iter().position(|(n, _)| n == name) {
        return Ok(all
            .into_iter()
            .nth(pos)
            .map(|(_, t)| t)
            .unwrap_or_else(|| Tensor::zeros(vec![0])));
    }
    if all.len() == 1 {
        return Ok(all
            .into_iter()
            .next()
            .map(|(_, t)| t)
            .unwrap_or_else(|| Tensor::zeros(vec![0])));
    }
    Err(Error::io(
        path,
        format!("has no F32 tensor '{name}' (tensors: {})", names.join(", ")),
    ))
}

/// Writes named f32 tensors to a safetensors file, atomically (temporary file, then rename).
pub fn write_safetensors(
    path: &Path,
    tensors: &[(String, Tensor)],
    metadata: Option<HashMap<String, String>>,
) -> Result<()> {
    let views: Vec<(String, safetensors::tensor::TensorView)> = tensors
        .iter()
        .map(|(n, t)| {
            safetensors::tensor::TensorView::new(
                Dtype::F32,
                t.shape.clone(),
                bytemuck::cast_slice(&t.data),
            )
            .map(|v| (n.clone(), v))
            .map_err(|e| Error::io(path, format!("tensor '{n}': {e}")))
        })
        .collect::<Result<_>>()?;
    let bytes = safetensors::tensor::serialize(views, metadata).map_err(|e| Error::io(path, e))?;
    write_atomic(path, &bytes)
}

/// The temporary name [`write_atomic`] writes `path` under before the rename: `NAME.EXT.partial`.
pub fn partial_path(path: &Path) -> PathBuf {
    path.with_extension(format!(
        "{}.partial",
        path.extension().and_then(|e| e.to_str()).unwrap_or("tmp")
    ))
}

/// Writes `bytes` to [`partial_path`], then renames it into place, so an interrupted write
/// never leaves a truncated file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let tmp = partial_path(path);
    std::fs::write(&tmp, bytes).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}
