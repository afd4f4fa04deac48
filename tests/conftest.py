"""Test configuration: float64 on, single-threaded BLAS (see README, 'Performance')."""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

os.environ.setdefault("PJRT_NPROC", "1")  # one XLA CPU thread: see ehdjax._commands.environment

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)


import pytest  # noqa: E402


@pytest.fixture(scope="module", autouse=True)
def _release_compiled_programs():
    """Drop JAX's in-memory compiled programs after each test module. Tests share
    compiled functions within a module; across the whole suite one process otherwise
    holds every program it ever compiled, and twice a full run crashed inside XLA's
    compiler late in the suite (tests/test_stress.py), while the same tests in smaller
    runs passed."""
    yield
    jax.clear_caches()
