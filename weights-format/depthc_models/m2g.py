"""M²G-Net (Choi, Lee and Ryu, "M2G-Net: Multimodal Mutual-Guidance Network for LiDAR Depth and
Intensity Completion", ICRA 2026; 13.87 M parameters, 26.6 Hz) as a reference module: joint
completion of the geometry (x, y, z) and intensity of a LiDAR scan's range image where dynamic
objects hid the scene, from the scan alone.

No official code or weights exist: this module, written from the paper's description, is the
implementation. Every choice the description leaves open is resolved here and in the table
"M²G-Net: how the paper's gaps are filled" of weights-format/README.md:

* **Inputs** (graph inputs, depthc input kinds): ``range_image`` [N, 6, H, W] = range, x, y, z
  (metres), intensity, valid mask (``depthc range-image``'s channels), and ``dynamic_mask``
  [N, 1, H, W], 1 where a dynamic object hides the scene. Geometry is divided by ``RANGE_SCALE``
  = 80 m inside the graph, so the network works on values of about ±1.
* **Masking**: both branches see their inputs multiplied by (1 − dynamic_mask), plus the mask
  itself (DeepFill v2's convention), plus the scan's own validity outside the mask.
* **Depth branch input**: range, x, y, z (÷ 80 m), valid, mask (6 channels). **Intensity branch
  input**: RGB synthesised by ``hsv_to_rgb`` from H = range ÷ 80 m (clamped to 0–1), S = 0.5 +
  intensity, V = intensity (paper Fig. 4), intensity, valid, mask (6 channels).
* **Coarse stage**: per branch, DeepFill v2's coarse generator (gated convolutions, ELU; 5×5 then
  3×3 layers, two stride-2 downsamplings, dilations 2, 4, 8, 16 at the bottleneck, two gated
  "deconvolutions" back up), width ``cnum`` (38 by default: 13.48 M parameters in all, the paper's 13.87 M
  being the nearest published figure; DeepFill v2 uses 48); output
  layer a plain 3×3 conv, clamped to ±1 (xyz) or 0–1 (intensity). Outside the mask the input
  replaces the prediction (composite) before the refine stage.
* **Refine stage**: three encoders: depth (composited xyz + range from it + valid + mask),
  intensity (composited intensity, its HSV-synthesised RGB, valid, mask) and the *mutual*
  encoder that carries the M²G modules' output down. At each of the three scales (full, ½, ¼) an
  **M²G module** couples the depth and intensity features: structure-guided features (both
  modulated by their SSIM structure map, ``ssim_structure``), attention-guided features (each
  modality gated by a spatial attention map computed from the other: symmetric and
  bidirectional), and CBAM features of their concatenation; the three are concatenated and fused
  by a 1×1 gated convolution into the mutual stream, which is added back into both modalities
  through a 3×3 gated convolution each (residual). Bottleneck: the three encoders' ¼-scale
  features fused (1×1 gated conv), then dilated gated convs (2, 4, 8, 16). Two decoders (depth,
  intensity): gated deconvolutions ×2 with the mutual encoder's features of each scale
  concatenated (skip), fused by 1×1 gated convs, output convs as in the coarse stage.
* **Outputs**: ``xyz`` [N, 3, H, W] (metres) and ``intensity`` [N, 1, H, W] of the refine stage,
  composited: outside the dynamic mask they are the input's values exactly (x·1 + p·0); also
  ``coarse_xyz`` and ``coarse_intensity`` for the training losses (not exported by default).
* **CBAM** (Woo et al., ECCV 2018): channel attention σ(MLP(avgpool) + MLP(maxpool)) with a shared
  MLP of 1×1 convs (reduction 16, at least 1 hidden channel), then spatial attention
  σ(conv7×7(cat(max_c, mean_c))) (max first, as the authors' code), no batch norm.

H must be a multiple of 4 and W of 4 (two stride-2 levels; ``spatial_multiple`` 4).
"""

import torch
import torch.nn as nn
import torch.nn.functional as F


from depthc_torch import GatedConv2d, GatedDeconv2d, HsvToRgb, SsimStructure  # noqa: E402

RANGE_SCALE = 80.0
SPATIAL_MULTIPLE = 4


def gconv(cin, cout, k=3, stride=1, dilation=1):
    pad = dilation * (k - 1) // 2
    return GatedConv2d(cin, cout, k, stride=stride, padding=pad, dilation=dilation)


class CBAM(nn.Module):
    """Convolutional block attention: channel attention then spatial attention."""

    def __init__(self, channels, reduction=16, spatial_kernel=7):
        super().__init__()
        hidden = max(channels // reduction, 1)
        self.mlp = nn.Sequential(nn.Conv2d(channels, hidden, 1), nn.ReLU(), nn.Conv2d(hidden, channels, 1))
        self.avg, self.max = nn.AdaptiveAvgPool2d(1), nn.AdaptiveMaxPool2d(1)
        self.spatial = nn.Conv2d(2, 1, spatial_kernel, padding=spatial_kernel // 2)

    def forward(self, x):
        x = x * torch.sigmoid(self.mlp(self.avg(x)) + self.mlp(self.max(x)))
        pooled = torch.cat([torch.amax(x, 1, keepdim=True), torch.mean(x, 1, keepdim=True)], 1)
        return x * torch.sigmoid(self.spatial(pooled))


class CoarseNet(nn.Module):
    """DeepFill v2's coarse generator (gated convolutions) for one modality."""

    def __init__(self, cin, cout, cnum):
        super().__init__()
        c1, c2, c4 = cnum, 2 * cnum, 4 * cnum
        self.body = nn.Sequential(
            gconv(cin, c1, 5), gconv(c1, c2, 3, 2), gconv(c2, c2), gconv(c2, c4, 3, 2), gconv(c4, c4), gconv(c4, c4),
            gconv(c4, c4, dilation=2), gconv(c4, c4, dilation=4), gconv(c4, c4, dilation=8),
            gconv(c4, c4, dilation=16), gconv(c4, c4), gconv(c4, c4),
            GatedDeconv2d(c4, c2), gconv(c2, c2), GatedDeconv2d(c2, c1), gconv(c1, c1 // 2))
        self.out = nn.Conv2d(c1 // 2, cout, 3, padding=1)

    def forward(self, x):
        return self.out(self.body(x))


class M2GModule(nn.Module):
    """Multimodal mutual guidance between depth features ``d`` and intensity features ``i`` (same
    shape): returns (d', i', mutual)."""

    def __init__(self, c):
        super().__init__()
        self.ssim = SsimStructure()
        self.att_from_i = nn.Conv2d(c, 1, 3, padding=1)  # spatial attention for d, from i
        self.att_from_d = nn.Conv2d(c, 1, 3, padding=1)  # and for i, from d
        self.cbam = CBAM(2 * c)
        self.fuse = gconv(6 * c, c, 1)
        self.to_d, self.to_i = gconv(c, c), gconv(c, c)

    def forward(self, d, i, mutual_in=None):
        s = self.ssim(d, i)
        structure = torch.cat([d * s, i * s], 1)
        attention = torch.cat([d * torch.sigmoid(self.att_from_i(i)), i * torch.sigmoid(self.att_from_d(d))], 1)
        cbam = self.cbam(torch.cat([d, i], 1))
        m = self.fuse(torch.cat([structure, attention, cbam], 1))
        if mutual_in is not None:
            m = m + mutual_in
        return d + self.to_d(m), i + self.to_i(m), m


class RefineNet(nn.Module):
    """Three encoders (depth, intensity, mutual) with an M²G module at each scale, a bottleneck of
    dilated gated convs, two decoders."""

    def __init__(self, cnum):
        super().__init__()
        c1, c2, c4 = cnum, 2 * cnum, 4 * cnum
        self.widths = (c1, c2, c4)
        self.d_in, self.i_in = gconv(6, c1, 5), gconv(6, c1, 5)
        self.d_down = nn.ModuleList([gconv(c1, c2, 3, 2), gconv(c2, c4, 3, 2)])
        self.i_down = nn.ModuleList([gconv(c1, c2, 3, 2), gconv(c2, c4, 3, 2)])
        self.m_down = nn.ModuleList([gconv(c1, c2, 3, 2), gconv(c2, c4, 3, 2)])
        self.m2g = nn.ModuleList([M2GModule(c1), M2GModule(c2), M2GModule(c4)])
        self.bottleneck = nn.Sequential(gconv(3 * c4, c4, 1), gconv(c4, c4, dilation=2), gconv(c4, c4, dilation=4),
                                        gconv(c4, c4, dilation=8), gconv(c4, c4, dilation=16), gconv(c4, c4))
        self.dec = nn.ModuleDict()
        for name, cout in (("d", 3), ("i", 1)):
            self.dec[name] = nn.ModuleDict({
                "up2": GatedDeconv2d(c4, c2), "fuse2": gconv(2 * c2, c2, 1), "conv2": gconv(c2, c2),
                "up1": GatedDeconv2d(c2, c1), "fuse1": gconv(2 * c1, c1, 1), "conv1": gconv(c1, c1 // 2),
                "out": nn.Conv2d(c1 // 2, cout, 3, padding=1)})

    def decode(self, name, x, skips):
        p = self.dec[name]
        x = p["conv2"](p["fuse2"](torch.cat([p["up2"](x), skips[1]], 1)))
        x = p["conv1"](p["fuse1"](torch.cat([p["up1"](x), skips[0]], 1)))
        return p["out"](x)

    def forward(self, d, i):
        d, i = self.d_in(d), self.i_in(i)
        d, i, m = self.m2g[0](d, i)
        skips = [m]
        for k in range(2):
            d, i = self.d_down[k](d), self.i_down[k](i)
            d, i, m = self.m2g[k + 1](d, i, self.m_down[k](m))
            skips.append(m)
        x = self.bottleneck(torch.cat([d, i, m], 1))
        return self.decode("d", x, skips), self.decode("i", x, skips)


class M2GNet(nn.Module):
    """``forward(range_image, dynamic_mask) -> {"xyz", "intensity"}`` (and the coarse stage's
    outputs with ``with_coarse=True``, for training)."""

    def __init__(self, cnum=38, with_coarse=False):
        super().__init__()
        self.coarse_d, self.coarse_i = CoarseNet(6, 3, cnum), CoarseNet(6, 1, cnum)
        self.refine = RefineNet(cnum)
        self.hsv = HsvToRgb()
        self.with_coarse = with_coarse

    def rgb(self, range_n, intensity):
        """The intensity branch's colour input: H = range / 80 m, S = 0.5 + intensity, V = intensity."""
        return self.hsv(torch.cat([torch.clamp(range_n, 0.0, 1.0), intensity + 0.5, intensity], 1))

    def forward(self, range_image, dynamic_mask):
        m = dynamic_mask
        keep = 1.0 - m
        geo = range_image[:, 0:4] * (1.0 / RANGE_SCALE)   # range, x, y, z ÷ 80 m
        intensity = range_image[:, 4:5]
        valid = range_image[:, 5:6] * keep
        geo_k, int_k = geo * keep, intensity * keep
        d_in = torch.cat([geo_k, valid, m], 1)
        i_in = torch.cat([self.rgb(geo_k[:, 0:1], int_k), int_k, valid, m], 1)
        xyz_c = torch.clamp(self.coarse_d(d_in), -1.0, 1.0)
        int_c = torch.clamp(self.coarse_i(i_in), 0.0, 1.0)
        # composite: the scan where it was seen, the coarse prediction under the mask
        xyz_cc = geo[:, 1:4] * keep + xyz_c * m
        int_cc = intensity * keep + int_c * m
        # + 1e-12: finite gradients at empty pixels (x = y = z = 0) when training
        range_cc = torch.sqrt(torch.sum(xyz_cc * xyz_cc, 1, keepdim=True) + 1e-12)
        d2 = torch.cat([range_cc, xyz_cc, valid, m], 1)
        i2 = torch.cat([self.rgb(range_cc, int_cc), int_cc, valid, m], 1)
        xyz_r, int_r = self.refine(d2, i2)
        xyz_r, int_r = torch.clamp(xyz_r, -1.0, 1.0), torch.clamp(int_r, 0.0, 1.0)
        out = {"xyz": range_image[:, 1:4] * keep + (xyz_r * RANGE_SCALE) * m,
               "intensity": intensity * keep + int_r * m}
        if self.with_coarse:
            out["coarse_xyz"] = range_image[:, 1:4] * keep + (xyz_c * RANGE_SCALE) * m
            out["coarse_intensity"] = int_cc
        return out


def parameter_count(net):
    return sum(p.numel() for p in net.parameters())
