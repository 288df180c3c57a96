"""The transformer ops' PyTorch side: ``attention`` against PyTorch's own scaled-dot-product
attention and against DINOv2's ``Attention`` written out, and a pre-norm ViT block (LayerNorm,
Linear, TokenAttention, GELU MLP, LayerScale-free residuals) exported to one node per layer and
evaluated by the interpreter like the module.

    python3 -m unittest weights-format/tests/test_transformer.py -v
"""

import os
import tempfile
import unittest

import torch
import torch.nn as nn
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
import depthc_torch as dt  # noqa: E402
from depthc_torch import export  # noqa: E402
from depthc_torch.interpret import Model  # noqa: E402
from depthc_torch.optable import OPS  # noqa: E402


def rel(a, b):
    return ((a - b).norm() / b.norm()).item()


class Block(nn.Module):
    """A pre-norm ViT block (DINOv2's layout without LayerScale)."""

    def __init__(self, c=24, heads=3, mlp=40):
        super().__init__()
        self.norm1 = nn.LayerNorm(c, eps=1e-6)
        self.qkv = nn.Linear(c, 3 * c)
        self.attn = dt.TokenAttention(heads)
        self.proj = nn.Linear(c, c)
        self.norm2 = nn.LayerNorm(c, eps=1e-6)
        self.fc1 = nn.Linear(c, mlp)
        self.fc2 = nn.Linear(mlp, c, bias=False)

    def forward(self, x):
        x = x + self.proj(self.attn(self.qkv(self.norm1(x))))
        return x + self.fc2(F.gelu(self.fc1(self.norm2(x))))


class FunctionalNorm(nn.Module):
    def __init__(self, c=7):
        super().__init__()
        self.w = nn.Parameter(torch.rand(5, c))
        self.g = nn.Parameter(torch.rand(5))

    def forward(self, x):
        return F.linear(F.layer_norm(x, (x.shape[-1],), eps=1e-3), self.w) * 1.0 + F.layer_norm(
            F.linear(x, self.w), (5,), self.g)


class Wrap(nn.Module):
    def __init__(self, m):
        super().__init__()
        self.m = m

    def forward(self, x):
        return self.m(x)


class AttentionSemantics(unittest.TestCase):
    def test_matches_sdpa_and_dinov2_written_out(self):
        torch.manual_seed(0)
        for n, t, heads, d in [(2, 37, 3, 32), (1, 1, 2, 64), (1, 131, 6, 64)]:
            c = heads * d
            qkv = torch.randn(n, t, 3 * c, dtype=torch.float64)
            got = OPS["attention"].ref([qkv], {"heads": heads}, {})[0]
            q, k, v = qkv.reshape(n, t, 3, heads, d).permute(2, 0, 3, 1, 4)
            sdpa = F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(n, t, c)
            self.assertEqual(tuple(got.shape), (n, t, c))
            self.assertLess(rel(got, sdpa), 1e-12)
            # explicit scale, and the per-head loop DINOv2's code amounts to
            s = 0.3
            got = OPS["attention"].ref([qkv], {"heads": heads, "scale": s}, {})[0]
            outs = []
            for h in range(heads):
                qh = qkv[..., h * d:(h + 1) * d]
                kh = qkv[..., c + h * d:c + (h + 1) * d]
                vh = qkv[..., 2 * c + h * d:2 * c + (h + 1) * d]
                outs.append(torch.softmax(qh @ kh.transpose(1, 2) * s, -1) @ vh)
            self.assertLess(rel(got, torch.cat(outs, -1)), 1e-12)

    def test_layer_refuses_bad_heads(self):
        with self.assertRaises(ValueError):
            dt.TokenAttention(0)
        with self.assertRaises(ValueError):
            dt.TokenAttention(5)(torch.rand(1, 3, 3 * 8))


class TransformerExport(unittest.TestCase):
    def roundtrip(self, m, x, expect_ops):
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "m.safetensors")
            export(m.float().eval(), {"x": x.float()}, path)
            model = Model.load(path)
            ops = sorted(n["op"] for n in model.doc["nodes"])
            got = model({"x": x.double()})
        got = got if isinstance(got, torch.Tensor) else next(iter(got.values()))
        with torch.no_grad():
            want = m.double()(x.double())
        self.assertEqual(ops, sorted(expect_ops))
        self.assertEqual(tuple(got.shape), tuple(want.shape))
        self.assertLess(rel(got, want), 1e-12)

    def test_vit_block_exports_one_node_per_layer(self):
        torch.manual_seed(1)
        self.roundtrip(Block(), torch.randn(2, 13, 24),
                       ["layer_norm", "linear", "attention", "linear", "add", "layer_norm", "linear", "gelu",
                        "linear", "add"])

    def test_functional_linear_and_layer_norm(self):
        torch.manual_seed(2)
        self.roundtrip(FunctionalNorm(), torch.randn(1, 4, 7),
                       ["layer_norm", "linear", "linear", "layer_norm", "add", "scale"])

    def test_linear_on_rank_2_and_4(self):
        torch.manual_seed(3)
        self.roundtrip(Wrap(nn.Linear(9, 5)), torch.randn(3, 9), ["linear"])
        self.roundtrip(Wrap(nn.Linear(9, 5)), torch.randn(2, 3, 4, 9), ["linear"])


if __name__ == "__main__":
    unittest.main()
