"""The values that flow through the lowering (``export`` makes them, ``lowering`` consumes them):
a traced tensor ``T``, a folded constant ``Const``, a comparison ``Cmp``, a symbolic size ``Dim`` and a
shape ``ShapeV``, and the exporter's one error type. Their own module so that ``export`` and
``lowering`` both depend on it and not on each other."""




def _same(a, b):
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, bool) or isinstance(b, bool):
        return a is b or (isinstance(a, bool) and isinstance(b, bool) and a == b)
    return a == b


class ExportError(ValueError):
    """An export refusal; the message names the module path, the op and the source line."""


# --- values flowing through the lowering -------------------------------------------------------------

class T:
    """A tensor of the engine graph: its name and its shape on the example inputs."""

    def __init__(self, name, shape):
        self.name, self.shape = name, tuple(int(s) for s in shape)

    @property
    def rank(self):
        return len(self.shape)

    def __repr__(self):
        return f"T({self.name}, {list(self.shape)})"


class Const:
    """A tensor known at export time (a parameter, a buffer, or folded from them); ``name`` is the
    attribute path (``pos_embed``, ``blocks.0.ls1.gamma``) when it is one as is."""

    def __init__(self, value, name=None):
        self.value, self.name = value, name


class Cmp:
    """A comparison ``x > value`` / ``x < value`` (bool in PyTorch); only consumed by ``.float()``,
    ``torch.where`` and friends."""

    def __init__(self, src, op, value):
        self.src, self.op, self.value = src, op, value


class Dim(int):
    """An integer read from a tensor's shape, remembering which (tensor, axis) it came from, so that
    shape arithmetic (UNet padding, ``size=like.shape[2:]``) can stay symbolic."""

    def __new__(cls, value, deps=frozenset()):
        d = super().__new__(cls, int(value))
        d.deps = frozenset(deps)
        return d


def _deps(*vs):
    out = set()
    for v in vs:
        out |= getattr(v, "deps", frozenset())
    return out


def _dim_op(name, fn):
    def method(self, other):
        r = fn(int(self), int(other) if isinstance(other, int) else other)
        return Dim(r, _deps(self, other)) if isinstance(r, int) and not isinstance(r, bool) else r
    method.__name__ = name
    return method


for _n, _f in {"__add__": lambda a, b: a + b, "__radd__": lambda a, b: b + a, "__sub__": lambda a, b: a - b,
               "__rsub__": lambda a, b: b - a, "__mul__": lambda a, b: a * b, "__rmul__": lambda a, b: b * a,
               "__floordiv__": lambda a, b: a // b, "__rfloordiv__": lambda a, b: b // a,
               "__mod__": lambda a, b: a % b}.items():
    setattr(Dim, _n, _dim_op(_n, _f))
Dim.__neg__ = lambda self: Dim(-int(self), self.deps)


class ShapeV(tuple):
    """``x.shape`` / ``x.size()`` of a graph tensor: a tuple of ``Dim``."""

    def __new__(cls, dims, src=None):
        s = super().__new__(cls, dims)
        s.src = src
        return s

    def __getitem__(self, i):
        r = tuple.__getitem__(self, i)
        return ShapeV(r, self.src) if isinstance(i, slice) else r


# --- the tracer -------------------------------------------------------------------------------------------
