//! KITTI calibration files: `KEY: v v v …` lines (row-major matrices after the key).
//!
//! Two layouts give the LiDAR → camera-2 projection:
//! - KITTI object `calib/*.txt`: `P2` (3×4), `R0_rect` (3×3), `Tr_velo_to_cam` (3×4)
//!   (the tracking benchmark spells the last two `R_rect`, `Tr_velo_cam`; both are accepted);
//! - the raw-data pair `calib_velo_to_cam.txt` (`R` 3×3, `T` 3) and `calib_cam_to_cam.txt`
//!   (`R_rect_00` 3×3, `P_rect_02` 3×4, and `S_rect_02` = rectified image size W H).
//!
//! A point X (LiDAR frame, metres) maps to `P2 · R0 · Tr · [X 1]` = (x, y, w): pixel (x/w, y/w),
//! depth w = the point's z in camera 2's frame (= the rectified camera-0 z plus `P2[2][3]`, which
//! is 2.7 mm in KITTI).

use crate::error::{Error, Result};
use std::path::{Path, PathBuf};

pub type Mat34 = [[f64; 4]; 3];
pub type Mat33 = [[f64; 3]; 3];

/// The parsed `KEY: values` lines of one file (lines without a `:` and `#` comments are skipped).
#[derive(Clone, Debug)]
pub struct CalibFile {
    pub path: PathBuf,
    pub entries: Vec<(String, String)>,
}

impl CalibFile {
    pub fn read(path: &Path) -> Result<CalibFile> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Ok(CalibFile::parse(path, &text))
    }

    /// Parses text; `path` only labels errors.
    pub fn parse(path: &Path, text: &str) -> CalibFile {
        let entries = text
            .lines()
            .map(str::trim)
            .filter(|l| !l.starts_with('#'))
            .filter_map(|l| l.split_once(':'))
            .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
            .collect();
        CalibFile {
            path: path.to_path_buf(),
            entries,
        }
    }

    /// The first of `keys` present.
    fn find(&self, keys: &[&str]) -> Option<&str> {
        keys.iter().find_map(|k| {
            self.entries
                .iter()
                .find(|(ek, _)| ek == k)
                .map(|(_, v)| v.as_str())
        })
    }

    pub fn has(&self, key: &str) -> bool {
        self.find(&[key]).is_some()
    }

    /// Exactly `n` numbers under the first of `keys` present; errors name the file and `keys[0]`.
    pub fn numbers(&self, keys: &[&str], n: usize) -> Result<Vec<f64>> {
        let key = keys[0];
        let text = self.find(keys).ok_or_else(|| {
            let also = if keys.len() > 1 {
                format!(" (nor {})", keys[1..].join(", "))
            } else {
                String::new()
            };
            Error::io(&self.path, format!("calibration key '{key}'{also} missing"))
        })?;
        let values: Vec<f64> = text
            .split_whitespace()
            .map(|t| {
                t.parse::<f64>().map_err(|_| {
                    Error::io(
                        &self.path,
                        format!("calibration key '{key}': '{t}' is not a number"),
                    )
                })
            })
            .collect::<Result<_>>()?;
        if values.len() != n {
            return Err(Error::io(
                &self.path,
                format!(
                    "calibration key '{key}' has {} values, expected {n}",
                    values.len()
                ),
            ));
        }
        if let Some(v) = values.iter().find(|v| !v.is_finite()) {
            return Err(Error::io(
                &self.path,
                format!("calibration key '{key}': {v} is not finite"),
            ));
        }
        Ok(values)
    }

    pub fn mat34(&self, keys: &[&str]) -> Result<Mat34> {
        let v = self.numbers(keys, 12)?;
        Ok(std::array::from_fn(|r| {
            std::array::from_fn(|c| v[4 * r + c])
        }))
    }

    pub fn mat33(&self, keys: &[&str]) -> Result<Mat33> {
        let v = self.numbers(keys, 9)?;
        Ok(std::array::from_fn(|r| {
            std::array::from_fn(|c| v[3 * r + c])
        }))
    }

    /// `S_rect_02: W H` where present and sensible.
    pub fn rect_size_02(&self) -> Option<(usize, usize)> {
        let v = self.numbers(&["S_rect_02"], 2).ok()?;
        let (w, h) = (v[0].round(), v[1].round());
        (w >= 1.0 && h >= 1.0 && w < 1e6 && h < 1e6).then_some((w as usize, h as usize))
    }
}

/// LiDAR → camera 2 calibration.
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    /// Rectified projection of camera 2.
    pub p2: Mat34,
    /// Rectifying rotation of camera 0.
    pub r0_rect: Mat33,
    /// LiDAR → camera 0 (unrectified).
    pub tr_velo_to_cam: Mat34,
    /// Rectified image size (W, H) where the file says (`S_rect_02`).
    pub image_size: Option<(usize, usize)>,
}

impl Calibration {
    /// A KITTI object-benchmark `calib/*.txt`.
    pub fn from_object_file(path: &Path) -> Result<Calibration> {
        let f = CalibFile::read(path)?;
        Calibration::from_object(&f)
    }

    pub fn from_object(f: &CalibFile) -> Result<Calibration> {
        Ok(Calibration {
            p2: f.mat34(&["P2"])?,
            r0_rect: f.mat33(&["R0_rect", "R_rect"])?,
            tr_velo_to_cam: f.mat34(&["Tr_velo_to_cam", "Tr_velo_cam"])?,
            image_size: f.rect_size_02(),
        })
    }

    /// The raw-data pair `calib_velo_to_cam.txt` + `calib_cam_to_cam.txt`.
    pub fn from_raw_files(velo_to_cam: &Path, cam_to_cam: &Path) -> Result<Calibration> {
        Calibration::from_raw(
            &CalibFile::read(velo_to_cam)?,
            &CalibFile::read(cam_to_cam)?,
        )
    }

    pub fn from_raw(velo_to_cam: &CalibFile, cam_to_cam: &CalibFile) -> Result<Calibration> {
        let r = velo_to_cam.mat33(&["R"])?;
        let t = velo_to_cam.numbers(&["T"], 3)?;
        Ok(Calibration {
            p2: cam_to_cam.mat34(&["P_rect_02"])?,
            r0_rect: cam_to_cam.mat33(&["R_rect_00"])?,
            tr_velo_to_cam: std::array::from_fn(|i| [r[i][0], r[i][1], r[i][2], t[i]]),
            image_size: cam_to_cam.rect_size_02(),
        })
    }

    /// Picks the layout: with `cam_to_cam`, `calib` is the raw `calib_velo_to_cam.txt`; without,
    /// an object-format file (or, when it has `R`/`T` but no `Tr_velo_to_cam`, an error saying
    /// the camera file is needed).
    pub fn load(calib: &Path, cam_to_cam: Option<&Path>) -> Result<Calibration> {
        let f = CalibFile::read(calib)?;
        match cam_to_cam {
            Some(c) => Calibration::from_raw(&f, &CalibFile::read(c)?),
            None if !f.has("Tr_velo_to_cam") && !f.has("Tr_velo_cam") && f.has("R") && f.has("T") => Err(Error::io(
                calib,
                "looks like a raw calib_velo_to_cam.txt (R, T): give the camera file too (--calib-cam calib_cam_to_cam.txt)",
            )),
            None => Calibration::from_object(&f),
        }
    }

    /// `R0_rect · Tr_velo_to_cam`: LiDAR → rectified camera 0.
    pub fn velo_to_rect(&self) -> Mat34 {
        std::array::from_fn(|i| {
            std::array::from_fn(|j| {
                (0..3)
                    .map(|k| self.r0_rect[i][k] * self.tr_velo_to_cam[k][j])
                    .sum::<f64>()
            })
        })
    }

    /// `P2 · R0_rect · Tr_velo_to_cam`: LiDAR → camera-2 pixels (homogeneous).
    pub fn projection(&self) -> Mat34 {
        let a = self.velo_to_rect();
        std::array::from_fn(|i| {
            std::array::from_fn(|j| {
                (0..3).map(|k| self.p2[i][k] * a[k][j]).sum::<f64>()
                    + if j == 3 { self.p2[i][3] } else { 0.0 }
            })
        })
    }
}
