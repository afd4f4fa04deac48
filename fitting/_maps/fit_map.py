"""Fit every curve of a force map: ``fit_map``.

Each curve is fitted as ``fit`` fits one (the same model choice, baseline, contact-point
handling and numerical check), as a lane of ``fitting._maps.lanes.Lanes``: a worker fits a
chunk of curves at once, their evaluations gathered into one compiled call, every batch
padded to the map's shapes so that a map compiles its programs once per worker. Chunks go
to local worker processes (default) or to a Dask cluster (``scheduler``); the finished
curves are appended to ``curves.jsonl`` in the output folder as they come back, so a map
that was stopped continues where it stopped (``resume``) and fits no curve twice.

A curve's result depends on its own data only (not on its chunk, its worker or the order),
so a resumed map, a Dask map and a local one are the same map.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

from .._output.record import MAP_COLUMNS, curve_columns, fit_record, json_safe
from .._procedure.settings import FitSettings

# A lane call fits this many curves at once (each chunk a call's worth).
DEFAULT_WIDTH = 8


class MapError(ValueError):
    """A map fit that cannot start as asked (the message names the folder or file)."""


@dataclasses.dataclass
class MapResult:
    """A fitted map: ``rows`` one dict per curve (``MAP_COLUMNS``), by index; ``out`` the
    folder holding map.csv, map.json, curves.jsonl and the plots; ``fitted`` the curves
    fitted by this call (the others were finished before: resumed)."""

    rows: list
    out: Path
    fitted: int
    wall_time_s: float
    info: dict

    def column(self, name: str) -> np.ndarray:
        return np.asarray([np.nan if r[name] is None else r[name] for r in self.rows],
                          dtype=float)


# A map's curves as fitted by default: the single curve's defaults, less eta_s's profile
# bound (a fifth of a curve's time; the map reports eta_s and its standard error).
MAP_SETTINGS = FitSettings(viscosity_bound=False)


def fit_map(path, out, settings: FitSettings = MAP_SETTINGS, *, workers: int | None = None,
            scheduler=None, width: int = DEFAULT_WIDTH, cache=None,
            progress: Callable[[str], None] | None = None, plots: bool = True,
            curves=None, stop_after: int | None = None) -> MapResult:
    """Fit every curve of the force map ``path`` (an experiment file whose one run names
    a map file or folder: ``ehdjax.internal.load_map``) into the folder ``out``.

    ``workers``: local processes (None: one per core; 1: in this process);
    ``scheduler``: a Dask scheduler address (or a ``distributed.Client``) to fit on
    instead; ``width``: curves fitted together per lane call; ``cache``: the folder of
    compiled programs (``ehdjax.internal.cache_dir()``); ``progress``: receives a line per
    finished chunk (done, rate, time left); ``plots``: draw the heat maps and histogram;
    ``curves``: the indices to fit (None: all; a few first, to try the settings);
    ``stop_after``: stop once that many of them are finished (what a killed map leaves;
    for tests). The default ``settings`` are ``MAP_SETTINGS``.

    ``out`` may hold an earlier fit of the same map with the same settings: its finished
    curves are kept and the others fitted. Raises ``MapError`` when ``out`` holds
    anything else, ``ExperimentError`` for a bad experiment or map file.
    """
    from ehdjax.internal import load_map

    started = time.perf_counter()
    say = progress or (lambda text: None)
    force_map = load_map(path)
    out = Path(out)
    wanted = _selected(curves, len(force_map))
    identity = _identity(force_map, settings, width)
    done = _resume(out, identity)
    store = out / "curves.jsonl"
    todo = [k for k in wanted if k not in done]
    shapes = _shapes(force_map)
    say(f"map {path}: {len(force_map)} curves ({force_map.shape[0]} x {force_map.shape[1]}), "
        f"{len(wanted) - len(todo)} of the {len(wanted)} asked for finished before, "
        f"{len(todo)} to fit")
    if stop_after is not None:
        todo = todo[:max(0, stop_after - (len(wanted) - len(todo)))]
    chunks = [todo[i:i + width] for i in range(0, len(todo), width)]
    fitted = 0
    clock = _Clock(len(wanted), len(wanted) - len(todo), say)
    with open(store, "a") as fh:
        for rows in _chunks_fitted(force_map, chunks, settings, shapes, width, cache,
                                   workers, scheduler):
            for row in rows:
                fh.write(json.dumps(row, allow_nan=False) + "\n")
                done[row["index"]] = row
            fh.flush()
            os.fsync(fh.fileno())
            fitted += len(rows)
            clock.tick(len(rows))
    rows = [done[k] for k in sorted(done)]
    complete = all(k in done for k in wanted)
    info = dict(identity, experiment=str(force_map.path), curves=len(force_map),
                finished=len(rows),
                valid=int(sum(bool(r["valid"]) for r in rows)), fitted_now=fitted,
                workers=_describe_workers(workers, scheduler),
                wall_time_s=time.perf_counter() - started)
    if fitted and complete:
        info["curves_per_minute"] = 60.0 * fitted / max(info["wall_time_s"], 1e-9)
    result = MapResult(rows, out, fitted, info["wall_time_s"], info)
    if complete:
        from .output import write_outputs

        write_outputs(result, force_map, plots)
    return result


def _selected(curves, count: int) -> list:
    """The curve indices asked for, checked (None: all)."""
    if curves is None:
        return list(range(count))
    picked = sorted({int(k) for k in curves})
    bad = [k for k in picked if not 0 <= k < count]
    if bad:
        raise MapError(f"curves {bad} are not in the map (indices 0..{count - 1})")
    return picked


def _identity(force_map, settings: FitSettings, width: int) -> dict:
    """What makes two map fits the same: the experiment file's text, the map's files
    (names, sizes, digests of their first and last MiB), the settings and the lane
    width; not where they lie (a moved folder still continues)."""
    files = []
    for f in force_map.files:
        h = hashlib.sha256()
        size = f.stat().st_size
        with open(f, "rb") as fh:
            h.update(fh.read(1 << 20))
            if size > 2 << 20:
                fh.seek(-(1 << 20), 2)
                h.update(fh.read())
        files.append({"file": f.name, "bytes": size, "digest": h.hexdigest()[:16]})
    return {"format": "ehdjax-map-1",
            "experiment_digest": hashlib.sha256(force_map.path.read_bytes()).hexdigest()[:16],
            "files": files, "settings": dataclasses.asdict(settings), "width": int(width)}


def _resume(out: Path, identity: dict) -> dict:
    """The finished curves in ``out`` ({index: row}); ``out`` made (with its
    ``map.json`` stub) if new. Raises ``MapError`` if it holds something else."""
    stub = out / "map.json"
    if out.exists() and not out.is_dir():
        raise MapError(f"--out {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        if not stub.is_file():
            raise MapError(f"{out} already holds other files (no map.json): choose another "
                           "--out, or empty it")
        try:
            before = json.loads(stub.read_text())
        except (OSError, ValueError) as err:
            raise MapError(f"{stub}: cannot be read ({err}); choose another --out") from None
        mine = {k: before.get(k) for k in identity}
        if json.loads(json.dumps(mine)) != json.loads(json.dumps(identity)):
            changed = [k for k in identity if json.loads(json.dumps(identity[k])) != mine[k]]
            raise MapError(f"{out} holds a fit of another map or with other settings "
                           f"({', '.join(changed)} differ): choose another --out, or remove "
                           "it to start again")
        done = {}
        store = out / "curves.jsonl"
        if store.is_file():
            text = store.read_text()
            if text and not text.endswith("\n"):
                # the line a kill cut short: dropped (its curve is fitted again), so that
                # the next line starts on a line of its own
                keep = text[:text.rfind("\n") + 1]
                with open(store, "r+") as fh:
                    fh.truncate(len(keep.encode()))
                text = keep
            for line in text.splitlines():
                try:
                    row = json.loads(line)
                except ValueError:  # the line a kill cut short: that curve is fitted again
                    continue
                done[int(row["index"])] = row
        return done
    out.mkdir(parents=True, exist_ok=True)
    stub.write_text(json.dumps(identity, indent=2) + "\n")
    return {}


def _shapes(force_map) -> tuple:
    """The padded lengths every curve's batch shares (``Lanes.shapes``): save times and
    force points for the longest curve, no profile points, four schedule segments."""
    from ehdjax.internal import bucket_length

    longest = bucket_length(int(np.max(force_map.samples)))
    return (longest, 0, longest, 4)


def _describe_workers(workers, scheduler) -> str:
    if scheduler is not None:
        return f"dask scheduler {scheduler if isinstance(scheduler, str) else 'client'}"
    n = workers or os.cpu_count() or 1
    return "this process" if n == 1 else f"{n} local processes"


def _chunks_fitted(force_map, chunks, settings, shapes, width, cache, workers, scheduler):
    """Yield each chunk's rows as it finishes, on the chosen engine."""
    if not chunks:
        return
    if scheduler is not None:
        yield from _on_dask(force_map, chunks, settings, shapes, width, cache, scheduler)
        return
    n = min(workers or os.cpu_count() or 1, len(chunks))
    if n <= 1:
        for chunk in chunks:
            yield fit_curves(force_map, chunk, settings, shapes, width, cache)
        return
    import concurrent.futures
    import multiprocessing

    # spawn: a fresh interpreter per worker (JAX's threads do not survive a fork)
    pool = concurrent.futures.ProcessPoolExecutor(
        n, mp_context=multiprocessing.get_context("spawn"), initializer=_start_worker,
        initargs=(force_map,))
    try:
        futures = [pool.submit(_fit_in_worker, chunk, settings, shapes, width, cache)
                   for chunk in chunks]
        for future in concurrent.futures.as_completed(futures):
            yield future.result()
    except BaseException:
        # Ctrl-C or a failed chunk: the workers stop now, not after their chunks (the
        # finished curves are already on disk).
        workers_ = list(getattr(pool, "_processes", {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for process in workers_:
            process.terminate()
        raise
    pool.shutdown()


def _on_dask(force_map, chunks, settings, shapes, width, cache, scheduler):
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise MapError("--scheduler needs dask.distributed: pip install -e '.[cluster]'"
                       ) from None
    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    try:
        shared = client.scatter(force_map, broadcast=True)
        futures = [client.submit(fit_curves, shared, chunk, settings, shapes, width, cache,
                                 pure=False) for chunk in chunks]
        for future in as_completed(futures):
            yield future.result()
    finally:
        if client is not scheduler:
            client.close()


_WORKER_MAP = None


def _start_worker(force_map) -> None:
    global _WORKER_MAP
    _WORKER_MAP = force_map


def _fit_in_worker(chunk, settings, shapes, width, cache):
    return fit_curves(_WORKER_MAP, chunk, settings, shapes, width, cache)


def fit_curves(force_map, indices, settings: FitSettings, shapes=(0, 0, 0, 0),
               width: int = DEFAULT_WIDTH, cache=None) -> list:
    """Fit the curves ``indices`` of ``force_map`` together (``Lanes`` of ``width``): one
    row (``MAP_COLUMNS``) per curve. What a worker runs; sets the process up for JAX
    (float64, one thread, callback-free checks) if nothing has yet."""
    _configure()
    from .._procedure.fit import fit
    from .lanes import Lanes
    from .screen import no_film_reason

    lanes = Lanes(width, shapes)

    def job(k):
        def run():
            experiment = force_map.experiment(k)
            reason = no_film_reason(experiment.runs[0], experiment.stiffness_N_per_m)
            if reason is not None:
                raise _NoFilm(reason)
            return fit(experiment, settings, cache=cache, lanes=lanes)
        return run

    outcomes = lanes.run([job(k) for k in indices])
    return [_row(force_map, k, outcome) for k, outcome in zip(indices, outcomes)]


class _NoFilm(Exception):
    """A curve with nothing to fit (``screen.no_film_reason``): the message says why."""


def _configure() -> None:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("PJRT_NPROC", "1")
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    import warnings

    import jax

    jax.config.update("jax_enable_x64", True)
    from ehdjax import ValidityWarning

    warnings.filterwarnings("ignore", category=ValidityWarning)


def _row(force_map, k: int, outcome) -> dict:
    """One curve's row of map.csv (``MAP_COLUMNS``) from its fit record (or the error that
    stopped it)."""
    row = {name: None for name in MAP_COLUMNS}
    row.update(index=k, ix=force_map.ix[k], iy=force_map.iy[k], x_um=force_map.x_m[k] * 1e6,
               y_um=force_map.y_m[k] * 1e6, valid=False)
    if isinstance(outcome, _NoFilm):
        row["reason"] = _one_line(str(outcome))
    elif isinstance(outcome, BaseException):
        row["reason"] = _one_line(f"not fitted: {outcome}")
    else:
        row.update(curve_columns(fit_record(outcome, None)))
        reason = _invalid_reason(outcome)
        row["valid"], row["reason"] = reason is None, reason or ""
    return json_safe(row)


def _invalid_reason(result) -> str | None:
    """Why a curve's fit is no result (None: it is one): not converged, a misfit, E
    not identifiable, or E without a finite error bar."""
    if not result.converged:
        return _one_line(f"not converged: {result.reason}")
    misfits = [w for w in result.warnings if w.startswith("MISFIT")]
    if result.misfit or misfits:
        return _one_line(misfits[0] if misfits else "MISFIT: the residuals exceed the noise")
    ident = result.identifiability.get("E", {})
    if ident.get("identifiable") is False:
        return _one_line(f"E not identifiable: 95 % lower bound "
                         f"{ident.get('lower_bound_95_Pa', float('nan')):.3g} Pa")
    if not (math.isfinite(result.young_modulus_stderr_Pa)
            and result.young_modulus_stderr_Pa > 0):
        return "E has no finite standard error"
    return None


def _one_line(text: str, limit: int = 300) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[:limit - 3] + "..."


class _Clock:
    """Progress: curves done of all, the rate since the start, the time left."""

    def __init__(self, total: int, done: int, say):
        self.total, self.done, self.say = total, done, say
        self.start, self.fitted = time.perf_counter(), 0

    def tick(self, n: int) -> None:
        self.done += n
        self.fitted += n
        elapsed = time.perf_counter() - self.start
        rate = self.fitted / elapsed if elapsed > 0 else 0.0
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        self.say(f"[{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total} curves, "
                 f"{60 * rate:.1f} per minute, {_duration(left)} left")


def _duration(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    if seconds < 60:
        return f"{seconds} s"
    if seconds < 3600:
        return f"{seconds // 60} min {seconds % 60:02d} s"
    return f"{seconds // 3600} h {seconds % 3600 // 60:02d} min"


if __name__ == "__main__":  # pragma: no cover
    sys.exit("use fit-map")
