"""The command-line programs' environment: float64 on, thread settings, the compile
cache and one-line warnings.

JAX is imported inside the functions, not here, so that an entry point can import this
module and set the environment (``configure_for_cli``) before JAX and equinox start.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import warnings


def configure_for_cli(prog: str = "ehdjax") -> None:
    """Settings for the command-line program ``prog``: one-line warnings, float64, one
    thread, callback-free checks, compile cache.

    Call it first thing in ``main``, before equinox (or anything importing it: diffrax,
    ehdjax's solver) is imported.

    Warnings print as one line, ``{prog}: warning: {message}`` on stderr, never with a
    Python file:line or source echo: a user of the command did not write that file.

    Unless the user set them: dense linear algebra runs single-threaded
    (``OPENBLAS_NUM_THREADS=1``: threaded OpenBLAS made a 200x200 LU about 100x slower
    on a 2-core box), and so does XLA's CPU runtime (``PJRT_NPROC=1``, the size of its
    intra-op thread pool, read when JAX starts its CPU backend). The solver's operations
    are small (N ~ 200), and handing them between two threads cost more than it saved:
    the paper scene solved in 0.025 s on one thread against 0.029 s on two
    (``benchmarks/bench_forward.py``, its ``threads`` record). Sweeps still use every
    core, one JAX device each (``use_every_cpu_core``).

    Unless the user set it, equinox's runtime checks take their documented
    ``EQX_ON_ERROR=nan`` form (a failed check poisons its array, which ehdjax reports as a
    solver failure). equinox reads the variable once, when it is first imported
    (``equinox._config``), hence "before equinox is imported". With it, the traced
    programs hold no host callbacks, so JAX's persistent cache stores them; library users
    who did not set it get the same through ``_numerics.callbacks.checks_without_callbacks``.

    The persistent cache keeps programs that took 0.5 s or more to compile. A threshold
    of 0 (every small eagerly run program cached too) made a warm ``fit-modulus
    --example --no-plots`` 9.3 s -> 7.5 s here, but a test process compiling under it
    crashed inside XLA (a segmentation fault at a null address in
    ``backend_compile_and_load``), so it is not taken until that is understood.
    """
    install_one_line_warnings(prog)
    remember_interrupts()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("PJRT_NPROC", "1")
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    import jax

    jax.config.update("jax_enable_x64", True)
    cache = cache_dir()
    if cache is not None:
        try:
            os.makedirs(cache, exist_ok=True)
            jax.config.update("jax_compilation_cache_dir", cache)
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
        except OSError:
            pass  # an unwritable home only costs compile time


def cache_dir() -> str | None:
    """The commands' cache folder (``EHDJAX_CACHE_DIR``, default ``~/.cache/ehdjax/jax``),
    or None when the user turned caching off (``0``, ``off``, ``none`` or empty)."""
    cache = os.environ.get(
        "EHDJAX_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "ehdjax", "jax")
    )
    return None if cache.lower() in ("", "0", "off", "none") else cache


def install_one_line_warnings(prog: str = "ehdjax") -> None:
    """Print every warning as ``{prog}: warning: {message}`` on stderr, one line each.

    Replaces ``warnings.showwarning`` for the process (a command owns its process).
    Newlines inside a message are folded into spaces, so one warning is one line. Filters
    are untouched: ``python -W ignore`` and ``warnings.simplefilter`` still apply.
    """

    def showwarning(message, category, filename, lineno, file=None, line=None):
        text = " ".join(str(message).split())
        stream = sys.stderr if file is None else file
        try:
            stream.write(f"{prog}: warning: {text}\n")
            stream.flush()
        except (OSError, ValueError):  # a closed stderr must not turn into a crash
            pass

    warnings.showwarning = showwarning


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


_INTERRUPTED = threading.Event()


def _on_interrupt(signum, frame):
    _INTERRUPTED.set()
    raise KeyboardInterrupt


def remember_interrupts() -> None:
    """Ctrl-C raises ``KeyboardInterrupt`` as usual, and is remembered.

    Python drops an exception raised inside a garbage-collection callback ("Exception
    ignored in: <function _xla_gc_callback ...>"; JAX registers one), so a Ctrl-C that
    lands there would be lost and the command would run on to the end (seen once in a
    full test run).
    Remembered, it is raised again at the next safe point (``raise_if_interrupted``:
    each progress line, and before a result folder is put in place). Only where SIGINT
    has Python's default handler (a shell's background job ignores it: left so), and
    only from the main thread, where handlers are installed.
    """
    if (threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
        signal.signal(signal.SIGINT, _on_interrupt)


def raise_if_interrupted() -> None:
    """Raise ``KeyboardInterrupt`` if Ctrl-C came and was swallowed on its way."""
    if _INTERRUPTED.is_set():
        raise KeyboardInterrupt
