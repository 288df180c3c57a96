"""A float64 PyTorch interpreter of depthc model files, driven by the op table: every node is
evaluated with ``OPS[op].ref``. ``run_graph.py`` is its command line; the fixture generator and the
exporter's tests use it for expectations.
"""

import json
from collections import deque

import numpy as np
import torch

from .graph import FORMAT, FORMAT_VERSION, GRAPH_KEY
from .optable import OPS


class RunError(RuntimeError):
    pass


def topo_order(doc):
    producer = {i["name"]: None for i in doc["inputs"]}
    for n in doc["nodes"]:
        for t in n["outputs"]:
            if t in producer:
                raise RunError(f"tensor {t!r} produced twice")
            producer[t] = n["name"]
    for n in doc["nodes"]:
        for t in n["inputs"]:
            if t not in producer:
                raise RunError(f"{n['name']}: reads {t!r}, which nothing produces")
    pending = {n["name"]: {producer[t] for t in n["inputs"] if producer.get(t)} for n in doc["nodes"]}
    by_name = {n["name"]: n for n in doc["nodes"]}
    users = {name: [] for name in by_name}
    for name, deps in pending.items():
        for d in deps:
            users[d].append(name)
    ready = deque(name for name, deps in pending.items() if not deps)
    order = []
    while ready:
        name = ready.popleft()
        order.append(by_name[name])
        for u in users[name]:
            pending[u].discard(name)
            if not pending[u]:
                ready.append(u)
    if len(order) != len(by_name):
        raise RunError("the graph has a cycle")
    return order


def run_node(node, env, params):
    d = OPS.get(node["op"])
    if d is None:
        raise RunError(f"{node['name']}: unknown op {node['op']!r}")
    a = d.filled(node.get("attrs", {}))
    p = {role: params[name] for role, name in node.get("params", {}).items()}
    xs = [env[t] for t in node["inputs"]]
    try:
        return d.ref(xs, a, p)
    except Exception as e:  # name the node: a bare torch error says nothing about where it came from
        raise RunError(f"node {node['name']!r} ({node['op']}): {e}") from e


class Model:
    """A model document + tensors, callable on a dict of numpy / torch inputs."""

    def __init__(self, doc, tensors, metadata=None, dtype=torch.float64):
        if doc.get("format") != FORMAT or doc.get("format_version") != FORMAT_VERSION:
            raise RunError(f"not a {FORMAT} v{FORMAT_VERSION} document")
        self.doc, self.tensors, self.metadata, self.dtype = doc, tensors, metadata or {}, dtype
        names = {name for n in doc["nodes"] for name in n.get("params", {}).values()}
        self.params = {k: torch.from_numpy(np.asarray(tensors[k], dtype=np.float32)).to(dtype) for k in names}
        self.order = topo_order(doc)

    @classmethod
    def load(cls, path, dtype=torch.float64):
        from safetensors import safe_open

        with safe_open(path, "np") as f:
            metadata = f.metadata() or {}
            tensors = {k: f.get_tensor(k) for k in f.keys()}
        if GRAPH_KEY not in metadata:
            raise RunError(f"{path}: no {GRAPH_KEY!r} metadata")
        return cls(json.loads(metadata[GRAPH_KEY]), tensors, metadata, dtype)

    def __call__(self, inputs):
        env = {}
        for spec in self.doc["inputs"]:
            if spec["name"] not in inputs:
                raise RunError(f"missing input {spec['name']!r}")
            env[spec["name"]] = torch.as_tensor(np.asarray(inputs[spec["name"]], dtype=np.float32)).to(self.dtype)
        with torch.no_grad():
            for node in self.order:
                for t, v in zip(node["outputs"], run_node(node, env, self.params)):
                    env[t] = v
        return {o["name"]: env[o["name"]] for o in self.doc["outputs"]}
