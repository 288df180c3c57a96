"""PENet and its ENet backbone (Hu et al., "PENet: Towards Precise and Efficient Image Guided Depth
Completion", ICRA 2021) as reference modules for the engine.

Written from the paper and from the behaviour of the authors' public code (JUGGHM/PENet_ICRA2021,
read and run for names, shapes and semantics; none of it is copied). The ``state_dict`` keys are
exactly those of the authors' released checkpoint, so ``convert.py pe.pth.tar`` loads it without
renaming (the fact table is ``reference/penet_keys.json``, checked by ``tests/test_penet.py``).

**Inputs** are depthc's (README, "input kinds"): ``sparse_depth`` [N,1,H,W] metres (0 = none),
``rgb`` [N,3,H,W] in 0–1, ``intrinsics`` [N,4] fx, fy, cx, cy of the frame as given (after depthc's
crop). The network was trained on other conventions, which the module applies itself:

* ``rgb`` is multiplied by 255 (the authors feed 0–255 floats, not normalised);
* ``cy_offset`` (11.5 for the released checkpoint) is added to cy: the authors' loader moves the
  principal point by 11.5 px for the bottom 352-row KITTI crop (a centre-crop assumption) where the
  true shift is 23 px; a checkpoint trained on that sees ``cy_true + 11.5``, so the converted model
  reproduces the authors' outputs when given true intrinsics. Use 0 for networks trained here;
* the geometric encoding uses the pixel coordinate maps of the whole input and the constants
  352 and 1216 of the authors' geometry layer, halved per scale, whatever the input size
  (``frame``; ``None`` uses the input's own H and W, the geometrically right choice for new
  training);
* H and W must be multiples of 32 (five stride-2 stages whose decoder outputs are added to the
  encoder's): the exported model records ``spatial_multiple`` 32 and ``depthc complete`` pads.

**Geometric encoding** (``GeometryXYZ``, engine op ``geometry_xyz``): for scale s = 1, 2, …, 32,
X = z·(0.5·h0·(v+1) − cy)/fy, Y = z·(0.5·w0·(u+1) − cx)/fx, Z = z with u, v the normalised pixel
coordinates average-pooled to that scale and z the depth downsampled by keeping the closest valid
measurement of each 2×2 window; the intrinsics are not rescaled per scale (the authors' convention).
"""


import torch
import torch.nn as nn
import torch.nn.functional as F

from depthc_torch import CSPN, AffinityNormalize, GeometryXYZ, KernelTrans  # noqa: E402

KITTI_FRAME = (352, 1216)
PROPAGATION_KERNELS = (3, 5, 7)


def conv_bn(cin, cout, k=3, stride=1, padding=1, relu=True):
    """Conv (no bias) → BatchNorm [→ ReLU]; children ``0``, ``1`` as the checkpoint names them."""
    layers = [nn.Conv2d(cin, cout, k, stride=stride, padding=padding, bias=False), nn.BatchNorm2d(cout)]
    return nn.Sequential(*layers, nn.ReLU()) if relu else nn.Sequential(*layers)


def deconv_bn_relu(cin, cout, k=5, stride=2, padding=2, output_padding=1):
    """Transposed conv (no bias) → BatchNorm → ReLU: the ×2 decoder stage (k 5, output_padding 1)."""
    return nn.Sequential(
        nn.ConvTranspose2d(cin, cout, k, stride=stride, padding=padding, output_padding=output_padding, bias=False),
        nn.BatchNorm2d(cout), nn.ReLU())


class GeoResBlock(nn.Module):
    """A residual block of two 3×3 geometric convolutions: the geometry of the input scale is
    concatenated after the features before the first conv, that of the output scale before the
    features for the second; a 1×1 projection (of the features with geometry) on the shortcut when
    the stride or the width changes."""

    def __init__(self, cin, cout, stride=1, geo=3):
        super().__init__()
        self.conv1 = nn.Conv2d(cin + geo, cout, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(cout)
        self.conv2 = nn.Conv2d(cout + geo, cout, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(cout)
        self.downsample = None
        if stride != 1 or cin != cout:
            self.downsample = nn.Sequential(nn.Conv2d(cin + geo, cout, 1, stride=stride, bias=False),
                                            nn.BatchNorm2d(cout))

    def forward(self, x, geo_in, geo_out):
        with_geo = torch.cat((x, geo_in), 1)
        y = F.relu(self.bn1(self.conv1(with_geo)))
        y = self.bn2(self.conv2(torch.cat((geo_out, y), 1)))
        shortcut = x if self.downsample is None else self.downsample(with_geo)
        return F.relu(y + shortcut)


def closest_valid_downsample(depth, valid):
    """2×2 downsampling keeping the smallest valid depth of each window (0 where none is valid)."""
    far = 600.0  # larger than any depth: invalid pixels never win the max of the negated depths
    nearest = -F.max_pool2d(-depth - far * (1.0 - valid), 2)
    valid2 = F.max_pool2d(valid, 2)
    return nearest - far * (1.0 - valid2), valid2


# encoder widths of both branches: (input, output, stride) of the ten residual blocks
_RGB_BLOCKS = [(32, 64, 2), (64, 64, 1), (64, 128, 2), (128, 128, 1), (128, 256, 2), (256, 256, 1),
               (256, 512, 2), (512, 512, 1), (512, 1024, 2), (1024, 1024, 1)]
# the depth branch's stride-2 blocks also read the colour decoder's features (concatenated)
_DEPTH_BLOCKS = [(32, 64, 2), (64, 64, 1), (128, 128, 2), (128, 128, 1), (256, 256, 2), (256, 256, 1),
                 (512, 512, 2), (512, 512, 1), (1024, 1024, 2), (1024, 1024, 1)]


class ENet(nn.Module):
    """ENet: a colour-dominant branch (RGB + sparse depth → depth + confidence) and a depth-dominant
    branch (sparse depth + the colour branch's depth, fed the colour decoder's features) of residual
    geometric blocks with deconvolution decoders, fused by a per-pixel softmax of the two
    confidences. ``forward`` returns ``depth`` (the fusion) and both branch depths."""

    def __init__(self, frame=KITTI_FRAME, cy_offset=11.5, rgb_scale=255.0):
        super().__init__()
        self.rgb_scale = rgb_scale
        # not in the state dict: a convention of the inputs, not a weight
        self.register_buffer("intrinsics_offset", torch.tensor([[0.0, 0.0, 0.0, cy_offset]]), persistent=False)
        self.geometry = nn.ModuleList(GeometryXYZ(scale=2 ** i, frame=frame) for i in range(6))

        self.rgb_conv_init = conv_bn(4, 32, k=5, padding=2)
        for i, (cin, cout, s) in enumerate(_RGB_BLOCKS, start=1):
            setattr(self, f"rgb_encoder_layer{i}", GeoResBlock(cin, cout, s))
        for i, (cin, cout) in zip((8, 6, 4, 2, 0), ((1024, 512), (512, 256), (256, 128), (128, 64), (64, 32))):
            setattr(self, f"rgb_decoder_layer{i}", deconv_bn_relu(cin, cout))
        self.rgb_decoder_output = deconv_bn_relu(32, 2, k=3, stride=1, padding=1, output_padding=0)

        self.depth_conv_init = conv_bn(2, 32, k=5, padding=2)
        for i, (cin, cout, s) in enumerate(_DEPTH_BLOCKS, start=1):
            setattr(self, f"depth_layer{i}", GeoResBlock(cin, cout, s))
        for i, (cin, cout) in enumerate(((1024, 512), (512, 256), (256, 128), (128, 64), (64, 32)), start=1):
            setattr(self, f"decoder_layer{i}", deconv_bn_relu(cin, cout))
        self.decoder_layer6 = conv_bn(32, 2)

    def pyramid(self, sparse_depth, intrinsics):
        """The sparse depth at scales 1..32 (closest valid), its masks, and the geometry per scale."""
        intrinsics = intrinsics + self.intrinsics_offset
        depths, masks = [sparse_depth], [(sparse_depth > 0).float()]
        for _ in range(5):
            d, m = closest_valid_downsample(depths[-1], masks[-1])
            depths.append(d)
            masks.append(m)
        geos = [g(d, intrinsics) for g, d in zip(self.geometry, depths)]
        return depths, masks, geos

    def run(self, sparse_depth, rgb, intrinsics):
        """Everything PENet's refinement needs: a dict of the branch outputs and the features."""
        d = sparse_depth
        depths, masks, g = self.pyramid(d, intrinsics)

        def encode(prefix, x, skips=None):
            """Ten blocks; block 2k+1 (stride 2) reads g[k] → g[k+1], its successor g[k+1] twice."""
            outs = []
            for i in range(10):
                if skips is not None and i in (2, 4, 6, 8):
                    x = torch.cat((skips[i // 2 - 1], x), 1)
                scale_in, scale_out = (i + 1) // 2, i // 2 + 1
                x = getattr(self, f"{prefix}{i + 1}")(x, g[scale_in], g[scale_out])
                outs.append(x)
            return outs

        rgb_init = self.rgb_conv_init(torch.cat((rgb * self.rgb_scale, d), 1))
        r = encode("rgb_encoder_layer", rgb_init)
        # colour decoder: each ×2 stage plus the encoder feature of that scale
        plus8 = self.rgb_decoder_layer8(r[9]) + r[7]
        plus6 = self.rgb_decoder_layer6(plus8) + r[5]
        plus4 = self.rgb_decoder_layer4(plus6) + r[3]
        plus2 = self.rgb_decoder_layer2(plus4) + r[1]
        plus0 = self.rgb_decoder_layer0(plus2) + rgb_init
        rgb_out = self.rgb_decoder_output(plus0)
        rgb_depth, rgb_conf = rgb_out[:, 0:1], rgb_out[:, 1:2]

        depth_init = self.depth_conv_init(torch.cat((d, rgb_depth), 1))
        s = encode("depth_layer", depth_init, skips=[plus2, plus4, plus6, plus8])
        dec1 = self.decoder_layer1(r[9] + s[9])
        dec2 = self.decoder_layer2(s[7] + dec1)
        dec3 = self.decoder_layer3(s[5] + dec2)
        dec4 = self.decoder_layer4(s[3] + dec3)
        dec5 = self.decoder_layer5(s[1] + dec4)
        d_depth, d_conf = torch.chunk(self.decoder_layer6(dec5), 2, 1)

        conf_rgb, conf_d = torch.chunk(torch.softmax(torch.cat((rgb_conf, d_conf), 1), 1), 2, 1)
        fused = conf_rgb * rgb_depth + conf_d * d_depth
        return {"depth": fused, "rgb_depth": rgb_depth, "d_depth": d_depth,
                "feature_s1": torch.cat((plus0, dec5), 1), "feature_s2": torch.cat((plus2, dec4), 1),
                "depths": depths, "masks": masks}

    def forward(self, sparse_depth, rgb, intrinsics):
        out = self.run(sparse_depth, rgb, intrinsics)
        return {k: out[k] for k in ("depth", "rgb_depth", "d_depth")}


class PropagationGuide(nn.Module):
    """CSPN++ guidance for one kernel size: a 3×3 conv-BN to the k²−1 non-centre affinities
    (child ``generate``), normalised by their absolute sum with the centre 1 − Σ inserted."""

    def __init__(self, features, kernel):
        super().__init__()
        self.generate = conv_bn(features, kernel * kernel - 1, relu=False)
        self.normalize = AffinityNormalize("abs_sum", kernel=kernel)

    def forward(self, feature):
        return self.normalize(self.generate(feature))


class DilatedCSPNPP(nn.Module):
    """PENet's dilated and accelerated CSPN++ refinement (PENet_C2 form) on a full-resolution
    feature ``f1`` (``f1_channels``) and a half-resolution one ``f2``: kernels 3, 5, 7 blended by a
    softmax of per-pixel kernel confidences — ``iterations`` at dilation 2 with guidance from ``f2``
    (read at half resolution: ``guidance_scale`` 2), reset to the closest-valid half-resolution
    sparse depth, then ``iterations`` at dilation 1 from that result with guidance from ``f1``,
    reset to the sparse input. Each reset's mask is a sigmoid times validity; the guidance kernels
    are re-indexed scatter → gather at their own resolution (``kernel_trans``). The layers are
    direct children, named as PENet's checkpoint names them."""

    def __init__(self, f1_channels=64, f2_channels=128, iterations=6):
        super().__init__()
        self.kernel_conf_layer = conv_bn(f1_channels, 3, relu=False)
        self.mask_layer = conv_bn(f1_channels, 1, relu=False)
        self.kernel_conf_layer_s2 = conv_bn(f2_channels, 3, relu=False)
        self.mask_layer_s2 = conv_bn(f2_channels, 1, relu=False)
        for k in PROPAGATION_KERNELS:
            setattr(self, f"iter_guide_layer{k}", PropagationGuide(f1_channels, k))
            setattr(self, f"iter_guide_layer{k}_s2", PropagationGuide(f2_channels, k))
        self.gather = nn.ModuleList(KernelTrans(kernel=k) for k in PROPAGATION_KERNELS)
        self.cspn_s2 = CSPN(PROPAGATION_KERNELS, iterations, dilation=2, guidance_scale=2)
        self.cspn_s1 = CSPN(PROPAGATION_KERNELS, iterations, dilation=1)

    def guides(self, feature, suffix):
        return [t(getattr(self, f"iter_guide_layer{k}{suffix}")(feature))
                for k, t in zip(PROPAGATION_KERNELS, self.gather)]

    def refine(self, coarse, f1, f2, sparse, valid, sparse_s2, valid_s2):
        mask_s2 = torch.sigmoid(self.mask_layer_s2(f2)) * valid_s2
        depth_s2 = self.cspn_s2(coarse, self.guides(f2, "_s2"), self.kernel_conf_layer_s2(f2), mask_s2, sparse_s2)
        mask = torch.sigmoid(self.mask_layer(f1)) * valid
        return self.cspn_s1(depth_s2, self.guides(f1, ""), self.kernel_conf_layer(f1), mask, sparse)


class PENet(DilatedCSPNPP):
    """PENet_C2 (the released ``pe`` checkpoint: dilation rate 2): ENet, then the dilated CSPN++
    refinement on ENet's features (64 channels at full resolution, 128 at half). Returns
    ``depth``."""

    def __init__(self, frame=KITTI_FRAME, cy_offset=11.5, rgb_scale=255.0, iterations=6):
        super().__init__(64, 128, iterations)
        self.backbone = ENet(frame, cy_offset, rgb_scale)

    def forward(self, sparse_depth, rgb, intrinsics):
        b = self.backbone.run(sparse_depth, rgb, intrinsics)
        return self.refine(b["depth"], b["feature_s1"], b["feature_s2"], sparse_depth, b["masks"][0],
                           b["depths"][1], b["masks"][1])


# The authors' checkpoint holds the training class's state dict: these prefixes belong to layers
# that only its training forward uses, and the BatchNorm step counters are not weights.
TRAINING_ONLY_PREFIXES = ("dimhalf_s2.", "att_12.")
FIXED_REINDEXING = ("encoder3", "encoder5", "encoder7")


def reindexing_tensor(k):
    """The authors' fixed ``encoder{k}`` conv weight [k², k², k, k]: output channel t takes input
    channel k²−1−t at the tap offset by the mirror of t (what ``kernel_trans`` computes)."""
    e = torch.zeros(k * k, k * k, k, k)
    for t in range(k * k):
        i, j = divmod(t, k)
        e[k * k - 1 - t, t, k - 1 - i, k - 1 - j] = 1.0
    return e
