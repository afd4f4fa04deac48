"""Grid and far-field convergence of h(0, t) on the paper scene (thick film, 137 nm/s)."""

import numpy as np

import ehdjax as ej

TS = np.linspace(0.0, 60.0, 61)
OPTS = ej.SolverOptions(rtol=1e-7, atol=1e-7)  # time error ~1e-4 nm: far below dr's


def _h0(grid):
    sol = ej.simulate(ej.paper_scene(), TS, grid, OPTS)
    assert sol.finished, sol.message
    return np.asarray(sol.h[:, 0])


def test_grid_convergence_order_two_and_default_within_tenth_nm():
    default = ej.default_grid()
    coarse = ej.make_grid(n=(default.n - 1) // 2 + 1)
    fine = ej.make_grid(n=2 * (default.n - 1) + 1)
    h_c, h_d, h_f = _h0(coarse), _h0(default), _h0(fine)
    d1 = np.max(np.abs(h_c - h_d))
    d2 = np.max(np.abs(h_d - h_f))
    order = np.log2(d1 / d2)
    # Second-order finite volumes and piecewise-linear kernel quadrature.
    assert 1.7 < order < 2.3, order
    # Richardson: the converged answer is h_f + (h_f - h_d)/3, so the default grid's
    # error is (4/3) |h_d - h_f|.
    error_default = np.max(np.abs(h_d - (h_f + (h_f - h_d) / 3.0)))
    assert error_default < 0.1e-9, error_default


def test_far_field_converged_in_r_max():
    # Doubling r_max with the same core resolution moves h(0, t) by < 0.1 nm.
    default = ej.default_grid()
    wide = ej.RadialGrid(n=default.n + 20, r_max=2 * default.r_max, r_core=default.r_core,
                         n_core=default.n_core)
    assert abs(wide.r[default.n_core] - default.r[default.n_core]) < 1e-12
    assert np.max(np.abs(_h0(wide) - _h0(default))) < 0.1e-9


def test_paper_truncation_is_reproducible():
    # p = 0 at r_max = 0.1 R (the paper's choice) is available and lowers the force,
    # so the gap closes faster than with the matched far field (physics.md).
    scene = ej.paper_scene()
    l_scale = float(np.sqrt(2 * 0.0175 * 2.5e-6))
    paper = ej.make_grid(n=241, r_max=0.1 * 0.0175 / l_scale, far_field="zero_pressure")
    h_paper = _h0(paper)
    h_matched = _h0(ej.default_grid())
    diff = h_matched - h_paper
    assert np.all(diff[1:] > 0)  # truncation always gives a smaller gap
    assert 1e-9 < np.max(diff) < 20e-9  # nanometres, as physics.md states
    del scene
