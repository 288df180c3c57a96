#!/usr/bin/env python3
"""EIR-Net model files, fixtures and the NCNN-conf initialisation (reference/eirnet.py is the module).

    # a model file of one configuration (reference.eirnet.CONFIGS), random seeded weights or, with
    # --init-from, the NCNN-conf-shaped layers copied from an NCNN-conf state dict / checkpoint
    python3 weights-format/tools/eirnet.py -o eirnet.safetensors [--config final] [--width 32] [--seed 0]
        [--init-from ../shared/weights/official/ncnn_conf_l1_kitti.state_dict.safetensors]
    # whole-network fixtures of every configuration (tests/integration/eirnet.rs): input unpadded, expectation =
    # the float64 module on the input zero-padded at the bottom/right to a multiple of 8, cropped back
    python3 weights-format/tools/eirnet.py --fixtures DIR [--sizes 40x56,37x53] [--batch 2] [--configs a,b]
    # (the 352x1216 check: --sizes 352x1216 --batch 1 --init-from CKPT --input-png K1.png)
    # per-op parity fixtures of the re-aggregation (affinity_normalize + one cspn step, AS/AS*/TC)
    python3 weights-format/tools/eirnet.py --op-fixtures tests/fixtures

The model files are written by the generic exporter (``depthc_torch.export``, ``spatial_multiple`` 8).
Needs torch (and safetensors for --init-from of a .safetensors state dict).
"""

import argparse
import json
import os
import zlib

import torch
import torch.nn.functional as F

from depthc_models import checkpoints  # noqa: E402
from depthc_torch import export  # noqa: E402
from depthc_models import eirnet  # noqa: E402

TOLERANCE = 1e-5


def rel_l2(a, b):
    return float((a.double() - b.double()).norm() / b.double().norm().clamp_min(1e-300))


def sparse_input(n, h, w, seed):
    """A LiDAR-like input: 1–51 m at about 10 % of the pixels, 0 elsewhere."""
    g = torch.Generator().manual_seed(seed)
    d = torch.rand(n, 1, h, w, generator=g) * 50 + 1
    return d * (torch.rand(n, 1, h, w, generator=g) < 0.1)


def provenance(config, width, init_from=None):
    cfg = eirnet.CONFIGS[config] if isinstance(config, str) else config
    desc = (f"EIR-Net {config if isinstance(config, str) else ''} (re-aggregation {cfg['reaggregation']}, "
            f"DPF({cfg['dpf']}), point folding {'on' if cfg['folding'] else 'off'}, UNet width {width})")
    if init_from:
        return {"model": desc, "licence": "GPL-3.0",
                "source": f"reference/eirnet.py; NCNN-conf-shaped layers from {os.path.basename(init_from)}, "
                          "the rest seeded random (an untrained starting point)",
                "training_data": "none (NCNN-conf layers: KITTI depth completion train split)"}
    return {"model": desc, "licence": "MIT OR Apache-2.0", "source": "reference/eirnet.py, seeded random weights",
            "training_data": "none"}


def make(config="final", width=32, seed=0, init_from=None):
    """The float32 module of ``config`` with seeded random weights, the NCNN-conf-shaped tensors
    from ``init_from`` when given; returns (net, names copied)."""
    torch.manual_seed(seed)
    net = eirnet.random_init(eirnet.build(config, width), seed)
    copied = []
    if init_from:
        state = checkpoints.load_state_dict(init_from)
        if checkpoints.detect_arch(state) != "ncnn_conf":
            raise SystemExit(f"{init_from}: not an NCNN-conf state dict")
        w = int(state["conf_estimator.inc.conv.conv.0.weight"].shape[0])
        if w != width:
            raise SystemExit(f"{init_from}: UNet width {w}, the model has {width} (pass --width {w})")
        copied = eirnet.init_from_ncnn_conf(net, state)
    return net.float().eval(), copied


def write_model(path, config="final", width=32, seed=0, init_from=None):
    net, copied = make(config, width, seed, init_from)
    meta = {"depthc.eirnet": json.dumps({"config": config, "width": width, "seed": seed,
                                         "initialised_from": os.path.basename(init_from) if init_from else None,
                                         "initialised_tensors": copied})}
    doc = export(net, {"sparse_depth": checkpoints._example_depth(32, 48)}, path,
                 provenance=provenance(config, width, init_from), spatial_multiple=eirnet.SPATIAL_MULTIPLE,
                 extra_metadata=meta)
    return doc, copied


def _padded(x, m):
    h, w = x.shape[2:]
    ph, pw = -h % m, -w % m
    return F.pad(x, [0, pw, 0, ph]), (h, w)


def kitti_png(path, h, w):
    """A KITTI depth PNG (metres = value / 256), cropped bottom-centre to ``h × w``: [1, 1, h, w]."""
    import numpy as np
    from PIL import Image

    d = np.asarray(Image.open(path), dtype=np.float32) / 256.0
    top, left = d.shape[0] - h, (d.shape[1] - w) // 2
    if top < 0 or left < 0:
        raise SystemExit(f"{path}: {d.shape[0]}x{d.shape[1]} is smaller than {h}x{w}")
    return torch.from_numpy(np.ascontiguousarray(d[top:, left:left + w])).view(1, 1, h, w)


def write_fixture(path, config, width, n, h, w, seed, gate=0.1, init_from=None, input_png=None):
    """A fixture of ``config`` at ``n × 1 × h × w`` (random LiDAR-like input, or ``input_png``
    cropped, batch 1); the expectation is the float64 module on the input padded as ``depthc`` pads
    it (zeros at the bottom/right to a multiple of 8), cropped back."""
    net, _ = make(config, width, seed, init_from)
    x = kitti_png(input_png, h, w) if input_png else sparse_input(n, h, w, seed + 1)
    xp, _ = _padded(x, eirnet.SPATIAL_MULTIPLE)
    with torch.no_grad():
        out32 = {k: v[..., :h, :w] for k, v in net(xp).items()}
        out64 = {k: v[..., :h, :w] for k, v in net.double()(xp.double()).items()}
        net.float()
    errs = {k: rel_l2(out32[k], out64[k]) for k in out64}
    if any(e > TOLERANCE * gate for e in errs.values()):
        raise SystemExit(f"{path}: float32 PyTorch is {errs} from float64, over {gate} x the tolerance "
                         f"{TOLERANCE}: a float32 engine could not be held to it")
    desc = (f"EIR-Net {config} width {width}, input {list(x.shape)} padded to {list(xp.shape)}, "
            f"float32 PyTorch vs float64: " + ", ".join(f"{k} {e:.1e}" for k, e in errs.items()))
    extra = {"fixture.input.sparse_depth": x.numpy()}
    extra.update({f"fixture.expected.{k}": v.float().contiguous().numpy() for k, v in out64.items()})
    meta = {"depthc.fixture": json.dumps({"tolerance_rel_l2": TOLERANCE, "description": desc,
                                          "padded_to": list(xp.shape[2:])})}
    export(net, {"sparse_depth": checkpoints._example_depth(32, 48)}, path, provenance=provenance(config, width),
           spatial_multiple=eirnet.SPATIAL_MULTIPLE, extra_tensors=extra, extra_metadata=meta)
    return desc


class _ReAggregationOnly(torch.nn.Module):
    """The re-aggregation alone (``features``, ``confidence`` → re-aggregated confidence)."""

    def __init__(self, features, mode):
        super().__init__()
        self.reagg = eirnet.ReAggregation(features, mode)

    def forward(self, features, confidence):
        return self.reagg(features, confidence)


OP_CASES = [("AS", "as", 2, 13, 17, 5), ("AS*", "as_star", 2, 13, 17, 5), ("TC", "tc", 2, 13, 17, 5),
            ("AS", "as_1x1", 2, 1, 1, 3), ("AS*", "as_star_odd", 2, 7, 3, 7), ("TC", "tc_odd", 2, 3, 9, 3)]


def write_op_fixtures(out_dir):
    """``reaggregation__<case>.safetensors``: the re-aggregation of each rule on odd sizes, batch 2."""
    paths = []
    for mode, case, n, h, w, c in OP_CASES:
        name = f"reaggregation__{case}_b{n}_{h}x{w}"
        seed = zlib.crc32(name.encode())
        g = torch.Generator().manual_seed(seed)
        torch.manual_seed(seed)
        m = _ReAggregationOnly(c, mode).eval()
        with torch.no_grad():
            m.reagg.affinity.weight.copy_(torch.randn(m.reagg.affinity.weight.shape, generator=g) * 0.5)
            m.reagg.affinity.bias.copy_(torch.randn(m.reagg.affinity.bias.shape, generator=g) * 0.1)
        f = torch.randn(n, c, h, w, generator=g)
        conf = torch.rand(n, 1, h, w, generator=g)
        with torch.no_grad():
            out64 = m.double()(f.double(), conf.double())
            m.float()
            out32 = m(f, conf)
        e = rel_l2(out32, out64)
        assert e <= TOLERANCE / 10, (name, e)
        desc = (f"confidence re-aggregation {mode} ({eirnet.REAGGREGATION_MODES[mode]}): affinity_normalize "
                f"of a 3x3 conv of [{n},{c},{h},{w}] features, one cspn step of the confidence, relu")
        extra = {"fixture.input.features": f.numpy(), "fixture.input.confidence": conf.numpy(),
                 "fixture.expected.reaggregated": out64.float().numpy()}
        meta = {"depthc.fixture": json.dumps({"tolerance_rel_l2": TOLERANCE, "description": desc})}
        path = os.path.join(out_dir, f"{name}.safetensors")
        export(m, {"features": f, "confidence": conf}, path,
               provenance={"model": name, "licence": "MIT OR Apache-2.0"}, output_names=["reaggregated"],
               extra_tensors=extra, extra_metadata=meta)
        print(f"{os.path.getsize(path):7d} B  {name}")
        paths.append(path)
    return paths


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", help="model file to write")
    ap.add_argument("--config", default="final", choices=sorted(eirnet.CONFIGS))
    ap.add_argument("--width", type=int, default=32, help="confidence UNet width (NCNN-conf: 32)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the random weights")
    ap.add_argument("--init-from", help="NCNN-conf state dict (.safetensors) or checkpoint (.pth.tar)")
    ap.add_argument("--fixtures", help="write whole-network fixtures of every configuration to this folder")
    ap.add_argument("--sizes", default="40x56,37x53", help="HxW list for --fixtures")
    ap.add_argument("--batch", type=int, default=2)
    ap.add_argument("--configs", help="comma-separated configurations for --fixtures (default: all 8)")
    ap.add_argument("--input-png", help="--fixtures: a KITTI depth PNG (cropped bottom-centre) instead of random input")
    ap.add_argument("--gate", type=float, default=0.1,
                    help="refuse a fixture whose float32 PyTorch error exceeds this fraction of the tolerance")
    ap.add_argument("--op-fixtures", help="write the re-aggregation parity fixtures to this folder")
    a = ap.parse_args(argv)
    if a.op_fixtures:
        write_op_fixtures(a.op_fixtures)
    if a.fixtures:
        os.makedirs(a.fixtures, exist_ok=True)
        configs = a.configs.split(",") if a.configs else list(eirnet.CONFIGS)
        for size in a.sizes.split(","):
            h, w = (int(v) for v in size.split("x"))
            for config in configs:
                path = os.path.join(a.fixtures, f"eirnet__{config}__{h}x{w}.safetensors")
                desc = write_fixture(path, config, a.width, a.batch, h, w, zlib.crc32(f"{config}{h}x{w}".encode()),
                                     a.gate, a.init_from, a.input_png)
                print(f"{path}: {desc}", flush=True)
    if a.output:
        doc, copied = write_model(a.output, a.config, a.width, a.seed, a.init_from)
        print(f"{a.output}: EIR-Net {a.config}, {len(doc['nodes'])} nodes"
              + (f"; {len(copied)} tensors from {a.init_from}" if a.init_from else ""))
    if not (a.output or a.fixtures or a.op_fixtures):
        ap.error("give -o, --fixtures or --op-fixtures")


if __name__ == "__main__":
    main()
