"""EIR-Net reference checks that need only PyTorch (reference/eirnet.py, reference/losses.py):
the re-aggregation is the written sum, the coordinate grid is exact, the baseline configuration is
NCNN-conf, every configuration exports, and the losses. The engine comparison is tests/integration/eirnet.rs.

    python3 -m unittest discover -s weights-format/tests -v
"""

import os
import tempfile
import unittest

import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
from depthc_models import convert  # noqa: E402
from depthc_torch import export  # noqa: E402
from depthc_torch.interpret import Model  # noqa: E402
from depthc_models import eirnet, nets  # noqa: E402
from depthc_models.losses import depth_loss  # noqa: E402


def explicit_reaggregation(w, c0):
    """ĉ(p) = Σ_{t≠centre} ŵ_t(p)·c0(p + o_t) + ŵ_centre(p)·c0(p), c0 = 0 outside (3×3)."""
    n, _, h, wd = c0.shape
    padded = F.pad(c0, [1, 1, 1, 1])
    out = torch.zeros_like(c0)
    for t in range(9):
        dy, dx = t // 3 - 1, t % 3 - 1
        out += w[:, t:t + 1] * padded[:, :, 1 + dy:1 + dy + h, 1 + dx:1 + dx + wd]
    return out


class ReAggregationTests(unittest.TestCase):
    def test_cspn_step_is_the_weighted_window_sum(self):
        g = torch.Generator().manual_seed(0)
        for mode in ("AS", "AS*", "TC"):
            r = eirnet.ReAggregation(4, mode).double()
            f = torch.randn(2, 4, 7, 5, generator=g, dtype=torch.float64)
            c0 = torch.rand(2, 1, 7, 5, generator=g, dtype=torch.float64)
            w = r.normalize(r.affinity(f))
            # the centre weight is 1 − Σ of the others
            torch.testing.assert_close(w.sum(1), torch.ones(2, 7, 5, dtype=torch.float64))
            if mode == "TC":
                self.assertLessEqual(float((w[:, [0, 1, 2, 3, 5, 6, 7, 8]].abs().sum(1)).max()), 1.0)
            if mode == "AS*":
                raw = r.affinity(f)
                s = raw.abs().sum(1, keepdim=True)
                expect = raw / torch.clamp(s + 1e-4, min=1.0)
                torch.testing.assert_close(torch.cat([w[:, :4], w[:, 5:]], 1), expect)
            torch.testing.assert_close(r(f, c0), F.relu(explicit_reaggregation(w, c0)))


class FoldingTests(unittest.TestCase):
    def test_grid_is_the_normalised_coordinates(self):
        fold = eirnet.PointFolding().double()
        for h, w in ((5, 7), (1, 4), (2, 2)):
            like = torch.rand(3, 2, h, w, dtype=torch.float64)
            grid = F.interpolate(fold.corners + like.mean((2, 3), keepdim=True) * 0.0, size=like.shape[2:],
                                 mode="bilinear", align_corners=True)
            xs = torch.linspace(-1, 1, w, dtype=torch.float64) if w > 1 else -torch.ones(1, dtype=torch.float64)
            ys = torch.linspace(-1, 1, h, dtype=torch.float64) if h > 1 else -torch.ones(1, dtype=torch.float64)
            self.assertEqual(tuple(grid.shape), (3, 2, h, w))
            torch.testing.assert_close(grid[:, 0], xs.view(1, 1, w).expand(3, h, w))
            torch.testing.assert_close(grid[:, 1], ys.view(1, h, 1).expand(3, h, w))

    def test_points_are_fixed_by_the_seed(self):
        a, b = eirnet.PointFolding(3), eirnet.PointFolding(3)
        self.assertTrue(torch.equal(a.points, b.points))
        self.assertEqual(tuple(a.points.shape), (1, eirnet.N_POINTS, 1, 1))


class NetworkTests(unittest.TestCase):
    def test_baseline_is_ncnn_conf(self):
        state = convert.random_state_dict("ncnn_conf", 5, seed=4)
        ref = nets.from_state_dict(state, "ncnn_conf")
        net = eirnet.build("baseline", width=5).double().eval()
        self.assertEqual(len(eirnet.init_from_ncnn_conf(net, state)), len(state))
        x = convert._example_depth(16, 24).double()
        a, b = ref(x), net(x)
        for k in ("depth", "confidence", "input_confidence"):
            torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)

    def test_every_configuration_exports_and_interprets(self):
        x = convert._example_depth(16, 24)
        for name in eirnet.CONFIGS:
            net = eirnet.random_init(eirnet.build(name, width=4), seed=1).eval()
            with tempfile.TemporaryDirectory() as d:
                path = os.path.join(d, "m.safetensors")
                export(net, {"sparse_depth": x}, path, spatial_multiple=8)
                out = Model.load(path)({"sparse_depth": x.double()})
            ref = net.double()(x.double())
            for k in ("depth", "confidence"):
                e = float((out[k] - ref[k]).norm() / ref[k].norm())
                self.assertLess(e, 1e-6, (name, k, e))

    def test_variants_differ(self):
        # each axis changes the depth: the re-aggregation, DPF and folding are not no-ops
        x = convert._example_depth(16, 24).double()
        outs = {n: eirnet.random_init(eirnet.build(n, width=4), seed=1).double().eval()(x)["depth"]
                for n in eirnet.CONFIGS}
        names = list(outs)
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                self.assertGreater(float((outs[a] - outs[b]).abs().max()), 1e-6, (a, b))


class LossTests(unittest.TestCase):
    def test_masked_l1_l2(self):
        pred = torch.tensor([[1.0, 2.0], [3.0, 4.0]])
        gt = torch.tensor([[0.0, 3.0], [1.0, 0.0]])
        self.assertAlmostEqual(float(depth_loss(pred, gt, "l1")), (1.0 + 2.0) / 2)
        self.assertAlmostEqual(float(depth_loss(pred, gt, "l2")), (1.0 + 4.0) / 2)
        self.assertEqual(float(depth_loss(pred, torch.zeros(2, 2), "l1")), 0.0)
        with self.assertRaises(ValueError):
            depth_loss(pred, gt, "huber")


if __name__ == "__main__":
    unittest.main()
