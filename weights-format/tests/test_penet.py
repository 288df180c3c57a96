"""ENet / PENet / NNNet reference modules (PyTorch only): the state-dict keys are the authors'
checkpoint's (the fact table reference/penet_keys.json, taken by running their code), the converter
refuses checkpoints that are not, the fixed re-indexing is ``kernel_trans``, and NNNet's losses
train what they should.

    python3 -m unittest weights-format/tests/test_penet.py
"""

import json
import os
import unittest

import numpy as np
import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
from depthc_models import convert  # noqa: E402
from depthc_torch import KernelTrans  # noqa: E402
from depthc_models import losses, nnnet, penet  # noqa: E402

FACTS = json.load(open(os.path.join(os.path.dirname(HERE), "depthc_models", "penet_keys.json")))


def shapes(module):
    return {k: list(v.shape) for k, v in module.state_dict().items()}


class KeysAreTheCheckpoints(unittest.TestCase):
    def test_penet_has_every_key_the_evaluation_uses_with_its_shape(self):
        ours = shapes(penet.PENet())
        want = {k: FACTS["checkpoint"][k]["shape"] for k in FACTS["used_by_eval"]}
        self.assertEqual(sorted(set(want) - set(ours)), [], "missing from reference/penet.py")
        self.assertEqual(sorted(set(ours) - set(want)), [], "not in the authors' checkpoint")
        self.assertEqual({k: ours[k] for k in want}, want)
        self.assertEqual(len(ours), 444)

    def test_enet_keys_are_the_unprefixed_backbone(self):
        ours = shapes(penet.ENet())
        want = {k: v["shape"] for k, v in FACTS["enet"]["keys"].items()}
        self.assertEqual(ours, want)

    def test_the_fact_table_counts(self):
        self.assertEqual(len(FACTS["checkpoint"]), 456)
        self.assertEqual(len(FACTS["extra_in_checkpoint"]), 12)
        self.assertEqual({k.split(".")[0] for k in FACTS["extra_in_checkpoint"]},
                         {p.rstrip(".") for p in penet.TRAINING_ONLY_PREFIXES})


def checkpoint_like():
    """Zero tensors of every checkpoint key (float32, int64 counters), as convert.load_state_dict
    returns them."""
    return {k: np.zeros(v["shape"], dtype=np.float32) for k, v in FACTS["checkpoint"].items()}


class ConverterTakesOnlyUnmodifiedCheckpoints(unittest.TestCase):
    def test_a_checkpoint_shaped_state_loads_without_renaming(self):
        state = checkpoint_like()
        self.assertEqual(convert.detect_arch(state), "penet")
        out = convert.penet_state(state, "penet")
        self.assertEqual(len(out), 444 - 74)  # counters dropped, extras dropped

    def test_a_renamed_key_is_refused_by_name(self):
        state = checkpoint_like()
        state["backbone.rgb_encoder_layer1.conv_1.weight"] = state.pop("backbone.rgb_encoder_layer1.conv1.weight")
        with self.assertRaises(SystemExit) as e:
            convert.penet_state(state, "penet")
        self.assertIn("backbone.rgb_encoder_layer1.conv1.weight", str(e.exception))
        self.assertIn("conv_1", str(e.exception))

    def test_a_missing_key_is_refused(self):
        state = checkpoint_like()
        del state["iter_guide_layer7_s2.generate.1.running_var"]
        with self.assertRaises(SystemExit) as e:
            convert.penet_state(state, "penet")
        self.assertIn("iter_guide_layer7_s2.generate.1.running_var", str(e.exception))

    def test_encoder_tensors_are_checked(self):
        state = checkpoint_like()
        state["encoder3"] = penet.reindexing_tensor(3).numpy()
        self.assertNotIn("encoder3", convert.penet_state(state, "penet"))
        state["encoder3"][0, 0, 0, 0] = 0.5
        with self.assertRaises(SystemExit) as e:
            convert.penet_state(state, "penet")
        self.assertIn("encoder3", str(e.exception))


class FixedReindexing(unittest.TestCase):
    def test_the_authors_encoder_conv_is_kernel_trans(self):
        g = torch.Generator().manual_seed(3)
        for k in (3, 5, 7):
            x = torch.randn(2, k * k, 9, 13, generator=g, dtype=torch.float64)
            by_conv = F.conv2d(x, penet.reindexing_tensor(k).double(), padding=(k - 1) // 2)
            torch.testing.assert_close(KernelTrans(kernel=k)(x), by_conv, rtol=0, atol=1e-12)

    def test_closest_valid_downsample_keeps_the_nearest_measurement(self):
        d = torch.tensor([[[[0.0, 5.0, 0.0, 0.0], [3.0, 4.0, 0.0, 0.0]]]])
        d2, m2 = penet.closest_valid_downsample(d, (d > 0).float())
        self.assertEqual(d2.flatten().tolist(), [3.0, 0.0])
        self.assertEqual(m2.flatten().tolist(), [1.0, 0.0])


class NNNetTrains(unittest.TestCase):
    def setUp(self):
        torch.manual_seed(0)
        self.net = nnnet.NNNet(widths=(4, 8, 8, 8, 8, 8), iterations=2)
        g = torch.Generator().manual_seed(1)
        n, h, w = 2, 32, 64
        self.d = torch.rand(n, 1, h, w, generator=g) * 40 * (torch.rand(n, 1, h, w, generator=g) < 0.1)
        self.gt = torch.rand(n, 1, h, w, generator=g) * 40 * (torch.rand(n, 1, h, w, generator=g) < 0.5)
        self.rgb = torch.rand(n, 3, h, w, generator=g)
        self.k = torch.tensor([[721.5, 721.5, 30.0, 15.0]]).expand(n, 4)

    def test_outputs(self):
        out = self.net(self.d, self.rgb, self.k)
        self.assertEqual(list(out["depth"].shape), [2, 1, 32, 64])
        self.assertEqual(list(out["normals"].shape), [2, 3, 32, 64])
        torch.testing.assert_close(self.net.branch1(self.d, self.rgb, self.k), out["normals"])

    def test_stage1_trains_branch_1_alone(self):
        loss = losses.nnnet_stage1_loss(self.net.branch1(self.d, self.rgb, self.k), self.gt)
        loss.backward()
        self.assertTrue(torch.isfinite(loss))
        self.assertGreater(float(self.net.normal_branch.output.weight.grad.abs().sum()), 0)
        self.assertIsNone(self.net.depth_branch.output.weight.grad)

    def test_stage2_weighs_depth_and_normals(self):
        out = self.net(self.d, self.rgb, self.k)
        total = losses.nnnet_stage2_loss(out, self.gt)
        want = 0.8 * losses.masked_l2(out["depth"], self.gt) + 0.2 * losses.normal_loss(out["normals"], self.gt)
        torch.testing.assert_close(total, want)
        total.backward()
        for branch in (self.net.normal_branch, self.net.depth_branch):
            self.assertGreater(float(branch.conv_init[0].weight.grad.abs().sum()), 0)
        self.assertGreater(float(self.net.kernel_conf_layer[0].weight.grad.abs().sum()), 0)

    def test_normal_loss_is_zero_at_the_target(self):
        from depthc_torch import NewNormalMap

        self.assertEqual(float(losses.normal_loss(NewNormalMap()(self.gt), self.gt)), 0.0)


if __name__ == "__main__":
    unittest.main()
