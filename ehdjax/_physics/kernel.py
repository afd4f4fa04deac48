"""The elastic half-space kernel as a dense influence matrix on the radial grid.

Surface deflection of an elastic half-space under an axisymmetric pressure (paper S6):

    w(r) = 4 (1 - nu^2) / (pi E) Int_0^inf xi / (r + xi) K(m) p(xi) dxi,
    m = 4 r xi / (r + xi)^2,

with K the complete elliptic integral of the first kind in the parameter m. With p
piecewise linear on the grid (hat functions phi_j), ``Int phi(r_i, xi) p(xi) dxi =
sum_j M_ij p_j``. M depends only on the nondimensional grid, so it is computed once per
grid (numpy, cached) and ``4 (1 - nu^2) / (pi E)`` is a scalar in front.

The log singularity of K at xi = r (1 - m = ((r - xi)/(r + xi))^2, K ~ ln(4/sqrt(1-m)))
is integrated on each element with a graded substitution xi = near + (far - near) u^q
(q = 3 on the elements touching r_i), which turns ``ln|xi - r|`` into ``u^2 ln u``:
smooth enough for Gauss-Legendre to converge fast. K near m = 1 is computed from 1 - m
directly (scipy's ``ellipkm1``), never from m.
"""

from __future__ import annotations

import contextlib
import functools

import numpy as np

from .grid import RadialGrid

_N_GAUSS = 24


def kernel_phi(r: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """``xi/(r+xi) K(4 r xi/(r+xi)^2)``, evaluated with 1 - m formed directly."""
    r, xi = np.broadcast_arrays(np.asarray(r, float), np.asarray(xi, float))
    s = r + xi
    one_minus_m = ((r - xi) / np.where(s > 0, s, 1.0)) ** 2
    from scipy import special  # here, not at import: only building a matrix needs it

    k = special.ellipkm1(one_minus_m)
    return np.where(s > 0, xi / np.where(s > 0, s, 1.0), 0.0) * k


@functools.lru_cache(maxsize=None)
def graded_rule(n: int, q: float):
    """Nodes s in (0,1) and weights for Int_0^1 f(s) ds with s = u^q, Gauss-Legendre in u."""
    x, w = np.polynomial.legendre.leggauss(n)
    u = 0.5 * (x + 1.0)
    wu = 0.5 * w
    return u**q, wu * q * u ** (q - 1.0)


def _row_integrals(r_i: float, a: np.ndarray, b: np.ndarray):
    """Int_a^b phi(r_i, xi) * [(b - xi)/(b - a), (xi - a)/(b - a)] dxi for every element.

    Returns two arrays (left-hat and right-hat parts), shape (n_elements,).
    """
    length = b - a
    touching = (a <= r_i) & (r_i <= b)
    dist = np.where(touching, 0.0, np.minimum(np.abs(r_i - a), np.abs(r_i - b)))
    near_left = np.abs(r_i - a) <= np.abs(r_i - b)
    # Elements touching r_i carry the log singularity at an endpoint; elements within a
    # couple of lengths of it are nearly singular; the rest are smooth.
    kind = np.where(touching, 0, np.where(dist < 2.0 * length, 1, 2))
    if r_i == 0.0:
        kind[:] = 2  # phi(0, xi) = pi/2: no singularity at all
    left = np.zeros_like(a)
    right = np.zeros_like(a)
    for k, (q, n) in enumerate(((3.0, _N_GAUSS), (2.0, _N_GAUSS), (1.0, 12))):
        sel = kind == k
        if not np.any(sel):
            continue
        s, ws = graded_rule(n, q)
        aa, bb, ll = a[sel, None], b[sel, None], length[sel, None]
        xi = np.where(near_left[sel, None], aa + ll * s, bb - ll * s)
        f = kernel_phi(r_i, xi) * ws * ll
        lam = (xi - aa) / ll
        left[sel] = np.sum(f * (1.0 - lam), axis=1)
        right[sel] = np.sum(f * lam, axis=1)
    return left, right


def _tail_integral(r_i: float, r_max: float) -> float:
    """Int_{r_max}^inf phi(r_i, xi) (r_max/xi)^4 dxi: the outer pressure's deflection.

    Substituting xi = r_max / u gives Int_0^1 phi(r_i, r_max/u) r_max u^2 du, singular
    only at u = 1 when r_i = r_max: grade toward u = 1.
    """
    s, ws = graded_rule(48, 3.0)
    u = 1.0 - s
    return float(np.sum(kernel_phi(r_i, r_max / u) * r_max * u**2 * ws))


# grid -> the matrix as a traced operand, while ``matrix_operand`` is active.
_OPERANDS: dict = {}


@contextlib.contextmanager
def matrix_operand(grid: RadialGrid, operand):
    """While tracing, make ``influence_operand(grid)`` return ``operand`` (an argument of
    the traced function) instead of the numpy matrix as a compile-time constant.

    ``ehdjax._numerics.batch`` traces its cached program this way: the program then carries no
    N x N constant (465 kB at N = 241), so it serialises, lowers and loads faster, and the
    matrix is read from its own cache file.
    """
    _OPERANDS[grid] = operand
    try:
        yield
    finally:
        _OPERANDS.pop(grid, None)


def influence_operand(grid: RadialGrid):
    """The influence matrix for use in traced code: ``influence_matrix(grid)`` as a JAX
    array, or the operand ``matrix_operand`` put in its place."""
    import jax.numpy as jnp

    operand = _OPERANDS.get(grid)
    return jnp.asarray(influence_matrix(grid)) if operand is None else operand


@functools.lru_cache(maxsize=32)
def influence_matrix(grid: RadialGrid) -> np.ndarray:
    """Half-space influence matrix M, shape (N, N_free), float64, read-only.

    ``w_i = 4 (1 - nu^2)/(pi E) * (P L) * sum_j M_ij p_j`` in the grid's units. With the
    matched far field, column N-1 also carries the deflection of the outer pressure tail
    ``p(r_max) (r_max/xi)^4`` (the outer rigid Reynolds solution for r >> sqrt(2Rh)).
    """
    r = grid.r
    n = grid.n
    m = np.zeros((n, n))
    for i in range(n):
        left, right = _row_integrals(r[i], r[:-1], r[1:])
        m[i, :-1] += left
        m[i, 1:] += right
        if grid.far_field == "matched":
            m[i, n - 1] += _tail_integral(r[i], r[-1])
    m = m[:, : grid.n_free]
    m.setflags(write=False)
    return m
