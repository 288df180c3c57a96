"""Independent reference for `depthc eval --range-images` (tests/integration/range_eval.rs).

Reads every NAME.safetensors in a folder (tensors `pred` and `gt`: [6, H, W] float32 range images,
channels range, x, y, z, intensity, mask; `masked`: [H, W], 1 = under the dynamic-object mask) and
writes JSON: per frame and for the mean over frames, per pixel set ("masked": masked and valid in the
ground truth; "valid": valid in the ground truth, gt mask > 0.5), the metrics of M2G-Net's Table I
computed with numpy in float64 (null for an empty set), SSIM from scikit-image's
structural_similarity(full=True) map. Depth is |(x, y, z)|; a predicted pixel at the origin scores
depth 0 and inverse depth 0 (errors g and 1/g).

usage: python3 range_metrics_numpy.py DIR -o OUT.json
"""

import argparse
import json
import pathlib

import numpy as np
from safetensors.numpy import load_file
from skimage.metrics import structural_similarity


def frame_metrics(pred, gt, masked):
    pred = pred.astype(np.float64)
    gt = gt.astype(np.float64)
    d_g = np.sqrt(gt[1] ** 2 + gt[2] ** 2 + gt[3] ** 2)
    d_p = np.sqrt(pred[1] ** 2 + pred[2] ** 2 + pred[3] ** 2)
    valid = gt[5] > 0.5
    _, ssim = structural_similarity(
        pred[4], gt[4], gaussian_weights=True, sigma=1.5, use_sample_covariance=False,
        data_range=1.0, full=True)
    out = {}
    for name, sel in (("masked", valid & (masked != 0)), ("valid", valid)):
        n = int(sel.sum())
        if n == 0:
            out[name] = None
            continue
        g, p = d_g[sel], d_p[sel]
        got = p > 0
        safe_p = np.where(got, p, 1.0)
        err = np.where(got, p - g, g)
        ierr = np.where(got, 1.0 / safe_p - 1.0 / g, 1.0 / g)
        ie = pred[4][sel] - gt[4][sel]
        mse = np.mean(ie ** 2)
        out[name] = {
            "pixels": n,
            "unpredicted": int((~got).sum()),
            "depth_rmse_m": float(np.sqrt(np.mean(err ** 2))),
            "depth_mae_m": float(np.mean(np.abs(err))),
            "depth_irmse_per_m": float(np.sqrt(np.mean(ierr ** 2))),
            "depth_imae_per_m": float(np.mean(np.abs(ierr))),
            "intensity_rmse": float(np.sqrt(mse)),
            "intensity_mae": float(np.mean(np.abs(ie))),
            "intensity_psnr_db": float(10.0 * np.log10(1.0 / mse)) if mse > 0 else None,
            "intensity_ssim": float(np.mean(ssim[sel])),
        }
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("dir", type=pathlib.Path)
    ap.add_argument("-o", "--out", type=pathlib.Path, required=True)
    args = ap.parse_args()
    frames = {}
    for path in sorted(args.dir.glob("*.safetensors")):
        t = load_file(str(path))
        frames[path.stem] = frame_metrics(t["pred"], t["gt"], t["masked"])
    mean = {}
    for name in ("masked", "valid"):
        sets = [f[name] for f in frames.values() if f[name] is not None]
        if not sets:
            mean[name] = None
            continue
        m = {"frames": len(sets)}
        for key in sets[0]:
            vals = [s[key] for s in sets]
            if key in ("pixels", "unpredicted"):
                m[key] = sum(vals)
            elif any(v is None for v in vals):
                m[key] = None
            else:
                m[key] = float(np.mean(vals))
        mean[name] = m
    args.out.write_text(json.dumps({"frames": frames, "mean": mean}, indent=1))


if __name__ == "__main__":
    main()
