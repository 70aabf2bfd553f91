"""``m4jax bench NAME``: benchmarks that print tables and rewrite their section of ``BENCHMARKS.md``."""

from __future__ import annotations

import importlib
import sys

BENCHES = ("planner", "mapping", "labels", "net")


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(f"usage: m4jax bench {{{'|'.join(BENCHES)}|all}} [options]   (m4jax bench NAME --help)")
        return 0
    name, rest = argv[0], argv[1:]
    names = BENCHES if name == "all" else (name,)
    if name != "all" and name not in BENCHES:
        print(f"m4jax bench: unknown benchmark {name!r}; choose from {', '.join(BENCHES)} or all", file=sys.stderr)
        return 2
    code = 0
    for n in names:
        module = importlib.import_module(f"m4jax.bench.{n}")
        code = max(code, int(module.main(rest) or 0))
    return code
