//! Velodyne scans: KITTI `.bin` files (little-endian float32 records x, y, z, reflectance, metres,
//! LiDAR frame) and their projection into a camera as a sparse depth map.
//!
//! Projection rule: with M = P2 · R0_rect · Tr_velo_to_cam (see [`crate::io::calib`]),
//! (x, y, w) = M · [X 1]; the depth is w (camera-2 z). Points with w ≤ 0 (behind the camera) are
//! dropped. The pixel is the one whose centre is nearest: column = floor(x/w + 0.5),
//! row = floor(y/w + 0.5) (pixel centres at integer coordinates, as KITTI's P matrices assume);
//! points outside the image are dropped. (Some KITTI tooling subtracts 1 after rounding, a MATLAB
//! leftover; that shifts the map by one pixel and does not change its density.) Several points on
//! one pixel: the nearest wins. Depths beyond what a KITTI uint16 PNG holds (65535/256 m) and
//! non-finite points are dropped.

use crate::error::{Error, Result};
use crate::exec::Tensor;
use crate::io::calib::Mat34;
use std::path::Path;

/// One LiDAR return: x, y, z (metres, LiDAR frame), reflectance.
pub type Point = [f32; 4];

/// Largest depth a KITTI uint16 depth PNG can hold.
pub const MAX_PNG_DEPTH: f64 = 65535.0 / 256.0;

/// Reads a KITTI Velodyne `.bin` scan.
pub fn read_velodyne_bin(path: &Path) -> Result<Vec<Point>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_velodyne_bin(&bytes, path)
}

/// Parses the bytes of a `.bin` scan; `path` only labels errors.
pub fn parse_velodyne_bin(bytes: &[u8], path: &Path) -> Result<Vec<Point>> {
    if bytes.len() % 16 != 0 {
        return Err(Error::io(
            path,
            format!("{} bytes is not a multiple of 16: not a Velodyne scan of float32 (x, y, z, reflectance) records", bytes.len()),
        ));
    }
    Ok(bytes
        .chunks_exact(16)
        .map(|r| {
            std::array::from_fn(|i| {
                f32::from_le_bytes([r[4 * i], r[4 * i + 1], r[4 * i + 2], r[4 * i + 3]])
            })
        })
        .collect())
}

/// Encodes points as a `.bin` scan.
pub fn velodyne_bin_bytes(points: &[Point]) -> Vec<u8> {
    points
        .iter()
        .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
        .collect()
}

/// What happened to the points of a projection.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ProjectStats {
    pub points: usize,
    /// In front of the camera (w > 0, finite, within the PNG depth range).
    pub in_front: usize,
    /// … and inside the image.
    pub in_image: usize,
    /// Pixels with a depth (≤ in_image: the nearest point per pixel wins).
    pub pixels: usize,
}

impl ProjectStats {
    /// Fraction of the image's pixels that got a depth.
    pub fn density(&self, w: usize, h: usize) -> f64 {
        self.pixels as f64 / (w * h).max(1) as f64
    }
}

/// The pixel (column, row) and depth of point `x` under `m`, or None when it is behind the camera,
/// outside the `w × h` image, non-finite or too far for a depth PNG.
#[inline]
pub fn project_point(m: &Mat34, x: [f64; 3], w: usize, h: usize) -> Option<(usize, usize, f64)> {
    let row = |r: &[f64; 4]| r[0] * x[0] + r[1] * x[1] + r[2] * x[2] + r[3];
    let (px, py, pw) = (row(&m[0]), row(&m[1]), row(&m[2]));
    if !(pw > 0.0 && pw <= MAX_PNG_DEPTH) {
        return None;
    }
    let (u, v) = ((px / pw + 0.5).floor(), (py / pw + 0.5).floor());
    if !(u >= 0.0 && v >= 0.0 && u < w as f64 && v < h as f64) {
        return None;
    }
    Some((u as usize, v as usize, pw))
}

/// Projects points (`[x, y, z]` in the frame `m` expects) into a `w × h` sparse depth map
/// `[1, 1, h, w]` (metres, 0 = no point), nearest point per pixel.
pub fn project_points<I: IntoIterator<Item = [f64; 3]>>(
    points: I,
    m: &Mat34,
    w: usize,
    h: usize,
) -> (Tensor, ProjectStats) {
    let mut depth = vec![f64::INFINITY; w * h];
    let mut stats = ProjectStats::default();
    for x in points {
        stats.points += 1;
        let row = |r: &[f64; 4]| r[0] * x[0] + r[1] * x[1] + r[2] * x[2] + r[3];
        let pw = row(&m[2]);
        if !(pw > 0.0 && pw <= MAX_PNG_DEPTH && x.iter().all(|v| v.is_finite())) {
            continue;
        }
        stats.in_front += 1;
        if let Some((u, v, d)) = project_point(m, x, w, h) {
            stats.in_image += 1;
            let cell = &mut depth[v * w + u];
            if d < *cell {
                *cell = d;
            }
        }
    }
    stats.pixels = depth.iter().filter(|d| d.is_finite()).count();
    let data = depth
        .into_iter()
        .map(|d| if d.is_finite() { d as f32 } else { 0.0 })
        .collect();
    (
        Tensor {
            shape: vec![1, 1, h, w],
            data,
        },
        stats,
    )
}

/// Projects a scan (LiDAR frame) with `m` = [`crate::io::calib::Calibration::projection`].
pub fn project_scan(points: &[Point], m: &Mat34, w: usize, h: usize) -> (Tensor, ProjectStats) {
    project_points(
        points
            .iter()
            .map(|p| [p[0] as f64, p[1] as f64, p[2] as f64]),
        m,
        w,
        h,
    )
}
