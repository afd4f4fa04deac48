"""The lubrication (Reynolds) operator: conservative finite volumes on the radial grid.

Nondimensional Reynolds equation (see ``scales``):

    dh/dt = (1/r) d/dr ( r h^3 dp/dr ).

(times a coefficient kappa that the caller applies). Each node owns the annulus between the neighbouring face midpoints; the volume rate of a
cell is the difference of the face fluxes ``q = 2 pi r h^3 dp/dr``, so the sum over cells
telescopes to the boundary flux and the discrete fluid volume is conserved to round-off.
With the matched far field the boundary flux is the outer rigid-Reynolds one,
``r h^3 dp/dr = -4 g r_max^2 h^2 p`` at r_max (the SI Robin condition
``r h^3 dp/dr = -(2 r_max^2/R) h^2 p`` in these units, g the geometry group of
``scales.Groups``), which carries no time derivative.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .grid import RadialGrid


def face_gap_cubed(h):
    """``h^3`` at the N-1 interior faces, from the face-averaged gap."""
    return (0.5 * (h[1:] + h[:-1])) ** 3


def face_conductance(grid: RadialGrid, h):
    """``2 pi r_f h_f^3 / dr`` at the N-1 interior faces."""
    r = grid.r
    return 2.0 * jnp.pi * grid.faces[1:-1] * face_gap_cubed(h) / (r[1:] - r[:-1])


def boundary_conductance(grid: RadialGrid, h, g=1.0):
    """Outflow coefficient c with boundary flux q_b = -c p(r_max) (matched far field)."""
    r_max = grid.r[-1]
    return 8.0 * g * jnp.pi * r_max**2 * h[-1] ** 2


def volume_rates(grid: RadialGrid, h, p, g=1.0):
    """Net volume inflow into every cell, shape (N,); p has shape (N,).

    With the matched far field the last cell loses ``c p(r_max)`` to the outer region;
    with zero pressure at r_max, the last node's row is not an equation (its p is pinned)
    and callers drop it.
    """
    q = face_conductance(grid, h) * (p[1:] - p[:-1])
    outer = -boundary_conductance(grid, h, g) * p[-1] if grid.far_field == "matched" else 0.0
    q_right = jnp.concatenate([q, jnp.reshape(outer, (1,))])
    q_left = jnp.concatenate([jnp.zeros((1,)), q])
    return q_right - q_left


def gap_rate(grid: RadialGrid, h, p, g=1.0):
    """``dh/dt`` at the free nodes, shape (N_free,); h and p have shape (N,)."""
    return (volume_rates(grid, h, p, g) / grid.cell_area)[: grid.n_free]


def boundary_flux(grid: RadialGrid, h, p, g=1.0):
    """Volume flux into the domain through r_max (negative = outflow)."""
    if grid.far_field == "matched":
        return -boundary_conductance(grid, h, g) * p[-1]
    q = face_conductance(grid, h) * (p[1:] - p[:-1])
    return q[grid.n_free - 1]


def operator_matrix(grid: RadialGrid, h, g=1.0):
    """The matrix A(h) with ``gap_rate(h, p) = A(h) @ p_free``, shape (N_free, N_free).

    Written as one elementwise expression of row and column indices (not three
    ``jnp.diag`` scatters) so that XLA fuses it with whatever the caller adds to it.
    """
    cond = face_conductance(grid, h)
    lower = jnp.concatenate([jnp.zeros((1,)), cond])  # coefficient of p_{i-1} in row i
    upper = jnp.concatenate([cond, jnp.zeros((1,))])  # coefficient of p_{i+1} in row i
    diag = -(lower + upper)
    if grid.far_field == "matched":
        diag = diag.at[-1].add(-boundary_conductance(grid, h, g))
    m = grid.n_free
    area = grid.cell_area[:m]

    def column(x):  # row i's coefficient, per unit cell area, shape (m, 1)
        return (x[:m] / area)[:, None]

    i = jax.lax.broadcasted_iota(jnp.int32, (m, m), 0)
    j = jax.lax.broadcasted_iota(jnp.int32, (m, m), 1)
    return jnp.where(i == j, column(diag),
                     jnp.where(j == i + 1, column(upper),
                               jnp.where(j == i - 1, column(lower), 0.0)))


# ------------------------------------------------------------- d(gap rate)/dh, banded
#
# Cell i's rate depends on h at nodes i-1, i, i+1 only, so d(gap_rate)/dh is tridiagonal.
# Building it densely (N forward-mode tangents, then dense products with the N x N
# compliance) cost as much as the LU itself; three colour-grouped tangents give it exactly,
# and products with its three diagonals cost O(N) per column.


def gap_rate_bands(grid: RadialGrid, h, p, g=1.0):
    """``d gap_rate / dh`` as its diagonals, shape (3, N_free).

    ``bands[k, i] = d rate_i / d h_{i+k-1}`` (zero where that node does not exist); h and
    p have shape (N,). Exact: nodes three apart never share a row, so each of the three
    tangents (seeded on every third node) reads off one entry per row.
    """
    m, n = grid.n_free, grid.n
    nodes = jnp.arange(n)
    seeds = jnp.stack([(nodes % 3 == k).astype(h.dtype) for k in range(3)])
    _, columns = jax.vmap(
        lambda s: jax.jvp(lambda hh: gap_rate(grid, hh, p, g), (h,), (s,)))(seeds)  # (3, m)
    rows = jnp.arange(m)
    bands = []
    for offset in (-1, 0, 1):
        col = rows + offset
        valid = (col >= 0) & (col < n)
        bands.append(jnp.where(valid, columns[col % 3, rows], 0.0))
    return jnp.stack(bands)


def pad_rows(x, m):
    """``x`` (shape (n, ...)) with one zero row above and zero rows below to m + 2 rows:
    the operand of ``band_matmul_padded`` for a band of m rows."""
    return jnp.pad(x, [(1, max(0, m + 1 - x.shape[0]))] + [(0, 0)] * (x.ndim - 1))


def band_matmul_padded(bands, xp):
    """``D @ x`` for D given by ``gap_rate_bands`` (shape (3, m)), xp = ``pad_rows(x, m)``.

    Matrices that take part in every step's products are padded once per solve: padded
    inside the step, the pad (which XLA does not move out of loops, as it grows the
    array) costs a copy of the matrix every step.
    """
    m = bands.shape[1]
    shape = (m,) + (1,) * (xp.ndim - 1)
    return sum(jnp.reshape(bands[k], shape) * xp[k: k + m] for k in range(3))


def band_matmul(bands, x):
    """``D @ x`` for D given by ``gap_rate_bands`` (shape (3, m)); x has shape (n, ...)."""
    return band_matmul_padded(bands, pad_rows(x, bands.shape[1]))


def band_rmatmul(bands, u, n):
    """``D^T @ u`` for D given by ``gap_rate_bands`` (shape (3, m)); u has shape (m,)."""
    m = bands.shape[1]
    out = jnp.zeros((m + 2,), u.dtype)
    for k in range(3):
        out = out.at[k: k + m].add(bands[k] * u)
    return out[1: 1 + n]
