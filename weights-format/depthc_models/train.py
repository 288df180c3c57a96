"""The trainer: one loop for every recipe (``depthc_models.recipes``).

    python3 -m depthc_models.train RECIPE --data ROOT --out DIR [--dataset KIND] [--steps N | --epochs E]
        [--batch B] [--crop HxW] [--device cpu|cuda] [--amp] [--resume] [--init-from CKPT]
        [--val ROOT] [--val-every K] [--checkpoint-every K] [--seed S] [--set KEY=VALUE ...]
    python3 -m depthc_models.train --list
    torchrun --nproc_per_node 2 -m depthc_models.train RECIPE ...   # DistributedDataParallel

Writes ``DIR/log.jsonl`` (a JSON line per step: step, epoch, loss, each named term, lr, seconds; a
line per validation with the PyTorch and the engine metrics), ``DIR/checkpoint.pt`` (model,
optimiser, scheduler, step, RNG states, recipe name and arguments; every ``--checkpoint-every``
steps and at the end) and ``DIR/model.safetensors`` (the model exported with ``depthc_torch.export``
at each validation and at the end). Validation runs the exported file with the ``depthc`` binary
(``--depthc`` or ``$DEPTHC_BIN``, else ``depthc`` on PATH) and scores it with ``depthc eval``: the
engine is the validation backend, so an export drift shows up while training.

Determinism: each item's augmentation is drawn from a generator seeded by (seed, epoch, index)
(``depthc_models.data``), the epoch's order from (seed, epoch), and the RNG states are saved, so
``--resume`` continues bit-exactly on the CPU.
"""

import argparse
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np
import torch

from . import recipes as R


class TrainError(RuntimeError):
    pass


# --- data --------------------------------------------------------------------------------------------

def epoch_order(n, seed, epoch, rank=0, world=1):
    """This process's indices for ``epoch``: one permutation of the dataset per epoch, dealt out to
    the processes in turn (a global batch of B·world items is then the same items as one process with
    batch B·world; items past the last whole round are dropped)."""
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(seed * 7919 + epoch)).tolist()
    usable = n - n % world
    return perm[rank:usable:world]


def build_dataset(recipe, kind, root, crop, train, seed=0):
    """The recipe's dataset of ``kind`` on ``root``: random crop (+ flip) to ``crop`` for training,
    KITTI's bottom-centre crop for validation; range images: a window holding masked pixels for
    both. Items are seeded by (seed, epoch, index)."""
    from . import data

    if kind not in data.KINDS:
        raise TrainError(f"dataset kind {kind!r}: one of {', '.join(data.KINDS)}")
    h, w = crop
    if kind == "range":  # windows holding masked pixels (data.MaskedCrop), validation's too
        # (seeded by index, the same every time; a window with nothing masked scores nothing); no flip
        transforms = [data.MaskedCrop(h, w)]
    else:
        transforms = [data.RandomCrop(h, w), data.HorizontalFlip(0.5)] if train else [data.BottomCrop(h, w)]
    kw = {"transforms": transforms, "seed": seed}
    if kind in ("kitti", "nyu"):
        kw["split"] = "train" if train else "val"
    if kind in ("kitti", "flat", "kitti-valsel") and "rgb" in recipe.inputs:
        kw.update(rgb=True, intrinsics=True)
    return data.make_dataset(kind, root, **kw)


def _to(batch, device):
    return {k: (v.to(device) if torch.is_tensor(v) else v) for k, v in batch.items()}


# --- checkpoints ---------------------------------------------------------------------------------------

def _rng_states():
    st = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if torch.cuda.is_available():
        st["cuda"] = torch.cuda.get_rng_state_all()
    return st


def _set_rng_states(st):
    torch.set_rng_state(st["torch"])
    np.random.set_state(st["numpy"])
    random.setstate(st["python"])
    if "cuda" in st and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(st["cuda"])


def save_checkpoint(path, net, opt, sched, recipe, step, epoch, args):
    aux = {k: m.state_dict() for k, m in recipe.aux_modules().items()}
    tmp = path + ".tmp"
    torch.save({"format": "depthc_models.train/1", "model": net.state_dict(), "optimizer": opt.state_dict(),
                "scheduler": sched.state_dict(), "aux": aux, "step": step, "epoch": epoch, "rng": _rng_states(),
                "recipe": recipe.name, "recipe_options": dict(recipe.options), "args": args}, tmp)
    os.replace(tmp, path)  # a run killed while saving keeps the previous checkpoint


def truncate_log(path, step):
    """Drops the records of ``log.jsonl`` past ``step``: a run killed after its last checkpoint
    logged steps that the resumed run takes again (atomic, like the checkpoint)."""
    if not os.path.isfile(path):
        return
    keep = []
    with open(path) as f:
        for line in f:
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:  # the line being written when the run was killed
                continue
            if rec.get("step", 0) <= step:
                keep.append(line if line.endswith("\n") else line + "\n")
    with open(path + ".tmp", "w") as f:
        f.writelines(keep)
    os.replace(path + ".tmp", path)


def load_checkpoint(path, map_location="cpu"):
    """``(module in eval mode, recipe)`` from a trainer checkpoint."""
    if not os.path.isfile(path):
        raise TrainError(f"{path}: no such checkpoint")
    ck = torch.load(path, map_location=map_location, weights_only=False)
    if not isinstance(ck, dict) or ck.get("format") != "depthc_models.train/1":
        raise TrainError(f"{path}: not a depthc_models.train checkpoint")
    recipe = R.get(ck["recipe"], **ck["recipe_options"])
    net = recipe.build()
    net.load_state_dict(ck["model"])
    return net.eval(), recipe


# --- export and validation through the engine -------------------------------------------------------

def export_model(recipe, net, path, example):
    """``net`` (a copy, float32, eval) exported with depthc_torch.export; returns the graph doc."""
    import copy

    from depthc_torch import export

    m = recipe.prepare_export(copy.deepcopy(net).float().cpu())
    ex = {k: example[k][:1].float().cpu() for k in recipe.inputs}
    prov = {"model": f"{recipe.name} (trained with depthc_models.train)", "source": recipe.paper,
            "licence": "unspecified", "training_data": "see the trainer's log.jsonl"}
    return export(m, ex, path, output_names=recipe.export_outputs(), provenance=prov,
                  spatial_multiple=recipe.spatial_multiple)


def depthc_binary(explicit=None):
    exe = explicit or os.environ.get("DEPTHC_BIN") or shutil.which("depthc")
    if not exe or not os.path.exists(exe):
        raise TrainError("validation needs the depthc binary: pass --depthc PATH or set DEPTHC_BIN "
                         "(cargo build --release puts it in target/release/depthc)")
    return exe


def run_engine(exe, model, inputs, workdir):
    """``depthc run`` on one item (tensors [1, ...]); returns the outputs as float64 tensors."""
    from safetensors.torch import load_file, save_file

    args = [exe, "run", model, "-o", os.path.join(workdir, "out.safetensors")]
    for k, v in inputs.items():
        p = os.path.join(workdir, f"in_{k}.safetensors")
        save_file({k: v.float().contiguous().cpu()}, p)
        args += ["-i", f"{k}={p}"]
    res = subprocess.run(args, capture_output=True, text=True)
    if res.returncode != 0:
        raise TrainError(f"depthc run failed ({' '.join(args)}):\n{res.stderr.strip()}")
    return {k: v.double() for k, v in load_file(os.path.join(workdir, "out.safetensors")).items()}


def _depth_png(path, depth_m):
    from PIL import Image

    v = np.clip(np.round(depth_m.astype(np.float64) * 256.0), 0, 65535).astype(np.uint16)
    Image.fromarray(v).save(path)


def _range_files(tmp, i, got, ours, item):
    """Frame ``i`` of a range-image validation as ``depthc eval --range-images`` reads it: the engine's
    and PyTorch's completions and the ground truth as range-image EXRs (range = |x, y, z|, the
    ground truth's valid channel), the dynamic mask as a PNG."""
    from PIL import Image

    from . import data

    gt = item["gt_range_image"][0].double().cpu().numpy()
    names = ("range", "x", "y", "z", "intensity", "mask")
    for who, out in (("engine", got), ("pytorch", ours)):
        xyz = out["xyz"][0].double().cpu().numpy()
        inten = out["intensity"][0, 0].double().cpu().numpy()
        planes = [np.sqrt((xyz ** 2).sum(0)), xyz[0], xyz[1], xyz[2], inten, gt[5]]
        os.makedirs(os.path.join(tmp, f"range_{who}"), exist_ok=True)
        data.write_exr(os.path.join(tmp, f"range_{who}", f"{i:05d}.exr"), dict(zip(names, planes)))
    os.makedirs(os.path.join(tmp, "range_gt"), exist_ok=True)
    data.write_exr(os.path.join(tmp, "range_gt", f"{i:05d}.exr"), dict(zip(names, gt)))
    os.makedirs(os.path.join(tmp, "range_masks"), exist_ok=True)
    mask = (item["dynamic_mask"][0, 0].cpu().numpy() > 0.5).astype(np.uint8) * 255
    Image.fromarray(mask).save(os.path.join(tmp, "range_masks", f"{i:05d}.png"))


def validate(recipe, net, val_ds, exe, model_path, max_frames=8):
    """PyTorch and engine metrics on up to ``max_frames`` items: ``depthc eval`` (devkit metrics) for
    depth outputs, ``depthc eval --range-images`` for range-image completions; the engine's output
    against PyTorch's (rel L2) for every recipe."""
    net.eval()
    rec = {"frames": 0, "engine_vs_pytorch_rel_l2": 0.0}
    with tempfile.TemporaryDirectory() as tmp:
        pred_dir, gt_dir, torch_dir = (os.path.join(tmp, d) for d in ("pred", "gt", "torch"))
        for d in (pred_dir, gt_dir, torch_dir):
            os.makedirs(d)
        for i in range(min(max_frames, len(val_ds))):
            item = {k: (v.unsqueeze(0) if torch.is_tensor(v) else v) for k, v in val_ds[i].items()}
            with torch.no_grad():
                # the whole network as exported (a stage's trained module or a teacher aside)
                ours = {k: v.double().cpu() for k, v in
                        R.Recipe.forward(recipe, net, _to(item, next(net.parameters()).device)).items()}
            got = run_engine(exe, model_path, {k: item[k] for k in recipe.inputs}, tmp)
            if "xyz" in got and "gt_range_image" in item:  # range images: depthc eval --range-images
                _range_files(tmp, i, got, ours, item)
            key = "depth" if "depth" in got else sorted(got)[0]
            want = ours[key] if key in ours else ours[sorted(ours)[0]]
            for k in (k for k in got if k in ours):  # the worst output
                err = float((got[k] - ours[k]).norm() / ours[k].norm().clamp_min(1e-12))
                rec["engine_vs_pytorch_rel_l2"] = max(rec["engine_vs_pytorch_rel_l2"], err)
            if key == "depth" and "gt_depth" in item:
                _depth_png(os.path.join(pred_dir, f"{i:05d}.png"), got[key][0, 0].numpy())
                _depth_png(os.path.join(torch_dir, f"{i:05d}.png"), want[0, 0].numpy())
                _depth_png(os.path.join(gt_dir, f"{i:05d}.png"), item["gt_depth"][0, 0].double().numpy())
            rec["frames"] += 1
        if os.path.isdir(os.path.join(tmp, "range_gt")):
            for who in ("engine", "pytorch"):
                res = subprocess.run([exe, "eval", "--range-images", "--pred", os.path.join(tmp, f"range_{who}"),
                                      "--gt", os.path.join(tmp, "range_gt"), "--masks", os.path.join(tmp, "range_masks"),
                                      "--json"], capture_output=True, text=True)
                if res.returncode != 0:
                    raise TrainError(f"depthc eval --range-images failed:\n{res.stderr.strip()}")
                rec[who] = json.loads(res.stdout).get("mean", json.loads(res.stdout))
        if os.listdir(pred_dir):
            for who, d in (("engine", pred_dir), ("pytorch", torch_dir)):
                res = subprocess.run([exe, "eval", "--pred", d, "--gt", gt_dir, "--no-fill", "--json"],
                                     capture_output=True, text=True)
                if res.returncode != 0:
                    raise TrainError(f"depthc eval failed:\n{res.stderr.strip()}")
                rec[who] = json.loads(res.stdout).get("mean", json.loads(res.stdout))
    net.train()
    return rec


# --- the loop -------------------------------------------------------------------------------------------

def parse_size(s):
    try:
        h, w = (int(v) for v in s.lower().split("x"))
        return h, w
    except ValueError:
        raise argparse.ArgumentTypeError(f"size {s!r}: expected HxW, e.g. 352x1216") from None


def parser():
    ap = argparse.ArgumentParser(prog="python3 -m depthc_models.train", description=__doc__.split("\n\n")[0])
    ap.add_argument("recipe", nargs="?", help="recipe name (--list prints them)")
    ap.add_argument("--list", action="store_true", help="print the recipes and exit")
    ap.add_argument("--data", help="training data root")
    ap.add_argument("--dataset", help="dataset kind (default: the recipe's): kitti, kitti-valsel, flat, nyu, range")
    ap.add_argument("--out", help="output folder (log.jsonl, checkpoint.pt, model.safetensors)")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--steps", type=int, help="optimiser steps in all")
    g.add_argument("--epochs", type=int, help="epochs (default: the recipe's)")
    ap.add_argument("--batch", type=int, help="batch size per process (default: the recipe's)")
    ap.add_argument("--crop", type=parse_size, help="training crop HxW (default: the recipe's)")
    ap.add_argument("--lr", type=float, help="initial learning rate (default: the recipe's)")
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu", choices=("cpu", "cuda"))
    ap.add_argument("--amp", action="store_true", help="mixed precision (CUDA only)")
    ap.add_argument("--workers", type=int, default=0, help="DataLoader worker processes")
    ap.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    ap.add_argument("--init-from", help="start from a trainer checkpoint's model weights (e.g. nnnet-stage1's)")
    ap.add_argument("--val", help="validation data root (same kind as --dataset)")
    ap.add_argument("--val-every", type=int, default=0, help="validate every K steps (and at the end)")
    ap.add_argument("--val-frames", type=int, default=8, help="frames per validation")
    ap.add_argument("--checkpoint-every", type=int, default=100, help="checkpoint every K steps (and at the end)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--depthc", help="the depthc binary for validation (default $DEPTHC_BIN or PATH)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="a recipe option")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    return ap


def list_recipes():
    lines = []
    for name in R.NAMES:
        r = R.get(name)
        lines.append(f"{name:14s} {r.paper}\n{'':14s} {r.summary}; dataset {r.dataset}, batch {r.batch_size}, "
                     f"crop {r.crop[0]}x{r.crop[1]}, {r.epochs} epochs, lr {r.lr:g}; options "
                     + ", ".join(f"{k}={v}" for k, v in r.options.items()))
    return "\n".join(lines)


def _options(pairs):
    out = {}
    for p in pairs:
        if "=" not in p:
            raise TrainError(f"--set {p!r}: expected KEY=VALUE")
        k, v = p.split("=", 1)
        out[k] = v
    return out


def train(argv=None):
    args = parser().parse_args(argv)
    if args.list:
        print(list_recipes())
        return None
    if not args.recipe:
        raise TrainError("give a recipe name (python3 -m depthc_models.train --list prints them)")
    recipe = R.get(args.recipe, **_options(args.set))
    for need in ("data", "out"):
        if not getattr(args, need):
            raise TrainError(f"--{need} is required")
    if not os.path.isdir(args.data):
        raise TrainError(f"--data {args.data}: no such folder")

    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    dist = torch.distributed
    if world > 1:
        dist.init_process_group("nccl" if args.device == "cuda" else "gloo")
    device = torch.device(args.device if args.device == "cpu" else f"cuda:{int(os.environ.get('LOCAL_RANK', 0))}")
    main = rank == 0
    os.makedirs(args.out, exist_ok=True)
    ck_path = os.path.join(args.out, "checkpoint.pt")

    torch.manual_seed(args.seed)
    net = recipe.build().to(device)
    aux = recipe.aux_modules()
    for m in aux.values():
        if isinstance(m, torch.nn.Module):
            m.to(device)
    if args.init_from:
        src, _ = load_checkpoint(args.init_from)
        missing, unexpected = net.load_state_dict(src.state_dict(), strict=False)
        if main:
            print(f"init from {args.init_from}: {len(missing)} tensors not in it, {len(unexpected)} unused", file=sys.stderr)
    if args.lr is not None:
        recipe.lr = args.lr
    opt = recipe.optimizer(net.parameters())
    sched = recipe.schedule(opt)

    kind = args.dataset or recipe.dataset
    crop = args.crop or recipe.crop
    ds = build_dataset(recipe, kind, args.data, crop, True, args.seed)
    val_ds = build_dataset(recipe, kind, args.val, crop, False) if args.val else None
    batch = args.batch or recipe.batch_size
    per_epoch = len(epoch_order(len(ds), args.seed, 0, rank, world)) // batch
    if per_epoch == 0:
        raise TrainError(f"{args.data}: {len(ds)} frames make no whole batch of {batch} per process "
                         f"({world} processes)")
    total_steps = args.steps if args.steps else (args.epochs or recipe.epochs) * per_epoch

    step, epoch = 0, 0
    if args.resume:
        if not os.path.isfile(ck_path):
            raise TrainError(f"--resume: {ck_path} does not exist")
        ck = torch.load(ck_path, map_location=device, weights_only=False)
        if ck["recipe"] != recipe.name:
            raise TrainError(f"--resume: {ck_path} is recipe {ck['recipe']}, not {recipe.name}")
        net.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        sched.load_state_dict(ck["scheduler"])
        for k, m in aux.items():
            m.load_state_dict(ck["aux"][k])
        step, epoch = ck["step"], ck["epoch"]
        _set_rng_states(ck["rng"])
        if main:
            truncate_log(os.path.join(args.out, "log.jsonl"), step)
    model = recipe.trained_module(net)
    if world > 1:
        model = torch.nn.parallel.DistributedDataParallel(model)
    scaler = torch.amp.GradScaler("cuda", enabled=args.amp and device.type == "cuda")
    exe = depthc_binary(args.depthc) if (val_ds is not None and main) else None

    log = open(os.path.join(args.out, "log.jsonl"), "a") if main else None
    bar = None
    if main and not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=total_steps, initial=step, unit="step", dynamic_ncols=True, file=sys.stderr)
    model_path = os.path.join(args.out, "model.safetensors")
    example = None
    t0 = time.time()
    net.train()
    while step < total_steps:
        ds.set_epoch(epoch)
        order = epoch_order(len(ds), args.seed, epoch, rank, world)
        done = step - epoch * per_epoch  # steps of this epoch already taken (a resumed run)
        # its own generator: a loader's base seed would otherwise be drawn from the global one
        loader = torch.utils.data.DataLoader(ds, batch_size=batch, sampler=order[done * batch:per_epoch * batch],
                                             num_workers=args.workers, drop_last=True,
                                             generator=torch.Generator().manual_seed(args.seed))
        for item in loader:
            item = _to(item, device)
            if example is None:
                example = item
            ts = time.time()
            with torch.autocast(device.type, enabled=args.amp and device.type == "cuda"):
                outputs = recipe.forward(model, item)
                total, terms = recipe.loss(outputs, item)
            if not torch.isfinite(total):
                raise TrainError(f"step {step}: the loss is {float(total)}; terms "
                                 + ", ".join(f"{k}={float(v):.4g}" for k, v in terms.items()))
            opt.zero_grad(set_to_none=True)
            scaler.scale(total).backward()
            scaler.step(opt)
            scaler.update()
            terms.update(recipe.after_step(outputs, item))
            lr = opt.param_groups[0]["lr"]
            step += 1
            if step == (epoch + 1) * per_epoch:  # the schedule steps once per epoch
                epoch += 1
                sched.step()
            if main:
                rec = {"step": step, "epoch": epoch, "loss": float(total.detach()),
                       **{k: float(v.detach() if torch.is_tensor(v) else v) for k, v in terms.items()}, "lr": lr, "seconds": round(time.time() - ts, 4)}
                log.write(json.dumps(rec) + "\n")
                log.flush()
                if bar:
                    fps = batch * world * (step - bar.initial) / max(time.time() - t0, 1e-9)
                    bar.set_postfix(loss=f"{float(total):.4g}", lr=f"{lr:.3g}", fps=f"{fps:.2f}")
                    bar.update(1)
            last = step >= total_steps
            if main and (step % args.checkpoint_every == 0 or last):
                save_checkpoint(ck_path, net, opt, sched, recipe, step, epoch, vars(args))
            if val_ds is not None and main and ((args.val_every and step % args.val_every == 0) or last):
                export_model(recipe, net, model_path, example)
                rec = {"step": step, "validation": validate(recipe, net, val_ds, exe, model_path, args.val_frames)}
                log.write(json.dumps(rec) + "\n")
                log.flush()
            if last or step == epoch * per_epoch:
                break
    if main:
        if not os.path.exists(model_path) or val_ds is None:
            export_model(recipe, net, model_path, example)
        if bar:
            bar.close()
        log.close()
    if world > 1:
        dist.barrier()
        dist.destroy_process_group()
    return net


def main(argv=None):
    try:
        train(argv)
    except (TrainError, R.RecipeError) as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except Exception as e:  # a dataset's own error names its path
        from . import data

        if isinstance(e, getattr(data, "DatasetError", ())):
            print(f"error: {e}", file=sys.stderr)
            sys.exit(2)
        raise


if __name__ == "__main__":
    main()
