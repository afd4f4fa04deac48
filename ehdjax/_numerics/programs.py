"""Compiled programs: kept per process, built ahead on other threads, kept on disk.

Caching is the application's business (the library's functions are plain ``jax.jit``):
the commands and the fit pass a cache folder, the library passes None.

- **On disk**, as ``jax.export`` artifacts (StableHLO, a documented and versioned
  serialisation) in ``CACHE/programs/``. JAX's persistent compilation cache is looked up
  by the lowered program, so a process that finds its program there has still traced
  and lowered it: for the fit's forward-mode programs through diffrax 1-2 s each, most
  of a warm command. A later process deserialises the artifact instead and compiles it,
  which the persistent compilation cache answers. An artifact is keyed by everything the
  traced program depends on: the caller's key, every source file of ehdjax (subfolders
  included) and of the caller's package, the versions of jax, jaxlib, equinox, diffrax,
  lineax and optimistix, the backend, the arguments' shapes and dtypes. Any failure to
  read or write one falls back to tracing, never to a wrong result.
- **Per process**, by key (``program``), built once. ``background=True`` queues the
  build instead: one thread traces and lowers the queued programs in the order they were
  queued (Python holds the GIL: two tracing at once are no faster), two threads compile
  them (XLA, without the GIL), so a fit's next programs build on the other core while
  its solves run (measured in ``docs/numerics.md``).
"""

from __future__ import annotations

import collections
import concurrent.futures
import functools
import hashlib
import os
import threading
from pathlib import Path
from typing import Callable, Sequence

_FORMAT = "ehdjax-exported-1"
PACKAGE_DIR = Path(__file__).resolve().parent.parent  # ehdjax/


def exported_lower(make_fn: Callable[[], Callable], example_args: Sequence, key: Sequence,
                   cache, sources: Sequence[Path] = ()):
    """``jax.jit(make_fn()).lower(*example_args)``, the traced program read from ``cache``
    when it was exported before: a ``jax.stages.Lowered``, for ``compile_lowered``.

    Args:
        make_fn: builds the function (of arrays, or tuples of arrays, returning arrays);
            called only when the program must be traced, so that a cached program
            never imports what building it needs (the solver).
        example_args: arguments of the shapes and dtypes it will be called with.
        key: hashable description of everything static the program depends on.
        cache: the folder (``ehdjax.internal.cache_dir()``), or None for plain jit.
        sources: source folders besides ehdjax's whose code the program runs.
    """
    import jax

    if cache is None:
        return jax.jit(make_fn()).lower(*example_args)
    path = artifact_path(key, example_args, cache, sources)
    exported = read_exported(path)
    if exported is None:
        from jax import export

        jitted = jax.jit(make_fn())
        try:
            exported = export.export(jitted)(*example_args)
            write_atomically(path, exported.serialize())
        except Exception:  # e.g. no flatbuffers, a read-only cache: trace-only
            return jitted.lower(*example_args)
    return jax.jit(exported.call).lower(*example_args)


def artifact_path(key: Sequence, example_args: Sequence, cache,
                  sources: Sequence[Path] = ()) -> Path | None:
    """Where ``exported_lower`` keeps this program's artifact (None without a cache)."""
    if cache is None:
        return None
    import jax

    h = hashlib.sha256()
    shapes = jax.tree_util.tree_map(lambda a: (tuple(a.shape), str(a.dtype)),
                                    tuple(example_args))
    for part in (_FORMAT, source_digest(PACKAGE_DIR, *sources), versions(),
                 jax.default_backend(), repr(tuple(key)), repr(shapes),
                 _traced_checks()):
        h.update(str(part).encode())
        h.update(b"\0")
    return Path(cache) / "programs" / (h.hexdigest()[:32] + ".jaxexport")


def _traced_checks() -> str:
    """The form equinox's checks take in a program traced now, under
    ``checks_without_callbacks``: "off" where equinox's mode is off (no checks), else
    "nan" (its own mode, or patched to it)."""
    from .callbacks import equinox_mode

    return "off" if equinox_mode() == "off" else "nan"


@functools.lru_cache(maxsize=None)
def source_digest(*folders: Path) -> str:
    """Digest of the Python source in ``folders`` and every folder below them: edited code
    never loads an old program. Read once per process (a process runs the code it
    imported, whatever the files hold later), as ``versions`` is."""
    h = hashlib.sha256()
    for folder in folders:
        folder = Path(folder)
        for path in sorted(folder.rglob("*.py")):
            h.update(path.relative_to(folder).as_posix().encode())
            h.update(path.read_bytes())
    return h.hexdigest()


@functools.lru_cache(maxsize=None)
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


# Compiled programs of this process: key -> Future of a ``jax.stages.Compiled``.
_PROGRAMS: dict = {}
_LOCK = threading.Lock()
_QUEUE: collections.deque = collections.deque()  # (future, lower), in the order queued
_QUEUED_BY: dict = {}  # future -> the thread that queued it (``cancel_pending``)
_TRACING: list = []  # the tracing thread, while one runs (changed under ``_LOCK``)
_COMPILERS: list = []  # the two compiling threads' executor, once started


class _NotHere(Exception):
    """The tracing thread cannot trace this program as its caller would (JAX is not in
    float64 there: the caller's float64 is a thread-local setting); the caller builds
    it itself."""


def program(key, lower: Callable, background: bool = False):
    """The compiled program kept under ``key`` (hashable): built here by
    ``compile_lowered(lower())`` the first time, or taken from (or waited for from) the
    background. ``background=True`` only queues the build there and returns None; use
    it only where ``can_build_in_background()``. A failed build is not kept: the next
    call tries again (and raises what the build raised)."""
    with _LOCK:
        future = _PROGRAMS.get(key)
        new = future is None or future.cancelled()
        if new:
            future = _PROGRAMS[key] = concurrent.futures.Future()
            if background:
                _QUEUED_BY[future] = threading.get_ident()
                _QUEUE.append((future, lower))
                if not _TRACING:
                    _start_tracing()
    if background:
        return None
    if new:
        _build_here(future, lower)
    try:
        return future.result()
    except BaseException as err:
        with _LOCK:
            if _PROGRAMS.get(key) is future:
                del _PROGRAMS[key]
        if isinstance(err, _NotHere):
            return program(key, lower)
        raise


def can_build_in_background() -> bool:
    """Whether programs may be traced on another thread: only where tracing needs no
    patch of equinox's globals (``EQX_ON_ERROR=nan`` set before equinox loaded, as the
    commands do; ``ehdjax.internal.checks_without_callbacks``), since that patch is
    process-wide and not safe across threads."""
    from .callbacks import equinox_reads_nan

    return equinox_reads_nan()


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
    _build(future, lambda: compile_lowered(lower()))


def _build(future, make) -> None:
    if future.set_running_or_notify_cancel():
        try:
            future.set_result(make())
        except BaseException as err:  # handed to whoever waits for the program
            future.set_exception(err)


def _start_tracing() -> None:
    """Start the tracing thread (under ``_LOCK``); at interpreter exit, when no thread
    may start, refuse the queued builds so that their callers build them."""
    thread = threading.Thread(target=_trace_queued, name="ehdjax-trace")
    try:
        thread.start()
    except RuntimeError:
        while _QUEUE:
            future, _ = _QUEUE.popleft()
            _QUEUED_BY.pop(future, None)
            _build(future, _refuse)
        return
    _TRACING.append(thread)


def _refuse():
    raise _NotHere()


def _trace_queued() -> None:
    """The tracing thread: lower each queued build in turn, then hand its compile to a
    compiling thread (at interpreter exit, when none may start, compile here)."""
    import jax
    import numpy as np

    while True:
        with _LOCK:
            if not _QUEUE:
                _TRACING.clear()
                return
            future, lower = _QUEUE.popleft()
            _QUEUED_BY.pop(future, None)
        if jax.dtypes.canonicalize_dtype(np.float64) != np.float64:
            _build(future, _refuse)
            continue
        if not future.set_running_or_notify_cancel():
            continue
        try:
            lowered = lower()
        except BaseException as err:
            future.set_exception(err)
            continue
        try:
            _compilers().submit(_finish, future, lowered)
        except RuntimeError:  # "cannot schedule new futures after interpreter shutdown"
            _finish(future, lowered)


def _finish(future, lowered) -> None:
    try:
        future.set_result(compile_lowered(lowered))
    except BaseException as err:
        future.set_exception(err)


def _compilers():
    """The two compiling threads' executor, started on first use."""
    with _LOCK:
        if not _COMPILERS:
            _COMPILERS.append(concurrent.futures.ThreadPoolExecutor(
                max_workers=2, thread_name_prefix="ehdjax-compile"))
        return _COMPILERS[0]
