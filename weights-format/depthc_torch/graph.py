"""Builder for depthc model files (SPEC.md, format version 1).

    g = Graph(provenance={...})
    x = g.input("sparse_depth", ["N", 1, "H", "W"])
    w = g.param("conv1.weight", array)              # registers an f32 tensor, returns its name
    y = g.add_node("conv1", "conv2d", [x], ["y"], attrs={"padding": [1, 1]}, params={"weight": w})
    g.output("y", ["N", 8, "H", "W"])
    g.write("model.safetensors")

``add_node`` checks the op, attribute names and parameter roles against the op table (optable.py), and
``write`` checks the whole graph (one producer per tensor, no dangling edge, outputs produced).
"""

import json

import numpy as np

from .optable import OpError, check_node

FORMAT = "depthc-graph"
FORMAT_VERSION = 1
GRAPH_KEY = "depthc.graph"

class GraphError(ValueError):
    pass


def _json_value(v):
    """Attributes as plain JSON values (ints stay ints, floats become Python floats)."""
    if isinstance(v, (list, tuple)):
        return [_json_value(e) for e in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        return float(v)
    return v


class Graph:
    def __init__(self, provenance):
        self.provenance = dict(provenance)
        self.inputs = []
        self.outputs = []
        self.nodes = []
        self.params = {}          # tensor name -> float32 array
        self._producer = {}       # tensor name -> node name or "<input>"
        self._node_names = set()

    # --- declarations ----------------------------------------------------------------------------

    def input(self, name, shape, dtype="f32"):
        self._produce(name, "<graph input>")
        self.inputs.append({"name": name, "dtype": dtype, "shape": list(shape)})
        return name

    def output(self, name, shape, dtype="f32"):
        self.outputs.append({"name": name, "dtype": dtype, "shape": list(shape)})
        return name

    def param(self, name, array):
        """Register a parameter tensor (stored as f32) and return its name. Registering the same
        name twice is allowed only with identical contents (shared weights)."""
        arr = np.ascontiguousarray(np.asarray(array, dtype=np.float32))
        if name in self.params:
            if self.params[name].shape != arr.shape or not np.array_equal(self.params[name], arr):
                raise GraphError(f"parameter {name!r} registered twice with different contents")
        else:
            self.params[name] = arr
        return name

    def add_node(self, name, op, inputs, outputs, attrs=None, params=None):
        """Append a node; returns its output name (one output) or the tuple of output names."""
        if name in self._node_names:
            raise GraphError(f"node name {name!r} used twice")
        attrs = {k: _json_value(v) for k, v in (attrs or {}).items()}
        params = dict(params or {})
        try:
            check_node(name, op, len(inputs), len(outputs), attrs, params)
        except OpError as e:
            raise GraphError(str(e)) from None
        for role, tensor in params.items():
            if tensor not in self.params:
                raise GraphError(f"node {name!r} ({op}): parameter {role} -> {tensor!r} not registered")
        for t in outputs:
            self._produce(t, name)
        self._node_names.add(name)
        node = {"name": name, "op": op, "inputs": list(inputs), "outputs": list(outputs)}
        if attrs:
            node["attrs"] = attrs
        if params:
            node["params"] = params
        self.nodes.append(node)
        return outputs[0] if len(outputs) == 1 else tuple(outputs)

    def _produce(self, tensor, by):
        if tensor in self._producer:
            raise GraphError(f"tensor {tensor!r} produced by {self._producer[tensor]!r} and by {by!r}")
        if tensor in self.params:
            raise GraphError(f"tensor {tensor!r} is also a parameter name")
        self._producer[tensor] = by

    # --- output ----------------------------------------------------------------------------------

    def validate(self):
        for node in self.nodes:
            for t in node["inputs"]:
                if t not in self._producer:
                    raise GraphError(f"node {node['name']!r} reads {t!r}, which nothing produces")
        for o in self.outputs:
            if o["name"] not in self._producer:
                raise GraphError(f"graph output {o['name']!r} is not produced by anything")
        used = {t for n in self.nodes for t in n.get("params", {}).values()}
        unused = set(self.params) - used
        if unused:
            raise GraphError(f"parameters not used by any node: {sorted(unused)}")

    def document(self):
        self.validate()
        return {
            "format": FORMAT,
            "format_version": FORMAT_VERSION,
            "provenance": self.provenance,
            "inputs": self.inputs,
            "outputs": self.outputs,
            "nodes": self.nodes,
        }

    def to_json(self):
        return json.dumps(self.document())

    def write(self, path, extra_tensors=None, extra_metadata=None):
        """Write the model file; ``extra_tensors`` (f32) and ``extra_metadata`` (strings) are added
        beside the graph (fixtures use them)."""
        tensors = dict(self.params)
        for k, v in (extra_tensors or {}).items():
            if k in tensors:
                raise GraphError(f"extra tensor {k!r} clashes with a parameter")
            tensors[k] = np.ascontiguousarray(np.asarray(v, dtype=np.float32))
        metadata = {GRAPH_KEY: self.to_json()}
        for k, v in (extra_metadata or {}).items():
            metadata[k] = v if isinstance(v, str) else json.dumps(v)
        save_safetensors(path, tensors, metadata)


def save_safetensors(path, tensors, metadata):
    """Write a safetensors file with a deterministic header (sorted keys, tensors in name order), so
    that regenerated files are byte-identical. Layout: u64 LE header size, JSON header padded with
    spaces to a multiple of 8 bytes, then the little-endian f32 data."""
    header = {"__metadata__": {k: metadata[k] for k in sorted(metadata)}}
    offset = 0
    blobs = []
    for name in sorted(tensors):
        arr = np.ascontiguousarray(tensors[name], dtype="<f4")
        data = arr.tobytes()
        header[name] = {"dtype": "F32", "shape": list(arr.shape), "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    head = json.dumps(header, separators=(",", ":")).encode("utf-8")
    head += b" " * (-len(head) % 8)
    with open(path, "wb") as f:
        f.write(len(head).to_bytes(8, "little"))
        f.write(head)
        for data in blobs:
            f.write(data)


def read(path):
    """Return ``(graph document, {tensor name: np.ndarray}, metadata)`` of a depthc model file."""
    from safetensors import safe_open

    with safe_open(path, "np") as f:
        metadata = f.metadata() or {}
        tensors = {k: f.get_tensor(k) for k in f.keys()}
    if GRAPH_KEY not in metadata:
        raise GraphError(f"{path}: no {GRAPH_KEY!r} metadata")
    doc = json.loads(metadata[GRAPH_KEY])
    if doc.get("format") != FORMAT or doc.get("format_version") != FORMAT_VERSION:
        raise GraphError(f"{path}: not a {FORMAT} v{FORMAT_VERSION} document")
    return doc, tensors, metadata
