"""What a fit leaves for a scientist to look at: plots and a markdown report."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def rigid_central_gap(experiment, run, initial_gap_m: float, times) -> np.ndarray:
    """Reynolds' rigid-sphere central gap (m) at ``times`` (s): the paper's dashed line.

    ``F = 6 pi eta R^2 (-dx0/dt) / x0`` with the spring ``F = k (x0 - h00 + d(t))``, d the
    motor travel: one scalar ODE, integrated by scipy (no solver program to compile).
    """
    from scipy.integrate import solve_ivp

    drag = 6.0 * np.pi * experiment.viscosity_Pa_s * experiment.radius_m**2
    k, v, stop = experiment.stiffness_N_per_m, run.velocity_m_per_s, run.motor_stop_s

    def rate(t, x):
        travel = v * (t if stop is None else min(t, stop))
        return -k * (x - initial_gap_m + travel) * x / drag

    times = np.asarray(times, dtype=float)
    sol = solve_ivp(rate, (0.0, float(times[-1])), [initial_gap_m], t_eval=times,
                    method="LSODA", rtol=1e-9, atol=1e-15)
    return sol.y[0]


def _figure(width: float, height: float, columns: int = 1):
    """A matplotlib Figure and its axes, without pyplot (no GUI backend, no figure
    registry) and with fixed margins instead of ``tight_layout``: cheaper to draw."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height))
    fig.subplots_adjust(left=0.1 / columns ** 0.5, right=0.97, bottom=0.13, top=0.9,
                        wspace=0.35)
    return fig, [fig.add_subplot(1, columns, k + 1) for k in range(columns)]


def write_plots(out: Path, experiment, result, predictions) -> None:
    """profiles.png, central_gap.png (with rigid Reynolds), residuals.png, loss.png."""
    from matplotlib import colormaps

    names = list(predictions)
    n = len(names)
    fig, axes = _figure(4.5 * n, 4, n)
    for ax, name in zip(axes, names):
        s, sol, model = predictions[name]
        picks = np.unique(np.linspace(0, s.times.size - 1, 6).astype(int))
        for k, i in enumerate(picks):
            sel = s.time_index == i
            order = np.argsort(s.r_m[sel])
            color = colormaps["viridis"](k / max(1, len(picks) - 1))
            ax.plot(s.r_m[sel] * 1e6, s.h_m[sel] * 1e9, ".", ms=3, color=color)
            ax.plot(s.r_m[sel][order] * 1e6, model[sel][order] * 1e9, "-", color=color,
                    label=f"{s.times[i]:.3g} s")
        ax.set_title(f"{name}: measured (dots) and fitted")
        ax.set_xlabel("r (um)")
        ax.set_ylabel("h (nm)")
        ax.legend(fontsize=7)
    fig.savefig(out / "profiles.png", dpi=110)

    runs = {run.name: run for run in experiment.runs}
    fig, (ax,) = _figure(6.5, 4.5)
    for k, name in enumerate(names):
        s, sol, model = predictions[name]
        run = runs[name]
        centre = s.r_m == np.min(s.r_m)
        ax.plot(s.times[s.time_index[centre]], s.h_m[centre] * 1e9, "o", ms=3, color=f"C{k}",
                label=f"{name} measured (r = {np.min(s.r_m) * 1e6:.3g} um)")
        ax.plot(s.times, np.asarray(sol.h[:, 0]) * 1e9, "-", color=f"C{k}", label=f"{name} fit")
        rigid = rigid_central_gap(experiment, run, result.initial_gap_nm[name] * 1e-9, s.times)
        ax.plot(s.times, rigid * 1e9, "--", color=f"C{k}", lw=1,
                label=f"{name} rigid (Reynolds)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("central gap (nm)")
    ax.legend(fontsize=7)
    fig.savefig(out / "central_gap.png", dpi=110)

    fig, axes = _figure(4.5 * n, 4, n)
    for ax, name in zip(axes, names):
        s, sol, model = predictions[name]
        res = (model - s.h_m) * 1e9
        lim = max(1e-12, float(np.percentile(np.abs(res), 99)))
        sc = ax.scatter(s.times[s.time_index], s.r_m * 1e6, c=res, s=6, cmap="RdBu_r",
                        vmin=-lim, vmax=lim)
        fig.colorbar(sc, ax=ax, label="model - measured (nm)")
        ax.set_title(f"{name}: residuals")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("r (um)")
    fig.savefig(out / "residuals.png", dpi=110)

    fig, (ax,) = _figure(5, 3.5)
    ax.semilogy(np.arange(len(result.loss_history)), result.loss_history, "o-")
    ax.set_xlabel("iteration (headline fit, lowest loss so far)")
    ax.set_ylabel("sum of squared residuals (nm^2)")
    fig.savefig(out / "loss.png", dpi=110)


def write_report(result, payload, plots: bool = True) -> str:
    """A short markdown report of the fit: the result, what it is worth, the plots."""
    lines = [f"# Fit of `{payload['experiment']}`", ""]
    if not result.valid:
        lines += ["**This is not a result**: " + summary(result).splitlines()[0]
                  .replace("NOT A RESULT: ", ""), ""]
    lines += ["```", summary(result), "```", ""]
    lines += ["## Models", "", "| model | E (Pa) | eta_s (Pa s) | chi^2 (nm^2) | rms (nm) | grid N |",
              "|---|---|---|---|---|---|"]
    for name, f in result.fits.items():
        eta = f"{f['eta_s_Pa_s']:.4g}" if "eta_s_Pa_s" in f else "-"
        lines.append(f"| {name}{' (headline)' if name == result.model else ''} | "
                     f"{f['E_Pa']:.6g} | {eta} | {f['chi2_nm2']:.6g} | "
                     f"{f['residual_rms_nm']:.4g} | {f['grid_n']} |")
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
    noise = result.noise_model_free_nm
    lines += ["", "## Noise", "",
              f"- residual rms {result.residual_rms_nm:.4g} nm; noise estimated without the "
              f"model {'unknown' if noise is None else f'{noise:.4g} nm'}; "
              f"chi^2/dof = {result.chi2_per_dof:.4g}" + (" (misfit)" if result.misfit else ""),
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
        lines += ["![profiles](profiles.png)", "![central gap](central_gap.png)",
                  "![residuals](residuals.png)", "![loss](loss.png)"]
    return "\n".join(lines) + "\n"


def summary(result) -> str:
    """The result in a few lines; a result that is not one says so first, on every number."""
    lines = []
    tag = ""
    if not result.converged:
        lines.append(f"NOT A RESULT: the fit did not converge ({result.reason})")
        tag = "  (not a result)"
    elif result.misfit:
        lines.append(f"NOT A RESULT: residual rms {result.residual_rms_nm:.3g} nm against a "
                     f"noise of {result.noise_model_free_nm:.3g} nm estimated without the "
                     "model: a local minimum or a wrong model")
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
    noise = (f"model-free noise {result.noise_model_free_nm:.3g} nm"
             if result.noise_model_free_nm is not None else "model-free noise unknown")
    lines.append(f"residual rms {result.residual_rms_nm:.3g} nm, {noise}, "
                 f"chi2/dof {result.chi2_per_dof:.3g}")
    shift = result.numerical_shift.get("E_Pa", 0.0)
    check = {True: "checked", False: "ABOVE tolerance", None: "not checked"}[
        result.numerical_check_passed]
    lines.append(f"grid N = {result.grid_n}, numerical shift of E {shift:+.3g} Pa "
                 f"(error {abs(result.numerical_error.get('E_Pa', 0.0)):.2g} Pa, {check}); "
                 f"{result.iterations} iterations")
    lines.append(f"took {result.wall_time_s:.1f} s")
    return "\n".join(lines)


def _lr_text(result) -> str:
    lr = result.likelihood_ratio
    if "p_value" not in lr:
        return " (forced)" if result.settings.get("model") != "auto" else ""
    verdict = "supported" if lr["viscous_supported"] else "not supported"
    forced = "; forced" if result.settings.get("model") != "auto" else ""
    return f" (viscous term {verdict}: likelihood-ratio p = {lr['p_value']:.3g}{forced})"
