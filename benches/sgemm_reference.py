#!/usr/bin/env python3
"""numpy and PyTorch float32 matrix products at the shapes `depthc bench --ceiling` times
(1024^3 and the 3x3-convolution-like 65536x32x288), on the CPU with --threads threads, for scale
beside lavapipe's ceiling (BENCHMARKS.md):  python3 benches/sgemm_reference.py [--threads 2] [--reps 5]
"""
import argparse
import os
import sys
import time

ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
ap.add_argument("--threads", type=int, default=2)
ap.add_argument("--reps", type=int, default=5)
a = ap.parse_args()
# BLAS thread counts are read when numpy is imported
for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[var] = str(a.threads)
import numpy as np  # noqa: E402
import torch  # noqa: E402

torch.set_num_threads(a.threads)


def median_s(fn):
    fn()
    ts = []
    for _ in range(a.reps):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    ts.sort()
    return ts[len(ts) // 2]


rng = np.random.default_rng(0)
print(f"numpy {np.__version__}, torch {torch.__version__}, {a.threads} threads, median of {a.reps}")
for m, n, k in [(1024, 1024, 1024), (65536, 32, 288)]:
    an = rng.standard_normal((m, k), dtype=np.float32)
    bn = rng.standard_normal((k, n), dtype=np.float32)
    at, bt = torch.from_numpy(an), torch.from_numpy(bn)
    flop = 2.0 * m * n * k
    s_np = median_s(lambda: an @ bn)
    s_t = median_s(lambda: at @ bt)
    print(f"sgemm {m}x{n}x{k}: numpy {s_np * 1e3:.2f} ms ({flop / s_np / 1e9:.1f} GFLOP/s), "
          f"torch {s_t * 1e3:.2f} ms ({flop / s_t / 1e9:.1f} GFLOP/s)")
sys.exit(0)
