#!/usr/bin/env python3
"""M²G-Net model files and whole-network fixtures (reference/m2g.py), seeded random weights (no
official weights exist).

    # a model file (13.48 M parameters at the default width 38)
    python3 weights-format/tools/m2g.py -o m2g.safetensors [--seed 0] [--cnum 38]
    # whole-network fixtures (tests/integration/m2g.rs): a synthetic range image with a dynamic-object mask;
    # expectation = the float64 module
    python3 weights-format/tools/m2g.py --fixtures DIR [--sizes 64x512] [--batch 2]
"""

import argparse
import json
import math
import os

import numpy as np
import torch

from depthc_torch import export  # noqa: E402
from depthc_models import m2g  # noqa: E402
from depthc_models.seeded_state import seeded_state_dict  # noqa: E402

TOLERANCE = 1e-5
DEFAULT_SEED = 0
OUTPUTS = ("xyz", "intensity")


def make(seed=DEFAULT_SEED, cnum=38):
    """The float32 module with seeded random weights (scaled so activations stay O(1) through the
    gated layers)."""
    net = m2g.M2GNet(cnum)
    shapes = [(k, tuple(v.shape)) for k, v in net.state_dict().items()]
    state = seeded_state_dict(shapes, seed)
    net.load_state_dict({k: torch.as_tensor(np.asarray(v)) for k, v in state.items()})
    return net.float().eval()


def provenance(seed, cnum):
    return {"model": f"M²G-Net (Choi et al., ICRA 2026), width {cnum}, seeded random weights (seed {seed})",
            "licence": "MIT OR Apache-2.0", "source": "weights-format/depthc_models/m2g.py, reference/seeded_state.py",
            "training_data": "none",
            "input_conventions": {
                "range_image": "depthc range-image channels: range, x, y, z (m), intensity, valid mask",
                "dynamic_mask": "1 where a dynamic object hides the scene, else 0",
                "notes": f"geometry is divided by {m2g.RANGE_SCALE} m inside the graph; outputs are "
                         "composited (the input outside the mask)"}}


def synthetic_scan(n, h, w, seed):
    """A street-like range image: ground and walls (range from the pitch), intensity from the
    surface, a few holes (no return), and boxes of dynamic-object mask."""
    g = torch.Generator().manual_seed(seed)
    rows = torch.arange(h, dtype=torch.float64).view(h, 1)
    cols = torch.arange(w, dtype=torch.float64).view(1, w)
    pitch = torch.deg2rad(3.0 - (rows + 0.5) / h * 28.0).expand(h, w)
    yaw = (1.0 - 2.0 * (cols + 0.5) / w).expand(h, w) * math.pi
    images, masks = [], []
    for _ in range(n):
        ground = 1.73 / torch.clamp(-torch.sin(pitch), min=0.02)
        wall = 12.0 + 6.0 * torch.cos(2 * yaw + torch.rand(1, generator=g).item() * 6)
        r = torch.minimum(ground, wall / torch.clamp(torch.cos(pitch), min=0.1)).clamp(max=79.0)
        r = r + 0.05 * torch.randn(h, w, generator=g, dtype=torch.float64)
        valid = (torch.rand(h, w, generator=g) > 0.1).double()
        x, y, z = r * torch.cos(pitch) * torch.cos(-yaw), r * torch.cos(pitch) * torch.sin(-yaw), r * torch.sin(pitch)
        inten = torch.clamp(0.3 + 0.2 * torch.sin(cols / 7) + 0.1 * torch.randn(h, w, generator=g, dtype=torch.float64),
                            0, 1)
        img = torch.stack([r, x, y, z, inten, torch.ones_like(r)]) * valid
        img[5] = valid
        mask = torch.zeros(1, h, w, dtype=torch.float64)
        for _ in range(3):
            r0 = int(torch.randint(0, max(h - 8, 1), (1,), generator=g))
            c0 = int(torch.randint(0, max(w - 20, 1), (1,), generator=g))
            mask[:, r0:r0 + 8, c0:c0 + 20] = 1.0
        images.append(img)
        masks.append(mask)
    return torch.stack(images).float(), torch.stack(masks).float()


def rel_l2(a, b):
    return float((a.double() - b.double()).norm() / b.double().norm().clamp_min(1e-300))


def write_fixture(path, n, h, w, seed, cnum=38, gate=0.1):
    net = make(seed, cnum)
    ri, dm = synthetic_scan(n, h, w, seed + 1)
    with torch.no_grad():
        out64 = net.double()(ri.double(), dm.double())
        net.float()
        out32 = net(ri, dm)
    # The relative error that matters is the prediction's, under the mask (outside it the output
    # is the input): compare there.
    m = dm.bool().expand_as(out64["xyz"])
    errs = {k: rel_l2(out32[k][m[:, :out64[k].shape[1]]], out64[k][m[:, :out64[k].shape[1]]]) for k in OUTPUTS}
    if any(e > TOLERANCE * gate for e in errs.values()):
        raise SystemExit(f"{path}: float32 PyTorch is {errs} from float64 under the mask, over {gate} x the "
                         f"tolerance {TOLERANCE}: a float32 engine could not be held to it")
    desc = (f"M²G-Net width {cnum} seed {seed}, {n}x{h}x{w} synthetic range image; float32 PyTorch vs float64 "
            "under the mask: " + ", ".join(f"{k} {e:.1e}" for k, e in errs.items()))
    extra = {"fixture.input.range_image": ri.numpy(), "fixture.input.dynamic_mask": dm.numpy()}
    extra.update({f"fixture.expected.{k}": out64[k].float().contiguous().numpy() for k in OUTPUTS})
    meta = {"depthc.fixture": json.dumps({"tolerance_rel_l2": TOLERANCE, "description": desc})}
    export(net, {"range_image": ri[:1], "dynamic_mask": dm[:1]}, path,
           provenance=provenance(seed, cnum), spatial_multiple=m2g.SPATIAL_MULTIPLE, extra_tensors=extra,
           extra_metadata=meta)
    return desc


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", help="write a model file")
    ap.add_argument("--fixtures", help="write whole-network fixtures into this folder")
    ap.add_argument("--sizes", default="64x512", help="HxW[,HxW...] of the fixtures")
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED)
    ap.add_argument("--cnum", type=int, default=38, help="width (DeepFill's cnum)")
    a = ap.parse_args(argv)
    if not a.output and not a.fixtures:
        ap.error("give -o MODEL or --fixtures DIR")
    if a.output:
        net = make(a.seed, a.cnum)
        ri, dm = synthetic_scan(1, 64, 128, a.seed + 1)
        export(net, {"range_image": ri, "dynamic_mask": dm}, a.output,
               provenance=provenance(a.seed, a.cnum), spatial_multiple=m2g.SPATIAL_MULTIPLE)
        print(f"wrote {a.output} ({m2g.parameter_count(net) / 1e6:.2f} M parameters)")
    if a.fixtures:
        os.makedirs(a.fixtures, exist_ok=True)
        for size in a.sizes.split(","):
            h, w = (int(v) for v in size.lower().split("x"))
            path = os.path.join(a.fixtures, f"m2g__b{a.batch}_{h}x{w}.safetensors")
            print(path, write_fixture(path, a.batch, h, w, a.seed, a.cnum))


if __name__ == "__main__":
    main()
