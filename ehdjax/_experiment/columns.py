"""CSV files in the measured-data format: reading columns (every cell checked, every
mistake named by file, line and value) and writing profiles (numpy and the standard
library only)."""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path
from typing import Any, Iterable, NamedTuple, Sequence

import numpy as np

from .._physics.estimates import estimate_apex
from .model import (FORCE_COLUMNS, IMAGE_COLUMNS, LINE_COLUMNS, PROFILE_COLUMNS,
                    ExperimentError, _frozen, _warn)


def _read_bytes(path: Path) -> bytes:
    """The file's bytes; a missing or unreadable file is a user mistake, not a crash."""
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise ExperimentError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise ExperimentError(f"{path}: is a directory, not a file") from None
    except OSError as exc:
        raise ExperimentError(f"{path}: cannot read file: {exc.strerror or exc}") from None


def _decode(data: bytes, where: str) -> str:
    """Decode UTF-8 text (a leading BOM, as spreadsheets write, is allowed)."""
    if b"\x00" in data:
        line = data[: data.index(b"\x00")].count(b"\n") + 1
        raise ExperimentError(
            f"{where}: line {line}: contains NUL bytes; this is a binary file, not text"
        )
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ExperimentError(
            f"{where}: line {line}: not valid UTF-8 text (byte {data[exc.start]:#04x}); "
            "save the file as UTF-8"
        ) from None


class Profiles(NamedTuple):
    """A profiles CSV in SI, read-only arrays in file order: ``kind`` "radial" (``r_um``),
    "line" (``x_um``) or "image" (``x_um``, ``y_um``); ``x``, ``y`` the positions in the
    instrument's frame (empty where the file has none), the apex (m) and whether each
    coordinate was given; ``r`` the distance from that apex. With ``apex = "per_frame"``:
    ``frames`` (F,) the distinct times (s) and ``frame_apex`` (F, 2) each frame's own
    estimate (m; ``apex`` the earliest's), ``r`` the distance from its frame's apex."""

    kind: str
    t: np.ndarray
    r: np.ndarray
    h: np.ndarray
    x: np.ndarray
    y: np.ndarray
    apex: tuple = (0.0, 0.0)
    apex_given: tuple = (True, True)
    frames: np.ndarray | None = None
    frame_apex: np.ndarray | None = None


def _profile_columns(names: Sequence[str]):
    """The columns a profiles header asks for, and their check: an ``x_um`` column makes
    it a line, with ``y_um`` an image; otherwise the radial ``t_s,r_um,h_nm``."""
    if "x_um" in names:
        return (IMAGE_COLUMNS if "y_um" in names else LINE_COLUMNS), _check_positioned
    return PROFILE_COLUMNS, _check_signs


def _read_profiles(path: Path, radius_m: float, apex_um=(None, None),
                   where: str | None = None, per_frame: bool = False) -> Profiles:
    """Read a profiles CSV (``t_s,r_um,h_nm``, ``t_s,x_um,h_nm`` or
    ``t_s,x_um,y_um,h_nm``). ``apex_um``: the run's ``apex_x_um``, ``apex_y_um`` (None
    where not given), which hold the apex instead of its estimate from the earliest frame
    (``estimate_apex``); ``where`` names the run's table in messages about them.
    ``per_frame`` (``apex = "per_frame"``, never with ``apex_um``): each frame's apex
    estimated from that frame alone."""
    where = where or str(path)
    wanted, columns, numbers = _read_chosen_columns(path, _profile_columns)
    t, h_nm = columns[0], columns[-1]
    empty = _frozen(np.zeros(0))
    kind = {PROFILE_COLUMNS: "radial", LINE_COLUMNS: "line", IMAGE_COLUMNS: "image"}[wanted]
    if kind == "radial" and per_frame:
        raise ExperimentError(
            f"{where}: apex = \"per_frame\" fits an apex per frame of profiles in an "
            f"instrument's frame (t_s,x_um,h_nm or t_s,x_um,y_um,h_nm); {path.name} gives "
            "r_um, the distance from the apex itself: remove the key")
    if kind == "radial":
        given = [k for k, v in zip(("apex_x_um", "apex_y_um"), apex_um) if v is not None]
        if given:
            raise ExperimentError(
                f"{where}: {given[0]} places the apex of profiles in an instrument's frame "
                f"(t_s,x_um,h_nm or t_s,x_um,y_um,h_nm); {path.name} gives r_um, the "
                f"distance from the apex itself: remove {given[0]}")
        r_um = columns[1]
        _check_duplicates(t, (r_um,), ("r_um",), numbers, path)
        _warn_units(r_um, h_nm, radius_m, path)
        return Profiles(kind, _frozen(t), _frozen(r_um / 1e6), _frozen(h_nm / 1e9), empty,
                        empty)
    if kind == "line" and apex_um[1] is not None:
        raise ExperimentError(
            f"{where}: apex_y_um places an image's apex, and {path.name} is a line "
            f"(t_s,x_um,h_nm: a line through the apex has no y): remove apex_y_um")
    x_um = columns[1]
    y_um = columns[2] if kind == "image" else None
    coords = (x_um,) if y_um is None else (x_um, y_um)
    _check_duplicates(t, coords, ("x_um", "y_um")[:len(coords)], numbers, path)
    if per_frame:
        return _per_frame_profiles(path, kind, t, x_um, y_um, h_nm, radius_m)
    x_c, y_c = apex_um[0], apex_um[1] if kind == "image" else 0.0
    if x_c is None or y_c is None:
        try:
            est = estimate_apex(t, x_um * 1e-6, h_nm * 1e-9,
                                None if y_um is None else y_um * 1e-6)
        except ValueError as err:
            keys = "apex_x_um" + (" and apex_y_um" if kind == "image" else "")
            raise ExperimentError(f"{path}: {err}; give {keys} in the [[run]] table") from None
        x_c = est[0] * 1e6 if x_c is None else x_c
        y_c = est[1] * 1e6 if y_c is None else y_c
    r_um = np.abs(x_um - x_c) if y_um is None else np.hypot(x_um - x_c, y_um - y_c)
    _warn_units(r_um, h_nm, radius_m, path)
    return Profiles(kind, _frozen(t), _frozen(r_um / 1e6), _frozen(h_nm / 1e9),
                    _frozen(x_um / 1e6), empty if y_um is None else _frozen(y_um / 1e6),
                    (x_c * 1e-6, y_c * 1e-6),
                    (apex_um[0] is not None, kind != "image" or apex_um[1] is not None))


def _per_frame_profiles(path: Path, kind: str, t, x_um, y_um, h_nm,
                        radius_m: float) -> Profiles:
    """A line or image whose apex drifts: each frame (each distinct ``t_s``) gets its own
    apex, estimated from that frame's points alone (``estimate_apex``), and each point's
    ``r`` is the distance from its own frame's apex."""
    frames = np.unique(t)
    apex = np.zeros((frames.size, 2))
    index = np.searchsorted(frames, t)
    for f in range(frames.size):
        sel = index == f
        try:
            apex[f] = estimate_apex(t[sel], x_um[sel] * 1e-6, h_nm[sel] * 1e-9,
                                    None if y_um is None else y_um[sel] * 1e-6,
                                    frame="the frame")
        except ValueError as err:
            raise ExperimentError(
                f"{path}: {err}; apex = \"per_frame\" places each frame's apex from that "
                "frame alone (remove the frame, or fit one apex per run)") from None
    x_c, y_c = apex[index, 0] * 1e6, apex[index, 1] * 1e6
    r_um = np.abs(x_um - x_c) if y_um is None else np.hypot(x_um - x_c, y_um - y_c)
    _warn_units(r_um, h_nm, radius_m, path)
    empty = _frozen(np.zeros(0))
    return Profiles(kind, _frozen(t), _frozen(r_um / 1e6), _frozen(h_nm / 1e9),
                    _frozen(x_um / 1e6), empty if y_um is None else _frozen(y_um / 1e6),
                    (float(apex[0, 0]), float(apex[0, 1])), (False, kind != "image"),
                    _frozen(frames), _frozen(apex))


def _read_columns(path: Path, wanted: Sequence[str], check):
    """A CSV's ``wanted`` columns as float64 arrays, and the file's line number of each
    row. Every problem (no header, a missing column, a bad cell, a value ``check``
    refuses) is an ``ExperimentError`` naming the file and line."""
    _, columns, numbers = _read_chosen_columns(path, lambda names: (wanted, check))
    return columns, numbers


def _read_chosen_columns(path: Path, choose):
    """``_read_columns`` with the columns and their check chosen from the header's names
    (``choose(names) -> (wanted, check)``): (wanted, columns, line numbers)."""
    text = _decode(_read_bytes(path), str(path))
    lines = [(n, line) for n, line in _numbered_lines(text) if line.strip()]
    if not lines:
        raise ExperimentError(f"{path}: file is empty; expected a header "
                              f"{','.join(choose(())[0])}")
    wanted, check = choose(_cells(lines[0][1], f"{path}: line {lines[0][0]}"))
    wanted = tuple(wanted)
    columns = _header_columns(lines[0], path, wanted)
    rows = _data_rows(lines[1:], columns, path, wanted, check)
    return (wanted, [np.array(col, dtype=np.float64) for col in zip(*rows)],
            [n for n, _ in lines[1:]])


def _read_force(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a force CSV (``t_s,F_N``); returns read-only ``t`` (s, strictly increasing
    as required) and ``F`` (N, repulsive positive)."""
    (t, f), numbers = _read_columns(path, FORCE_COLUMNS, _check_time)
    _check_increasing(t, numbers, path, "a force curve")
    f_scale = float(np.max(np.abs(f)))
    if f_scale > 1.0:
        _warn_unit(path, f"largest |F_N| is {f_scale:.3g} N, over 1 N: these look like "
                   "nN, uN or mN typed as newtons")
    return _frozen(t), _frozen(f)


def _check_time(values: Sequence[float], texts: Sequence[str], where: str) -> None:
    if values[0] < 0.0:
        raise ExperimentError(
            f"{where}: t_s must not be negative (time since the motor started), got "
            f"{texts[0]}")


def _numbered_lines(text: str) -> Iterable[tuple[int, str]]:
    """Lines numbered as an editor shows them (split on newlines only, unlike splitlines)."""
    for number, line in enumerate(text.split("\n"), 1):
        yield number, line.rstrip("\r")


def _cells(line: str, where: str) -> list[str]:
    """One CSV line's cells, whitespace-trimmed (quoted cells allowed)."""
    try:
        return [cell.strip() for cell in next(csv.reader([line]))]
    except csv.Error as exc:  # e.g. a cell over the csv module's size limit
        raise ExperimentError(f"{where}: not a valid CSV line: {exc}") from None


def _header_columns(numbered: tuple[int, str], path: Path,
                    wanted: Sequence[str]) -> list[str]:
    """Header names; every ``wanted`` column present, each name once."""
    number, line = numbered
    where = f"{path}: line {number}"
    names = _cells(line, where)
    expected = ",".join(wanted)
    if names and _parses_as_float(names[0]):
        raise ExperimentError(
            f"{where}: no header: the first line looks like data; add the header {expected}"
        )
    missing = [c for c in wanted if c not in names]
    if missing:
        found = ", ".join(repr(n) for n in names)
        raise ExperimentError(
            f"{where}: header is missing column(s) {', '.join(missing)} (found {found}); "
            f"expected {expected} (units are part of the names)"
        )
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ExperimentError(f"{where}: header repeats column(s) {', '.join(repeated)}")
    extra = [n for n in names if n not in wanted]
    if extra:
        _warn(
            f"{where}: ignoring extra column(s) {', '.join(repr(n) for n in extra)}; "
            f"only {expected} are read"
        )
    return names


def _data_rows(lines: Sequence[tuple[int, str]], columns: Sequence[str], path: Path,
               wanted: Sequence[str], check) -> list[tuple[float, ...]]:
    """Every data row as a tuple in ``wanted`` order; any bad row is an error, never
    skipped. ``check(values, texts, where)`` refuses impossible values."""
    if not lines:
        raise ExperimentError(
            f"{path}: no data rows after the header; a run needs measured points"
        )
    positions = [columns.index(c) for c in wanted]
    rows = []
    for number, line in lines:
        where = f"{path}: line {number}"
        cells = _cells(line, where)
        if len(cells) != len(columns):
            raise ExperimentError(
                f"{where}: expected {len(columns)} cells ({','.join(columns)}), "
                f"got {len(cells)}: {line.strip()!r}"
            )
        texts = [cells[i] for i in positions]
        values = tuple(_cell_value(text, name, where) for text, name in zip(texts, wanted))
        check(values, texts, where)
        rows.append(values)
    return rows


def _cell_value(cell: str, column: str, where: str) -> float:
    """One cell as a finite float; ``where`` is ``"file: line N"``."""
    if not cell:
        raise ExperimentError(f"{where}: {column} cell is empty")
    try:
        value = float(cell)
    except ValueError:
        raise ExperimentError(f"{where}: {column} is not a number: {cell!r}") from None
    if not math.isfinite(value):
        raise ExperimentError(f"{where}: {column} must be finite, got {cell!r}")
    return value


def _check_signs(values: Sequence[float], texts: Sequence[str], where: str) -> None:
    """Times and radii start at zero; a film thickness is strictly positive.

    ``values`` and ``texts`` are ``(t_s, r_um, h_nm)`` parsed and as written.
    """
    (t, r, h), (t_text, r_text, h_text) = values, texts
    if t < 0.0:
        raise ExperimentError(
            f"{where}: t_s must not be negative (time since the motor started), got {t_text}"
        )
    if r < 0.0:
        raise ExperimentError(
            f"{where}: r_um must not be negative (a radial distance), got {r_text}"
        )
    if h <= 0.0:
        raise ExperimentError(
            f"{where}: h_nm must be positive (a film thickness), got {h_text}"
        )


def _check_positioned(values: Sequence[float], texts: Sequence[str], where: str) -> None:
    """A row in an instrument's frame (``x_um``, ``y_um`` may be negative): time since
    the motor started, and a positive gap (the last value)."""
    _check_time(values, texts, where)
    if values[-1] <= 0.0:
        raise ExperimentError(
            f"{where}: h_nm must be positive (a film thickness), got {texts[-1]}")


def _check_duplicates(t: np.ndarray, coords, names, lines: Sequence[int], path: Path) -> None:
    """The same (t, r) (or (t, x), (t, x, y)) twice is a copy-paste slip: which value is
    the measurement?"""
    pair = _first_duplicate(t, *coords)
    if pair is not None:
        first, second = pair
        at = ", ".join(f"{name} = {c[second]:g}" for name, c in zip(names, coords))
        raise ExperimentError(
            f"{path}: line {lines[second]} repeats the point t_s = {t[second]:g}, "
            f"{at} of line {lines[first]}"
        )


def _first_duplicate(t: np.ndarray, *coords: np.ndarray) -> tuple[int, int] | None:
    """Indices ``(earlier, later)`` of the first repeated ``(t, r)`` (or ``(t, x, y)``)
    point, if any."""
    seen: dict[tuple, int] = {}
    for i, key in enumerate(zip(t.tolist(), *(c.tolist() for c in coords))):
        if key in seen:
            return seen[key], i
        seen[key] = i
    return None


def _warn_units(r_um: np.ndarray, h_nm: np.ndarray, radius_m: float, path: Path) -> None:
    """Catch the classic slip of a column written in another unit than its name says."""
    h_median = float(np.median(h_nm))
    if h_median < 1.0:
        _warn_unit(path, f"median h_nm is {h_median:.3g} nm, below 1 nm: these look like "
                   "metres or micrometres typed as nanometres")
    elif h_median > 1e6:
        _warn_unit(path, f"median h_nm is {h_median:.3g} nm, over 1 mm: these look like "
                   "picometres, or not a film thickness at all")
    r_median, r_max = float(np.median(r_um)), float(np.max(r_um))
    if r_median > 1e5:
        _warn_unit(path, f"median r_um is {r_median:.3g} um, over 10 cm: these look like "
                   "nanometres typed as micrometres")
    elif 0.0 < r_max < 1e-2:
        _warn_unit(path, f"largest r_um is {r_max:.3g} um, under 10 nm: these look like "
                   "metres or millimetres typed as micrometres")
    elif r_max / 1e6 >= radius_m:
        _warn_unit(path, f"largest r_um is {r_max:.6g} um, beyond the sphere radius "
                   f"{radius_m:g} m: check the units of r_um and radius_m")


def _warn_unit(path: Path, text: str) -> None:
    _warn(f"{path}: {text}")


def _check_response_row(values: Sequence[float], texts: Sequence[str], where: str) -> None:
    f, d = values[0], values[1]
    if f <= 0.0:
        raise ExperimentError(f"{where}: f_Hz must be positive, got {texts[0]}")
    if d <= 0.0:
        raise ExperimentError(f"{where}: D_nm must be positive (a mean gap), got {texts[1]}")


def _check_increasing(t: np.ndarray, numbers, path: Path, what: str) -> None:
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise ExperimentError(
            f"{path}: line {numbers[i]}: t_s = {t[i]:g} does not follow t_s = {t[i - 1]:g} "
            f"of the line before: {what}'s times must increase strictly")


def write_profiles_csv(
    path: str | os.PathLike[str],
    t_s: Any,
    r_m: Any,
    h_m: Any,
    *,
    overwrite: bool = False,
) -> Path:
    """Write profiles in the measured-data format: header ``t_s,r_um,h_nm``.

    Inputs are SI (``t_s`` in s, ``r_m`` and ``h_m`` in m); they are written in seconds,
    micrometres and nanometres at full (shortest round-trip) precision. Refuses to
    replace an existing file unless ``overwrite=True``, and refuses points that
    :func:`load_experiment` would reject. Returns the path written.
    """
    path = Path(path)
    t, r_um, h_nm = _writable_columns(t_s, r_m, h_m, path)
    lines = [",".join(PROFILE_COLUMNS)]
    # repr is the shortest text that parses back to the same double.
    lines += [f"{a!r},{b!r},{c!r}" for a, b, c in zip(t.tolist(), r_um.tolist(), h_nm.tolist())]
    try:
        # "x" refuses an existing file atomically, without a check-then-write race.
        with open(path, "w" if overwrite else "x", encoding="utf-8", newline="") as f:
            f.write("\n".join(lines) + "\n")
    except FileExistsError:
        raise ExperimentError(f"{path}: file exists; pass overwrite=True to replace it") from None
    except OSError as exc:
        raise ExperimentError(f"{path}: cannot write file: {exc.strerror or exc}") from None
    return path


def _writable_columns(
    t_s: Any, r_m: Any, h_m: Any, path: Path
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Columns in file units (s, um, nm), checked so the file will load again."""
    t, r, h = (np.asarray(a, dtype=np.float64) for a in (t_s, r_m, h_m))
    if not (t.ndim == r.ndim == h.ndim == 1 and t.shape == r.shape == h.shape):
        raise ExperimentError(
            f"{path}: t_s, r_m, h_m must be 1-D arrays of one length, got shapes "
            f"{t.shape}, {r.shape}, {h.shape}"
        )
    if t.size == 0:
        raise ExperimentError(f"{path}: no points to write")
    problems = {
        "values that are not finite": ~(np.isfinite(t) & np.isfinite(r) & np.isfinite(h)),
        "negative t_s": t < 0.0,
        "negative r": r < 0.0,
        "non-positive h": h <= 0.0,
    }
    for what, bad in problems.items():
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ExperimentError(
                f"{path}: refusing to write {what} (point {i}: t = {t[i]!r} s, r = {r[i]!r} m, "
                f"h = {h[i]!r} m); the loader would reject the file"
            )
    r_um, h_nm = r * 1e6, h * 1e9
    pair = _first_duplicate(t, r_um)
    if pair is not None:
        raise ExperimentError(
            f"{path}: refusing to write points {pair[0]} and {pair[1]}: same t_s and r"
        )
    return t, r_um, h_nm


def _parses_as_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
