"""``export``: a PyTorch module → one depthc model file.

The module is traced with ``torch.fx`` symbolic tracing (why fx and not ``torch.export``: see
weights-format/README.md), run once on the example inputs to learn every tensor's shape and dtype,
and lowered node by node with ``lowering.py``. Values that do not depend on a graph input (parameters
used in arithmetic, shape arithmetic) are folded at export time; everything else becomes engine
nodes checked against the op table. N, H and W stay symbolic, so the file runs at any size.
"""

import inspect
import os
import traceback

import torch
import torch.fx as fx
from torch.fx.passes.shape_prop import ShapeProp

from .graph import Graph, GraphError
from .layers import DepthcLayer
from .optable import ABSENT, OPS


from .values import Const, ExportError, T, _same  # noqa: F401  (ExportError: depthc_torch.export.ExportError)


class _Tracer(fx.Tracer):
    def __init__(self):
        super().__init__()
        self.record_stack_traces = True

    def is_leaf_module(self, m, qualname):
        return isinstance(m, DepthcLayer) or super().is_leaf_module(m, qualname)

    def call_module(self, m, forward, args, kwargs):
        out = super().call_module(m, forward, args, kwargs)
        if isinstance(m, DepthcLayer) and m.results > 1:  # let `a, c = layer(x, c)` unpack
            return tuple(out[i] for i in range(m.results))
        return out


_TORCH_DIR = os.path.dirname(torch.__file__)
_THIS_DIR = os.path.dirname(os.path.abspath(__file__))


def _user_frame(frames):
    """The innermost (filename, line, function) outside torch and this package."""
    best = None
    for f in frames:
        fn = os.path.abspath(f[0])
        if fn.startswith(_TORCH_DIR) or fn.startswith(_THIS_DIR):
            continue
        best = f
    return best


def _trace_error(root, exc):
    """Turns an fx tracing failure (data-dependent control flow, iteration over a tensor) into an
    ExportError naming the module path and the source line."""
    names = {id(m): n for n, m in root.named_modules()}
    path, where = None, None
    for frame, lineno in traceback.walk_tb(exc.__traceback__):
        fn = os.path.abspath(frame.f_code.co_filename)
        if fn.startswith(_TORCH_DIR) or fn.startswith(_THIS_DIR):
            continue
        where = (frame.f_code.co_filename, lineno, frame.f_code.co_name)
        me = frame.f_locals.get("self")
        if isinstance(me, torch.nn.Module) and id(me) in names:
            path = names[id(me)] or "<root>"
    text = str(exc).splitlines()[0].split(". ")[0] if str(exc) else type(exc).__name__
    kind = "data-dependent control flow" if "control flow" in text or "iterated" in text else "a traced value"
    loc = f" at {where[0]}:{where[1]} (in {where[2]})" if where else ""
    return ExportError(f"{path or '<root>'}: cannot export {kind}{loc}: {text}. The engine runs a fixed graph: "
                       "branch on Python values (attributes), not on tensor contents")


# --- export ---------------------------------------------------------------------------------------------

def _symbolic_inputs(example):
    """Declared shapes of the graph inputs: dim 0 is "N"; the H, W of the first image input are "H",
    "W"; another input's spatial dims become their own symbols; the token count of the first
    [N, T, C] input is "T", another's "T_<name>"."""
    ref_hw = None
    shapes, names = {}, {}
    tokens_seen = False
    for name, t in example.items():
        s = list(t.shape)
        decl = list(s)
        if len(s) >= 1:
            decl[0] = "N"
        if len(s) == 3:
            decl[1] = f"T_{name}" if tokens_seen else "T"
            tokens_seen = True
        if len(s) == 4:
            if ref_hw is None:
                ref_hw = (s[2], s[3])
            if (s[2], s[3]) == ref_hw:
                decl[2], decl[3] = "H", "W"
            else:
                decl[2], decl[3] = f"H_{name}", f"W_{name}"
        shapes[name] = decl
        names[name] = {i: d for i, d in enumerate(decl) if isinstance(d, str)}
    return shapes, names


class _Ctx:
    def __init__(self, root, gm, graph, input_syms):
        self.root, self.gm, self.g = root, gm, graph
        self.modules = dict(root.named_modules())
        self.node = None
        self.calls = {}
        self.const_cache = {}
        self.input_syms = input_syms
        self.emitted = 0
        self._tensors_by_name = {}

    # -- where we are, for names and errors
    def path(self, node=None):
        node = node or self.node
        if node.op == "call_module":
            return node.target
        stack = node.meta.get("nn_module_stack") or {}
        if stack:
            last = list(stack.values())[-1]
            return last[0] if isinstance(last, tuple) else str(last)
        return ""

    def what(self, node=None):
        node = node or self.node
        if node.op == "call_module":
            return type(self.modules[node.target]).__name__
        if node.op == "call_method":
            return f"Tensor.{node.target}"
        t = node.target
        mod = getattr(t, "__module__", None) or ""
        name = getattr(t, "__name__", str(t))
        if mod.startswith("torch.nn.functional"):
            return f"F.{name}"
        if mod == "_operator":
            return f"operator.{name}"
        if mod.startswith("torch"):
            return f"torch.{name}"
        return f"{mod}.{name}" if mod else name

    def where(self, node=None):
        node = node or self.node
        st = node.stack_trace or ""
        frames = []
        for line in st.splitlines():
            line = line.strip()
            if line.startswith('File "'):
                try:
                    fname = line.split('"')[1]
                    lineno = int(line.split("line ")[1].split(",")[0])
                    func = line.split(", in ")[-1] if ", in " in line else "?"
                    frames.append((fname, lineno, func))
                except (IndexError, ValueError):
                    pass
        f = _user_frame(frames)
        return f"{f[0]}:{f[1]}" if f else "unknown source line"

    def fail(self, msg, node=None):
        node = node or self.node
        return ExportError(f"{self.path(node) or '<root>'}: {self.what(node)} (called at {self.where(node)}): {msg}")

    # -- emitting
    def node_name(self, suffix=None):
        node = self.node
        if node.op == "call_module":
            base = node.target
            k = self.calls.get(base, 0) + 1
            self.calls[base] = k
            name = base if k == 1 else f"{base}~{k}"
        else:
            p = self.path()
            name = f"{p}/{node.name}" if p else node.name
        if suffix:
            name = f"{name}/{suffix}"
        while name in self.g._node_names:
            name += "'"
        return name

    def tensor_name(self, suffix=None):
        base = self.node.name if not suffix else f"{self.node.name}__{suffix}"
        name = base
        i = 1
        while name in self.g._producer:
            i += 1
            name = f"{base}_{i}"
        return name

    def emit(self, op, inputs, attrs=None, params=None, shapes=None, suffix=None, n_out=1, node_name=None):
        """Adds one engine node; returns its T (or tuple of T). ``params`` maps role → (name, tensor);
        ``node_name`` overrides the name made from the current fx node."""
        for x in inputs:
            if not isinstance(x, T):
                raise self.fail(f"internal: input {x!r} to {op} is not a graph tensor")
        reg = {}
        for role, (pname, value) in (params or {}).items():
            arr = value.detach().cpu()
            if arr.dtype != torch.float32:
                raise self.fail(f"parameter {pname!r} is {arr.dtype}, the engine runs float32: call module.float()")
            try:
                reg[role] = self.g.param(pname, arr.numpy())
            except GraphError:
                # the same name with other contents (e.g. a weight modified between calls): keep both
                reg[role] = self.g.param(f"{pname}~{self.emitted}", arr.numpy())
        # attributes at their default are left out: smaller files, readable by older engines
        defaults = OPS[op].attrs
        attrs = {k: v for k, v in (attrs or {}).items() if k not in defaults or defaults[k] is ABSENT
                 or not _same(v, defaults[k])}
        shapes = shapes if shapes is not None else [self.meta_shape()]
        outs = [self.tensor_name(suffix if i == 0 else f"{suffix or 'out'}{i}") for i in range(n_out)]
        # reserve the names before add_node sees them
        try:
            if node_name is not None:
                while node_name in self.g._node_names:
                    node_name += "'"
            self.g.add_node(node_name or self.node_name(suffix), op, [x.name for x in inputs], outs, attrs=attrs, params=reg)
        except GraphError as e:
            raise self.fail(str(e)) from None
        self.emitted += 1
        ts = [T(n, s) for n, s in zip(outs, shapes)]
        for t in ts:
            self._tensors_by_name[t.name] = t
        return ts[0] if n_out == 1 else tuple(ts)

    def meta_shape(self, node=None, index=None):
        node = node or self.node
        tm = node.meta.get("tensor_meta")
        if tm is None:
            raise self.fail("no shape recorded for this value")
        if index is not None:
            tm = tm[index]
        if not hasattr(tm, "shape"):  # several results: the first
            tm = tm[0]
        return tuple(tm.shape)

    def const(self, value, rank=None, name=None):
        """A ``constant`` node holding ``value`` (reshaped to ``rank`` by prepending 1s); ``name``
        (a parameter's path) names its tensor in the file, else one is made up."""
        v = value.detach().to(torch.float32)
        if v.dtype != torch.float32:
            raise self.fail(f"constant of dtype {value.dtype}")
        if rank is not None and v.dim() < rank:
            v = v.reshape((1,) * (rank - v.dim()) + tuple(v.shape))
        key = (v.shape, v.numpy().tobytes())
        if key in self.const_cache:
            return self.const_cache[key]
        path = self.path()
        pname = name or (f"{path}.const{len(self.const_cache)}" if path else f"const{len(self.const_cache)}")
        # a named parameter's node is named after it (not after the layer reading it: that would
        # count as the layer's first call and rename the layer's own node)
        t = self.emit("constant", [], params={"value": (pname, v)}, shapes=[tuple(v.shape)], suffix="const",
                      node_name=name)
        self.const_cache[key] = t
        return t


def _run_example(gm, args):
    with torch.no_grad():
        try:
            ShapeProp(gm).propagate(*args)
        except Exception as e:
            root = e
            while root.__cause__ is not None:
                root = root.__cause__
            raise ExportError(f"running the module on the example inputs failed: {type(root).__name__}: "
                              f"{str(root).splitlines()[0] if str(root) else ''}") from None


def export(module, example_inputs, path, *, output_names=None, provenance=None, spatial_multiple=None,
           extra_tensors=None, extra_metadata=None):
    """Export ``module`` to the depthc model file ``path``; returns the graph document.

    ``example_inputs``: graph input name → example tensor (float32); ``module.forward`` takes those
    names as arguments and returns a tensor, a dict of named tensors or a tuple (then
    ``output_names`` names them; a single tensor is ``depth`` unless named). ``provenance`` entries
    override the defaults; ``spatial_multiple`` goes into ``provenance.input_conventions``.
    """
    from . import lowering

    if not isinstance(module, torch.nn.Module):
        raise ExportError(f"export takes an nn.Module, got {type(module).__name__}")
    module = module.eval()
    sig = inspect.signature(module.forward)
    names = [n for n, p in sig.parameters.items() if p.kind in (p.POSITIONAL_OR_KEYWORD, p.POSITIONAL_ONLY, p.KEYWORD_ONLY)]
    if any(p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD) for p in sig.parameters.values()):
        raise ExportError(f"{type(module).__name__}.forward takes *args/**kwargs: name every graph input")
    required = [n for n in names if sig.parameters[n].default is inspect.Parameter.empty]
    missing = [n for n in required if n not in example_inputs]
    unknown = [n for n in example_inputs if n not in names]
    if missing or unknown:
        raise ExportError(f"example_inputs {sorted(example_inputs)} do not match {type(module).__name__}.forward"
                          f"({', '.join(names)}): missing {missing}, unknown {unknown}")
    for n, t in example_inputs.items():
        if not isinstance(t, torch.Tensor):
            raise ExportError(f"example input {n!r} is a {type(t).__name__}, expected a torch.Tensor")
        if t.dtype != torch.float32:
            raise ExportError(f"example input {n!r} is {t.dtype}: the engine runs float32 inputs only")
    for pname, p in list(module.named_parameters()) + list(module.named_buffers()):
        if p.is_floating_point() and p.dtype != torch.float32:
            raise ExportError(f"{pname}: parameter is {p.dtype}, the engine runs float32: call module.float()")

    order = [n for n in names if n in example_inputs]
    concrete = {n: sig.parameters[n].default for n in names if n not in example_inputs}
    tracer = _Tracer()
    try:
        graph = tracer.trace(module, concrete_args=concrete or None)
    except ExportError:
        raise
    except Exception as e:  # fx raises TraceError / TypeError / RuntimeError for dynamic code
        raise _trace_error(module, e) from None
    gm = fx.GraphModule(tracer.root, graph)
    placeholders = [n for n in graph.nodes if n.op == "placeholder" and n.target in example_inputs]
    _run_example(gm, [example_inputs[n.target] for n in placeholders])

    in_shapes, in_syms = _symbolic_inputs({n: example_inputs[n] for n in order})
    prov = default_provenance(module, example_inputs, spatial_multiple)
    for k, v in (provenance or {}).items():
        if k == "input_conventions" and isinstance(v, dict):
            prov["input_conventions"].update(v)
        else:
            prov[k] = v
    g = Graph(prov)
    ctx = _Ctx(module, gm, g, in_syms)
    env = {}
    for n in order:
        g.input(n, in_shapes[n])
        env[n] = T(n, example_inputs[n].shape)
        ctx._tensors_by_name[n] = env[n]
    result = None
    for node in graph.nodes:
        ctx.node = node
        if node.op == "placeholder":
            if node.target in example_inputs:
                env[node.name] = env[node.target]
            else:
                env[node.name] = concrete.get(node.target)
            continue
        if node.op == "output":
            result = fx.node.map_arg(node.args[0], lambda a: env[a.name])
            break
        env[node.name] = lowering.lower(ctx, node, env)

    outputs = _named_outputs(ctx, result, output_names)
    _declare_outputs(ctx, g, outputs, example_inputs, in_syms)
    g.write(path, extra_tensors=extra_tensors, extra_metadata=extra_metadata)
    return g.document()


def default_provenance(module, example_inputs, spatial_multiple):
    conv = {"units": "metres",
            "rgb_required": "rgb" in example_inputs,
            "intrinsics_required": "intrinsics" in example_inputs}
    if spatial_multiple:
        conv["spatial_multiple"] = int(spatial_multiple)
    return {
        "model": type(module).__name__,
        "source": f"exported with depthc_torch.export from {type(module).__module__}.{type(module).__qualname__}",
        "licence": "unspecified",
        "training_data": "unspecified",
        "input_conventions": conv,
    }


def _named_outputs(ctx, result, output_names):
    if isinstance(result, dict):
        items = list(result.items())
        if output_names:
            raise ExportError("forward returns a dict: its keys name the outputs (drop output_names)")
    elif isinstance(result, (tuple, list)):
        if not output_names or len(output_names) != len(result):
            raise ExportError(f"forward returns {len(result)} values: give output_names with {len(result)} names")
        items = list(zip(output_names, result))
    else:
        names = output_names or ["depth"]
        if len(names) != 1:
            raise ExportError(f"forward returns one tensor but output_names has {len(names)} names")
        items = [(names[0], result)]
    for name, v in items:
        if not isinstance(v, T):
            kind = "a value computed at export time (it does not depend on any input)" if isinstance(v, Const) \
                else type(v).__name__
            raise ExportError(f"output {name!r} is {kind}; outputs must be tensors computed from the inputs")
    return items


def _declare_outputs(ctx, g, outputs, example_inputs, in_syms):
    """Renames each output's tensor to the output's name (a copy node where the tensor is an input or
    already an output) and declares its shape with the input symbols where the sizes agree."""
    example = {}
    for name, syms in in_syms.items():
        shp = example_inputs[name].shape
        for axis, sym in syms.items():
            example.setdefault(sym, int(shp[axis]))
    by_value = {}
    for sym, v in example.items():
        by_value.setdefault(v, sym)
    current = {}  # tensor renamed to an output name: its new name
    tokens_sym = "T" if "T" not in example else None  # for the first [N, T, C] output
    for name, t in outputs:
        if name in g._producer:
            raise ExportError(f"output name {name!r} is already a tensor of the graph (an input?): rename it")
        src = t.name
        if src in example_inputs or src in current:
            g.add_node(f"output/{name}", "scale", [current.get(src, src)], [name])
        else:
            _rename(g, src, name)
            current[src] = name
        decl = []
        for axis, d in enumerate(t.shape):
            sym = None
            if axis == 0 and d == example.get("N"):
                sym = "N"
            elif t.rank == 3 and axis == 1:
                # tokens [N, T, C]: T follows the input size (H·W / patch²), C is fixed
                sym = tokens_sym or f"T_{name}"
                tokens_sym = None
            elif t.rank == 3:
                sym = None
            elif axis == 2 and d == example.get("H"):
                sym = "H"
            elif axis == 3 and d == example.get("W"):
                sym = "W"
            elif axis >= 2 and d in by_value and by_value[d] != "N":
                sym = by_value[d]
            spatial = axis >= 2 and t.rank != 3
            decl.append(sym if sym else (f"{name}_d{axis}" if spatial else int(d)))
        g.output(name, decl)


def _rename(g, old, new):
    if old == new:
        return
    if new in g._producer:
        raise ExportError(f"output name {new!r} clashes with a tensor of the graph")
    g._producer[new] = g._producer.pop(old)
    for n in g.nodes:
        n["inputs"] = [new if x == old else x for x in n["inputs"]]
        n["outputs"] = [new if x == old else x for x in n["outputs"]]
