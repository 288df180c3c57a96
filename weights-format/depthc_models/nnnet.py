"""NNNet (Liu and Jung, "NNNet: New Normal Guided Depth Completion From Sparse LiDAR Data and Single
Color Image", IEEE Access 10, 2022; KITTI test RMSE 724.14 mm, 34 ms) as a reference module.

No official code or weights exist: this module, written from the paper, is the implementation.
Where the paper leaves a choice open it is resolved here and in weights-format/README.md ("NNNet:
how the paper's gaps are filled"):

* **Branches.** Two pseudo-siamese encoder–decoders of identical structure and separate weights.
  Encoder: one 5×5 conv (→ 32 channels) then five geometric conv layers, each a 3×3 stride-2 conv
  over ``cat(features, X, Y, Z)`` of its input scale + BN + ReLU (widths 64, 128, 256, 512, 1024 —
  PENet's, whose geometric convolution the paper adopts). Decoder: five ×2 deconvolutions
  (5×5, stride 2, output_padding 1) + BN + ReLU, each output added to the encoder feature of its
  scale (the skip connections inside a branch), then one 3×3 conv to the output channels.
* **Branch 1** reads ``cat(rgb, sparse_depth)`` and predicts the new normal map (3 channels,
  unbounded: X, Y are normal components, Z is metres). **Branch 2** reads ``cat(normals,
  sparse_depth)`` and predicts the coarse depth; branch 1's decoder features enter branch 2's
  encoder: the decoder output of each scale is concatenated before branch 2's stride-2 layer that
  reads that scale (as ENet feeds its colour decoder into its depth encoder).
* **Geometry** is PENet's encoding (``GeometryXYZ``) with the input's own H, W (``frame=None``) and
  the intrinsics as given (no checkpoint trained on other conventions exists).
* **Refinement**: PENet's dilated, accelerated CSPN++ (``penet.DilatedCSPNPP``) on
  ``cat(branch-1, branch-2 decoder features)`` at full (64 ch) and half resolution (128 ch).
* **Outputs**: ``depth`` (refined) and ``normals`` (branch 1's prediction).
* **Losses** (``reference/losses.py``): stage 1 (paper eq. 2) trains branch 1 alone with the L2
  loss of the predicted normal map against the new normal map of the ground truth
  (``NewNormalMap``) over ground-truth pixels; stage 2 (eq. 3) trains the whole network with
  λ1·L2(depth) + λ2·L2(normals), λ1 = 0.8, λ2 = 0.2.

H and W must be multiples of 32 (``spatial_multiple`` 32; ``depthc complete`` pads).
"""


import torch
import torch.nn as nn

from depthc_torch import GeometryXYZ  # noqa: E402
from depthc_models.penet import DilatedCSPNPP, closest_valid_downsample, conv_bn, deconv_bn_relu  # noqa: E402

WIDTHS = (32, 64, 128, 256, 512, 1024)


class GeoConv(nn.Module):
    """A geometric conv layer: 3×3 stride-2 conv over the features with the geometry (X, Y, Z) of
    their scale concatenated, then BN and ReLU."""

    def __init__(self, cin, cout, geo=3):
        super().__init__()
        self.conv = conv_bn(cin + geo, cout, stride=2)

    def forward(self, x, geo):
        return self.conv(torch.cat((x, geo), 1))


class Branch(nn.Module):
    """One encoder–decoder of NNNet. ``guide_widths`` are the channels of the other branch's decoder
    features concatenated before each stride-2 layer (none for branch 1)."""

    def __init__(self, cin, cout, widths=WIDTHS, guide_widths=None):
        super().__init__()
        guide_widths = guide_widths or [0] * 5
        self.conv_init = conv_bn(cin, widths[0], k=5, padding=2)
        self.encoder = nn.ModuleList(GeoConv(widths[i] + guide_widths[i], widths[i + 1]) for i in range(5))
        # decoder[i] brings scale i+1 to scale i (full resolution is scale 0)
        self.decoder = nn.ModuleList(deconv_bn_relu(widths[i + 1], widths[i]) for i in range(5))
        self.output = nn.Conv2d(widths[0], cout, 3, padding=1)

    def forward(self, x, geos, guides=None):
        """Returns the prediction and the decoder features of scales 0..4 (after the skips)."""
        enc = [self.conv_init(x)]
        for i, layer in enumerate(self.encoder):
            h = enc[-1] if guides is None else torch.cat((enc[-1], guides[i]), 1)
            enc.append(layer(h, geos[i]))
        dec = [None] * 5
        y = enc[5]
        for i in reversed(range(5)):
            y = self.decoder[i](y) + enc[i]
            dec[i] = y
        return self.output(y), dec


class NNNet(DilatedCSPNPP):
    """NNNet: ``forward(sparse_depth, rgb, intrinsics) -> {"depth", "normals"}``."""

    def __init__(self, widths=WIDTHS, iterations=6, frame=None):
        super().__init__(2 * widths[0], 2 * widths[1], iterations)
        self.geometry = nn.ModuleList(GeometryXYZ(scale=2 ** i, frame=frame) for i in range(5))
        self.normal_branch = Branch(4, 3, widths)
        self.depth_branch = Branch(4, 1, widths, guide_widths=list(widths[:5]))

    def forward(self, sparse_depth, rgb, intrinsics):
        depths, masks = [sparse_depth], [(sparse_depth > 0).float()]
        for _ in range(4):
            d, m = closest_valid_downsample(depths[-1], masks[-1])
            depths.append(d)
            masks.append(m)
        geos = [g(d, intrinsics) for g, d in zip(self.geometry, depths)]

        normals, dec1 = self.normal_branch(torch.cat((rgb, sparse_depth), 1), geos)
        coarse, dec2 = self.depth_branch(torch.cat((normals, sparse_depth), 1), geos, guides=dec1)
        f1 = torch.cat((dec1[0], dec2[0]), 1)
        f2 = torch.cat((dec1[1], dec2[1]), 1)
        depth = self.refine(coarse, f1, f2, sparse_depth, masks[0], depths[1], masks[1])
        return {"depth": depth, "normals": normals}

    def branch1(self, sparse_depth, rgb, intrinsics):
        """Branch 1 alone (training stage 1): the predicted new normal map."""
        depths = [sparse_depth]
        mask = (sparse_depth > 0).float()
        for _ in range(4):
            d, mask = closest_valid_downsample(depths[-1], mask)
            depths.append(d)
        geos = [g(d, intrinsics) for g, d in zip(self.geometry, depths)]
        return self.normal_branch(torch.cat((rgb, sparse_depth), 1), geos)[0]
