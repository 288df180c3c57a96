"""The colour and structure ops' PyTorch semantics against independent implementations:
``hsv_to_rgb`` against Python's ``colorsys``, ``ssim_structure`` against scikit-image's SSIM
internals (``scipy.ndimage.gaussian_filter`` moments, σ = 1.5, truncate 3.5 → 11 taps, "reflect"
borders) and against scikit-image's full SSIM map (``structural_similarity(..., full=True)``), which
is luminance × contrast × structure when C3 = C2 / 2.

    python3 -m unittest discover -s weights-format/tests -v
"""

import colorsys
import os
import unittest

import numpy as np
import torch
from scipy.ndimage import gaussian_filter
from skimage.metrics import structural_similarity

HERE = os.path.dirname(os.path.abspath(__file__))
from depthc_torch import semantics as S  # noqa: E402

C1, C2 = 0.01 ** 2, 0.03 ** 2


def moments(x, y):
    f = lambda t: gaussian_filter(t, sigma=1.5, truncate=3.5, mode="reflect")  # noqa: E731
    ux, uy = f(x), f(y)
    vx, vy = f(x * x) - ux * ux, f(y * y) - uy * uy
    return ux, uy, np.maximum(vx, 0), np.maximum(vy, 0), f(x * y) - ux * uy


class SsimStructureTests(unittest.TestCase):
    def test_matches_scikit_image_internals_and_its_ssim_map(self):
        rng = np.random.default_rng(7)
        for shape in [(2, 3, 13, 17), (1, 1, 3, 4), (1, 2, 40, 9)]:
            x = rng.uniform(0, 1, shape)
            y = np.clip(x + rng.normal(0, 0.2, shape), 0, 1)
            s = S.ssim_structure(torch.from_numpy(x), torch.from_numpy(y)).numpy()
            for n in range(shape[0]):
                for c in range(shape[1]):
                    a, b = x[n, c], y[n, c]
                    ux, uy, vx, vy, cxy = moments(a, b)
                    want = (cxy + C2 / 2) / (np.sqrt(vx) * np.sqrt(vy) + C2 / 2)
                    self.assertLess(np.abs(s[n, c] - want).max(), 1e-10, shape)
                    if min(a.shape) < 11:
                        continue  # structural_similarity refuses images smaller than its 11-tap window
                    _, full = structural_similarity(a, b, data_range=1.0, gaussian_weights=True, sigma=1.5,
                                                    use_sample_covariance=False, full=True)
                    lum = (2 * ux * uy + C1) / (ux * ux + uy * uy + C1)
                    con = (2 * np.sqrt(vx) * np.sqrt(vy) + C2) / (vx + vy + C2)
                    self.assertLess(np.abs(lum * con * s[n, c] - full).max(), 1e-9, shape)


class HsvTests(unittest.TestCase):
    def test_matches_colorsys(self):
        rng = np.random.default_rng(3)
        hsv = rng.uniform(0, 1, (2, 3, 5, 7))
        hsv[0, :, 0, :6] = [[0, 1 / 6, 0.5, 2 / 3, 5 / 6, 1.0], [1, 1, 1, 1, 1, 0], [1, 0.5, 1, 0.2, 1, 1]]
        got = S.hsv_to_rgb(torch.from_numpy(hsv)).numpy()
        for n in range(2):
            for i in range(5):
                for j in range(7):
                    want = colorsys.hsv_to_rgb(*hsv[n, :, i, j])
                    self.assertLess(np.abs(got[n, :, i, j] - want).max(), 1e-12)


if __name__ == "__main__":
    unittest.main()
