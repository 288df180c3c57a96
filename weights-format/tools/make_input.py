#!/usr/bin/env python3
"""Writes a synthetic sparse-depth input for `depthc run`: a tilted ground plane with a few
boxes, sampled on ~64 LiDAR-like rows with dropouts (about 5 % of pixels valid), in metres.

    python3 weights-format/tools/make_input.py --size 352x1216 --seed 1 -o sparse.safetensors
"""
import argparse

import numpy as np
from safetensors.numpy import save_file


def synth(h, w, seed):
    rng = np.random.default_rng(seed)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    horizon = 0.3 * h
    dense = np.where(ys > horizon, 1.65 * 720.0 / np.maximum(ys - horizon, 1.0), 80.0)
    for _ in range(6):
        x0, y0 = rng.integers(0, w - 40), rng.integers(int(horizon), h - 20)
        bw, bh, d = rng.integers(30, 200), rng.integers(20, 120), rng.uniform(5.0, 40.0)
        box = (xs >= x0) & (xs < x0 + bw) & (ys >= y0 - bh) & (ys < y0)
        dense = np.where(box, np.minimum(dense, d), dense)
    dense = np.clip(dense, 0.0, 80.0)
    rows = np.zeros((h, w), bool)
    rows[np.linspace(horizon, h - 1, 64).astype(int)] = True
    keep = rows & (rng.random((h, w)) < min(1.0, 0.05 * h / 64))
    sparse = np.where(keep, dense + rng.normal(0.0, 0.02, (h, w)), 0.0)
    return sparse.astype(np.float32)[None, None]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="352x1216", help="HxW")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("-o", "--output", required=True)
    a = ap.parse_args()
    h, w = (int(v) for v in a.size.lower().split("x"))
    save_file({"sparse_depth": synth(h, w, a.seed)}, a.output)
    print(f"wrote {a.output}: sparse_depth [1, 1, {h}, {w}]")


if __name__ == "__main__":
    main()
