#!/usr/bin/env python3
"""Time the PyTorch reference refinements (reference/refine.py) at 352x1216 on CPU, and export the
matching model files for ``depthc bench``.

    python3 weights-format/tools/bench_propagation.py [--threads 2] [--repeat 3] [--export DIR]
    ./target/release/depthc bench DIR/cspnpp.safetensors --size 352x1216 [--per-op]

The reference is the straightforward PyTorch form (shifted-slice gathers, one pass per tap; PENet's own
unfold + einsum step is timed as well for the CSPN step). float32, batch 1, features 4.
"""

import argparse
import os
import time

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
from depthc_models.files import propagation as ex  # noqa: E402
from depthc_torch import propagation as P  # noqa: E402


def timeit(fn, repeat):
    fn()
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    ts.sort()
    return ts[len(ts) // 2], ts[0]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--size", default="352x1216")
    ap.add_argument("--features", type=int, default=4)
    ap.add_argument("--export", help="also write cspnpp.safetensors and nlspn.safetensors here")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    h, w = map(int, a.size.split("x"))
    f = a.features
    st_c, st_n = ex.cspnpp_state(f, 1), ex.nlspn_state(f, 1)
    if a.export:
        os.makedirs(a.export, exist_ok=True)
        ex.export_cspnpp(st_c, f, os.path.join(a.export, "cspnpp.safetensors"))
        ex.export_nlspn(st_n, f, os.path.join(a.export, "nlspn.safetensors"))
    r = np.random.default_rng(0)
    sparse = torch.from_numpy((r.uniform(1, 80, (1, 1, h, w)) * (r.random((1, 1, h, w)) < 0.05)).astype(np.float32))
    coarse = torch.from_numpy(r.uniform(1, 80, (1, 1, h, w)).astype(np.float32))
    feat = torch.from_numpy(r.uniform(0, 1, (1, f, h, w)).astype(np.float32))
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, {h}x{w}, float32")
    with torch.no_grad():
        c, n = ex.cspnpp_module(st_c, f), ex.nlspn_module(st_n, f)
        med, mn = timeit(lambda: c(sparse, coarse, feat), a.repeat)
        print(f"cspnpp refinement (reference):      median {med * 1e3:8.1f} ms (min {mn * 1e3:.1f})")
        med, mn = timeit(lambda: n(sparse, coarse, feat), a.repeat)
        print(f"nlspn refinement (reference):       median {med * 1e3:8.1f} ms (min {mn * 1e3:.1f})")
        try:
            nd = ex.nlspn_module(st_n, f, deform=True)
            med, mn = timeit(lambda: nd(sparse, coarse, feat), a.repeat)
            print(f"nlspn refinement (deform_conv2d):   median {med * 1e3:8.1f} ms (min {mn * 1e3:.1f})")
        except ImportError:
            pass
        for k in (3, 7):
            g = torch.rand(1, k * k, h, w)
            med, _ = timeit(lambda: P.cspn_step(g, coarse, coarse, k), a.repeat)
            med2, _ = timeit(lambda: P.cspn_step_unfold(g, coarse, coarse, k), a.repeat)
            print(f"one CSPN step k={k}: slices {med * 1e3:7.1f} ms, unfold+einsum (PENet) {med2 * 1e3:7.1f} ms")


if __name__ == "__main__":
    main()
