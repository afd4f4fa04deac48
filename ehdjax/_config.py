"""float64 guard and thread settings.

ehdjax never flips ``jax_enable_x64`` at import (that would silently change every other
JAX user's dtypes in the process); its command-line entry points and the test suite turn
it on, and the API refuses to run in float32.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp


class Float32Error(RuntimeError):
    """ehdjax was called with JAX in float32 mode."""


def require_x64() -> None:
    """Raise a clear error unless JAX runs in float64."""
    if jnp.zeros(()).dtype != jnp.float64:
        raise Float32Error(
            "ehdjax needs float64: the gap spans nanometres to millimetres and the system "
            "is stiff. Turn it on before using JAX: "
            "jax.config.update('jax_enable_x64', True), or set JAX_ENABLE_X64=1."
        )


def configure_for_cli() -> None:
    """Settings for the command-line programs: float64, one thread, compile cache.

    Unless the user set them: dense linear algebra runs single-threaded
    (``OPENBLAS_NUM_THREADS=1``: threaded OpenBLAS made a 200x200 LU about 100x slower
    on a 2-core box), and so does XLA's CPU runtime (``PJRT_NPROC=1``, the size of its
    intra-op thread pool, read when JAX starts its CPU backend). The solver's operations
    are small (N ~ 200), and handing them between two threads cost more than it saved:
    the paper scene solved in 0.025 s on one thread against 0.029 s on two
    (``benchmarks/bench_forward.py``, its ``threads`` record). Sweeps still use every
    core, one JAX device each (``use_every_cpu_core``).
    """
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("PJRT_NPROC", "1")
    jax.config.update("jax_enable_x64", True)
    cache = os.environ.get(
        "EHDJAX_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "ehdjax", "jax")
    )
    if cache.lower() not in ("", "0", "off", "none"):
        try:
            os.makedirs(cache, exist_ok=True)
            jax.config.update("jax_compilation_cache_dir", cache)
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
        except OSError:
            pass  # an unwritable home only costs compile time


def use_every_cpu_core() -> None:
    """Expose each CPU core as its own JAX device (for sweeps), unless the user chose.

    A sweep shards its lanes over JAX devices; on a CPU JAX shows one device, and one
    solve uses one core (single-threaded dense algebra), so a 2-core laptop would idle a
    core. Effective only before JAX creates its CPU backend (at the first computation,
    not at import), which is why the ``ehdjax sweep`` command calls it first thing.
    """
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        cores = os.cpu_count() or 1
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={cores}".strip()
