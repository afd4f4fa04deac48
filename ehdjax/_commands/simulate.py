"""``ehdjax simulate``: the forward model on an experiment file.

    ehdjax simulate EXPERIMENT.toml --young-modulus-Pa 1.08e6 \
        [--solid-viscosity-Pa-s 1.5e6] --out DIR [--no-plots] [--force] [--quiet]

Every run of the experiment is solved in one compiled program
(``ehdjax._numerics.batch``); for each run it writes ``DIR/<stem>.csv`` (t_s, r_um, h_nm at
every measured point, or on a default (t, r) grid for a run given only ``duration_s``),
``DIR/<stem>.force.csv`` (t_s, F_N, x0_nm, h_center_nm) and, unless ``--no-plots``,
``DIR/<stem>.png``; and ``DIR/summary.csv``, one row per run (run, name,
velocity_nm_per_s, initial_gap_nm, status, t_final_s, steps, peak_strain, final_force_N,
final_h_center_nm; ``peak_strain`` is the film's peak strain, see ``ehdjax.peak_strain``).
The CSV files are the same with and without plots. Exit codes: 0 every run finished, 1
one stopped early (its files say up to where), 2 bad input (nothing written).
"""

from __future__ import annotations

from pathlib import Path

from .args import UsageError
from .output import progress as _log
from .plotting import figure as _figure


def run(args) -> int:
    """The command; its exit code (0 finished, 1 a run stopped early)."""
    import time

    import numpy as np

    from .._experiment.scenes import film_spec, run_row
    from .._numerics.batch import simulate_runs
    from .environment import cache_dir
    from .._experiment.load import ExperimentError, load_experiment
    from .._experiment.layout import experiment_grid, run_sampling
    from .output import atomic_output, check_output_folder

    start = time.perf_counter()
    try:
        experiment = load_experiment(args.experiment)
    except ExperimentError as err:
        raise UsageError(str(err)) from None
    experiment = _time_domain(experiment, args)
    try:
        grid = experiment_grid(experiment, n=args.grid_n)
    except ValueError as err:
        raise UsageError(f"--grid-n {args.grid_n}: {err}") from None
    check_output_folder(args.out, args.force)  # before any work

    film = film_spec(experiment, args.eta_s)
    rows, samplings = [], []
    for run in experiment.runs:
        length = float(np.sqrt(2 * experiment.radius_m * run.initial_gap_m))
        sampling = run_sampling(run, length)
        if sampling.r_m.size and np.max(sampling.r_m) > grid.r[-1] * length:
            raise UsageError(
                f"{run.profiles_path}: r_um up to {np.max(sampling.r_m) * 1e6:g} reaches "
                f"beyond the model's domain ({grid.r[-1] * length * 1e6:g} um)")
        if not sampling.times[-1] > 0:
            raise UsageError(f"{run.profiles_path or args.experiment}: run {run.index} "
                             f"({run.name}) has no save time after t = 0")
        rows.append(run_row(experiment, run, args.E, args.eta_s))
        samplings.append(sampling)

    _log(args, f"simulate: {len(rows)} run(s) of {args.experiment} in one program, grid "
               f"n = {grid.n}")
    solve_start = time.perf_counter()
    sols = simulate_runs(film, rows, [s.times for s in samplings], grid, cache=cache_dir())
    _log(args, f"solved {len(sols)} run(s) in {time.perf_counter() - solve_start:.2f} s "
               "(compile or cache load included)")

    from .._physics.validity import warn_if_strained

    summary, status = [], 0
    for run, sol in zip(experiment.runs, sols):
        strain = warn_if_strained(sol, experiment.thickness_m,
                                  label=f"run {run.index} ({run.name}): ")
        summary.append((run, sol, strain))
        _log(args, f"run {run.index} ({run.name}): {sol.message}; {int(sol.num_steps)} steps")
        if not sol.finished:
            status = 1

    with atomic_output(args.out, args.force) as tmp:
        for run, sampling, sol in zip(experiment.runs, samplings, sols):
            _write_run(tmp, experiment, run, sampling, sol)
        _write_summary(tmp / SUMMARY_FILE, summary)
        if not args.no_plots:
            _log(args, "plotting")
            for run, sampling, sol in zip(experiment.runs, samplings, sols):
                _plot_run(tmp / f"{run.name}.png", experiment, run, sampling, sol)
        count = sum(1 for _ in tmp.iterdir())
    for run, sol, strain in summary:
        tension = min_pressure(sol)
        print(f"run {run.index} ({run.name}): {sol.message}; peak strain "
              f"{100 * strain:.2g} %; final force {_final(sol.force, sol.valid):.4g} N"
              + (f"; fluid in tension down to {tension:.3g} Pa" if tension < 0 else ""))
    print(f"wrote {count} files to {args.out} in {time.perf_counter() - start:.1f} s")
    return status


def _time_domain(experiment, args):
    """The experiment without its response runs (G* about held gaps has no time course;
    ``ehdjax response`` computes it), saying so; none left is a usage error."""
    import dataclasses

    kept = tuple(run for run in experiment.runs if not run.has_response)
    if len(kept) < len(experiment.runs):
        if not kept:
            raise UsageError(f"{args.experiment}: every run is a measured response G*(f, D); "
                             "simulate runs in time: use ehdjax response for G*")
        _log(args, f"simulate: {len(experiment.runs) - len(kept)} response run(s) left out "
                   "(ehdjax response computes G*)")
    return dataclasses.replace(experiment, runs=kept)


SUMMARY_FILE = "summary.csv"
SUMMARY_COLUMNS = ("run", "name", "velocity_nm_per_s", "initial_gap_nm", "status",
                   "t_final_s", "steps", "peak_strain", "final_force_N",
                   "final_h_center_nm", "min_pressure_Pa")


def _final(values, valid) -> float:
    import numpy as np

    valid = np.asarray(valid)
    return float(np.asarray(values)[valid][-1]) if valid.any() else float("nan")


def min_pressure(sol) -> float:
    """The most negative pressure (Pa) of a run at its save times: a retracting sphere
    puts the fluid in tension, and the model has no cavitation (docs/model.md), so a
    user judges from this whether the liquid could hold it. 0 if it never goes negative."""
    import numpy as np

    valid = np.asarray(sol.valid)
    if not valid.any():
        return float("nan")
    return min(0.0, float(np.min(np.asarray(sol.p)[valid])))


def _write_summary(path: Path, summary) -> None:
    """One row per run: status, steps, the film's peak strain (dimensionless; the
    small-strain bound is ``ehdjax.MAX_STRAIN``), final force and central gap."""
    lines = [",".join(SUMMARY_COLUMNS)]
    for run, sol, strain in summary:
        lines.append(",".join([
            str(run.index), run.name, f"{run.velocity_m_per_s * 1e9:.10g}",
            f"{run.initial_gap_m * 1e9:.10g}", str(int(sol.status)),
            f"{float(sol.t_final):.10g}", str(int(sol.num_steps)), f"{strain:.6g}",
            f"{_final(sol.force, sol.valid):.10g}",
            f"{_final(sol.h[:, 0], sol.valid) * 1e9:.10g}",
            f"{min_pressure(sol):.10g}",
        ]))
    path.write_text("\n".join(lines) + "\n")


def _write_run(out: Path, experiment, run, sampling, sol) -> None:
    import numpy as np

    valid = np.asarray(sol.valid)
    keep = valid[sampling.time_index]
    h = sol.gap_at(experiment.radius_m, sampling.time_index, sampling.r_m)
    t_pts = sampling.times[sampling.time_index]
    rows = np.column_stack([t_pts[keep], sampling.r_m[keep] * 1e6, h[keep] * 1e9])
    _write_csv(out / f"{run.name}.csv", "t_s,r_um,h_nm", rows, sol)
    force_rows = np.column_stack([
        sampling.times[valid], np.asarray(sol.force)[valid], np.asarray(sol.x0)[valid] * 1e9,
        np.asarray(sol.h[:, 0])[valid] * 1e9,
    ])
    _write_csv(out / f"{run.name}.force.csv", "t_s,F_N,x0_nm,h_center_nm", force_rows, sol)


def _write_csv(path: Path, header: str, rows, sol) -> None:
    import numpy as np

    comment = "" if sol.finished else f"# {sol.message}\n"
    with open(path, "w") as fh:
        fh.write(comment + header + "\n")
        np.savetxt(fh, rows, delimiter=",", fmt="%.10g")


def _plot_run(path: Path, experiment, run, sampling, sol) -> None:
    import matplotlib
    import numpy as np

    valid = np.asarray(sol.valid)
    r_um = np.asarray(sol.r) * 1e6
    r_lim = (np.max(sampling.r_m) * 1e6 * 1.1) if sampling.r_m.size else r_um[-1]
    inside = r_um <= r_lim
    fig = _figure(11, 4.2)
    ax1, ax2 = fig.subplots(1, 2)
    picks = np.unique(np.linspace(0, int(valid.sum()) - 1, 7).astype(int))
    cmap = matplotlib.colormaps["viridis"]
    for k, i in enumerate(picks):
        color = cmap(k / max(1, len(picks) - 1))
        ax1.plot(r_um[inside], np.asarray(sol.h[i])[inside] * 1e9, color=color,
                 label=f"t = {sampling.times[i]:.3g} s")
        if run.h_m.size:
            sel = sampling.time_index == i
            ax1.plot(sampling.r_m[sel] * 1e6, sampling.h_m[sel] * 1e9, ".", color=color, ms=3)
    ax1.set_xlabel("r (um)")
    ax1.set_ylabel("h (nm)")
    ax1.set_title(f"{run.name}: gap profiles (lines: model, dots: measured)")
    ax1.legend(fontsize=7)
    ax2.plot(sampling.times[valid], np.asarray(sol.h[:, 0])[valid] * 1e9, label="centre")
    ax2.set_xlabel("t (s)")
    ax2.set_ylabel("central gap (nm)")
    ax3 = ax2.twinx()
    ax3.plot(sampling.times[valid], np.asarray(sol.force)[valid] * 1e3, "C1--", label="force")
    ax3.set_ylabel("force (mN)", color="C1")
    ax2.set_title(sol.message)
    # Fixed margins: tight_layout draws the figure once more to measure it (a third of
    # the plot's cost).
    fig.subplots_adjust(left=0.065, right=0.93, bottom=0.12, top=0.91, wspace=0.28)
    fig.savefig(path, dpi=110)
