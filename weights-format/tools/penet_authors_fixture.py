"""Facts and fixtures from the authors' own PENet / ENet code (JUGGHM/PENet_ICRA2021), for the
depthc PENet reference module to reproduce.

This script is ours; it imports the authors' ``model.py`` and ``dataloaders/kitti_loader.py`` by
path from ``--src`` and runs them on the CPU (their ``__init__`` calls ``.cuda()``:
``torch.Tensor.cuda`` is patched to the identity at run time; their files are not edited). Nothing
of their code is copied into this repository; only the files this script writes are.

Reproduce (commit ee4318aaa82f72aa39fa97770196b167722e9515 of github.com/JUGGHM/PENet_ICRA2021)::

    git clone https://github.com/JUGGHM/PENet_ICRA2021 && git -C PENet_ICRA2021 checkout ee4318a
    mkdir -p /tmp/penet_src && git -C PENet_ICRA2021 archive HEAD | tar -x -C /tmp/penet_src
    python3 weights-format/tools/penet_authors_fixture.py --src /tmp/penet_src \\
        --keys weights-format/depthc_models/penet_keys.json --fixtures tests/fixtures/authors
    # optional, not committed: PENet_C2 at 352x1216 batch 1 (timing)
    python3 weights-format/tools/penet_authors_fixture.py --src /tmp/penet_src \\
        --full-size target/penet_authors_c2_352x1216.safetensors

Needs torch, numpy, safetensors (the authors' loader imports cv2, scipy, skimage at module level
without using them for what is called here; missing ones are stubbed with empty modules). The
script checks the git blob ids of the authors' files it runs against those at the commit above
and records them.

Outputs:

* ``--keys JSON``: the key fact table (``weights-format/depthc_models/penet_keys.json``).
* ``--fixtures DIR``: ``DIR/penet_authors_c2.safetensors`` (their ``PENet_C2``, the eval class for
  ``pe.pth.tar``) and ``DIR/enet_authors.safetensors`` (their ``ENet``, ``-n e``). Tensors: the
  inputs ``rgb`` [N,3,H,W], ``d`` [N,1,H,W], ``position`` [N,2,H,W], ``K`` [N,3,3] -- float32,
  because every value is exactly what their loader produces (rgb integers, d multiples of 1/256 as
  from a KITTI png, position from their AddCoordsNp in float32, K from their load_calib in float32)
  -- and the outputs in float64 (the network run in float64 on those inputs cast to float64):
  PENet ``refined_depth`` and ``coarse_depth`` (the backbone's last output, the depth the CSPN++
  stages start from); ENet ``rgb_depth``, ``d_depth``, ``output``. The weights are not stored:
  ``reference/seeded_state.py``'s ``seeded_state_dict(keys, seed, gain=, scale=)`` regenerates
  them (the exact call is in the metadata; ``state_sha256`` = ``seeded_state.state_sha256`` of
  the generated tensors, to check a regeneration before comparing outputs). Everything else of
  the state dict keeps the value their constructor gives it: ``encoder3/5/7`` (fixed re-indexing
  tensors) and ``num_batches_tracked`` (unused in eval).

The fixtures live in ``tests/fixtures/authors/``, not ``tests/fixtures/``: ``tests/integration/fixtures.rs``
loads every ``tests/fixtures/*.safetensors`` as a depthc model file, which these are not. The
metadata also records ``float32_rel_l2``: the same network run in float32 PyTorch against the
float64 output (about 3e-7 to 5e-7 here, so 1e-5 checks are reachable in float32). At 352x1216
batch 1 (``--full-size``) their PENet_C2 takes about 80 s in float64 on one thread of a shared
2-core Xeon, peak RSS about 11 GB.

Facts verified by running their code (torch 2.15 CPU, numpy 2.4):

* ``encoder3/5/7``: their constructor sets ``encoder[index] = 1`` with a list of lists, which
  torch 2.15 still reads as a tuple of index lists (with a deprecation warning that this will
  change); the script asserts the constructed tensors equal ``expected_encoder(ks)``, so a torch
  that changes the meaning fails here instead of producing a different fixture.

* ``position`` = their ``CoordConv.AddCoordsNp(H, W).call()`` ([H, W, 2]) through their loader's
  ``to_float_tensor`` (transpose to [2, H, W]); channel 0 = u = column: ``2*x/(W-1) - 1``,
  channel 1 = v = row: ``2*y/(H-1) - 1``; ``ENet.forward`` takes ``unorm = position[:, 0:1]``,
  ``vnorm = position[:, 1:2]``. Checked element-wise against the formula.
* ``K``: their ``load_calib()`` (P_rect_02 of ``dataloaders/calib_cam_to_cam.txt``, line 26,
  3x3 part, with cx - 13, cy - 11.5, float32) through ``to_float_tensor``, batched to [N,3,3] by
  the DataLoader. ``ENet.forward`` reads ``K[:, 1, 1]`` (fy, "f352"), ``K[:, 1, 2]`` (cy),
  ``K[:, 0, 0]`` (fx, "f1216"), ``K[:, 0, 2]`` (cx), per batch item: the fixtures use a
  different K per item (item 1 has fx, fy, cx, cy all changed, fx/fy by different factors).
* ``rgb`` 0-255 (their ``rgb_read`` keeps uint8, no normalisation anywhere), ``d`` metres with 0
  = no measurement.
* The geometry features (``GeometryFeature``) use the constants 352 and 1216 halved per scale
  (352/2^s, 1216/2^s for s = 0..5), never the input's size, and K unscaled at every scale:
  channels (in this order) ``z*(0.5*h*(v+1) - cy)/fy``, ``z*(0.5*w*(u+1) - cx)/fx``, ``z``, with
  u, v average-pooled (2x2) per scale and z the sparse depth min-pooled over valid pixels per
  scale (``SparseDownSampleClose``: 0 where a window has no measurement). So the geometry is the
  trained one only at 352x1216; at other sizes the coordinates are stretched to it.
* H and W must be multiples of 32: five stride-2 3x3 convolutions (padding 1: ceil(n/2)) in each
  encoder against the 2x2 average / max pooling of the geometry pyramid (floor(n/2)), whose
  level is concatenated inside every ``BasicBlockGeo``; also the five stride-2 transposed
  convolutions of the decoders (exactly 2x) are added to the encoder's skip features, and
  PENet_C2 up-samples its half-resolution stage x2. Their code fails at the first mismatch (the
  messages are in the key table, ``other_sizes``): 64x100 in ``rgb_encoder_layer5`` (W 25 -> 13
  by the conv, 12 by the pooling, when the block concatenates the geometry before ``conv2``:
  "Expected size 12 but got size 13"), 48x96 in ``rgb_encoder_layer9`` (H 3 -> 2 vs 1). 64x96 runs.
"""

import argparse
import contextlib
import hashlib
import importlib.util
import json
import os
import sys
import time
import traceback
import types

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
from depthc_models.seeded_state import (  # noqa: E402
    DEFAULT_GAIN, DEFAULT_SKIP, ENET_INPUT_SCALE, RECIPE, iter_seeded_state, prefixed, roles)

REPO = "https://github.com/JUGGHM/PENet_ICRA2021"
COMMIT = "ee4318aaa82f72aa39fa97770196b167722e9515"
# git blob ids of the files this script runs, at COMMIT
BLOBS = {
    "model.py": "573cb8b1df12edabf931048b72720483a5ca0d6b",
    "basic.py": "ac74343198e22bb3949c8e91771f23d519e970b6",
    "CoordConv.py": "f91783c9f5f9d7bee5e42bb5b2bcc6818d18c51c",
    "dataloaders/kitti_loader.py": "19265d12dc5b871bdd9ec56b765dc6dc4dfbfee4",
    "dataloaders/calib_cam_to_cam.txt": "04a75a0db03e02ab17a04b4b94d0a5064888ee0e",
    "main.py": "fb4c2b3347e6df207a3f3af0d63b2e576ae10a54",
}
PENET_ARGS = dict(network_model="pe", dilation_rate=2, convolutional_layer_encoding="xyz")
ENET_ARGS = dict(network_model="e", dilation_rate=2, convolutional_layer_encoding="xyz")
# One seed for both: PENet's "backbone.*" keys sort before all its other generated keys and in
# the same order as ENet's keys, so PENet's backbone gets exactly ENet's weights and the PENet
# fixture's coarse_depth equals the ENet fixture's output. Seed 6 of 1..8 was picked because
# both ENet branches give non-trivial depth (rgb_depth > 0 on 38 %, d_depth > 0 on 89 % of the
# pixels; with other seeds one branch's ReLU output is almost all zero).
SEED_WEIGHTS = 6
SEED_INPUTS = 20240603


def blob_id(path):
    with open(path, "rb") as f:
        data = f.read()
    return hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()


@contextlib.contextmanager
def cwd(path):
    old = os.getcwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)



def _on_import_path(src):
    """Their code imports its own modules by top-level name, so ``src`` must be on the import path:
    when it is not, rerun this command with ``src`` prepended to PYTHONPATH (nothing here edits
    ``sys.path``)."""
    if src in (os.path.abspath(p) for p in sys.path if p):
        return
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (src, os.environ.get("PYTHONPATH")) if p))
    os.execve(sys.executable, [sys.executable] + sys.argv, env)

def load_authors(src):
    """Their model.py and kitti_loader.py as modules (by path), with Tensor.cuda the identity."""
    src = os.path.abspath(src)
    blobs = {rel: blob_id(os.path.join(src, rel)) for rel in BLOBS}
    bad = {k: v for k, v in blobs.items() if BLOBS[k] != v}
    if bad:
        print(f"warning: files differ from commit {COMMIT}: {sorted(bad)}", file=sys.stderr)
    torch.Tensor.cuda = lambda self, *a, **k: self
    _on_import_path(src)
    for name in ("cv2", "scipy", "scipy.ndimage", "scipy.ndimage.interpolation", "skimage",
                 "skimage.transform"):
        try:
            importlib.import_module(name)
        except ImportError:
            sys.modules[name] = types.ModuleType(name)

    def load(name, rel):
        spec = importlib.util.spec_from_file_location(name, os.path.join(src, rel))
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod

    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = load("penet_authors_model", "model.py")
        loader = load("penet_authors_kitti_loader", "dataloaders/kitti_loader.py")
    return model, loader, blobs


def build(model_mod, cls, args):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # their encoder[list-of-lists] = 1 indexing
        return getattr(model_mod, cls)(types.SimpleNamespace(**args))


def expected_encoder(ks):
    """What their constructor builds for encoderK, written out: out channel K*K-1-j takes in
    channel j at kernel position (ks-1-j//ks, ks-1-j%ks)."""
    e = np.zeros((ks * ks, ks * ks, ks, ks))
    for j in range(ks * ks):
        e[ks * ks - 1 - j, j, ks - 1 - j // ks, ks - 1 - j % ks] = 1
    return e


# ---------------------------------------------------------------------------- Task A: keys


def describe(sd):
    return {k: {"shape": list(v.shape), "dtype": str(v.dtype).replace("torch.", "")}
            for k, v in sd.items()}


def key_table(model_mod, loader, src, blobs, command):
    train = build(model_mod, "PENet_C2_train", PENET_ARGS)
    ev = build(model_mod, "PENet_C2", PENET_ARGS)
    enet = build(model_mod, "ENet", ENET_ARGS)
    st, se, sn = train.state_dict(), ev.state_dict(), enet.state_dict()
    used = [k for k in st if k in se]
    extra = [k for k in st if k not in se]
    eval_only = [k for k in se if k not in st]
    for k in used:
        assert st[k].shape == se[k].shape and st[k].dtype == se[k].dtype, k
    res = ev.load_state_dict(st, strict=False)  # what main.py does with checkpoint['model']
    load = {"missing_keys": list(res.missing_keys), "unexpected_keys": list(res.unexpected_keys)}
    assert sorted(load["missing_keys"]) == sorted(eval_only), load
    assert sorted(load["unexpected_keys"]) == sorted(extra), load
    nbt = [k for k in st if k.endswith("num_batches_tracked")]
    assert all(st[k].dtype == torch.int64 for k in nbt)
    assert all(v.dtype == torch.float32 for k, v in st.items() if k not in nbt)
    enc = {}
    for ks in (3, 5, 7):
        name = f"encoder{ks}"
        p = getattr(ev, name)
        assert np.array_equal(p.detach().numpy(), expected_encoder(ks)), name
        enc[name] = {
            "shape": list(p.shape), "dtype": str(p.dtype).replace("torch.", ""),
            "in_eval_state_dict": name in se, "in_checkpoint_class_state_dict": name in st,
            "is_parameter": isinstance(p, torch.nn.Parameter), "requires_grad": p.requires_grad,
            "nonzeros": int((p != 0).sum()),
            "value": "ones at [K*K-1-j, j, ks-1-j//ks, ks-1-j%ks] for j in 0..K*K-1 (K = ks*ks), "
                     "zeros elsewhere",
        }
    backbone = sorted(k[len("backbone."):] for k in st if k.startswith("backbone."))
    assert backbone == sorted(sn), "ENet keys != PENet backbone keys"

    def count(m, trainable_only):
        return sum(p.numel() for p in m.parameters() if p.requires_grad or not trainable_only)

    other = {}
    for h, w in ((64, 100), (48, 96), (64, 96)):
        for cls, a in (("ENet", ENET_ARGS), ("PENet_C2", PENET_ARGS)):
            net = enet if cls == "ENet" else ev
            inp = {k: torch.from_numpy(v) for k, v in make_inputs(loader, 1, h, w, 0, src).items()}
            try:
                with torch.no_grad():
                    net.eval()(inp)
                other[f"{cls} {h}x{w}"] = "runs"
            except Exception as e:  # noqa: BLE001
                tb = [f for f in traceback.extract_tb(e.__traceback__)
                      if os.path.abspath(f.filename).startswith(os.path.abspath(src))]
                where = ", ".join(f"{os.path.basename(f.filename)}:{f.lineno} {f.name}"
                                  for f in tb[-2:])  # file, line and function only
                other[f"{cls} {h}x{w}"] = f"{type(e).__name__}: {e} (at {where})"
    return {
        "provenance": {
            "repo": REPO, "commit": COMMIT, "git_blob_ids": blobs, "command": command,
            "torch": torch.__version__,
            "checkpoint_class": "PENet_C2_train (main.py -n pe, not --evaluate, dilation_rate 2 "
                                "builds PENet_C2_train and saves model.module.state_dict())",
            "eval_class": "PENet_C2 (main.py -n pe --evaluate builds PENet_C2 and loads "
                          "checkpoint['model'] with strict=False)",
            "args": PENET_ARGS,
        },
        "counts": {
            "checkpoint_keys": len(st), "eval_keys": len(se), "used_by_eval": len(used),
            "extra_in_checkpoint": len(extra), "eval_only": len(eval_only),
            "num_batches_tracked_checkpoint": len(nbt),
            "num_batches_tracked_used_by_eval": sum(k.endswith("num_batches_tracked")
                                                    for k in used),
            "checkpoint_float_elements": sum(v.numel() for k, v in st.items() if k not in nbt),
            "parameters_checkpoint_class": count(train, False),
            "parameters_eval_class_trainable": count(ev, True),
            "parameters_eval_class_all": count(ev, False),
            "parameters_eval_used_from_checkpoint": sum(st[k].numel() for k in used
                                                        if "running_" not in k and k not in nbt),
            "enet_keys": len(sn), "enet_parameters": count(enet, False),
        },
        "checkpoint": describe(st),
        "used_by_eval": used,
        "extra_in_checkpoint": extra,
        "eval_only_not_in_checkpoint": eval_only,
        "eval_load_strict_false": load,
        "num_batches_tracked": nbt,
        "encoder_params": enc,
        "enet": {
            "how_saved": "main.py -n e builds ENet(args) (no wrapper) and saves "
                         "model.module.state_dict() of its DataParallel: keys have no prefix; "
                         "PENet training with -f loads them with model.backbone.load_state_dict("
                         "checkpoint['model']) (strict), so they equal PENet's 'backbone.*' keys "
                         "with the prefix stripped",
            "keys": describe(sn),
        },
        "other_sizes": other,
    }


# ---------------------------------------------------------------------------- Task B: fixtures


def make_inputs(loader, n, h, w, seed, src):
    """Inputs as their loader gives them (their AddCoordsNp, load_calib, to_float_tensor),
    stacked as their DataLoader does; float32 numpy."""
    rng = np.random.default_rng(seed)
    with cwd(src):
        k0 = loader.load_calib()
    items = []
    for i in range(n):
        rgb = rng.integers(0, 256, size=(h, w, 3)).astype(np.uint8)
        valid = rng.random((h, w, 1)) < 0.05
        d = np.where(valid, rng.integers(256, 80 * 256 + 1, size=(h, w, 1)) / 256.0, 0.0)
        pos = loader.CoordConv.AddCoordsNp(h, w).call()
        k = k0.copy()
        if i % 2 == 1:  # a second camera: every entry the network reads differs
            k[0, 0] *= 0.95
            k[1, 1] *= 0.97
            k[0, 2] += 5.0
            k[1, 2] -= 3.0
        to_t = loader.to_float_tensor
        items.append({"rgb": to_t(rgb), "d": to_t(d), "position": to_t(pos), "K": to_t(k)})
    out = {key: torch.stack([it[key] for it in items]).numpy() for key in items[0]}
    return out


def check_inputs(inp, loader, src):
    n, _, h, w = inp["rgb"].shape
    u = 2 * np.arange(w) / (w - 1) - 1
    v = 2 * np.arange(h) / (h - 1) - 1
    assert np.abs(inp["position"][:, 0] - u[None, None, :]).max() < 1e-6, "channel 0 is not u"
    assert np.abs(inp["position"][:, 1] - v[None, :, None]).max() < 1e-6, "channel 1 is not v"
    with cwd(src):
        k0 = loader.load_calib()
    with open(os.path.join(src, "dataloaders/calib_cam_to_cam.txt")) as f:
        line = f.readlines()[25]
    assert line.startswith("P_rect_02:"), line
    p = np.array([float(x) for x in line.split(":")[1].split()], np.float32).reshape(3, 4)
    want = p[:, :3].copy()
    want[0, 2] -= 13
    want[1, 2] -= 11.5
    assert np.array_equal(k0, want) and np.array_equal(inp["K"][0], want)
    assert inp["rgb"].min() >= 0 and inp["rgb"].max() <= 255
    return {"P_rect_02": p.tolist(), "K_item0": inp["K"][0].tolist()}


def fill_seeded(net, seed, gain, scale):
    """Float64, eval, every float tensor but the skipped ones from seeded_state_dict."""
    net = net.double().eval()
    sd = net.state_dict()
    keys = [(k, tuple(v.shape)) for k, v in sd.items()]
    h = hashlib.sha256()
    with torch.no_grad():
        for k, v in iter_seeded_state(keys, seed, gain=gain, scale=scale):  # sorted order
            h.update(v.astype("<f8").tobytes())
            sd[k].copy_(torch.from_numpy(v))
    skipped = [k for k, _, r in roles(keys) if r == "skip"]
    nbt = [k for k in skipped if k.endswith("num_batches_tracked")]
    kept = [k for k in skipped if k not in nbt] + [f"*.num_batches_tracked ({len(nbt)})"]
    return net, h.hexdigest(), kept


def run(net, inp):
    t = {k: torch.from_numpy(v).double() for k, v in inp.items()}
    t0 = time.perf_counter()
    with torch.no_grad():
        out = net(t)
    return out, time.perf_counter() - t0


def save(path, tensors, meta):
    from safetensors.numpy import save_file

    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tensors = {k: np.ascontiguousarray(v) for k, v in tensors.items()}
    save_file(tensors, path, metadata={"depthc.authors_fixture": json.dumps(meta, sort_keys=True)})
    print(f"wrote {path} ({os.path.getsize(path)} bytes)")


def stats(name, a):
    a = np.asarray(a)
    s = (f"{name}: shape {list(a.shape)} min {a.min():.4g} max {a.max():.4g} "
         f"mean {a.mean():.4g} std {a.std():.4g} finite {bool(np.isfinite(a).all())}")
    print(s)
    assert np.isfinite(a).all(), name
    return s


def fixture(model_mod, loader, src, blobs, command, cls, args, seed, n, h, w, gain, path):
    inp = make_inputs(loader, n, h, w, SEED_INPUTS, src)
    facts = check_inputs(inp, loader, src)
    net = build(model_mod, cls, args)
    if cls == "PENet_C2":
        for ks in (3, 5, 7):
            enc = getattr(net, f"encoder{ks}").detach().numpy()
            assert np.array_equal(enc, expected_encoder(ks)), ks
    scale = ENET_INPUT_SCALE if cls == "ENet" else prefixed(ENET_INPUT_SCALE, "backbone.")
    net, digest, skipped = fill_seeded(net, seed, gain, scale)
    captured = {}
    if cls == "PENet_C2":
        def hook(module, args, out):
            captured.setdefault("coarse", out[-1].clone())  # the float64 run's
            return None

        net.backbone.register_forward_hook(hook)
    out, secs = run(net, inp)
    print(f"{cls} {n}x{h}x{w} float64 forward: {secs:.2f} s ({torch.get_num_threads()} threads)")
    f32 = {}
    if h * w <= 64 * 96:  # the same network in float32: how far float32 arithmetic gets
        net32 = net.float()
        with torch.no_grad():
            o32 = net32({k: torch.from_numpy(v).float() for k, v in inp.items()})
        net.double()
        pairs = [("refined_depth", out, o32)] if cls == "PENet_C2" else list(
            zip(("rgb_depth", "d_depth", "output"), out, o32))
        for k, a64, a32 in pairs:
            f32[k] = float((a32.double() - a64).norm() / a64.norm())
    tensors = dict(inp)
    if cls == "PENet_C2":
        tensors["refined_depth"] = out.numpy()
        tensors["coarse_depth"] = captured["coarse"].numpy()
    else:
        for k, v in zip(("rgb_depth", "d_depth", "output"), out):
            tensors[k] = v.numpy()
    summary = [stats(k, v) for k, v in tensors.items() if k not in inp]
    meta = {
        "repo": REPO, "commit": COMMIT, "git_blob_ids": blobs, "class": cls, "args": args,
        "command": command, "torch": torch.__version__, "numpy": np.__version__,
        "weights": {"recipe": RECIPE, "module": "weights-format/depthc_models/seeded_state.py",
                    "call": f"seeded_state_dict(keys, seed={seed}, gain={gain}, "
                            f"skip={list(DEFAULT_SKIP)}, scale={json.dumps(scale)})",
                    "keys": "the state_dict keys and shapes of the class (penet_keys.json: "
                            "PENet_C2 = used_by_eval + encoder3/5/7; ENet = enet.keys)",
                    "seed": seed, "gain": gain, "scale": scale, "state_sha256": digest,
                    "kept_constructed": skipped},
        "inputs": {"seed": SEED_INPUTS, "batch": n, "height": h, "width": w,
                   "dtype": "float32 (exact loader values; run as float64)",
                   "rgb": "integers 0-255", "d": "metres, ~5 % valid, multiples of 1/256 in "
                   "[1, 80], 0 elsewhere", "position": "AddCoordsNp(H, W) -> [2,H,W]: u, v",
                   "K": "item 0 load_calib(); item 1: fx*0.95, fy*0.97, cx+5, cy-3", **facts},
        "outputs": "float64: " + "; ".join(summary),
        "float32_rel_l2": {k: float(f"{v:.2e}") for k, v in f32.items()},
    }
    save(path, tensors, meta)
    return secs, tensors


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--src", required=True, help="the authors' source, extracted at COMMIT")
    ap.add_argument("--keys", help="write the key fact table here")
    ap.add_argument("--fixtures", help="write penet_authors_c2 / enet_authors fixtures here")
    ap.add_argument("--full-size", help="PENet_C2 352x1216 batch 1 output file (timing)")
    ap.add_argument("--gain", type=float, default=DEFAULT_GAIN)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    argv = ["SRC" if x == a.src else x for x in sys.argv[1:]]
    command = "python3 weights-format/tools/penet_authors_fixture.py " + " ".join(argv)
    model_mod, loader, blobs = load_authors(a.src)
    if a.keys:
        table = key_table(model_mod, loader, a.src, blobs, command)
        os.makedirs(os.path.dirname(os.path.abspath(a.keys)), exist_ok=True)
        with open(a.keys, "w") as f:
            json.dump(table, f, indent=1)
            f.write("\n")
        print(f"wrote {a.keys}: {json.dumps(table['counts'])}")
        print(json.dumps(table["other_sizes"], indent=1))
    if a.fixtures:
        _, pe = fixture(model_mod, loader, a.src, blobs, command, "PENet_C2", PENET_ARGS,
                        SEED_WEIGHTS, 2, 64, 96, a.gain,
                        os.path.join(a.fixtures, "penet_authors_c2.safetensors"))
        _, en = fixture(model_mod, loader, a.src, blobs, command, "ENet", ENET_ARGS,
                        SEED_WEIGHTS, 2, 64, 96, a.gain,
                        os.path.join(a.fixtures, "enet_authors.safetensors"))
        assert np.array_equal(pe["coarse_depth"], en["output"]), "PENet backbone != ENet"
        print("PENet fixture's coarse_depth == ENet fixture's output (same weights, same inputs)")
    if a.full_size:
        secs, _ = fixture(model_mod, loader, a.src, blobs, command, "PENet_C2", PENET_ARGS,
                       SEED_WEIGHTS, 1, 352, 1216, a.gain, a.full_size)
        print(f"PENet_C2 352x1216 batch 1 float64 forward: {secs:.1f} s "
              f"({torch.get_num_threads()} threads)")


if __name__ == "__main__":
    main()
