"""depthc_models.data: the datasets read real frames of ../shared laid out as each dataset's own
folder structure (built in a temporary folder, never in the repository), the values checked against
the files; the transforms move the intrinsics as computed by hand; every error names its path.

    PYTHONPATH=weights-format python3 -m unittest weights-format/tests/test_data.py -v

Tests needing ../shared skip without it (DEPTHC_REQUIRE_SHARED=1 makes that a failure); the
end-to-end check against the engine needs a depthc binary (DEPTHC_BIN, or target/*/depthc).
"""

import math
import os
import struct
import subprocess
import sys
import tempfile
import unittest
import zlib

import numpy as np
import torch
from PIL import Image

from depthc_models import data as D

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SHARED = os.path.join(REPO, "..", "shared")
KITTI_K = (721.5377, 721.5377, 609.5593, 172.854)  # image_02 of 2011_09_26, 1242x375
NYU_K_HALF_CROPPED = (259.42895, 259.73481, 154.79122, 120.86808)  # NLSPN's K / 2, − (8, 6)


def shared(test, *rel):
    """The path of ../shared/REL, or skip the test (fail under DEPTHC_REQUIRE_SHARED=1)."""
    path = os.path.join(SHARED, *rel)
    if not os.path.exists(path):
        msg = f"needs {os.path.normpath(path)} (no ../shared beside the repository)"
        if os.environ.get("DEPTHC_REQUIRE_SHARED", "") not in ("", "0"):
            test.fail(msg + "; DEPTHC_REQUIRE_SHARED=1")
        test.skipTest(msg + "; DEPTHC_REQUIRE_SHARED=1 makes this a failure")
    return path


def depth_png(path, scale=256.0):
    return np.array(Image.open(path)).astype(np.float32) / np.float32(scale)


def rgb01(path):
    return np.array(Image.open(path).convert("RGB")).transpose(2, 0, 1).astype(np.float32) / 255


def link(src, dst):
    os.makedirs(os.path.dirname(dst), exist_ok=True)
    os.symlink(os.path.abspath(src), dst)


def write(path, content):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "wb" if isinstance(content, bytes) else "w") as f:
        f.write(content)


def save_u16(array, path):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    Image.fromarray(np.ascontiguousarray(array, np.uint16)).save(path)


def write_exr_zip(path, planes):
    """A scanline EXR, ZIP compression (16 lines a chunk), FLOAT channels, written here from the
    OpenEXR file layout independently of data.read_exr. ``planes``: {name: H x W}."""
    names = sorted(planes)
    h, w = planes[names[0]].shape

    def attr(name, typ, value):
        return name.encode() + b"\0" + typ.encode() + b"\0" + struct.pack("<i", len(value)) + value

    chlist = b"".join(n.encode() + b"\0" + struct.pack("<iB3xii", 2, 0, 1, 1) for n in names) + b"\0"
    header = (b"\x76\x2f\x31\x01" + struct.pack("<I", 2)
              + attr("channels", "chlist", chlist) + attr("compression", "compression", b"\x03")
              + attr("dataWindow", "box2i", struct.pack("<4i", 0, 0, w - 1, h - 1))
              + attr("displayWindow", "box2i", struct.pack("<4i", 0, 0, w - 1, h - 1))
              + attr("lineOrder", "lineOrder", b"\x00")
              + attr("pixelAspectRatio", "float", struct.pack("<f", 1.0))
              + attr("screenWindowCenter", "v2f", struct.pack("<2f", 0, 0))
              + attr("screenWindowWidth", "float", struct.pack("<f", 1.0)) + b"\0")
    chunks = []
    for y0 in range(0, h, 16):
        raw = b"".join(np.asarray(planes[n][y], "<f4").tobytes()
                       for y in range(y0, min(h, y0 + 16)) for n in names)
        b = np.frombuffer(raw, np.uint8)
        t = np.concatenate([b[0::2], b[1::2]]).astype(np.int64)
        d = t.copy()
        d[1:] = (t[1:] - t[:-1] + 128) & 0xFF
        packed = zlib.compress(d.astype(np.uint8).tobytes())
        body = packed if len(packed) < len(raw) else raw
        chunks.append(struct.pack("<2i", y0, len(body)) + body)
    offsets, at = [], len(header) + 8 * len(chunks)
    for c in chunks:
        offsets.append(at)
        at += len(c)
    write(path, header + struct.pack(f"<{len(offsets)}Q", *offsets) + b"".join(chunks))


class TempDir(unittest.TestCase):
    def setUp(self):
        self._tmp = tempfile.TemporaryDirectory()
        self.tmp = self._tmp.name

    def tearDown(self):
        self._tmp.cleanup()

    def assertNames(self, err, *paths):
        """The DatasetError's message names every one of ``paths``."""
        self.assertIsInstance(err.exception, D.DatasetError)
        self.assertIsInstance(err.exception, ValueError)
        for p in paths:
            self.assertIn(os.fspath(p), str(err.exception))


class KittiDevkitTests(TempDir):
    DRIVE = "2011_09_26_drive_0001_sync"

    def build(self, root, cams=("image_02",), merged=False):
        """K1, K3 as frames 5, 6 of DRIVE (image_03 gets K1 as frame 5), frame 0 sparse only (the
        devkit has no ground truth for the first frames); raw images and the day's calibration
        (P_rect_03's cx changed to 600 so that camera 3's own projection is seen to be read)."""
        kitti = shared(self, "data", "kitti")
        split_v, split_a = (os.path.join(root, "train") if merged else
                            os.path.join(root, archive, "train")
                            for archive in ("data_depth_velodyne", "data_depth_annotated"))
        frames = {"image_02": [("0000000005", "K1"), ("0000000006", "K3")],
                  "image_03": [("0000000005", "K1")]}
        for cam in cams:
            for f, k in frames[cam]:
                link(f"{kitti}/velodyne_raw/{k}.png",
                     f"{split_v}/{self.DRIVE}/proj_depth/velodyne_raw/{cam}/{f}.png")
                link(f"{kitti}/groundtruth/{k}.png",
                     f"{split_a}/{self.DRIVE}/proj_depth/groundtruth/{cam}/{f}.png")
                link(f"{kitti}/image/{k}.png", f"{root}/2011_09_26/{self.DRIVE}/{cam}/data/{f}.png")
            link(f"{kitti}/velodyne_raw/K1.png",
                 f"{split_v}/{self.DRIVE}/proj_depth/velodyne_raw/{cam}/0000000000.png")
        with open(f"{kitti}/calib/calib_cam_to_cam_2011_09_26.txt") as f:
            calib = [line.replace("6.095593e+02", "6.000000e+02") if line.startswith("P_rect_03")
                     else line for line in f]
        write(f"{root}/2011_09_26/calib_cam_to_cam.txt", "".join(calib))
        return kitti

    def test_devkit_layout_values_against_the_pngs(self):
        kitti = self.build(self.tmp, cams=("image_02", "image_03"))
        ds = D.KittiDepthCompletion(self.tmp, "train", rgb=True, intrinsics=True)
        self.assertEqual([f.name for f in ds.frames],
                         [f"{self.DRIVE}/image_02/0000000005", f"{self.DRIVE}/image_02/0000000006",
                          f"{self.DRIVE}/image_03/0000000005"])
        item = ds[1]
        self.assertEqual(item["name"], f"{self.DRIVE}/image_02/0000000006")
        self.assertEqual(tuple(item["sparse_depth"].shape), (1, 375, 1242))
        self.assertEqual(item["sparse_depth"].dtype, torch.float32)
        np.testing.assert_array_equal(item["sparse_depth"][0].numpy(),
                                      depth_png(f"{kitti}/velodyne_raw/K3.png"))
        np.testing.assert_array_equal(item["gt_depth"][0].numpy(),
                                      depth_png(f"{kitti}/groundtruth/K3.png"))
        np.testing.assert_allclose(item["rgb"].numpy(), rgb01(f"{kitti}/image/K3.png"), atol=1e-7)
        np.testing.assert_allclose(item["intrinsics"].numpy(), KITTI_K, rtol=1e-7)
        # a pixel by hand: the PNG's uint16 value / 256
        raw = np.array(Image.open(f"{kitti}/velodyne_raw/K3.png"))
        r, c = np.argwhere(raw > 0)[100]
        self.assertEqual(float(item["sparse_depth"][0, r, c]), raw[r, c] / 256.0)
        # image_03: P_rect_03 (cx 600 in this copy), not P_rect_02
        np.testing.assert_allclose(ds[2]["intrinsics"].numpy(), (721.5377, 721.5377, 600.0, 172.854),
                                   rtol=1e-7)
        only2 = D.KittiDepthCompletion(self.tmp, "train", cameras=("image_02",))
        self.assertEqual(len(only2), 2)
        self.assertEqual(set(only2[0]), {"name", "sparse_depth", "gt_depth"})

    def test_both_archives_unpacked_in_one_folder(self):
        self.build(self.tmp, merged=True)
        ds = D.KittiDepthCompletion(self.tmp, "train")
        self.assertEqual(len(ds), 2)

    def test_bottom_crop_of_kitti_frames_moves_the_principal_point(self):
        kitti = self.build(self.tmp)
        ds = D.KittiDepthCompletion(self.tmp, "train", rgb=True, intrinsics=True,
                                    transforms=[D.BottomCrop(352, 1216)])
        item = ds[0]
        for key, c in (("sparse_depth", 1), ("gt_depth", 1), ("rgb", 3)):
            self.assertEqual(tuple(item[key].shape), (c, 352, 1216), key)
        # rows 23..375, columns 13..1229 of the 1242x375 frame: cx − 13, cy − 23
        np.testing.assert_array_equal(item["sparse_depth"][0].numpy(),
                                      depth_png(f"{kitti}/velodyne_raw/K1.png")[23:375, 13:1229])
        np.testing.assert_allclose(item["rgb"].numpy(),
                                   rgb01(f"{kitti}/image/K1.png")[:, 23:375, 13:1229])
        np.testing.assert_allclose(item["intrinsics"].numpy(), (721.5377, 721.5377, 596.5593, 149.854),
                                   rtol=1e-7)
        batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=2)))
        self.assertEqual(tuple(batch["rgb"].shape), (2, 3, 352, 1216))
        self.assertEqual(tuple(batch["intrinsics"].shape), (2, 4))
        self.assertEqual(len(batch["name"]), 2)

    def test_missing_companions_are_named(self):
        self.build(self.tmp)
        gt_dir = f"{self.tmp}/data_depth_annotated/train/{self.DRIVE}/proj_depth/groundtruth/image_02"
        image = f"{self.tmp}/2011_09_26/{self.DRIVE}/image_02/data/0000000006.png"
        os.remove(image)
        with self.assertRaises(D.DatasetError) as e:
            D.KittiDepthCompletion(self.tmp, "train", rgb=True)
        self.assertNames(e, image)
        D.KittiDepthCompletion(self.tmp, "train")  # without rgb the image is not needed
        with self.assertRaises(D.DatasetError) as e:
            D.KittiDepthCompletion(self.tmp, "train", raw_root=f"{self.tmp}/elsewhere", intrinsics=True)
        self.assertNames(e, f"{self.tmp}/elsewhere/2011_09_26/calib_cam_to_cam.txt")
        sparse = (f"{self.tmp}/data_depth_velodyne/train/{self.DRIVE}/proj_depth/velodyne_raw/"
                  "image_02/0000000005.png")
        os.remove(sparse)
        with self.assertRaises(D.DatasetError) as e:
            D.KittiDepthCompletion(self.tmp, "train")
        self.assertNames(e, sparse, f"{gt_dir}/0000000005.png")
        with self.assertRaises(D.DatasetError) as e:
            D.KittiDepthCompletion(self.tmp, "val")
        self.assertNames(e, f"{self.tmp}/data_depth_velodyne/val")


class ValSelectionTests(TempDir):
    def test_val_selection_cropped_pairs_by_name(self):
        kitti = shared(self, "data", "kitti")
        base = "2011_09_26_drive_0002_sync_{}_0000000005_image_02"
        for folder, token, src in (("velodyne_raw", "velodyne_raw", "velodyne_raw/K1.png"),
                                   ("groundtruth_depth", "groundtruth_depth", "groundtruth/K1.png")):
            save_u16(np.array(Image.open(f"{kitti}/{src}"))[23:375, 13:1229],
                     f"{self.tmp}/{folder}/{base.format(token)}.png")
        os.makedirs(f"{self.tmp}/image")
        Image.open(f"{kitti}/image/K1.png").crop((13, 23, 1229, 375)).save(
            f"{self.tmp}/image/{base.format('image')}.png")
        write(f"{self.tmp}/intrinsics/{base.format('image')}.txt",
              "7.215377e+02 0.000000e+00 5.965593e+02 0.000000e+00 7.215377e+02 1.498540e+02 "
              "0.000000e+00 0.000000e+00 1.000000e+00\n")
        ds = D.KittiValSelection(self.tmp)
        self.assertEqual(len(ds), 1)
        item = ds[0]
        self.assertEqual(item["name"], "2011_09_26_drive_0002_sync_0000000005_image_02")
        np.testing.assert_array_equal(item["gt_depth"][0].numpy(),
                                      depth_png(f"{kitti}/groundtruth/K1.png")[23:375, 13:1229])
        np.testing.assert_array_equal(item["sparse_depth"][0].numpy(),
                                      depth_png(f"{kitti}/velodyne_raw/K1.png")[23:375, 13:1229])
        np.testing.assert_allclose(item["rgb"].numpy(),
                                   rgb01(f"{kitti}/image/K1.png")[:, 23:375, 13:1229])
        np.testing.assert_allclose(item["intrinsics"].numpy(), (721.5377, 721.5377, 596.5593, 149.854),
                                   rtol=1e-7)
        self.assertIsInstance(D.make_dataset("kitti-valsel", self.tmp), D.KittiValSelection)
        os.remove(f"{self.tmp}/intrinsics/{base.format('image')}.txt")
        with self.assertRaises(D.DatasetError) as e:
            D.KittiValSelection(self.tmp)
        self.assertNames(e, f"{self.tmp}/intrinsics/{base.format('image')}.txt")
        self.assertEqual(len(D.KittiValSelection(self.tmp, intrinsics=False)), 1)


class FlatFolderTests(TempDir):
    def kitti_flat(self, calib="object"):
        kitti = shared(self, "data", "kitti")
        for stem in ("K1", "K3"):
            link(f"{kitti}/velodyne_raw/{stem}.png", f"{self.tmp}/sparse/{stem}.png")
            link(f"{kitti}/groundtruth/{stem}.png", f"{self.tmp}/gt/{stem}.png")
            link(f"{kitti}/image/{stem}.png", f"{self.tmp}/rgb/{stem}.png")
        src = (shared(self, "data", "lidar", "calib", "000003.txt") if calib == "object"
               else f"{kitti}/calib/calib_cam_to_cam_2011_09_26.txt")
        link(src, f"{self.tmp}/calib.txt")
        return kitti

    def test_flat_layout_with_an_object_calibration(self):
        kitti = self.kitti_flat("object")
        ds = D.make_dataset("flat", self.tmp)
        self.assertIsInstance(ds, D.FlatFolder)
        self.assertEqual([f.name for f in ds.frames], ["K1", "K3"])
        item = ds[1]
        np.testing.assert_array_equal(item["sparse_depth"][0].numpy(),
                                      depth_png(f"{kitti}/velodyne_raw/K3.png"))
        np.testing.assert_array_equal(item["gt_depth"][0].numpy(),
                                      depth_png(f"{kitti}/groundtruth/K3.png"))
        np.testing.assert_allclose(item["rgb"].numpy(), rgb01(f"{kitti}/image/K3.png"))
        np.testing.assert_allclose(item["intrinsics"].numpy(), KITTI_K, rtol=1e-7)  # P2
        self.assertEqual(set(D.FlatFolder(self.tmp, rgb=False, intrinsics=False)[0]),
                         {"name", "sparse_depth", "gt_depth"})

    def test_flat_layout_with_a_raw_calibration_and_synth_folder_names(self):
        kitti = shared(self, "data", "kitti")
        link(f"{kitti}/velodyne_raw/K1.png", f"{self.tmp}/velodyne_raw/000000.png")
        link(f"{kitti}/groundtruth/K1.png", f"{self.tmp}/groundtruth/000000.png")
        link(f"{kitti}/calib/calib_cam_to_cam_2011_09_26.txt", f"{self.tmp}/calib.txt")
        item = D.FlatFolder(self.tmp)[0]
        self.assertNotIn("rgb", item)  # no image/ folder: rgb=None leaves it out
        np.testing.assert_allclose(item["intrinsics"].numpy(), KITTI_K, rtol=1e-7)  # P_rect_02
        with self.assertRaises(D.DatasetError) as e:
            D.FlatFolder(self.tmp, rgb=True)
        self.assertNames(e, f"{self.tmp}/rgb")

    def test_nyu_style_flat_folder_millimetres_and_jpeg(self):
        nyu = shared(self, "data", "nyu")
        link(f"{nyu}/depth_00050.png", f"{self.tmp}/sparse/n50.png")
        link(f"{nyu}/depth_00050.png", f"{self.tmp}/gt/n50.png")
        link(f"{nyu}/rgb_00050.jpg", f"{self.tmp}/rgb/n50.jpg")
        ds = D.FlatFolder(self.tmp, depth_scale=1000.0, intrinsics=(518.86, 519.47, 325.58, 253.74))
        item = ds[0]
        np.testing.assert_allclose(item["gt_depth"][0].numpy(),
                                   depth_png(f"{nyu}/depth_00050.png", 1000.0))
        np.testing.assert_allclose(item["rgb"].numpy(), rgb01(f"{nyu}/rgb_00050.jpg"))
        np.testing.assert_allclose(item["intrinsics"].numpy(), (518.86, 519.47, 325.58, 253.74),
                                   rtol=1e-7)


class NyuTests(TempDir):
    def build(self):
        import h5py

        nyu = shared(self, "data", "nyu")
        for split, scene, n, frame in (("val", "official", "00001", "00000"),
                                       ("train", "bedroom_0001", "00001", "00050"),
                                       ("train", "kitchen_0002", "00007", "00100")):
            os.makedirs(f"{self.tmp}/{split}/{scene}", exist_ok=True)
            with h5py.File(f"{self.tmp}/{split}/{scene}/{n}.h5", "w") as f:
                rgb = np.array(Image.open(f"{nyu}/rgb_{frame}.jpg").convert("RGB"))
                f["rgb"] = rgb.transpose(2, 0, 1)  # channels first, as NLSPN's files
                f["depth"] = depth_png(f"{nyu}/depth_{frame}.png", 1000.0)
        return nyu

    def test_recipe_crop_samples_and_intrinsics(self):
        nyu = self.build()
        ds = D.make_dataset("nyu", self.tmp, split="val")
        self.assertEqual(len(ds), 1)
        item = ds[0]
        self.assertEqual(item["name"], "official/00001")
        self.assertEqual(tuple(item["rgb"].shape), (3, 228, 304))
        self.assertEqual(tuple(item["sparse_depth"].shape), (1, 228, 304))
        self.assertEqual(tuple(item["gt_depth"].shape), (1, 228, 304))
        # every second pixel (240x320), then rows 6..234, columns 8..312
        dense = depth_png(f"{nyu}/depth_00000.png", 1000.0)
        np.testing.assert_array_equal(item["gt_depth"][0].numpy(), dense[::2, ::2][6:234, 8:312])
        np.testing.assert_allclose(item["rgb"].numpy(),
                                   rgb01(f"{nyu}/rgb_00000.jpg")[:, ::2, ::2][:, 6:234, 8:312])
        sparse, gt = item["sparse_depth"], item["gt_depth"]
        self.assertEqual(int((sparse > 0).sum()), 500)
        self.assertTrue(torch.equal(sparse[sparse > 0], gt[sparse > 0]))
        self.assertTrue(bool((gt[sparse > 0] > 0).all()))
        np.testing.assert_allclose(item["intrinsics"].numpy(), NYU_K_HALF_CROPPED, rtol=1e-6)
        # validation samples are the same every time, every epoch, every instance
        ds.set_epoch(3)
        self.assertTrue(torch.equal(ds[0]["sparse_depth"], sparse))
        self.assertTrue(torch.equal(D.NyuHdf5(self.tmp, "val")[0]["sparse_depth"], sparse))
        other = D.NyuHdf5(self.tmp, "val", sample_seed=1)[0]["sparse_depth"]
        self.assertFalse(torch.equal(other, sparse))
        # fewer valid pixels than asked for: all of them
        every = D.NyuHdf5(self.tmp, "val", n_samples=10**6)[0]
        self.assertTrue(torch.equal(every["sparse_depth"], every["gt_depth"]))

    def test_crop_matches_the_engines_nyu_golden_frame(self):
        """The golden N1 input (the original implementation's, 'every 2nd pixel, centre crop')
        holds samples of this dataset's gt_depth exactly."""
        from safetensors.numpy import load_file

        self.build()
        golden = load_file(shared(self, "golden", "official", "ncnn_conf_l1_nyu__N1.safetensors"))
        g = golden["sparse_depth"][0, 0]
        gt = D.NyuHdf5(self.tmp, "val")[0]["gt_depth"][0].numpy()
        self.assertEqual(g.shape, gt.shape)
        np.testing.assert_array_equal(g[g > 0], gt[g > 0])

    def test_train_samples_follow_the_generator(self):
        self.build()
        ds = D.NyuHdf5(self.tmp, "train", n_samples=200)
        self.assertEqual([n for n, _ in ds.frames], ["bedroom_0001/00001", "kitchen_0002/00007"])
        torch.manual_seed(7)
        a = ds[0]["sparse_depth"]
        torch.manual_seed(7)
        self.assertTrue(torch.equal(ds[0]["sparse_depth"], a))
        self.assertFalse(torch.equal(ds[0]["sparse_depth"], a))  # the global stream moved on
        self.assertEqual(int((a > 0).sum()), 200)
        seeded = D.NyuHdf5(self.tmp, "train", n_samples=200, seed=5)
        b = seeded[1]["sparse_depth"]
        again = D.NyuHdf5(self.tmp, "train", n_samples=200, seed=5)[1]["sparse_depth"]
        self.assertTrue(torch.equal(again, b))
        seeded.set_epoch(1)
        self.assertFalse(torch.equal(seeded[1]["sparse_depth"], b))

    def test_bad_files_are_named(self):
        import h5py

        self.build()
        bad = f"{self.tmp}/val/official/00002.h5"
        with h5py.File(bad, "w") as f:
            f["rgb"] = np.zeros((3, 480, 640), np.uint8)
        with self.assertRaises(D.DatasetError) as e:
            D.NyuHdf5(self.tmp, "val")[1]
        self.assertNames(e, bad)
        self.assertIn("depth", str(e.exception))
        write(bad, b"not an hdf5 file")
        with self.assertRaises(D.DatasetError) as e:
            D.NyuHdf5(self.tmp, "val")[1]
        self.assertNames(e, bad)


class RangeImageTests(TempDir):
    STEM = "000003"

    def build(self, masks=True):
        scan = shared(self, "data", "lidar", "velodyne", f"{self.STEM}.bin")
        link(scan, f"{self.tmp}/velodyne/{self.STEM}.bin")
        if masks:
            m = np.zeros((64, 2048), np.uint8)
            m[20:40, 1000:1100] = 255  # as depthc synth --range-image writes them
            os.makedirs(f"{self.tmp}/masks")
            Image.fromarray(m).save(f"{self.tmp}/masks/{self.STEM}.png")
        return scan

    def test_projection_matches_the_numpy_reference_and_masks_pair(self):
        scan = self.build()
        ds = D.make_dataset("range", self.tmp)
        item = ds[0]
        ri = item["range_image"]
        self.assertEqual(tuple(ri.shape), (6, 64, 2048))
        self.assertEqual(tuple(item["dynamic_mask"].shape), (1, 64, 2048))
        self.assertEqual(float(item["dynamic_mask"].sum()), 20 * 100)
        self.assertEqual(float(item["dynamic_mask"][0, 20, 1000]), 1.0)
        self.assertTrue(torch.equal(item["gt_range_image"], ri))  # the target is the scan itself
        self.assertEqual(ds.target, "scan")
        # the independent numpy projection, as tests/integration/range_image.rs runs it
        ply = f"{self.tmp}/one.ply"
        write(ply, b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\n"
                   b"property float y\nproperty float z\nproperty float intensity\nend_header\n"
                   + struct.pack("<4f", 1, 2, 3, 0.5))
        out = f"{self.tmp}/ref.safetensors"
        script = os.path.join(REPO, "weights-format", "tools", "range_image_numpy.py")
        subprocess.run([sys.executable, script, scan, ply, out], check=True, capture_output=True)
        from safetensors.numpy import load_file

        ref = load_file(out)
        np.testing.assert_array_equal(ri[5].numpy(), ref["mask"])
        np.testing.assert_allclose(ri[0].numpy(), ref["range"], rtol=1e-7)
        # a few pixels by hand: their point is a record of the scan, lands on that pixel, and is
        # the nearest of the scan's points there
        points = np.fromfile(scan, "<f4").reshape(-1, 4)
        up, down = math.radians(3.0), math.radians(-25.0)
        rows, cols = np.nonzero(ri[5].numpy())
        for i in np.linspace(0, len(rows) - 1, 7).astype(int):
            r, c = int(rows[i]), int(cols[i])
            x, y, z, it = (float(v) for v in ri[1:5, r, c])
            rng = math.sqrt(x * x + y * y + z * z)
            self.assertAlmostEqual(float(ri[0, r, c]), rng, places=5)
            self.assertEqual(c, min(2047, math.floor(0.5 * (-math.atan2(y, x) / math.pi + 1) * 2048)))
            pitch = math.asin(z / rng)
            self.assertEqual(r, min(63, max(0, math.floor((up - pitch) / (up - down) * 64))))
            self.assertTrue(np.any(np.all(points == np.float32([x, y, z, it]), axis=1)))
            self.assertEqual(int(ref["row"][np.all(points[:, :3] == np.float32([x, y, z]), 1)][0]), r)
            same = (ref["row"] == r) & (ref["col"] == c)
            nearest = np.sqrt((points[same, :3].astype(np.float64) ** 2).sum(1)).min()
            self.assertAlmostEqual(nearest, rng, places=5)

    def test_flip_mirrors_the_geometry(self):
        """A flipped range image is (nearly: pixel-boundary ties aside) the projection of the
        mirrored scan, y → −y."""
        scan = self.build()
        item = D.HorizontalFlip(p=1.0)(D.RangeImages(self.tmp)[0])
        points = np.fromfile(scan, "<f4").reshape(-1, 4).copy()
        points[:, 1] = -points[:, 1]
        mirrored = torch.from_numpy(D.project_range(points))
        same = (item["range_image"] == mirrored).all(0)
        self.assertGreater(float(same.float().mean()), 0.999)
        self.assertTrue(torch.equal(item["gt_range_image"], item["range_image"]))
        self.assertEqual(float(item["dynamic_mask"][0, 20, 2047 - 1000]), 1.0)

    def test_range_gt_target_and_exr_masks(self):
        self.build(masks=False)
        gt = np.random.default_rng(0).random((6, 64, 2048)).astype(np.float32)
        gt[:, :, :100] = 0  # runs of zeros, as range images have them
        write_exr_zip(f"{self.tmp}/range_gt/{self.STEM}.exr",
                      dict(zip(D.RANGE_IMAGE_CHANNELS, gt)))
        mask = np.zeros((64, 2048), np.float32)
        mask[5:9, 7:30] = 1.0
        write_exr_zip(f"{self.tmp}/masks/{self.STEM}.exr", {"mask": mask})
        ds = D.RangeImages(self.tmp)
        self.assertEqual(ds.target, "range_gt")
        item = ds[0]
        np.testing.assert_array_equal(item["gt_range_image"].numpy(), gt)
        np.testing.assert_array_equal(item["dynamic_mask"][0].numpy(), mask)
        self.assertFalse(torch.equal(item["gt_range_image"], item["range_image"]))
        unmasked = D.RangeImages(self.tmp, target="scan", masks=None)[0]
        self.assertEqual(float(unmasked["dynamic_mask"].sum()), 0)
        np.testing.assert_array_equal(unmasked["gt_range_image"].numpy(),
                                      unmasked["range_image"].numpy())

    def test_errors_name_the_scan_or_mask(self):
        self.build()
        extra = f"{self.tmp}/velodyne/000006.bin"
        link(shared(self, "data", "lidar", "velodyne", "000006.bin"), extra)
        with self.assertRaises(D.DatasetError) as e:
            D.RangeImages(self.tmp)
        self.assertNames(e, f"{self.tmp}/masks/000006.png", extra)
        os.remove(extra)
        with self.assertRaises(D.DatasetError) as e:
            D.RangeImages(self.tmp, height=32)[0]
        self.assertNames(e, f"{self.tmp}/masks/{self.STEM}.png")
        short = f"{self.tmp}/velodyne/{self.STEM}.bin"
        os.remove(short)
        write(short, b"\0" * 20)
        with self.assertRaises(D.DatasetError) as e:
            D.RangeImages(self.tmp)[0]
        self.assertNames(e, short)
        with self.assertRaises(D.DatasetError) as e:
            D.RangeImages(self.tmp, masks="nowhere")
        self.assertNames(e, f"{self.tmp}/nowhere")


def depthc_binary():
    for p in (os.environ.get("DEPTHC_BIN"), os.path.join(REPO, "target", "release", "depthc"),
              os.path.join(REPO, "target", "debug", "depthc")):
        if p and os.path.isfile(p) and os.access(p, os.X_OK):
            return p
    return None


class EngineTests(TempDir):
    """What the engine's own tools write is what the dataset reads (needs a depthc binary)."""

    def setUp(self):
        super().setUp()
        self.depthc = depthc_binary()
        if self.depthc is None:
            self.skipTest("needs a depthc binary (DEPTHC_BIN, or target/release|debug/depthc)")

    def test_range_image_exr_equals_the_dataset_projection(self):
        scan = shared(self, "data", "lidar", "velodyne", "000006.bin")
        exr = f"{self.tmp}/r.exr"
        subprocess.run([self.depthc, "range-image", scan, "-o", exr, "--no-preview"],
                       check=True, capture_output=True)
        np.testing.assert_array_equal(D.read_range_image_exr(exr),
                                      D.project_range(D.read_velodyne_bin(scan)))

    def test_synth_range_image_frames(self):
        subprocess.run([self.depthc, "synth", "--range-image", "--range-size", "16x256", "-o", self.tmp],
                       check=True, capture_output=True)
        item = D.RangeImages(self.tmp, height=16, width=256)[0]
        observed = D.read_range_image_exr(f"{self.tmp}/range/000000.exr")
        np.testing.assert_array_equal(item["range_image"].numpy(), observed)
        np.testing.assert_array_equal(item["gt_range_image"].numpy(),
                                      D.read_range_image_exr(f"{self.tmp}/range_gt/000000.exr"))
        m = item["dynamic_mask"][0].numpy() > 0
        self.assertTrue(m.any())
        self.assertTrue(np.all(item["range_image"][0].numpy()[m] < item["gt_range_image"][0].numpy()[m]
                               + (item["gt_range_image"][5].numpy()[m] == 0) * 1e9))


class TransformTests(unittest.TestCase):
    @staticmethod
    def coded_item(h=6, w=10):
        """Pixel (r, c) holds r·1000 + c, so a crop says where it came from."""
        code = (torch.arange(h).view(h, 1) * 1000 + torch.arange(w).view(1, w)).float()
        return {"name": "coded", "sparse_depth": code[None].clone(), "gt_depth": code[None] + 0.5,
                "rgb": torch.stack([code, code, code]) / 10000,
                "intrinsics": torch.tensor([100.0, 110.0, 3.0, 2.0])}

    def test_horizontal_flip_by_hand(self):
        item = {"name": "one", "sparse_depth": torch.zeros(1, 4, 10), "gt_depth": torch.zeros(1, 4, 10),
                "intrinsics": torch.tensor([100.0, 100.0, 3.0, 2.0])}
        item["sparse_depth"][0, 1, 2] = 5.0
        out = D.HorizontalFlip(p=1.0)(item)
        self.assertEqual(float(out["sparse_depth"][0, 1, 7]), 5.0)  # x = 2 → W − 1 − 2 = 7
        self.assertEqual(float(out["sparse_depth"].sum()), 5.0)
        self.assertEqual(out["intrinsics"].tolist(), [100.0, 100.0, 6.0, 2.0])  # cx 3 → 10 − 1 − 3
        self.assertEqual(item["intrinsics"].tolist(), [100.0, 100.0, 3.0, 2.0])  # input untouched
        # the unprojected point is mirrored: X = (u − cx)·z/fx changes sign
        cx, cx_flipped = float(item["intrinsics"][2]), float(out["intrinsics"][2])
        self.assertEqual((7 - cx_flipped) * 5.0 / 100, -(2 - cx) * 5.0 / 100)
        self.assertIs(D.HorizontalFlip(p=0.0)(item), item)
        # the KITTI principal point, 1242 wide: 1241 − 609.5593 = 631.4407; after the crop to
        # 1216, cx 596.5593 → 1215 − 596.5593 = 618.4407
        kitti = {"name": "k", "gt_depth": torch.zeros(1, 375, 1242),
                 "intrinsics": torch.tensor(KITTI_K, dtype=torch.float32)}
        self.assertAlmostEqual(float(D.HorizontalFlip(1.0)(kitti)["intrinsics"][2]), 631.4407, places=3)
        both = D.Compose([D.BottomCrop(352, 1216), D.HorizontalFlip(1.0)])(kitti)
        self.assertAlmostEqual(float(both["intrinsics"][2]), 618.4407, places=3)
        self.assertAlmostEqual(float(both["intrinsics"][3]), 149.854, places=3)

    def test_bottom_crop_by_hand(self):
        out = D.BottomCrop(4, 6)(self.coded_item())
        # rows 6 − 4 = 2..6, columns (10 − 6)//2 = 2..8
        self.assertEqual(float(out["sparse_depth"][0, 0, 0]), 2002.0)
        self.assertEqual(float(out["gt_depth"][0, 3, 5]), 5007.5)
        self.assertEqual(out["intrinsics"].tolist(), [100.0, 110.0, 1.0, 0.0])
        with self.assertRaises(D.DatasetError) as e:
            D.BottomCrop(7, 6)(self.coded_item())
        self.assertIn("coded", str(e.exception))

    def test_random_crop_is_seeded_and_moves_intrinsics(self):
        seen = set()
        for s in range(12):
            out = D.RandomCrop(3, 4, seed=s)(self.coded_item())
            again = D.RandomCrop(3, 4, generator=torch.Generator().manual_seed(s))(self.coded_item())
            self.assertTrue(torch.equal(out["sparse_depth"], again["sparse_depth"]))
            corner = int(out["sparse_depth"][0, 0, 0])
            top, left = corner // 1000, corner % 1000
            seen.add((top, left))
            self.assertEqual(tuple(out["rgb"].shape), (3, 3, 4))
            self.assertTrue(torch.equal(out["gt_depth"], out["sparse_depth"] + 0.5))
            torch.testing.assert_close(out["rgb"][0] * 10000, out["sparse_depth"][0])
            self.assertEqual(out["intrinsics"].tolist(), [100.0, 110.0, 3.0 - left, 2.0 - top])
        self.assertGreater(len(seen), 3)

    def test_masked_crop_holds_a_masked_pixel(self):
        item = self.coded_item()  # 6 x 10
        item["dynamic_mask"] = torch.zeros(1, 6, 10)
        item["dynamic_mask"][0, 4, 8] = 1.0  # one masked pixel: every window must hold it
        seen = set()
        for s in range(20):
            out = D.MaskedCrop(3, 4, seed=s)(item)
            corner = int(out["sparse_depth"][0, 0, 0])
            top, left = corner // 1000, corner % 1000
            seen.add((top, left))
            self.assertTrue(top <= 4 < top + 3 and left <= 8 < left + 4, (top, left))
            self.assertEqual(float(out["dynamic_mask"].sum()), 1.0)
            self.assertEqual(out["intrinsics"].tolist(), [100.0, 110.0, 3.0 - left, 2.0 - top])
        # tops 2..3 and lefts 5..6 are the windows inside the 6 x 10 image that contain (4, 8)
        self.assertEqual(seen, {(t, l) for t in (2, 3) for l in (5, 6)})
        item["dynamic_mask"].zero_()  # nothing masked: a uniform window
        self.assertGreater(len({int(D.MaskedCrop(3, 4, seed=s)(item)["sparse_depth"][0, 0, 0])
                                for s in range(12)}), 3)
        with self.assertRaises(D.DatasetError):
            D.MaskedCrop(3, 4)(self.coded_item())

    def test_color_jitter_touches_rgb_only(self):
        item = self.coded_item()
        item["rgb"] = torch.rand(3, 6, 10, generator=torch.Generator().manual_seed(0))
        out = D.ColorJitter(brightness=0.4, contrast=0.4, saturation=0.4, seed=1)(item)
        self.assertFalse(torch.equal(out["rgb"], item["rgb"]))
        self.assertTrue(bool((out["rgb"] >= 0).all() and (out["rgb"] <= 1).all()))
        for k in ("sparse_depth", "gt_depth", "intrinsics"):
            self.assertIs(out[k], item[k])
        bright = D.ColorJitter(brightness=0.5, seed=2)(item)["rgb"]
        ratio = bright[item["rgb"] > 0.1] / item["rgb"][item["rgb"] > 0.1]
        unclamped = bright[item["rgb"] > 0.1] < 1
        self.assertLess(float(ratio[unclamped].std()), 1e-5)
        self.assertTrue(0.5 <= float(ratio[unclamped].mean()) <= 1.5)
        grey = D.ColorJitter(saturation=1.0, generator=torch.Generator().manual_seed(0))
        self.assertIs(grey({"name": "no rgb"})["name"], "no rgb")

    def test_dataset_seed_reproduces_augmentation(self):
        kitti = shared(self, "data", "kitti")
        with tempfile.TemporaryDirectory() as tmp:
            for stem in ("K1",):
                link(f"{kitti}/velodyne_raw/{stem}.png", f"{tmp}/sparse/{stem}.png")
                link(f"{kitti}/groundtruth/{stem}.png", f"{tmp}/gt/{stem}.png")
            t = [D.RandomCrop(64, 96), D.HorizontalFlip()]
            a = D.FlatFolder(tmp, transforms=t, seed=11, intrinsics=KITTI_K)
            first = a[0]
            again = D.FlatFolder(tmp, transforms=t, seed=11, intrinsics=KITTI_K)[0]
            self.assertTrue(torch.equal(first["gt_depth"], again["gt_depth"]))
            self.assertTrue(torch.equal(first["intrinsics"], again["intrinsics"]))
            self.assertTrue(torch.equal(a[-1]["gt_depth"], first["gt_depth"]))
            crops = set()
            for epoch in range(6):
                a.set_epoch(epoch)
                crops.add(tuple(a[0]["intrinsics"].tolist()))
            self.assertGreater(len(crops), 1)
            # the same items whatever the number of DataLoader workers
            link(f"{kitti}/velodyne_raw/K3.png", f"{tmp}/sparse/K3.png")
            link(f"{kitti}/groundtruth/K3.png", f"{tmp}/gt/K3.png")
            b = D.FlatFolder(tmp, transforms=t, seed=11, intrinsics=KITTI_K)
            runs = [list(torch.utils.data.DataLoader(b, batch_size=1, num_workers=n))
                    for n in (0, 2)]  # with 2 workers, each loads one of the two items
            self.assertTrue(torch.equal(runs[0][0]["gt_depth"][0], first["gt_depth"]))
            for one, two in zip(*runs):
                self.assertEqual(one["name"], two["name"])
                self.assertTrue(torch.equal(one["intrinsics"], two["intrinsics"]))
                self.assertTrue(torch.equal(one["sparse_depth"], two["sparse_depth"]))


class ErrorTests(TempDir):
    def test_missing_folders_are_named(self):
        nowhere = os.path.join(self.tmp, "nowhere")
        for kind in D.KINDS:
            with self.subTest(kind=kind), self.assertRaises(D.DatasetError) as e:
                D.make_dataset(kind, nowhere)
            self.assertNames(e, nowhere)
        with self.assertRaises(ValueError):
            D.make_dataset("imagenet", nowhere)
        self.assertEqual(set(D.KINDS), {"kitti", "kitti-valsel", "flat", "nyu", "range"})

    def test_an_empty_dataset_is_named(self):
        os.makedirs(f"{self.tmp}/sparse")
        os.makedirs(f"{self.tmp}/gt")
        write(f"{self.tmp}/sparse/readme.txt", "no frames here")
        with self.assertRaises(D.DatasetError) as e:
            D.FlatFolder(self.tmp)
        self.assertNames(e, f"{self.tmp}/sparse")
        self.assertIn("no frames", str(e.exception))
        os.makedirs(f"{self.tmp}/val/scene")
        with self.assertRaises(D.DatasetError) as e:
            D.NyuHdf5(self.tmp, "val")
        self.assertNames(e, f"{self.tmp}/val")

    def test_mismatched_sizes_name_both_files(self):
        kitti = shared(self, "data", "kitti")
        link(f"{kitti}/velodyne_raw/K1.png", f"{self.tmp}/sparse/G3.png")
        link(f"{kitti}/groundtruth/G3_valsel_1216x352.png", f"{self.tmp}/gt/G3.png")
        with self.assertRaises(D.DatasetError) as e:
            D.FlatFolder(self.tmp)[0]
        self.assertNames(e, f"{self.tmp}/sparse/G3.png", f"{self.tmp}/gt/G3.png")
        self.assertIn("1216x352", str(e.exception))
        os.remove(f"{self.tmp}/gt/G3.png")
        link(f"{kitti}/groundtruth/K1.png", f"{self.tmp}/gt/G3.png")
        link(f"{kitti}/image/G3_valsel_1216x352.png", f"{self.tmp}/rgb/G3.png")
        with self.assertRaises(D.DatasetError) as e:
            D.FlatFolder(self.tmp)[0]
        self.assertNames(e, f"{self.tmp}/rgb/G3.png")

    def test_unreadable_and_wrongly_encoded_files_are_named(self):
        os.makedirs(f"{self.tmp}/gt")
        write(f"{self.tmp}/sparse/a.png", b"\x89PNG\r\n\x1a\n truncated")
        save_u16(np.ones((4, 5)), f"{self.tmp}/gt/a.png")
        Image.fromarray(np.ones((4, 5), np.uint8)).save(f"{self.tmp}/sparse/b.png")  # 8-bit
        save_u16(np.ones((4, 5)), f"{self.tmp}/gt/b.png")
        ds = D.FlatFolder(self.tmp)
        for i, stem in enumerate("ab"):
            with self.subTest(stem=stem), self.assertRaises(D.DatasetError) as e:
                ds[i]
            self.assertNames(e, f"{self.tmp}/sparse/{stem}.png")
        save_u16(np.ones((4, 5)), f"{self.tmp}/sparse/c.png")
        with self.assertRaises(D.DatasetError) as e:
            D.FlatFolder(self.tmp)
        self.assertNames(e, f"{self.tmp}/gt/c.png")  # no ground truth for c
        save_u16(np.ones((4, 5)), f"{self.tmp}/gt/c.png")
        write(f"{self.tmp}/calib.txt", "P0: 1 0 0 0 0 1 0 0 0 0 1 0\n")  # no P2 / P_rect_02
        with self.assertRaises(D.DatasetError) as e:
            D.FlatFolder(self.tmp)[2]
        self.assertNames(e, f"{self.tmp}/calib.txt")
        with self.assertRaises(D.DatasetError) as e:
            D.read_exr(f"{self.tmp}/calib.txt")
        self.assertNames(e, f"{self.tmp}/calib.txt")
        colour = f"{self.tmp}/mask.png"
        Image.fromarray(np.zeros((2, 2, 3), np.uint8)).save(colour)
        with self.assertRaises(D.DatasetError) as e:
            D.read_mask(colour)
        self.assertNames(e, colour)


if __name__ == "__main__":
    unittest.main()
