"""Compiled programs kept on disk as ``jax.export`` artifacts, for any jittable function.

JAX's persistent compilation cache is looked up by the lowered program, so a process
that finds its program there has still traced and lowered it first: for the fit's
forward-mode programs through diffrax that is 1-2 s each, most of a warm command. A
``jax.export`` artifact (StableHLO, a documented and versioned serialisation) of the
traced program skips that: a later process deserialises it and compiles it, which the
persistent compilation cache answers. Artifacts live in ``CACHE/programs/`` and are keyed
by everything the traced program depends on (the caller's key, the source of ehdjax and
of the caller's package, the versions of jax, jaxlib, equinox, diffrax, lineax and
optimistix, the backend, the arguments' shapes and dtypes). Any failure to read or write
one falls back to tracing, never to a wrong result.

``program(key, lower)`` keeps each process's compiled programs by key, and can build one
ahead of its use in the background (``background=True``): one thread traces and lowers
the queued programs in turn (Python, which holds the GIL: two tracing at once are no
faster than one), two threads compile them (XLA, without the GIL). So a fit's next
programs build on other cores while its solves run on one.
"""

from __future__ import annotations

import concurrent.futures
import hashlib
import heapq
import itertools
import os
import threading
from pathlib import Path
from typing import Callable, Sequence

_FORMAT = "ehdjax-exported-1"


def exported_lower(make_fn: Callable[[], Callable], example_args: Sequence, key: Sequence,
                   cache, sources: Sequence[Path] = ()):
    """``jax.jit(make_fn()).lower(*example_args)``, the traced program read from ``cache``
    when it was exported before: a ``jax.stages.Lowered``, for ``compile_lowered``.
    Tracing and lowering run Python and hold the GIL; compiling runs in XLA without it.

    Args:
        make_fn: builds the function (of arrays, or tuples of arrays, returning arrays);
            called only when the program must be traced, so that a cached program
            never imports what building it needs (the solver).
        example_args: arguments of the shapes and dtypes it will be called with.
        key: hashable description of everything static the program depends on.
        cache: the folder (``ehdjax._config.cache_dir()``), or None for plain jit.
        sources: source folders besides ehdjax's whose code the program runs.
    """
    import jax

    if cache is None:
        return jax.jit(make_fn()).lower(*example_args)
    path = Path(cache) / "programs" / (_digest(key, example_args, sources) + ".jaxexport")
    exported = read_exported(path)
    if exported is None:
        jitted = jax.jit(make_fn())
        try:
            from jax import export

            exported = export.export(jitted)(*example_args)
            write_atomically(path, exported.serialize())
        except Exception:  # e.g. no flatbuffers, a read-only cache: trace-only, correct
            return jitted.lower(*example_args)
    return jax.jit(exported.call).lower(*example_args)


# XLA:CPU options for the solver's programs. The newer (MLIR) fusion emitters took 1.7x
# as long to compile them as the classic ones (one residual program of the fit: 2.78 s
# against 1.63 s; a cold ``fit-modulus --example`` 31 s against 22 s), and their code
# ran no faster (the warm fit and the simulate program within noise of each other;
# ``docs/numerics.md``). Both emitters are XLA's own; the option only picks one.
_CPU_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}
_OPTIONS_REFUSED: list = []  # non-empty once this jaxlib refused them


def compile_lowered(lowered):
    """``lowered.compile()``, on CPU with ``_CPU_COMPILER_OPTIONS``. A jaxlib that does
    not know an option refuses it (an error naming it): then this and every later
    compile of the process gets the defaults. Any other error is the program's own."""
    import jax

    if jax.default_backend() == "cpu" and not _OPTIONS_REFUSED:
        try:
            return lowered.compile(compiler_options=_CPU_COMPILER_OPTIONS)
        except Exception as err:
            if not any(name in str(err) for name in _CPU_COMPILER_OPTIONS):
                raise
            _OPTIONS_REFUSED.append(True)
    return lowered.compile()


def _digest(key, example_args, sources) -> str:
    import jax

    h = hashlib.sha256()
    shapes = jax.tree_util.tree_map(lambda a: (tuple(a.shape), str(a.dtype)),
                                    tuple(example_args))
    for part in (_FORMAT, source_digest(Path(__file__).parent, *sources), versions(),
                 jax.default_backend(), repr(tuple(key)), repr(shapes),
                 os.environ.get("EQX_ON_ERROR", "")):
        h.update(str(part).encode())
        h.update(b"\0")
    return h.hexdigest()[:32]


def source_digest(*folders: Path) -> str:
    """Digest of the Python source in ``folders``: edited code never loads an old program."""
    h = hashlib.sha256()
    for folder in folders:
        for path in sorted(Path(folder).glob("*.py")):
            h.update(path.name.encode())
            h.update(path.read_bytes())
    return h.hexdigest()


def versions() -> str:
    """The versions of the packages a traced program's meaning depends on."""
    from importlib import metadata

    found = []
    for name in ("jax", "jaxlib", "equinox", "diffrax", "lineax", "optimistix"):
        try:
            found.append(f"{name}={metadata.version(name)}")
        except metadata.PackageNotFoundError:
            found.append(f"{name}=?")
    return ",".join(found)


def read_exported(path: Path | None):
    """The exported program at ``path``, or None (absent, truncated or foreign)."""
    if path is None or not path.is_file():
        return None
    try:
        from jax import export

        return export.deserialize(bytearray(path.read_bytes()))
    except Exception:  # a truncated or foreign file: trace again and rewrite it
        return None


def write_atomically(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` by a rename, so a reader never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.part")
    tmp.write_bytes(data)
    os.replace(tmp, path)


# Compiled programs of this process: key -> Future of a ``jax.stages.Compiled``.
_PROGRAMS: dict = {}
_LOCK = threading.Lock()
# Builds queued for the tracing thread: a heap of (priority, order, future, lower).
_QUEUE: list = []
_ORDER = itertools.count()
_TRACING = [False]  # whether the tracing thread runs (it ends when the queue is empty)
_QUEUED_BY: dict = {}  # future -> the thread that queued it (``cancel_pending``)
_COMPILERS: list = []  # the two compiling threads' executor, once started (``_compilers``)


class _NotHere(Exception):
    """The tracing thread cannot trace this program as its caller would (JAX is not in
    float64 there: the caller's float64 is a thread-local setting); the caller builds
    it itself."""


def program(key, lower: Callable, background: bool = False, priority: int = 0):
    """The compiled program kept under ``key`` (hashable): built here by
    ``compile_lowered(lower())`` the first time, or taken from (or waited for from) the
    background. ``background=True`` only queues the build there and returns None; use
    it only where ``can_build_in_background()``. Queued builds are traced lowest
    ``priority`` first, in order within one. A failed build is not kept: the next call
    tries again (and raises what the build raised)."""
    with _LOCK:
        future = _PROGRAMS.get(key)
        new = future is None or future.cancelled()
        if new:
            future = _PROGRAMS[key] = concurrent.futures.Future()
            if background:
                _QUEUED_BY[future] = threading.get_ident()
    if new:
        if background:
            _queue(priority, future, lower)
        else:
            _build_here(future, lower)
    if background:
        return None
    try:
        return future.result()
    except _NotHere:
        with _LOCK:
            if _PROGRAMS.get(key) is future:
                del _PROGRAMS[key]
        return program(key, lower)
    except BaseException:
        with _LOCK:
            if _PROGRAMS.get(key) is future:
                del _PROGRAMS[key]
        raise


def can_build_in_background() -> bool:
    """Whether programs may be traced on another thread: only where tracing needs no
    patch of equinox's globals (``EQX_ON_ERROR=nan`` set before equinox loaded, as the
    commands do; ``ehdjax._integrate._checks_without_callbacks``), since that patch is
    process-wide and not safe across threads."""
    return os.environ.get("EQX_ON_ERROR") == "nan"


def cancel_pending() -> None:
    """Drop every build this thread queued that has not started: a fit that ended early
    never needs them, and the process would otherwise wait for them at exit. (Builds
    another thread queued are its own: a fit running beside this one still waits for
    them.)"""
    me = threading.get_ident()
    with _LOCK:
        for key, future in list(_PROGRAMS.items()):
            if _QUEUED_BY.get(future) == me and future.cancel():
                del _PROGRAMS[key]
                del _QUEUED_BY[future]


def _build_here(future, lower) -> None:
    if future.set_running_or_notify_cancel():
        try:
            future.set_result(compile_lowered(lower()))
        except BaseException as err:  # handed to whoever waits for the program
            future.set_exception(err)


def _queue(priority: int, future, lower) -> None:
    with _LOCK:
        heapq.heappush(_QUEUE, (priority, next(_ORDER), future, lower))
        if _TRACING[0]:
            return
        _TRACING[0] = True
    try:
        threading.Thread(target=_trace_queued, name="ehdjax-trace").start()
    except RuntimeError:  # no thread now (at interpreter exit): the callers build them
        with _LOCK:
            _TRACING[0] = False
            while _QUEUE:
                _, _, waiting, _ = heapq.heappop(_QUEUE)
                _QUEUED_BY.pop(waiting, None)
                _refuse(waiting)


def _trace_queued() -> None:
    """The tracing thread: the queued builds in turn, until none is left."""
    while True:
        with _LOCK:
            if not _QUEUE:
                _TRACING[0] = False
                return
            _, _, future, lower = heapq.heappop(_QUEUE)
            _QUEUED_BY.pop(future, None)
        _trace_then_compile(future, lower)


def _refuse(future) -> None:
    if future.set_running_or_notify_cancel():
        future.set_exception(_NotHere())


def _trace_then_compile(future, lower) -> None:
    """On the tracing thread: lower, then hand the compile to a compiling thread (or,
    at interpreter exit, when none may start, compile here)."""
    import jax
    import numpy as np

    if jax.dtypes.canonicalize_dtype(np.float64) != np.float64:
        _refuse(future)
        return
    if not future.set_running_or_notify_cancel():
        return
    try:
        lowered = lower()
    except BaseException as err:
        future.set_exception(err)
        return

    def finish():
        try:
            future.set_result(compile_lowered(lowered))
        except BaseException as err:
            future.set_exception(err)

    try:
        _compilers().submit(finish)
    except RuntimeError:  # "cannot schedule new futures after interpreter shutdown"
        finish()


def _compilers():
    """The two compiling threads' executor, started on first use."""
    with _LOCK:
        if not _COMPILERS:
            _COMPILERS.append(concurrent.futures.ThreadPoolExecutor(
                max_workers=2, thread_name_prefix="ehdjax-compile"))
        return _COMPILERS[0]
