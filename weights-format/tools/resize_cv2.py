"""Reference for depthc's frame resize (src/io/resize.rs): OpenCV's ``cv2.resize(...,
interpolation=cv2.INTER_CUBIC)`` on float images, the resize Depth Anything V2's own pipeline
applies to its 0-1 float image, at the sizes its rule picks and at awkward ones.

    python3 weights-format/tools/resize_cv2.py OUT.safetensors

Writes, per case ``k``: ``k.input`` [1, C, H, W] float32 (seeded uniform 0-1) and ``k.expected``
[1, C, h, w] = cv2.resize of the float64 image (HWC) to (w, h), as float32.
"""

import sys

import cv2
import numpy as np
from safetensors.numpy import save_file

# (H, W, C, h, w): up and down, odd sizes, one channel, DAv2's NYU target 480x640 → 518x686.
CASES = [(48, 64, 3, 518 // 7, 686 // 7), (37, 23, 3, 60, 41), (30, 50, 1, 17, 29),
         (11, 13, 3, 11, 40), (64, 48, 3, 32, 24)]


def main(out):
    rng = np.random.default_rng(20261216)
    tensors = {}
    for k, (H, W, C, h, w) in enumerate(CASES):
        img = rng.uniform(0.0, 1.0, (H, W, C))
        res = cv2.resize(img, (w, h), interpolation=cv2.INTER_CUBIC)
        if res.ndim == 2:
            res = res[:, :, None]
        tensors[f"{k}.input"] = np.ascontiguousarray(img.transpose(2, 0, 1)[None], dtype=np.float32)
        tensors[f"{k}.expected"] = np.ascontiguousarray(res.transpose(2, 0, 1)[None], dtype=np.float32)
    save_file(tensors, out)


if __name__ == "__main__":
    main(sys.argv[1])
