#![warn(missing_docs)]
//! Execution: a [`Model`] is a graph with its ops built and pipelines compiled, shared as an
//! `Arc`; a [`Session`] is a model planned for one set of input shapes, with every buffer and
//! bind group allocated, owning an `Arc` of its model. Inputs ([`Input`]) are read from the
//! caller's slices, outputs written into the caller's.

mod model;
mod plan;
mod session;
mod tune;

pub use model::{InputConventions, Model, ModelNode, TensorDecl};
pub use plan::MemoryPlan;
pub use session::{Input, NodeTime, PlannedTensor, Profile, ProfileClock, Session, Tensor};
