#!/usr/bin/env python3
"""Convert an NCNN / NCNN-conf / PNCNN / ENet / PENet / Depth Anything V2 checkpoint into a depthc model file (SPEC.md).

    python3 weights-format/tools/convert.py SRC -o DST.safetensors [--arch ncnn_unguided|ncnn_conf|pncnn|enet|penet|dav2_vits|dav2_vitb|dav2_vitl]
                                      [--training-data kitti|nyu|TEXT] [--licence TEXT] [--model TEXT]

SRC is a state dict stored as ``.safetensors`` or a ``.pth.tar`` checkpoint (a pickled dict with the
state dict under ``net`` for NCNN, ``model`` for PENet's ``pe.pth.tar`` / ``e.pth.tar``). The architecture is recognised from the tensor names unless
``--arch`` is given. The checkpoint is loaded into the reference module (reference/nets.py) and
exported with the generic exporter (depthc_torch.export): there is no per-architecture graph code.
ENet / PENet go through reference/penet.py (keys exactly the authors'; the training-only layers
``dimhalf_s2.*``, ``att_12.*`` and the BatchNorm step counters are dropped, the fixed re-indexing
tensors ``encoder3/5/7`` are checked and replaced by the ``kernel_trans`` op). Depth Anything V2
(``depth_anything_v2_vits.pth`` / ``vitb`` / ``vitl``, plain state dicts) goes through
reference/dav2.py, whose keys are exactly the release's: loaded with ``strict=True``, nothing renamed.
Needs torch. ``random_state_dict`` is also used by make_fixtures.py.
"""

import argparse
import os



from .checkpoints import (  # noqa: F401  (the names convert has always offered)
    ARCH_NAMES, ARCHS, DAV2, RGB_GUIDED, _example_depth, detect_arch, load_penet_state_dict, load_state_dict, penet_state,
    random_state_dict,
)


# Known official checkpoints (file-name stem prefix) -> provenance.
OFFICIAL = {
    "ncnn_unguided_kitti_ep3": dict(
        model="NCNN unguided (KITTI)",
        source="nconv repo workspace/exp_unguided_depth/checkpoints/CNN_ep0003.pth.tar, official checkpoint"),
    "ncnn_conf_l1_kitti": dict(
        model="NCNN-conf (KITTI, L1)",
        source="pncnn repo workspace/kitti/ncnn_conf_l1, official checkpoint"),
    "ncnn_conf_l2_kitti": dict(
        model="NCNN-conf (KITTI, L2)",
        source="pncnn repo workspace/kitti/ncnn_conf_l2, official checkpoint"),
    "ncnn_conf_l1_nyu": dict(
        model="NCNN-conf (NYUv2, L1)",
        source="pncnn repo workspace/nyu/ncnn_conf_l1, official checkpoint"),
    "pe.": dict(
        model="PENet (PENet_C2, KITTI)",
        source="JUGGHM/PENet_ICRA2021 release pe.pth.tar, official checkpoint", licence="MIT"),
    "e.": dict(
        model="ENet (KITTI)",
        source="JUGGHM/PENet_ICRA2021 release e.pth.tar, official checkpoint", licence="MIT"),
    "depth_anything_v2_vits": dict(
        model="Depth Anything V2 Small (ViT-S)", licence="Apache-2.0",
        source="DepthAnything/Depth-Anything-V2 release depth_anything_v2_vits.pth, official checkpoint"),
    "depth_anything_v2_vitb": dict(
        model="Depth Anything V2 Base (ViT-B)", licence="CC-BY-NC-4.0",
        source="DepthAnything/Depth-Anything-V2 release depth_anything_v2_vitb.pth, official checkpoint"),
    "depth_anything_v2_vitl": dict(
        model="Depth Anything V2 Large (ViT-L)", licence="CC-BY-NC-4.0",
        source="DepthAnything/Depth-Anything-V2 release depth_anything_v2_vitl.pth, official checkpoint"),
}
TRAINING_DATA = {
    "kitti": ("KITTI depth completion train split", "KITTI bottom-centre 352x1216"),
    "nyu": ("NYU Depth v2 (NYUv2) train split", "NYUv2 every second pixel (240x320), centre crop 228x304"),
}

def export_state_dict(state, path, arch=None, provenance=None, example_hw=(32, 48)):
    """Loads ``state`` into the reference module of ``arch`` (reference/nets.py) and exports it with
    depthc_torch.export; returns the graph document."""
    import torch

    from depthc_torch import export
    from depthc_models import nets

    arch = arch or detect_arch(state)
    if arch in DAV2:
        from depthc_models.files import dav2 as dav2_files

        return dav2_files.write_model(path, arch[len("dav2_"):], state=state, prov=provenance)
    if arch in RGB_GUIDED:
        from depthc_models.files import rgb_guided

        return rgb_guided.write_model(path, arch, state=penet_state(state, arch), prov=provenance)
    net = nets.from_state_dict(state, arch, dtype=torch.float32)
    example = {"sparse_depth": _example_depth(*example_hw)}
    return export(net, example, path, provenance=provenance)


# --- provenance ----------------------------------------------------------------------------------

def default_provenance(arch, model=None, source=None, licence="unspecified", training_data=None):
    td, crop = TRAINING_DATA.get(training_data, (training_data or "unspecified", "none"))
    return {
        "model": model or ARCH_NAMES[arch],
        "source": source or "unspecified",
        "licence": licence,
        "training_data": td,
        "input_conventions": {
            "units": "metres",
            "invalid": "0 = no measurement",
            "crop": crop,
            "intrinsics_required": False,
            "rgb_required": False,
        },
    }


def provenance_for(src, arch, model=None, licence=None, training_data=None, source_note=None):
    stem = os.path.basename(src)
    official = next((v for k, v in OFFICIAL.items() if stem.startswith(k)), None)
    if training_data is None and official and "KITTI" in official["model"]:
        training_data = "kitti"
    if training_data is None:
        low = stem.lower()
        training_data = "kitti" if "kitti" in low else "nyu" if "nyu" in low else None
    if licence is None:
        licence = (official or {}).get("licence", "GPL-3.0") if official else "unspecified"
    source = (official or {}).get("source") or source_note or stem
    model = model or (official or {}).get("model")
    if model is None and training_data in TRAINING_DATA:
        model = f"{ARCH_NAMES[arch]} ({'KITTI' if training_data == 'kitti' else 'NYUv2'})"
    return default_provenance(arch, model, source, licence, training_data)


# --- command line --------------------------------------------------------------------------------

def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("src", help="state dict (.safetensors) or NCNN checkpoint (.pth.tar, needs torch)")
    ap.add_argument("-o", "--output", required=True, help="depthc model file to write (.safetensors)")
    ap.add_argument("--arch", choices=ARCHS, help="architecture (default: recognised from tensor names)")
    ap.add_argument("--training-data", help="kitti, nyu or free text (default: from the file name)")
    ap.add_argument("--licence", help="licence of the weights (default: GPL-3.0 for the official checkpoints)")
    ap.add_argument("--model", help="model description for the provenance")
    args = ap.parse_args(argv)

    state = load_state_dict(args.src)
    arch = args.arch or detect_arch(state)
    source_note = None
    if args.src.endswith(".safetensors"):
        from safetensors import safe_open

        with safe_open(args.src, "np") as f:
            source_note = (f.metadata() or {}).get("source")
    prov = provenance_for(args.src, arch, args.model, args.licence, args.training_data, source_note)
    if arch in RGB_GUIDED:
        from depthc_models.files import rgb_guided

        prov["input_conventions"].update(rgb_guided.input_conventions(arch))
    if arch in DAV2:
        from depthc_models.files import dav2 as dav2_files

        prov["input_conventions"] = dav2_files.input_conventions()
        if prov["training_data"] == "unspecified" and prov["source"].endswith("official checkpoint"):
            prov["training_data"] = dav2_files.TRAINING_DATA
    doc = export_state_dict(state, args.output, arch, prov)
    print(f"{args.output}: {arch}, {len(doc['nodes'])} nodes; {prov['model']} / {prov['training_data']}")


if __name__ == "__main__":
    main()
