"""What a fit leaves for a scientist to look at: plots and a markdown report."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ehdjax.internal import figure


def rigid_central_gap(experiment, run, initial_gap_m: float, times) -> np.ndarray:
    """Reynolds' rigid-sphere central gap (m) at ``times`` (s): the paper's dashed line
    (``ehdjax.internal.rigid_gap``, in numpy: no solver program, no scipy import)."""
    from ehdjax.internal import rigid_gap

    return rigid_gap(experiment.viscosity_Pa_s, experiment.radius_m,
                     experiment.stiffness_N_per_m, run.segments, initial_gap_m, times)


def rigid_force(experiment, run, initial_gap_m: float, times) -> tuple:
    """Reynolds' rigid-sphere (central gap m, force N) at ``times``
    (``ehdjax.internal.rigid_forces``: the spring's deflection integrated as such)."""
    from ehdjax.internal import rigid_forces

    x0 = rigid_central_gap(experiment, run, initial_gap_m, times)
    force = rigid_forces(experiment.viscosity_Pa_s, experiment.radius_m,
                         experiment.stiffness_N_per_m, run.segments,
                         np.asarray([initial_gap_m]), times)[0]
    return x0, force


def fitted_baseline(result, run, times) -> np.ndarray:
    """The baseline the fit eliminated from ``run``'s force (N) at ``times`` (s): zero for
    a run without one; its fixed terms are already off the run's force."""
    from ehdjax.internal import baseline_columns

    terms = [(term, item["value"]) for term, item in result.baseline.get(run.name, {}).items()
             if isinstance(item, dict) and item["status"] == "fitted"]
    out = np.zeros(np.size(times))
    for term, value in terms:
        out += value * baseline_columns((term,), times, run.segments)[:, 0]
    return out


def preload_plotting() -> None:
    """Import what the plots need (0.5 s of matplotlib): the fit command runs this in a
    background thread while the fit computes, which leaves the GIL free while XLA runs."""
    import matplotlib.backends.backend_agg  # noqa: F401  (savefig's canvas)
    import matplotlib.figure  # noqa: F401
    from matplotlib import colormaps  # noqa: F401


def write_plots(out: Path, experiment, result, predictions) -> None:
    """profiles.png and residuals.png (runs with profiles), force.png (runs with force:
    F(t), and F against the central gap, each beside Reynolds' rigid sphere),
    central_gap.png (with rigid Reynolds), loss.png. ``predictions``: {run name:
    ``fitting._result.RunPrediction``} (``result.prediction``)."""
    runs = {run.name: run for run in experiment.runs}
    profiled = [name for name in predictions if runs[name].has_profiles]
    forced = [name for name in predictions if runs[name].has_force]
    if profiled:
        _plot_profiles(out, predictions, profiled, runs, result)
    if forced:
        _plot_force(out, experiment, result, predictions, runs, forced)
    responses = [run for run in experiment.runs if run.has_response]
    if responses:
        _plot_response(out, experiment, result, responses)
    _plot_loss(out, result)
    if not predictions:
        return

    fig, (ax,) = figure(6.5, 4.5, columns=1)
    for k, name in enumerate(predictions):
        s = predictions[name].sampling
        run = runs[name]
        if run.has_profiles:
            centre = s.r_m == np.min(s.r_m)
            ax.plot(s.times[s.time_index[centre]], s.h_m[centre] * 1e9, "o", ms=3,
                    color=f"C{k}", label=f"{name} measured (r = {np.min(s.r_m) * 1e6:.3g} um)")
        ax.plot(s.times, predictions[name].central_gap * 1e9, "-", color=f"C{k}",
                label=f"{name} fit")
        rigid = rigid_central_gap(experiment, run, result.initial_gap_nm[name] * 1e-9, s.times)
        ax.plot(s.times, rigid * 1e9, "--", color=f"C{k}", lw=1,
                label=f"{name} rigid (Reynolds)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("central gap (nm)")
    ax.legend(fontsize=7)
    fig.savefig(out / "central_gap.png", dpi=110)


def _plot_loss(out: Path, result) -> None:
    fig, (ax,) = figure(5, 3.5, columns=1)
    ax.semilogy(np.arange(len(result.loss_history)), result.loss_history, "o-")
    ax.set_xlabel("iteration (headline fit, lowest loss so far)")
    ax.set_ylabel(f"sum of squared residuals ({residual_unit(result)}^2)")
    fig.savefig(out / "loss.png", dpi=110)


def _plot_response(out: Path, experiment, result, runs) -> None:
    """Measured and fitted G' and G'' against D on log axes, one colour per frequency,
    with the rigid wall's G'' = 6 pi eta R^2 omega / D."""
    import ehdjax as ej

    eta_s = result.solid_viscosity_Pa_s if result.model == "kelvin-voigt" else None
    fig, (ax,) = figure(6.5, 4.5, columns=1)
    k = 0
    for run in runs:
        solid = ej.HalfSpace(result.young_modulus_Pa, experiment.poisson_ratio) if (
            experiment.thickness_m is None) else ej.BondedLayer(
            result.young_modulus_Pa, experiment.poisson_ratio, experiment.thickness_m)
        if eta_s is not None:
            solid = ej.KelvinVoigt(solid, eta_s)
        scene = ej.Scene(ej.Fluid(experiment.viscosity_Pa_s), ej.Sphere(experiment.radius_m),
                         ej.Drive(1.0, 1e-9, 1e-6), solid)
        shift = result.distance_offset_nm.get(run.name, 0.0) * 1e-9  # the fitted origin
        for f in np.unique(run.response_f_Hz):
            sel = run.response_f_Hz == f
            d = np.sort(run.response_D_m[sel] - shift)
            dense = np.geomspace(d[0], d[-1], 60)
            g = np.asarray(ej.response(scene, [f], dense).G)[0]
            color = f"C{k % 10}"
            k += 1
            meas = run.response_G[sel]
            dm = run.response_D_m[sel] - shift
            ax.loglog(dm * 1e9, np.abs(meas.real), "o", ms=3, color=color,
                      label=f"{run.name} {f:g} Hz G' measured")
            ax.loglog(dm * 1e9, np.abs(meas.imag), "s", ms=3, mfc="none", color=color,
                      label="G'' measured")
            ax.loglog(dense * 1e9, np.abs(g.real), "-", color=color, label="G' fit")
            ax.loglog(dense * 1e9, np.abs(g.imag), "--", color=color, label="G'' fit")
            rigid = 6 * np.pi * experiment.viscosity_Pa_s * experiment.radius_m**2 * (
                2 * np.pi * f) / dense
            ax.loglog(dense * 1e9, rigid, ":", color="grey", lw=1)
    ax.set_xlabel("mean gap D (nm), from the fitted distance origin")
    ax.set_ylabel("|G'|, |G''| (N/m)")
    ax.set_title("dynamic response (dotted: rigid wall G'')")
    ax.legend(fontsize=6, ncol=2)
    fig.savefig(out / "response.png", dpi=110)


def _fitted_apexes(run, result) -> np.ndarray:
    """(F, 2) a line or image run's fitted apex (x, y) in um per apex slot (one, or one
    per frame: ``Run.apex_frame_index`` says which each point is measured from)."""
    values = result.apex_um[run.name]
    rows = [v[1:] for v in values] if run.apex_per_frame else [values]
    return np.asarray([list(r) + [0.0] * (2 - len(r)) for r in rows], dtype=float)


def _profile_abscissa(run, result):
    """Where a run's profile points are plotted (um), its label, and the fitted apex's x
    at a frame's time (``apex_at(t)``; None for r data and images): a line's points at x
    in the instrument's frame, both sides of the apex; an image's at the distance from
    the fitted apex (per frame, its frame's); r data at r."""
    kind = run.profile_kind
    if kind == "radial":
        return run.r_m * 1e6, "r (um)", None
    apex = _fitted_apexes(run, result)

    def slot(t):
        if not run.apex_per_frame:
            return 0
        return int(np.argmin(np.abs(np.asarray(run.apex_frame_t_s) - t)))

    if kind == "line":
        return run.x_m * 1e6, "x (um)", lambda t: float(apex[slot(t), 0])
    at = apex[run.apex_frame_index]
    r = np.hypot(run.x_m * 1e6 - at[:, 0], run.y_m * 1e6 - at[:, 1])
    if run.apex_per_frame:
        return r, "distance from the frame's fitted apex (um)", None
    return r, f"distance from the fitted apex ({apex[0, 0]:.2f}, {apex[0, 1]:.2f}) um", None


def _plot_profiles(out: Path, predictions, names, runs, result) -> None:
    from matplotlib import colormaps

    n = len(names)
    fig, axes = figure(4.5 * n, 4, n)
    for ax, name in zip(axes, names):
        s, model = predictions[name].sampling, predictions[name].gaps
        at, label, apex_at = _profile_abscissa(runs[name], result)
        per_frame = runs[name].apex_per_frame
        picks = np.unique(np.linspace(0, s.times.size - 1, 6).astype(int))
        for k, i in enumerate(picks):
            sel = s.time_index == i
            order = np.argsort(at[sel])
            color = colormaps["viridis"](k / max(1, len(picks) - 1))
            ax.plot(at[sel], s.h_m[sel] * 1e9, ".", ms=3, color=color)
            ax.plot(at[sel][order], model[sel][order] * 1e9, "-", color=color,
                    label=f"{s.times[i]:.3g} s")
            if per_frame and apex_at is not None and np.any(sel):  # each frame's own apex
                ax.axvline(apex_at(s.times[i]), color=color, lw=0.8, ls="--",
                           label="fitted apex of each frame" if k == 0 else None)
        if apex_at is not None and not per_frame:  # the model is even about it
            x_c = apex_at(0.0)
            ax.axvline(x_c, color="0.3", lw=0.8, ls="--", label=f"fitted apex x = {x_c:.2f} um")
        ax.set_title(f"{name}: measured (dots) and fitted")
        ax.set_xlabel(label)
        ax.set_ylabel("h (nm)")
        ax.legend(fontsize=7)
    fig.savefig(out / "profiles.png", dpi=110)

    fig, axes = figure(4.5 * n, 4, n)
    for ax, name in zip(axes, names):
        s, model = predictions[name].sampling, predictions[name].gaps
        at, label, _ = _profile_abscissa(runs[name], result)
        res = (model - s.h_m) * 1e9
        lim = max(1e-12, float(np.percentile(np.abs(res), 99)))
        # Edgeless squares: a residual map, drawn in 60 % of the time of outlined dots.
        sc = ax.scatter(s.times[s.time_index], at, c=res, s=6, cmap="RdBu_r",
                        vmin=-lim, vmax=lim, marker="s", linewidths=0)
        fig.colorbar(sc, ax=ax, label="model - measured (nm)")
        ax.set_title(f"{name}: residuals")
        ax.set_xlabel("t (s)")
        ax.set_ylabel(label)
    fig.savefig(out / "residuals.png", dpi=110)


def _plot_force(out: Path, experiment, result, predictions, runs, names) -> None:
    """Measured and fitted F(t); F against the model's central gap, with Reynolds' rigid
    sphere on the same drive (its F against its own gap)."""
    fig, (ax_t, ax_h) = figure(10, 4.2, 2)
    for k, name in enumerate(names):
        pred = predictions[name]
        s, run, color = pred.sampling, runs[name], f"C{k}"
        t = s.times[s.force_index]
        model_f = pred.force[s.force_index]
        valid = pred.valid[s.force_index]
        base = fitted_baseline(result, run, run.force_t_s)
        has_base = bool(np.any(base))
        ax_t.plot(run.force_t_s, run.force_N * 1e9, ".", ms=2, color=color, alpha=0.5,
                  label=f"{name} measured")
        if run.force_all_t_s.size > run.force_t_s.size:  # past the model-gap cut
            rest = slice(run.force_t_s.size, None)
            ax_t.plot(run.force_all_t_s[rest], run.force_all_N[rest] * 1e9, ".", ms=2,
                      color="0.6", alpha=0.5,
                      label=f"{name} not fitted (model gap < "
                            f"{run.force_until_gap_m * 1e9:g} nm)")
        ax_t.plot(t[valid], (model_f[valid] + base[valid]) * 1e9, "-", color=color,
                  label=f"{name} fit" + (" (probe + baseline)" if has_base else ""))
        if has_base:
            ax_t.plot(run.force_t_s, base * 1e9, ":", lw=1.2, color="0.3",
                      label=f"{name} fitted baseline (offset, slope, drag)")
        gap, rigid = rigid_force(experiment, run, result.initial_gap_nm[name] * 1e-9, s.times)
        ax_t.plot(s.times, rigid * 1e9, "--", lw=1, color=color, label=f"{name} rigid")
        centre = pred.central_gap[s.force_index]
        probe = run.force_N - base
        ax_h.plot(centre[valid] * 1e9, probe[valid] * 1e9, ".", ms=2, color=color,
                  alpha=0.5, label=f"{name} measured" + (" - baseline" if has_base else "")
                  + " (at the fit's gap)")
        ax_h.plot(centre[valid] * 1e9, model_f[valid] * 1e9, "-", color=color,
                  label=f"{name} fit")
        ax_h.plot(gap * 1e9, rigid * 1e9, "--", lw=1, color=color,
                  label=f"{name} rigid (Reynolds)")
    ax_t.set_xlabel("t (s)")
    ax_t.set_ylabel("F (nN)")
    ax_t.legend(fontsize=7)
    ax_h.set_xscale("log")
    ax_h.set_xlabel("central gap (nm)")
    ax_h.set_ylabel("F (nN)")
    ax_h.legend(fontsize=7)
    fig.savefig(out / "force.png", dpi=110)


def write_report(result, payload, plots: bool = True) -> str:
    """A short markdown report of the fit: the result, what it is worth, the plots."""
    lines = [f"# Fit of `{payload['experiment']}`", ""]
    if not result.valid:
        lines += ["**This is not a result**: " + summary(result).splitlines()[0]
                  .replace("NOT A RESULT: ", ""), ""]
    lines += ["```", summary(result), "```", ""]
    unit = residual_unit(result)
    lines += ["## Models", "", f"| model | E (Pa) | eta_s (Pa s) | chi^2 ({unit}^2) | "
              f"rms ({unit}) | grid N |", "|---|---|---|---|---|---|"]
    for name, f in result.fits.items():
        eta = f"{f['eta_s_Pa_s']:.4g}" if "eta_s_Pa_s" in f else "-"
        lines.append(f"| {name}{' (headline)' if name == result.model else ''} | "
                     f"{f['E_Pa']:.6g} | {eta} | {f[f'chi2_{unit}2']:.6g} | "
                     f"{f[f'residual_rms_{unit}']:.4g} | {f['grid_n']} |")
    if len(result.data) > 1:
        lines += ["", f"Residual units: {unit} of {next(iter(result.data))}; each other "
                      "type's residuals are weighed by the ratio of the noises estimated "
                      "without the model."]
    lr = result.likelihood_ratio
    if "p_value" in lr:
        lines += ["", f"Likelihood-ratio test of tau = eta_s/E > 0: statistic {lr['statistic']:.4g}, "
                      f"p = {lr['p_value']:.3g} against {lr['null_distribution']}; the viscous "
                      f"term is {'supported' if lr['viscous_supported'] else 'not supported'} "
                      f"at the {lr['level']:g} level."]
    lines += ["", "## Numerical check", "",
              f"Grid N = {result.grid_n}. The discretisation's effect on each parameter, "
              "estimated from two refined grids (Richardson) and corrected for, and the "
              "estimated error of that correction:", "",
              "| parameter | numerical shift | its error |", "|---|---|---|"]
    for key, value in result.numerical_shift.items():
        lines.append(f"| {key} | {value:+.4g} | {abs(result.numerical_error.get(key, 0.0)):.2g} |")
    lines += ["", "## Data and noise", "",
              "| data | points | residual rms | noise (fit) | noise without the model | "
              "misfit |", "|---|---|---|---|---|---|"]
    for name, d in result.data.items():
        u = _unit_of(d)
        free = d[f"noise_model_free_{u}"]
        lines.append(f"| {name} | {d['points']} | {d[f'residual_rms_{u}']:.4g} {_shown(u)} | "
                     f"{d[f'noise_{u}']:.4g} {_shown(u)} | "
                     f"{'unknown' if free is None else f'{free:.4g} {_shown(u)}'} | "
                     f"{'yes' if d['misfit'] else 'no'} |")
    drifting = result.apex_drift_um_per_s
    per_run = {name: xy for name, xy in result.apex_um.items() if name not in drifting}
    if per_run:
        lines += ["", "Apex of each line or image run in the instrument's frame (fitted "
                      "unless the file holds it; r is the distance from it):", "",
                  "| run | x (um) | y (um) |", "|---|---|---|"]
        for name, xy in per_run.items():
            lines.append(f"| {name} | " + " | ".join(
                _apex_cells(xy, result.apex_stderr_um[name])) + " |")
    for name, rate in drifting.items():
        lines += ["", f"Apex of {name} per frame (apex = \"per_frame\": fitted, r is each "
                      "frame's distance from its own); drift fitted by least squares: "
                      + ", ".join(
                          f"{axis} {v:+.5g} +- {se:.2g} um/s" for axis, (v, se) in rate.items()),
                  "", "| t (s) | x (um) | y (um) |", "|---|---|---|"]
        for row, err in zip(result.apex_um[name], result.apex_stderr_um[name]):
            lines.append(f"| {row[0]:.6g} | " + " | ".join(_apex_cells(row[1:], err[1:]))
                         + " |")
    if result.baseline:
        lines += ["", "AFM baseline (recorded force = probe force + offset + slope x travel + "
                      "drag x drive velocity), eliminated exactly from the fit (variable "
                      "projection):", "",
                  "| run | term | value | standard error | correlation with E | status |",
                  "|---|---|---|---|---|---|"]
        for name, terms in result.baseline.items():
            for term, item in _baseline_terms(terms):
                value = "-" if item["value"] is None else (
                    f"{item['value']:.4g} {_shown(item['unit'])}")
                se = f"{item['stderr']:.2g}" if "stderr" in item else "-"
                corr = (f"{item['correlation_with_E']:+.3f}" if "correlation_with_E" in item
                        else "-")
                lines.append(f"| {name} | {term} | {value} | {se} | {corr} | "
                             f"{item['status']} |")
    if result.force_cuts:
        lines += ["", "Force curves fitted until the model's minimum gap reaches a floor (the "
                      "cut moves with the fitted parameters):", "",
                  "| run | gap (nm) | samples fitted | of | last fitted t (s) | its force (N) "
                  "| fitted model reaches the gap at (s) | cuts | fits |", "|---" * 9 + "|"]
        for name, c in result.force_cuts.items():
            reach = c["model_reaches_gap_at_s"]
            lines.append(f"| {name} | {c['until_gap_nm']:g} | {c['samples']} | {c['of']} | "
                         f"{c['t_last_s']:.6g} | {c['force_last_N']:.4g} | "
                         f"{'not within the curve' if reach is None else f'{reach:.6g}'} | "
                         f"{c['cuts']} | {c['fits']} |")
    lines += ["", f"- chi^2/dof = {result.chi2_per_dof:.4g}" + (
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
    lines.append("")
    if plots:
        if "profiles" in result.data:
            lines += ["![profiles](profiles.png)", "![residuals](residuals.png)"]
        if "force" in result.data:
            lines += ["![force](force.png)"]
        if "profiles" in result.data or "force" in result.data:
            lines += ["![central gap](central_gap.png)"]
        if "response" in result.data:
            lines += ["![response](response.png)"]
        lines += ["![loss](loss.png)"]
    return "\n".join(lines) + "\n"


def summary(result) -> str:
    """The result in a few lines; a result that is not one says so first, on every number."""
    lines = []
    tag = ""
    if not result.converged:
        lines.append(f"NOT A RESULT: the fit did not converge ({result.reason})")
        tag = "  (not a result)"
    elif result.misfit:
        from ._data import misfit_reason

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


def residual_unit(result) -> str:
    """The unit of the fit's residuals: nm with profiles, else pN with force, else mN/m
    (written mN_per_m) for G* alone."""
    for name, unit in (("profiles", "nm"), ("force", "pN"), ("response", "mN_per_m")):
        if name in result.data:
            return unit
    return "nm"


def _shown(unit: str) -> str:
    """A unit as printed ("N_per_m" in keys is N/m)."""
    return unit.replace("_per_", "/").replace("_", " ")


def _unit_of(entry: dict) -> str:
    return next(u for u in ("nm", "N", "N_per_m") if f"residual_rms_{u}" in entry)
