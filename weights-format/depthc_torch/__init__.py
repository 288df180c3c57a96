"""depthc_torch: PyTorch layers for the engine's own ops, and ``export`` of a PyTorch module to one
depthc model file (SPEC.md). Installed with ``pip install ./weights-format``.

    from depthc_torch import export, NConv2d
    export(net, {"sparse_depth": torch.rand(1, 1, 64, 96)}, "net.safetensors")
"""

from .export import ExportError, export  # noqa: F401
from .layers import (  # noqa: F401
    CSPN, NLSPN, AffinityNormalize, BilateralFilter, ColumnFillUp, ConfMaxPool2d, DepthcLayer, Dilate, Erode,
    GatedConv2d, GatedDeconv2d, GaussianBlur, GeometryXYZ, HsvToRgb, InvertValid, KernelTrans, MedianBlur, NConv2d, NewNormalMap, Select,
    SsimStructure, Dwt2, Idwt2, ExtractBlocks, AlwtLevels, StitchBlocks,
    MapToTokens, TokensToMap, PrependToken, PosEmbedInterpolate,
    TokenAttention,
)
from .optable import OPS  # noqa: F401
from . import lowering  # noqa: F401,E402  (registers the lowerings)

__all__ = ["export", "ExportError", "OPS", "DepthcLayer", "NConv2d", "ConfMaxPool2d", "AffinityNormalize",
           "KernelTrans", "CSPN", "NLSPN", "Dilate", "Erode", "MedianBlur", "GaussianBlur", "BilateralFilter",
           "InvertValid", "Select", "ColumnFillUp", "GeometryXYZ", "NewNormalMap", "GatedConv2d",
           "GatedDeconv2d", "HsvToRgb", "SsimStructure", "Dwt2", "Idwt2",
           "ExtractBlocks", "AlwtLevels", "StitchBlocks",
           "MapToTokens", "TokensToMap", "PrependToken", "PosEmbedInterpolate",
           "TokenAttention"]
