"""The install: the lock pins one tested set inside the package's ranges, and a broken pair is a clear error."""

import tomllib
from importlib import metadata
from pathlib import Path

from packaging.requirements import Requirement
from packaging.version import Version

from m4jax.sim._mjx import version_problem

ROOT = Path(__file__).resolve().parents[1]


def _lock() -> dict[str, str]:
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, _, version = line.partition("==")
            assert version, f"constraints.txt: {line!r} is not an exact pin"
            pins[name.lower().replace("_", "-")] = version
    return pins


def _requirements() -> list[Requirement]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    return [Requirement(r) for r in project["dependencies"] + project["optional-dependencies"]["dev"]]


def test_lock_pins_every_requirement_inside_its_range():
    pins = _lock()
    for req in _requirements():
        name = req.name.lower().replace("_", "-")
        assert name in pins, f"constraints.txt has no pin for {name}"
        assert req.specifier.contains(Version(pins[name]), prereleases=True), (name, pins[name], str(req))
    assert pins["mujoco"] == pins["mujoco-mjx"] and pins["jax"] == pins["jaxlib"]
    assert version_problem(pins["mujoco"], pins["mujoco-mjx"], pins["jax"], pins["jaxlib"]) is None


def test_ranges_exclude_the_pair_that_broke():
    reqs = {r.name: r.specifier for r in _requirements()}
    assert not (reqs["mujoco"].contains("4.1.0") and reqs["mujoco-mjx"].contains("3.17.0"))


def test_version_problem_names_both_versions_and_the_fix():
    msg = version_problem("4.1.0", "3.17.0", "0.10.2", "0.10.2")
    assert "mujoco 4.1.0" in msg and "mujoco-mjx 3.17.0" in msg and "constraints.txt" in msg
    assert version_problem("3.17.0", "3.17.0", "0.10.2", "0.10.2") is None
    assert version_problem("3.3.7", "3.3.7.dev0", "0.11.2", "0.11.2") is None  # dev tags of one release
    assert "jaxlib 0.9.0" in version_problem("3.17.0", "3.17.0", "0.10.2", "0.9.0")
    assert "outside the range" in version_problem("3.17.0", "3.17.0", "0.6.2", "0.6.2")
    assert "not installed" in version_problem(None, "3.17.0", "0.10.2", "0.10.2")


def test_installed_set_passes_the_check():
    got = [metadata.version(n) for n in ("mujoco", "mujoco-mjx", "jax", "jaxlib")]
    assert version_problem(*got) is None, got


def test_mjx_import_prints_nothing():
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", "import m4jax.sim.env"], capture_output=True, text=True, check=True)
    assert "warp" not in out.stdout + out.stderr, out.stdout + out.stderr


def test_core_install_is_light():
    """The package's own dependencies leave out what nothing imports and what pulls a cloud SDK."""
    core = {Requirement(r).name for r in tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]}
    assert not core & {"orbax-checkpoint", "jaxtyping", "scikit-fmm", "flax"}
    sources = [p.read_text() for p in (ROOT / "m4jax").rglob("*.py")]
    assert not any("import orbax" in s or "from orbax" in s or "jaxtyping" in s for s in sources)


def test_the_command_keeps_jax_compiles_in_its_cache_unless_told_otherwise(tmp_path):
    """``m4jax._compile_cache.enable``: the user's own cache setting wins, ``M4JAX_COMPILE_CACHE=0`` turns it off, a
    folder that cannot be written leaves JAX as it is (a plan must not fail for a cache), and the default lives under
    ``$XDG_CACHE_HOME``. Each case in a fresh interpreter, since JAX reads its cache setting once."""
    import os
    import subprocess
    import sys

    code = ("import jax; from m4jax import _compile_cache as c; r = c.enable(); "
            "print(r, jax.config.jax_compilation_cache_dir)")

    def run(**env):
        base = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", "M4JAX_COMPILE_CACHE")}
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                             env={**base, "XDG_CACHE_HOME": str(tmp_path / "xdg"), **env})
        assert out.returncode == 0, out.stderr
        return out.stdout.split()

    default = str(tmp_path / "xdg" / "m4jax" / "jax")
    assert run() == [default, default] and os.path.isdir(default)
    assert run(M4JAX_COMPILE_CACHE="0") == ["None", "None"]
    assert run(JAX_COMPILATION_CACHE_DIR=str(tmp_path / "users")) == ["None", str(tmp_path / "users")]
    blocked = tmp_path / "file"
    blocked.write_text("not a folder")
    assert run(M4JAX_COMPILE_CACHE=str(blocked / "sub")) == ["None", "None"]
