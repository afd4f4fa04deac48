"""Fast subset of the stress matrix (benchmarks/stress.py): the corners that once failed."""

import numpy as np
import pytest

import ehdjax as ej

GRID = ej.make_grid(n=41)
TS = np.linspace(0.0, 30.0, 16)


def _scene(solid, **drive):
    d = dict(stiffness=165.3, velocity=137e-9, initial_gap=2.5e-6)
    d.update(drive)
    return ej.Scene(ej.Fluid(0.2), ej.Sphere(0.0175), ej.Drive(**d), solid)


def _run(scene, ts=TS):
    sol = ej.simulate(scene, ts, GRID)
    h = np.asarray(sol.h)
    assert np.all(np.isfinite(h[np.asarray(sol.valid)])), "NaN inside the valid part"
    return sol


def test_nearly_rigid_film_finishes_and_approaches_its_limit():
    # Once: the pressure formulation hit the step limit above 1e10 Pa (an ill-conditioned
    # explicit form). As a constant-mass system Rodas5P treats the rigid limit as the
    # algebraic constraint it becomes. The film deflection scales as 1/E (0.7 nm at
    # 1 GPa), so 1e10 Pa and 1e15 Pa differ by ~0.07 nm: 0.2 nm bounds it. Against
    # Reynolds' analytic rigid ODE the grid's own O(dr^2) Reynolds error remains (1.9 nm
    # measured on this 41-node grid), hence the looser second bound.
    hard = _run(_scene(ej.HalfSpace(1e10, 0.5)))
    harder = _run(_scene(ej.HalfSpace(1e15, 0.5)))
    rigid = _run(_scene(ej.Rigid()))
    assert hard.finished and harder.finished, (hard.message, harder.message)
    assert np.max(np.abs(np.asarray(hard.h[:, 0] - harder.h[:, 0]))) < 0.2e-9
    assert np.max(np.abs(np.asarray(harder.h[:, 0] - rigid.h[:, 0]))) < 3e-9


def test_stiff_relaxation_next_to_elastic_limit():
    # tau = 1e-6 s: w relaxes a million times faster than the drive. The difference to
    # the elastic film is O(tau V / h) ~ 1e-7 relative: far below 0.01 nm.
    kv = _run(_scene(ej.KelvinVoigt(ej.HalfSpace(1.08e6, 0.5), 1e-6 * 1.08e6)))
    el = _run(_scene(ej.HalfSpace(1.08e6, 0.5)))
    assert kv.finished, kv.message
    assert np.max(np.abs(np.asarray(kv.h[:, 0] - el.h[:, 0]))) < 0.01e-9


def test_strongly_viscoelastic_film_finishes():
    kv = _run(_scene(ej.KelvinVoigt(ej.HalfSpace(1.08e6, 0.5), 100.0 * 1.08e6)))
    assert kv.finished, kv.message


def test_gel_with_deflection_beyond_the_gap_finishes():
    # E = 1 kPa: the film deflects by more than the whole initial gap.
    sol = _run(_scene(ej.HalfSpace(1e3, 0.5)))
    assert sol.finished, sol.message
    assert float(sol.w[-1, 0]) > 2.5e-6


def _strain_warnings(scene, ts, grid=GRID):
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sol = ej.simulate(scene, ts, grid)
    return sol, [str(w.message) for w in caught if issubclass(w.category, ej.ValidityWarning)]


@pytest.mark.parametrize("velocity, stop", [(137e-9, None), (355e-9, 8.3e-6 / 355e-9)])
def test_paper_scene_stays_below_the_strain_bound(velocity, stop):
    # The paper's thick-film runs, 0-54 s, default grid: the surface slope peaks at
    # 0.67 % (137 nm/s) and 0.88 % (355 nm/s, motor stopped after 8.3 um), below the 1 %
    # bound, so no warning. (A motor stop after the end, 1000 s, is the same motion and
    # lets both share one compiled program.)
    scene = ej.paper_scene(velocity=velocity, motor_stop=1e3 if stop is None else stop)
    sol, warned = _strain_warnings(scene, np.linspace(0.0, 54.0, 55), ej.default_grid())
    strain = ej.peak_strain(sol)
    assert sol.finished, sol.message
    assert 0.005 < strain < 0.009, strain
    assert warned == []


def test_strain_beyond_the_bound_warns_with_its_size():
    # A 1 mm sphere on a 100 kPa film, 60 s at 137 nm/s: the surface slope reaches
    # about 6 %, far beyond the 1 % bound.
    scene = ej.Scene(ej.Fluid(0.2), ej.Sphere(1e-3), ej.Drive(165.3, 137e-9, 2.5e-6),
                     ej.HalfSpace(1e5, 0.5))
    sol, warned = _strain_warnings(scene, np.linspace(0.0, 60.0, 16))
    strain = ej.peak_strain(sol)
    assert strain > 3 * ej.MAX_STRAIN, strain
    assert len(warned) == 1, warned
    w_max = float(np.nanmax(np.abs(np.asarray(sol.w))))
    assert f"peak film strain {100 * strain:.2g} %" in warned[0]
    assert f"{strain * w_max * 1e9:.2g} nm" in warned[0]


@pytest.mark.parametrize("drive", [dict(velocity=1e-5), dict(initial_gap=50e-9),
                                   dict(stiffness=1.0), dict(stiffness=1e6)])
def test_extreme_drives_finish_or_stop_cleanly(drive):
    sol = _run(_scene(ej.HalfSpace(1.08e6, 0.5), **drive))
    assert int(sol.status) in (0, 1), sol.message


def test_relaxation_after_motor_stop():
    ts = np.linspace(0.0, 1000.0, 41)
    sol = _run(_scene(ej.HalfSpace(1.08e6, 0.5), motor_stop=8e-6 / 137e-9), ts)
    assert sol.finished, sol.message
    h0 = np.asarray(sol.h[:, 0])
    # After the stop the spring relaxes and the fluid keeps draining: h(0) decreases.
    assert np.all(np.diff(h0[ts > 100]) < 0)
    force = np.asarray(sol.force)
    assert force[-1] < force[np.searchsorted(ts, 8e-6 / 137e-9)]  # the spring unloads
