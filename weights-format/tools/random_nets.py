#!/usr/bin/env python3
"""Random small networks from the exporter's supported layer set, exported as fixtures, for the
property test (tests/integration/exporter.rs): the engine must match PyTorch on each.

    python3 weights-format/tools/random_nets.py --out DIR [--count 24] [--seed S]

Each network is drawn from the seed: 2 to 6 blocks, channel widths that are not multiples of 4, odd
spatial sizes, batch 2, skip connections (add, concat, multiply), down- and upsampling back to the
skip's size (interpolation, or a transposed convolution as in PENet's decoder), attention-style gates (global pooling, channel mean/max, softmax). Each file is a model
written by ``depthc_torch.export`` plus ``fixture.input.*`` and ``fixture.expected.*`` (the module in
float64) and ``depthc.fixture`` metadata (SPEC.md, "Test fixtures"). A draw whose float32 PyTorch
result is not within a tenth of the tolerance of float64 is redrawn (then the tolerance is reachable).
"""

import argparse
import json
import math
import os
import random

import torch
import torch.nn as nn
import torch.nn.functional as F

from depthc_torch import export  # noqa: E402

TOLERANCE = 1e-5
WIDTHS = [1, 2, 3, 5, 6, 7, 9, 10, 11, 13]
ACTS = ["relu", "leaky_relu", "elu", "sigmoid", "tanh", "softplus", "gelu", "gelu_tanh", "relu6", "identity"]


def act_module(kind):
    return {"relu": nn.ReLU(), "leaky_relu": nn.LeakyReLU(0.1), "elu": nn.ELU(0.7), "sigmoid": nn.Sigmoid(),
            "tanh": nn.Tanh(), "softplus": nn.Softplus(beta=2.0, threshold=5.0), "gelu": nn.GELU(),
            "gelu_tanh": nn.GELU(approximate="tanh"), "relu6": nn.ReLU6(), "identity": nn.Identity()}[kind]


class Block(nn.Module):
    """One randomly configured block; ``kind`` picks the structure, the rest are its layers."""

    def __init__(self, r, cin, spatial):
        super().__init__()
        h, w = spatial
        kinds = ["conv", "conv", "conv_bn_act", "residual", "down_up", "gate_global", "gate_spatial",
                 "softmax_mix", "cat_slice", "pool_avg", "pad_crop", "arith", "deconv_up"]
        self.kind = r.choice(kinds)
        self.act = act_module(r.choice(ACTS))
        cout = r.choice(WIDTHS)
        k = r.choice([1, 3, 5])
        if self.kind == "conv":
            dil = r.choice([1, 1, 2])
            groups = r.choice([g for g in (1, cin) if cout % g == 0] or [1])
            mode = r.choice(["zeros", "zeros", "reflect", "replicate"])
            pad = dil * (k - 1) // 2
            if mode == "reflect" and pad >= min(h, w):
                mode = "zeros"
            self.conv = nn.Conv2d(cin, cout, k, padding=pad, dilation=dil, groups=groups, bias=r.random() < 0.8,
                                  padding_mode=mode)
        elif self.kind == "conv_bn_act":
            self.conv = nn.Conv2d(cin, cout, k, padding="same")
            self.bn = nn.BatchNorm2d(cout)
        elif self.kind == "residual":
            cout = cin
            self.conv1 = nn.Conv2d(cin, cin, 3, padding=1)
            self.conv2 = nn.Conv2d(cin, cin, 3, padding=1, bias=False)
        elif self.kind == "down_up":
            self.down = nn.Conv2d(cin, cout, 3, stride=2, padding=1)
            self.pool = nn.MaxPool2d(2, ceil_mode=r.random() < 0.5) if min(h, w) >= 6 else nn.Identity()
            self.mode = r.choice(["nearest", "bilinear", "bilinear_ac"])
            self.fuse = nn.Conv2d(cout + cin, cout, 1)
        elif self.kind == "gate_global":
            cout = cin
            self.fc = nn.Conv2d(cin, cin, 1)
            self.use_max = r.random() < 0.5
        elif self.kind == "gate_spatial":
            cout = cin
            self.conv = nn.Conv2d(2, 1, 7 if min(h, w) >= 7 else 3, padding="same")
        elif self.kind == "softmax_mix":
            self.conv = nn.Conv2d(cin, cout, 3, padding=1)
        elif self.kind == "cat_slice":
            self.conv = nn.Conv2d(cin, cout, 3, padding=1)
            cout = cin + cout
            self.cut = r.randint(1, cout)
            cout = self.cut
        elif self.kind == "pool_avg":
            cout = cin
            self.pool = nn.AvgPool2d(3, stride=1, padding=1, count_include_pad=r.random() < 0.5)
        elif self.kind == "pad_crop":
            cout = cin
            self.pads = [r.randint(0, 2) for _ in range(4)]
            self.conv = nn.Conv2d(cin, cin, (self.pads[2] + self.pads[3] + 1, self.pads[0] + self.pads[1] + 1))
        elif self.kind == "deconv_up":
            # PENet/ENet's decoder: a stride-2 conv down, ConvTranspose2d(k, stride 2, padding k // 2,
            # output_padding 1) + BatchNorm + activation back up (odd sizes come back one larger: cropped)
            cout_up = cin
            self.down = nn.Conv2d(cin, cout, 3, stride=2, padding=1)
            k = r.choice([3, 5])
            groups = r.choice(sorted({1, math.gcd(cout, cout_up)}))
            self.up = nn.ConvTranspose2d(cout, cout_up, k, stride=2, padding=k // 2, output_padding=1, groups=groups,
                                         bias=r.random() < 0.5)
            self.bn = nn.BatchNorm2d(cout_up)
            self.hw = (h, w)
            cout = cin
        elif self.kind == "arith":
            cout = cin
            self.scale = nn.Parameter(torch.rand(1, cin, 1, 1) + 0.5)
            self.c = r.uniform(0.5, 2.0)
        self.cout = cout

    def forward(self, x):
        k = self.kind
        if k == "conv":
            return self.act(self.conv(x))
        if k == "conv_bn_act":
            return self.act(self.bn(self.conv(x)))
        if k == "residual":
            return self.act(x + self.conv2(F.relu(self.conv1(x))))
        if k == "down_up":
            y = self.pool(self.act(self.down(x)))
            if self.mode == "nearest":
                y = F.interpolate(y, size=x.shape[2:], mode="nearest")
            else:
                y = F.interpolate(y, size=x.shape[2:], mode="bilinear", align_corners=self.mode == "bilinear_ac")
            return self.fuse(torch.cat([y, x], 1))
        if k == "gate_global":
            g = F.adaptive_max_pool2d(x, 1) if self.use_max else F.adaptive_avg_pool2d(x, 1)
            return x * torch.sigmoid(self.fc(g))
        if k == "gate_spatial":
            s = torch.cat([x.mean(1, keepdim=True), torch.max(x, 1, keepdim=True)[0]], 1)
            return x * torch.sigmoid(self.conv(s))
        if k == "softmax_mix":
            return torch.softmax(self.conv(x), 1) * 2.0 - 0.5
        if k == "cat_slice":
            return torch.cat([x, self.act(self.conv(x))], 1)[:, :self.cut]
        if k == "pool_avg":
            return self.pool(x) - 0.25 * x
        if k == "pad_crop":
            left, right, top, bottom = self.pads
            return self.conv(F.pad(x, [left, right, top, bottom], value=0.5))
        if k == "deconv_up":
            h, w = self.hw
            return x + self.act(self.bn(self.up(F.relu(self.down(x)))))[:, :, :h, :w]
        if k == "arith":
            return (x * self.scale + self.c) / (torch.abs(x) + 1.0) - x / self.c
        raise AssertionError(k)


class RandomNet(nn.Module):
    def __init__(self, r, cin, spatial, depth):
        super().__init__()
        blocks = []
        c = cin
        for _ in range(depth):
            b = Block(r, c, spatial)
            blocks.append(b)
            c = b.cout
        self.blocks = nn.ModuleList(blocks)
        self.head = nn.Conv2d(c, 1, 3, padding=1)
        self.two_outputs = r.random() < 0.5

    def forward(self, x):
        y = x
        for b in self.blocks:
            y = b(y)
        depth = self.head(y)
        if self.two_outputs:
            return {"depth": depth, "features": y}
        return depth


def randomise(net, r):
    g = torch.Generator().manual_seed(r.randint(0, 2 ** 31))
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, nn.BatchNorm2d):
                m.running_mean.uniform_(-0.5, 0.5, generator=g)
                m.running_var.uniform_(0.5, 2.0, generator=g)
                m.weight.uniform_(0.5, 1.5, generator=g)
                m.bias.uniform_(-0.3, 0.3, generator=g)


def rel_l2(a, b):
    return ((a.double() - b.double()).norm() / max(b.double().norm().item(), 1e-30)).item()


def draw(r, index):
    n = 2
    cin = r.choice(WIDTHS)
    h, w = r.choice(range(9, 32, 2)), r.choice(range(9, 40, 2))
    if h == w:
        w += 2
    net = RandomNet(r, cin, (h, w), r.randint(2, 6)).eval()
    randomise(net, r)
    x = torch.randn(n, cin, h, w, generator=torch.Generator().manual_seed(r.randint(0, 2 ** 31)))
    return net, x


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True)
    ap.add_argument("--count", type=int, default=24)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    r = random.Random(a.seed)
    made = 0
    tries = 0
    while made < a.count:
        tries += 1
        if tries > 4 * a.count:
            raise SystemExit(f"only {made} of {a.count} draws reached float32 accuracy")
        net, x = draw(r, made)
        with torch.no_grad():
            out32 = net(x)
            out64 = net.double()(x.double())
            net.float()
        out32 = out32 if isinstance(out32, dict) else {"depth": out32}
        out64 = out64 if isinstance(out64, dict) else {"depth": out64}
        if any(rel_l2(out32[k], out64[k]) > TOLERANCE / 10 for k in out64):
            continue
        kinds = [b.kind for b in net.blocks]
        desc = f"random net {made} (seed {a.seed}): blocks {kinds}, input {list(x.shape)}"
        extra = {"fixture.input.x": x.numpy()}
        extra.update({f"fixture.expected.{k}": v.float().numpy() for k, v in out64.items()})
        meta = {"depthc.fixture": json.dumps({"tolerance_rel_l2": TOLERANCE, "description": desc})}
        path = os.path.join(a.out, f"random_net_{made:02d}.safetensors")
        export(net, {"x": x}, path, provenance={"model": f"random net {made}", "licence": "MIT OR Apache-2.0"},
               extra_tensors=extra, extra_metadata=meta)
        print(f"{path}: {desc}")
        made += 1


if __name__ == "__main__":
    main()
