"""Training and validation datasets: ``torch.utils.data.Dataset`` classes whose items are what the
engine's models take, by the engine's input names.

Every item is a dict of float32 tensors, channels first, no batch dimension, plus ``"name"`` (a
string naming the frame; the default collate makes a list of them):

* depth completion: ``sparse_depth`` [1, H, W] metres, 0 = no measurement; ``gt_depth`` [1, H, W]
  metres, 0 = no ground truth; ``rgb`` [3, H, W] in 0–1 (when asked for); ``intrinsics`` [4] =
  fx, fy, cx, cy in pixels of the returned image (after every crop and flip), pixel centres at
  integer coordinates (the KITTI / OpenCV convention, as ``depthc`` uses);
* range images: ``range_image`` [6, H, W] = range, x, y, z (metres, sensor frame), intensity,
  valid (1 where a point landed) — ``depthc range-image``'s channels, M²G-Net's input;
  ``dynamic_mask`` [1, H, W], 1 = hidden by a dynamic object; ``gt_range_image`` [6, H, W], the
  target (see ``RangeImages``).

Datasets (``make_dataset(kind, root, **kw)`` builds one by its ``KINDS`` name):

``KittiDepthCompletion(root, split="train", raw_root=None, rgb=False, intrinsics=False,
cameras=("image_02", "image_03"), depth_scale=256.0, transforms=(), seed=None)`` — "kitti".
    The KITTI depth-completion devkit's layout: sparse input
    ``ROOT/data_depth_velodyne/SPLIT/DRIVE/proj_depth/velodyne_raw/CAM/F.png``, ground truth
    ``ROOT/data_depth_annotated/SPLIT/DRIVE/proj_depth/groundtruth/CAM/F.png`` (when both zips
    were unpacked into one folder, ``ROOT/SPLIT/DRIVE/proj_depth/{velodyne_raw,groundtruth}`` is
    read instead). The frames are those with ground truth (the devkit annotates all but the first
    and last 5 of a drive); each must have its sparse input. ``rgb=True`` reads the raw data's
    ``RAW/DATE/DRIVE/CAM/data/F.png`` and ``intrinsics=True`` its ``RAW/DATE/calib_cam_to_cam.txt``
    (``P_rect_02`` for image_02, ``P_rect_03`` for image_03), RAW = ``raw_root`` (default ``root``),
    DATE = the drive's first 10 characters; a missing file is an error when asked for, at
    construction. KITTI frames differ in size (1242x375, 1241x376, 1224x370, ...): batch them
    with a crop, ``BottomCrop(352, 1216)`` being the benchmark's.
``KittiValSelection(root, rgb=True, intrinsics=True, depth_scale=256.0, transforms=(), seed=None)``
    — "kitti-valsel". The devkit's ``val_selection_cropped`` folder (1000 frames, already
    cropped to 352x1216): ``ROOT/velodyne_raw/D_velodyne_raw_F_image_0C.png`` paired with
    ``groundtruth_depth/D_groundtruth_depth_F_image_0C.png``, ``image/D_image_F_image_0C.png``
    and ``intrinsics/D_image_F_image_0C.txt`` (a 3x3 K, 9 numbers, for the cropped frame) by
    replacing the folder's token in the name.
``FlatFolder(root, depth_scale=256.0, rgb=None, intrinsics=None, transforms=(), seed=None)`` —
    "flat". A user's own frames as ``depthc complete`` reads them: ``ROOT/sparse/STEM.png`` with
    ``ROOT/gt/STEM.png``, ``ROOT/rgb/STEM.{png,jpg,jpeg}`` (that order) and one ``ROOT/calib.txt``
    for every frame (a KITTI raw ``calib_cam_to_cam.txt``, ``P_rect_02``, or a KITTI object
    calibration, ``P2``). The folder names ``depthc synth`` writes (``velodyne_raw/``,
    ``groundtruth/``, ``image/``) are read when ``sparse/``, ``gt/``, ``rgb/`` are absent.
    ``rgb`` / ``intrinsics``: ``None`` = used when the folder / calib.txt exists, ``True`` =
    required, ``False`` = not read; ``intrinsics`` may also be a fixed (fx, fy, cx, cy).
    Depth PNGs are uint16, metres = value / ``depth_scale`` (256 as KITTI; NYU-style millimetre
    PNGs pass 1000).
``NyuHdf5(root, split="train", n_samples=500, crop=(228, 304), sample_seed=0,
intrinsics=NYU_INTRINSICS, transforms=(), seed=None)`` — "nyu".
    NYU Depth v2 as the NLSPN / CSPN preprocessing stores it: ``ROOT/SPLIT/SCENE/NNNNN.h5``
    (files directly in ``ROOT/SPLIT`` are read too) with ``rgb`` (uint8, 3x480x640, channels
    first; 480x640x3 is accepted) and ``depth`` (float32 metres, 480x640). The recipe: **every
    second pixel** (rows and columns 0, 2, 4, ...: 240x320; chosen over a bilinear resize
    because it mixes no depths across object edges and is the downsampling of the engine's NYU
    golden frames), the centre ``crop`` (228x304, the standard evaluation crop: rows 6..234,
    columns 8..312), ``gt_depth`` = the dense depth, ``sparse_depth`` = ``n_samples`` pixels
    drawn uniformly without replacement from the valid (> 0) ones (all of them when fewer) and 0
    elsewhere. Sparse samples of ``split="val"`` are seeded by (``sample_seed``, index), so
    validation is the same every run and epoch; for ``"train"`` they come from the item's
    generator (below) and differ every epoch. Intrinsics: ``intrinsics`` of the full frame, by
    default NLSPN's 640x480 values (fx 518.858, fy 519.470, cx 325.582, cy 253.736), halved,
    minus the crop offset: [259.43, 259.73, 154.79, 120.87] for the standard crop. Non-finite or
    negative depths are 0.
``RangeImages(root, height=64, width=2048, fov_up=3.0, fov_down=-25.0, rings=False,
masks="masks", target="auto", transforms=(), seed=None)`` — "range". LiDAR scans
    ``ROOT/velodyne/STEM.bin`` (little-endian float32 x, y, z, reflectance; with ``rings=True``
    five floats, the fifth the ring index, nuScenes' layout) projected as ``depthc range-image``
    and ``depthc complete`` do (``src/io/range_image.rs``: RangeNet++'s spherical projection,
    column = floor(½(yaw/π + 1)·W) with yaw = −atan2(y, x), row = floor((fov_up − pitch) /
    (fov_up − fov_down)·H) with pitch = asin(z/r), both clamped; nearest point per pixel, the
    earlier point on equal range; points with r = 0 or a non-finite value dropped; with rings
    row = H − 1 − ring and rings ≥ H dropped), computed in float64 from the float32 records. The
    mask of each scan is ``ROOT/MASKS/STEM.png`` (8/16-bit grey, nonzero = masked; ``depthc
    synth --range-image`` writes 255) or ``STEM.exr`` (channel ``mask`` or the only one, > 0.5),
    one of the two, H x W of the range image, as ``src/batch/scans.rs`` pairs them; ``masks=None``
    gives all-zero masks. ``range_image`` is the projected scan as the engine feeds it (masked
    pixels are not zeroed: M²G-Net multiplies them out itself). ``target``: ``"scan"`` =
    ``gt_range_image`` is the scan itself (real data, where the masks are placed over seen
    scene), ``"range_gt"`` = ``ROOT/range_gt/STEM.exr`` (the static scene behind the moving cars,
    as ``depthc synth --range-image`` writes it), ``"auto"`` = ``"range_gt"`` when that folder
    exists. EXRs are read by ``read_exr`` (no OpenEXR dependency).

Transforms (``transforms=[...]``, applied in order; each is ``t(item, generator=None) -> item``
and ``Compose`` chains them). Every spatial key (``IMAGE_KEYS``) of an item is transformed alike,
and ``intrinsics`` always follows:

* ``BottomCrop(h, w)``: rows H−h..H, columns (W−w)//2 .. +w (KITTI's crop: 352x1216 of 1242x375
  is rows 23..375, columns 13..1229); cx −= left, cy −= top.
* ``RandomCrop(h, w, seed=None, generator=None)``: a uniformly drawn h x w window; same
  intrinsics rule.
* ``MaskedCrop(h, w, key="dynamic_mask", seed=None, generator=None)``: an h x w window holding
  a masked pixel: one pixel drawn uniformly among those where ``key`` > 0.5, then the window's
  top and left uniformly among those that contain it; uniform like ``RandomCrop`` when nothing is
  masked. The trainer's range-image crop: a window with no masked pixel gives M²G-Net nothing to
  fill (its reconstruction terms are 0), which a 64x128 crop of a 64x2048 scan with two cars is
  most of the time. Same intrinsics rule.
* ``HorizontalFlip(p=0.5, seed=None, generator=None)``: mirror the columns with probability p;
  cx' = W − 1 − cx (fx, fy unchanged). On range images the y channel is negated as well, so the
  points stay where the mirrored pixels say they are (column c ↔ W − 1 − c is yaw ↔ −yaw).
* ``ColorJitter(brightness=0, contrast=0, saturation=0, seed=None, generator=None)``: on ``rgb``
  only, in that fixed order, each factor uniform in [max(0, 1 − v), 1 + v] (torchvision's
  ranges): brightness scales, contrast blends with the mean grey level, saturation with the grey
  image (ITU-R 601 luma weights); clamped to 0–1.

Randomness: a dataset built with ``seed`` gives each item its own ``torch.Generator`` seeded by
(seed, epoch, index) — ``set_epoch(e)`` moves to the next epoch — so a run is reproducible
whatever the DataLoader's worker count; with ``seed=None`` transforms draw from torch's global
generator (which DataLoader seeds per worker from ``torch.manual_seed``). A transform built with
its own ``seed`` / ``generator`` uses that instead (handy alone; in DataLoader workers each copy
repeats the same stream, so prefer the dataset's seed there).

Errors: a missing folder, a dataset with no frames, a missing companion file, sparse / ground
truth / image of different sizes, an unreadable or wrongly encoded file (an 8-bit depth PNG, a
colour mask) raise ``DatasetError`` (a ``ValueError``) whose message starts with the path (a crop
larger than its frame names the frame). Companions are checked when the dataset is built, file
contents when an item is read.
"""

import os
import struct
import zlib
from functools import lru_cache

import numpy as np
import torch
from PIL import Image
from torch.utils.data import Dataset

__all__ = [
    "DatasetError", "IMAGE_KEYS", "KINDS", "make_dataset",
    "KittiDepthCompletion", "KittiValSelection", "FlatFolder", "NyuHdf5", "RangeImages",
    "Compose", "BottomCrop", "RandomCrop", "MaskedCrop", "HorizontalFlip", "ColorJitter",
    "read_depth_png", "read_rgb", "read_kitti_intrinsics", "read_k_matrix", "read_velodyne_bin",
    "read_mask", "read_exr", "read_range_image_exr", "project_range",
    "KITTI_DEPTH_SCALE", "NYU_INTRINSICS", "RANGE_IMAGE_CHANNELS",
]

KITTI_DEPTH_SCALE = 256.0
# NLSPN's NYU Depth v2 intrinsics of the 640x480 frame (fx, fy, cx, cy).
NYU_INTRINSICS = (5.1885790117450188e02, 5.1946961112127485e02,
                  3.2558244941119034e02, 2.5373616633400465e02)
RANGE_IMAGE_CHANNELS = ("range", "x", "y", "z", "intensity", "mask")
# The keys that are images (…, H, W): every spatial transform applies to all of them.
IMAGE_KEYS = ("sparse_depth", "gt_depth", "rgb", "range_image", "dynamic_mask", "gt_range_image")
_RANGE_KEYS = ("range_image", "gt_range_image")


class DatasetError(ValueError):
    """A dataset's files are missing, empty, unreadable or inconsistent; the message names the
    path."""


# ---------------------------------------------------------------------------------------------
# Readers


def _load_image(path, rgb=False):
    """``(mode, array)`` of an image file (converted to 8-bit RGB with ``rgb``); any failure to
    read it is a DatasetError naming it."""
    try:
        with Image.open(path) as im:
            mode = im.mode
            if rgb:
                im = im.convert("RGB")
            return mode, np.array(im)
    except FileNotFoundError:
        raise DatasetError(f"{path}: no such file") from None
    except (OSError, ValueError, SyntaxError) as e:  # PIL's decoding errors
        raise DatasetError(f"{path}: cannot read the image ({e})") from None


def read_depth_png(path, scale=KITTI_DEPTH_SCALE):
    """A uint16 grey depth PNG as float32 metres (value / ``scale``), 0 = no measurement."""
    mode, a = _load_image(path)
    if mode not in ("I;16", "I;16B", "I;16L", "I") or a.ndim != 2:
        raise DatasetError(f"{path}: a depth PNG is 16-bit grey (metres = value / {scale:g}); "
                           f"this one is {mode}")
    if a.dtype != np.uint16 and (a.min() < 0 or a.max() > 65535):
        raise DatasetError(f"{path}: values outside 0..65535 are not a 16-bit depth PNG")
    return a.astype(np.float32) / np.float32(scale)


def read_rgb(path):
    """A colour image (PNG or JPEG; grey and RGBA are converted) as float32 [3, H, W] in 0–1."""
    _, a = _load_image(path, rgb=True)
    return np.ascontiguousarray(a.transpose(2, 0, 1), dtype=np.float32) / np.float32(255.0)


def _calib_entries(path):
    """The ``KEY: values`` lines of a KITTI calibration file (``#`` comments skipped)."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            lines = f.read().splitlines()
    except OSError as e:
        raise DatasetError(f"{path}: cannot read the calibration ({e.strerror or e})") from None
    entries = {}
    for line in lines:
        line = line.strip()
        if line.startswith("#") or ":" not in line:
            continue
        key, value = line.split(":", 1)
        entries.setdefault(key.strip(), value.strip())
    return entries


def _numbers(path, text, n, what):
    try:
        values = [float(t) for t in text.split()]
    except ValueError:
        raise DatasetError(f"{path}: {what} is not {n} numbers: '{text}'") from None
    if len(values) != n:
        raise DatasetError(f"{path}: {what} has {len(values)} numbers, not {n}")
    return values


def read_kitti_intrinsics(path, camera=2):
    """(fx, fy, cx, cy) of camera ``camera`` (2 = left colour, 3 = right) from a KITTI calibration:
    ``P_rect_0C`` (raw data ``calib_cam_to_cam.txt``) or ``PC`` (object benchmark); fx = P[0,0],
    fy = P[1,1], cx = P[0,2], cy = P[1,2] of the 3x4 projection."""
    try:
        stamp = os.stat(path).st_mtime_ns
    except OSError:
        stamp = None  # _calib_entries names the problem
    return _kitti_intrinsics(os.fspath(path), int(camera), stamp)


@lru_cache(maxsize=256)  # every frame of a drive shares one file; keyed by its mtime too
def _kitti_intrinsics(path, camera, _stamp):
    entries = _calib_entries(path)
    for key in (f"P_rect_0{camera}", f"P{camera}"):
        if key in entries:
            p = _numbers(path, entries[key], 12, key)
            k = (p[0], p[5], p[2], p[6])
            if not (np.all(np.isfinite(k)) and k[0] > 0 and k[1] > 0):
                raise DatasetError(f"{path}: {key} gives fx, fy, cx, cy = {k}: not a camera")
            return k
    raise DatasetError(f"{path}: no camera-{camera} projection (neither P_rect_0{camera} of a "
                       f"calib_cam_to_cam.txt nor P{camera} of an object calibration)")


def read_k_matrix(path):
    """(fx, fy, cx, cy) of a text file holding a 3x3 K matrix as 9 numbers (row-major), as in
    KITTI's ``val_selection_cropped/intrinsics``."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            text = f.read()
    except OSError as e:
        raise DatasetError(f"{path}: cannot read the intrinsics ({e.strerror or e})") from None
    k = _numbers(path, text, 9, "a 3x3 K matrix")
    return k[0], k[4], k[2], k[5]


def read_velodyne_bin(path, fields=4):
    """A scan of little-endian float32 records (x, y, z, reflectance[, ring]) as N x ``fields``."""
    try:
        raw = np.fromfile(path, dtype="<f4")
    except OSError as e:
        raise DatasetError(f"{path}: cannot read the scan ({e.strerror or e})") from None
    if raw.size % fields:
        raise DatasetError(f"{path}: {raw.size * 4} bytes is not a multiple of {4 * fields}: not a "
                           f"scan of {fields} float32 per point")
    return raw.reshape(-1, fields)


def read_mask(path):
    """A dynamic-object mask as float32 H x W, 1 = masked: a grey 8/16-bit PNG (nonzero) or an EXR
    (its channel ``mask``, else its only channel; > 0.5), as ``depthc`` reads them."""
    if str(path).lower().endswith(".exr"):
        channels = read_exr(path)
        if "mask" in channels:
            plane = channels["mask"]
        elif len(channels) == 1:
            plane = next(iter(channels.values()))
        else:
            raise DatasetError(f"{path}: a mask EXR has a channel 'mask' or a single channel; "
                               f"this one has {', '.join(channels)}")
        return (plane > 0.5).astype(np.float32)
    mode, a = _load_image(path)
    if mode not in ("1", "L", "I;16", "I;16B", "I;16L", "I") or a.ndim != 2:
        raise DatasetError(f"{path}: a mask PNG is 8- or 16-bit grey (one channel); this one is "
                           f"{mode}")
    return (a != 0).astype(np.float32)


# A minimal OpenEXR reader: single-part scanline or one-level tiled files, NONE / RLE / ZIPS / ZIP
# compression, UINT / HALF / FLOAT channels. depthc writes RLE in 64x64 tiles (the exr crate's
# FAST_LOSSLESS); this avoids depending on OpenEXR's Python bindings for that.
_EXR_TYPES = {0: np.dtype("<u4"), 1: np.dtype("<f2"), 2: np.dtype("<f4")}
_EXR_LINES = {0: 1, 1: 1, 2: 1, 3: 16}  # scanlines per chunk, by compression
_EXR_COMPRESSION = ["NONE", "RLE", "ZIPS", "ZIP", "PIZ", "PXR24", "B44", "B44A", "DWAA", "DWAB"]


def _cstr(data, pos):
    end = data.index(b"\0", pos)
    return data[pos:end].decode("latin-1"), end + 1


def _rle_decode(raw):
    out = bytearray()
    i, n = 0, len(raw)
    while i < n:
        count = raw[i] - 256 if raw[i] > 127 else raw[i]
        if count < 0:  # a literal run of -count bytes
            out += raw[i + 1:i + 1 - count]
            i += 1 - count
        else:  # one byte repeated count + 1 times
            out += raw[i + 1:i + 2] * (count + 1)
            i += 2
    return bytes(out)


def _exr_block(raw, compression, expected):
    """The uncompressed bytes of one chunk (a chunk that would not shrink is stored as is)."""
    if compression == 0 or len(raw) == expected:
        t = raw
    else:
        if compression == 1:
            t = _rle_decode(raw)
        elif compression in (2, 3):
            t = zlib.decompress(raw)
        else:
            raise ValueError(f"{_EXR_COMPRESSION[compression]} compression is not supported "
                             "(NONE, RLE, ZIPS, ZIP are)")
        # RLE and ZIP store byte deltas (+128) of the two halves of the interleaved bytes.
        d = np.frombuffer(t, np.uint8).astype(np.int64)
        d[1:] -= 128
        d = (np.cumsum(d) & 0xFF).astype(np.uint8)
        t = np.empty_like(d)
        half = (len(d) + 1) // 2
        t[0::2], t[1::2] = d[:half], d[half:]
        t = t.tobytes()
    if len(t) != expected:
        raise ValueError(f"a chunk holds {len(t)} bytes, {expected} expected")
    return t


def _decode_exr(data):
    if data[:4] != b"\x76\x2f\x31\x01":
        raise ValueError("not an OpenEXR file")
    version = struct.unpack_from("<I", data, 4)[0]
    if version & 0x1800:
        raise ValueError("multi-part and deep EXR files are not supported")
    tiled = bool(version & 0x200)
    pos, attrs = 8, {}
    while data[pos] != 0:
        name, pos = _cstr(data, pos)
        _, pos = _cstr(data, pos)
        (size,) = struct.unpack_from("<i", data, pos)
        attrs[name] = data[pos + 4:pos + 4 + size]
        pos += 4 + size
    pos += 1
    channels, cl = [], attrs["channels"]
    at = 0
    while cl[at] != 0:
        name, at = _cstr(cl, at)
        ptype, _, xs, ys = struct.unpack_from("<iB3xii", cl, at)
        at += 16
        if (xs, ys) != (1, 1):
            raise ValueError(f"channel '{name}' is subsampled")
        channels.append((name, _EXR_TYPES[ptype]))
    compression = attrs["compression"][0]
    if compression >= len(_EXR_COMPRESSION):
        raise ValueError(f"unknown compression {compression}")
    xmin, ymin, xmax, ymax = struct.unpack("<4i", attrs["dataWindow"])
    w, h = xmax - xmin + 1, ymax - ymin + 1
    if tiled:
        tw, th, mode = struct.unpack("<IIB", attrs["tiles"])
        if mode & 0xF:
            raise ValueError("mipmapped / ripmapped EXR files are not supported")
        count = -(-w // tw) * -(-h // th)
    else:
        lines = _EXR_LINES.get(compression, 0)
        if not lines:
            raise ValueError(f"{_EXR_COMPRESSION[compression]} compression is not supported "
                             "(NONE, RLE, ZIPS, ZIP are)")
        count = -(-h // lines)
    offsets = struct.unpack_from(f"<{count}Q", data, pos)
    pixel = sum(dt.itemsize for _, dt in channels)
    planes = {name: np.zeros((h, w), np.float32) for name, _ in channels}
    for off in offsets:
        if tiled:
            tx, ty, _, _, size = struct.unpack_from("<5i", data, off)
            x0, y0, body = tx * tw, ty * th, off + 20
            bw, bh = min(tw, w - x0), min(th, h - y0)
        else:
            y, size = struct.unpack_from("<2i", data, off)
            x0, y0, body = 0, y - ymin, off + 8
            bw, bh = w, min(lines, h - y0)
        block = _exr_block(data[body:body + size], compression, bw * bh * pixel)
        # Each line of a block: every channel's samples of that line, channel after channel.
        rows = np.frombuffer(block, np.uint8).reshape(bh, bw * pixel)
        col = 0
        for name, dt in channels:
            n = bw * dt.itemsize
            values = np.ascontiguousarray(rows[:, col:col + n]).view(dt)
            planes[name][y0:y0 + bh, x0:x0 + bw] = values
            col += n
    return planes


def write_exr(path, planes):
    """A one-part scanline EXR, no compression, FLOAT channels ``planes`` ({name: H x W}), as
    ``depthc`` reads them (the trainer's range-image validation writes predictions with it)."""
    names = sorted(planes)
    h, w = np.asarray(planes[names[0]]).shape

    def attr(name, typ, value):
        return name.encode() + b"\0" + typ.encode() + b"\0" + struct.pack("<i", len(value)) + value

    chlist = b"".join(n.encode() + b"\0" + struct.pack("<iB3xii", 2, 0, 1, 1) for n in names) + b"\0"
    header = (b"\x76\x2f\x31\x01" + struct.pack("<I", 2)
              + attr("channels", "chlist", chlist) + attr("compression", "compression", b"\x00")
              + attr("dataWindow", "box2i", struct.pack("<4i", 0, 0, w - 1, h - 1))
              + attr("displayWindow", "box2i", struct.pack("<4i", 0, 0, w - 1, h - 1))
              + attr("lineOrder", "lineOrder", b"\x00")
              + attr("pixelAspectRatio", "float", struct.pack("<f", 1.0))
              + attr("screenWindowCenter", "v2f", struct.pack("<2f", 0, 0))
              + attr("screenWindowWidth", "float", struct.pack("<f", 1.0)) + b"\0")
    arrays = [np.asarray(planes[n], "<f4") for n in names]
    lines = [struct.pack("<2i", y, 4 * w * len(names)) + b"".join(a[y].tobytes() for a in arrays)
             for y in range(h)]
    at, offsets = len(header) + 8 * h, []
    for line in lines:
        offsets.append(at)
        at += len(line)
    with open(path, "wb") as f:
        f.write(header + struct.pack(f"<{h}Q", *offsets) + b"".join(lines))


def read_exr(path):
    """``{channel name: float32 H x W}`` of an EXR file (single part, scanlines or one-level tiles,
    NONE / RLE / ZIPS / ZIP compression — what ``depthc`` writes)."""
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise DatasetError(f"{path}: cannot read ({e.strerror or e})") from None
    try:
        return _decode_exr(data)
    except (ValueError, KeyError, IndexError, struct.error, zlib.error) as e:
        what = f"no '{e.args[0]}' attribute" if isinstance(e, KeyError) else str(e)
        raise DatasetError(f"{path}: not a readable EXR ({what})") from None


def read_range_image_exr(path):
    """A range-image EXR (``depthc range-image``: channels range, x, y, z, intensity, mask) as
    float32 [6, H, W] in that order."""
    channels = read_exr(path)
    missing = [c for c in RANGE_IMAGE_CHANNELS if c not in channels]
    if missing:
        raise DatasetError(f"{path}: not a range image: no channel '{missing[0]}' (a range image "
                           f"has {', '.join(RANGE_IMAGE_CHANNELS)}; this file has "
                           f"{', '.join(channels)})")
    return np.stack([channels[c] for c in RANGE_IMAGE_CHANNELS])


def project_range(points, height=64, width=2048, fov_up=3.0, fov_down=-25.0, rings=None):
    """The range image [6, H, W] (range, x, y, z, intensity, valid) of N x 4 float32 points, by
    ``depthc``'s rule (``src/io/range_image.rs``, ``project_range``); with ``rings`` (N ring
    indices) the row is H − 1 − ring."""
    if not (height > 0 and width > 0 and np.isfinite(fov_up) and np.isfinite(fov_down)
            and fov_up > fov_down and fov_up <= 90 and fov_down >= -90):
        raise ValueError(f"range image {height}x{width}, fov {fov_up}°..{fov_down}°: need a "
                         "positive size and fov_up above fov_down, both within ±90°")
    p = np.asarray(points, np.float32)
    x, y, z = (p[:, k].astype(np.float64) for k in range(3))
    with np.errstate(invalid="ignore", over="ignore"):
        r = np.sqrt(x * x + y * y + z * z)
    ok = np.isfinite(r) & (r > 0) & np.isfinite(p[:, 3])
    if rings is not None:
        rings = np.asarray(rings, np.int64)
        ok &= rings < height
    idx = np.nonzero(ok)[0]
    yaw = -np.arctan2(y[idx], x[idx])
    col = np.clip(np.floor(0.5 * (yaw / np.pi + 1.0) * width), 0, width - 1).astype(np.int64)
    if rings is None:
        up, down = np.radians(fov_up), np.radians(fov_down)
        pitch = np.arcsin(np.clip(z[idx] / r[idx], -1.0, 1.0))
        row = np.clip(np.floor((up - pitch) / (up - down) * height), 0, height - 1).astype(np.int64)
    else:
        row = height - 1 - rings[idx]
    px = row * width + col
    # Nearest first, the earlier point first on equal range: each pixel's first entry wins.
    order = np.lexsort((idx, r[idx]))
    _, first = np.unique(px[order], return_index=True)
    win = order[first]
    out = np.zeros((6, height * width), np.float32)
    pts = idx[win]
    out[0, px[win]] = r[pts].astype(np.float32)
    out[1:5, px[win]] = p[pts, :4].T
    out[5, px[win]] = 1.0
    return out.reshape(6, height, width)


# ---------------------------------------------------------------------------------------------
# Transforms


def _image_keys(item):
    return [k for k in IMAGE_KEYS if k in item]


def _size(item):
    """The (H, W) shared by every image of ``item``."""
    sizes = {k: tuple(item[k].shape[-2:]) for k in _image_keys(item)}
    if len(set(sizes.values())) != 1:
        raise DatasetError(f"{item.get('name', '?')}: images of different sizes {sizes}")
    return next(iter(sizes.values()))


def _crop(item, top, left, h, w):
    out = dict(item)
    for k in _image_keys(item):
        out[k] = item[k][..., top:top + h, left:left + w]
    if "intrinsics" in item:
        k = item["intrinsics"].clone()
        k[2] -= left
        k[3] -= top
        out["intrinsics"] = k
    return out


def _check_fits(item, h, w, what):
    H, W = _size(item)
    if H < h or W < w:
        raise DatasetError(f"{item.get('name', '?')}: {W}x{H} (WxH) is smaller than the "
                           f"{what} {w}x{h}")
    return H, W


class _Random:
    """A transform's random source: its own generator (``seed`` / ``generator``), else the one the
    dataset passes per item, else torch's global generator (``None``)."""

    def __init__(self, seed=None, generator=None):
        if seed is not None and generator is not None:
            raise ValueError("give a seed or a generator, not both")
        self.generator = torch.Generator().manual_seed(seed) if seed is not None else generator

    def _gen(self, generator):
        return self.generator if self.generator is not None else generator

    def _uniform(self, generator, lo, hi):
        return lo + (hi - lo) * float(torch.rand((), generator=self._gen(generator)))

    def _randint(self, generator, n):
        """Uniform in 0..n-1."""
        return int(torch.randint(n, (), generator=self._gen(generator)))


class Compose:
    """Applies transforms in order, passing each the item's generator."""

    def __init__(self, transforms):
        self.transforms = list(transforms)

    def __call__(self, item, generator=None):
        for t in self.transforms:
            item = t(item, generator)
        return item

    def __repr__(self):
        return f"Compose({self.transforms!r})"


class BottomCrop:
    """The bottom-centre h x w window (KITTI's crop): rows H−h..H, columns (W−w)//2 onwards;
    cx −= left, cy −= top."""

    def __init__(self, h, w):
        self.h, self.w = int(h), int(w)

    def __call__(self, item, generator=None):
        H, W = _check_fits(item, self.h, self.w, "bottom crop")
        return _crop(item, H - self.h, (W - self.w) // 2, self.h, self.w)

    def __repr__(self):
        return f"BottomCrop({self.h}, {self.w})"


class RandomCrop(_Random):
    """A uniformly drawn h x w window (top, then left drawn); cx −= left, cy −= top."""

    def __init__(self, h, w, seed=None, generator=None):
        super().__init__(seed, generator)
        self.h, self.w = int(h), int(w)

    def __call__(self, item, generator=None):
        H, W = _check_fits(item, self.h, self.w, "random crop")
        top = self._randint(generator, H - self.h + 1)
        left = self._randint(generator, W - self.w + 1)
        return _crop(item, top, left, self.h, self.w)

    def __repr__(self):
        return f"RandomCrop({self.h}, {self.w})"


class MaskedCrop(_Random):
    """An h x w window containing a pixel drawn uniformly among the masked ones (``key`` > 0.5),
    its top and left then uniform among the windows that contain that pixel; a uniform window
    when nothing is masked. cx −= left, cy −= top."""

    def __init__(self, h, w, key="dynamic_mask", seed=None, generator=None):
        super().__init__(seed, generator)
        self.h, self.w, self.key = int(h), int(w), key

    def __call__(self, item, generator=None):
        H, W = _check_fits(item, self.h, self.w, "masked crop")
        if self.key not in item:
            raise DatasetError(f"{item.get('name', '?')}: masked crop: no {self.key!r}")
        hits = torch.nonzero(item[self.key].reshape(-1, H, W)[0] > 0.5)
        if len(hits) == 0:
            top = self._randint(generator, H - self.h + 1)
            left = self._randint(generator, W - self.w + 1)
        else:
            r, c = (int(v) for v in hits[self._randint(generator, len(hits))])
            # windows containing (r, c): top in [r − h + 1, r], clamped to the image
            t0, t1 = max(0, r - self.h + 1), min(r, H - self.h)
            l0, l1 = max(0, c - self.w + 1), min(c, W - self.w)
            top = t0 + self._randint(generator, t1 - t0 + 1)
            left = l0 + self._randint(generator, l1 - l0 + 1)
        return _crop(item, top, left, self.h, self.w)

    def __repr__(self):
        return f"MaskedCrop({self.h}, {self.w}, key={self.key!r})"


class HorizontalFlip(_Random):
    """Mirrors every image left–right with probability ``p``: pixel column x moves to W − 1 − x,
    cx' = W − 1 − cx; range images also get y → −y (their geometry mirrored with them)."""

    def __init__(self, p=0.5, seed=None, generator=None):
        super().__init__(seed, generator)
        self.p = float(p)

    def __call__(self, item, generator=None):
        if not self._uniform(generator, 0.0, 1.0) < self.p:
            return item
        _, W = _size(item)
        out = dict(item)
        for k in _image_keys(item):
            out[k] = torch.flip(item[k], dims=[-1])
        for k in _RANGE_KEYS:
            if k in out:
                out[k] = out[k].clone()
                out[k][2] = -out[k][2]
        if "intrinsics" in item:
            k = item["intrinsics"].clone()
            k[2] = W - 1 - k[2]
            out["intrinsics"] = k
        return out

    def __repr__(self):
        return f"HorizontalFlip(p={self.p})"


class ColorJitter(_Random):
    """Random brightness, contrast and saturation of ``rgb`` (other keys untouched); each factor
    uniform in [max(0, 1 − v), 1 + v], applied in that order, clamped to 0–1."""

    _LUMA = torch.tensor([0.299, 0.587, 0.114]).view(3, 1, 1)

    def __init__(self, brightness=0.0, contrast=0.0, saturation=0.0, seed=None, generator=None):
        super().__init__(seed, generator)
        for name, v in (("brightness", brightness), ("contrast", contrast),
                        ("saturation", saturation)):
            if not v >= 0:
                raise ValueError(f"ColorJitter {name}={v}: must be ≥ 0")
        self.brightness, self.contrast, self.saturation = brightness, contrast, saturation

    def _factor(self, generator, v):
        return self._uniform(generator, max(0.0, 1.0 - v), 1.0 + v)

    def __call__(self, item, generator=None):
        if "rgb" not in item:
            return item
        img = item["rgb"]
        if self.brightness:
            img = (img * self._factor(generator, self.brightness)).clamp(0, 1)
        if self.contrast:
            f = self._factor(generator, self.contrast)
            mean = (img * self._LUMA).sum(0).mean()
            img = (f * img + (1 - f) * mean).clamp(0, 1)
        if self.saturation:
            f = self._factor(generator, self.saturation)
            grey = (img * self._LUMA).sum(0, keepdim=True)
            img = (f * img + (1 - f) * grey).clamp(0, 1)
        out = dict(item)
        out["rgb"] = img.contiguous()
        return out

    def __repr__(self):
        return (f"ColorJitter(brightness={self.brightness}, contrast={self.contrast}, "
                f"saturation={self.saturation})")


# ---------------------------------------------------------------------------------------------
# Datasets


def _mix(*parts):
    """A 63-bit seed from integers (numpy's SeedSequence: well mixed and stable across runs)."""
    return int(np.random.SeedSequence([int(p) & 0xFFFFFFFFFFFFFFFF for p in parts])
               .generate_state(1, np.uint64)[0] >> np.uint64(1))


def _tensor(a):
    return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))


def _need_dir(path, what):
    if not os.path.isdir(path):
        raise DatasetError(f"{path}: no such folder ({what})")
    return path


def _listdir(path, exts):
    """The files of ``path`` whose name ends with one of ``exts`` (lower case), sorted."""
    try:
        names = os.listdir(path)
    except OSError as e:
        raise DatasetError(f"{path}: cannot list the folder ({e.strerror or e})") from None
    return sorted(n for n in names if n.lower().endswith(exts)
                  and os.path.isfile(os.path.join(path, n)))


def _need_file(path, what):
    if not os.path.isfile(path):
        raise DatasetError(f"{path}: no such file ({what})")
    return path


def _none_found(path, what):
    return DatasetError(f"{path}: no frames found ({what})")


class _Frames(Dataset):
    """Shared machinery: ``self.frames`` (one entry per item), ``_load(frame, index, generator)``
    → item, then the transforms."""

    def __init__(self, transforms=(), seed=None):
        self.transforms = Compose(transforms or ())
        self.seed = seed
        self.epoch = 0
        self.frames = []

    def set_epoch(self, epoch):
        """Selects the epoch whose per-item generators a seeded dataset uses."""
        self.epoch = int(epoch)

    def item_generator(self, index):
        """The generator of item ``index`` this epoch (``None`` without a seed: global RNG)."""
        if self.seed is None:
            return None
        return torch.Generator().manual_seed(_mix(self.seed, self.epoch, index))

    def __len__(self):
        return len(self.frames)

    def __getitem__(self, index):
        index = range(len(self.frames))[index]  # negative indices; IndexError past the end
        g = self.item_generator(index)
        item = self._load(self.frames[index], index, g)
        return self.transforms(item, g)


class _DepthFrame:
    """The files of one depth-completion frame; ``intrinsics``: None, a tuple, ("calib", path,
    camera) or ("k", path)."""

    __slots__ = ("name", "sparse", "gt", "rgb", "intrinsics")

    def __init__(self, name, sparse, gt, rgb=None, intrinsics=None):
        self.name, self.sparse, self.gt, self.rgb, self.intrinsics = name, sparse, gt, rgb, intrinsics


def _frame_intrinsics(src):
    if src[0] == "calib":
        return read_kitti_intrinsics(src[1], src[2])
    if src[0] == "k":
        return read_k_matrix(src[1])
    return src[1]


def _same_size(path_a, a, path_b, b):
    if a.shape[-2:] != b.shape[-2:]:
        (ha, wa), (hb, wb) = a.shape[-2:], b.shape[-2:]
        raise DatasetError(f"{path_b}: {wb}x{hb} (WxH), but {path_a} is {wa}x{ha}")


class _DepthDataset(_Frames):
    depth_scale = KITTI_DEPTH_SCALE

    def _load(self, frame, index, generator):
        sparse = read_depth_png(frame.sparse, self.depth_scale)
        gt = read_depth_png(frame.gt, self.depth_scale)
        _same_size(frame.sparse, sparse, frame.gt, gt)
        item = {"name": frame.name, "sparse_depth": _tensor(sparse[None]),
                "gt_depth": _tensor(gt[None])}
        if frame.rgb is not None:
            rgb = read_rgb(frame.rgb)
            _same_size(frame.sparse, sparse, frame.rgb, rgb)
            item["rgb"] = _tensor(rgb)
        if frame.intrinsics is not None:
            item["intrinsics"] = _tensor(np.array(_frame_intrinsics(frame.intrinsics), np.float64))
        return item


class KittiDepthCompletion(_DepthDataset):
    """KITTI depth completion in the devkit's layout (see the module docstring)."""

    def __init__(self, root, split="train", raw_root=None, rgb=False, intrinsics=False,
                 cameras=("image_02", "image_03"), depth_scale=KITTI_DEPTH_SCALE,
                 transforms=(), seed=None):
        super().__init__(transforms, seed)
        if split not in ("train", "val"):
            raise ValueError(f"split '{split}': 'train' or 'val'")
        for cam in cameras:
            if cam not in ("image_02", "image_03"):
                raise ValueError(f"camera '{cam}': 'image_02' or 'image_03'")
        self.depth_scale = float(depth_scale)
        root = os.fspath(root)
        raw_root = os.fspath(raw_root) if raw_root is not None else root
        sparse_base = self._base(root, "data_depth_velodyne", split, "velodyne_raw")
        gt_base = self._base(root, "data_depth_annotated", split, "groundtruth")
        if rgb:
            _need_dir(raw_root, "the KITTI raw data, for rgb=True")
        for drive in sorted(os.listdir(gt_base)):
            date = drive[:10]
            calib = os.path.join(raw_root, date, "calib_cam_to_cam.txt")
            for cam in cameras:
                gt_dir = os.path.join(gt_base, drive, "proj_depth", "groundtruth", cam)
                if not os.path.isdir(gt_dir):
                    continue
                for f in _listdir(gt_dir, (".png",)):
                    gt = os.path.join(gt_dir, f)
                    sparse = os.path.join(sparse_base, drive, "proj_depth", "velodyne_raw", cam, f)
                    _need_file(sparse, f"the sparse input of {gt}")
                    image = None
                    if rgb:
                        image = _need_file(os.path.join(raw_root, date, drive, cam, "data", f),
                                           f"the colour image of {gt}")
                    k = None
                    if intrinsics:
                        k = ("calib", _need_file(calib, f"the calibration of {gt}"), int(cam[-1]))
                    self.frames.append(_DepthFrame(f"{drive}/{cam}/{f[:-4]}", sparse, gt,
                                                   image, k))
        if not self.frames:
            raise _none_found(gt_base, f"no DRIVE/proj_depth/groundtruth/{{{','.join(cameras)}}}"
                                       "/*.png")

    @staticmethod
    def _base(root, archive, split, kind):
        """ROOT/ARCHIVE/SPLIT, or ROOT/SPLIT when both archives were unpacked into ROOT."""
        own = os.path.join(root, archive, split)
        if os.path.isdir(own):
            return own
        merged = os.path.join(root, split)
        if os.path.isdir(merged) and any(
                os.path.isdir(os.path.join(merged, d, "proj_depth", kind))
                for d in os.listdir(merged)):
            return merged
        raise DatasetError(f"{own}: no such folder (KITTI depth completion {kind}; nor "
                           f"{merged}/DRIVE/proj_depth/{kind})")


class KittiValSelection(_DepthDataset):
    """KITTI's ``val_selection_cropped`` (see the module docstring)."""

    def __init__(self, root, rgb=True, intrinsics=True, depth_scale=KITTI_DEPTH_SCALE,
                 transforms=(), seed=None):
        super().__init__(transforms, seed)
        self.depth_scale = float(depth_scale)
        root = os.fspath(root)
        sparse_dir = _need_dir(os.path.join(root, "velodyne_raw"), "val_selection_cropped")
        gt_dir = _need_dir(os.path.join(root, "groundtruth_depth"), "val_selection_cropped")
        image_dir = os.path.join(root, "image")
        k_dir = os.path.join(root, "intrinsics")
        if rgb:
            _need_dir(image_dir, "val_selection_cropped colour images, for rgb=True")
        if intrinsics:
            _need_dir(k_dir, "val_selection_cropped intrinsics, for intrinsics=True")
        token = "_velodyne_raw_"
        for f in _listdir(sparse_dir, (".png",)):
            sparse = os.path.join(sparse_dir, f)
            if token not in f:
                raise DatasetError(f"{sparse}: not a val_selection_cropped name "
                                   f"(DRIVE{token}FRAME_image_0C.png)")
            gt = _need_file(os.path.join(gt_dir, f.replace(token, "_groundtruth_depth_", 1)),
                            f"the ground truth of {sparse}")
            image_name = f.replace(token, "_image_", 1)
            image = None
            if rgb:
                image = _need_file(os.path.join(image_dir, image_name),
                                   f"the colour image of {sparse}")
            k = None
            if intrinsics:
                k = ("k", _need_file(os.path.join(k_dir, image_name[:-4] + ".txt"),
                                     f"the intrinsics of {sparse}"))
            self.frames.append(_DepthFrame(f.replace(token, "_", 1)[:-4], sparse, gt, image, k))
        if not self.frames:
            raise _none_found(sparse_dir, f"no *{token}*.png")


class FlatFolder(_DepthDataset):
    """A folder of sparse/, gt/, optional rgb/ and calib.txt (see the module docstring)."""

    FOLDERS = {"sparse": ("sparse", "velodyne_raw"), "gt": ("gt", "groundtruth"),
               "rgb": ("rgb", "image")}
    RGB_EXTENSIONS = (".png", ".jpg", ".jpeg")

    def __init__(self, root, depth_scale=KITTI_DEPTH_SCALE, rgb=None, intrinsics=None,
                 transforms=(), seed=None):
        super().__init__(transforms, seed)
        self.depth_scale = float(depth_scale)
        root = _need_dir(os.fspath(root), "a dataset folder with sparse/ and gt/")
        sparse_dir = self._folder(root, "sparse", required=True)
        gt_dir = self._folder(root, "gt", required=True)
        rgb_dir = None if rgb is False else self._folder(root, "rgb", required=bool(rgb))
        k = None
        if isinstance(intrinsics, (tuple, list, np.ndarray, torch.Tensor)):
            values = tuple(float(v) for v in intrinsics)
            if len(values) != 4:
                raise ValueError(f"intrinsics {intrinsics}: fx, fy, cx, cy")
            k = ("fixed", values)
        elif intrinsics is not False:
            calib = os.path.join(root, "calib.txt")
            if intrinsics:
                _need_file(calib, "the camera calibration, for intrinsics=True")
            if os.path.isfile(calib):
                k = ("calib", calib, 2)
        for f in _listdir(sparse_dir, (".png",)):
            stem = f[:-4]
            sparse = os.path.join(sparse_dir, f)
            gt = _need_file(os.path.join(gt_dir, f), f"the ground truth of {sparse}")
            image = None
            if rgb_dir is not None:
                found = [os.path.join(rgb_dir, stem + e) for e in self.RGB_EXTENSIONS]
                found = [p for p in found if os.path.isfile(p)]
                if not found:
                    raise DatasetError(f"{os.path.join(rgb_dir, stem)}.png: no such file (nor "
                                       f".jpg, .jpeg: the colour image of {sparse})")
                image = found[0]
            self.frames.append(_DepthFrame(stem, sparse, gt, image, k))
        if not self.frames:
            raise _none_found(sparse_dir, "no *.png")

    def _folder(self, root, kind, required):
        names = self.FOLDERS[kind]
        for n in names:
            if os.path.isdir(os.path.join(root, n)):
                return os.path.join(root, n)
        if required:
            raise DatasetError(f"{os.path.join(root, names[0])}: no such folder (nor "
                               f"{names[1]}/)")
        return None


class NyuHdf5(_Frames):
    """NYU Depth v2 in NLSPN / CSPN's HDF5 files (see the module docstring)."""

    def __init__(self, root, split="train", n_samples=500, crop=(228, 304), sample_seed=0,
                 intrinsics=NYU_INTRINSICS, transforms=(), seed=None):
        super().__init__(transforms, seed)
        if split not in ("train", "val"):
            raise ValueError(f"split '{split}': 'train' or 'val'")
        self.split, self.n_samples, self.sample_seed = split, int(n_samples), sample_seed
        self.crop = (int(crop[0]), int(crop[1]))
        self.intrinsics = tuple(float(v) for v in intrinsics)
        base = _need_dir(os.path.join(os.fspath(root), split), f"NYU Depth v2 HDF5, {split}")
        for f in _listdir(base, (".h5",)):
            self.frames.append((f[:-3], os.path.join(base, f)))
        for scene in sorted(os.listdir(base)):
            if os.path.isdir(os.path.join(base, scene)):
                for f in _listdir(os.path.join(base, scene), (".h5",)):
                    self.frames.append((f"{scene}/{f[:-3]}", os.path.join(base, scene, f)))
        if not self.frames:
            raise _none_found(base, "no SCENE/*.h5")

    @staticmethod
    def _read(path):
        import h5py  # only this dataset needs it

        try:
            with h5py.File(path, "r") as f:
                missing = [k for k in ("rgb", "depth") if k not in f]
                if missing:
                    raise DatasetError(f"{path}: no dataset '{missing[0]}' (an NYU HDF5 frame has "
                                       f"rgb and depth; this one has {', '.join(f.keys())})")
                return np.asarray(f["rgb"]), np.asarray(f["depth"], np.float32)
        except OSError as e:
            raise DatasetError(f"{path}: cannot read the HDF5 file ({e})") from None

    def _load(self, frame, index, generator):
        name, path = frame
        rgb, depth = self._read(path)
        if depth.ndim == 3 and depth.shape[0] == 1:
            depth = depth[0]
        if rgb.ndim == 3 and rgb.shape[-1] == 3 and rgb.shape[0] != 3:
            rgb = rgb.transpose(2, 0, 1)  # stored channels last
        if depth.ndim != 2 or rgb.ndim != 3 or rgb.shape[0] != 3 or rgb.shape[1:] != depth.shape:
            raise DatasetError(f"{path}: rgb {rgb.shape} and depth {depth.shape} are not 3xHxW "
                               "and HxW of one frame")
        depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0).astype(np.float32)
        # Every second pixel (pixel j of the half-size frame is pixel 2j: fx/2, cx/2), then the
        # centre crop.
        rgb, depth = rgb[:, ::2, ::2], depth[::2, ::2]
        (H, W), (ch, cw) = depth.shape, self.crop
        if H < ch or W < cw:
            raise DatasetError(f"{path}: {W}x{H} after halving is smaller than the crop {cw}x{ch}")
        top, left = (H - ch) // 2, (W - cw) // 2
        rgb = rgb[:, top:top + ch, left:left + cw].astype(np.float32) / np.float32(255.0)
        gt = torch.from_numpy(np.ascontiguousarray(depth[top:top + ch, left:left + cw]))
        if self.split == "val":
            generator = torch.Generator().manual_seed(_mix(self.sample_seed, index))
        valid = torch.nonzero(gt.reshape(-1) > 0).squeeze(1)
        pick = valid[torch.randperm(len(valid), generator=generator)[:self.n_samples]]
        sparse = torch.zeros(ch * cw)
        sparse[pick] = gt.reshape(-1)[pick]
        fx, fy, cx, cy = self.intrinsics
        return {"name": name, "rgb": _tensor(rgb), "sparse_depth": sparse.view(1, ch, cw),
                "gt_depth": gt[None].clone(),
                "intrinsics": torch.tensor([fx / 2, fy / 2, cx / 2 - left, cy / 2 - top],
                                           dtype=torch.float32)}


class RangeImages(_Frames):
    """LiDAR range images of KITTI-style scans with dynamic-object masks (see the module
    docstring)."""

    def __init__(self, root, height=64, width=2048, fov_up=3.0, fov_down=-25.0, rings=False,
                 masks="masks", target="auto", transforms=(), seed=None):
        super().__init__(transforms, seed)
        root = os.fspath(root)
        self.projection = dict(height=int(height), width=int(width), fov_up=float(fov_up),
                               fov_down=float(fov_down))
        project_range(np.zeros((0, 4), np.float32), **self.projection)  # validates
        self.rings = bool(rings)
        scan_dir = _need_dir(os.path.join(root, "velodyne"), "LiDAR scans, STEM.bin")
        mask_dir = None
        if masks is not None:
            mask_dir = _need_dir(os.path.join(root, masks), "dynamic-object masks, STEM.png")
        gt_dir = os.path.join(root, "range_gt")
        if target == "auto":
            target = "range_gt" if os.path.isdir(gt_dir) else "scan"
        if target not in ("scan", "range_gt"):
            raise ValueError(f"target '{target}': 'auto', 'scan' or 'range_gt'")
        if target == "range_gt":
            _need_dir(gt_dir, "ground-truth range images, STEM.exr, for target='range_gt'")
        self.target = target
        for f in _listdir(scan_dir, (".bin",)):
            stem, scan = f[:-4], os.path.join(scan_dir, f)
            mask = None
            if mask_dir is not None:
                found = [p for p in (os.path.join(mask_dir, stem + e) for e in (".png", ".exr"))
                         if os.path.isfile(p)]
                if len(found) != 1:
                    raise DatasetError(
                        f"{os.path.join(mask_dir, stem)}.png: "
                        + ("no such file (nor .exr): the mask of " if not found else
                           "and .exr both exist: which is the mask of ") + scan + "?")
                mask = found[0]
            gt = None
            if target == "range_gt":
                gt = _need_file(os.path.join(gt_dir, stem + ".exr"), f"the ground truth of {scan}")
            self.frames.append((stem, scan, mask, gt))
        if not self.frames:
            raise _none_found(scan_dir, "no *.bin")

    def _load(self, frame, index, generator):
        stem, scan_path, mask_path, gt_path = frame
        h, w = self.projection["height"], self.projection["width"]
        if self.rings:
            records = read_velodyne_bin(scan_path, 5)
            ring = records[:, 4]
            if not np.all((ring >= 0) & (ring == np.floor(ring)) & (ring < 1 << 15)):
                raise DatasetError(f"{scan_path}: ring indices must be whole numbers 0..32768")
            image = project_range(records[:, :4], rings=ring.astype(np.int64), **self.projection)
        else:
            image = project_range(read_velodyne_bin(scan_path), **self.projection)
        mask = np.zeros((h, w), np.float32)
        if mask_path is not None:
            mask = read_mask(mask_path)
            if mask.shape != (h, w):
                raise DatasetError(f"{mask_path}: mask is {mask.shape[1]}x{mask.shape[0]}, the "
                                   f"range image {w}x{h} (WxH)")
        target = image.copy()
        if gt_path is not None:
            target = read_range_image_exr(gt_path)
            if target.shape[1:] != (h, w):
                raise DatasetError(f"{gt_path}: {target.shape[2]}x{target.shape[1]}, the range "
                                   f"image {w}x{h} (WxH)")
        return {"name": stem, "range_image": _tensor(image), "dynamic_mask": _tensor(mask[None]),
                "gt_range_image": _tensor(target)}


KINDS = {
    "kitti": KittiDepthCompletion,
    "kitti-valsel": KittiValSelection,
    "flat": FlatFolder,
    "nyu": NyuHdf5,
    "range": RangeImages,
}


def make_dataset(kind, root, **kw):
    """The dataset of ``KINDS[kind]`` on ``root`` (keyword arguments go to its constructor)."""
    try:
        cls = KINDS[kind]
    except KeyError:
        raise ValueError(f"dataset kind '{kind}': one of {', '.join(KINDS)}") from None
    return cls(root, **kw)
