"""The dynamic response at one (omega, D): the Reynolds and film operators, the complex
solve of one point held at rest (directly or from a spectrum), and the slow approach's
base state and its perturbation. ``response`` (the public API, one module up) assembles
them; the equations are in its docstring and in docs/response.md.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._physics import lubrication as lub
from .._physics.dynamics import force_weights, full_pressure
from .._physics.grid import RadialGrid
from .._physics.scales import Scales
from .._physics.scene import Contact


# --------------------------------------------------------------------------- operators


@functools.lru_cache(maxsize=16)
def reynolds_matrix(grid: RadialGrid) -> np.ndarray:
    """A at the held state h0 = 1 + r^2 (units of the gap D), kappa = g = 1:
    ``gap_rate = A @ p_free``, shape (N_free, N_free), numpy, read-only."""
    h0 = 1.0 + grid.r**2
    # Eager even when first asked for inside a trace (``method="solve"`` under jit).
    with jax.ensure_compile_time_eval():
        a = np.array(lub.operator_matrix(grid, jnp.asarray(h0)))
    a.setflags(write=False)
    return a


class Spectrum(eqx.Module):
    """``a . (A - zeta M)^{-1} 1 = sum_k weights_k / (poles_k - zeta)``, (N_free,) each."""

    poles: jax.Array
    weights: jax.Array


def spectrum(grid: RadialGrid, matrix) -> Spectrum:
    """Eigen-decomposition of the pencil (A, M) for one film matrix (numpy, concrete);
    cached by grid and matrix contents."""
    m_mat = np.ascontiguousarray(np.asarray(matrix, dtype=np.float64)[: grid.n_free])
    import hashlib

    key = hashlib.sha1(m_mat.tobytes()).hexdigest()
    return _spectrum(grid, key, m_mat)


_SPECTRA: dict = {}


def _spectrum(grid: RadialGrid, key: str, m_mat: np.ndarray) -> Spectrum:
    if (grid, key) in _SPECTRA:
        return _SPECTRA[(grid, key)]
    if len(_SPECTRA) > 64:
        _SPECTRA.clear()
    from scipy import linalg

    a_mat = reynolds_matrix(grid)
    mu, v = linalg.eig(a_mat, m_mat)
    beta = np.linalg.solve(m_mat @ v, np.ones(grid.n_free))
    alpha = force_weights(grid) @ v
    spec = Spectrum(poles=jnp.asarray(mu), weights=jnp.asarray(alpha * beta))
    _SPECTRA[(grid, key)] = spec
    return spec


def _rigid_sum(grid: RadialGrid) -> float:
    """``a . A^{-1} 1`` (no film)."""
    return float(force_weights(grid) @ np.linalg.solve(reynolds_matrix(grid),
                                                      np.ones(grid.n_free)))


# --------------------------------------------------------------------------- one point


def _point_scales(scene: Contact, omega, gap) -> Scales:
    """The solver's scales for one (omega, D): gap D, radius sqrt(2 R D), time 1/omega,
    pressure 12 eta L^2 omega / D^2 (so kappa = 1); constants of the solve."""
    sg = jax.lax.stop_gradient
    d, big_r, eta, om = sg(gap), sg(scene.sphere.radius), sg(scene.fluid.viscosity), sg(omega)
    length = jnp.sqrt(2.0 * big_r * d)
    return Scales(gap=d, radius=length, time=1.0 / om, pressure=12.0 * eta * length**2 * om / d**2)


def _point(scene: Contact, grid: RadialGrid, omega, gap, sum_of, with_matrix=True):
    """G* in N/m at one (omega in rad/s, D in m); ``sum_of(zeta, matrix)`` returns
    ``a . (A - zeta M)^{-1} 1``.

    In the point's units the held gap is ``h0 = d + g r^2`` with d = D/H and g = L^2/(2RH)
    (both 1 in value): the discrete operator is A at d = g = 1, and the similarity of the
    held state (r -> r sqrt(d/g)) gives the parameters' derivatives through the groups:
    Reynolds scales by g d^2, the film by sqrt(d/g), the force by d/g.
    """
    s = _point_scales(scene, omega, gap)
    big_r, eta = scene.sphere.radius, scene.fluid.viscosity
    kappa = s.gap**2 * s.pressure * s.time / (12.0 * eta * s.radius**2)
    g = s.radius**2 / (2.0 * big_r * s.gap)
    d = gap / s.gap
    om = omega * s.time
    factor = scene.solid.compliance_factor(s, om)
    matrix = scene.solid.compliance_matrix(s, grid) if with_matrix else None
    k_eff = kappa * g * d**2
    zeta = 1j * om * factor * jnp.sqrt(d / g) / k_eff
    g_hat = -(d / g) * 1j * om * sum_of(zeta, matrix) / k_eff
    return g_hat * s.force / s.gap


def _direct_sum(grid: RadialGrid):
    """``a . (A - zeta M)^{-1} 1`` by one complex LU (any matrix, traced or not)."""
    a_mat = jnp.asarray(reynolds_matrix(grid))
    a = jnp.asarray(force_weights(grid))
    ones = jnp.ones(grid.n_free)

    def sum_of(zeta, matrix):
        if matrix is None:
            return jnp.dot(a, jnp.linalg.solve(a_mat, ones)) + 0.0j
        system = a_mat - zeta * jnp.asarray(matrix)[: grid.n_free]
        return jnp.dot(a, jnp.linalg.solve(system, ones + 0.0j))

    return sum_of


def _spectral_sum(spec: Spectrum | None, rigid: float):
    def sum_of(zeta, matrix):
        del matrix
        if spec is None:
            return jnp.asarray(rigid + 0.0j)
        return jnp.sum(spec.weights / (spec.poles - zeta))

    return sum_of


# --------------------------------------------------------------------------- approach
#
# The base state during a slow approach at velocity V (undeformed central gap
# x0 = D - V t): to first order in V it is quasi-steady, the Reynolds pressure of the
# approach rate with the film deflected by it (static compliance), solved
# self-consistently at gap D. Its drift (gap D, and with it the response, change at the
# rate -V) adds one more term of the same order; see ``_approach_point``.

NEWTON_STEPS = 6  # from the rigid pressure (see base_state)


def _base_scales(scene: Contact, gap) -> Scales:
    """The gap's units with time 1 s (the base state is frequency-independent):
    gap D, radius sqrt(2 R D), pressure 12 eta L^2 / (D^2 s); constants of the solve."""
    sg = jax.lax.stop_gradient
    d, big_r, eta = sg(gap), sg(scene.sphere.radius), sg(scene.fluid.viscosity)
    length = jnp.sqrt(2.0 * big_r * d)
    return Scales(gap=d, radius=length, time=jnp.asarray(1.0),
                  pressure=12.0 * eta * length**2 / d**2)


def _groups(scene: Contact, s: Scales, gap):
    """(kappa, g, d): Reynolds' coefficient, the sphere's r^2 coefficient and the gap in
    the units ``s`` (each 1 in value; they carry eta, R and D)."""
    kappa = s.gap**2 * s.pressure * s.time / (12.0 * scene.fluid.viscosity * s.radius**2)
    g = s.radius**2 / (2.0 * scene.sphere.radius * s.gap)
    return kappa, g, gap / s.gap


def _static_compliance(scene: Contact, s: Scales, grid: RadialGrid):
    """The film's static compliance C(omega = 0) (N, N_free) in the units ``s``, or None."""
    matrix = scene.solid.compliance_matrix(s, grid)
    if matrix is None:
        return None
    factor = jnp.real(scene.solid.compliance_factor(s, jnp.asarray(0.0)))
    return factor * jnp.asarray(matrix)


def base_state(scene: Contact, grid: RadialGrid, gap, approach_velocity):
    """The quasi-steady state of an approach at ``approach_velocity`` (m/s, approach
    positive) through undeformed central gap ``gap`` (m): ``(h0, p0, converged)``.

    In the gap's units with time 1 s (``_base_scales``): ``h0 = d + g r^2 + C p0`` (N,),
    p0 (N_free,) with ``kappa gap_rate(h0, p0) = -v``, v = V (1 s) / D, C the static
    compliance. From the rigid pressure, ``NEWTON_STEPS`` Newton steps (the Jacobian
    ``kappa (A(h) + d(gap rate)/dh C)``, one LU each): the first error is about 3 w0/D
    (w0/D the dimple's relative depth), so six steps converge to round-off up to
    w0/D ~ 0.3, beyond any slow approach. (A fixed Jacobian contracts the error only by
    about 3 w0/D per step: 24 such steps failed at w0/D = 0.18.)
    A fixed count, so the program is traced and differentiable in every parameter.
    ``converged``: the residual is below 1e-8 of v and the gap positive.
    """
    s = _base_scales(scene, gap)
    kappa, g, d = _groups(scene, s, gap)
    v = jnp.asarray(approach_velocity, dtype=jnp.float64) * s.time / s.gap
    m = grid.n_free
    h_rigid = d + g * jnp.asarray(grid.r) ** 2
    a_rigid = kappa * lub.operator_matrix(grid, h_rigid, g)
    p = jnp.linalg.solve(a_rigid, -v * jnp.ones(m))
    comp = _static_compliance(scene, s, grid)
    if comp is None:
        return h_rigid, p, jnp.asarray(True)

    def residual(p):
        return kappa * lub.gap_rate(grid, h_rigid + comp @ p, full_pressure(grid, p), g) + v

    def newton(_, p):
        h = h_rigid + comp @ p
        bands = kappa * lub.gap_rate_bands(grid, h, full_pressure(grid, p), g)
        jac = kappa * lub.operator_matrix(grid, h, g) + lub.band_matmul(bands, comp)
        return p - jnp.linalg.solve(jac, residual(p))

    p = jax.lax.fori_loop(0, NEWTON_STEPS, newton, p)
    h0 = h_rigid + comp @ p
    ok = (jnp.max(jnp.abs(residual(p))) <= 1e-8 * jnp.abs(v)) & (jnp.min(h0) > 0)
    return h0, p, ok


def _approach_point(scene: Contact, grid: RadialGrid, omega, gap, approach_velocity, h0,
                    p0_base, drift=True):
    """G* in N/m at one (omega, D) about the approach's base state (h0, p0_base of
    ``base_state``), to first order in V at constant sphere amplitude.

    In the point's units (``_point_scales``), with x_hat = 1, B = kappa d(gap rate)/dh
    at (h0, p0) (tridiagonal), c(omega) M the film's complex compliance and
    S = kappa A(h0) + B c M - i omega c M:

        S p_hat = (i omega - B) 1 + (c + omega c') M q.

    S and the first right-hand term are the response of the base held frozen. The
    second is the base's drift: the pressure amplitude changes at the rate
    ``q = -v d p_hat / d d`` (v = V / (omega D); the derivative at fixed physical r) as
    the gap closes, and a slowly modulated amplitude deflects the film as
    ``c(omega - i d/dt)``, whose rate is ``i omega c p_hat + (c + omega c') q``. To first
    order in V, ``d p_hat / d d = -S^-1 (kappa dA/dd) p_hat`` (dA/dd: the operator's
    derivative for a uniform change of the gap), so one LU of S serves the three solves.
    ``drift=False`` leaves the drift out (the frozen base alone; for checks).
    G* = -a . p_hat in N/m.
    """
    from jax.scipy.linalg import lu_factor, lu_solve

    s = _point_scales(scene, omega, gap)
    kappa, g, _ = _groups(scene, s, gap)
    om = omega * s.time
    v = jnp.asarray(approach_velocity, dtype=jnp.float64) * s.time / s.gap
    sb = _base_scales(scene, gap)
    p0 = p0_base * (sb.pressure / s.pressure)
    m, n = grid.n_free, grid.n
    bands = kappa * lub.gap_rate_bands(grid, h0, full_pressure(grid, p0), g)
    system = kappa * lub.operator_matrix(grid, h0, g) + 0.0j
    rhs = 1j * om * jnp.ones(m) - lub.band_matmul(bands, jnp.ones(n))
    matrix = scene.solid.compliance_matrix(s, grid)
    if matrix is None:
        p_hat = jnp.linalg.solve(system, rhs)
    else:
        matrix = jnp.asarray(matrix)
        c, dc = jax.jvp(lambda w: scene.solid.compliance_factor(s, w), (om,),
                        (jnp.ones_like(om),))
        system = system + lub.band_matmul(bands, c * matrix) - 1j * om * c * matrix[:m]
        lu = lu_factor(system)
        p_hat = lu_solve(lu, rhs)
        if drift:
            _, rate_shift = jax.jvp(  # (kappa dA/dd) p_hat: every gap moved by dd
                lambda dd: kappa * lub.gap_rate(grid, h0 + dd, full_pressure(grid, p_hat), g),
                (jnp.zeros(()),), (jnp.ones(()),))
            q = v * lu_solve(lu, rate_shift)  # -v d p_hat / d d
            p_hat = p_hat + lu_solve(lu, (c + om * dc) * (matrix[:m] @ q))
    return -jnp.dot(jnp.asarray(force_weights(grid)), p_hat) * s.force / s.gap


@functools.partial(jax.jit, static_argnames=("grid", "drift"))
def _approach_points(scene: Contact, omegas, gap_index, gaps, approach_velocity,
                     grid: RadialGrid, drift=True):
    """G* at K points (omegas[k], gaps[gap_index[k]]): the base state once per gap, then
    one complex LU per point, each in a sequential ``lax.map`` (XLA's CPU batches them no
    faster, and a vmap would hold K complex N x N matrices at once); nan where the base
    state did not converge."""
    h0, p0, ok = jax.lax.map(lambda d: base_state(scene, grid, d, approach_velocity), gaps)

    def one(args):
        om, i = args
        return _approach_point(scene, grid, om, gaps[i], approach_velocity, h0[i], p0[i],
                               drift)

    g = jax.lax.map(one, (omegas, gap_index))
    return jnp.where(ok[gap_index], g, jnp.nan + 0.0j)
