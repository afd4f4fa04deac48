"""equinox's runtime checks in their callback-free form while ehdjax's programs are traced.

Light on purpose: where ``EQX_ON_ERROR=nan`` is set (the commands set it), entering the
context imports nothing, so a command that reads its program from disk never imports
equinox or the solver.
"""

from __future__ import annotations

import contextlib
import functools
import os
import sys


@contextlib.contextmanager
def checks_without_callbacks():
    """Trace ehdjax's program with equinox's runtime checks in their callback-free form.

    diffrax checks its inputs (save times inside [t0, t1], increasing, ...) with
    ``eqx.error_if``, which by default compiles to host callbacks. A program with host
    callbacks is never written to JAX's persistent compilation cache (every process
    recompiled, ~3 s) and runs one device at a time on a multi-device CPU. ehdjax
    validates those inputs itself before the solve, so its program wants the checks in
    equinox's ``nan`` form (a failed check poisons its array, which the status then
    reports as a solver failure).

    The public route is equinox's documented ``EQX_ON_ERROR=nan``, read when equinox is
    first imported: the commands set it (``configure_for_cli``), and then this is a
    no-op. A library user who did not set it gets the ``nan`` form for this trace only,
    through equinox's private ``equinox._errors`` (its mode global and its jitted
    implementation). ``tests/test_solver.py::test_equinox_private_error_internals``
    fails the day a new equinox changes those.
    """
    if equinox_reads_nan() or default_checks_are_callback_free():
        yield  # already the form wanted (the commands' setting): nothing to import
        return
    try:
        import equinox._errors as errors
    except ImportError:  # equinox moved its internals: keep its default behaviour
        yield
        return
    names = ("EQX_ON_ERROR", "branched_error_if_impl_jit", "branched_error_if_impl")
    if not all(hasattr(errors, name) for name in names):
        yield
        return
    old_mode, old_jit = errors.EQX_ON_ERROR, errors.branched_error_if_impl_jit
    # The jitted form caches its trace by argument shapes, not by mode: bypass it, so
    # that neither an earlier trace elsewhere in the process leaks callbacks into ours
    # nor ours leaks the nan form into anyone else's.
    errors.EQX_ON_ERROR = "nan"
    errors.branched_error_if_impl_jit = errors.branched_error_if_impl
    try:
        yield
    finally:
        errors.EQX_ON_ERROR = old_mode
        errors.branched_error_if_impl_jit = old_jit


def equinox_mode() -> str:
    """The mode equinox's checks take without a patch ("raise", "breakpoint", "nan" or
    "off"): the one equinox read from ``EQX_ON_ERROR`` at its import, or, before equinox
    is imported, the one it will read. Imports nothing.

    The variable alone does not say it: equinox reads it once, at import, so a process
    that sets it later (a command's set-up run in a process that had imported equinox
    already, as a test does) still traces callbacks, which no exported program can hold.
    Read from equinox's configuration, not from ``equinox._errors``, whose copy
    ``checks_without_callbacks`` patches while a program is traced."""
    config = sys.modules.get("equinox._config")
    if config is None:
        return os.environ.get("EQX_ON_ERROR", "raise")
    return getattr(config, "EQX_ON_ERROR", "raise")


def equinox_reads_nan() -> bool:
    """Whether equinox's checks trace in their ``nan`` form with no patch
    (``equinox_mode``): then a program may be traced on any thread."""
    return equinox_mode() == "nan"


@functools.lru_cache(maxsize=None)
def default_checks_are_callback_free() -> bool:
    """Whether ``eqx.error_if`` traces without host callbacks as it stands (equinox was
    imported with ``EQX_ON_ERROR`` = ``nan`` or ``off``). Asked through public API only:
    the traced form of one check. Cached: equinox reads its setting once per process."""
    import equinox as eqx
    import jax
    import jax.numpy as jnp

    jaxpr = jax.make_jaxpr(lambda x: eqx.error_if(x, x < 0, "negative"))(jnp.zeros(()))
    return "callback" not in str(jaxpr)
