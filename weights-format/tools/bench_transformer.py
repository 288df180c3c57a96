#!/usr/bin/env python3
"""ViT-S's heaviest ops alone, for the attention and linear figures in BENCHMARKS.md: writes three
small model files (random weights) and times the same ops in PyTorch (float32, CPU).

    python3 weights-format/tools/bench_transformer.py --write target/tmp/transformer
    depthc bench target/tmp/transformer/attention.safetensors --size 2151x1152 --iters 3
    depthc bench target/tmp/transformer/linear.safetensors --size 2151x384 --iters 3
    depthc info target/tmp/transformer/vits_attention.safetensors --size 197x384   # planned memory
    python3 weights-format/tools/bench_transformer.py --threads 2 --iters 3             # PyTorch

The models take tokens [N, H, C] (H = the token count, given as the H of ``--size HxW``; W is the
fixed last dim): ``attention`` qkv [N, T, 1152] → 6 heads of 64 → [N, T, 384]; ``linear`` [N, T,
384] → [N, T, 1536] (ViT-S's MLP fc1); ``vits_attention`` [N, T, 384] → qkv Linear → attention →
proj Linear (the model ``tests/integration/transformer.rs`` checks the planned memory of).
"""
import argparse
import os
import time

import numpy as np
import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
from depthc_torch.graph import Graph  # noqa: E402
from depthc_torch.optable import attention  # noqa: E402

C, HEADS, HIDDEN = 384, 6, 1536


def provenance(what):
    return {"model": f"{what} (weights-format/tools/bench_transformer.py)", "source": "weights-format/tools/bench_transformer.py",
            "licence": "MIT OR Apache-2.0 (random weights)", "training_data": "none (random weights)"}


def write(out):
    os.makedirs(out, exist_ok=True)
    r = np.random.default_rng(0)
    g = Graph(provenance("ViT-S attention core"))
    g.input("qkv", ["N", "H", 3 * C])
    g.add_node("attn", "attention", ["qkv"], ["y"], {"heads": HEADS})
    g.output("y", ["N", "H", C])
    g.write(os.path.join(out, "attention.safetensors"))
    g = Graph(provenance("ViT-S MLP fc1"))
    g.input("x", ["N", "H", C])
    g.add_node("fc1", "linear", ["x"], ["y"], params={"weight": g.param("fc1.weight", r.normal(0, 0.05, (HIDDEN, C))),
                                                      "bias": g.param("fc1.bias", r.normal(0, 0.1, HIDDEN))})
    g.output("y", ["N", "H", HIDDEN])
    g.write(os.path.join(out, "linear.safetensors"))
    g = Graph(provenance("ViT-S attention with its qkv and proj Linears"))
    g.input("x", ["N", "H", C])
    g.add_node("qkv", "linear", ["x"], ["qkv"], params={"weight": g.param("qkv.weight", r.normal(0, 0.05, (3 * C, C))),
                                                        "bias": g.param("qkv.bias", r.normal(0, 0.1, 3 * C))})
    g.add_node("attn", "attention", ["qkv"], ["a"], {"heads": HEADS})
    g.add_node("proj", "linear", ["a"], ["y"], params={"weight": g.param("proj.weight", r.normal(0, 0.05, (C, C)))})
    g.output("y", ["N", "H", C])
    g.write(os.path.join(out, "vits_attention.safetensors"))
    print(f"wrote attention, linear, vits_attention .safetensors in {out}")


def median_ms(fn, iters):
    fn()
    ts = []
    for _ in range(iters):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    ts.sort()
    return ts[len(ts) // 2] * 1e3


def bench(threads, iters, t):
    torch.set_num_threads(threads)
    g = torch.Generator().manual_seed(0)
    qkv = torch.rand(1, t, 3 * C, generator=g)
    x = torch.rand(1, t, C, generator=g)
    w, b = torch.rand(HIDDEN, C, generator=g), torch.rand(HIDDEN, generator=g)
    d = C // HEADS

    def sdpa():
        q, k, v = qkv.reshape(1, t, 3, HEADS, d).permute(2, 0, 3, 1, 4)
        return F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(1, t, C)

    att_flop = 4 * t * t * C
    lin_flop = 2 * t * C * HIDDEN
    print(f"torch {torch.__version__}, {threads} threads, N=1, T={t}")
    with torch.no_grad():
        for name, fn, flop in [("attention (op table: matmul, softmax, matmul)", lambda: attention(qkv, HEADS), att_flop),
                               ("attention (F.scaled_dot_product_attention)", sdpa, att_flop),
                               (f"linear {C} -> {HIDDEN}", lambda: F.linear(x, w, b), lin_flop)]:
            ms = median_ms(fn, iters)
            print(f"  {name}: median {ms:.1f} ms, {flop / ms / 1e6:.1f} GFLOP/s")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", metavar="DIR", help="write the model files into DIR (and time nothing)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--iters", type=int, default=3)
    ap.add_argument("--tokens", type=int, default=2151, help="T (2151: DINOv2 at 350x1204 + the class token)")
    a = ap.parse_args()
    if a.write:
        write(a.write)
    else:
        bench(a.threads, a.iters, a.tokens)


if __name__ == "__main__":
    main()
