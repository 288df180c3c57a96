// Shape ops that cannot be a few buffer copies: `slice` with many outer blocks (e.g. along W).
// One invocation per output element; linear index = (wid.y * num_workgroups.x + wid.x)
// * WG_SIZE + lid (see ops::grid_1d). The input is viewed as [outer, size, inner] and the output as
// [outer, len, inner] with len = end - start.

// Invocations per workgroup, set by the Rust side (ops::shape::WG).
override WG_SIZE: u32;

struct SliceParams {
    n: u32,     // output elements: outer * len * inner
    inner: u32, // product of the dims after the axis
    len: u32,   // output extent along the axis
    size: u32,  // input extent along the axis
    start: u32, // first input index along the axis
    _p0: u32,
    _p1: u32,
    _p2: u32,
}

@group(0) @binding(0) var<uniform> sl: SliceParams;
@group(0) @binding(1) var<storage, read> sl_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> sl_y: array<f32>;

@compute @workgroup_size(WG_SIZE)
fn slice_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= sl.n) {
        return;
    }
    let r = i % sl.inner;
    let a = (i / sl.inner) % sl.len;
    let o = i / (sl.inner * sl.len);
    sl_y[i] = sl_x[(o * sl.size + sl.start + a) * sl.inner + r];
}
