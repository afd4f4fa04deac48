"""A fitted map's files: map.csv (one row per curve), map.json (the settings, the map's
identity, counts and timing), heat maps of E and eta_s (invalid curves blank) and a
histogram of E."""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np

from .._output.record import MAP_COLUMNS


def write_outputs(result, force_map, plots: bool = True) -> None:
    """Write map.csv and map.json (each replaced atomically) and, with ``plots``,
    map_E.png, map_eta_s.png and histogram_E.png into ``result.out``."""
    out = result.out
    _atomic_text(out / "map.csv", _csv_text(result.rows))
    _atomic_text(out / "map.json", json.dumps(result.info, indent=2, allow_nan=False) + "\n")
    if plots:
        write_plots(result, force_map)


def _csv_text(rows) -> str:
    import io

    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(MAP_COLUMNS)
    for row in rows:
        writer.writerow([_cell(row.get(name)) for name in MAP_COLUMNS])
    return buffer.getvalue()


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.10g}" if math.isfinite(value) else ""
    return str(value)


def _atomic_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(text)
    os.replace(tmp, path)


def _grid(result, force_map, name: str) -> np.ndarray:
    """(ny, nx) values of column ``name`` at each curve's grid position; NaN where the
    curve is invalid or absent."""
    nx, ny = force_map.shape
    image = np.full((ny, nx), np.nan)
    for row in result.rows:
        value = row.get(name)
        if row["valid"] and value is not None and math.isfinite(value):
            image[row["iy"], row["ix"]] = value
    return image


def write_plots(result, force_map) -> None:
    from ehdjax.internal import figure

    out = result.out
    pitch = _pitch_um(force_map)
    for name, label, file in (("E_Pa", "E (Pa)", "map_E.png"),
                              ("eta_s_Pa_s", "eta_s (Pa s)", "map_eta_s.png")):
        image = _grid(result, force_map, name)
        fig = figure(5.6, 4.6)
        ax = fig.add_subplot(1, 1, 1)
        masked = np.ma.masked_invalid(image)
        extent = None
        if pitch is not None:
            nx, ny = force_map.shape
            extent = (-0.5 * pitch, (nx - 0.5) * pitch, -0.5 * pitch, (ny - 0.5) * pitch)
        shown = ax.imshow(masked, origin="lower", cmap="viridis", interpolation="nearest",
                          extent=extent)
        ax.set_xlabel("x (um)" if pitch is not None else "ix")
        ax.set_ylabel("y (um)" if pitch is not None else "iy")
        n_bad = int(sum(not r["valid"] for r in result.rows))
        ax.set_title(f"{label}: {len(result.rows) - n_bad} valid, {n_bad} invalid (blank)")
        bar = fig.colorbar(shown, ax=ax)
        bar.set_label(label)
        fig.tight_layout()
        fig.savefig(out / file, dpi=120)
    values = result.column("E_Pa")[np.asarray([bool(r["valid"]) for r in result.rows])]
    values = values[np.isfinite(values) & (values > 0)]
    fig = figure(5.6, 3.8)
    ax = fig.add_subplot(1, 1, 1)
    if values.size:
        bins = np.logspace(np.log10(values.min()) - 0.05, np.log10(values.max()) + 0.05, 30)
        ax.hist(values, bins=bins, color="tab:blue")
        ax.set_xscale("log")
    ax.set_xlabel("E (Pa)")
    ax.set_ylabel("curves")
    ax.set_title(f"E of the {values.size} valid curves")
    fig.tight_layout()
    fig.savefig(out / "histogram_E.png", dpi=120)


def _pitch_um(force_map) -> float | None:
    """The grid's pitch (um) from the stage positions, or None without them."""
    x = force_map.x_m
    if not np.all(np.isfinite(x)) or force_map.shape[0] < 2:
        return None
    steps = np.diff(np.unique(np.round(x * 1e6, 6)))
    return float(np.median(steps)) if steps.size else None
