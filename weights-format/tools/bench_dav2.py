#!/usr/bin/env python3
"""Times Depth Anything V2 (reference/dav2.py) and the HFD-Teacher student (reference/hfd.py) in
PyTorch on the CPU (float32, seeded random weights: the time does not depend on them), for
BENCHMARKS.md, beside ``depthc bench`` of the exported models:

    python3 weights-format/tools/bench_dav2.py --net dav2 --encoder vits --size 350x1204 [--threads 2] [--iters 3]
    python3 weights-format/tools/bench_dav2.py --net hfd --encoder vits --size 266x350

One untimed warm-up run, then ``--iters`` timed runs; prints the median and the minimum, and the
attention's share measured by timing ``TokenAttention`` alone at the same token count.
"""
import argparse
import os
import time

import torch

HERE = os.path.dirname(os.path.abspath(__file__))


def make(net, encoder):
    torch.manual_seed(0)
    if net == "dav2":
        from depthc_models.dav2 import DepthAnythingV2
        return DepthAnythingV2(encoder=encoder).eval()
    from depthc_models.hfd import HFDStudent
    return HFDStudent(encoder=encoder).eval()


def inputs(net, h, w):
    g = torch.Generator().manual_seed(1)
    rgb = torch.rand(1, 3, h, w, generator=g)
    if net == "dav2":
        return (rgb,)
    sparse = torch.rand(1, 1, h, w, generator=g) * 80.0
    sparse = sparse * (torch.rand(1, 1, h, w, generator=g) < 0.05)
    return (rgb, sparse)


def timed(fn, iters):
    with torch.no_grad():
        fn()
        times = []
        for _ in range(iters):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
    times.sort()
    return times


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--net", choices=("dav2", "hfd"), default="dav2")
    ap.add_argument("--encoder", default="vits")
    ap.add_argument("--size", default="350x1204")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--iters", type=int, default=3)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    h, w = (int(v) for v in a.size.lower().split("x"))
    net = make(a.net, a.encoder)
    x = inputs(a.net, h, w)
    times = timed(lambda: net(*x), a.iters)
    print(f"{a.net} {a.encoder}: torch {torch.__version__}, {a.threads} threads, {h}x{w}: "
          f"median {times[len(times) // 2] * 1e3:.0f} ms, min {times[0] * 1e3:.0f} ms ({a.iters} runs)")
    # The attention core alone at this token count (one block's worth, times the depth).
    from depthc_torch import TokenAttention
    from depthc_models.dav2 import VIT
    dim, depth, heads = VIT[a.encoder]
    t = (h // 14) * (w // 14) + 1
    qkv = torch.randn(1, t, 3 * dim)
    core = TokenAttention(heads)
    ta = timed(lambda: core(qkv), a.iters)
    flops = 4 * t * t * dim  # QKᵀ and PV, 2 FLOPs per multiply-add
    med = ta[len(ta) // 2]
    print(f"  attention core ({t} tokens, {heads} heads x {dim // heads}): median {med * 1e3:.1f} ms per block, "
          f"{flops / med / 1e9:.1f} GFLOP/s, x{depth} blocks = {med * depth * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
