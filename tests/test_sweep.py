"""Batch sweeps: lanes equal solo runs, sharding, per-lane statuses, no retrace, the CLI."""

import os
import subprocess
import sys
import textwrap
import warnings

import numpy as np
import pytest

import ehdjax as ej
from ehdjax._physics.observables import dimple_time
from ehdjax._numerics.sweep import SweepResult, _sweep_compiled, deal_lanes, resolve_field, sweep

from _helpers import APPARATUS_TOML

GRID = ej.make_grid(n=41)
TS = np.linspace(0.0, 20.0, 21)
VELOCITIES = np.array([60e-9, 137e-9, 300e-9])

# Tolerance for "a lane equals its solo run". Each lane runs the same operations as a
# solo ``simulate``; under vmap the linear algebra is batched, which can change the
# rounding of a dot product (1e-16 relative), never the algorithm. Round-off can still
# flip one step-size decision of the adaptive controller, after which the lane follows a
# slightly different step sequence whose difference is bounded by the solver's error
# control: rtol = atol = 1e-6 on the gap in units of h00 = 2.5 um, a local error budget
# of 2.5e-3 nm per step. So lanes must agree with their solo runs to 1e-3 nm, and in step
# count to 5 %. Measured: bitwise for map; 5e-11 nm here for vmap, and on the benchmark's
# 16-lane, 60 s sweep one lane took 6 steps fewer than solo and moved by 8.5e-6 nm.
TOL_M = 1e-12
REL_P = 1e-6


def _quiet(fn, *args, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ej.ValidityWarning)
        return fn(*args, **kw)


def _solo(scene):
    return _quiet(ej.simulate, scene, TS, GRID)


def _assert_lane_is_solo(result: SweepResult, i: int, solo) -> None:
    lane = result.lane(i)
    assert int(lane.status) == int(solo.status)
    assert abs(int(lane.num_steps) - int(solo.num_steps)) <= 0.05 * int(solo.num_steps)
    assert float(lane.t_final) == pytest.approx(float(solo.t_final), rel=1e-6)
    assert np.array_equal(lane.valid, np.asarray(solo.valid))
    for name in ("h", "p", "x0", "force"):
        a, b = np.asarray(getattr(lane, name)), np.asarray(getattr(solo, name))
        assert np.array_equal(np.isnan(a), np.isnan(b)), name
        if name in ("p", "force"):
            assert np.nanmax(np.abs(a - b)) <= REL_P * np.nanmax(np.abs(b)), name
        else:
            assert np.nanmax(np.abs(a - b)) <= TOL_M, name


@pytest.mark.parametrize("mode", ["vmap", "map"])
def test_sweep_equals_solo_runs(mode):
    result = _quiet(sweep, ej.paper_scene(), TS, VELOCITIES, grid=GRID, mode=mode)
    assert result.mode == mode and len(result) == 3
    assert result.solution.h.shape == (3, TS.size, GRID.n)
    assert np.allclose(np.asarray(result.scene.drive.velocity), VELOCITIES)
    for i, v in enumerate(VELOCITIES):
        solo = _solo(ej.paper_scene(velocity=v))
        _assert_lane_is_solo(result, i, solo)
        # Per-lane observables are those of the solo run.
        td = dimple_time(solo)
        assert (np.isnan(result.dimple_time[i]) if td is None
                else abs(result.dimple_time[i] - td) < 1e-3)
        assert result.final_force[i] == pytest.approx(float(solo.force[-1]), rel=REL_P)
    assert np.all(result.status == 0) and np.allclose(result.t_final, TS[-1], rtol=1e-12)
    assert result.final_force[0] < result.final_force[1] < result.final_force[2]


def test_one_lane_at_contact_does_not_spoil_the_others():
    # Rigid surfaces driven at 2 um/s reach the 1 nm floor at about 8 s; the slower
    # lanes finish. throw=False: each lane keeps its own status.
    scene = ej.paper_scene(solid=ej.Rigid())
    vs = [50e-9, 2000e-9, 137e-9]
    result = sweep(scene, TS, vs, grid=GRID)
    assert result.status.tolist() == [0, 1, 0]
    assert 0 < result.t_final[1] < TS[-1] - 1 and np.allclose(result.t_final[[0, 2]], 20.0)
    assert "min_gap" in result.messages[1] and result.messages[0] == "finished"
    valid = np.asarray(result.solution.valid)
    assert valid[[0, 2]].all() and not valid[1].all() and valid[1, 0]
    assert np.isnan(np.asarray(result.solution.h)[1][~valid[1]]).all()
    for i, v in enumerate(vs):
        _assert_lane_is_solo(result, i, _solo(ej.paper_scene(velocity=v, solid=ej.Rigid())))


def test_new_values_do_not_retrace():
    scene = ej.paper_scene()
    _quiet(sweep, scene, TS, VELOCITIES, grid=GRID, mode="map")
    before = _sweep_compiled._cache_size()
    r1 = _quiet(sweep, scene, TS, VELOCITIES * 1.3, grid=GRID, mode="map")
    r2 = _quiet(sweep, ej.paper_scene(solid=ej.HalfSpace(2e6, 0.45), initial_gap=3e-6),
                TS + 1.0, VELOCITIES[::-1], grid=GRID, mode="map")
    assert _sweep_compiled._cache_size() == before
    assert not np.allclose(np.asarray(r1.solution.h), np.asarray(r2.solution.h))


def test_csv(tmp_path):
    result = _quiet(sweep, ej.paper_scene(), TS, VELOCITIES, grid=GRID, mode="map")
    result.write_csv(tmp_path / "s.csv")
    data = np.genfromtxt(tmp_path / "s.csv", delimiter=",", names=True)
    assert data.dtype.names == ("velocity_nm_per_s", "dimple_time_s", "h_inf_nm",
                                "final_force_N", "status", "t_final_s", "steps")
    assert np.allclose(data["velocity_nm_per_s"], VELOCITIES * 1e9)
    assert np.allclose(data["final_force_N"], result.final_force, rtol=1e-9)
    assert data["steps"].tolist() == result.steps.tolist()


def test_fields_resolve_by_solid_type():
    kv = ej.paper_scene(solid=ej.KelvinVoigt(ej.HalfSpace(1e6, 0.5), 1e5))
    assert resolve_field(kv, "young_modulus") == ("solid", "elastic", "young_modulus")
    assert resolve_field(kv, "solid_viscosity") == ("solid", "solid_viscosity")
    assert resolve_field(ej.paper_scene(), "young_modulus") == ("solid", "young_modulus")
    assert resolve_field(kv, "stiffness") == ("drive", "stiffness")
    assert resolve_field(kv, "initial_gap") == ("drive", "initial_gap")
    assert resolve_field(kv, "drive.velocity") == ("drive", "velocity")
    for scene, field, words in [
        (ej.paper_scene(solid=ej.Rigid()), "young_modulus", "Rigid"),
        (ej.paper_scene(), "solid_viscosity", "HalfSpace"),
        (ej.paper_scene(), "motor_stop", "None"),
        (kv, "solid.young_modulus", "no parameter"),
        (kv, "modulus", "unknown sweep field"),
    ]:
        with pytest.raises(ej.SceneError, match=words):
            resolve_field(scene, field)


@pytest.mark.parametrize("values, words", [
    ([1e-7, -1e-7], "value #2"), ([], "non-empty"), ([1e-7, np.nan], "positive"),
    ([[1e-7]], "1-D"),
])
def test_bad_values(values, words):
    with pytest.raises(ej.SceneError, match=words):
        sweep(ej.paper_scene(), TS, values, grid=GRID)


def test_bad_mode():
    with pytest.raises(ValueError, match="mode"):
        sweep(ej.paper_scene(), TS, [1e-7], grid=GRID, mode="pmap")


SHARDED = textwrap.dedent("""
    import os, warnings
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    import jax, numpy as np
    jax.config.update("jax_enable_x64", True)
    import ehdjax as ej
    from ehdjax._numerics.sweep import sweep
    warnings.simplefilter("ignore")
    assert len(jax.devices()) == 2, jax.devices()
    ts = np.linspace(0.0, 10.0, 11)
    grid = ej.make_grid(n=41)
    vs = np.geomspace(60e-9, 300e-9, 3)  # 3 lanes on 2 devices: padded to 4
    # Each device compiles its own copy (CPU): the rigid film keeps the vmap case cheap.
    for mode, solid in (("map", None), ("vmap", ej.Rigid())):
        scene = ej.paper_scene(solid=solid)
        many = sweep(scene, ts, vs, grid=grid, mode=mode)
        one = sweep(scene, ts, vs, grid=grid, mode=mode, devices=jax.devices()[:1])
        assert many.n_devices == 2 and one.n_devices == 1
        assert len(many.solution.h.sharding.device_set) == 2, many.solution.h.sharding
        assert many.solution.h.shape == one.solution.h.shape == (3, 11, 41)
        # Same tolerance as a lane against its solo run (see TOL_M in the test module).
        assert np.all(np.abs(many.steps - one.steps) <= 0.05 * one.steps)
        assert many.status.tolist() == one.status.tolist() == [0] * 3
        dh = np.nanmax(np.abs(np.asarray(many.solution.h) - np.asarray(one.solution.h)))
        assert dh <= 1e-12, dh
        assert np.allclose(many.final_force, one.final_force, rtol=1e-6, atol=0)
        print(mode, "max |dh| =", dh)
    print("SHARDED OK")
""")


def test_sharded_equals_single_device():
    # The device count is fixed when JAX starts, so this runs in a fresh interpreter.
    env = {**os.environ, "XLA_FLAGS": ""}
    run = subprocess.run([sys.executable, "-c", SHARDED], capture_output=True, text=True,
                         timeout=900, env=env)
    assert run.returncode == 0, run.stdout + run.stderr[-4000:]
    assert "SHARDED OK" in run.stdout


EXPERIMENT = APPARATUS_TOML + """[[run]]
velocity_nm_per_s = 137.0
initial_gap_nm = 2500
duration_s = 10
[[run]]
velocity_nm_per_s = 355.0
initial_gap_nm = 2000
duration_s = 20
motor_stop_s = 15
"""


def _cli(tmp_path, velocities, *extra):
    cmd = [sys.executable, "-m", "ehdjax.cli", "sweep", str(tmp_path / "exp.toml"),
           "--velocities-nm-per-s", velocities, "--out", str(tmp_path / "out"),
           "--grid-n", "41", "--save-count", "21", "--quiet", *extra]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=600)


def test_cli_sweep_end_to_end(tmp_path):
    (tmp_path / "exp.toml").write_text(EXPERIMENT)
    run = _cli(tmp_path, "100,400", "--run", "2")
    assert run.returncode == 0, run.stderr
    out = tmp_path / "out"
    lines = (out / "sweep.csv").read_text().splitlines()
    assert lines[0] == ("velocity_nm_per_s,dimple_time_s,h_inf_nm,final_force_N,status,"
                        "t_final_s,steps")
    data = np.genfromtxt(out / "sweep.csv", delimiter=",", names=True)
    assert data["velocity_nm_per_s"].tolist() == [100.0, 400.0]
    assert data["status"].tolist() == [0, 0] and np.allclose(data["t_final_s"], 20.0)
    assert np.all(data["final_force_N"] > 0) and np.all(data["steps"] > 0)
    assert (out / "sweep.png").stat().st_size > 1000
    # --quiet: no progress; stdout holds only the result summary, one line per velocity
    assert ".py:" not in run.stderr and "Traceback" not in run.stderr
    assert run.stdout.splitlines()[-1] == f"wrote 2 files to {out}"
    assert [ln.split(":")[0] for ln in run.stdout.splitlines()[:-1]] == [
        "V = 100 nm/s", "V = 400 nm/s"]
    again = _cli(tmp_path, "100,400")
    assert again.returncode == 2 and "--force" in again.stderr


@pytest.mark.parametrize("velocities, words", [
    ("100,abc", "'abc' is not a number"), ("100,,200", "comma-separated"),
    ("-5,10", "positive"), ("0", "positive"), ("100,100", "twice"),
])
def test_cli_sweep_bad_velocity_list(tmp_path, velocities, words):
    (tmp_path / "exp.toml").write_text(EXPERIMENT)
    run = _cli(tmp_path, velocities)
    assert run.returncode == 2
    assert words in run.stderr and "--velocities-nm-per-s" in run.stderr
    assert "Traceback" not in run.stderr
    assert not (tmp_path / "out").exists()


def test_cli_sweep_bad_run(tmp_path):
    (tmp_path / "exp.toml").write_text(EXPERIMENT)
    run = _cli(tmp_path, "100", "--run", "3")
    assert run.returncode == 2 and "has 2 run(s)" in run.stderr
    assert "Traceback" not in run.stderr and not (tmp_path / "out").exists()


def test_deal_lanes_balances_a_monotone_cost_and_covers_every_lane():
    # A lane's cost growing linearly with its value (as step counts do with velocity):
    # the snake deal over sorted values gives every device the same total, exactly, for
    # 16 lanes on 2 or 4 devices (costs 0..15; on 2 devices contiguous blocks of 8 would
    # differ by 64).
    values = np.geomspace(50e-9, 400e-9, 16)[::-1].copy()  # any order: sorted inside
    cost = np.argsort(np.argsort(values))  # rank = cost
    for n_dev in (2, 4):
        assign = deal_lanes(values, n_dev)
        assert assign.shape == (n_dev, 16 // n_dev)
        assert sorted(assign.ravel().tolist()) == list(range(16))
        loads = [int(cost[lanes].sum()) for lanes in assign]
        assert len(set(loads)) == 1, loads
    # 5 lanes on 4 devices: every lane placed once; a device short of lanes repeats its
    # own (so no lane's result can come from two different devices).
    assign = deal_lanes(np.arange(5.0), 4)
    assert assign.tolist() == [[0, 0], [1, 1], [2, 2], [3, 4]]
