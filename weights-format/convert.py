#!/usr/bin/env python3
"""Convert an NCNN / NCNN-conf / PNCNN checkpoint into a depthc model file (SPEC.md).

    python3 weights-format/convert.py SRC -o DST.safetensors [--arch ncnn_unguided|ncnn_conf|pncnn]
                                      [--training-data kitti|nyu|TEXT] [--licence TEXT] [--model TEXT]

SRC is a state dict stored as ``.safetensors`` (read with numpy + safetensors only) or the NCNN
``.pth.tar`` checkpoint (a pickled dict with the state dict under ``net``; reading it needs torch,
imported only then). The architecture is recognised from the tensor names unless ``--arch`` is given.

The graph builders (``build_graph``) and ``random_state_dict`` are also used by make_fixtures.py.
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from depthc_graph import Graph  # noqa: E402

ARCHS = ("ncnn_unguided", "ncnn_conf", "pncnn")
NCONV_SOFTPLUS_BETA = 10.0
CONF_POOL_SCALE = 0.25   # NCNN divides the pooled confidence by the window size (4)
BN_EPS = 1e-5

# Known official checkpoints (file-name stem prefix) -> provenance.
OFFICIAL = {
    "ncnn_unguided_kitti_ep3": dict(
        model="NCNN unguided (KITTI)",
        source="nconv repo workspace/exp_unguided_depth/checkpoints/CNN_ep0003.pth.tar, official checkpoint"),
    "ncnn_conf_l1_kitti": dict(
        model="NCNN-conf (KITTI, L1)",
        source="pncnn repo workspace/kitti/ncnn_conf_l1, official checkpoint"),
    "ncnn_conf_l2_kitti": dict(
        model="NCNN-conf (KITTI, L2)",
        source="pncnn repo workspace/kitti/ncnn_conf_l2, official checkpoint"),
    "ncnn_conf_l1_nyu": dict(
        model="NCNN-conf (NYUv2, L1)",
        source="pncnn repo workspace/nyu/ncnn_conf_l1, official checkpoint"),
}
TRAINING_DATA = {
    "kitti": ("KITTI depth completion train split", "KITTI bottom-centre 352x1216"),
    "nyu": ("NYU Depth v2 (NYUv2) train split", "NYUv2 every second pixel (240x320), centre crop 228x304"),
}
ARCH_NAMES = {"ncnn_unguided": "NCNN unguided", "ncnn_conf": "NCNN-conf", "pncnn": "PNCNN"}


# --- state dicts ---------------------------------------------------------------------------------

def load_state_dict(path):
    """Read a state dict as ``{name: float32 ndarray}`` from .safetensors or .pth(.tar)."""
    if path.endswith(".safetensors"):
        from safetensors.numpy import load_file

        return {k: np.asarray(v, dtype=np.float32) for k, v in load_file(path).items()}
    import torch  # only needed for pickled checkpoints

    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # a checkpoint that pickles arbitrary objects: only for trusted files
        print(f"warning: {path}: weights_only load failed ({type(e).__name__}); unpickling fully",
              file=sys.stderr)
        ckpt = torch.load(path, map_location="cpu", weights_only=False)
    state = ckpt["net"] if isinstance(ckpt, dict) and "net" in ckpt else ckpt
    if hasattr(state, "state_dict"):
        state = state.state_dict()
    return {k: v.detach().cpu().float().numpy() for k, v in state.items() if hasattr(v, "detach")}


def detect_arch(names):
    names = set(names)
    if any(n.startswith("var_estimator.") for n in names):
        return "pncnn"
    if any(n.startswith("conf_estimator.") for n in names):
        return "ncnn_conf"
    if "nconv1.weight" in names:
        return "ncnn_unguided"
    raise SystemExit("cannot recognise the architecture from the tensor names; pass --arch")


def softplus64(x, beta=1.0, threshold=20.0):
    """PyTorch softplus evaluated in float64: ``x`` where ``x*beta > threshold``, else
    ``log1p(exp(beta*x))/beta``."""
    x = np.asarray(x, dtype=np.float64)
    bx = x * beta
    return np.where(bx > threshold, x, np.log1p(np.exp(np.minimum(bx, threshold))) / beta)


# --- graph pieces --------------------------------------------------------------------------------

def _nconv_unet(g, state, prefix, x0, c0, out_x, out_c):
    """The NConvUNet of NCNN; ``prefix`` is "" (unguided, weights used as is) or "nconv."
    (weights are ``softplus(weight_p, beta=10)``, applied here in float64)."""
    layers = {}
    for i in range(1, 8):
        name = f"{prefix}nconv{i}"
        if f"{name}.weight" in state:
            w = np.asarray(state[f"{name}.weight"], dtype=np.float32)
        else:
            w = softplus64(state[f"{name}.weight_p"], NCONV_SOFTPLUS_BETA, 20.0).astype(np.float32)
        if (w < 0).any():
            raise SystemExit(f"{name}: normalized-convolution weights must be non-negative")
        layers[i] = (g.param(f"{name}.weight", w), g.param(f"{name}.bias", state[f"{name}.bias"]),
                     w.shape[-1] // 2)

    t = prefix.replace(".", "/")

    def nconv(i, tag, x, c, ox=None, oc=None):
        w, b, p = layers[i]
        ox = ox or f"{t}{tag}/x"
        oc = oc or f"{t}{tag}/c"
        return g.add_node(f"{prefix}nconv{i}@{tag}", "nconv2d", [x, c], [ox, oc],
                          attrs={"padding": [p, p]}, params={"weight": w, "bias": b})

    def pool(tag, x, c):
        return g.add_node(f"{prefix}pool@{tag}", "conf_max_pool2d", [x, c], [f"{t}{tag}/x", f"{t}{tag}/c"],
                          attrs={"kernel": [2, 2], "stride": [2, 2], "conf_scale": CONF_POOL_SCALE})

    def up_like(tag, pair, like):
        return tuple(g.add_node(f"{prefix}up@{tag}/{k}", "upsample_nearest", [v, like], [f"{t}{tag}/{k}"])
                     for k, v in zip("xc", pair))

    def cat(tag, a, b):
        return tuple(g.add_node(f"{prefix}cat@{tag}/{k}", "concat", [u, v], [f"{t}{tag}/{k}"],
                                attrs={"axis": 1}) for k, u, v in zip("xc", a, b))

    s1 = nconv(1, "s1a", x0, c0)
    s1 = nconv(2, "s1b", *s1)
    s1 = nconv(3, "s1", *s1)
    s2 = nconv(2, "s2a", *pool("s1_ds", *s1))
    s2 = nconv(3, "s2", *s2)
    s3 = nconv(2, "s3", *pool("s2_ds", *s2))
    s4 = nconv(2, "s4", *pool("s3_ds", *s3))
    s34 = nconv(4, "s34", *cat("s34_in", s3, up_like("s4_up", s4, s3[0])))
    s23 = nconv(5, "s23", *cat("s23_in", s2, up_like("s34_up", s34, s2[0])))
    so = nconv(6, "so", *cat("so_in", up_like("s23_up", s23, s1[0]), s1))
    return nconv(7, "out", *so, ox=out_x, oc=out_c)


def _conv(g, state, name, x, out, padding, bias=True):
    params = {"weight": g.param(f"{name}.weight", state[f"{name}.weight"])}
    if bias and f"{name}.bias" in state:
        params["bias"] = g.param(f"{name}.bias", state[f"{name}.bias"])
    return g.add_node(name, "conv2d", [x], [out], attrs={"padding": [padding, padding]}, params=params)


def _bn(g, state, name, x, out):
    params = {role: g.param(f"{name}.{role}", state[f"{name}.{role}"])
              for role in ("weight", "bias", "running_mean", "running_var")}
    return g.add_node(name, "batch_norm", [x], [out], attrs={"eps": BN_EPS}, params=params)


def _double_conv(g, state, name, x):
    """(conv3x3 pad 1 -> batch_norm -> relu) x 2 as separate nodes; ``name`` ends in ".conv"."""
    t = name.replace(".", "/")
    for conv_i, bn_i in ((0, 1), (3, 4)):
        x = _conv(g, state, f"{name}.{conv_i}", x, f"{t}/{conv_i}", 1)
        x = _bn(g, state, f"{name}.{bn_i}", x, f"{t}/{bn_i}")
        x = g.add_node(f"{name}.{bn_i + 1}", "relu", [x], [f"{t}/{bn_i + 1}"])
    return x


def _unet(g, state, prefix, x, final, out):
    """The UNet confidence / variance estimator; ``final`` is "sigmoid" or "softplus"."""
    t = prefix.replace(".", "/")
    x1 = _double_conv(g, state, f"{prefix}inc.conv.conv", x)
    skips = [x1]
    for i in (1, 2, 3):
        p = g.add_node(f"{prefix}down{i}.mpconv.0", "max_pool2d", [skips[-1]], [f"{t}down{i}/mpconv/0"],
                       attrs={"kernel": [2, 2], "stride": [2, 2]})
        skips.append(_double_conv(g, state, f"{prefix}down{i}.mpconv.1.conv", p))
    y = skips.pop()
    for i in (2, 3, 4):
        skip = skips.pop()
        up = g.add_node(f"{prefix}up{i}.up", "upsample_bilinear", [y], [f"{t}up{i}/up"],
                        attrs={"scale": [2, 2], "align_corners": True})
        up = g.add_node(f"{prefix}up{i}.pad", "pad", [up, skip], [f"{t}up{i}/pad"], attrs={"value": 0.0})
        cat = g.add_node(f"{prefix}up{i}.cat", "concat", [skip, up], [f"{t}up{i}/cat"], attrs={"axis": 1})
        y = _double_conv(g, state, f"{prefix}up{i}.conv.conv", cat)
    y = _conv(g, state, f"{prefix}outc.conv", y, f"{t}outc", 0)
    if final == "sigmoid":
        return g.add_node(f"{prefix}sigmoid", "sigmoid", [y], [out])
    return g.add_node(f"{prefix}softplus", "softplus", [y], [out], attrs={"beta": 1.0, "threshold": 20.0})


def build_graph(state, arch=None, provenance=None):
    """Build the depthc graph of ``arch`` from a state dict (``{name: ndarray}``)."""
    found = detect_arch(state)
    arch = arch or found
    if arch != found:
        raise SystemExit(f"the tensor names are those of {found}, not of {arch}")
    g = Graph(provenance or default_provenance(arch))
    image = ["N", 1, "H", "W"]
    x0 = g.input("sparse_depth", image)
    if arch == "ncnn_unguided":
        c0 = g.add_node("c0", "greater", [x0], ["c0"], attrs={"value": 0.0})
        _nconv_unet(g, state, "", x0, c0, "depth", "confidence")
        outs = ["depth", "confidence"]
    elif arch in ("ncnn_conf", "pncnn"):
        final = "sigmoid" if arch == "ncnn_conf" else "softplus"
        c0 = _unet(g, state, "conf_estimator.", x0, final, "input_confidence")
        _nconv_unet(g, state, "nconv.", x0, c0, "depth", "confidence")
        outs = ["depth", "confidence", "input_confidence"]
        if arch == "pncnn":
            _unet(g, state, "var_estimator.", "confidence", "softplus", "variance")
            outs.append("variance")
    else:
        raise SystemExit(f"unknown architecture {arch!r}")
    for o in outs:
        g.output(o, image)
    used = set(g.params) | {k[:-len("weight")] + "weight_p" for k in g.params}
    unused = sorted(k for k in state if k not in used and not k.endswith("num_batches_tracked"))
    if unused:
        raise SystemExit(f"tensors of the checkpoint not used by the {arch} graph: {unused[:8]}")
    return g


# --- provenance ----------------------------------------------------------------------------------

def default_provenance(arch, model=None, source=None, licence="unspecified", training_data=None):
    td, crop = TRAINING_DATA.get(training_data, (training_data or "unspecified", "none"))
    return {
        "model": model or ARCH_NAMES[arch],
        "source": source or "unspecified",
        "licence": licence,
        "training_data": td,
        "input_conventions": {
            "units": "metres",
            "invalid": "0 = no measurement",
            "crop": crop,
            "intrinsics_required": False,
            "rgb_required": False,
        },
    }


def provenance_for(src, arch, model=None, licence=None, training_data=None, source_note=None):
    stem = os.path.basename(src)
    official = next((v for k, v in OFFICIAL.items() if stem.startswith(k)), None)
    if training_data is None:
        low = stem.lower()
        training_data = "kitti" if "kitti" in low else "nyu" if "nyu" in low else None
    if licence is None:
        licence = "GPL-3.0" if official else "unspecified"
    source = (official or {}).get("source") or source_note or stem
    model = model or (official or {}).get("model")
    if model is None and training_data in TRAINING_DATA:
        model = f"{ARCH_NAMES[arch]} ({'KITTI' if training_data == 'kitti' else 'NYUv2'})"
    return default_provenance(arch, model, source, licence, training_data)


# --- random weights (fixtures) -------------------------------------------------------------------

def _random_unet(rng, prefix, width, state):
    b = width

    def conv(name, cin, cout, k):
        std = np.sqrt(2.0 / (cin * k * k))
        state[f"{name}.weight"] = (rng.standard_normal((cout, cin, k, k)) * std).astype(np.float32)
        state[f"{name}.bias"] = (rng.standard_normal(cout) * 0.1).astype(np.float32)

    def bn(name, c):
        state[f"{name}.weight"] = rng.uniform(0.5, 1.5, c).astype(np.float32)
        state[f"{name}.bias"] = (rng.standard_normal(c) * 0.1).astype(np.float32)
        state[f"{name}.running_mean"] = (rng.standard_normal(c) * 0.2).astype(np.float32)
        state[f"{name}.running_var"] = rng.uniform(0.5, 2.0, c).astype(np.float32)

    def double(name, cin, cout):
        conv(f"{name}.0", cin, cout, 3)
        bn(f"{name}.1", cout)
        conv(f"{name}.3", cout, cout, 3)
        bn(f"{name}.4", cout)

    double(f"{prefix}inc.conv.conv", 1, b)
    # depths are tens of metres: keep the first layer small so that the UNet does not saturate
    state[f"{prefix}inc.conv.conv.0.weight"] *= np.float32(0.05)
    double(f"{prefix}down1.mpconv.1.conv", b, b)
    double(f"{prefix}down2.mpconv.1.conv", b, 2 * b)
    double(f"{prefix}down3.mpconv.1.conv", 2 * b, 2 * b)
    double(f"{prefix}up2.conv.conv", 4 * b, 2 * b)
    double(f"{prefix}up3.conv.conv", 3 * b, b)
    double(f"{prefix}up4.conv.conv", 2 * b, b)
    conv(f"{prefix}outc.conv", b, 1, 1)


def _random_nconv(rng, prefix, weight_p, state):
    shapes = [(2, 1, 5), (2, 2, 5), (2, 2, 5), (2, 4, 3), (2, 4, 3), (2, 4, 3), (1, 2, 1)]
    for i, (o, c, k) in enumerate(shapes, start=1):
        name = f"{prefix}nconv{i}"
        if weight_p:
            state[f"{name}.weight_p"] = rng.uniform(-0.3, 0.3, (o, c, k, k)).astype(np.float32)
        else:
            state[f"{name}.weight"] = rng.uniform(0.05, 1.0, (o, c, k, k)).astype(np.float32)
        state[f"{name}.bias"] = rng.uniform(-0.1, 0.1, o).astype(np.float32)


def random_state_dict(arch, width=5, seed=0):
    """A state dict of ``arch`` with random weights and the official tensor names; the UNets have
    base width ``width`` (32 in the published models)."""
    rng = np.random.default_rng(seed)
    state = {}
    if arch == "ncnn_unguided":
        _random_nconv(rng, "", False, state)
        return state
    _random_unet(rng, "conf_estimator.", width, state)
    _random_nconv(rng, "nconv.", True, state)
    if arch == "pncnn":
        _random_unet(rng, "var_estimator.", width, state)
        # the variance UNet reads confidences (0..1), not metres
        state["var_estimator.inc.conv.conv.0.weight"] *= np.float32(20.0)
    return state


# --- command line --------------------------------------------------------------------------------

def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("src", help="state dict (.safetensors) or NCNN checkpoint (.pth.tar, needs torch)")
    ap.add_argument("-o", "--output", required=True, help="depthc model file to write (.safetensors)")
    ap.add_argument("--arch", choices=ARCHS, help="architecture (default: recognised from tensor names)")
    ap.add_argument("--training-data", help="kitti, nyu or free text (default: from the file name)")
    ap.add_argument("--licence", help="licence of the weights (default: GPL-3.0 for the official checkpoints)")
    ap.add_argument("--model", help="model description for the provenance")
    args = ap.parse_args(argv)

    state = load_state_dict(args.src)
    arch = args.arch or detect_arch(state)
    source_note = None
    if args.src.endswith(".safetensors"):
        from safetensors import safe_open

        with safe_open(args.src, "np") as f:
            source_note = (f.metadata() or {}).get("source")
    prov = provenance_for(args.src, arch, args.model, args.licence, args.training_data, source_note)
    g = build_graph(state, arch, prov)
    g.write(args.output)
    print(f"{args.output}: {arch}, {len(g.nodes)} nodes, {len(g.params)} parameter tensors, "
          f"{sum(a.size for a in g.params.values())} weights; {prov['model']} / {prov['training_data']}")


if __name__ == "__main__":
    main()
