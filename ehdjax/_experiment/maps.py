"""A force map: one experiment file whose one ``[[run]]`` names a file of many AFM curves
(a JPK force map or QI series, an .h5 holding several) or a folder of curve files, each
curve fitted as a run of its own with the apparatus and the run's keys.

``load_map`` reads the experiment and lists the curves (their file, their place in it,
their grid position and stage coordinates, their length); ``ForceMap.experiment(k)``
gives curve k as an ``Experiment`` of one run, as ``load_experiment`` would read it with
``afm_index = k``, reading each file once per process. numpy only.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from .load import (Experiment, ExperimentError, _apparatus, _parse_afm_run, _read_toml,
                   _run_tables, _warn_unknown, _TABLE_KEYS)


@dataclasses.dataclass
class ForceMap:
    """The curves of a force map and the experiment they share (SI units).

    ``files`` and ``in_file`` (K,) give each curve's file and its index there; ``ix``,
    ``iy`` (K,) its grid position (from the file's "grid index x/y"; without them,
    ranks of the stage position, else its order along a line); ``x_m``, ``y_m`` (K,) its
    stage position (NaN where the file has none); ``samples`` (K,) its number of samples
    in ``afm_segment``. Picklable (a Dask worker gets one); open files are not kept.
    """

    path: Path
    apparatus: tuple  # (viscosity Pa s, radius m, stiffness N/m, Poisson ratio, thickness m)
    table: dict
    files: tuple
    in_file: np.ndarray
    ix: np.ndarray
    iy: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    samples: np.ndarray
    _file_index: np.ndarray = dataclasses.field(default=None, repr=False)  # (K,) into files
    _open: dict = dataclasses.field(default_factory=dict, repr=False, compare=False)

    def __len__(self) -> int:
        return int(self.in_file.size)

    @property
    def shape(self) -> tuple[int, int]:
        """(nx, ny): the grid's extent."""
        return int(np.max(self.ix)) + 1, int(np.max(self.iy)) + 1

    def experiment(self, k: int) -> Experiment:
        """Curve k as an experiment of one run (named ``<file stem>#<k>``); raises
        ``ExperimentError`` naming the curve when it cannot be read or used."""
        viscosity, radius, stiffness, poisson, thickness = self.apparatus
        curve = self._file(self.files[self.file_of(k)]).curve(int(self.in_file[k]))
        try:
            run = _parse_afm_run(self.table, 1, self.path, radius, viscosity, stiffness,
                                 curve=curve)
        except ExperimentError as err:
            raise ExperimentError(f"curve {k}: {err}") from None
        run = dataclasses.replace(run, name=f"{run.name}#{k}")
        return Experiment(path=self.path, viscosity_Pa_s=viscosity, radius_m=radius,
                          stiffness_N_per_m=stiffness, poisson_ratio=poisson,
                          thickness_m=thickness, runs=(run,))

    def file_of(self, k: int) -> int:
        return int(self._file_index[k])

    def __getstate__(self):
        state = dict(self.__dict__)
        state["_open"] = {}
        return state

    def _file(self, path: Path):
        from .afm import AfmError, read_afm_curves

        if path not in self._open:
            try:
                self._open[path] = read_afm_curves(path, self.segment,
                                                   where=f"{self.path}: [[run]] #1: afm")
            except AfmError as err:
                raise ExperimentError(str(err)) from None
        return self._open[path]

    @property
    def segment(self) -> str:
        return self.table.get("afm_segment", "approach")


# afmformats' suffixes of curve files, for a folder of them.
_CURVE_SUFFIXES = (".jpk-force", ".jpk-force-map", ".jpk-qi-data", ".jpk-qi-series",
                   ".h5", ".hdf5", ".tab", ".ibw")


def load_map(path) -> ForceMap:
    """Read a force map's experiment file and list its curves (``ForceMap``).

    The file has the apparatus tables and exactly one ``[[run]]`` with ``afm`` naming a
    curve file (of one or many curves) or a folder of them (every file afmformats reads,
    by name), and the run's other keys (``afm_segment``, ``afm_baseline``,
    ``fit_until_gap_nm``, ...) for every curve. Raises ``ExperimentError`` naming the
    file and key for a bad file, a folder without curves, a second run or ``afm_index``.
    """
    path = Path(path)
    doc = _read_toml(path)
    where = str(path)
    # absolute: a worker elsewhere (a Dask node) finds the files where this one does
    path = path.resolve()
    viscosity, radius, stiffness, poisson, thickness_um = _apparatus(doc, where)
    tables = _run_tables(doc, where)
    if len(tables) != 1:
        raise ExperimentError(f"{where}: a force map has one [[run]] (naming the map's "
                              f"file or folder in afm), got {len(tables)}")
    table = dict(tables[0])
    _warn_unknown(table, _TABLE_KEYS["run"], where, "[[run]] #1")
    if "afm" not in table:
        raise ExperimentError(f"{where}: [[run]] #1: a force map's run needs afm = "
                              "\"<map file or folder>\"")
    if "afm_index" in table:
        raise ExperimentError(f"{where}: [[run]] #1: afm_index picks one curve; a map fits "
                              "every curve (remove afm_index, or use fit-modulus for one)")
    target = Path(table["afm"]) if isinstance(table["afm"], str) else None
    if target is None:
        raise ExperimentError(f"{where}: [[run]] #1: afm must be a file or folder name, "
                              f"got {table['afm']!r}")
    if not target.is_absolute():
        target = path.parent / target
    if target.is_dir():
        files = tuple(sorted(p for p in target.iterdir()
                             if p.is_file() and p.name.endswith(_CURVE_SUFFIXES)))
        if not files:
            raise ExperimentError(f"{where}: [[run]] #1: afm: {target}: the folder holds no "
                                  f"curve file ({', '.join(_CURVE_SUFFIXES)})")
    elif target.is_file():
        files = (target,)
    else:
        raise ExperimentError(f"{where}: [[run]] #1: afm: {target}: no such file or folder")
    out = ForceMap(path, (viscosity, radius, stiffness, poisson,
                          None if thickness_um is None else thickness_um / 1e6),
                   table, files, np.zeros(0, dtype=np.int64), *(np.zeros(0),) * 5)
    from .afm import AfmError

    rows: list[tuple[int, int, dict[str, Any], int]] = []
    unknown = {"ix": None, "iy": None, "x_m": None, "y_m": None}
    for f, name in enumerate(files):
        opened = out._file(name)
        for i in range(len(opened)):
            # A curve that cannot be read is listed (0 samples) and fails alone, with its
            # reason, when it is fitted: one bad curve does not stop a map.
            try:
                samples = len(opened.curve(i))
            except AfmError:
                samples = 0
            try:
                position = opened.position(i)
            except AfmError:
                position = unknown
            rows.append((f, i, position, samples))
    out.in_file = np.asarray([i for _, i, _, _ in rows], dtype=np.int64)
    out._file_index = np.asarray([f for f, _, _, _ in rows], dtype=np.int64)
    out.samples = np.asarray([n for _, _, _, n in rows], dtype=np.int64)
    pos = [p for _, _, p, _ in rows]
    out.x_m = np.asarray([np.nan if p["x_m"] is None else p["x_m"] for p in pos])
    out.y_m = np.asarray([np.nan if p["y_m"] is None else p["y_m"] for p in pos])
    out.ix, out.iy = _grid_indices(pos, out.x_m, out.y_m)
    seen = {}
    for k, key in enumerate(zip(out.ix.tolist(), out.iy.tolist())):
        if key in seen:
            raise ExperimentError(f"{where}: [[run]] #1: afm: curves {seen[key]} and {k} "
                                  f"share the grid position (ix, iy) = {key}")
        seen[key] = k
    return out


def _grid_indices(pos, x, y) -> tuple[np.ndarray, np.ndarray]:
    """Each curve's (ix, iy): the file's grid indices, else the ranks of its stage
    position along each axis, else its order (a line)."""
    if all(p["ix"] is not None and p["iy"] is not None for p in pos):
        return (np.asarray([p["ix"] for p in pos], dtype=np.int64),
                np.asarray([p["iy"] for p in pos], dtype=np.int64))
    if np.all(np.isfinite(x)) and np.all(np.isfinite(y)):
        def rank(v):
            return np.searchsorted(np.unique(np.round(v, 12)), np.round(v, 12))

        return rank(x).astype(np.int64), rank(y).astype(np.int64)
    return np.arange(len(pos), dtype=np.int64), np.zeros(len(pos), dtype=np.int64)
