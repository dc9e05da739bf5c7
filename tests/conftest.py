"""Suite-wide setup: float64, two host devices, one compilation cache, the tool marks.

Development: the fast loop is

    pytest -n 2 -m "not slow and not perf"

(under 2 minutes on 2 cores): the numerics (the NumPy reference, batch == single
runs on small cases, the dynamics against Pinocchio, RK4's order, the stop rules)
without the tests marked ``slow`` (subprocesses, the CLI, Hydra multiruns, several
processes, fuzzing, the notebook, the paper's runs, anything over about 3 s) or
``perf`` (HLO op counts, machine code, the kernel profile, the bench and its peers).
``bash .ci/run`` runs every test. The marks are registered in pyproject.toml, with
``--strict-markers``: a misspelt mark is an error.

JAX is set here (import jilc sets nothing). The session shares one persistent
compilation cache: the xdist workers and the CLI subprocesses of the tests inherit
its directory through the environment, so a program that several tests compile
(the paper preset, say) is compiled once per session. The cache only stores
executables; it changes no result.

A test marked ``needs("objdump", ...)`` runs where every tool named is on PATH.
Where one is missing it is skipped with the Debian package to install (``-ra``
lists the reason), and under ``CI=true`` it fails instead: .ci/run installs the
tools, so in CI a missing one is an error, not a silent skip.
"""

import os
import shutil
import tempfile

import pytest

_OWN_CACHE = "JAX_COMPILATION_CACHE_DIR" not in os.environ
if _OWN_CACHE:  # the controller (or a run without xdist) makes it; workers inherit it
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="jilc-test-xla-cache-")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

import jax  # noqa: E402

import jilc  # noqa: E402

jilc.use_host_devices(2)  # the sharding tests need two devices, whatever the core count
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
jax.config.update("jax_persistent_cache_min_compile_time_secs",
                  float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))

# The Debian package of each tool a test may need (what .ci/run installs).
TOOL_PACKAGES = {"objdump": "binutils", "as": "binutils", "llvm-mca": "llvm"}


def in_ci(environ=os.environ) -> bool:
    """Whether the suite runs in CI: the environment variable CI is "true" (or "1")."""
    return environ.get("CI", "").strip().lower() in ("true", "1")


def pytest_runtest_setup(item):
    """A test marked needs(*tools) is skipped, or under CI=true failed, where a tool is missing."""
    for mark in item.iter_markers("needs"):
        missing = [tool for tool in mark.args if shutil.which(tool) is None]
        if missing:
            packages = sorted({TOOL_PACKAGES.get(tool, tool) for tool in missing})
            why = f"needs {', '.join(missing)} (Debian: apt-get install {' '.join(packages)})"
            if in_ci():
                pytest.fail(f"{why}: missing with CI=true", pytrace=False)
            pytest.skip(why)


def pytest_unconfigure(config):
    if _OWN_CACHE and not hasattr(config, "workerinput"):
        shutil.rmtree(os.environ["JAX_COMPILATION_CACHE_DIR"], ignore_errors=True)
