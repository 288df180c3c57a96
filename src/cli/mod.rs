pub mod bench;
pub mod complete;
pub mod devices;
pub mod eval;
pub mod hf;
pub mod info;
pub mod project;
pub mod range_eval;
pub mod range_image;
pub mod run;
pub mod synth;

use depthc::{Error, Result};

/// `--storage f32|f16`: how the context stores tensors (`DEPTHC_STORAGE` when absent;
/// `depthc::device::storage`).
#[derive(clap::Args)]
pub struct StorageArg {
    /// Tensor storage on the device: f32, or f16 (needs shader-f16; kernels compute in f32;
    /// inputs beyond ±65504 are refused). Default: DEPTHC_STORAGE, else f32.
    #[arg(long, value_name = "f32|f16")]
    storage: Option<String>,
}

impl StorageArg {
    /// The device context, opened as the environment says, with this storage if given.
    pub fn context(&self) -> Result<std::sync::Arc<depthc::Context>> {
        let mut options = depthc::ContextOptions::from_env()?;
        if let Some(s) = &self.storage {
            options.storage = depthc::device::Storage::parse(s)?;
        }
        depthc::Context::with_options(&options)
    }
}

/// Parses `HxW` (e.g. `352x1216`).
pub fn parse_size(s: &str) -> Result<(usize, usize)> {
    let bad = || Error::input("--size", format!("'{s}' is not HxW (e.g. 352x1216)"));
    let (h, w) = s.split_once(['x', 'X']).ok_or_else(bad)?;
    let (h, w) = (
        h.trim().parse::<usize>().map_err(|_| bad())?,
        w.trim().parse::<usize>().map_err(|_| bad())?,
    );
    if h == 0 || w == 0 {
        return Err(bad());
    }
    Ok((h, w))
}

pub fn human_bytes(b: u64) -> String {
    match b {
        b if b >= 1 << 30 => format!("{:.2} GiB", b as f64 / (1u64 << 30) as f64),
        b if b >= 1 << 20 => format!("{:.1} MiB", b as f64 / (1u64 << 20) as f64),
        b if b >= 1 << 10 => format!("{:.1} KiB", b as f64 / 1024.0),
        b => format!("{b} B"),
    }
}
