"""The trainer on real frames (issue 22): every recipe trains 20 CPU steps on ../shared frames
(KITTI in the flat layout, NYU as NLSPN-style HDF5, range images of the KITTI object scans with
``depthc synth --range-image`` masks), its loss falls (mean of the last 5 steps below the first 5),
and the exported model.safetensors, run by ``depthc run``, reproduces the checkpoint's float64
PyTorch output on a held-back frame; ``--resume`` is bit-exact; bad input gets one clear error.

These runs prove that the recipes work, not that they give usable models (20 steps, batch 1, small
crops). Needs the depthc binary (``DEPTHC_BIN``; ``tests/integration/training.rs`` sets it) and ../shared.
"""

import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import unittest

import numpy as np
import torch
from PIL import Image

from depthc_models import load_checkpoint, recipes, train

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
SHARED = os.path.join(REPO, "..", "shared")
EXE = os.environ.get("DEPTHC_BIN")
REQUIRE = os.environ.get("DEPTHC_REQUIRE_SHARED") == "1"

# (recipe, dataset kind, crop, extra --set options). The HFD run uses a ViT-S teacher (the paper's
# is ViT-L, the recipe's default) to keep the CPU run short.
RUNS = [
    ("eirnet", "flat", (64, 96), []),
    ("nnnet-stage1", "flat", (64, 96), []),
    ("nnnet-stage2", "flat", (64, 96), []),
    ("m2g", "range", (64, 128), ["cnum=8"]),
    ("hfd-vits", "nyu", (56, 84), ["teacher_encoder=vits"]),
]


def _need():
    if not os.path.isdir(SHARED):
        if REQUIRE:
            raise AssertionError(f"{SHARED} is missing and DEPTHC_REQUIRE_SHARED=1")
        raise unittest.SkipTest("../shared not found")
    if not EXE:
        raise unittest.SkipTest("DEPTHC_BIN not set (tests/integration/training.rs runs these with the built binary)")


def kitti_flat(root, frames, h, w):
    """sparse/, gt/, rgb/ and calib.txt of ``frames`` bottom-centre cropped to h x w (so the random
    training crop of the same size is the frame), calib as a KITTI object P2 with cx, cy moved."""
    k = os.path.join(SHARED, "data", "kitti")
    for sub in ("sparse", "gt", "rgb"):
        os.makedirs(os.path.join(root, sub))
    top, left = 375 - h, (1242 - w) // 2
    for f in frames:
        for sub, src in (("sparse", "velodyne_raw"), ("gt", "groundtruth"), ("rgb", "image")):
            im = np.asarray(Image.open(os.path.join(k, src, f + ".png")))
            Image.fromarray(np.ascontiguousarray(im[top:top + h, left:left + w])).save(os.path.join(root, sub, f + ".png"))
    fx, cx, cy = 721.5377, 609.5593 - left, 172.854 - top
    with open(os.path.join(root, "calib.txt"), "w") as c:
        c.write(f"P2: {fx} 0 {cx} 44.85728 0 {fx} {cy} 0.2163791 0 0 1 0.002745884\n")
    return root


def nyu_h5(root, split, frames):
    import h5py

    d = os.path.join(root, split, "scene_0001")
    os.makedirs(d)
    for f in frames:
        depth = np.asarray(Image.open(os.path.join(SHARED, "data", "nyu", f"depth_{f}.png"))).astype(np.float32) / 1000.0
        rgb = np.asarray(Image.open(os.path.join(SHARED, "data", "nyu", f"rgb_{f}.jpg")).convert("RGB"))
        with h5py.File(os.path.join(d, f"{f}.h5"), "w") as h:
            h["rgb"] = np.ascontiguousarray(rgb.transpose(2, 0, 1))
            h["depth"] = depth
    return root


def range_scans(root, stems):
    os.makedirs(os.path.join(root, "velodyne"))
    os.makedirs(os.path.join(root, "masks"))
    synth = os.path.join(root, "synth")
    subprocess.run([EXE, "synth", "--range-image", "--frames", str(len(stems)), "-o", synth], check=True,
                   capture_output=True)
    masks = sorted(os.listdir(os.path.join(synth, "masks")))
    for stem, m in zip(stems, masks):
        shutil.copy(os.path.join(SHARED, "data", "lidar", "velodyne", stem + ".bin"), os.path.join(root, "velodyne"))
        shutil.copy(os.path.join(synth, "masks", m), os.path.join(root, "masks", stem + ".png"))
    shutil.rmtree(synth)
    return root


def make_data(tmp, kind, crop):
    """(training root, held-back root)."""
    h, w = crop
    if kind == "flat":
        return (kitti_flat(os.path.join(tmp, "train"), ["K1"], h, w),
                kitti_flat(os.path.join(tmp, "held"), ["K3"], h, w))
    if kind == "nyu":
        root = os.path.join(tmp, "nyu")
        nyu_h5(root, "train", ["00000", "00050"])
        nyu_h5(root, "val", ["00100"])
        return root, root
    return range_scans(os.path.join(tmp, "train"), ["000003"]), range_scans(os.path.join(tmp, "held"), ["000006"])


def log_lines(out):
    with open(os.path.join(out, "log.jsonl")) as f:
        return [json.loads(line) for line in f]


def held_back_error(out, kind, held_root, crop):
    """Max rel L2 over the outputs: depthc run of model.safetensors vs the checkpoint in float64."""
    net, recipe = load_checkpoint(os.path.join(out, "checkpoint.pt"))
    ds = train.build_dataset(recipe, kind, held_root, crop, train=False)
    item = {k: v.unsqueeze(0) for k, v in ds[0].items() if torch.is_tensor(v)}
    m = recipe.prepare_export(net).double()
    with torch.no_grad():
        want = m(*(item[k].double() for k in recipe.inputs))
    if torch.is_tensor(want):
        want = {"depth": want}
    with tempfile.TemporaryDirectory() as tmp:
        got = train.run_engine(EXE, os.path.join(out, "model.safetensors"), {k: item[k] for k in recipe.inputs}, tmp)
    def sel(t, k):
        # range images: where the mask is (elsewhere the output is the input, copied); the window
        # holds masked pixels (data.MaskedCrop)
        if "dynamic_mask" not in item:
            return t
        m = (item["dynamic_mask"] > 0.5).expand(t.shape[0], t.shape[1], *t.shape[2:])
        assert int(m.sum()) > 0, f"{k}: nothing masked in the held-back window"
        return t[m]

    # (an all-zero reference, as a saturated output under the mask can be after 20 steps: the
    # absolute difference)
    errs = {k: float((sel(got[k].double(), k) - sel(want[k], k)).norm() / max(float(sel(want[k], k).norm()), 1.0)
                     if float(sel(want[k], k).norm()) == 0 else
                     (sel(got[k].double(), k) - sel(want[k], k)).norm() / sel(want[k], k).norm())
            for k in got if k in want}
    assert errs, f"no common outputs: engine {sorted(got)}, PyTorch {sorted(want)}"
    return errs


class EveryRecipeTrains(unittest.TestCase):
    def setUp(self):
        _need()

    def test_every_recipe_is_run_here(self):
        self.assertEqual({r for r, *_ in RUNS} | {"hfd-vitb", "hfd-vitl"}, set(recipes.NAMES))

    def run_recipe(self, name, kind, crop, sets, extra=()):
        with tempfile.TemporaryDirectory() as tmp:
            root, held = make_data(tmp, kind, crop)
            out = os.path.join(tmp, "out")
            args = [name, "--data", root, "--dataset", kind, "--out", out, "--steps", "20", "--batch", "1",
                    "--crop", f"{crop[0]}x{crop[1]}", "--no-progress", "--checkpoint-every", "20",
                    "--val", held, "--val-every", "20", "--val-frames", "1"]
            for s in sets:
                args += ["--set", s]
            args += list(extra)
            torch.set_num_threads(2)
            train.train(args)
            lines = [r for r in log_lines(out) if "loss" in r]
            self.assertEqual([r["step"] for r in lines], list(range(1, 21)))
            first, last = np.mean([r["loss"] for r in lines[:5]]), np.mean([r["loss"] for r in lines[-5:]])
            print(f"{name}: mean loss of steps 1-5 {first:.5g}, 16-20 {last:.5g}", file=sys.stderr)
            self.assertLess(last, first, f"{name}: the loss did not fall: {[r['loss'] for r in lines]}")
            # the validation at the end: the exported file through depthc run and depthc eval
            val = [r["validation"] for r in log_lines(out) if "validation" in r]
            self.assertEqual(len(val), 1, f"{name}: validations {val}")
            print(f"{name}: validation {json.dumps(val[0])}", file=sys.stderr)
            self.assertEqual(val[0]["frames"], 1)
            self.assertLessEqual(val[0]["engine_vs_pytorch_rel_l2"], 1e-4)  # float32 PyTorch
            for who in ("engine", "pytorch"):
                self.assertIn(who, val[0], f"{name}: no depthc eval figures")
            errs = held_back_error(out, kind, held, crop)
            print(f"{name}: engine vs float64 PyTorch on the held-back frame, rel L2 {errs}", file=sys.stderr)
            for k, e in errs.items():
                self.assertLessEqual(e, 1e-5, f"{name}: output {k}")

    def test_eirnet(self):
        self.run_recipe(*RUNS[0])

    def test_nnnet_stage1(self):
        self.run_recipe(*RUNS[1])

    def test_nnnet_stage2(self):
        self.run_recipe(*RUNS[2])

    def test_m2g(self):
        self.run_recipe(*RUNS[3])

    def test_hfd_vits(self):
        self.run_recipe(*RUNS[4])


class Resume(unittest.TestCase):
    def setUp(self):
        _need()

    def test_two_times_five_steps_resumed_equal_ten(self):
        crop = (64, 96)
        with tempfile.TemporaryDirectory() as tmp:
            root = kitti_flat(os.path.join(tmp, "train"), ["K1", "K3"], *crop)
            common = ["eirnet", "--data", root, "--dataset", "flat", "--batch", "1", "--crop", "64x96",
                      "--no-progress", "--checkpoint-every", "5", "--set", "width=8"]
            a, b = os.path.join(tmp, "a"), os.path.join(tmp, "b")
            train.train(common + ["--out", a, "--steps", "10"])
            train.train(common + ["--out", b, "--steps", "5"])
            train.train(common + ["--out", b, "--steps", "10", "--resume"])
            sa = torch.load(os.path.join(a, "checkpoint.pt"), weights_only=False)
            sb = torch.load(os.path.join(b, "checkpoint.pt"), weights_only=False)
            self.assertEqual(sa["step"], 10)
            self.assertEqual(sb["step"], 10)
            for k, v in sa["model"].items():
                self.assertTrue(torch.equal(v, sb["model"][k]), f"{k} differs after resuming")
            self.assertEqual([r["loss"] for r in log_lines(a)], [r["loss"] for r in log_lines(b)])
            # and it must be able to differ: another seed gives other weights
            c = os.path.join(tmp, "c")
            train.train(common + ["--out", c, "--steps", "10", "--seed", "1"])
            sc = torch.load(os.path.join(c, "checkpoint.pt"), weights_only=False)
            self.assertFalse(all(torch.equal(v, sc["model"][k]) for k, v in sa["model"].items()))


    def test_a_killed_run_resumes_from_its_last_checkpoint(self):
        """Done-when 3: a run killed (SIGKILL) between checkpoints, resumed with ``--resume``, ends
        with the weights and the log of a run that was never stopped."""
        with tempfile.TemporaryDirectory() as tmp:
            root = kitti_flat(os.path.join(tmp, "train"), ["K1", "K3"], 64, 96)
            cmd = [sys.executable, "-m", "depthc_models.train", "eirnet", "--data", root, "--dataset", "flat",
                   "--batch", "1", "--crop", "64x96", "--no-progress", "--checkpoint-every", "2", "--set", "width=8"]
            a, b = os.path.join(tmp, "a"), os.path.join(tmp, "b")
            # all three runs are processes of their own, so all have torch's default thread count
            subprocess.run(cmd + ["--out", a, "--steps", "12"], check=True, capture_output=True)
            proc = subprocess.Popen(cmd + ["--out", b, "--steps", "100000"], stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL)
            ck = os.path.join(b, "checkpoint.pt")
            deadline = time.time() + 600
            def logged_steps():
                try:
                    with open(os.path.join(b, "log.jsonl")) as f:
                        return max([json.loads(line)["step"] for line in f if line.endswith("\n")] or [0])
                except (OSError, ValueError):
                    return 0

            import signal

            try:  # killed once the log is past a checkpoint of step >= 4: those steps are taken again
                while proc.poll() is None and time.time() < deadline:
                    proc.send_signal(signal.SIGSTOP)  # the files hold still while they are read
                    saved = torch.load(ck, weights_only=False)["step"] if os.path.exists(ck) else 0
                    if saved >= 4 and logged_steps() > saved:
                        break
                    proc.send_signal(signal.SIGCONT)
                    time.sleep(0.02)
            finally:
                proc.kill()
                proc.wait()
            killed_at = torch.load(ck, weights_only=False)["step"]
            logged = max(r["step"] for r in log_lines(b) if "step" in r)
            print(f"killed with checkpoint step {killed_at}, log at step {logged}", file=sys.stderr)
            self.assertTrue(4 <= killed_at < logged < 12, f"checkpoint step {killed_at}, log step {logged}: "
                            "not killed between two checkpoints")
            subprocess.run(cmd + ["--out", b, "--steps", "12", "--resume"], check=True, capture_output=True)
            sa = torch.load(os.path.join(a, "checkpoint.pt"), weights_only=False)
            sb = torch.load(ck, weights_only=False)
            self.assertEqual(sb["step"], 12)
            for k, v in sa["model"].items():
                self.assertTrue(torch.equal(v, sb["model"][k]), f"{k} differs after the kill and resume")
            self.assertEqual([(r["step"], r["loss"]) for r in log_lines(a)],
                             [(r["step"], r["loss"]) for r in log_lines(b)])


class Distributed(unittest.TestCase):
    """Done-when 6: ``torchrun --nproc_per_node 2`` (gloo, CPU), batch 1 per process, gives the
    weights of one process with batch 2. The recipe is m2g: it has no BatchNorm (under DDP a
    BatchNorm's statistics are per process, the one difference left by construction: README,
    "Training"); its masked means are normalised over the global batch (``losses.masked_mean``) and
    its discriminator, outside DDP, has its gradients averaged by hand."""

    def setUp(self):
        _need()

    def test_two_processes_equal_one_with_the_doubled_batch(self):
        with tempfile.TemporaryDirectory() as tmp:
            root = range_scans(os.path.join(tmp, "train"), ["000003", "000006"])
            args = ["m2g", "--data", root, "--dataset", "range", "--crop", "64x128", "--steps", "10",
                    "--no-progress", "--checkpoint-every", "10", "--set", "cnum=8"]
            env = dict(os.environ, OMP_NUM_THREADS="1")
            train_py = [sys.executable, "-m", "depthc_models.train"]
            torchrun = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
                        "-m", "depthc_models.train"]
            runs = {"one process, batch 2": train_py + args + ["--batch", "2"],
                    "two processes, batch 1 each": torchrun + args + ["--batch", "1"],
                    "one process, batch 1": train_py + args + ["--batch", "1"]}
            weights = {}
            for k, (label, cmd) in enumerate(runs.items()):
                out = os.path.join(tmp, f"run{k}")
                res = subprocess.run(cmd + ["--out", out], env=env, capture_output=True, text=True)
                self.assertEqual(res.returncode, 0, f"{label}: {res.stderr[-3000:]}")
                weights[label] = torch.load(os.path.join(out, "checkpoint.pt"), weights_only=False)["model"]
            torch.manual_seed(0)  # the trainer's default seed: its initial weights
            init = recipes.get("m2g", cnum=8).build().state_dict()

            def moved(a, b):
                """|a − b| over how far training moved the weights from their initial values."""
                num = sum(float((a[k].double() - b[k].double()).norm() ** 2) for k in init)
                den = sum(float((a[k].double() - init[k].double()).norm() ** 2) for k in init)
                return (num / den) ** 0.5

            one2, two1, one1 = (weights[k] for k in runs)
            same, other = moved(one2, two1), moved(one2, one1)
            print(f"DDP 2 x batch 1 vs 1 x batch 2: {same:.2e} of the training displacement; "
                  f"1 x batch 1 vs 1 x batch 2: {other:.2e}", file=sys.stderr)
            self.assertLess(same, 1e-3)
            self.assertGreater(other, 1e-2, "half the batch should give other weights")


class BadInput(unittest.TestCase):
    def run_main(self, args):
        res = subprocess.run([sys.executable, "-m", "depthc_models.train"] + args, capture_output=True, text=True)
        self.assertEqual(res.returncode, 2, res.stderr)
        self.assertNotIn("Traceback", res.stderr)
        return res.stderr

    def test_errors_name_the_problem(self):
        with tempfile.TemporaryDirectory() as tmp:
            self.assertIn("no-such-recipe", self.run_main(["no-such-recipe", "--data", tmp, "--out", tmp]))
            missing = os.path.join(tmp, "missing")
            self.assertIn(missing, self.run_main(["eirnet", "--data", missing, "--out", tmp]))
            empty = os.path.join(tmp, "empty")
            os.makedirs(os.path.join(empty, "sparse"))
            os.makedirs(os.path.join(empty, "gt"))
            self.assertIn(empty, self.run_main(["eirnet", "--data", empty, "--dataset", "flat", "--out", tmp]))

    def test_list(self):
        res = subprocess.run([sys.executable, "-m", "depthc_models.train", "--list"], capture_output=True, text=True)
        self.assertEqual(res.returncode, 0, res.stderr)
        for name in recipes.NAMES:
            self.assertIn(name, res.stdout)


if __name__ == "__main__":
    unittest.main()
