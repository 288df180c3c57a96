#!/usr/bin/env python3
"""Check the reference PyTorch networks (reference/nets.py) against the official goldens.

    python3 weights-format/tools/check_reference.py [--shared ../shared] [--dtype float64|float32]

Loads each official state dict from SHARED/weights/official, runs the golden inputs from
SHARED/golden/official and prints max / mean absolute differences per output. Needs torch.
"""

import argparse
import os
import time

import torch
from safetensors.numpy import load_file

from depthc_models import nets  # noqa: E402

# golden prefix -> (state dict file, frames)
CASES = {
    "ncnn_unguided_kitti": ("ncnn_unguided_kitti_ep3.state_dict.safetensors", ["K1", "K3"]),
    "ncnn_conf_l1_kitti": ("ncnn_conf_l1_kitti.state_dict.safetensors", ["K1", "K3"]),
    "ncnn_conf_l2_kitti": ("ncnn_conf_l2_kitti.state_dict.safetensors", ["K1", "K3"]),
    "ncnn_conf_l1_nyu": ("ncnn_conf_l1_nyu.state_dict.safetensors", ["N1", "N2", "N3"]),
}
# golden tensor -> network output
GOLDEN_OUTPUTS = {"pred": "depth", "pred_conf": "confidence", "input_conf": "input_confidence"}


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--shared", default=os.path.join(here, "..", "..", "..", "shared"))
    ap.add_argument("--dtype", default="float64", choices=["float64", "float32"])
    ap.add_argument("--only", help="run only golden prefixes containing this string")
    args = ap.parse_args()
    dtype = getattr(torch, args.dtype)
    worst = 0.0
    for prefix, (weights, frames) in CASES.items():
        if args.only and args.only not in prefix:
            continue
        state = load_file(os.path.join(args.shared, "weights", "official", weights))
        net = nets.from_state_dict(state, dtype=dtype)
        for frame in frames:
            golden = load_file(os.path.join(args.shared, "golden", "official", f"{prefix}__{frame}.safetensors"))
            x0 = torch.from_numpy(golden["sparse_depth"]).to(dtype)
            t0 = time.time()
            with torch.no_grad():
                out = net(x0)
            dt = time.time() - t0
            parts = []
            for gname, oname in GOLDEN_OUTPUTS.items():
                if gname not in golden:
                    continue
                d = (out[oname].double() - torch.from_numpy(golden[gname]).double()).abs()
                parts.append(f"{gname}: max {d.max().item():.3e} mean {d.mean().item():.3e}")
                if gname == "pred":
                    worst = max(worst, d.max().item())
            print(f"{prefix}__{frame} [{tuple(x0.shape[2:])}, {dt:.1f} s]  " + "  ".join(parts), flush=True)
    print(f"worst max |pred diff| = {worst:.3e} m")


if __name__ == "__main__":
    main()
