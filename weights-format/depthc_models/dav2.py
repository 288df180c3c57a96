"""Depth Anything V2 (Yang et al., 2024): a DINOv2 ViT encoder and a DPT head, written with the
depthc layers so that ``depthc_torch.export`` lowers it generically (one engine node per layer).

``state_dict()`` keys and shapes are exactly those of the public checkpoints
``depth_anything_v2_{vits,vitb,vitl}.pth`` (a plain state dict): ``reference/dav2_keys.json`` is
the fact table, taken by running the authors' module (``dav2_authors_fixture.py --keys``), and
``tests/test_dav2.py`` holds the two equal. Keys the authors' forward never reads are present
all the same (``pretrained.mask_token``, ``depth_head.scratch.refinenet4.resConfUnit1.*``), so a
checkpoint loads with ``strict=True`` and nothing is renamed.

Differences of interface from the authors' ``DepthAnythingV2.forward`` (the arithmetic is theirs):

* the input is ``rgb`` in 0-1, [N, 3, H, W], H and W multiples of 14; the ImageNet normalisation
  (their ``image2tensor``'s ``NormalizeImage``) happens inside ``forward`` (mean / std are
  non-persistent buffers: no extra keys). The resize of an image to multiples of 14 (their
  ``Resize(518, keep_aspect_ratio, lower_bound, ensure_multiple_of=14)``, bicubic) is not part of
  the network: depthc's input layer does it.
* the output is relative inverse depth [N, 1, H, W] (their ``depth.squeeze(1)`` drops the channel;
  depthc keeps it, as every other depth output).
* the final up-sampling of the head to (14·h, 14·w) reads its size from the input image (equal
  for H, W multiples of 14), so that it stays symbolic in the exported graph.
* ``use_clstoken=True`` (readout projections; no public checkpoint uses it) and the ViT-G
  configuration (SwiGLU MLP) are not implemented; ``use_bn`` neither (the public models are
  ``use_bn=False``).

Facts from the authors' code (github.com/DepthAnything/Depth-Anything-V2 at a561b84, read and run,
nothing copied): DINOv2 with patch 14, 518x518 training size (37x37 = 1369 position embeddings +
one class row), LayerNorm eps 1e-6, LayerScale after attention and MLP (``ls1``, ``ls2``), GELU
MLP of ratio 4, qkv bias, position embeddings interpolated bicubically with DINOv2's 0.1 offset
(``PosEmbedInterpolate``); intermediate blocks 2, 5, 8, 11 (ViT-S/B) and 4, 11, 17, 23 (ViT-L),
each normed by the final ``norm`` and stripped of the class token; DPT head: 1x1 projections,
reassembly by transposed convolutions k4/s4 and k2/s2, identity, 3x3/s2 convolution, 3x3 bias-free
``layerN_rn``; fusion from the coarsest level: ``refinenet4(l4)`` up-sampled to l3's size,
``refinenet3(p4, l3)`` to l2's, ``refinenet2(p3, l2)`` to l1's, ``refinenet1(p2, l1)`` by 2; a
fusion block adds ``resConfUnit1(skip)`` to its input, applies ``resConfUnit2``, up-samples
(bilinear, align_corners=True), then ``out_conv`` (1x1); a residual unit is x + conv2(relu(conv1(
relu(x)))); head: ``output_conv1`` (3x3, features/2), bilinear (align_corners=True) to (14h, 14w),
``output_conv2`` = 3x3 to 32, ReLU, 1x1 to 1, ReLU; then one more ReLU.
"""

import torch
import torch.nn as nn
import torch.nn.functional as F

from depthc_torch import MapToTokens, PosEmbedInterpolate, PrependToken, TokenAttention, TokensToMap

PATCH = 14
PRETRAIN_GRID = 37  # 518 / 14: the checkpoints' position-embedding grid
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

# encoder -> DINOv2 (embed_dim, depth, heads), the intermediate blocks the head reads, and the
# head's (features, out_channels) of the authors' run.py model_configs
VIT = {"vits": (384, 12, 6), "vitb": (768, 12, 12), "vitl": (1024, 24, 16)}
INTERMEDIATE_LAYERS = {"vits": (2, 5, 8, 11), "vitb": (2, 5, 8, 11), "vitl": (4, 11, 17, 23)}
HEAD = {"vits": (64, (48, 96, 192, 384)), "vitb": (128, (96, 192, 384, 768)),
        "vitl": (256, (256, 512, 1024, 1024))}
ENCODERS = tuple(VIT)


# --- DINOv2 ------------------------------------------------------------------------------------------

class PatchEmbed(nn.Module):
    """``proj``: a patch x patch convolution of stride patch; ``forward(x) -> (tokens [N, h·w, C],
    grid [N, C, h, w])`` (the grid is kept: the head reassembles its maps at its size)."""

    def __init__(self, in_chans, embed_dim, patch=PATCH):
        super().__init__()
        self.proj = nn.Conv2d(in_chans, embed_dim, kernel_size=patch, stride=patch)
        self.to_tokens = MapToTokens()

    def forward(self, x):
        grid = self.proj(x)
        return self.to_tokens(grid), grid


class Attention(nn.Module):
    def __init__(self, dim, heads):
        super().__init__()
        self.qkv = nn.Linear(dim, 3 * dim, bias=True)
        self.core = TokenAttention(heads)
        self.proj = nn.Linear(dim, dim, bias=True)

    def forward(self, x):
        return self.proj(self.core(self.qkv(x)))


class LayerScale(nn.Module):
    def __init__(self, dim, init=1.0):
        super().__init__()
        self.gamma = nn.Parameter(torch.full((dim,), float(init)))

    def forward(self, x):
        return x * self.gamma


class Mlp(nn.Module):
    def __init__(self, dim, hidden):
        super().__init__()
        self.fc1 = nn.Linear(dim, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, dim)

    def forward(self, x):
        return self.fc2(self.act(self.fc1(x)))


class Block(nn.Module):
    """Pre-norm transformer block with LayerScale: x + ls1(attn(norm1(x))), then + ls2(mlp(norm2(x)))."""

    def __init__(self, dim, heads, mlp_ratio=4, eps=1e-6):
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=eps)
        self.attn = Attention(dim, heads)
        self.ls1 = LayerScale(dim)
        self.norm2 = nn.LayerNorm(dim, eps=eps)
        self.mlp = Mlp(dim, int(dim * mlp_ratio))
        self.ls2 = LayerScale(dim)

    def forward(self, x):
        x = x + self.ls1(self.attn(self.norm1(x)))
        return x + self.ls2(self.mlp(self.norm2(x)))


class DinoVisionTransformer(nn.Module):
    """DINOv2 as Depth Anything V2 builds it (patch 14, 518x518 position grid, no register tokens).

    ``get_intermediate_layers(x, layers) -> (features, grid)``: for each block index in ``layers``,
    that block's output normed by ``norm`` with the class token dropped ([N, h·w, C]); ``grid`` is
    the patch embedding's [N, C, h, w] map (its h, w is what ``TokensToMap`` reads). ``x`` is the
    normalised image, H and W multiples of 14."""

    def __init__(self, embed_dim=384, depth=12, heads=6, mlp_ratio=4, in_chans=3, patch=PATCH,
                 grid=PRETRAIN_GRID, eps=1e-6):
        super().__init__()
        self.embed_dim, self.depth, self.heads, self.patch = embed_dim, depth, heads, patch
        self.cls_token = nn.Parameter(torch.zeros(1, 1, embed_dim))
        self.pos_embed = nn.Parameter(torch.zeros(1, grid * grid + 1, embed_dim))
        self.mask_token = nn.Parameter(torch.zeros(1, embed_dim))  # training only; in the checkpoints
        self.patch_embed = PatchEmbed(in_chans, embed_dim, patch)
        self.prepend_cls = PrependToken()
        self.interpolate_pos = PosEmbedInterpolate(patch=patch, offset=0.1)
        self.blocks = nn.ModuleList(Block(embed_dim, heads, mlp_ratio, eps) for _ in range(depth))
        self.norm = nn.LayerNorm(embed_dim, eps=eps)

    def prepare_tokens(self, x):
        """(tokens [N, 1 + h·w, C] with the class token first and the position embeddings added,
        grid [N, C, h, w])."""
        patches, grid = self.patch_embed(x)
        return self.add_class_and_position(patches, x), grid

    def add_class_and_position(self, patches, like):
        """[N, h·w, C] patch tokens → [N, 1 + h·w, C]: the class token prepended, the position
        embeddings interpolated to ``like``'s [N, *, 14h, 14w] grid added (for a caller that adds
        its own per-patch embeddings to ``patch_embed``'s first)."""
        return self.prepend_cls(patches, self.cls_token) + self.interpolate_pos(self.pos_embed, like)

    def run_blocks(self, tokens, layers):
        out = []
        for i, blk in enumerate(self.blocks):
            tokens = blk(tokens)
            if i in layers:
                out.append(self.norm(tokens)[:, 1:])
        if len(out) != len(layers):
            raise ValueError(f"blocks {list(layers)} requested of {len(self.blocks)}")
        return out

    def get_intermediate_layers(self, x, layers):
        tokens, grid = self.prepare_tokens(x)
        return self.run_blocks(tokens, layers), grid


# --- DPT head ----------------------------------------------------------------------------------------

class ResidualConvUnit(nn.Module):
    def __init__(self, features):
        super().__init__()
        self.conv1 = nn.Conv2d(features, features, 3, padding=1)
        self.conv2 = nn.Conv2d(features, features, 3, padding=1)

    def forward(self, x):
        return self.conv2(F.relu(self.conv1(F.relu(x)))) + x


class FeatureFusionBlock(nn.Module):
    """``forward(x, skip=None, like=None)``: x (+ resConfUnit1(skip)), resConfUnit2, bilinear
    (align_corners=True) to ``like``'s H, W (or x2), out_conv."""

    def __init__(self, features):
        super().__init__()
        self.out_conv = nn.Conv2d(features, features, 1)
        self.resConfUnit1 = ResidualConvUnit(features)
        self.resConfUnit2 = ResidualConvUnit(features)

    def forward(self, x, skip=None, like=None):
        if skip is not None:
            x = x + self.resConfUnit1(skip)
        x = self.resConfUnit2(x)
        if like is None:
            x = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=True)
        else:
            x = F.interpolate(x, size=like.shape[2:], mode="bilinear", align_corners=True)
        return self.out_conv(x)


class Scratch(nn.Module):
    def __init__(self, out_channels, features):
        super().__init__()
        for i, c in enumerate(out_channels, start=1):
            setattr(self, f"layer{i}_rn", nn.Conv2d(c, features, 3, padding=1, bias=False))
        for i in range(1, 5):
            setattr(self, f"refinenet{i}", FeatureFusionBlock(features))
        self.output_conv1 = nn.Conv2d(features, features // 2, 3, padding=1)
        self.output_conv2 = nn.Sequential(
            nn.Conv2d(features // 2, 32, 3, padding=1), nn.ReLU(), nn.Conv2d(32, 1, 1), nn.ReLU(), nn.Identity())


class DPTHead(nn.Module):
    """``forward(features, grid, image) -> [N, 1, H, W]``: ``features`` four [N, h·w, C] token
    tensors, ``grid`` any [N, *, h, w] tensor on the patch grid, ``image`` any [N, *, 14h, 14w]
    tensor (the output's size)."""

    def __init__(self, in_channels, features=256, out_channels=(256, 512, 1024, 1024)):
        super().__init__()
        c = out_channels
        self.to_map = TokensToMap()
        self.projects = nn.ModuleList(nn.Conv2d(in_channels, o, 1) for o in c)
        self.resize_layers = nn.ModuleList([
            nn.ConvTranspose2d(c[0], c[0], kernel_size=4, stride=4),
            nn.ConvTranspose2d(c[1], c[1], kernel_size=2, stride=2),
            nn.Identity(),
            nn.Conv2d(c[3], c[3], kernel_size=3, stride=2, padding=1)])
        self.scratch = Scratch(c, features)

    def forward(self, features, grid, image):
        layers = []
        for i, tokens in enumerate(features):
            x = self.projects[i](self.to_map(tokens, grid))
            layers.append(self.resize_layers[i](x))
        s = self.scratch
        l1, l2, l3, l4 = (s.layer1_rn(layers[0]), s.layer2_rn(layers[1]), s.layer3_rn(layers[2]),
                          s.layer4_rn(layers[3]))
        p4 = s.refinenet4(l4, like=l3)
        p3 = s.refinenet3(p4, l3, like=l2)
        p2 = s.refinenet2(p3, l2, like=l1)
        p1 = s.refinenet1(p2, l1)
        out = s.output_conv1(p1)
        out = F.interpolate(out, size=image.shape[2:], mode="bilinear", align_corners=True)
        return s.output_conv2(out)


# --- the network -------------------------------------------------------------------------------------

class DepthAnythingV2(nn.Module):
    """``forward(rgb) -> inverse depth``: rgb 0-1 [N, 3, H, W] (H, W multiples of 14) → relative
    inverse depth [N, 1, H, W] (≥ 0, larger = nearer, no unit)."""

    def __init__(self, encoder="vits", features=None, out_channels=None):
        super().__init__()
        if encoder not in VIT:
            raise ValueError(f"encoder {encoder!r}: one of {', '.join(ENCODERS)}")
        dim, depth, heads = VIT[encoder]
        f, oc = HEAD[encoder]
        self.encoder = encoder
        self.layers = INTERMEDIATE_LAYERS[encoder]
        self.pretrained = DinoVisionTransformer(dim, depth, heads)
        self.depth_head = DPTHead(dim, features or f, tuple(out_channels or oc))
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def _apply(self, fn, *args, **kwargs):
        # The constants are rewritten in the buffers' new dtype after every .double() / .float() /
        # .to(): a float64 module normalises with the float64 constants (the authors' numpy
        # pre-processing does), not with float32-rounded ones cast up.
        out = super()._apply(fn, *args, **kwargs)
        with torch.no_grad():
            for name, values in (("mean", IMAGENET_MEAN), ("std", IMAGENET_STD)):
                buf = getattr(self, name)
                buf.copy_(torch.tensor(values, dtype=torch.float64).view(1, 3, 1, 1).to(buf.dtype))
        return out

    def forward(self, rgb):
        x = (rgb - self.mean) / self.std
        features, grid = self.pretrained.get_intermediate_layers(x, self.layers)
        return F.relu(self.depth_head(features, grid, x))


def encoder_of(state):
    """'vits' / 'vitb' / 'vitl' from a checkpoint's embedding width and block count, or None."""
    pe = state.get("pretrained.pos_embed")
    if pe is None:
        return None
    dim = int(pe.shape[-1])
    depth = len({k.split(".")[2] for k in state if k.startswith("pretrained.blocks.")})
    return next((e for e, (d, n, _) in VIT.items() if (d, n) == (dim, depth)), None)


def parameter_count(net):
    return sum(p.numel() for p in net.parameters())
