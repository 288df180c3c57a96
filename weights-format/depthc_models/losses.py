"""The training losses of PNCNN's setup, which EIR-Net trains with (issue 9): the L1 and L2 depth
losses over the pixels that have ground truth (``target > 0``; KITTI's semi-dense ground truth is 0
where there is none). NCNN-conf's official checkpoints are named after them (``ncnn_conf_l1_*``,
``ncnn_conf_l2_*``).

    from depthc_models.losses import depth_loss
    loss = depth_loss(net(sparse_depth)["depth"], gt, "l1")
"""

import torch


def _valid(target):
    return target > 0


def masked_mean(x, weight):
    """Σ x·weight / Σ weight (0 where the weights are all 0). Under ``torch.distributed`` the
    denominator is the weight of the *global* batch divided by the number of processes: DDP averages
    the processes' gradients, so the sum of the per-process terms is then exactly the gradient of one
    process with the whole batch (a per-process denominator would weight a process's pixels by how
    few it happened to have)."""
    den = weight.expand_as(x).sum()
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        world = torch.distributed.get_world_size()
        if world > 1:
            den = den.detach().clone()
            torch.distributed.all_reduce(den)
            return (x * weight).sum() / (den.clamp_min(1.0) / world)
    return (x * weight).sum() / den.clamp_min(1.0)


def masked_l1(pred, target):
    """Mean |pred − target| over the pixels with ground truth (0 when there are none)."""
    return masked_mean((pred - target).abs(), _valid(target).to(pred.dtype))


def masked_l2(pred, target):
    """Mean (pred − target)² over the pixels with ground truth (0 when there are none)."""
    return masked_mean((pred - target) ** 2, _valid(target).to(pred.dtype))


LOSSES = {"l1": masked_l1, "l2": masked_l2}


def depth_loss(pred, target, kind="l1"):
    """``kind`` "l1" or "l2"."""
    try:
        return LOSSES[kind](pred, target)
    except KeyError:
        raise ValueError(f"loss must be one of {sorted(LOSSES)}, got {kind!r}") from None


# --- NNNet (IEEE Access 2022), paper eq. 2 and 3 -------------------------------------------------

NNNET_LAMBDA_DEPTH = 0.8
NNNET_LAMBDA_NORMAL = 0.2


def _normal_target(gt):
    """The new normal map of the ground truth (the target of branch 1) and its valid pixels."""
    from depthc_torch import NewNormalMap

    return NewNormalMap()(gt), _valid(gt)


def normal_loss(pred_normals, gt_depth):
    """Mean squared error of a predicted new normal map against the ground truth's, over all three
    channels of the pixels with ground truth (0 when there are none)."""
    target, m = _normal_target(gt_depth)
    return masked_mean((pred_normals - target) ** 2, m.to(pred_normals.dtype))


def nnnet_stage1_loss(pred_normals, gt_depth):
    """Paper eq. 2: branch 1 trained alone with the L2 loss of its new normal map."""
    return normal_loss(pred_normals, gt_depth)


def nnnet_stage2_loss(outputs, gt_depth, lambda_depth=NNNET_LAMBDA_DEPTH, lambda_normal=NNNET_LAMBDA_NORMAL):
    """Paper eq. 3: the whole network, λ1·L2(depth) + λ2·L2(new normal map), λ1 = 0.8, λ2 = 0.2;
    ``outputs`` is NNNet's dict (``depth``, ``normals``)."""
    return (lambda_depth * masked_l2(outputs["depth"], gt_depth)
            + lambda_normal * normal_loss(outputs["normals"], gt_depth))
