"""HFD-Teacher's losses (reference/hfd_losses.py) and student (reference/hfd.py): the ALWT map built
from the engine's layers is ``semantics.alwt`` and exports to the graph `depthc hf` runs, its
gradients (``gradcheck``, float64), the teacher's alignment, each loss zero where it should be and
positive otherwise with finite gradients, the invariances the docstring claims, the Wasserstein
matching against brute force, and one training step of the student lowering the loss.

    python3 -m unittest discover -s weights-format/tests -v
"""

import itertools
import os
import tempfile
import unittest

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
from depthc_torch import export, semantics as S  # noqa: E402
from depthc_torch.interpret import Model  # noqa: E402
from depthc_models import dav2, hfd, hfd_losses as L  # noqa: E402


_THREADS = torch.get_num_threads()


def setUpModule():
    torch.set_num_threads(1)  # tiny tensors: threads only spin-wait on a loaded 2-core machine


def tearDownModule():
    torch.set_num_threads(_THREADS)


def scene(n=2, h=42, w=56, seed=0, dtype=torch.float64):
    """Metric depth of a slanted floor with a few nearer boxes, its sparse samples (≈ 10 %) and a
    teacher disparity that is an affine map of the true inverse depth (scale 3.7, shift 0.02)."""
    g = torch.Generator().manual_seed(seed)
    rows = torch.linspace(0, 1, h, dtype=dtype).view(h, 1)
    cols = torch.linspace(0, 1, w, dtype=dtype).view(1, w)
    maps = []
    for _ in range(n):
        d = (12.0 - 8.0 * rows + 2.0 * cols).expand(h, w).clone()
        for _ in range(3):
            r0 = int(torch.randint(0, h - 10, (1,), generator=g))
            c0 = int(torch.randint(0, w - 12, (1,), generator=g))
            d[r0:r0 + 10, c0:c0 + 12] = 2.0 + 3.0 * torch.rand(1, generator=g, dtype=dtype)
        maps.append(d)
    depth = torch.stack(maps)[:, None]
    keep = torch.rand(depth.shape, generator=g) < 0.1
    sparse = torch.where(keep, depth, torch.zeros_like(depth))
    teacher = 3.7 / depth + 0.02
    return depth, sparse, teacher


class AlwtFromLayersTests(unittest.TestCase):
    def test_matches_semantics_and_exports_to_the_engine_graph(self):
        torch.manual_seed(0)
        alwt = L.AlwtHighFrequency()
        x = torch.rand(2, 1, 33, 50, dtype=torch.float64) * 5
        torch.testing.assert_close(alwt(x), S.alwt(x), rtol=0, atol=0)
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "alwt.safetensors")
            doc = export(alwt.float(), {"x": torch.rand(1, 1, 30, 45)}, path)
            ops = sorted(n["op"] for n in doc["nodes"])
            # src/cli/hf.rs: extract_blocks, per level L (1, 2, 3) L × dwt2, L × idwt2, 2 crops,
            # alwt_levels, stitch_blocks
            expected = sorted(["extract_blocks", "alwt_levels", "stitch_blocks"] + ["dwt2"] * 6 + ["idwt2"] * 6
                              + ["slice"] * 6)
            self.assertEqual(ops, expected)
            got = Model.load(path)({"x": x.float()})["depth"]
        torch.testing.assert_close(got, S.alwt(x.float().double()), rtol=0, atol=1e-12)

    def test_gradcheck_float64(self):
        torch.manual_seed(1)
        alwt = L.AlwtHighFrequency()
        x = (torch.rand(1, 1, 15, 17, dtype=torch.float64) * 3).requires_grad_()
        levels = alwt.hf_and_levels(x.detach())[1]
        self.assertGreater(len(set(levels.flatten().tolist())), 1, "the blocks should not all share a level")
        # fast mode (the Jacobian along random directions): the full one takes minutes on 2 cores
        self.assertTrue(torch.autograd.gradcheck(lambda t: alwt.hf_and_levels(t)[0], (x,), fast_mode=True))
        self.assertTrue(torch.autograd.gradcheck(lambda t: alwt.hf_and_levels(t, levels)[0], (x,), fast_mode=True))

    def test_shift_invariant_scale_covariant(self):
        # bior3.3 / symmetric: a constant has no detail; the levels' thresholds are batch means
        torch.manual_seed(2)
        alwt = L.AlwtHighFrequency()
        x = torch.rand(2, 1, 30, 44, dtype=torch.float64)
        hf, levels = alwt.hf_and_levels(x)
        hf2, levels2 = alwt.hf_and_levels(2.5 * x + 7.0)
        self.assertTrue(torch.equal(levels, levels2))
        torch.testing.assert_close(hf2, 2.5 * hf, rtol=1e-10, atol=1e-10)
        self.assertGreater(hf.abs().max().item(), 0.1)

    def test_levels_must_fit_the_blocks(self):
        alwt = L.AlwtHighFrequency()
        with self.assertRaisesRegex(ValueError, "do not fit"):
            alwt.hf_and_levels(torch.rand(1, 1, 28, 28), torch.ones(3, 1, 1, 1))


class AlignTeacherTests(unittest.TestCase):
    def test_recovers_metric_depth_and_ignores_the_teachers_affine(self):
        depth, sparse, teacher = scene()
        aligned, fitted = L.align_teacher(teacher, sparse)
        self.assertTrue(fitted.all())
        torch.testing.assert_close(aligned, depth, rtol=1e-10, atol=1e-10)
        again, _ = L.align_teacher(0.3 * teacher + 5.0, sparse)
        torch.testing.assert_close(again, aligned, rtol=1e-10, atol=1e-10)

    def test_image_without_points_is_left_out(self):
        depth, sparse, teacher = scene()
        sparse[1] = 0
        sparse[0] = 0
        sparse[0, 0, 3, 4] = 5.0  # one point: no scale to fit
        aligned, fitted = L.align_teacher(teacher, sparse)
        self.assertEqual(fitted.tolist(), [False, False])
        self.assertEqual(aligned.abs().max().item(), 0.0)
        loss, _ = L.distill_loss([depth.clone().requires_grad_()], aligned, fitted)
        self.assertEqual(loss.item(), 0.0)

    def test_an_unfitted_image_leaves_the_others_loss_unchanged(self):
        depth, sparse, teacher = scene(seed=10)
        student = depth + 0.2 * torch.randn(depth.shape, generator=torch.Generator().manual_seed(11),
                                            dtype=depth.dtype)
        alone, _ = L.distill_loss(L.depth_pyramid(student[:1]), *L.align_teacher(teacher[:1], sparse[:1]))
        sparse[1] = 0
        both, _ = L.distill_loss(L.depth_pyramid(student), *L.align_teacher(teacher, sparse))
        self.assertGreater(alone.item(), 1e-3)
        self.assertEqual(both.item(), alone.item())

    def test_rejects_bad_shapes(self):
        with self.assertRaisesRegex(ValueError, "teacher disparity"):
            L.align_teacher(torch.rand(2, 3, 8, 8), torch.rand(2, 1, 8, 8))
        with self.assertRaisesRegex(ValueError, "sparse depth"):
            L.align_teacher(torch.rand(2, 1, 8, 8), torch.rand(1, 1, 8, 8))


class LossTests(unittest.TestCase):
    def test_distill_zero_for_the_teacher_positive_otherwise_and_invariant(self):
        depth, sparse, teacher = scene()
        aligned, fitted = L.align_teacher(teacher, sparse)
        for shared in (True, False):
            with self.subTest(shared_levels=shared):
                loss, terms = L.distill_loss(L.depth_pyramid(aligned), aligned, fitted, shared_levels=shared)
                self.assertEqual(len(terms), 3)
                self.assertLess(loss.item(), 1e-12)
        student = (depth + 0.3 * torch.randn(depth.shape, generator=torch.Generator().manual_seed(3),
                                             dtype=depth.dtype)).requires_grad_()
        loss, terms = L.distill_loss(L.depth_pyramid(student), aligned, fitted)
        self.assertTrue(all(t.item() > 1e-3 for t in terms), [t.item() for t in terms])
        loss.backward()
        self.assertTrue(torch.isfinite(student.grad).all())
        self.assertGreater(student.grad.abs().sum().item(), 0)
        other, _ = L.align_teacher(0.5 * teacher - 0.01, sparse)
        loss2, _ = L.distill_loss(L.depth_pyramid(student.detach()), other, fitted)
        self.assertAlmostEqual(loss.item(), loss2.item(), places=10)

    def test_distill_ignores_a_constant_offset_of_the_student(self):
        # the high-frequency map has no constant part: an offset is L_gt's business
        depth, sparse, teacher = scene()
        aligned, fitted = L.align_teacher(teacher, sparse)
        loss, _ = L.distill_loss(aligned + 1.5, aligned, fitted)
        self.assertLess(loss.item(), 1e-10)

    def test_gt_loss_masked(self):
        depth, sparse, _ = scene()
        pred = depth.clone().requires_grad_()
        self.assertEqual(L.gt_loss(pred, sparse).item(), 0.0)
        moved = torch.where(sparse > 0, depth, depth + 9.0)  # only where there is no ground truth
        self.assertEqual(L.gt_loss(moved, sparse).item(), 0.0)
        off = (depth + 0.5).requires_grad_()
        loss = L.gt_loss(off, sparse)
        self.assertAlmostEqual(loss.item(), 0.5 + 0.25, places=12)
        loss.backward()
        self.assertTrue(torch.isfinite(off.grad).all())
        self.assertTrue(torch.equal(off.grad != 0, sparse > 0))

    def test_wasserstein_matches_brute_force(self):
        g = torch.Generator().manual_seed(4)
        for n, m in [(3, 2), (2, 4), (0, 3), (4, 4)]:
            a = torch.rand(n, 2, generator=g, dtype=torch.float64).sort(1).values
            b = torch.rand(m, 2, generator=g, dtype=torch.float64).sort(1).values
            with self.subTest(n=n, m=m):
                self.assertAlmostEqual(L.wasserstein2_squared(a, b).item(), brute_w2(a, b), places=12)

    def test_topological_loss(self):
        depth, sparse, teacher = scene()
        aligned, fitted = L.align_teacher(teacher, sparse)
        self.assertEqual(L.topological_loss(aligned, aligned, fitted).item(), 0.0)
        student = aligned.clone()
        student[:, :, 20:24, 5:9] -= 3.0  # a new basin: a nearer object the teacher does not see
        student.requires_grad_()
        loss = L.topological_loss(student, aligned, fitted)
        self.assertGreater(loss.item(), 0.5)
        loss.backward()
        self.assertTrue(torch.isfinite(student.grad).all())
        self.assertGreater(student.grad.abs().sum().item(), 0)
        # the diagram points are the map's values at gudhi's pixels: those of the pairs it reports
        import gudhi
        x = torch.rand(17, 23, dtype=torch.float64)
        cc = gudhi.CubicalComplex(top_dimensional_cells=x.numpy())
        cc.compute_persistence()
        pairs = L.persistence_pairs(x.numpy())
        for dim in (0, 1):
            ref = sorted((b, d) for k, (b, d) in cc.persistence() if k == dim and d != float("inf"))
            got = sorted(map(tuple, L.diagram(x, pairs[dim]).tolist()))
            self.assertEqual(got, ref)

    def test_total_loss_parts(self):
        depth, sparse, teacher = scene()
        student = (depth * 1.1).requires_grad_()
        loss, parts = L.total_loss(L.depth_pyramid(student), depth, teacher, sparse)
        self.assertEqual(sorted(parts), ["distill", "gt", "topo"])
        self.assertAlmostEqual(loss.item(), sum(L.WEIGHTS[k] * v.item() for k, v in parts.items()), places=10)
        loss.backward()
        self.assertTrue(torch.isfinite(student.grad).all())


class StudentTests(unittest.TestCase):
    def test_keys_are_dav2_plus_the_sparse_stem(self):
        for enc in hfd.ENCODERS:
            with self.subTest(encoder=enc):
                own = {k: tuple(v.shape) for k, v in hfd.HFDStudent(enc).state_dict().items()}
                teacher = {k: tuple(v.shape) for k, v in dav2.DepthAnythingV2(enc).state_dict().items()}
                dim = dav2.VIT[enc][0]
                self.assertEqual(own, {**teacher, "sparse_embed.proj.weight": (dim, 1, 14, 14),
                                       "sparse_embed.proj.bias": (dim,)})

    def test_untrained_stem_is_the_rgb_metric_model(self):
        # zero stem: the student is Depth Anything V2 with the metric models' sigmoid, x max_depth,
        # whatever the sparse depth
        torch.manual_seed(5)
        teacher = dav2.DepthAnythingV2("vits")
        with torch.no_grad():
            for v in teacher.parameters():
                v.normal_(0.0, 0.05)
        student = hfd.HFDStudent("vits", max_depth=20.0).load_teacher(teacher.state_dict()).double().eval()
        teacher.depth_head.scratch.output_conv2[3] = torch.nn.Sigmoid()
        teacher.double().eval()
        rgb = torch.rand(2, 3, 28, 42, dtype=torch.float64)
        depth, sparse, _ = scene(2, 28, 42)
        with torch.no_grad():
            got = student(rgb, sparse)
            self.assertTrue(torch.equal(got, student(rgb, torch.zeros_like(sparse))))
            torch.testing.assert_close(got, 20.0 * teacher(rgb), rtol=1e-14, atol=0)
            self.assertTrue(((got > 0) & (got < 20.0)).all())
            student.sparse_embed.proj.weight.normal_(0.0, 0.1)
            self.assertGreater((student(rgb, sparse) - got).abs().max().item(), 1e-3)

    def test_exports_generically_and_the_graph_computes_the_module(self):
        # exported at one size, interpreted (float64, depthc_torch.interpret) at another batch and size
        torch.manual_seed(8)
        student = hfd.HFDStudent("vits", max_depth=80.0)
        with torch.no_grad():
            for v in student.parameters():
                v.normal_(0.0, 0.05)
        student.float().eval()
        _, sparse, _ = scene(2, 42, 56, seed=9, dtype=torch.float32)
        rgb = torch.rand(2, 3, 42, 56)
        with tempfile.TemporaryDirectory() as tmp:
            path = os.path.join(tmp, "hfd.safetensors")
            doc = export(student, {"rgb": rgb[:1, :, :28, :42], "sparse_depth": sparse[:1, :, :28, :42]}, path)
            self.assertEqual([(i["name"], i["shape"]) for i in doc["inputs"]],
                             [("rgb", ["N", 3, "H", "W"]), ("sparse_depth", ["N", 1, "H", "W"])])
            self.assertEqual([(o["name"], o["shape"]) for o in doc["outputs"]], [("depth", ["N", 1, "H", "W"])])
            ops = {n["op"] for n in doc["nodes"]}
            self.assertTrue({"attention", "layer_norm", "linear", "pos_embed_interpolate", "sigmoid"} <= ops, ops)
            got = Model.load(path)({"rgb": rgb, "sparse_depth": sparse})["depth"]
        with torch.no_grad():
            want = student.double()(rgb.double(), sparse.double())
        err = ((got - want).norm() / want.norm()).item()
        self.assertLess(err, 1e-9)  # 7e-11: the graph holds the ImageNet mean / std as float32

    def test_load_teacher_refuses_other_state_dicts(self):
        student = hfd.HFDStudent("vits")
        with self.assertRaisesRegex(ValueError, "not a Depth Anything V2 vits state dict: 0 keys missing .* 168 unknown"):
            student.load_teacher(dav2.DepthAnythingV2("vitl").state_dict())  # 12 blocks of 14 tensors too many
        with self.assertRaisesRegex(ValueError, r"vits: wrong shapes: pretrained.cls_token \[1, 1, 768\]"):
            student.load_teacher(dav2.DepthAnythingV2("vitb").state_dict())  # ViT-B: the same keys
        with self.assertRaisesRegex(ValueError, "encoder 'vith'"):
            hfd.HFDStudent("vith")

    def test_one_training_step_lowers_the_loss(self):
        torch.manual_seed(6)
        student = hfd.HFDStudent("vits", max_depth=20.0)
        with torch.no_grad():
            for name, v in student.named_parameters():
                if not name.startswith("sparse_embed"):
                    v.normal_(0.0, 0.02)
        depth, sparse, teacher = scene(2, 28, 42, seed=7, dtype=torch.float32)
        rgb = torch.rand(2, 3, 28, 42)
        opt = torch.optim.Adam(student.parameters(), lr=1e-3)

        def loss_now():
            return L.total_loss(L.depth_pyramid(student(rgb, sparse)), depth, teacher, sparse, max_depth=20.0)

        before, parts = loss_now()
        self.assertTrue(all(torch.isfinite(v) and v > 0 for v in parts.values()), parts)
        opt.zero_grad()
        before.backward()
        stem = student.sparse_embed.proj.weight.grad
        self.assertTrue(stem is not None and stem.abs().sum() > 0, "no gradient reaches the zero stem")
        silent = [n for n, p in student.named_parameters()
                  if p.grad is None or not torch.isfinite(p.grad).all()]
        # in the checkpoints, never read by the forward (reference/dav2.py)
        unread = ["pretrained.mask_token"] + [f"depth_head.scratch.refinenet4.resConfUnit1.conv{i}.{p}"
                                              for i in (1, 2) for p in ("weight", "bias")]
        self.assertEqual(sorted(silent), sorted(unread))
        opt.step()
        with torch.no_grad():
            after, _ = loss_now()
        self.assertLess(after.item(), before.item())


def brute_w2(a, b):
    """W₂² by enumerating every partial matching of a to b (the rest to the diagonal)."""
    diag = lambda p: ((p[1] - p[0]) ** 2 / 2).item()  # noqa: E731
    best = float("inf")
    n, m = len(a), len(b)
    for k in range(min(n, m) + 1):
        for rows in itertools.combinations(range(n), k):
            for cols in itertools.permutations(range(m), k):
                cost = sum(((a[i] - b[j]) ** 2).sum().item() for i, j in zip(rows, cols))
                cost += sum(diag(a[i]) for i in range(n) if i not in rows)
                cost += sum(diag(b[j]) for j in range(m) if j not in cols)
                best = min(best, cost)
    return best


if __name__ == "__main__":
    unittest.main()
