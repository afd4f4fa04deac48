"""``ehdjax simulate``: the forward model on an experiment file, for users without Python.

    ehdjax simulate EXPERIMENT.toml --young-modulus-Pa 1.08e6 \
        [--solid-viscosity-Pa-s 1.5e6] --out DIR [--force]

For each run it writes ``DIR/<stem>.csv`` (t_s, r_um, h_nm at every measured point, or on
a default (t, r) grid for a run given only ``duration_s``), ``DIR/<stem>.force.csv``
(t_s, F_N, x0_nm, h_center_nm) and ``DIR/<stem>.png``. Exit codes: 0 every run finished,
1 a run stopped early (its files say up to where), 2 bad input (nothing written).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


class UsageError(Exception):
    """A user mistake on the command line: printed as one line, exit code 2."""


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value > 0 and value < float("inf")):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text!r}")
    return value


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="ehdjax", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="run the forward model on an experiment file")
    sim.add_argument("experiment", type=Path, help="experiment TOML file")
    sim.add_argument("--young-modulus-Pa", type=_positive, required=True, dest="E")
    sim.add_argument("--solid-viscosity-Pa-s", type=_positive, default=None, dest="eta_s",
                     help="Kelvin-Voigt solid viscosity (omit for an elastic film)")
    sim.add_argument("--out", type=Path, required=True, help="output folder")
    sim.add_argument("--grid-n", type=int, default=241, help="radial nodes (default 241)")
    sim.add_argument("--force", action="store_true", help="overwrite existing output files")
    sim.add_argument("--quiet", action="store_true", help="no progress on stderr")
    return parser


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from ._config import configure_for_cli

    configure_for_cli()
    try:
        if args.command == "simulate":
            return _simulate_command(args)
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
