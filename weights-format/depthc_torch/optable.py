"""The op table: every engine op (SPEC.md) → its arity, attributes with defaults, parameter roles and
PyTorch semantics. The exporter checks the nodes it emits against it (``check_node``), the float64
interpreter (``interpret.py``, behind ``run_graph.py``) evaluates nodes with ``OPS[op].ref``, and the
fixture generator computes expectations through the interpreter. ``tests/integration/exporter.rs`` fails when
this table and the Rust registry (``src/ops/mod.rs``) differ. How PyTorch calls lower onto these
ops is ``lowering.py``; each lowering names the ops it emits, and a test checks that together with
the layers they reach every op here.

``ref(xs, a, p)`` takes the input tensors (absent optional inputs are not in the list), the
attributes with defaults filled in, and the parameters by role; it returns the list of outputs.
"""

from dataclasses import dataclass, field

import torch
import torch.nn.functional as F

from . import geometry as G
from . import propagation as P
from . import semantics as S
from . import tokens as K

ABSENT = object()  # an optional attribute without a default


@dataclass(frozen=True)
class OpDef:
    name: str
    inputs: tuple            # (min, max); max None = any number
    outputs: int
    attrs: dict              # name -> default (ABSENT: optional, no default)
    params: tuple = (frozenset(), frozenset())  # (required roles, optional roles)
    ref: object = None
    torch: str = ""          # the PyTorch spelling, for docs and error messages
    family: str = ""
    notes: str = ""
    extra: dict = field(default_factory=dict)

    def filled(self, attrs):
        out = {k: v for k, v in self.attrs.items() if v is not ABSENT}
        out.update(attrs or {})
        return out


OPS = {}


def op(name, inputs, outputs, attrs=None, params=((), ()), torch="", family="", notes=""):
    def deco(fn):
        OPS[name] = OpDef(name, inputs, outputs, dict(attrs or {}),
                          (frozenset(params[0]), frozenset(params[1])), fn, torch, family, notes)
        return fn
    return deco


_CONV = {"stride": [1, 1], "padding": [0, 0], "dilation": [1, 1]}

# --- convolutions ----------------------------------------------------------------------------------


@op("conv2d", (1, 1), 1, dict(_CONV, groups=1, activation="none", softplus_beta=1.0, softplus_threshold=20.0),
    ({"weight"}, {"bias"}), "F.conv2d (zero padding) + activation", "conv")
def _conv2d(xs, a, p):
    y = F.conv2d(xs[0], p["weight"], p.get("bias"), S.pair(a["stride"]), S.pair(a["padding"]),
                 S.pair(a["dilation"]), a["groups"])
    return [S.activation(y, a["activation"], a["softplus_beta"], a["softplus_threshold"])]


@op("gated_conv2d", (1, 1), 1, dict(_CONV, activation="elu", alpha=1.0, negative_slope=0.2),
    ({"weight"}, {"bias"}), "depthc_torch.GatedConv2d (DeepFill v2 gated convolution)", "conv")
def _gated_conv2d(xs, a, p):
    return [S.gated_conv2d(xs[0], p["weight"], p.get("bias"), a["stride"], a["padding"], a["dilation"],
                           a["activation"], a["alpha"], a["negative_slope"])]


@op("gated_deconv2d", (1, 1), 1, dict(_CONV, activation="elu", alpha=1.0, negative_slope=0.2, scale=2),
    ({"weight"}, {"bias"}), "depthc_torch.GatedDeconv2d (nearest upsampling, then a gated convolution)", "conv")
def _gated_deconv2d(xs, a, p):
    return [S.gated_conv2d(xs[0], p["weight"], p.get("bias"), a["stride"], a["padding"], a["dilation"],
                           a["activation"], a["alpha"], a["negative_slope"], a["scale"])]


@op("conv_transpose2d", (1, 1), 1, dict(_CONV, output_padding=[0, 0], groups=1, activation="none", softplus_beta=1.0,
                                        softplus_threshold=20.0),
    ({"weight"}, {"bias"}), "F.conv_transpose2d (weight [C, O/groups, kh, kw]) + activation", "conv_transpose")
def _conv_transpose2d(xs, a, p):
    y = F.conv_transpose2d(xs[0], p["weight"], p.get("bias"), S.pair(a["stride"]), S.pair(a["padding"]),
                           S.pair(a["output_padding"]), a["groups"], S.pair(a["dilation"]))
    return [S.activation(y, a["activation"], a["softplus_beta"], a["softplus_threshold"])]


@op("nconv2d", (2, 2), 2, dict(_CONV, eps=1e-20), ({"weight", "bias"}, ()),
    "depthc_torch.NConv2d (normalised convolution)", "nconv")
def _nconv2d(xs, a, p):
    return list(S.nconv2d(xs[0], xs[1], p["weight"], p["bias"], a["stride"], a["padding"], a["dilation"], a["eps"]))


@op("batch_norm", (1, 1), 1, {"eps": 1e-5}, ({"weight", "bias", "running_mean", "running_var"}, ()),
    "nn.BatchNorm2d in eval mode", "elementwise")
def _batch_norm(xs, a, p):
    v = lambda t: t.view(1, -1, *([1] * (xs[0].dim() - 2)))  # noqa: E731
    return [(xs[0] - v(p["running_mean"])) / torch.sqrt(v(p["running_var"]) + a["eps"]) * v(p["weight"]) + v(p["bias"])]


# --- colour and structure ---------------------------------------------------------------------------


@op("hsv_to_rgb", (1, 1), 1, {}, torch="depthc_torch.HsvToRgb (colorsys.hsv_to_rgb per pixel)", family="colour")
def _hsv_to_rgb(xs, a, p):
    return [S.hsv_to_rgb(xs[0])]


@op("ssim_structure", (2, 2), 1, {"window": 11, "sigma": 1.5, "c3": 4.5e-4},
    torch="depthc_torch.SsimStructure (SSIM's structure component)", family="ssim")
def _ssim_structure(xs, a, p):
    return [S.ssim_structure(xs[0], xs[1], a["window"], a["sigma"], a["c3"])]


# --- wavelets ---------------------------------------------------------------------------------------


@op("dwt2", (1, 1), 4, {"wavelet": "haar", "mode": "symmetric"},
    torch="depthc_torch.Dwt2 (one level of pywt.dwt2: cA, cH, cV, cD)", family="wavelet")
def _dwt2(xs, a, p):
    return list(S.dwt2(xs[0], a["wavelet"], a["mode"]))


@op("idwt2", (3, 4), 1, {"wavelet": "haar", "mode": "symmetric"},
    torch="depthc_torch.Idwt2 (one level of pywt.waverec2; no cA: zero)", family="wavelet")
def _idwt2(xs, a, p):
    return [S.idwt2(*xs[:3], xs[3] if len(xs) == 4 else None, wavelet=a["wavelet"], mode=a["mode"])]


@op("extract_blocks", (1, 1), 1, {"block": 14, "overlap": 2},
    torch="depthc_torch.ExtractBlocks (ALWT's overlapping blocks)", family="wavelet")
def _extract_blocks(xs, a, p):
    return [S.extract_blocks(xs[0], a["block"], a["overlap"])]


@op("alwt_levels", (1, 1), 2, {}, torch="depthc_torch.AlwtLevels (ALWT's per-block level)", family="wavelet")
def _alwt_levels(xs, a, p):
    levels = S.alwt_levels(xs[0])
    return [levels, torch.zeros(xs[0].shape[0], 2, 1, 1, dtype=xs[0].dtype)]  # scratch: engine-defined


@op("stitch_blocks", (5, 5), 1, {"block": 14, "overlap": 2},
    torch="depthc_torch.StitchBlocks (ALWT's blocks put back, overlaps averaged)", family="wavelet")
def _stitch_blocks(xs, a, p):
    return [S.stitch_blocks(*xs, a["block"], a["overlap"])]



# --- tokens ([N, T, C], C contiguous) ---------------------------------------------------------------


@op("map_to_tokens", (1, 1), 1, {}, torch="x.flatten(2).transpose(1, 2)", family="tokens",
    notes="[N,C,h,w] -> [N,h*w,C]")
def _map_to_tokens(xs, a, p):
    return [K.map_to_tokens(xs[0])]


@op("tokens_to_map", (2, 2), 1, {}, torch="tokens.transpose(1, 2).reshape(N, C, h, w)", family="tokens",
    notes="tokens [N,h*w,C], like [N,*,h,w] -> [N,C,h,w]")
def _tokens_to_map(xs, a, p):
    return [K.tokens_to_map(xs[0], xs[1])]


@op("prepend_token", (2, 2), 1, {}, torch="torch.cat((token.expand(N, -1, -1), tokens), 1)", family="tokens",
    notes="tokens [N,T,C], token [1,1,C] -> [N,1+T,C]")
def _prepend_token(xs, a, p):
    return [K.prepend_token(xs[0], xs[1])]


@op("pos_embed_interpolate", (2, 2), 1, {"patch": 14, "offset": 0.1},
    torch="DINOv2 interpolate_pos_encoding (bicubic, scale_factor=((h+offset)/M, (w+offset)/M), float32)",
    family="tokens", notes="pos_embed [1,1+M*M,C], like [N,*,H,W] -> [1,1+h*w,C], h = H//patch, w = W//patch")
def _pos_embed_interpolate(xs, a, p):
    return [K.pos_embed_interpolate(xs[0], xs[1], a["patch"], a["offset"])]

# --- pooling ---------------------------------------------------------------------------------------

@op("conf_max_pool2d", (2, 2), 2, {"kernel": [2, 2], "stride": [2, 2], "conf_scale": 1.0},
    torch="depthc_torch.ConfMaxPool2d", family="pool")
def _conf_max_pool2d(xs, a, p):
    return list(S.conf_max_pool2d(xs[0], xs[1], a["kernel"], a["stride"], a["conf_scale"]))


@op("max_pool2d", (1, 1), 1, {"kernel": [2, 2], "stride": ABSENT, "padding": [0, 0], "dilation": [1, 1],
                              "ceil_mode": False}, torch="F.max_pool2d", family="pool")
def _max_pool2d(xs, a, p):
    k = S.pair(a["kernel"])
    return [F.max_pool2d(xs[0], k, S.pair(a.get("stride", k)), S.pair(a["padding"]), S.pair(a["dilation"]),
                         ceil_mode=bool(a["ceil_mode"]))]


@op("avg_pool2d", (1, 1), 1, {"kernel": [2, 2], "stride": ABSENT, "padding": [0, 0], "ceil_mode": False,
                              "count_include_pad": True}, torch="F.avg_pool2d", family="pool")
def _avg_pool2d(xs, a, p):
    k = S.pair(a["kernel"])
    return [F.avg_pool2d(xs[0], k, S.pair(a.get("stride", k)), S.pair(a["padding"]), bool(a["ceil_mode"]),
                         bool(a["count_include_pad"]))]


# --- resampling, padding, concatenation ---------------------------------------------------------------

@op("upsample_nearest", (1, 2), 1, {"size": ABSENT, "scale": ABSENT},
    torch="F.interpolate(mode='nearest'), exact integer index rule", family="upsample")
def _upsample_nearest(xs, a, p):
    return [S.upsample_nearest(xs[0], a.get("size"), a.get("scale", 1), xs[1] if len(xs) > 1 else None)]


@op("upsample_bilinear", (1, 2), 1, {"scale": ABSENT, "size": ABSENT, "align_corners": False},
    torch="F.interpolate(mode='bilinear')", family="upsample")
def _upsample_bilinear(xs, a, p):
    return [S.upsample_bilinear(xs[0], a.get("scale"), a["align_corners"], a.get("size"),
                                xs[1] if len(xs) > 1 else None)]


@op("pad", (1, 2), 1, {"pads": ABSENT, "value": 0.0, "mode": "constant"}, torch="F.pad", family="pad")
def _pad(xs, a, p):
    like = xs[1] if len(xs) > 1 else None
    return [S.pad(xs[0], a.get("pads"), a["value"], a["mode"], like)]


@op("concat", (1, None), 1, {"axis": 1}, torch="torch.cat", family="concat")
def _concat(xs, a, p):
    return [torch.cat(xs, a["axis"])]


# --- elementwise ---------------------------------------------------------------------------------------

def _binary(name, fn):
    op(name, (2, 2), 1, torch=f"torch.{name} (broadcasting, same rank)", family="elementwise")(
        lambda xs, a, p: [fn(xs[0], xs[1])])


_binary("add", torch.add)
_binary("sub", torch.sub)
_binary("mul", torch.mul)
_binary("div", torch.div)


def _unary(name, attrs, fn, torch_name):
    op(name, (1, 1), 1, attrs, torch=torch_name, family="elementwise")(lambda xs, a, p: [fn(xs[0], a)])


_unary("relu", {}, lambda x, a: torch.relu(x), "F.relu")
_unary("sigmoid", {}, lambda x, a: torch.sigmoid(x), "torch.sigmoid")
_unary("softplus", {"beta": 1.0, "threshold": 20.0}, lambda x, a: S.softplus(x, a["beta"], a["threshold"]), "F.softplus")
_unary("greater", {"value": 0.0}, lambda x, a: (x > a["value"]).to(x.dtype), "(x > value).float()")
_unary("scale", {"factor": 1.0, "offset": 0.0}, lambda x, a: x * a["factor"] + a["offset"], "x * factor + offset")
_unary("leaky_relu", {"negative_slope": 0.01}, lambda x, a: F.leaky_relu(x, a["negative_slope"]), "F.leaky_relu")
_unary("elu", {"alpha": 1.0}, lambda x, a: F.elu(x, a["alpha"]), "F.elu")
_unary("tanh", {}, lambda x, a: torch.tanh(x), "torch.tanh")
_unary("gelu", {"approximate": "none"}, lambda x, a: F.gelu(x, approximate=a["approximate"]), "F.gelu")
_unary("abs", {}, lambda x, a: torch.abs(x), "torch.abs")
_unary("exp", {}, lambda x, a: torch.exp(x), "torch.exp")
_unary("sqrt", {}, lambda x, a: torch.sqrt(x), "torch.sqrt")
_unary("clamp", {"min": ABSENT, "max": ABSENT}, lambda x, a: torch.clamp(x, a.get("min"), a.get("max")), "torch.clamp")


# --- reductions and shapes -----------------------------------------------------------------------------

def _reduce(kind):
    op(f"reduce_{kind}", (1, 1), 1, {"axes": [1]}, torch=f"x.{'amax' if kind == 'max' else kind}(axes, keepdim=True)",
       family="reduce")(lambda xs, a, p: [S.reduce(xs[0], kind, a["axes"])])


_reduce("mean")
_reduce("max")
_reduce("sum")


@op("softmax", (1, 1), 1, {"axis": 1}, torch="torch.softmax(x, 1)", family="reduce")
def _softmax(xs, a, p):
    return [torch.softmax(xs[0], a["axis"])]


@op("constant", (0, 0), 1, {}, ({"value"}, ()), torch="a stored tensor (nn.Parameter or buffer)", family="shape")
def _constant(xs, a, p):
    return [p["value"]]


@op("reshape", (1, 1), 1, {"shape": ABSENT}, torch="x.reshape (0 copies the input dim)", family="shape")
def _reshape(xs, a, p):
    return [S.reshape(xs[0], a["shape"])]


@op("slice", (1, 1), 1, {"axis": 1, "start": 0, "end": ABSENT}, torch="x[:, start:end]", family="shape")
def _slice(xs, a, p):
    return [S.slice_axis(xs[0], a["axis"], a["start"], a.get("end"))]


# --- image-processing ops ----------------------------------------------------------------------------------

def _morph(name):
    op(name, (1, 1), 1, {"footprint": "full", "size": ABSENT}, torch=f"cv2.{name}", family="morphology")(
        lambda xs, a, p: [S.morphology(xs[0], a["footprint"], a.get("size"), name)])


_morph("dilate")
_morph("erode")


@op("median_blur", (1, 1), 1, {"ksize": 5}, torch="cv2.medianBlur", family="filters")
def _median_blur(xs, a, p):
    return [S.median_blur(xs[0], a["ksize"])]


@op("gaussian_blur", (1, 1), 1, {"ksize": [5, 5], "sigma": 0.0}, torch="cv2.GaussianBlur", family="filters")
def _gaussian_blur(xs, a, p):
    return [S.gaussian_blur(xs[0], a["ksize"], a["sigma"])]


@op("bilateral_filter", (1, 1), 1, {"diameter": 5, "sigma_color": 1.0, "sigma_space": 1.0},
    torch="cv2.bilateralFilter", family="filters")
def _bilateral_filter(xs, a, p):
    return [S.bilateral_filter(xs[0], a["diameter"], a["sigma_color"], a["sigma_space"])]


@op("invert_valid", (1, 1), 1, {"threshold": 0.1, "max": 100.0}, torch="IP-Basic inversion", family="depthmap")
def _invert_valid(xs, a, p):
    return [S.invert_valid(xs[0], a["threshold"], a["max"])]


@op("select", (2, 4), 1, {"mode": "fill_empty", "threshold": 0.1}, torch="torch.where(test, y, x)", family="depthmap")
def _select(xs, a, p):
    return [S.select(xs[0], xs[1], xs[2] if len(xs) > 2 else None, xs[3] if len(xs) > 3 else None,
                     a["mode"], a["threshold"])]


@op("column_fill_up", (1, 1), 1, {"threshold": 0.1, "mode": "value"}, torch="IP-Basic column fill", family="depthmap")
def _column_fill_up(xs, a, p):
    return [S.column_fill_up(xs[0], a["threshold"], a["mode"])]


# --- spatial propagation -----------------------------------------------------------------------------------

@op("affinity_normalize", (1, 3), 1, {"mode": "abs_sum", "kernel": 3, "dilation": 1, "constant": 1.0},
    ((), {"gamma"}), torch="depthc_torch.AffinityNormalize", family="propagation")
def _affinity_normalize(xs, a, p):
    return [P.affinity_normalize(xs[0], xs[1] if len(xs) > 1 else None, xs[2] if len(xs) > 2 else None,
                                 a["mode"], a["kernel"], a["dilation"], p.get("gamma"), a["constant"])]


@op("kernel_trans", (1, 1), 1, {"kernel": 3, "dilation": 1}, torch="depthc_torch.KernelTrans", family="propagation")
def _kernel_trans(xs, a, p):
    return [P.kernel_trans(xs[0], a["kernel"], a["dilation"])]


def cspn_split(xs, kernels):
    """``x, g₁..g_m [, blend] [, mask, sparse]`` → (x, guides, blend, mask, sparse)."""
    m = len(kernels)
    x, guides, rest = xs[0], xs[1:1 + m], xs[1 + m:]
    blend = None
    if m > 1:
        blend, rest = rest[0], rest[1:]
    mask, sparse = (rest[0], rest[1]) if len(rest) == 2 else (None, None)
    return x, guides, blend, mask, sparse


@op("cspn", (2, 8), 2, {"kernels": [3], "dilation": 1, "iterations": 1, "blend": "softmax", "guidance_scale": 1},
    torch="depthc_torch.CSPN", family="propagation", notes="second output: scratch")
def _cspn(xs, a, p):
    x, guides, blend, mask, sparse = cspn_split(xs, a["kernels"])
    y = P.cspn(x, guides, a["kernels"], a["iterations"], a["dilation"], blend, mask, sparse, a["blend"],
               guidance_scale=a["guidance_scale"])
    scratch = torch.zeros(x.shape[0], 2 * len(a["kernels"]), *x.shape[2:], dtype=x.dtype)
    return [y, scratch]


@op("nlspn", (3, 4), 2, {"iterations": 18, "kernel": 3, "dilation": 1}, torch="depthc_torch.NLSPN",
    family="propagation", notes="second output: scratch")
def _nlspn(xs, a, p):
    y = P.nlspn(xs[0], xs[1], xs[2], a["iterations"], xs[3] if len(xs) > 3 else None, a["kernel"], a["dilation"])
    return [y, torch.zeros_like(xs[0])]


# --- geometric encodings ----------------------------------------------------------------------------------

@op("geometry_xyz", (2, 2), 1, {"scale": 1, "frame": ABSENT}, torch="depthc_torch.GeometryXYZ", family="geometry",
    notes="z [N,1,h,w], intrinsics [N,4] -> [N,3,h,w]")
def _geometry_xyz(xs, a, p):
    return [G.geometry_xyz(xs[0], xs[1], a["scale"], a.get("frame"))]


@op("new_normals", (1, 1), 2, {}, torch="depthc_torch.NewNormalMap", family="geometry",
    notes="second output: scratch (the per-image max)")
def _new_normals(xs, a, p):
    return [G.new_normals(xs[0]), G.image_max(xs[0])]


# --- transformer ops (ViT / DPT: tokens [N, T, C]) -----------------------------------------------------

@op("linear", (1, 1), 1, {}, ({"weight"}, {"bias"}), torch="F.linear / nn.Linear on the last dim, any rank",
    family="linear", notes="x [..., K], weight [O, K], bias [O] -> [..., O]")
def _linear(xs, a, p):
    return [F.linear(xs[0], p["weight"], p.get("bias"))]


@op("layer_norm", (1, 1), 1, {"eps": 1e-5}, ({"weight", "bias"}, ()),
    torch="F.layer_norm / nn.LayerNorm over the last dim (population variance)", family="norm",
    notes="x [..., C], weight and bias [C]")
def _layer_norm(xs, a, p):
    return [F.layer_norm(xs[0], (xs[0].shape[-1],), p["weight"], p["bias"], a["eps"])]


def attention(qkv, heads, scale=None):
    """DINOv2's ``Attention`` core: ``qkv`` [N, T, 3C] packed [3][heads][d] along the last dim (its
    qkv Linear's output) → [N, T, C], heads concatenated; ``scale`` defaults to d^-0.5."""
    n, t, c3 = qkv.shape
    if c3 % (3 * heads):
        raise ValueError(f"attention: qkv's last dim {c3} is not 3 x heads ({heads}) x head dim")
    c = c3 // 3
    d = c // heads
    q, k, v = qkv.reshape(n, t, 3, heads, d).permute(2, 0, 3, 1, 4)
    s = d ** -0.5 if scale is None else scale
    w = torch.softmax((q * s) @ k.transpose(-2, -1), dim=-1)
    return (w @ v).transpose(1, 2).reshape(n, t, c)


@op("attention", (1, 1), 1, {"heads": ABSENT, "scale": ABSENT},
    torch="depthc_torch.TokenAttention (softmax(q·scale kᵀ) v per head, DINOv2's Attention core)",
    family="attention", notes="qkv [N, T, 3C] -> [N, T, C]; one fused kernel, no T x T tensor")
def _attention(xs, a, p):
    return [attention(xs[0], a["heads"], a.get("scale"))]


# Outputs that are working storage, not results: the interpreter and fixtures do not compare them.
SCRATCH_OUTPUTS = {"cspn": {1}, "nlspn": {1}, "new_normals": {1}}


class OpError(ValueError):
    pass


def check_node(name, opname, n_inputs, n_outputs, attrs, params):
    """Refuses a node the engine would refuse for its arity, attribute names or parameter roles."""
    d = OPS.get(opname)
    if d is None:
        raise OpError(f"node {name!r}: unknown op {opname!r}")
    lo, hi = d.inputs
    if n_inputs < lo or (hi is not None and n_inputs > hi):
        raise OpError(f"node {name!r} ({opname}): {n_inputs} inputs, expected {lo} to {hi}")
    if n_outputs != d.outputs:
        raise OpError(f"node {name!r} ({opname}): {n_outputs} outputs, expected {d.outputs}")
    unknown = set(attrs) - set(d.attrs)
    if unknown:
        raise OpError(f"node {name!r} ({opname}): unknown attributes {sorted(unknown)}")
    required, optional = d.params
    if not required <= set(params) or not set(params) <= required | optional:
        raise OpError(f"node {name!r} ({opname}): parameter roles {sorted(params)}, "
                      f"expected {sorted(required)} (+ optional {sorted(optional)})")
