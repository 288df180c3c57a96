//! placeholder, being written
use super::{BuildCtx, Op};
use crate::error::Result;
pub fn build_pad(ctx: &BuildCtx) -> Result<Box<dyn Op>> { Err(ctx.err("not written yet")) }
