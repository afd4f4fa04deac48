"""float64 guard: ehdjax refuses to run in float32.

ehdjax never flips ``jax_enable_x64`` at import (that would silently change every other
JAX user's dtypes in the process); its command-line entry points and the test suite turn
it on, and the API refuses to run in float32. JAX is imported inside the function, so
that importing this module starts nothing.
"""

from __future__ import annotations


class Float32Error(RuntimeError):
    """ehdjax was called with JAX in float32 mode."""


def require_x64() -> None:
    """Raise a clear error unless JAX runs in float64.

    Asks for the dtype JAX gives a float64 request (float32 unless x64 is on) instead of
    making an array: that would compile and run a program, 40 ms of a warm command.
    """
    import jax
    import numpy as np

    if jax.dtypes.canonicalize_dtype(np.float64) != np.float64:
        raise Float32Error(
            "ehdjax needs float64: the gap spans nanometres to millimetres and the system "
            "is stiff. Turn it on before using JAX: "
            "jax.config.update('jax_enable_x64', True), or set JAX_ENABLE_X64=1."
        )
