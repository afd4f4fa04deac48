"""The one record of a fit's numbers: what ``fit.json`` holds (``fit_record``), and what a
force map's row takes from that same record (``curve_columns``).

JSON has no NaN or infinity: a number that could not be formed is written as null, by
value (``json_safe``), never by editing the JSON text, so a path or a reason that happens
to contain "NaN" or "Infinity" is written as it is.
"""

from __future__ import annotations

import math

import numpy as np

# The columns of a force map's map.csv, in order: the curve's place, then what its fit
# record gives (``curve_columns``).
MAP_COLUMNS = ("index", "ix", "iy", "x_um", "y_um", "E_Pa", "E_Pa_stderr", "eta_s_Pa_s",
               "eta_s_Pa_s_stderr", "eta_s_Pa_s_upper_95", "h00_nm", "h00_nm_stderr",
               "model", "valid", "reason", "offset_N", "offset_N_stderr", "slope_N_per_m",
               "slope_N_per_m_stderr", "drag_N_s_per_m", "drag_N_s_per_m_stderr",
               "chi2_per_dof", "n_points", "iterations")

# A baseline term of fit.json's ``baseline[run]`` and its map.csv column.
_BASELINE_COLUMNS = (("offset", "offset_N"), ("slope", "slope_N_per_m"),
                     ("drag", "drag_N_s_per_m"))

# The map.csv columns copied from the fit record under the same key.
_SAME_KEYS = ("E_Pa", "E_Pa_stderr", "eta_s_Pa_s", "eta_s_Pa_s_stderr",
              "eta_s_Pa_s_upper_95", "model", "chi2_per_dof", "n_points", "iterations")


def json_safe(value):
    """``value`` with every non-finite number replaced by None, walked through dicts,
    lists, tuples and numpy arrays; numpy scalars become Python numbers (integers stay
    integers, numpy booleans become booleans), strings and booleans are kept as they are,
    dict keys are written as ``str`` gives them (the records' keys are all strings)."""
    if isinstance(value, dict):
        return {str(key): json_safe(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(item) for item in value]
    if isinstance(value, np.ndarray):
        return json_safe(value.tolist())
    if value is None or isinstance(value, (bool, np.bool_, str)):
        return bool(value) if isinstance(value, np.bool_) else value
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    return json_safe(float(value))  # any other number type; a non-number raises


def residual_unit(result) -> str:
    """The unit of the fit's residuals: nm with profiles, else pN with force, else mN/m
    (written mN_per_m) for G* alone."""
    for name, unit in (("profiles", "nm"), ("force", "pN"), ("response", "mN_per_m")):
        if name in result.data:
            return unit
    return "nm"


def fit_record(result, path) -> dict:
    """A ``FitResult`` as fit.json writes it: each key names its unit (SI at the film's
    parameters, nm for gaps, um for apexes), ``_stderr`` beside each value; ``path`` the
    experiment file's (None where there is none, as for a map's curve)."""
    lr = result.likelihood_ratio
    return json_safe({
        "experiment": None if path is None else str(path),
        "valid": result.valid,
        "model": result.model,
        "E_Pa": result.young_modulus_Pa,
        "E_Pa_stderr": result.young_modulus_stderr_Pa,
        "eta_s_Pa_s": result.solid_viscosity_Pa_s,
        "eta_s_Pa_s_stderr": result.solid_viscosity_stderr_Pa_s,
        "eta_s_Pa_s_upper_95": result.solid_viscosity_upper_95_Pa_s,
        "h00_nm": result.initial_gap_nm,
        "h00_nm_stderr": result.initial_gap_stderr_nm,
        "parameters": result.parameter_names,
        "correlation": result.correlation,
        "fits": result.fits,
        "likelihood_ratio": lr,
        "likelihood_ratio_p_value": lr.get("p_value"),
        "chi2_per_dof": result.chi2_per_dof,
        "noise_nm": result.noise_nm,
        "noise_model_free_nm": result.noise_model_free_nm,
        "residual_rms_nm": result.residual_rms_nm,
        "data": result.data,
        "force_cuts": result.force_cuts,
        "baseline": result.baseline,
        "distance_offset_nm": result.distance_offset_nm,
        "distance_offset_nm_stderr": result.distance_offset_stderr_nm,
        "apex_um": result.apex_um,
        "apex_um_stderr": result.apex_stderr_um,
        "apex_drift_um_per_s": result.apex_drift_um_per_s,
        "misfit": result.misfit,
        "grid_n": result.grid_n,
        "numerical_shift": result.numerical_shift,
        "numerical_error": result.numerical_error,
        "numerical_check_passed": result.numerical_check_passed,
        "n_points": result.n_points,
        "n_parameters": result.n_parameters,
        "identifiability": result.identifiability,
        "iterations": result.iterations,
        "converged": result.converged,
        "stop_reason": result.reason,
        "warnings": result.warnings,
        f"loss_history_{residual_unit(result)}2": result.loss_history,
        "wall_time_s": result.wall_time_s,
        "timing_s": result.timing_s,
        "settings": result.settings,
    })


def curve_columns(record: dict) -> dict:
    """The map.csv columns that a curve's fit record gives (``MAP_COLUMNS`` less the
    curve's place, its validity and the reason): the film's parameters, the first run's
    h00 and baseline terms with their errors, the fit's counts."""
    out = {key: record[key] for key in _SAME_KEYS}
    run = next(iter(record["h00_nm"]), None)
    out["h00_nm"] = record["h00_nm"].get(run)
    out["h00_nm_stderr"] = record["h00_nm_stderr"].get(run)
    terms = record["baseline"].get(run, {})
    for term, column in _BASELINE_COLUMNS:
        entry = terms.get(term) or {}
        out[column], out[column + "_stderr"] = entry.get("value"), entry.get("stderr")
    return out
