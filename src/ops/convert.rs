#![warn(missing_docs)]
//! Input conversion: caller u16 depth images (KITTI value/256 m, ROS REP 118 `16UC1` mm) turned
//! into the f32 metres a model reads, on the GPU. Not a graph op: a [`Session`](crate::Session)
//! records it before the model's first node when an input is given as u16
//! ([`Input::KittiDepth`](crate::exec::Input::KittiDepth),
//! [`Input::Millimetres`](crate::exec::Input::Millimetres)), so the caller's pixels are uploaded
//! as they are, two per u32 word, with no host-side f32 copy. Also the value copy a session
//! records for a tensor copy that f16 storage puts off the 4-byte grid ([`copy_values_step`]).

use super::kernel::uniform_struct;
use super::{Bind, KernelDef, Step, Uniform, UniformDecl};
use crate::device::{Context, Kernel};
use crate::error::Result;
use std::sync::Arc;

const FAMILY: &str = "convert";
const WGSL: &str = include_str!("../../shaders/convert.wgsl");
/// Invocations per workgroup of the conversion kernel.
pub(crate) const WG: u32 = 256;

uniform_struct! {
    struct DepthU16Params {
        n: u32,
        divisor: f32,
        _p0: u32,
        _p1: u32,
    }
}

static DEPTH_U16: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "depth_u16_to_f32",
    uniform: UniformDecl::of::<DepthU16Params>(),
    bindings: 3,
    workgroup_size: WG,
};

uniform_struct! {
    struct CopyValuesParams {
        n: u32,
        src_offset: u32,
        dst_offset: u32,
        _p0: u32,
    }
}

static COPY_VALUES: KernelDef = KernelDef {
    family: FAMILY,
    wgsl: WGSL,
    entry: "copy_values",
    uniform: UniformDecl::of::<CopyValuesParams>(),
    bindings: 3,
    workgroup_size: WG,
};

pub(crate) static KERNELS: &[&KernelDef] = &[&DEPTH_U16, &COPY_VALUES];

/// A dispatch copying `n` values from `src` at element `src_offset` to `dst` at `dst_offset`
/// (a session's stand-in for a buffer copy that f16 storage puts off the 4-byte grid).
pub(crate) fn copy_values_step(
    ctx: &Context,
    src: Bind,
    src_offset: usize,
    dst: Bind,
    dst_offset: usize,
    n: usize,
) -> Result<Step> {
    let kernel = ctx
        .pipelines
        .get(ctx, &COPY_VALUES, &[(super::WG_SIZE, WG as f64)])?;
    let word = |v: usize, what: &str| {
        u32::try_from(v).map_err(|_| {
            crate::error::Error::Gpu(format!("copy of values: {what} {v} is over the u32 range"))
        })
    };
    Ok(Step::Dispatch {
        kernel,
        uniform: Uniform::of(&CopyValuesParams {
            n: word(n, "length")?,
            src_offset: word(src_offset, "source offset")?,
            dst_offset: word(dst_offset, "destination offset")?,
            _p0: 0,
        }),
        binds: vec![src, dst],
        workgroups: super::grid_1d(n, WG),
    })
}

/// The u16 → f32 depth kernel on `ctx` (compiled once per context by its pipeline cache).
pub(crate) fn depth_u16_kernel(ctx: &Context) -> Result<Arc<Kernel>> {
    ctx.pipelines
        .get(ctx, &DEPTH_U16, &[(super::WG_SIZE, WG as f64)])
}

/// The uniform bytes for converting `n` values at `divisor` (256 or 1000).
pub(crate) fn depth_u16_uniform(n: u32, divisor: f32) -> [u8; 16] {
    let p = DepthU16Params {
        n,
        divisor,
        _p0: 0,
        _p1: 0,
    };
    let mut out = [0u8; 16];
    out.copy_from_slice(bytemuck::bytes_of(&p));
    out
}
