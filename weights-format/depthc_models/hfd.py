"""The HFD-Teacher student ("High-Frequency Depth Distillation from Depth Foundation Models for
Enhanced Depth Completion", 2025): Depth Anything V2's DINOv2 encoder and DPT head
(``reference/dav2.py``) fed RGB and sparse depth, predicting metric depth. Its losses are in
``reference/hfd_losses.py``; ``weights-format/tools/hfd.py`` writes model files and fixtures.

    net = HFDStudent("vits", max_depth=80.0)            # or "vitb", "vitl"
    net.load_teacher(dav2_state)                        # the pretrained RGB weights, optional
    depth = net(rgb, sparse_depth)                      # [N, 1, H, W] metres

**How the sparse depth enters: a second patch-embedding stem.** ``sparse_embed.proj`` is a
``Conv2d(1, C, 14, stride=14)`` on ``sparse_depth / max_depth`` (0 where there is no measurement,
else in (0, 1], the scale of the normalised RGB the RGB stem sees); its tokens are added to the RGB
patch tokens before the class token is prepended and the position embeddings added. It is
zero-initialised (weight and bias), so an untrained student is exactly the RGB network it was
initialised from (a pretrained Depth Anything V2 loads unchanged, ``load_teacher``), and training
moves away from it only as far as the sparse depth helps; the cost is one convolution over a
one-channel map. The alternative, one 4-channel patch convolution on RGB + depth (early
concatenation), changes the shape of ``pretrained.patch_embed.proj.weight`` — the pretrained stem no
longer loads, and its 4th input channel starts from nothing while the first three no longer see
the inputs the pretrained blocks expect. A sparse depth of 0 means "no measurement" (SPEC.md's
contract), and the linear stem cannot tell a patch with one point from one with several: the
points' sum reaches the tokens, their count does not (a validity channel would need a comparison
op in the graph for little gain at a 14-pixel patch).

**Output: metric depth** = ``max_depth · sigmoid(head)``, as Depth Anything V2's metric models do
(their ``output_conv2`` ends in a sigmoid where the relative model's ends in a ReLU, and the
prediction is multiplied by ``max_depth``: 80 m for outdoor / KITTI, 20 m for indoor in their
release, 10 m for NYU Depth v2 here would do too). The head's layers and keys are the relative
model's: ``output_conv2.3`` is a parameter-free Sigmoid in place of the ReLU, and the final ReLU
of ``DepthAnythingV2.forward`` is gone (the sigmoid is positive).

``state_dict()`` keys: exactly Depth Anything V2's (``pretrained.*``, ``depth_head.*``, shapes of
the vits / vitb / vitl checkpoint) plus ``sparse_embed.proj.weight`` [C, 1, 14, 14] and
``sparse_embed.proj.bias`` [C]. Inputs: ``rgb`` 0–1 [N, 3, H, W] and ``sparse_depth`` metres
[N, 1, H, W], H and W multiples of 14 (the resize to multiples of 14 is the input layer's, as for
Depth Anything V2); output ``depth`` [N, 1, H, W] metres, in (0, max_depth).
"""


import torch
import torch.nn as nn

from depthc_models import dav2  # noqa: E402
from depthc_models.dav2 import PATCH, PatchEmbed  # noqa: E402

ENCODERS = dav2.ENCODERS
SPARSE_KEYS = ("sparse_embed.proj.weight", "sparse_embed.proj.bias")


class HFDStudent(nn.Module):
    """``forward(rgb, sparse_depth) -> depth``: rgb 0–1 [N, 3, H, W], sparse depth metres (0 =
    none) [N, 1, H, W], H and W multiples of 14 → metric depth [N, 1, H, W] (module docstring)."""

    def __init__(self, encoder="vits", max_depth=80.0, features=None, out_channels=None):
        super().__init__()
        if encoder not in dav2.VIT:
            raise ValueError(f"encoder {encoder!r}: one of {', '.join(ENCODERS)}")
        if not max_depth > 0:
            raise ValueError(f"max_depth must be positive, got {max_depth}")
        dim, depth, heads = dav2.VIT[encoder]
        f, oc = dav2.HEAD[encoder]
        self.encoder, self.max_depth = encoder, float(max_depth)
        self.layers = dav2.INTERMEDIATE_LAYERS[encoder]
        self.pretrained = dav2.DinoVisionTransformer(dim, depth, heads)
        self.depth_head = dav2.DPTHead(dim, features or f, tuple(out_channels or oc))
        self.depth_head.scratch.output_conv2[3] = nn.Sigmoid()  # the metric models' last activation
        self.sparse_embed = PatchEmbed(1, dim, PATCH)
        nn.init.zeros_(self.sparse_embed.proj.weight)
        nn.init.zeros_(self.sparse_embed.proj.bias)
        self.register_buffer("mean", torch.tensor(dav2.IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(dav2.IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def _apply(self, fn, *args, **kwargs):
        # as DepthAnythingV2: the ImageNet constants rewritten in the buffers' new dtype, so a
        # float64 module normalises with float64 constants
        out = super()._apply(fn, *args, **kwargs)
        with torch.no_grad():
            for name, values in (("mean", dav2.IMAGENET_MEAN), ("std", dav2.IMAGENET_STD)):
                buf = getattr(self, name)
                buf.copy_(torch.tensor(values, dtype=torch.float64).view(1, 3, 1, 1).to(buf.dtype))
        return out

    def load_teacher(self, state):
        """Loads a Depth Anything V2 state dict (every key of the same encoder's checkpoint, the
        relative or a metric one) into the encoder and head; the sparse stem stays as it is (zero
        when new). Refuses, naming them, keys that are missing or not the architecture's."""
        own = {k: v for k, v in self.state_dict().items() if k not in SPARSE_KEYS}
        missing, unknown = sorted(set(own) - set(state)), sorted(set(state) - set(own))
        if missing or unknown:
            raise ValueError(f"not a Depth Anything V2 {self.encoder} state dict: {len(missing)} keys missing "
                             f"(e.g. {missing[:3]}), {len(unknown)} unknown (e.g. {unknown[:3]})")
        bad = [f"{k} {list(state[k].shape)} (want {list(v.shape)})" for k, v in own.items()
               if tuple(state[k].shape) != tuple(v.shape)]
        if bad:
            raise ValueError(f"Depth Anything V2 {self.encoder}: wrong shapes: {'; '.join(bad[:3])}")
        self.load_state_dict({**state, **{k: self.state_dict()[k] for k in SPARSE_KEYS}}, strict=True)
        return self

    def forward(self, rgb, sparse_depth):
        x = (rgb - self.mean) / self.std
        patches, grid = self.pretrained.patch_embed(x)
        sparse_tokens, _ = self.sparse_embed(sparse_depth / self.max_depth)
        tokens = self.pretrained.add_class_and_position(patches + sparse_tokens, x)
        features = self.pretrained.run_blocks(tokens, self.layers)
        return self.depth_head(features, grid, x) * self.max_depth
