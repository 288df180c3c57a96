#!/usr/bin/env python3
"""Times the PyTorch reference networks (reference/nets.py, float32) on the golden K1 input at
352x1216, for BENCHMARKS.md. `python3 weights-format/tools/bench_torch.py [--threads 2] [--iters 5]`."""
import argparse
import os
import time

import torch
from safetensors.torch import load_file

HERE = os.path.dirname(os.path.abspath(__file__))
from depthc_models.nets import from_state_dict  # noqa: E402

SHARED = os.path.join(HERE, "..", "..", "..", "shared")
MODELS = [("ncnn_unguided_kitti_ep3", "ncnn_unguided_kitti"), ("ncnn_conf_l1_kitti", "ncnn_conf_l1_kitti")]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--iters", type=int, default=5)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    for ckpt, golden in MODELS:
        net = from_state_dict(load_file(os.path.join(SHARED, "weights/official", ckpt + ".state_dict.safetensors")), dtype=torch.float32).eval()
        x = load_file(os.path.join(SHARED, "golden/official", golden + "__K1.safetensors"))["sparse_depth"].float()
        with torch.no_grad():
            net(x)
            times = []
            for _ in range(a.iters):
                t0 = time.perf_counter()
                net(x)
                times.append(time.perf_counter() - t0)
        times.sort()
        print(f"{golden}: torch {torch.__version__}, {a.threads} threads, 352x1216: median {times[len(times) // 2] * 1e3:.0f} ms, min {times[0] * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
