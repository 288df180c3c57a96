//! The device's own ceiling (`depthc bench --ceiling`): a best-effort FMA loop (GFLOP/s with no
//! memory traffic), a register-tiled sgemm (GFLOP/s at a square and a convolution-like shape)
//! and a plain copy (GB/s, read + write bytes), each in a few variants, timed with GPU timestamps
//! where the device has them (else the wall clock around one submission per repetition); the
//! median of the repetitions. The figures an op reaches are read against these.
//!
//! Kernels: `shaders/ceiling.wgsl`. [`fma_loop`], [`sgemm`] and [`copy`] run one kernel and read
//! its result back (`tests/integration/ceiling.rs` checks them against [`fma_loop_reference`], a CPU sgemm
//! and the input); [`measure`] times every variant.

use super::{Context, Kernel};
use crate::error::{Error, Result};
use crate::exec::ProfileClock;
use crate::ops::kernel::uniform_struct;
use crate::ops::{grid_1d, KernelDef, UniformDecl, WG_SIZE};
use std::sync::Arc;
use std::time::{Duration, Instant};

const FAMILY: &str = "ceiling";
const WGSL: &str = include_str!("../../shaders/ceiling.wgsl");
/// Invocations per workgroup of every ceiling kernel.
const WG: u32 = 64;
/// Rounds of every accumulator per loop trip of `fma_loop_f32` (its `FMA_UNROLL`).
pub const FMA_UNROLL: u32 = 8;

uniform_struct! {
    struct FmaParams {
        invocations: u32,
        iters: u32,
        m: f32,
        a: f32,
    }
}

uniform_struct! {
    struct GemmParams {
        m: u32,
        n: u32,
        k4: u32,
        ct: u32,
        rows: u32,
        _pad0: u32,
        _pad1: u32,
        _pad2: u32,
    }
}

/// vec4s of one B panel (`sgemm_f32`'s uniform `gbp`): 64 KiB.
const PANEL_VEC4: usize = 4096;

uniform_struct! {
    struct CopyParams {
        n: u32,
        _pad0: u32,
        _pad1: u32,
        _pad2: u32,
    }
}

static FMA_LOOP: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "fma_loop_f32",
    uniform: UniformDecl::of::<FmaParams>(),
    bindings: 2,
    workgroup_size: WG,
};

static SGEMM: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "sgemm_f32",
    uniform: UniformDecl::of::<GemmParams>(),
    bindings: 4,
    workgroup_size: WG,
};

static COPY: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "copy_f32",
    uniform: UniformDecl::of::<CopyParams>(),
    bindings: 3,
    workgroup_size: WG,
};

static COPY_VEC4: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "copy_vec4_f32",
    uniform: UniformDecl::of::<CopyParams>(),
    bindings: 3,
    workgroup_size: WG,
};

/// The ceiling kernels, for `ops::kernels()` (their contracts are checked with the ops').
pub(crate) static KERNELS: &[&KernelDef] = &[&FMA_LOOP, &SGEMM, &COPY, &COPY_VEC4];

/// The vec4 accumulator counts [`measure`] tries: 4 × that many independent f32 chains per
/// invocation. lavapipe runs 8 invocations in one 256-bit register, so a vec4 accumulator is
/// 4 vector registers: 4 fill AVX2's 16, 8 AVX-512's 32.
pub const FMA_ACCUMULATORS: &[u32] = &[1, 2, 3, 4, 6, 8];

/// A register tile of [`sgemm`]: `rows` rows × 4 · `vec4_cols` columns of C per invocation
/// (each at most 8).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GemmTile {
    /// Rows of C per invocation (1 ..= 8): A loads per k.
    pub rows: u32,
    /// vec4 column groups of C per invocation (1 ..= 8): B loads per k, shared by the
    /// workgroup.
    pub vec4_cols: u32,
}

impl std::fmt::Display for GemmTile {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{} tile", self.rows, 4 * self.vec4_cols)
    }
}

/// The tiles [`measure`] tries: 8 to 128 f32 accumulators per invocation (below, at and above
/// 16 and 32 vector registers: lavapipe spills the rest to the stack, which can still pay when
/// it saves loads).
pub const GEMM_TILES: &[GemmTile] = &[
    GemmTile {
        rows: 1,
        vec4_cols: 2,
    },
    GemmTile {
        rows: 2,
        vec4_cols: 2,
    },
    GemmTile {
        rows: 2,
        vec4_cols: 4,
    },
    GemmTile {
        rows: 4,
        vec4_cols: 2,
    },
    GemmTile {
        rows: 1,
        vec4_cols: 8,
    },
    GemmTile {
        rows: 4,
        vec4_cols: 4,
    },
    GemmTile {
        rows: 8,
        vec4_cols: 4,
    },
    GemmTile {
        rows: 4,
        vec4_cols: 8,
    },
];

/// One run of a kernel (one or more dispatches), ready to record.
struct Prepared {
    kernel: Arc<Kernel>,
    dispatches: Vec<(wgpu::BindGroup, [u32; 3])>,
    /// Kept alive with the bind groups.
    _buffers: Vec<wgpu::Buffer>,
}

fn kernel(
    ctx: &Context,
    def: &'static KernelDef,
    constants: &[(&str, f64)],
) -> Result<Arc<Kernel>> {
    let mut all = constants.to_vec();
    all.push((WG_SIZE, def.workgroup_size as f64));
    ctx.pipelines
        .get_with_storage(ctx, def, &all, super::Storage::F32)
}

fn storage(ctx: &Context, label: &str, bytes: u64) -> Result<wgpu::Buffer> {
    ctx.create_buffer(
        label,
        bytes.max(16),
        wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC,
    )
}

fn uniform<T: bytemuck::Pod>(ctx: &Context, label: &str, params: &T) -> Result<wgpu::Buffer> {
    let bytes = bytemuck::bytes_of(params);
    let buf = ctx.create_buffer(
        label,
        bytes.len() as u64,
        wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
    )?;
    ctx.queue.write_buffer(&buf, 0, bytes);
    Ok(buf)
}

fn prepare(
    ctx: &Context,
    kernel: Arc<Kernel>,
    buffers: Vec<wgpu::Buffer>,
    workgroups: [u32; 3],
) -> Prepared {
    let entries: Vec<wgpu::BindGroupEntry> = buffers
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry {
            binding: i as u32,
            resource: b.as_entire_binding(),
        })
        .collect();
    let bind_group = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(&kernel.label),
        layout: &kernel.layout,
        entries: &entries,
    });
    Prepared {
        kernel,
        dispatches: vec![(bind_group, workgroups)],
        _buffers: buffers,
    }
}

fn record(encoder: &mut wgpu::CommandEncoder, p: &Prepared) {
    let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
        label: Some(&p.kernel.label),
        timestamp_writes: None,
    });
    pass.set_pipeline(&p.kernel.pipeline);
    for (bind_group, [x, y, z]) in &p.dispatches {
        pass.set_bind_group(0, bind_group, &[]);
        pass.dispatch_workgroups(*x, *y, *z);
    }
}

/// Runs `p` once and reads `bytes` of `out` back as f32.
fn run_and_read(ctx: &Context, p: &Prepared, out: &wgpu::Buffer, bytes: u64) -> Result<Vec<f32>> {
    let readback = ctx.create_buffer(
        "ceiling/readback",
        bytes.max(4),
        wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
    )?;
    let mut encoder = ctx
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("ceiling/run"),
        });
    record(&mut encoder, p);
    encoder.copy_buffer_to_buffer(out, 0, &readback, 0, bytes);
    ctx.submit_and_wait(encoder.finish(), std::slice::from_ref(&readback))?;
    let values = match readback.get_mapped_range(..) {
        Ok(view) => bytemuck::cast_slice::<u8, f32>(&view[..bytes as usize]).to_vec(),
        Err(e) => {
            return Err(Error::Gpu(format!(
                "reading the ceiling result back: {e:?}"
            )))
        }
    };
    readback.unmap();
    Ok(values)
}

/// The durations of `reps` runs of `p`: GPU timestamps between the runs of one submission where
/// the device has them, else one submission per run on the wall clock.
fn time(ctx: &Context, p: &Prepared, reps: usize) -> Result<(Vec<Duration>, ProfileClock)> {
    let reps = reps.max(1);
    if !ctx.has_timestamps() {
        let mut times = Vec::with_capacity(reps);
        for _ in 0..reps {
            let mut encoder = ctx.device.create_command_encoder(&Default::default());
            record(&mut encoder, p);
            let t0 = Instant::now();
            ctx.submit_and_wait(encoder.finish(), &[])?;
            times.push(t0.elapsed());
        }
        return Ok((times, ProfileClock::WallPerSubmission));
    }
    let stamps = reps + 1;
    let set = ctx.device.create_query_set(&wgpu::QuerySetDescriptor {
        label: Some("ceiling/timestamps"),
        ty: wgpu::QueryType::Timestamp,
        count: stamps as u32,
    });
    let bytes = (stamps * 8) as u64;
    let resolved = ctx.create_buffer(
        "ceiling/timestamps resolved",
        bytes,
        wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
    )?;
    let readback = ctx.create_buffer(
        "ceiling/timestamps readback",
        bytes,
        wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
    )?;
    let mut encoder = ctx
        .device
        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
            label: Some("ceiling/timed"),
        });
    for r in 0..reps {
        encoder.write_timestamp(&set, r as u32);
        record(&mut encoder, p);
    }
    encoder.write_timestamp(&set, reps as u32);
    encoder.resolve_query_set(&set, 0..stamps as u32, &resolved, 0);
    encoder.copy_buffer_to_buffer(&resolved, 0, &readback, 0, bytes);
    ctx.submit_and_wait(encoder.finish(), std::slice::from_ref(&readback))?;
    let ticks: Vec<u64> = match readback.get_mapped_range(..) {
        Ok(view) => bytemuck::cast_slice(&view[..]).to_vec(),
        Err(e) => return Err(Error::Gpu(format!("reading the ceiling timestamps: {e:?}"))),
    };
    readback.unmap();
    let period_ns = ctx.queue.get_timestamp_period() as f64;
    let times = ticks
        .windows(2)
        .map(|w| Duration::from_secs_f64(w[1].saturating_sub(w[0]) as f64 * period_ns * 1e-9))
        .collect();
    Ok((times, ProfileClock::GpuTimestamps))
}

fn check_accumulators(accumulators: u32) -> Result<()> {
    if !(1..=8).contains(&accumulators) {
        return Err(Error::Limit {
            what: "fma_loop_f32 vec4 accumulators (1 ..= 8)".into(),
            needed: accumulators as u64,
            limit: 8,
        });
    }
    Ok(())
}

fn prepare_fma(
    ctx: &Context,
    accumulators: u32,
    invocations: u32,
    iters: u32,
    (m, a): (f32, f32),
) -> Result<(Prepared, wgpu::Buffer)> {
    check_accumulators(accumulators)?;
    let k = kernel(ctx, &FMA_LOOP, &[("ACC", accumulators as f64)])?;
    let params = FmaParams {
        invocations,
        iters,
        m,
        a,
    };
    let out = storage(ctx, "ceiling/fma out", invocations as u64 * 4)?;
    let u = uniform(ctx, "ceiling/fma params", &params)?;
    let grid = grid_1d(invocations as usize, WG);
    let p = prepare(ctx, k, vec![u, out.clone()], grid);
    Ok((p, out))
}

/// Runs `fma_loop_f32` with `accumulators` vec4 accumulators (1 ..= 8) on `invocations`
/// invocations for `iters` loop trips (each [`FMA_UNROLL`] steps x ← fma(x, m, a) of every
/// accumulator) and returns each invocation's sum of its accumulators' components.
pub fn fma_loop(
    ctx: &Context,
    accumulators: u32,
    invocations: u32,
    iters: u32,
    m: f32,
    a: f32,
) -> Result<Vec<f32>> {
    ctx.scoped("ceiling fma_loop_f32", || {
        let (p, out) = prepare_fma(ctx, accumulators, invocations, iters, (m, a))?;
        run_and_read(ctx, &p, &out, invocations as u64 * 4)
    })
}

/// [`fma_loop`] evaluated on the CPU: the same start values, recurrence and sum.
pub fn fma_loop_reference(
    accumulators: u32,
    invocations: u32,
    iters: u32,
    m: f32,
    a: f32,
) -> Vec<f32> {
    (0..invocations)
        .map(|i| {
            let base = (i % 1024) as f32 * (1.0 / 1024.0);
            let mut s = [0f32; 4];
            for j in 0..accumulators {
                for (c, sc) in s.iter_mut().enumerate() {
                    let mut x = base + (4 * j + c as u32) as f32 * (1.0 / 32.0);
                    for _ in 0..iters * FMA_UNROLL {
                        x = x.mul_add(m, a);
                    }
                    *sc += x;
                }
            }
            s[0] + s[1] + s[2] + s[3]
        })
        .collect()
}

fn check_tile(tile: GemmTile) -> Result<()> {
    for (what, v) in [("rows", tile.rows), ("vec4 columns", tile.vec4_cols)] {
        if !(1..=8).contains(&v) {
            return Err(Error::Limit {
                what: format!("sgemm_f32 tile {what} (1 ..= 8)"),
                needed: v as u64,
                limit: 8,
            });
        }
    }
    Ok(())
}

/// Whether `sgemm_f32` with `tile` takes a K of `k`: one column tile's B panel
/// (4 · ⌈k / 4⌉ rows × `tile.vec4_cols` vec4s) fits its 64 KiB uniform buffer.
pub fn sgemm_fits(k: usize, tile: GemmTile) -> bool {
    4 * k.div_ceil(4) * tile.vec4_cols as usize <= PANEL_VEC4
}

fn gemm_dims(m: usize, n: usize, k: usize, tile: GemmTile) -> Result<()> {
    if m == 0 || n == 0 || k == 0 {
        return Err(Error::Input {
            name: "sgemm".into(),
            msg: format!("empty product {m}x{n}x{k} (M x N x K)"),
        });
    }
    if !sgemm_fits(k, tile) {
        return Err(Error::Limit {
            what: format!("sgemm_f32 {tile}: a B panel of K = {k} rows (vec4s, 64 KiB uniform)"),
            needed: (4 * k.div_ceil(4) * tile.vec4_cols as usize) as u64,
            limit: PANEL_VEC4 as u64,
        });
    }
    Ok(())
}

/// Uploads A (rows zero-padded to whole vec4s) and B (one panel per column tile: 4 · ⌈k / 4⌉
/// rows × `tile.vec4_cols` vec4s, zero past k and n), or leaves them zero when `data` is `None`;
/// one dispatch per column tile.
fn prepare_sgemm(
    ctx: &Context,
    tile: GemmTile,
    (m, n, k): (usize, usize, usize),
    data: Option<(&[f32], &[f32])>,
) -> Result<(Prepared, wgpu::Buffer)> {
    check_tile(tile)?;
    gemm_dims(m, n, k, tile)?;
    let k4 = k.div_ceil(4);
    let tnv = tile.vec4_cols as usize;
    let ctiles = n.div_ceil(4 * tnv);
    let kern = kernel(
        ctx,
        &SGEMM,
        &[("TM", tile.rows as f64), ("TNV", tile.vec4_cols as f64)],
    )?;
    let rows = WG * tile.rows;
    let align = ctx.limits.min_uniform_buffer_offset_alignment.max(16) as usize;
    let panel_floats = 4 * k4 * tnv * 4;
    let panel_stride = (panel_floats * 4).div_ceil(align) * align;
    let ga = storage(ctx, "ceiling/sgemm A", (m * k4 * 16) as u64)?;
    // Every binding is the whole 64 KiB the shader declares, the last one included.
    let gb = ctx.create_buffer(
        "ceiling/sgemm B panels",
        ((ctiles - 1) * panel_stride + PANEL_VEC4 * 16) as u64,
        wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
    )?;
    let gc = storage(ctx, "ceiling/sgemm C", (m * n * 4) as u64)?;
    if let Some((a, b)) = data {
        let mut padded = vec![0f32; m * k4 * 4];
        for (row, src) in padded.chunks_mut(k4 * 4).zip(a.chunks(k)) {
            row[..k].copy_from_slice(src);
        }
        ctx.queue
            .write_buffer(&ga, 0, bytemuck::cast_slice(&padded));
        let mut panels = vec![0f32; (ctiles - 1) * panel_stride / 4 + panel_floats];
        for ct in 0..ctiles {
            let panel = &mut panels[ct * panel_stride / 4..][..panel_floats];
            for kk in 0..k {
                for c in 0..4 * tnv {
                    let col = ct * 4 * tnv + c;
                    if col < n {
                        panel[kk * 4 * tnv + c] = b[kk * n + col];
                    }
                }
            }
        }
        ctx.queue
            .write_buffer(&gb, 0, bytemuck::cast_slice(&panels));
    }
    let params = ctx.create_buffer(
        "ceiling/sgemm params",
        (ctiles * align) as u64,
        wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
    )?;
    let groups = m.div_ceil(rows as usize);
    let grid = grid_1d(groups * WG as usize, WG);
    let mut dispatches = Vec::with_capacity(ctiles);
    for ct in 0..ctiles {
        let p = GemmParams {
            m: m as u32,
            n: n as u32,
            k4: k4 as u32,
            ct: ct as u32,
            rows,
            _pad0: 0,
            _pad1: 0,
            _pad2: 0,
        };
        ctx.queue
            .write_buffer(&params, (ct * align) as u64, bytemuck::bytes_of(&p));
        let binding = |buffer, offset: usize, size: usize| {
            wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                buffer,
                offset: offset as u64,
                size: wgpu::BufferSize::new(size as u64),
            })
        };
        let bind_group = ctx.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some(&kern.label),
            layout: &kern.layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: binding(&params, ct * align, std::mem::size_of::<GemmParams>()),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: ga.as_entire_binding(),
                },
                wgpu::BindGroupEntry {
                    binding: 2,
                    resource: binding(&gb, ct * panel_stride, PANEL_VEC4 * 16),
                },
                wgpu::BindGroupEntry {
                    binding: 3,
                    resource: gc.as_entire_binding(),
                },
            ],
        });
        dispatches.push((bind_group, grid));
    }
    let p = Prepared {
        kernel: kern,
        dispatches,
        _buffers: vec![params, ga, gb, gc.clone()],
    };
    Ok((p, gc))
}

/// C = A B with `tile`: A is `m` × `k`, B `k` × `n`, C `m` × `n`, all row-major f32.
pub fn sgemm(
    ctx: &Context,
    tile: GemmTile,
    (m, n, k): (usize, usize, usize),
    a: &[f32],
    b: &[f32],
) -> Result<Vec<f32>> {
    for (name, len, want) in [("A", a.len(), m * k), ("B", b.len(), k * n)] {
        if len != want {
            return Err(Error::Input {
                name: format!("sgemm {name}"),
                msg: format!("{len} values for {m}x{n}x{k} (M x N x K): expected {want}"),
            });
        }
    }
    ctx.scoped("ceiling sgemm_f32", || {
        let (p, c) = prepare_sgemm(ctx, tile, (m, n, k), Some((a, b)))?;
        run_and_read(ctx, &p, &c, (m * n * 4) as u64)
    })
}

fn prepare_copy(
    ctx: &Context,
    vec4: bool,
    data: Option<&[f32]>,
    len: usize,
) -> Result<(Prepared, wgpu::Buffer)> {
    if vec4 && len % 4 != 0 {
        return Err(Error::Input {
            name: "copy_vec4_f32".into(),
            msg: format!("{len} values: the vec4 copy needs a multiple of 4"),
        });
    }
    let (def, n) = if vec4 {
        (&COPY_VEC4, len / 4)
    } else {
        (&COPY, len)
    };
    let k = kernel(ctx, def, &[])?;
    let src = storage(ctx, "ceiling/copy src", (len * 4) as u64)?;
    let dst = storage(ctx, "ceiling/copy dst", (len * 4) as u64)?;
    if let Some(d) = data {
        ctx.queue.write_buffer(&src, 0, bytemuck::cast_slice(d));
    }
    let params = CopyParams {
        n: n as u32,
        _pad0: 0,
        _pad1: 0,
        _pad2: 0,
    };
    let u = uniform(ctx, "ceiling/copy params", &params)?;
    let p = prepare(ctx, k, vec![u, src, dst.clone()], grid_1d(n, WG));
    Ok((p, dst))
}

/// Copies `data` with `copy_f32` (or `copy_vec4_f32`: `data.len()` a multiple of 4) and
/// returns the copy.
pub fn copy(ctx: &Context, vec4: bool, data: &[f32]) -> Result<Vec<f32>> {
    ctx.scoped("ceiling copy", || {
        let (p, dst) = prepare_copy(ctx, vec4, Some(data), data.len())?;
        run_and_read(ctx, &p, &dst, (data.len() * 4) as u64)
    })
}

/// What [`measure`] times.
#[derive(Clone, Debug)]
pub struct CeilingOptions {
    /// Invocations of the FMA loop (enough to fill every core of a CPU and a large GPU).
    pub fma_invocations: u32,
    /// The loop trips are chosen so that one FMA run takes about this long.
    pub fma_seconds: f64,
    /// sgemm shapes, (M, N, K).
    pub gemm_shapes: Vec<(usize, usize, usize)>,
    /// Bytes of the copy's source (as many again are written).
    pub copy_bytes: usize,
    /// Timed repetitions of each variant (after one untimed run); the median is reported.
    pub reps: usize,
}

impl Default for CeilingOptions {
    /// 262 144 FMA invocations for ~0.2 s a run; sgemm at 1024³ and at a 3×3-convolution shape
    /// (65 536 pixels × 32 output channels × 288 = 32 input channels × 9 taps); a 64 MiB copy.
    fn default() -> Self {
        CeilingOptions {
            fma_invocations: 1 << 18,
            fma_seconds: 0.2,
            gemm_shapes: vec![(1024, 1024, 1024), (65536, 32, 288)],
            copy_bytes: 64 << 20,
            reps: 5,
        }
    }
}

impl CeilingOptions {
    /// Small sizes for a smoke test (`depthc bench --ceiling --quick`): every kernel and
    /// variant, figures not meaningful.
    pub fn quick() -> Self {
        CeilingOptions {
            fma_invocations: 4096,
            fma_seconds: 0.002,
            gemm_shapes: vec![(64, 64, 64), (256, 32, 288)],
            copy_bytes: 1 << 20,
            reps: 2,
        }
    }
}

/// Which ceiling a [`Measurement`] belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CeilingKind {
    /// The FMA loop: GFLOP/s.
    Fma,
    /// sgemm: GFLOP/s (2 M N K per run).
    Sgemm,
    /// Copy: GB/s (bytes read + written per run).
    Copy,
}

/// One timed variant.
#[derive(Clone, Debug)]
pub struct Measurement {
    /// The kernel.
    pub kind: CeilingKind,
    /// The variant (accumulators, tile, scalar or vec4).
    pub variant: String,
    /// The problem (invocations × trips, M×N×K, bytes).
    pub size: String,
    /// The median over the repetitions.
    pub median: Duration,
    /// The repetitions.
    pub reps: usize,
    /// FLOPs or bytes per run.
    pub work: f64,
}

impl Measurement {
    /// GFLOP/s (FMA, sgemm) or GB/s (copy), at the median.
    pub fn rate(&self) -> f64 {
        self.work / self.median.as_secs_f64().max(1e-12) / 1e9
    }

    /// `GFLOP/s` or `GB/s`.
    pub fn unit(&self) -> &'static str {
        match self.kind {
            CeilingKind::Copy => "GB/s",
            _ => "GFLOP/s",
        }
    }
}

/// Every measurement of one [`measure`] call and how they were timed.
#[derive(Clone, Debug)]
pub struct CeilingReport {
    /// GPU timestamps, or the wall clock around each submission.
    pub clock: ProfileClock,
    /// In the order measured: FMA variants, then sgemm per shape and tile, then the copies.
    pub rows: Vec<Measurement>,
}

impl CeilingReport {
    /// The fastest row of `kind` whose size is `size` (any size when `None`).
    pub fn best(&self, kind: CeilingKind, size: Option<&str>) -> Option<&Measurement> {
        self.rows
            .iter()
            .filter(|r| r.kind == kind && size.is_none_or(|s| r.size == s))
            .max_by(|a, b| a.rate().total_cmp(&b.rate()))
    }
}

fn median(mut times: Vec<Duration>) -> Duration {
    times.sort();
    times[times.len() / 2]
}

/// Times every variant of every ceiling kernel on `ctx` as `opts` says; `progress` is called
/// with each row as it is measured.
pub fn measure(
    ctx: &Context,
    opts: &CeilingOptions,
    mut progress: impl FnMut(&Measurement),
) -> Result<CeilingReport> {
    ctx.scoped("ceiling benchmarks", || {
        let reps = opts.reps.max(1);
        let mut rows = Vec::new();
        let mut clock = ProfileClock::WallPerSubmission;
        let mut push = |m: Measurement, rows: &mut Vec<Measurement>| {
            progress(&m);
            rows.push(m);
        };
        // x ← 0.999 x + 0.001 stays near 1: no overflow or subnormals however long it runs.
        let coeffs = (0.999f32, 0.001f32);
        let inv = opts.fma_invocations.max(1);
        for &acc in FMA_ACCUMULATORS {
            let probe_iters = 16u32;
            let (p, _) = prepare_fma(ctx, acc, inv, probe_iters, coeffs)?;
            let (t, _) = time(ctx, &p, 2)?;
            let per_iter = median(t).as_secs_f64() / probe_iters as f64;
            let iters = (opts.fma_seconds / per_iter.max(1e-9)).clamp(1.0, 1e7) as u32;
            let (p, _) = prepare_fma(ctx, acc, inv, iters, coeffs)?;
            time(ctx, &p, 1)?;
            let (t, c) = time(ctx, &p, reps)?;
            clock = c;
            let work = inv as f64 * iters as f64 * (FMA_UNROLL * acc * 4 * 2) as f64;
            push(
                Measurement {
                    kind: CeilingKind::Fma,
                    variant: format!("{acc} vec4 acc ({} f32 chains)", 4 * acc),
                    size: format!("{inv} inv x {iters} trips"),
                    median: median(t),
                    reps,
                    work,
                },
                &mut rows,
            );
        }
        for &(m, n, k) in &opts.gemm_shapes {
            for &tile in GEMM_TILES.iter().filter(|t| sgemm_fits(k, **t)) {
                let (p, _) = prepare_sgemm(ctx, tile, (m, n, k), None)?;
                time(ctx, &p, 1)?;
                let (t, c) = time(ctx, &p, reps)?;
                clock = c;
                push(
                    Measurement {
                        kind: CeilingKind::Sgemm,
                        variant: tile.to_string(),
                        size: format!("{m}x{n}x{k}"),
                        median: median(t),
                        reps,
                        work: 2.0 * m as f64 * n as f64 * k as f64,
                    },
                    &mut rows,
                );
            }
        }
        let len = (opts.copy_bytes / 16).max(1) * 4;
        for vec4 in [false, true] {
            let (p, _) = prepare_copy(ctx, vec4, None, len)?;
            time(ctx, &p, 1)?;
            let (t, c) = time(ctx, &p, reps)?;
            clock = c;
            push(
                Measurement {
                    kind: CeilingKind::Copy,
                    variant: if vec4 { "vec4" } else { "f32" }.into(),
                    size: format!("{} MiB", (len * 4) as f64 / (1 << 20) as f64),
                    median: median(t),
                    reps,
                    work: 2.0 * (len * 4) as f64,
                },
                &mut rows,
            );
        }
        Ok(CeilingReport { clock, rows })
    })
}
