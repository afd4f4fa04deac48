"""Force maps: every curve of a map file fitted (``fit_map``, ``fit-map``), batched in
lanes, resumable, on local processes or a Dask cluster.

The map comes from ``tests/data/make_map_data.py`` (``test``): 3 x 3 curves solved on 501
and 1001 nodes at rtol 1e-9 and extrapolated (never the fit's grid), each with its own
baseline, the piezo's calibration error and seeded noise; a soft film (200 kPa) with a
stiff inclusion (2 MPa) at two curves, one curve of noise only and one in contact from
the start. Fitted E must lie within 3 standard errors of the truth (a 1-in-370 chance
per curve to fail by noise); the two curves without a film must come out invalid, each
with its reason.
"""

from __future__ import annotations

import csv
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import fitting
from fitting import FitSettings

pytest.importorskip("afmformats")

DATA = Path(__file__).parent / "data" / "map"
MAP = DATA / "experiment.toml"
TRUTH = json.loads((DATA / "truth.json").read_text())
# The engine's tests (resume, Dask, the command) fit a few curves with the elastic film
# and no numerical check: the same programs as the default fit's first stage, cheaper.
QUICK = FitSettings(model="elastic", numerical_check=False, viscosity_bound=False)
QUICK_CURVES = (0, 4, 8)  # film, inclusion, contact


# The default fit of one film curve, one inclusion curve and the two without a film (the
# benchmark, benchmarks/bench_map.py, fits all of a 16 x 16 map the same way).
FITTED_CURVES = (0, 4, 6, 8)


# fit_map's default settings on a 41-node first grid: the numerical check corrects it
# (and would refine it) as on 81 nodes, for a quarter less of this file's time.
FITTED = FitSettings(viscosity_bound=False, grid_n=41)


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    out = tmp_path_factory.mktemp("map") / "fit"
    return fitting.fit_map(MAP, out, FITTED, workers=1, width=4, curves=FITTED_CURVES)


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("quick") / "fit"
    return fitting.fit_map(MAP, out, QUICK, workers=1, width=3, curves=QUICK_CURVES)


def test_film_and_inclusion_within_their_error_bars(fitted):
    rows = {r["index"]: r for r in fitted.rows}
    assert sorted(rows) == list(FITTED_CURVES)
    for curve in TRUTH["curves"]:
        if curve["index"] not in rows:
            continue
        row = rows[curve["index"]]
        assert (row["ix"], row["iy"]) == (curve["ix"], curve["iy"])
        if curve["kind"] != "film":
            continue
        assert row["valid"], row
        assert abs(row["E_Pa"] - curve["E_Pa"]) < 3 * row["E_Pa_stderr"], row
        # the baseline each curve was given, projected out exactly (3 standard errors)
        assert abs(row["offset_N"] - curve["force_offset_N"]) < 3 * row["offset_N_stderr"]
    kinds = {c["index"]: (c["kind"], c["inclusion"]) for c in TRUTH["curves"]}
    assert kinds[0] == ("film", False) and kinds[4] == ("film", True)
    assert rows[0]["E_Pa"] < 0.5 * TRUTH["inclusion_E_Pa"] < rows[4]["E_Pa"]


def test_curves_without_a_film_are_invalid_with_a_reason(fitted):
    rows = {r["index"]: r for r in fitted.rows}
    for curve in TRUTH["curves"]:
        if curve["kind"] == "film" or curve["index"] not in rows:
            continue
        row = rows[curve["index"]]
        expected = {"noise": "noise only", "contact": "in contact from the start"}
        assert row["valid"] is False and row["reason"].startswith(expected[curve["kind"]]), row
        assert row["E_Pa"] is None  # not fitted: no number to mistake for a modulus


def test_outputs(fitted):
    out = fitted.out
    with open(out / "map.csv") as fh:
        table = list(csv.DictReader(fh))
    assert [int(r["index"]) for r in table] == list(FITTED_CURVES)
    for name in ("index", "ix", "iy", "x_um", "y_um", "E_Pa", "E_Pa_stderr", "eta_s_Pa_s",
                 "eta_s_Pa_s_stderr", "h00_nm", "valid", "reason", "offset_N",
                 "slope_N_per_m", "drag_N_s_per_m", "chi2_per_dof"):
        assert name in table[0], name
    assert {r["valid"] for r in table} == {"true", "false"}
    # stage positions from the file's metadata: 2 um apart
    at = {int(r["index"]): r for r in table}
    assert float(at[4]["x_um"]) == pytest.approx(2.0) and float(at[4]["y_um"]) == 2.0
    info = json.loads((out / "map.json").read_text())
    assert info["curves"] == 9 and info["finished"] == len(FITTED_CURVES)
    assert info["settings"]["model"] == "auto"
    for png in ("map_E.png", "map_eta_s.png", "histogram_E.png"):
        assert (out / png).stat().st_size > 1000
    assert len((out / "curves.jsonl").read_text().splitlines()) == len(FITTED_CURVES)


def _same(a, b):
    """Two maps' rows equal to 1e-10 (relative) in every number."""
    assert [r["index"] for r in a] == [r["index"] for r in b]
    for x, y in zip(a, b):
        for key in x:
            if isinstance(x[key], float) and isinstance(y[key], float):
                assert abs(x[key] - y[key]) <= 1e-10 * max(abs(x[key]), 1e-300), (key, x, y)
            else:
                assert x[key] == y[key], (key, x[key], y[key])


def test_stopped_map_continues_without_refitting(quick, tmp_path):
    out = tmp_path / "fit"
    first = fitting.fit_map(MAP, out, QUICK, workers=1, width=3, curves=QUICK_CURVES,
                            stop_after=1)
    assert first.fitted == 1 and not (out / "map.csv").exists()
    # a kill mid-write leaves a cut line: that curve is fitted again
    with open(out / "curves.jsonl", "a") as fh:
        fh.write('{"index": 4, "ix"')
    again = fitting.fit_map(MAP, out, QUICK, workers=1, width=3, curves=QUICK_CURVES)
    assert again.fitted == 2
    _same(again.rows, quick.rows)
    # finished: a third run fits nothing and writes the same map
    third = fitting.fit_map(MAP, out, QUICK, workers=1, width=3, curves=QUICK_CURVES)
    assert third.fitted == 0
    _same(third.rows, quick.rows)


def test_other_settings_are_refused_in_the_same_folder(quick, tmp_path):
    out = tmp_path / "fit"
    shutil.copytree(quick.out, out)
    with pytest.raises(fitting.MapError, match="settings"):
        fitting.fit_map(MAP, out, FitSettings(model="kelvin-voigt"), workers=1, width=3,
                        curves=QUICK_CURVES)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(fitting.MapError, match="other files"):
        fitting.fit_map(MAP, tmp_path / "other", QUICK, curves=QUICK_CURVES)


def test_dask_gives_the_same_map(quick, tmp_path):
    distributed = pytest.importorskip("distributed")
    # Threads in this process: the same compiled programs, no second compile.
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        result = fitting.fit_map(MAP, tmp_path / "fit", QUICK, width=3,
                                 curves=QUICK_CURVES, scheduler=cluster.scheduler_address)
    _same(result.rows, quick.rows)


def test_lanes_give_the_single_fit(quick):
    # A curve fitted in a lane is the curve fitted alone (the same data, model and
    # shapes): the lanes share evaluations, not results. Measured identical to the last
    # digit; 1e-12 leaves room only for another rounding of the same arithmetic.
    from ehdjax.internal import load_map

    experiment = load_map(MAP).experiment(4)
    alone = fitting.fit(experiment, QUICK)
    row = {r["index"]: r for r in quick.rows}[4]
    assert alone.young_modulus_Pa == pytest.approx(row["E_Pa"], rel=1e-12)
    assert alone.young_modulus_stderr_Pa == pytest.approx(row["E_Pa_stderr"], rel=1e-12)


def test_the_command(quick, tmp_path, capsys):
    from fitting.map_cli import main

    out = tmp_path / "fit"
    shutil.copytree(quick.out, out)
    # the finished map resumes with nothing to fit (the command's own path, no solve)
    code = main([str(MAP), "--out", str(out), "--workers", "1", "--width", "3", "--elastic",
                 "--no-numerical-check", "--no-plots", "--quiet", "--curves", "0,4,8"])
    assert code == 0
    assert "0 fitted now" in capsys.readouterr().out
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "notes.txt").write_text("mine")
    code = main([str(MAP), "--out", str(tmp_path / "mine"), "--quiet"])
    assert code == 2 and "other files" in capsys.readouterr().err
    assert (tmp_path / "mine" / "notes.txt").read_text() == "mine"


def test_bad_map_files_are_named(tmp_path):
    from ehdjax.internal import ExperimentError, load_map

    text = MAP.read_text()
    bad = tmp_path / "two.toml"
    bad.write_text(text + '\n[[run]]\nafm = "map.h5"\n')
    with pytest.raises(ExperimentError, match="one \\[\\[run\\]\\]"):
        load_map(bad)
    empty = tmp_path / "empty"
    empty.mkdir()
    (tmp_path / "e.toml").write_text(text.replace('afm = "map.h5"', 'afm = "empty"'))
    with pytest.raises(ExperimentError, match="holds no curve file"):
        load_map(tmp_path / "e.toml")
    (tmp_path / "i.toml").write_text(text.replace('afm = "map.h5"',
                                                  f'afm = "{DATA / "map.h5"}"\nafm_index = 2'))
    with pytest.raises(ExperimentError, match="afm_index"):
        load_map(tmp_path / "i.toml")
    assert np.all(load_map(MAP).samples > 100)
