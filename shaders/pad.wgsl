// Constant padding of NCHW f32 tensors along H and W. One invocation per output element;
// linear index = (wid.y * num_workgroups.x + wid.x) * 256 + lid (see ops::grid_1d).

struct PadParams {
    n: u32,     // output elements
    in_h: u32,
    in_w: u32,
    out_h: u32,
    out_w: u32,
    top: u32,
    left: u32,
    value: f32, // written outside the input
}

@group(0) @binding(0) var<uniform> pd: PadParams;
@group(0) @binding(1) var<storage, read> pd_x: array<f32>;
@group(0) @binding(2) var<storage, read_write> pd_y: array<f32>;

@compute @workgroup_size(256)
fn pad_f32(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let i = (wid.y * nwg.x + wid.x) * 256u + lid;
    if (i >= pd.n) {
        return;
    }
    let ow = i % pd.out_w;
    let oh = (i / pd.out_w) % pd.out_h;
    let plane = i / (pd.out_w * pd.out_h);
    // Unsigned wrap-around makes rows/columns before top/left fail the < test as well.
    let ih = oh - pd.top;
    let iw = ow - pd.left;
    var y = pd.value;
    if (ih < pd.in_h && iw < pd.in_w) {
        y = pd_x[(plane * pd.in_h + ih) * pd.in_w + iw];
    }
    pd_y[i] = y;
}
