"""``python tools/kernel_ab.py``: an interleaved A/B run of ``"tiles"`` kernel options and schedules on one
generated map (a tuning harness, not part of the package).

A config is ``[name, kernel_overrides, schedule]``. ``kernel_overrides`` replace fields of
``m4jax.planning.solve.KERNEL_DEFAULT`` (a :class:`m4jax.planning.solve.KernelOptions`, say ``{"depth": 3}``);
``schedule`` holds :func:`m4jax.planning.solve.solve_tiles` keywords (``tile``, ``local_rounds``, ``batch``; unset
ones take the GPU defaults ``tiles.GPU_TILE`` / ``GPU_LOCAL_ROUNDS``). Every solve goes through ``solve_tiles``
with the config's options as its static argument, so each config is its own program.

Two phases, because the GPU kernel's first compile takes minutes and a compile uses one core:

1. compile: one process per config (and per schedule's XLA reference), all at once, each filling JAX's persistent
   compilation cache (``--cache-dir``, default ``$JAX_COMPILATION_CACHE_DIR`` or ``~/.cache/m4jax/jax``);
2. time: this process solves the configs in turn, ``rounds`` times over, ``reps`` solves each (median), so
   drift in the machine hits every config alike. Each value array is compared bit for bit with the XLA path's
   (``kernel=False``, same tile and rounds) and the batches are counted.

Off a GPU the kernel is not used (``solve_tiles`` runs the XLA path), so only schedules differ there.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # this checkout's m4jax, also in the compile processes

from m4jax.bench._report import machine, markdown_table, parse_config, write_section  # noqa: E402

DEFAULT_CONFIGS = [
    ["default", {}, {}],
    ["tile 16, 1 round", {}, {"tile": 16, "local_rounds": 1}],
    ["tile 24, 1 round", {}, {"tile": 24, "local_rounds": 1}],
    ["tile 24, 2 rounds", {}, {"tile": 24, "local_rounds": 2}],
    ["depth 3", {"depth": 3}, {}],
]
SCHEDULE_KEYS = ("tile", "local_rounds", "batch")


@dataclasses.dataclass
class Config:
    """Interleaved A/B of ``"tiles"`` kernel options and schedules (``python tools/kernel_ab.py``)."""

    configs: str = ""
    """JSON list of ``[name, kernel_overrides, schedule]``, inline or a file path; empty = DEFAULT_CONFIGS."""
    size: int = 1024
    """Side of the generated square map, cells (the planner benchmark's map of that size)."""
    rounds: int = 3
    """Passes over the configs in the timing phase."""
    reps: int = 30
    """Timed solves per config per pass (median)."""
    parallel: bool = True
    """Compile every config in its own process first (off: compile in the timing process, one after another)."""
    compile_timeout_s: float = 900.0
    """Stop waiting for the compile processes after this long (a config not compiled by then is reported, not
    timed)."""
    cache_dir: str = ""
    """JAX's persistent compilation cache; empty = $JAX_COMPILATION_CACHE_DIR or ~/.cache/m4jax/jax."""
    json_out: str | None = None
    """Also write every measured number to this JSON file."""
    out: str = "BENCHMARKS.md"
    """Markdown file whose ``kernel-ab-cpu`` / ``kernel-ab-gpu`` section is rewritten."""
    write: bool = True
    """Rewrite that section (off: print only)."""


def load_configs(text: str) -> list[list]:
    """Parse and check a config list (inline JSON or a path to a JSON file); ValueError names the problem."""
    if not text:
        return [list(c) for c in DEFAULT_CONFIGS]
    if not text.lstrip().startswith("[") and Path(text).is_file():
        text = Path(text).read_text()
    try:
        configs = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"--configs is not valid JSON: {err}") from None
    if not isinstance(configs, list) or not configs:
        raise ValueError("--configs must be a non-empty JSON list of [name, kernel_overrides, schedule]")
    from m4jax.planning.solve import KERNEL_DEFAULT

    names = set()
    for c in configs:
        if not (isinstance(c, list) and len(c) == 3 and isinstance(c[0], str) and isinstance(c[1], dict)
                and isinstance(c[2], dict)):
            raise ValueError(f"each config must be [name, kernel_overrides, schedule], got {c!r}")
        if c[0] in names:
            raise ValueError(f"config name {c[0]!r} appears twice")
        names.add(c[0])
        bad = [k for k in c[2] if k not in SCHEDULE_KEYS]
        bad += [k for k, v in c[2].items() if k in SCHEDULE_KEYS and not (isinstance(v, int) and v >= 1)]
        if bad:
            raise ValueError(f"config {c[0]!r}: schedule keys are {SCHEDULE_KEYS} with integers >= 1, got {c[2]!r}")
        unknown = [k for k in c[1] if k not in dataclasses.asdict(KERNEL_DEFAULT)]
        if unknown:
            raise ValueError(f"config {c[0]!r}: unknown kernel option(s) {unknown}")
        dataclasses.replace(KERNEL_DEFAULT, **c[1])  # ValueError for a bad value
    return configs


def _schedule(cfg_schedule: dict) -> dict:
    from m4jax.planning.solve import tiles

    return {"tile": cfg_schedule.get("tile", tiles.GPU_TILE),
            "local_rounds": cfg_schedule.get("local_rounds", tiles.GPU_LOCAL_ROUNDS),
            "batch": cfg_schedule.get("batch")}


def _solve(graph, config, kernel=None):
    """One solve of ``config`` through ``solve_tiles`` (its jit keys on the options); (value, batches)."""
    import jax

    from m4jax.planning.solve import KERNEL_DEFAULT, solve_tiles

    _, over, sched = config
    options = dataclasses.replace(KERNEL_DEFAULT, **over)
    return jax.block_until_ready(solve_tiles(*graph, max_iters=100_000, kernel=kernel, options=options,
                                             **_schedule(sched)))


def _graph(size: int):
    import jax
    import jax.numpy as jnp

    from m4jax.bench.planner import Config as PlannerConfig
    from m4jax.bench.planner import generated_case

    case = generated_case(size, PlannerConfig(), method="scan")  # building it must not compile the kernel
    return tuple(jax.device_put(jnp.asarray(x)) for x in (case.move, case.switch, case.goal_value))


def _use_cache(cache_dir: str) -> None:
    import jax

    Path(cache_dir).mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", cache_dir)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


def _jobs(configs) -> list[tuple[str, list, bool]]:
    """(label, config, is_xla_reference): each config, then one XLA reference per distinct schedule."""
    jobs = [(c[0], c, False) for c in configs]
    seen = []
    for c in configs:
        key = _schedule(c[2])
        if key not in seen:
            seen.append(key)
            jobs.append((f"xla {key}", ["xla", {}, c[2]], True))
    return jobs


def _worker(argv: list[str]) -> int:
    """``--worker INDEX SIZE CACHE_DIR CONFIGS_JSON``: compile one job into the cache, print one JSON line."""
    index, size, cache_dir, configs = int(argv[0]), int(argv[1]), argv[2], json.loads(argv[3])
    _use_cache(cache_dir)
    label, config, xla = _jobs(configs)[index]
    graph = _graph(size)
    t0 = time.perf_counter()
    _, batches = _solve(graph, config, kernel=False if xla else None)
    print("KERNEL_AB " + json.dumps({"job": label, "first_s": time.perf_counter() - t0, "batches": int(batches)}),
          flush=True)
    return 0


def compile_all(configs, cfg: Config, cache_dir: str) -> dict:
    """Phase 1: every job in its own process at once. Returns ``{label: first-call seconds or status}``."""
    env = dict(os.environ, XLA_PYTHON_CLIENT_PREALLOCATE="false", JAX_COMPILATION_CACHE_DIR=cache_dir)
    procs = []
    for i, (label, _, _) in enumerate(_jobs(configs)):
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", str(i), str(cfg.size), cache_dir,
               json.dumps(configs)]
        procs.append((label, subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                              text=True)))
    deadline, out = time.monotonic() + cfg.compile_timeout_s, {}
    for label, p in procs:
        try:
            text, _ = p.communicate(timeout=max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.communicate()
            out[label] = "timed out"
            continue
        line = next((x for x in text.splitlines() if x.startswith("KERNEL_AB ")), None)
        out[label] = json.loads(line[10:])["first_s"] if line else f"failed: {text.strip().splitlines()[-1:]}"
    return out


def time_all(configs, cfg: Config, graph, compiled: dict | None = None) -> dict:
    """Phase 2: configs in turn, ``rounds`` passes of ``reps`` solves; bit-compared with the XLA path.

    A job whose compile process failed or timed out (a string in ``compiled``) is skipped rather than compiled
    here: one slow compile must not eat a time-limited run. Its row list stays empty."""
    compiled = compiled or {}
    refs, rows = {}, {c[0]: [] for c in configs}
    for label, config, xla in _jobs(configs):
        if xla and not isinstance(compiled.get(label), str):
            v, b = _solve(graph, config, kernel=False)
            refs[json.dumps(_schedule(config[2]), sort_keys=True)] = (np.asarray(v), int(b))
    for _ in range(cfg.rounds):
        for c in configs:
            if isinstance(compiled.get(c[0]), str):
                continue
            t0 = time.perf_counter()
            v, b = _solve(graph, c)
            first = time.perf_counter() - t0
            ts = []
            for _ in range(cfg.reps):
                t0 = time.perf_counter()
                _solve(graph, c)
                ts.append(time.perf_counter() - t0)
            ref, ref_b = refs.get(json.dumps(_schedule(c[2]), sort_keys=True), (None, None))
            rows[c[0]].append({"ms": 1e3 * float(np.median(ts)), "min_ms": 1e3 * float(np.min(ts)),
                               "first_s": first, "batches": int(b), "xla_batches": ref_b,
                               "identical": None if ref is None else bool(np.array_equal(np.asarray(v), ref))})
    return rows


def report(configs, rows: dict, compiled: dict, cfg: Config, backend: str) -> str:
    head = ["config", "kernel options", "schedule", "ms (median of passes)", "per pass", "min ms", "batches",
            "µs a batch", "identical to XLA path", "first call s"]
    body = []
    for name, over, sched in configs:
        r = rows[name]
        s = _schedule(sched)
        where = f"tile {s['tile']}, {s['local_rounds']} round(s), batch {s['batch'] or 'auto'}"
        opts = json.dumps(over) if over else "default"
        if not r:  # its compile failed or timed out: not timed
            body.append([name, opts, where, "not timed", "", "", "", "", "", compiled.get(name, "")])
            continue
        ms = float(np.median([x["ms"] for x in r]))
        first = compiled.get(name, r[0]["first_s"])
        same = [x["identical"] for x in r]
        body.append([name, opts, where, f"{ms:.3f}", ", ".join(f"{x['ms']:.3f}" for x in r),
                     f"{min(x['min_ms'] for x in r):.3f}", r[0]["batches"], f"{1e3 * ms / max(r[0]['batches'], 1):.1f}",
                     "no reference" if None in same else "yes" if all(same) else "NO",
                     f"{first:.1f}" if isinstance(first, float) else first])
    return "\n".join([
        f"Machine: {machine()}", "",
        f"Interleaved A/B on the generated {cfg.size}² map of the planner benchmark (two modes): {cfg.rounds} passes "
        f"over the configs, {cfg.reps} solves each (median), through `solve_tiles`. 'first call s' is the "
        "compile (a process per config, side by side" + ("" if cfg.parallel else "; here one after another") +
        "). " + ("The Pallas kernel runs on this GPU." if backend == "gpu" else
                 "No GPU: the XLA path runs, so only schedules differ."), "",
        markdown_table(head, body), "",
        f"Command: `python tools/kernel_ab.py --size {cfg.size} --rounds {cfg.rounds} --reps {cfg.reps}"
        + (" --configs ...`" if cfg.configs else "`") + "."])


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--worker"]:
        return _worker(argv[1:])
    # Before JAX touches the GPU: this process must not take most of its memory while the compile processes run.
    os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")
    cfg = parse_config(Config, argv, "python tools/kernel_ab.py")
    try:
        configs = load_configs(cfg.configs)
        if cfg.size < 8 or cfg.rounds < 1 or cfg.reps < 1:
            raise ValueError(f"--size must be >= 8 and --rounds, --reps >= 1, got {cfg.size}, {cfg.rounds}, {cfg.reps}")
    except (ValueError, OSError) as err:
        print(f"kernel_ab: {err}", file=sys.stderr)
        return 2
    cache_dir = cfg.cache_dir or os.environ.get("JAX_COMPILATION_CACHE_DIR") or str(Path.home() / ".cache/m4jax/jax")
    compiled = {}
    if cfg.parallel:
        t0 = time.perf_counter()
        compiled = compile_all(configs, cfg, cache_dir)
        print(f"[kernel-ab] compile phase {time.perf_counter() - t0:.0f} s: {compiled}", flush=True)
    import jax

    _use_cache(cache_dir)
    rows = time_all(configs, cfg, _graph(cfg.size), compiled)
    body = report(configs, rows, compiled, cfg, jax.default_backend())
    print(body)
    if cfg.json_out:
        Path(cfg.json_out).write_text(json.dumps({"machine": machine(), "configs": configs, "compiled": compiled,
                                                  "rows": rows}, indent=1))
    if cfg.write:
        key = f"kernel-ab-{'cpu' if jax.default_backend() == 'cpu' else 'gpu'}"
        print(f"wrote section {key} of {write_section(key, body, cfg.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
