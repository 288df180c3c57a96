#!/usr/bin/env python3
"""Times M²G-Net's reference module (reference/m2g.py; float32, PyTorch CPU, seeded weights of
m2g.py) on a synthetic 64x2048 range image with three masked boxes, for BENCHMARKS.md:

    python3 weights-format/tools/bench_m2g.py [--threads 2] [--iters 3] [--size 64x2048] [--cnum 38]

One untimed warm-up run, then ``--iters`` timed runs; prints the median and the minimum.
"""
import argparse
import time

import torch

from depthc_models.files import m2g  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--iters", type=int, default=3)
    ap.add_argument("--size", default="64x2048")
    ap.add_argument("--cnum", type=int, default=38)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    h, w = (int(v) for v in a.size.lower().split("x"))
    net = m2g.make(cnum=a.cnum)
    x = m2g.synthetic_scan(1, h, w, seed=1)
    with torch.no_grad():
        net(*x)
        times = []
        for _ in range(a.iters):
            t0 = time.perf_counter()
            net(*x)
            times.append(time.perf_counter() - t0)
    times.sort()
    print(f"m2g: torch {torch.__version__}, {a.threads} threads, {h}x{w}: "
          f"median {times[len(times) // 2] * 1e3:.0f} ms, min {times[0] * 1e3:.0f} ms ({a.iters} runs)")


if __name__ == "__main__":
    main()
