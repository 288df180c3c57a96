#!/usr/bin/env python3
"""RGB-guided model files and whole-network fixtures: ENet, PENet (reference/penet.py) and NNNet
(reference/nnnet.py), with seeded random weights (reference/seeded_state.py) or, for ENet / PENet,
the authors' checkpoint (``convert.py`` does that; ``--init-from`` here too).

    # a model file
    python3 weights-format/tools/rgb_guided.py -o penet.safetensors --arch penet [--seed 0]
    # whole-network fixtures (tests/integration/rgb_guided.rs): inputs unpadded, expectation = the float64
    # module on the input zero-padded to a multiple of 32 (as depthc pads it), cropped back
    python3 weights-format/tools/rgb_guided.py --fixtures DIR [--archs enet,penet,nnnet] [--sizes 64x96,50x70] [--batch 2]
    # the check against the authors' own code (tests/integration/rgb_guided.rs): a checkpoint shaped like
    # pe.pth.tar / e.pth.tar (every key of penet_keys.json, the training-only layers and the int64
    # step counters included) holding the weights of tests/fixtures/authors/*, and that fixture's
    # inputs in depthc's conventions and its outputs under depthc's names
    python3 weights-format/tools/rgb_guided.py --authors-check DIR --arch penet|enet
"""

import argparse
import json
import os

import numpy as np
import torch
import torch.nn.functional as F

from depthc_torch import export  # noqa: E402
from depthc_models import nnnet, penet  # noqa: E402
from depthc_models import seeded_state  # noqa: E402
from depthc_models.seeded_state import seeded_state_dict  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
PACKAGE = os.path.dirname(HERE)
REPO = os.path.dirname(os.path.dirname(PACKAGE))  # the fixtures of a source checkout
AUTHORS_FIXTURES = {"penet": "penet_authors_c2.safetensors", "enet": "enet_authors.safetensors"}
# the authors' output names -> depthc's
AUTHORS_OUTPUTS = {"penet": {"refined_depth": "depth"},
                   "enet": {"output": "depth", "rgb_depth": "rgb_depth", "d_depth": "d_depth"}}

SPATIAL_MULTIPLE = 32
TOLERANCE = 1e-5
ARCHS = {"enet": penet.ENet, "penet": penet.PENet, "nnnet": nnnet.NNNet}
NAMES = {"enet": "ENet (PENet's backbone)", "penet": "PENet (PENet_C2: ENet + dilated, accelerated CSPN++)",
         "nnnet": "NNNet (new normal guided, two branches + dilated CSPN++)"}
OUTPUTS = {"enet": ("depth", "rgb_depth", "d_depth"), "penet": ("depth",), "nnnet": ("depth", "normals")}
# a KITTI-like camera (P_rect_02 of 2011_09_26 after the bottom-centre 352x1216 crop)
KITTI_INTRINSICS = (721.5377, 721.5377, 596.5593, 149.854)


def rel_l2(a, b):
    return float((a.double() - b.double()).norm() / b.double().norm().clamp_min(1e-300))


def input_conventions(arch):
    conv = {"rgb_required": True, "intrinsics_required": True, "rgb": "0-1 (depthc's rgb kind)",
            "intrinsics": "fx, fy, cx, cy of the input as given (after depthc's crop)"}
    if arch in ("enet", "penet"):
        conv["notes"] = ("the graph multiplies rgb by 255 (the authors feed 0-255) and adds 11.5 to cy "
                         "(the authors' loader shifts cy by 11.5 px for the bottom KITTI crop, where the "
                         "true shift is 23 px); the geometric encoding uses the constants 352 and 1216 "
                         "of the authors' code, halved per scale, whatever the input size")
    else:
        conv["notes"] = "the geometric encoding uses the input's own H and W"
    return conv


def example_inputs(h=64, w=96):
    g = torch.Generator().manual_seed(0)
    d = torch.rand(1, 1, h, w, generator=g) * 50 + 1
    return {"sparse_depth": d * (torch.rand(1, 1, h, w, generator=g) < 0.06),
            "rgb": torch.rand(1, 3, h, w, generator=g),
            "intrinsics": torch.tensor([KITTI_INTRINSICS])}


def random_inputs(n, h, w, seed):
    """LiDAR-like depth (1–81 m at about 5 % of the pixels), random colour, a KITTI-like camera
    varied per batch item."""
    g = torch.Generator().manual_seed(seed)
    d = torch.rand(n, 1, h, w, generator=g) * 80 + 1
    d = d * (torch.rand(n, 1, h, w, generator=g) < 0.05)
    rgb = torch.rand(n, 3, h, w, generator=g)
    k = torch.tensor([KITTI_INTRINSICS]) * (1 + 0.05 * (torch.rand(n, 4, generator=g) - 0.5))
    return {"sparse_depth": d, "rgb": rgb, "intrinsics": k}


# the input convolutions read metres (and ENet's 0-255 colour): drawn smaller so that the layers
# after them see O(1) activations (reference/seeded_state.py)
INPUT_SCALE = {"enet": seeded_state.ENET_INPUT_SCALE,
               "penet": seeded_state.prefixed(seeded_state.ENET_INPUT_SCALE, "backbone."),
               "nnnet": {"normal_branch.conv_init.0.weight": 0.1, "depth_branch.conv_init.0.weight": 0.1}}
# seed 6 keeps both of ENet's branches alive (with others one branch's ReLUs are almost all zero)
DEFAULT_SEED = 6


def make(arch, seed=DEFAULT_SEED, state=None):
    """The float32 module with seeded random weights, or with ``state`` (a state dict) loaded."""
    net = ARCHS[arch]()
    if state is None:
        shapes = [(k, tuple(v.shape)) for k, v in net.state_dict().items() if not k.endswith("num_batches_tracked")]
        state = seeded_state_dict(shapes, seed, scale=INPUT_SCALE[arch])
    net.load_state_dict({k: torch.as_tensor(np.asarray(v)) for k, v in state.items()}, strict=False)
    missing = [k for k in net.state_dict() if k not in state and not k.endswith("num_batches_tracked")]
    if missing:
        raise SystemExit(f"{arch}: the state dict lacks {len(missing)} tensors, e.g. {missing[:5]}")
    return net.float().eval()


def provenance(arch, seed):
    return {"model": f"{NAMES[arch]}, seeded random weights (seed {seed})", "licence": "MIT OR Apache-2.0",
            "source": f"weights-format/depthc_models/{'nnnet' if arch == 'nnnet' else 'penet'}.py, "
                      "reference/seeded_state.py", "training_data": "none",
            "input_conventions": input_conventions(arch)}


def output_names(arch):
    """PENet returns one tensor (named here); ENet and NNNet return dicts whose keys name them."""
    return ["depth"] if arch == "penet" else None


def write_model(path, arch, seed=0, state=None, prov=None):
    net = make(arch, seed, state)
    return export(net, example_inputs(), path, output_names=output_names(arch),
                  provenance=prov or provenance(arch, seed), spatial_multiple=SPATIAL_MULTIPLE)


def padded(x, m=SPATIAL_MULTIPLE):
    h, w = x.shape[2:]
    return F.pad(x, [0, -w % m, 0, -h % m])


def run64(net, inputs, h, w):
    """The float64 module on the inputs as depthc pads them; outputs cropped to h × w."""
    with torch.no_grad():
        out = net.double()(padded(inputs["sparse_depth"]).double(), padded(inputs["rgb"]).double(),
                           inputs["intrinsics"].double())
    net.float()
    out = out if isinstance(out, dict) else {"depth": out}
    return {k: v[..., :h, :w] for k, v in out.items()}


def write_fixture(path, arch, n, h, w, seed, gate=0.1):
    net = make(arch, seed)
    x = random_inputs(n, h, w, seed + 1)
    out64 = run64(net, x, h, w)
    with torch.no_grad():
        o32 = net(padded(x["sparse_depth"]), padded(x["rgb"]), x["intrinsics"])
    o32 = o32 if isinstance(o32, dict) else {"depth": o32}
    errs = {k: rel_l2(o32[k][..., :h, :w], out64[k]) for k in out64}
    if any(e > TOLERANCE * gate for e in errs.values()):
        raise SystemExit(f"{path}: float32 PyTorch is {errs} from float64, over {gate} x the tolerance "
                         f"{TOLERANCE}: a float32 engine could not be held to it")
    hp, wp = padded(x["sparse_depth"]).shape[2:]
    desc = (f"{NAMES[arch]} seed {seed}, inputs {n}x{h}x{w} padded to {hp}x{wp}, float32 PyTorch vs float64: "
            + ", ".join(f"{k} {e:.1e}" for k, e in errs.items()))
    extra = {f"fixture.input.{k}": v.numpy() for k, v in x.items()}
    extra.update({f"fixture.expected.{k}": v.float().contiguous().numpy() for k, v in out64.items()})
    meta = {"depthc.fixture": json.dumps({"tolerance_rel_l2": TOLERANCE, "description": desc,
                                          "padded_to": [hp, wp]})}
    export(net, example_inputs(), path, output_names=output_names(arch), provenance=provenance(arch, seed),
           spatial_multiple=SPATIAL_MULTIPLE, extra_tensors=extra, extra_metadata=meta)
    return desc


def authors_check(out_dir, arch):
    """Writes ``checkpoint.pth.tar`` (shaped like the authors' release), ``inputs.safetensors`` and
    ``expected.safetensors`` for the fixture of their own ``arch`` module."""
    from safetensors import safe_open
    from safetensors.numpy import save_file

    fixture = os.path.join(REPO, "tests", "fixtures", "authors", AUTHORS_FIXTURES[arch])
    with safe_open(fixture, "np") as f:
        meta = json.loads(f.metadata()["depthc.authors_fixture"])["weights"]
        t = {k: f.get_tensor(k) for k in f.keys()}
    keys = json.load(open(os.path.join(PACKAGE, "penet_keys.json")))
    table = keys["checkpoint"] if arch == "penet" else keys["enet"]["keys"]
    used = set(keys["used_by_eval"]) if arch == "penet" else set(table)
    shapes = [(k, tuple(v["shape"])) for k, v in table.items() if k in used and v["dtype"] == "float32"]
    state = seeded_state_dict(shapes, meta["seed"], gain=meta["gain"], skip=seeded_state.DEFAULT_SKIP,
                              scale=meta["scale"])
    if seeded_state.state_sha256(state) != meta["state_sha256"]:
        raise SystemExit(f"{fixture}: the regenerated weights do not hash to the fixture's {meta['state_sha256']}")
    # the training class's extra layers get weights of their own (the converter must ignore them)
    extra = [(k, tuple(v["shape"])) for k, v in table.items() if k not in used and v["dtype"] == "float32"]
    state.update(seeded_state_dict(extra, meta["seed"] + 1) if extra else {})
    ckpt = {k: torch.from_numpy(np.asarray(v, dtype=np.float32)) for k, v in state.items()}
    for k, v in table.items():
        if v["dtype"] == "int64":
            ckpt[k] = torch.tensor(1000, dtype=torch.int64)
    if set(ckpt) != set(table):
        raise SystemExit(f"checkpoint keys differ from the fact table: {sorted(set(ckpt) ^ set(table))[:5]}")
    os.makedirs(out_dir, exist_ok=True)
    torch.save({"epoch": 10, "model": ckpt, "best_result": None}, os.path.join(out_dir, "checkpoint.pth.tar"))
    k = t["K"].astype(np.float64)
    intrinsics = np.stack([k[:, 0, 0], k[:, 1, 1], k[:, 0, 2], k[:, 1, 2] - 11.5], 1)  # the model adds 11.5
    save_file({"sparse_depth": t["d"].astype(np.float32), "rgb": (t["rgb"].astype(np.float64) / 255).astype(np.float32),
               "intrinsics": intrinsics.astype(np.float32)}, os.path.join(out_dir, "inputs.safetensors"))
    save_file({ours: t[theirs].astype(np.float32) for theirs, ours in AUTHORS_OUTPUTS[arch].items()},
              os.path.join(out_dir, "expected.safetensors"))
    return len(ckpt)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", help="model file to write")
    ap.add_argument("--arch", choices=sorted(ARCHS), default="penet")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED, help="seed of the random weights")
    ap.add_argument("--init-from", help="ENet / PENet: the authors' checkpoint (what convert.py reads)")
    ap.add_argument("--fixtures", help="write whole-network fixtures to this folder")
    ap.add_argument("--archs", default="enet,penet,nnnet", help="comma-separated, for --fixtures")
    ap.add_argument("--sizes", default="64x96,50x70", help="HxW list for --fixtures")
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--authors-check", metavar="DIR",
                    help="write a checkpoint-shaped file, inputs and expectations of the authors' fixture of --arch")
    a = ap.parse_args(argv)
    if a.authors_check:
        if a.arch not in AUTHORS_FIXTURES:
            ap.error("--authors-check: --arch penet or enet")
        n = authors_check(a.authors_check, a.arch)
        print(f"{a.authors_check}: checkpoint.pth.tar ({n} tensors), inputs.safetensors, expected.safetensors")
    if a.fixtures:
        os.makedirs(a.fixtures, exist_ok=True)
        for arch in a.archs.split(","):
            if arch not in ARCHS:
                ap.error(f"--archs: unknown {arch!r} (known: {', '.join(sorted(ARCHS))})")
            for size in a.sizes.split(","):
                h, w = (int(v) for v in size.split("x"))
                path = os.path.join(a.fixtures, f"{arch}__{h}x{w}.safetensors")
                print(f"{path}: {write_fixture(path, arch, a.batch, h, w, a.seed)}")
    if a.output:
        state = None
        if a.init_from:
            from depthc_models import checkpoints

            state = checkpoints.load_penet_state_dict(a.init_from, a.arch)
        doc = write_model(a.output, a.arch, a.seed, state)
        print(f"{a.output}: {a.arch}, {len(doc['nodes'])} nodes")
    if not (a.output or a.fixtures or a.authors_check):
        ap.error("give -o, --fixtures or --authors-check")


if __name__ == "__main__":
    main()
