"""Read one AFM force curve from an instrument file through the optional ``afmformats``.

``afmformats`` (the reader behind nanite and PyJibe) opens JPK ``.jpk-force`` /
``.jpk-force-map`` / ``.jpk-qi-*`` files, Asylum ``.ibw`` files, and its own
tab-separated (``.tab``) and HDF5 (``.h5``) exports, among others. It is an optional
dependency (``pip install -e '.[afm]'``), imported only inside :func:`read_afm_curve`,
so this module costs nothing to import without it.

Sign conventions, as afmformats gives the columns (checked on JPK and Asylum example
files from afmformats' own test data):

* ``"height (piezo)"`` (m) is the height of the cantilever base set by the z piezo
  (JPK: the calibrated ``height`` channel; Asylum: the ``Raw``/``Height`` wave, negated
  by afmformats' reader). It DECREASES as the probe moves toward the surface: on the
  approach it falls to its minimum at the turning point, and rises on the retract.
  ``travel_m`` is therefore ``h[0] - h``: positive toward the surface.
* ``"height (measured)"`` (m), where present, is the same height as measured by the z
  sensor (JPK strain gauge or capacitive sensor; Asylum ZSnsr), with the same sign.
* ``"force"`` (N) is the cantilever deflection times the spring constant, positive when
  the cantilever bends away from the surface: a repulsive contact force is positive
  (it peaks at the turning point). Its baseline offset is left as recorded.
* ``"time"`` (s) runs on from the approach into the retract on one axis.
* ``"segment"`` is 0 for the approach (JPK "extend") and 1 for the retract.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SEGMENTS", "AfmCurve", "AfmError", "AfmFile", "read_afm_curve", "read_afm_curves"]

#: The accepted values of ``segment``.
SEGMENTS = ("approach", "retract", "both")

_INSTALL = "pip install -e '.[afm]'"
# afmformats' column names for the quantities read here.
_TIME, _PIEZO, _MEASURED, _FORCE, _SEGMENT = (
    "time", "height (piezo)", "height (measured)", "force", "segment")
_SEGMENT_CODE = {"approach": 0, "retract": 1}  # afmformats' force-distance labels
_MAX_REASON = 240  # characters of a library message quoted in an AfmError


class AfmError(ValueError):
    """An AFM file that cannot be read as asked; the one-line message names the file."""


@dataclass(frozen=True, eq=False)
class AfmCurve:
    """One force curve, or one segment of it, in SI units; the arrays are read-only float64.

    ``t_s`` (s) is the file's own time axis (not shifted: a retract starts where it
    started in the file), strictly increasing. ``travel_m`` (m) is the piezo travel
    toward the surface, positive = approaching, zero at the first returned sample,
    from the recorded piezo height. ``travel_measured_m`` is the same from the z
    sensor's measured height, or ``None`` when the file has no such column. ``force_N``
    (N) is the force on the probe, repulsive positive, baseline as recorded.
    ``segment`` is "approach", "retract" or "both"; ``index`` the curve's position in
    the file; ``metadata`` afmformats' metadata under its own keys and units (e.g.
    "spring constant" N/m, "sensitivity" m/V, "setpoint" N, "speed approach" m/s,
    "rate approach" Hz, "imaging mode", "software").
    """

    t_s: np.ndarray
    travel_m: np.ndarray
    force_N: np.ndarray
    segment: str
    source: Path
    metadata: dict[str, Any]
    index: int = 0
    travel_measured_m: np.ndarray | None = None

    @property
    def spring_constant_N_per_m(self) -> float | None:
        """The cantilever spring constant the file records (N/m), or None."""
        value = self.metadata.get("spring constant")
        return None if value is None else float(value)

    def __len__(self) -> int:
        return int(self.t_s.size)


def read_afm_curve(
    path: str | Path,
    segment: str = "approach",
    where: str | None = None,
    *,
    index: int | None = None,
) -> AfmCurve:
    """Read one force-distance curve from an AFM file with afmformats.

    ``segment`` is "approach", "retract" or "both" (the approach followed by the
    retract, on one time axis). ``where`` (e.g. ``"exp.toml: [[run]] #1: afm"``)
    prefixes every error message. ``index`` picks a curve in a file holding several
    (a force map); a file with one curve needs none, and one with several refuses
    to guess.

    Raises :class:`AfmError` (a ``ValueError``) with a one-line message naming the
    file for a missing or unreadable file, an unsupported extension, a file without
    a time, piezo height or force column, non-finite values, a time axis that is not
    strictly increasing, a bad ``segment`` or ``index``, and when afmformats is not
    installed.
    """
    path, fail = Path(path), _failing(path, where)
    if index is not None:
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)):
            raise fail(f"index must be a whole number, got {index!r}")
        index = int(index)
    curves = _open_curves(path, segment, fail)
    with _quiet_loader_tracebacks():
        curve, index = _pick_curve(curves, index, fail)
    return _read_curve(curve, index, segment, path, fail)


def read_afm_curves(path: str | Path, segment: str = "approach",
                    where: str | None = None) -> "AfmFile":
    """Every force-distance curve of an AFM file (a force map, a QI series, an .h5
    holding several), opened once: ``AfmFile``, whose ``curve(k)`` reads curve k as
    ``read_afm_curve(path, segment, index=k)`` does and whose ``position(k)`` gives
    where on the sample it was taken. Raises :class:`AfmError` as ``read_afm_curve``."""
    path, fail = Path(path), _failing(path, where)
    curves = _open_curves(path, segment, fail)
    if len(curves) == 0:
        raise fail("afmformats found no curve in it")
    return AfmFile(path, segment, curves, fail)


class AfmFile:
    """The curves of one AFM file, read on demand (``read_afm_curves``)."""

    def __init__(self, path: Path, segment: str, curves, fail):
        self.path, self.segment, self._curves, self._fail = path, segment, curves, fail

    def __len__(self) -> int:
        return len(self._curves)

    def curve(self, k: int) -> AfmCurve:
        with _quiet_loader_tracebacks():
            curve, k = _pick_curve(self._curves, int(k), self._fail)
        return _read_curve(curve, k, self.segment, self.path, self._fail)

    def position(self, k: int) -> dict[str, Any]:
        """Curve k's place in the map: ``ix``, ``iy`` (grid indices) and ``x_m``,
        ``y_m`` (stage position, m) where the file records them, else None each."""
        with _quiet_loader_tracebacks():
            try:
                meta = self._curves[int(k)].metadata
                out = {}
                for name, key in (("ix", "grid index x"), ("iy", "grid index y"),
                                  ("x_m", "position x"), ("y_m", "position y")):
                    value = meta[key] if key in meta else None
                    out[name] = None if value is None else (
                        int(value) if name in ("ix", "iy") else float(value))
                return out
            except (KeyboardInterrupt, SystemExit, GeneratorExit):
                raise
            except BaseException as exc:
                raise self._fail(f"curve {k}: its position cannot be read "
                                 f"({_library_message(exc, _import_afmformats(self._fail))})"
                                 ) from None


def _failing(path, where):
    label = f"{where}: {path}" if where else str(path)

    def fail(problem: str) -> AfmError:
        return AfmError(f"{label}: {problem}")

    return fail


def _open_curves(path: Path, segment: str, fail):
    """afmformats' curve list of ``path`` (lazily read), with its errors as AfmError."""
    if not isinstance(segment, str) or segment not in SEGMENTS:
        raise fail(f"segment must be one of {', '.join(map(repr, SEGMENTS))}, "
                   f"got {segment!r}")
    if not path.exists():
        raise fail("no such file")
    if not path.is_file():
        raise fail("not a file")
    afmformats = _import_afmformats(fail)
    _check_suffix(path, afmformats, fail)
    with _quiet_loader_tracebacks():
        try:
            return afmformats.load_data(path)
        except (KeyboardInterrupt, SystemExit, GeneratorExit):
            raise
        except BaseException as exc:  # afmformats' own errors derive from BaseException
            raise fail(_library_message(exc, afmformats)) from None


def _read_curve(curve, index: int, segment: str, path: Path, fail) -> AfmCurve:
    """One afmformats curve's columns, checked, as an ``AfmCurve``."""
    with _quiet_loader_tracebacks():
        try:
            columns = list(curve.columns)
            missing = [c for c in (_TIME, _PIEZO, _FORCE, _SEGMENT) if c not in columns]
            if missing:
                raise fail(_missing_columns_message(missing, columns, path))
            data = {c: np.asarray(curve[c]) for c in (_TIME, _PIEZO, _FORCE, _SEGMENT)}
            if _MEASURED in columns:
                data[_MEASURED] = np.asarray(curve[_MEASURED])
            metadata = _plain_metadata(curve.metadata)
        except AfmError:
            raise
        except (KeyboardInterrupt, SystemExit, GeneratorExit):
            raise
        except BaseException as exc:  # afmformats' own errors derive from BaseException
            raise fail(_library_message(exc, _import_afmformats(fail))) from None
    return _assemble(data, segment, path, metadata, index, fail)


def _import_afmformats(fail):
    try:
        import afmformats
    except ImportError as exc:
        why = "is not installed" if exc.name == "afmformats" else f"cannot be imported ({exc})"
        raise fail(f"reading AFM files needs the optional package afmformats, which {why}: "
                   f"{_INSTALL}") from None
    return afmformats


def _check_suffix(path: Path, afmformats, fail) -> None:
    known = list(afmformats.supported_extensions)
    if path.suffix in known:
        return
    shown = ", ".join(known)
    if path.suffix.lower() in known:
        raise fail(f"afmformats matches extensions case-sensitively: rename it to "
                   f"{path.stem}{path.suffix.lower()} (it reads {shown})")
    kind = f"file type {path.suffix!r}" if path.suffix else "file without an extension"
    raise fail(f"unsupported {kind}; afmformats reads {shown}")


def _pick_curve(curves, index: int | None, fail):
    count = len(curves)
    if count == 0:
        raise fail("afmformats found no curve in it")
    if index is None:
        if count > 1:
            raise fail(f"holds {count} curves; choose one with index=0..{count - 1}")
        index = 0
    elif not 0 <= index < count:
        raise fail(f"index={index} is out of range: the file holds {count} "
                   f"curve{'s' if count > 1 else ''} (index 0..{count - 1})")
    curve = curves[index]
    modality = getattr(curve, "modality", "force-distance")
    if modality != "force-distance":
        raise fail(f"curve {index} is a {modality} measurement; only force-distance "
                   f"curves (an approach and a retract) are read")
    return curve, index


def _missing_columns_message(missing: list[str], columns: list[str], path: Path) -> str:
    text = (f"afmformats gives no {' / '.join(map(repr, missing))} column "
            f"(it has {', '.join(map(repr, columns))})")
    if _TIME in missing and path.suffix == ".ibw":
        text += ("; afmformats reads no time from Asylum .ibw files, and their sampling "
                 "metadata does not reconstruct it reliably")
    return text


def _assemble(data: dict[str, np.ndarray], segment: str, path: Path,
              metadata: dict[str, Any], index: int, fail) -> AfmCurve:
    sizes = {name: values.shape for name, values in data.items()}
    if any(len(shape) != 1 for shape in sizes.values()) or len(set(sizes.values())) != 1:
        raise fail(f"the columns are not 1-D arrays of one length: {sizes}")
    labels = data[_SEGMENT]
    unknown = sorted({int(v) for v in np.unique(labels)} - set(_SEGMENT_CODE.values()))
    if unknown:
        raise fail(f"unexpected segment labels {unknown} (expected 0 = approach, "
                   f"1 = retract)")
    if segment == "both":
        rows = np.concatenate([np.flatnonzero(labels == 0), np.flatnonzero(labels == 1)])
    else:
        rows = np.flatnonzero(labels == _SEGMENT_CODE[segment])
    if rows.size < 2:
        what = "samples" if segment == "both" else f"{segment} samples"
        raise fail(f"has {rows.size} {what}; a curve needs at least 2")

    picked = {}
    for name, values in data.items():
        if name == _SEGMENT:
            continue
        try:
            column = np.asarray(values[rows], dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise fail(f"column {name!r} is not numeric ({exc})") from None
        bad = ~np.isfinite(column)
        if bad.any():
            first = int(rows[np.argmax(bad)])
            raise fail(f"column {name!r} has {int(bad.sum())} non-finite value(s) in the "
                       f"{segment} (first at sample {first})")
        picked[name] = column

    t = picked[_TIME]
    steps = np.diff(t)
    if (steps <= 0).any():
        k = int(np.argmax(steps <= 0))
        raise fail(f"time is not strictly increasing in the {segment}: sample "
                   f"{int(rows[k + 1])} at {t[k + 1]:.9g} s follows sample {int(rows[k])} "
                   f"at {t[k]:.9g} s")

    height = picked[_PIEZO]
    metadata["height (piezo) at first sample"] = float(height[0])  # m: travel's zero
    travel = height[0] - height  # the height falls toward the surface: travel rises
    measured = picked.get(_MEASURED)
    travel_measured = None if measured is None else measured[0] - measured

    arrays = [t, travel, picked[_FORCE]] + ([travel_measured] if measured is not None else [])
    for values in arrays:
        values.setflags(write=False)
    return AfmCurve(t_s=t, travel_m=travel, force_N=picked[_FORCE], segment=segment,
                    source=path, metadata=metadata, index=index,
                    travel_measured_m=travel_measured)


def _plain_metadata(meta) -> dict[str, Any]:
    """afmformats' metadata as a plain dict of Python scalars, strings and Paths."""
    plain: dict[str, Any] = {}
    for key in list(meta.keys()):
        value = meta[key]  # resolves afmformats' lazily computed values
        if isinstance(value, np.generic):
            value = value.item()
        plain[str(key)] = value
    return plain


def _library_message(exc: BaseException, afmformats) -> str:
    errors = afmformats.errors
    if isinstance(exc, errors.MissingMetaDataError):
        keys = ", ".join(map(repr, getattr(exc, "meta_keys", []))) or str(exc)
        return (f"afmformats cannot convert it to SI units: the file lacks the metadata "
                f"{keys} (a force needs the cantilever's spring constant and sensitivity)")
    if isinstance(exc, errors.FileFormatNotSupportedError):
        return ("afmformats does not recognise its content as a file it can read "
                "(corrupt, truncated, or another format under this extension)")
    reason = " ".join(str(exc).split()) or "no message"
    if len(reason) > _MAX_REASON:
        reason = reason[:_MAX_REASON - 3] + "..."
    return f"afmformats cannot read it ({type(exc).__name__}: {reason})"


class _DropTracebacks(logging.Filter):
    """Drops afmformats' "Loader failed ... Traceback follows." records."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not (record.exc_info and record.levelno >= logging.ERROR)


@contextlib.contextmanager
def _quiet_loader_tracebacks() -> Iterator[None]:
    # afmformats.load_data logs every loader failure with logger.exception before
    # re-raising; with no logging configured, Python prints that traceback to stderr.
    # The failure comes back to the user as one AfmError line instead.
    logger = logging.getLogger("afmformats.formats")
    quiet = _DropTracebacks()
    logger.addFilter(quiet)
    try:
        yield
    finally:
        logger.removeFilter(quiet)
