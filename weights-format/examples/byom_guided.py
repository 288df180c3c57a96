#!/usr/bin/env python3
"""Bring your own model: a small RGB-guided depth-completion network that is in no paper, built from
standard PyTorch layers plus one depthc layer, trained for a few steps on ``depthc synth`` frames,
exported with ``depthc_torch.export`` and run with ``depthc run`` and ``depthc complete``.

    cargo build --release
    python3 weights-format/examples/byom_guided.py --depthc target/release/depthc --work /tmp/byom

Steps (each prints what it did): synthesise frames; train ``TinyGuidedNet`` on random 96×160 crops;
export it; ``depthc run`` one frame and compare with PyTorch on the same input (they must agree to
float rounding); ``depthc complete`` the folder with ``--rgb`` and ``--calib`` and ``depthc eval`` the
result against the synthetic ground truth. ``tests/integration/byom.rs`` runs this script. Needs torch, numpy,
Pillow and safetensors.
"""

import argparse
import json
import os
import subprocess

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from PIL import Image

from depthc_torch import NConv2d, export  # noqa: E402

REF_FOCAL = 721.5377  # KITTI's: depth is normalised by fx / REF_FOCAL so the net is camera-independent


class TinyGuidedNet(nn.Module):
    """A user's network. Depth branch: a normalised convolution (depthc layer) densifies the sparse
    input and gives a confidence. Colour branch: two convolutions, the second at half resolution,
    upsampled back. Fusion: concatenation, conv-BN-ReLU, and a residual correction of the
    densified depth. ``intrinsics`` (fx, fy, cx, cy) [N, 4] make the depth focal-normalised."""

    def __init__(self, width=7):
        super().__init__()
        self.nconv = NConv2d(1, 3, 5, padding=2)
        self.rgb1 = nn.Conv2d(3, width, 3, padding=1)
        self.rgb2 = nn.Conv2d(width, width, 3, stride=2, padding=1)
        self.fuse = nn.Conv2d(3 + 3 + width, width, 3, padding=1)
        self.bn = nn.BatchNorm2d(width)
        self.out = nn.Conv2d(width, 1, 3, padding=1)

    def forward(self, sparse_depth, rgb, intrinsics):
        scale = intrinsics[:, 0:1].view(-1, 1, 1, 1) / REF_FOCAL    # [N, 1, 1, 1]
        d = sparse_depth / scale
        valid = (sparse_depth > 0).float()
        x, c = self.nconv(d, valid)
        g = F.relu(self.rgb1(rgb))
        g = F.relu(self.rgb2(g))
        g = F.interpolate(g, size=sparse_depth.shape[2:], mode="bilinear", align_corners=False)
        f = F.relu(self.bn(self.fuse(torch.cat([x / 80.0, c, g], 1))))
        dense = x[:, 0:1] + 10.0 * torch.tanh(self.out(f))
        return {"depth": F.relu(dense) * scale, "confidence": c[:, 0:1]}


def read_depth(path):
    return np.asarray(Image.open(path), dtype=np.float32) / 256.0


def read_rgb(path):
    return np.asarray(Image.open(path).convert("RGB"), dtype=np.float32).transpose(2, 0, 1) / 255.0


def read_intrinsics(calib):
    vals = {}
    with open(calib) as f:
        for line in f:
            if ":" in line and not line.startswith("#"):
                k, v = line.split(":", 1)
                vals[k.strip()] = v.split()
    return [float(vals[k][0]) for k in ("fx", "fy", "cx", "cy")]


def run(cmd, env=None):
    print("$ " + " ".join(cmd), flush=True)
    out = subprocess.run(cmd, capture_output=True, text=True, env=None if env is None else {**os.environ, **env})
    if out.returncode != 0:
        raise SystemExit(f"{cmd[0]} failed ({out.returncode}):\n{out.stdout}\n{out.stderr}")
    return out.stdout + out.stderr


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--depthc", required=True, help="the depthc binary")
    ap.add_argument("--work", required=True, help="working folder (frames, model, outputs)")
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--steps", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--every-variant", action="store_true",
                    help="also compare depthc run with PyTorch with each kernel variant the tuner could pick forced")
    a = ap.parse_args()
    torch.manual_seed(a.seed)
    frames = os.path.join(a.work, "frames")
    run([a.depthc, "synth", "-o", frames, "--frames", str(a.frames), "--seed", str(a.seed + 1)])
    stems = sorted(os.path.splitext(n)[0] for n in os.listdir(os.path.join(frames, "velodyne_raw")))
    k = read_intrinsics(os.path.join(frames, "calib.txt"))
    data = [(read_depth(os.path.join(frames, "velodyne_raw", s + ".png")),
             read_rgb(os.path.join(frames, "image", s + ".png")),
             read_depth(os.path.join(frames, "groundtruth", s + ".png"))) for s in stems]

    # 1. train a few steps on random crops (L1 on pixels with ground truth)
    net = TinyGuidedNet()
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    rng = np.random.default_rng(a.seed)
    h, w = data[0][0].shape
    losses = []
    net.train()
    for step in range(a.steps):
        batch = []
        for _ in range(2):
            sd, im, gt = data[rng.integers(len(data))]
            y, x = rng.integers(h // 3, h - 96), rng.integers(0, w - 160)
            batch.append((sd[None, y:y + 96, x:x + 160], im[:, y:y + 96, x:x + 160], gt[None, y:y + 96, x:x + 160],
                          [k[0], k[1], k[2] - x, k[3] - y]))
        sd, im, gt = (torch.from_numpy(np.stack([b[i] for b in batch])) for i in range(3))
        kk = torch.tensor([b[3] for b in batch], dtype=torch.float32)
        pred = net(sd, im, kk)["depth"]
        m = gt > 0
        loss = (pred - gt).abs()[m].mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    first, last = np.mean(losses[:5]), np.mean(losses[-5:])
    print(f"trained {a.steps} steps: L1 {first:.3f} m -> {last:.3f} m (mean of the first / last five steps)")
    net.eval()

    # 2. export (the example tensors fix nothing but channel counts: N, H, W stay symbolic)
    model = os.path.join(a.work, "tiny_guided.safetensors")
    ex = {"sparse_depth": torch.zeros(1, 1, 64, 96), "rgb": torch.zeros(1, 3, 64, 96),
          "intrinsics": torch.tensor([k], dtype=torch.float32)}
    export(net, ex, model, provenance={"model": "TinyGuidedNet (bring-your-own-model example)",
                                        "licence": "MIT OR Apache-2.0", "training_data": "depthc synth frames",
                                        "input_conventions": {"crop": "none"}})
    print(run([a.depthc, "info", model]).strip().splitlines()[0])

    # 3. depthc run on the first frame vs PyTorch on the same input
    s0 = stems[0]
    out = os.path.join(a.work, "run.safetensors")
    from safetensors.numpy import load_file, save_file

    kfile = os.path.join(a.work, "intrinsics.safetensors")
    save_file({"intrinsics": np.array([k], dtype=np.float32)}, kfile)
    run([a.depthc, "run", model, "--input", f"sparse_depth={frames}/velodyne_raw/{s0}.png",
         "--input", f"rgb={frames}/image/{s0}.png", "--input", f"intrinsics={kfile}", "-o", out])

    got = load_file(out)["depth"]
    with torch.no_grad():
        want = net(torch.from_numpy(data[0][0][None, None]), torch.from_numpy(data[0][1][None]),
                   torch.tensor([k], dtype=torch.float32))["depth"].numpy()
    diff = np.abs(got - want)
    print(f"depthc run vs PyTorch on {s0}: max |diff| {diff.max() * 1e3:.4f} mm, mean {diff.mean() * 1e3:.5f} mm")
    if not diff.max() < 1e-3:
        raise SystemExit("depthc run and PyTorch disagree by more than 1 mm")
    if a.every_variant:
        # What `depthc info` lists as offered (every node built as for tuning), each forced in turn.
        h, w = got.shape[-2:]
        listing = run([a.depthc, "info", model, "--size", f"{h}x{w}"], env={"DEPTHC_TUNE_VARIANT": "default"})
        offered = [l.split(":", 1)[1].strip().split(", ") for l in listing.splitlines()
                   if l.startswith("kernel variants offered:")]
        variants = offered[0] if offered else []
        for v in variants:
            # Some node runs it (`depthc info` lists what each node runs, forced included).
            chosen = run([a.depthc, "info", model, "--size", f"{h}x{w}"], env={"DEPTHC_TUNE_VARIANT": v})
            if f" {v} x" not in chosen:
                raise SystemExit(f"variant {v} is offered but no node runs it when forced:\n{chosen}")
            vout = os.path.join(a.work, f"run_{v}.safetensors")
            run([a.depthc, "run", model, "--input", f"sparse_depth={frames}/velodyne_raw/{s0}.png",
                 "--input", f"rgb={frames}/image/{s0}.png", "--input", f"intrinsics={kfile}", "-o", vout],
                env={"DEPTHC_TUNE_VARIANT": v})
            d = np.abs(load_file(vout)["depth"] - want)
            same = "bit-identical to" if np.array_equal(load_file(vout)["depth"], got) else "differs from"
            print(f"depthc run [variant {v}] vs PyTorch: max |diff| {d.max() * 1e3:.4f} mm ({same} the default kernels)")
            if not d.max() < 1e-3:
                raise SystemExit(f"with variant {v}, depthc run and PyTorch disagree by more than 1 mm")
        print(f"every kernel variant forced: {len(variants)} ({', '.join(variants)})")

    # 4. complete the folder with colour and calibration, then score it
    done = os.path.join(a.work, "completed")
    print(run([a.depthc, "complete", os.path.join(frames, "velodyne_raw"), "-o", done, "--model", model,
               "--rgb", os.path.join(frames, "image"), "--calib", os.path.join(frames, "calib.txt")]).strip())
    report = run([a.depthc, "eval", "--pred", done, "--gt", os.path.join(frames, "groundtruth"), "--json"])
    summary = json.loads(report[report.index("{"):])
    mae = summary.get("mean", summary).get("mae_mm", None) if isinstance(summary, dict) else None
    print(f"depthc eval: {json.dumps(summary.get('mean', summary))[:300]}")
    written = sorted(os.listdir(done))
    print(f"completed {len([n for n in written if n.endswith('.png')])} frames into {done}")
    if mae is not None:
        print(f"MAE {mae:.1f} mm")


if __name__ == "__main__":
    main()
