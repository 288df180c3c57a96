"""Reference PyTorch modules for NCNN (unguided), NCNN-conf and PNCNN.

Parameter names follow the authors' state dicts, so ``load_state_dict`` takes the official
checkpoints unchanged:

* unguided NCNN: ``nconv1.weight`` ... ``nconv7.bias`` (weights already non-negative);
* NCNN-conf: ``conf_estimator.*`` (UNet) and ``nconv.nconv{1..7}.weight_p`` / ``.bias``
  (effective weight = ``softplus(weight_p, beta=10)``);
* PNCNN: as NCNN-conf plus ``var_estimator.*`` (second UNet).
"""


import torch
import torch.nn as nn
import torch.nn.functional as F

from depthc_torch import ConfMaxPool2d, NConv2d  # noqa: E402


def _cat_pair(a, b):
    return torch.cat([a[0], b[0]], 1), torch.cat([a[1], b[1]], 1)


def _up_like(pair, like):
    """Nearest upsampling of both maps to ``like``'s H, W (handles odd sizes)."""
    size = like.shape[2:]
    return F.interpolate(pair[0], size=size, mode="nearest"), F.interpolate(pair[1], size=size, mode="nearest")


class NConvUNet(nn.Module):
    """The 7-layer, 2-channel normalized-convolution encoder/decoder of NCNN.

    nconv2 and nconv3 are shared across the scales. Confidence max-pooling scales the confidence
    by 1/4.
    """

    CONF_SCALE = 0.25

    def __init__(self, pos_fn=None):
        super().__init__()
        self.nconv1 = NConv2d(1, 2, 5, 2, pos_fn=pos_fn)
        self.nconv2 = NConv2d(2, 2, 5, 2, pos_fn=pos_fn)
        self.nconv3 = NConv2d(2, 2, 5, 2, pos_fn=pos_fn)
        self.nconv4 = NConv2d(4, 2, 3, 1, pos_fn=pos_fn)
        self.nconv5 = NConv2d(4, 2, 3, 1, pos_fn=pos_fn)
        self.nconv6 = NConv2d(4, 2, 3, 1, pos_fn=pos_fn)
        self.nconv7 = NConv2d(2, 1, 1, 0, pos_fn=pos_fn)
        self.pool = ConfMaxPool2d(2, 2, self.CONF_SCALE)

    def forward(self, x0, c0):
        s1 = self.nconv3(*self.nconv2(*self.nconv1(x0, c0)))
        s2 = self.nconv3(*self.nconv2(*self.pool(*s1)))
        s3 = self.nconv2(*self.pool(*s2))
        s4 = self.nconv2(*self.pool(*s3))
        s34 = self.nconv4(*_cat_pair(s3, _up_like(s4, s3[0])))
        s23 = self.nconv5(*_cat_pair(s2, _up_like(s34, s2[0])))
        so = self.nconv6(*_cat_pair(_up_like(s23, s1[0]), s1))
        return self.nconv7(*so)


class NCNNUnguided(NConvUNet):
    """NCNN (Eldesokey et al., TPAMI 2019), unguided: input confidence = (depth > 0)."""

    def __init__(self):
        super().__init__(pos_fn=None)

    def forward(self, sparse_depth):
        c0 = (sparse_depth > 0).to(sparse_depth.dtype)
        out, cout = super().forward(sparse_depth, c0)
        return {"depth": out, "confidence": cout}


# --- UNet ----------------------------------------------------------------------------------------

class DoubleConv(nn.Module):
    """(conv3x3 pad 1, BatchNorm, ReLU) x 2; ``conv`` indices 0, 1, 3, 4 hold parameters."""

    def __init__(self, in_ch, out_ch):
        super().__init__()
        self.conv = nn.Sequential(
            nn.Conv2d(in_ch, out_ch, 3, padding=1),
            nn.BatchNorm2d(out_ch),
            nn.ReLU(inplace=False),
            nn.Conv2d(out_ch, out_ch, 3, padding=1),
            nn.BatchNorm2d(out_ch),
            nn.ReLU(inplace=False),
        )

    def forward(self, x):
        return self.conv(x)


class InConv(nn.Module):
    def __init__(self, in_ch, out_ch):
        super().__init__()
        self.conv = DoubleConv(in_ch, out_ch)

    def forward(self, x):
        return self.conv(x)


class Down(nn.Module):
    def __init__(self, in_ch, out_ch):
        super().__init__()
        self.mpconv = nn.Sequential(nn.MaxPool2d(2), DoubleConv(in_ch, out_ch))

    def forward(self, x):
        return self.mpconv(x)


class Up(nn.Module):
    """Bilinear x2 (align_corners=True) of the deeper map, zero-pad to the skip's size
    (``top = diff // 2``, rest at the bottom; same for left/right), ``cat([skip, up])``, double conv."""

    def __init__(self, in_ch, out_ch):
        super().__init__()
        self.conv = DoubleConv(in_ch, out_ch)

    def forward(self, deep, skip):
        up = F.interpolate(deep, scale_factor=2, mode="bilinear", align_corners=True)
        dh = skip.size(2) - up.size(2)
        dw = skip.size(3) - up.size(3)
        up = F.pad(up, [dw // 2, dw - dw // 2, dh // 2, dh - dh // 2])
        return self.conv(torch.cat([skip, up], 1))


class OutConv(nn.Module):
    def __init__(self, in_ch, out_ch):
        super().__init__()
        self.conv = nn.Conv2d(in_ch, out_ch, 1)

    def forward(self, x):
        return self.conv(x)


class UNet(nn.Module):
    """Confidence / variance estimator. Base width ``b`` (32 in the published models):
    inc 1->b, down1 b->b, down2 b->2b, down3 2b->2b, up2 4b->2b, up3 3b->b, up4 2b->b, outc b->1,
    then ``final`` ("sigmoid" or "softplus", beta 1, threshold 20)."""

    def __init__(self, in_ch=1, out_ch=1, width=32, final="sigmoid"):
        super().__init__()
        b = width
        self.final = final
        self.inc = InConv(in_ch, b)
        self.down1 = Down(b, b)
        self.down2 = Down(b, 2 * b)
        self.down3 = Down(2 * b, 2 * b)
        self.up2 = Up(4 * b, 2 * b)
        self.up3 = Up(3 * b, b)
        self.up4 = Up(2 * b, b)
        self.outc = OutConv(b, out_ch)

    def forward(self, x):
        x1 = self.inc(x)
        x2 = self.down1(x1)
        x3 = self.down2(x2)
        x4 = self.down3(x3)
        y = self.up2(x4, x3)
        y = self.up3(y, x2)
        y = self.up4(y, x1)
        y = self.outc(y)
        if self.final == "sigmoid":
            return torch.sigmoid(y)
        if self.final == "softplus":
            return F.softplus(y, 1.0, 20.0)
        raise ValueError(self.final)


class NCNNConf(nn.Module):
    """NCNN with a learned input confidence (PNCNN work, CVPR 2020): ``c0 = UNet(x0)`` (sigmoid),
    then the NConvUNet with ``softplus(weight_p, beta=10)`` weights."""

    def __init__(self, width=32):
        super().__init__()
        self.conf_estimator = UNet(1, 1, width, final="sigmoid")
        self.nconv = NConvUNet(pos_fn="softplus")

    def forward(self, sparse_depth):
        c0 = self.conf_estimator(sparse_depth)
        out, cout = self.nconv(sparse_depth, c0)
        return {"depth": out, "confidence": cout, "input_confidence": c0}


class PNCNN(nn.Module):
    """PNCNN: as NCNN-conf with a softplus-ended confidence UNet, plus a second softplus UNet
    mapping the output confidence to a per-pixel variance."""

    def __init__(self, width=32):
        super().__init__()
        self.conf_estimator = UNet(1, 1, width, final="softplus")
        self.nconv = NConvUNet(pos_fn="softplus")
        self.var_estimator = UNet(1, 1, width, final="softplus")

    def forward(self, sparse_depth):
        c0 = self.conf_estimator(sparse_depth)
        out, cout = self.nconv(sparse_depth, c0)
        var = self.var_estimator(cout)
        return {"depth": out, "confidence": cout, "input_confidence": c0, "variance": var}


ARCHS = {"ncnn_unguided": NCNNUnguided, "ncnn_conf": NCNNConf, "pncnn": PNCNN}


def detect_arch(names):
    names = list(names)
    if any(n.startswith("var_estimator.") for n in names):
        return "pncnn"
    if any(n.startswith("conf_estimator.") for n in names):
        return "ncnn_conf"
    if "nconv1.weight" in names:
        return "ncnn_unguided"
    raise ValueError("cannot recognise the architecture from the tensor names")


def unet_width(state, prefix="conf_estimator."):
    return int(state[prefix + "inc.conv.conv.0.weight"].shape[0])


def from_state_dict(state, arch=None, dtype=torch.float64):
    """Build the reference module for a state dict (tensors or numpy arrays) and load it."""
    state = {k: torch.as_tensor(v) for k, v in state.items()}
    arch = arch or detect_arch(state)
    if arch == "ncnn_unguided":
        net = NCNNUnguided()
    else:
        net = ARCHS[arch](width=unet_width(state))
    net.load_state_dict(state, strict=True)
    return net.to(dtype).eval()
