"""The lubrication (Reynolds) operator: conservative finite volumes on the radial grid.

Nondimensional Reynolds equation (see ``_scales``):

    dh/dt = (1/r) d/dr ( r h^3 dp/dr ).

(times a coefficient kappa that the caller applies). Each node owns the annulus between the neighbouring face midpoints; the volume rate of a
cell is the difference of the face fluxes ``q = 2 pi r h^3 dp/dr``, so the sum over cells
telescopes to the boundary flux and the discrete fluid volume is conserved to round-off.
With the matched far field the boundary flux is the outer rigid-Reynolds one,
``r h^3 dp/dr = -4 g r_max^2 h^2 p`` at r_max (the SI Robin condition
``r h^3 dp/dr = -(2 r_max^2/R) h^2 p`` in these units, g the geometry group of
``_scales.Groups``), which carries no time derivative.
"""

from __future__ import annotations

import jax.numpy as jnp

from ._grid import RadialGrid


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
    """The matrix A(h) with ``gap_rate(h, p) = A(h) @ p_free``, shape (N_free, N_free)."""
    cond = face_conductance(grid, h)
    lower = jnp.concatenate([jnp.zeros((1,)), cond])  # coefficient of p_{i-1} in row i
    upper = jnp.concatenate([cond, jnp.zeros((1,))])  # coefficient of p_{i+1} in row i
    diag = -(lower + upper)
    if grid.far_field == "matched":
        diag = diag.at[-1].add(-boundary_conductance(grid, h, g))
    area = grid.cell_area
    m = grid.n_free
    a = (
        jnp.diag(diag[:m] / area[:m])
        + jnp.diag(upper[: m - 1] / area[: m - 1], 1)
        + jnp.diag(lower[1:m] / area[1:m], -1)
    )
    return a
