#!/usr/bin/env python3
"""Times the EIR-Net reference module (reference/eirnet.py, float32, PyTorch CPU) at 352x1216 on
the KITTI K1 frame (bottom-centre crop), for BENCHMARKS.md:

    python3 weights-format/tools/bench_eirnet.py [--config final] [--threads 2] [--iters 3]
        [--init-from ../shared/weights/official/ncnn_conf_l1_kitti.state_dict.safetensors]

One untimed warm-up run, then ``--iters`` timed runs; prints the median and the minimum.
"""
import argparse
import os
import time

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
from depthc_models.files import eirnet as tool  # noqa: E402

SHARED = os.path.join(HERE, "..", "..", "..", "shared")


def k1():
    from PIL import Image

    d = np.asarray(Image.open(os.path.join(SHARED, "data/kitti/velodyne_raw/K1.png")), dtype=np.float32) / 256.0
    h, w = d.shape
    top, left = h - 352, (w - 1216) // 2
    return torch.from_numpy(np.ascontiguousarray(d[top:, left:left + 1216])).view(1, 1, 352, 1216)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="final")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--iters", type=int, default=3)
    ap.add_argument("--init-from",
                    default=os.path.join(SHARED, "weights/official/ncnn_conf_l1_kitti.state_dict.safetensors"))
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    net, _ = tool.make(a.config, 32, 0, a.init_from)
    x = k1()
    with torch.no_grad():
        net(x)
        times = []
        for _ in range(a.iters):
            t0 = time.perf_counter()
            net(x)
            times.append(time.perf_counter() - t0)
    times.sort()
    print(f"eirnet {a.config}: torch {torch.__version__}, {a.threads} threads, 352x1216: "
          f"median {times[len(times) // 2] * 1e3:.0f} ms, min {times[0] * 1e3:.0f} ms ({a.iters} runs)")


if __name__ == "__main__":
    main()
