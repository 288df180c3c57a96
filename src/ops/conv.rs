//! placeholder, being written
use super::{BuildCtx, Op};
use crate::error::Result;
pub fn build_conv2d(ctx: &BuildCtx) -> Result<Box<dyn Op>> { Err(ctx.err("conv2d kernel not written yet")) }
