// Input conversion, run before a model's first node: caller u16 depth (KITTI value/256 m, ROS
// REP 118 16UC1 millimetres) uploaded as it is, two values per u32 word (element 2k in the low
// half, the little-endian layout of a u16 slice), into the f32 metres tensor the model reads.
// One invocation per element; linear index = (wid.y * num_workgroups.x + wid.x) * WG_SIZE + lid
// (see ops::grid_1d).

// Invocations per workgroup, set by the Rust side (ops::convert::WG).
override WG_SIZE: u32;

struct DepthU16Params {
    n: u32,         // elements (u16 values) to convert
    divisor: f32,   // 256 (KITTI) or 1000 (millimetres): metres = value / divisor
    _p0: u32,
    _p1: u32,
}

@group(0) @binding(0) var<uniform> du: DepthU16Params;
@group(0) @binding(1) var<storage, read> du_words: array<u32>;
@group(0) @binding(2) var<storage, read_write> du_y: array<f32>;

@compute @workgroup_size(WG_SIZE)
fn depth_u16_to_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                    @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= du.n) {
        return;
    }
    let word = du_words[i / 2u];
    let v = (word >> (16u * (i % 2u))) & 0xffffu;
    // A division, not a multiplication by 1/1000: the same rounding as the CPU readers.
    du_y[i] = f32(v) / du.divisor;
}

// A copy of n values between tensors at element offsets: what a session records instead of a
// buffer copy when f16 storage puts the copy's offsets or length off the 4-byte grid
// (copy_buffer_to_buffer needs whole words). Written for f32; its f16 variant copies f16.
struct CopyValuesParams {
    n: u32,
    src_offset: u32,
    dst_offset: u32,
    _p0: u32,
}

@group(0) @binding(0) var<uniform> cv: CopyValuesParams;
@group(0) @binding(1) var<storage, read> cv_src: array<f32>;
@group(0) @binding(2) var<storage, read_write> cv_dst: array<f32>;

@compute @workgroup_size(WG_SIZE)
fn copy_values(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * WG_SIZE + lid;
    if (i >= cv.n) {
        return;
    }
    cv_dst[cv.dst_offset + i] = cv_src[cv.src_offset + i];
}
