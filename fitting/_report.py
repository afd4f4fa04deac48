"""What a fit leaves for a scientist to look at: plots and a markdown report."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def write_plots(out: Path, experiment, result, predictions) -> None:
    """profiles.png, central_gap.png (with rigid Reynolds), residuals.png, loss.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import ehdjax as ej
    from ehdjax._runs import grid_for, scene_for

    names = list(predictions)
    n = len(names)
    fig, axes = plt.subplots(1, n, figsize=(4.5 * n, 4), squeeze=False)
    for ax, name in zip(axes[0], names):
        s, sol, model = predictions[name]
        picks = np.unique(np.linspace(0, s.times.size - 1, 6).astype(int))
        for k, i in enumerate(picks):
            sel = s.time_index == i
            order = np.argsort(s.r_m[sel])
            color = plt.get_cmap("viridis")(k / max(1, len(picks) - 1))
            ax.plot(s.r_m[sel] * 1e6, s.h_m[sel] * 1e9, ".", ms=3, color=color)
            ax.plot(s.r_m[sel][order] * 1e6, model[sel][order] * 1e9, "-", color=color,
                    label=f"{s.times[i]:.3g} s")
        ax.set_title(f"{name}: measured (dots) and fitted")
        ax.set_xlabel("r (um)")
        ax.set_ylabel("h (nm)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "profiles.png", dpi=110)
    plt.close(fig)

    runs = {run.name: run for run in experiment.runs}
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    for k, name in enumerate(names):
        s, sol, model = predictions[name]
        run = runs[name]
        centre = s.r_m == np.min(s.r_m)
        ax.plot(s.times[s.time_index[centre]], s.h_m[centre] * 1e9, "o", ms=3, color=f"C{k}",
                label=f"{name} measured (r = {np.min(s.r_m) * 1e6:.3g} um)")
        ax.plot(s.times, np.asarray(sol.h[:, 0]) * 1e9, "-", color=f"C{k}", label=f"{name} fit")
        rigid = scene_for(experiment, run, ej.Rigid(), result.initial_gap_nm[name] * 1e-9)
        rsol = ej.simulate(rigid, s.times, grid_for(experiment, [run], n=41))
        ax.plot(s.times, np.asarray(rsol.h[:, 0]) * 1e9, "--", color=f"C{k}", lw=1,
                label=f"{name} rigid (Reynolds)")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("central gap (nm)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "central_gap.png", dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, n, figsize=(4.5 * n, 4), squeeze=False)
    for ax, name in zip(axes[0], names):
        s, sol, model = predictions[name]
        res = (model - s.h_m) * 1e9
        lim = max(1e-12, float(np.percentile(np.abs(res), 99)))
        sc = ax.scatter(s.times[s.time_index], s.r_m * 1e6, c=res, s=6, cmap="RdBu_r",
                        vmin=-lim, vmax=lim)
        fig.colorbar(sc, ax=ax, label="model - measured (nm)")
        ax.set_title(f"{name}: residuals")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("r (um)")
    fig.tight_layout()
    fig.savefig(out / "residuals.png", dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.semilogy(np.arange(len(result.loss_history)), result.loss_history, "o-")
    ax.set_xlabel("accepted iteration")
    ax.set_ylabel("sum of squared residuals (nm^2)")
    fig.tight_layout()
    fig.savefig(out / "loss.png", dpi=110)
    plt.close(fig)


def write_report(experiment, result, payload) -> str:
    """A short markdown report of the fit."""
    lines = [f"# Fit of `{payload['experiment']}`", ""]
    lines.append(f"- E = {result.young_modulus_Pa:.6g} +- {result.young_modulus_stderr_Pa:.2g} Pa")
    if result.solid_viscosity_Pa_s is not None:
        lines.append(f"- eta_s = {result.solid_viscosity_Pa_s:.6g} +- "
                     f"{result.solid_viscosity_stderr_Pa_s:.2g} Pa s")
    for name, h in result.initial_gap_nm.items():
        lines.append(f"- h00[{name}] = {h:.3f} +- {result.initial_gap_stderr_nm[name]:.2g} nm")
    lines += ["", f"- points: {result.n_points}, free parameters: {result.n_parameters}",
              f"- noise (from residuals): {result.noise_nm:.4g} nm; chi^2/dof = "
              f"{result.chi2_per_dof:.4g}",
              f"- {'converged' if result.converged else 'NOT converged'}: {result.reason} "
              f"after {result.iterations} iterations, {result.wall_time_s:.1f} s",
              ""]
    for name, info in result.identifiability.items():
        if not info["identifiable"]:
            lines.append(f"- **{name} is not identifiable** from these data: {info['note']} "
                         f"({', '.join(f'{k} = {v:.3g}' for k, v in info.items() if 'bound' in k)})")
    lines += ["", "Parameter correlation (Gauss-Newton at the optimum):", "",
              "| | " + " | ".join(result.parameter_names) + " |",
              "|---" * (len(result.parameter_names) + 1) + "|"]
    for name, row in zip(result.parameter_names, result.correlation):
        lines.append(f"| {name} | " + " | ".join(f"{x:.3f}" for x in row) + " |")
    lines += ["", "Standard errors assume independent Gaussian noise of the estimated size and "
              "a correct model; they do not include the model's own discretisation error "
              "(see the README).", "",
              "![profiles](profiles.png)", "![central gap](central_gap.png)",
              "![residuals](residuals.png)", "![loss](loss.png)", ""]
    return "\n".join(lines)
