"""Depth Anything V2 reference module (PyTorch only): its state-dict keys are the authors'
checkpoints' (the fact table reference/dav2_keys.json, taken by running their code), convert.py
takes a checkpoint-shaped ``.pth`` without renaming and refuses a modified one, and with the
authors' fixture's weights it reproduces their module's float64 output
(tests/fixtures/authors/dav2_vits_authors.safetensors, made by dav2_authors_fixture.py).

    python3 -m unittest weights-format/tests/test_dav2.py
"""

import contextlib
import hashlib
import io
import json
import os
import tempfile
import unittest

import numpy as np
import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
WF = os.path.dirname(HERE)
from depthc_models import convert  # noqa: E402
from depthc_models.files import dav2 as dav2_files  # noqa: E402
from depthc_models import dav2  # noqa: E402

with open(os.path.join(WF, "depthc_models", "dav2_keys.json")) as _f:
    FACTS = json.load(_f)


def shapes(module):
    return [(k, list(v.shape)) for k, v in module.state_dict().items()]


def rel_l2(a, b):
    return float((a - b).norm() / b.norm())


class KeysAreTheCheckpoints(unittest.TestCase):
    def test_keys_shapes_and_order_are_the_authors_for_every_size(self):
        for enc in dav2.ENCODERS:
            with self.subTest(encoder=enc):
                want = [(k, v["shape"]) for k, v in FACTS["encoders"][enc]["keys"].items()]
                ours = shapes(dav2.DepthAnythingV2(enc))
                self.assertEqual(sorted(set(dict(want)) - set(dict(ours))), [], "missing from reference/dav2.py")
                self.assertEqual(sorted(set(dict(ours)) - set(dict(want))), [], "not in the authors' checkpoint")
                self.assertEqual(ours, want)
                self.assertTrue(all(v["dtype"] == "float32" for v in FACTS["encoders"][enc]["keys"].values()))
        self.assertEqual([len(FACTS["encoders"][e]["keys"]) for e in dav2.ENCODERS], [239, 239, 407])

    def test_the_configurations_are_the_authors(self):
        for enc in dav2.ENCODERS:
            f = FACTS["encoders"][enc]["facts"]
            with self.subTest(encoder=enc):
                net = dav2.DepthAnythingV2(enc)
                self.assertEqual(list(dav2.INTERMEDIATE_LAYERS[enc]), f["intermediate_layer_idx"])
                self.assertEqual(dav2.VIT[enc], (f["embed_dim"], f["depth"], f["num_heads"]))
                self.assertEqual(dav2.HEAD[enc], (f["model_config"]["features"], tuple(f["model_config"]["out_channels"])))
                self.assertEqual(dav2.parameter_count(net), f["parameters"])
                blk = net.pretrained.blocks[0]
                self.assertEqual(blk.norm1.eps, f["layer_norm_eps"])
                self.assertEqual(blk.mlp.fc1.out_features, f["mlp_hidden"])
                self.assertEqual(net.pretrained.interpolate_pos.offset, f["interpolate_offset"])
                self.assertEqual(net.pretrained.interpolate_pos.patch, f["patch_size"])
                self.assertEqual(dav2.PRETRAIN_GRID, f["pos_embed_grid"])
                self.assertEqual(f["num_register_tokens"], 0)
                self.assertFalse(f["use_clstoken"])
                self.assertEqual(f["attention_scale"], (f["embed_dim"] // f["num_heads"]) ** -0.5)
                self.assertIsNone(blk.attn.core.scale)  # the default (C / heads)^-0.5

    def test_the_keys_their_forward_never_reads_are_present_and_unread_here_too(self):
        want = FACTS["encoders"]["vits"]["facts"]["never_read_by_forward"]
        net = dav2.DepthAnythingV2("vits").double()
        rgb = torch.rand(1, 3, 56, 70, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
        out = net(rgb)
        self.assertEqual(list(out.shape), [1, 1, 56, 70])
        self.assertEqual(FACTS["encoders"]["vits"]["facts"]["output_shape_for_input_1x3x56x70"], [1, 56, 70])
        out.sum().backward()
        unread = sorted(k for k, p in net.named_parameters() if p.grad is None)
        self.assertEqual(unread, want)


def checkpoint(encoder="vits", seed=0):
    """A plain float32 state dict of our module with random weights: the layout of
    depth_anything_v2_<encoder>.pth."""
    torch.manual_seed(seed)
    net = dav2.DepthAnythingV2(encoder)
    with torch.no_grad():
        for p in net.parameters():
            p.normal_(0.0, 0.05)
    return net.state_dict()


class ConverterTakesOnlyUnmodifiedCheckpoints(unittest.TestCase):
    def test_every_size_is_recognised(self):
        for enc in dav2.ENCODERS:
            state = {k: np.zeros(v["shape"], np.float32) for k, v in FACTS["encoders"][enc]["keys"].items()}
            self.assertEqual(convert.detect_arch(state), f"dav2_{enc}")

    def test_a_checkpoint_shaped_pth_converts_without_renaming(self):
        from safetensors import safe_open

        sd = checkpoint("vits")
        with tempfile.TemporaryDirectory() as d:
            src, dst = os.path.join(d, "depth_anything_v2_vits.pth"), os.path.join(d, "dav2_vits.safetensors")
            torch.save(sd, src)
            log = io.StringIO()
            with contextlib.redirect_stdout(log):
                convert.main([src, "-o", dst])
            self.assertIn(": dav2_vits, ", log.getvalue())
            with safe_open(dst, "np") as f:
                stored = {k: f.get_tensor(k) for k in f.keys()}
        # every tensor the network reads is in the model file with the checkpoint's values
        unread = set(FACTS["encoders"]["vits"]["facts"]["never_read_by_forward"])
        values = {hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest() for v in stored.values()}
        missing = [k for k, v in sd.items() if k not in unread
                   and hashlib.sha256(v.numpy().tobytes()).hexdigest() not in values]
        self.assertEqual(missing, [])

    def test_a_renamed_key_is_refused_by_name(self):
        state = {k: v.numpy() for k, v in checkpoint("vits").items()}
        state["pretrained.blocks.0.attn.qkv_w"] = state.pop("pretrained.blocks.0.attn.qkv.weight")
        with self.assertRaises(SystemExit) as e:
            dav2_files.checked_state(state, "vits")
        self.assertIn("pretrained.blocks.0.attn.qkv.weight", str(e.exception))
        self.assertIn("qkv_w", str(e.exception))

    def test_a_wrong_shape_is_refused_by_name(self):
        state = {k: v.numpy() for k, v in checkpoint("vits").items()}
        state["pretrained.pos_embed"] = state["pretrained.pos_embed"][:, :1000]
        with self.assertRaises(SystemExit) as e:
            dav2_files.checked_state(state, "vits")
        self.assertIn("pretrained.pos_embed [1, 1000, 384] (want [1, 1370, 384])", str(e.exception))


class ReproducesTheAuthorsModule(unittest.TestCase):
    """Our module with the fixture's weights against their module's float64 output."""

    @classmethod
    def setUpClass(cls):
        cls.tensors, cls.meta, state = dav2_files.authors_weights()  # sha256-checked
        cls.net = dav2.DepthAnythingV2("vits").double().eval()
        cls.net.load_state_dict({k: torch.from_numpy(v) for k, v in state.items()}, strict=True)

    def rgb(self, case):
        c = self.meta["cases"][case]
        if c["rgb_stored"]:
            rgb = self.tensors[f"{case}.rgb"]
        else:
            rgb = np.random.default_rng(c["rgb_seed"]).random((c["batch"], 3, c["height"], c["width"]),
                                                              dtype=np.float32)
        self.assertEqual(hashlib.sha256(rgb.tobytes()).hexdigest(), c["rgb_sha256"], case)
        return torch.from_numpy(rgb).double()

    def run_case(self, case, net=None):
        every = self.meta["cases"][case]["output_rows_cols_every"]
        with torch.no_grad():
            out = (net or self.net)(self.rgb(case))
        return out[:, :, ::every, ::every]

    def want(self, case):
        every = self.meta["cases"][case]["output_rows_cols_every"]
        return torch.from_numpy(self.tensors[f"{case}.depth" if every == 1 else f"{case}.depth_every{every}"])

    def test_float64_output_within_1e_10(self):
        for case in self.meta["cases"]:
            with self.subTest(case=case):
                got, want = self.run_case(case), self.want(case)
                self.assertEqual(got.shape, want.shape)
                e = rel_l2(got, want)
                self.assertLessEqual(e, 1e-10, f"{case}: rel L2 {e:.2e}")
                self.assertLessEqual(float((got - want).abs().max()), 1e-10 * float(want.abs().max()))

    def test_the_fixture_can_tell_a_wrong_position_rule(self):
        """The offset rule, not a plain resize to h x w, is what the fixture holds: the plain resize
        misses it by far more than the engine's 1e-4 (so the engine test would catch it), and the
        output is not mostly clamped to zero by the final ReLU."""
        case = "b2_70x98"
        want = self.want(case)
        self.assertGreater(float((want > 0).double().mean()), 0.3)

        class PlainResize(torch.nn.Module):
            def forward(self, pos_embed, like):
                m, c = dav2.PRETRAIN_GRID, pos_embed.shape[2]
                grid = pos_embed[:, 1:].reshape(1, m, m, c).permute(0, 3, 1, 2)
                size = (like.shape[2] // 14, like.shape[3] // 14)
                g = F.interpolate(grid, size=size, mode="bicubic", align_corners=False)
                return torch.cat((pos_embed[:, :1], g.flatten(2).transpose(1, 2)), 1)

        vit = self.net.pretrained
        kept = vit.interpolate_pos
        try:
            vit.interpolate_pos = PlainResize()
            e = rel_l2(self.run_case(case), want)
        finally:
            vit.interpolate_pos = kept
        self.assertGreater(e, 1e-3, f"a plain resize is only {e:.2e} away")

    def test_float32_reaches_the_engine_tolerance(self):
        for case, c in self.meta["cases"].items():
            self.assertLess(c["float32_rel_l2"], dav2_files.TOLERANCE / 10, case)


if __name__ == "__main__":
    unittest.main()
