#!/usr/bin/env python3
"""Times the RGB-guided reference modules (reference/penet.py, reference/nnnet.py; float32,
PyTorch CPU, seeded weights) at 352x1216 on the KITTI K1 frame (bottom-centre crop: sparse depth,
colour and the calibration's camera), for BENCHMARKS.md:

    python3 weights-format/tools/bench_rgb_guided.py --arch penet|enet|nnnet [--threads 2] [--iters 3]

One untimed warm-up run, then ``--iters`` timed runs; prints the median and the minimum.
"""
import argparse
import os
import time

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
from depthc_models.files import rgb_guided  # noqa: E402

SHARED = os.path.join(HERE, "..", "..", "..", "shared")


def k1(h=352, w=1216):
    from PIL import Image

    d = np.asarray(Image.open(os.path.join(SHARED, "data/kitti/velodyne_raw/K1.png")), dtype=np.float32) / 256.0
    rgb = np.asarray(Image.open(os.path.join(SHARED, "data/kitti/image/K1.png")).convert("RGB"), dtype=np.float32) / 255
    top, left = d.shape[0] - h, (d.shape[1] - w) // 2
    d = torch.from_numpy(np.ascontiguousarray(d[top:, left:left + w])).view(1, 1, h, w)
    rgb = torch.from_numpy(np.ascontiguousarray(rgb[top:, left:left + w].transpose(2, 0, 1))).unsqueeze(0)
    return d, rgb, torch.tensor([rgb_guided.KITTI_INTRINSICS])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--arch", choices=sorted(rgb_guided.ARCHS), default="penet")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--iters", type=int, default=3)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    net = rgb_guided.make(a.arch)
    x = k1()
    with torch.no_grad():
        net(*x)
        times = []
        for _ in range(a.iters):
            t0 = time.perf_counter()
            net(*x)
            times.append(time.perf_counter() - t0)
    times.sort()
    print(f"{a.arch}: torch {torch.__version__}, {a.threads} threads, 352x1216: "
          f"median {times[len(times) // 2] * 1e3:.0f} ms, min {times[0] * 1e3:.0f} ms ({a.iters} runs)")


if __name__ == "__main__":
    main()
