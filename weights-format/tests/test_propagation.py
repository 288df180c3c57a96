"""``cspn`` with ``guidance_scale`` (depthc_torch/propagation.py, layers.CSPN) and the two forms of the
CSPN++ refinement (reference/refine.py): half-resolution maps read at (y/s, x/s) are the same as
nearest-upsampling them first. The engine side is src/ops/propagation.rs and tests/integration/propagation.rs.

    python3 -m unittest discover -s weights-format/tests -v
"""

import collections
import json
import os
import tempfile
import unittest

import torch
import torch.nn.functional as F
from safetensors import safe_open

HERE = os.path.dirname(os.path.abspath(__file__))
from depthc_models.files import propagation as ex  # noqa: E402
from depthc_torch import CSPN  # noqa: E402
from depthc_torch import propagation as P  # noqa: E402
from depthc_torch.interpret import Model  # noqa: E402


def rel(a, b):
    return ((a.double() - b.double()).norm() / b.double().norm()).item()


def half_maps(g, n, kernels, h, w, dtype=torch.float64):
    """Guidance (normalised), softmax logits, mask, sparse at h×w."""
    guides = [P.affinity_normalize(torch.randn(n, k * k - 1, h, w, generator=g, dtype=dtype), kernel=k)
              for k in kernels]
    blend = torch.randn(n, len(kernels), h, w, generator=g, dtype=dtype)
    mask = torch.rand(n, 1, h, w, generator=g, dtype=dtype) * (torch.rand(n, 1, h, w, generator=g) < 0.3)
    sparse = (torch.rand(n, 1, h, w, generator=g, dtype=dtype) * 79 + 1) * (mask > 0)
    return guides, blend, mask, sparse


class GuidanceScaleTests(unittest.TestCase):
    def test_half_resolution_maps_equal_nearest_upsampled_maps(self):
        g = torch.Generator().manual_seed(0)
        # even sizes: exactly F.interpolate(nearest, ×2); odd sizes: the same, cropped to H×W
        for kernels, dil, s, (h, w) in [((3, 5, 7), 2, 2, (10, 16)), ((3,), 1, 2, (9, 13)), ((3, 5), 1, 3, (8, 11))]:
            n = 2
            hg, wg = -(-h // s), -(-w // s)
            x = torch.rand(n, 1, h, w, generator=g, dtype=torch.float64) * 79 + 1
            guides, blend, mask, sparse = half_maps(g, n, kernels, hg, wg)
            if len(kernels) == 1:
                blend = None
            up = lambda t: None if t is None else F.interpolate(t, scale_factor=s, mode="nearest")[:, :, :h, :w]  # noqa: E731
            want = CSPN(kernels, 4, dil)(x, [up(t) for t in guides], up(blend), up(mask), up(sparse))
            got = CSPN(kernels, 4, dil, guidance_scale=s)(x, guides, blend, mask, sparse)
            self.assertEqual(got.shape, x.shape)
            self.assertLess(rel(got, want), 1e-14, (kernels, s, h, w))

    def test_wrong_sizes_and_scales_are_refused(self):
        x = torch.rand(1, 1, 6, 8)
        g3 = P.affinity_normalize(torch.randn(1, 8, 6, 8), kernel=3)
        with self.assertRaisesRegex(ValueError, "guidance_scale 2.*3x4"):
            CSPN((3,), 1, guidance_scale=2)(x, [g3])
        for bad in (0, -1, 1.5):
            with self.assertRaisesRegex(ValueError, "guidance_scale"):
                CSPN((3,), 1, guidance_scale=bad)


class CSPNPPFormsTests(unittest.TestCase):
    def test_half_resolution_form_matches_upsampled_form(self):
        st = ex.cspnpp_state(4, 7)
        inputs = ex.example_inputs(4, n=2, h=22, w=30, seed=3)
        with torch.no_grad():
            for dtype, tol in ((torch.float64, 1e-13), (torch.float32, 1e-6)):
                args = {k: v.to(dtype) for k, v in inputs.items()}
                old = ex.cspnpp_module(st, 4, guidance_scale=1).to(dtype)(**args)
                new = ex.cspnpp_module(st, 4, guidance_scale=2).to(dtype)(**args)
                self.assertLessEqual(rel(new, old), tol, dtype)

    def test_export_forms(self):
        st = ex.cspnpp_state(4, 2)
        with tempfile.TemporaryDirectory() as d:
            for scale, upsamples in ((1, 6), (2, 0)):
                path = os.path.join(d, f"cspnpp{scale}.safetensors")
                ex.export_cspnpp(st, 4, path, guidance_scale=scale)
                with safe_open(path, "np") as f:
                    nodes = json.loads(f.metadata()["depthc.graph"])["nodes"]
                ops = collections.Counter(n["op"] for n in nodes)
                self.assertEqual(ops["upsample_nearest"], upsamples)
                cspn = [n for n in nodes if n["op"] == "cspn"]
                # the default (1) is left out of the file
                self.assertEqual([n.get("attrs", {}).get("guidance_scale") for n in cspn],
                                 [None if scale == 1 else 2, None])
                # the file at another size, through the float64 interpreter, is the module
                x = ex.example_inputs(4, n=1, h=14, w=20, seed=5)
                got = Model.load(path)(x)["depth"]
                with torch.no_grad():
                    want = ex.cspnpp_module(st, 4, guidance_scale=scale).double()(
                        **{k: v.double() for k, v in x.items()})
                self.assertLess(rel(got, want), 1e-12, scale)


if __name__ == "__main__":
    unittest.main()
