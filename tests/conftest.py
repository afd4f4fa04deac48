"""Test configuration: float64 on, single-threaded BLAS (see README, 'Performance')."""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

os.environ.setdefault("PJRT_NPROC", "1")  # one XLA CPU thread: see ehdjax._config

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)
