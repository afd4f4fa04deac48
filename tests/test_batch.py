"""All runs in one program (ehdjax._numerics.batch) and its numpy-only layout
(ehdjax._experiment.layout)."""

import warnings

import jax.numpy as jnp
import numpy as np
import pytest

import ehdjax as ej
from ehdjax._numerics import batch as _batch
from ehdjax._experiment import layout as _layout
from ehdjax._experiment.scenes import scene_for
from ehdjax._physics.parameters import FilmSpec, run_parameters
from ehdjax._experiment.load import load_experiment
from ehdjax._physics.sampling import gap_at_points

from _helpers import APPARATUS_TOML

EXAMPLE = "fitting/example/experiment.toml"

LAYER_TOML = APPARATUS_TOML + """thickness_um = 330
[[run]]
velocity_nm_per_s = 137.0
initial_gap_nm = 2500
duration_s = 30
[[run]]
velocity_nm_per_s = 355.0
initial_gap_nm = 2400
duration_s = 20
motor_stop_s = 12
"""


def _experiments(tmp_path):
    (tmp_path / "layer.toml").write_text(LAYER_TOML)
    return [load_experiment(EXAMPLE), load_experiment(tmp_path / "layer.toml")]


def test_experiments_and_sweeps_share_one_covering_rule(tmp_path):
    # experiment_grid (the commands and the fit) and sweep_grid (ej.sweep) are one rule
    # (ehdjax._physics.grid.covering_grid): a run without profiles, swept at its own
    # velocity, must get the same grid either way, a bonded layer's included.
    import dataclasses

    exp = _experiments(tmp_path)[1]  # the bonded layer's experiment
    for run in exp.runs:
        one = dataclasses.replace(exp, runs=(run,))
        scene = scene_for(exp, run, 1.08e6)
        for n in (61, 241):
            assert _layout.experiment_grid(one, n=n) == ej.sweep_grid(scene, run.t_end_s, n=n)


def test_pad_times_keeps_every_time_and_stays_increasing():
    times = np.array([0.0, 1.0, 1.5, 10.0])
    padded, keep = _batch.pad_times(times, 8)
    assert padded.shape == (8,) and np.all(np.diff(padded) > 0)
    assert np.array_equal(padded[keep], times)
    assert padded[0] >= 0.0 and padded[-1] == 10.0
    late, keep = _batch.pad_times(np.array([5.0, 6.0]), 8)  # room before the first time
    assert np.all(np.diff(late) > 0) and late[0] > 0 and np.array_equal(late[keep], [5, 6])
    assert [_batch.bucket_length(k) for k in (1, 8, 9, 31, 33)] == [8, 8, 16, 32, 64]
    with pytest.raises(ValueError, match="after t = 0"):
        _batch.pad_times(np.array([0.0]), 8)


def test_one_program_equals_separate_solves(tmp_path):
    # Two runs, one with a motor stop and one without, different numbers of save times:
    # one padded, mapped program must give what simulate gives run by run, and a second
    # call must load the exported program from the cache folder and give it again.
    grid = ej.make_grid(n=41)
    runs = [dict(velocity=137e-9, initial_gap=2.5e-6, stop=None, ts=np.linspace(0, 30, 7)),
            dict(velocity=355e-9, initial_gap=2.4e-6, stop=12.0, ts=np.linspace(0, 20, 11))]
    # every motor is a schedule in the program (an approach to its stop or end is one
    # segment); the run by run reference uses the approach-and-stop drive
    rows = [run_parameters(
        0.2, 0.0175, 165.3, ([r["ts"][-1] if r["stop"] is None else r["stop"]],
                             [r["velocity"]]), r["initial_gap"], 1.08e6, 0.5) for r in runs]
    film = FilmSpec(layer=False, kelvin_voigt=False)
    cache = tmp_path / "cache"
    first = _batch.simulate_runs(film, rows, [r["ts"] for r in runs], grid, cache=cache)
    assert len(list((cache / "programs").glob("*.jaxexport"))) == 1
    again = _batch.simulate_runs(film, rows, [r["ts"] for r in runs], grid, cache=cache)
    for r, one, two in zip(runs, first, again):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ej.ValidityWarning)
            ref = ej.simulate(ej.paper_scene(velocity=r["velocity"],
                                             initial_gap=r["initial_gap"],
                                             motor_stop=r["stop"]), r["ts"], grid)
        assert one.finished and int(one.num_steps) == int(ref.num_steps)
        assert np.max(np.abs(one.h - np.asarray(ref.h))) < 1e-15  # m
        assert np.max(np.abs(one.force - np.asarray(ref.force))) < 1e-12 * float(
            np.max(np.asarray(ref.force)))
        assert np.array_equal(one.h, two.h) and np.array_equal(one.ts, r["ts"])
        # the numpy gap at measured points is ehdjax._physics.sampling's formula
        idx = np.array([0, 3, len(r["ts"]) - 1])
        pts = np.array([0.0, 3e-5, 2e-4])
        assert np.allclose(one.gap_at(0.0175, idx, pts),
                           np.asarray(gap_at_points(one, 0.0175, jnp.asarray(idx),
                                                    jnp.asarray(pts))), rtol=0, atol=1e-18)


def test_a_program_is_exported_whatever_set_the_environment_before(tmp_path, monkeypatch):
    # A command's set-up run in a process that has imported equinox already (fit_map's
    # lanes, a command's main called in-process) sets EQX_ON_ERROR=nan after equinox
    # read its mode. The variable then says nothing of the mode: a trace that took it at
    # its word would hold host callbacks, which no exported program can, and write none.
    # The test of this file's export must pass whichever test ran first in the process.
    from ehdjax._numerics.callbacks import equinox_mode

    if equinox_mode() == "nan":  # the run was started with EQX_ON_ERROR=nan
        pytest.skip("equinox traces its nan form already: there is nothing to patch")
    monkeypatch.setenv("EQX_ON_ERROR", "nan")
    ts = np.linspace(0, 20, 5)
    row = run_parameters(0.2, 0.0175, 165.3, ([20.0], [137e-9]), 2.5e-6, 1.08e6, 0.5)
    cache = tmp_path / "cache"
    (one,) = _batch.simulate_runs(FilmSpec(layer=False, kelvin_voigt=False), [row], [ts],
                                  ej.make_grid(n=41), cache=cache)
    assert one.finished
    assert len(list((cache / "programs").glob("*.jaxexport"))) == 1


def test_the_check_mode_is_equinox_own_not_the_variable_nor_the_patch(monkeypatch):
    # equinox_mode is what equinox read at import: neither the variable set later nor
    # checks_without_callbacks' patch (in force while a program is traced) changes it,
    # so no other thread starts tracing on the strength of a patch it does not hold.
    from ehdjax._numerics.callbacks import (checks_without_callbacks, equinox_mode,
                                            equinox_reads_nan)
    from ehdjax._numerics.programs import can_build_in_background

    mode = equinox_mode()
    monkeypatch.setenv("EQX_ON_ERROR", "off" if mode == "nan" else "nan")
    assert equinox_mode() == mode
    with checks_without_callbacks():
        assert equinox_mode() == mode
        assert equinox_reads_nan() == can_build_in_background() == (mode == "nan")


def test_one_program_for_a_viscoelastic_layer():
    # The bonded layer adds its correction to the influence matrix, which the program
    # takes as an argument: the Kelvin-Voigt layer must match its separate solve too.
    grid = ej.layer_grid(33, 330e-6 / np.sqrt(2 * 0.0175 * 2.5e-6))
    ts = np.linspace(0.0, 20.0, 9)
    row = run_parameters(0.2, 0.0175, 165.3, ([20.0], [137e-9]), 2.5e-6, 1.08e6,
                                0.5, 330e-6, 1.5e5)
    (one,) = _batch.simulate_runs(FilmSpec(layer=True, kelvin_voigt=True), [row],
                                  [ts], grid)
    film = ej.KelvinVoigt(ej.BondedLayer(1.08e6, 0.5, 330e-6), 1.5e5)
    ref = ej.simulate(ej.paper_scene(solid=film), ts, grid)
    assert one.finished and int(one.num_steps) == int(ref.num_steps)
    assert np.max(np.abs(one.h - np.asarray(ref.h))) < 1e-15  # m
    assert np.max(np.abs(one.w - np.asarray(ref.w))) < 1e-15


def test_schedules_of_different_lengths_in_one_program():
    # An approach-hold-retract program beside a one-segment approach: the shorter is
    # padded with holds past its end, which must change nothing against its own solve.
    grid = ej.make_grid(n=41)
    programs = [([20.0, 5.0, 20.0], [137e-9, 0.0, -137e-9]), ([30.0], [355e-9])]
    times = [np.linspace(0.0, 45.0, 10), np.linspace(0.0, 30.0, 6)]
    rows = [run_parameters(0.2, 0.0175, 165.3, seg, 2.5e-6, 1.08e6, 0.5)
            for seg in programs]
    sols = _batch.simulate_runs(FilmSpec(layer=False, kelvin_voigt=False), rows,
                                times, grid)
    for seg, ts, one in zip(programs, times, sols):
        scene = ej.Scene(ej.Fluid(0.2), ej.Sphere(0.0175),
                         ej.Drive(165.3, initial_gap=2.5e-6, schedule=ej.Schedule(*seg)),
                         ej.HalfSpace(1.08e6, 0.5))
        ref = ej.simulate(scene, ts, grid)
        assert one.finished and int(one.num_steps) == int(ref.num_steps)
        assert np.max(np.abs(one.h - np.asarray(ref.h))) < 1e-15  # m: round-off
