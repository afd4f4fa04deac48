"""``ehdjax simulate`` and ``ehdjax sweep``: the forward model on an experiment file.

    ehdjax simulate EXPERIMENT.toml --young-modulus-Pa 1.08e6 \
        [--solid-viscosity-Pa-s 1.5e6] --out DIR [--no-plots] [--force] [--quiet]
    ehdjax sweep EXPERIMENT.toml --velocities-nm-per-s 50,100,200,400 \
        [--young-modulus-Pa 1.08e6] [--solid-viscosity-Pa-s ...] [--run N] \
        [--duration-s ...] --out DIR [--force] [--quiet]

``simulate`` solves every run of the experiment in one compiled program
(``ehdjax._batch``) and writes, for each run, ``DIR/<stem>.csv`` (t_s, r_um, h_nm at every
measured point, or on a default (t, r) grid for a run given only ``duration_s``),
``DIR/<stem>.force.csv`` (t_s, F_N, x0_nm, h_center_nm) and, unless ``--no-plots``,
``DIR/<stem>.png``; and ``DIR/summary.csv``, one row per run (run, name,
velocity_nm_per_s, initial_gap_nm, status, t_final_s, steps, peak_strain, final_force_N,
final_h_center_nm; ``peak_strain`` is the film's peak strain, see
``ehdjax.peak_strain``). The CSV files are the same with and without plots.

``sweep`` runs one run's apparatus (its h00 and motor stop; the first run unless
``--run``) at each velocity, compiled once (``ehdjax._sweep.sweep``), and writes
``DIR/sweep.csv`` (velocity_nm_per_s, dimple_time_s, h_inf_nm, final_force_N, status,
t_final_s, steps; ``nan`` where there is no dimple or no long-time gap) and
``DIR/sweep.png`` (central gap against time at every velocity; h_inf and the dimple time
against velocity).

Both write into a temporary folder beside DIR, renamed into place once every file is
written (``ehdjax._output``): an interrupted command leaves the previous DIR or none,
never part of one. An existing non-empty DIR is refused (exit 2) unless ``--force``.
Progress goes to stderr (``--quiet`` silences it), warnings as one line each
(``ehdjax: warning: ...``), and stdout carries only the result summary.

Exit codes: 0 every run (velocity) finished, 1 one stopped early (its files say up to
where), 2 bad input (nothing written).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path


from ._args import UsageError as UsageError
from ._args import positive_list
from ._args import positive_number as positive_number

_velocity_list = positive_list("velocities", "nm/s", "50,100,200")


def _run_index(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a run number (1, 2, ...), got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"run numbers start at 1, got {text!r}")
    return value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ehdjax", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="run the forward model on an experiment file")
    sim.add_argument("experiment", type=Path, help="experiment TOML file")
    sim.add_argument("--young-modulus-Pa", type=positive_number, required=True, dest="E")
    sim.add_argument("--solid-viscosity-Pa-s", type=positive_number, default=None, dest="eta_s",
                     help="Kelvin-Voigt solid viscosity (omit for an elastic film)")
    sim.add_argument("--out", type=Path, required=True, help="output folder")
    sim.add_argument("--grid-n", type=int, default=241, help="radial nodes (default 241)")
    sim.add_argument("--force", action="store_true",
                     help="replace an existing output folder (only once the new one is "
                          "complete)")
    sim.add_argument("--no-plots", action="store_true", dest="no_plots",
                     help="write the CSV files only (the same files, without the PNGs)")
    sim.add_argument("--quiet", action="store_true", help="no progress on stderr")

    swp = sub.add_parser("sweep", help="run one run's apparatus at several velocities")
    swp.add_argument("experiment", type=Path, help="experiment TOML file")
    swp.add_argument("--velocities-nm-per-s", type=_velocity_list, required=True,
                     dest="velocities", metavar="V1,V2,...",
                     help="comma-separated motor velocities in nm/s, e.g. 50,100,200,400")
    swp.add_argument("--young-modulus-Pa", type=positive_number, default=1.08e6, dest="E",
                     help="film Young's modulus (default 1.08e6, the paper's)")
    swp.add_argument("--solid-viscosity-Pa-s", type=positive_number, default=None, dest="eta_s",
                     help="Kelvin-Voigt solid viscosity (omit for an elastic film)")
    swp.add_argument("--run", type=_run_index, default=1, dest="run",
                     help="the run whose initial gap and motor stop are used (default 1)")
    swp.add_argument("--duration-s", type=positive_number, default=None, dest="duration",
                     help="simulated time (default: the run's duration)")
    swp.add_argument("--out", type=Path, required=True, help="output folder")
    swp.add_argument("--grid-n", type=int, default=241, help="radial nodes (default 241)")
    swp.add_argument("--save-count", type=int, default=121,
                     help="save times from 0 to the duration (default 121; each is a "
                          "solver step end)")
    swp.add_argument("--mode", choices=("auto", "vmap", "map"), default="auto",
                     help="how the lanes run (default auto: map on CPU, vmap on GPU)")
    swp.add_argument("--force", action="store_true",
                     help="replace an existing output folder (only once the new one is "
                          "complete)")
    swp.add_argument("--quiet", action="store_true", help="no progress on stderr")

    from . import _response_cli  # numpy and argparse only

    _response_cli.add_parser(sub)
    return parser


def _join_negative_values(argv):
    """``--velocities-nm-per-s -5,10``: argparse reads -5,10 as an option; keep it a value,
    so that the user gets the velocity list's own message."""
    argv = list(sys.argv[1:] if argv is None else argv)
    out, i = [], 0
    while i < len(argv):
        if (argv[i] == "--velocities-nm-per-s" and i + 1 < len(argv)
                and re.match(r"-[0-9.]", argv[i + 1])):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
            continue
        out.append(argv[i])
        i += 1
    return out


def main(argv=None) -> int:
    args = _parser().parse_args(_join_negative_values(argv))
    # Before anything imports JAX or equinox: threads, EQX_ON_ERROR, one-line warnings.
    from ._config import configure_for_cli, use_every_cpu_core

    if args.command == "sweep":
        use_every_cpu_core()  # lanes sharded one core each
    configure_for_cli("ehdjax")
    from ._output import OutputExistsError

    if args.command == "response":  # reports its own errors (one line, exit 2)
        from . import _response_cli

        return _response_cli.run(args)
    try:
        if args.command == "simulate":
            return _simulate_command(args)
        if args.command == "sweep":
            return _sweep_command(args)
    except (UsageError, OutputExistsError) as err:
        print(f"ehdjax: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: the output folder is written whole or not at all
        print(f"ehdjax: interrupted; {args.out} left as it was", file=sys.stderr)
        return 130
    return 2


def _log(args, text: str) -> None:
    """Progress: stderr, silenced by --quiet (stdout carries only the result summary)."""
    if not args.quiet:
        print(text, file=sys.stderr, flush=True)


def _simulate_command(args) -> int:
    import time

    import numpy as np

    from ._batch import FilmSpec, run_parameters, simulate_runs
    from ._config import cache_dir
    from ._experiment import ExperimentError, load_experiment
    from ._layout import experiment_grid, run_sampling
    from ._output import atomic_output, check_output_folder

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

    film = FilmSpec(layer=experiment.thickness_m is not None,
                    kelvin_voigt=args.eta_s is not None)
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
        rows.append(run_parameters(
            experiment.viscosity_Pa_s, experiment.radius_m, experiment.stiffness_N_per_m,
            run.segments, run.initial_gap_m, args.E, experiment.poisson_ratio,
            experiment.thickness_m, args.eta_s))
        samplings.append(sampling)

    _log(args, f"simulate: {len(rows)} run(s) of {args.experiment} in one program, grid "
               f"n = {grid.n}")
    solve_start = time.perf_counter()
    sols = simulate_runs(film, rows, [s.times for s in samplings], grid, cache=cache_dir())
    _log(args, f"solved {len(sols)} run(s) in {time.perf_counter() - solve_start:.2f} s "
               "(compile or cache load included)")

    from ._validity import warn_if_strained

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


SWEEP_FILES = ("sweep.csv", "sweep.png")


def _sweep_command(args) -> int:
    import time

    import numpy as np

    from ._experiment import ExperimentError, load_experiment
    from ._output import atomic_output, check_output_folder
    from ._runs import scene_for, solid_for
    from ._scene import SceneError
    from ._sweep import sweep, sweep_grid

    if args.grid_n < 8:
        raise UsageError(f"--grid-n must be at least 8, got {args.grid_n}")
    if args.save_count < 3:
        raise UsageError(f"--save-count must be at least 3, got {args.save_count}")
    try:
        experiment = load_experiment(args.experiment)
        if args.run > len(experiment.runs):
            raise UsageError(f"--run {args.run}: {args.experiment} has "
                             f"{len(experiment.runs)} run(s)")
        run = experiment.runs[args.run - 1]
        if run.has_response:
            raise UsageError(f"--run {args.run}: run {run.name} is a measured response "
                             "G*(f, D) with no drive to sweep; use ehdjax response")
        solid = solid_for(experiment, args.E, args.eta_s)
        scene = scene_for(experiment, run, solid)
        duration = run.t_end_s if args.duration is None else args.duration
        velocities = np.asarray(args.velocities) * 1e-9
        ts = np.linspace(0.0, duration, args.save_count)
        import equinox as eqx

        fastest = eqx.tree_at(lambda s: s.drive.velocity, scene, float(velocities.max()))
        grid = sweep_grid(fastest, duration, n=args.grid_n)
    except (ExperimentError, SceneError, ValueError) as err:
        raise UsageError(str(err)) from None
    check_output_folder(args.out, args.force)  # before any work

    import jax

    n_dev = min(len(jax.devices()), len(velocities)) if args.mode != "vmap" else 1
    _log(args, f"sweep: run {run.index} ({run.name}) of {args.experiment}, h00 = "
               f"{run.initial_gap_m * 1e9:.6g} nm, {len(velocities)} velocities in "
               f"{n_dev} batch(es), 0-{duration:g} s, grid n = {grid.n} "
               f"(core {grid.r_core:g})")
    start = time.perf_counter()
    try:
        result = sweep(scene, ts, velocities, "velocity", grid=grid, mode=args.mode)
    except SceneError as err:
        raise UsageError(str(err)) from None
    _log(args, f"sweep ({result.mode}, {result.n_devices} device(s)): "
               f"{time.perf_counter() - start:.2f} s including compile")
    for v, steps, message in zip(args.velocities, result.steps, result.messages):
        _log(args, f"  V = {v:g} nm/s: {message}; {int(steps)} steps")

    with atomic_output(args.out, args.force) as tmp:
        result.write_csv(tmp / "sweep.csv")
        _plot_sweep(tmp / "sweep.png", run, result)
    for v, td, h_inf, message in zip(args.velocities, result.dimple_time, result.h_inf,
                                     result.messages):
        dimple = f"dimple at {td:.4g} s" if td == td else "no dimple"  # NaN: none
        long_gap = f"h_inf {h_inf * 1e9:.4g} nm" if h_inf == h_inf else "no h_inf"
        print(f"V = {v:g} nm/s: {message}; {dimple}, {long_gap}")
    print(f"wrote {len(SWEEP_FILES)} files to {args.out}")
    return 0 if bool(np.all(result.finished)) else 1


def _plot_sweep(path: Path, run, result) -> None:
    import matplotlib
    import matplotlib.ticker
    import numpy as np

    sol = result.solution
    ts = np.asarray(sol.ts)[0]
    h0 = np.asarray(sol.h)[:, :, 0] * 1e9
    valid = np.asarray(sol.valid)
    v_nm = result.values * 1e9
    fig = _figure(15, 4.4)
    ax1, ax2, ax3 = fig.subplots(1, 3)
    cmap = matplotlib.colormaps["viridis"]
    for i, v in enumerate(v_nm):
        color = cmap(i / max(1, len(v_nm) - 1))
        style = "-" if result.status[i] == 0 else "--"
        ax1.plot(ts[valid[i]], h0[i, valid[i]], style, color=color,
                 label=f"{v:g} nm/s" + ("" if result.status[i] == 0 else " (stopped)"))
        td = result.dimple_time[i]
        if np.isfinite(td):
            ax1.plot(td, np.interp(td, ts[valid[i]], h0[i, valid[i]]), "o", color=color, ms=4)
    ax1.set_xlabel("t (s)")
    ax1.set_ylabel("central gap h(0, t) (nm)")
    ax1.set_title(f"{run.name}: central gap (dots: dimple forms)")
    ax1.legend(fontsize=7)

    def against_v(ax, y, ylabel, title):
        ok = np.isfinite(y)
        ax.plot(v_nm[ok], y[ok], "o-")
        missing = v_nm[~ok]
        if missing.size:
            ax.text(0.02, 0.02, "none at " + ", ".join(f"{v:g}" for v in missing) + " nm/s",
                    transform=ax.transAxes, fontsize=7)
        ax.set_xscale("log")
        ax.set_xlim(v_nm.min() / 1.25, v_nm.max() * 1.25)
        ax.xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("V (nm/s)")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)

    against_v(ax2, result.h_inf * 1e9, "h_inf (nm)", "long-time gap (|dh0/dt| < 1% V)")
    against_v(ax3, result.dimple_time, "dimple time (s)", "dimple formation time")
    fig.subplots_adjust(left=0.05, right=0.985, bottom=0.12, top=0.91, wspace=0.25)
    fig.savefig(path, dpi=110)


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


def _figure(width: float, height: float):
    """A matplotlib Figure without pyplot (no GUI backend, no global figure registry):
    cheaper to import and draw; ``savefig`` renders PNGs through Agg."""
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height))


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


if __name__ == "__main__":
    sys.exit(main())
