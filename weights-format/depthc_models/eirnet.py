"""EIR-Net ("Information-Reinforced Depth Completion", Sensors 2022) as a PyTorch module built from
depthc_torch layers and exported by the generic exporter (``depthc_torch.export``).

No official code or weights exist and the paper's text was not available when this was written: the
module follows issue 9's description of the paper (§2.1 confidence re-aggregation, eq. 1–4; §2.2
dense progressive fusion, eq. 17–19 and Fig. 3; §2.3 point folding) and every choice the description
leaves open is listed here and, with its reason, in the ambiguity table of ``weights-format/README.md``.

Inputs and outputs: ``forward(sparse_depth)`` with ``sparse_depth`` [N, 1, H, W] in metres (0 = no
measurement), H and W multiples of 8 (``SPATIAL_MULTIPLE``; ``depthc complete`` / ``run`` pad at the
bottom and right and crop back); returns ``depth``, ``confidence`` (the output confidence of the
last normalised convolution) and ``input_confidence`` (the confidence UNet's ``c0``), as NCNN-conf.

The network (``b`` = UNet width, 32 as NCNN-conf; ``pool`` = ``ConfMaxPool2d(2, 2, 0.25)``;
``up(·, t)`` = nearest upsampling to ``t``'s size, exactly ×2 since H, W are multiples of 8; every
normalised convolution has ``softplus(weight_p, beta=10)`` weights, as NCNN-conf):

1. **Confidence UNet** (NCNN-conf's ``conf_estimator``, unchanged): features ``f`` [N, b, H, W]
   (the output of ``up4``), ``c0 = sigmoid(outc(f))``.
2. **Confidence re-aggregation** (``reaggregation`` = ``None`` | ``"AS"`` | ``"AS*"`` | ``"TC"``):
   raw affinities ``ω = conv3×3(f)`` (``reagg.affinity``, b → 8 = k²−1 channels, k = 3),
   normalised by ``AffinityNormalize`` (``abs_sum`` = eq. 1 ``ω/Σ|ω|``; ``abs_sum_clamped`` = eq. 2,
   ``ω/max(Σ|ω| + 1e-4, 1)``; ``tanh_const`` = eq. 3 ``tanh(ω)/C`` with ``C = k²−1 = 8``), the
   centre weight ``1 − Σ_t ω̂_t``; one propagation step ``CSPN(kernels=(3,), iterations=1)`` of
   ``c0``: ``ĉ(p) = Σ_{t≠centre} ω̂_t(p)·c0(p + o_t) + (1 − Σ_t ω̂_t(p))·c0(p)`` (0 outside the image),
   clamped at 0 (``relu``: AS and TC allow negative weights, a normalised convolution needs a
   non-negative confidence). Eq. 4: ``x_in = cat(x0, x0)``, ``c_in = cat(c0, ĉ)`` (2 channels, so
   ``nconv1`` is 2 → 2). Without re-aggregation ``x_in = x0``, ``c_in = c0`` and ``nconv1`` is 1 → 2.
3. **Dense progressive fusion encoder** (``dpf`` = 0 | 1 | 2): NCNN's encoder gives the main path
   ``m0 = n3(n2(n1(x_in, c_in)))`` (1/1) and the two lower-resolution branches
   ``b0 = n3(n2(pool(m0)))`` (1/2), ``q = n2(pool(b0))`` (1/4) (``n2``, ``n3`` shared as in NCNN).
   DPF layer 1: ``m1 = dpf1_main(cat(m0, up(b0, m0)))``, ``b1 = dpf1_branch(cat(b0, up(q, b0)))``;
   DPF layer 2: ``m2 = dpf2_main(cat(m0, m1, up(b1, m0)))``. Each fusion is a 3×3 normalised
   convolution to 2 channels on the (depth, confidence) pairs concatenated channel-wise; "dense":
   a path's fusion reads all earlier states of that path; "stepped": layer ``l`` updates the paths
   finer than the coarsest ``l`` ones, so the last layer ends on the main path alone.
   ``dpf = 0`` is NCNN's encoder unchanged. The decoder reads the newest state of each level.
4. **Decoder** (NCNN's): ``s4 = n2(pool(q))``; ``s34 = n4(cat(q, up(s4, q)))`` (the decoder's first
   fused features, 1/4); ``s23 = n5(cat(b, up(s34, b)))``; ``so = n6(cat(up(s23, m), m))``;
   ``depth, confidence = n7(so)`` (``m``, ``b`` the newest main / branch states).
5. **Point folding** (``folding`` True | False): ``P`` = 16 one-dimensional points, drawn once from
   ``U(−1, 1)`` with ``torch.Generator().manual_seed(points_seed)`` and stored as the buffer
   ``nconv.fold.points`` [1, 16, 1, 1]; the 2-D grid ``g`` [N, 2, H/4, W/4] holds the normalised
   coordinates (x, y) ∈ [−1, 1] (``x = −1 + 2j/(W/4 − 1)``; −1 when the size is 1), made from
   existing ops: bilinear upsampling (``align_corners=True``, the engine's ``upsample_bilinear``
   with ``like``) to ``s34``'s size of the 2×2 corner buffer ``nconv.fold.corners`` plus zeros
   ``mean_{H,W}(s34) · 0`` [N, 2, 1, 1] (they make the corners a graph tensor, so that the size stays
   symbolic, and carry the batch). FoldingNet-style folding: ``cat(g, P broadcast over the grid)``
   (18 channels) → 1×1 conv 18→32, ReLU → 1×1 conv 32→32, ReLU → 1×1 conv 32→2; the folded map
   [N, 2, H/4, W/4] is added to the depth of ``s34``; its confidence is unchanged (so folding
   changes the output depth, never the output confidence).

The layers shaped like NCNN-conf's keep its parameter names (``conf_estimator.*``,
``nconv.nconv{1..7}.*``) so ``init_from_ncnn_conf`` copies them from the official checkpoint:
all of the UNet, ``nconv2``..``nconv7``, and ``nconv1`` when there is no re-aggregation.
"""


import torch
import torch.nn as nn
import torch.nn.functional as F

from depthc_torch import CSPN, AffinityNormalize, ConfMaxPool2d, NConv2d  # noqa: E402

from .nets import UNet, _cat_pair, _up_like  # noqa: E402

SPATIAL_MULTIPLE = 8
REAGGREGATION_MODES = {"AS": "abs_sum", "AS*": "abs_sum_clamped", "TC": "tanh_const"}
KERNEL = 3
N_POINTS = 16
FOLD_WIDTH = 32

# The paper's final configuration and the ablation axes of Tables 3 and 4 (8 configurations).
CONFIGS = {
    "final": dict(reaggregation="AS*", dpf=2, folding=True),
    "reagg_none": dict(reaggregation=None, dpf=2, folding=True),
    "reagg_as": dict(reaggregation="AS", dpf=2, folding=True),
    "reagg_tc": dict(reaggregation="TC", dpf=2, folding=True),
    "dpf_none": dict(reaggregation="AS*", dpf=0, folding=True),
    "dpf1": dict(reaggregation="AS*", dpf=1, folding=True),
    "no_folding": dict(reaggregation="AS*", dpf=2, folding=False),
    "baseline": dict(reaggregation=None, dpf=0, folding=False),
}


def _nconv(cin, cout, k):
    return NConv2d(cin, cout, k, (k - 1) // 2, pos_fn="softplus")


class ReAggregation(nn.Module):
    """Eq. 1–4: learned affinities from the UNet features, normalised, one propagation step of c0."""

    def __init__(self, features, mode):
        super().__init__()
        self.affinity = nn.Conv2d(features, KERNEL * KERNEL - 1, 3, padding=1)
        self.normalize = AffinityNormalize(REAGGREGATION_MODES[mode], kernel=KERNEL,
                                           constant=float(KERNEL * KERNEL - 1))
        self.propagate = CSPN(kernels=(KERNEL,), iterations=1)

    def forward(self, features, c0):
        kernel = self.normalize(self.affinity(features))
        return F.relu(self.propagate(c0, [kernel]))


class PointFolding(nn.Module):
    """§2.3: fixed 1-D points and the grid coordinates → shared 1×1 convolutions → a 2-channel map."""

    def __init__(self, points_seed=0):
        super().__init__()
        g = torch.Generator().manual_seed(points_seed)
        self.register_buffer("points", (torch.rand(1, N_POINTS, 1, 1, generator=g) * 2 - 1))
        corners = torch.tensor([[[-1.0, 1.0], [-1.0, 1.0]], [[-1.0, -1.0], [1.0, 1.0]]]).unsqueeze(0)
        self.register_buffer("corners", corners)  # channel 0: x, channel 1: y
        self.mlp = nn.Sequential(
            nn.Conv2d(2 + N_POINTS, FOLD_WIDTH, 1), nn.ReLU(),
            nn.Conv2d(FOLD_WIDTH, FOLD_WIDTH, 1), nn.ReLU(),
            nn.Conv2d(FOLD_WIDTH, 2, 1),
        )

    def forward(self, like):
        # zeros [N, 2, 1, 1] that carry the batch and make the corners a graph tensor, so that the
        # upsampling to ``like``'s size stays symbolic (a constant would be resampled at export time)
        anchor = like.mean((2, 3), keepdim=True) * 0.0
        grid = F.interpolate(self.corners + anchor, size=like.shape[2:], mode="bilinear", align_corners=True)
        points = grid[:, :1] * 0.0 + self.points  # [N, 16, h, w]
        return self.mlp(torch.cat([grid, points], 1))


class EIRNConvNet(nn.Module):
    """NCNN's normalised-convolution encoder/decoder with the DPF encoder and point folding."""

    CONF_SCALE = 0.25

    def __init__(self, in_channels=1, dpf=2, folding=True, points_seed=0):
        super().__init__()
        if dpf not in (0, 1, 2):
            raise ValueError(f"dpf must be 0, 1 or 2, got {dpf!r}")
        self.dpf = dpf
        self.nconv1 = _nconv(in_channels, 2, 5)
        self.nconv2 = _nconv(2, 2, 5)
        self.nconv3 = _nconv(2, 2, 5)
        self.nconv4 = _nconv(4, 2, 3)
        self.nconv5 = _nconv(4, 2, 3)
        self.nconv6 = _nconv(4, 2, 3)
        self.nconv7 = _nconv(2, 1, 1)
        self.pool = ConfMaxPool2d(2, 2, self.CONF_SCALE)
        if dpf >= 1:
            self.dpf1_main = _nconv(4, 2, 3)
            self.dpf1_branch = _nconv(4, 2, 3)
        if dpf >= 2:
            self.dpf2_main = _nconv(6, 2, 3)
        self.fold = PointFolding(points_seed) if folding else None

    def forward(self, x, c):
        m0 = self.nconv3(*self.nconv2(*self.nconv1(x, c)))
        b0 = self.nconv3(*self.nconv2(*self.pool(*m0)))
        q = self.nconv2(*self.pool(*b0))
        m, b = m0, b0
        if self.dpf >= 1:
            m1 = self.dpf1_main(*_cat_pair(m0, _up_like(b0, m0[0])))
            b1 = self.dpf1_branch(*_cat_pair(b0, _up_like(q, b0[0])))
            m, b = m1, b1
        if self.dpf >= 2:
            m = self.dpf2_main(*_cat_pair(_cat_pair(m0, m1), _up_like(b1, m0[0])))
        s4 = self.nconv2(*self.pool(*q))
        s34 = self.nconv4(*_cat_pair(q, _up_like(s4, q[0])))
        if self.fold is not None:
            s34 = (s34[0] + self.fold(s34[0]), s34[1])
        s23 = self.nconv5(*_cat_pair(b, _up_like(s34, b[0])))
        so = self.nconv6(*_cat_pair(_up_like(s23, m[0]), m))
        return self.nconv7(*so)


class EIRNet(nn.Module):
    """EIR-Net; ``reaggregation`` None | "AS" | "AS*" | "TC", ``dpf`` 0 | 1 | 2, ``folding`` bool."""

    def __init__(self, reaggregation="AS*", dpf=2, folding=True, width=32, points_seed=0):
        super().__init__()
        if reaggregation is not None and reaggregation not in REAGGREGATION_MODES:
            raise ValueError(f"reaggregation must be None, 'AS', 'AS*' or 'TC', got {reaggregation!r}")
        self.config = dict(reaggregation=reaggregation, dpf=dpf, folding=folding, width=width)
        self.conf_estimator = UNet(1, 1, width, final="sigmoid")
        self.reagg = ReAggregation(width, reaggregation) if reaggregation else None
        self.nconv = EIRNConvNet(2 if reaggregation else 1, dpf, folding, points_seed)

    def forward(self, sparse_depth):
        u = self.conf_estimator
        x1 = u.inc(sparse_depth)
        x2 = u.down1(x1)
        x3 = u.down2(x2)
        x4 = u.down3(x3)
        f = u.up4(u.up3(u.up2(x4, x3), x2), x1)
        c0 = torch.sigmoid(u.outc(f))
        if self.reagg is not None:
            x_in = torch.cat([sparse_depth, sparse_depth], 1)
            c_in = torch.cat([c0, self.reagg(f, c0)], 1)
        else:
            x_in, c_in = sparse_depth, c0
        out, cout = self.nconv(x_in, c_in)
        return {"depth": out, "confidence": cout, "input_confidence": c0}


def build(config="final", width=32, points_seed=0):
    """The module of a named configuration (``CONFIGS``) or of a dict of constructor arguments."""
    kw = dict(CONFIGS[config]) if isinstance(config, str) else dict(config)
    return EIRNet(width=width, points_seed=points_seed, **kw)


def ncnn_conf_shaped(net, state):
    """The names of ``state`` (an NCNN-conf state dict) that ``net`` has with the same shape."""
    own = net.state_dict()
    return sorted(k for k, v in state.items() if k in own and tuple(own[k].shape) == tuple(v.shape))


def init_from_ncnn_conf(net, state):
    """Copies the tensors shaped like NCNN-conf's from ``state`` (bit for bit); returns their names."""
    names = ncnn_conf_shaped(net, state)
    own = net.state_dict()
    with torch.no_grad():
        for k in names:
            own[k].copy_(torch.as_tensor(state[k]).to(own[k].dtype))
    return names


def random_init(net, seed=0):
    """Seeded random weights that keep the float32 run close to float64 (fixtures): the NCNN-conf
    tensors as ``checkpoints.random_state_dict``, the new layers small."""
    from depthc_models import checkpoints

    g = torch.Generator().manual_seed(seed)
    init_from_ncnn_conf(net, checkpoints.random_state_dict("ncnn_conf", net.config["width"], seed))
    with torch.no_grad():
        for name, p in net.named_parameters():
            if name.startswith("nconv.") and name.endswith("weight_p") and "nconv.nconv" not in name:
                p.copy_(torch.rand(p.shape, generator=g) * 0.6 - 0.3)
            elif name.startswith("nconv.nconv1.") and net.config["reaggregation"] and name.endswith("weight_p"):
                p.copy_(torch.rand(p.shape, generator=g) * 0.6 - 0.3)
            elif name.startswith("nconv.dpf") and name.endswith("bias"):
                p.copy_(torch.rand(p.shape, generator=g) * 0.2 - 0.1)
            elif name.startswith("reagg.") or name.startswith("nconv.fold."):
                # affinities: Σ|ω| on both sides of 1 (AS* differs from AS where it is below)
                gain = 0.3 if name.startswith("reagg.") else 1.0
                if p.dim() > 1:
                    p.copy_(torch.randn(p.shape, generator=g) * gain / p[0].numel() ** 0.5)
                else:
                    p.copy_(torch.randn(p.shape, generator=g) * 0.05 * gain)
    return net
