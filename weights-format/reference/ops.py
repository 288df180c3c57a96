"""Reference semantics of every op in SPEC.md, as plain PyTorch functions.

Each function follows the SPEC table exactly; `make_fixtures.py` evaluates them in float64 to produce
the expected outputs of the fixtures. Pairs of attributes are ``(along H, along W)``.
"""

import torch
import torch.nn.functional as F


def _pair(v):
    if isinstance(v, (list, tuple)):
        assert len(v) == 2
        return int(v[0]), int(v[1])
    return int(v), int(v)


# --- convolutions --------------------------------------------------------------------------------

def softplus(x, beta=1.0, threshold=20.0):
    """PyTorch softplus: ``x`` where ``x*beta > threshold``, else ``log1p(exp(beta*x))/beta``."""
    bx = x * beta
    return torch.where(bx > threshold, x, torch.log1p(torch.exp(torch.clamp(bx, max=threshold))) / beta)


def activation(x, kind, softplus_beta=1.0, softplus_threshold=20.0):
    if kind == "none":
        return x
    if kind == "relu":
        return torch.relu(x)
    if kind == "sigmoid":
        return torch.sigmoid(x)
    if kind == "softplus":
        return softplus(x, softplus_beta, softplus_threshold)
    raise ValueError(f"unknown activation {kind!r}")


def conv2d(x, weight, bias=None, stride=1, padding=0, dilation=1, groups=1, act="none",
           softplus_beta=1.0, softplus_threshold=20.0):
    y = F.conv2d(x, weight, bias, _pair(stride), _pair(padding), _pair(dilation), groups)
    return activation(y, act, softplus_beta, softplus_threshold)


def batch_norm(x, weight, bias, running_mean, running_var, eps=1e-5):
    shape = (1, -1, 1, 1)
    inv = 1.0 / torch.sqrt(running_var + eps)
    return (x - running_mean.view(shape)) * inv.view(shape) * weight.view(shape) + bias.view(shape)


def nconv2d(x, c, weight, bias, stride=1, padding=0, dilation=1, eps=1e-20):
    """Normalized convolution.

    ``den = conv(c, W)``, ``num = conv(x*c, W)``, ``x' = num/(den+eps) + b``,
    ``c'[o] = den[o] / sum(W[o])``. ``W`` must be non-negative.
    """
    s, p, d = _pair(stride), _pair(padding), _pair(dilation)
    den = F.conv2d(c, weight, None, s, p, d)
    num = F.conv2d(x * c, weight, None, s, p, d)
    x_out = num / (den + eps) + bias.view(1, -1, 1, 1)
    w_sum = weight.sum(dim=(1, 2, 3)).view(1, -1, 1, 1)
    return x_out, den / w_sum


# --- pooling -------------------------------------------------------------------------------------

def _windows(t, kernel, stride):
    """[N, C, H, W] -> [N, C, Ho, Wo, kh*kw], windows in row-major order (floor mode, no padding)."""
    kh, kw = kernel
    sh, sw = stride
    return t.unfold(2, kh, sh).unfold(3, kw, sw).flatten(-2)


def conf_max_pool2d(x, c, kernel=(2, 2), stride=(2, 2), conf_scale=1.0):
    """Max-pool ``c``; ``x'`` is ``x`` at the argmax (first maximum in row-major window order)."""
    kernel, stride = _pair(kernel), _pair(stride)
    cw = _windows(c, kernel, stride)
    xw = _windows(x, kernel, stride)
    # torch.argmax returns the first maximal index; all-zero windows therefore pick the top-left.
    idx = torch.argmax(cw, dim=-1, keepdim=True)
    c_out = torch.gather(cw, -1, idx).squeeze(-1)
    x_out = torch.gather(xw, -1, idx).squeeze(-1)
    return x_out, c_out * conf_scale


def max_pool2d(x, kernel=(2, 2), stride=None, padding=(0, 0)):
    kernel = _pair(kernel)
    stride = kernel if stride is None else _pair(stride)
    return F.max_pool2d(x, kernel, stride, _pair(padding), ceil_mode=False)


# --- resampling and padding ----------------------------------------------------------------------

def nearest_indices(n_in, n_out, device=None):
    """``src = floor(dst * in / out)``, computed exactly in integers."""
    return (torch.arange(n_out, device=device) * n_in) // n_out


def upsample_nearest(x, size=None, scale=None, like=None):
    h, w = x.shape[-2:]
    if like is not None:
        oh, ow = like.shape[-2:]
    elif size is not None:
        oh, ow = _pair(size)
    else:
        sh, sw = _pair(scale)
        oh, ow = h * sh, w * sw
    iy = nearest_indices(h, oh, x.device)
    ix = nearest_indices(w, ow, x.device)
    return x[:, :, iy][:, :, :, ix]


def upsample_bilinear(x, scale=(2, 2), align_corners=False):
    sh, sw = _pair(scale)
    h, w = x.shape[-2:]
    return F.interpolate(x, size=(h * sh, w * sw), mode="bilinear", align_corners=align_corners)


def pad_amounts_like(x, like):
    dh = like.shape[-2] - x.shape[-2]
    dw = like.shape[-1] - x.shape[-1]
    top, left = dh // 2, dw // 2
    return top, dh - top, left, dw - left


def pad(x, pads=None, value=0.0, like=None):
    """Constant padding; ``pads = [top, bottom, left, right]`` or to ``like``'s H, W."""
    if like is not None:
        assert pads is None
        pads = pad_amounts_like(x, like)
    top, bottom, left, right = pads
    return F.pad(x, (left, right, top, bottom), mode="constant", value=value)


def concat(*xs, axis=1):
    return torch.cat(xs, dim=axis)


# --- elementwise ---------------------------------------------------------------------------------

def add(a, b):
    return a + b


def sub(a, b):
    return a - b


def mul(a, b):
    return a * b


def div(a, b):
    return a / b


def relu(x):
    return torch.relu(x)


def sigmoid(x):
    return torch.sigmoid(x)


def greater(x, value=0.0):
    return (x > value).to(x.dtype)


def scale(x, factor=1.0, offset=0.0):
    return x * factor + offset
