#!/usr/bin/env python3
"""Depth Anything V2 model files and whole-network fixtures (reference/dav2.py): seeded random
weights with the public checkpoints' keys, or a checkpoint (``convert.py`` does that; ``--init-from``
here too).

    # a model file (seeded weights; a checkpoint: convert.py depth_anything_v2_vits.pth -o ...)
    python3 weights-format/tools/dav2.py -o dav2_vits.safetensors [--encoder vits|vitb|vitl] [--seed 0]
    # whole-network fixtures (tests/integration/dav2.rs): expectation = the float64 module
    python3 weights-format/tools/dav2.py --fixtures DIR [--sizes 84x112] [--batch 2] [--encoder vits]
    # the check against the authors' own code (tests/integration/dav2.rs): depth_anything_v2_vits.pth, a plain
    # state dict like the release holding the weights of tests/fixtures/authors/dav2_vits_authors,
    # and that fixture's inputs / outputs under depthc's names (inputs_<case>, expected_<case>)
    python3 weights-format/tools/dav2.py --authors-check DIR
"""

import argparse
import json
import os

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
PACKAGE = os.path.dirname(HERE)
REPO = os.path.dirname(os.path.dirname(PACKAGE))  # the fixtures of a source checkout
from depthc_torch import export  # noqa: E402
from depthc_models import dav2  # noqa: E402
from depthc_models.seeded_state import state_sha256, seeded_state_dict_vit  # noqa: E402

TOLERANCE = 1e-4
SPATIAL_MULTIPLE = dav2.PATCH
OUTPUT = "inverse_depth"
DEFAULT_SEED = 0
GAIN = 0.6
# DPT's reassembly deconvolutions (stride = kernel) see shape[0] taps per output, not the recipe's
# shape[1]·k·k: sqrt(k·k) restores unit gain (the authors' fixture uses the same factors)
SCALE = {"depth_head.resize_layers.0.weight": 4.0, "depth_head.resize_layers.1.weight": 2.0}
AUTHORS_FIXTURE = os.path.join(REPO, "tests", "fixtures", "authors", "dav2_vits_authors.safetensors")
AUTHORS_CASES = ("b2_70x98", "b1_56x84")  # the cases whose inputs the fixture stores
NAMES = {"vits": "Depth Anything V2 Small (ViT-S)", "vitb": "Depth Anything V2 Base (ViT-B)",
         "vitl": "Depth Anything V2 Large (ViT-L)"}
TRAINING_DATA = ("Depth Anything V2: synthetic images (teacher), then pseudo-labelled real images (students); "
                 "see the paper")


def rel_l2(a, b):
    return float((a.double() - b.double()).norm() / b.double().norm().clamp_min(1e-300))


def input_conventions():
    return {
        "units": "none: relative inverse depth (larger = nearer), not metres",
        "rgb_required": True, "intrinsics_required": False, "rgb": "0-1 (depthc's rgb kind)",
        "spatial_multiple": SPATIAL_MULTIPLE,
        # The authors' image2tensor: Resize(518, 518, keep_aspect_ratio, ensure_multiple_of=14,
        # resize_method="lower_bound", INTER_CUBIC); depthc run applies it (SPEC.md) and resizes the
        # output back bilinearly with align_corners=True, as their infer_image does.
        "resize": {"multiple_of": SPATIAL_MULTIPLE, "lower_bound": 518, "method": "bicubic"},
        "notes": "depthc run resizes the image as the authors do (each side a multiple of 14, the aspect "
                 "kept, the shorter side at least 518 -- depthc run --input-size N changes it -- bicubic) "
                 "and resizes the output back (bilinear, align_corners); the graph itself takes H, W "
                 "multiples of 14 and normalises rgb with the ImageNet mean and std",
    }


def provenance(encoder, seed=None):
    return {"model": f"{NAMES[encoder]}" + ("" if seed is None else f", seeded random weights (seed {seed})"),
            "licence": "MIT OR Apache-2.0" if seed is not None else "unspecified",
            "source": "weights-format/depthc_models/dav2.py, reference/seeded_state.py",
            "training_data": "none" if seed is not None else "unspecified",
            "input_conventions": input_conventions()}


def checked_state(state, encoder):
    """``state`` ({name: array}) as the module takes it: every key of the checkpoint, exactly, with
    its shape; refuses (naming the tensors) anything else."""
    want = {k: tuple(v.shape) for k, v in dav2.DepthAnythingV2(encoder).state_dict().items()}
    missing, unknown = sorted(set(want) - set(state)), sorted(set(state) - set(want))
    if missing or unknown:
        raise SystemExit(f"dav2_{encoder}: {len(missing)} tensors missing (e.g. {missing[:4]}), {len(unknown)} not "
                         f"in the architecture (e.g. {unknown[:4]}): not an unmodified {NAMES[encoder]} checkpoint")
    bad = [f"{k} {list(np.shape(state[k]))} (want {list(s)})" for k, s in want.items() if tuple(np.shape(state[k])) != s]
    if bad:
        raise SystemExit(f"dav2_{encoder}: {len(bad)} tensors of the wrong shape: {'; '.join(bad[:4])}")
    return {k: torch.as_tensor(np.asarray(v)) for k, v in state.items()}


def make(encoder="vits", seed=DEFAULT_SEED, state=None):
    """The float32 module with ``state`` (a checkpoint's tensors) or seeded weights (VIT_RECIPE)."""
    net = dav2.DepthAnythingV2(encoder)
    if state is None:
        shapes = [(k, tuple(v.shape)) for k, v in net.state_dict().items()]
        state = seeded_state_dict_vit(shapes, seed, gain=GAIN, scale=SCALE)
    net.load_state_dict(checked_state(state, encoder), strict=True)
    return net.float().eval()


def example_rgb(h=28, w=42):
    return torch.rand(1, 3, h, w, generator=torch.Generator().manual_seed(0))


def write_model(path, encoder="vits", seed=DEFAULT_SEED, state=None, prov=None):
    net = make(encoder, seed, state)
    prov = prov or provenance(encoder, seed if state is None else None)
    return export(net, {"rgb": example_rgb()}, path, output_names=[OUTPUT], provenance=prov,
                  spatial_multiple=SPATIAL_MULTIPLE)


def random_rgb(n, h, w, seed):
    """A smooth colour field plus noise, 0-1 (a little more image-like than white noise)."""
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand(n, 3, max(h // 8, 2), max(w // 8, 2), generator=g)
    rgb = torch.nn.functional.interpolate(coarse, size=(h, w), mode="bilinear", align_corners=False)
    return (0.8 * rgb + 0.2 * torch.rand(n, 3, h, w, generator=g)).clamp(0, 1)


def write_fixture(path, encoder, n, h, w, seed, gate=0.5):
    """float32 PyTorch must be within ``gate`` x the tolerance of the float64 expectation (it is
    1.6e-6 at 2x84x112 and 1.6e-5 at 1x350x1204: twelve blocks of LayerNorm and softmax over up
    to 2151 tokens), leaving a float32 engine the rest."""
    net = make(encoder, seed)
    rgb = random_rgb(n, h, w, seed + 1)
    with torch.no_grad():
        want = net.double()(rgb.double())
        net.float()
        got32 = net(rgb)
    err = rel_l2(got32, want)
    if err > TOLERANCE * gate:
        raise SystemExit(f"{path}: float32 PyTorch is {err:.2e} from float64, over {gate} x the tolerance {TOLERANCE}")
    frac = float((want > 0).double().mean())
    desc = (f"{NAMES[encoder]} seeded (VIT_RECIPE seed {seed}), {n}x{h}x{w} rgb; float32 PyTorch vs float64 "
            f"rel L2 {err:.1e}; {frac:.0%} of the output > 0")
    extra = {"fixture.input.rgb": rgb.numpy(), f"fixture.expected.{OUTPUT}": want.float().contiguous().numpy()}
    meta = {"depthc.fixture": json.dumps({"tolerance_rel_l2": TOLERANCE, "description": desc})}
    export(net, {"rgb": rgb[:1]}, path, output_names=[OUTPUT], provenance=provenance(encoder, seed),
           spatial_multiple=SPATIAL_MULTIPLE, extra_tensors=extra, extra_metadata=meta)
    return desc


def authors_weights():
    """The authors' fixture's tensors, metadata, and its weights regenerated from dav2_keys.json
    (float64, sha256-checked)."""
    from safetensors import safe_open

    with safe_open(AUTHORS_FIXTURE, "np") as f:
        meta = json.loads(f.metadata()["depthc.authors_fixture"])
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    w = meta["weights"]
    with open(os.path.join(PACKAGE, "dav2_keys.json")) as f:
        keys = json.load(f)["encoders"]["vits"]["keys"]
    state = seeded_state_dict_vit([(k, tuple(v["shape"])) for k, v in keys.items()], w["seed"], gain=w["gain"],
                                  scale=w["scale"])
    if state_sha256(state) != w["state_sha256"]:
        raise SystemExit(f"{AUTHORS_FIXTURE}: the regenerated weights do not hash to the fixture's {w['state_sha256']}")
    return tensors, meta, state


def authors_check(out_dir):
    """Writes ``depth_anything_v2_vits.pth`` (a plain float32 state dict, the release's layout),
    ``inputs_<case>.safetensors`` (rgb) and ``expected_<case>.safetensors`` (inverse_depth)."""
    from safetensors.numpy import save_file

    tensors, meta, state = authors_weights()
    os.makedirs(out_dir, exist_ok=True)
    ckpt = {k: torch.from_numpy(v.astype(np.float32)) for k, v in state.items()}
    torch.save(ckpt, os.path.join(out_dir, "depth_anything_v2_vits.pth"))
    for case in AUTHORS_CASES:
        save_file({"rgb": tensors[f"{case}.rgb"]}, os.path.join(out_dir, f"inputs_{case}.safetensors"))
        save_file({OUTPUT: tensors[f"{case}.depth"].astype(np.float32)},
                  os.path.join(out_dir, f"expected_{case}.safetensors"))
    return len(ckpt)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", help="model file to write")
    ap.add_argument("--encoder", default="vits", choices=dav2.ENCODERS)
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED)
    ap.add_argument("--init-from", help="a checkpoint (depth_anything_v2_<encoder>.pth) instead of seeded weights")
    ap.add_argument("--fixtures", help="write whole-network fixtures into this folder")
    ap.add_argument("--sizes", default="84x112", help="HxW[,HxW...] (multiples of 14)")
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--authors-check", metavar="DIR",
                    help="write the checkpoint-shaped file, inputs and expectations of the authors' fixture")
    a = ap.parse_args(argv)
    if not (a.output or a.fixtures or a.authors_check):
        ap.error("give -o, --fixtures or --authors-check")
    if a.authors_check:
        n = authors_check(a.authors_check)
        print(f"{a.authors_check}: depth_anything_v2_vits.pth ({n} tensors), inputs_/expected_ "
              f"{', '.join(AUTHORS_CASES)}")
    if a.fixtures:
        os.makedirs(a.fixtures, exist_ok=True)
        for size in a.sizes.split(","):
            h, w = (int(v) for v in size.lower().split("x"))
            if h % 14 or w % 14:
                ap.error(f"--sizes {size}: H and W must be multiples of 14")
            path = os.path.join(a.fixtures, f"dav2_{a.encoder}__b{a.batch}_{h}x{w}.safetensors")
            print(f"{path}: {write_fixture(path, a.encoder, a.batch, h, w, a.seed)}")
    if a.output:
        state = None
        if a.init_from:
            from depthc_models import checkpoints

            state = checkpoints.load_state_dict(a.init_from)
        doc = write_model(a.output, a.encoder, a.seed, state)
        print(f"{a.output}: dav2_{a.encoder}, {len(doc['nodes'])} nodes")


if __name__ == "__main__":
    main()
