"""The geometric-encoding layers (``GeometryXYZ``, ``NewNormalMap``) against independent references:
PENet's coordinate maps built the long way (a ramp, then repeated ``F.avg_pool2d``), and the normal map
in numpy (``np.pad(mode="reflect")`` + explicit Sobel sums); export as one node each.

    python3 -m unittest discover -s weights-format/tests -v
"""

import os
import tempfile
import unittest

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
import depthc_torch as dt  # noqa: E402
from depthc_torch import export  # noqa: E402
from depthc_torch.geometry import pooled_coords  # noqa: E402
from depthc_torch.interpret import Model  # noqa: E402


def penet_coords(height, width):
    """PENet's AddCoordsNp at full resolution: channel 0 = u (along the columns), 1 = v (rows)."""
    u = torch.arange(width, dtype=torch.float64) / (width - 1) * 2 - 1
    v = torch.arange(height, dtype=torch.float64) / (height - 1) * 2 - 1
    return (u.view(1, 1, 1, width).expand(1, 1, height, width),
            v.view(1, 1, height, 1).expand(1, 1, height, width))


def penet_xyz(z, k, scale, frame):
    """PENet's GeometryFeature at a scale, with the pooled coordinate maps (the reference)."""
    n, _, h, w = z.shape
    unorm, vnorm = penet_coords(h * scale, w * scale)
    s = scale
    while s > 1:
        unorm, vnorm = F.avg_pool2d(unorm, 2), F.avg_pool2d(vnorm, 2)
        s //= 2
    hh, ww = frame[0] / scale, frame[1] / scale
    fx, fy, cx, cy = (k[:, i].view(n, 1, 1, 1) for i in range(4))
    x = z * (0.5 * hh * (vnorm + 1) - cy) / fy
    y = z * (0.5 * ww * (unorm + 1) - cx) / fx
    return torch.cat((x, y, z), 1)


def numpy_new_normals(depth):
    """The normal map in numpy: reflect-101 padding, Sobel / 8 by explicit sums."""
    out = np.zeros((depth.shape[0], 3) + depth.shape[2:])
    for b, d in enumerate(depth[:, 0].astype(np.float64)):
        m = d.max()
        g = d / m if m > 0 else np.zeros_like(d)
        p = np.pad(g, 1, mode="reflect")
        gx = ((p[:-2, 2:] + 2 * p[1:-1, 2:] + p[2:, 2:]) - (p[:-2, :-2] + 2 * p[1:-1, :-2] + p[2:, :-2])) / 8
        gy = ((p[2:, :-2] + 2 * p[2:, 1:-1] + p[2:, 2:]) - (p[:-2, :-2] + 2 * p[:-2, 1:-1] + p[:-2, 2:])) / 8
        length = np.sqrt(gx ** 2 + gy ** 2 + 1)
        valid = d > 0
        out[b] = np.stack((-gx / length, -gy / length, d)) * valid
    return out


class GeometryXYZTests(unittest.TestCase):
    def test_closed_form_is_repeated_avg_pool_of_the_ramp(self):
        for height, width in ((352, 1216), (64, 96), (32, 32)):
            unorm, vnorm = penet_coords(height, width)
            for scale in (1, 2, 4, 8, 16, 32):
                u, v = unorm, vnorm
                for _ in range(scale.bit_length() - 1):
                    u, v = F.avg_pool2d(u, 2), F.avg_pool2d(v, 2)
                torch.testing.assert_close(pooled_coords(width, scale), u[0, 0, 0], rtol=0, atol=1e-14)
                torch.testing.assert_close(pooled_coords(height, scale), v[0, 0, :, 0], rtol=0, atol=1e-14)

    def test_layer_is_penets_geometry_feature(self):
        g = torch.Generator().manual_seed(3)
        k = torch.tensor([[721.5377, 721.5377, 596.5593, 149.854], [518.9, 519.5, 325.6, 253.7]],
                         dtype=torch.float64)
        for scale in (1, 2, 4, 8, 16, 32):
            h, w = 352 // scale, 1216 // scale
            z = torch.rand(2, 1, h, w, generator=g, dtype=torch.float64) * 80
            z[z < 30] = 0
            got = dt.GeometryXYZ(scale, frame=(352, 1216))(z, k)
            torch.testing.assert_close(got, penet_xyz(z, k, scale, (352, 1216)), rtol=1e-12, atol=1e-10)
            # Default frame: the actual full-resolution size.
            got = dt.GeometryXYZ(scale)(z[:, :, :h - 1], k)
            want = penet_xyz(z[:, :, :h - 1], k, scale, ((h - 1) * scale, w * scale))
            torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-10)

    def test_refusals(self):
        for bad in (0, 3, 6, 2.0):
            with self.assertRaisesRegex(ValueError, "power of two"):
                dt.GeometryXYZ(bad)
        with self.assertRaisesRegex(ValueError, "frame"):
            dt.GeometryXYZ(2, frame=(352,))
        with self.assertRaisesRegex(ValueError, "intrinsics"):
            dt.GeometryXYZ()(torch.rand(2, 1, 4, 4), torch.rand(2, 3))
        with self.assertRaisesRegex(ValueError, "z must be"):
            dt.GeometryXYZ()(torch.rand(2, 2, 4, 4), torch.rand(2, 4))

    def test_gradients_flow(self):
        z = (torch.rand(1, 1, 6, 8, dtype=torch.float64) * 10).requires_grad_()
        k = torch.tensor([[500.0, 510.0, 4.0, 3.0]], dtype=torch.float64, requires_grad=True)
        dt.GeometryXYZ(2, frame=(12, 16))(z, k).sum().backward()
        self.assertTrue(torch.isfinite(z.grad).all() and torch.isfinite(k.grad).all())
        self.assertGreater(k.grad.abs().sum().item(), 0)


class NewNormalMapTests(unittest.TestCase):
    def test_matches_numpy(self):
        rng = np.random.default_rng(5)
        for shape in ((2, 1, 9, 13), (1, 1, 2, 3), (1, 1, 40, 33)):
            d = rng.uniform(0.5, 80, shape)
            d[rng.random(shape) < 0.6] = 0
            d[-1, 0, 0, 0] = -2.0  # negative: no measurement
            got = dt.NewNormalMap()(torch.from_numpy(d)).numpy()
            np.testing.assert_allclose(got, numpy_new_normals(d), rtol=0, atol=1e-12)

    def test_empty_image_and_gradients(self):
        d = torch.zeros(1, 1, 5, 6, dtype=torch.float64, requires_grad=True)
        out = dt.NewNormalMap()(d)
        self.assertEqual(out.abs().sum().item(), 0)
        out.sum().backward()
        self.assertTrue(torch.isfinite(d.grad).all())
        d = (torch.rand(1, 1, 5, 6, dtype=torch.float64) * 9 + 1).requires_grad_()
        dt.NewNormalMap()(d)[:, 0].sum().backward()
        self.assertTrue(torch.isfinite(d.grad).all() and d.grad.abs().sum().item() > 0)


class WithGeometry(nn.Module):
    def __init__(self):
        super().__init__()
        self.geo = dt.GeometryXYZ(2, frame=(352, 1216))
        self.normals = dt.NewNormalMap()

    def forward(self, sparse_depth, intrinsics):
        half = F.avg_pool2d(sparse_depth, 2)
        return {"xyz": self.geo(half, intrinsics), "normal_map": self.normals(sparse_depth)}


class ExportTests(unittest.TestCase):
    def test_one_node_each_and_the_interpreter_agrees(self):
        m = WithGeometry()
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "g.safetensors")
            doc = export(m, {"sparse_depth": torch.rand(2, 1, 12, 18) * 50, "intrinsics": torch.rand(2, 4) * 300 + 100},
                         path)
            ops = [n["op"] for n in doc["nodes"]]
            self.assertEqual(ops.count("geometry_xyz"), 1)
            self.assertEqual(ops.count("new_normals"), 1)
            geo = next(n for n in doc["nodes"] if n["op"] == "geometry_xyz")
            self.assertEqual(geo["attrs"], {"scale": 2, "frame": [352, 1216]})
            self.assertEqual(len(next(n for n in doc["nodes"] if n["op"] == "new_normals")["outputs"]), 2)
            x = torch.rand(1, 1, 10, 14) * 50
            k = torch.rand(1, 4) * 300 + 100
            got = Model.load(path)({"sparse_depth": x, "intrinsics": k})
        want = m(x.double(), k.double())
        for name in want:
            torch.testing.assert_close(got[name], want[name], rtol=1e-12, atol=1e-12)


if __name__ == "__main__":
    unittest.main()
