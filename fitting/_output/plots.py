"""A fit's plots, for a scientist to look at: the profiles and their residuals, the force
against time and against the central gap (each beside Reynolds' rigid sphere), the
central gap, G*, and the loss; drawn without pyplot (``ehdjax.internal.figure``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ehdjax.internal import figure

from .record import residual_unit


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
    ``fitting._procedure.result.RunPrediction``} (``result.prediction``)."""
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
