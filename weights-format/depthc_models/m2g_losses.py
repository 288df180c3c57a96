"""M²G-Net's training losses (paper: reconstruction, depth consistency, smoothness, hinge adversarial
and style), written from their names and the usual forms of each; the weights are this package's
choice (README, "M²G-Net: how the paper's gaps are filled"). Everything is in the network's own
units: geometry ÷ ``m2g.RANGE_SCALE``, intensity 0–1.

    net = m2g.M2GNet(with_coarse=True)
    disc = PatchDiscriminator()
    out = net(range_image, dynamic_mask)
    g_loss, parts = generator_loss(out, target_range_image, dynamic_mask, disc)
    d_loss = discriminator_loss(out, target_range_image, dynamic_mask, disc)
"""

import torch
import torch.nn as nn
import torch.nn.functional as F

from . import losses, m2g

WEIGHTS = {"reconstruction": 1.0, "consistency": 1.0, "smoothness": 0.1, "adversarial": 0.1, "style": 10.0}


class PatchDiscriminator(nn.Module):
    """DeepFill v2's SN-PatchGAN: six 5×5 stride-2 spectrally normalised convs with leaky ReLU over
    (xyz ÷ 80 m, intensity, mask); returns the patch scores and the intermediate features (for the
    style loss)."""

    def __init__(self, cnum=64):
        super().__init__()
        widths = [5, cnum, 2 * cnum, 4 * cnum, 4 * cnum, 4 * cnum, 4 * cnum]
        self.convs = nn.ModuleList(nn.utils.spectral_norm(nn.Conv2d(a, b, 5, 2, 2))
                                   for a, b in zip(widths[:-1], widths[1:]))

    def forward(self, xyz_n, intensity, mask):
        x = torch.cat([xyz_n, intensity, mask], 1)
        feats = []
        for conv in self.convs:
            x = F.leaky_relu(conv(x), 0.2)
            feats.append(x)
        return x, feats


def _normalised(out_xyz):
    return out_xyz / m2g.RANGE_SCALE


masked_mean = losses.masked_mean  # global-batch normalised under torch.distributed


def reconstruction(pred_xyz, pred_int, target, mask):
    """L1 of geometry and intensity over the target's valid pixels, the masked ones counted twice
    (they are what the network must invent)."""
    valid = target[:, 5:6]
    w = valid * (1.0 + mask)
    return (masked_mean((_normalised(pred_xyz) - _normalised(target[:, 1:4])).abs(), w)
            + masked_mean((pred_int - target[:, 4:5]).abs(), w))


def consistency(pred_xyz, target, mask):
    """The range of the predicted point against the measured range, under the mask: a predicted
    x, y, z must lie at the distance the sensor saw."""
    w = target[:, 5:6] * mask
    r = torch.sqrt((pred_xyz * pred_xyz).sum(1, keepdim=True) + 1e-12)
    return masked_mean((r - target[:, 0:1]).abs() / m2g.RANGE_SCALE, w)


def smoothness(pred_xyz, pred_int, target, mask):
    """Edge-aware total variation under the mask: differences between neighbours, down-weighted
    where the target intensity has an edge."""
    def tv(x, guide):
        dx, dy = (x[..., :, 1:] - x[..., :, :-1]).abs(), (x[..., 1:, :] - x[..., :-1, :]).abs()
        gx = torch.exp(-(guide[..., :, 1:] - guide[..., :, :-1]).abs() * 10)
        gy = torch.exp(-(guide[..., 1:, :] - guide[..., :-1, :]).abs() * 10)
        return masked_mean(dx * gx, mask[..., :, 1:]) + masked_mean(dy * gy, mask[..., 1:, :])
    guide = target[:, 4:5]
    return tv(_normalised(pred_xyz), guide) + tv(pred_int, guide)


def gram(f):
    n, c, h, w = f.shape
    f = f.reshape(n, c, h * w)
    return f @ f.transpose(1, 2) / (c * h * w)


def generator_loss(out, target, mask, disc):
    """The weighted sum and its parts, for the refine outputs (and the coarse ones when present)."""
    parts = {"reconstruction": reconstruction(out["xyz"], out["intensity"], target, mask),
             "consistency": consistency(out["xyz"], target, mask),
             "smoothness": smoothness(out["xyz"], out["intensity"], target, mask)}
    if "coarse_xyz" in out:
        parts["reconstruction"] = parts["reconstruction"] + reconstruction(out["coarse_xyz"],
                                                                           out["coarse_intensity"], target, mask)
    fake, fake_feats = disc(_normalised(out["xyz"]), out["intensity"], mask)
    _, real_feats = disc(_normalised(target[:, 1:4]), target[:, 4:5], mask)
    parts["adversarial"] = -fake.mean()  # hinge loss, generator side
    parts["style"] = sum(F.l1_loss(gram(a), gram(b.detach())) for a, b in zip(fake_feats, real_feats))
    total = sum(WEIGHTS[k] * v for k, v in parts.items())
    return total, parts


def discriminator_loss(out, target, mask, disc):
    """Hinge loss: relu(1 − D(real)) + relu(1 + D(fake))."""
    real, _ = disc(_normalised(target[:, 1:4]), target[:, 4:5], mask)
    fake, _ = disc(_normalised(out["xyz"]).detach(), out["intensity"].detach(), mask)
    return F.relu(1.0 - real).mean() + F.relu(1.0 + fake).mean()
