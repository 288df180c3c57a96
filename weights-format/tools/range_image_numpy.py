"""Spherical range-image projection in numpy, written independently of the engine: the check for
`depthc range-image` (tests/integration/range_image.rs) and the projection M²G-Net's training data would use.

The rule is RangeNet++'s (Milioto et al., IROS 2019; SemanticKITTI's `LaserScan.do_range_projection`),
written here from its description: depth r = ‖p‖, yaw = −atan2(y, x), pitch = asin(z / r),
proj_x = 0.5·(yaw/π + 1)·W, proj_y = (1 − (pitch + |fov_down|)/(|fov_up| + |fov_down|))·H, floored and
clamped; points are written in order of decreasing depth so that the nearest lands last and wins.
Computed in float64 from the scan's float32 coordinates.

Command line (used by the test):
    python3 range_image_numpy.py SCAN.bin PLY OUT.safetensors [--height 64 --width 2048
        --fov-up 3 --fov-down -25]
writes `row`, `col` (int32, per point), `range`, `mask` (H×W float32 reference image) and `ply`
(the points of PLY as read by `plyfile`, N×4 float32) to OUT.safetensors.
"""

import argparse

import numpy as np


def project(points, height=64, width=2048, fov_up=3.0, fov_down=-25.0):
    """points: N×4 float32 (x, y, z, intensity). Returns per-point (row, col) and the H×W range and
    mask images (nearest point per pixel); points with r = 0 or non-finite values are dropped
    (row = col = −1)."""
    xyz = points[:, :3].astype(np.float64)
    depth = np.linalg.norm(xyz, axis=1)
    ok = np.isfinite(depth) & (depth > 0) & np.isfinite(points[:, 3])
    fov_up_r, fov_down_r = np.radians(fov_up), np.radians(fov_down)
    fov = abs(fov_up_r) + abs(fov_down_r)
    with np.errstate(invalid="ignore", divide="ignore"):
        yaw = -np.arctan2(xyz[:, 1], xyz[:, 0])
        pitch = np.arcsin(np.clip(xyz[:, 2] / depth, -1, 1))
        proj_x = 0.5 * (yaw / np.pi + 1.0) * width
        proj_y = (1.0 - (pitch + abs(fov_down_r)) / fov) * height
    col = np.clip(np.floor(np.nan_to_num(proj_x)), 0, width - 1).astype(np.int32)
    row = np.clip(np.floor(np.nan_to_num(proj_y)), 0, height - 1).astype(np.int32)
    col[~ok], row[~ok] = -1, -1
    rng = np.zeros((height, width), np.float32)
    mask = np.zeros((height, width), np.float32)
    idx = np.nonzero(ok)[0]
    order = idx[np.argsort(depth[idx], kind="stable")[::-1]]  # far first: the nearest is written last
    rng[row[order], col[order]] = depth[order]
    mask[row[order], col[order]] = 1.0
    return row, col, rng, mask


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("scan")
    ap.add_argument("ply")
    ap.add_argument("out")
    ap.add_argument("--height", type=int, default=64)
    ap.add_argument("--width", type=int, default=2048)
    ap.add_argument("--fov-up", type=float, default=3.0)
    ap.add_argument("--fov-down", type=float, default=-25.0)
    a = ap.parse_args()
    from plyfile import PlyData
    from safetensors.numpy import save_file

    points = np.fromfile(a.scan, dtype="<f4").reshape(-1, 4)
    row, col, rng, mask = project(points, a.height, a.width, a.fov_up, a.fov_down)
    vertex = PlyData.read(a.ply)["vertex"]
    ply = np.stack([vertex[k] for k in ("x", "y", "z", "intensity")], axis=1).astype(np.float32)
    save_file(
        {"row": row, "col": col, "range": rng, "mask": mask, "ply": np.ascontiguousarray(ply)},
        a.out,
    )


if __name__ == "__main__":
    main()
