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

import dataclasses
import difflib
import math
import os
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10: the same parser under its old name
    import tomli as tomllib  # type: ignore[no-redef]

from .._physics.estimates import estimate_initial_gap, gap_from_approach, gap_from_force
from .columns import (_check_increasing, _check_response_row, _check_time, _decode,
                      _parses_as_float, _read_bytes, _read_columns, _read_force,
                      _read_profiles)
from . import baseline
from .force_cut import cut_force, gap_cut, rigid_start
from .model import (DRIVE_COLUMNS, MODEL_GAP_FLOOR_M, RESPONSE_COLUMNS, Experiment,
                    ExperimentError, Run, _frozen, _warn)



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
            "afm_max_force_N", "afm_force_offset_N", "afm_baseline_slope_N_per_m",
            "afm_drag_N_s_per_m", "afm_baseline", "fit_until_gap_nm", "response",
            "distance_offset_nm", "apex_x_um", "apex_y_um", "apex"),
}
_HOME_TABLE = {key: table for table, keys in _TABLE_KEYS.items() for key in keys}
_REQUIRED_KEYS = {"fluid": "viscosity_Pa_s", "sphere": "radius_m",
                  "spring": "stiffness_N_per_m", "film": "poisson_ratio"}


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
    viscosity, radius, stiffness, poisson, thickness_um = _apparatus(
        doc, where, require_spring=require_runs or "spring" in doc)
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


def _apparatus(doc: Mapping[str, Any], where: str, require_spring: bool = True):
    """The fluid, sphere, spring and film tables: (viscosity Pa s, radius m, stiffness
    N/m or None, Poisson ratio, thickness um or None), checked."""
    _warn_unknown(doc, _TOP_KEYS, where, "top level")

    viscosity = _required(doc, "fluid", "viscosity_Pa_s", where)
    radius = _required(doc, "sphere", "radius_m", where)
    if require_spring:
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

    return viscosity, radius, stiffness, poisson, thickness_um


def _read_toml(path: Path) -> dict[str, Any]:
    """Parse the TOML file, turning every read or syntax failure into ExperimentError."""
    data = _read_bytes(path)
    text = _decode(data, str(path))
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # tomllib's message already carries "(at line L, column C)".
        raise ExperimentError(f"{path}: TOML syntax error: {exc}") from None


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
    per_frame = _apex_mode(table, where)
    if per_frame and ("response" in table or "afm" in table):
        raise ExperimentError(f"{where}: apex = \"per_frame\" fits an apex per frame of "
                              "measured profiles, and this run has none (remove the key)")
    if "response" in table:
        return _parse_response_run(table, index, toml_path, radius_m, viscosity)
    if "afm" in table:
        return _parse_afm_run(table, index, toml_path, radius_m, viscosity, stiffness)
    schedule, drive_path, deviation = _run_schedule(table, where, toml_path)
    velocity, motor_stop, duration = _run_motion(table, schedule, key_path)
    gap_nm = _number(table, "initial_gap_nm", key_path, positive=True)
    profiles_path = _data_path(table, "profiles", where, toml_path)
    force_path = _data_path(table, "force", where, toml_path)
    _warn_outside(gap_nm, 1.0, 1e6, f"{where}: initial_gap_nm",
                  "is it in metres or micrometres instead of nanometres?")
    end = duration if schedule is None else sum(d for d, _ in schedule)

    t_s = r_m = h_m = _frozen(np.zeros(0))
    if profiles_path is None and force_path is None:
        _check_simulable(end, gap_nm, where)
    profiles = _run_profiles(table, where, profiles_path, radius_m, per_frame, end)
    if profiles is not None:
        t_s, r_m, h_m = profiles.t, profiles.r, profiles.h
    until, force_t, force_n, force_all_t, force_all_n = _run_force(table, where, force_path,
                                                                   end)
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
    run = _with_profile_apex(run, profiles)
    if until is not None:
        run = cut_force(run, rigid_start(run.force_all_t_s, run.segments, gap_m, viscosity,
                                         radius_m, stiffness, until, force_t.size))
    _warn_slow_drive(run, where)
    _warn_late_motor_stop(run, where)
    return run


def _run_schedule(table: Mapping[str, Any], where: str, toml_path: Path):
    """(schedule of (duration s, velocity m/s) pairs or None, drive CSV path or None, the
    drive's largest deviation from its record in m or None): from ``schedule`` or
    ``drive``, which exclude each other and the constant-velocity keys."""
    schedule = _schedule(table, f"{where}: ")
    drive_path = _data_path(table, "drive", where, toml_path)
    deviation = None
    if drive_path is not None:
        if schedule is not None or any(k in table for k in ("velocity_nm_per_s",
                                                             "motor_stop_s", "duration_s")):
            raise ExperimentError(f"{where}: drive (a measured motor trajectory) replaces "
                                  "schedule, velocity_nm_per_s, motor_stop_s and duration_s: "
                                  "give it alone")
        schedule, deviation = _measured_drive(drive_path)
    return schedule, drive_path, deviation


def _run_motion(table: Mapping[str, Any], schedule, key_path: str):
    """(velocity m/s, motor stop s or None, duration s or None): the constant-velocity
    keys, or for a schedule its fastest segment's speed and no stop or duration."""
    if schedule is None:
        velocity = _number(table, "velocity_nm_per_s", key_path, required=True,
                           positive=True) / 1e9
        motor_stop = _number(table, "motor_stop_s", key_path, positive=True)
        duration = _number(table, "duration_s", key_path, positive=True)
    else:
        velocity = max(abs(v) for _, v in schedule)
        motor_stop = duration = None
    return velocity, motor_stop, duration


def _run_profiles(table: Mapping[str, Any], where: str, path: Path | None, radius_m: float,
                  per_frame: bool, end: float | None):
    """The run's measured profiles (SI), placed by its apex keys (``apex_x_um``,
    ``apex_y_um``, ``apex``), or None without a profiles file (then no apex key may be
    given); ``end`` (s, or None) is the run's end, which must cover the profiles."""
    key_path = f"{where}: "
    apex_um = tuple(_number(table, key, key_path) for key in ("apex_x_um", "apex_y_um"))
    if per_frame and any(v is not None for v in apex_um):
        key = "apex_x_um" if apex_um[0] is not None else "apex_y_um"
        raise ExperimentError(f"{where}: {key} holds one apex for the whole run, and apex = "
                              "\"per_frame\" fits one per frame: give one of the two")
    if path is not None:
        profiles = _read_profiles(path, radius_m, apex_um, where, per_frame)
        _check_duration_covers(end, profiles.t, where, "profiles")
        return profiles
    if any(v is not None for v in apex_um) or per_frame:
        key = ("apex" if per_frame else "apex_x_um" if apex_um[0] is not None
               else "apex_y_um")
        raise ExperimentError(f"{where}: {key} places the apex of measured profiles, and "
                              "this run has none (give profiles = \"...csv\", or remove "
                              "the key)")
    return None


def _run_force(table: Mapping[str, Any], where: str, path: Path | None, end: float | None):
    """(the model gap in m down to which the force is fitted, or None; the fitted
    samples' t s and force N; all samples' t s and force N) of the run's force CSV, cut by
    ``fit_until_gap_nm``; empty arrays and None without a force file."""
    force_t = force_n = _frozen(np.zeros(0))
    until, force_all_t, force_all_n = None, force_t, force_n
    if path is not None:
        force_all_t, force_all_n = _read_force(path)
        _check_duration_covers(end, force_all_t, where, "force")
        until_nm = _number(table, "fit_until_gap_nm", f"{where}: ", positive=True)
        until, start = gap_cut(until_nm, where, force_all_n, None)
        force_t, force_n = _frozen(force_all_t[:start]), _frozen(force_all_n[:start])
    elif "fit_until_gap_nm" in table:
        raise ExperimentError(f"{where}: fit_until_gap_nm cuts a force curve, and this run "
                              "has none (give force = \"...csv\", or remove the key)")
    return until, force_t, force_n, force_all_t, force_all_n


def _with_profile_apex(run: Run, profiles) -> Run:
    """``run`` with the positions (m) and apex of profiles in an instrument's frame (line
    or image profiles; radial ones are already about the apex)."""
    if profiles is None or profiles.kind == "radial":
        return run
    run = dataclasses.replace(run, x_m=profiles.x, y_m=profiles.y,
                              apex_x_m=profiles.apex[0], apex_y_m=profiles.apex[1],
                              apex_x_given=profiles.apex_given[0],
                              apex_y_given=profiles.apex_given[1])
    if profiles.frames is not None:
        run = dataclasses.replace(run, apex_frame_t_s=profiles.frames,
                                  apex_frame_m=profiles.frame_apex)
    return run


def _warn_late_motor_stop(run: Run, where: str) -> None:
    """Warn when ``motor_stop_s`` (s) is not before the run's end, so it stops nothing."""
    motor_stop = run.motor_stop_s
    if motor_stop is not None and motor_stop >= run.t_end_s:
        _warn(
            f"{where}: motor_stop_s = {motor_stop:g} is not before the end of the run "
            f"({run.t_end_s:g} s), so the motor never stops within it"
        )


def _parse_response_run(table: dict[str, Any], index: int, toml_path: Path, radius_m: float,
                        viscosity: float) -> Run:
    """A measured dynamic response (``response = "g.csv"``): G*(f, D) about held gaps,
    fitted by ``ehdjax.response``. It has no drive and no time-domain data. Its distance
    origin is ``distance_offset_nm`` if given, else estimated from the rigid far field
    (``estimate_distance_offset``: 1/G'' against D), and the fit frees it."""
    from .._physics.origin import estimate_distance_offset

    where = f"{toml_path}: [[run]] #{index}"
    clash = [k for k in table if k not in ("response", "distance_offset_nm")]
    if clash:
        raise ExperimentError(
            f"{where}: a response run holds only response and distance_offset_nm (G* about "
            f"held gaps has no drive); remove {', '.join(clash)} or put them in a run of "
            "their own")
    path = _data_path(table, "response", where, toml_path)
    (f, d_nm, g_re, g_im), _ = _read_columns(path, RESPONSE_COLUMNS, _check_response_row)
    empty = _frozen(np.zeros(0))
    g = np.array(g_re + 1j * g_im)
    g.setflags(write=False)
    offset_nm = _number(table, "distance_offset_nm", f"{where}: ")
    given = offset_nm is not None
    if given:
        offset = offset_nm * 1e-9
        if not offset < float(np.min(d_nm)) * 1e-9:
            raise ExperimentError(
                f"{where}: distance_offset_nm = {offset_nm:g} is not below the smallest "
                f"D_nm in {path.name} ({float(np.min(d_nm)):g}): every true gap D_nm - "
                "distance_offset_nm must be positive")
    else:
        try:
            offset = estimate_distance_offset(f, d_nm * 1e-9, g, viscosity, radius_m)
        except ValueError as err:
            _warn(f"{path}: the distance offset starts at 0 ({err})")
            offset = 0.0
        offset = min(offset, 0.5 * float(np.min(d_nm)) * 1e-9)
    return Run(index=index, name=path.stem, velocity_m_per_s=0.0, t_s=empty, r_m=empty,
               h_m=empty, initial_gap_m=float(np.max(d_nm)) / 1e9, initial_gap_given=True,
               motor_stop_s=None, duration_s=None, profiles_path=None,
               response_f_Hz=_frozen(f), response_D_m=_frozen(d_nm / 1e9), response_G=g,
               response_path=path, distance_offset_m=float(offset),
               distance_offset_given=given)


def _measured_drive(path: Path) -> tuple[tuple[tuple[float, float], ...], float]:
    """A ``t_s,travel_nm`` CSV as a schedule (``trajectory.simplify``) and its largest
    deviation from the record (m)."""
    from .trajectory import simplify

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


def _parse_afm_run(table: dict[str, Any], index: int, toml_path: Path, radius_m: float,
                   viscosity: float, stiffness: float | None, curve=None) -> Run:
    """A run read from an AFM instrument file (``afm.read_afm_curve``): its force is the
    data, its recorded height the drive (reduced to a schedule). The baseline terms the
    fit eliminates (``afm_baseline``) and those fixed by their keys (taken off the force
    here) come with it; h00 and the first cut come from the approach with that baseline
    unknown (``gap_from_approach``). The force is fitted up to the first sample above
    ``afm_max_force_N`` over the estimated baseline if given, and until the model's
    minimum gap falls to ``fit_until_gap_nm`` (default without a force limit: the model's
    floor, 1 nm). ``curve``: the ``AfmCurve`` already read (a map's, ``load_map``),
    instead of the file ``afm`` names."""
    where = f"{toml_path}: [[run]] #{index}"
    clash = [k for k in ("velocity_nm_per_s", "motor_stop_s", "duration_s", "schedule",
                         "drive", "force") if k in table]
    if clash:
        raise ExperimentError(f"{where}: afm gives the force and the drive; remove "
                              f"{', '.join(clash)}")
    if curve is None:
        curve = _read_afm_table_curve(table, where, toml_path)
    path = curve.source
    limit = _number(table, "afm_max_force_N", f"{where}: ", positive=True)
    t0 = float(curve.t_s[0])
    t_all = np.asarray(curve.t_s) - t0
    height = curve.travel_measured_m if curve.travel_measured_m is not None else curve.travel_m
    schedule, deviation = _afm_drive(t_all, height, path)
    segments = tuple(np.asarray(x) for x in zip(*schedule))
    terms, fixed = _afm_baseline(table, where)
    f = _afm_force(curve, t_all, segments, fixed)
    gap_nm = _number(table, "initial_gap_nm", f"{where}: ", positive=True)
    estimate = _afm_approach(t_all, f, segments, terms, viscosity, radius_m, stiffness, path)
    end = _afm_force_end(f, estimate.baseline_N, limit, where)
    t = t_all[:end]
    if end < f.size:  # the drive up to the last sample fitted
        schedule, deviation = _afm_drive(t, height[:end], path)
    # Without a force limit, the fit goes on until the model's own gap floor.
    until_nm = _number(table, "fit_until_gap_nm", f"{where}: ", positive=True)
    until, start = gap_cut(until_nm, where, f[:end],
                           None if limit is not None else MODEL_GAP_FLOOR_M,
                           start=estimate.explained)
    force_t, force_n = _frozen(t[:start]), _frozen(f[:start])
    if gap_nm is not None:
        gap_m, given = gap_nm / 1e9, True
    else:
        gap_m, given = estimate.initial_gap_m, False
    _warn_spring_constant(stiffness, curve.spring_constant_N_per_m, where)
    run = Run(index=index, name=path.stem, velocity_m_per_s=max(abs(v) for _, v in schedule),
              t_s=_frozen(np.zeros(0)), r_m=_frozen(np.zeros(0)), h_m=_frozen(np.zeros(0)),
              initial_gap_m=gap_m, initial_gap_given=given, motor_stop_s=None,
              duration_s=None, profiles_path=None, schedule=schedule, force_t_s=force_t,
              force_N=force_n, force_path=path, drive_path=path, drive_deviation_m=deviation,
              force_until_gap_m=until,
              force_all_t_s=_frozen(t if until is not None else np.zeros(0)),
              force_all_N=_frozen(f[:end] if until is not None else np.zeros(0)),
              baseline_terms=terms, baseline_fixed=fixed)
    if until is not None:
        run = cut_force(run, rigid_start(t, run.segments, gap_m, viscosity, radius_m,
                                         stiffness, until, start))
    return run


def _read_afm_table_curve(table: Mapping[str, Any], where: str, toml_path: Path):
    """The ``AfmCurve`` of the run's ``afm`` file: its ``afm_segment`` (default
    "approach") and ``afm_index``, read errors as ExperimentError."""
    from .afm import AfmError, read_afm_curve

    path = _data_path(table, "afm", where, toml_path)
    segment = table.get("afm_segment", "approach")
    try:
        return read_afm_curve(path, segment, where=f"{where}: afm",
                              index=table.get("afm_index"))
    except AfmError as err:
        raise ExperimentError(str(err)) from None


def _afm_drive(t: np.ndarray, height,
               path: Path) -> tuple[tuple[tuple[float, float], ...], float]:
    """The recorded height (m) at times ``t`` (s) as a schedule of (duration s, velocity
    m/s) pairs (``trajectory.simplify``), and its largest deviation from the record (m)."""
    from .trajectory import simplify

    pairs, deviation = simplify(t, np.asarray(height))
    return _as_schedule(pairs, path), deviation


def _afm_force(curve, t_all: np.ndarray, segments, fixed) -> np.ndarray:
    """The curve's force (N) less the baseline terms the user fixed, ``fixed``'s (term,
    value) pairs, evaluated on the drive ``segments`` at times ``t_all`` (s)."""
    return np.asarray(curve.force_N) - sum(
        value * baseline.baseline_columns((term,), t_all, segments)[:, 0] for term, value in fixed)


def _afm_approach(t_all, f, segments, terms, viscosity, radius_m, stiffness, path):
    """``gap_from_approach`` on the force ``f`` (N) with the baseline ``terms`` unknown,
    its refusal naming the file."""
    scan = [term for term, cover in (("offset", {"offset", "drag"}), ("slope", {"slope"}))
            if cover & set(terms)]  # on the approach the drag is an offset
    try:
        return gap_from_approach(t_all, f, segments,
                                 baseline.baseline_columns(tuple(scan), t_all, segments),
                                 viscosity, radius_m, stiffness)
    except ValueError as err:
        raise ExperimentError(f"{path}: {err}") from None


def _afm_force_end(f: np.ndarray, baseline_n, limit: float | None, where: str) -> int:
    """The samples before the force ``f`` (N) first passes ``afm_max_force_N`` =
    ``limit`` over the estimated baseline (N); all of them without a limit."""
    end = f.size
    if limit is not None:
        above = np.flatnonzero(f - baseline_n > limit)
        end = int(above[0]) if above.size else f.size
        if end < 8:
            raise ExperimentError(f"{where}: afm_max_force_N = {limit:g} leaves {end} samples "
                                  "before contact; a fit needs more (raise the limit)")
    return end


def _warn_spring_constant(stiffness: float | None, k_file: float | None, where: str) -> None:
    """Warn when the AFM file's spring constant and ``[spring]``'s (N/m) differ by more
    than a factor 1.25."""
    if stiffness is not None and k_file is not None and not (
            0.8 <= stiffness / k_file <= 1.25):
        _warn(f"{where}: afm: the file's spring constant {k_file:.4g} N/m differs from "
              f"[spring] stiffness_N_per_m = {stiffness:.4g}; the experiment file's is used")


#: ``apex`` values: one apex for all of a run's frames, or one per frame (drift).
APEX_MODES = ("per_run", "per_frame")


def _apex_mode(table: Mapping[str, Any], where: str) -> bool:
    """Whether the run's ``apex`` key asks for an apex per frame (default "per_run")."""
    mode = table.get("apex", "per_run")
    if not isinstance(mode, str) or mode not in APEX_MODES:
        raise ExperimentError(f"{where}: apex must be one of "
                              f"{', '.join(map(repr, APEX_MODES))}, got {_show(mode)}")
    return mode == "per_frame"


def _afm_baseline(table: Mapping[str, Any], where: str) -> tuple[tuple, tuple]:
    """(the baseline terms the fit eliminates, (term, value) pairs the user fixed):
    ``afm_baseline`` chooses the terms (default all three), and a term's own key
    (``afm_force_offset_N``, ``afm_baseline_slope_N_per_m``, ``afm_drag_N_s_per_m``) fixes
    it, whether or not ``afm_baseline`` names it."""
    choice = table.get("afm_baseline", "offset+slope+drag")
    if not isinstance(choice, str) or choice not in baseline.BASELINES:
        raise ExperimentError(
            f"{where}: afm_baseline must be one of "
            f"{', '.join(map(repr, baseline.BASELINES))}, got {_show(choice)}")
    fixed = tuple((term, value) for term in baseline.TERMS
                  if (value := _number(table, baseline.KEYS[term], f"{where}: ")) is not None)
    held = {term for term, _ in fixed}
    return tuple(t for t in baseline.BASELINES[choice] if t not in held), fixed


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


# --------------------------------------------------------------------------- public helpers


def _gap_from_force(t_s, f_n, velocity, viscosity, radius_m, stiffness, path) -> float:
    """``gap_from_force``, its refusal naming the file and what to do."""
    try:
        return gap_from_force(t_s, f_n, velocity, viscosity, radius_m, stiffness)
    except ValueError as err:
        raise ExperimentError(f"{path}: {err}; give initial_gap_nm in the [[run]] table") from None
