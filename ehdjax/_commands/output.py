"""Result folders that appear whole or not at all.

A command writes everything into a fresh temporary folder beside ``DIR`` and renames it
into place only when every file is written. An interrupted run (Ctrl-C, kill -9, power
loss) therefore leaves the previous result or nothing, never a ``fit.json`` without its
report. With ``force`` an existing ``DIR`` is replaced only after the new one is
complete. Leftover temporaries of killed runs are named ``.DIR.partial-*`` and are safe
to delete.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Iterator

from .environment import raise_if_interrupted


class OutputExistsError(Exception):
    """The output folder exists and replacing it was not asked for."""


def check_output_folder(out: Path, force: bool) -> None:
    """Refuse, before any work, to replace a user's results unless asked.

    Raises ``OutputExistsError`` with a one-line message naming the folder.
    """
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputExistsError(f"--out {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise OutputExistsError(
            f"{out} already holds results; pass --force to replace them, or choose "
            "another --out")


@contextlib.contextmanager
def atomic_output(out: Path, force: bool) -> Iterator[Path]:
    """Yield an empty temporary folder; on success it becomes ``out``, atomically.

    On an exception the temporary folder is removed and ``out`` is left as it was.
    The final rename is atomic on one file system (the temporary folder is created beside
    ``out`` for that reason). Replacing an existing folder exchanges the two atomically
    on Linux; elsewhere it takes two renames, so for an instant between them neither
    the old nor the new ``out`` exists, but a half-written one never does.
    """
    out = Path(out)
    check_output_folder(out, force)
    parent = out.absolute().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=parent))
    try:
        yield tmp
        _flush_folder(tmp)
        raise_if_interrupted()  # a Ctrl-C on its way must not put a result in place
        if out.exists():
            if _exchange(tmp, out):  # tmp now holds the old results
                shutil.rmtree(tmp, ignore_errors=True)
                return
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=parent))
            os.replace(out, old / out.name)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 with RENAME_EXCHANGE); False where the
    system cannot, leaving both untouched."""
    import ctypes
    import ctypes.util
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):  # no such libc or a glibc older than 2.28
        return False
    at_fdcwd, rename_exchange = -100, 2
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                          ctypes.c_uint]
    done = renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange)
    return done == 0


def _flush_folder(folder: Path) -> None:
    """fsync every file, so a power loss after the rename cannot leave empty files."""
    for path in folder.rglob("*"):
        if path.is_file():
            with open(path, "rb") as fh:
                os.fsync(fh.fileno())


def progress(args, text: str) -> None:
    """Progress: stderr, silenced by ``--quiet`` (stdout carries only the result summary);
    also where a swallowed Ctrl-C is raised again (``raise_if_interrupted``)."""
    raise_if_interrupted()
    if not args.quiet:
        print(text, file=sys.stderr, flush=True)


def exit_code(prog: str, out, work) -> int:
    """``work()``'s exit code, with a user's mistake (``UsageError``, an existing output
    folder) printed as one line, exit 2, and Ctrl-C as exit 130, ``out`` left as it was
    (the output folder is written whole or not at all). Every command ends here."""
    from .args import UsageError

    try:
        return work()
    except (UsageError, OutputExistsError) as err:
        print(f"{prog}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted; {out} left as it was", file=sys.stderr)
        return 130
