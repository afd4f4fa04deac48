"""Reading measured experiments: one TOML file plus one profiles CSV per run.

The format is described in ``docs/data-format.md``. Everything the files hold is
converted to SI here, at the edge, so the rest of the project only sees metres,
seconds, pascals and newtons. Every mistake in the input is reported as an
:class:`ExperimentError` whose message names the file, the line (CSV) or the key
(TOML) and the offending value; suspicious but legal input (unknown keys, values that
look like the wrong unit) gives an :class:`ExperimentWarning` instead.

This module is pure numpy and the standard library on purpose: reading a file must
not pull in jax.
"""

from __future__ import annotations

import csv
import difflib
import math
import os
import sys
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser under its old name
    import tomli as tomllib  # type: ignore[no-redef]

__all__ = [
    "ExperimentError",
    "ExperimentWarning",
    "Run",
    "Experiment",
    "load_experiment",
    "estimate_initial_gap",
    "write_profiles_csv",
    "PROFILE_COLUMNS",
    "FORCE_COLUMNS",
]

#: Header of a profiles CSV: time (s), radial position (um), film thickness (nm).
PROFILE_COLUMNS = ("t_s", "r_um", "h_nm")
#: Header of a force CSV: time (s), force on the sphere (N, repulsive positive).
FORCE_COLUMNS = ("t_s", "F_N")
#: Header of a measured-drive CSV: time (s), motor travel toward the film (nm).
DRIVE_COLUMNS = ("t_s", "travel_nm")
#: Header of a dynamic-response CSV: frequency (Hz), mean gap (nm), G' and G'' (N/m).
RESPONSE_COLUMNS = ("f_Hz", "D_nm", "G_real_N_per_m", "G_imag_N_per_m")
# A force fitted until the model's minimum gap reaches a floor starts from the samples
# before this fraction of the largest force (the hydrodynamic approach, before contact);
# the fit then moves the cut to where its model reaches the floor.
_START_FORCE_FRACTION = 0.25
#: The model's minimum-gap floor (m), ``SolverOptions.min_gap_m``'s default: an AFM curve
#: is fitted until the model's gap reaches it unless ``afm_max_force_N`` or
#: ``fit_until_gap_nm`` says otherwise.
MODEL_GAP_FLOOR_M = 1e-9

# Points whose time stamps differ by less than this belong to the same frame.
_SAME_FRAME_S = 1e-9

# Keys each table may hold. Used to flag typos, and to say where a misplaced key
# belongs.
_TOP_KEYS = ("fluid", "sphere", "spring", "film", "run")
_TABLE_KEYS: dict[str, tuple[str, ...]] = {
    "fluid": ("viscosity_Pa_s",),
    "sphere": ("radius_m",),
    "spring": ("stiffness_N_per_m",),
    "film": ("poisson_ratio", "thickness_um"),
    "run": ("velocity_nm_per_s", "profiles", "initial_gap_nm", "motor_stop_s", "duration_s",
            "schedule", "force", "drive", "afm", "afm_segment", "afm_index",
            "afm_max_force_N", "afm_force_offset_N", "fit_until_gap_nm", "response"),
}
_HOME_TABLE = {key: table for table, keys in _TABLE_KEYS.items() for key in keys}
_REQUIRED_KEYS = {"fluid": "viscosity_Pa_s", "sphere": "radius_m",
                  "spring": "stiffness_N_per_m", "film": "poisson_ratio"}


class ExperimentError(ValueError):
    """Bad experiment input; the message names the file, the line or key, and the problem."""


class ExperimentWarning(UserWarning):
    """Legal but suspicious experiment input (unknown key, a value in the wrong unit?)."""


@dataclass(frozen=True, eq=False)
class Run:
    """One measured (or to-be-simulated) run, in SI units.

    ``t_s`` (s), ``r_m`` (m) and ``h_m`` (m) are the measured profile points in file
    order, one entry per CSV row, read-only; empty (shape ``(0,)``) for a run without a
    profiles file. ``force_t_s`` (s) and ``force_N`` (N, repulsive positive) are the
    measured force, likewise. ``initial_gap_m`` is the undeformed central gap at rest (m),
    given (``initial_gap_given``) or estimated from the earliest profile.

    The motor: ``velocity_m_per_s`` with an optional ``motor_stop_s``, or a
    ``schedule`` of (duration s, velocity m/s) segments; then ``velocity_m_per_s`` is the
    schedule's largest |velocity| (the solver's scale) and ``segments`` is the one form
    every consumer reads.
    """

    index: int
    name: str
    velocity_m_per_s: float
    t_s: np.ndarray
    r_m: np.ndarray
    h_m: np.ndarray
    initial_gap_m: float
    initial_gap_given: bool
    motor_stop_s: float | None
    duration_s: float | None
    profiles_path: Path | None
    schedule: tuple[tuple[float, float], ...] | None = None
    force_t_s: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(0)))
    force_N: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(0)))
    force_path: Path | None = None
    # A measured drive (``drive`` CSV or an AFM file's height) reduced to ``schedule``:
    # its source and the largest distance (m) of a recorded sample from the schedule.
    drive_path: Path | None = None
    drive_deviation_m: float | None = None
    # A measured dynamic response G*(f, D) (``response`` CSV): frequencies (Hz), mean
    # gaps (m) and G* = G' + i G'' (N/m), shape (K,) each. Such a run has no drive.
    response_f_Hz: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(0)))
    response_D_m: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(0)))
    response_G: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=complex))
    response_path: Path | None = None
    # The force fitted until the model's minimum gap falls to ``force_until_gap_m`` (m;
    # None: every sample in ``force_t_s``). Then ``force_t_s``/``force_N`` hold the samples
    # of the current cut and ``force_all_t_s``/``force_all_N`` every candidate sample;
    # the fit moves the cut to where its fitted model reaches that gap (``cut_force``).
    force_until_gap_m: float | None = None
    force_all_t_s: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(0)))
    force_all_N: np.ndarray = field(default_factory=lambda: _frozen(np.zeros(0)))

    @property
    def has_profiles(self) -> bool:
        """Whether the run has measured profile points to compare against."""
        return self.t_s.size > 0

    @property
    def has_force(self) -> bool:
        """Whether the run has a measured force curve to compare against."""
        return self.force_t_s.size > 0

    @property
    def has_response(self) -> bool:
        """Whether the run is a measured dynamic response G*(f, D) (no time domain)."""
        return self.response_f_Hz.size > 0

    @property
    def has_data(self) -> bool:
        """Whether the run has time-domain data (profiles or force) to fit."""
        return self.has_profiles or self.has_force

    @property
    def t_end_s(self) -> float:
        """End of the run (s): ``duration_s`` or the schedule's total if given, else the
        last measured time."""
        if self.duration_s is not None:
            return float(self.duration_s)
        if self.schedule is not None:
            return float(sum(d for d, _ in self.schedule))
        if not self.has_data:
            raise ValueError(f"run {self.name!r} has neither duration_s nor data")
        return float(max(np.max(self.t_s, initial=0.0), np.max(self.force_t_s, initial=0.0)))

    @property
    def segments(self) -> tuple[np.ndarray, np.ndarray]:
        """The motor program as (durations s, velocities m/s), shape (S,) each, after
        which the motor holds: the schedule, or one approach segment (to the motor stop,
        or to the end of the run)."""
        if self.schedule is not None:
            arr = np.asarray(self.schedule, dtype=np.float64)
            return arr[:, 0].copy(), arr[:, 1].copy()
        end = self.t_end_s if self.motor_stop_s is None else self.motor_stop_s
        return np.asarray([float(end)]), np.asarray([self.velocity_m_per_s])

    def cut_force(self, samples: int) -> "Run":
        """This run with its force fitted over the first ``samples`` candidates (a run
        with ``force_until_gap_m``)."""
        samples = int(min(max(samples, 0), self.force_all_t_s.size))
        return replace(self, force_t_s=_frozen(self.force_all_t_s[:samples]),
                       force_N=_frozen(self.force_all_N[:samples]))

    @property
    def max_approach_m(self) -> float:
        """The motor's largest approach travel from its start (m; 0 if it only retracts)."""
        durations, velocities = self.segments
        travel = np.cumsum(durations * velocities)
        return float(max(0.0, np.max(travel)))


@dataclass(frozen=True)
class Experiment:
    """The apparatus and its runs, in SI units.

    ``viscosity_Pa_s`` (Pa s), ``radius_m`` (m), ``stiffness_N_per_m`` (N/m; None only
    when loaded with ``require_runs=False`` from a file without ``[spring]``),
    ``poisson_ratio`` (-), ``thickness_m`` (m, ``None`` for a half-space).
    """

    path: Path
    viscosity_Pa_s: float
    radius_m: float
    stiffness_N_per_m: float | None
    poisson_ratio: float
    thickness_m: float | None
    runs: tuple[Run, ...]


def _warn(message: str) -> None:
    """Warn, attributing the warning to the user's call rather than to this module."""
    frame, level = sys._getframe(0), 1
    while frame is not None and frame.f_globals.get("__name__") == __name__:
        frame, level = frame.f_back, level + 1
    warnings.warn(message, ExperimentWarning, stacklevel=level)


# --------------------------------------------------------------------------- TOML


def load_experiment(path: str | os.PathLike[str], *, require_runs: bool = True) -> Experiment:
    """Read an experiment TOML file and the profiles CSVs it names.

    Values are converted to SI. Raises :class:`ExperimentError` for any bad input.
    ``require_runs=False`` (for ``ehdjax response``, which needs only the fluid, the
    sphere and the film) makes ``[spring]`` and ``[[run]]`` optional: without them
    ``stiffness_N_per_m`` is None and ``runs`` empty; given, they are checked as usual.
    """
    path = Path(path)
    doc = _read_toml(path)
    where = str(path)
    _warn_unknown(doc, _TOP_KEYS, where, "top level")

    viscosity = _required(doc, "fluid", "viscosity_Pa_s", where)
    radius = _required(doc, "sphere", "radius_m", where)
    if require_runs or "spring" in doc:
        stiffness = _required(doc, "spring", "stiffness_N_per_m", where)
    else:
        stiffness = None
    film = _table(doc, "film", where, required=True)
    poisson = _number(film, "poisson_ratio", f"{where}: [film] ", required=True)
    if not 0.0 <= poisson <= 0.5:
        raise ExperimentError(
            f"{where}: [film] poisson_ratio must lie in [0, 0.5], "
            f"got {_show(film['poisson_ratio'])}"
        )
    thickness_um = _number(film, "thickness_um", f"{where}: [film] ", positive=True)
    # Ranges no real apparatus leaves: a value outside is most likely in another unit.
    _warn_outside(viscosity, 1e-4, 1e3, f"{where}: [fluid] viscosity_Pa_s",
                  "no liquid lies outside 1e-4..1e3 Pa s (water is 1e-3): is it in mPa s "
                  "(cP) instead of Pa s?")
    _warn_outside(radius, 1e-7, 1.0, f"{where}: [sphere] radius_m",
                  "real probes lie within 1e-7..1 m: is it in millimetres or micrometres "
                  "instead of metres?")

    tables = _run_tables(doc, where) if require_runs or doc.get("run") else []
    runs = tuple(_parse_run(table, i, path, radius, viscosity, stiffness)
                 for i, table in enumerate(tables, 1))
    _warn_duplicate_names(runs, where)
    return Experiment(
        path=path,
        viscosity_Pa_s=viscosity,
        radius_m=radius,
        stiffness_N_per_m=stiffness,
        poisson_ratio=poisson,
        thickness_m=None if thickness_um is None else thickness_um / 1e6,
        runs=runs,
    )


def _read_toml(path: Path) -> dict[str, Any]:
    """Parse the TOML file, turning every read or syntax failure into ExperimentError."""
    data = _read_bytes(path)
    text = _decode(data, str(path))
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # tomllib's message already carries "(at line L, column C)".
        raise ExperimentError(f"{path}: TOML syntax error: {exc}") from None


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


def _table(doc: Mapping[str, Any], name: str, where: str, *, required: bool) -> dict[str, Any]:
    """The ``[name]`` table (empty if absent and optional), with unknown keys flagged."""
    if name not in doc:
        if required:
            raise ExperimentError(
                f"{where}: missing table [{name}] (it must set {_REQUIRED_KEYS[name]})"
            )
        return {}
    table = doc[name]
    if not isinstance(table, dict):
        raise ExperimentError(
            f"{where}: {name} must be a table written [{name}], got {_show(table)}"
        )
    _warn_unknown(table, _TABLE_KEYS[name], where, f"[{name}]")
    return table


def _required(doc: Mapping[str, Any], table: str, key: str, where: str) -> float:
    """A required positive number ``key`` of table ``[table]``."""
    values = _table(doc, table, where, required=True)
    value = _number(values, key, f"{where}: [{table}] ", required=True, positive=True)
    assert value is not None
    return value


def _number(
    table: Mapping[str, Any],
    key: str,
    where: str,
    *,
    required: bool = False,
    positive: bool = False,
) -> float | None:
    """``table[key]`` as a finite float, or None when optional and absent.

    ``where`` names the file and table and ends in the separator before the key, so
    messages read as key paths: ``"exp.toml: [fluid] "``, ``"exp.toml: [[run]] #2: "``.
    """
    if key not in table:
        if required:
            raise ExperimentError(f"{where}{key} is missing")
        return None
    value = table[key]
    # bool is an int subclass in Python, but `true` is never a meaningful number here.
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        hint = " (remove the quotes)" if isinstance(value, str) and _parses_as_float(value) else ""
        kind = "a positive number" if positive else "a number"
        raise ExperimentError(f"{where}{key} must be {kind}, got {_show(value)}{hint}")
    try:
        number = float(value)
    except OverflowError:  # TOML integers are unbounded in tomllib
        number = math.inf
    if not math.isfinite(number):
        raise ExperimentError(f"{where}{key} must be finite, got {_show(value)}")
    if positive and number <= 0.0:
        raise ExperimentError(f"{where}{key} must be a positive number, got {_show(value)}")
    return number


def _parses_as_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _show(value: Any) -> str:
    """A value as the user would recognise it in their TOML file."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        text = repr(value)
        return text if len(text) <= 30 else f"{text[:12]}...({len(text)} digits)"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, list):
        return "an array"
    return f"{type(value).__name__} {value!r}"


def _warn_unknown(table: Mapping[str, Any], known: Sequence[str], where: str, label: str) -> None:
    """Warn about keys that are not part of the format: most are typos."""
    for key in table:
        if key in known:
            continue
        message = f"{where}: {label}: unknown key {key!r} is ignored"
        # A known key in the wrong table is more helpful to point home than to spell-check.
        home = _HOME_TABLE.get(key)
        if home is not None:
            message += "; it belongs in " + ("a [[run]] table" if home == "run" else f"[{home}]")
        elif close := difflib.get_close_matches(key, known, n=1):
            message += f"; did you mean {close[0]!r}?"
        _warn(message)


def _warn_outside(value: float | None, low: float, high: float, where: str, hint: str) -> None:
    """Warn when a value lies outside the range any real apparatus could have."""
    if value is not None and not low <= value <= high:
        _warn(f"{where} = {value:g} is implausible; {hint}")


def _run_tables(doc: Mapping[str, Any], where: str) -> list[dict[str, Any]]:
    """The ``[[run]]`` tables; at least one is required."""
    runs = doc.get("run")
    if runs is None or (isinstance(runs, list) and not runs):
        raise ExperimentError(f"{where}: no [[run]] table; each run needs one")
    if isinstance(runs, dict):
        raise ExperimentError(
            f"{where}: [run] must be written [[run]] (an array of tables, one per run)"
        )
    if not isinstance(runs, list) or not all(isinstance(r, dict) for r in runs):
        raise ExperimentError(f"{where}: run must be [[run]] tables, got {_show(runs)}")
    return runs


def _parse_run(table: dict[str, Any], index: int, toml_path: Path, radius_m: float,
               viscosity: float = 0.0, stiffness: float | None = None) -> Run:
    """One ``[[run]]`` table, with its profiles and force read and converted to SI."""
    where = f"{toml_path}: [[run]] #{index}"
    _warn_unknown(table, _TABLE_KEYS["run"], str(toml_path), f"[[run]] #{index}")
    key_path = f"{where}: "
    if "response" in table:
        return _parse_response_run(table, index, toml_path)
    if "afm" in table:
        return _parse_afm_run(table, index, toml_path, radius_m, viscosity, stiffness)
    schedule = _schedule(table, key_path)
    drive_path = _data_path(table, "drive", where, toml_path)
    deviation = None
    if drive_path is not None:
        if schedule is not None or any(k in table for k in ("velocity_nm_per_s",
                                                             "motor_stop_s", "duration_s")):
            raise ExperimentError(f"{where}: drive (a measured motor trajectory) replaces "
                                  "schedule, velocity_nm_per_s, motor_stop_s and duration_s: "
                                  "give it alone")
        schedule, deviation = _measured_drive(drive_path)
    if schedule is None:
        velocity = _number(table, "velocity_nm_per_s", key_path, required=True,
                           positive=True) / 1e9
        motor_stop = _number(table, "motor_stop_s", key_path, positive=True)
        duration = _number(table, "duration_s", key_path, positive=True)
    else:
        velocity = max(abs(v) for _, v in schedule)
        motor_stop = duration = None
    gap_nm = _number(table, "initial_gap_nm", key_path, positive=True)
    profiles_path = _data_path(table, "profiles", where, toml_path)
    force_path = _data_path(table, "force", where, toml_path)
    _warn_outside(gap_nm, 1.0, 1e6, f"{where}: initial_gap_nm",
                  "is it in metres or micrometres instead of nanometres?")
    end = duration if schedule is None else sum(d for d, _ in schedule)

    t_s = r_m = h_m = _frozen(np.zeros(0))
    force_t = force_n = _frozen(np.zeros(0))
    if profiles_path is None and force_path is None:
        _check_simulable(end, gap_nm, where)
    if profiles_path is not None:
        t_s, r_m, h_m = _read_profiles(profiles_path, radius_m)
        _check_duration_covers(end, t_s, where, "profiles")
    until, force_all_t, force_all_n = None, force_t, force_n
    if force_path is not None:
        force_all_t, force_all_n = _read_force(force_path)
        _check_duration_covers(end, force_all_t, where, "force")
        until, start = _gap_cut(table, where, force_all_n, None)
        force_t, force_n = _frozen(force_all_t[:start]), _frozen(force_all_n[:start])
    elif "fit_until_gap_nm" in table:
        raise ExperimentError(f"{where}: fit_until_gap_nm cuts a force curve, and this run "
                              "has none (give force = \"...csv\", or remove the key)")
    # Named after its data file ("run1.csv", or "run1.force.csv": run1).
    name = (profiles_path.stem if profiles_path is not None
            else force_path.stem.removesuffix(".force") if force_path is not None
            else f"run{index}")

    if gap_nm is not None:
        gap_m, given = gap_nm / 1e9, True
    elif profiles_path is not None:
        gap_m, given = _estimated_gap(t_s, r_m, h_m, radius_m, profiles_path), False
    else:
        first_velocity = velocity if schedule is None else schedule[0][1]
        gap_m = _gap_from_force(force_t, force_n, first_velocity, viscosity, radius_m,
                                stiffness, force_path)
        given = False

    run = Run(
        index=index,
        name=name,
        velocity_m_per_s=velocity,
        t_s=t_s,
        r_m=r_m,
        h_m=h_m,
        initial_gap_m=gap_m,
        initial_gap_given=given,
        motor_stop_s=motor_stop,
        duration_s=duration,
        profiles_path=profiles_path,
        schedule=schedule,
        force_t_s=force_t,
        force_N=force_n,
        force_path=force_path,
        drive_path=drive_path,
        drive_deviation_m=deviation,
        force_until_gap_m=until,
        force_all_t_s=force_all_t if until is not None else _frozen(np.zeros(0)),
        force_all_N=force_all_n if until is not None else _frozen(np.zeros(0)),
    )
    if until is not None:
        run = run.cut_force(_rigid_start(run.force_all_t_s, run.segments, gap_m, viscosity,
                                         radius_m, stiffness, until, force_t.size))
    _warn_slow_drive(run, where)
    if motor_stop is not None and motor_stop >= run.t_end_s:
        _warn(
            f"{where}: motor_stop_s = {motor_stop:g} is not before the end of the run "
            f"({run.t_end_s:g} s), so the motor never stops within it"
        )
    return run


def _parse_response_run(table: dict[str, Any], index: int, toml_path: Path) -> Run:
    """A measured dynamic response (``response = "g.csv"``): G*(f, D) about held gaps,
    fitted by ``ehdjax.response``. It has no drive and no time-domain data."""
    where = f"{toml_path}: [[run]] #{index}"
    clash = [k for k in table if k != "response"]
    if clash:
        raise ExperimentError(
            f"{where}: a response run holds only response (G* about held gaps has no "
            f"drive); remove {', '.join(clash)} or put them in a run of their own")
    path = _data_path(table, "response", where, toml_path)
    (f, d_nm, g_re, g_im), _ = _read_columns(path, RESPONSE_COLUMNS, _check_response_row)
    empty = _frozen(np.zeros(0))
    g = np.array(g_re + 1j * g_im)
    g.setflags(write=False)
    return Run(index=index, name=path.stem, velocity_m_per_s=0.0, t_s=empty, r_m=empty,
               h_m=empty, initial_gap_m=float(np.max(d_nm)) / 1e9, initial_gap_given=True,
               motor_stop_s=None, duration_s=None, profiles_path=None,
               response_f_Hz=_frozen(f), response_D_m=_frozen(d_nm / 1e9), response_G=g,
               response_path=path)


def _check_response_row(values: Sequence[float], texts: Sequence[str], where: str) -> None:
    f, d = values[0], values[1]
    if f <= 0.0:
        raise ExperimentError(f"{where}: f_Hz must be positive, got {texts[0]}")
    if d <= 0.0:
        raise ExperimentError(f"{where}: D_nm must be positive (a mean gap), got {texts[1]}")


def _measured_drive(path: Path) -> tuple[tuple[tuple[float, float], ...], float]:
    """A ``t_s,travel_nm`` CSV as a schedule (``_trajectory.simplify``) and its largest
    deviation from the record (m)."""
    from ._trajectory import simplify

    (t, travel_nm), numbers = _read_columns(path, DRIVE_COLUMNS, _check_time)
    _check_increasing(t, numbers, path, "a measured drive")
    if t.size < 2:
        raise ExperimentError(f"{path}: a measured drive needs at least two samples")
    pairs, deviation = simplify(t, travel_nm * 1e-9)
    return _as_schedule(pairs, path), deviation


def _as_schedule(pairs, source) -> tuple[tuple[float, float], ...]:
    if all(v == 0.0 for _, v in pairs):
        raise ExperimentError(f"{source}: the recorded motor never moves")
    return tuple((float(d), float(v)) for d, v in pairs)


def _check_increasing(t: np.ndarray, numbers, path: Path, what: str) -> None:
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise ExperimentError(
            f"{path}: line {numbers[i]}: t_s = {t[i]:g} does not follow t_s = {t[i - 1]:g} "
            f"of the line before: {what}'s times must increase strictly")


def _parse_afm_run(table: dict[str, Any], index: int, toml_path: Path, radius_m: float,
                   viscosity: float, stiffness: float | None) -> Run:
    """A run read from an AFM instrument file (``ehdjax._afm``): its force is the data, its
    recorded height the drive (reduced to a schedule). The force is fitted up to the first
    sample above ``afm_max_force_N`` if given, and until the model's minimum gap falls to
    ``fit_until_gap_nm`` (default without a force limit: the model's floor, 1 nm)."""
    from ._afm import AfmError, read_afm_curve
    from ._trajectory import simplify

    where = f"{toml_path}: [[run]] #{index}"
    clash = [k for k in ("velocity_nm_per_s", "motor_stop_s", "duration_s", "schedule",
                         "drive", "force") if k in table]
    if clash:
        raise ExperimentError(f"{where}: afm gives the force and the drive; remove "
                              f"{', '.join(clash)}")
    path = _data_path(table, "afm", where, toml_path)
    segment = table.get("afm_segment", "approach")
    curve_index = table.get("afm_index")
    try:
        curve = read_afm_curve(path, segment, where=f"{where}: afm", index=curve_index)
    except AfmError as err:
        raise ExperimentError(str(err)) from None
    limit = _number(table, "afm_max_force_N", f"{where}: ", positive=True)
    offset = _number(table, "afm_force_offset_N", f"{where}: ") or 0.0
    f = np.asarray(curve.force_N) - offset  # the baseline, as the user sets it
    end = f.size
    if limit is not None:
        above = np.flatnonzero(f > limit)
        end = int(above[0]) if above.size else f.size
        if end < 8:
            raise ExperimentError(f"{where}: afm_max_force_N = {limit:g} leaves {end} samples "
                                  "before contact; a fit needs more (raise the limit)")
    t0 = float(curve.t_s[0])
    t = np.asarray(curve.t_s[:end]) - t0
    height = curve.travel_measured_m if curve.travel_measured_m is not None else curve.travel_m
    pairs, deviation = simplify(t, np.asarray(height[:end]))
    schedule = _as_schedule(pairs, path)
    # Without a force limit, the fit goes on until the model's own gap floor.
    until, start = _gap_cut(table, where, f[:end],
                            None if limit is not None else MODEL_GAP_FLOOR_M)
    force_t, force_n = _frozen(t[:start]), _frozen(f[:start])
    gap_nm = _number(table, "initial_gap_nm", f"{where}: ", positive=True)
    if gap_nm is not None:
        gap_m, given = gap_nm / 1e9, True
    else:
        first = next((v for _, v in schedule if v != 0.0), 0.0)
        gap_m, given = _gap_from_force(force_t, force_n, first, viscosity, radius_m,
                                       stiffness, path), False
    k_file = curve.spring_constant_N_per_m
    if stiffness is not None and k_file is not None and not (
            0.8 <= stiffness / k_file <= 1.25):
        _warn(f"{where}: afm: the file's spring constant {k_file:.4g} N/m differs from "
              f"[spring] stiffness_N_per_m = {stiffness:.4g}; the experiment file's is used")
    run = Run(index=index, name=path.stem, velocity_m_per_s=max(abs(v) for _, v in schedule),
              t_s=_frozen(np.zeros(0)), r_m=_frozen(np.zeros(0)), h_m=_frozen(np.zeros(0)),
              initial_gap_m=gap_m, initial_gap_given=given, motor_stop_s=None,
              duration_s=None, profiles_path=None, schedule=schedule, force_t_s=force_t,
              force_N=force_n, force_path=path, drive_path=path, drive_deviation_m=deviation,
              force_until_gap_m=until,
              force_all_t_s=_frozen(t if until is not None else np.zeros(0)),
              force_all_N=_frozen(f[:end] if until is not None else np.zeros(0)))
    if until is not None:
        run = run.cut_force(_rigid_start(t, run.segments, gap_m, viscosity, radius_m,
                                         stiffness, until, start))
    return run


def _rigid_start(t: np.ndarray, segments, gap_m: float, viscosity: float, radius_m: float,
                 stiffness: float | None, until: float, start: int) -> int:
    """The first pass of a force cut at the model's gap ``until`` (m): at most ``start``
    samples, and none after Reynolds' rigid sphere on the drive ``segments`` ((S,)
    durations s, (S,) velocities m/s), from ``gap_m`` (the h00 estimate),
    reaches that gap. The rigid sphere is the stiff limit: a film's deformation holds the
    gap open (on the JPK test curve, films of 1e4-1e8 Pa reached 1 nm at most a sample
    before it, on a 61-node grid, or later), and the fit's solver floor is a tenth of
    the gap besides, so the first models stay above the floor over these samples; the
    fit then moves the cut to where its own model reaches the gap."""
    from ._reynolds import rigid_gap

    if stiffness is None or not viscosity > 0:
        return start
    x0 = rigid_gap(viscosity, radius_m, stiffness, segments, gap_m, np.maximum(t, 0.0))
    closed = np.flatnonzero(x0 <= until)
    return max(8, min(start, int(closed[0]) if closed.size else t.size))


def _gap_cut(table: Mapping[str, Any], where: str, force_n: np.ndarray,
             default_m: float | None) -> tuple[float | None, int]:
    """``(until_gap_m, start)``: the model gap (m) down to which the force is fitted
    (``fit_until_gap_nm``, else ``default_m``; None: every sample), and the samples of the
    fit's first pass: those before the force first passes a quarter of its largest value."""
    gap_nm = _number(table, "fit_until_gap_nm", f"{where}: ", positive=True)
    until = gap_nm / 1e9 if gap_nm is not None else default_m
    if until is None:
        return None, force_n.size
    if until < MODEL_GAP_FLOOR_M * (1 - 1e-12):
        raise ExperimentError(
            f"{where}: fit_until_gap_nm = {gap_nm:g} is below the model's minimum-gap floor "
            f"of {MODEL_GAP_FLOOR_M * 1e9:g} nm, where its runs stop")
    above = np.flatnonzero(force_n > _START_FORCE_FRACTION * float(np.max(force_n)))
    start = int(above[0]) if above.size else force_n.size
    if start < 8:
        raise ExperimentError(f"{where}: only {start} force samples come before a quarter of "
                              "the largest force; a fit needs more")
    return until, start


def _schedule(table: Mapping[str, Any], where: str) -> tuple[tuple[float, float], ...] | None:
    """``schedule = [[duration_s, velocity_nm_per_s], ...]`` in SI (s, m/s), or None."""
    if "schedule" not in table:
        return None
    clash = [k for k in ("velocity_nm_per_s", "motor_stop_s", "duration_s") if k in table]
    if clash:
        raise ExperimentError(
            f"{where}schedule replaces {', '.join(clash)}: give the schedule alone (its "
            "segments set the velocities, the stops and the duration)")
    value = table["schedule"]
    form = ("a list of [duration_s, velocity_nm_per_s] pairs, e.g. "
            "[[20.0, 137.0], [5.0, 0.0], [20.0, -137.0]]")
    if not isinstance(value, list) or not value:
        raise ExperimentError(f"{where}schedule must be {form}, got {_show(value)}")
    segments = []
    for i, pair in enumerate(value):
        at = f"{where}schedule[{i}]"
        if (not isinstance(pair, list) or len(pair) != 2
                or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in pair)):
            raise ExperimentError(f"{at} must be a pair [duration_s, velocity_nm_per_s] of "
                                  f"numbers, got {_show(pair)}; the schedule is {form}")
        duration, velocity = (float(x) for x in pair)
        if not (math.isfinite(duration) and math.isfinite(velocity)):
            raise ExperimentError(f"{at} must hold finite numbers, got {pair!r}")
        if duration <= 0.0:
            raise ExperimentError(f"{at}: duration_s must be positive, got {pair[0]!r}")
        segments.append((duration, velocity / 1e9))
    if all(v == 0.0 for _, v in segments):
        raise ExperimentError(f"{where}schedule only holds (every velocity is 0); give at "
                              "least one moving segment")
    return tuple(segments)


def _warn_slow_drive(run: Run, where: str) -> None:
    """A drive that moves the surfaces by less than a nanometre over the whole run is
    almost certainly a velocity in the wrong unit (m/s or um/s written as nm/s)."""
    durations, velocities = run.segments
    ends = np.cumsum(durations)
    moving = np.clip(run.t_end_s - (ends - durations), 0.0, durations)
    travel_nm = float(np.sum(np.abs(velocities) * moving)) * 1e9
    if travel_nm < 1.0:
        key = ("schedule" if run.schedule is not None
               else f"velocity_nm_per_s = {run.velocity_m_per_s * 1e9:g}")
        _warn(f"{where}: {key} moves the surfaces by only {travel_nm:.3g} nm over the run "
              f"({float(np.sum(moving)):g} s of motor travel); is it in m/s or um/s "
              "instead of nm/s?")


def _check_simulable(duration: float | None, gap_nm: float | None, where: str) -> None:
    """A run without data is only simulated: it needs an end time and a start gap."""
    if duration is None:
        raise ExperimentError(
            f"{where}: has neither data (profiles, force) nor duration_s; give a profiles "
            "or force CSV to fit, or duration_s (or a schedule) to simulate"
        )
    if gap_nm is None:
        raise ExperimentError(
            f"{where}: has no profiles, so it needs initial_gap_nm (the starting gap)"
        )


def _data_path(table: Mapping[str, Any], key: str, where: str, toml_path: Path) -> Path | None:
    """The run's ``key`` file (profiles, force), relative to the TOML file's folder; it
    must exist."""
    if key not in table:
        return None
    value = table[key]
    if not isinstance(value, str) or not value.strip():
        raise ExperimentError(
            f"{where}: {key} must be a file name (a string), got {_show(value)}"
        )
    path = toml_path.parent / value
    try:
        found, is_file = path.exists(), path.is_file()
    except OSError as exc:  # e.g. a folder on the way that may not be listed
        raise ExperimentError(f"{where}: cannot reach {key} {value!r}: {exc}") from None
    if not found:
        raise ExperimentError(
            f"{where}: {key} file {value!r} not found (looked for {path}; "
            "the path is relative to the TOML file's folder)"
        )
    if not is_file:
        raise ExperimentError(f"{where}: {key} {value!r} is not a file ({path})")
    return path


def _check_duration_covers(duration: float | None, t_s: np.ndarray, where: str,
                           what: str) -> None:
    """A duration that ends before the last measurement would silently drop points."""
    if duration is not None and duration < float(np.max(t_s)):
        raise ExperimentError(
            f"{where}: the run ends at {duration:g} s (duration_s or the schedule), before "
            f"the last measured time t_s = {float(np.max(t_s)):g} in its {what}; those "
            "points would be ignored (lengthen the run or trim the CSV)"
        )


def _estimated_gap(
    t_s: np.ndarray, r_m: np.ndarray, h_m: np.ndarray, radius_m: float, path: Path | None
) -> float:
    """The estimated rest gap (m); it must be positive to start a simulation from."""
    gap = estimate_initial_gap(t_s, r_m, h_m, radius_m)
    if not gap > 0.0:
        raise ExperimentError(
            f"{path}: the initial gap estimated from the earliest profile "
            f"(t_s = {float(np.min(t_s)):g}) is {gap * 1e9:g} nm, not positive; check the "
            "r_um units, or give initial_gap_nm in the [[run]] table"
        )
    return gap


def _warn_duplicate_names(runs: Iterable[Run], where: str) -> None:
    """Outputs are named after runs, so two runs with one name would clash."""
    seen: dict[str, int] = {}
    for run in runs:
        if run.name in seen:
            _warn(
                f"{where}: [[run]] #{seen[run.name]} and #{run.index} have the same name "
                f"{run.name!r} (the same profiles file twice?)"
            )
        else:
            seen[run.name] = run.index


# --------------------------------------------------------------------------- CSV


def _read_profiles(path: Path, radius_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a profiles CSV; returns read-only ``t`` (s), ``r`` (m), ``h`` (m) in file order."""
    (t, r_um, h_nm), numbers = _read_columns(path, PROFILE_COLUMNS, _check_signs)
    _check_duplicates(t, r_um, numbers, path)
    _warn_units(r_um, h_nm, radius_m, path)
    return _frozen(t), _frozen(r_um / 1e6), _frozen(h_nm / 1e9)


def _read_columns(path: Path, wanted: Sequence[str], check):
    """A CSV's ``wanted`` columns as float64 arrays, and the file's line number of each
    row. Every problem (no header, a missing column, a bad cell, a value ``check``
    refuses) is an ``ExperimentError`` naming the file and line."""
    text = _decode(_read_bytes(path), str(path))
    lines = [(n, line) for n, line in _numbered_lines(text) if line.strip()]
    if not lines:
        raise ExperimentError(f"{path}: file is empty; expected a header {','.join(wanted)}")
    columns = _header_columns(lines[0], path, wanted)
    rows = _data_rows(lines[1:], columns, path, wanted, check)
    return [np.array(col, dtype=np.float64) for col in zip(*rows)], [n for n, _ in lines[1:]]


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


def _gap_from_force(t_s: np.ndarray, f_n: np.ndarray, velocity: float, viscosity: float,
                    radius_m: float, stiffness: float | None, path: Path) -> float:
    """A starting h00 (m) from a force curve: Reynolds' rigid law ``F (h00 - V t + F/k)
    = 6 pi eta R^2 V`` fitted (least squares in h00) to the points of the first
    approach still far from contact (below a third of the largest force). The fit frees
    h00; this is only where it starts."""
    hint = "give initial_gap_nm in the [[run]] table"
    if not velocity > 0 or not viscosity > 0:
        raise ExperimentError(f"{path}: cannot estimate the initial gap from a force curve "
                              f"whose motor does not start by approaching; {hint}")
    far = (f_n > 0) & (f_n <= np.max(f_n) / 3.0)
    if np.count_nonzero(far) < 3:
        raise ExperimentError(f"{path}: too few positive forces to estimate the initial "
                              f"gap from; {hint}")
    f, t = f_n[far], t_s[far]
    c = 6.0 * np.pi * viscosity * radius_m**2 * velocity
    compliance = 0.0 if stiffness is None else 1.0 / stiffness
    gap = float(np.sum(f * (c + (velocity * t - f * compliance) * f)) / np.sum(f * f))
    if not gap > 0:
        raise ExperimentError(f"{path}: the initial gap estimated from the force "
                              f"({gap * 1e9:.3g} nm) is not positive; {hint}")
    return gap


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


def _check_duplicates(t: np.ndarray, r_um: np.ndarray, lines: Sequence[int], path: Path) -> None:
    """The same (t, r) twice is a copy-paste slip: which value is the measurement?"""
    pair = _first_duplicate(t, r_um)
    if pair is not None:
        first, second = pair
        raise ExperimentError(
            f"{path}: line {lines[second]} repeats the point t_s = {t[second]:g}, "
            f"r_um = {r_um[second]:g} of line {lines[first]}"
        )


def _first_duplicate(t: np.ndarray, r: np.ndarray) -> tuple[int, int] | None:
    """Indices ``(earlier, later)`` of the first repeated ``(t, r)`` pair, if any."""
    seen: dict[tuple[float, float], int] = {}
    for i, key in enumerate(zip(t.tolist(), r.tolist())):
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


def _frozen(values: np.ndarray) -> np.ndarray:
    """A read-only float64 copy, so a frozen Run cannot be changed through its arrays."""
    out = np.array(values, dtype=np.float64)
    out.setflags(write=False)
    return out


# --------------------------------------------------------------------------- public helpers


def estimate_initial_gap(t_s: Any, r_m: Any, h_m: Any, radius_m: float) -> float:
    """Undeformed central gap at rest (m), estimated from the earliest profile.

    Takes the points at the earliest time stamp (within 1e-9 s of ``min(t_s)``), where
    the film is still undeformed, and returns the least-squares ``h00`` of
    ``h = h00 + r**2 / (2 R)``, i.e. the mean of ``h - r**2/(2 R)``. Inputs in SI:
    ``t_s`` (s), ``r_m`` (m), ``h_m`` (m), ``radius_m`` (m).
    """
    t, r, h = (np.asarray(a, dtype=np.float64).ravel() for a in (t_s, r_m, h_m))
    if not t.size == r.size == h.size:
        raise ExperimentError(
            f"t_s, r_m and h_m must have the same length, got {t.size}, {r.size}, {h.size}"
        )
    if t.size == 0:
        raise ExperimentError("cannot estimate the initial gap from no points")
    if not (math.isfinite(radius_m) and radius_m > 0.0):
        raise ExperimentError(f"radius_m must be a positive number, got {radius_m!r}")
    first = t <= np.min(t) + _SAME_FRAME_S
    return float(np.mean(h[first] - r[first] ** 2 / (2.0 * radius_m)))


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
