"""Independent reference for `depthc eval --edges` (tests/integration/edges.rs), built on OpenCV.

The iBims-1 depth-boundary errors (Koch et al., ECCV Workshops 2018) as src/metrics/edges.rs
defines them, every image operation done by OpenCV: `cv2.sepFilter2D` (the masked binomial
pre-blur, zero border), `cv2.erode` (the pixels whose 3x3 neighbourhood is valid), `cv2.Sobel`
(aperture 3), `cv2.Canny` from those derivatives (L2 gradient: non-maximum suppression and
hysteresis), `cv2.distanceTransform` (DIST_L2, DIST_MASK_PRECISE: exact Euclidean); numpy only
normalises, rounds and averages.

Predictions and ground truth are uint16 PNGs (KITTI: metres = value / 256; the scale does not
matter, each map is normalised over its own valid pixels), paired by file stem. Writes JSON: per
frame {acc_px, comp_px, gt_edge_pixels, pred_edge_pixels, pred_edge_pixels_near_gt} or
{"note": ...} for a ground truth without edges, and the plain mean over the frames with edges;
with --edges-out DIR also the edge maps (DIR/STEM.gt.png, DIR/STEM.pred.png: 255 = edge).
--low / --high change Canny's thresholds (fractions of the 8-bit range; iBims: 0.1 / 0.2).

usage: python3 edges_opencv.py --pred DIR --gt DIR -o OUT.json [--edges-out DIR] [--low 0.1 --high 0.2]
"""

import argparse
import json
import pathlib

import cv2
import numpy as np

TRUNCATION_PX = 10.0
BLUR_TAPS = np.array([1, 8, 28, 56, 70, 56, 28, 8, 1], dtype=np.float64)


def read_depth(path):
    v = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if v is None or v.dtype != np.uint16 or v.ndim != 2:
        raise SystemExit(f"{path}: not a 16-bit single-channel PNG")
    return v.astype(np.float64) / 256.0


def edges(depth, low, high):
    valid = depth > 0
    q16 = np.zeros(depth.shape, dtype=np.float64)
    if valid.any():
        lo, hi = depth[valid].min(), depth[valid].max()
        if hi > lo:
            # The order of operations of src/metrics/edges.rs (normalise_u16): identical rounding.
            q16[valid] = np.floor((depth[valid] - lo) / (hi - lo) * 65535.0 + 0.5)
    v = valid.astype(np.float64)
    # Integer data and taps: every sum is exact in float64, whatever order OpenCV adds in.
    num = cv2.sepFilter2D(q16 * v, cv2.CV_64F, BLUR_TAPS, BLUR_TAPS, borderType=cv2.BORDER_CONSTANT)
    den = cv2.sepFilter2D(v, cv2.CV_64F, BLUR_TAPS, BLUR_TAPS, borderType=cv2.BORDER_CONSTANT)
    num, den = num.astype(np.int64), den.astype(np.int64)
    q8 = np.zeros(depth.shape, dtype=np.uint8)
    has = den > 0
    q8[has] = (510 * num[has] + 65535 * den[has]) // (131070 * den[has])
    inner = cv2.erode(valid.astype(np.uint8), np.ones((3, 3), np.uint8),
                      borderType=cv2.BORDER_CONSTANT, borderValue=0) > 0
    dx = cv2.Sobel(q8, cv2.CV_16S, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE)
    dy = cv2.Sobel(q8, cv2.CV_16S, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE)
    dx[~inner] = 0
    dy[~inner] = 0
    return cv2.Canny(dx, dy, low * 255.0, high * 255.0, L2gradient=True) > 0


def distance_to(e):
    return cv2.distanceTransform((~e).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def frame(pred_edges, gt_edges):
    n_gt = int(gt_edges.sum())
    if n_gt == 0:
        return {"note": "no ground-truth edges"}
    d_gt = distance_to(gt_edges).astype(np.float64)
    near = pred_edges & (d_gt < TRUNCATION_PX)
    out = {
        "gt_edge_pixels": n_gt,
        "pred_edge_pixels": int(pred_edges.sum()),
        "pred_edge_pixels_near_gt": int(near.sum()),
    }
    if not near.any():
        out["acc_px"] = out["comp_px"] = TRUNCATION_PX
    else:
        d_pred = distance_to(pred_edges).astype(np.float64)
        out["acc_px"] = float(d_gt[near].mean())
        out["comp_px"] = float(d_pred[gt_edges].mean())
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pred", required=True, type=pathlib.Path)
    ap.add_argument("--gt", required=True, type=pathlib.Path)
    ap.add_argument("-o", "--out", required=True, type=pathlib.Path)
    ap.add_argument("--edges-out", type=pathlib.Path)
    ap.add_argument("--low", type=float, default=0.1)
    ap.add_argument("--high", type=float, default=0.2)
    a = ap.parse_args()
    frames = {}
    for p in sorted(a.pred.glob("*.png")):
        g = a.gt / p.name
        if not g.exists():
            raise SystemExit(f"{p}: no ground truth {g}")
        pred, gt = read_depth(p), read_depth(g)
        if pred.shape != gt.shape:
            raise SystemExit(f"{p}: size {pred.shape} differs from {g}'s {gt.shape}")
        e_pred, e_gt = edges(pred, a.low, a.high), edges(gt, a.low, a.high)
        frames[p.stem] = frame(e_pred, e_gt)
        if a.edges_out:
            a.edges_out.mkdir(parents=True, exist_ok=True)
            for name, e in (("gt", e_gt), ("pred", e_pred)):
                cv2.imwrite(str(a.edges_out / f"{p.stem}.{name}.png"), e.astype(np.uint8) * 255)
    scored = [f for f in frames.values() if "note" not in f]
    mean = None
    if scored:
        mean = {
            "frames": len(scored),
            "acc_px": float(np.mean([f["acc_px"] for f in scored])),
            "comp_px": float(np.mean([f["comp_px"] for f in scored])),
        }
    a.out.write_text(json.dumps({"opencv": cv2.__version__, "frames": frames, "mean": mean},
                                indent=1))


if __name__ == "__main__":
    main()
