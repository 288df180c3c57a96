"""The high-frequency map with PyWavelets, the independent check of `depthc hf` (tests/integration/hf.rs):
`pywt.wavedec2` of the depth map to LEVELS, the deepest approximation set to zero, `pywt.waverec2`,
cropped to the map's size. Computed in float64 from the depth PNG's integer values / SCALE (256 for
KITTI, 1000 for NYU Depth v2), read with Pillow. LEVELS `adaptive` is ALWT, which PyWavelets lacks:
the PyTorch reference `depthc_torch.semantics.alwt` (its per-block maps are `high_frequency`, which
weights-format/tests/test_wavelet.py checks against PyWavelets).

Command line (used by the test):
    python3 hf_pywt.py OUT.safetensors NAME=DEPTH.png:SCALE:LEVELS:WAVELET:MODE ...
writes each map as NAME, [H, W] (computed in float64, stored as float32), to OUT.safetensors.
"""

import sys

import numpy as np
import pywt
import torch
from PIL import Image
from safetensors.numpy import save_file

from depthc_torch import semantics as S  # noqa: E402


def high_frequency(depth, levels, wavelet, mode):
    coeffs = pywt.wavedec2(depth, wavelet, mode=mode, level=levels)
    coeffs[0] = np.zeros_like(coeffs[0])
    return pywt.waverec2(coeffs, wavelet, mode=mode)[: depth.shape[0], : depth.shape[1]]


def main(argv):
    out, maps = argv[0], {}
    for spec in argv[1:]:
        name, rest = spec.split("=", 1)
        path, scale, levels, wavelet, mode = rest.rsplit(":", 4)
        raw = np.array(Image.open(path))
        if raw.ndim != 2:
            raise SystemExit(f"{path}: expected a single-channel depth PNG, got shape {raw.shape}")
        depth = raw.astype(np.float64) / float(scale)
        if levels == "adaptive":
            hf = S.alwt(torch.from_numpy(depth)[None, None], wavelet, mode)[0, 0].numpy()
        else:
            hf = high_frequency(depth, int(levels), wavelet, mode)
        maps[name] = np.ascontiguousarray(hf, dtype=np.float32)
    save_file(maps, out)


if __name__ == "__main__":
    main(sys.argv[1:])
