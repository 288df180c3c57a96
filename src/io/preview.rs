//! False-colour previews of depth maps: the picture a person looks at first.
//!
//! [`preview_strip`] stacks, top to bottom: the sparse input (each measurement dilated so it is
//! visible), the completed depth, and — with ground truth — the absolute error on the
//! ground-truth pixels. Depth panels share one colour scale: near = red, far = blue (the Turbo
//! colormap from 1 at 0 m to 0 at `far`, `far` = the 99th percentile of the completed depth);
//! the error panel maps 0 m (blue) to [`ERROR_SCALE_M`] and more (red). Pixels without a value
//! are black. Panels are separated by a grey band.

use crate::error::{Error, Result};
use crate::exec::Tensor;
use std::io::Cursor;

/// The absolute error (metres) shown as the top of the error panel's colour scale.
pub const ERROR_SCALE_M: f32 = 1.0;

const SEPARATOR_ROWS: usize = 4;
const SEPARATOR_GREY: u8 = 96;

/// The Turbo colormap (Mikhail, Google AI, 2019) at `x` in 0–1 (clamped), as 8-bit RGB, through
/// its published degree-5 polynomial approximation (Ruofei Du).
pub fn turbo(x: f32) -> [u8; 3] {
    let x = if x.is_finite() {
        x.clamp(0.0, 1.0) as f64
    } else {
        0.0
    };
    let poly = |c: [f64; 6]| c.iter().rev().fold(0.0, |acc, &k| acc * x + k);
    let r = poly([
        0.13572138,
        4.61539260,
        -42.66032258,
        132.13108234,
        -152.94239396,
        59.28637943,
    ]);
    let g = poly([
        0.09140261,
        2.19418839,
        4.84296658,
        -14.18503333,
        4.27729857,
        2.82956604,
    ]);
    let b = poly([
        0.10667330,
        12.64194608,
        -60.58204836,
        110.36276771,
        -89.90310912,
        27.34824973,
    ]);
    let q = |v: f64| (v.clamp(0.0, 1.0) * 255.0).round() as u8;
    [q(r), q(g), q(b)]
}

/// [`turbo`] sampled at `LUT_SIZE` points, for colouring whole images.
const LUT_SIZE: usize = 1024;

fn turbo_lut() -> Vec<[u8; 3]> {
    (0..LUT_SIZE)
        .map(|i| turbo(i as f32 / (LUT_SIZE - 1) as f32))
        .collect()
}

fn lut_colour(lut: &[[u8; 3]], x: f32) -> [u8; 3] {
    let x = if x.is_finite() {
        x.clamp(0.0, 1.0)
    } else {
        0.0
    };
    lut[(x * (LUT_SIZE - 1) as f32).round() as usize]
}

fn valid(d: f32) -> bool {
    d > 0.0 && d.is_finite()
}

/// Dilates a sparse `h × w` depth map so single measurements become visible: an empty pixel takes
/// the nearest depth (the minimum) among the valid pixels within `radius` (Chebyshev distance).
pub fn dilate_sparse(depth: &[f32], h: usize, w: usize, radius: usize) -> Vec<f32> {
    // Separable min over valid pixels: rows, then columns. Empty = +inf during the passes.
    let big = f32::INFINITY;
    let src: Vec<f32> = depth
        .iter()
        .map(|&d| if valid(d) { d } else { big })
        .collect();
    let mut rows = vec![big; h * w];
    for y in 0..h {
        for x in 0..w {
            let (a, b) = (x.saturating_sub(radius), (x + radius).min(w - 1));
            rows[y * w + x] = src[y * w + a..=y * w + b]
                .iter()
                .copied()
                .fold(big, f32::min);
        }
    }
    let mut out = vec![0f32; h * w];
    for y in 0..h {
        let (a, b) = (y.saturating_sub(radius), (y + radius).min(h - 1));
        for x in 0..w {
            let own = depth[y * w + x];
            let m = (a..=b).map(|yy| rows[yy * w + x]).fold(big, f32::min);
            out[y * w + x] = if valid(own) {
                own
            } else if m.is_finite() {
                m
            } else {
                0.0
            };
        }
    }
    out
}

/// The `q`-quantile (0–1) of the valid values, or `None` when there are none.
fn quantile(values: &[f32], q: f64) -> Option<f32> {
    let mut v: Vec<f32> = values.iter().copied().filter(|&d| valid(d)).collect();
    if v.is_empty() {
        return None;
    }
    let k = ((v.len() - 1) as f64 * q).round() as usize;
    let (_, x, _) = v.select_nth_unstable_by(k, f32::total_cmp);
    Some(*x)
}

fn hw(t: &Tensor, what: &str) -> Result<(usize, usize)> {
    match t.shape.as_slice() {
        [1, 1, h, w] => Ok((*h, *w)),
        s => Err(Error::input(
            what,
            format!("a preview needs one depth map [1, 1, H, W], got {s:?}"),
        )),
    }
}

/// Builds the preview strip as an RGB image (`w` × (2 or 3 panels + separators)). `gt` adds the
/// error panel; all maps must have the same size.
pub fn preview_strip(
    sparse: &Tensor,
    pred: &Tensor,
    gt: Option<&Tensor>,
) -> Result<image::RgbImage> {
    let (h, w) = hw(pred, "completed depth")?;
    for (t, what) in [(Some(sparse), "sparse input"), (gt, "ground truth")] {
        if let Some(t) = t {
            if hw(t, what)? != (h, w) {
                return Err(Error::input(
                    what,
                    format!("is {:?}, the completed depth [1, 1, {h}, {w}]", t.shape),
                ));
            }
        }
    }
    let far = quantile(&pred.data, 0.99)
        .or_else(|| quantile(&sparse.data, 0.99))
        .unwrap_or(1.0)
        .max(1e-3);
    let lut = turbo_lut();
    let colour = |x: f32| lut_colour(&lut, x);
    let depth_colour = |d: f32| {
        if valid(d) {
            colour(1.0 - d / far)
        } else {
            [0, 0, 0]
        }
    };
    let radius = (w.max(h) / 600).max(1);
    let sparse_big = dilate_sparse(&sparse.data, h, w, radius);
    let mut panels: Vec<Vec<[u8; 3]>> = vec![
        sparse_big.iter().map(|&d| depth_colour(d)).collect(),
        pred.data.iter().map(|&d| depth_colour(d)).collect(),
    ];
    if let Some(g) = gt {
        panels.push(
            pred.data
                .iter()
                .zip(&g.data)
                .map(|(&p, &g)| {
                    if valid(g) {
                        colour(if valid(p) {
                            (p - g).abs() / ERROR_SCALE_M
                        } else {
                            1.0
                        })
                    } else {
                        [0, 0, 0]
                    }
                })
                .collect(),
        );
    }
    let total_h = panels.len() * h + (panels.len() - 1) * SEPARATOR_ROWS;
    let mut raw = vec![SEPARATOR_GREY; total_h * w * 3];
    for (k, panel) in panels.iter().enumerate() {
        let start = k * (h + SEPARATOR_ROWS) * w * 3;
        for (dst, c) in raw[start..start + h * w * 3].chunks_exact_mut(3).zip(panel) {
            dst.copy_from_slice(c);
        }
    }
    image::RgbImage::from_raw(w as u32, total_h as u32, raw)
        .ok_or_else(|| Error::input("preview", "image buffer size mismatch"))
}

/// [`preview_strip`] encoded as PNG bytes.
pub fn preview_png(sparse: &Tensor, pred: &Tensor, gt: Option<&Tensor>) -> Result<Vec<u8>> {
    let img = preview_strip(sparse, pred, gt)?;
    let mut bytes = Cursor::new(Vec::new());
    img.write_to(&mut bytes, image::ImageFormat::Png)
        .map_err(|e| Error::input("preview", format!("cannot encode PNG: {e}")))?;
    Ok(bytes.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turbo_runs_blue_to_green_to_red() {
        let (lo, mid, hi) = (turbo(0.1), turbo(0.5), turbo(1.0));
        assert!(lo[2] > lo[0] && lo[2] > lo[1], "{lo:?}");
        assert!(mid[1] > mid[0] && mid[1] > mid[2], "{mid:?}");
        assert!(hi[0] > hi[1] && hi[0] > hi[2], "{hi:?}");
        assert_eq!(turbo(-3.0), turbo(0.0));
        assert_eq!(turbo(f32::NAN), turbo(0.0));
        assert_eq!(turbo(7.0), hi);
    }

    #[test]
    fn dilate_sparse_spreads_the_nearest_point() {
        let mut d = vec![0f32; 25];
        d[12] = 5.0;
        d[0] = 9.0;
        let out = dilate_sparse(&d, 5, 5, 1);
        assert_eq!(out[6], 5.0, "the nearer of 9 and 5, both within reach");
        assert_eq!(out[1], 9.0);
        assert_eq!(out[0], 9.0, "a valid pixel keeps its value");
        assert_eq!(out[4], 0.0);
    }

    #[test]
    fn preview_strip_stacks_panels() {
        let t = |v: f32| Tensor::new(vec![1, 1, 6, 8], vec![v; 48]).unwrap();
        let img = preview_strip(&t(0.0), &t(10.0), Some(&t(10.0))).unwrap();
        assert_eq!(
            (img.width(), img.height()),
            (8, 3 * 6 + 2 * SEPARATOR_ROWS as u32)
        );
        assert_eq!(
            img.get_pixel(0, 0).0,
            [0, 0, 0],
            "empty sparse input is black"
        );
        assert_eq!(img.get_pixel(0, 6).0, [SEPARATOR_GREY; 3]);
        assert_eq!(
            img.get_pixel(0, 2 * 6 + 2 * SEPARATOR_ROWS as u32).0,
            turbo(0.0),
            "zero error"
        );
        assert_eq!(
            img.get_pixel(7, 6 + SEPARATOR_ROWS as u32).0,
            turbo(0.0),
            "the far end of the depth scale"
        );
        assert!(preview_strip(&t(0.0), &t(1.0), Some(&Tensor::zeros(vec![1, 1, 2, 2]))).is_err());
    }
}
