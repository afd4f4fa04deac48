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
import tempfile
from pathlib import Path
from typing import Iterator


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
    ``out`` for that reason); replacing an existing folder takes two renames, so for an
    instant between them neither the old nor the new ``out`` exists, but a half-written
    one never does.
    """
    out = Path(out)
    check_output_folder(out, force)
    parent = out.absolute().parent
    parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=parent))
    try:
        yield tmp
        _flush_folder(tmp)
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=parent))
            os.replace(out, old / out.name)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _flush_folder(folder: Path) -> None:
    """fsync every file, so a power loss after the rename cannot leave empty files."""
    for path in folder.rglob("*"):
        if path.is_file():
            with open(path, "rb") as fh:
                os.fsync(fh.fileno())
