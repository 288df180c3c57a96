"""The Python bindings (src/python/): `pip install .`, then `pytest tests/python`.

`tests/integration/python_bindings.rs` installs the module into a virtual environment under target/ and runs
this file, so `cargo test` covers it. The CLI it compares with is `$DEPTHC_CLI` (the harness sets
it), else target/debug/depthc. Tests that need ../shared skip, saying so, when it is absent, and
fail instead under DEPTHC_REQUIRE_SHARED=1 (as tests/integration/common's shared_or_skip).
"""

import json
import os
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import depthc

REPO = Path(__file__).resolve().parents[2]
SHARED = REPO.parent / "shared"
FIXTURES = REPO / "tests" / "fixtures"
K1 = "data/kitti/velodyne_raw/K1.png"


def shared_or_skip(*needs):
    """`../shared`, or skips the test naming what it needs (a failure under DEPTHC_REQUIRE_SHARED=1)."""
    wanted = ", ".join(f"../shared/{p}" for p in needs)
    if SHARED.is_dir():
        missing = [p for p in needs if not (SHARED / p).exists()]
        assert not missing, (
            f"../shared exists ({SHARED}) but lacks {missing}: a half-present ../shared is a setup error"
        )
        return SHARED
    if os.environ.get("DEPTHC_REQUIRE_SHARED", "") not in ("", "0"):
        pytest.fail(f"needs {wanted}, but there is no ../shared beside the repository ({SHARED}); "
                    "DEPTHC_REQUIRE_SHARED=1 makes that a failure instead of a skip")
    test = os.environ.get("PYTEST_CURRENT_TEST", "?").split("::")[-1].split(" ")[0]
    pytest.skip(f"{test}: needs {wanted} (no ../shared beside the repository; DEPTHC_REQUIRE_SHARED=1 makes this a failure)")


def cli():
    path = Path(os.environ.get("DEPTHC_CLI", REPO / "target" / "debug" / "depthc"))
    assert path.is_file(), f"no depthc CLI at {path}: `cargo build`, or set DEPTHC_CLI"
    return path


def run_cli(*args):
    env = dict(os.environ)
    env.setdefault("XDG_RUNTIME_DIR", "/tmp")
    out = subprocess.run([str(cli()), *map(str, args)], capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0, f"depthc {' '.join(map(str, args))} failed:\n{out.stdout}\n{out.stderr}"
    return out.stdout


def kitti_u16(depth):
    """The KITTI PNG encoding `depthc complete` writes: round(m * 256) (half away from zero),
    clamped to 65535; not finite or <= 0 -> 0. In float64, where m * 256 + 0.5 is exact."""
    m = np.asarray(depth, dtype=np.float64)
    valid = np.isfinite(m) & (m > 0)
    q = np.floor(np.where(valid, m, 0) * 256.0 + 0.5)
    return np.where(valid, np.minimum(q, 65535), 0).astype(np.uint16)


def png_u16(path):
    from PIL import Image

    with Image.open(path) as im:
        assert im.mode in ("I;16", "I;16B", "I"), f"{path}: mode {im.mode}, not a 16-bit PNG"
        return np.array(im, dtype=np.uint16)


def same_bits(a, b):
    a, b = np.ascontiguousarray(a, np.float32), np.ascontiguousarray(b, np.float32)
    return a.shape == b.shape and np.array_equal(a.view(np.uint32), b.view(np.uint32))


@pytest.fixture(scope="module")
def model():
    return depthc.Model(depthc.DEFAULT_MODEL)


@pytest.fixture(scope="module")
def synth(tmp_path_factory):
    """Two synthetic KITTI-like frames (1242x375): velodyne_raw/, groundtruth/."""
    d = tmp_path_factory.mktemp("synth")
    run_cli("synth", "-o", d, "--frames", "2")
    return d


def small_frame(h=32, w=64):
    d = np.zeros((h, w), np.float32)
    d[5, 7] = 12.5
    d[20, 40] = 3.25
    d[h - 1, w - 1] = 40.0
    return d


# --- The model and a run ---------------------------------------------------------------------


def test_module_names_its_models():
    assert depthc.DEFAULT_MODEL == "ipbasic-gaussian-extrapolate"
    assert depthc.DEFAULT_MODEL in depthc.BUILTIN_MODELS
    assert issubclass(depthc.DepthcError, RuntimeError)


def test_model_describes_inputs_and_outputs(model):
    assert model.source == f"built-in {depthc.DEFAULT_MODEL}"
    assert model.inputs == [{
        "name": "sparse_depth", "shape": ["N", 1, "H", "W"], "dtype": "f32", "kind": "sparse_depth",
        "description": "sparse depth in metres, 0 = no measurement",
    }]
    assert [o["name"] for o in model.outputs] == ["depth"]
    assert model.outputs[0]["shape"] == ["N", 1, "H", "W"]
    assert model.spatial_multiple is None
    assert isinstance(model.provenance, dict) and "input_conventions" in model.provenance
    assert "sparse_depth [N, 1, H, W]" in repr(model)


def test_run_float32_completes_around_points(model):
    d = small_frame()
    out = model.run(sparse_depth=d)
    assert list(out) == ["depth"]
    depth = out["depth"]
    assert depth.dtype == np.float32 and depth.shape == (1, 1, 32, 64)
    # A measured pixel keeps its depth; its neighbours are filled from it.
    assert depth[0, 0, 5, 7] == np.float32(12.5)
    assert depth[0, 0, 5, 8] > 0 and depth[0, 0, 6, 7] > 0
    # [H, W], [1, H, W] and [1, 1, H, W] are the same frame.
    assert same_bits(model.run(sparse_depth=d[None])["depth"], depth)
    assert same_bits(model.run(sparse_depth=d[None, None])["depth"], depth)


def test_uint16_depth_formats_convert_like_float(model):
    d = small_frame()
    ref = model.run(sparse_depth=d)["depth"]
    kitti = np.round(d * 256).astype(np.uint16)
    assert same_bits(model.run(sparse_depth=kitti)["depth"], ref)  # default: KITTI
    assert same_bits(model.run(sparse_depth=kitti, depth_format="kitti")["depth"], ref)
    mm = np.round(d * 1000).astype(np.uint16)
    out = model.run(sparse_depth=mm, depth_format="mm")["depth"]
    assert out[0, 0, 5, 7] == np.float32(12.5) and out[0, 0, 20, 40] == np.float32(3.25)


def test_non_contiguous_arrays_are_copied(model):
    d = np.ascontiguousarray(np.tile(small_frame(), (1, 2)))
    for view in (d[:, ::2], d[::-1], np.asfortranarray(d), d.T.copy().T):
        assert not view.flags.c_contiguous
        assert same_bits(model.run(sparse_depth=view)["depth"], model.run(sparse_depth=view.copy())["depth"])


def test_sessions_per_size_are_kept(model):
    a, b = small_frame(32, 64), small_frame(40, 48)
    first = model.run(sparse_depth=a)["depth"]
    assert model.run(sparse_depth=b)["depth"].shape == (1, 1, 40, 48)
    assert same_bits(model.run(sparse_depth=a)["depth"], first)
    batch = np.stack([a, a * 2])[:, None]
    out = model.run(sparse_depth=batch)["depth"]
    assert out.shape == (2, 1, 32, 64)
    assert same_bits(out[0:1], first)


def test_spatial_multiple_pads_and_crops_back():
    """A model with a spatial multiple (2) at an odd size: padded with zeros at the bottom and
    right and cropped back, exactly as padding by hand."""
    m = depthc.Model(FIXTURES / "cspnpp_refine__b2_30x64.safetensors")
    assert m.spatial_multiple == 2
    rng = np.random.default_rng(7)
    h, w = 29, 63
    sparse = np.where(rng.random((2, 1, h, w)) < 0.1, np.round(rng.random((2, 1, h, w)) * 50 * 256) / 256, 0).astype(np.float32)
    coarse = (rng.random((2, 1, h, w)) * 50).astype(np.float32)
    feature = rng.random((2, 4, h, w)).astype(np.float32)
    out = m.run(sparse_depth=sparse, coarse_depth=coarse, feature=feature)["depth"]
    assert out.shape == (2, 1, h, w)
    pad = lambda a: np.pad(a, ((0, 0), (0, 0), (0, 1), (0, 1)))
    by_hand = m.run(sparse_depth=pad(sparse), coarse_depth=pad(coarse), feature=pad(feature))["depth"]
    assert same_bits(out, by_hand[:, :, :h, :w])
    kitti = np.round(sparse * 256).astype(np.uint16)
    assert same_bits(m.run(sparse_depth=kitti, coarse_depth=coarse, feature=feature)["depth"], out)


def test_intrinsics_input():
    """A fixture model with an `intrinsics` input: its z and [N, 4] cameras, against PyTorch's output."""
    from safetensors.numpy import load_file

    path = FIXTURES / "geometry_xyz__s1_b2.safetensors"
    f = load_file(str(path))
    z, k, expected = f["fixture.input.z"], f["fixture.input.intrinsics"], f["fixture.expected.xyz"]
    m = depthc.Model(path)
    assert [i["kind"] for i in m.inputs] == [None, "intrinsics"]
    xyz = m.run(z=z, intrinsics=k)["xyz"]
    assert np.linalg.norm(xyz - expected) <= 1e-5 * np.linalg.norm(expected)
    # float64 cameras and nested sequences are read as the same cameras.
    assert same_bits(m.run(z=z, intrinsics=k.astype(np.float64))["xyz"], xyz)
    assert same_bits(m.run(z=z, intrinsics=k.tolist())["xyz"], xyz)
    with pytest.raises(depthc.DepthcError, match=r"input 'intrinsics'.*fx=0.*fx and fy > 0"):
        m.run(z=z, intrinsics=[[0.0, 1.0, 2.0, 3.0]] * 2)
    with pytest.raises(depthc.DepthcError, match=r"input 'intrinsics': shape \[2, 3\]"):
        m.run(z=z, intrinsics=np.ones((2, 3), np.float32))


def test_the_gil_is_released_while_the_gpu_runs(model):
    """While one thread runs the model, another keeps running Python: the largest pause the main
    thread sees is a small part of the run (it would be all of it if the GIL were held)."""
    frames = np.stack([small_frame(375, 1242)] * 4)[:, None]
    model.run(sparse_depth=frames)  # the session for this size, planned
    done = {}

    def work():
        t0 = time.perf_counter()
        done["out"] = model.run(sparse_depth=frames)
        done["seconds"] = time.perf_counter() - t0

    t = threading.Thread(target=work)
    last, longest = time.perf_counter(), 0.0
    t.start()
    while t.is_alive():
        now = time.perf_counter()
        longest, last = max(longest, now - last), now
    t.join()
    assert done["seconds"] > 0.05, f"the run took {done['seconds']:.3f} s: too short to tell"
    assert longest < 0.5 * done["seconds"], (
        f"the main thread stalled {longest:.3f} s of a {done['seconds']:.3f} s run: the GIL was held")
    # Two threads on one model at once (one session, serialised inside) give the same result.
    results = [None, None]

    def worker(i):
        results[i] = model.run(sparse_depth=frames)["depth"]

    threads = [threading.Thread(target=worker, args=(i,)) for i in range(2)]
    [th.start() for th in threads]
    [th.join() for th in threads]
    assert same_bits(results[0], done["out"]["depth"]) and same_bits(results[1], done["out"]["depth"])


# --- Bad input: each message names the problem --------------------------------------------------


def test_wrong_shape_names_input_and_shape(model):
    with pytest.raises(depthc.DepthcError, match=r"input 'sparse_depth': has shape \[1, 2, 32, 64\], the model expects \[N, 1, H, W\]"):
        model.run(sparse_depth=np.zeros((2, 32, 64), np.float32))
    with pytest.raises(depthc.DepthcError, match=r"input 'sparse_depth': array of shape \[1, 1, 1, 8, 8\] has 5 dimensions; the model declares 4"):
        model.run(sparse_depth=np.zeros((1, 1, 1, 8, 8), np.float32))


@pytest.mark.parametrize("dtype", [np.float64, np.int32, np.uint8, np.float16])
def test_wrong_dtype_names_dtype_and_fix(model, dtype):
    name = np.dtype(dtype).name
    with pytest.raises(depthc.DepthcError, match=rf"input 'sparse_depth': dtype {name} is not accepted: give float32.*uint16"):
        model.run(sparse_depth=small_frame().astype(dtype))


def test_uint16_for_a_colour_input_is_refused():
    path = FIXTURES / "cspnpp_refine__b2_30x64.safetensors"
    m = depthc.Model(path)
    z = np.zeros((2, 1, 30, 64), np.float32)
    with pytest.raises(depthc.DepthcError, match=r"input 'feature': uint16 arrays are read as depth maps"):
        m.run(sparse_depth=z, coarse_depth=z, feature=np.zeros((2, 4, 30, 64), np.uint16))


def test_not_an_array_names_the_type(model):
    with pytest.raises(depthc.DepthcError, match=r"input 'sparse_depth': expected a numpy array \[N, 1, H, W\], got list"):
        model.run(sparse_depth=[[0.0, 1.0]])


def test_missing_input_names_it_and_its_shape(model):
    with pytest.raises(depthc.DepthcError, match=r"input 'sparse_depth': not given: built-in ipbasic-gaussian-extrapolate needs it, shape \[N, 1, H, W\]"):
        model.run()


def test_unknown_keyword_names_it_and_the_inputs(model):
    with pytest.raises(depthc.DepthcError, match=r"input 'sparse': not an input of built-in ipbasic-gaussian-extrapolate \(its inputs: sparse_depth\)"):
        model.run(sparse=small_frame())
    with pytest.raises(depthc.DepthcError, match=r"input 'depth_format': 'metres' is not a uint16 depth format"):
        model.run(sparse_depth=small_frame(), depth_format="metres")


def test_a_file_that_is_not_a_model(tmp_path):
    bad = tmp_path / "notes.safetensors"
    bad.write_bytes(b"this is not a model file, only some text\n" * 4)
    with pytest.raises(depthc.DepthcError, match=rf"model file {bad}"):
        depthc.Model(bad)
    with pytest.raises(depthc.DepthcError, match=r"no such model file, and not a built-in model \(built-ins: ipbasic-fast"):
        depthc.Model(tmp_path / "missing.safetensors")
    with pytest.raises(depthc.DepthcError, match=r"no such model file.*ipbasic-gaussian-extrapolate"):
        depthc.Model("ipbasic-gausian")


# The engine refuses NaN/Inf/negative depth inside Session::run_into; the binding carries its message.
@pytest.mark.parametrize("value,word", [(np.nan, "NaN"), (np.inf, "infinite"), (-1.0, "negative")])
def test_bad_depth_values_are_refused(model, value, word):
    d = small_frame()
    d[3, 4] = value
    with pytest.raises(depthc.DepthcError, match=rf"sparse_depth.*{word}"):
        model.run(sparse_depth=d)


def test_read_depth_names_the_file(tmp_path):
    with pytest.raises(depthc.DepthcError, match=rf"{tmp_path / 'none.png'}"):
        depthc.read_depth(tmp_path / "none.png")
    with pytest.raises(depthc.DepthcError, match=r"not a depth file"):
        depthc.read_depth(tmp_path / "depth.jpg")


# --- complete_folder and eval against the CLI ---------------------------------------------------


def test_complete_folder_writes_what_the_cli_writes(synth, tmp_path):
    ours, theirs = tmp_path / "ours", tmp_path / "cli"
    summary = depthc.complete_folder(synth / "velodyne_raw", ours, formats=["kitti", "exr"],
                                     gt=synth / "groundtruth")
    run_cli("complete", synth / "velodyne_raw", "-o", theirs, "--format", "kitti,exr",
            "--gt", synth / "groundtruth")
    assert summary["done"] == 2 and summary["failed"] == 0 and summary["model"] == f"built-in {depthc.DEFAULT_MODEL}"
    assert summary["mean"]["pixels"] > 0
    for stem in ("000000", "000001"):
        assert (ours / f"{stem}.png").read_bytes() == (theirs / f"{stem}.png").read_bytes(), stem
        # EXR chunks may be stored in another order: compare the decoded floats.
        assert same_bits(depthc.read_depth(ours / "exr" / f"{stem}.exr"),
                         depthc.read_depth(theirs / "exr" / f"{stem}.exr")), stem


def test_complete_folder_takes_a_loaded_model_and_reports_failures(synth, tmp_path, model):
    frames = tmp_path / "frames"
    frames.mkdir()
    (frames / "000000.png").write_bytes((synth / "velodyne_raw" / "000000.png").read_bytes())
    (frames / "broken.png").write_bytes(b"not a png")
    with pytest.raises(depthc.DepthcError, match=r"1 of 2 frames failed.*broken\.png") as e:
        depthc.complete_folder(frames, tmp_path / "out", model=model)
    summary = e.value.summary
    assert (summary["done"], summary["failed"]) == (1, 1)
    assert [f["status"] for f in summary["frames"]] == ["done", "failed"]
    again = depthc.complete_folder([frames / "000000.png"], tmp_path / "out", model=model, resume=True)
    assert (again["skipped"], again["done"]) == (1, 0)
    unchecked = depthc.complete_folder(frames, tmp_path / "out2", check=False)
    assert unchecked["failed"] == 1


def test_complete_folder_refuses_bad_options(synth, tmp_path):
    with pytest.raises(depthc.DepthcError, match=r"input 'crop': unknown crop 'kiti' \(known: kitti\)"):
        depthc.complete_folder(synth / "velodyne_raw", tmp_path / "o", crop="kiti")
    with pytest.raises(depthc.DepthcError, match=r"input 'formats': unknown format 'jpeg' \(known: kitti, exr, ros16, ros32\)"):
        depthc.complete_folder(synth / "velodyne_raw", tmp_path / "o", formats=["jpeg"])
    with pytest.raises(depthc.DepthcError, match=rf"{tmp_path / 'nowhere'}: no such file or folder"):
        depthc.complete_folder(tmp_path / "nowhere", tmp_path / "o")
    with pytest.raises(depthc.DepthcError, match=r"input 'shard': .*index 3 is out of range for 2 shards"):
        depthc.complete_folder(synth / "velodyne_raw", tmp_path / "o", shard=(3, 2))
    with pytest.raises(depthc.DepthcError, match=r"input 'intrinsics': give intrinsics or calib, not both"):
        depthc.complete_folder(synth / "velodyne_raw", tmp_path / "o", intrinsics=(1, 1, 0, 0), calib=synth / "calib.txt")


def test_eval_reports_what_the_cli_reports(synth, tmp_path):
    pred = tmp_path / "pred"
    depthc.complete_folder(synth / "velodyne_raw", pred)
    ours = depthc.eval(pred, synth / "groundtruth")
    theirs = json.loads(run_cli("eval", "--pred", pred, "--gt", synth / "groundtruth", "--json"))
    assert ours == theirs
    assert ours["scored"] == 2 and ours["fill"] is True
    unfilled = depthc.eval(pred, synth / "groundtruth", fill=False)
    theirs = json.loads(run_cli("eval", "--pred", pred, "--gt", synth / "groundtruth", "--json", "--no-fill"))
    assert unfilled == theirs and unfilled["fill"] is False
    edged = depthc.eval(pred, synth / "groundtruth", edges=True)
    theirs = json.loads(run_cli("eval", "--pred", pred, "--gt", synth / "groundtruth", "--json", "--edges"))
    assert edged == theirs and edged["edges"]["scored"] + len(edged["edges"].get("unscored", [])) == 2
    assert all("edges" in f for f in edged["frames"]) and "edges" not in ours


def test_eval_errors_name_the_problem(synth, tmp_path):
    with pytest.raises(depthc.DepthcError, match=r"input 'pred/gt': give two folders or two files"):
        depthc.eval(synth / "velodyne_raw" / "000000.png", synth / "groundtruth")
    small = tmp_path / "small.png"
    from PIL import Image

    Image.fromarray(np.zeros((10, 10), np.uint16)).save(small)
    with pytest.raises(depthc.DepthcError, match=r"could not be scored") as e:
        depthc.eval(small, synth / "groundtruth" / "000000.png")
    assert e.value.summary["failed"] == 1 and "small.png" in e.value.summary["frames"][0]["error"]


# --- Done when: K1.png through the binding, bit for bit the CLI's ------------------------------


def test_k1_matches_the_cli_bit_for_bit(tmp_path):
    shared = shared_or_skip(K1)
    k1 = shared / K1
    out = tmp_path / "cli"
    run_cli("complete", k1, "-o", out, "--format", "kitti,exr")
    cli_float = depthc.read_depth(out / "exr" / "K1.exr")  # the float32 metres the CLI computed
    cli_png = png_u16(out / "K1.png")

    model = depthc.Model(depthc.DEFAULT_MODEL)
    raw = png_u16(k1)  # the KITTI uint16 pixels, converted on the GPU
    from_u16 = model.run(sparse_depth=raw, depth_format="kitti")["depth"][0, 0]
    from_f32 = model.run(sparse_depth=depthc.read_depth(k1))["depth"][0, 0]
    assert from_u16.shape == (375, 1242) and (from_u16 > 0).mean() > 0.5
    assert same_bits(from_u16, cli_float), "uint16 input: the float output differs from the CLI's EXR"
    assert same_bits(from_f32, cli_float), "float32 input: the float output differs from the CLI's EXR"
    assert np.array_equal(kitti_u16(from_u16), cli_png), "the KITTI encoding differs from the CLI's PNG"
