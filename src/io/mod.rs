//! Files: model files, depth maps (KITTI PNG, EXR, ROS), colour images, tensors, previews,
//! calibration, Velodyne scans, and the crops and padding applied to images.

pub mod calib;
pub mod crop;
pub mod depth;
pub mod images;
pub mod lidar;
pub mod model;
pub mod preview;
pub mod tensors;
