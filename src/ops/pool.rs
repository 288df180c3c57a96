//! placeholder, being written
use super::{BuildCtx, Op};
use crate::error::Result;
pub fn build_conf_max_pool2d(ctx: &BuildCtx) -> Result<Box<dyn Op>> { Err(ctx.err("not written yet")) }
pub fn build_max_pool2d(ctx: &BuildCtx) -> Result<Box<dyn Op>> { Err(ctx.err("not written yet")) }
