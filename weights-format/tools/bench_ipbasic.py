#!/usr/bin/env python3
"""Time the OpenCV / numpy IP-Basic reference (reference/ipbasic.py) per frame at 352x1216.

    python3 weights-format/tools/bench_ipbasic.py [--shared ../shared] [--iters 20] [--threads N]

Input: the golden K1 input (KITTI sparse depth) when SHARED is there, else synthetic sparse depth
with about 5 % valid pixels in 1-80 m (as `depthc bench`). Prints the median and minimum wall time of
each variant, with the number of OpenCV threads. Needs numpy and opencv-python-headless.
"""

import argparse
import os
import time

import cv2
import numpy as np

from depthc_models import ipbasic  # noqa: E402

BUILTINS = {
    "ipbasic-fast": "ipbasic_fast_bilateral",
    "ipbasic-gaussian-extrapolate": "ipbasic_fast_gaussian_extrapolate",
    "ipbasic-multiscale": "ipbasic_multiscale_bilateral",
}


def load_input(shared):
    path = os.path.join(shared, "golden", "official", "ipbasic_fast_bilateral__K1.safetensors")
    if os.path.exists(path):
        from safetensors.numpy import load_file

        return load_file(path)["sparse_depth"][0, 0], "golden K1 (KITTI)"
    rng = np.random.default_rng(0)
    u = rng.random((352, 1216), dtype=np.float32)
    return np.where(u < 0.05, 1.0 + 79.0 * (u / 0.05), 0.0).astype(np.float32), "synthetic 5 % valid"


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--shared", default=os.path.join(here, "..", "..", "..", "shared"))
    ap.add_argument("--iters", type=int, default=20)
    ap.add_argument("--threads", type=int, default=None, help="cv2.setNumThreads (default: OpenCV's choice)")
    args = ap.parse_args()
    if args.threads is not None:
        cv2.setNumThreads(args.threads)
    depth, what = load_input(args.shared)
    print(f"OpenCV {cv2.__version__}, {cv2.getNumThreads()} threads, numpy {np.__version__}; "
          f"input {what}, {depth.shape[0]}x{depth.shape[1]}")
    for builtin, variant in BUILTINS.items():
        fn = ipbasic.VARIANTS[variant]
        fn(depth)  # warm-up
        times = []
        for _ in range(max(1, args.iters)):
            t0 = time.perf_counter()
            fn(depth)
            times.append(time.perf_counter() - t0)
        times.sort()
        print(f"{builtin:30s} ({variant}): median {times[len(times) // 2] * 1e3:.1f} ms, "
              f"min {times[0] * 1e3:.1f} ms over {len(times)} runs")


if __name__ == "__main__":
    main()
