"""reference/seeded_state.py: the roles, the draws, and that the committed authors' fixtures'
weights regenerate from penet_keys.json alone (numpy + safetensors, no torch, no authors' code).

    python3 -m unittest weights-format/tests/test_seeded_state.py -v
"""

import json
import os
import unittest

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
WF = os.path.dirname(HERE)
from depthc_models.seeded_state import (  # noqa: E402
    ENET_INPUT_SCALE, iter_seeded_state, iter_seeded_state_vit, prefixed, roles, seeded_state_dict,
    seeded_state_dict_vit, state_sha256, vit_roles)

KEYS = os.path.join(WF, "depthc_models", "penet_keys.json")
FIXTURES = os.path.join(os.path.dirname(WF), "tests", "fixtures", "authors")


class Recipe(unittest.TestCase):
    KS = [("b.conv.weight", (4, 3, 3, 3)), ("b.bn.weight", (4,)), ("b.bn.bias", (4,)),
          ("b.bn.running_mean", (4,)), ("b.bn.running_var", (4,)),
          ("b.bn.num_batches_tracked", ()), ("a.deconv.weight", (8, 4, 5, 5)),
          ("a.head.bias", (2,)), ("encoder3", (9, 9, 3, 3))]

    def test_roles(self):
        r = {n: role for n, _, role in roles(self.KS)}
        self.assertEqual(r["b.bn.weight"], "bn_weight")
        self.assertEqual(r["b.bn.running_var"], "bn_running_var")
        self.assertEqual(r["a.head.bias"], "conv_bias")
        self.assertEqual(r["b.conv.weight"], "conv_weight")
        self.assertEqual(r["encoder3"], "skip")
        self.assertEqual(r["b.bn.num_batches_tracked"], "skip")
        with self.assertRaises(ValueError):
            roles([("x.alpha", (3,))])

    def test_draws_are_the_documented_calls(self):
        sd = seeded_state_dict(self.KS, 7, gain=0.6, scale={"b.conv.weight": 0.5})
        self.assertEqual(sorted(sd), sorted(n for n, _, r in roles(self.KS) if r != "skip"))
        rng = np.random.default_rng(7)
        want = {
            "a.deconv.weight": rng.normal(0, 0.6 * np.sqrt(2 / (4 * 25)), (8, 4, 5, 5)),
            "a.head.bias": rng.normal(0, 0.1, (2,)),
            "b.bn.bias": rng.normal(0, 0.1, (4,)),
            "b.bn.running_mean": rng.normal(0, 0.1, (4,)),
            "b.bn.running_var": rng.uniform(0.5, 2.0, (4,)),
            "b.bn.weight": rng.uniform(0.5, 1.5, (4,)),
            "b.conv.weight": rng.normal(0, 0.6 * np.sqrt(2 / 27), (4, 3, 3, 3)) * 0.5,
        }
        for k, v in want.items():
            np.testing.assert_array_equal(sd[k], v, err_msg=k)
            self.assertEqual(sd[k].dtype, np.float64)
        with self.assertRaises(ValueError):
            seeded_state_dict(self.KS, 7, scale={"nope.weight": 2.0})


@unittest.skipUnless(os.path.exists(KEYS), "penet_keys.json missing")
class AuthorsFixtures(unittest.TestCase):
    """The weights of tests/fixtures/authors/* regenerate (state_sha256) from the key table."""

    @classmethod
    def setUpClass(cls):
        with open(KEYS) as f:
            cls.table = json.load(f)

    def check(self, fixture, key_shapes):
        from safetensors import safe_open

        with safe_open(os.path.join(FIXTURES, fixture), "np") as f:
            meta = json.loads(f.metadata()["depthc.authors_fixture"])["weights"]
        gen = iter_seeded_state(key_shapes, meta["seed"], gain=meta["gain"], scale=meta["scale"])
        self.assertEqual(state_sha256(gen), meta["state_sha256"])

    def test_penet_c2(self):
        ck = self.table["checkpoint"]
        keys = [(k, ck[k]["shape"]) for k in self.table["used_by_eval"]]
        keys += [(k, v["shape"]) for k, v in self.table["encoder_params"].items()]
        self.check("penet_authors_c2.safetensors", keys)
        self.assertEqual(prefixed(ENET_INPUT_SCALE, "backbone.")["backbone.rgb_conv_init.0.weight"],
                         0.02)

    def test_enet(self):
        keys = [(k, v["shape"]) for k, v in self.table["enet"]["keys"].items()]
        self.check("enet_authors.safetensors", keys)


class VitRecipe(unittest.TestCase):
    KS = [("blocks.0.norm1.weight", (4,)), ("blocks.0.norm1.bias", (4,)), ("blocks.0.attn.qkv.weight", (12, 4)),
          ("blocks.0.attn.qkv.bias", (12,)), ("blocks.0.ls1.gamma", (4,)), ("pos_embed", (1, 5, 4)),
          ("cls_token", (1, 1, 4)), ("proj.weight", (4, 3, 2, 2)), ("proj.bias", (4,))]

    def test_roles(self):
        r = {n: role for n, _, role in vit_roles(self.KS)}
        self.assertEqual(r, {"blocks.0.norm1.weight": "ln_weight", "blocks.0.norm1.bias": "ln_bias",
                             "blocks.0.attn.qkv.weight": "linear_weight", "blocks.0.attn.qkv.bias": "bias",
                             "blocks.0.ls1.gamma": "layer_scale", "pos_embed": "token", "cls_token": "token",
                             "proj.weight": "conv_weight", "proj.bias": "bias"})
        with self.assertRaises(ValueError):
            vit_roles([("x.alpha", (3,))])

    def test_draws_are_the_documented_calls(self):
        sd = seeded_state_dict_vit(self.KS, 3, gain=0.6, scale={"proj.weight": 2.0})
        rng = np.random.default_rng(3)
        want = {  # sorted-name order
            "blocks.0.attn.qkv.bias": rng.normal(0, 0.1, (12,)),
            "blocks.0.attn.qkv.weight": rng.normal(0, 1 / np.sqrt(4), (12, 4)),
            "blocks.0.ls1.gamma": rng.uniform(0.1, 1.0, (4,)),
            "blocks.0.norm1.bias": rng.normal(0, 0.1, (4,)),
            "blocks.0.norm1.weight": rng.uniform(0.8, 1.2, (4,)),
            "cls_token": rng.normal(0, 0.5, (1, 1, 4)),
            "pos_embed": rng.normal(0, 0.5, (1, 5, 4)),
            "proj.bias": rng.normal(0, 0.1, (4,)),
            "proj.weight": rng.normal(0, 0.6 * np.sqrt(2 / 12), (4, 3, 2, 2)) * 2.0,
        }
        self.assertEqual(sorted(sd), sorted(want))
        for k, v in want.items():
            np.testing.assert_array_equal(sd[k], v, err_msg=k)

    def test_the_dav2_authors_fixture_regenerates(self):
        from safetensors import safe_open

        with safe_open(os.path.join(FIXTURES, "dav2_vits_authors.safetensors"), "np") as f:
            meta = json.loads(f.metadata()["depthc.authors_fixture"])["weights"]
        with open(os.path.join(WF, "depthc_models", "dav2_keys.json")) as f:
            keys = [(k, v["shape"]) for k, v in json.load(f)["encoders"]["vits"]["keys"].items()]
        gen = iter_seeded_state_vit(keys, meta["seed"], gain=meta["gain"], scale=meta["scale"])
        self.assertEqual(state_sha256(gen), meta["state_sha256"])


if __name__ == "__main__":
    unittest.main()
