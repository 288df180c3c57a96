#!/usr/bin/env python3
"""Evaluate depthc model files in float64 with the op-table interpreter (depthc_torch/interpret.py).

    # compare a converted model against goldens (pred -> depth, pred_conf -> confidence,
    # input_conf -> input_confidence)
    python3 weights-format/tools/run_graph.py MODEL.safetensors --golden G1.safetensors [G2 ...]
    # check fixtures (inputs fixture.input.*, expectations fixture.expected.*)
    python3 weights-format/tools/run_graph.py --fixtures tests/fixtures/*.safetensors

Needs torch.
"""

import argparse
import json
import sys

import torch
from safetensors import safe_open

from depthc_torch.interpret import Model  # noqa: E402

GOLDEN_TO_OUTPUT = {"pred": "depth", "pred_conf": "confidence", "input_conf": "input_confidence"}


def check_goldens(model_path, golden_paths):
    model = Model.load(model_path)
    worst = 0.0
    for gp in golden_paths:
        with safe_open(gp, "np") as f:
            golden = {k: f.get_tensor(k) for k in f.keys()}
        out = model({"sparse_depth": golden["sparse_depth"]})
        parts = []
        for gname, oname in GOLDEN_TO_OUTPUT.items():
            if gname in golden and oname in out:
                d = (out[oname] - torch.from_numpy(golden[gname]).double()).abs()
                parts.append(f"{oname}: max {d.max().item():.3e} mean {d.mean().item():.3e}")
                if oname == "depth":
                    worst = max(worst, d.max().item())
        print(f"{gp}: " + "  ".join(parts), flush=True)
    return worst


def check_fixture(path):
    model = Model.load(path)
    fixture = json.loads(model.metadata.get("depthc.fixture", "{}"))
    tol = fixture.get("tolerance_rel_l2", 1e-5)
    prefix = "fixture.input."
    inputs = {k[len(prefix):]: v for k, v in model.tensors.items() if k.startswith(prefix)}
    out = model(inputs)
    ok = True
    parts = []
    for name, got in out.items():
        key = f"fixture.expected.{name}"
        if key not in model.tensors:
            continue  # scratch outputs carry no expectation
        exp = torch.from_numpy(model.tensors[key]).double()
        if tuple(exp.shape) != tuple(got.shape):
            parts.append(f"{name}: shape {tuple(got.shape)} != {tuple(exp.shape)}")
            ok = False
            continue
        rel = ((got - exp).norm() / max(exp.norm().item(), 1e-30)).item()
        ok &= rel <= tol
        parts.append(f"{name}: rel_l2 {rel:.2e}")
    return ok, parts


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", nargs="?", help="depthc model file")
    ap.add_argument("--golden", nargs="+", default=[], help="golden files (sparse_depth, pred, ...)")
    ap.add_argument("--fixtures", nargs="+", default=[], help="fixture files to check")
    args = ap.parse_args()
    failed = 0
    if args.model and args.golden:
        worst = check_goldens(args.model, args.golden)
        print(f"worst max |depth diff| = {worst:.3e} m")
    for fp in args.fixtures:
        ok, parts = check_fixture(fp)
        failed += not ok
        print(f"{'ok  ' if ok else 'FAIL'} {fp}: " + "  ".join(parts))
    if args.fixtures:
        print(f"{len(args.fixtures) - failed}/{len(args.fixtures)} fixtures ok")
    if not (args.golden or args.fixtures):
        ap.error("give MODEL --golden ... and/or --fixtures ...")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
