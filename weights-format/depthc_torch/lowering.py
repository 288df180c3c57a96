"""How PyTorch calls lower onto engine ops. ``LOWERINGS`` maps a module class, a function or a tensor
method name to a lowering; each names the ops it may emit (``emits``), which the tests compare with
the op table. Anything without an entry is refused with the module path, the op and the source line.
"""

import operator

import torch
import torch.fx as fx
import torch.nn as nn
import torch.nn.functional as F

from .values import Cmp, Const, Dim, ShapeV, T
from .layers import DepthcLayer

LOWERINGS = {}   # key -> (fn, emits)


def lowers(*keys, emits=()):
    def deco(fn):
        for k in keys:
            LOWERINGS[k] = (fn, frozenset(emits))
        return fn
    return deco


def method(name):
    return ("method", name)


# --- dispatch -------------------------------------------------------------------------------------------

def _is_tensorish(v):
    return isinstance(v, (T, Cmp))


def _flat(v):
    if isinstance(v, (list, tuple)):
        for e in v:
            yield from _flat(e)
    elif isinstance(v, dict):
        for e in v.values():
            yield from _flat(e)
    else:
        yield v


def _concrete(v):
    """Const → its tensor (for folding), recursively."""
    if isinstance(v, Const):
        return v.value
    if isinstance(v, ShapeV):
        return v
    if isinstance(v, (list, tuple)):
        return type(v)(_concrete(e) for e in v) if not isinstance(v, ShapeV) else v
    if isinstance(v, dict):
        return {k: _concrete(e) for k, e in v.items()}
    return v


def _wrap(r):
    if isinstance(r, torch.Tensor):
        return Const(r.detach())
    if isinstance(r, (list, tuple)) and not isinstance(r, ShapeV):
        return type(r)(_wrap(e) for e in r) if type(r) in (list, tuple) else r
    return r


def lower(ctx, node, env):
    args = fx.node.map_arg(node.args, lambda a: env[a.name])
    kwargs = fx.node.map_arg(node.kwargs, lambda a: env[a.name])
    if node.op == "get_attr":
        obj = ctx.root
        for part in node.target.split("."):
            obj = getattr(obj, part)
        if isinstance(obj, torch.Tensor):
            if obj.is_floating_point() and obj.dtype != torch.float32:
                raise ctx.fail(f"tensor attribute {node.target!r} is {obj.dtype}; the engine runs float32")
            return Const(obj.detach(), name=node.target)
        return obj
    if node.op == "call_module":
        mod = ctx.modules[node.target]
        if isinstance(mod, DepthcLayer):
            return _lower_layer(ctx, mod, args, kwargs)
        entry = LOWERINGS.get(type(mod))
        if entry is None:
            raise ctx.fail(f"cannot export {type(mod).__module__}.{type(mod).__name__}: not a supported layer "
                           f"(see weights-format/README.md for the supported set)")
        return entry[0](ctx, mod, *args, **kwargs)
    # functions and methods: fold when nothing depends on a graph input
    if not any(_is_tensorish(v) for v in _flat((args, kwargs))):
        target = node.target
        cargs, ckw = _concrete(args), _concrete(kwargs)
        try:
            if node.op == "call_method":
                r = getattr(cargs[0], target)(*cargs[1:], **ckw)
            else:
                r = target(*cargs, **ckw)
        except Exception as e:
            raise ctx.fail(f"could not evaluate at export time: {e}") from None
        if isinstance(r, torch.Tensor) and any(getattr(v, "deps", None) for v in _flat((args, kwargs))):
            # a tensor made from parameters and a graph tensor's size would bake the example's size
            raise ctx.fail("computes a tensor from parameters and the size of a graph tensor; "
                           "it would be evaluated once at export time at the example's size "
                           "(make its input a graph tensor, e.g. add a zero computed from one)")
        return _wrap(r)
    dtype = _meta_dtype(node)
    if dtype is not None and dtype not in (torch.float32, torch.bool):
        raise ctx.fail(f"produces a {str(dtype).replace('torch.', '')} tensor: the engine runs float32 tensors only")
    key = method(node.target) if node.op == "call_method" else node.target
    entry = LOWERINGS.get(key)
    if entry is None:
        raise ctx.fail("not supported by the exporter (no engine op for it)")
    return entry[0](ctx, *args, **kwargs)


def _meta_dtype(node):
    tm = node.meta.get("tensor_meta")
    return getattr(tm, "dtype", None)


def _lower_layer(ctx, mod, args, kwargs):
    xs = mod.node_inputs(args, kwargs)
    for i, x in enumerate(xs):
        if isinstance(x, Const):  # a parameter or buffer (self.cls_token, self.pos_embed): a constant node
            if not x.value.is_floating_point():
                raise ctx.fail(f"{type(mod).__name__} input {i} is a {x.value.dtype} tensor: the engine runs float32")
            xs[i] = ctx.const(x.value, name=x.name)
        elif not isinstance(x, T):
            raise ctx.fail(f"{type(mod).__name__} inputs must be graph tensors or parameters, got {type(x).__name__}")
    params = {role: (f"{ctx.node.target}.{role}", v) for role, v in mod.node_params().items()}
    from .optable import OPS
    n_out = OPS[mod.op].outputs
    tm = ctx.node.meta.get("tensor_meta")
    tms = [tm] if hasattr(tm, "shape") else list(tm)
    shapes = [tuple(m.shape) for m in tms]
    if n_out > len(shapes):  # propagation ops: the scratch output is not a forward() result
        shapes = shapes + [shapes[0]] * (n_out - len(shapes))
    outs = ctx.emit(mod.op, xs, attrs=mod.node_attrs(), params=params, shapes=shapes, n_out=n_out)
    if n_out == 1:
        return outs
    return outs if len(tms) == n_out else outs[0]


# --- helpers ---------------------------------------------------------------------------------------------

def _pair(v):
    if isinstance(v, (list, tuple)):
        return [int(v[0]), int(v[1])] if len(v) == 2 else [int(v[0])] * 2
    return [int(v), int(v)]


def _tensor(ctx, v, what="input"):
    if isinstance(v, Cmp):
        raise ctx.fail("boolean tensors are supported only as (x > v).float() and in torch.where(x > v, a, b)")
    if not isinstance(v, T):
        raise ctx.fail(f"{what} must be a tensor computed from the graph inputs, got {type(v).__name__}")
    return v


def _scalar(ctx, v, what):
    if isinstance(v, Const):
        if v.value.numel() != 1:
            raise ctx.fail(f"{what} must be a number")
        return float(v.value.reshape(()))
    if isinstance(v, (int, float)) and not isinstance(v, bool):
        return float(v)
    raise ctx.fail(f"{what} must be a number, got {type(v).__name__}")


def _dim(ctx, x, d):
    r = x.rank
    if not -r <= d < r:
        raise ctx.fail(f"dim {d} out of range for a rank-{r} tensor")
    return d % r


def _unary(ctx, op, x, attrs=None):
    return ctx.emit(op, [_tensor(ctx, x)], attrs=attrs or {})


# --- convolution and normalisation -------------------------------------------------------------------

def _conv(ctx, x, weight, bias, stride, padding, dilation, groups, padding_mode="zeros", prefix=None):
    x = _tensor(ctx, x)
    if x.rank != 4:
        raise ctx.fail(f"conv2d takes [N, C, H, W], got rank {x.rank}")
    kh, kw = weight.shape[2:]
    stride, dilation = _pair(stride), _pair(dilation)
    if isinstance(padding, str):
        if padding == "valid":
            padding = [0, 0, 0, 0]
        elif padding == "same":
            tot = [dilation[0] * (kh - 1), dilation[1] * (kw - 1)]
            padding = [tot[0] // 2, tot[0] - tot[0] // 2, tot[1] // 2, tot[1] - tot[1] // 2]
        else:
            raise ctx.fail(f"padding {padding!r}")
    else:
        ph, pw = _pair(padding)
        padding = [ph, ph, pw, pw]
    symmetric = padding[0] == padding[1] and padding[2] == padding[3]
    if padding_mode != "zeros" or not symmetric:
        mode = {"zeros": "constant", "reflect": "reflect", "replicate": "replicate", "circular": "circular"}.get(padding_mode)
        if mode is None:
            raise ctx.fail(f"padding_mode {padding_mode!r}")
        if any(padding):
            shp = list(x.shape)
            shp[2] += padding[0] + padding[1]
            shp[3] += padding[2] + padding[3]
            x = ctx.emit("pad", [x], attrs={"pads": padding, "mode": mode}, shapes=[tuple(shp)], suffix="pad")
        padding = [0, 0, 0, 0]
    params = {"weight": (f"{prefix}.weight", weight)}
    if bias is not None:
        params["bias"] = (f"{prefix}.bias", bias)
    return ctx.emit("conv2d", [x], attrs={"stride": stride, "padding": [padding[0], padding[2]], "dilation": dilation,
                                          "groups": int(groups)}, params=params)


@lowers(nn.Conv2d, emits=("conv2d", "pad"))
def _conv_module(ctx, m, x):
    return _conv(ctx, x, m.weight, m.bias, m.stride, m.padding, m.dilation, m.groups, m.padding_mode, ctx.node.target)


@lowers(F.conv2d, torch.conv2d, emits=("conv2d", "pad"))
def _conv_fn(ctx, x, weight, bias=None, stride=1, padding=0, dilation=1, groups=1):
    if not isinstance(weight, Const) or (bias is not None and not isinstance(bias, Const)):
        raise ctx.fail("F.conv2d needs weight and bias that are parameters, not computed from the inputs")
    return _conv(ctx, x, weight.value, None if bias is None else bias.value, stride, padding, dilation, groups,
                 prefix=ctx.path() + "/" + ctx.node.name if ctx.path() else ctx.node.name)


def _conv_transpose(ctx, x, weight, bias, stride, padding, output_padding, groups, dilation, prefix):
    x = _tensor(ctx, x)
    if x.rank != 4:
        raise ctx.fail(f"conv_transpose2d takes [N, C, H, W], got rank {x.rank}")
    if isinstance(padding, str):
        raise ctx.fail(f"conv_transpose2d padding {padding!r}: only integers")
    params = {"weight": (f"{prefix}.weight", weight)}
    if bias is not None:
        params["bias"] = (f"{prefix}.bias", bias)
    return ctx.emit("conv_transpose2d", [x], attrs={"stride": _pair(stride), "padding": _pair(padding),
                                                    "output_padding": _pair(output_padding),
                                                    "dilation": _pair(dilation), "groups": int(groups)},
                    params=params)


@lowers(nn.ConvTranspose2d, emits=("conv_transpose2d",))
def _conv_transpose_module(ctx, m, x, output_size=None):
    if output_size is not None:
        raise ctx.fail("ConvTranspose2d called with output_size=...: the output size would be fixed at the "
                       "example's; set output_padding in the constructor instead")
    if m.padding_mode != "zeros":
        raise ctx.fail(f"ConvTranspose2d padding_mode {m.padding_mode!r}: only 'zeros'")
    return _conv_transpose(ctx, x, m.weight, m.bias, m.stride, m.padding, m.output_padding, m.groups, m.dilation,
                           ctx.node.target)


@lowers(F.conv_transpose2d, torch.conv_transpose2d, emits=("conv_transpose2d",))
def _conv_transpose_fn(ctx, x, weight, bias=None, stride=1, padding=0, output_padding=0, groups=1, dilation=1):
    if not isinstance(weight, Const) or (bias is not None and not isinstance(bias, Const)):
        raise ctx.fail("F.conv_transpose2d needs weight and bias that are parameters, not computed from the inputs")
    return _conv_transpose(ctx, x, weight.value, None if bias is None else bias.value, stride, padding,
                           output_padding, groups, dilation,
                           ctx.path() + "/" + ctx.node.name if ctx.path() else ctx.node.name)


@lowers(nn.BatchNorm2d, emits=("batch_norm",))
def _bn(ctx, m, x):
    if m.running_mean is None:
        raise ctx.fail("BatchNorm2d without running statistics (track_running_stats=False) cannot run in eval mode")
    c = m.num_features
    w = m.weight if m.weight is not None else torch.ones(c)
    b = m.bias if m.bias is not None else torch.zeros(c)
    p = ctx.node.target
    return ctx.emit("batch_norm", [_tensor(ctx, x)], attrs={"eps": float(m.eps)},
                    params={"weight": (f"{p}.weight", w), "bias": (f"{p}.bias", b),
                            "running_mean": (f"{p}.running_mean", m.running_mean),
                            "running_var": (f"{p}.running_var", m.running_var)})


# --- activations ---------------------------------------------------------------------------------------

@lowers(nn.ReLU, emits=("relu",))
def _relu_m(ctx, m, x):
    return _unary(ctx, "relu", x)


@lowers(F.relu, torch.relu, method("relu"), emits=("relu",))
def _relu(ctx, x, inplace=False):
    return _unary(ctx, "relu", x)


@lowers(nn.ReLU6, emits=("clamp",))
def _relu6_m(ctx, m, x):
    return _unary(ctx, "clamp", x, {"min": 0.0, "max": 6.0})


@lowers(F.relu6, emits=("clamp",))
def _relu6(ctx, x, inplace=False):
    return _unary(ctx, "clamp", x, {"min": 0.0, "max": 6.0})


@lowers(nn.Hardtanh, emits=("clamp",))
def _hardtanh_m(ctx, m, x):
    return _unary(ctx, "clamp", x, {"min": float(m.min_val), "max": float(m.max_val)})


@lowers(nn.LeakyReLU, emits=("leaky_relu",))
def _leaky_m(ctx, m, x):
    return _unary(ctx, "leaky_relu", x, {"negative_slope": float(m.negative_slope)})


@lowers(F.leaky_relu, emits=("leaky_relu",))
def _leaky(ctx, x, negative_slope=0.01, inplace=False):
    return _unary(ctx, "leaky_relu", x, {"negative_slope": float(negative_slope)})


@lowers(nn.ELU, emits=("elu",))
def _elu_m(ctx, m, x):
    return _unary(ctx, "elu", x, {"alpha": float(m.alpha)})


@lowers(F.elu, emits=("elu",))
def _elu(ctx, x, alpha=1.0, inplace=False):
    return _unary(ctx, "elu", x, {"alpha": float(alpha)})


@lowers(nn.Sigmoid, emits=("sigmoid",))
def _sigmoid_m(ctx, m, x):
    return _unary(ctx, "sigmoid", x)


@lowers(torch.sigmoid, F.sigmoid, method("sigmoid"), emits=("sigmoid",))
def _sigmoid(ctx, x):
    return _unary(ctx, "sigmoid", x)


@lowers(nn.Tanh, emits=("tanh",))
def _tanh_m(ctx, m, x):
    return _unary(ctx, "tanh", x)


@lowers(torch.tanh, F.tanh, method("tanh"), emits=("tanh",))
def _tanh(ctx, x):
    return _unary(ctx, "tanh", x)


@lowers(nn.Softplus, emits=("softplus",))
def _softplus_m(ctx, m, x):
    return _unary(ctx, "softplus", x, {"beta": float(m.beta), "threshold": float(m.threshold)})


@lowers(F.softplus, emits=("softplus",))
def _softplus(ctx, x, beta=1.0, threshold=20.0):
    return _unary(ctx, "softplus", x, {"beta": float(beta), "threshold": float(threshold)})


@lowers(nn.GELU, emits=("gelu",))
def _gelu_m(ctx, m, x):
    return _unary(ctx, "gelu", x, {"approximate": m.approximate})


@lowers(F.gelu, emits=("gelu",))
def _gelu(ctx, x, approximate="none"):
    return _unary(ctx, "gelu", x, {"approximate": approximate})


@lowers(torch.abs, method("abs"), emits=("abs",))
def _abs(ctx, x):
    return _unary(ctx, "abs", x)


@lowers(torch.exp, method("exp"), emits=("exp",))
def _exp(ctx, x):
    return _unary(ctx, "exp", x)


@lowers(torch.sqrt, method("sqrt"), emits=("sqrt",))
def _sqrt(ctx, x):
    return _unary(ctx, "sqrt", x)


@lowers(torch.clamp, torch.clip, method("clamp"), method("clip"), emits=("clamp",))
def _clamp(ctx, x, min=None, max=None):
    a = {}
    if min is not None:
        a["min"] = _scalar(ctx, min, "clamp min")
    if max is not None:
        a["max"] = _scalar(ctx, max, "clamp max")
    if not a:
        raise ctx.fail("clamp without min or max")
    return _unary(ctx, "clamp", x, a)


@lowers(nn.Identity, nn.Dropout, nn.Dropout2d, emits=())
def _identity_m(ctx, m, x, *args, **kwargs):
    return x


@lowers(F.dropout, F.dropout2d, emits=())
def _dropout(ctx, x, p=0.5, training=False, inplace=False):
    if training:
        raise ctx.fail("dropout with training=True (pass training=self.training)")
    return x


@lowers(method("float"), method("contiguous"), emits=("greater", "scale"))
def _float(ctx, x, *args, **kwargs):
    return _from_cmp(ctx, x)


@lowers(method("to"), method("type"), emits=("greater", "scale"))
def _to(ctx, x, *args, **kwargs):
    dtype = kwargs.get("dtype")
    for a in args:
        if isinstance(a, torch.dtype):
            dtype = a
        elif isinstance(a, T):  # .to(other): other's dtype, float32 in a graph
            dtype = torch.float32
    if dtype not in (None, torch.float32):
        raise ctx.fail(f"conversion to {dtype}: the engine runs float32 tensors only")
    return _from_cmp(ctx, x)


@lowers(method("type_as"), emits=("greater", "scale"))
def _type_as(ctx, x, other):
    return _from_cmp(ctx, x)


def _from_cmp(ctx, x):
    if isinstance(x, Cmp):
        if x.op == "gt":
            return ctx.emit("greater", [x.src], attrs={"value": x.value})
        neg = ctx.emit("scale", [x.src], attrs={"factor": -1.0}, suffix="neg")
        return ctx.emit("greater", [neg], attrs={"value": -x.value})
    return _tensor(ctx, x)


@lowers(operator.gt, torch.gt, method("gt"), emits=())
def _gt(ctx, a, b):
    if isinstance(a, T):
        return Cmp(a, "gt", _scalar(ctx, b, "the right side of >"))
    return Cmp(_tensor(ctx, b), "lt", _scalar(ctx, a, "the left side of >"))


@lowers(operator.lt, torch.lt, method("lt"), emits=())
def _lt(ctx, a, b):
    if isinstance(a, T):
        return Cmp(a, "lt", _scalar(ctx, b, "the right side of <"))
    return Cmp(_tensor(ctx, b), "gt", _scalar(ctx, a, "the left side of <"))


@lowers(torch.where, emits=("select", "scale"))
def _where(ctx, cond, a, b):
    if not isinstance(cond, Cmp):
        raise ctx.fail("torch.where needs a condition of the form x > v or x < v")
    a, b = _tensor(ctx, a), _tensor(ctx, b)
    if not (a.shape == b.shape == cond.src.shape):
        raise ctx.fail(f"torch.where operands must have one shape, got {list(cond.src.shape)}, "
                       f"{list(a.shape)}, {list(b.shape)}")
    mode = "replace_valid" if cond.op == "gt" else "fill_empty"
    return ctx.emit("select", [b, a, cond.src], attrs={"mode": mode, "threshold": cond.value})


# --- arithmetic ---------------------------------------------------------------------------------------

def _binary(ctx, op, a, b):
    if isinstance(a, Cmp):
        a = _from_cmp(ctx, a)
    if isinstance(b, Cmp):
        b = _from_cmp(ctx, b)
    if isinstance(a, T) and isinstance(b, T):
        if a.rank != b.rank:
            raise ctx.fail(f"operands of rank {a.rank} and {b.rank}: the engine broadcasts equal ranks only "
                           "(reshape one, e.g. x.view(-1, C, 1, 1))")
        return ctx.emit(op, [a, b])
    t, other, tensor_first = (a, b, True) if isinstance(a, T) else (b, a, False)
    t = _tensor(ctx, t)
    if isinstance(other, Const) and other.value.numel() == 1 or isinstance(other, (int, float)) and not isinstance(other, bool):
        s = _scalar(ctx, other, "scalar operand")
        if op == "add":
            return ctx.emit("scale", [t], attrs={"factor": 1.0, "offset": s})
        if op == "mul":
            return ctx.emit("scale", [t], attrs={"factor": s, "offset": 0.0})
        if op == "sub":
            a_ = {"factor": 1.0, "offset": -s} if tensor_first else {"factor": -1.0, "offset": s}
            return ctx.emit("scale", [t], attrs=a_)
        if op == "div" and tensor_first:
            return ctx.emit("scale", [t], attrs={"factor": 1.0 / s, "offset": 0.0})
        other = Const(torch.tensor(s, dtype=torch.float32))
    if not isinstance(other, Const):
        raise ctx.fail(f"operand of type {type(other).__name__}")
    if other.value.dim() > t.rank:
        raise ctx.fail(f"constant of rank {other.value.dim()} with a rank-{t.rank} tensor")
    # numpy broadcasting from the right: a [C] constant (LayerScale's gamma) on [N, T, C] is [1, 1, C]
    c = ctx.const(other.value, rank=t.rank, name=other.name)
    return ctx.emit(op, [t, c] if tensor_first else [c, t])


@lowers(operator.add, torch.add, method("add"), operator.iadd, emits=("add", "scale", "constant"))
def _add(ctx, a, b, alpha=1):
    if alpha != 1:
        raise ctx.fail("add with alpha")
    return _binary(ctx, "add", a, b)


@lowers(operator.sub, torch.sub, method("sub"), operator.isub, emits=("sub", "scale", "constant"))
def _sub(ctx, a, b, alpha=1):
    if alpha != 1:
        raise ctx.fail("sub with alpha")
    return _binary(ctx, "sub", a, b)


@lowers(torch.rsub, emits=("sub", "scale", "constant"))
def _rsub(ctx, a, b):
    return _binary(ctx, "sub", b, a)


@lowers(operator.mul, torch.mul, method("mul"), operator.imul, emits=("mul", "scale", "constant"))
def _mul(ctx, a, b):
    return _binary(ctx, "mul", a, b)


@lowers(operator.truediv, torch.div, method("div"), operator.itruediv, emits=("div", "scale", "constant"))
def _div(ctx, a, b, rounding_mode=None):
    if rounding_mode is not None:
        raise ctx.fail(f"division with rounding_mode={rounding_mode!r}")
    return _binary(ctx, "div", a, b)


@lowers(operator.neg, torch.neg, method("neg"), emits=("scale",))
def _neg(ctx, x):
    return ctx.emit("scale", [_tensor(ctx, x)], attrs={"factor": -1.0, "offset": 0.0})


# --- pooling and reductions ----------------------------------------------------------------------------------

def _max_pool(ctx, x, kernel, stride, padding, dilation, ceil_mode, return_indices):
    if return_indices:
        raise ctx.fail("max pooling with return_indices")
    k = _pair(kernel)
    a = {"kernel": k, "stride": _pair(stride) if stride not in (None, []) else k, "padding": _pair(padding),
         "dilation": _pair(dilation), "ceil_mode": bool(ceil_mode)}
    return ctx.emit("max_pool2d", [_tensor(ctx, x)], attrs=a)


@lowers(nn.MaxPool2d, emits=("max_pool2d",))
def _max_pool_m(ctx, m, x):
    return _max_pool(ctx, x, m.kernel_size, m.stride, m.padding, m.dilation, m.ceil_mode, m.return_indices)


@lowers(F.max_pool2d, torch.max_pool2d, emits=("max_pool2d",))
def _max_pool_f(ctx, x, kernel_size, stride=None, padding=0, dilation=1, ceil_mode=False, return_indices=False):
    return _max_pool(ctx, x, kernel_size, stride, padding, dilation, ceil_mode, return_indices)


def _avg_pool(ctx, x, kernel, stride, padding, ceil_mode, count_include_pad, divisor_override):
    if divisor_override is not None:
        raise ctx.fail("avg_pool2d with divisor_override")
    k = _pair(kernel)
    a = {"kernel": k, "stride": _pair(stride) if stride not in (None, []) else k, "padding": _pair(padding),
         "ceil_mode": bool(ceil_mode), "count_include_pad": bool(count_include_pad)}
    return ctx.emit("avg_pool2d", [_tensor(ctx, x)], attrs=a)


@lowers(nn.AvgPool2d, emits=("avg_pool2d",))
def _avg_pool_m(ctx, m, x):
    return _avg_pool(ctx, x, m.kernel_size, m.stride, m.padding, m.ceil_mode, m.count_include_pad, m.divisor_override)


@lowers(F.avg_pool2d, emits=("avg_pool2d",))
def _avg_pool_f(ctx, x, kernel_size, stride=None, padding=0, ceil_mode=False, count_include_pad=True,
                divisor_override=None):
    return _avg_pool(ctx, x, kernel_size, stride, padding, ceil_mode, count_include_pad, divisor_override)


def _adaptive(ctx, x, size, kind):
    if _pair(size if size is not None else 1) != [1, 1]:
        raise ctx.fail(f"adaptive pooling to {size}: only output size 1 (global pooling) is supported")
    return ctx.emit(f"reduce_{kind}", [_tensor(ctx, x)], attrs={"axes": [2, 3]})


@lowers(nn.AdaptiveAvgPool2d, emits=("reduce_mean",))
def _aap_m(ctx, m, x):
    return _adaptive(ctx, x, m.output_size, "mean")


@lowers(F.adaptive_avg_pool2d, emits=("reduce_mean",))
def _aap(ctx, x, output_size):
    return _adaptive(ctx, x, output_size, "mean")


@lowers(nn.AdaptiveMaxPool2d, emits=("reduce_max",))
def _amp_m(ctx, m, x):
    if m.return_indices:
        raise ctx.fail("AdaptiveMaxPool2d with return_indices")
    return _adaptive(ctx, x, m.output_size, "max")


@lowers(F.adaptive_max_pool2d, emits=("reduce_max",))
def _amp(ctx, x, output_size, return_indices=False):
    return _adaptive(ctx, x, output_size, "max")


def _reduce(ctx, kind, x, dim, keepdim):
    x = _tensor(ctx, x)
    if dim is None:
        raise ctx.fail(f"{kind} over all dims: give dim=1 or dim=(2, 3) with keepdim=True")
    dims = sorted({_dim(ctx, x, d) for d in (dim if isinstance(dim, (list, tuple)) else [dim])})
    if x.rank != 4 or dims not in ([1], [2, 3]):
        raise ctx.fail(f"{kind} over dims {dims} of a rank-{x.rank} tensor: the engine reduces [N, C, H, W] over "
                       "channels (dim=1) or over H and W (dim=(2, 3))")
    if not keepdim:
        raise ctx.fail(f"{kind} with keepdim=False: use keepdim=True (the engine keeps 4-D tensors)")
    return ctx.emit(f"reduce_{kind}", [x], attrs={"axes": dims})


@lowers(torch.mean, method("mean"), emits=("reduce_mean",))
def _mean(ctx, x, dim=None, keepdim=False, dtype=None):
    return _reduce(ctx, "mean", x, dim, keepdim)


@lowers(torch.sum, method("sum"), emits=("reduce_sum",))
def _sum(ctx, x, dim=None, keepdim=False, dtype=None):
    return _reduce(ctx, "sum", x, dim, keepdim)


@lowers(torch.amax, method("amax"), emits=("reduce_max",))
def _amax(ctx, x, dim=None, keepdim=False):
    return _reduce(ctx, "max", x, dim, keepdim)


class _MaxPair(tuple):
    """``torch.max(x, dim, keepdim)``: (values, indices); only the values can be used."""


@lowers(torch.max, method("max"), emits=("reduce_max",))
def _max(ctx, x, dim=None, keepdim=False):
    if isinstance(dim, T):
        raise ctx.fail("elementwise torch.max of two tensors is not supported")
    v = _reduce(ctx, "max", x, dim, keepdim)
    return _MaxPair((v, None))


def _softmax_impl(ctx, x, dim):
    x = _tensor(ctx, x)
    if x.rank != 4 or _dim(ctx, x, dim) != 1:
        raise ctx.fail(f"softmax over dim {dim} of a rank-{x.rank} tensor: only channels of [N, C, H, W]")
    return ctx.emit("softmax", [x], attrs={"axis": 1})


@lowers(nn.Softmax, emits=("softmax",))
def _softmax_m(ctx, m, x):
    return _softmax_impl(ctx, x, m.dim if m.dim is not None else 1)


@lowers(torch.softmax, F.softmax, method("softmax"), emits=("softmax",))
def _softmax(ctx, x, dim=None, dtype=None, _stacklevel=3):
    if dim is None:
        raise ctx.fail("softmax without dim")
    return _softmax_impl(ctx, x, dim)


# --- resampling and padding --------------------------------------------------------------------------------

def _like_from_size(ctx, size):
    """A tensor whose H, W a ``size`` argument reads (``like.shape[2:]``), or None."""
    if isinstance(size, ShapeV) and size.src is not None and len(size) == 2:
        return size.src
    if isinstance(size, (list, tuple)) and len(size) == 2 and all(isinstance(s, Dim) for s in size):
        deps = _deps(*size)
        srcs = {t for t, _ in deps}
        axes = sorted(a for _, a in deps)
        if len(srcs) == 1 and axes == [2, 3] and len(deps) == 2:
            like = ctx._tensors_by_name[next(iter(srcs))]
            if [int(s) for s in size] != list(like.shape[2:]):
                # e.g. (H // 14 * 14, W // 14 * 14): arithmetic on the sizes cannot stay symbolic
                raise ctx.fail(f"size {[int(s) for s in size]} is computed from the H, W {list(like.shape[2:])} of "
                               "another tensor: only that tensor's own size (size=t.shape[2:]) stays symbolic")
            return like
    return None


def _deps(*vs):
    out = set()
    for v in vs:
        out |= getattr(v, "deps", frozenset())
    return out


def _interpolate(ctx, x, size, scale_factor, mode, align_corners, recompute_scale_factor=None):
    x = _tensor(ctx, x)
    if x.rank != 4:
        raise ctx.fail(f"interpolate of a rank-{x.rank} tensor: only [N, C, H, W]")
    like = _like_from_size(ctx, size) if size is not None else None
    if like is not None:
        like = _tensor(ctx, like)
    if mode == "nearest":
        if like is not None:
            return ctx.emit("upsample_nearest", [x, like])
        if size is not None:
            if any(isinstance(s, Dim) and s.deps for s in _pair_list(size)):
                raise ctx.fail("size computed from shapes other than another tensor's H, W (use size=t.shape[2:])")
            return ctx.emit("upsample_nearest", [x], attrs={"size": _pair(size)})
        sf = _pair_f(scale_factor)
        if any(s != int(s) or s < 1 for s in sf):
            raise ctx.fail(f"nearest scale_factor {scale_factor}: only positive integers (or size=...)")
        return ctx.emit("upsample_nearest", [x], attrs={"scale": [int(s) for s in sf]})
    if mode in ("bilinear", "linear"):
        a = {"align_corners": bool(align_corners)}
        if like is not None:
            return ctx.emit("upsample_bilinear", [x, like], attrs=a)
        if size is not None:
            return ctx.emit("upsample_bilinear", [x], attrs=dict(a, size=_pair(size)))
        if recompute_scale_factor:
            raise ctx.fail("recompute_scale_factor=True: give size=... instead")
        sf = _pair_f(scale_factor)
        sf = [int(s) if s == int(s) else s for s in sf]
        return ctx.emit("upsample_bilinear", [x], attrs=dict(a, scale=sf))
    raise ctx.fail(f"interpolation mode {mode!r}: only 'nearest' and 'bilinear'")


def _pair_list(v):
    return list(v) if isinstance(v, (list, tuple)) else [v, v]


def _pair_f(v):
    if v is None:
        raise ValueError("no size or scale")
    return [float(e) for e in _pair_list(v)]


@lowers(F.interpolate, F.upsample, emits=("upsample_nearest", "upsample_bilinear"))
def _interp(ctx, x, size=None, scale_factor=None, mode="nearest", align_corners=None, recompute_scale_factor=None,
            antialias=False):
    if antialias:
        raise ctx.fail("antialias=True")
    return _interpolate(ctx, x, size, scale_factor, mode, align_corners, recompute_scale_factor)


@lowers(nn.Upsample, emits=("upsample_nearest", "upsample_bilinear"))
def _upsample_m(ctx, m, x):
    return _interpolate(ctx, x, m.size, m.scale_factor, m.mode, m.align_corners, m.recompute_scale_factor)


@lowers(nn.UpsamplingNearest2d, emits=("upsample_nearest",))
def _upnn_m(ctx, m, x):
    return _interpolate(ctx, x, m.size, m.scale_factor, "nearest", None)


@lowers(nn.UpsamplingBilinear2d, emits=("upsample_bilinear",))
def _upbl_m(ctx, m, x):
    return _interpolate(ctx, x, m.size, m.scale_factor, "bilinear", True)


def _pad_impl(ctx, x, pad, mode="constant", value=0.0):
    x = _tensor(ctx, x)
    pad = list(pad)
    if len(pad) == 2:
        pad = pad + [0, 0]
    if len(pad) != 4:
        raise ctx.fail(f"pad of {len(pad) // 2} dims: only the last two (H, W) can be padded")
    left, right, top, bottom = pad
    mode = {"constant": "constant", "reflect": "reflect", "replicate": "replicate", "circular": "circular"}.get(mode)
    if mode is None:
        raise ctx.fail("pad mode")
    deps = _deps(*pad)
    if deps:
        others = {t for t, _ in deps} - {x.name}
        if len(others) == 1:
            like = ctx._tensors_by_name[next(iter(others))]
            dh, dw = like.shape[2] - x.shape[2], like.shape[3] - x.shape[3]
            if [int(left), int(right), int(top), int(bottom)] == [dw // 2, dw - dw // 2, dh // 2, dh - dh // 2] \
                    and mode == "constant":
                return ctx.emit("pad", [x, like], attrs={"value": _scalar(ctx, value or 0.0, "pad value")})
        raise ctx.fail("pad amounts computed from shapes: only centring on another tensor's H, W "
                       "([dw // 2, dw - dw // 2, dh // 2, dh - dh // 2], constant mode) stays symbolic")
    a = {"pads": [int(top), int(bottom), int(left), int(right)], "mode": mode}
    if mode == "constant":
        a["value"] = _scalar(ctx, value if value is not None else 0.0, "pad value")
    return ctx.emit("pad", [x], attrs=a)


@lowers(F.pad, emits=("pad",))
def _pad(ctx, x, pad, mode="constant", value=None):
    return _pad_impl(ctx, x, pad, mode, value)


@lowers(nn.ZeroPad2d, nn.ConstantPad2d, nn.ReflectionPad2d, nn.ReplicationPad2d, emits=("pad",))
def _pad_m(ctx, m, x):
    mode = {nn.ReflectionPad2d: "reflect", nn.ReplicationPad2d: "replicate"}.get(type(m), "constant")
    return _pad_impl(ctx, x, m.padding, mode, getattr(m, "value", 0.0))


# --- concatenation, slicing, shapes ---------------------------------------------------------------------------

@lowers(torch.cat, torch.concat, emits=("concat",))
def _cat(ctx, tensors, dim=0):
    ts = [_tensor(ctx, t) for t in tensors]
    if _dim(ctx, ts[0], dim) != 1:
        raise ctx.fail(f"cat along dim {dim}: only channels (dim=1)")
    if len(ts) == 1:
        return ts[0]
    return ctx.emit("concat", ts, attrs={"axis": 1})


def _slice_t(ctx, x, axis, start, stop, suffix=None):
    shp = list(x.shape)
    s, e, _ = slice(start, stop).indices(shp[axis])
    shp[axis] = max(e - s, 0)
    a = {"axis": axis, "start": int(start or 0)}
    if stop is not None:
        a["end"] = int(stop)
    return ctx.emit("slice", [x], attrs=a, shapes=[tuple(shp)], suffix=suffix)


@lowers(operator.getitem, emits=("slice", "reshape"))
def _getitem(ctx, x, index):
    if isinstance(x, (tuple, list)):
        return x[index]
    x = _tensor(ctx, x)
    idx = index if isinstance(index, tuple) else (index,)
    if any(i is Ellipsis or i is None for i in idx):
        raise ctx.fail("indexing with ... or None: use explicit slices")
    out = x
    int_axes = []
    for axis, i in enumerate(idx):
        if isinstance(i, slice):
            if i.step not in (None, 1):
                raise ctx.fail("slicing with a step")
            if i.start in (None, 0) and i.stop is None:
                continue
            if isinstance(i.start, T) or isinstance(i.stop, T):
                raise ctx.fail("slice bounds computed from tensors")
            if any(isinstance(v, Dim) and v.deps for v in (i.start, i.stop)):
                raise ctx.fail("slice bounds computed from shapes")
            out = _slice_t(ctx, out, axis, i.start, i.stop, suffix=f"slice{axis}")
        elif isinstance(i, int):
            n = x.shape[axis]
            j = i % n
            out = _slice_t(ctx, out, axis, j, j + 1, suffix=f"slice{axis}")
            int_axes.append(axis)
        else:
            raise ctx.fail(f"indexing with {type(i).__name__}: only integer and slice indices")
    if int_axes:
        if len(int_axes) == 1 and out.rank == 3 and int_axes == [1]:
            # x[:, i] of tokens [N, T, C] (DINOv2's class token out[:, 0]) -> [N, C]; C is fixed
            return ctx.emit("reshape", [out], attrs={"shape": [0, out.shape[2]]}, shapes=[(out.shape[0], out.shape[2])],
                            suffix="squeeze")
        if int_axes != [out.rank - 1] or len(int_axes) != 1 or out.rank != 2:
            raise ctx.fail("integer indexing that drops an axis other than the last of a 2-D tensor or the "
                           "tokens of [N, T, C]: use a slice (x[:, i:i+1]) to keep the rank")
        out = ctx.emit("reshape", [out], attrs={"shape": [0]}, shapes=[(out.shape[0],)], suffix="squeeze")
    return out


def _split_sizes(ctx, x, sizes, dim):
    axis = _dim(ctx, x, dim)
    outs, start = [], 0
    for k, s in enumerate(sizes):
        outs.append(_slice_t(ctx, x, axis, start, start + s, suffix=f"part{k}"))
        start += s
    return tuple(outs)


@lowers(torch.split, method("split"), emits=("slice",))
def _split(ctx, x, split_size_or_sections, dim=0):
    x = _tensor(ctx, x)
    n = x.shape[_dim(ctx, x, dim)]
    if isinstance(split_size_or_sections, int):
        k = split_size_or_sections
        sizes = [min(k, n - i) for i in range(0, n, k)]
    else:
        sizes = list(split_size_or_sections)
    return _split_sizes(ctx, x, sizes, dim)


@lowers(torch.chunk, method("chunk"), emits=("slice",))
def _chunk(ctx, x, chunks, dim=0):
    x = _tensor(ctx, x)
    n = x.shape[_dim(ctx, x, dim)]
    k = -(-n // chunks)
    return _split_sizes(ctx, x, [min(k, n - i) for i in range(0, n, k)], dim)


@lowers(getattr, emits=())
def _getattr(ctx, x, name):
    x = _tensor(ctx, x)
    if name == "shape":
        return _shape_of(ctx, x)
    if name == "dtype":
        return torch.float32
    raise ctx.fail(f"tensor attribute {name!r}")


def _shape_of(ctx, x):
    return ShapeV(tuple(Dim(d, {(x.name, i)}) for i, d in enumerate(x.shape)), src=x)


@lowers(method("size"), emits=())
def _size(ctx, x, dim=None):
    s = _shape_of(ctx, _tensor(ctx, x))
    return s if dim is None else s[_dim(ctx, x, dim)]


@lowers(method("dim"), emits=())
def _rank(ctx, x):
    return _tensor(ctx, x).rank


def _reshape_impl(ctx, x, shape):
    x = _tensor(ctx, x)
    if len(shape) == 1 and isinstance(shape[0], (list, tuple)):
        shape = shape[0]
    spec = []
    for pos, d in enumerate(shape):
        if isinstance(d, Dim) and d.deps:
            if d.deps == {(x.name, pos)}:
                spec.append(0)
                continue
            if len(d.deps) == 1 and pos < x.rank and next(iter(d.deps))[1] == pos and int(d) == x.shape[pos]:
                spec.append(0)
                continue
            raise ctx.fail("reshape to a size computed from shapes: only x.size(i) at position i stays symbolic")
        spec.append(int(d))
    # Keep the batch symbolic: a literal equal to the example batch at position 0 would freeze it.
    if spec and spec[0] not in (0, -1) and spec[0] == x.shape[0] and x.shape[0] != 1:
        spec[0] = 0
    out_shape = ctx.meta_shape()
    return ctx.emit("reshape", [x], attrs={"shape": spec}, shapes=[out_shape])


@lowers(method("view"), method("reshape"), torch.reshape, emits=("reshape",))
def _reshape(ctx, x, *shape):
    return _reshape_impl(ctx, x, shape)


@lowers(method("unsqueeze"), torch.unsqueeze, emits=("reshape",))
def _unsqueeze(ctx, x, dim):
    x = _tensor(ctx, x)
    r = x.rank + 1
    d = dim % r
    if d == 0 or x.rank > 2:
        raise ctx.fail("unsqueeze of an image tensor or at dim 0: spatial or batch sizes would be frozen "
                       "(use x[:, i:i+1] or view(x.size(0), C, 1, 1))")
    # dims before d copy the input's (0 keeps N symbolic), d is the new 1, the rest are literal
    spec = [0 if i < d else 1 if i == d else x.shape[i - 1] for i in range(r)]
    return ctx.emit("reshape", [x], attrs={"shape": spec}, shapes=[ctx.meta_shape()])


# --- transformer ops: linear layers and layer norm (last dim, any rank) ---------------------------------

def _fn_prefix(ctx):
    return ctx.path() + "/" + ctx.node.name if ctx.path() else ctx.node.name


def _linear(ctx, x, weight, bias, prefix):
    x = _tensor(ctx, x)
    if weight.dim() != 2 or x.shape[-1] != weight.shape[1]:
        raise ctx.fail(f"linear: weight {list(weight.shape)} does not take an input of shape {list(x.shape)} "
                       "(weight [O, K] on the last dim K)")
    params = {"weight": (f"{prefix}.weight", weight)}
    if bias is not None:
        params["bias"] = (f"{prefix}.bias", bias)
    return ctx.emit("linear", [x], params=params)


@lowers(nn.Linear, emits=("linear",))
def _linear_module(ctx, m, x):
    return _linear(ctx, x, m.weight, m.bias, ctx.node.target)


@lowers(F.linear, torch.nn.functional.linear, emits=("linear",))
def _linear_fn(ctx, x, weight, bias=None):
    if not isinstance(weight, Const) or (bias is not None and not isinstance(bias, Const)):
        raise ctx.fail("F.linear needs weight and bias that are parameters, not computed from the inputs")
    return _linear(ctx, x, weight.value, None if bias is None else bias.value, _fn_prefix(ctx))


def _layer_norm(ctx, x, normalized_shape, weight, bias, eps, prefix):
    x = _tensor(ctx, x)
    shape = [int(s) for s in (normalized_shape if isinstance(normalized_shape, (list, tuple)) else [normalized_shape])]
    if len(shape) != 1 or shape[0] != x.shape[-1]:
        raise ctx.fail(f"layer_norm over {shape} on a tensor of shape {list(x.shape)}: only over the last dim")
    c = shape[0]
    # no affine part: weight 1, bias 0 (the engine op always applies them)
    w = weight if weight is not None else torch.ones(c)
    b = bias if bias is not None else torch.zeros(c)
    return ctx.emit("layer_norm", [x], attrs={"eps": float(eps)},
                    params={"weight": (f"{prefix}.weight", w), "bias": (f"{prefix}.bias", b)})


@lowers(nn.LayerNorm, emits=("layer_norm",))
def _layer_norm_module(ctx, m, x):
    return _layer_norm(ctx, x, m.normalized_shape, m.weight, m.bias, m.eps, ctx.node.target)


@lowers(F.layer_norm, emits=("layer_norm",))
def _layer_norm_fn(ctx, x, normalized_shape, weight=None, bias=None, eps=1e-5):
    for v, what in ((weight, "weight"), (bias, "bias")):
        if v is not None and not isinstance(v, Const):
            raise ctx.fail(f"F.layer_norm needs a {what} that is a parameter, not computed from the inputs")
    return _layer_norm(ctx, x, normalized_shape, None if weight is None else weight.value,
                       None if bias is None else bias.value, eps, _fn_prefix(ctx))


# --- depthc layers (for op coverage: these go through _lower_layer) ------------------------------------

LAYER_OPS = frozenset({"nconv2d", "conf_max_pool2d", "affinity_normalize", "kernel_trans", "cspn", "nlspn",
                       "dilate", "erode", "median_blur", "gaussian_blur", "bilateral_filter", "invert_valid",
                       "select", "column_fill_up", "geometry_xyz", "new_normals", "gated_conv2d",
                       "gated_deconv2d", "hsv_to_rgb", "ssim_structure", "dwt2", "idwt2",
                       "extract_blocks", "alwt_levels", "stitch_blocks",
                       "map_to_tokens", "tokens_to_map", "prepend_token", "pos_embed_interpolate",
                       "attention"})


def emitted_ops():
    """Every op some lowering or layer may emit (tests compare it with the op table)."""
    out = set(LAYER_OPS)
    for _, emits in LOWERINGS.values():
        out |= emits
    return out
