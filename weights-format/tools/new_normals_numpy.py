#!/usr/bin/env python3
"""NNNet's "new normal map" of KITTI depth PNGs in plain numpy, written independently of the op table
(depthc_torch) as the reference for ``tests/integration/geometry.rs``:

    python3 weights-format/tools/new_normals_numpy.py K1.png K3.png -o normals.safetensors

For each PNG (uint16, metres = value / 256) it stores ``<stem>.depth`` [1, 1, H, W] and
``<stem>.normals`` [1, 3, H, W] (computed in float64, stored float32): ``g = depth / max(depth)``,
reflect-101 padding (``np.pad(mode="reflect")``), Sobel / 8 by explicit shifted sums,
``(−gx, −gy, 1) / sqrt(gx² + gy² + 1)`` with the third channel replaced by the depth, all three set
to 0 where depth ≤ 0.
"""

import argparse
import os

import numpy as np
from PIL import Image
from safetensors.numpy import save_file


def read_kitti_depth(path):
    img = np.array(Image.open(path))
    if img.dtype != np.uint16 and img.dtype != np.int32:
        raise SystemExit(f"{path}: expected a 16-bit depth PNG, got {img.dtype}")
    return img.astype(np.float64) / 256.0


def new_normal_map(d):
    m = d.max()
    g = d / m if m > 0 else np.zeros_like(d)
    p = np.pad(g, 1, mode="reflect")  # numpy's "reflect" is OpenCV's BORDER_REFLECT_101
    left = p[:-2, :-2] + 2 * p[1:-1, :-2] + p[2:, :-2]
    right = p[:-2, 2:] + 2 * p[1:-1, 2:] + p[2:, 2:]
    top = p[:-2, :-2] + 2 * p[:-2, 1:-1] + p[:-2, 2:]
    bottom = p[2:, :-2] + 2 * p[2:, 1:-1] + p[2:, 2:]
    gx, gy = (right - left) / 8, (bottom - top) / 8
    length = np.sqrt(gx * gx + gy * gy + 1)
    out = np.stack((-gx / length, -gy / length, d))
    return np.where(d > 0, out, 0.0)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("pngs", nargs="+")
    ap.add_argument("-o", "--output", required=True)
    args = ap.parse_args()
    tensors = {}
    for path in args.pngs:
        stem = os.path.splitext(os.path.basename(path))[0]
        d = read_kitti_depth(path)
        tensors[f"{stem}.depth"] = d[None, None].astype(np.float32)
        tensors[f"{stem}.normals"] = new_normal_map(d)[None].astype(np.float32)
        print(f"{stem}: {d.shape[0]}x{d.shape[1]}, {np.mean(d > 0):.1%} valid, max {d.max():.3f} m")
    save_file(tensors, args.output)


if __name__ == "__main__":
    main()
