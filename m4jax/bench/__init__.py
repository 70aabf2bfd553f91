"""``m4jax bench NAME``: benchmarks that print tables and rewrite their section of ``BENCHMARKS.md``.

``m4jax bench all [--quick] [--only a,b]`` runs every benchmark in one process, on whatever JAX backend is
present, and then rewrites the file's header: the machine, the package versions, the git commit, which
sections this run wrote, and an index of every section with the machine line of its table. Each
benchmark replaces only its own ``<!-- bench:NAME-cpu -->`` (or ``-gpu``) section, so a CPU run leaves the
GPU tables exactly as they were.

``--quick`` passes each benchmark its CI-sized options (:data:`QUICK_ARGS`): a few minutes on 2 CPU cores.
"""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
import time
import traceback
from pathlib import Path

from m4jax._atomic import write_text

BENCHES = ("planner", "mapping", "labels", "net", "energy", "loop")

QUICK_ARGS: dict[str, list[str]] = {
    "planner": ["--quick"],  # 256² and 512² generated maps + the four scenarios, 10 s limits, one repeat
    "mapping": ["--quick"],  # 10k and 100k points into a 200² map, clearing on and off
    "labels": ["--no-naive", "--repeat", "1"],  # label-config MJX rows + the C MuJoCo reference, once
    "net": ["--sizes", "200", "1000", "--repeat", "3"],  # skip the 2000² map
    "energy": ["--worlds", "2", "--no-scenarios"],  # two generated worlds, M4 and drone, closed loop
    "loop": ["--quick"],  # two 10 m x 6 m generated worlds, M4 and drone, sensed map
}
"""Per-benchmark options that ``m4jax bench all --quick`` passes (each benchmark's own flags)."""

VERSIONED = ("jax", "jaxlib", "numpy", "scipy", "mujoco", "mujoco-mjx", "flax", "optax")

_MARK = re.compile(r"<!-- bench:([\w.-]+) -->\n(.*?)\n<!-- /bench:\1 -->", re.S)


def sections(text: str) -> dict[str, str]:
    """``{key: body}`` of every ``<!-- bench:key -->`` section in a BENCHMARKS.md text, in file order."""
    return {m.group(1): m.group(2) for m in _MARK.finditer(text)}


def _machine_line(body: str) -> str:
    """The line of a section that names the machine its table comes from (every benchmark writes one)."""
    lines = body.splitlines()
    for line in lines:
        if line.startswith("Machine:"):
            return line.removeprefix("Machine:").strip()
    for line in lines:
        if "JAX " in line and (" on cpu " in line or " on gpu " in line):
            return line.strip()
    return "(no machine line)"


def versions() -> str:
    """One line of versions: Python and each package of :data:`VERSIONED` (or "not installed")."""
    import importlib.metadata as md

    out = [f"Python {sys.version.split()[0]}"]
    for name in VERSIONED:
        try:
            out.append(f"{name} {md.version(name)}")
        except md.PackageNotFoundError:
            out.append(f"{name} (not installed)")
    return ", ".join(out)


def _git_commit() -> str:
    try:
        res = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True, text=True, timeout=10,
                             cwd=Path(__file__).resolve().parent)
        return res.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def header(text: str, run: dict) -> str:
    """The header block of BENCHMARKS.md after an ``all`` run (``run``: command, machine, wrote, failed, ...)."""
    lines = [
        "# m4jax benchmarks",
        "",
        "Written by `m4jax bench ...`. Each section (between `bench:KEY` comment markers) is rewritten only by its "
        "own benchmark: `-cpu` sections by runs on a CPU (CI-sized with `--quick`), `-gpu` sections by runs on "
        "a GPU. Every table states its machine and sits beside its anchor (docs/anchors.md, or the target's "
        "number, with ratios).",
        "",
        f"Last `{run['command']}`: {run['date']}, {run['wall_s']:.0f} s, commit {run['commit']}.",
        f"- machine: {run['machine']}",
        f"- versions: {run['versions']}",
        f"- sections rewritten by that run: {', '.join(run['wrote']) or 'none'}"
        + (f"; FAILED: {', '.join(run['failed'])}" if run["failed"] else ""),
        "",
        "| section | measured on |",
        "|---|---|",
    ]
    lines += [f"| [{key}](#{key}) | {_machine_line(body)} |" for key, body in sections(text).items()]
    return "\n".join(lines) + "\n"


def write_header(path: str | Path, block: str) -> Path:
    """Replace everything before the first section marker of ``path`` with ``block``, atomically.

    The sections themselves are copied byte for byte.
    """
    if "<!-- bench:" in block:
        raise ValueError("the header must not contain a section marker")
    path = Path(path)
    text = path.read_text() if path.exists() else ""
    i = text.find("<!-- bench:")
    rest = text[i:] if i >= 0 else ""
    # An HTML anchor per section so the header's index links work on GitHub.
    rest = re.sub(r'<a id="[\w.-]+"></a>\n(?=<!-- bench:)', "", rest)
    rest = re.sub(r"(?m)^<!-- bench:([\w.-]+) -->$", r'<a id="\1"></a>\n<!-- bench:\1 -->', rest)
    write_text(path, block.rstrip() + "\n\n" + rest)
    return path


def _usage() -> str:
    return (f"usage: m4jax bench {{{'|'.join(BENCHES)}}} [options]   (m4jax bench NAME --help)\n"
            f"       m4jax bench all [--quick] [--only {','.join(BENCHES)}]   every benchmark, then the header")


def _run_all(argv: list[str], path: str = "BENCHMARKS.md") -> int:
    quick, only = False, list(BENCHES)
    it = iter(argv)
    for arg in it:
        if arg == "--quick":
            quick = True
        elif arg == "--only" or arg.startswith("--only="):
            value = arg.split("=", 1)[1] if "=" in arg else next(it, "")
            only = [n for n in value.split(",") if n]
            bad = [n for n in only if n not in BENCHES]
            if bad or not only:
                print(f"m4jax bench all: --only takes a comma list of {', '.join(BENCHES)}, got {value!r}", file=sys.stderr)
                return 2
        else:
            print(f"m4jax bench all: unknown option {arg!r} (options go to one benchmark: m4jax bench NAME ...)\n"
                  f"{_usage()}", file=sys.stderr)
            return 2
    from m4jax.bench._report import machine

    before = sections(Path(path).read_text()) if Path(path).exists() else {}
    t0 = time.perf_counter()
    wrote, failed, code = [], [], 0
    for name in only:
        args = QUICK_ARGS[name] if quick else []
        print(f"[bench all] {name} {' '.join(args)}".rstrip(), flush=True)
        try:
            rc = int(importlib.import_module(f"m4jax.bench.{name}").main(list(args)) or 0)
        except Exception:  # one broken benchmark must not lose the others' tables
            traceback.print_exc()
            rc = 1
        if rc:
            failed.append(name)
            code = max(code, rc)
    after = sections(Path(path).read_text()) if Path(path).exists() else {}
    wrote = [k for k, body in after.items() if before.get(k) != body]
    run = {
        "command": "m4jax bench all" + (" --quick" if quick else "") + ("" if only == list(BENCHES) else f" --only {','.join(only)}"),
        "date": time.strftime("%Y-%m-%d %H:%M %Z"), "wall_s": time.perf_counter() - t0, "commit": _git_commit(),
        "machine": machine(), "versions": versions(), "wrote": wrote, "failed": failed,
    }
    text = Path(path).read_text() if Path(path).exists() else ""
    write_header(path, header(text, run))
    print(f"[bench all] wrote {path}: header + {', '.join(wrote) or 'no sections'}"
          + (f"; failed: {', '.join(failed)}" if failed else ""), flush=True)
    return code


def main(argv: list[str] | None = None) -> int:
    """``m4jax bench NAME [options]`` or ``m4jax bench all [--quick] [--only a,b]``; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name == "all":
        return _run_all(rest)
    if name not in BENCHES:
        print(f"m4jax bench: unknown benchmark {name!r}; choose from {', '.join(BENCHES)} or all", file=sys.stderr)
        return 2
    return int(importlib.import_module(f"m4jax.bench.{name}").main(rest) or 0)
