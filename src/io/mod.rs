//! Files: model files, and images / tensors given as inputs.

pub mod images;
pub mod model;
pub mod tensors;
