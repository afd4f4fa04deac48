"""The fit's parts against exact answers: bounded steps, noise, the boundary test, bounds,
Richardson. Each runs in milliseconds on small linear problems where the answer is known
in closed form."""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np
import pytest

from fitting._statistics import uncertainty as unc
from fitting._statistics.optimizer import bounded_levenberg_marquardt, minimise


def _linear(a, b):
    """evaluate(theta) -> (loss, r, J) of r = A theta - b."""

    def evaluate(theta):
        r = a @ np.asarray(theta) - b
        return float(r @ r), r, a

    return evaluate


def test_bound_is_reached_exactly_and_held():
    # Unconstrained optimum at theta_1 = -0.5 < 0: the bounded fit must end on 0 exactly
    # (a log parameter could only approach it), with theta_0 at its conditional optimum.
    rng = np.random.default_rng(0)
    a = rng.standard_normal((50, 2))
    truth = np.array([1.0, -0.5])
    b = a @ truth
    lower, upper = np.array([-np.inf, 0.0]), np.array([np.inf, np.inf])
    m = minimise(_linear(a, b), [0.0, 2.0], lower, upper, lambda th: np.array([10.0, 10.0]),
                 dof=48, step_tolerance=0.01, max_iterations=30, say=lambda t: None,
                 describe=lambda th, loss: "")
    assert m.converged, m.reason
    assert m.theta[1] == 0.0
    # theta_0 at its conditional optimum, within the stopping rule's 1 % of its
    # standard error (sigma from the residuals the bound leaves).
    conditional = np.linalg.lstsq(a[:, :1], b, rcond=None)[0][0]
    se0 = math.sqrt(m.loss / 48 / (a[:, 0] @ a[:, 0]))
    assert abs(m.theta[0] - conditional) <= 0.01 * se0


def test_trust_radius_limits_each_component_alone():
    # One parameter with a tiny radius must not shrink the other's step (the trap of a
    # jointly scaled step): the free one moves its full Gauss-Newton step.
    opt = bounded_levenberg_marquardt([-np.inf, -np.inf], [np.inf, np.inf],
                                      trust_radius=lambda p: jnp.array([1e-3, 1e3]),
                                      initial_damping=0.0)
    a = jnp.eye(2)
    r = jnp.array([-5.0, -7.0])  # r = theta - (5, 7) at theta = 0
    state = opt.init(jnp.zeros(2))
    step, _ = opt.update(a.T @ r, state, jnp.zeros(2), jacobian=a, residuals=r)
    np.testing.assert_allclose(np.asarray(step), [1e-3, 7.0], rtol=1e-12)


def test_model_free_noise_of_white_noise_on_smooth_profiles():
    # Parabola plus a dimple-like bump plus white noise of 0.7 nm, irregular radii: the
    # estimate must find 0.7 nm (about 4000 windows: +-5 % is over 3 sigma), and a
    # noise-free profile must give far less.
    rng = np.random.default_rng(1)

    class Run:
        pass

    runs = []
    for noise in (0.7, 0.0):
        run = Run()
        t, r = [], []
        for k in range(40):
            rr = np.sort(rng.uniform(0, 200, 105))
            t += [float(k)] * rr.size
            r += list(rr)
        run.t_s, run.r_m = np.array(t), np.array(r) * 1e-6
        h_nm = 300 + run.r_m**2 / 0.035 * 1e9 + 50 * np.exp(-(run.r_m * 1e6 / 60) ** 2)
        run.h_m = (h_nm + noise * rng.standard_normal(h_nm.size)) * 1e-9
        runs.append(run)
    sigma, windows = unc.model_free_noise([runs[0]])
    assert windows > 3000
    assert sigma == pytest.approx(0.7, rel=0.05)
    assert unc.model_free_noise([runs[1]])[0] < 0.01


def test_boundary_likelihood_ratio():
    # 50:50 chi2_0 / chi2_1: p = 1/2 P(chi2_1 > s); s = 2.7055 is the 5 % point, and a
    # Kelvin-Voigt fit that stays at tau = 0 (no drop) gives p = 1.
    stat, p = unc.likelihood_ratio(102.7055, 100.0, 1.0)
    assert stat == pytest.approx(2.7055) and p == pytest.approx(0.05, abs=1e-4)
    assert unc.likelihood_ratio(100.0, 100.0, 1.0) == (0.0, 1.0)
    assert unc.likelihood_ratio(100.0, 100.0 + 1e-9, 1.0)[1] == 1.0


def test_profile_bound_of_a_linear_model():
    # For a linear model the profile bound is theta_hat + sqrt(rise) * se exactly (with
    # the other parameter re-optimised, i.e. the marginal, not the conditional, error).
    rng = np.random.default_rng(2)
    a = rng.standard_normal((200, 2))
    a[:, 1] += 0.8 * a[:, 0]  # correlated: conditional and profile bounds differ
    b = a @ np.array([0.3, 0.2]) + rng.standard_normal(200)
    theta = np.linalg.lstsq(a, b, rcond=None)[0]
    evaluate = _linear(a, b)
    loss = evaluate(theta)[0]
    se = np.sqrt(np.diag(np.linalg.inv(a.T @ a)))
    bound = unc.profile_bound(evaluate, theta, loss, 2.7055, 1, +1.0, 0.1 * se[1],
                              np.full(2, -np.inf), np.full(2, np.inf))
    assert bound == pytest.approx(theta[1] + math.sqrt(2.7055) * se[1], rel=1e-6)
    # Stopped once the profiled loss is within 2 % of the rise from its target (the
    # eta_s bound's setting): the bound within 1 % of its distance from the optimum.
    early = unc.profile_bound(evaluate, theta, loss, 2.7055, 1, +1.0, 0.1 * se[1],
                              np.full(2, -np.inf), np.full(2, np.inf), tolerance=0.02)
    assert abs(early - bound) < 0.01 * (bound - theta[1])


@pytest.mark.parametrize("q", [2.0, math.sqrt(2.0)])
def test_richardson_correction_of_a_second_order_sequence(q):
    # r(h) = r_inf + a h^2 + b h^3 on spacings h, h/q, h/q^2: either extrapolation
    # removes the h^2 term exactly; what each leaves is known in closed form, and the
    # error estimate (their difference) lies between the two: conservative for the fine.
    r_inf, a, b, h = 1.0, 0.4, 0.3, 0.1
    hs = (h, h / q, h / q**2)
    r = [np.array([r_inf + a * x**2 + b * x**3]) for x in hs]
    c_fine, err = unc.richardson_correction(*r, q, q)

    def left(h1, h2):  # what the (h1, h2) extrapolation leaves of b h^3
        return b * (h2**3 - (h1**3 - h2**3) / ((h1 / h2) ** 2 - 1))

    fine_error = float(r[0][0] + c_fine[0] - r_inf)
    coarse_error = fine_error - float(err[0])
    # 1e-8: fine_error (6e-6) is r ~ 1 minus r_inf, so one ulp of r is 3.5e-11 of it; a
    # wrong extrapolation is O(1).
    assert fine_error == pytest.approx(left(hs[1], hs[2]), rel=1e-8)
    assert coarse_error == pytest.approx(left(hs[0], hs[1]), rel=1e-8)
    assert abs(fine_error) < abs(err[0]) < abs(coarse_error)


def test_records_make_non_finite_numbers_null_by_value():
    # fit.json and map rows (fitting._output.record): NaN and infinities become null
    # wherever they sit, numpy numbers become Python's (integers stay integers), and a
    # string is kept as written, whatever it spells.
    import json

    from fitting._output.record import json_safe

    value = {"path": "/data/NaNoGel/Infinity.toml", "e": np.float64(np.inf),
             "nested": [1.0, float("nan"), {"k": -np.inf}], "n": np.int64(7),
             "array": np.array([[1.5, np.nan]]), "flag": np.bool_(True), "none": None}
    safe = json_safe(value)
    assert safe == {"path": "/data/NaNoGel/Infinity.toml", "e": None,
                    "nested": [1.0, None, {"k": None}], "n": 7, "array": [[1.5, None]],
                    "flag": True, "none": None}
    assert isinstance(safe["n"], int) and isinstance(safe["flag"], bool)
    assert json.loads(json.dumps(safe, allow_nan=False)) == safe
