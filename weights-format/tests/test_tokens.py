"""The token ops' PyTorch semantics (depthc_torch/tokens.py): map_to_tokens / tokens_to_map /
prepend_token against their one-line definitions, and pos_embed_interpolate against DINOv2's
``interpolate_pos_encoding`` (as Depth-Anything-V2's dinov2.py runs it, restated here), stock
``F.interpolate`` in float32 and float64, and the tap rule of the engine's kernel
(src/ops/tokens.rs ``bicubic_taps``) against PyTorch's own weights.

    python3 -m unittest discover -s weights-format/tests -v
"""

import math
import os
import unittest

import numpy as np
import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
import depthc_torch as dt  # noqa: E402
from depthc_torch import tokens as K  # noqa: E402

# (H, W) of the images: the KITTI crop rounded to 14 (25x86), NYU's 266x350 (19x25), the checkpoints'
# own 518x518 (identity), 518x520 (h = w = 37 but H != W: DINOv2 interpolates), sides that are not
# multiples of 14 (41x9), a grid smaller than 37 along both axes (5x3)
SIZES = [(350, 1204), (266, 350), (518, 518), (518, 520), (578, 135), (70, 42)]


def dinov2_interpolate_pos_encoding(pos_embed, x, patch=14, offset=0.1):
    """DINOv2's rule in its own variable names (``w``, ``h`` are the image's dims 2 and 3)."""
    previous_dtype = x.dtype
    npatch = (x.shape[2] // patch) * (x.shape[3] // patch)
    n = pos_embed.shape[1] - 1
    w, h = x.shape[2], x.shape[3]
    if npatch == n and w == h:
        return pos_embed
    pe = pos_embed.float()
    class_pos_embed, patch_pos_embed = pe[:, 0], pe[:, 1:]
    dim = pe.shape[-1]
    w0, h0 = w // patch + offset, h // patch + offset
    sqrt_n = math.sqrt(n)
    sx, sy = float(w0) / sqrt_n, float(h0) / sqrt_n
    patch_pos_embed = F.interpolate(patch_pos_embed.reshape(1, int(sqrt_n), int(sqrt_n), dim).permute(0, 3, 1, 2),
                                    scale_factor=(sx, sy), mode="bicubic", antialias=False)
    assert int(w0) == patch_pos_embed.shape[-2] and int(h0) == patch_pos_embed.shape[-1]
    patch_pos_embed = patch_pos_embed.permute(0, 2, 3, 1).view(1, -1, dim)
    return torch.cat((class_pos_embed.unsqueeze(0), patch_pos_embed), dim=1).to(previous_dtype)


class LayoutTests(unittest.TestCase):
    def test_tokens_round_trip_and_class_token(self):
        x = torch.randn(2, 5, 3, 7)
        t = dt.MapToTokens()(x)
        self.assertTrue(torch.equal(t, x.flatten(2).transpose(1, 2)))
        self.assertTrue(torch.equal(t[1, 2 * 7 + 4], x[1, :, 2, 4]))
        self.assertTrue(torch.equal(dt.TokensToMap()(t, torch.zeros(2, 1, 3, 7)), x))
        cls = torch.randn(1, 1, 5)
        y = dt.PrependToken()(t, cls)
        self.assertEqual(tuple(y.shape), (2, 22, 5))
        self.assertTrue(torch.equal(y[:, 0], cls[0].expand(2, -1)) and torch.equal(y[:, 1:], t))
        with self.assertRaisesRegex(ValueError, "21 tokens for a 3x8 map"):
            dt.TokensToMap()(t, torch.zeros(2, 1, 3, 8))
        with self.assertRaisesRegex(ValueError, r"token \[1, 1, C\]"):
            dt.PrependToken()(t, torch.randn(1, 2, 5))


class PosEmbedTests(unittest.TestCase):
    def setUp(self):
        g = torch.Generator().manual_seed(7)
        self.pe = torch.randn(1, 1 + 37 * 37, 6, generator=g)

    def test_matches_dinov2_in_float32_and_float64(self):
        layer = dt.PosEmbedInterpolate()
        for H, W in SIZES:
            for dtype in (torch.float32, torch.float64):
                x = torch.zeros(1, 3, H, W, dtype=dtype)
                pe = self.pe.to(dtype)
                got, want = layer(pe, x), dinov2_interpolate_pos_encoding(pe, x)
                self.assertEqual(got.dtype, dtype)
                self.assertEqual(tuple(got.shape), (1, 1 + (H // 14) * (W // 14), 6))
                self.assertTrue(torch.equal(got, want), f"{H}x{W} {dtype}")
        x = torch.zeros(1, 3, 518, 518)
        self.assertIs(layer(self.pe, x), self.pe)  # h == w == M on a square image: unchanged
        self.assertFalse(torch.equal(layer(self.pe, torch.zeros(1, 3, 518, 520)), self.pe))

    def test_float32_rule_offset_and_scale_factor(self):
        """The grid is resized in float32 even in a float64 model; the source positions come from
        scale_factor = (h + 0.1)/M, not from the output size."""
        m = 37
        grid64 = self.pe.double()[:, 1:].reshape(1, m, m, 6).permute(0, 3, 1, 2)
        print()
        for H, W in SIZES[:2] + SIZES[4:]:
            h, w = H // 14, W // 14
            x64 = torch.zeros(1, 3, H, W, dtype=torch.float64)
            got = dt.PosEmbedInterpolate()(self.pe.double(), x64)[:, 1:]
            as_f32 = K.pos_embed_interpolate(self.pe, x64.float())[:, 1:].double()
            self.assertTrue(torch.equal(got, as_f32), "float64 input: the float32 result, cast")
            sf = ((h + 0.1) / m, (w + 0.1) / m)
            in_f64 = F.interpolate(grid64, scale_factor=sf, mode="bicubic").permute(0, 2, 3, 1).reshape(1, -1, 6)
            by_size = F.interpolate(grid64, size=(h, w), mode="bicubic").permute(0, 2, 3, 1).reshape(1, -1, 6)
            rel = lambda a, b: ((a - b).norm() / b.norm()).item()  # noqa: E731
            d64, dsize = rel(got, in_f64), rel(by_size, in_f64)
            print(f"  {H}x{W} -> {h}x{w}: rel L2 of the float32 rule vs the same call in float64 {d64:.1e} "
                  f"(max abs {(got - in_f64).abs().max().item():.1e}); size= instead of scale_factor {dsize:.1e}")
            self.assertTrue(1e-8 < d64 < 1e-5, d64)  # float32 rounding (of 1/scale too): visible, small
            self.assertGreater(dsize, 1e-2)          # the offset moves the samples

    def test_offset_zero_that_falls_one_short_is_refused(self):
        # floor(11 * (15 / 11)) = 14 in float64: DINOv2 asserts, the op refuses (as the engine does)
        pe = torch.randn(1, 1 + 11 * 11, 2)
        with self.assertRaisesRegex(ValueError, "gives 14x"):
            dt.PosEmbedInterpolate(14, offset=0.0)(pe, torch.zeros(1, 1, 15 * 14, 15 * 14 + 1))
        with self.assertRaisesRegex(ValueError, "not a square"):
            dt.PosEmbedInterpolate()(torch.randn(1, 1 + 10, 2), torch.zeros(1, 1, 28, 28))

    def test_engine_tap_rule_gives_pytorchs_weights_bit_for_bit(self):
        """src/ops/tokens.rs bicubic_taps in numpy (fma = the exact product plus c, rounded once):
        the weights PyTorch's CPU kernel applies, read back through one-hot inputs. Fails when a
        PyTorch build contracts the formula differently (then the engine is ~1e-6 off, still
        well inside the fixtures' tolerance)."""
        f32 = np.float32

        def fma(a, b, c):
            return f32(np.float64(a) * np.float64(b) + np.float64(c))

        a = f32(-0.75)

        def near(x):
            return f32(f32(fma(a + f32(2), x, -(a + f32(3))) * x) * x + f32(1))

        def far(x):
            return f32(f32(fma(fma(a, x, f32(-5) * a), x, f32(8) * a) * x) - f32(4) * a)

        m = 37
        eye = torch.eye(m, dtype=torch.float32).reshape(m, 1, 1, m)
        for n_out in (86, 25, 19, 9, 41, 5, 3):
            s = (n_out + 0.1) / m
            torch_w = F.interpolate(eye, scale_factor=(1.0, s), mode="bicubic")[:, 0, 0, :].numpy()
            inv = f32(1.0 / s)
            mine = np.zeros_like(torch_w)
            for d in range(n_out):
                x = fma(inv, f32(d) + f32(0.5), f32(-0.5))
                i = min(int(np.floor(x)), m - 1)
                t = f32(min(max(x - f32(i), f32(0)), f32(1)))
                for k, wt in enumerate((far(t + f32(1)), near(t), near(f32(1) - t), far(f32(2) - t))):
                    mine[min(max(i - 1 + k, 0), m - 1), d] += wt
            self.assertTrue(np.array_equal(mine, torch_w), f"37 -> {n_out}: max diff {np.abs(mine - torch_w).max()}")


if __name__ == "__main__":
    unittest.main()
