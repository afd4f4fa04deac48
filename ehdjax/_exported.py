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
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Callable, Sequence

_FORMAT = "ehdjax-exported-1"


def exported_jit(make_fn: Callable[[], Callable], example_args: Sequence, key: Sequence,
                 cache, sources: Sequence[Path] = ()) -> Callable:
    """``jax.jit(make_fn())``, read from ``cache`` when this program was exported before.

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
        return jax.jit(make_fn())
    path = Path(cache) / "programs" / (_digest(key, example_args, sources) + ".jaxexport")
    exported = read_exported(path)
    if exported is None:
        jitted = jax.jit(make_fn())
        try:
            from jax import export

            exported = export.export(jitted)(*example_args)
            write_atomically(path, exported.serialize())
        except Exception:  # e.g. no flatbuffers, a read-only cache: trace-only, correct
            return jitted
    return jax.jit(exported.call)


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
