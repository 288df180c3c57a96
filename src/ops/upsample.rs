//! placeholder, being written
use super::{BuildCtx, Op};
use crate::error::Result;
pub fn build_upsample_nearest(ctx: &BuildCtx) -> Result<Box<dyn Op>> { Err(ctx.err("not written yet")) }
pub fn build_upsample_bilinear(ctx: &BuildCtx) -> Result<Box<dyn Op>> { Err(ctx.err("not written yet")) }
