#!/usr/bin/env python3
"""IP-Basic depth completion (Ku, Harakeh, Waslander, CRV 2018: "In Defense of Classical Image
Processing: Fast Depth Completion on the CPU"), written from the paper's steps with numpy + OpenCV.

    python3 weights-format/tools/ipbasic.py [--shared ../shared]
    python3 weights-format/tools/ipbasic.py --fixtures tests/fixtures

checks the three variants against the goldens in SHARED/golden/official (outputs of the authors'
implementation) and prints per-frame agreement and MAE / RMSE against the KITTI ground truth; with
--fixtures, writes op fixtures (random inputs, OpenCV expectations) for the image-processing ops.
Needs numpy, safetensors and OpenCV (`pip install opencv-python-headless`).

The depthc built-ins (`src/models/ipbasic_*.json`) are graphs of the generic ops documented in
SPEC.md ("Image-processing ops"); every step below names the op that does it there.
Depths are float32 metres, 0 = empty; "valid" means > 0.1 throughout.
"""

import argparse
import os
import sys

import cv2
import numpy as np

# Structuring elements (uint8, anchor at the centre).
FULL_KERNEL_5 = np.ones((5, 5), np.uint8)
FULL_KERNEL_7 = np.ones((7, 7), np.uint8)
FULL_KERNEL_9 = np.ones((9, 9), np.uint8)
FULL_KERNEL_31 = np.ones((31, 31), np.uint8)


def diamond(k):
    """|i| + |j| <= k // 2."""
    r = k // 2
    i, j = np.mgrid[-r:r + 1, -r:r + 1]
    return (np.abs(i) + np.abs(j) <= r).astype(np.uint8)


def cross(k):
    """The centre row and column."""
    r = k // 2
    i, j = np.mgrid[-r:r + 1, -r:r + 1]
    return ((i == 0) | (j == 0)).astype(np.uint8)


DIAMOND_KERNEL_5 = diamond(5)  # 00100 / 01110 / 11111 / 01110 / 00100
CROSS_KERNEL_3 = cross(3)
CROSS_KERNEL_5 = cross(5)
CROSS_KERNEL_7 = cross(7)


def invert_valid(d, max_depth):
    """depthc `invert_valid`: d > 0.1 -> max_depth - d."""
    d = d.copy()
    v = d > 0.1
    d[v] = np.float32(max_depth) - d[v]
    return d


def column_fill_up(d):
    """depthc `column_fill_up`: per column, the top-most valid value is copied to every pixel
    above it; a column without a valid pixel is left as is."""
    d = d.copy()
    valid = d > 0.1
    top = np.argmax(valid, axis=0)  # 0 where the column has none: nothing is filled
    vals = d[top, np.arange(d.shape[1])]
    for c in range(d.shape[1]):
        d[0:top[c], c] = vals[c]
    return d


def column_top_mask(d):
    """depthc `column_fill_up` mode "mask": False above the top-most valid pixel of each column."""
    valid = d > 0.1
    top = np.argmax(valid, axis=0)
    rows = np.arange(d.shape[0])[:, None]
    return rows >= top[None, :]


def fill_in_fast(depth_map, max_depth=100.0, custom_kernel=DIAMOND_KERNEL_5, extrapolate=False,
                 blur_type="bilateral"):
    """The paper's fast pipeline on a [H, W] float32 depth map (metres)."""
    d = invert_valid(np.asarray(depth_map, np.float32), max_depth)           # 1. invert_valid
    d = cv2.dilate(d, custom_kernel)                                          # 2. dilate (diamond 5)
    d = cv2.morphologyEx(d, cv2.MORPH_CLOSE, FULL_KERNEL_5)                   # 3. dilate + erode (full 5)
    empty = d < 0.1                                                           # 4. select fill_empty
    dilated = cv2.dilate(d, FULL_KERNEL_7)                                    #    of dilate (full 7)
    d[empty] = dilated[empty]
    if extrapolate:
        d = column_fill_up(d)                                                 # 5. column_fill_up
        empty = d < 0.1                                                       #    select fill_empty
        dilated = cv2.dilate(d, FULL_KERNEL_31)                               #    of dilate (full 31)
        d[empty] = dilated[empty]
    d = cv2.medianBlur(d, 5)                                                  # 6. median_blur 5
    if blur_type == "bilateral":
        d = cv2.bilateralFilter(d, 5, 1.5, 2.0)                               # 7. bilateral_filter
    elif blur_type == "gaussian":
        valid = d > 0.1                                                       # 7'. select replace_valid
        blurred = cv2.GaussianBlur(d, (5, 5), 0)                              #     of gaussian_blur 5
        d[valid] = blurred[valid]
    return invert_valid(d, max_depth)                                         # 8. invert_valid


def fill_in_multiscale(depth_map, max_depth=100.0, dilation_kernel_far=CROSS_KERNEL_3,
                       dilation_kernel_med=CROSS_KERNEL_5, dilation_kernel_near=CROSS_KERNEL_7,
                       extrapolate=False, blur_type="bilateral"):
    """The paper's multi-scale pipeline: depth-binned dilations (near <= 15 m < medium <= 30 m
    < far, with larger kernels for nearer points), hole closing, median, masked hole filling
    that leaves the region above each column's top-most point empty, median and blur."""
    depths_in = np.asarray(depth_map, np.float32)
    near = (depths_in > 0.1) & (depths_in <= 15.0)
    med = (depths_in > 15.0) & (depths_in <= 30.0)
    far = depths_in > 30.0
    s1 = invert_valid(depths_in, max_depth)

    # Multi-scale dilation, each bin with its own kernel; nearer bins overwrite farther ones.
    dil_far = cv2.dilate(np.multiply(s1, far), dilation_kernel_far)
    dil_med = cv2.dilate(np.multiply(s1, med), dilation_kernel_med)
    dil_near = cv2.dilate(np.multiply(s1, near), dilation_kernel_near)
    s2 = s1.copy()
    for dil in (dil_far, dil_med, dil_near):
        v = dil > 0.1
        s2[v] = dil[v]

    s3 = cv2.morphologyEx(s2, cv2.MORPH_CLOSE, FULL_KERNEL_5)                 # small hole closure

    s4 = s3.copy()                                                            # median on valid pixels
    blurred = cv2.medianBlur(s3, 5)
    v = s3 > 0.1
    s4[v] = blurred[v]

    top_mask = column_top_mask(s4)                                            # hole fill below the top
    empty = ~(s4 > 0.1) & top_mask
    dilated = cv2.dilate(s4, FULL_KERNEL_9)
    s5 = s4.copy()
    s5[empty] = dilated[empty]

    s6 = s5.copy()
    if extrapolate:
        s6 = column_fill_up(s5)
        top_mask = np.ones(s5.shape, bool)
    else:
        top_mask = column_top_mask(s5)

    s7 = s6.copy()                                                            # large holes, 6 rounds
    for _ in range(6):
        empty = (s7 < 0.1) & top_mask
        dilated = cv2.dilate(s7, FULL_KERNEL_5)
        s7[empty] = dilated[empty]

    blurred = cv2.medianBlur(s7, 5)
    valid = (s7 > 0.1) & top_mask                                             # mask before the median
    s7[valid] = blurred[valid]
    if blur_type == "gaussian":
        blurred = cv2.GaussianBlur(s7, (5, 5), 0)
        valid = (s7 > 0.1) & top_mask
        s7[valid] = blurred[valid]
    elif blur_type == "bilateral":
        blurred = cv2.bilateralFilter(s7, 5, 0.5, 2.0)
        s7[valid] = blurred[valid]

    return invert_valid(s7, max_depth)


VARIANTS = {
    "ipbasic_fast_bilateral": lambda d: fill_in_fast(d, 100.0, extrapolate=False, blur_type="bilateral"),
    "ipbasic_fast_gaussian_extrapolate": lambda d: fill_in_fast(d, 100.0, extrapolate=True, blur_type="gaussian"),
    "ipbasic_multiscale_bilateral": lambda d: fill_in_multiscale(d, 100.0, extrapolate=False, blur_type="bilateral"),
}


def read_groundtruth(path):
    """KITTI ground truth (uint16 / 256 m), cropped bottom-centre to 352x1216."""
    gt = cv2.imread(path, cv2.IMREAD_UNCHANGED).astype(np.float32) / 256.0
    h, w = gt.shape
    top, left = h - 352, (w - 1216) // 2
    return gt[top:top + 352, left:left + 1216]


def scores(pred, gt):
    m = gt > 0
    e = pred[m].astype(np.float64) - gt[m]
    return np.abs(e).mean() * 1000.0, np.sqrt((e * e).mean()) * 1000.0


# --- op fixtures (tests/fixtures format, see SPEC.md "Test fixtures"), expectations from OpenCV ---

def _per_plane(fn, x):
    """Applies an [H, W] -> [H, W] OpenCV function to every plane of an NCHW array."""
    return np.stack([np.stack([fn(np.ascontiguousarray(x[n, c])) for c in range(x.shape[1])])
                     for n in range(x.shape[0])])


def _per_image(fn, x):
    """Applies an [H, W, C] -> [H, W, C] OpenCV function to every image of an NCHW array."""
    return np.stack([np.ascontiguousarray(fn(np.ascontiguousarray(x[n].transpose(1, 2, 0)))
                                          .reshape(x.shape[2], x.shape[3], x.shape[1]).transpose(2, 0, 1))
                     for n in range(x.shape[0])])


def fixture_cases(rng):
    """(name, description, op, attrs, inputs, expected) for the image-processing ops."""
    def sparse(shape, density=0.3, lo=1.0, hi=80.0):
        v = rng.uniform(lo, hi, shape).astype(np.float32)
        return np.where(rng.random(shape) < density, v, 0.0).astype(np.float32)

    cases = []
    x = sparse((2, 1, 9, 13))
    cases.append(("dilate__diamond5", "cv2.dilate with the 5x5 diamond, batch 2", "dilate",
                  {"footprint": ["00100", "01110", "11111", "01110", "00100"]}, [x],
                  _per_plane(lambda p: cv2.dilate(p, DIAMOND_KERNEL_5), x)))
    x = sparse((1, 3, 40, 37), 0.02)
    cases.append(("dilate__full31_c3", "cv2.dilate 31x31 full, 3 channels", "dilate",
                  {"footprint": "full", "size": 31}, [x], _per_plane(lambda p: cv2.dilate(p, FULL_KERNEL_31), x)))
    x = sparse((1, 1, 33, 47), 0.1)
    cases.append(("dilate__cross7", "cv2.dilate with the 7x7 cross", "dilate",
                  {"footprint": "cross", "size": 7}, [x], _per_plane(lambda p: cv2.dilate(p, CROSS_KERNEL_7), x)))
    x = sparse((2, 3, 11, 17), 0.8)
    cases.append(("erode__full5_c3", "cv2.erode 5x5 full, batch 2, 3 channels", "erode",
                  {"footprint": "full", "size": 5}, [x], _per_plane(lambda p: cv2.erode(p, FULL_KERNEL_5), x)))
    x = sparse((2, 1, 13, 17), 0.5)
    cases.append(("median_blur__k5", "cv2.medianBlur 5 (border replicate)", "median_blur", {"ksize": 5}, [x],
                  _per_plane(lambda p: cv2.medianBlur(p, 5), x)))
    x = sparse((1, 3, 9, 11), 0.5)
    cases.append(("median_blur__k3_c3", "cv2.medianBlur 3, 3 channels", "median_blur", {"ksize": 3}, [x],
                  _per_plane(lambda p: cv2.medianBlur(p, 3), x)))
    x = sparse((2, 1, 9, 13), 0.6)
    cases.append(("gaussian_blur__k5", "cv2.GaussianBlur 5x5, sigma 0 (border reflect-101)", "gaussian_blur",
                  {"ksize": [5, 5], "sigma": 0.0}, [x], _per_plane(lambda p: cv2.GaussianBlur(p, (5, 5), 0), x)))
    x = sparse((1, 3, 11, 12), 0.6)
    cases.append(("gaussian_blur__k3x7_sigma1_3_c3", "cv2.GaussianBlur ksize (h 3, w 7), sigma 1.3", "gaussian_blur",
                  {"ksize": [3, 7], "sigma": 1.3}, [x], _per_plane(lambda p: cv2.GaussianBlur(p, (7, 3), 1.3, 1.3), x)))
    x = sparse((2, 1, 12, 15), 0.6, 1.0, 6.0)
    cases.append(("bilateral_filter__d5", "cv2.bilateralFilter(d=5, 1.5, 2.0), batch 2", "bilateral_filter",
                  {"diameter": 5, "sigma_color": 1.5, "sigma_space": 2.0}, [x],
                  _per_plane(lambda p: cv2.bilateralFilter(p, 5, 1.5, 2.0), x)))
    x = sparse((1, 3, 10, 13), 0.7, 1.0, 3.0)
    cases.append(("bilateral_filter__d5_c3", "cv2.bilateralFilter(d=5, 2.0, 1.5) on a 3-channel image", "bilateral_filter",
                  {"diameter": 5, "sigma_color": 2.0, "sigma_space": 1.5}, [x],
                  _per_image(lambda im: cv2.bilateralFilter(im, 5, 2.0, 1.5), x)))
    x = sparse((2, 1, 7, 9), 0.5, 0.0, 90.0)
    cases.append(("invert_valid__default", "100 - x where x > 0.1", "invert_valid", {"threshold": 0.1, "max": 100.0}, [x],
                  np.where(x > 0.1, np.float32(100.0) - x, x)))
    a, b, c = sparse((1, 3, 5, 7), 0.5, 0.0, 2.0), sparse((1, 3, 5, 7), 0.9), sparse((1, 3, 5, 7), 0.5, 0.0, 2.0)
    m = (rng.random((1, 3, 5, 7)) < 0.5).astype(np.float32)
    cases.append(("select__fill_empty_mask", "y where cond < 0.1 and mask != 0, else x", "select",
                  {"mode": "fill_empty", "threshold": 0.1}, [a, b, c, m], np.where((c < 0.1) & (m != 0), b, a)))
    cases.append(("select__replace_valid", "y where x > 0.1, else x", "select",
                  {"mode": "replace_valid", "threshold": 0.1}, [a, b], np.where(a > 0.1, b, a)))
    x = sparse((2, 1, 11, 13), 0.08)
    cases.append(("column_fill_up__value", "top-most valid value copied upwards per column", "column_fill_up",
                  {"threshold": 0.1, "mode": "value"}, [x], _per_plane(column_fill_up, x)))
    cases.append(("column_fill_up__mask", "0 above the top-most valid pixel of each column, else 1", "column_fill_up",
                  {"threshold": 0.1, "mode": "mask"}, [x],
                  _per_plane(lambda p: column_top_mask(p).astype(np.float32), x)))
    return cases


def write_fixtures(out_dir, tolerance=1e-5):
    """Writes one model file per case into out_dir (graph + fixture.input.* / fixture.expected.*)."""
    import json
    from safetensors.numpy import save_file

    rng = np.random.default_rng(20180511)
    names = ["x", "y", "cond", "mask"]
    for name, desc, op, attrs, inputs, expected in fixture_cases(rng):
        ins = names[:len(inputs)]
        graph = {
            "format": "depthc-graph", "format_version": 1,
            "provenance": {"model": name, "source": "weights-format/tools/ipbasic.py (OpenCV " + cv2.__version__ + ")",
                           "licence": "Apache-2.0", "training_data": "none (random inputs)",
                           "input_conventions": {"units": "arbitrary"}},
            "inputs": [{"name": n, "dtype": "f32", "shape": list(t.shape)} for n, t in zip(ins, inputs)],
            "outputs": [{"name": "out", "dtype": "f32", "shape": list(expected.shape)}],
            "nodes": [{"name": name.split("__")[0], "op": op, "inputs": ins, "outputs": ["out"], "attrs": attrs}],
        }
        tensors = {f"fixture.input.{n}": np.ascontiguousarray(t, np.float32) for n, t in zip(ins, inputs)}
        tensors["fixture.expected.out"] = np.ascontiguousarray(expected, np.float32)
        meta = {"depthc.graph": json.dumps(graph),
                "depthc.fixture": json.dumps({"tolerance_rel_l2": tolerance, "description": desc + " (OpenCV reference)"})}
        path = os.path.join(out_dir, f"{name}.safetensors")
        save_file(tensors, path, metadata=meta)
        print(f"{os.path.getsize(path):7d} B  {name}")


def main():
    from safetensors.numpy import load_file

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    here = os.path.dirname(os.path.abspath(__file__))
    ap.add_argument("--shared", default=os.path.join(here, "..", "..", "..", "shared"))
    ap.add_argument("--fixtures", metavar="DIR", help="write the op fixtures (OpenCV expectations) into DIR instead")
    args = ap.parse_args()
    if args.fixtures:
        write_fixtures(args.fixtures)
        return 0
    ok = True
    for name, fn in VARIANTS.items():
        for frame in ("K1", "K3"):
            g = load_file(os.path.join(args.shared, "golden", "official", f"{name}__{frame}.safetensors"))
            ours = fn(g["sparse_depth"][0, 0])
            want = g["pred"][0, 0]
            diff = np.abs(ours.astype(np.float64) - want)
            within = (diff <= 0.01).mean() * 100.0
            gt = read_groundtruth(os.path.join(args.shared, "data", "kitti", "groundtruth", f"{frame}.png"))
            mae, rmse = scores(ours, gt)
            mae0, rmse0 = scores(want, gt)
            print(f"{name} {frame}: max |diff| {diff.max():.3e} m, {within:.3f}% within 1 cm; "
                  f"MAE {mae:.2f} mm (golden {mae0:.2f}), RMSE {rmse:.2f} mm (golden {rmse0:.2f})")
            ok &= within >= 99.0
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
