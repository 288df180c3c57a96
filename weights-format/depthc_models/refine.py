"""Spatial-propagation refinements as PyTorch modules (random weights in the tests), exported with
depthc_torch.export by export_propagation.py and make_propagation_fixtures.py.

Both take ``sparse_depth`` [N,1,H,W], ``coarse_depth`` [N,1,H,W] (a backbone's prediction) and
``feature`` [N,F,H,W] (its last feature map) and return the refined depth.
"""


import torch
import torch.nn as nn
import torch.nn.functional as F

from depthc_torch import CSPN, NLSPN, AffinityNormalize, KernelTrans  # noqa: E402
from depthc_torch import propagation as P  # noqa: E402

KERNELS = (3, 5, 7)


def _up(t):
    return F.interpolate(t, scale_factor=2, mode="nearest")


class CSPNPPRefine(nn.Module):
    """PENet-style CSPN++ refinement (PENet_C2 form, both stages): full-resolution guidance of
    kernels 3/5/7 (``abs_sum`` affinities, scatter→gather re-indexed), a half-resolution stage on a
    stride-2 feature (guidance, softmax logits and mask at half resolution, PENet's closest-valid
    sparse downsampling), CSPN with dilation 2 from the coarse depth, then dilation 1 from that
    result. H and W must be even.

    PENet upsamples the half-resolution guidance, logits, mask and sparse depth ×2 by nearest before
    its full-resolution stage-one CSPN. ``guidance_scale=2`` (default) gives the half-resolution maps
    to ``CSPN(..., guidance_scale=2)``, which reads them at (y/2, x/2) — the same numbers without the
    upsampled copies (83 channels at full resolution); ``guidance_scale=1`` is the literal
    upsample-then-CSPN form (same parameters)."""

    def __init__(self, features=4, iterations=6, guidance_scale=2):
        super().__init__()
        if guidance_scale not in (1, 2):
            raise ValueError(f"CSPNPPRefine: guidance_scale 1 (upsampled) or 2 (half resolution), got {guidance_scale}")
        self.guidance_scale = guidance_scale
        conv = lambda o, stride=1: nn.Conv2d(features, o, 3, stride=stride, padding=1)  # noqa: E731
        for k in KERNELS:
            setattr(self, f"guide{k}", conv(k * k - 1))
            setattr(self, f"guide{k}_s2", conv(k * k - 1))
            setattr(self, f"norm{k}", AffinityNormalize("abs_sum", kernel=k))
            setattr(self, f"trans{k}", KernelTrans(kernel=k))
        self.kernel_conf = conv(3)
        self.kernel_conf_s2 = conv(3)
        self.mask = conv(1)
        self.mask_s2 = conv(1)
        self.down = conv(features, stride=2)
        self.cspn_s2 = CSPN(KERNELS, iterations, dilation=2, guidance_scale=guidance_scale)
        self.cspn_s1 = CSPN(KERNELS, iterations, dilation=1)

    def forward(self, sparse_depth, coarse_depth, feature):
        valid = (sparse_depth > 0).float()
        guides = [getattr(self, f"trans{k}")(getattr(self, f"norm{k}")(getattr(self, f"guide{k}")(feature)))
                  for k in KERNELS]
        blend = self.kernel_conf(feature)
        mask = torch.sigmoid(self.mask(feature)) * valid
        feat2 = F.relu(self.down(feature))
        # the half-resolution maps of stage one: as they are (guidance_scale 2) or upsampled ×2
        up = _up if self.guidance_scale == 1 else (lambda t: t)
        guides2 = [up(getattr(self, f"norm{k}")(getattr(self, f"guide{k}_s2")(feat2))) for k in KERNELS]
        blend2 = up(self.kernel_conf_s2(feat2))
        # closest valid depth per 2x2 window: -maxpool(-d - 600(1 - m)), 0 where the window has none
        ds = -F.max_pool2d(-sparse_depth - 600.0 * (1.0 - valid), 2)
        valid2 = F.max_pool2d(valid, 2)
        d2 = ds - 600.0 * (1.0 - valid2)
        mask2 = up(torch.sigmoid(self.mask_s2(feat2)) * valid2)
        depth_s2 = self.cspn_s2(coarse_depth, guides2, blend2, mask2, up(d2))
        return self.cspn_s1(depth_s2, guides, blend, mask, sparse_depth)


class NLSPNRefine(nn.Module):
    """NLSPN refinement: offsets (16 ch), affinities (8 ch) and a sigmoid confidence from 3×3
    convolutions of the feature; TGASS affinities (``abs_sum_clamped`` with a learned γ) weighted by
    the confidence sampled at the offset neighbours; 18 iterations with preserve_input.
    ``deform=True`` runs the propagation through torchvision's deform_conv2d instead (a check)."""

    def __init__(self, features=4, iterations=18, deform=False):
        super().__init__()
        self.offset = nn.Conv2d(features, 16, 3, padding=1)
        self.aff = nn.Conv2d(features, 8, 3, padding=1)
        self.conf = nn.Conv2d(features, 1, 3, padding=1)
        self.aff_norm = AffinityNormalize("abs_sum_clamped", kernel=3, learn_gamma=True)
        self.prop = NLSPN(iterations)
        self.iterations, self.deform = iterations, deform

    def forward(self, sparse_depth, coarse_depth, feature):
        offset = self.offset(feature)
        conf = torch.sigmoid(self.conf(feature))
        w = self.aff_norm(self.aff(feature), conf, offset)
        if self.deform:
            return P.nlspn_deform(coarse_depth, w, offset, self.iterations, sparse_depth)
        return self.prop(coarse_depth, w, offset, sparse_depth)
