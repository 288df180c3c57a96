"""Deterministic, seeded float64 state dicts for big networks whose full random weights are too
large to commit (PENet / ENet: ~132 M parameters). A fixture stores only its inputs, outputs and
the seed; a test regenerates the identical state dict from the key list with
``seeded_state_dict``. Needs numpy only (no torch, no authors' code).

Recipe ``RECIPE`` (change the name when any rule below changes):

* one generator, ``rng = np.random.default_rng(seed)``, visited in ``sorted(names)`` order
  (Python ``str`` ordering); a key that is skipped draws nothing;
* skipped (absent from the result): names ending in ``num_batches_tracked`` and the names in
  ``skip`` (default: PENet's fixed re-indexing tensors ``encoder3``, ``encoder5``, ``encoder7``,
  which keep their constructed values);
* batch norm: a 1-D ``P.weight`` / ``P.bias`` / ``P.running_mean`` / ``P.running_var`` whose
  prefix ``P`` has a ``P.running_mean`` key in the list:
  ``weight = rng.uniform(0.5, 1.5, shape)``, ``bias = rng.normal(0.0, 0.1, shape)``,
  ``running_mean = rng.normal(0.0, 0.1, shape)``, ``running_var = rng.uniform(0.5, 2.0, shape)``;
* convolution weight: a 4-D ``*.weight``:
  ``rng.normal(0.0, gain * sqrt(2 / fan), shape)`` with ``fan = shape[1] * shape[2] * shape[3]``
  (the fan-in of ``nn.Conv2d`` [out, in, kh, kw]; for ``nn.ConvTranspose2d`` [in, out, kh, kw] it is
  out·kh·kw, which for PENet's stride-2 5×5 deconvolutions with in = 2·out equals the mean number
  of taps that reach an output pixel, so the rule is variance-preserving for both);
* convolution bias: a 1-D ``*.bias`` without a batch-norm sibling: ``rng.normal(0.0, 0.1, shape)``;
* any other key raises ``ValueError`` (so a new role is never filled silently);
* ``scale`` ({name: factor}, optional) multiplies the drawn values of the named keys after the
  draw (the draws themselves do not change). PENet's fixtures use it for the two input
  convolutions, whose inputs are not O(1): rgb 0-255 and depth in metres.

Recipe ``VIT_RECIPE`` (vision transformers: Depth Anything V2, the HFD student; a recipe of its
own so that ``RECIPE``'s fixtures keep regenerating): the same generator, order, skipping, ``scale``
and batch-norm / convolution rules as ``RECIPE``, plus

* linear weight: a 2-D ``*.weight`` [out, in]: ``rng.normal(0.0, linear_gain / sqrt(in), shape)``
  (``linear_gain`` 1.0: a LayerNorm'd input gives O(1) outputs, attention logits q·k/√d of O(1));
* layer norm: a 1-D ``P.weight`` (no batch-norm sibling): ``rng.uniform(0.8, 1.2, shape)``; its
  ``P.bias`` is drawn by the bias rule (``rng.normal(0.0, 0.1, shape)``);
* LayerScale: a 1-D ``*.gamma``: ``rng.uniform(0.1, 1.0, shape)`` (trained DINOv2 scales are of
  that order; the constructor's 1.0 would make every block a full-size update);
* token parameters: names ending ``cls_token``, ``pos_embed``, ``mask_token``,
  ``register_tokens``: ``rng.normal(0.0, 0.5, shape)`` (comparable with the patch embeddings, so
  that the position interpolation visibly matters);
* convolution weights keep ``RECIPE``'s fan ``shape[1]·kh·kw``; a transposed convolution whose
  stride equals its kernel (DPT's reassembly) sees ``shape[0]`` taps per output instead: its
  callers pass ``scale`` (√(kh·kw)) for it.

``rng.normal(loc, scale, size)`` and ``rng.uniform(low, high, size)`` are numpy's Generator
methods (PCG64), float64, called once per key with ``size = tuple(shape)``.
"""

import hashlib
import math

import numpy as np

RECIPE = "depthc-seeded-state-v1"
VIT_RECIPE = "depthc-seeded-state-vit-v1"
VIT_TOKEN_SUFFIXES = ("cls_token", "pos_embed", "mask_token", "register_tokens")
DEFAULT_GAIN = 0.6
DEFAULT_SKIP = ("encoder3", "encoder5", "encoder7")
# ENet's two input convolutions see rgb 0-255 and depth in metres: scaled so their outputs are
# O(1) (PENet: the same keys under "backbone.")
ENET_INPUT_SCALE = {"rgb_conv_init.0.weight": 0.02, "depth_conv_init.0.weight": 0.1}


def prefixed(scale, prefix):
    """``scale`` with every name prefixed (``prefixed(ENET_INPUT_SCALE, "backbone.")``)."""
    return {prefix + k: v for k, v in scale.items()}

_BN_SUFFIXES = ("weight", "bias", "running_mean", "running_var")


def roles(key_shapes, skip=DEFAULT_SKIP):
    """[(name, shape, role)] in draw order; role is one of ``conv_weight``, ``conv_bias``,
    ``bn_weight``, ``bn_bias``, ``bn_running_mean``, ``bn_running_var``, ``skip``."""
    shapes = {}
    for name, shape in key_shapes:
        if name in shapes:
            raise ValueError(f"duplicate key {name!r}")
        shapes[name] = tuple(int(s) for s in shape)
    skip = set(skip)
    out = []
    for name in sorted(shapes):
        shape = shapes[name]
        prefix, _, suffix = name.rpartition(".")
        if name in skip or suffix == "num_batches_tracked":
            out.append((name, shape, "skip"))
        elif suffix in _BN_SUFFIXES and len(shape) == 1 and f"{prefix}.running_mean" in shapes:
            out.append((name, shape, f"bn_{suffix}"))
        elif suffix == "weight" and len(shape) == 4:
            out.append((name, shape, "conv_weight"))
        elif suffix == "bias" and len(shape) == 1:
            out.append((name, shape, "conv_bias"))
        else:
            raise ValueError(f"no seeded-state role for {name!r} with shape {shape}")
    return out


def iter_seeded_state(key_shapes, seed, skip=DEFAULT_SKIP, gain=DEFAULT_GAIN, scale=None):
    """(name, float64 ndarray) for every key not skipped, in draw (sorted-name) order."""
    rng = np.random.default_rng(seed)
    scale = dict(scale or {})
    for name, shape, role in roles(key_shapes, skip):
        if role == "skip":
            continue
        if role == "conv_weight":
            fan = shape[1] * shape[2] * shape[3]
            v = rng.normal(0.0, gain * math.sqrt(2.0 / fan), shape)
        elif role == "bn_weight":
            v = rng.uniform(0.5, 1.5, shape)
        elif role == "bn_running_var":
            v = rng.uniform(0.5, 2.0, shape)
        else:  # bn_bias, bn_running_mean, conv_bias
            v = rng.normal(0.0, 0.1, shape)
        yield name, np.asarray(v, dtype=np.float64) * scale.pop(name, 1.0)
    if scale:
        raise ValueError(f"scale names not among the generated keys: {sorted(scale)}")


def seeded_state_dict(key_shapes, seed, skip=DEFAULT_SKIP, gain=DEFAULT_GAIN, scale=None):
    """``key_shapes``: iterable of (name, shape); returns {name: float64 ndarray} for every key
    not skipped (see the module docstring for the recipe)."""
    return dict(iter_seeded_state(key_shapes, seed, skip, gain, scale))


def state_sha256(named_arrays):
    """sha256 (hex) of the float64 little-endian bytes of the arrays in sorted-name order: the
    fixtures' ``state_sha256``, to check a regeneration. Takes a dict, or (name, array) pairs
    already in sorted order (``iter_seeded_state``'s, streamed without holding them all)."""
    if isinstance(named_arrays, dict):
        named_arrays = sorted(named_arrays.items())
    h = hashlib.sha256()
    last = None
    for name, v in named_arrays:
        if last is not None and name <= last:
            raise ValueError(f"names not in sorted order: {last!r} then {name!r}")
        last = name
        h.update(np.ascontiguousarray(v, dtype="<f8").tobytes())
    return h.hexdigest()


# --- VIT_RECIPE -------------------------------------------------------------------------------------

def vit_roles(key_shapes, skip=()):
    """[(name, shape, role)] in draw order for ``VIT_RECIPE``: ``RECIPE``'s roles plus
    ``linear_weight``, ``ln_weight``, ``ln_bias``, ``layer_scale``, ``token`` (and ``bias`` for a
    convolution's or a linear layer's, ``RECIPE``'s ``conv_bias``)."""
    shapes = {}
    for name, shape in key_shapes:
        if name in shapes:
            raise ValueError(f"duplicate key {name!r}")
        shapes[name] = tuple(int(s) for s in shape)
    skip = set(skip)
    out = []
    for name in sorted(shapes):
        shape = shapes[name]
        prefix, _, suffix = name.rpartition(".")
        is_bn = f"{prefix}.running_mean" in shapes
        if name in skip or suffix == "num_batches_tracked":
            role = "skip"
        elif suffix in _BN_SUFFIXES and len(shape) == 1 and is_bn:
            role = f"bn_{suffix}"
        elif name.endswith(VIT_TOKEN_SUFFIXES):
            role = "token"
        elif suffix == "weight" and len(shape) == 4:
            role = "conv_weight"
        elif suffix == "weight" and len(shape) == 2:
            role = "linear_weight"
        elif suffix == "weight" and len(shape) == 1:
            role = "ln_weight"
        elif suffix == "bias" and len(shape) == 1:
            role = "ln_bias" if len(shapes.get(f"{prefix}.weight", ())) == 1 else "bias"
        elif suffix == "gamma" and len(shape) == 1:
            role = "layer_scale"
        else:
            raise ValueError(f"no {VIT_RECIPE} role for {name!r} with shape {shape}")
        out.append((name, shape, role))
    return out


def iter_seeded_state_vit(key_shapes, seed, skip=(), gain=DEFAULT_GAIN, linear_gain=1.0, scale=None):
    """(name, float64 ndarray) for every key not skipped, in draw order, by ``VIT_RECIPE``."""
    rng = np.random.default_rng(seed)
    scale = dict(scale or {})
    for name, shape, role in vit_roles(key_shapes, skip):
        if role == "skip":
            continue
        if role == "conv_weight":
            v = rng.normal(0.0, gain * math.sqrt(2.0 / (shape[1] * shape[2] * shape[3])), shape)
        elif role == "linear_weight":
            v = rng.normal(0.0, linear_gain / math.sqrt(shape[1]), shape)
        elif role == "ln_weight":
            v = rng.uniform(0.8, 1.2, shape)
        elif role == "layer_scale":
            v = rng.uniform(0.1, 1.0, shape)
        elif role == "token":
            v = rng.normal(0.0, 0.5, shape)
        elif role == "bn_weight":
            v = rng.uniform(0.5, 1.5, shape)
        elif role == "bn_running_var":
            v = rng.uniform(0.5, 2.0, shape)
        else:  # bn_bias, bn_running_mean, bias, ln_bias
            v = rng.normal(0.0, 0.1, shape)
        yield name, np.asarray(v, dtype=np.float64) * scale.pop(name, 1.0)
    if scale:
        raise ValueError(f"scale names not among the generated keys: {sorted(scale)}")


def seeded_state_dict_vit(key_shapes, seed, skip=(), gain=DEFAULT_GAIN, linear_gain=1.0, scale=None):
    """``seeded_state_dict`` by ``VIT_RECIPE`` (see the module docstring)."""
    return dict(iter_seeded_state_vit(key_shapes, seed, skip, gain, linear_gain, scale))
