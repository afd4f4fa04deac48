"""Test configuration: float64 on, single-threaded BLAS (see README, 'Performance'), and
one XLA compilation cache for the whole run."""

import os
import shutil
import tempfile

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

os.environ.setdefault("PJRT_NPROC", "1")  # one XLA CPU thread: see ehdjax._commands.environment

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

# equinox reads its check mode (EQX_ON_ERROR) once, at import: imported here, before any
# test sets the variable (a command's set-up called in-process does), every test of the
# run sees the mode the run started with, whatever ran before it.
import equinox  # noqa: E402, F401


import pytest  # noqa: E402

# The run's own XLA compilation cache, shared by every test module and by the xdist
# workers (they inherit the variable from the controller, which imports this first).
# Many modules compile the same programs (the paper scene on 41 nodes, a fit's programs
# for data of one shape), and each module's programs are dropped after it
# (``_release_compiled_programs``): the cache gives them back from disk in a fraction of
# a second instead of 5-20 s of XLA. What XLA compiles is the same either way, so no
# test's outcome depends on what ran before it (JAX writes an entry in place: a worker that
# reads one the other is writing warns and compiles it again). A fresh folder per run,
# never the user's ``~/.cache``, removed at the end by the process that made it.
if "EHDJAX_TEST_XLA_CACHE" not in os.environ:
    os.environ["EHDJAX_TEST_XLA_CACHE"] = tempfile.mkdtemp(prefix="ehdjax-tests-")
    _MADE_HERE = True
else:
    _MADE_HERE = False
jax.config.update("jax_compilation_cache_dir", os.environ["EHDJAX_TEST_XLA_CACHE"])
jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def pytest_unconfigure(config):
    if _MADE_HERE:
        shutil.rmtree(os.environ.pop("EHDJAX_TEST_XLA_CACHE"), ignore_errors=True)


@pytest.fixture(scope="module", autouse=True)
def _release_compiled_programs():
    """Drop JAX's in-memory compiled programs after each test module. Tests share
    compiled functions within a module; across the whole suite one process otherwise
    holds every program it ever compiled, and twice a full run crashed inside XLA's
    compiler late in the suite (tests/test_stress.py), while the same tests in smaller
    runs passed."""
    yield
    jax.clear_caches()
