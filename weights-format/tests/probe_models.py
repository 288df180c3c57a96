#!/usr/bin/env python3
"""Tiny exported models whose outputs make the engine's input plumbing checkable by hand.

    python3 weights-format/tests/probe_models.py intrinsics OUT.safetensors

``intrinsics``: inputs ``sparse_depth``, ``rgb``, ``intrinsics``; ``depth = maxpool3x3(sparse_depth)
+ 1e-4·fx + 0.01·cx + 0.001·cy + 0.1·mean_c(rgb)`` — where no measurement is near, the completed
depth tells which intrinsics (after crop) and which colour reached the model (tests/integration/exporter.rs).
"""

import sys

import torch
import torch.nn as nn
import torch.nn.functional as F

from depthc_torch import export  # noqa: E402


class IntrinsicsProbe(nn.Module):
    def __init__(self):
        super().__init__()
        self.register_buffer("weights", torch.tensor([1e-4, 0.0, 1e-2, 1e-3]).view(1, 4, 1, 1))

    def forward(self, sparse_depth, rgb, intrinsics):
        k = intrinsics.view(-1, 4, 1, 1)
        bias = (k * self.weights).sum(1, keepdim=True)
        return F.max_pool2d(sparse_depth, 3, 1, 1) + bias + 0.1 * rgb.mean(1, keepdim=True)


def main():
    kind, out = sys.argv[1:3]
    if kind != "intrinsics":
        raise SystemExit(f"unknown probe {kind!r}")
    ex = {"sparse_depth": torch.zeros(1, 1, 8, 12), "rgb": torch.zeros(1, 3, 8, 12),
          "intrinsics": torch.tensor([[700.0, 700.0, 6.0, 4.0]])}
    export(IntrinsicsProbe(), ex, out, provenance={"model": "intrinsics probe (test)", "licence": "MIT OR Apache-2.0"})
    print(out)


if __name__ == "__main__":
    main()
