"""The bonded elastic layer: C(x), the correction matrix, its limits and the model.

Independent references used here (none of them shares code with ``ehdjax._physics.layer``):
- C(x) from a numerical solution of the layer's boundary-value problem in Hankel space
  (Navier's equations, or Stokes-like equations at nu = 0.5, integrated with a matrix
  exponential);
- the matrix from a brute-force quadrature of its Hankel-space definition,
  ``dM_ij = (pi/2) Int (C(kT) - 1) J0(k r_i) phi_j_hat(k) dk``, on small grids;
- closed-form Gaussian transforms, and the thick / thin-layer asymptotes.
"""

import numpy as np
import pytest
from scipy import integrate, special
from scipy.linalg import expm

import jax
import jax.numpy as jnp

import ehdjax
from ehdjax._physics import kernel as _kernel
from ehdjax._physics.layer import (
    S_CUT,
    BondedLayer,
    correction_kernel_g,
    layer_c_minus_one,
    layer_correction_matrix,
    layer_transfer,
)
from ehdjax._physics.grid import layer_grid
from ehdjax._physics.films import half_space_factor

# --------------------------------------------------------------------------- references


def _c_minus_one_np(x, nu):
    """Independent numpy copy of the stable form (for the brute-force references)."""
    a, b = 3 - 4 * nu, 5 - 12 * nu + 8 * nu**2
    e = np.exp(-2 * x)
    return -2 * (a * e + 2 * x + 2 * x**2 + b) * e / (a * (1 + e * e) + 2 * (2 * x**2 + b) * e)


def _bvp_compressible(x, nu):
    """C(x) from Navier's equations for one Hankel mode (k = 1, mu = 1, layer 0 < z < x).

    u_r = U(z) J1(r), u_z = W(z) J0(r): mu (U'' - U) - (lam + mu)(U + W') = 0,
    mu (W'' - W) + (lam + mu)(U' + W'') = 0; bonded base U = W = 0 at z = 0; at z = x
    no shear (U' - W = 0) and sigma_zz = lam (U + W') + 2 W' = -1 (unit pressure).
    Deflection w = -W(x); C = w E k / (2 (1 - nu^2)) with E = 2 (1 + nu).
    """
    lam = 2 * nu / (1 - 2 * nu)
    a = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [2 + lam, 0, 0, 1 + lam],
                  [0, 1 / (lam + 2), -(lam + 1) / (lam + 2), 0]])
    prop = expm(a * x)  # y = (U, W, U', W'); y(0) = (0, 0, alpha, beta)
    shear = prop[2] - prop[1]
    normal = lam * (prop[0] + prop[3]) + 2 * prop[3]
    alpha, beta = np.linalg.solve([[shear[2], shear[3]], [normal[2], normal[3]]], [0.0, -1.0])
    return -(prop[1, 2] * alpha + prop[1, 3] * beta) / (1 - nu)


def _bvp_incompressible(x):
    """C(x) at nu = 0.5 from mu lap(u) = grad(q), div u = 0 (k = 1, mu = 1, E = 3).

    With U = -W': W'''' - 2 W'' + W = 0; base W = W' = 0; top: no shear W'' + W = 0,
    sigma_zz = -q + 2 W' = -W''' + 3 W' = -1. C = -W(x) E / (2 * 3/4) = -2 W(x).
    """
    a = np.array([[0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1], [-1, 0, 2, 0]], float)
    prop = expm(a * x)  # y = (W, W', W'', W'''); y(0) = (0, 0, alpha, beta)
    top1 = prop[2] + prop[0]
    top2 = -prop[3] + 3 * prop[1]
    alpha, beta = np.linalg.solve([[top1[2], top1[3]], [top2[2], top2[3]]], [0.0, -1.0])
    return -2 * (prop[0, 2] * alpha + prop[0, 3] * beta)


def _panels(a, b, n_panels, n=16):
    x, w = np.polynomial.legendre.leggauss(n)
    e = np.linspace(a, b, n_panels + 1)
    h = np.diff(e)
    return ((e[:-1, None] + 0.5 * (x + 1) * h[:, None]).ravel(),
            (0.5 * w * h[:, None]).ravel())


def _hankel_reference(grid, thickness, nu):
    """Brute-force dM (N, N) for the hat functions (no tail), in Hankel space.

    k on [0, 24/T] (|C - 1| < 1e-18 beyond) with 16-point panels resolving the fastest
    oscillation J0(k r_i) J0(k xi), frequency <= 2 r_max (8 panels per period); each hat
    transform by 16-point panels no longer than 20/k_max (phase < 20 rad per panel).
    """
    k_max = 24.0 / thickness
    n_k = int(np.ceil(k_max * 2 * grid.r_max / (2 * np.pi))) * 8 + 40
    k, wk = _panels(0.0, k_max, n_k)
    r = grid.r
    hat = np.zeros((k.size, grid.n))
    for e in range(grid.n - 1):
        length = r[e + 1] - r[e]
        xi, wxi = _panels(r[e], r[e + 1], int(np.ceil(k_max * length / 20.0)))
        lam = (xi - r[e]) / length
        jk = special.j0(np.outer(k, xi)) * (xi * wxi)
        hat[:, e] += jk @ (1 - lam)
        hat[:, e + 1] += jk @ lam
    rows = special.j0(np.outer(r, k)) * (wk * _c_minus_one_np(k * thickness, nu))
    return 0.5 * np.pi * rows @ hat


def _gamma_reference(r, xi, thickness, nu):
    """Ring kernel (pi/2) xi Int (C(kT) - 1) J0(k r) J0(k xi) dk, brute force in k."""
    k_max = 24.0 / thickness
    k, wk = _panels(0.0, k_max, int(np.ceil(k_max * (r + xi) / (2 * np.pi))) * 8 + 40)
    return 0.5 * np.pi * xi * np.sum(
        wk * _c_minus_one_np(k * thickness, nu) * special.j0(k * r) * special.j0(k * xi))


def _half_space_phi(r, xi):
    return xi / (r + xi) * special.ellipkm1(((r - xi) / (r + xi)) ** 2)


def _m_rows(grid, rows):
    """Rows of the half-space matrix M (from ehdjax._physics.kernel, row by row: large grids)."""
    out = np.zeros((len(rows), grid.n))
    for n, i in enumerate(rows):
        left, right = _kernel._row_integrals(grid.r[i], grid.r[:-1], grid.r[1:])
        out[n, :-1] += left
        out[n, 1:] += right
    return out[:, : grid.n_free]


# --------------------------------------------------------------------------- C(x)


@pytest.mark.parametrize("nu", [0.0, 0.25, 0.45, 0.5])
def test_transfer_function_solves_the_layer_bvp(nu):
    xs = (0.05, 0.3, 1.0, 2.5, 6.0)
    got = np.asarray(layer_transfer(jnp.asarray(xs), nu))
    ref = np.array([_bvp_incompressible(x) if nu == 0.5 else _bvp_compressible(x, nu)
                    for x in xs])
    # Measured <= 5e-14. The BVP's 2x2 solve mixes modes exp(+-x): conditioning
    # ~exp(2x) = 1.6e5 at x = 6 bounds its own accuracy near 1e-11.
    np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-12)
    # The BVP itself tends to the half-space (C = 1) and to the thin-layer asymptotes.
    ref_thick = _bvp_incompressible(12.0) if nu == 0.5 else _bvp_compressible(12.0, nu)
    assert abs(ref_thick - 1.0) < 1e-7
    x = 1e-2
    thin = 2 * x**3 / 3 if nu == 0.5 else x * (1 - 2 * nu) / (2 * (1 - nu) ** 2)
    ref_thin = _bvp_incompressible(x) if nu == 0.5 else _bvp_compressible(x, nu)
    assert abs(ref_thin / thin - 1) < 1e-3  # next term is O(x^2) = 1e-4 relative


def test_c_minus_one_is_stable():
    x = np.linspace(0.0, 5.0, 51)
    for nu in (0.0, 0.3, 0.5):
        a, b = 3 - 4 * nu, 5 - 12 * nu + 8 * nu**2
        naive = (a * np.sinh(2 * x) - 2 * x) / (a * np.cosh(2 * x) + 2 * x**2 + b) - 1
        # 1e-13: both forms are O(1) with a few ulp of CPU-dependent error (4e-16
        # measured); a wrong a or b moves C - 1 by >= 1e-3.
        np.testing.assert_allclose(np.asarray(layer_c_minus_one(x, nu)), naive, atol=1e-13)
    # The naive form is inf/inf past x ~ 355; the stable one decays to 0.
    big = np.asarray(layer_c_minus_one(jnp.asarray([400.0, 1e4]), 0.5))
    assert np.all(np.isfinite(big)) and np.all(np.abs(big) < 1e-300)
    assert float(layer_transfer(0.0, 0.5)) == 0.0


def test_point_load_kernel_g():
    # g(s) = Int (C - 1) J0(x s) dx by adaptive quadrature (|C - 1| < 1e-16 past x = 22).
    for nu in (0.0, 0.5):
        for s in (0.0, 0.7, 3.0, 12.0, 30.0):
            ref, _ = integrate.quad(lambda x: _c_minus_one_np(x, nu) * special.j0(x * s),
                                    0.0, 30.0, limit=2000, epsabs=1e-15, epsrel=1e-13)
            # Table: Chebyshev interpolation 6e-14, quadrature 7e-16 (module notes).
            assert abs(float(correction_kernel_g(s, nu)) - ref) < 1e-12, (nu, s, ref)
    # Beyond S_CUT the layer's own kernel g + 1/s is below 3e-13 / s (nu = 0.5 decays
    # slowest, like exp(-0.739 s)): there g = -1/s is exact to that level.
    # (quad struggles with 190 oscillations: 16-point Gauss panels, 8 per period.)
    s = S_CUT
    x, w = _panels(0.0, 30.0, 1600)
    ref = np.sum(w * _c_minus_one_np(x, 0.5) * special.j0(x * s))
    assert abs(ref + 1 / s) * s < 1e-12


# --------------------------------------------------------------------------- the matrix


@pytest.mark.parametrize(
    "n, r_max, r_core, thickness, nu, tol",
    [
        # Resolved grids (cells <= T/2): measured 1e-14 (round-off).
        (41, 2.0, 2.0, 0.1, 0.5, 1e-11),
        (31, 2.0, 2.0, 1.5, 0.0, 1e-11),
        # Stretched outer cells up to 9 T wide (T = 0.05): the Gauss rules per cell
        # then see the T-scale kernel at the cell's end; measured 1.5e-8 of max |M|.
        (41, 4.0, 1.0, 0.05, 0.3, 1e-7),
    ],
)
def test_correction_matrix_equals_hankel_definition(n, r_max, r_core, thickness, nu, tol):
    grid = ehdjax.make_grid(n=n, r_max=r_max, r_core=r_core, far_field="zero_pressure")
    got = np.asarray(layer_correction_matrix(grid, thickness, nu))
    ref = _hankel_reference(grid, thickness, nu)[:, : grid.n_free]
    scale = np.max(np.abs(ehdjax.influence_matrix(grid)))
    assert got.shape == (grid.n, grid.n_free)
    assert np.max(np.abs(got - ref)) / scale < tol
    # The layer really is a large correction here: M + dM is far from M.
    assert np.max(np.abs(ehdjax.influence_matrix(grid) + got)) < 0.8 * scale


def test_matched_tail_column():
    # The outer pressure p_N (r_max/xi)^4 on xi > r_max enters column N-1.
    thickness, nu = 0.5, 0.5
    grid = ehdjax.make_grid(n=21, r_max=2.0, r_core=2.0)  # matched far field
    rows = (0, 10, 19, 20)
    got = np.asarray(layer_correction_matrix(grid, thickness, nu, rows=rows))[:, -1]
    hat = _hankel_reference(grid, thickness, nu)[list(rows), -1]
    # Tail: u = r_max/xi, graded toward u = 1 (xi = r_max, where rows near r_max see
    # the T-scale kernel); beyond xi - r > 25 T the correction is minus the half-space
    # kernel (the layer's own decays like exp(-0.739 rho/T): 1e-8 there), checked below.
    x, w = np.polynomial.legendre.leggauss(80)
    s = (0.5 * (x + 1)) ** 3
    ws = 0.5 * w * 3 * (0.5 * (x + 1)) ** 2
    u = 1 - s
    ref = []
    for i in rows:
        r = grid.r[i]
        total = 0.0
        for ui, wi in zip(u, ws):
            xi = grid.r_max / ui
            gam = (_gamma_reference(r, xi, thickness, nu) if xi - r < 25 * thickness
                   else -_half_space_phi(r, xi))
            total += wi * grid.r_max * ui**2 * gam
        ref.append(total)
    np.testing.assert_allclose(got, hat + np.array(ref), rtol=0, atol=1e-7)
    r, xi = 1.0, 1.0 + 25 * thickness
    assert abs(_gamma_reference(r, xi, thickness, nu) + _half_space_phi(r, xi)) < 1e-7


def test_gaussian_pressure_half_space_normalisation_and_layer():
    # p = exp(-r^2): p_hat = exp(-k^2/4)/2. In matrix units (M p)(r) = (pi/2) Int p_hat
    # J0(kr) dk = (pi^1.5 / 4) exp(-r^2/2) I0(r^2/2) exactly: this fixes the Hankel
    # normalisation that dM relies on; the layer adds C(kT) inside the integral.
    thickness, nu = 0.3, 0.5
    radii = (0.0, 0.5, 1.0, 2.0)
    errors_hs, errors_layer = [], []
    for n in (101, 201, 401):
        grid = ehdjax.make_grid(n=n, r_max=5.0, r_core=5.0, far_field="zero_pressure")
        rows = [int(np.argmin(np.abs(grid.r - x))) for x in radii]
        rr = grid.r[rows]
        p = np.exp(-grid.r**2)[: grid.n_free]
        m = _m_rows(grid, rows)
        w_hs = m @ p
        w_layer = (m + np.asarray(layer_correction_matrix(grid, thickness, nu,
                                                          rows=tuple(rows)))) @ p
        exact_hs = np.pi**1.5 / 4 * special.ive(0, rr**2 / 2)
        exact_layer = np.array([
            integrate.quad(lambda k: 0.5 * np.pi * float(layer_transfer(k * thickness, nu))
                           * 0.5 * np.exp(-k * k / 4) * special.j0(k * ri), 0.0, 14.0,
                           limit=400, epsabs=1e-14)[0] for ri in rr])
        errors_hs.append(np.max(np.abs(w_hs - exact_hs)))
        errors_layer.append(np.max(np.abs(w_layer - exact_layer)))
    # Piecewise-linear pressure, exact element integrals: second order in the spacing.
    for errors in (errors_hs, errors_layer):
        orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
        assert errors[-1] < 2e-5 and np.all((orders > 1.8) & (orders < 2.2)), (errors, orders)


def test_thick_layer_tends_to_half_space_like_one_over_t():
    # dM p -> (pi / 2T) p_hat(0) Int_0^inf (C(x) - 1) dx, corrections O(1/T^3).
    grid = ehdjax.make_grid(n=41, r_max=4.0, r_core=4.0, far_field="zero_pressure")
    p = np.exp(-grid.r**2)[: grid.n_free]
    p_hat0 = grid.force_weights[: grid.n_free] @ p / (2 * np.pi)  # Int p_h r dr
    thicknesses = np.array([8.0, 16.0, 32.0, 64.0])
    nu = 0.5
    g0, _ = integrate.quad(lambda x: _c_minus_one_np(x, nu), 0.0, 40.0, epsabs=1e-14)
    delta = np.array([np.asarray(layer_correction_matrix(grid, t, nu)) @ p
                      for t in thicknesses])  # (4, N)
    slope = np.polyfit(np.log(thicknesses), np.log(np.abs(delta[:, 0])), 1)[0]
    assert abs(slope + 1) < 0.01, slope
    predicted = np.pi / (2 * thicknesses) * p_hat0 * g0
    # Leading term: relative corrections ~ (r_pressure / T)^2 < 2% at T = 8.
    np.testing.assert_allclose(delta[:, 0], predicted, rtol=2e-2)
    # All radii at T = 64: the next term is relative -(r^2/4T^2) m2/m0, m_n the moments
    # Int x^n (C - 1) dx: 2e-3 at r = r_max = 4 (measured 2.2e-3).
    np.testing.assert_allclose(delta[-1], predicted[-1], rtol=4e-3)


def _thin_layer_error(thickness, nu, cells_per_thickness=6, r_max=2.5):
    grid = ehdjax.make_grid(n=int(round(r_max * cells_per_thickness / thickness)) + 1,
                            r_max=r_max, r_core=r_max, far_field="zero_pressure")
    rows = tuple(int(np.argmin(np.abs(grid.r - x))) for x in (0, 0.25, 0.5, 0.75, 1.0, 1.5))
    rr = grid.r[list(rows)]
    p = np.exp(-grid.r**2)[: grid.n_free]
    w = (_m_rows(grid, rows)
         + np.asarray(layer_correction_matrix(grid, thickness, nu, rows=rows))) @ p
    if nu == 0.5:
        # w = -(T^3/(3G)) lap p, G = E/3; lap exp(-r^2) = (4r^2 - 4) exp(-r^2); in matrix
        # units (lam = 3 P L / (pi E H)) that is -(pi/3) T^3 lap p.
        exact = -(np.pi / 3) * thickness**3 * (4 * rr**2 - 4) * np.exp(-rr**2)
        scale = 4 * np.pi / 3 * thickness**3
    else:
        # Winkler w = T p (1+nu)(1-2nu)/((1-nu)E) = (pi/4) T (1-2nu)/(1-nu)^2 p here.
        scale = np.pi / 4 * thickness * (1 - 2 * nu) / (1 - nu) ** 2
        exact = scale * np.exp(-rr**2)
    return np.max(np.abs(w - exact)) / scale


@pytest.mark.parametrize("nu, max_error", [(0.5, 1e-2), (0.3, 2e-4)])
def test_thin_layer_limits_error_falls_like_t_squared(nu, max_error):
    # C is odd in x: C = c1 x + c3 x^3 (compressible), (2/3) x^3 (1 - 9x^2/5) (nu = 0.5),
    # so the relative error of either thin-layer law is O((kT)^2). Six cells per T
    # (and a smooth pressure) keep the discretisation error (measured 0.1-15% of the
    # asymptotic error at 2 cells per T, < 3% at 6) from spoiling the slope.
    thicknesses = np.array([0.02, 0.04, 0.08])
    errors = np.array([_thin_layer_error(t, nu) for t in thicknesses])
    slope = np.polyfit(np.log(thicknesses), np.log(errors), 1)[0]
    # Measured 1.92 (nu = 0.5) and 1.95 (nu = 0.3); the T^4 terms lower it at T = 0.08.
    assert 1.8 < slope < 2.1, (slope, errors)
    assert errors[0] < max_error, errors


def test_derivatives_in_thickness_and_poisson_ratio():
    grid = ehdjax.make_grid(n=21, r_max=2.0, r_core=2.0)
    p = jnp.asarray(np.exp(-grid.r**2))

    @jax.jit
    def f(args):
        t, nu = args
        return jnp.sum((layer_correction_matrix(grid, t, nu) @ p) ** 2)

    x0 = (jnp.asarray(0.07), jnp.asarray(0.5))  # nu = 0.5 exactly
    rev = jax.grad(f)(x0)
    fwd = jax.jacfwd(f)(x0)
    eps = 1e-5
    fd_t = (f((x0[0] + eps, x0[1])) - f((x0[0] - eps, x0[1]))) / (2 * eps)
    fd_nu = (f((x0[0], x0[1] + eps)) - f((x0[0], x0[1] - eps))) / (2 * eps)
    for got in (rev, fwd):
        assert np.all(np.isfinite(np.asarray(got)))
        # Central differences: O(eps^2) ~ 1e-10 relative plus round-off ~1e-11.
        np.testing.assert_allclose(float(got[0]), float(fd_t), rtol=1e-6)
        np.testing.assert_allclose(float(got[1]), float(fd_nu), rtol=1e-6)


# --------------------------------------------------------------------------- the model


def test_bonded_layer_validation():
    with pytest.raises(ehdjax.SceneError):
        BondedLayer(1e6, 0.6, 1e-5)
    with pytest.raises(ehdjax.SceneError):
        BondedLayer(1e6, 0.5, 0.0)
    with pytest.raises(ehdjax.SceneError):
        BondedLayer(-1e6, 0.5, 1e-5)
    layer = BondedLayer(1e6, 0.5, 1e-5)
    assert isinstance(layer, ehdjax.AbstractElastic)
    assert isinstance(ehdjax.KelvinVoigt(layer, 1e5).elastic, BondedLayer)


def test_bonded_layer_compliance_and_simulation():
    grid = ehdjax.make_grid(n=41)
    scene_hs = ehdjax.paper_scene()
    scales = ehdjax.Scales.of(scene_hs)
    layer = BondedLayer(1.08e6, 0.5, 330e-6)
    comp = np.asarray(layer.compliance(scales, grid))
    lam = float(half_space_factor(layer, scales))
    dm = np.asarray(layer_correction_matrix(grid, 330e-6 / float(scales.radius), 0.5))
    # Small entries of M + dM cancel to 3e-7 of the largest: any reordering of the sums
    # moves them ~1e-12 relative; a wrong lam or a missing dM is O(1).
    want = lam * (ehdjax.influence_matrix(grid) + dm)
    np.testing.assert_allclose(comp, want, rtol=1e-12, atol=1e-13 * np.max(np.abs(want)))

    ts = jnp.linspace(0.0, 20.0, 5)
    sol_hs = ehdjax.simulate(scene_hs, ts, grid)
    # A 1 m layer (T/L = 3400) is a half-space to O(L/T): 1e-3 of the deflection, here
    # ~0.01 nm of the gap.
    sol_far = ehdjax.simulate(ehdjax.paper_scene(solid=BondedLayer(1.08e6, 0.5, 1.0)), ts, grid)
    sol_kv = ehdjax.simulate(ehdjax.paper_scene(solid=ehdjax.KelvinVoigt(layer, 1.5e5)), ts, grid)
    assert sol_hs.finished and sol_far.finished and sol_kv.finished
    assert np.max(np.abs(np.asarray(sol_far.h - sol_hs.h))) < 0.05e-9
    # The 330 um layer is stiffer than the half-space: less deflection at the centre.
    sol_layer = ehdjax.simulate(ehdjax.paper_scene(solid=layer), ts, grid)
    assert float(sol_layer.w[-1, 0]) < float(sol_hs.w[-1, 0])


def test_gradient_through_simulate_wrt_modulus():
    grid = ehdjax.make_grid(n=41)
    ts = jnp.linspace(0.0, 20.0, 5)

    def h_end(young):
        sol = ehdjax.simulate(ehdjax.paper_scene(solid=BondedLayer(young, 0.5, 330e-6)),
                              ts, grid)
        return sol.h[-1, 0] * 1e9

    grad = float(jax.grad(h_end)(1.08e6))  # default (reverse, checkpointed) adjoint
    eps = 1e3
    fd = float((h_end(1.08e6 + eps) - h_end(1.08e6 - eps)) / (2 * eps))
    # Both sides carry the solver tolerance (rtol 1e-5) through the adaptive steps,
    # which does not cancel in the difference: agreement to 1e-3 is what is meaningful.
    assert grad < 0 and abs(grad - fd) < 1e-3 * abs(fd), (grad, fd)


def test_layer_grid_resolves_thickness():
    base = ehdjax.make_grid(n=241)
    assert layer_grid(241, 1.0) == base  # thick: default grid already fine
    thin = layer_grid(241, 0.01)
    spacing = thin.r_core / thin.n_core
    assert spacing <= 0.5 * 0.01 + 1e-15
    assert thin.r_max == base.r_max and thin.far_field == "matched"
    assert np.all(np.diff(thin.r) > 0)
    with pytest.raises(ValueError):
        layer_grid(241, 0.0)
