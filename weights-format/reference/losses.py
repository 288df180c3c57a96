"""The training losses of PNCNN's setup, which EIR-Net trains with (issue 9): the L1 and L2 depth
losses over the pixels that have ground truth (``target > 0``; KITTI's semi-dense ground truth is 0
where there is none). NCNN-conf's official checkpoints are named after them (``ncnn_conf_l1_*``,
``ncnn_conf_l2_*``).

    from reference.losses import depth_loss
    loss = depth_loss(net(sparse_depth)["depth"], gt, "l1")
"""

import torch


def _valid(target):
    return target > 0


def masked_l1(pred, target):
    """Mean |pred − target| over the pixels with ground truth (0 when there are none)."""
    m = _valid(target)
    if not bool(m.any()):
        return pred.sum() * 0.0
    return (pred - target).abs()[m].mean()


def masked_l2(pred, target):
    """Mean (pred − target)² over the pixels with ground truth (0 when there are none)."""
    m = _valid(target)
    if not bool(m.any()):
        return pred.sum() * 0.0
    return ((pred - target) ** 2)[m].mean()


LOSSES = {"l1": masked_l1, "l2": masked_l2}


def depth_loss(pred, target, kind="l1"):
    """``kind`` "l1" or "l2"."""
    try:
        return LOSSES[kind](pred, target)
    except KeyError:
        raise ValueError(f"loss must be one of {sorted(LOSSES)}, got {kind!r}") from None
