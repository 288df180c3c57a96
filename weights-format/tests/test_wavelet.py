"""The wavelet ops' PyTorch semantics (``dwt2`` / ``idwt2``, the high-frequency map) against
PyWavelets (``pywt.wavedec2`` / ``waverec2``, the independent implementation): Haar and bior3.3,
modes symmetric, periodization and zero, levels 1–3, odd and even sizes, batch 2. Also perfect
reconstruction (``waverec2 ∘ wavedec2`` is the input, cropped) and the exported layers.

    python3 -m unittest discover -s weights-format/tests -v
"""

import os
import unittest
import warnings

import numpy as np
import pywt
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
from depthc_torch import Dwt2, Idwt2, semantics as S  # noqa: E402

SHAPES = [(2, 1, 13, 17), (2, 3, 16, 10), (2, 1, 9, 24), (2, 2, 5, 3)]
TOL = 1e-5  # × the input's range


def pywt_coeffs(x, wavelet, mode, level):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # level above dwt_max_level for the small shapes: still defined
        return pywt.wavedec2(x, wavelet, mode=mode, level=level)


def pywt_waverec2(coeffs, wavelet, mode):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pywt.waverec2(coeffs, wavelet, mode=mode)


class WaveletTests(unittest.TestCase):
    def test_filters_are_pywavelets_filter_banks(self):
        for name in S.WAVELETS:
            w = pywt.Wavelet(name)
            for got, exp in zip(S.wavelet_filters(name), (w.dec_lo, w.dec_hi, w.rec_lo, w.rec_hi)):
                np.testing.assert_allclose(got, exp, atol=1e-15)

    def test_wavedec2_waverec2_and_high_frequency_match_pywavelets(self):
        rng = np.random.default_rng(11)
        cases = 0
        for wavelet in S.WAVELETS:
            for mode in S.WAVELET_MODES:
                for shape in SHAPES:
                    x = rng.uniform(-3, 5, shape)
                    tol = TOL * (x.max() - x.min())
                    for level in (1, 2, 3):
                        with self.subTest(wavelet=wavelet, mode=mode, shape=shape, level=level):
                            ref = pywt_coeffs(x, wavelet, mode, level)
                            got = S.wavedec2(torch.from_numpy(x), level, wavelet, mode)
                            self.assertEqual(len(got), len(ref))
                            self.assertEqual(got[0].shape, ref[0].shape)
                            err = np.abs(got[0].numpy() - ref[0]).max()
                            for g, r in zip(got[1:], ref[1:]):
                                for gb, rb in zip(g, r):
                                    self.assertEqual(gb.shape, rb.shape)
                                    err = max(err, np.abs(gb.numpy() - rb).max())
                            self.assertLessEqual(err, tol)
                            rec = S.waverec2(got, wavelet, mode).numpy()
                            self.assertLessEqual(np.abs(rec - pywt_waverec2(ref, wavelet, mode)).max(), tol)
                            # perfect reconstruction, cropped to the input (waverec2 is one larger for odd sizes)
                            self.assertLessEqual(np.abs(rec[..., : shape[2], : shape[3]] - x).max(), tol)
                            ref[0] = np.zeros_like(ref[0])
                            hf_ref = pywt_waverec2(ref, wavelet, mode)[..., : shape[2], : shape[3]]
                            hf = S.high_frequency(torch.from_numpy(x), level, wavelet, mode).numpy()
                            self.assertEqual(hf.shape, x.shape)
                            self.assertLessEqual(np.abs(hf - hf_ref).max(), tol)
                            cases += 1
        self.assertEqual(cases, 2 * 3 * len(SHAPES) * 3)

    def test_alwt_matches_a_per_block_pywavelets_loop(self):
        # The ALWT definition (semantics.py) written again as plain loops over blocks with pywt.
        rng = np.random.default_rng(5)
        for wavelet, mode, block, overlap, shape in [("bior3.3", "symmetric", 14, 2, (2, 33, 45)),
                                                     ("haar", "zero", 8, 3, (1, 20, 17))]:
            n, h, w = shape
            # quadrants: a steep ramp (σ² high, G low), strong noise (both high), weak noise (both low)
            ramp = np.linspace(0, 30, w)[None, None, :].repeat(h, 1).repeat(n, 0)
            x = rng.uniform(0, 0.1, shape)
            x[:, : h // 2, : w // 2] += ramp[:, : h // 2, : w // 2]
            x[:, h // 2:, w // 2:] += rng.uniform(0, 8, (n, h - h // 2, w - w // 2))
            p = block + 2 * overlap
            by, bx = -(-h // block), -(-w // block)
            patches, stats = [], []
            for k in range(n):
                for i in range(by):
                    for j in range(bx):
                        rows = np.clip(np.arange(p) + i * block - overlap, 0, h - 1)
                        cols = np.clip(np.arange(p) + j * block - overlap, 0, w - 1)
                        pt = x[k][np.ix_(rows, cols)]
                        gx, gy = pt[:-1, 1:] - pt[:-1, :-1], pt[1:, :-1] - pt[:-1, :-1]
                        patches.append((k, i, j, pt))
                        stats.append((pt.var(), np.sqrt(gx ** 2 + gy ** 2).mean()))
            tv, tg = np.mean([s[0] for s in stats]), np.mean([s[1] for s in stats])
            acc = np.zeros((n, by * block + 2 * overlap, bx * block + 2 * overlap))
            cnt = np.zeros_like(acc)
            levels = set()
            for (k, i, j, pt), (v, g) in zip(patches, stats):
                level = 1 + int(v > tv) + int(g > tg)
                levels.add(level)
                c = pywt_coeffs(pt, wavelet, mode, level)
                c[0] = np.zeros_like(c[0])
                acc[k, i * block:i * block + p, j * block:j * block + p] += pywt_waverec2(c, wavelet, mode)[:p, :p]
                cnt[k, i * block:i * block + p, j * block:j * block + p] += 1
            ref = (acc / np.maximum(cnt, 1))[:, overlap:overlap + h, overlap:overlap + w]
            got = S.alwt(torch.from_numpy(x)[:, None], wavelet, mode, block, overlap)[:, 0].numpy()
            self.assertEqual(levels, {1, 2, 3})
            self.assertLessEqual(np.abs(got - ref).max(), TOL * (x.max() - x.min()))

    def test_layers_run_the_semantics_and_refuse_unknown_names(self):
        x = torch.rand(2, 1, 11, 14, dtype=torch.float64)
        ca, ch, cv, cd = Dwt2("bior3.3", "zero")(x)
        y = Idwt2("bior3.3", "zero")(ch, cv, cd, ca)
        self.assertLess((y[..., :11, :14] - x).abs().max().item(), 1e-12)
        with self.assertRaisesRegex(ValueError, "wavelet"):
            Dwt2("db2")
        with self.assertRaisesRegex(ValueError, "mode"):
            Idwt2("haar", "reflect")


if __name__ == "__main__":
    unittest.main()
