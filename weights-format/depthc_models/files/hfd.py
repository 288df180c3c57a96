#!/usr/bin/env python3
"""HFD-Teacher student model files and whole-network fixtures (reference/hfd.py): seeded random
weights (no official weights exist), or a Depth Anything V2 checkpoint as the initialisation (the
sparse stem then zero: the student starts as the RGB model).

    # a model file (seeded weights; --init-from depth_anything_v2_vits.pth for the teacher's)
    python3 weights-format/tools/hfd.py -o hfd_vits.safetensors [--encoder vits|vitb|vitl] [--seed 0] [--max-depth 80]
    # whole-network fixtures (tests/integration/dav2.rs or tests/integration/hfd.rs): rgb + sparse depth, expectation =
    # the float64 module
    python3 weights-format/tools/hfd.py --fixtures DIR [--sizes 56x84] [--batch 2] [--encoder vits]
"""

import argparse
import json
import os

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
from depthc_models.files.dav2 import GAIN, SCALE, random_rgb, rel_l2  # noqa: E402
from depthc_torch import export  # noqa: E402
from depthc_models import hfd  # noqa: E402
from depthc_models.seeded_state import seeded_state_dict_vit  # noqa: E402

TOLERANCE = 1e-4
SPATIAL_MULTIPLE = hfd.PATCH
OUTPUT = "depth"
DEFAULT_SEED = 0
DEFAULT_MAX_DEPTH = 80.0
# The sparse stem's input is depth / max_depth at ~5 % of the pixels: a patch sums ~10 values of
# O(0.3) where the RGB stem sums 588 of O(1). Seeded at VIT_RECIPE's fan-in scale it would move the
# tokens by ~1 %: ×8 makes it a visible part of them, so the fixture checks the stem.
SPARSE_SCALE = {"sparse_embed.proj.weight": 8.0}
MIN_SPARSE_EFFECT = 1e-2  # rel L2 of the output with vs without the sparse depth, at the least
NAMES = {"vits": "HFD-Teacher student (ViT-S)", "vitb": "HFD-Teacher student (ViT-B)",
         "vitl": "HFD-Teacher student (ViT-L)"}


def input_conventions(max_depth):
    return {
        "units": "metres", "rgb_required": True, "intrinsics_required": False, "rgb": "0-1 (depthc's rgb kind)",
        "spatial_multiple": SPATIAL_MULTIPLE,
        "notes": f"H and W must be multiples of 14 (resize, as for Depth Anything V2); sparse_depth in metres, "
                 f"0 = no measurement, divided by max_depth {max_depth:g} m inside the graph; depth = "
                 f"{max_depth:g} m x sigmoid; the graph normalises rgb with the ImageNet mean and std",
    }


def provenance(encoder, max_depth, seed=None):
    return {"model": NAMES[encoder] + ("" if seed is None else f", seeded random weights (seed {seed})"),
            "licence": "MIT OR Apache-2.0" if seed is not None else "unspecified",
            "source": "weights-format/depthc_models/hfd.py, reference/seeded_state.py",
            "training_data": "none" if seed is not None else "unspecified",
            "input_conventions": input_conventions(max_depth)}


def make(encoder="vits", seed=DEFAULT_SEED, max_depth=DEFAULT_MAX_DEPTH, teacher_state=None):
    """The float32 student: seeded weights (VIT_RECIPE, the sparse stem included) or a Depth
    Anything V2 state dict (``load_teacher``: the stem stays zero)."""
    net = hfd.HFDStudent(encoder, max_depth)
    if teacher_state is not None:
        net.load_teacher({k: torch.as_tensor(np.asarray(v)) for k, v in teacher_state.items()})
    else:
        shapes = [(k, tuple(v.shape)) for k, v in net.state_dict().items()]
        state = seeded_state_dict_vit(shapes, seed, gain=GAIN, scale={**SCALE, **SPARSE_SCALE})
        net.load_state_dict({k: torch.as_tensor(v) for k, v in state.items()}, strict=True)
    return net.float().eval()


def synthetic_sparse(n, h, w, seed, max_depth=DEFAULT_MAX_DEPTH, density=0.05):
    """A smooth metric depth field (a floor rising to the horizon, 2–0.6·max_depth) sampled at
    ``density`` of the pixels, 0 elsewhere: LiDAR-like input, [N, 1, H, W]."""
    g = torch.Generator().manual_seed(seed)
    rows = torch.linspace(1, 0, h).view(1, 1, h, 1)
    coarse = torch.rand(n, 1, max(h // 14, 2), max(w // 14, 2), generator=g)
    bumps = torch.nn.functional.interpolate(coarse, size=(h, w), mode="bilinear", align_corners=False)
    depth = 2.0 + (0.6 * max_depth - 2.0) * (1 - rows) ** 2 * (0.5 + 0.5 * bumps)
    keep = torch.rand(n, 1, h, w, generator=g) < density
    return torch.where(keep, depth, torch.zeros_like(depth))


def write_model(path, encoder="vits", seed=DEFAULT_SEED, max_depth=DEFAULT_MAX_DEPTH, teacher_state=None):
    net = make(encoder, seed, max_depth, teacher_state)
    example = {"rgb": random_rgb(1, 28, 42, 0), "sparse_depth": synthetic_sparse(1, 28, 42, 0, max_depth)}
    prov = provenance(encoder, max_depth, seed if teacher_state is None else None)
    if teacher_state is not None:
        prov["source"] += " (encoder and head from a Depth Anything V2 checkpoint, sparse stem zero)"
    return export(net, example, path, output_names=[OUTPUT], provenance=prov, spatial_multiple=SPATIAL_MULTIPLE)


def write_fixture(path, encoder, n, h, w, seed, max_depth=DEFAULT_MAX_DEPTH, gate=0.1):
    net = make(encoder, seed, max_depth)
    rgb = random_rgb(n, h, w, seed + 1)
    sparse = synthetic_sparse(n, h, w, seed + 2, max_depth)
    with torch.no_grad():
        net.double()
        want = net(rgb.double(), sparse.double())
        without = net(rgb.double(), torch.zeros_like(sparse, dtype=torch.float64))
        net.float()
        got32 = net(rgb, sparse)
    err = rel_l2(got32, want)
    if err > TOLERANCE * gate:
        raise SystemExit(f"{path}: float32 PyTorch is {err:.2e} from float64, over {gate} x the tolerance {TOLERANCE}")
    effect = rel_l2(without, want)
    if effect < MIN_SPARSE_EFFECT:
        raise SystemExit(f"{path}: the sparse depth moves the output by {effect:.1e} rel L2 only (< "
                         f"{MIN_SPARSE_EFFECT}): the fixture would not check the sparse stem")
    inside = float(((want > 0.01 * max_depth) & (want < 0.99 * max_depth)).double().mean())
    if inside < 0.9:
        raise SystemExit(f"{path}: only {inside:.0%} of the output is off the sigmoid's ends: saturated")
    desc = (f"{NAMES[encoder]} seeded (VIT_RECIPE seed {seed}, sparse stem x{SPARSE_SCALE['sparse_embed.proj.weight']:g}), "
            f"max_depth {max_depth:g} m, {n}x{h}x{w} rgb + sparse depth ({float((sparse > 0).double().mean()):.1%} "
            f"of the pixels); float32 PyTorch vs float64 rel L2 {err:.1e}; the sparse depth moves the output by "
            f"{effect:.1e} rel L2; output {float(want.min()):.2f}-{float(want.max()):.2f} m")
    extra = {"fixture.input.rgb": rgb.numpy(), "fixture.input.sparse_depth": sparse.numpy(),
             f"fixture.expected.{OUTPUT}": want.float().contiguous().numpy()}
    meta = {"depthc.fixture": json.dumps({"tolerance_rel_l2": TOLERANCE, "description": desc})}
    export(net, {"rgb": rgb[:1], "sparse_depth": sparse[:1]}, path, output_names=[OUTPUT],
           provenance=provenance(encoder, max_depth, seed), spatial_multiple=SPATIAL_MULTIPLE,
           extra_tensors=extra, extra_metadata=meta)
    return desc


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", help="model file to write")
    ap.add_argument("--encoder", default="vits", choices=hfd.ENCODERS)
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED)
    ap.add_argument("--max-depth", type=float, default=DEFAULT_MAX_DEPTH, help="metres (80 KITTI, 10 NYU)")
    ap.add_argument("--init-from", help="a Depth Anything V2 checkpoint (depth_anything_v2_<encoder>.pth) "
                                        "for the encoder and head instead of seeded weights")
    ap.add_argument("--fixtures", help="write whole-network fixtures into this folder")
    ap.add_argument("--sizes", default="56x84", help="HxW[,HxW...] (multiples of 14)")
    ap.add_argument("--batch", type=int, default=2)
    a = ap.parse_args(argv)
    if not (a.output or a.fixtures):
        ap.error("give -o or --fixtures")
    if a.fixtures:
        os.makedirs(a.fixtures, exist_ok=True)
        for size in a.sizes.split(","):
            h, w = (int(v) for v in size.lower().split("x"))
            if h % 14 or w % 14:
                ap.error(f"--sizes {size}: H and W must be multiples of 14")
            path = os.path.join(a.fixtures, f"hfd_{a.encoder}__b{a.batch}_{h}x{w}.safetensors")
            print(f"{path}: {write_fixture(path, a.encoder, a.batch, h, w, a.seed, a.max_depth)}")
    if a.output:
        state = None
        if a.init_from:
            from depthc_models import checkpoints

            state = checkpoints.load_state_dict(a.init_from)
        doc = write_model(a.output, a.encoder, a.seed, a.max_depth, state)
        print(f"{a.output}: hfd_{a.encoder}, {len(doc['nodes'])} nodes")


if __name__ == "__main__":
    main()
