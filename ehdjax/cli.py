"""``ehdjax simulate`` and ``ehdjax sweep``: the forward model on an experiment file.

    ehdjax simulate EXPERIMENT.toml --young-modulus-Pa 1.08e6 \
        [--solid-viscosity-Pa-s 1.5e6] --out DIR [--force]
    ehdjax sweep EXPERIMENT.toml --velocities-nm-per-s 50,100,200,400 \
        [--young-modulus-Pa 1.08e6] [--solid-viscosity-Pa-s ...] [--run N] \
        [--duration-s ...] --out DIR [--force]

For each run it writes ``DIR/<stem>.csv`` (t_s, r_um, h_nm at every measured point, or on
a default (t, r) grid for a run given only ``duration_s``), ``DIR/<stem>.force.csv``
(t_s, F_N, x0_nm, h_center_nm) and ``DIR/<stem>.png``.

``sweep`` runs one run's apparatus (its h00 and motor stop; the first run unless
``--run``) at each velocity, compiled once (``ehdjax._sweep.sweep``), and writes
``DIR/sweep.csv`` (velocity_nm_per_s, dimple_time_s, h_inf_nm, final_force_N, status,
t_final_s, steps; ``nan`` where there is no dimple or no long-time gap) and
``DIR/sweep.png`` (central gap against time at every velocity; h_inf and the dimple time
against velocity).

Exit codes: 0 every run (velocity) finished, 1 one stopped early (its files say up to
where), 2 bad input (nothing written).
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path


class UsageError(Exception):
    """A user mistake on the command line: printed as one line, exit code 2."""


def positive_number(text: str) -> float:
    """argparse type: a positive finite float, with a one-line message otherwise."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
    return value


def _velocity_list(text: str) -> list[float]:
    """``50,100,200`` -> velocities in nm/s: positive, finite, distinct."""
    items = [item.strip() for item in text.split(",")]
    if not text.strip() or any(not item for item in items):
        raise argparse.ArgumentTypeError(
            f"expected comma-separated velocities in nm/s such as 50,100,200, got {text!r}")
    values = []
    for item in items:
        try:
            value = float(item)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{item!r} is not a number (expected velocities in nm/s such as "
                "50,100,200)") from None
        if not (value > 0 and value < float("inf")):
            raise argparse.ArgumentTypeError(
                f"velocities must be positive finite numbers (nm/s), got {item!r}")
        if value in values:
            raise argparse.ArgumentTypeError(f"velocity {item} nm/s is listed twice")
        values.append(value)
    return values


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
    sim.add_argument("--force", action="store_true", help="overwrite existing output files")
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
    swp.add_argument("--force", action="store_true", help="overwrite existing output files")
    swp.add_argument("--quiet", action="store_true", help="no progress on stderr")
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
    from ._config import configure_for_cli, use_every_cpu_core

    if args.command == "sweep":
        use_every_cpu_core()  # lanes sharded one core each
    configure_for_cli()
    try:
        if args.command == "simulate":
            return _simulate_command(args)
        if args.command == "sweep":
            return _sweep_command(args)
    except UsageError as err:
        print(f"ehdjax: error: {err}", file=sys.stderr)
        return 2
    return 2


def _log(args, text: str) -> None:
    if not args.quiet:
        print(text, file=sys.stderr, flush=True)


def check_output_files(out: Path, names, force: bool) -> None:
    """Refuse to overwrite a user's results unless asked (before any work is done)."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out} exists and is not a folder")
    clash = [n for n in names if (out / n).exists()]
    if clash and not force:
        raise UsageError(
            f"{out} already holds {', '.join(clash)}; pass --force to overwrite, "
            "or choose another --out"
        )


def _simulate_command(args) -> int:
    import time

    import numpy as np

    from ._experiment import ExperimentError, load_experiment
    from ._integrate import simulate
    from ._runs import grid_for, sampling_for, scene_for, solid_for
    from ._scene import SceneError

    try:
        experiment = load_experiment(args.experiment)
        solid = solid_for(experiment, args.E, args.eta_s)
        grid = grid_for(experiment, n=args.grid_n)
    except (ExperimentError, SceneError, ValueError) as err:
        raise UsageError(str(err)) from None
    names = []
    for run in experiment.runs:
        names += [f"{run.name}.csv", f"{run.name}.force.csv", f"{run.name}.png"]
    check_output_files(args.out, names, args.force)

    results = []
    for run in experiment.runs:
        scene = scene_for(experiment, run, solid)
        length = float(np.sqrt(2 * experiment.radius_m * run.initial_gap_m))
        sampling = sampling_for(run, length)
        if sampling.r_m.size and np.max(sampling.r_m) > grid.r[-1] * length:
            raise UsageError(f"{run.profiles_path}: radii beyond the domain")
        start = time.perf_counter()
        sol = simulate(scene, sampling.times, grid)
        sol.h.block_until_ready()
        _log(args, f"run {run.index} ({run.name}): {sol.message}; {int(sol.num_steps)} steps, "
                   f"{time.perf_counter() - start:.2f} s")
        results.append((run, sampling, sol))

    args.out.mkdir(parents=True, exist_ok=True)
    status = 0
    for run, sampling, sol in results:
        _write_run(args.out, experiment, run, sampling, sol)
        if not sol.finished:
            status = 1
    _log(args, f"wrote {len(names)} files to {args.out}")
    return status


SWEEP_FILES = ("sweep.csv", "sweep.png")


def _sweep_command(args) -> int:
    import time
    import warnings

    import numpy as np

    from ._experiment import ExperimentError, load_experiment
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
    check_output_files(args.out, SWEEP_FILES, args.force)

    _log(args, f"sweep: run {run.index} ({run.name}) of {args.experiment}, h00 = "
               f"{run.initial_gap_m * 1e9:.6g} nm, {len(velocities)} velocities, "
               f"0-{duration:g} s, grid n = {grid.n} (core {grid.r_core:g})")
    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            result = sweep(scene, ts, velocities, "velocity", grid=grid, mode=args.mode)
        except SceneError as err:
            raise UsageError(str(err)) from None
    for text in dict.fromkeys(str(w.message) for w in caught):  # each once, in order
        print(f"ehdjax: warning: {text}", file=sys.stderr, flush=True)
    _log(args, f"sweep ({result.mode}, {result.n_devices} device(s)): "
               f"{time.perf_counter() - start:.2f} s including compile")
    for v, steps, message in zip(args.velocities, result.steps, result.messages):
        _log(args, f"  V = {v:g} nm/s: {message}; {int(steps)} steps")

    args.out.mkdir(parents=True, exist_ok=True)
    result.write_csv(args.out / "sweep.csv")
    _plot_sweep(args.out / "sweep.png", run, result)
    _log(args, f"wrote {len(SWEEP_FILES)} files to {args.out}")
    return 0 if bool(np.all(result.finished)) else 1


def _plot_sweep(path: Path, run, result) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker
    import numpy as np

    sol = result.solution
    ts = np.asarray(sol.ts)[0]
    h0 = np.asarray(sol.h)[:, :, 0] * 1e9
    valid = np.asarray(sol.valid)
    v_nm = result.values * 1e9
    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(15, 4.4))
    cmap = plt.get_cmap("viridis")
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
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _write_run(out: Path, experiment, run, sampling, sol) -> None:
    import numpy as np

    from ._sampling import gap_at_points

    valid = np.asarray(sol.valid)
    keep = valid[sampling.time_index]
    h = np.asarray(gap_at_points(sol, experiment.radius_m, sampling.time_index, sampling.r_m))
    t_pts = sampling.times[sampling.time_index]
    rows = np.column_stack([t_pts[keep], sampling.r_m[keep] * 1e6, h[keep] * 1e9])
    _write_csv(out / f"{run.name}.csv", "t_s,r_um,h_nm", rows, sol)
    force_rows = np.column_stack([
        sampling.times[valid], np.asarray(sol.force)[valid], np.asarray(sol.x0)[valid] * 1e9,
        np.asarray(sol.h[:, 0])[valid] * 1e9,
    ])
    _write_csv(out / f"{run.name}.force.csv", "t_s,F_N,x0_nm,h_center_nm", force_rows, sol)
    _plot_run(out / f"{run.name}.png", experiment, run, sampling, sol)


def _write_csv(path: Path, header: str, rows, sol) -> None:
    import numpy as np

    comment = "" if sol.finished else f"# {sol.message}\n"
    tmp = path.with_suffix(path.suffix + ".part")
    with open(tmp, "w") as fh:
        fh.write(comment + header + "\n")
        np.savetxt(fh, rows, delimiter=",", fmt="%.10g")
    tmp.replace(path)


def _plot_run(path: Path, experiment, run, sampling, sol) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    valid = np.asarray(sol.valid)
    r_um = np.asarray(sol.r) * 1e6
    r_lim = (np.max(sampling.r_m) * 1e6 * 1.1) if sampling.r_m.size else r_um[-1]
    inside = r_um <= r_lim
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    picks = np.unique(np.linspace(0, int(valid.sum()) - 1, 7).astype(int))
    cmap = plt.get_cmap("viridis")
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
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
