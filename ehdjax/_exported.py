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

Tracing is what a cold fit waits for (one thread, holding the GIL), so where three or
more queued programs that may be shared out (``program``'s ``recipe``) have no artifact
yet, a second Python process, the trace helper (``ehdjax._trace_helper``), traces them
too: it takes first what the caller ranks for it (the programs needed last), while this
process's tracing thread goes through the queue in order, passing over any program the
helper is tracing; each then reads the artifact the other wrote. A lock file per artifact
(``flock``, which the system releases if its holder dies) keeps the two from tracing the
same program. The helper only ever writes artifacts: one that fails, or is absent, only
leaves the work to this process.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import functools
import hashlib
import heapq
import itertools
import os
import pickle
import queue
import subprocess
import sys
import threading
import time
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
    path = artifact_path(key, example_args, cache, sources)
    exported = read_exported(path)
    if exported is None:
        with _tracing_lock(path):  # waits while the trace helper traces this program
            exported = read_exported(path)
            if exported is None:
                jitted = jax.jit(make_fn())
                try:
                    exported = _export_and_write(jitted, example_args, path)
                except Exception:  # e.g. no flatbuffers, a read-only cache: trace-only
                    return jitted.lower(*example_args)
    return jax.jit(exported.call).lower(*example_args)


def export_artifact(make_fn: Callable[[], Callable], example_args: Sequence, key: Sequence,
                    cache, sources: Sequence[Path] = ()) -> None:
    """Trace the program and write its artifact, as ``exported_lower`` would, unless it
    is on disk or another process is tracing it now (the trace helper's work)."""
    import jax

    path = artifact_path(key, example_args, cache, sources)
    if path is None or path.is_file():
        return
    with _tracing_lock(path, wait=False) as held:
        if held and not path.is_file():
            _export_and_write(jax.jit(make_fn()), example_args, path)


def _export_and_write(jitted, example_args, path: Path):
    from jax import export

    exported = export.export(jitted)(*example_args)
    write_atomically(path, exported.serialize())
    return exported


def artifact_path(key: Sequence, example_args: Sequence, cache,
                  sources: Sequence[Path] = ()) -> Path | None:
    """Where ``exported_lower`` keeps this program's artifact (None without a cache)."""
    if cache is None:
        return None
    return Path(cache) / "programs" / (_digest(key, example_args, sources) + ".jaxexport")


@contextlib.contextmanager
def _tracing_lock(path: Path, wait: bool = True):
    """Hold the artifact's lock file (``flock``: the system releases it when its holder
    exits, however it exits) while the program is traced: yields True when held; with
    ``wait=False``, False at once where another thread or process holds it. Where no
    lock can be had (no ``fcntl``, an unwritable cache), yields True unlocked: two
    tracers then only duplicate work."""
    try:
        import fcntl

        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path.with_name(path.name + ".lock"), os.O_RDWR | os.O_CREAT, 0o644)
    except (ImportError, OSError):
        yield True
        return
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
            held = True
        except BlockingIOError:
            held = False
        except OSError:  # a file system without locks
            held = True
        yield held
    finally:
        os.close(fd)  # releases the lock


def _being_traced(path: Path | None) -> bool:
    """Whether another thread or process holds ``path``'s lock now, its artifact absent."""
    if path is None or path.is_file():
        return False
    with _tracing_lock(path, wait=False) as held:
        return not held and not path.is_file()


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


@functools.lru_cache(maxsize=None)
def source_digest(*folders: Path) -> str:
    """Digest of the Python source in ``folders``: edited code never loads an old program.
    Read once per process (a process runs the code it imported, whatever the files hold
    later), as ``versions`` is: a warm fit asks for about ten digests."""
    h = hashlib.sha256()
    for folder in folders:
        for path in sorted(Path(folder).glob("*.py")):
            h.update(path.name.encode())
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


# Compiled programs of this process: key -> Future of a ``jax.stages.Compiled``.
_PROGRAMS: dict = {}
_LOCK = threading.Lock()
# Builds queued for the tracing thread, in order: a heap of (order, future, lower, path),
# ``path`` the artifact a recipe's build will trace (None: none, or nothing to trace).
_QUEUE: list = []
_ORDER = itertools.count()
# Set while no tracing thread runs (it ends when the queue is empty; changed under
# ``_LOCK``); ``_TRACED_ONCE`` once one has started (``wait_for_tracing``).
_IDLE = threading.Event()
_IDLE.set()
_TRACED_ONCE = threading.Event()
_QUEUED_BY: dict = {}  # future -> the thread that queued it (``cancel_pending``)
_COMPILERS: list = []  # the two compiling threads' executor, once started (``_compilers``)
_OFFERED: dict = {}  # future -> artifact path, for the builds the trace helper was offered


class _NotHere(Exception):
    """The tracing thread cannot trace this program as its caller would (JAX is not in
    float64 there: the caller's float64 is a thread-local setting); the caller builds
    it itself."""


def program(key, lower: Callable, background: bool = False,
            recipe: tuple | None = None, helper_rank: tuple = ()):
    """The compiled program kept under ``key`` (hashable): built here by
    ``compile_lowered(lower())`` the first time, or taken from (or waited for from) the
    background. ``background=True`` only queues the build there and returns None; use
    it only where ``can_build_in_background()``. Queued builds are traced in the order
    they were queued (the order a fit needs them). A failed build is not kept: the next
    call tries again (and raises what the build raised).

    ``recipe``: ``(fn, args)``, picklable, with ``fn(*args)`` the keyword arguments of
    ``exported_lower`` that ``lower`` traces with (``fn`` a module-level function): a
    queued build with a recipe whose artifact is missing may be traced by the trace
    helper instead, which takes the lowest ``helper_rank`` first (the latest offered
    among equals): give it the programs needed late, or those this process's tracing
    thread would reach last."""
    with _LOCK:
        future = _PROGRAMS.get(key)
        new = future is None or future.cancelled()
        if new:
            future = _PROGRAMS[key] = concurrent.futures.Future()
            if background:
                _QUEUED_BY[future] = threading.get_ident()
    if new:
        if background:
            _queue(future, lower, recipe, helper_rank)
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


def wait_for_tracing(start_within: float = 2.0, timeout: float = 120.0) -> None:
    """Return once the tracing thread has traced every queued build (its Python work,
    which holds the GIL, is done; compiles may still run), or at once when none has
    started within ``start_within`` s; at most ``timeout`` s. For work that needs the GIL
    but not the programs (the fit command's matplotlib import): run after the tracing, it
    takes the interpreter while the main thread waits on XLA, instead of slowing the
    tracing that the main thread waits for."""
    if _TRACED_ONCE.wait(start_within):
        _IDLE.wait(timeout)


def cancel_pending() -> None:
    """Drop every build this thread queued that has not started: a fit that ended early
    never needs them, and the process would otherwise wait for them at exit. (Builds
    another thread queued are its own: a fit running beside this one still waits for
    them.) The trace helper is told to drop them too."""
    me = threading.get_ident()
    dropped = []
    with _LOCK:
        for key, future in list(_PROGRAMS.items()):
            if _QUEUED_BY.get(future) == me and future.cancel():
                del _PROGRAMS[key]
                del _QUEUED_BY[future]
                if future in _OFFERED:
                    dropped.append(_OFFERED.pop(future))
    if dropped:
        _HELPER.drop({str(p) for p in dropped})


def _build_here(future, lower) -> None:
    if future.set_running_or_notify_cancel():
        try:
            future.set_result(compile_lowered(lower()))
        except BaseException as err:  # handed to whoever waits for the program
            future.set_exception(err)


def _queue(future, lower, recipe=None, helper_rank=()) -> None:
    path = None
    if recipe is not None:
        try:
            fn, args = recipe
            path = artifact_path(**{k: v for k, v in fn(*args).items() if k != "make_fn"})
        except Exception:  # the recipe is only a hint: the build itself stays as it is
            path = None
        if path is not None and path.is_file():
            path = None
    with _LOCK:
        heapq.heappush(_QUEUE, (next(_ORDER), future, lower, path))
        if path is not None:
            _OFFERED[future] = path
        start = _IDLE.is_set()
        _IDLE.clear()
        _TRACED_ONCE.set()
    if path is not None:
        _HELPER.offer(recipe, path, helper_rank)
    if not start:
        return
    try:
        threading.Thread(target=_trace_queued, name="ehdjax-trace").start()
    except RuntimeError:  # no thread now (at interpreter exit): the callers build them
        with _LOCK:
            _IDLE.set()
            while _QUEUE:
                waiting = heapq.heappop(_QUEUE)[1]
                _QUEUED_BY.pop(waiting, None)
                _OFFERED.pop(waiting, None)
                _refuse(waiting)


def _trace_queued() -> None:
    """The tracing thread: the queued builds in turn, until none is left. A build whose
    program the trace helper is tracing now waits (``deferred``) while there are others
    to trace; once its artifact is written it is lowered from it, before the next trace."""
    deferred: list = []
    while True:
        ready = [item for item in deferred if not _being_traced(item[3])]
        if ready:
            item = min(ready)
            deferred.remove(item)
        else:
            with _LOCK:
                if not _QUEUE and not deferred:
                    _IDLE.set()
                    return
                item = heapq.heappop(_QUEUE) if _QUEUE else None
            if item is None:  # only builds the helper is tracing are left: wait for one
                time.sleep(0.02)
                deferred = [i for i in deferred if not i[1].cancelled()]
                continue
            if _being_traced(item[3]):
                deferred.append(item)
                continue
        with _LOCK:
            _QUEUED_BY.pop(item[1], None)
            _OFFERED.pop(item[1], None)
        _trace_then_compile(item[1], item[2])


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


# The trace helper starts once this many queued builds have no artifact: for fewer, the
# tracing thread is done about as soon as a new process has imported JAX and the solver
# (a second or more of CPU beside the tracing, against 1.2-3 s per program traced).
_HELPER_AFTER = 3


class _TraceHelper:
    """This process's trace helper: started on demand, fed recipes by a thread of its
    own (a pipe write must never block a fit), gone when this process exits (its input
    closes). ``EHDJAX_TRACE_HELPER=0`` turns it off."""

    def __init__(self):
        self._lock = threading.Lock()
        self._waiting: list = []  # recipes offered before it started
        self._feed = None  # queue of pickled messages, once started
        self._off = False

    def allowed(self) -> bool:
        """Not where tracing needs equinox's patch (its traces would differ: see
        ``can_build_in_background``, which a test may force), nor without ``flock``
        (the two would trace the same programs)."""
        try:
            import fcntl  # noqa: F401
        except ImportError:
            return False
        return bool(not self._off and os.environ.get("EHDJAX_TRACE_HELPER", "1") != "0"
                    and os.environ.get("EQX_ON_ERROR") == "nan" and sys.executable)

    def offer(self, recipe, path: Path, rank=()) -> None:
        """Offer one build's recipe (the helper takes the lowest ``rank`` first)."""
        try:
            blob = pickle.dumps(("trace", recipe, str(path), tuple(rank)))
        except Exception:  # an unpicklable recipe: this process traces it
            return
        with self._lock:
            if not self.allowed():
                return
            if self._feed is None:
                self._waiting.append((str(path), blob))
                if len(self._waiting) < _HELPER_AFTER or not self._start():
                    return
                blobs, self._waiting = [b for _, b in self._waiting], []
            else:
                blobs = [blob]
            for b in blobs:
                self._feed.put(b)

    def drop(self, paths) -> None:
        """Forget the recipes of these artifacts (builds cancelled here)."""
        with self._lock:
            if self._feed is not None:
                self._feed.put(pickle.dumps(("drop", list(paths))))
            else:
                self._waiting = [(p, b) for p, b in self._waiting if p not in paths]

    def _start(self) -> bool:
        try:
            proc = subprocess.Popen(
                [sys.executable, "-c", "from ehdjax._trace_helper import main; main()"],
                stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                env=dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in sys.path if p)))
        except (OSError, RuntimeError, ValueError):
            self._off = True
            return False
        feed = self._feed = queue.SimpleQueue()

        def write():
            while True:
                blob = feed.get()
                try:
                    proc.stdin.write(blob)
                    proc.stdin.flush()
                except (OSError, ValueError):  # it ended: this process traces the rest
                    return

        try:
            threading.Thread(target=write, name="ehdjax-helper-feed", daemon=True).start()
        except RuntimeError:  # at interpreter exit
            proc.stdin.close()  # it ends at once
            self._off = True
            self._feed = None
            return False
        self._proc = proc  # kept: its input closes only when this process exits
        return True


_HELPER = _TraceHelper()
