"""M²G-Net's reference module and losses: shapes, the composite (outside the dynamic mask the output
is the input), and that every loss is finite and trains both networks (gradients reach every
generator and discriminator parameter).

    python3 -m unittest discover -s weights-format/tests -v
"""

import os
import unittest

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
from depthc_models.files.m2g import synthetic_scan  # noqa: E402
from depthc_models import m2g, m2g_losses  # noqa: E402


class M2GTests(unittest.TestCase):
    def test_losses_train_both_networks_and_outputs_composite(self):
        torch.manual_seed(0)
        net = m2g.M2GNet(cnum=8, with_coarse=True)
        disc = m2g_losses.PatchDiscriminator(cnum=8)
        target, mask = synthetic_scan(2, 16, 64, seed=5)
        scan = target * (1 - mask)  # the dynamic object hid these pixels
        out = net(scan, mask)
        self.assertEqual(tuple(out["xyz"].shape), (2, 3, 16, 64))
        keep = (mask == 0).expand(-1, 3, -1, -1)
        self.assertTrue(torch.equal(out["xyz"][keep], scan[:, 1:4][keep]))
        g_loss, parts = m2g_losses.generator_loss(out, target, mask, disc)
        for k, v in parts.items():
            self.assertTrue(torch.isfinite(v), k)
        g_loss.backward()
        silent = [n for n, p in net.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
        self.assertEqual(silent, [])
        disc.zero_grad()
        d_loss = m2g_losses.discriminator_loss(net(scan, mask), target, mask, disc)
        self.assertTrue(torch.isfinite(d_loss))
        d_loss.backward()
        self.assertTrue(all(p.grad is not None for p in disc.parameters()))


if __name__ == "__main__":
    unittest.main()
