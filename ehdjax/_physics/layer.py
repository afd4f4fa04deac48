"""A finite-thickness elastic film perfectly bonded to a rigid substrate (shear-free top).

Surface response in Hankel space (order 0, ``p_hat(k) = Int p(r) J0(k r) r dr``):

    w_hat(k) = 2 (1 - nu^2) / (E k) C(k T) p_hat(k),
    C(x) = ((3 - 4nu) sinh 2x - 2x) / ((3 - 4nu) cosh 2x + 2x^2 + 5 - 12nu + 8nu^2).

``C -> 1`` (x -> inf) is the half-space, whose influence matrix M is ``kernel``'s; here we
build the correction ``dM`` so that ``lam (M + dM) p`` is the layer's deflection, with
``lam = half_space_factor`` unchanged. In the grid's units (lengths in L = sqrt(2 R h00),
``T`` = thickness / L) ``(M p)(r) = (pi/2) Int p_hat(k) J0(k r) dk`` (checked against M in
tests/test_layer.py), so

    (dM p)(r) = (pi/2) Int_0^inf (C(kT) - 1) p_hat(k) J0(k r) dk.

Why not a direct quadrature of that Hankel integral. ``C - 1`` is smooth and decays like
``x^2 exp(-2x)``, but the integrand carries ``J0(k r) J0(k xi)``, which oscillates with
frequency ``(r + xi)`` in k: over ``kT < 22`` that is ``(r + xi) 22 / (2 pi T)`` periods,
about 1500 for the thin film (T = 0.047, r_max = 10), so a fixed rule in ``x = kT`` needs
~10^4 nodes and, for the hat functions of the coarse outer cells, ~100 points per cell.
(The tail for ``|r - xi| >> T`` is not small either: there ``dM -> -M``, the layer
cancelling the half-space's long-range ``1/rho``.)

What is done instead: the same Hankel integral, taken in real space. The correction to the
point-load response is a universal function of ``s = rho / T``,

    g(s) = Int_0^inf (C(x) - 1) J0(x s) dx          (depends on nu only),

smooth (analytic for |Im s| < 2), ``g(s) = -1/s + g_layer(s)`` with ``g_layer`` the layer's
own point-load kernel, which decays like ``exp(-y1 s)`` (``i y1`` the first pole of C:
y1 = 0.739 at nu = 0.5, 1.19 at nu = 0): ``|s g_layer(s)| < 3e-13`` for ``s >= S_CUT = 40``
at every nu in [0, 0.5]. With the addition theorem ``J0(kr) J0(k xi) =
(1/pi) Int_0^pi J0(k rho(theta)) dtheta``, ``rho^2 = r^2 + xi^2 - 2 r xi cos(theta)``,
the ring kernel of the correction is

    Gamma(r, xi) = (pi/2) xi Int (C(kT) - 1) J0(kr) J0(k xi) dk
                 = xi/(2T) Int_0^theta_c g(rho/T) dtheta  -  xi/2 Int_theta_c^pi dtheta/rho,

splitting the ring where ``rho = S_CUT T`` (beyond it ``g = -T/rho`` exactly). Both
integrands are bounded: the first is smooth (Gauss-Legendre in theta), the second is an
incomplete elliptic integral ``(2/(r+xi)) F(phi_c, m)`` (Carlson's R_F, duplication). For
``|r - xi| > S_CUT T``, Gamma = -(half-space kernel) exactly. Then

    dM_ij = Int phi_j(xi) Gamma(r_i, xi) dxi

by Gauss rules per element (graded toward r_i as in ``kernel``), and the matched far
field's tail ``p_N (r_max/xi)^4`` (xi > r_max) enters column N-1 the same way.

``g`` is tabulated once per call on Chebyshev panels from a fixed Gauss-Legendre rule in
x (800 nodes on [0, 22], frequencies s <= 40; ``J0(x_q s_m)`` at fixed nodes comes from
scipy, so no Bessel function is ever evaluated at a traced argument). Only T and nu are
traced: thickness (through L, which depends on the fitted h00) and nu may both carry
gradients. Accuracy against a brute-force Hankel quadrature of the definition
(tests/test_layer.py): ~1e-14 of max |M| on grids with cells <= T/2, 1.5e-8 where the
outer cells are 9 T wide (their Gauss rules then see the T-scale kernel at a cell end).

Resolution. The layer's response is local, on the scale T (for a thin incompressible
film it is ``-(T^3/3G) Laplacian(p)``): the grid spacing must resolve T where the pressure
lives, besides resolving the pressure itself. Measured on the thin incompressible limit
(Gaussian pressure, T = 0.08): against 8 cells per T the response moves by 5e-4 of itself
at 2 cells per T, 7e-4 at 1, 2.5 % at 1/2 and 6 % at 1/4 cell per T. ``layer_grid`` gives
cells <= T/2 in the core; the default grid (cells 0.0104 L) already does that for
T >= 0.021 L, e.g. the paper's thin film (T = 0.047 L).

Cost: about N^2 * 16 * 48 table look-ups, 1.5 s for N = 241 on one CPU core (compile 2 s,
once per grid), done once per ``simulate``; reverse mode recomputes it (checkpointed).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from .films import AbstractElastic, half_space_factor
from .grid import RadialGrid
from .kernel import graded_rule

S_CUT = 40.0  # g(s) = -1/s for s >= S_CUT, to |s g_layer(s)| < 3e-13 (nu in [0, 0.5])
_X_MAX = 22.0  # |C - 1| < 2e-16 beyond x = 22
_X_PANELS = 50  # 16-point Gauss-Legendre panels on [0, 22]: g to 7e-16 for s <= 40
_CHEB = 16  # Chebyshev nodes per unit panel of the g table: interpolation error 6e-14
_N_THETA = 48  # Gauss-Legendre in theta (mapped theta_c u^2): Gamma to ~1e-13
_N_XI = 16  # Gauss points per element (graded toward r_i on touching / near elements)
_N_TAIL = 48  # points for the matched outer tail, graded toward xi = r_max
_RF_ITERATIONS = 24  # Carlson duplication steps (converged well before, for any m < 1)
_ROW_BATCH = 8  # rows per vectorised batch (memory ~ batch * N * 16 * 48 doubles)


# --------------------------------------------------------------------------- C(x)


def layer_c_minus_one(x, nu):
    """``C(x) - 1`` for x >= 0, in terms of ``exp(-2x)`` (no overflow; nu = 0.5 is fine).

    ``C - 1 = -2 (a e + 2x + 2x^2 + b) e / (a (1 + e^2) + 2 (2x^2 + b) e)`` with
    ``e = exp(-2x)``, ``a = 3 - 4 nu >= 1``, ``b = 5 - 12 nu + 8 nu^2 >= 1``.
    """
    x = jnp.asarray(x)
    a = 3.0 - 4.0 * nu
    b = 5.0 - 12.0 * nu + 8.0 * nu**2
    e = jnp.exp(-2.0 * x)
    return -2.0 * (a * e + 2.0 * x + 2.0 * x**2 + b) * e / (
        a * (1.0 + e * e) + 2.0 * (2.0 * x**2 + b) * e
    )


def layer_transfer(x, nu):
    """The layer's Hankel-space factor C(x), x = k T (C -> 1: half-space; C(0) = 0)."""
    return 1.0 + layer_c_minus_one(x, nu)


# --------------------------------------------------------------------------- g(s) table


@functools.lru_cache(maxsize=None)
def _g_table_operator():
    """Static part of the g table: ``g(s_m) = sum_q J[m, q] (C(x_q) - 1)``.

    Returns the x nodes (Q,), the matrix J (P * _CHEB, Q) = J0(x_q s_m) w_q, and the
    matrix taking values at the Chebyshev nodes of each panel to Chebyshev coefficients.
    """
    x, w = np.polynomial.legendre.leggauss(16)
    edges = np.linspace(0.0, _X_MAX, _X_PANELS + 1)
    h = np.diff(edges)
    xq = (edges[:-1, None] + 0.5 * (x[None] + 1.0) * h[:, None]).ravel()
    wq = (0.5 * w[None] * h[:, None]).ravel()
    panels = int(round(S_CUT))
    t = np.cos(np.pi * (np.arange(_CHEB) + 0.5) / _CHEB)  # first-kind nodes in [-1, 1]
    s = (np.arange(panels)[:, None] + 0.5 * (t[None] + 1.0)).ravel()
    from scipy import special  # here, not at import: only building a matrix needs it

    jmat = special.j0(np.outer(s, xq)) * wq[None]
    # c_j = (2/n) sum_m f(t_m) T_j(t_m), c_0 halved.
    tm = np.cos(np.outer(np.arange(_CHEB), np.arccos(t)))
    to_coef = 2.0 / _CHEB * tm.T
    to_coef[:, 0] *= 0.5
    for arr in (xq, jmat, to_coef):
        arr.setflags(write=False)
    return xq, jmat, to_coef


def _g_coefficients(nu):
    """Chebyshev coefficients of g on the unit panels [k, k+1], k < S_CUT: (P, _CHEB)."""
    xq, jmat, to_coef = _g_table_operator()
    values = jnp.asarray(jmat) @ layer_c_minus_one(jnp.asarray(xq), nu)
    return jnp.reshape(values, (-1, _CHEB)) @ jnp.asarray(to_coef)


def _g_eval(coef, s):
    """g(s) for 0 <= s <= S_CUT from the panel coefficients (Clenshaw)."""
    panels = coef.shape[0]
    s = jnp.clip(s, 0.0, S_CUT)
    idx = jnp.clip(jnp.floor(s).astype(jnp.int32), 0, panels - 1)
    t = 2.0 * (s - idx) - 1.0
    # One scalar take per coefficient from the flat table: 6x faster on CPU than
    # gathering rows coef[idx] and slicing them.
    flat = jnp.ravel(coef)
    base = idx * _CHEB
    b1 = jnp.zeros_like(s)
    b2 = jnp.zeros_like(s)
    for j in range(_CHEB - 1, 0, -1):
        b1, b2 = 2.0 * t * b1 - b2 + jnp.take(flat, base + j), b1
    return t * b1 - b2 + jnp.take(flat, base)


def correction_kernel_g(s, nu):
    """The universal point-load correction ``g(s) = Int (C(x) - 1) J0(x s) dx`` (s >= 0).

    ``g = -1/s`` beyond ``S_CUT``. For inspection and tests; the matrix uses the same table.
    """
    s = jnp.asarray(s, dtype=jnp.float64)
    inner = _g_eval(_g_coefficients(nu), s)
    return jnp.where(s < S_CUT, inner, -1.0 / jnp.maximum(s, S_CUT))


# --------------------------------------------------------------------------- Gamma


def _safe_sqrt(x):
    """sqrt with a finite (zero) derivative at 0, for clipped arguments."""
    positive = x > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)


def _carlson_rf(x, y, z):
    """Carlson's R_F(x, y, z) by duplication (x may be 0, y > 0, z > 0)."""

    def step(xyz, first=False):
        x, y, z = xyz
        sx = _safe_sqrt(x) if first else jnp.sqrt(x)
        sy, sz = jnp.sqrt(y), jnp.sqrt(z)
        lam = sx * sy + sy * sz + sz * sx
        return 0.25 * (x + lam), 0.25 * (y + lam), 0.25 * (z + lam)

    # A loop, not unrolled: the unrolled form triples the compile time (more so under
    # jax.grad), at no gain in run time.
    xyz = step((x, y, z), first=True)
    x, y, z = jax.lax.fori_loop(0, _RF_ITERATIONS - 1, lambda _, c: step(c), xyz)
    mu = (x + y + z) / 3.0
    dx, dy = 1.0 - x / mu, 1.0 - y / mu
    dz = -(dx + dy)
    e2 = dx * dy - dz * dz
    e3 = dx * dy * dz
    return (1.0 - e2 / 10.0 + e3 / 14.0 + e2 * e2 / 24.0 - 3.0 * e2 * e3 / 44.0) / jnp.sqrt(mu)


@functools.lru_cache(maxsize=None)
def _theta_rule():
    u, w = np.polynomial.legendre.leggauss(_N_THETA)
    u = 0.5 * (u + 1.0)
    w = 0.5 * w
    # theta = theta_c u^2: more points where rho (and s = rho/T) is smallest.
    return u**2, 2.0 * u * w


def _gamma(r, xi, thickness, coef):
    """Ring kernel of the correction, ``Gamma(r, xi)`` for r > 0, xi > 0 (arrays)."""
    d = jnp.abs(r - xi)
    s_sum = r + xi
    p4 = 4.0 * r * xi
    rho_c = jnp.clip(S_CUT * thickness, d, s_sum)
    sig = jnp.clip((rho_c - d) * (rho_c + d) / p4, 0.0, 1.0)  # sin^2(theta_c / 2)
    # The whole ring inside (theta_c = pi): exactly, or the rounding of sig just below 1
    # leaves a sliver of angle ~1e-8 (sqrt of the rounding) to the far formula.
    sig = jnp.where(S_CUT * thickness >= s_sum, 1.0, sig)
    sin_c, cos_c = _safe_sqrt(sig), _safe_sqrt(1.0 - sig)
    theta_c = 2.0 * jnp.arctan2(sin_c, cos_c)
    u2, wu = _theta_rule()
    theta = theta_c[..., None] * u2
    rho = jnp.sqrt(d[..., None] ** 2 + p4[..., None] * jnp.sin(0.5 * theta) ** 2)
    # A matrix-vector product, not jnp.sum: a reduction fused onto the table look-ups
    # ran ~8x slower on CPU (jax 0.10).
    near = theta_c * (_g_eval(coef, rho / thickness) @ jnp.asarray(wu))
    far = (2.0 / s_sum) * cos_c * _carlson_rf(sig, (rho_c / s_sum) ** 2, jnp.ones_like(sig))
    return 0.5 * xi * (near / thickness - far)


def _gamma_axis(xi, thickness, coef):
    """Gamma(0, xi) = (pi xi / (2T)) g(xi / T): on the axis the ring is at rho = xi."""
    s = xi / thickness
    g = jnp.where(s < S_CUT, _g_eval(coef, s), -1.0 / jnp.maximum(s, S_CUT))
    return 0.5 * jnp.pi * xi * g / thickness


# --------------------------------------------------------------------------- assembly


@functools.lru_cache(maxsize=None)
@functools.lru_cache(maxsize=32)
def _assembly_data(grid: RadialGrid):
    """Static per-grid data: element ends, per-(row, element) rule kind and orientation."""
    r = grid.r
    a, b = r[:-1], r[1:]
    length = b - a
    ri = r[:, None]
    touching = (a[None] <= ri) & (ri <= b[None])
    dist = np.where(touching, 0.0,
                    np.minimum(np.abs(ri - a[None]), np.abs(ri - b[None])))
    near_left = np.abs(ri - a[None]) <= np.abs(ri - b[None])
    kind = np.where(touching, 0, np.where(dist < 2.0 * length[None], 1, 2)).astype(np.int32)
    rules = [graded_rule(_N_XI, q) for q in (3.0, 2.0, 1.0)]
    s_rule = np.stack([s for s, _ in rules])
    w_rule = np.stack([w for _, w in rules])
    st, wt = graded_rule(_N_TAIL, 3.0)
    u_tail = 1.0 - st  # graded toward u = 1, i.e. xi = r_max
    xi_tail = grid.r_max / u_tail
    w_tail = grid.r_max * u_tail**2 * wt
    return dict(r=r, a=a, b=b, length=length, kind=kind, near_left=near_left,
                s_rule=s_rule, w_rule=w_rule, xi_tail=xi_tail, w_tail=w_tail)


def _element_points(data, kind, near_left):
    """Gauss points and hat weights on every element for one row: (N_el, _N_XI) each."""
    a = jnp.asarray(data["a"])[:, None]
    length = jnp.asarray(data["length"])[:, None]
    s = jnp.asarray(data["s_rule"])[kind]
    w = jnp.asarray(data["w_rule"])[kind] * length
    xi = jnp.where(near_left[:, None], a + length * s, a + length * (1.0 - s))
    lam = (xi - a) / length
    return xi, w * (1.0 - lam), w * lam


def _row(data, grid, gamma_of_xi, kind, near_left):
    """Row of dM for one node: hat integrals of Gamma, plus the matched outer tail."""
    xi, w_left, w_right = _element_points(data, kind, near_left)
    points = jnp.ravel(xi)
    matched = grid.far_field == "matched"
    if matched:
        points = jnp.concatenate([points, jnp.asarray(data["xi_tail"])])
    # Gamma is evaluated once; the barrier stops XLA from fusing (so duplicating) it
    # into each of its consumers below, which doubled the compile and run time.
    gam = jax.lax.optimization_barrier(gamma_of_xi(points))
    g_el = jnp.reshape(gam[: xi.size], xi.shape)
    row = jnp.zeros((grid.n,))
    row = row.at[:-1].add(jnp.sum(w_left * g_el, axis=1))
    row = row.at[1:].add(jnp.sum(w_right * g_el, axis=1))
    if matched:
        row = row.at[-1].add(jnp.dot(jnp.asarray(data["w_tail"]), gam[xi.size:]))
    return row[: grid.n_free]


def layer_correction_matrix(grid: RadialGrid, thickness, nu, rows=None):
    """Correction dM (N, N_free) with ``lam (M + dM) p`` the bonded layer's deflection.

    ``M = influence_matrix(grid)``, ``lam = half_space_factor``. ``thickness`` is T / L
    (nondimensional, L = sqrt(2 R h00)), ``nu`` the Poisson ratio; both may be traced
    (forward and reverse mode). ``rows`` (static: node indices) computes only those
    rows, shape (len(rows), N_free). The grid should resolve T (spacing <= T/2 where the
    pressure lives, see ``layer_grid``); the result is then exact to ~1e-10 for the
    piecewise-linear pressure. Cost ~ N^2 * 16 * 48 table look-ups: 1.6 s for N = 241
    on one CPU core, compiled once per (grid, rows).
    """
    rows = tuple(range(grid.n)) if rows is None else tuple(int(i) for i in rows)
    return _correction(grid, rows, jnp.asarray(thickness, dtype=jnp.float64),
                       jnp.asarray(nu, dtype=jnp.float64))


@functools.partial(jax.jit, static_argnums=(0, 1))
def _correction(grid: RadialGrid, rows: tuple, thickness, nu):
    data = _assembly_data(grid)
    coef = _g_coefficients(nu)
    r = data["r"]

    axis_rows = [i for i in rows if r[i] == 0.0]
    other = np.array([i for i in rows if r[i] != 0.0], dtype=np.int64)
    blocks = []
    for i in axis_rows:  # r = 0: Gamma is smooth in xi, plain Gauss rules (kind 2)
        blocks.append(_row(data, grid, lambda xi: _gamma_axis(xi, thickness, coef),
                           jnp.full((grid.n - 1,), 2, jnp.int32),
                           jnp.asarray(data["near_left"][i]))[None])
    if other.size:
        def one(args):
            ri, kind, near_left = args
            return _row(data, grid, lambda xi: _gamma(ri, xi, thickness, coef),
                        kind, near_left)

        # Rows in batches of _ROW_BATCH (vectorised), batches in sequence (lax.map):
        # memory stays at one batch; the row count is padded to a whole number of
        # batches so the body is compiled once. Checkpointed: reverse mode recomputes a
        # batch instead of storing every batch's intermediates.
        n_pad = (-other.size) % _ROW_BATCH
        pad = np.concatenate([other, np.full(n_pad, other[-1])])
        args = (jnp.asarray(r[pad]), jnp.asarray(data["kind"][pad]),
                jnp.asarray(data["near_left"][pad]))
        args = jax.tree_util.tree_map(
            lambda x: jnp.reshape(x, (-1, _ROW_BATCH) + x.shape[1:]), args)
        block = jax.lax.map(jax.checkpoint(jax.vmap(one)), args)
        blocks.append(jnp.reshape(block, (-1, grid.n_free))[: other.size])
    order = np.argsort(np.array(axis_rows + list(other), dtype=np.int64), kind="stable")
    requested = np.array(axis_rows + list(other))[order]
    merged = jnp.concatenate(blocks, axis=0)[order]
    # Back to the caller's order of ``rows`` (which may be unsorted or repeat).
    where = np.searchsorted(requested, np.array(rows))
    return merged[where]


# --------------------------------------------------------------------------- model


class BondedLayer(AbstractElastic):
    """Elastic film of finite thickness bonded to a rigid substrate, shear-free top.

    ``young_modulus`` E in Pa, ``poisson_ratio`` nu in [0, 0.5], ``thickness`` T in m
    (all traced). ``T -> inf`` is ``HalfSpace(E, nu)``. The grid must resolve T where the
    pressure lives (spacing <= T/2: ``layer_grid``). ``KelvinVoigt(BondedLayer(...),
    eta_s)`` is the viscoelastic layer.
    """

    young_modulus: jax.Array
    poisson_ratio: jax.Array
    thickness: jax.Array

    def __init__(self, young_modulus, poisson_ratio, thickness):
        from .checks import as_parameter, check_poisson

        self.young_modulus = as_parameter(young_modulus, "BondedLayer.young_modulus [Pa]")
        self.poisson_ratio = check_poisson(poisson_ratio, "BondedLayer.poisson_ratio")
        self.thickness = as_parameter(thickness, "BondedLayer.thickness [m]")

    def compliance(self, scales, grid):
        from .kernel import influence_operand

        correction = layer_correction_matrix(
            grid, self.thickness / scales.radius, self.poisson_ratio)
        return half_space_factor(self, scales) * (influence_operand(grid) + correction)

    def compliance_factor(self, scales, omega):
        """``lam = half_space_factor`` (carries E and nu), real."""
        del omega
        return half_space_factor(self, scales) + 0.0j

    def compliance_matrix(self, scales, grid):
        """``M + dM(T/L, nu)``: numpy when T/L and nu are concrete (``ehdjax.response``
        then factors it once per gap), a JAX array when traced."""
        from .kernel import influence_matrix

        correction = layer_correction_matrix(
            grid, self.thickness / scales.radius, self.poisson_ratio)
        try:
            return influence_matrix(grid) + np.asarray(correction)
        except (TypeError, jax.errors.ConcretizationTypeError,
                jax.errors.TracerArrayConversionError):
            return jnp.asarray(influence_matrix(grid)) + correction
