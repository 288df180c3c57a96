"""Facts and fixtures from the authors' own Depth Anything V2 code (DepthAnything/Depth-Anything-V2),
for the depthc reference module (reference/dav2.py) and the engine to reproduce.

This script is ours; it imports the authors' ``depth_anything_v2`` package by path from ``--src``
and runs it on the CPU (without xFormers their ``MemEffAttention`` falls back to the plain
``Attention.forward``: the script asserts xFormers is absent). Nothing of their code is copied into
this repository; only the files this script writes are.

Reproduce (commit a561b849ebae10a6f5ef49e26c83cbbcd36c71bf of
github.com/DepthAnything/Depth-Anything-V2)::

    git clone https://github.com/DepthAnything/Depth-Anything-V2 && git -C Depth-Anything-V2 checkout a561b84
    mkdir -p /tmp/dav2_src && git -C Depth-Anything-V2 archive HEAD depth_anything_v2 run.py | tar -x -C /tmp/dav2_src
    python3 weights-format/tools/dav2_authors_fixture.py --src /tmp/dav2_src \\
        --keys weights-format/depthc_models/dav2_keys.json --fixtures tests/fixtures/authors
    # their whole infer_image path (cv2 needed) on two seeded images
    python3 weights-format/tools/dav2_authors_fixture.py --src /tmp/dav2_src --pipeline tests/fixtures/authors

Needs torch, torchvision (their ``dpt.py`` imports ``Compose``), numpy, safetensors; ``cv2`` is
stubbed when missing (imported at module level, used only by their image pre-processing, which
is not run here). The script checks the git blob ids of the authors' files against those at the
commit above and records them.

Outputs:

* ``--keys JSON``: the key fact table (``weights-format/depthc_models/dav2_keys.json``): for
  ``vits``, ``vitb``, ``vitl`` (their ``run.py`` ``model_configs``) every ``state_dict`` key of
  their ``DepthAnythingV2`` with shape and dtype (the layout of ``depth_anything_v2_<enc>.pth``:
  ``run.py`` loads the file with ``load_state_dict`` (strict) into that module), parameter counts,
  the configuration facts, and which keys their forward never reads.
* ``--fixtures DIR``: ``DIR/dav2_vits_authors.safetensors``: their ViT-S with seeded weights
  (``reference/seeded_state.py``, recipe ``VIT_RECIPE``: the call is in the metadata, with the
  ``state_sha256`` of the generated tensors), run in float64 on the CPU. Per case ``<c>`` (``b2_70x98``:
  batch 2, 70x98; ``b1_56x84``: batch 1, 56x84): ``<c>.rgb`` [N,3,H,W] float32 in 0-1 (the input
  depthc takes; exactly representable), ``<c>.depth`` float64 [N,1,H,W] = their ``forward`` on
  ``(rgb - mean) / std`` (ImageNet, computed in float64) with the channel put back
  (their output is [N,H,W]). ``b1_518x518`` (the training size: the only one where the position
  embeddings are used uninterpolated): its rgb is not stored but regenerated from
  ``numpy.random.default_rng(seed).random((1,3,518,518), dtype=float32)`` (seed and sha256 of the
  bytes in the metadata) and only every 7th row and column of the output is stored
  (``b1_518x518.depth_every7`` [1,1,74,74]), to keep the file small. The metadata also records
  the float32 PyTorch run's relative L2 against float64 per case.
"""

import argparse
import copy
import hashlib
import importlib
import json
import logging
import os
import sys
import time
import types

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
from depthc_models.seeded_state import VIT_RECIPE, iter_seeded_state_vit  # noqa: E402

REPO = "https://github.com/DepthAnything/Depth-Anything-V2"
COMMIT = "a561b849ebae10a6f5ef49e26c83cbbcd36c71bf"
# git blob ids of the files this script runs (or reads facts from), at COMMIT
BLOBS = {
    "depth_anything_v2/dpt.py": "18d3e6f8b5c973aea5d4927ef783d43053ba6429",
    "depth_anything_v2/dinov2.py": "83d250818c721c6df3b30d3f4352945527701615",
    "depth_anything_v2/dinov2_layers/__init__.py": "8120f4bc83066cb3f825ce32daa3b437f88486f1",
    "depth_anything_v2/dinov2_layers/attention.py": "815a2bf53dbec496f6a184ed7d03bcecb7124262",
    "depth_anything_v2/dinov2_layers/block.py": "25488f57cc0ad3c692f86b62555f6668e2a66db1",
    "depth_anything_v2/dinov2_layers/drop_path.py": "af05625984dd14682cc96a63bf0c97bab1f123b1",
    "depth_anything_v2/dinov2_layers/layer_scale.py": "ca5daa52bd81d3581adeb2198ea5b7dba2a3aea1",
    "depth_anything_v2/dinov2_layers/mlp.py": "5e4b315f972f9a9f54aef1e4ef4e81b52976f018",
    "depth_anything_v2/dinov2_layers/patch_embed.py": "574abe41175568d700a389b8b96d1ba554914779",
    "depth_anything_v2/dinov2_layers/swiglu_ffn.py": "b3324b266fb0a50ccf8c3a0ede2ae10ac4dfa03e",
    "depth_anything_v2/util/blocks.py": "382ea183a40264056142afffc201c992a2b01d37",
    "depth_anything_v2/util/transform.py": "b14aacd44ea086b01725a9ca68bb49eadcf37d73",
    "run.py": "14810ff39a17e60354e2199d62708b197e97d750",
}
# run.py's model_configs (the checkpoints' constructor arguments)
CONFIGS = {
    "vits": {"encoder": "vits", "features": 64, "out_channels": [48, 96, 192, 384]},
    "vitb": {"encoder": "vitb", "features": 128, "out_channels": [96, 192, 384, 768]},
    "vitl": {"encoder": "vitl", "features": 256, "out_channels": [256, 512, 1024, 1024]},
}
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
SEED_WEIGHTS = 1
SEED_INPUTS = 20241216
GAIN = 0.6
# DPT's reassembly deconvolutions have stride = kernel: each output sees shape[0] taps, not the
# recipe's shape[1]·k·k; sqrt(k·k) restores unit gain
SCALE = {"depth_head.resize_layers.0.weight": 4.0, "depth_head.resize_layers.1.weight": 2.0}
# (name, batch, H, W, stored every k-th row/column of the output or None, rgb stored)
CASES = (("b2_70x98", 2, 70, 98, None, True), ("b1_56x84", 1, 56, 84, None, True),
         ("b1_518x518", 1, 518, 518, 7, False))


def blob_id(path):
    with open(path, "rb") as f:
        data = f.read()
    return hashlib.sha1(b"blob %d\0" % len(data) + data).hexdigest()



def _on_import_path(src):
    """Their code imports its own modules by top-level name, so ``src`` must be on the import path:
    when it is not, rerun this command with ``src`` prepended to PYTHONPATH (nothing here edits
    ``sys.path``)."""
    if src in (os.path.abspath(p) for p in sys.path if p):
        return
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (src, os.environ.get("PYTHONPATH")) if p))
    os.execve(sys.executable, [sys.executable] + sys.argv, env)

def load_authors(src):
    """Their ``depth_anything_v2.dpt`` module (by path), cv2 stubbed when missing."""
    src = os.path.abspath(src)
    blobs = {rel: blob_id(os.path.join(src, rel)) for rel in BLOBS}
    bad = {k: v for k, v in blobs.items() if BLOBS[k] != v}
    if bad:
        print(f"warning: files differ from commit {COMMIT}: {sorted(bad)}", file=sys.stderr)
    try:
        importlib.import_module("cv2")
    except ImportError:
        cv2 = types.ModuleType("cv2")
        cv2.INTER_AREA, cv2.INTER_CUBIC, cv2.INTER_NEAREST, cv2.INTER_LINEAR = 3, 2, 0, 1
        sys.modules["cv2"] = cv2
    logging.getLogger("dinov2").setLevel(logging.ERROR)  # "xFormers not available"
    _on_import_path(src)
    dpt = importlib.import_module("depth_anything_v2.dpt")
    attention = importlib.import_module("depth_anything_v2.dinov2_layers.attention")
    block = importlib.import_module("depth_anything_v2.dinov2_layers.block")
    assert os.path.abspath(dpt.__file__).startswith(src), dpt.__file__
    assert not attention.XFORMERS_AVAILABLE and not block.XFORMERS_AVAILABLE, \
        "xFormers is installed: their attention would not be the plain softmax(q k^T) v path"
    return dpt, blobs


def describe(sd):
    return {k: {"shape": list(v.shape), "dtype": str(v.dtype).replace("torch.", "")} for k, v in sd.items()}


def unread_keys(net, x):
    """State-dict keys whose tensors get no gradient from the output: parameters the forward never
    reads."""
    net = net.double().train(False)
    net.zero_grad(set_to_none=True)
    net(x.double()).sum().backward()
    names = {id(p): k for k, p in net.named_parameters()}
    return sorted(names[id(p)] for p in net.parameters() if p.grad is None)


def key_table(dpt, blobs, command):
    out = {"provenance": {
        "repo": REPO, "commit": COMMIT, "git_blob_ids": blobs, "command": command,
        "torch": torch.__version__,
        "how": "DepthAnythingV2(**model_configs[encoder]).state_dict() of their depth_anything_v2/dpt.py "
               "(run.py builds the module this way and loads checkpoints/depth_anything_v2_<encoder>.pth "
               "with load_state_dict, strict: the checkpoint is a plain state dict with exactly these keys)",
    }, "encoders": {}}
    for enc, cfg in CONFIGS.items():
        torch.manual_seed(0)
        net = dpt.DepthAnythingV2(**cfg)
        keys = describe(net.state_dict())
        vit = net.pretrained
        blk = vit.blocks[0]
        facts = {
            "model_config": cfg,
            "intermediate_layer_idx": net.intermediate_layer_idx[enc],
            "embed_dim": vit.embed_dim, "depth": len(vit.blocks), "num_heads": vit.num_heads,
            "patch_size": vit.patch_size, "pos_embed_grid": int(round((vit.pos_embed.shape[1] - 1) ** 0.5)),
            "interpolate_offset": vit.interpolate_offset, "interpolate_antialias": vit.interpolate_antialias,
            "layer_norm_eps": blk.norm1.eps, "mlp_hidden": blk.mlp.fc1.out_features,
            "layer_scale_init": float(blk.ls1.gamma.detach()[0]),
            "attention_class": type(blk.attn).__name__, "attention_scale": blk.attn.scale,
            "chunked_blocks": vit.chunked_blocks, "num_register_tokens": vit.num_register_tokens,
            "use_clstoken": net.depth_head.use_clstoken,
            "parameters": sum(p.numel() for p in net.parameters()),
        }
        if enc == "vits":  # the same structure for all three; vits is quick to run
            x = torch.rand(1, 3, 56, 70, generator=torch.Generator().manual_seed(0))
            facts["never_read_by_forward"] = unread_keys(net, x)
            with torch.no_grad():
                facts["output_shape_for_input_1x3x56x70"] = list(net(x.double()).shape)
        out["encoders"][enc] = {"facts": facts, "keys": keys}
    return out


def seeded_weights(net, seed):
    """Float64 weights of ``VIT_RECIPE`` for every state-dict key; returns the sha256 and the call."""
    sd = net.state_dict()
    keys = [(k, tuple(v.shape)) for k, v in sd.items()]
    h = hashlib.sha256()
    with torch.no_grad():
        for k, v in iter_seeded_state_vit(keys, seed, gain=GAIN, scale=SCALE):
            h.update(v.astype("<f8").tobytes())
            sd[k].copy_(torch.from_numpy(v))
    call = (f"seeded_state_dict_vit(keys, seed={seed}, gain={GAIN}, linear_gain=1.0, "
            f"scale={json.dumps(SCALE)})")
    return h.hexdigest(), call


def normalise(rgb):
    mean = torch.tensor(IMAGENET_MEAN, dtype=torch.float64).view(1, 3, 1, 1)
    std = torch.tensor(IMAGENET_STD, dtype=torch.float64).view(1, 3, 1, 1)
    return (rgb.double() - mean) / std


def case_rgb(seed, n, h, w):
    return np.random.default_rng(seed).random((n, 3, h, w), dtype=np.float32)


def stats(name, a):
    a = np.asarray(a)
    s = (f"{name}: shape {list(a.shape)} min {a.min():.4g} max {a.max():.4g} mean {a.mean():.4g} "
         f"std {a.std():.4g} >0 {float((a > 0).mean()):.3f}")
    print(s)
    assert np.isfinite(a).all(), name
    return s


def fixtures(dpt, blobs, command, path):
    from safetensors.numpy import save_file

    net = dpt.DepthAnythingV2(**CONFIGS["vits"]).double().eval()
    digest, call = seeded_weights(net, SEED_WEIGHTS)
    tensors, cases = {}, {}
    for i, (name, n, h, w, every, store_rgb) in enumerate(CASES):
        seed = SEED_INPUTS + i
        rgb = case_rgb(seed, n, h, w)
        x = normalise(torch.from_numpy(rgb))
        t0 = time.perf_counter()
        with torch.no_grad():
            d64 = net(x).unsqueeze(1)
        secs = time.perf_counter() - t0
        with torch.no_grad():  # a float32 copy: .float().double() would round the weights
            d32 = copy.deepcopy(net).float()(x.float()).unsqueeze(1).double()
        f32 = float((d32 - d64).norm() / d64.norm())
        sub = d64 if every is None else d64[:, :, ::every, ::every]
        key = "depth" if every is None else f"depth_every{every}"
        tensors[f"{name}.{key}"] = sub.numpy()
        if store_rgb:
            tensors[f"{name}.rgb"] = rgb
        cases[name] = {"batch": n, "height": h, "width": w, "patch_grid": [h // 14, w // 14],
                       "rgb_seed": seed, "rgb_sha256": hashlib.sha256(rgb.tobytes()).hexdigest(),
                       "rgb_stored": store_rgb, "output_rows_cols_every": every or 1,
                       "float64_forward_s": round(secs, 2), "float32_rel_l2": float(f"{f32:.2e}"),
                       "output": stats(f"{name}.{key}", sub.numpy())}
        print(f"{name}: float64 {secs:.2f} s, float32 rel L2 {f32:.2e}")
    meta = {
        "repo": REPO, "commit": COMMIT, "git_blob_ids": blobs, "class": "DepthAnythingV2",
        "args": CONFIGS["vits"], "command": command, "torch": torch.__version__, "numpy": np.__version__,
        "weights": {"recipe": VIT_RECIPE, "module": "weights-format/depthc_models/seeded_state.py",
                    "call": call, "keys": "reference/dav2_keys.json encoders.vits.keys (all of them)",
                    "seed": SEED_WEIGHTS, "gain": GAIN, "scale": SCALE, "state_sha256": digest},
        "inputs": {"rgb": "numpy.random.default_rng(rgb_seed).random((N, 3, H, W), dtype=float32), 0-1; "
                          "their forward gets (rgb - mean) / std in float64 (ImageNet mean "
                          f"{list(IMAGENET_MEAN)}, std {list(IMAGENET_STD)})"},
        "outputs": "their forward(x) [N, H, W] float64 with the channel put back: [N, 1, H, W]",
        "cases": cases,
    }
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    save_file({k: np.ascontiguousarray(v) for k, v in tensors.items()}, path,
              metadata={"depthc.authors_fixture": json.dumps(meta, sort_keys=True)})
    print(f"wrote {path} ({os.path.getsize(path)} bytes)")


# Their whole inference path (infer_image: image2tensor's resize + normalisation, forward, resize
# back) on seeded uint8 images: (name, H, W, input_size) — up-scaled landscape, down-scaled portrait.
PIPELINE_CASES = [("up_45x61_s56", 45, 61, 56), ("down_120x90_s42", 120, 90, 42)]
SEED_PIPELINE = 20261216


def pipeline_image(seed, h, w):
    """A uint8 RGB image [H, W, 3] with smooth structure and noise (what bicubic resizing sees)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:h, 0:w]
    base = np.stack([np.sin(x / 5.0 + c) * np.cos(y / 7.0 - c) for c in range(3)], -1)
    img = 127.5 + 90 * base + rng.normal(0, 20, (h, w, 3))
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def pipeline(dpt, blobs, command, path):
    """``DIR/dav2_vits_authors_infer_image.safetensors``: per case ``<c>.image`` uint8 [H, W, 3] RGB
    (what a PNG of it holds), ``<c>.net_input`` float32 [1, 3, h, w] (their ``image2tensor``: resized
    in float64, normalised, cast to float32 by their ``PrepareForNet``), ``<c>.depth`` float32
    [1, 1, H, W] (their ``infer_image`` with the module in float32, as their pipeline runs: the
    output resized back). Their code gets the image as ``cv2.imread`` would give it (BGR)."""
    import cv2  # noqa: F401  (theirs needs the real one here)
    from safetensors.numpy import save_file

    net = dpt.DepthAnythingV2(**CONFIGS["vits"]).double().eval()
    digest, call = seeded_weights(net, SEED_WEIGHTS)
    net = net.float()  # their PrepareForNet makes the input float32: their pipeline runs in float32
    tensors, cases = {}, {}
    for i, (name, h, w, size) in enumerate(PIPELINE_CASES):
        rgb = pipeline_image(SEED_PIPELINE + i, h, w)
        bgr = np.ascontiguousarray(rgb[:, :, ::-1])
        with torch.no_grad():
            x, _ = net.image2tensor(bgr, size)
            depth = net.infer_image(bgr, size)
        tensors[f"{name}.image"] = rgb
        tensors[f"{name}.net_input"] = x.numpy()
        tensors[f"{name}.depth"] = np.asarray(depth, dtype=np.float32)[None, None]
        cases[name] = {"height": h, "width": w, "input_size": size, "net_input_hw": list(x.shape[2:]),
                       "output": stats(f"{name}.depth", depth)}
        print(f"{name}: {h}x{w} -> {list(x.shape[2:])} (input_size {size})")
    meta = {
        "repo": REPO, "commit": COMMIT, "git_blob_ids": blobs, "class": "DepthAnythingV2",
        "args": CONFIGS["vits"], "command": command, "torch": torch.__version__, "numpy": np.__version__,
        "opencv": __import__("cv2").__version__,
        "weights": {"recipe": VIT_RECIPE, "call": call, "seed": SEED_WEIGHTS, "state_sha256": digest},
        "calls": "x, _ = net.image2tensor(bgr, input_size); depth = net.infer_image(bgr, input_size) "
                 "(the seeded float64 weights cast to a float32 module), bgr = image[:, :, ::-1]",
        "cases": cases,
    }
    save_file({k: np.ascontiguousarray(v) for k, v in tensors.items()}, path,
              metadata={"depthc.authors_fixture": json.dumps(meta, sort_keys=True)})
    print(f"wrote {path} ({os.path.getsize(path)} bytes)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--src", required=True, help="the authors' source, extracted at COMMIT")
    ap.add_argument("--keys", help="write the key fact table here")
    ap.add_argument("--fixtures", help="write dav2_vits_authors.safetensors here")
    ap.add_argument("--pipeline", help="write dav2_vits_authors_infer_image.safetensors here")
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    argv = ["SRC" if x == a.src else x for x in sys.argv[1:]]
    command = "python3 weights-format/tools/dav2_authors_fixture.py " + " ".join(argv)
    dpt, blobs = load_authors(a.src)
    if a.keys:
        table = key_table(dpt, blobs, command)
        os.makedirs(os.path.dirname(os.path.abspath(a.keys)), exist_ok=True)
        with open(a.keys, "w") as f:
            json.dump(table, f, indent=1)
            f.write("\n")
        print(f"wrote {a.keys}: " + ", ".join(f"{e} {len(v['keys'])} keys" for e, v in table["encoders"].items()))
    if a.fixtures:
        fixtures(dpt, blobs, command, os.path.join(a.fixtures, "dav2_vits_authors.safetensors"))
    if a.pipeline:
        pipeline(dpt, blobs, command, os.path.join(a.pipeline, "dav2_vits_authors_infer_image.safetensors"))


if __name__ == "__main__":
    main()
