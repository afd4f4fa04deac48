"""Scene parameters as float64 arrays, checked where they are concrete: ``SceneError``
names the part and the value of an impossible one."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from .precision import require_x64


class SceneError(ValueError):
    """A physically impossible scene parameter (message names the part and the value)."""


def as_parameter(value, where: str, *, positive: bool = True, allow_zero: bool = False):
    """Convert to a float64 array; check the value when it is concrete (not traced)."""
    require_x64()
    if isinstance(value, jax.core.Tracer):
        return value
    try:
        arr = jnp.asarray(value, dtype=jnp.float64)
    except (TypeError, ValueError):
        raise SceneError(f"{where} must be a number, got {value!r}") from None
    try:
        concrete = np.asarray(arr)
    except Exception:  # traced inside a transformation: cannot check here
        return arr
    if not np.all(np.isfinite(concrete)):
        raise SceneError(f"{where} must be finite, got {value!r}")
    if positive:
        bad = concrete < 0 if allow_zero else concrete <= 0
        if np.any(bad):
            kind = "non-negative" if allow_zero else "positive"
            raise SceneError(f"{where} must be {kind}, got {value!r}")
    return arr


def check_poisson(value, where: str):
    """Poisson ratio as a float64 array, checked to lie in [0, 0.5] when concrete."""
    arr = as_parameter(value, where, positive=False)
    try:
        concrete = np.asarray(arr)
    except Exception:
        return arr
    if np.any((concrete < 0) | (concrete > 0.5)):
        raise SceneError(f"{where} must lie in [0, 0.5], got {value!r}")
    return arr
