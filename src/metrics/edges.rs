//! Depth-boundary errors of the iBims-1 benchmark (Koch et al., "Evaluation of CNN-based
//! Single-Image Depth Estimation Methods", ECCV Workshops 2018), as depth-completion papers report
//! them on NYUv2: ε_acc (accuracy) and ε_comp (completeness), in pixels, between the Canny edges of
//! the ground truth and those of the prediction (`depthc eval --edges`).
//!
//! Edges of one depth map ([`depth_edges`]), every step exact integer arithmetic after the
//! normalisation, so that OpenCV reproduces the map pixel for pixel
//! (`weights-format/tools/edges_opencv.py`):
//!
//! 1. **Valid pixels**: depth > 0 and finite. The map is normalised over them,
//!    n = (d − min) / (max − min) in f64 (a map with one depth value has no edges), and quantised
//!    to 16 bits, q = ⌊n · 65535 + ½⌋. Invalid pixels are not read by any later step.
//! 2. **Pre-blur**: a normalised (masked) convolution with the 9-tap binomial kernel
//!    [1, 8, 28, 56, 70, 56, 28, 8, 1] / 256 along rows and columns — variance 2, the discrete
//!    Gaussian of iBims' σ = √2 — over the valid pixels only: s = Σ k·q·valid / Σ k·valid (outside
//!    the image counts as invalid), rounded half up to 8 bits: ⌊(510·num + 65535·den) /
//!    (131070·den)⌋.
//! 3. **Gradients**: 3×3 Sobel (OpenCV's aperture 3: [−1, 0, 1] ⊗ [1, 2, 1]ᵀ, x right, y down) of
//!    the 8-bit map at the pixels whose 3×3 neighbourhood is valid and inside the image; every
//!    other pixel gets gradient 0, so it is never an edge and never links edges in step 5.
//! 4. **Non-maximum suppression** as OpenCV's `Canny` with `L2gradient`: |∇|² = dx² + dy²; a pixel
//!    is a candidate when |∇|² > ⌊25.5²⌋ = 650 (|∇| > 25.5 = 0.1 of the 8-bit range, iBims' low
//!    threshold 0.1 on [0, 1]) and a maximum along its gradient direction quantised to 4 sectors
//!    by tan 22.5° in fixed point (13573 / 2¹⁵): horizontal `m > left && m >= right`, vertical
//!    `m > up && m >= down`, diagonal (the one the signs of dx·dy give) strictly greater than both.
//!    Magnitudes outside the image are 0.
//! 5. **Hysteresis**: candidates with |∇|² > 51² = 2601 (0.2: iBims' high threshold) are edges,
//!    and so is every candidate 8-connected to an edge through candidates.
//!
//! Errors of a prediction against the ground truth ([`edge_errors`]): D_gt, D_pred = exact
//! Euclidean distance transforms to the nearest ground-truth / predicted edge pixel
//! ([`distance_transform`]: Felzenszwalb–Huttenlocher, as OpenCV's `DIST_L2` + `DIST_MASK_PRECISE`);
//! ε_acc = mean D_gt over the predicted edge pixels with D_gt < 10 (iBims' truncation: predicted
//! edges farther from every ground-truth edge are not counted), ε_comp = mean D_pred over the
//! ground-truth edge pixels. When no predicted edge is within 10 px of a ground-truth edge, both
//! are 10, as iBims sets them. This is the authors' evaluation script (Koch's "Ibims Evaluation
//! Script v0.9", `compute_depth_boundary_error`, thresholds 0.1 / 0.2). A ground truth without edges has
//! no errors (an [`Error`] naming that: the frame is left out of the mean).
//!
//! Deliberate differences from that script: it takes hand-labelled ground-truth edges (NYUv2's raw
//! frames have none: here the ground truth's Canny edges, as for the prediction), and runs
//! skimage's Canny on the float map (a sampled Gaussian, σ = √2, truncated at 4σ) where this is
//! the binomial kernel in integers on 16-bit data and OpenCV's Canny on 8 bits. Later adaptations
//! (SharpNet's NYUv2-OC evaluation, thresholds 0.15 / 0.3) average the truncated distances of both
//! edge sets as ε_comp; not this one.

use crate::error::{Error, Result};
use crate::exec::Tensor;

/// iBims' distance truncation (`max_dist_thr`), pixels.
pub const TRUNCATION_PX: f64 = 10.0;
/// Canny's low threshold on the gradient magnitude of the 8-bit map: 0.1 of its range.
pub const LOW_THRESHOLD: f64 = 0.1 * 255.0;
/// Canny's high threshold: 0.2 of the range.
pub const HIGH_THRESHOLD: f64 = 0.2 * 255.0;
/// The pre-blur, a binomial kernel of variance 2 (σ = √2); its taps sum to 256.
pub const BLUR_TAPS: [i64; 9] = [1, 8, 28, 56, 70, 56, 28, 8, 1];

/// A boolean map of one image, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct EdgeMap {
    pub height: usize,
    pub width: usize,
    pub edges: Vec<bool>,
}

impl EdgeMap {
    pub fn count(&self) -> usize {
        self.edges.iter().filter(|&&e| e).count()
    }
}

/// The errors of one frame. Units in the field names.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct EdgeMetrics {
    /// ε_acc: mean distance of the predicted edge pixels within 10 px of a ground-truth edge to it.
    pub acc_px: f64,
    /// ε_comp: mean distance of the ground-truth edge pixels to the nearest predicted edge.
    pub comp_px: f64,
    pub gt_edge_pixels: usize,
    pub pred_edge_pixels: usize,
    /// Predicted edge pixels within 10 px of a ground-truth edge (those ε_acc averages).
    pub pred_edge_pixels_near_gt: usize,
}

/// The plain mean over frames of ε_acc and ε_comp.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct EdgeMean {
    pub frames: usize,
    pub acc_px: f64,
    pub comp_px: f64,
}

fn depth_hw(t: &Tensor, what: &str) -> Result<(usize, usize)> {
    match t.shape.as_slice() {
        [1, 1, h, w] | [1, h, w] | [h, w] => Ok((*h, *w)),
        s => Err(Error::input(
            what,
            format!("expected one depth map [1, 1, H, W], got shape {s:?}"),
        )),
    }
}

/// Step 1: the valid pixels and the map normalised over them, quantised to 16 bits (0 where
/// invalid). A map with fewer than two distinct valid depths is all zeros.
pub fn normalise_u16(depth: &[f32]) -> (Vec<u16>, Vec<bool>) {
    let valid: Vec<bool> = depth.iter().map(|&d| super::is_valid(d)).collect();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (&d, _) in depth.iter().zip(&valid).filter(|(_, &v)| v) {
        lo = lo.min(d as f64);
        hi = hi.max(d as f64);
    }
    let q = depth
        .iter()
        .zip(&valid)
        .map(|(&d, &v)| {
            if !v || hi <= lo {
                return 0;
            }
            // This order of operations is the reference script's: both round identically.
            ((d as f64 - lo) / (hi - lo) * 65535.0 + 0.5).floor() as u16
        })
        .collect();
    (q, valid)
}

/// Step 2: the masked binomial blur of the 16-bit map over its valid pixels, rounded to 8 bits
/// (0 where no valid pixel is within 4 px).
pub fn smooth_u8(q: &[u16], valid: &[bool], h: usize, w: usize) -> Vec<u8> {
    let r = BLUR_TAPS.len() / 2;
    // Row pass of q·valid and of valid; then the column pass of both.
    let mut num_row = vec![0i64; h * w];
    let mut den_row = vec![0i64; h * w];
    for y in 0..h {
        for x in 0..w {
            let (mut n, mut d) = (0i64, 0i64);
            for (t, &k) in BLUR_TAPS.iter().enumerate() {
                let Some(xx) = (x + t).checked_sub(r).filter(|&xx| xx < w) else {
                    continue;
                };
                let i = y * w + xx;
                if valid[i] {
                    n += k * q[i] as i64;
                    d += k;
                }
            }
            num_row[y * w + x] = n;
            den_row[y * w + x] = d;
        }
    }
    let mut out = vec![0u8; h * w];
    for y in 0..h {
        for x in 0..w {
            let (mut n, mut d) = (0i64, 0i64);
            for (t, &k) in BLUR_TAPS.iter().enumerate() {
                let Some(yy) = (y + t).checked_sub(r).filter(|&yy| yy < h) else {
                    continue;
                };
                n += k * num_row[yy * w + x];
                d += k * den_row[yy * w + x];
            }
            if d > 0 {
                out[y * w + x] = ((510 * n + 65535 * d) / (131070 * d)) as u8;
            }
        }
    }
    out
}

/// The pixels whose 3×3 neighbourhood lies inside the image and is valid.
pub fn gradient_mask(valid: &[bool], h: usize, w: usize) -> Vec<bool> {
    let mut m = vec![false; h * w];
    for y in 1..h.saturating_sub(1) {
        for x in 1..w.saturating_sub(1) {
            m[y * w + x] = (y - 1..=y + 1).all(|yy| (x - 1..=x + 1).all(|xx| valid[yy * w + xx]));
        }
    }
    m
}

/// Step 3: the Sobel derivatives (dx, dy) of the 8-bit map on `mask`, 0 elsewhere.
pub fn sobel(img: &[u8], mask: &[bool], h: usize, w: usize) -> (Vec<i32>, Vec<i32>) {
    let mut dx = vec![0i32; h * w];
    let mut dy = vec![0i32; h * w];
    let at = |y: usize, x: usize| img[y * w + x] as i32;
    for y in 0..h {
        for x in 0..w {
            if !mask[y * w + x] {
                continue;
            }
            // The mask keeps (y, x) off the image border: every neighbour exists.
            dx[y * w + x] = (at(y - 1, x + 1) + 2 * at(y, x + 1) + at(y + 1, x + 1))
                - (at(y - 1, x - 1) + 2 * at(y, x - 1) + at(y + 1, x - 1));
            dy[y * w + x] = (at(y + 1, x - 1) + 2 * at(y + 1, x) + at(y + 1, x + 1))
                - (at(y - 1, x - 1) + 2 * at(y - 1, x) + at(y - 1, x + 1));
        }
    }
    (dx, dy)
}

/// Steps 4 and 5: OpenCV's Canny (L2 magnitude) from given derivatives, thresholds on |∇|.
pub fn canny_from_gradients(
    dx: &[i32],
    dy: &[i32],
    h: usize,
    w: usize,
    low: f64,
    high: f64,
) -> Vec<bool> {
    // OpenCV compares squared magnitudes with the floor of the squared thresholds.
    let low = (low.max(0.0).powi(2)).floor() as i64;
    let high = (high.max(0.0).powi(2)).floor() as i64;
    let mag: Vec<i64> = dx
        .iter()
        .zip(dy)
        .map(|(&a, &b)| a as i64 * a as i64 + b as i64 * b as i64)
        .collect();
    let m_at = |y: isize, x: isize| -> i64 {
        if y < 0 || x < 0 || y >= h as isize || x >= w as isize {
            0
        } else {
            mag[y as usize * w + x as usize]
        }
    };
    // round(tan 22.5° · 2^15), OpenCV's fixed-point sector bound.
    const TG22: i64 = 13573;
    // 0: candidate, 1: not an edge, 2: edge.
    let mut map = vec![1u8; h * w];
    let mut stack = Vec::new();
    for y in 0..h as isize {
        for x in 0..w as isize {
            let i = y as usize * w + x as usize;
            let m = mag[i];
            if m <= low {
                continue;
            }
            let (xs, ys) = (dx[i] as i64, dy[i] as i64);
            let ax = xs.abs();
            let ay = ys.abs() << 15;
            let tg22x = ax * TG22;
            let is_max = if ay < tg22x {
                m > m_at(y, x - 1) && m >= m_at(y, x + 1)
            } else if ay > tg22x + (ax << 16) {
                m > m_at(y - 1, x) && m >= m_at(y + 1, x)
            } else {
                let s = if (xs < 0) != (ys < 0) { -1 } else { 1 };
                m > m_at(y - 1, x - s) && m > m_at(y + 1, x + s)
            };
            if is_max {
                if m > high {
                    map[i] = 2;
                    stack.push(i);
                } else {
                    map[i] = 0;
                }
            }
        }
    }
    while let Some(i) = stack.pop() {
        let (y, x) = ((i / w) as isize, (i % w) as isize);
        for (oy, ox) in [
            (-1, -1),
            (-1, 0),
            (-1, 1),
            (0, -1),
            (0, 1),
            (1, -1),
            (1, 0),
            (1, 1),
        ] {
            let (yy, xx) = (y + oy, x + ox);
            if yy < 0 || xx < 0 || yy >= h as isize || xx >= w as isize {
                continue;
            }
            let j = yy as usize * w + xx as usize;
            if map[j] == 0 {
                map[j] = 2;
                stack.push(j);
            }
        }
    }
    map.into_iter().map(|v| v == 2).collect()
}

/// The Canny edges of one depth map (steps 1–5 of the module doc) with the given thresholds on
/// the gradient magnitude of the 8-bit map ([`LOW_THRESHOLD`], [`HIGH_THRESHOLD`]).
pub fn depth_edges_with(depth: &Tensor, low: f64, high: f64) -> Result<EdgeMap> {
    let (h, w) = depth_hw(depth, "depth")?;
    let (q, valid) = normalise_u16(&depth.data);
    let img = smooth_u8(&q, &valid, h, w);
    let mask = gradient_mask(&valid, h, w);
    let (dx, dy) = sobel(&img, &mask, h, w);
    Ok(EdgeMap {
        height: h,
        width: w,
        edges: canny_from_gradients(&dx, &dy, h, w, low, high),
    })
}

/// [`depth_edges_with`] iBims' thresholds.
pub fn depth_edges(depth: &Tensor) -> Result<EdgeMap> {
    depth_edges_with(depth, LOW_THRESHOLD, HIGH_THRESHOLD)
}

/// The squared distance transform of one line in place (Felzenszwalb & Huttenlocher 2012): f[i]
/// becomes min_j (f[j] + (i − j)²); infinite entries are no sites.
fn edt_1d(f: &mut [f64], v: &mut Vec<usize>, z: &mut Vec<f64>, out: &mut Vec<f64>) {
    let n = f.len();
    v.clear();
    z.clear();
    let inter = |f: &[f64], a: usize, b: usize| -> f64 {
        // The intersection of the parabolas rooted at a < b.
        ((f[b] + (b * b) as f64) - (f[a] + (a * a) as f64)) / (2.0 * (b - a) as f64)
    };
    for q in 0..n {
        if !f[q].is_finite() {
            continue;
        }
        while let Some(&p) = v.last() {
            let s = inter(f, p, q);
            if v.len() > 1 && s <= z[z.len() - 1] {
                v.pop();
                z.pop();
            } else {
                z.push(s);
                break;
            }
        }
        v.push(q);
    }
    if v.is_empty() {
        return;
    }
    // z[k] is the left end of parabola v[k + 1]'s interval.
    out.clear();
    let mut k = 0;
    for q in 0..n {
        while k < z.len() && z[k] < q as f64 {
            k += 1;
        }
        let p = v[k];
        let d = q as f64 - p as f64;
        out.push(d * d + f[p]);
    }
    f.copy_from_slice(out);
}

/// The exact Euclidean distance of every pixel to the nearest `true` pixel of `sites`
/// (0 on a site; +∞ everywhere when there is none).
pub fn distance_transform(sites: &[bool], h: usize, w: usize) -> Vec<f64> {
    let mut d: Vec<f64> = sites
        .iter()
        .map(|&s| if s { 0.0 } else { f64::INFINITY })
        .collect();
    let (mut v, mut z, mut out) = (Vec::new(), Vec::new(), Vec::new());
    let mut col = vec![0f64; h];
    for x in 0..w {
        for y in 0..h {
            col[y] = d[y * w + x];
        }
        edt_1d(&mut col, &mut v, &mut z, &mut out);
        for y in 0..h {
            d[y * w + x] = col[y];
        }
    }
    for row in d.chunks_mut(w.max(1)) {
        edt_1d(row, &mut v, &mut z, &mut out);
    }
    d.iter_mut().for_each(|x| *x = x.sqrt());
    d
}

/// ε_acc and ε_comp of predicted edges against ground-truth edges (the module doc). Errors when
/// the sizes differ or the ground truth has no edge.
pub fn edge_errors(pred: &EdgeMap, gt: &EdgeMap) -> Result<EdgeMetrics> {
    if (pred.height, pred.width) != (gt.height, gt.width) {
        return Err(Error::input(
            "prediction",
            format!(
                "edge map {}x{} (WxH) does not match the ground truth's {}x{}",
                pred.width, pred.height, gt.width, gt.height
            ),
        ));
    }
    let gt_edge_pixels = gt.count();
    if gt_edge_pixels == 0 {
        return Err(Error::input(
            "ground truth",
            "no ground-truth edges (a map without depth boundaries): the edge errors are undefined",
        ));
    }
    let (h, w) = (gt.height, gt.width);
    let d_gt = distance_transform(&gt.edges, h, w);
    let (mut near, mut sum_acc) = (0usize, 0f64);
    for (&e, &d) in pred.edges.iter().zip(&d_gt) {
        if e && d < TRUNCATION_PX {
            near += 1;
            sum_acc += d;
        }
    }
    let pred_edge_pixels = pred.count();
    let (acc_px, comp_px) = if near == 0 {
        (TRUNCATION_PX, TRUNCATION_PX)
    } else {
        let d_pred = distance_transform(&pred.edges, h, w);
        let sum_comp: f64 = gt
            .edges
            .iter()
            .zip(&d_pred)
            .filter(|(&e, _)| e)
            .map(|(_, &d)| d)
            .sum();
        (sum_acc / near as f64, sum_comp / gt_edge_pixels as f64)
    };
    Ok(EdgeMetrics {
        acc_px,
        comp_px,
        gt_edge_pixels,
        pred_edge_pixels,
        pred_edge_pixels_near_gt: near,
    })
}

/// The edge errors of a predicted depth map against a ground-truth one (same size; each map's
/// own invalid pixels as the module doc says).
pub fn edge_metrics(pred: &Tensor, gt: &Tensor) -> Result<EdgeMetrics> {
    let (ph, pw) = depth_hw(pred, "prediction")?;
    let (gh, gw) = depth_hw(gt, "ground truth")?;
    if (ph, pw) != (gh, gw) {
        return Err(Error::input(
            "prediction",
            format!("size {pw}x{ph} (WxH) does not match the ground truth {gw}x{gh}"),
        ));
    }
    edge_errors(&depth_edges(pred)?, &depth_edges(gt)?)
}

/// The plain mean over frames; `None` for none.
pub fn edge_mean(frames: &[EdgeMetrics]) -> Option<EdgeMean> {
    if frames.is_empty() {
        return None;
    }
    let n = frames.len() as f64;
    Some(EdgeMean {
        frames: frames.len(),
        acc_px: frames.iter().map(|f| f.acc_px).sum::<f64>() / n,
        comp_px: frames.iter().map(|f| f.comp_px).sum::<f64>() / n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn map(h: usize, w: usize, f: impl Fn(usize, usize) -> bool) -> EdgeMap {
        EdgeMap {
            height: h,
            width: w,
            edges: (0..h * w).map(|i| f(i / w, i % w)).collect(),
        }
    }

    #[test]
    fn distance_transform_is_exact_euclidean() {
        // xorshift sites at about 3 % density, odd sizes; brute force over all sites.
        let (h, w) = (23, 37);
        let mut s = 0x2545_F491_4F6C_DD1Du64;
        let sites: Vec<bool> = (0..h * w)
            .map(|_| {
                s ^= s << 13;
                s ^= s >> 7;
                s ^= s << 17;
                s % 32 == 0
            })
            .collect();
        assert!(sites.iter().filter(|&&x| x).count() > 5);
        let d = distance_transform(&sites, h, w);
        for y in 0..h {
            for x in 0..w {
                let brute = (0..h * w)
                    .filter(|&j| sites[j])
                    .map(|j| {
                        let (dy, dx) = ((j / w) as f64 - y as f64, (j % w) as f64 - x as f64);
                        dx * dx + dy * dy
                    })
                    .fold(f64::INFINITY, f64::min)
                    .sqrt();
                assert_eq!(d[y * w + x], brute, "pixel ({y}, {x})");
            }
        }
        // One site; none.
        let mut one = vec![false; 12];
        one[0] = true;
        assert_eq!(distance_transform(&one, 3, 4)[11], (4.0f64 + 9.0).sqrt());
        assert!(distance_transform(&[false; 6], 2, 3)
            .iter()
            .all(|d| d.is_infinite()));
    }

    #[test]
    fn edge_errors_hand_checked() {
        // Ground truth: column 10; prediction: column 12 and a stray column 30 (> 10 px away).
        let (h, w) = (20, 40);
        let gt = map(h, w, |_, x| x == 10);
        let pred = map(h, w, |_, x| x == 12 || x == 30);
        let m = edge_errors(&pred, &gt).unwrap();
        assert_eq!(m.acc_px, 2.0);
        assert_eq!(m.comp_px, 2.0);
        assert_eq!((m.gt_edge_pixels, m.pred_edge_pixels), (20, 40));
        assert_eq!(m.pred_edge_pixels_near_gt, 20);
        // Only the stray column: nothing within 10 px, both 10.
        let far = map(h, w, |_, x| x == 30);
        let m = edge_errors(&far, &gt).unwrap();
        assert_eq!((m.acc_px, m.comp_px), (10.0, 10.0));
        // The prediction covers rows 0..10 at 1 px; ground-truth row y > 9 is sqrt(1 + (y − 9)²)
        // from the nearest predicted pixel (row 9), not truncated.
        let half = map(h, w, |y, x| x == 11 && y < 10);
        let m = edge_errors(&half, &gt).unwrap();
        assert_eq!(m.acc_px, 1.0);
        let want: f64 = (0..20)
            .map(|y: i32| {
                let dy = (y - 9).max(0) as f64;
                (1.0 + dy * dy).sqrt()
            })
            .sum::<f64>()
            / 20.0;
        assert!((m.comp_px - want).abs() < 1e-12, "{} vs {want}", m.comp_px);
        assert!(edge_errors(&pred, &map(h, w, |_, _| false)).is_err());
        assert!(edge_errors(&map(h, w + 1, |_, _| false), &gt).is_err());
    }

    #[test]
    fn a_depth_step_has_one_edge_line_at_the_step() {
        // A vertical step 2 m -> 5 m between columns 15 and 16, holes in one corner.
        let (h, w) = (24, 32);
        let mut d: Vec<f32> = (0..h * w)
            .map(|i| if i % w < 16 { 2.0 } else { 5.0 })
            .collect();
        for y in 0..4 {
            for x in 0..4 {
                d[y * w + x] = 0.0;
            }
        }
        let t = Tensor::new(vec![1, 1, h, w], d).unwrap();
        let e = depth_edges(&t).unwrap();
        let cols: std::collections::BTreeSet<usize> =
            (0..h * w).filter(|&i| e.edges[i]).map(|i| i % w).collect();
        // The blurred step has equal gradients (|dx| = 500) on columns 15 and 16; OpenCV's
        // `m > left && m >= right` keeps the left one of two equal maxima.
        assert_eq!(cols.into_iter().collect::<Vec<_>>(), [15]);
        let c = 15;
        // Rows 1..h-1 (border rows have no gradient), none next to the holes.
        let rows = (0..h).filter(|&y| e.edges[y * w + c]).count();
        assert_eq!(rows, h - 2);
        // A flat map has none; nor does one with a single valid depth.
        let flat = Tensor::new(vec![1, 1, h, w], vec![3.0; h * w]).unwrap();
        assert_eq!(depth_edges(&flat).unwrap().count(), 0);
    }

    #[test]
    fn hysteresis_keeps_weak_edges_only_when_linked_to_strong_ones() {
        // Row 2 of a 5x12 gradient field: a horizontal ridge of vertical gradients; the ridge's
        // left half is strong (|∇| 60 > 51), the right half weak (30: above 25.5, below 51), and a
        // separate weak ridge on row 2 further right after a gap.
        let (h, w) = (5, 12);
        let mut dy = vec![0i32; h * w];
        for x in 0..w {
            dy[2 * w + x] = match x {
                0..=2 => 60,
                3..=6 => 30,
                7 => 0,
                _ => 30,
            };
            dy[w + x] = dy[2 * w + x] / 2;
            dy[3 * w + x] = dy[2 * w + x] / 2;
        }
        let dx = vec![0i32; h * w];
        let e = canny_from_gradients(&dx, &dy, h, w, LOW_THRESHOLD, HIGH_THRESHOLD);
        let row2: Vec<bool> = (0..w).map(|x| e[2 * w + x]).collect();
        assert_eq!(
            row2,
            [true, true, true, true, true, true, true, false, false, false, false, false]
        );
        assert!(e.iter().enumerate().all(|(i, &v)| !v || i / w == 2));
        // Raising the high threshold above 60 leaves nothing.
        let none = canny_from_gradients(&dx, &dy, h, w, LOW_THRESHOLD, 61.0);
        assert!(none.iter().all(|&v| !v));
    }

    #[test]
    fn normalised_blur_ignores_invalid_pixels() {
        // Valid pixels all at 65535 among invalid ones (q 0): the masked blur stays 255.
        let (h, w) = (9, 9);
        let valid: Vec<bool> = (0..h * w).map(|i| i % 3 != 0).collect();
        let q: Vec<u16> = valid.iter().map(|&v| if v { 65535 } else { 0 }).collect();
        let s = smooth_u8(&q, &valid, h, w);
        assert!(s.iter().all(|&v| v == 255));
        // Half-up rounding: 32768 / 65535 · 255 = 127.502 → 128.
        let q = vec![32768u16; h * w];
        let s = smooth_u8(&q, &vec![true; h * w], h, w);
        assert!(s.iter().all(|&v| v == 128), "{s:?}");
    }
}
