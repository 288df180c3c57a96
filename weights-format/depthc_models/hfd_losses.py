"""HFD-Teacher's training losses ("High-Frequency Depth Distillation from Depth Foundation Models
for Enhanced Depth Completion", 2025): L_gt against the (semi-)dense ground truth, L_distill on the
ALWT high-frequency maps of the student's multi-scale outputs and of the frozen Depth Anything V2
teacher, and a topological loss on persistence diagrams.

The paper's text is not in the search corpora this package was written from (searched: its title,
"HFD-Teacher", its reported figures); what follows is built from issue 11's description (ALWT with
bior3.3, 14×14 blocks, 2-pixel overlap, levels from σ² and G; multi-scale outputs; a topological
loss) and the usual forms of each term. Every choice the paper's text would have fixed is named
here as a choice.

    teacher = dav2.DepthAnythingV2("vits").eval()       # frozen, its checkpoint loaded
    student = hfd.HFDStudent("vits", max_depth=80.0).load_teacher(teacher.state_dict())
    depth = student(rgb, sparse_depth)                  # rgb 0-1, sparse depth metres
    with torch.no_grad():
        teacher_disparity = teacher(rgb)                # relative inverse depth
    loss, parts = total_loss(depth_pyramid(depth), gt, teacher_disparity, sparse_depth, max_depth=80.0)

**The high-frequency map** (`AlwtHighFrequency`) is built from the engine's own layers
(`ExtractBlocks`, `Dwt2`, `Idwt2`, `AlwtLevels`, `StitchBlocks` and the crop to P × P), node for node
the graph `depthc hf --levels adaptive` builds (src/cli/hf.rs), so the map a student is trained
against is the one the engine computes (weights-format/tests/test_hfd.py checks it against
`semantics.alwt` and its gradients with `torch.autograd.gradcheck`).

**Bringing the teacher to the student's scale.** Depth Anything V2 predicts relative inverse depth:
the true disparity 1/z up to an unknown scale and shift. `align_teacher` fits, per image, the scale s
and shift b that minimise Σ (s·t + b − 1/z_sparse)² over the pixels with a sparse measurement
(closed-form least squares, in disparity, where the teacher's error model is affine), clamps s·t + b
to [1/max_depth, 1/min_depth] and inverts it: a metric teacher depth. Why the sparse depth and not
the student's own prediction: the sparse points are metric, present at training and deployment, and
fixed; aligning to the student would let the target follow the student. The fit depends on the
teacher and the sparse depth only, so the target carries no gradient, and the loss is exactly
invariant to any affine change of the teacher's output (the fitted values do not change). An image
with fewer than 2 sparse points, or a teacher constant over them, has no fit: it is left out of
L_distill and the topological loss (taken out of the batch, as the ALWT thresholds are batch
means), not guessed.

**L_distill** = Σ_k w_k · mean |ALWT(student_k) − ALWT(teacher_k)| over the student's outputs k
(`depth_pyramid`: the prediction and its 2×, 4× area-averaged copies by default, weights 1, 1/2,
1/4), teacher_k the metric teacher area-resized to output k's size (from teacher_{k−1}, as the
pyramid is made). Norm L1: the maps are sparse
(edges) and the teacher is wrong at some of them, L1 keeps those from dominating. The ALWT levels
of each block are the teacher's, applied to both maps (`shared_levels=True`): the level is a
piecewise-constant function of the map (no gradient), and with the student's own levels a block
crossing a threshold would switch the target it is compared against. With shared levels the
student's map is linear in its input and the loss convex in it. `shared_levels=False` compares the
two maps each at its own levels (the literal reading).

**L_gt** = masked L1 + L2 (the mean absolute and the mean squared error over pixels with ground
truth > 0), the combination of recent depth-completion training (the L2 term for RMSE, the L1 for
MAE); on the full-resolution output only.

**Topological loss** (`topological_loss`): the persistence diagrams (H0 and H1) of the sublevel-set
filtration of the student's depth and of the aligned teacher depth, each area-resized so its longer
side is at most `max_side` (64) pixels, computed with gudhi's cubical complexes
(`gudhi.CubicalComplex`, top-dimensional cells = pixels) — gudhi 3.13.0 installs from PyPI as a
wheel (numpy its only dependency) and works beside torch 2.15 CPU. H0 of a depth map's sublevel sets
are its basins (objects nearer than their surroundings), H1 its ridges enclosing them. The diagram's
points are gathered from the depth tensors at the birth and death pixels gudhi reports
(`cofaces_of_persistence_pairs`), so they carry gradients (the usual differentiable-persistence
construction); essential classes (infinite death) are left out. The `top_k` (64) most persistent
points per diagram are kept (noise makes thousands of near-diagonal points, and the matching is
cubic). Student and teacher diagrams are matched by the 2-Wasserstein optimal partial matching
(points may go to the diagonal; scipy's `linear_sum_assignment` on the usual augmented cost matrix);
the loss is the matched squared distance W₂², summed over H0 and H1, averaged over the images: zero
when the diagrams agree (scipy comes with scikit-image, which .ci/setup installs). torch-topological
0.1.9 resolves from PyPI too (`pip install --dry-run`; not installed or tried), but would pull
matplotlib, scikit-learn, POT and giotto-ph for what these 60 lines do.

**Total** = L_gt + 1.0 · L_distill + 0.1 · L_topo (`WEIGHTS`): the paper's weights are not known here;
these are this package's choice (L_distill in metres like L_gt's L1 term; the topological term,
in m², smaller).
"""


import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from depthc_torch import AlwtLevels, Dwt2, ExtractBlocks, Idwt2, StitchBlocks  # noqa: E402

WEIGHTS = {"gt": 1.0, "distill": 1.0, "topo": 0.1}


# --- the ALWT high-frequency map, from the engine's layers ---------------------------------------------

class _BlockHighFrequency(nn.Module):
    """The high-frequency map of patches [B, C, P, P] at a fixed level: ``levels`` × Dwt2, Idwt2
    back without the deepest approximation, cropped to P × P (src/cli/hf.rs ``push_hf``)."""

    def __init__(self, levels, wavelet, mode, patch):
        super().__init__()
        self.patch = int(patch)  # a constant: the crop's bounds must not be computed from shapes
        self.dwt = nn.ModuleList(Dwt2(wavelet, mode) for _ in range(levels))
        self.idwt = nn.ModuleList(Idwt2(wavelet, mode) for _ in range(levels))

    def forward(self, x):
        details, approx = [], x
        for dwt in self.dwt:
            approx, ch, cv, cd = dwt(approx)
            details.append((ch, cv, cd))
        rec = None
        for idwt, (ch, cv, cd) in zip(reversed(self.idwt), reversed(details)):
            rec = idwt(ch, cv, cd) if rec is None else idwt(ch, cv, cd, rec)
        return rec[:, :, : self.patch][:, :, :, : self.patch]


class AlwtHighFrequency(nn.Module):
    """The ALWT high-frequency map of x [N, C, H, W] (SPEC.md "Wavelets", HFD-Teacher §3.2), one
    engine node per layer; ``forward(x)`` exports to the graph `depthc hf --levels adaptive` runs.
    ``hf_and_levels(x, levels)`` takes the per-block levels from elsewhere (the teacher's)."""

    def __init__(self, wavelet="bior3.3", mode="symmetric", block=14, overlap=2):
        super().__init__()
        self.blocks = ExtractBlocks(block, overlap)
        self.per_level = nn.ModuleList(_BlockHighFrequency(lv, wavelet, mode, block + 2 * overlap)
                                       for lv in (1, 2, 3))
        self.levels = AlwtLevels()
        self.stitch = StitchBlocks(block, overlap)

    def hf_and_levels(self, x, levels=None):
        patches = self.blocks(x)
        if levels is None:
            levels = self.levels(patches)
        elif levels.shape != (patches.shape[0], 1, 1, 1):
            raise ValueError(f"levels {tuple(levels.shape)} do not fit the {patches.shape[0]} blocks of a "
                             f"{tuple(x.shape)} map")
        hf1, hf2, hf3 = (f(patches) for f in self.per_level)
        return self.stitch(hf1, hf2, hf3, levels, x), levels

    def forward(self, x):
        return self.hf_and_levels(x)[0]


# --- the teacher at the student's scale ----------------------------------------------------------------

def align_teacher(teacher_disparity, sparse_depth, min_depth=0.1, max_depth=80.0):
    """The teacher's relative inverse depth [N, 1, h, w] as metric depth [N, 1, H, W] (the sparse
    depth's size; the teacher is resized bilinearly first when its size differs): per image the
    least-squares scale and shift onto 1/sparse_depth over the sparse points, clamped to
    [1/max_depth, 1/min_depth], inverted. Returns (depth, fitted) with fitted [N] bool: False where
    the image has no fit (fewer than 2 points, or the teacher constant over them), whose depth is
    then 0. No gradient flows through (the target is fixed)."""
    if teacher_disparity.dim() != 4 or teacher_disparity.shape[1] != 1:
        raise ValueError(f"teacher disparity must be [N, 1, h, w], got {tuple(teacher_disparity.shape)}")
    if sparse_depth.dim() != 4 or sparse_depth.shape[1] != 1 or sparse_depth.shape[0] != teacher_disparity.shape[0]:
        raise ValueError(f"sparse depth must be [N, 1, H, W] with the teacher's N, got {tuple(sparse_depth.shape)}")
    if not 0 < min_depth < max_depth:
        raise ValueError(f"need 0 < min_depth < max_depth, got {min_depth}, {max_depth}")
    with torch.no_grad():
        t = teacher_disparity.to(sparse_depth.dtype)
        if t.shape[2:] != sparse_depth.shape[2:]:
            t = F.interpolate(t, size=sparse_depth.shape[2:], mode="bilinear", align_corners=True)
        valid = (sparse_depth > 0).to(t.dtype)
        target = torch.where(sparse_depth > 0, 1.0 / sparse_depth.clamp_min(1e-12), torch.zeros_like(t))
        n = valid.sum((1, 2, 3))
        safe_n = n.clamp_min(1.0)
        mt = (valid * t).sum((1, 2, 3)) / safe_n
        my = (valid * target).sum((1, 2, 3)) / safe_n
        dt = (t - mt.view(-1, 1, 1, 1)) * valid
        var = (dt * dt).sum((1, 2, 3))
        cov = (dt * (target - my.view(-1, 1, 1, 1))).sum((1, 2, 3))
        # a teacher constant over the points (relative to its own spread) has no scale to fit
        spread = (t.flatten(1).amax(1) - t.flatten(1).amin(1)).clamp_min(1e-30)
        fitted = (n >= 2) & (var > 1e-12 * n * spread * spread)
        scale = torch.where(fitted, cov / var.clamp_min(1e-300), torch.zeros_like(var))
        shift = my - scale * mt
        disparity = scale.view(-1, 1, 1, 1) * t + shift.view(-1, 1, 1, 1)
        depth = 1.0 / disparity.clamp(1.0 / max_depth, 1.0 / min_depth)
        depth = depth * fitted.view(-1, 1, 1, 1).to(depth.dtype)
    return depth, fitted


def depth_pyramid(depth, scales=3):
    """The prediction and its 2×, 4×, … area-averaged copies (`scales` maps, finest first): the
    multi-scale outputs L_distill compares when a student has one output."""
    out = [depth]
    for _ in range(scales - 1):
        d = out[-1]
        out.append(F.interpolate(d, size=(max(d.shape[2] // 2, 1), max(d.shape[3] // 2, 1)), mode="area"))
    return out


# --- the losses ----------------------------------------------------------------------------------------

def distill_loss(student_depths, teacher_depth, fitted=None, weights=None, shared_levels=True, alwt=None):
    """L_distill (module docstring): the student's outputs (a list, finest first, any sizes) against
    the metric teacher depth [N, 1, H, W] (``align_teacher``); ``fitted`` [N] bool leaves images out.
    Returns the loss and the per-scale terms."""
    if isinstance(student_depths, torch.Tensor):
        student_depths = [student_depths]
    alwt = alwt or AlwtHighFrequency()
    weights = weights if weights is not None else [0.5 ** k for k in range(len(student_depths))]
    if len(weights) != len(student_depths):
        raise ValueError(f"{len(weights)} weights for {len(student_depths)} student outputs")
    n = teacher_depth.shape[0]
    for s in student_depths:
        if s.shape[0] != n or s.shape[1] != 1:
            raise ValueError(f"student output {tuple(s.shape)} does not match the teacher's {tuple(teacher_depth.shape)}")
    if fitted is not None:
        # out of the batch, not only weighted 0: the ALWT thresholds are means over the batch's
        # blocks, and an empty teacher's would lower them for the other images
        keep = torch.as_tensor(fitted, dtype=torch.bool).nonzero().flatten()
        if keep.numel() == 0:
            zero = sum(s.sum() * 0 for s in student_depths)
            return zero, [zero for _ in student_depths]
        student_depths = [s[keep] for s in student_depths]
        teacher_depth = teacher_depth[keep]
    total, terms, t = 0.0, [], teacher_depth
    for w, s in zip(weights, student_depths):
        # from the previous (finer) target, as depth_pyramid makes the student's: the two agree
        # exactly when the student is the teacher
        t = t if s.shape[2:] == t.shape[2:] else F.interpolate(t, size=s.shape[2:], mode="area")
        t = t.to(s.dtype)
        hf_t, levels = alwt.hf_and_levels(t)
        hf_s, _ = alwt.hf_and_levels(s, levels if shared_levels else None)
        term = (hf_s - hf_t).abs().mean()
        terms.append(term)
        total = total + w * term
    return total, terms


def gt_loss(pred, gt):
    """L_gt: mean absolute + mean squared error over the pixels with gt > 0 (0 without any)."""
    if pred.shape != gt.shape:
        raise ValueError(f"prediction {tuple(pred.shape)} and ground truth {tuple(gt.shape)} differ in shape")
    valid = (gt > 0).to(pred.dtype)
    count = valid.sum().clamp_min(1.0)
    err = (pred - gt) * valid
    return err.abs().sum() / count + (err * err).sum() / count


# --- topological loss ----------------------------------------------------------------------------------

def persistence_pairs(image):
    """The finite persistence pairs of the sublevel-set filtration of a 2-D numpy map (gudhi cubical
    complex, pixels as top cells): {0: [k, 2], 1: [k, 2]} flat pixel indices (birth, death) into the
    map in C order."""
    import gudhi  # the one user of gudhi; module docstring says why this package

    image = np.asarray(image, dtype=np.float64)
    h, w = image.shape
    cc = gudhi.CubicalComplex(top_dimensional_cells=image)
    cc.compute_persistence()
    regular = cc.cofaces_of_persistence_pairs()[0]
    out = {}
    for dim in (0, 1):
        pairs = regular[dim] if dim < len(regular) else np.zeros((0, 2), dtype=np.int64)
        f = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        out[dim] = (f % h) * w + f // h  # gudhi's cell indices run along the first axis fastest
    return out


def diagram(x2d, pairs, top_k=None):
    """The diagram points (birth, death) [k, 2] gathered from the tensor x2d at ``pairs``' pixels (so
    they carry x2d's gradient), the ``top_k`` most persistent kept."""
    flat = x2d.reshape(-1)
    pts = torch.stack([flat[torch.as_tensor(pairs[:, 0])], flat[torch.as_tensor(pairs[:, 1])]], 1)
    if top_k is not None and pts.shape[0] > top_k:
        keep = torch.argsort((pts[:, 1] - pts[:, 0]).detach(), descending=True, stable=True)[:top_k]
        pts = pts[keep]
    return pts


def wasserstein2_squared(a, b):
    """W₂² between diagrams a [n, 2] and b [m, 2]: the optimal partial matching (a point may go to
    the diagonal at cost (d − b)²/2) found by scipy's linear_sum_assignment, its cost computed from
    the tensors (differentiable in both)."""
    from scipy.optimize import linear_sum_assignment

    n, m = a.shape[0], b.shape[0]
    if n + m == 0:
        return a.sum() * 0 + b.sum() * 0
    diag_a = (a[:, 1] - a[:, 0]) ** 2 / 2
    diag_b = (b[:, 1] - b[:, 0]) ** 2 / 2
    pair = ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1)
    cost = a.new_zeros(n + m, m + n)
    # rows: a's points, then b's diagonal projections; columns: b's points, then a's projections
    cost[:n, :m] = pair
    cost[:n, m:] = diag_a[:, None].expand(n, n) + torch.where(
        torch.eye(n, dtype=torch.bool), torch.zeros(n, n, dtype=a.dtype), torch.full((n, n), float("inf"), dtype=a.dtype))
    cost[n:, :m] = diag_b[None, :].expand(m, m) + torch.where(
        torch.eye(m, dtype=torch.bool), torch.zeros(m, m, dtype=a.dtype), torch.full((m, m), float("inf"), dtype=a.dtype))
    rows, cols = linear_sum_assignment(cost.detach().cpu().numpy())
    return cost[torch.as_tensor(rows), torch.as_tensor(cols)].sum()


def _topo_size(h, w, max_side):
    f = max(h, w) / max_side
    return (h, w) if f <= 1 else (max(int(round(h / f)), 1), max(int(round(w / f)), 1))


def topological_loss(student_depth, teacher_depth, fitted=None, max_side=64, top_k=64, dims=(0, 1)):
    """The topological loss (module docstring): Σ over H0, H1 of W₂² between the sublevel-set
    persistence diagrams of the student's and the teacher's depth, both area-resized to a longer
    side of at most ``max_side``; the mean over the (fitted) images."""
    size = _topo_size(*student_depth.shape[2:], max_side)
    s = F.interpolate(student_depth, size=size, mode="area") if size != tuple(student_depth.shape[2:]) else student_depth
    t = F.interpolate(teacher_depth.to(s.dtype), size=size, mode="area") \
        if size != tuple(teacher_depth.shape[2:]) else teacher_depth.to(s.dtype)
    n = s.shape[0]
    use = [True] * n if fitted is None else [bool(v) for v in fitted]
    total, count = s.sum() * 0, 0
    for i in range(n):
        if not use[i]:
            continue
        si, ti = s[i, 0], t[i, 0].detach()
        ps, pt = persistence_pairs(si.detach().cpu().numpy()), persistence_pairs(ti.cpu().numpy())
        for dim in dims:
            total = total + wasserstein2_squared(diagram(si, ps[dim], top_k), diagram(ti, pt[dim], top_k))
        count += 1
    return total / max(count, 1)


def total_loss(student_depths, gt, teacher_disparity, sparse_depth, min_depth=0.1, max_depth=80.0,
               weights=None, topo=True):
    """L = w_gt·L_gt + w_distill·L_distill + w_topo·L_topo (``WEIGHTS``). ``student_depths``: the
    student's outputs, finest (full resolution) first; the teacher's relative inverse depth and the
    sparse depth give the metric target (``align_teacher``). Returns (loss, parts)."""
    if isinstance(student_depths, torch.Tensor):
        student_depths = [student_depths]
    weights = {**WEIGHTS, **(weights or {})}
    teacher_depth, fitted = align_teacher(teacher_disparity, sparse_depth, min_depth, max_depth)
    parts = {"gt": gt_loss(student_depths[0], gt),
             "distill": distill_loss(student_depths, teacher_depth, fitted)[0]}
    if topo:
        parts["topo"] = topological_loss(student_depths[0], teacher_depth, fitted)
    loss = sum(weights[k] * v for k, v in parts.items())
    return loss, parts
