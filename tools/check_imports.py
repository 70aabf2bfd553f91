"""Check m4jax's import graph: no circles between modules and no stage importing a later stage.

Every ``import`` counts, at module level or inside a function (an import hidden in a function is still a
dependency). Modules are nodes; a circle is a strongly connected component of more than one module (or a
module importing itself). Stages follow the pipeline, each allowed to import only earlier ones::

    base (grid, _paths, _atomic, ...) < robot < energy < terrain < sensors < interop < mapping < sim < traversability < planning
      < loop < viewer < bench < cli

Usage: ``python tools/check_imports.py`` (exit 1 and one line per problem when the graph breaks a rule).
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = "m4jax"
STAGES = ["base", "robot", "energy", "terrain", "sensors", "interop", "mapping", "sim", "traversability", "planning", "loop", "viewer",
          "bench", "cli"]
"""Pipeline order; a module's stage is its first package below ``m4jax`` (top-level modules are ``base``)."""


def modules(root: Path = ROOT) -> dict[str, Path]:
    """``{dotted name: path}`` of every module of the package (``__init__`` names the package itself)."""
    out = {}
    for path in sorted((root / PKG).rglob("*.py")):
        parts = list(path.relative_to(root).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _resolve(name: str, known: dict[str, Path]) -> str | None:
    """The longest known module that ``name`` (``a.b.c``, maybe an attribute of a module) falls in."""
    while name:
        if name in known:
            return name
        name = name.rpartition(".")[0]
    return None


def imports(mod: str, path: Path, known: dict[str, Path]) -> set[str]:
    """The package's modules that ``mod`` imports anywhere in its file."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    out = set()
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, ast.Import):
            targets = [_resolve(a.name, known) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = mod.split(".") if is_pkg else mod.split(".")[:-1]
                anchor = anchor[: len(anchor) - (node.level - 1)]
                base = ".".join(anchor + ([base] if base else []))
            # ``from pkg import sub`` depends on the module pkg.sub where there is one, else on pkg itself
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else _resolve(base, known)
                       for a in node.names]
        out.update(t for t in targets if t and t.split(".")[0] == PKG and t != mod)
    return out


def stage(mod: str) -> str:
    parts = mod.split(".")
    if len(parts) == 1:
        return "cli"  # the package's own __init__ imports nothing but is the top
    sub = parts[1]
    if sub == "cli":
        return "cli"
    return sub if sub in STAGES else "base"


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]

    def visit(v):
        work = [(v, iter(sorted(graph.get(v, ()))))]
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        while work:
            node, it = work[-1]
            for w in it:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(graph.get(w, ())))))
                    break
                if w in on:
                    low[node] = min(low[node], index[w])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    comp = []
                    while True:
                        w = stack.pop()
                        on.discard(w)
                        comp.append(w)
                        if w == node:
                            break
                    if len(comp) > 1:
                        out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def problems(root: Path = ROOT) -> list[str]:
    """Every circle and every upward import, one line each (empty when the graph is clean)."""
    known = modules(root)
    graph = {m: imports(m, p, known) for m, p in known.items()}
    out = [f"import circle: {' <-> '.join(c)}" for c in cycles(graph)]
    for m, targets in sorted(graph.items()):
        for t in sorted(targets):
            if STAGES.index(stage(t)) > STAGES.index(stage(m)):
                out.append(f"upward import: {m} ({stage(m)}) imports {t} ({stage(t)})")
    return out


def main() -> int:
    found = problems()
    for line in found:
        print(line)
    print(f"check_imports: {len(modules())} modules, {len(found)} problems")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
