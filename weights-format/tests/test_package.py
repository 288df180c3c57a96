"""The package's shape (issue 22): no import cycle among the modules of ``depthc_torch`` and
``depthc_models`` (imports inside functions count too: a lazy import is still a dependency), no
file under ``weights-format/`` edits the import path, and every module imports.
"""

import ast
import importlib
import os
import re
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
WF = os.path.dirname(HERE)
PACKAGES = ("depthc_torch", "depthc_models")


def package_modules():
    """``{dotted name: path}`` of every module of the two packages."""
    mods = {}
    for pkg in PACKAGES:
        for dirpath, dirnames, files in os.walk(os.path.join(WF, pkg)):
            dirnames[:] = [d for d in dirnames if d != "__pycache__"]
            for f in files:
                if f.endswith(".py"):
                    rel = os.path.relpath(os.path.join(dirpath, f), WF)[:-3].replace(os.sep, ".")
                    mods[rel[: -len(".__init__")] if rel.endswith(".__init__") else rel] = os.path.join(dirpath, f)
    return mods


def import_edges(mods):
    """``{module: {module it imports}}`` within the packages. ``from P import X`` is an edge to
    ``P.X`` when that is a module, else to ``P``. A package's own ``__init__`` is left out of its
    submodules' edges: Python imports a parent before its children whatever the code says."""
    edges = {}
    for name, path in mods.items():
        is_pkg = path.endswith("__init__.py")
        base = name if is_pkg else name.rsplit(".", 1)[0]
        targets = set()
        for node in ast.walk(ast.parse(open(path).read(), path)):
            if isinstance(node, ast.Import):
                targets.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    parts = base.split(".")
                    parent = ".".join(parts[: len(parts) - node.level + 1])
                    src = f"{parent}.{node.module}" if node.module else parent
                else:
                    src = node.module
                for a in node.names:
                    targets.add(f"{src}.{a.name}" if f"{src}.{a.name}" in mods else src)
        found = set()
        for t in targets:
            while t and t not in mods:  # import a.b.c of a module a.b: the module
                t = t.rpartition(".")[0]
            if t and t != name and not name.startswith(t + "."):
                found.add(t)
        edges[name] = found
    return edges


def find_cycle(edges):
    """One cycle as a list of modules, or None (depth-first search, three colours)."""
    state, stack = {}, []

    def visit(n):
        state[n] = 1
        stack.append(n)
        for m in sorted(edges.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state:
                c = visit(m)
                if c:
                    return c
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(edges):
        if n not in state:
            c = visit(n)
            if c:
                return c
    return None


class PackageShape(unittest.TestCase):
    def test_no_import_cycle(self):
        cycle = find_cycle(import_edges(package_modules()))
        self.assertIsNone(cycle, f"import cycle: {' -> '.join(cycle or [])}")

    def test_the_cycle_finder_finds_a_planted_cycle(self):
        # the check above must be able to fail
        edges = import_edges(package_modules())
        edges["depthc_torch.graph"] = set(edges["depthc_torch.graph"]) | {"depthc_torch.export"}
        self.assertIsNotNone(find_cycle(edges))
        self.assertIn("depthc_torch.optable", import_edges(package_modules())["depthc_torch.graph"])

    def test_no_file_edits_the_import_path(self):
        pattern = re.compile(r"\bsys\.path\s*(\.\s*(insert|append|extend|remove)\b|\[[^\]]*\]\s*=|\+=|=[^=])")
        bad = []
        for dirpath, dirnames, files in os.walk(WF):
            dirnames[:] = [d for d in dirnames if d not in ("__pycache__", "build")]
            for f in files:
                if f.endswith(".py"):
                    p = os.path.join(dirpath, f)
                    for i, line in enumerate(open(p), 1):
                        if pattern.search(line) and os.path.abspath(p) != os.path.abspath(__file__):
                            bad.append(f"{os.path.relpath(p, WF)}:{i}: {line.strip()}")
        self.assertEqual(bad, [], "files that edit sys.path")

    def test_every_module_imports(self):
        for name in sorted(package_modules()):
            with self.subTest(module=name):
                importlib.import_module(name)


if __name__ == "__main__":
    unittest.main()
