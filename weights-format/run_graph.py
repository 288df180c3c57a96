#!/usr/bin/env python3
"""An independent PyTorch interpreter of depthc model files (SPEC.md), evaluating in float64.

    # compare a converted model against goldens (pred -> depth, pred_conf -> confidence,
    # input_conf -> input_confidence)
    python3 weights-format/run_graph.py MODEL.safetensors --golden G1.safetensors [G2 ...]
    # check fixtures (inputs fixture.input.*, expectations fixture.expected.*)
    python3 weights-format/run_graph.py --fixtures tests/fixtures/*.safetensors

It reads only the JSON graph and the tensors, and implements each op from the SPEC text with torch
functional ops; it shares no code with the exporter or with reference/. Needs torch.
"""

import argparse
import json
import sys
from collections import deque

import numpy as np
import torch
import torch.nn.functional as F
from safetensors import safe_open

GOLDEN_TO_OUTPUT = {"pred": "depth", "pred_conf": "confidence", "input_conf": "input_confidence"}


class RunError(RuntimeError):
    pass


def _two(v, default):
    v = default if v is None else v
    if isinstance(v, (int, float)):
        return [v, v]
    if len(v) != 2:
        raise RunError(f"expected a pair, got {v!r}")
    return list(v)


def _softplus(x, beta, threshold):
    bx = x * beta
    return torch.where(bx > threshold, x, torch.log1p(torch.exp(torch.minimum(bx, torch.tensor(threshold, dtype=x.dtype)))) / beta)


def _nearest(x, oh, ow):
    h, w = x.shape[-2:]
    iy = torch.div(torch.arange(oh) * h, oh, rounding_mode="floor")
    ix = torch.div(torch.arange(ow) * w, ow, rounding_mode="floor")
    return x.index_select(2, iy).index_select(3, ix)


def _bilinear_axis(n_in, n_out, align_corners):
    dst = torch.arange(n_out, dtype=torch.float64)
    if align_corners:
        src = dst * ((n_in - 1) / (n_out - 1)) if n_out > 1 else torch.zeros_like(dst)
    else:
        src = torch.clamp((dst + 0.5) * (n_in / n_out) - 0.5, min=0.0)
    i0 = torch.clamp(torch.floor(src).long(), max=n_in - 1)
    i1 = torch.clamp(i0 + 1, max=n_in - 1)
    return i0, i1, src - i0.double()


def _bilinear(x, sh, sw, align_corners):
    h, w = x.shape[-2:]
    y0, y1, ly = _bilinear_axis(h, h * sh, align_corners)
    x0, x1, lx = _bilinear_axis(w, w * sw, align_corners)
    ly = ly.to(x.dtype).view(1, 1, -1, 1)
    lx = lx.to(x.dtype).view(1, 1, 1, -1)
    rows = x.index_select(2, y0) * (1 - ly) + x.index_select(2, y1) * ly
    return rows.index_select(3, x0) * (1 - lx) + rows.index_select(3, x1) * lx


def _conf_max_pool(x, c, kernel, stride, conf_scale):
    kh, kw = kernel
    sh, sw = stride
    n, ch, h, w = c.shape
    oh, ow = (h - kh) // sh + 1, (w - kw) // sw + 1
    best_c = None
    best_x = None
    for dy in range(kh):          # row-major window order; strict '>' keeps the first maximum
        for dx in range(kw):
            cv = c[:, :, dy:dy + sh * (oh - 1) + 1:sh, dx:dx + sw * (ow - 1) + 1:sw]
            xv = x[:, :, dy:dy + sh * (oh - 1) + 1:sh, dx:dx + sw * (ow - 1) + 1:sw]
            if best_c is None:
                best_c, best_x = cv.clone(), xv.clone()
            else:
                take = cv > best_c
                best_c = torch.where(take, cv, best_c)
                best_x = torch.where(take, xv, best_x)
    return best_x, best_c * conf_scale


def run_node(node, env, params):
    op = node["op"]
    a = node.get("attrs", {})
    p = {role: params[name] for role, name in node.get("params", {}).items()}
    xs = [env[t] for t in node["inputs"]]
    if op == "conv2d":
        y = F.conv2d(xs[0], p["weight"], p.get("bias"), _two(a.get("stride"), 1), _two(a.get("padding"), 0),
                     _two(a.get("dilation"), 1), a.get("groups", 1))
        act = a.get("activation", "none")
        if act == "relu":
            y = torch.relu(y)
        elif act == "sigmoid":
            y = torch.sigmoid(y)
        elif act == "softplus":
            y = _softplus(y, a.get("softplus_beta", 1.0), a.get("softplus_threshold", 20.0))
        elif act != "none":
            raise RunError(f"{node['name']}: activation {act!r}")
        return [y]
    if op == "batch_norm":
        v = lambda t: t.view(1, -1, 1, 1)  # noqa: E731
        return [(xs[0] - v(p["running_mean"])) / torch.sqrt(v(p["running_var"]) + a.get("eps", 1e-5))
                * v(p["weight"]) + v(p["bias"])]
    if op == "nconv2d":
        x, c = xs
        w = p["weight"]
        kw = dict(stride=_two(a.get("stride"), 1), padding=_two(a.get("padding"), 0),
                  dilation=_two(a.get("dilation"), 1))
        den = F.conv2d(c, w, None, **kw)
        num = F.conv2d(x * c, w, None, **kw)
        xo = num / (den + a.get("eps", 1e-20)) + p["bias"].view(1, -1, 1, 1)
        return [xo, den / w.sum(dim=(1, 2, 3)).view(1, -1, 1, 1)]
    if op == "conf_max_pool2d":
        return list(_conf_max_pool(xs[0], xs[1], _two(a.get("kernel"), 2), _two(a.get("stride"), 2),
                                   a.get("conf_scale", 1.0)))
    if op == "max_pool2d":
        k = _two(a.get("kernel"), 2)
        return [F.max_pool2d(xs[0], k, _two(a.get("stride"), k), _two(a.get("padding"), 0))]
    if op == "upsample_nearest":
        h, w = xs[0].shape[-2:]
        if len(xs) == 2:
            oh, ow = xs[1].shape[-2:]
        elif "size" in a:
            oh, ow = a["size"]
        else:
            sh, sw = _two(a.get("scale"), 1)
            oh, ow = h * sh, w * sw
        return [_nearest(xs[0], oh, ow)]
    if op == "upsample_bilinear":
        sh, sw = _two(a.get("scale"), 2)
        return [_bilinear(xs[0], sh, sw, bool(a.get("align_corners", False)))]
    if op == "pad":
        x = xs[0]
        if len(xs) == 2:
            if "pads" in a:
                raise RunError(f"{node['name']}: pad with 'like' and 'pads'")
            dh = xs[1].shape[-2] - x.shape[-2]
            dw = xs[1].shape[-1] - x.shape[-1]
            top, bottom, left, right = dh // 2, dh - dh // 2, dw // 2, dw - dw // 2
        else:
            top, bottom, left, right = a.get("pads", [0, 0, 0, 0])
        return [F.pad(x, (left, right, top, bottom), value=a.get("value", 0.0))]
    if op == "concat":
        if a.get("axis", 1) != 1:
            raise RunError(f"{node['name']}: concat axis must be 1")
        return [torch.cat(xs, 1)]
    if op in ("add", "sub", "mul", "div"):
        if xs[0].dim() != xs[1].dim():
            raise RunError(f"{node['name']}: ranks differ")
        return [getattr(torch, op)(xs[0], xs[1])]
    if op == "relu":
        return [torch.relu(xs[0])]
    if op == "sigmoid":
        return [torch.sigmoid(xs[0])]
    if op == "softplus":
        return [_softplus(xs[0], a.get("beta", 1.0), a.get("threshold", 20.0))]
    if op == "greater":
        return [(xs[0] > a.get("value", 0.0)).to(xs[0].dtype)]
    if op == "scale":
        return [xs[0] * a.get("factor", 1.0) + a.get("offset", 0.0)]
    raise RunError(f"{node['name']}: unknown op {op!r}")


def topo_order(doc):
    producer = {i["name"]: None for i in doc["inputs"]}
    for n in doc["nodes"]:
        for t in n["outputs"]:
            if t in producer:
                raise RunError(f"tensor {t!r} produced twice")
            producer[t] = n["name"]
    pending = {n["name"]: {producer[t] for t in n["inputs"] if producer.get(t)} for n in doc["nodes"]}
    for n in doc["nodes"]:
        for t in n["inputs"]:
            if t not in producer:
                raise RunError(f"{n['name']}: reads {t!r}, which nothing produces")
    by_name = {n["name"]: n for n in doc["nodes"]}
    users = {name: [] for name in by_name}
    for name, deps in pending.items():
        for d in deps:
            users[d].append(name)
    ready = deque(name for name, deps in pending.items() if not deps)
    order = []
    while ready:
        name = ready.popleft()
        order.append(by_name[name])
        for u in users[name]:
            pending[u].discard(name)
            if not pending[u]:
                ready.append(u)
    if len(order) != len(by_name):
        raise RunError("the graph has a cycle")
    return order


class Model:
    def __init__(self, path, dtype=torch.float64):
        with safe_open(path, "np") as f:
            self.metadata = f.metadata() or {}
            self.tensors = {k: f.get_tensor(k) for k in f.keys()}
        self.doc = json.loads(self.metadata["depthc.graph"])
        if self.doc.get("format") != "depthc-graph" or self.doc.get("format_version") != 1:
            raise RunError(f"{path}: not a depthc-graph v1 file")
        self.dtype = dtype
        names = {name for n in self.doc["nodes"] for name in n.get("params", {}).values()}
        self.params = {k: torch.from_numpy(np.asarray(self.tensors[k], dtype=np.float32)).to(dtype) for k in names}
        self.order = topo_order(self.doc)

    def __call__(self, inputs):
        env = {}
        for spec in self.doc["inputs"]:
            env[spec["name"]] = torch.as_tensor(np.asarray(inputs[spec["name"]], dtype=np.float32)).to(self.dtype)
        for node in self.order:
            outs = run_node(node, env, self.params)
            for t, v in zip(node["outputs"], outs):
                env[t] = v
        return {o["name"]: env[o["name"]] for o in self.doc["outputs"]}


def check_goldens(model_path, golden_paths):
    model = Model(model_path)
    worst = 0.0
    for gp in golden_paths:
        with safe_open(gp, "np") as f:
            golden = {k: f.get_tensor(k) for k in f.keys()}
        with torch.no_grad():
            out = model({"sparse_depth": golden["sparse_depth"]})
        parts = []
        for gname, oname in GOLDEN_TO_OUTPUT.items():
            if gname in golden and oname in out:
                d = (out[oname] - torch.from_numpy(golden[gname]).double()).abs()
                parts.append(f"{oname}: max {d.max().item():.3e} mean {d.mean().item():.3e}")
                if oname == "depth":
                    worst = max(worst, d.max().item())
        print(f"{gp}: " + "  ".join(parts), flush=True)
    return worst


def check_fixture(path):
    model = Model(path)
    fixture = json.loads(model.metadata.get("depthc.fixture", "{}"))
    tol = fixture.get("tolerance_rel_l2", 1e-5)
    inputs = {k[len("fixture.input."):]: v for k, v in model.tensors.items() if k.startswith("fixture.input.")}
    with torch.no_grad():
        out = model(inputs)
    ok = True
    parts = []
    for name, got in out.items():
        exp = torch.from_numpy(model.tensors[f"fixture.expected.{name}"]).double()
        if tuple(exp.shape) != tuple(got.shape):
            parts.append(f"{name}: shape {tuple(got.shape)} != {tuple(exp.shape)}")
            ok = False
            continue
        rel = ((got - exp).norm() / max(exp.norm().item(), 1e-30)).item()
        ok &= rel <= tol
        parts.append(f"{name}: rel_l2 {rel:.2e}")
    return ok, parts


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", nargs="?", help="depthc model file")
    ap.add_argument("--golden", nargs="+", default=[], help="golden files (sparse_depth, pred, ...)")
    ap.add_argument("--fixtures", nargs="+", default=[], help="fixture files to check")
    args = ap.parse_args()
    failed = 0
    if args.model and args.golden:
        worst = check_goldens(args.model, args.golden)
        print(f"worst max |depth diff| = {worst:.3e} m")
    for fp in args.fixtures:
        ok, parts = check_fixture(fp)
        failed += not ok
        print(f"{'ok  ' if ok else 'FAIL'} {fp}: " + "  ".join(parts))
    if args.fixtures:
        print(f"{len(args.fixtures) - failed}/{len(args.fixtures)} fixtures ok")
    if not (args.golden or args.fixtures):
        ap.error("give MODEL --golden ... and/or --fixtures ...")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
