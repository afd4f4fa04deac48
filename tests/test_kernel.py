"""The half-space influence matrix against closed-form deflections."""

import numpy as np
import pytest

from ehdjax import influence_matrix, make_grid


def _hertz_error(n):
    # Hertz: p = sqrt(1 - r^2/a^2) gives Int phi p dxi = (pi/4) * pi (2a^2 - r^2)/(4a)
    # for r <= a (w = 4(1-nu^2)/(pi E) times it; physics.md). a = 1 on [0, 4].
    grid = make_grid(n=n, r_max=4.0, r_core=4.0, far_field="zero_pressure")
    r = grid.r
    p = np.sqrt(np.clip(1.0 - r**2, 0.0, None))[: grid.n_free]
    integral = influence_matrix(grid) @ p
    exact = (np.pi / 4) * np.pi * (2.0 - r**2) / 4.0
    inside = r <= 1.0
    return np.max(np.abs(integral[inside] - exact[inside])) / exact[0]


def _reynolds_error(n):
    # Reynolds pressure p = 1/(1 + r^2)^2 (units of sqrt(2R x0)): central integral
    # Int_0^inf (pi/2) p dxi = pi^2/8 exactly. The matched tail carries r > r_max.
    grid = make_grid(n=n)
    p = 1.0 / (1.0 + grid.r**2) ** 2
    return abs((influence_matrix(grid) @ p)[0] - np.pi**2 / 8) / (np.pi**2 / 8)


def test_reynolds_central_deflection_second_order():
    errors = [_reynolds_error(n) for n in (41, 81, 161)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # Piecewise-linear pressure with exact kernel integration: order 2 for smooth p.
    assert errors[-1] < 1e-4
    assert np.all((orders > 1.8) & (orders < 2.2)), orders


def test_hertz_deflection_converges():
    errors = [_hertz_error(n) for n in (41, 81, 161, 321)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    # The Hertz pressure has a square-root edge at r = a, so piecewise-linear
    # interpolation converges at order 1.5 near it (measured 1.3-1.4 here), not 2.
    assert errors[-1] < 2e-3
    assert np.all((orders > 1.2) & (orders < 1.7)), orders


def test_matrix_cached_and_read_only():
    grid = make_grid(n=41)
    m = influence_matrix(grid)
    assert influence_matrix(make_grid(n=41)) is m  # same grid -> same matrix, no rebuild
    with pytest.raises(ValueError):
        m[0, 0] = 1.0


def test_kernel_near_singularity_accurate():
    # Quadrature check: doubling the Gauss points must not move the matrix.
    from ehdjax._physics import kernel as _kernel
    grid = make_grid(n=41)
    m1 = _kernel.influence_matrix.__wrapped__(grid)
    old = _kernel._N_GAUSS
    try:
        _kernel._N_GAUSS = 2 * old
        _kernel.graded_rule.cache_clear()
        m2 = _kernel.influence_matrix.__wrapped__(grid)
    finally:
        _kernel._N_GAUSS = old
        _kernel.graded_rule.cache_clear()
    # Measured 2e-9 (24 -> 48 points): five orders below the discretisation error of
    # the matrix (1e-4 at N = 161 above), so the quadrature never limits accuracy.
    assert np.max(np.abs(m1 - m2)) / np.max(np.abs(m1)) < 1e-8
