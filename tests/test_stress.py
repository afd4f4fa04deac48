"""Fast subset of the stress matrix (benchmarks/stress.py): the SFA corners that once
failed, and three AFM-scale checks (approach-hold-retract schedules)."""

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


# ----------------------------------------------------------------- colloidal-probe AFM
# The AFM section of benchmarks/stress.py in small: its base scene (R 10 um, k 0.5 N/m,
# eta 0.1 Pa s, E 200 kPa, V 20 um/s, h00 2 um; approach 0.09 s, hold 0.02 s, retract
# 0.05 s) and two of its corners. All three share one compiled program: the same grid
# (the 41-node GRID above, which has experiment_grid's core 1.5 and r_max 10 for these
# scenes), the default options, a 3-segment schedule and the same 641 saves (4 kHz).
AFM_TS = np.linspace(0.0, 0.16, 641)


def _afm_scene(R=10e-6, k=0.5, eta=0.1, E=2e5, V=20e-6, h00=2e-6):
    schedule = ej.Schedule.of([[0.09, V], [0.02, 0.0], [0.05, -V]])
    return ej.Scene(ej.Fluid(eta), ej.Sphere(R),
                    ej.Drive(k, initial_gap=h00, schedule=schedule), ej.HalfSpace(E, 0.5))


def _volume_mismatch(scene, sol, grid=GRID):
    """As benchmarks/stress.py: max |volume change inside r_max - time integral of the
    boundary flux (trapezoid on the saves)| / max |volume change|."""
    import jax
    import jax.numpy as jnp

    from ehdjax._physics import lubrication as lub
    from ehdjax._numerics.integrate import build_dynamics

    _, scales = build_dynamics(scene, grid)
    h = np.asarray(sol.h) / float(scales.gap)
    p = np.asarray(sol.p) / float(scales.pressure)
    t = np.asarray(sol.ts) / float(scales.time)
    vol = h @ grid.cell_area
    flux = np.asarray(jax.vmap(lambda a, b: lub.boundary_flux(grid, a, b))(
        jnp.asarray(h), jnp.asarray(p)))
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (flux[1:] + flux[:-1]) * np.diff(t))])
    change = vol - vol[0]
    return float(np.max(np.abs(change - integral)) / np.max(np.abs(change)))


def test_afm_water_on_hydrogel_approach_retract_conserves_volume():
    # Water (1 mPa s) on a 1 kPa hydrogel with a 0.01 N/m lever: the softest AFM corner.
    # It must finish with every field finite, suck (p < 0) on the retract, and keep the
    # fluid volume: nearly all the fluid the sphere displaces leaves through r_max, so a
    # wrong boundary flux or fields inconsistent with the dynamics break the balance by
    # O(1). What remains is the trapezoid rule on the saves: 6.3e-4 measured here on 641
    # saves, 1.7e-3 on 321 and 2.3e-4 on 1281 (it falls ~3x per halving of the spacing),
    # and the same 2.3e-4 at rtol 1e-8, so not the solver's. 2e-3 is 3x that.
    scene = _afm_scene(eta=1e-3, E=1e3, k=0.01)
    sol = _run(scene, AFM_TS)
    assert sol.finished, sol.message
    for name in ("h", "p", "w", "force"):
        assert np.all(np.isfinite(np.asarray(getattr(sol, name)))), name
    assert float(np.min(np.asarray(sol.p))) < 0.0  # suction on the retract
    assert _volume_mismatch(scene, sol) < 2e-3


def test_afm_base_scene_matches_its_converged_reference():
    # Against h(0, t) of the converged reference of the stress matrix's base AFM case
    # (the experiment_grid for it, 241 nodes, refined 4x to 961, rtol = atol = 1e-9),
    # at 1 ms saves through the approach, hold and retract. This 41-node grid is off by
    # its O(dr^2) error: 0.31 nm at most (start of the retract), 0.14 nm on 61 nodes,
    # 0.077 nm on 81 (falling as 1/N^2); the time-stepping part at the default rtol is
    # below 1e-4 nm. 0.6 nm (0.3 % of the 200 nm minimum gap) is twice that; a lever
    # compliance off by 2 % (the 40 nm lag at the end of the approach), or a segment end
    # off by 0.05 ms (1 nm of travel at 20 um/s), fails it.
    ref_ms = np.array([30, 60, 90, 100, 110, 116, 120, 135, 160])
    ref_nm = np.array([1406.284, 811.321, 240.389, 200.559, 200.009, 280.432, 370.247,
                       685.964, 1192.419])
    sol = _run(_afm_scene(), AFM_TS)
    assert sol.finished, sol.message
    h0 = np.asarray(sol.h[:, 0])[4 * ref_ms] * 1e9  # AFM_TS is 0.25 ms apart
    assert np.max(np.abs(h0 - ref_nm)) < 0.6, h0 - ref_nm


def test_afm_retract_suction_matches_reynolds_drag():
    # Silicone oil (1 Pa s) on a 10 MPa film with a 10 N/m lever: the film deflects by
    # ~2 nm of a >= 280 nm gap, so the force must be Reynolds' rigid drag on the sphere's
    # own motion, F = -6 pi eta R^2 (dx0/dt) / x0: positive (repulsive) on the approach,
    # negative (suction) on the retract. Measured within 1.3 % through both (the film's
    # flattening, w/h ~ 0.6 %, and the central difference of x0 on the saves make it);
    # 3 % bounds it, while a sign slip of the retract or a wrong eta/R scaling is O(1).
    scene = _afm_scene(eta=1.0, E=1e7, k=10.0)
    sol = _run(scene, AFM_TS)
    assert sol.finished, sol.message
    ts, x0, force = AFM_TS, np.asarray(sol.x0), np.asarray(sol.force)
    reynolds = -6 * np.pi * 1.0 * (10e-6) ** 2 * np.gradient(x0, ts) / x0
    moving = ((ts > 0.01) & (ts < 0.085)) | ((ts > 0.115) & (ts < 0.155))
    assert np.all(force[(ts > 0.115) & (ts < 0.155)] < 0)
    assert np.max(np.abs(force[moving] / reynolds[moving] - 1)) < 0.03
