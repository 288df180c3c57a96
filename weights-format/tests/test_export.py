"""Exporter tests that need only PyTorch: refusals name the module path, the op and the source line;
the op table, the lowerings and the layers cover each other; exported graphs evaluate like the module.

    python3 -m unittest discover -s weights-format/tests -v

(``cargo test --test integration exporter::`` runs this, the registry comparison and the engine property test.)
"""

import inspect
import os
import sys
import tempfile
import unittest

import torch
import torch.nn as nn
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
import depthc_torch as dt  # noqa: E402
from depthc_torch import ExportError, export  # noqa: E402
from depthc_torch.interpret import Model  # noqa: E402
from depthc_torch.lowering import emitted_ops  # noqa: E402
from depthc_torch.optable import OPS  # noqa: E402

THIS = os.path.basename(__file__)


def line_of(marker):
    """The line number in this file of the line containing ``marker``."""
    for i, line in enumerate(inspect.getsource(sys.modules[__name__]).splitlines(), 1):
        if marker in line and "line_of(" not in line:
            return i
    raise AssertionError(marker)


def example(c=1, n=1, h=12, w=17):
    return {"x": torch.rand(n, c, h, w)}


class Up(nn.Module):
    def __init__(self, shuffle=False):
        super().__init__()
        self.conv = nn.PixelShuffle(2) if shuffle else nn.Conv2d(4, 4, 3, padding=1)

    def forward(self, x):
        return self.conv(x)  # MARK-up


class Decoder(nn.Module):
    def __init__(self):
        super().__init__()
        self.up3 = Up(shuffle=True)

    def forward(self, x):
        return self.up3(x)


class WithDecoder(nn.Module):
    def __init__(self):
        super().__init__()
        self.stem = nn.Conv2d(1, 4, 3, padding=1)
        self.decoder = Decoder()

    def forward(self, x):
        return self.decoder(self.stem(x))


class CumsumNet(nn.Module):
    def __init__(self):
        super().__init__()
        self.head = nn.Conv2d(1, 1, 1)

    def forward(self, x):
        return self.head(torch.cumsum(x, 2))  # MARK-cumsum


class ArgmaxHead(nn.Module):
    def forward(self, x):
        return x + torch.argmax(x, 1, keepdim=True)  # MARK-argmax


class ArgmaxNet(nn.Module):
    def __init__(self):
        super().__init__()
        self.head = ArgmaxHead()

    def forward(self, x):
        return self.head(x)


class Gate(nn.Module):
    def forward(self, x):
        if x.mean() > 0:  # MARK-branch
            return x * 2
        return x


class HalfNet(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv = nn.Conv2d(1, 1, 1)

    def forward(self, x):
        return self.conv(x).half()  # MARK-half


class BranchNet(nn.Module):
    def __init__(self):
        super().__init__()
        self.gate = Gate()

    def forward(self, x):
        return self.gate(x)


class LoopNet(nn.Module):
    def forward(self, x):
        out = 0
        for row in x:  # MARK-loop
            out = out + row
        return out


class Plain(nn.Module):
    def __init__(self):
        super().__init__()
        self.conv = nn.Conv2d(1, 3, 3, padding=1)

    def forward(self, x):
        return torch.relu(self.conv(x))


class BakedGridNet(nn.Module):
    def __init__(self):
        super().__init__()
        self.corners = nn.Parameter(torch.zeros(1, 1, 2, 2), requires_grad=False)

    def forward(self, x):
        grid = F.interpolate(self.corners, size=x.shape[2:], mode="bilinear", align_corners=True)  # MARK-baked
        return x + grid


class DeconvSized(nn.Module):
    def __init__(self):
        super().__init__()
        self.up = nn.ConvTranspose2d(1, 2, 3, stride=2, padding=1)

    def forward(self, x):
        return self.up(x, output_size=[23, 33])  # MARK-output-size


class DeconvReflect(nn.Module):
    def __init__(self):
        super().__init__()
        self.up = nn.ConvTranspose2d(1, 2, 3, padding=1)
        self.up.padding_mode = "reflect"  # the constructor refuses it; a loaded state may carry it

    def forward(self, x):
        return self.up(x)


class ErrorTests(unittest.TestCase):
    def export_error(self, module, inputs=None):
        with tempfile.TemporaryDirectory() as d:
            with self.assertRaises(ExportError) as cm:
                export(module, inputs or example(), os.path.join(d, "m.safetensors"))
        return str(cm.exception)

    def test_unsupported_layer_names_module_path_and_layer(self):
        msg = self.export_error(WithDecoder())
        self.assertTrue(msg.startswith("decoder.up3.conv: PixelShuffle"), msg)
        self.assertIn(f"{THIS}:{line_of('MARK-up')}", msg)

    def test_unsupported_function_names_path_op_and_line(self):
        msg = self.export_error(CumsumNet())
        self.assertIn("torch.cumsum", msg)
        self.assertIn(f"{THIS}:{line_of('MARK-cumsum')}", msg)
        self.assertIn("<root>", msg)

    def test_non_f32_tensor_is_refused_with_the_op(self):
        msg = self.export_error(ArgmaxNet())
        self.assertTrue(msg.startswith("head: torch.argmax"), msg)
        self.assertIn("int64", msg)
        self.assertIn(f"{THIS}:{line_of('MARK-argmax')}", msg)
        msg = self.export_error(HalfNet())
        self.assertTrue(msg.startswith("<root>: Tensor.half"), msg)
        self.assertIn("float16", msg)
        self.assertIn(f"{THIS}:{line_of('MARK-half')}", msg)

    def test_f64_parameters_are_refused(self):
        msg = self.export_error(Plain().double(), {"x": torch.rand(1, 1, 8, 9, dtype=torch.float64)})
        self.assertIn("float64", msg)
        msg = self.export_error(Plain().double())
        self.assertIn("conv.weight", msg)
        self.assertIn("float64", msg)

    def test_f64_example_input_is_refused(self):
        msg = self.export_error(Plain(), {"x": torch.rand(1, 1, 8, 9, dtype=torch.float64)})
        self.assertIn("'x'", msg)
        self.assertIn("float64", msg)

    def test_data_dependent_control_flow_names_module_and_line(self):
        msg = self.export_error(BranchNet())
        self.assertTrue(msg.startswith("gate: cannot export data-dependent control flow"), msg)
        self.assertIn("control flow", msg)
        self.assertIn(f"{THIS}:{line_of('MARK-branch')}", msg)

    def test_iteration_over_a_tensor_names_the_line(self):
        msg = self.export_error(LoopNet())
        self.assertIn(f"{THIS}:{line_of('MARK-loop')}", msg)

    def test_constant_resampled_to_a_graph_size_is_refused(self):
        msg = self.export_error(BakedGridNet())
        self.assertIn("size of a graph tensor", msg)
        self.assertIn(f"{THIS}:{line_of('MARK-baked')}", msg)

    def test_conv_transpose_output_size_and_padding_mode_are_refused(self):
        msg = self.export_error(DeconvSized())
        self.assertTrue(msg.startswith("up: ConvTranspose2d"), msg)
        self.assertIn("output_size", msg)
        self.assertIn(f"{THIS}:{line_of('MARK-output-size')}", msg)
        # PyTorch's own forward refuses it too, before the lowering's check is reached.
        msg = self.export_error(DeconvReflect())
        self.assertIn("zeros", msg)

    def test_wrong_example_names(self):
        msg = self.export_error(Plain(), {"sparse_depth": torch.rand(1, 1, 8, 9)})
        self.assertIn("missing ['x']", msg)


class CoverageTests(unittest.TestCase):
    def test_every_op_is_reachable_from_pytorch(self):
        self.assertEqual(sorted(set(OPS) - emitted_ops()), [], "ops no lowering or layer emits")
        self.assertEqual(sorted(emitted_ops() - set(OPS)), [], "lowerings emit ops the table lacks")

    def test_every_layer_names_a_table_op(self):
        for layer in [getattr(dt, n) for n in dt.__all__ if isinstance(getattr(dt, n), type)]:
            if issubclass(layer, dt.DepthcLayer) and layer is not dt.DepthcLayer:
                self.assertIn(layer.op, OPS, layer.__name__)


class StandardLayers(nn.Module):
    """One of most standard layers, for a round trip through the interpreter."""

    def __init__(self):
        super().__init__()
        self.c1 = nn.Conv2d(3, 5, 3, padding=1, padding_mode="reflect")
        self.bn = nn.BatchNorm2d(5)
        self.c2 = nn.Conv2d(5, 5, 3, padding=2, dilation=2, groups=5, bias=False)
        self.c3 = nn.Conv2d(5, 7, 4, padding="same")
        self.pool = nn.AvgPool2d(2, ceil_mode=True, count_include_pad=False)
        self.drop = nn.Dropout(0.3)

    def forward(self, x):
        y = F.leaky_relu(self.bn(self.c1(x)), 0.2)
        y = F.elu(self.c2(y)) + torch.tanh(y)
        y = self.drop(F.gelu(self.c3(y)))
        z = F.interpolate(self.pool(y), size=y.shape[2:], mode="bilinear", align_corners=False)
        z = z * F.adaptive_avg_pool2d(y, 1) + torch.clamp(y, -0.5, 0.5)
        a, b = torch.split(z, [3, 4], 1)
        return {"depth": torch.softmax(a, 1)[:, 0:1] - a.mean(1, keepdim=True), "rest": b * 0.5 - 1.0 / (b.abs() + 1)}


class Decoder2(nn.Module):
    """PENet/ENet's decoder layers: ConvTranspose2d k5 s2 p2 output_padding 1 (no bias) + BN + ReLU, the
    k3 s1 p1 one, and the functional form with groups and dilation."""

    def __init__(self):
        super().__init__()
        self.up = nn.ConvTranspose2d(3, 6, 5, stride=2, padding=2, output_padding=1, bias=False)
        self.bn = nn.BatchNorm2d(6)
        self.same = nn.ConvTranspose2d(6, 5, 3, stride=1, padding=1)
        self.w = nn.Parameter(torch.randn(5, 2, 3, 3) * 0.3)

    def forward(self, x):
        y = self.same(F.relu(self.bn(self.up(x))))
        return F.conv_transpose2d(y, self.w, None, stride=2, padding=1, output_padding=1, groups=5, dilation=2)


class RoundTripTests(unittest.TestCase):
    def test_conv_transpose_at_another_size(self):
        torch.manual_seed(1)
        m = Decoder2().eval()
        with torch.no_grad():
            m.bn.running_mean.uniform_(-1, 1)
            m.bn.running_var.uniform_(0.5, 2)
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "m.safetensors")
            doc = export(m, {"x": torch.rand(2, 3, 6, 9)}, path)
            self.assertEqual([n["op"] for n in doc["nodes"]],
                             ["conv_transpose2d", "batch_norm", "relu", "conv_transpose2d", "conv_transpose2d"])
            x = torch.rand(1, 3, 7, 10)
            got = Model.load(path)({"x": x})
        want = m.double()(x.double())
        got = got if isinstance(got, torch.Tensor) else next(iter(got.values()))
        self.assertEqual(tuple(got.shape), tuple(want.shape))
        self.assertLess(((got - want).norm() / want.norm()).item(), 1e-12)

    def test_standard_layers_at_another_size(self):
        torch.manual_seed(0)
        m = StandardLayers().eval()
        with torch.no_grad():
            m.bn.running_mean.uniform_(-1, 1)
            m.bn.running_var.uniform_(0.5, 2)
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "m.safetensors")
            doc = export(m, {"x": torch.rand(2, 3, 12, 17)}, path)
            self.assertEqual(doc["inputs"][0]["shape"], ["N", 3, "H", "W"])
            x = torch.rand(1, 3, 9, 14)
            got = Model.load(path)({"x": x})
        want = m.double()(x.double())
        for k in want:
            rel = ((got[k] - want[k]).norm() / want[k].norm()).item()
            self.assertLess(rel, 1e-12, k)


class GatedTests(unittest.TestCase):
    def test_gated_layers_are_deepfill_gating_and_export_as_one_node(self):
        """The layers against DeepFill v2's gating written out with stock PyTorch: one conv to 2·C
        channels, features first, ELU(features) · sigmoid(gates); the deconv upsamples first."""
        torch.manual_seed(3)
        gc = dt.GatedConv2d(5, 6, 3, padding=1).double()
        gd = dt.GatedDeconv2d(6, 3, 3, padding=1, activation="leaky_relu").double()
        x = torch.randn(2, 5, 7, 9, dtype=torch.float64)
        y = F.conv2d(x, gc.weight, gc.bias, padding=1)
        want = F.elu(y[:, :6]) * torch.sigmoid(y[:, 6:])
        self.assertLess((gc(x) - want).abs().max().item(), 1e-12)
        u = F.conv2d(F.interpolate(want, scale_factor=2, mode="nearest"), gd.weight, gd.bias, padding=1)
        want2 = F.leaky_relu(u[:, :3], 0.2) * torch.sigmoid(u[:, 3:])
        self.assertLess((gd(gc(x)) - want2).abs().max().item(), 1e-12)

        class Net(nn.Module):
            def __init__(self):
                super().__init__()
                self.gc, self.gd = gc.float(), gd.float()

            def forward(self, x):
                return self.gd(self.gc(x))

        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "m.safetensors")
            doc = export(Net(), {"x": torch.rand(1, 5, 6, 8)}, path)
            self.assertEqual([n["op"] for n in doc["nodes"]], ["gated_conv2d", "gated_deconv2d"])
            got = Model.load(path)({"x": x})
        got = got if isinstance(got, torch.Tensor) else next(iter(got.values()))
        self.assertEqual(tuple(got.shape), (2, 3, 14, 18))
        self.assertLess(((got - want2).norm() / want2.norm()).item(), 1e-6)


class ViTStem(nn.Module):
    """DINOv2's token path without attention (the layers of the tokens ops)."""

    def __init__(self, c=8, m=5, patch=14):
        super().__init__()
        self.patch_embed = nn.Conv2d(3, c, patch, patch)
        self.to_tokens, self.prepend, self.to_map = dt.MapToTokens(), dt.PrependToken(), dt.TokensToMap()
        self.pos = dt.PosEmbedInterpolate(patch)
        self.cls_token = nn.Parameter(torch.randn(1, 1, c))
        self.register_buffer("pos_embed", torch.randn(1, 1 + m * m, c))  # a buffer as a layer input
        self.gamma = nn.Parameter(torch.randn(c))

    def forward(self, x):
        f = self.patch_embed(x)
        t = self.prepend(self.to_tokens(f), self.cls_token)
        t = t + self.pos(self.pos_embed, x)
        t = t + F.relu(t) * self.gamma  # LayerScale: [C] on [N, T, C]
        unused = t[:, 2:]  # noqa: F841  computed and unused, as DINOv2's class tokens in DAv2
        return {"tokens": t, "map": self.to_map(t[:, 1:], f), "cls": t[:, 0]}


class TokenExportTests(unittest.TestCase):
    def test_vit_stem_exports_with_constants_broadcasting_and_symbolic_tokens(self):
        torch.manual_seed(3)
        m = ViTStem().eval()
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "m.safetensors")
            doc = export(m, {"x": torch.rand(2, 3, 42, 70)}, path)
            model = Model.load(path)
        by_op = {}
        for n in doc["nodes"]:
            by_op.setdefault(n["op"], []).append(n)
        consts = {n["name"]: n["params"]["value"] for n in by_op["constant"]}
        # parameters and buffers fed to layers are constants named after them; the layer nodes keep
        # their module names
        self.assertEqual(consts.get("cls_token"), "cls_token")
        self.assertEqual(consts.get("pos_embed"), "pos_embed")
        self.assertEqual([n["name"] for n in by_op["prepend_token"]], ["prepend"])
        self.assertEqual([n["name"] for n in by_op["pos_embed_interpolate"]], ["pos"])
        self.assertEqual(model.tensors["gamma"].shape, (1, 1, 8))  # numpy broadcasting from the right
        # x[:, 2:], x[:, 1:] and x[:, 0] along axis 1 of [N, T, C], the last then squeezed to [N, C]
        self.assertEqual([n.get("attrs", {}) for n in by_op["slice"]], [{"start": 2}, {"start": 1}, {"end": 1}])
        self.assertEqual([n["attrs"] for n in by_op["reshape"]], [{"shape": [0, 8]}])
        self.assertEqual({o["name"]: o["shape"] for o in doc["outputs"]},
                         {"tokens": ["N", "T", 8], "map": ["N", 8, "map_d2", "map_d3"], "cls": ["N", 8]})
        for shape in [(1, 3, 70, 70), (1, 3, 80, 150), (2, 3, 28, 29)]:
            x = torch.rand(*shape)
            got = model({"x": x})
            with torch.no_grad():
                want = m.double()(x.double())
            m.float()
            for k in want:
                self.assertEqual(tuple(got[k].shape), tuple(want[k].shape), (shape, k))
                self.assertLess(((got[k] - want[k]).norm() / want[k].norm()).item(), 1e-12, (shape, k))

    def test_dpt_head_pieces_export(self):
        """What DPT's head uses (Depth-Anything-V2's blocks, restated): residual conv units with
        FloatFunctional adds, fusion blocks interpolating bilinearly (align_corners) by 2 or to
        another tensor's size, transposed-conv / identity / strided-conv resampling, a ReLU head."""

        class RCU(nn.Module):
            def __init__(self, c):
                super().__init__()
                self.conv1, self.conv2 = nn.Conv2d(c, c, 3, padding=1), nn.Conv2d(c, c, 3, padding=1)
                self.activation, self.skip_add = nn.ReLU(False), nn.quantized.FloatFunctional()

            def forward(self, x):
                out = self.conv2(self.activation(self.conv1(self.activation(x))))
                return self.skip_add.add(out, x)

        class Fusion(nn.Module):
            def __init__(self, c):
                super().__init__()
                self.rcu1, self.rcu2, self.out_conv = RCU(c), RCU(c), nn.Conv2d(c, c, 1)
                self.skip_add = nn.quantized.FloatFunctional()

            def forward(self, *xs, size=None):
                out = xs[0]
                if len(xs) == 2:
                    out = self.skip_add.add(out, self.rcu1(xs[1]))
                out = self.rcu2(out)
                modifier = {"scale_factor": 2} if size is None else {"size": size}
                return self.out_conv(F.interpolate(out, **modifier, mode="bilinear", align_corners=True))

        class Head(nn.Module):
            def __init__(self, c=4):
                super().__init__()
                self.up4, self.up2 = nn.ConvTranspose2d(c, c, 4, 4), nn.ConvTranspose2d(c, c, 2, 2)
                self.same, self.down = nn.Identity(), nn.Conv2d(c, c, 3, 2, 1)
                self.f4, self.f3, self.f2 = Fusion(c), Fusion(c), Fusion(c)
                self.out = nn.Sequential(nn.Conv2d(c, 2, 3, padding=1), nn.ReLU(True), nn.Conv2d(2, 1, 1), nn.ReLU(True),
                                         nn.Identity())

            def forward(self, x, image):
                l1, l2, l3, l4 = self.up4(x), self.up2(x), self.same(x), self.down(x)
                p = self.f4(l4, size=l3.shape[2:])
                p = self.f3(p, l3, size=l2.shape[2:])
                p = self.f2(p, l2)
                p = F.interpolate(p, size=image.shape[2:], mode="bilinear", align_corners=True)
                return F.relu(self.out(p))

        torch.manual_seed(5)
        m = Head().eval()
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "m.safetensors")
            doc = export(m, {"x": torch.rand(1, 4, 5, 7), "image": torch.rand(1, 3, 70, 98)}, path)
            x, image = torch.rand(2, 4, 6, 9), torch.rand(2, 3, 84, 126)
            got = Model.load(path)({"x": x, "image": image})["depth"]
        self.assertEqual({n["op"] for n in doc["nodes"]},
                         {"add", "conv2d", "conv_transpose2d", "relu", "upsample_bilinear"})
        want = m.double()(x.double(), image.double())
        self.assertEqual(tuple(got.shape), (2, 1, 84, 126))
        self.assertLess(((got - want).norm() / want.norm()).item(), 1e-12)

    def test_interpolate_size_computed_from_a_shape_is_refused_where_it_differs(self):
        class Head(nn.Module):
            def __init__(self):
                super().__init__()
                self.c = nn.Conv2d(3, 2, 14, 14)

            def forward(self, x):
                h, w = x.shape[-2:]
                y = self.c(x)
                return F.interpolate(y, (h // 14 * 14, w // 14 * 14), mode="bilinear", align_corners=True)  # MARK-hw14

        with tempfile.TemporaryDirectory() as d:
            with self.assertRaises(ExportError) as cm:
                export(Head(), {"x": torch.rand(1, 3, 30, 44)}, os.path.join(d, "m.safetensors"))
        msg = str(cm.exception)
        self.assertIn("size [28, 42] is computed from the H, W [30, 44]", msg)
        self.assertIn(f"{THIS}:{line_of('MARK-hw14')}", msg)


if __name__ == "__main__":
    unittest.main()
