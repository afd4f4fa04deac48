"""A fit in words: ``report.md`` (``write_report``) and the summary printed at the end of
``fit-modulus`` (``summary``)."""

from __future__ import annotations

import math

from .record import residual_unit


def write_report(result, record, plots: bool = True) -> str:
    """A short markdown report of the fit: the result, what it is worth, the plots.
    ``record``: the fit's record (``record.fit_record``), as fit.json holds it."""
    lines = [f"# Fit of `{record['experiment']}`", ""]
    if not result.valid:
        lines += ["**This is not a result**: " + summary(result).splitlines()[0]
                  .replace("NOT A RESULT: ", ""), ""]
    lines += ["```", summary(result), "```", ""]
    for section in (_models, _numerical_check, _data_and_noise, _apexes, _baseline,
                    _force_cuts, _closing):
        lines += section(result)
    if plots:
        lines += _plots(result)
    return "\n".join(lines) + "\n"


def _table(header: list[str], rows, intro: str | None = None) -> list[str]:
    """A markdown table, after a blank line (and ``intro`` with a blank line after it)."""
    lines = [""] + ([intro, ""] if intro is not None else [])
    lines += ["| " + " | ".join(header) + " |", "|---" * len(header) + "|"]
    return lines + ["| " + " | ".join(str(cell) for cell in row) + " |" for row in rows]


def _models(result) -> list[str]:
    """Each model's E, eta_s, chi^2, rms and grid; the likelihood-ratio test."""
    unit = residual_unit(result)
    rows = [[name + (" (headline)" if name == result.model else ""), f"{f['E_Pa']:.6g}",
             f"{f['eta_s_Pa_s']:.4g}" if "eta_s_Pa_s" in f else "-",
             f"{f[f'chi2_{unit}2']:.6g}", f"{f[f'residual_rms_{unit}']:.4g}", f["grid_n"]]
            for name, f in result.fits.items()]
    lines = _table(["model", "E (Pa)", "eta_s (Pa s)", f"chi^2 ({unit}^2)", f"rms ({unit})",
                    "grid N"], rows, "## Models")[1:]
    if len(result.data) > 1:
        lines += ["", f"Residual units: {unit} of {next(iter(result.data))}; each other "
                      "type's residuals are weighed by the ratio of the noises estimated "
                      "without the model."]
    lr = result.likelihood_ratio
    if "p_value" in lr:
        lines += ["", "Likelihood-ratio test of tau = eta_s/E > 0: statistic "
                      f"{lr['statistic']:.4g}, p = {lr['p_value']:.3g} against {lr['null_distribution']}; the viscous "
                      f"term is {'supported' if lr['viscous_supported'] else 'not supported'} "
                      f"at the {lr['level']:g} level."]
    return lines


def _numerical_check(result) -> list[str]:
    """The discretisation's shift of each parameter and its error."""
    rows = [[key, f"{value:+.4g}", f"{abs(result.numerical_error.get(key, 0.0)):.2g}"]
            for key, value in result.numerical_shift.items()]
    return ["", "## Numerical check"] + _table(
        ["parameter", "numerical shift", "its error"], rows,
        f"Grid N = {result.grid_n}. The discretisation's effect on each parameter, "
        "estimated from two refined grids (Richardson) and corrected for, and the "
        "estimated error of that correction:")


def _data_and_noise(result) -> list[str]:
    """Each data type's points, residual rms, noise with and without the model, misfit."""
    rows = []
    for name, d in result.data.items():
        u = _unit_of(d)
        free = d[f"noise_model_free_{u}"]
        rows.append([name, d["points"], f"{d[f'residual_rms_{u}']:.4g} {_shown(u)}",
                     f"{d[f'noise_{u}']:.4g} {_shown(u)}",
                     "unknown" if free is None else f"{free:.4g} {_shown(u)}",
                     "yes" if d["misfit"] else "no"])
    return _table(["data", "points", "residual rms", "noise (fit)",
                   "noise without the model", "misfit"], rows, "## Data and noise")


def _apexes(result) -> list[str]:
    """Each line or image run's apex, per run or per frame with its drift."""
    lines = []
    drifting = result.apex_drift_um_per_s
    per_run = {name: xy for name, xy in result.apex_um.items() if name not in drifting}
    if per_run:
        lines += _table(["run", "x (um)", "y (um)"],
                        [[name] + _apex_cells(xy, result.apex_stderr_um[name])
                         for name, xy in per_run.items()],
                        "Apex of each line or image run in the instrument's frame (fitted "
                        "unless the file holds it; r is the distance from it):")
    for name, rate in drifting.items():
        lines += _table(["t (s)", "x (um)", "y (um)"],
                        [[f"{row[0]:.6g}"] + _apex_cells(row[1:], err[1:])
                         for row, err in zip(result.apex_um[name], result.apex_stderr_um[name])],
                        f"Apex of {name} per frame (apex = \"per_frame\": fitted, r is each "
                        "frame's distance from its own); drift fitted by least squares: "
                        + ", ".join(f"{axis} {v:+.5g} +- {se:.2g} um/s"
                                    for axis, (v, se) in rate.items()))
    return lines


def _baseline(result) -> list[str]:
    """The eliminated AFM baseline's terms: value, error, correlation with E, status."""
    if not result.baseline:
        return []
    rows = []
    for name, terms in result.baseline.items():
        for term, item in _baseline_terms(terms):
            value = "-" if item["value"] is None else (
                f"{item['value']:.4g} {_shown(item['unit'])}")
            se = f"{item['stderr']:.2g}" if "stderr" in item else "-"
            corr = (f"{item['correlation_with_E']:+.3f}" if "correlation_with_E" in item
                    else "-")
            rows.append([name, term, value, se, corr, item["status"]])
    return _table(["run", "term", "value", "standard error", "correlation with E", "status"],
                  rows, "AFM baseline (recorded force = probe force + offset + slope x travel "
                  "+ drag x drive velocity), eliminated exactly from the fit (variable "
                  "projection):")


def _force_cuts(result) -> list[str]:
    """Each force curve's cut where the fitted model's gap reaches its floor."""
    if not result.force_cuts:
        return []
    rows = []
    for name, c in result.force_cuts.items():
        reach = c["model_reaches_gap_at_s"]
        rows.append([name, f"{c['until_gap_nm']:g}", c["samples"], c["of"],
                     f"{c['t_last_s']:.6g}", f"{c['force_last_N']:.4g}",
                     "not within the curve" if reach is None else f"{reach:.6g}",
                     c["cuts"], c["fits"]])
    return _table(["run", "gap (nm)", "samples fitted", "of", "last fitted t (s)",
                   "its force (N)", "fitted model reaches the gap at (s)", "cuts", "fits"],
                  rows, "Force curves fitted until the model's minimum gap reaches a floor "
                  "(the cut moves with the fitted parameters):")


def _closing(result) -> list[str]:
    """chi^2, counts, convergence, warnings, and the parameters' correlation."""
    lines = ["", f"- chi^2/dof = {result.chi2_per_dof:.4g}" + (
                  " (misfit)" if result.misfit else ""),
              f"- points: {result.n_points}, free parameters: {result.n_parameters}",
              f"- {'converged' if result.converged else 'NOT converged'}: {result.reason}; "
              f"{result.iterations} iterations", f"- took {result.wall_time_s:.1f} s", ""]
    for text in result.warnings:
        lines.append(f"- **warning**: {text}")
    lines += ["", "Parameter correlation (Gauss-Newton, headline model):", "",
              "| | " + " | ".join(result.parameter_names) + " |",
              "|---" * (len(result.parameter_names) + 1) + "|"]
    for name, row in zip(result.parameter_names, result.correlation):
        lines.append(f"| {name} | " + " | ".join(f"{x:.3f}" for x in row) + " |")
    lines += ["", "Standard errors assume independent Gaussian noise of the estimated size and "
              "a correct model; the numerical error is checked against them (above)."]
    return lines + [""]


def _plots(result) -> list[str]:
    """The plots the fit wrote (``plots.write_plots``), by the data it had."""
    lines = []
    if "profiles" in result.data:
        lines += ["![profiles](profiles.png)", "![residuals](residuals.png)"]
    if "force" in result.data:
        lines += ["![force](force.png)"]
    if "profiles" in result.data or "force" in result.data:
        lines += ["![central gap](central_gap.png)"]
    if "response" in result.data:
        lines += ["![response](response.png)"]
    return lines + ["![loss](loss.png)"]


def summary(result) -> str:
    """The result in a few lines; a result that is not one says so first, on every number."""
    lines = []
    tag = ""
    if not result.converged:
        lines.append(f"NOT A RESULT: the fit did not converge ({result.reason})")
        tag = "  (not a result)"
    elif result.misfit:
        from .._statistics.noise import misfit_reason

        name, d = next((n, d) for n, d in result.data.items() if d["misfit"])
        lines.append("NOT A RESULT: " + misfit_reason(name, d, _unit_of(d)))
        tag = "  (not a result)"
    lines.append(f"model {result.model}" + _lr_text(result))
    e_info = result.identifiability.get("E", {})
    if e_info.get("identifiable", True):
        lines.append(f"E     = {result.young_modulus_Pa:.6g} +- "
                     f"{result.young_modulus_stderr_Pa:.2g} Pa{tag}")
    else:
        lines.append(f"E     > {e_info['lower_bound_95_Pa']:.3g} Pa (95 %; E is not "
                     f"identifiable from these data){tag}")
    if result.model == "kelvin-voigt" and result.solid_viscosity_upper_95_Pa_s is None:
        lines.append(f"eta_s = {result.solid_viscosity_Pa_s:.6g} +- "
                     f"{result.solid_viscosity_stderr_Pa_s:.2g} Pa s{tag}")
    elif result.solid_viscosity_upper_95_Pa_s is not None:
        bound = result.solid_viscosity_upper_95_Pa_s
        lines.append(f"eta_s < {bound:.3g} Pa s (95 %; no viscous signature supported)"
                     if math.isfinite(bound) else
                     "eta_s not bounded by these data (no viscous signature supported)")
    for name, h in result.initial_gap_nm.items():
        lines.append(f"h00[{name}] = {h:.2f} +- {result.initial_gap_stderr_nm[name]:.2g} nm{tag}")
    for name, d in result.data.items():
        u = _unit_of(d)
        free = d[f"noise_model_free_{u}"]
        noise = (f"model-free noise {free:.3g} {_shown(u)}" if free is not None
                 else "model-free noise unknown")
        lines.append(f"{name}: {d['points']} points, residual rms "
                     f"{d[f'residual_rms_{u}']:.3g} {_shown(u)}, {noise}")
    for name, xy in result.apex_um.items():
        if name in result.apex_drift_um_per_s:
            lines.append(_drift_line(name, xy, result.apex_stderr_um[name],
                                     result.apex_drift_um_per_s[name]) + tag)
            continue
        lines.append(f"apex[{name}] = " + _apex_text(xy, result.apex_stderr_um[name]) + tag)
    for name, d in result.distance_offset_nm.items():
        se = result.distance_offset_stderr_nm.get(name, 0.0)
        lines.append(f"distance offset[{name}] = {d:.3f} +- {se:.2g} nm{tag}" if se else
                     f"distance offset[{name}] = {d:.3f} nm (held)")
    for name, terms in result.baseline.items():
        shown = [f"{term} {item['value']:.4g} +- {item['stderr']:.2g} {_shown(item['unit'])}"
                 if item["status"] == "fitted" else f"{term} {item['status']}"
                 for term, item in _baseline_terms(terms)]
        lines.append(f"baseline[{name}]: " + ", ".join(shown))
    for name, c in result.force_cuts.items():
        lines.append(f"force[{name}] fitted until the model's gap reaches "
                     f"{c['until_gap_nm']:g} nm: {c['samples']} of {c['of']} samples, to "
                     f"t = {c['t_last_s']:.4g} s")
    lines.append(f"chi2/dof {result.chi2_per_dof:.3g}")
    shift = result.numerical_shift.get("E_Pa", 0.0)
    check = {True: "checked", False: "ABOVE tolerance", None: "not checked"}[
        result.numerical_check_passed]
    lines.append(f"grid N = {result.grid_n}, numerical shift of E {shift:+.3g} Pa "
                 f"(error {abs(result.numerical_error.get('E_Pa', 0.0)):.2g} Pa, {check}); "
                 f"{result.iterations} iterations")
    lines.append(f"took {result.wall_time_s:.1f} s")
    return "\n".join(lines)


def _apex_text(xy, errors) -> str:
    return ", ".join(f"{axis} {v:.3f} +- {se:.2g} um" if se else f"{axis} {v:.3f} um (held)"
                     for axis, v, se in zip("xy", xy, errors))


def _apex_cells(xy, errors) -> list[str]:
    """An apex's x and y cells of a report table ("-" for a line's y)."""
    cells = [f"{v:.4f} +- {se:.2g}" if se else f"{v:.4f} (held)" for v, se in zip(xy, errors)]
    return cells + ["-"] * (2 - len(cells))


def _drift_line(name, frames, errors, rate) -> str:
    """A per-frame apex in one line: its first and last frames and the drift rate."""
    first, last = (f"t {frames[k][0]:.4g} s: " + _apex_text(frames[k][1:], errors[k][1:])
                   for k in (0, -1))
    drift = ", ".join(f"{axis} {v:+.4g} +- {se:.2g} um/s" for axis, (v, se) in rate.items())
    return (f"apex[{name}] per frame ({len(frames)} frames): {first} ... {last}; "
            f"drift {drift}")


def _baseline_terms(terms: dict):
    """(term, entry) of one run's baseline, without its diagnostics."""
    return [(term, item) for term, item in terms.items() if isinstance(item, dict)]


def _lr_text(result) -> str:
    lr = result.likelihood_ratio
    if "p_value" not in lr:
        return " (forced)" if result.settings.get("model") != "auto" else ""
    verdict = "supported" if lr["viscous_supported"] else "not supported"
    forced = "; forced" if result.settings.get("model") != "auto" else ""
    return f" (viscous term {verdict}: likelihood-ratio p = {lr['p_value']:.3g}{forced})"


def _shown(unit: str) -> str:
    """A unit as printed ("N_per_m" in keys is N/m)."""
    return unit.replace("_per_", "/").replace("_", " ")


def _unit_of(entry: dict) -> str:
    return next(u for u in ("nm", "N", "N_per_m") if f"residual_rms_{u}" in entry)
