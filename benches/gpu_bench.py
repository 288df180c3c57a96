#!/usr/bin/env python3
"""Times every model here on depthc (`depthc bench`, Vulkan) and the same PyTorch reference
modules (CUDA when there is a GPU, else the CPU) in one run, and writes a markdown table.
Run through benches/gpu.sh (BENCHMARKS.md, "Running the benchmarks on a GPU"):

    benches/gpu.sh [--device cuda|cpu] [--iters 5] [--size 352x1216] [--only NAME,...] [--out FILE]
    benches/gpu.sh --quick                      # NCNN unguided at 64x96, 2 runs: checks the path

The models: the built-in IP-Basic default (its reference is OpenCV on the CPU, as in
bench_ipbasic.py), the NCNN family, EIR-Net, PENet / ENet / NNNet, M²G-Net, Depth Anything V2 and
the HFD student (ViT-S), and the CSPN++ / NLSPN refinements of bench_propagation.py. Each depthc
model is taken from --models (the converted official checkpoints in target/models/, by their
usual names) when it is there, else written into --work from the same reference module with
random weights (times do not depend on the weights). PyTorch times the forward pass on inputs
already on the device, synchronised before and after each run (torch.cuda.synchronize());
depthc's figure is `depthc bench`'s median whole run (upload, all nodes, readback).
"""
import argparse
import datetime
import os
import platform
import re
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)

import numpy as np  # noqa: E402
import torch  # noqa: E402


def _tool(name):
    """A script of weights-format/tools/ as a module (by path: tools/ is not a package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, os.path.join(REPO, "weights-format", "tools", name + ".py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def sparse(h, w, seed=0):
    g = torch.Generator().manual_seed(seed)
    d = torch.rand(1, 1, h, w, generator=g) * 80 + 1
    return d * (torch.rand(1, 1, h, w, generator=g) < 0.05)


# --- the models: (name, default size, depthc model, PyTorch reference) --------------------------
# depthc(models_dir, work_dir) -> a model file or a built-in name;
# reference(h, w) -> (module or callable, inputs tuple, label).

def ncnn_model(file_name, arch):
    def make(models, work):
        have = os.path.join(models, file_name)
        if os.path.exists(have):
            return have
        from depthc_models import convert
        path = os.path.join(work, f"{arch}_random.safetensors")
        if not os.path.exists(path):
            convert.export_state_dict(convert.random_state_dict(arch, width=32), path, arch=arch)
        return path
    return make


def ncnn_reference(arch):
    def make(h, w):
        from depthc_models import nets
        torch.manual_seed(0)
        net = nets.NCNNUnguided() if arch == "ncnn_unguided" else nets.NCNNConf(width=32)
        return net.float().eval(), (sparse(h, w),), "reference/nets.py"
    return make


def written(file_name, write):
    def make(models, work):
        have = os.path.join(models, file_name)
        if os.path.exists(have):
            return have
        path = os.path.join(work, file_name)
        if not os.path.exists(path):
            write(path)
        return path
    return make


def rgb_guided_entry(arch):
    from depthc_models.files import rgb_guided as rg

    def write(path):
        rg.write_model(path, arch, seed=6)

    def reference(h, w):
        x = rg.random_inputs(1, h, w, 0)
        return rg.make(arch), (x["sparse_depth"], x["rgb"], x["intrinsics"]), f"rgb_guided.make('{arch}')"
    return written(f"{arch}_seed6.safetensors", write), reference


def eirnet_write(path):
    from depthc_models.files import eirnet
    eirnet.write_model(path, "final")


def eirnet_reference(h, w):
    from depthc_models.files import eirnet
    return eirnet.make("final")[0], (eirnet.sparse_input(1, h, w, 0),), "eirnet.make('final')"


def m2g_write(path):
    from depthc_models.files import m2g
    m2g.main(["-o", path])


def m2g_reference(h, w):
    from depthc_models.files import m2g
    return m2g.make(), tuple(m2g.synthetic_scan(1, h, w, seed=1)), "m2g.make()"


def dav2_write(path):
    from depthc_models.files import dav2
    dav2.write_model(path, "vits")


def dav2_reference(h, w):
    bench_dav2 = _tool("bench_dav2")
    return bench_dav2.make("dav2", "vits"), bench_dav2.inputs("dav2", h, w), "reference/dav2.py (ViT-S)"


def hfd_write(path):
    from depthc_models.files import hfd
    hfd.write_model(path, "vits")


def hfd_reference(h, w):
    bench_dav2 = _tool("bench_dav2")
    return bench_dav2.make("hfd", "vits"), bench_dav2.inputs("hfd", h, w), "reference/hfd.py (ViT-S)"


FEATURES = 4


def propagation_write(which):
    def write(path):
        from depthc_models.files import propagation as ex
        if which == "cspnpp":
            ex.export_cspnpp(ex.cspnpp_state(FEATURES, 1), FEATURES, path)
        else:
            ex.export_nlspn(ex.nlspn_state(FEATURES, 1), FEATURES, path)
    return write


def propagation_reference(which):
    def make(h, w):
        from depthc_models.files import propagation as ex
        r = np.random.default_rng(0)
        sp = torch.from_numpy((r.uniform(1, 80, (1, 1, h, w)) * (r.random((1, 1, h, w)) < 0.05)).astype(np.float32))
        coarse = torch.from_numpy(r.uniform(1, 80, (1, 1, h, w)).astype(np.float32))
        feat = torch.from_numpy(r.uniform(0, 1, (1, FEATURES, h, w)).astype(np.float32))
        if which == "cspnpp":
            net = ex.cspnpp_module(ex.cspnpp_state(FEATURES, 1), FEATURES)
            label = "export_propagation (shifted slices)"
        else:
            net = ex.nlspn_module(ex.nlspn_state(FEATURES, 1), FEATURES)
            label = "export_propagation (shifted slices)"
        return net, (sp, coarse, feat), label
    return make


def ipbasic_reference(h, w):
    from depthc_models import ipbasic
    depth = sparse(h, w)[0, 0].numpy()
    fn = ipbasic.VARIANTS["ipbasic_fast_gaussian_extrapolate"]
    return (lambda d: fn(d)), (depth,), "OpenCV on the CPU (bench_ipbasic.py)"


PENET = rgb_guided_entry("penet")
ENET = rgb_guided_entry("enet")
NNNET = rgb_guided_entry("nnnet")
MODELS = [
    ("ipbasic-gaussian-extrapolate", "352x1216", lambda m, w: "ipbasic-gaussian-extrapolate", ipbasic_reference),
    ("ncnn_unguided", "352x1216", ncnn_model("ncnn_unguided_kitti_ep3.safetensors", "ncnn_unguided"),
     ncnn_reference("ncnn_unguided")),
    ("ncnn_conf", "352x1216", ncnn_model("ncnn_conf_l1_kitti.safetensors", "ncnn_conf"), ncnn_reference("ncnn_conf")),
    ("eirnet_final", "352x1216", written("eirnet_final.safetensors", eirnet_write), eirnet_reference),
    ("penet", "352x1216", *PENET),
    ("enet", "352x1216", *ENET),
    ("nnnet", "352x1216", *NNNET),
    ("m2g", "64x2048", written("m2g_seed0.safetensors", m2g_write), m2g_reference),
    ("dav2_vits", "350x1204", written("dav2_vits_seed0.safetensors", dav2_write), dav2_reference),
    ("hfd_vits", "266x350", written("hfd_vits_seed0.safetensors", hfd_write), hfd_reference),
    ("cspnpp", "352x1216", written("cspnpp.safetensors", propagation_write("cspnpp")), propagation_reference("cspnpp")),
    ("nlspn", "352x1216", written("nlspn.safetensors", propagation_write("nlspn")), propagation_reference("nlspn")),
]


# --- timing ------------------------------------------------------------------------------------

def depthc_ms(depthc, model, size, iters):
    out = subprocess.run([depthc, "bench", model, "--size", size, "--iters", str(iters)],
                         capture_output=True, text=True)
    if out.returncode != 0:
        # the last line says why (the first is the device); a negative code is a signal
        last = (out.stderr.strip() or out.stdout.strip() or "no output").splitlines()[-1]
        raise RuntimeError(f"depthc bench {os.path.basename(model)} exited {out.returncode}: {last}")
    device = re.search(r"^device: (.*)$", out.stdout, re.M)
    median = re.search(r"median ([0-9.]+) ms", out.stdout)
    if not median:
        raise RuntimeError(f"depthc bench {model}: no median in\n{out.stdout}")
    return float(median.group(1)), device.group(1) if device else "?"


def to_device(x, device):
    return x.to(device) if isinstance(x, torch.Tensor) else x


def torch_ms(reference, h, w, device, iters):
    net, inputs, label = reference(h, w)
    cpu_only = not isinstance(net, torch.nn.Module)
    dev = "cpu" if cpu_only else device
    if not cpu_only:
        net = net.to(dev)
    inputs = tuple(to_device(x, dev) for x in inputs)
    sync = torch.cuda.synchronize if dev.startswith("cuda") else (lambda: None)
    times = []
    with torch.no_grad():
        net(*inputs)  # warm-up
        sync()
        for _ in range(max(1, iters)):
            t0 = time.perf_counter()
            net(*inputs)
            sync()
            times.append(time.perf_counter() - t0)
    times.sort()
    return times[len(times) // 2] * 1e3, label + (" [CPU]" if cpu_only and device != "cpu" else "")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--depthc", default=os.path.join(REPO, "target", "release", "depthc"))
    ap.add_argument("--device", default=None, help="PyTorch device: cuda when available, else cpu")
    ap.add_argument("--threads", type=int, default=2, help="torch.set_num_threads on the CPU path")
    ap.add_argument("--iters", type=int, default=5)
    ap.add_argument("--size", default=None, help="one HxW for every model (default: each model's own)")
    ap.add_argument("--only", default=None, help="comma-separated model names")
    ap.add_argument("--quick", action="store_true", help="NCNN unguided at 64x96, 2 runs")
    ap.add_argument("--models", default=os.path.join(REPO, "target", "models"))
    ap.add_argument("--work", default=os.path.join(REPO, "target", "bench", "models"))
    ap.add_argument("--out", default=os.path.join(REPO, "target", "bench", "gpu.md"))
    a = ap.parse_args()
    if a.quick:
        a.only, a.size, a.iters = a.only or "ncnn_unguided", a.size or "64x96", 2
    device = a.device or ("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cpu":
        torch.set_num_threads(a.threads)
    names = [m[0] for m in MODELS]
    wanted = a.only.split(",") if a.only else names
    unknown = [n for n in wanted if n not in names]
    if unknown:
        raise SystemExit(f"unknown model(s) {unknown}; known: {names}")
    os.makedirs(a.work, exist_ok=True)
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)

    torch_device = torch.cuda.get_device_name(0) if device.startswith("cuda") else \
        f"CPU ({platform.processor() or platform.machine()}, {torch.get_num_threads()} threads)"
    rows, vulkan = [], "?"
    for name, default_size, depthc_model, reference in MODELS:
        if name not in wanted:
            continue
        size = a.size or default_size
        h, w = (int(v) for v in size.lower().split("x"))
        try:
            model = depthc_model(a.models, a.work)
            d_ms, vulkan = depthc_ms(a.depthc, model, size, a.iters)
            t_ms, label = torch_ms(reference, h, w, device, a.iters)
            rows.append((name, size, f"{d_ms:.1f}", f"{t_ms:.1f}", f"{d_ms / t_ms:.2f}", label))
        except Exception as e:  # one model's failure is reported in its row; the rest go on
            rows.append((name, size, "—", "—", "—", f"failed: {str(e).splitlines()[0][:200]}"))
        print(" | ".join(rows[-1]), flush=True)

    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    lines = [
        f"Measured {datetime.datetime.now(datetime.timezone.utc):%Y-%m-%d %H:%M} UTC by benches/gpu.sh"
        f"{' --quick' if a.quick else ''}: depthc on {vulkan}; PyTorch {torch.__version__} on {torch_device}"
        f" ({device}); median of {a.iters} runs after one warm-up; 1-minute load average {load:.2f}.",
        "",
        "| model | size | depthc ms | torch ms | ratio (depthc / torch) | reference |",
        "|---|---|---:|---:|---:|---|",
    ]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    with open(a.out, "w") as f:
        f.write("\n".join(lines) + "\n")
    print(f"wrote {a.out}")
    if any(r[2] == "—" for r in rows):
        sys.exit(1)


if __name__ == "__main__":
    main()
