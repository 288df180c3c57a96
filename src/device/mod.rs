#![warn(missing_docs)]
//! GPU context: instance, adapter choice, device with the adapter's real limits, a pipeline
//! cache, and the one place where the device is polled.
//!
//! wgpu-core 30.0.2 races when two threads poll one device (gfx-rs/wgpu#9958), so every
//! submit-and-wait goes through [`Context::submit_and_wait`], which holds a mutex around the
//! submission and the whole `poll`: sessions of one context on several threads each wait for
//! their own work, one at a time, through that one poller. Nothing else in depthc polls.
//!
//! Failures become [`Error`] values, never wgpu's default panic: work runs inside error scopes
//! ([`Context::scoped`]: validation → [`Error::Gpu`], out of memory → [`Error::OutOfMemory`]);
//! an error outside any scope is kept and reported by the next scoped call or wait; a lost
//! device (its lost callback) makes every later call return [`Error::DeviceLost`], and a new
//! `Context` can be created. Buffers are created through [`Context::create_buffer`], which
//! refuses sizes over the device limits with [`Error::Limit`] before wgpu sees them.

pub mod ceiling;
mod pipelines;
pub mod storage;
pub mod tune;

pub use pipelines::{Kernel, PipelineCache};
pub use storage::Storage;
pub use tune::{TuneMode, TuneOptions, Tuner};

use crate::error::{Error, Result};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// How to install a software Vulkan device when there is none.
pub const INSTALL_HINT: &str =
    "install the Vulkan loader and a driver, e.g. `apt-get install libvulkan1 mesa-vulkan-drivers` \
     (lavapipe, software Vulkan)";

/// Default limit on how long one submission may take before it is reported as hung.
pub const DEFAULT_TIMEOUT: Duration = Duration::from_secs(600);

/// The environment variable [`ContextOptions::from_env`] reads for
/// [`ContextOptions::max_binding_bytes`].
pub const MAX_BINDING_BYTES_VAR: &str = "DEPTHC_MAX_BINDING_BYTES";

/// How a [`Context`] is opened. `Default` is the best adapter with its own limits;
/// [`ContextOptions::from_env`] is what [`Context::new`] uses.
#[derive(Clone, Debug, Default)]
pub struct ContextOptions {
    /// The adapter: an index, or a substring of its name (`DEPTHC_ADAPTER`); `None` picks the
    /// best (discrete > integrated > virtual > CPU).
    pub adapter: Option<String>,
    /// Forces the device's storage-binding limit (`max_storage_buffer_binding_size`) down to
    /// this many bytes (`DEPTHC_MAX_BINDING_BYTES`); never raises it. The device is created with
    /// the lower limit, so wgpu enforces it too: a small device can be tried on a large one.
    pub max_binding_bytes: Option<u64>,
    /// How long one submission may take before it is reported as hung ([`DEFAULT_TIMEOUT`]).
    pub timeout: Option<Duration>,
    /// Test hook: the buffer creation of this number (1 = the next one) through
    /// [`Context::create_buffer`] fails with [`Error::OutOfMemory`], as a real allocation failure
    /// would; later ones succeed.
    #[doc(hidden)]
    pub fail_buffer_creation: Option<usize>,
    /// Open the device without GPU timestamp queries even where the adapter has them (to use
    /// and test the wall-clock fallback of [`crate::Session::profile`]).
    pub no_timestamps: bool,
    /// How kernel variants are chosen ([`tune`]: `DEPTHC_TUNE`, `DEPTHC_TUNE_CACHE`,
    /// `DEPTHC_TUNE_VARIANT`).
    pub tune: TuneOptions,
    /// How tensors are stored ([`storage`]; `DEPTHC_STORAGE=f32|f16`): f16 needs the adapter's
    /// `shader-f16` and is refused without it.
    pub storage: Storage,
}

impl ContextOptions {
    /// `DEPTHC_ADAPTER`, `DEPTHC_MAX_BINDING_BYTES` (a byte count), `DEPTHC_STORAGE` (`f32` or
    /// `f16`) and the tuner's variables ([`TuneOptions::from_env`]) from the environment.
    pub fn from_env() -> Result<ContextOptions> {
        let adapter = std::env::var("DEPTHC_ADAPTER").ok();
        let max_binding_bytes = match std::env::var(MAX_BINDING_BYTES_VAR) {
            Ok(v) if !v.trim().is_empty() => Some(v.trim().parse::<u64>().map_err(|_| {
                Error::Gpu(format!(
                    "{MAX_BINDING_BYTES_VAR}={v}: expected a number of bytes, e.g. 1048576"
                ))
            })?),
            _ => None,
        };
        Ok(ContextOptions {
            adapter,
            max_binding_bytes,
            tune: TuneOptions::from_env()?,
            storage: match std::env::var(storage::STORAGE_VAR) {
                Ok(v) => Storage::parse(&v)
                    .map_err(|e| Error::Gpu(format!("{}={v}: {e}", storage::STORAGE_VAR)))?,
                Err(_) => Storage::F32,
            },
            ..ContextOptions::default()
        })
    }
}

/// A submission in flight ([`Context::submit`]), to be waited for with [`Context::wait`].
#[must_use = "a submission's readbacks are mapped only once it is waited for"]
pub struct Submitted {
    index: wgpu::SubmissionIndex,
    failure: Arc<Mutex<Option<String>>>,
}

/// A description of one adapter, for `depthc devices` and for choosing.
#[derive(Debug, Clone)]
pub struct AdapterSummary {
    /// Position in enumeration order (what `DEPTHC_ADAPTER=INDEX` selects).
    pub index: usize,
    /// Name, vendor, device type, driver.
    pub info: wgpu::AdapterInfo,
    /// What the adapter supports (depthc asks for all of it).
    pub limits: wgpu::Limits,
    /// Optional features it offers.
    pub features: wgpu::Features,
}

/// Device, queue and pipeline cache, created once and shared by every model loaded on it.
pub struct Context {
    /// The wgpu device. Do not poll it: [`Context::submit_and_wait`] is its only poller.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// The adapter the device was opened on.
    pub adapter_info: wgpu::AdapterInfo,
    /// The limits the device was created with (the adapter's own).
    pub limits: wgpu::Limits,
    pub(crate) pipelines: PipelineCache,
    /// Held for a submission and its whole wait: the only poller of `device` (see the module doc).
    poll_lock: Mutex<()>,
    /// Held by the thread inside [`Context::scoped`]: built without wgpu's `std` feature, the
    /// device has one error-scope stack for all threads.
    scope_lock: ScopeLock,
    /// Why the device was lost, once its lost callback has run.
    lost: Arc<Mutex<Option<String>>>,
    /// The first error wgpu raised outside every error scope, until it is reported.
    uncaptured: Arc<Mutex<Option<String>>>,
    /// Counts down to the injected allocation failure ([`ContextOptions::fail_buffer_creation`]);
    /// 0 = none.
    fail_countdown: AtomicUsize,
    /// The first readback mapping failure of the submission being waited for; reused (under
    /// `poll_lock`) so a wait allocates nothing of depthc's own.
    map_failure: Arc<Mutex<Option<String>>>,
    timeout: Duration,
    tuner: Tuner,
    /// Whether the device was opened with timestamp queries between passes
    /// (`TIMESTAMP_QUERY` + `TIMESTAMP_QUERY_INSIDE_ENCODERS`).
    timestamps: bool,
    /// How every tensor of this context is stored ([`storage`]).
    storage: Storage,
}

/// The value of a future that is ready when first polled (wgpu's error-scope pops on native),
/// without the allocation `pollster::block_on` makes per call; blocks with pollster otherwise.
fn ready_now<F: std::future::Future>(fut: F) -> F::Output {
    let mut fut = std::pin::pin!(fut);
    let mut cx = std::task::Context::from_waker(std::task::Waker::noop());
    match fut.as_mut().poll(&mut cx) {
        std::task::Poll::Ready(v) => v,
        std::task::Poll::Pending => pollster::block_on(fut),
    }
}

/// On a headless machine without `XDG_RUNTIME_DIR` (a CI runner, a container, a service), the
/// Vulkan loader's Wayland code prints `error: XDG_RUNTIME_DIR is invalid or not set in the
/// environment.` once per loaded driver: worded like depthc's own errors, read as a failure. Before
/// the first instance, an unset or missing runtime directory is replaced by a private one,
/// `$TMPDIR/depthc-runtime-UID` (0700, ours), which nothing uses: there is no display to find.
fn quiet_headless_runtime_dir() {
    #[cfg(unix)]
    {
        use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            let usable = |p: &std::path::Path| std::fs::metadata(p).is_ok_and(|m| m.is_dir());
            if std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| usable(d.as_ref())) {
                return;
            }
            let Ok(uid) = std::fs::metadata("/proc/self").map(|m| m.uid()) else {
                return;
            };
            let dir = std::env::temp_dir().join(format!("depthc-runtime-{uid}"));
            let _ = std::fs::DirBuilder::new().mode(0o700).create(&dir);
            let ours = std::fs::symlink_metadata(&dir)
                .is_ok_and(|m| m.is_dir() && m.uid() == uid && m.permissions().mode() & 0o077 == 0);
            if ours {
                // Before the loader (and its threads) exist; std's own readers take its env lock.
                std::env::set_var("XDG_RUNTIME_DIR", &dir);
            }
        });
    }
}

fn vulkan_instance() -> wgpu::Instance {
    quiet_headless_runtime_dir();
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    // Vulkan only: llvmpipe also shows up through the GL backend, which we do not want.
    desc.backends = wgpu::Backends::VULKAN;
    wgpu::Instance::new(desc)
}

fn type_rank(t: wgpu::DeviceType) -> u32 {
    match t {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Cpu => 3,
        wgpu::DeviceType::Other => 4,
    }
}

/// Every Vulkan adapter on this machine, in enumeration order.
pub fn list_adapters() -> Vec<AdapterSummary> {
    let instance = vulkan_instance();
    let adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::VULKAN));
    adapters
        .iter()
        .enumerate()
        .map(|(index, a)| AdapterSummary {
            index,
            info: a.get_info(),
            limits: a.limits(),
            features: a.features(),
        })
        .collect()
}

/// Picks an adapter: `DEPTHC_ADAPTER` (an index, or a substring of the name) when set,
/// otherwise discrete > integrated > virtual > CPU.
fn choose(adapters: &[wgpu::Adapter], selector: Option<&str>) -> Result<usize> {
    if adapters.is_empty() {
        return Err(Error::NoAdapter(format!(
            "no Vulkan adapter found; {INSTALL_HINT}"
        )));
    }
    let names: Vec<String> = adapters.iter().map(|a| a.get_info().name).collect();
    if let Some(sel) = selector.map(str::trim).filter(|s| !s.is_empty()) {
        if let Ok(i) = sel.parse::<usize>() {
            return if i < adapters.len() {
                Ok(i)
            } else {
                Err(Error::NoAdapter(format!(
                    "DEPTHC_ADAPTER={sel}, but there are only {} adapters: {names:?}",
                    adapters.len()
                )))
            };
        }
        let lower = sel.to_lowercase();
        return names
            .iter()
            .position(|n| n.to_lowercase().contains(&lower))
            .ok_or_else(|| {
                Error::NoAdapter(format!("DEPTHC_ADAPTER={sel} matches none of {names:?}"))
            });
    }
    Ok((0..adapters.len())
        .min_by_key(|&i| (type_rank(adapters[i].get_info().device_type), i))
        .unwrap_or(0))
}

fn locked<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// A lock its holder may take again (nested [`Context::scoped`] calls on one thread: a model's
/// load scope around its pipelines' scopes); other threads wait.
#[derive(Default)]
struct ScopeLock {
    /// The holding thread and how many times it holds the lock.
    owner: Mutex<Option<(std::thread::ThreadId, usize)>>,
    released: std::sync::Condvar,
}

struct ScopeGuard<'a>(&'a ScopeLock);

impl ScopeLock {
    fn enter(&self) -> ScopeGuard<'_> {
        let me = std::thread::current().id();
        let mut owner = locked(&self.owner);
        loop {
            match owner.as_mut() {
                None => {
                    *owner = Some((me, 1));
                    break;
                }
                Some((t, depth)) if *t == me => {
                    *depth += 1;
                    break;
                }
                Some(_) => owner = self.released.wait(owner).unwrap_or_else(|p| p.into_inner()),
            }
        }
        ScopeGuard(self)
    }
}

impl Drop for ScopeGuard<'_> {
    fn drop(&mut self) {
        let mut owner = locked(&self.0.owner);
        if let Some((_, depth)) = owner.as_mut() {
            *depth -= 1;
            if *depth == 0 {
                *owner = None;
                self.0.released.notify_one();
            }
        }
    }
}

impl Context {
    /// Opens the device [`ContextOptions::from_env`] describes: the best adapter (or the one
    /// `DEPTHC_ADAPTER` names), its limits (or the lower binding limit
    /// `DEPTHC_MAX_BINDING_BYTES` forces).
    pub fn new() -> Result<Arc<Context>> {
        Self::with_options(&ContextOptions::from_env()?)
    }

    /// Opens the adapter `selector` names (an index, or a substring of its name), or the best
    /// one when `None`.
    pub fn with_selector(selector: Option<&str>) -> Result<Arc<Context>> {
        Self::with_options(&ContextOptions {
            adapter: selector.map(str::to_string),
            ..ContextOptions::default()
        })
    }

    /// Opens a device as `options` say.
    pub fn with_options(options: &ContextOptions) -> Result<Arc<Context>> {
        let instance = vulkan_instance();
        let adapters = pollster::block_on(instance.enumerate_adapters(wgpu::Backends::VULKAN));
        let index = choose(&adapters, options.adapter.as_deref())?;
        let adapter = &adapters[index];
        let adapter_info = adapter.get_info();
        // Ask for what the hardware can do, not wgpu's conservative defaults.
        let mut limits = adapter.limits();
        if let Some(forced) = options.max_binding_bytes {
            limits.max_storage_buffer_binding_size =
                limits.max_storage_buffer_binding_size.min(forced);
        }
        // Timestamps between passes let `depthc bench --per-op` time every node inside one
        // submission; nothing else needs a feature.
        let timestamp_features =
            wgpu::Features::TIMESTAMP_QUERY | wgpu::Features::TIMESTAMP_QUERY_INSIDE_ENCODERS;
        let timestamps = !options.no_timestamps && adapter.features().contains(timestamp_features);
        let mut required_features = wgpu::Features::empty();
        if timestamps {
            required_features |= timestamp_features;
        }
        if options.storage == Storage::F16 {
            if !adapter.features().contains(wgpu::Features::SHADER_F16) {
                return Err(Error::Gpu(format!(
                    "f16 storage ({}=f16) needs the adapter's shader-f16 feature, which '{}' lacks; use f32",
                    storage::STORAGE_VAR,
                    adapter_info.name
                )));
            }
            required_features |= wgpu::Features::SHADER_F16;
        }
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("depthc"),
            required_features,
            required_limits: limits.clone(),
            experimental_features: wgpu::ExperimentalFeatures::default(),
            memory_hints: wgpu::MemoryHints::Performance,
            trace: wgpu::Trace::Off,
        }))
        .map_err(|e| {
            Error::Gpu(format!(
                "adapter '{}' refused a device: {e}",
                adapter_info.name
            ))
        })?;
        // wgpu panics on errors outside an error scope by default. depthc works inside scopes
        // (`Context::scoped`); anything else is kept here and returned by the next scoped call.
        let uncaptured = Arc::new(Mutex::new(None));
        let sink = uncaptured.clone();
        device.on_uncaptured_error(Arc::new(move |e| {
            locked(&sink).get_or_insert_with(|| e.to_string());
        }));
        // Errors of a lost device reach no scope (wgpu reports them only through this callback).
        let lost = Arc::new(Mutex::new(None));
        let sink = lost.clone();
        device.set_device_lost_callback(move |reason, msg| {
            locked(&sink).get_or_insert_with(|| match msg.trim() {
                "" => format!("{reason:?}"),
                m => format!("{reason:?}: {m}"),
            });
        });
        Ok(Arc::new(Context {
            device,
            queue,
            adapter_info: adapter_info.clone(),
            limits,
            pipelines: PipelineCache::default(),
            poll_lock: Mutex::new(()),
            scope_lock: ScopeLock::default(),
            lost,
            uncaptured,
            fail_countdown: AtomicUsize::new(options.fail_buffer_creation.unwrap_or(0)),
            map_failure: Arc::new(Mutex::new(None)),
            timeout: options.timeout.unwrap_or(DEFAULT_TIMEOUT),
            timestamps,
            storage: options.storage,
            tuner: Tuner::for_adapter(&options.tune, &adapter_info, options.storage),
        }))
    }

    /// The kernel-variant tuner ([`tune`]).
    pub fn tuner(&self) -> &Tuner {
        &self.tuner
    }

    /// How tensors are stored on this context's device ([`storage`]).
    pub fn storage(&self) -> Storage {
        self.storage
    }

    /// Whether GPU timestamps can be written between passes (then [`crate::Session::profile`]
    /// times every node inside one submission).
    pub fn has_timestamps(&self) -> bool {
        self.timestamps
    }

    /// The device's storage-binding limit in bytes (every buffer depthc binds is bound whole,
    /// so no storage buffer may be larger): `max_storage_buffer_binding_size`, capped by
    /// `max_buffer_size`.
    pub fn binding_limit(&self) -> u64 {
        self.limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size)
    }

    /// [`Error::DeviceLost`] once the device has been lost.
    pub fn check_lost(&self) -> Result<()> {
        match locked(&self.lost).as_ref() {
            Some(reason) => Err(Error::DeviceLost {
                reason: reason.clone(),
            }),
            None => Ok(()),
        }
    }

    /// Creates a buffer labelled `label`, refusing first what the device would reject: over
    /// `max_buffer_size`, or (for a storage buffer, bound whole) over the storage-binding limit.
    /// Allocation failures surface from the enclosing [`Context::scoped`] as
    /// [`Error::OutOfMemory`].
    pub fn create_buffer(
        &self,
        label: &str,
        size: u64,
        usage: wgpu::BufferUsages,
    ) -> Result<wgpu::Buffer> {
        let (limit, which) = if usage.contains(wgpu::BufferUsages::STORAGE) {
            (self.binding_limit(), "storage-binding limit")
        } else {
            (self.limits.max_buffer_size, "buffer size limit")
        };
        if size > limit {
            return Err(Error::Limit {
                what: format!("buffer '{label}' (the device's {which})"),
                needed: size,
                limit,
            });
        }
        let injected = self
            .fail_countdown
            .fetch_update(Ordering::SeqCst, Ordering::SeqCst, |n| n.checked_sub(1))
            .is_ok_and(|n| n == 1);
        if injected {
            return Err(Error::OutOfMemory {
                what: format!("buffer '{label}' (injected failure)"),
                bytes: Some(size),
            });
        }
        Ok(self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size,
            usage,
            mapped_at_creation: false,
        }))
    }

    /// One line naming the adapter, for logs.
    pub fn describe(&self) -> String {
        format!(
            "{} ({:?}, {:?}, driver {})",
            self.adapter_info.name,
            self.adapter_info.device_type,
            self.adapter_info.backend,
            self.adapter_info.driver_info
        )
    }

    /// Runs `f` inside validation and out-of-memory error scopes, turning what wgpu reports into
    /// [`Error::Gpu`] / [`Error::OutOfMemory`] instead of a panic; [`Error::DeviceLost`] once the
    /// device is lost, and an error raised outside every scope since the last call. The device
    /// has one scope stack (wgpu without its `std` feature), so scoped sections of several
    /// threads are serialised; on one thread they nest (an inner one reports its own errors).
    pub fn scoped<T>(&self, what: &str, f: impl FnOnce() -> Result<T>) -> Result<T> {
        let _guard = self.scope_lock.enter();
        self.check_lost()?;
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let result = f();
        let v = ready_now(validation.pop());
        let o = ready_now(oom.pop());
        // A lost device explains whatever else went wrong.
        self.check_lost()?;
        if let Some(e) = o {
            return Err(Error::OutOfMemory {
                what: format!("{what}: {e}"),
                bytes: None,
            });
        }
        if let Some(e) = v {
            return Err(Error::Gpu(format!("{what}: {e}")));
        }
        if let Some(e) = locked(&self.uncaptured).take() {
            return Err(Error::Gpu(format!(
                "{what} (raised outside an error scope): {e}"
            )));
        }
        result
    }

    /// Submits `commands` and asks for `readbacks` to be mapped once they are done, without
    /// waiting: [`Context::wait`] then blocks until they are (pipelined runs: the next frame's
    /// work is submitted before this one's results are read). Unlike
    /// [`Context::submit_and_wait`] it allocates a little per call (the mapping's failure slot).
    pub fn submit(
        &self,
        commands: wgpu::CommandBuffer,
        readbacks: &[wgpu::Buffer],
    ) -> Result<Submitted> {
        let _guard = locked(&self.poll_lock);
        self.check_lost()?;
        let index = self.queue.submit(Some(commands));
        let failure = Arc::new(Mutex::new(None));
        for buf in readbacks {
            let failed = failure.clone();
            buf.map_async(wgpu::MapMode::Read, .., move |r| {
                if let Err(e) = r {
                    locked(&failed).get_or_insert_with(|| e.to_string());
                }
            });
        }
        Ok(Submitted { index, failure })
    }

    /// Blocks until `submitted` is done (or the timeout passes) and its readbacks are mapped.
    pub fn wait(&self, submitted: Submitted) -> Result<()> {
        let _guard = locked(&self.poll_lock);
        self.check_lost()?;
        self.wait_locked(submitted.index)?;
        if let Some(e) = locked(&submitted.failure).take() {
            return Err(Error::Gpu(format!("reading results back: {e}")));
        }
        Ok(())
    }

    /// Polls until submission `index` is done; the caller holds `poll_lock`.
    fn wait_locked(&self, index: wgpu::SubmissionIndex) -> Result<()> {
        let waited = self.device.poll(wgpu::PollType::Wait {
            submission_index: Some(index),
            timeout: Some(self.timeout),
        });
        if let Err(e) = waited {
            // A destroyed or lost device fails the wait (its submission was dropped); wgpu runs
            // the lost callback on the next maintenance, which this non-blocking poll is.
            let _ = self.device.poll(wgpu::PollType::Poll);
            self.check_lost()?;
            return Err(match e {
                wgpu::PollError::Timeout => Error::Timeout {
                    seconds: self.timeout.as_secs_f64(),
                },
                e => Error::Gpu(format!("waiting for the GPU: {e}")),
            });
        }
        self.check_lost()
    }

    /// Submits `commands`, maps `readbacks` for reading and blocks until the GPU is done or the
    /// timeout passes. The only place the device is polled: the submission and the wait happen
    /// under `poll_lock`, so callers on several threads are served one after another.
    pub fn submit_and_wait(
        &self,
        commands: wgpu::CommandBuffer,
        readbacks: &[wgpu::Buffer],
    ) -> Result<()> {
        let _guard = locked(&self.poll_lock);
        self.check_lost()?;
        let index = self.queue.submit(Some(commands));
        *self.map_failure.lock().unwrap_or_else(|p| p.into_inner()) = None;
        for buf in readbacks {
            let failed = self.map_failure.clone();
            buf.map_async(wgpu::MapMode::Read, .., move |r| {
                if let Err(e) = r {
                    failed
                        .lock()
                        .unwrap_or_else(|p| p.into_inner())
                        .get_or_insert_with(|| e.to_string());
                }
            });
        }
        self.wait_locked(index)?;
        // The map callbacks for this submission have run once the wait returns.
        if let Some(e) = self
            .map_failure
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take()
        {
            return Err(Error::Gpu(format!("reading results back: {e}")));
        }
        Ok(())
    }
}
