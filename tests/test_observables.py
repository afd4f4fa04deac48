"""Tests of ehdjax._physics.observables: synthetic profiles with known answers, then one real run.

The synthetic cases build genuine ``ehdjax.Solution`` objects from numpy arrays, so the
observables are tested on the type the solver returns. The real run is the paper's thick
film at V = 137 nm/s for 60 s on a 121-node grid (a few seconds), shared by a
module-scoped fixture together with the rigid (Reynolds) run on the same save times.
"""

import jax
import numpy as np
import pytest

import ehdjax
from ehdjax._physics import observables as ob
jax.config.update("jax_enable_x64", True)

R = 0.0175  # sphere radius, m (Table S1)
E = 1.08e6  # Young's modulus, Pa
NU = 0.5
V = 137e-9  # drive velocity, m/s


def make_solution(ts, r, h, p=None, force=None, valid=None):
    """A ``Solution`` from arrays (SI); invalid rows are NaN, as the solver writes them."""
    ts = np.asarray(ts, float)
    r = np.asarray(r, float)
    h = np.array(h, float)
    n_t, n = h.shape
    p = np.zeros((n_t, n)) if p is None else np.array(p, float)
    force = np.zeros(n_t) if force is None else np.array(force, float)
    valid = np.ones(n_t, bool) if valid is None else np.asarray(valid, bool)
    h[~valid] = np.nan
    p[~valid] = np.nan
    force[~valid] = np.nan
    x0 = h[:, 0].copy()
    return ehdjax.Solution(
        ts=ts, r=r, h=h, p=p, w=np.zeros_like(h), x0=x0, force=force, valid=valid,
        status=np.asarray(0 if valid.all() else 1), t_final=np.asarray(ts[valid][-1]),
        num_steps=np.asarray(0), num_accepted=np.asarray(0), num_rejected=np.asarray(0),
    )


def paper_like_radii(n=121):
    """The solver's node radii (uniform core, stretched outside) for the paper scene, m."""
    return ehdjax.make_grid(n=n).r * np.sqrt(2 * R * 2.5e-6)


# --------------------------------------------------------------------------- synthetic


def test_undeformed_sphere_curvature_and_no_dimple():
    r = paper_like_radii()
    ts = np.linspace(0.0, 10.0, 11)
    x0 = 2.5e-6 - 100e-9 * ts
    h = x0[:, None] + r[None, :] ** 2 / (2 * R)
    sol = make_solution(ts, r, h)
    # The even fit is exact for a parabola: only round-off (relative 1e-9 is generous for
    # a 2x2 least-squares solve on values ~1e-6 m with r^2 ~ 1e-10 m^2).
    for n_fit in (2, 4, 7):
        np.testing.assert_allclose(ob.central_curvature(sol, n_fit), 1.0 / R, rtol=1e-9)
    assert ob.dimple_time(sol) is None
    np.testing.assert_array_equal(ob.rim_radius(sol), 0.0)
    np.testing.assert_allclose(ob.minimum_gap(sol), x0, rtol=0, atol=1e-18)
    np.testing.assert_allclose(ob.central_gap(sol), x0, rtol=0, atol=1e-18)


def test_rim_radius_exact_for_a_parabolic_well_off_the_nodes():
    r = paper_like_radii()
    d = r[1]
    # Minima half-way between nodes (the worst case for a node-only answer: error d/2),
    # one in the uniform core and one in the stretched outer part of the grid.
    centres = [40.5 * d, 0.5 * (r[100] + r[101])]
    h = np.stack([100e-9 + 1e3 * (r - rc) ** 2 for rc in centres])
    sol = make_solution([0.0, 1.0], r, h)
    # A parabola is reproduced exactly by the 3-point vertex: round-off only.
    np.testing.assert_allclose(ob.rim_radius(sol), centres, rtol=1e-9)
    np.testing.assert_allclose(ob.minimum_gap(sol), 100e-9, rtol=1e-6)


def test_rim_radius_sub_grid_for_a_quartic_well():
    """Even profile h = h_m + alpha (r^2 - r_m^2)^2: a genuine dimple-like shape."""
    r = paper_like_radii()
    d = r[1]
    r_m = 30.5 * d  # about 94 um, half-way between nodes
    h_m = 150e-9
    alpha = 200e-9 / r_m**4  # the centre sits 200 nm above the rim
    h = h_m + alpha * (r**2 - r_m**2) ** 2
    sol = make_solution([0.0], r, h[None, :])
    rb = ob.rim_radius(sol)[0]
    # The cubic term of the local expansion shifts the vertex by about d^2 / (4 r_m) =
    # d / 120 here; allow d / 20, ten times better than the d / 2 of the discrete minimum.
    assert abs(rb - r_m) < d / 20
    assert abs(rb - r_m) < 0.1 * abs(r[np.argmin(h)] - r_m)
    # The vertex is never above the lowest node, and much closer to h_m than that node
    # (node error alpha r_m^2 d^2 ~ 0.2 nm; measured vertex error 0.01 nm).
    hmin = ob.minimum_gap(sol)[0]
    assert hmin <= h.min()
    assert abs(hmin - h_m) < 0.1 * (h.min() - h_m)
    # Curvature at the centre: d2h/dr2(0) = -4 alpha r_m^2; the r^4 term biases the
    # 4-node fit by ~ alpha (3 d)^2 relative to alpha r_m^2: under 2 %.
    c = ob.central_curvature(sol)[0]
    np.testing.assert_allclose(c, -4 * alpha * r_m**2, rtol=0.02)


def test_dimple_time_interpolates_the_curvature_crossing():
    r = paper_like_radii()
    ts = np.linspace(0.0, 20.0, 21)
    t_d = 12.3  # between save times
    # Curvature 2 c2 = (t_d - t) / (10 R): linear in t, positive before t_d.
    c2 = (t_d - ts) / (2 * R * 10.0)
    h = 300e-9 + c2[:, None] * r[None, :] ** 2
    h -= h.min() - 100e-9  # one shift for all rows keeps every gap positive
    sol = make_solution(ts, r, h)
    # Linear interpolation of a linear curvature is exact.
    # 1e-9: the 4-node fit sees c r^2 ~ 3e-10 m on a 1.9e-4 m gap, so round-off (BLAS-
    # dependent) leaves ~1e-10 on c and ~1e-11 on t_d; a wrong interpolation is >= 2e-2.
    assert ob.dimple_time(sol) == pytest.approx(t_d, rel=1e-9)
    # Invalid rows are ignored: a run stopping before t_d sees no dimple; one stopping
    # after it sees the same t_d.
    before = make_solution(ts, r, h, valid=ts <= 12.0)
    after = make_solution(ts, r, h, valid=ts <= 15.0)
    assert ob.dimple_time(before) is None
    assert ob.dimple_time(after) == pytest.approx(t_d, rel=1e-9)  # as above
    assert np.isnan(ob.central_curvature(after)[-1])


def test_long_time_gap_skips_the_start_from_rest():
    # h(0, t) = h1 + A (1 + t/tau) exp(-t/tau): dh/dt = -A t / tau^2 exp(-t/tau) is zero at
    # t = 0 (start from rest, below 1 % of V) and peaks at t = tau.
    h1, amp, tau = 150e-9, 2e-6, 10.0
    ts = np.linspace(0.0, 150.0, 1501)  # dt = 0.1 s: the first speed is below 1 % V
    hc = h1 + amp * (1 + ts / tau) * np.exp(-ts / tau)
    r = np.array([0.0, 1e-6, 2e-6])
    h = hc[:, None] + r[None, :] ** 2 / (2 * R)
    sol = make_solution(ts, r, h)
    # Exact crossing: A t/tau^2 exp(-t/tau) = 0.01 V on the decaying branch (bisection).
    f = lambda t: amp * t / tau**2 * np.exp(-t / tau) - 0.01 * V  # noqa: E731
    lo, hi = tau, 150.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) > 0 else (lo, mid)
    t_exact = 0.5 * (lo + hi)
    h_exact = h1 + amp * (1 + t_exact / tau) * np.exp(-t_exact / tau)
    t_inf, h_inf = ob.long_time(sol, V)
    # Central differences on dt = 0.1 s: relative speed error ~ dt^2/(6 tau^2) ~ 2e-5,
    # i.e. ~1e-4 s in the crossing time; the linear interpolation adds ~dt^2 curvature
    # terms. 0.02 s and 0.01 nm bound both with margin, and fail for a wrong threshold
    # (2 % of V moves the crossing by ~9 s).
    assert t_inf == pytest.approx(t_exact, abs=0.02)
    assert h_inf == pytest.approx(h_exact, abs=1e-11)
    assert ob.long_time_gap(sol, V) == h_inf
    # Never reached when the run stops early (here at 40 s, speed ~ 0.1 V still).
    short = make_solution(ts, r, h, valid=ts <= 40.0)
    assert ob.long_time_gap(short, V) is None


def test_cumulative_force_of_a_hertz_pressure_matches_hertz():
    force = 5e-4  # N
    a = ob.hertz_contact_radius(force, R, E, NU)
    e_star = E / (1 - NU**2)
    assert a == pytest.approx((3 * force * R / (4 * e_star)) ** (1 / 3), rel=1e-14)
    r = np.linspace(0.0, 3 * a, 3001)
    p0 = 3 * force / (2 * np.pi * a**2)
    p = p0 * np.sqrt(np.clip(1 - (r / a) ** 2, 0, None))
    h = 100e-9 + r**2 / (2 * R)
    sol = make_solution([0.0], r, h[None, :], p=p[None, :], force=[force])
    got = ob.cumulative_force(sol, 0)
    want = ob.hertz_cumulative_force(r, force, R, E, NU)
    # The trapezoid rule loses accuracy at the square-root edge (error ~ (dr/a)^1.5 ~ 1e-4
    # here); 1e-3 absolute is tight enough to catch a missing 2 pi r or a wrong radius.
    np.testing.assert_allclose(got, want, atol=1e-3)
    # Closed-form checkpoints of 1 - (1 - r^2/a^2)^(3/2).
    np.testing.assert_allclose(
        ob.hertz_cumulative_force([0.0, 0.5 * a, a, 2 * a], force, R, E, NU),
        [0.0, 1 - 0.75**1.5, 1.0, 1.0], rtol=1e-12)
    assert ob.cumulative_force(sol, 0, normalise="domain")[-1] == pytest.approx(1.0, rel=1e-12)
    with pytest.raises(ValueError):
        ob.cumulative_force(make_solution([0.0, 1.0], r, np.stack([h, h]),
                                          valid=[True, False]), 1)


def test_force_vs_gap_drops_invalid_rows_and_rim_law():
    r = paper_like_radii()
    ts = np.linspace(0.0, 5.0, 6)
    h = (1e-6 - 1e-7 * ts)[:, None] + r[None, :] ** 2 / (2 * R)
    sol = make_solution(ts, r, h, force=1e-4 * (1 + ts), valid=ts < 3.5)
    gap, force = ob.force_vs_gap(sol)
    np.testing.assert_allclose(gap, 1e-6 - 1e-7 * ts[:4])
    np.testing.assert_allclose(force, 1e-4 * (1 + ts[:4]))
    assert np.isnan(ob.central_gap(sol)[-1]) and np.isnan(ob.minimum_gap(sol)[-1])
    np.testing.assert_allclose(
        ob.rim_growth_prediction([1.0, 3.0, 10.0], 2.0, R, V),
        [0.0, np.sqrt(R * V / 2), np.sqrt(R * V * 8 / 2)], rtol=1e-14)


def test_rim_growth_slope_of_an_exact_sqrt_law():
    r = paper_like_radii()
    ts = np.linspace(0.0, 30.0, 31)
    t_d = 10.0
    rb = 0.8 * ob.rim_growth_prediction(ts, t_d, R, V)
    h = np.stack([100e-9 + 1e3 * (r - max(x, 0.0)) ** 2 for x in rb])
    # These parabolic wells keep a positive central curvature, so t_d is given explicitly.
    sol = make_solution(ts, r, h)
    assert ob.rim_growth_slope(sol, R, V, t_dimple=t_d) == pytest.approx(0.8, rel=1e-6)


# --------------------------------------------------------------------------- real run


@pytest.fixture(scope="module")
def paper_runs():
    ts = np.linspace(0.0, 60.0, 121)
    grid = ehdjax.make_grid(n=121)
    elastic = ehdjax.simulate(ehdjax.paper_scene(velocity=V), ts, grid=grid)
    rigid = ehdjax.simulate(ehdjax.paper_scene(velocity=V, solid=ehdjax.Rigid()), ts, grid=grid)
    return elastic, rigid


def test_paper_run_forms_a_dimple_and_never_reaches_the_floor(paper_runs):
    sol, _ = paper_runs
    assert int(sol.status) == 0, sol.message
    assert bool(np.all(np.asarray(sol.valid)))
    t_d = ob.dimple_time(sol)
    assert t_d is not None and 0.0 < t_d < 60.0
    # The dimple is a real ring, not noise: at 60 s the rim sits tens of um out and the
    # centre is well above the rim (measured: r_b ~ 118 um, h(0) - h_min ~ 14 nm).
    assert ob.rim_radius(sol)[-1] > 50e-6
    assert ob.central_gap(sol)[-1] - ob.minimum_gap(sol)[-1] > 5e-9
    # Out of contact: the minimum gap stays above 100 nm (measured ~167 nm at 60 s).
    assert np.nanmin(ob.minimum_gap(sol)) > 100e-9
    # The fit width barely matters (t_d moves ~0.1 s for 3 to 6 nodes of 6 um).
    assert abs(ob.dimple_time(sol, n_fit=3) - ob.dimple_time(sol, n_fit=6)) < 1.0


def test_paper_run_rim_grows_like_the_geometric_law(paper_runs):
    sol, _ = paper_runs
    ts = np.asarray(sol.ts)
    t_d = ob.dimple_time(sol)
    rb = ob.rim_radius(sol)
    pred = ob.rim_growth_prediction(ts, t_d, R, V)
    late = ts > t_d + 1.5  # skip the first save times, where the rim is within 2 cells
    ratio = rb[late] / pred[late]
    # Observed (N = 121 and N = 241 alike): r_b / sqrt(R V dt / 2) falls slowly from 0.90
    # (2 s after t_d) to 0.80 (18 s after), i.e. growth a bit slower than sqrt(dt) (local
    # exponent ~0.45) because the sphere lags the drive and the rim gap keeps thinning.
    # The band [0.7, 1.0] accepts that and rejects the alternatives that would mean a
    # wrong rim: linear growth, a rim stuck at a node, or the Hertz-like sqrt(2 R V dt)
    # (ratio 2).
    assert np.all((ratio > 0.7) & (ratio < 1.0)), ratio
    slope = ob.rim_growth_slope(sol, R, V, t_dimple=t_d)
    assert 0.75 < slope < 0.95  # measured 0.83
    # Growth exponent from the log-log fit: 0.5 for the law; observed ~0.45.
    dt = ts[late] - t_d
    exponent = np.polyfit(np.log(dt), np.log(rb[late]), 1)[0]
    assert 0.35 < exponent < 0.55, exponent


def test_paper_run_force_versus_reynolds(paper_runs):
    sol, rigid = paper_runs
    gap, force = ob.force_vs_gap(sol)
    gap_r, force_r = ob.force_vs_gap(rigid)  # the rigid run reaches the 1 nm floor at ~43 s
    assert int(rigid.status) == 1
    # Equal central gap: interpolate the rigid force at the EHD gaps (rigid gap decreases
    # monotonically in time). Below 1 um the deformation is no longer a perturbation and
    # the EHD force is larger (measured: 1.02x at 950 nm, 1.55x at 260 nm, 2.7x at 185 nm).
    # Above ~1.4 um the two agree to 0.5 % (EHD slightly below there, as first-order theory
    # allows), so the claim is tested only where deformation matters.
    f_rigid_at_gap = np.interp(gap, gap_r[::-1], force_r[::-1])
    deformed = gap < 1e-6
    assert np.count_nonzero(deformed) > 50
    assert np.all(force[deformed] > f_rigid_at_gap[deformed])
    assert np.all(force[gap < 300e-9] > 1.3 * f_rigid_at_gap[gap < 300e-9])
    # Equal time: the rigid sphere is always closer and feels more force (measured ratio
    # 0.91-0.95 early, 0.73 at 40 s), at every valid time after the start.
    n = gap_r.size
    assert np.all(force[1:n] < force_r[1:n])


def test_paper_run_force_concentrates_towards_the_centre(paper_runs):
    sol, _ = paper_runs
    ts = np.asarray(sol.ts)
    r = np.asarray(sol.r)
    fractions = []
    for t in (4.0, 19.0, 34.0, 54.0):
        i = int(np.argmin(np.abs(ts - t)))
        cum = ob.cumulative_force(sol, i)
        # Non-decreasing where p >= 0 (p > 0 everywhere in an approach).
        assert np.all(np.diff(cum) > -1e-12)
        # The far-field tail outside r_max carries ~1 % of the load.
        assert 0.98 < cum[-1] <= 1.0
        a = ob.hertz_contact_radius(float(sol.force[i]), R, E, NU)
        fractions.append(float(np.interp(a, r, cum)))
    # Hertz at equal load holds 100 % inside a; EHD holds less (narrower Hertz), and the
    # EHD share inside a grows with the force (measured 0.06, 0.25, 0.61, 0.83).
    assert all(f < 0.95 for f in fractions)
    assert np.all(np.diff(fractions) > 0.05), fractions


def test_peak_strain_is_the_surface_slope_or_w_over_thickness():
    from types import SimpleNamespace

    r = np.linspace(0.0, 1e-4, 11)  # m
    w = np.stack([np.zeros(11), 1e-7 * (1.0 - r / 1e-4), np.full(11, np.nan)])
    sol = SimpleNamespace(r=r, w=w, h=np.where(np.isnan(w), np.nan, 1e-6), valid=np.array(
        [True, True, False]))
    # slope 1e-7 / 1e-4 = 1e-3 everywhere on the second save; the NaN save is ignored
    assert ob.peak_strain(sol) == pytest.approx(1e-3, rel=1e-12)
    # a 2 um layer: w/T = 1e-7 / 2e-6 = 5 % dominates the slope
    assert ob.peak_strain(sol, thickness=2e-6) == pytest.approx(0.05, rel=1e-12)
    assert ob.peak_strain(sol, thickness=1.0) == pytest.approx(1e-3, rel=1e-12)
    assert ehdjax.peak_strain is ob.peak_strain
