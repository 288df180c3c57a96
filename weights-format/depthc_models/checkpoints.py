"""Reading checkpoints: state dicts from .safetensors / .pth(.tar), the architecture recognised from
the tensor names, the authors' ENet / PENet keys checked and mapped, and seeded random NCNN-family
state dicts for fixtures. No export here (``convert`` builds on this module, the model-file writers
of ``depthc_models.files`` too, so neither imports the other)."""

import sys

import numpy as np

ARCHS = ("ncnn_unguided", "ncnn_conf", "pncnn", "enet", "penet", "dav2_vits", "dav2_vitb", "dav2_vitl")
RGB_GUIDED = ("enet", "penet")
DAV2 = ("dav2_vits", "dav2_vitb", "dav2_vitl")
ARCH_NAMES = {"ncnn_unguided": "NCNN unguided", "ncnn_conf": "NCNN-conf", "pncnn": "PNCNN", "enet": "ENet",
              "penet": "PENet (PENet_C2)", "dav2_vits": "Depth Anything V2 (ViT-S)",
              "dav2_vitb": "Depth Anything V2 (ViT-B)", "dav2_vitl": "Depth Anything V2 (ViT-L)"}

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
    state = ckpt
    if isinstance(ckpt, dict):
        state = ckpt["net"] if "net" in ckpt else ckpt["model"] if "model" in ckpt else ckpt
    if hasattr(state, "state_dict"):
        state = state.state_dict()
    return {k: v.detach().cpu().float().numpy() for k, v in state.items() if hasattr(v, "detach")}


def detect_arch(names):
    """The architecture from a state dict's names (``names``: the state dict, or its names; a Depth
    Anything V2 size is read from the shapes, so needs the dict)."""
    state, names = names, set(names)
    if any(n.startswith("var_estimator.") for n in names):
        return "pncnn"
    if any(n.startswith("conf_estimator.") for n in names):
        return "ncnn_conf"
    if "nconv1.weight" in names:
        return "ncnn_unguided"
    if "backbone.rgb_conv_init.0.weight" in names:
        return "penet"
    if "rgb_conv_init.0.weight" in names:
        return "enet"
    if "pretrained.pos_embed" in names and "depth_head.projects.0.weight" in names:
        from depthc_models import dav2

        enc = dav2.encoder_of(state) if isinstance(state, dict) else None
        if enc is None:
            raise SystemExit("a Depth Anything V2 checkpoint of no known size (vits, vitb, vitl); pass --arch")
        return f"dav2_{enc}"
    raise SystemExit("cannot recognise the architecture from the tensor names; pass --arch")


def penet_state(state, arch):
    """An ENet / PENet state dict as the reference module takes it: the step counters and the
    training class's extra layers dropped (reported), ``encoder3/5/7`` checked against the fixed
    re-indexing they must hold and dropped (the ``kernel_trans`` op computes it)."""
    import torch

    from depthc_models import penet

    dropped = [k for k in state if k.endswith("num_batches_tracked")]
    extra = [k for k in state if k.startswith(penet.TRAINING_ONLY_PREFIXES)]
    for name in penet.FIXED_REINDEXING:
        if name in state:
            k = int(name[-1])
            want = penet.reindexing_tensor(k).numpy()
            if state[name].shape != want.shape or not np.array_equal(np.asarray(state[name]), want):
                raise SystemExit(f"{name}: not the fixed scatter->gather re-indexing of a {k}x{k} kernel "
                                 f"(shape {list(state[name].shape)}); this is not a PENet checkpoint depthc can run")
            dropped.append(name)
    if extra:
        print(f"ignoring {len(extra)} tensors of the training class ({', '.join(sorted({k.split('.')[0] for k in extra}))}):"
              " PENet's evaluation does not use them", file=sys.stderr)
    out = {k: v for k, v in state.items() if k not in set(dropped) | set(extra)}
    want = {k for k in penet.PENet().state_dict() if not k.endswith("num_batches_tracked")}
    if arch == "enet":
        want = {k[len("backbone."):] for k in want if k.startswith("backbone.")}
    missing, unknown = sorted(want - set(out)), sorted(set(out) - want)
    if missing or unknown:
        raise SystemExit(f"{arch}: {len(missing)} tensors missing (e.g. {missing[:4]}), {len(unknown)} not in the "
                         f"architecture (e.g. {unknown[:4]}): not an unmodified {ARCH_NAMES[arch]} checkpoint")
    for k, v in out.items():
        if torch.is_tensor(v):
            out[k] = v.numpy()
    return out


def load_penet_state_dict(path, arch=None):
    state = load_state_dict(path)
    return penet_state(state, arch or detect_arch(state))


def _example_depth(h, w):
    import torch

    g = torch.Generator().manual_seed(0)
    d = torch.rand(1, 1, h, w, generator=g) * 50 + 1
    return d * (torch.rand(1, 1, h, w, generator=g) < 0.1)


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
