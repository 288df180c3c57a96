//! Kernel-variant choice per device: the tuner's options, its on-disk cache and its record of
//! what it chose.
//!
//! Some ops (today `conv2d` and its gated forms) come in several implementations, "variants"
//! (register-tile shapes, later Winograd), whose speed depends on the device: on lavapipe the
//! best tile on a CPU with AVX-512 (32 vector registers) spills on one with AVX2 only (16),
//! and GPUs differ more. When a [`crate::Session`] is created, every node that offers
//! variants gets one, chosen in this order:
//! 1. [`TuneOptions::force_variant`], where the node offers it (tests force each in turn);
//! 2. [`TuneMode::Off`]: the op's default (its first variant), nothing timed;
//! 3. [`TuneMode::Cached`] (the default): the cache entry for (device, op shape class), else
//!    a short timing of each variant on a slice of the node's real shapes, stored in the cache;
//! 4. [`TuneMode::Force`]: always timed (once per class and process), the cache overwritten.
//!
//! The cache is a JSON file (default `$XDG_CACHE_HOME/depthc/tune.json`, else
//! `~/.cache/depthc/tune.json`; [`TUNE_CACHE_VAR`] moves it) keyed by adapter name, driver,
//! driver info and backend (and, for a CPU adapter such as lavapipe, the host CPU model and
//! `GALLIUM_OVERRIDE_CPU_CAPS`), then by the op's shape class, which includes a hash of the op
//! family's WGSL so that an entry never outlives the kernels it timed. A missing, unreadable
//! or corrupt cache is an empty one; a cache that cannot be written only costs the next
//! process the timing again.

use crate::error::{Error, Result};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The environment variable [`TuneOptions::from_env`] reads for [`TuneOptions::mode`]:
/// `off`, `cached` or `force`.
pub const TUNE_VAR: &str = "DEPTHC_TUNE";
/// The environment variable that moves the tuning cache file ([`TuneOptions::cache`]).
pub const TUNE_CACHE_VAR: &str = "DEPTHC_TUNE_CACHE";
/// The environment variable that forces one variant ([`TuneOptions::force_variant`]).
pub const TUNE_VARIANT_VAR: &str = "DEPTHC_TUNE_VARIANT";

/// Format tag of the cache file; a file with another one is ignored (and replaced).
const CACHE_FORMAT: &str = "depthc-tune-1";

/// When the tuner times variants.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TuneMode {
    /// Never: every op runs its default variant.
    Off,
    /// Use the cache; time what it lacks and store it.
    #[default]
    Cached,
    /// Time every class again (once per process) and overwrite the cache.
    Force,
}

impl std::str::FromStr for TuneMode {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<TuneMode, String> {
        match s.trim() {
            "off" => Ok(TuneMode::Off),
            "cached" | "" => Ok(TuneMode::Cached),
            "force" => Ok(TuneMode::Force),
            other => Err(format!("{TUNE_VAR}={other}: expected off, cached or force")),
        }
    }
}

impl TuneMode {
    /// The name [`TUNE_VAR`] takes.
    pub fn name(self) -> &'static str {
        match self {
            TuneMode::Off => "off",
            TuneMode::Cached => "cached",
            TuneMode::Force => "force",
        }
    }
}

/// How kernel variants are chosen (part of [`crate::device::ContextOptions`]).
#[derive(Clone, Debug, Default)]
pub struct TuneOptions {
    /// When to time ([`TUNE_VAR`]).
    pub mode: TuneMode,
    /// The cache file; `None`: the default location (see the module doc) or [`TUNE_CACHE_VAR`].
    pub cache: Option<PathBuf>,
    /// Run this variant wherever an op offers it, without timing ([`TUNE_VARIANT_VAR`]); other
    /// nodes follow `mode`.
    pub force_variant: Option<String>,
    /// Most time one session's creation spends timing ([`DEFAULT_BUDGET`] when `None`): the
    /// nodes left when it is spent run their default variants, untimed and not cached, so the
    /// next session goes on where this one stopped. Bounds the first frame's latency.
    pub budget: Option<std::time::Duration>,
}

/// [`TuneOptions::budget`] by default.
pub const DEFAULT_BUDGET: std::time::Duration = std::time::Duration::from_secs(20);

impl TuneOptions {
    /// [`TUNE_VAR`], [`TUNE_CACHE_VAR`] and [`TUNE_VARIANT_VAR`] from the environment.
    pub fn from_env() -> Result<TuneOptions> {
        let mode = match std::env::var(TUNE_VAR) {
            Ok(v) => v.parse::<TuneMode>().map_err(Error::Gpu)?,
            Err(_) => TuneMode::default(),
        };
        let nonempty = |var: &str| std::env::var(var).ok().filter(|v| !v.trim().is_empty());
        Ok(TuneOptions {
            mode,
            cache: nonempty(TUNE_CACHE_VAR).map(PathBuf::from),
            force_variant: nonempty(TUNE_VARIANT_VAR),
            budget: None,
        })
    }
}

/// The host CPU's model name and the instruction-set override Mesa honours
/// (`GALLIUM_OVERRIDE_CPU_CAPS`), for the cache key of a CPU adapter.
fn host_cpu() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_else(|| std::env::consts::ARCH.to_string());
    match std::env::var("GALLIUM_OVERRIDE_CPU_CAPS") {
        Ok(caps) if !caps.is_empty() => format!("{model} (caps {caps})"),
        _ => model,
    }
}

/// The default cache file: `$XDG_CACHE_HOME/depthc/tune.json`, else `$HOME/.cache/...`.
fn default_cache_path() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CACHE_HOME")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| {
            std::env::var_os("HOME")
                .filter(|v| !v.is_empty())
                .map(|h| PathBuf::from(h).join(".cache"))
        })?;
    Some(base.join("depthc").join("tune.json"))
}

/// One choice: the variant and what each variant took (ms per run of the timed slice).
#[derive(Clone, Debug, PartialEq)]
pub struct TuneEntry {
    /// The chosen variant.
    pub variant: String,
    /// Median time of each variant timed, by name (empty when not timed in this process and
    /// not recorded).
    pub ms: Vec<(String, f64)>,
}

/// The tuner of one [`crate::Context`]: options, device key, cache.
pub struct Tuner {
    options: TuneOptions,
    device_key: String,
    path: Option<PathBuf>,
    /// This device's entries, by shape class: the cache file's, plus this process's choices.
    entries: Mutex<BTreeMap<String, TuneEntry>>,
    /// Classes timed by this process (so [`TuneMode::Force`] times each once).
    timed: Mutex<BTreeSet<String>>,
    /// [`TuneOptions::force_variant`], switchable on a live context ([`Tuner::set_forced`]).
    forced: Mutex<Option<String>>,
}

impl Tuner {
    /// The tuner of the device `info` describes.
    pub(crate) fn for_adapter(
        options: &TuneOptions,
        info: &wgpu::AdapterInfo,
        storage: super::Storage,
    ) -> Tuner {
        let mut key = format!(
            "{} | {} | {} | {:?}",
            info.name, info.driver, info.driver_info, info.backend
        );
        // A CPU adapter (lavapipe) is as fast as the host CPU and the instruction set Mesa is
        // allowed to use, which its name does not say.
        if info.device_type == wgpu::DeviceType::Cpu {
            key.push_str(&format!(" | cpu {}", host_cpu()));
        }
        // f16 storage changes every kernel's memory traffic; f32 keeps its old key.
        if storage != super::Storage::F32 {
            key.push_str(&format!(" | storage {}", storage.name()));
        }
        Tuner::new(options, key)
    }

    fn new(options: &TuneOptions, device_key: String) -> Tuner {
        let path = options.cache.clone().or_else(default_cache_path);
        let entries = match (&path, options.mode) {
            (Some(p), TuneMode::Cached) => read_cache(p)
                .and_then(|mut devices| devices.remove(&device_key))
                .unwrap_or_default(),
            _ => BTreeMap::new(),
        };
        Tuner {
            options: options.clone(),
            device_key,
            path,
            entries: Mutex::new(entries),
            timed: Mutex::new(BTreeSet::new()),
            forced: Mutex::new(options.force_variant.clone()),
        }
    }

    /// When this tuner times.
    pub fn mode(&self) -> TuneMode {
        self.options.mode
    }

    /// Most time one session's creation spends timing.
    pub fn budget(&self) -> std::time::Duration {
        self.options.budget.unwrap_or(DEFAULT_BUDGET)
    }

    /// The variant forced everywhere it is offered, if any.
    pub fn forced(&self) -> Option<String> {
        locked(&self.forced).clone()
    }

    /// Forces `variant` (or nothing) for the sessions and model loads that follow, on this live
    /// context: the tests' variant sweeps load a model once and run each variant as a new session
    /// of it (reloading PENet's 528 MB per variant cost seconds each). A model loaded while some
    /// variant was forced holds the layouts every variant needs; one loaded without does not.
    #[doc(hidden)]
    pub fn set_forced(&self, variant: Option<&str>) {
        *locked(&self.forced) = variant.map(str::to_string);
    }

    /// The cache file, if there is a place for one.
    pub fn cache_path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// The device part of the cache key.
    pub fn device_key(&self) -> &str {
        &self.device_key
    }

    /// The stored choice for `class`, unless [`TuneMode::Force`] asks for a new timing that this
    /// process has not made yet.
    pub fn lookup(&self, class: &str) -> Option<TuneEntry> {
        if self.options.mode == TuneMode::Force && !locked(&self.timed).contains(class) {
            return None;
        }
        locked(&self.entries).get(class).cloned()
    }

    /// Every choice known for this device (cache file and this process), by class.
    pub fn entries(&self) -> BTreeMap<String, TuneEntry> {
        locked(&self.entries).clone()
    }

    /// Records a timed choice and writes it to the cache (merged with what other processes
    /// wrote meanwhile; a failed write is ignored: the cache is only an optimisation).
    pub fn record(&self, class: &str, entry: TuneEntry) {
        locked(&self.timed).insert(class.to_string());
        locked(&self.entries).insert(class.to_string(), entry.clone());
        if let Some(path) = &self.path {
            let mut devices = read_cache(path).unwrap_or_default();
            devices
                .entry(self.device_key.clone())
                .or_default()
                .insert(class.to_string(), entry);
            let _ = write_cache(path, &devices);
        }
    }
}

fn locked<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

type CacheFile = BTreeMap<String, BTreeMap<String, TuneEntry>>;

fn read_cache(path: &Path) -> Option<CacheFile> {
    let text = std::fs::read_to_string(path).ok()?;
    let v: serde_json::Value = serde_json::from_str(&text).ok()?;
    if v.get("format")?.as_str()? != CACHE_FORMAT {
        return None;
    }
    let mut out = CacheFile::new();
    for (device, classes) in v.get("devices")?.as_object()? {
        let mut m = BTreeMap::new();
        for (class, e) in classes.as_object()? {
            let Some(variant) = e.get("variant").and_then(|v| v.as_str()) else {
                continue;
            };
            let ms = e
                .get("ms")
                .and_then(|m| m.as_object())
                .map(|m| {
                    m.iter()
                        .filter_map(|(k, v)| Some((k.clone(), v.as_f64()?)))
                        .collect()
                })
                .unwrap_or_default();
            m.insert(
                class.clone(),
                TuneEntry {
                    variant: variant.to_string(),
                    ms,
                },
            );
        }
        out.insert(device.clone(), m);
    }
    Some(out)
}

fn write_cache(path: &Path, devices: &CacheFile) -> std::io::Result<()> {
    let devices: serde_json::Map<String, serde_json::Value> = devices
        .iter()
        .map(|(d, classes)| {
            let classes: serde_json::Map<String, serde_json::Value> = classes
                .iter()
                .map(|(c, e)| {
                    let ms: serde_json::Map<String, serde_json::Value> = e
                        .ms
                        .iter()
                        .map(|(k, v)| (k.clone(), serde_json::json!((v * 1000.0).round() / 1000.0)))
                        .collect();
                    (
                        c.clone(),
                        serde_json::json!({"variant": e.variant, "ms": ms}),
                    )
                })
                .collect();
            (d.clone(), serde_json::Value::Object(classes))
        })
        .collect();
    let text = serde_json::to_string_pretty(&serde_json::json!({
        "format": CACHE_FORMAT,
        "devices": devices,
    }))?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    // Written whole, then renamed: a reader never sees half a file.
    let tmp = path.with_extension(format!("json.{}.tmp", std::process::id()));
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, path)
}

/// A short stable hash (FNV-1a, 32 bits) of kernel source, for shape classes.
pub fn source_hash(s: &str) -> u32 {
    s.bytes().fold(0x811c_9dc5u32, |h, b| {
        (h ^ b as u32).wrapping_mul(0x0100_0193)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info() -> String {
        "test adapter | drv | 1.0 | Vulkan".into()
    }

    fn entry(v: &str) -> TuneEntry {
        TuneEntry {
            variant: v.into(),
            ms: vec![(v.into(), 1.5), ("other".into(), 2.25)],
        }
    }

    #[test]
    fn tune_cache_round_trips_and_modes_read_it_as_documented() {
        let dir = std::env::temp_dir().join(format!("depthc-tune-test-{}", std::process::id()));
        let path = dir.join("sub").join("tune.json");
        let opts = |mode| TuneOptions {
            mode,
            cache: Some(path.clone()),
            force_variant: None,
            budget: None,
        };
        let t = Tuner::new(&opts(TuneMode::Cached), info());
        assert_eq!(t.lookup("conv a"), None);
        t.record("conv a", entry("o8p8r2"));
        assert_eq!(t.lookup("conv a"), Some(entry("o8p8r2")));
        // A new process (tuner) reads it back.
        let t2 = Tuner::new(&opts(TuneMode::Cached), info());
        assert_eq!(t2.lookup("conv a"), Some(entry("o8p8r2")));
        // Another device does not see it.
        let other = "test adapter | drv | 2.0 | Vulkan".to_string();
        assert_eq!(
            Tuner::new(&opts(TuneMode::Cached), other).lookup("conv a"),
            None
        );
        // Force ignores the file until it has timed the class itself.
        let f = Tuner::new(&opts(TuneMode::Force), info());
        assert_eq!(f.lookup("conv a"), None);
        f.record("conv a", entry("o4p8r2"));
        assert_eq!(f.lookup("conv a").unwrap().variant, "o4p8r2");
        assert_eq!(
            Tuner::new(&opts(TuneMode::Cached), info())
                .lookup("conv a")
                .unwrap()
                .variant,
            "o4p8r2"
        );
        // Off reads nothing.
        assert_eq!(
            Tuner::new(&opts(TuneMode::Off), info()).lookup("conv a"),
            None
        );
        // A corrupt file is an empty cache, and is replaced by the next write.
        std::fs::write(&path, "{not json").unwrap();
        let c = Tuner::new(&opts(TuneMode::Cached), info());
        assert_eq!(c.lookup("conv a"), None);
        c.record("conv b", entry("o8p4r2"));
        assert_eq!(
            Tuner::new(&opts(TuneMode::Cached), info()).lookup("conv b"),
            Some(entry("o8p4r2"))
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn tune_mode_parses_the_documented_names_and_refuses_others() {
        for m in [TuneMode::Off, TuneMode::Cached, TuneMode::Force] {
            assert_eq!(m.name().parse::<TuneMode>(), Ok(m));
        }
        let e = "fast".parse::<TuneMode>().unwrap_err();
        assert!(
            e.contains("DEPTHC_TUNE=fast") && e.contains("off, cached or force"),
            "{e}"
        );
    }
}
