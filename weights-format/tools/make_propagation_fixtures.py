#!/usr/bin/env python3
"""Fixtures of the spatial-propagation ops and refinements (tests/fixtures/, needs torch + torchvision).

    python3 weights-format/tools/make_propagation_fixtures.py [--out tests/fixtures]

Same conventions as make_fixtures.py (model file + ``fixture.input.*`` / ``fixture.expected.*`` +
``depthc.fixture``; expectations from depthc_torch/propagation.py in float64 on the f32 inputs; every
case also run in float32 and refused when that is not within a tenth of the tolerance). NLSPN cases are
also checked against ``torchvision.ops.deform_conv2d`` (all-ones weight, the affinity as mask).
"""

import argparse
import json
import os
import zlib

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
from depthc_models.files import propagation as ex  # noqa: E402
from depthc_torch import propagation as P  # noqa: E402
from depthc_torch.graph import Graph  # noqa: E402

TOLERANCE = 1e-5
OUT_DIR = None
FULL_SIZE = False


def f32(a):
    return np.ascontiguousarray(np.asarray(a, dtype=np.float32))


def rel_l2(got, exp):
    got, exp = got.double(), exp.double()
    return ((got - exp).norm() / max(exp.norm().item(), 1e-30)).item()


def write(name, g, inputs, fn, outputs, description, tolerance=TOLERANCE, check=None):
    """``fn(dtype, **inputs as tensors) -> {output: tensor}``."""
    t = {dt: {k: torch.from_numpy(v).to(dt) for k, v in inputs.items()} for dt in (torch.float64, torch.float32)}
    with torch.no_grad():
        e64 = fn(torch.float64, **t[torch.float64])
        e32 = fn(torch.float32, **t[torch.float32])
        if check is not None:
            c = check(**t[torch.float64])
            for o in outputs:
                err = rel_l2(c[o], e64[o])
                assert err < 1e-12, (name, o, "vs independent check", err)
    for o in outputs:
        err = rel_l2(e32[o], e64[o])
        if not err <= tolerance / 10 and not FULL_SIZE:
            # (at 352x1216 PyTorch's float32 NLSPN loses ~1e-6 to sample positions p + o + Δ rounded
            # in float32; the engine splits Δ into integer and fraction, so it is reported only)
            raise SystemExit(f"{name}: float32 evaluation of {o} is {err:.2e} from float64")
        g.output(o, list(e64[o].shape))
    extra = {f"fixture.input.{k}": v for k, v in inputs.items()}
    extra.update({f"fixture.expected.{o}": f32(e64[o].numpy()) for o in outputs})
    meta = {"depthc.fixture": json.dumps({"tolerance_rel_l2": tolerance, "description": description})}
    path = os.path.join(OUT_DIR, f"{name}.safetensors")
    g.write(path, extra_tensors=extra, extra_metadata=meta)
    worst = max(rel_l2(e32[o], e64[o]) for o in outputs)
    size = os.path.getsize(path)
    assert size < 300_000 or not OUT_DIR.endswith("fixtures"), (name, size)
    print(f"{size:7d} B  {name}  (f32 vs f64 rel_l2 {worst:.1e})")


def graph(name, description):
    return Graph(ex.provenance(f"fixture {name}", description))


def rng_for(name):
    return np.random.default_rng(zlib.crc32(name.encode()))


# --- op cases -------------------------------------------------------------------------------------

def affinity_case(name, desc, n, h, w, k, mode, dil=1, conf=False, offset=False, gamma=None, constant=None, scale=1.0):
    r = rng_for(name)
    g = graph(name, desc)
    nk = k * k - 1
    inputs = {"a": f32(r.standard_normal((n, nk, h, w)) * scale)}
    names = [g.input("a", [n, nk, h, w])]
    if conf:
        inputs["conf"] = f32(r.uniform(0.0, 1.0, (n, 1, h, w)))
        names.append(g.input("conf", [n, 1, h, w]))
    if offset:
        inputs["offset"] = f32(r.standard_normal((n, 2 * nk, h, w)) * 3.0)
        names.append(g.input("offset", [n, 2 * nk, h, w]))
    attrs = {"mode": mode, "kernel": k, "dilation": dil}
    params = {}
    if constant is not None:
        attrs["constant"] = constant
    if gamma is not None:
        params["gamma"] = g.param("gamma", np.array([gamma]))
    g.add_node("norm", "affinity_normalize", names, ["w"], attrs, params)

    def fn(dt, a, conf=None, offset=None):
        gm = torch.tensor([gamma], dtype=dt) if gamma is not None else None
        return {"w": P.affinity_normalize(a, conf, offset, mode, k, dil, gm, constant if constant else 1.0)}

    write(name, g, inputs, fn, ["w"], desc)


def kernel_trans_case(name, desc, n, h, w, k, dil=1):
    r = rng_for(name)
    g = graph(name, desc)
    inputs = {"g": f32(r.standard_normal((n, k * k, h, w)))}
    g.add_node("kt", "kernel_trans", [g.input("g", [n, k * k, h, w])], ["y"], {"kernel": k, "dilation": dil})
    write(name, g, inputs, lambda dt, g: {"y": P.kernel_trans(g, k, dil)}, ["y"], desc)


def norm_guidance(r, n, k, h, w):
    a = torch.from_numpy(r.standard_normal((n, k * k - 1, h, w)))
    return f32(P.affinity_normalize(a, mode="abs_sum", kernel=k).numpy())


def cspn_case(name, desc, n, h, w, kernels, dil, iterations, reset=True, blend="softmax", scale=1):
    """``scale`` > 1: guidance, blend, mask and sparse at ⌈H/scale⌉×⌈W/scale⌉ (``guidance_scale``)."""
    r = rng_for(name)
    g = graph(name, desc)
    inputs = {"x": f32(r.uniform(1.0, 80.0, (n, 1, h, w)))}
    names = [g.input("x", [n, 1, h, w])]
    hg, wg = -(-h // scale), -(-w // scale)
    for j, k in enumerate(kernels):
        inputs[f"g{j}"] = norm_guidance(r, n, k, hg, wg)
        names.append(g.input(f"g{j}", [n, k * k, hg, wg]))
    m = len(kernels)
    if m > 1:
        b = r.standard_normal((n, m, hg, wg))
        if blend == "weights":
            b = np.abs(b)
            b /= b.sum(1, keepdims=True)
        inputs["blend"] = f32(b)
        names.append(g.input("blend", [n, m, hg, wg]))
    if reset:
        mask = r.uniform(0.0, 1.0, (n, 1, hg, wg)) * (r.random((n, 1, hg, wg)) < 0.1)
        inputs["mask"] = f32(mask)
        inputs["sparse"] = f32(r.uniform(1.0, 80.0, (n, 1, hg, wg)) * (mask > 0))
        names += [g.input("mask", [n, 1, hg, wg]), g.input("sparse", [n, 1, hg, wg])]
    attrs = {"kernels": list(kernels), "dilation": dil, "iterations": iterations, "blend": blend}
    if scale != 1:
        attrs["guidance_scale"] = scale
    g.add_node("cspn", "cspn", names, ["y", "scratch"], attrs)

    def fn(dt, x, **kw):
        guides = [kw[f"g{j}"] for j in range(m)]
        return {"y": P.cspn(x, guides, kernels, iterations, dil, kw.get("blend"), kw.get("mask"), kw.get("sparse"), blend,
                            guidance_scale=scale)}

    write(name, g, inputs, fn, ["y"], desc)


def nlspn_case(name, desc, n, h, w, iterations, preserve=True, offset_scale=3.0, deform=True):
    r = rng_for(name)
    g = graph(name, desc)
    a = torch.from_numpy(r.standard_normal((n, 8, h, w)))
    conf = torch.from_numpy(r.uniform(0, 1, (n, 1, h, w)))
    off = f32(r.standard_normal((n, 16, h, w)) * offset_scale)
    # a few offsets far outside the image
    if h > 2:
        off[:, :, 0, :] += 40.0
    wts = f32(P.affinity_normalize(torch.tanh(a) / 4.0, conf, torch.from_numpy(off).double(), mode="abs_sum_clamped").numpy())
    inputs = {"x": f32(r.uniform(1.0, 80.0, (n, 1, h, w))), "w": wts, "offset": off}
    names = [g.input("x", [n, 1, h, w]), g.input("w", [n, 9, h, w]), g.input("offset", [n, 16, h, w])]
    if preserve:
        inputs["sparse"] = f32(r.uniform(1.0, 80.0, (n, 1, h, w)) * (r.random((n, 1, h, w)) < 0.05))
        names.append(g.input("sparse", [n, 1, h, w]))
    g.add_node("nlspn", "nlspn", names, ["y", "scratch"], {"iterations": iterations})

    def fn(dt, x, w, offset, sparse=None):
        return {"y": P.nlspn(x, w, offset, iterations, sparse)}

    def check(x, w, offset, sparse=None):
        return {"y": P.nlspn_deform(x, w, offset, iterations, sparse)}

    write(name, g, inputs, fn, ["y"], desc, check=check if deform else None)


# --- refinements ----------------------------------------------------------------------------------

def refine_inputs(r, n, f, h, w):
    sparse = r.uniform(1.0, 80.0, (n, 1, h, w)) * (r.random((n, 1, h, w)) < 0.08)
    coarse = r.uniform(1.0, 80.0, (n, 1, h, w))
    feat = r.standard_normal((n, f, h, w))
    return {"sparse_depth": f32(sparse), "coarse_depth": f32(coarse), "feature": f32(feat)}


def refine_fixture(name, desc, module, n, h, w, features=4, check_module=None):
    """A refinement module exported with depthc_torch.export; expectation: the module in float64."""
    inputs = refine_inputs(rng_for(name), n, features, h, w)
    t64 = {k: torch.from_numpy(v).double() for k, v in inputs.items()}
    t32 = {k: torch.from_numpy(v) for k, v in inputs.items()}
    with torch.no_grad():
        e64 = module.double()(**t64)
        if check_module is not None:
            err = rel_l2(check_module.double()(**t64), e64)
            assert err < 1e-12, (name, "vs independent check", err)
        e32 = module.float()(**t32)
    err = rel_l2(e32, e64)
    if not err <= TOLERANCE / 10 and not FULL_SIZE:
        raise SystemExit(f"{name}: float32 evaluation of depth is {err:.2e} from float64")
    extra = {f"fixture.input.{k}": v for k, v in inputs.items()}
    extra["fixture.expected.depth"] = f32(e64.numpy())
    meta = {"depthc.fixture": json.dumps({"tolerance_rel_l2": TOLERANCE, "description": desc})}
    path = os.path.join(OUT_DIR, f"{name}.safetensors")
    from depthc_torch import export

    export(module, {k: v for k, v in t32.items()}, path,
           provenance=ex.provenance(f"fixture {name}", desc, multiple=2 if "cspnpp" in name else 1),
           extra_tensors=extra, extra_metadata=meta)
    print(f"{os.path.getsize(path):7d} B  {name}  (exported refinement, f32 vs f64 rel_l2 {err:.1e})")


def cspnpp_fixture(name, n, h, w, features=4, guidance_scale=2):
    form = "; stage one reads its guidance at half resolution (guidance_scale 2)" if guidance_scale == 2 else ""
    desc = f"PENet-style CSPN++ refinement (2 stages, kernels 3/5/7, 6+6 iterations{form}), random weights, {n}x1x{h}x{w}"
    st = ex.cspnpp_state(features, zlib.crc32(name.encode()))
    # the other form of the same module: same parameters, and it must give the same numbers
    other = ex.cspnpp_module(st, features, guidance_scale=3 - guidance_scale)
    refine_fixture(name, desc, ex.cspnpp_module(st, features, guidance_scale=guidance_scale), n, h, w, features,
                   check_module=other)


def nlspn_fixture(name, n, h, w, features=4):
    desc = f"NLSPN refinement (TGASS affinity with confidence, 18 iterations, preserve_input), random weights, {n}x1x{h}x{w}"
    st = ex.nlspn_state(features, zlib.crc32(name.encode()))
    refine_fixture(name, desc, ex.nlspn_module(st, features), n, h, w, features,
                   check_module=ex.nlspn_module(st, features, deform=True))


def main():
    global OUT_DIR, FULL_SIZE
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default=os.path.join(HERE, "..", "..", "tests", "fixtures"))
    ap.add_argument("--full-size", metavar="DIR", help="write only the two refinements at 1x1x352x1216 into DIR "
                    "(large files, not for the repository; tests/integration/propagation.rs checks them when "
                    "DEPTHC_PROPAGATION_FULL=DIR)")
    a = ap.parse_args()
    if a.full_size:
        OUT_DIR = a.full_size
        FULL_SIZE = True
        os.makedirs(OUT_DIR, exist_ok=True)
        cspnpp_fixture("cspnpp_refine__352x1216", 1, 352, 1216)
        nlspn_fixture("nlspn_refine__352x1216", 1, 352, 1216)
        return
    OUT_DIR = a.out
    os.makedirs(OUT_DIR, exist_ok=True)

    affinity_case("affinity_normalize__abs_sum_k3_b2", "abs_sum, k 3, batch 2, 13x17", 2, 13, 17, 3, "abs_sum")
    affinity_case("affinity_normalize__abs_sum_k7", "abs_sum, k 7, 9x11", 1, 9, 11, 7, "abs_sum")
    affinity_case("affinity_normalize__clamped_gamma_conf_offset", "abs_sum_clamped, tanh/gamma, confidence sampled "
                  "bilinearly at offset neighbours (some outside), batch 2, 13x17", 2, 13, 17, 3, "abs_sum_clamped",
                  conf=True, offset=True, gamma=3.7)
    affinity_case("affinity_normalize__clamped_small_conf_k5_dil2", "abs_sum_clamped without tanh, small affinities "
                  "(clamp at 1 active), confidence at dilation-2 neighbours, k 5, 11x7", 1, 11, 7, 5,
                  "abs_sum_clamped", dil=2, conf=True, scale=0.02)
    affinity_case("affinity_normalize__tanh_const_k5", "tanh_const C=24, k 5, batch 2, 7x9", 2, 7, 9, 5, "tanh_const",
                  constant=24.0)
    # W % 4 == 0: vectorised kernels
    affinity_case("affinity_normalize__abs_sum_k5_vec4_b2", "abs_sum, k 5, batch 2, 7x12 (vectorised)", 2, 7, 12, 5,
                  "abs_sum")
    affinity_case("affinity_normalize__clamped_gamma_vec4", "abs_sum_clamped with tanh/gamma, k 3, 5x8 (vectorised)",
                  1, 5, 8, 3, "abs_sum_clamped", gamma=0.3)
    affinity_case("affinity_normalize__tanh_const_k7_vec4", "tanh_const C=3, k 7, 3x4 (vectorised)", 1, 3, 4, 7,
                  "tanh_const", constant=3.0)
    kernel_trans_case("kernel_trans__k7_vec4_b2", "k 7, batch 2, 6x8 (vectorised)", 2, 6, 8, 7)
    kernel_trans_case("kernel_trans__k3_dil2_vec4", "k 3, dilation 2, 5x4 (vectorised)", 1, 5, 4, 3, 2)
    kernel_trans_case("kernel_trans__k3_b2", "k 3, batch 2, 13x17", 2, 13, 17, 3)
    kernel_trans_case("kernel_trans__k5_dil2", "k 5, dilation 2, 9x11", 1, 9, 11, 5, 2)
    kernel_trans_case("kernel_trans__k7", "k 7, 1x13 (one row)", 1, 1, 13, 7)
    cspn_case("cspn__k3_reset_b2", "one kernel 3x3, 6 iterations with sparse reset, batch 2, 13x17", 2, 13, 17, (3,), 1, 6)
    cspn_case("cspn__k5_dil2_noreset", "one kernel 5x5, dilation 2, 4 iterations, no reset, 11x13", 1, 11, 13, (5,), 2, 4,
              reset=False)
    cspn_case("cspn__k7_dil2_1iter", "one kernel 7x7, dilation 2, 1 iteration, reset, 9x11", 1, 9, 11, (7,), 2, 1)
    cspn_case("cspn__357_softmax_dil2_b2", "kernels 3/5/7, softmax blend, dilation 2, 6 iterations, reset, batch 2, "
              "15x19", 2, 15, 19, (3, 5, 7), 2, 6)
    cspn_case("cspn__357_weights_dil1", "kernels 3/5/7, blend weights as given, dilation 1, 5 iterations, reset, 13x17",
              1, 13, 17, (3, 5, 7), 1, 5, blend="weights")
    cspn_case("cspn__35_softmax_noreset", "kernels 3/5, softmax blend, 3 iterations, no reset, 9x7", 1, 9, 7, (3, 5), 1, 3,
              reset=False)
    # W % 4 == 0: the vectorised kernel (four pixels per invocation)
    cspn_case("cspn__357_vec4_dil2_b2", "kernels 3/5/7, softmax, dilation 2, 6 iterations, reset, batch 2, 11x20 "
              "(W % 4 == 0: vectorised kernel)", 2, 11, 20, (3, 5, 7), 2, 6)
    cspn_case("cspn__357_vec4_weights_dil1", "kernels 3/5/7, blend weights, dilation 1, 5 iterations, 9x16 (vectorised)",
              1, 9, 16, (3, 5, 7), 1, 5, blend="weights")
    cspn_case("cspn__k7_vec4_dil2_tiny", "one kernel 7x7, dilation 2, 3 iterations, no reset, 5x8 (window wider than "
              "the image, vectorised)", 1, 5, 8, (7,), 2, 3, reset=False)
    cspn_case("cspn__k3_vec4_1x4", "one kernel 3x3, 2 iterations, reset, 1x4 image (vectorised)", 1, 1, 4, (3,), 1, 2)
    # guidance_scale 2: guidance, blend, mask, sparse at ceil(H/2) x ceil(W/2)
    cspn_case("cspn__357_half_vec4_dil2_b2", "kernels 3/5/7, softmax, dilation 2, 6 iterations, reset, batch 2, "
              "11x20, guidance / blend / mask / sparse at 6x10 (guidance_scale 2, vectorised)", 2, 11, 20, (3, 5, 7), 2,
              6, scale=2)
    cspn_case("cspn__35_half_weights_odd", "kernels 3/5, blend weights, dilation 1, 4 iterations, reset, 9x13, "
              "guidance / blend / mask / sparse at 5x7 (guidance_scale 2, odd sizes)", 1, 9, 13, (3, 5), 1, 4,
              blend="weights", scale=2)
    nlspn_case("nlspn__18it_preserve_b2", "18 iterations, preserve_input, offsets partly outside the image, batch 2, "
               "13x17", 2, 13, 17, 18)
    nlspn_case("nlspn__18it_vec4_preserve_b2", "18 iterations, preserve_input, offsets partly outside, batch 2, 13x16 "
               "(W % 4 == 0: vectorised kernel)", 2, 13, 16, 18)
    nlspn_case("nlspn__4it_vec4_noreset_1x8", "4 iterations, no reset, one row 1x8 (vectorised)", 1, 1, 8, 4, preserve=False)
    nlspn_case("nlspn__5it_noreset", "5 iterations without reset, 11x7", 1, 11, 7, 5, preserve=False)
    nlspn_case("nlspn__1it_preserve", "1 iteration with preserve_input, 7x9", 1, 7, 9, 1)
    # the upsampled form (upsample_nearest nodes), as these two files were written before guidance_scale
    cspnpp_fixture("cspnpp_refine__b2_46x62", 2, 46, 62, guidance_scale=1)
    cspnpp_fixture("cspnpp_refine__b2_30x64", 2, 30, 64, guidance_scale=1)
    cspnpp_fixture("cspnpp_refine__half_b2_46x62", 2, 46, 62)
    cspnpp_fixture("cspnpp_refine__half_b2_30x64", 2, 30, 64)
    nlspn_fixture("nlspn_refine__b2_45x61", 2, 45, 61)
    nlspn_fixture("nlspn_refine__b2_30x64", 2, 30, 64)


if __name__ == "__main__":
    main()
