// ceiling: microbenchmarks of the device itself (`depthc bench --ceiling`, src/device/ceiling.rs),
// so that each op's GFLOP/s and GB/s can be read against what the device reaches at best.
//
//   fma_loop_f32  ACC independent vec4 accumulators per invocation, each x <- fma(x, m, a),
//                 FMA_UNROLL rounds per loop trip: arithmetic with no memory traffic.
//   sgemm_f32     C = A B, register-tiled: TM rows x 4 * TNV columns of C per invocation, one
//                 dispatch per column tile.
//   copy_f32      dst = src, one f32 per invocation; copy_vec4_f32 one vec4.
//
// As in conv.wgsl, every register index is a constant once the override constants are applied
// (the guarded statements below are the unrolled loops; dead ones fold away), so lavapipe keeps
// the accumulators in registers. In sgemm_f32 all lanes share their columns of C and differ in
// rows: B comes from a uniform buffer (the column tile's panel: the same address in every lane,
// as conv.wgsl reads its weights), A from storage as vec4s along k (4 k steps per load).

struct FmaParams {
    invocations: u32,
    iters: u32,   // loop trips; each applies FMA_UNROLL rounds to every accumulator
    m: f32,
    a: f32,
}

struct GemmParams {
    m: u32,
    n: u32,
    k4: u32,      // vec4s per row of A (k rounded up to 4, zero-padded)
    ct: u32,      // the column tile of this dispatch
    rows: u32,    // rows of C one workgroup covers: WG_SIZE * TM
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

struct CopyParams {
    n: u32,       // elements (copy_f32) or vec4s (copy_vec4_f32)
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// Invocations per workgroup, set by the Rust side.
override WG_SIZE: u32;
// fma_loop_f32: vec4 accumulators per invocation (1 ..= 8).
override ACC: u32 = 4u;
// sgemm_f32: rows (1 ..= 8) and vec4 column groups (1 ..= 8) of C per invocation.
override TM: u32 = 4u;
override TNV: u32 = 2u;

const FMA_UNROLL: u32 = 8u;

@group(0) @binding(0) var<uniform> fp: FmaParams;
@group(0) @binding(0) var<uniform> gp: GemmParams;
@group(0) @binding(0) var<uniform> kp: CopyParams;
@group(0) @binding(1) var<storage, read_write> fma_out: array<f32>;
@group(0) @binding(1) var<storage, read> ga4: array<vec4<f32>>;
// One column tile's B panel: row kk's TNV vec4s at kk * TNV (4 * k4 * TNV <= 4096).
@group(0) @binding(2) var<uniform> gbp: array<vec4<f32>, 4096>;
@group(0) @binding(3) var<storage, read_write> gc: array<f32>;
@group(0) @binding(1) var<storage, read> src: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;
@group(0) @binding(1) var<storage, read> src4: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> dst4: array<vec4<f32>>;

fn linear_index(wid: vec3<u32>, nwg: vec3<u32>, lid: u32) -> u32 {
    return (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
}

alias Accs = array<vec4<f32>, 8>;

// One round: every accumulator once.
fn fma_round(acc: ptr<function, Accs>, m: vec4<f32>, a: vec4<f32>) {
    (*acc)[0] = fma((*acc)[0], m, a);
    if (ACC > 1u) { (*acc)[1] = fma((*acc)[1], m, a); }
    if (ACC > 2u) { (*acc)[2] = fma((*acc)[2], m, a); }
    if (ACC > 3u) { (*acc)[3] = fma((*acc)[3], m, a); }
    if (ACC > 4u) { (*acc)[4] = fma((*acc)[4], m, a); }
    if (ACC > 5u) { (*acc)[5] = fma((*acc)[5], m, a); }
    if (ACC > 6u) { (*acc)[6] = fma((*acc)[6], m, a); }
    if (ACC > 7u) { (*acc)[7] = fma((*acc)[7], m, a); }
}

fn fma_start(base: f32, j: u32) -> vec4<f32> {
    return vec4<f32>(base) + vec4<f32>(f32(4u * j), f32(4u * j + 1u), f32(4u * j + 2u), f32(4u * j + 3u)) * (1.0 / 32.0);
}

// Component c of accumulator j starts at (i mod 1024) / 1024 + (4 j + c) / 32, exact in f32, so
// a CPU evaluation of the recurrence starts from the same values (src/device/ceiling.rs).
@compute @workgroup_size(WG_SIZE)
fn fma_loop_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wid, nwg, lid);
    if (i >= fp.invocations) {
        return;
    }
    let base = f32(i % 1024u) * (1.0 / 1024.0);
    var acc: Accs;
    acc[0] = fma_start(base, 0u);
    acc[1] = fma_start(base, 1u);
    acc[2] = fma_start(base, 2u);
    acc[3] = fma_start(base, 3u);
    acc[4] = fma_start(base, 4u);
    acc[5] = fma_start(base, 5u);
    acc[6] = fma_start(base, 6u);
    acc[7] = fma_start(base, 7u);
    let m = vec4<f32>(fp.m);
    let a = vec4<f32>(fp.a);
    for (var t = 0u; t < fp.iters; t++) {
        fma_round(&acc, m, a);
        fma_round(&acc, m, a);
        fma_round(&acc, m, a);
        fma_round(&acc, m, a);
        fma_round(&acc, m, a);
        fma_round(&acc, m, a);
        fma_round(&acc, m, a);
        fma_round(&acc, m, a);
    }
    // The sum of every component keeps every accumulator live.
    var s = acc[0];
    if (ACC > 1u) { s += acc[1]; }
    if (ACC > 2u) { s += acc[2]; }
    if (ACC > 3u) { s += acc[3]; }
    if (ACC > 4u) { s += acc[4]; }
    if (ACC > 5u) { s += acc[5]; }
    if (ACC > 6u) { s += acc[6]; }
    if (ACC > 7u) { s += acc[7]; }
    fma_out[i] = s.x + s.y + s.z + s.w;
}

alias Tile = array<vec4<f32>, 64>;
alias BRow = array<vec4<f32>, 8>;
alias ARows = array<vec4<f32>, 8>;

// Row i of the tile: acc[i * TNV + j] += a * b[j] for the TNV column groups.
fn gemm_row(acc: ptr<function, Tile>, b: ptr<function, BRow>, i: u32, a: f32) {
    let av = vec4<f32>(a);
    let r = i * TNV;
    (*acc)[r] = fma(av, (*b)[0], (*acc)[r]);
    if (TNV > 1u) { (*acc)[r + 1u] = fma(av, (*b)[1], (*acc)[r + 1u]); }
    if (TNV > 2u) { (*acc)[r + 2u] = fma(av, (*b)[2], (*acc)[r + 2u]); }
    if (TNV > 3u) { (*acc)[r + 3u] = fma(av, (*b)[3], (*acc)[r + 3u]); }
    if (TNV > 4u) { (*acc)[r + 4u] = fma(av, (*b)[4], (*acc)[r + 4u]); }
    if (TNV > 5u) { (*acc)[r + 5u] = fma(av, (*b)[5], (*acc)[r + 5u]); }
    if (TNV > 6u) { (*acc)[r + 6u] = fma(av, (*b)[6], (*acc)[r + 6u]); }
    if (TNV > 7u) { (*acc)[r + 7u] = fma(av, (*b)[7], (*acc)[r + 7u]); }
}

// One k of the tile: B row `kk` of the panel against component s of every row's A vec4.
fn gemm_k(acc: ptr<function, Tile>, av: ptr<function, ARows>, kk: u32, s: u32) {
    var b: BRow;
    let bb = kk * TNV;
    b[0] = gbp[bb];
    if (TNV > 1u) { b[1] = gbp[bb + 1u]; }
    if (TNV > 2u) { b[2] = gbp[bb + 2u]; }
    if (TNV > 3u) { b[3] = gbp[bb + 3u]; }
    if (TNV > 4u) { b[4] = gbp[bb + 4u]; }
    if (TNV > 5u) { b[5] = gbp[bb + 5u]; }
    if (TNV > 6u) { b[6] = gbp[bb + 6u]; }
    if (TNV > 7u) { b[7] = gbp[bb + 7u]; }
    gemm_row(acc, &b, 0u, (*av)[0][s]);
    if (TM > 1u) { gemm_row(acc, &b, 1u, (*av)[1][s]); }
    if (TM > 2u) { gemm_row(acc, &b, 2u, (*av)[2][s]); }
    if (TM > 3u) { gemm_row(acc, &b, 3u, (*av)[3][s]); }
    if (TM > 4u) { gemm_row(acc, &b, 4u, (*av)[4][s]); }
    if (TM > 5u) { gemm_row(acc, &b, 5u, (*av)[5][s]); }
    if (TM > 6u) { gemm_row(acc, &b, 6u, (*av)[6][s]); }
    if (TM > 7u) { gemm_row(acc, &b, 7u, (*av)[7][s]); }
}

// Column group j of row i of the tile into C, the columns past n left out.
fn gemm_store(acc: ptr<function, Tile>, i: u32, j: u32, row: u32, col0: u32) {
    let v = (*acc)[i * TNV + j];
    let c = col0 + 4u * j;
    let o = row * gp.n + c;
    if (c < gp.n) { gc[o] = v.x; }
    if (c + 1u < gp.n) { gc[o + 1u] = v.y; }
    if (c + 2u < gp.n) { gc[o + 2u] = v.z; }
    if (c + 3u < gp.n) { gc[o + 3u] = v.w; }
}

fn gemm_store_row(acc: ptr<function, Tile>, i: u32, row0: u32, col0: u32) {
    let row = row0 + i;
    if (i < TM && row < gp.m) {
        gemm_store(acc, i, 0u, row, col0);
        if (TNV > 1u) { gemm_store(acc, i, 1u, row, col0); }
        if (TNV > 2u) { gemm_store(acc, i, 2u, row, col0); }
        if (TNV > 3u) { gemm_store(acc, i, 3u, row, col0); }
        if (TNV > 4u) { gemm_store(acc, i, 4u, row, col0); }
        if (TNV > 5u) { gemm_store(acc, i, 5u, row, col0); }
        if (TNV > 6u) { gemm_store(acc, i, 6u, row, col0); }
        if (TNV > 7u) { gemm_store(acc, i, 7u, row, col0); }
    }
}

// A row, its vec4 q, or row m - 1's past m (loaded, never stored).
fn a_load(row: u32, q: u32) -> vec4<f32> {
    return ga4[min(row, gp.m - 1u) * gp.k4 + q];
}

// One dispatch per column tile gp.ct (4 * TNV columns; its B panel bound as gbp); workgroup g
// covers rows g * gp.rows .., lane lid the TM rows from its first one. A's rows are padded
// with zeros to k4 vec4s, the panel's rows past k are zero.
@compute @workgroup_size(WG_SIZE)
fn sgemm_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let g = wid.y * nwg.x + wid.x;
    let row0 = g * gp.rows + lid * TM;
    var acc: Tile; // zero
    var av: ARows;
    for (var q = 0u; q < gp.k4; q++) {
        av[0] = a_load(row0, q);
        if (TM > 1u) { av[1] = a_load(row0 + 1u, q); }
        if (TM > 2u) { av[2] = a_load(row0 + 2u, q); }
        if (TM > 3u) { av[3] = a_load(row0 + 3u, q); }
        if (TM > 4u) { av[4] = a_load(row0 + 4u, q); }
        if (TM > 5u) { av[5] = a_load(row0 + 5u, q); }
        if (TM > 6u) { av[6] = a_load(row0 + 6u, q); }
        if (TM > 7u) { av[7] = a_load(row0 + 7u, q); }
        gemm_k(&acc, &av, 4u * q, 0u);
        gemm_k(&acc, &av, 4u * q + 1u, 1u);
        gemm_k(&acc, &av, 4u * q + 2u, 2u);
        gemm_k(&acc, &av, 4u * q + 3u, 3u);
    }
    let col0 = gp.ct * TNV * 4u;
    gemm_store_row(&acc, 0u, row0, col0);
    gemm_store_row(&acc, 1u, row0, col0);
    gemm_store_row(&acc, 2u, row0, col0);
    gemm_store_row(&acc, 3u, row0, col0);
    gemm_store_row(&acc, 4u, row0, col0);
    gemm_store_row(&acc, 5u, row0, col0);
    gemm_store_row(&acc, 6u, row0, col0);
    gemm_store_row(&acc, 7u, row0, col0);
}

@compute @workgroup_size(WG_SIZE)
fn copy_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
            @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wid, nwg, lid);
    if (i < kp.n) {
        dst[i] = src[i];
    }
}

@compute @workgroup_size(WG_SIZE)
fn copy_vec4_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                 @builtin(local_invocation_index) lid: u32) {
    let i = linear_index(wid, nwg, lid);
    if (i < kp.n) {
        dst4[i] = src4[i];
    }
}
