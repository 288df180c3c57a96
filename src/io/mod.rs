//! Files: model files, and images / tensors given as inputs.

pub mod calib;
pub mod images;
pub mod lidar;
pub mod model;
pub mod preview;
pub mod tensors;
