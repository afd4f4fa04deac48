"""The radial grid: nondimensional nodes, fine at the centre and stretched outward.

Lengths on the grid are in units of the hydrodynamic radius ``L = sqrt(2 R h00)``, so the
grid (and every matrix built on it) does not depend on any physical parameter: a new E, V
or h00 reuses it. The grid is frozen, hashable metadata; the arrays it holds are numpy
constants baked into compiled code, never traced.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

FAR_FIELDS = ("matched", "zero_pressure")


@dataclasses.dataclass(frozen=True)
class RadialGrid:
    """Uniform spacing ``r_core / n_core`` on [0, r_core], then geometric growth to r_max.

    Attributes:
        n: number of nodes N (including r = 0 and r = r_max).
        r_max: outer radius of the lubrication domain, in units of ``sqrt(2 R h00)``.
        r_core: radius of the uniformly resolved core (the dimple and its rim live there).
        n_core: number of uniform cells in the core; the remaining ``n - 1 - n_core``
            cells grow by a constant ratio (close to 1, so the scheme stays second order).
        far_field: ``"matched"`` (default) closes the domain with the outer rigid
            Reynolds solution (a Robin condition on p, the outer force and the outer
            pressure's film deflection, see ``docs/model.md``); ``"zero_pressure"``
            sets p(r_max) = 0 as the paper does.
    """

    n: int
    r_max: float
    r_core: float
    n_core: int
    far_field: str = "matched"

    def __post_init__(self):
        if int(self.n) != self.n or self.n < 8:
            raise ValueError(f"grid: n must be an integer >= 8, got {self.n!r}")
        if not (np.isfinite(self.r_max) and self.r_max > 0):
            raise ValueError(f"grid: r_max must be a positive number, got {self.r_max!r}")
        if not (0 < self.r_core <= self.r_max):
            raise ValueError(f"grid: r_core must lie in (0, r_max], got {self.r_core!r}")
        if not (1 <= self.n_core <= self.n - 1):
            raise ValueError(f"grid: n_core must lie in [1, n - 1], got {self.n_core!r}")
        if self.n_core == self.n - 1 and self.r_core != self.r_max:
            raise ValueError("grid: with n_core = n - 1 the core must reach r_max")
        if self.far_field not in FAR_FIELDS:
            raise ValueError(
                f"grid: far_field must be one of {FAR_FIELDS}, got {self.far_field!r}"
            )

    @functools.cached_property
    def r(self) -> np.ndarray:
        """Node radii, shape (N,), nondimensional."""
        d = self.r_core / self.n_core
        core = d * np.arange(self.n_core + 1)
        n_out = self.n - 1 - self.n_core
        if n_out == 0:
            return core
        q = _growth_ratio(d, n_out, self.r_max - self.r_core)
        outer = self.r_core + d * np.cumsum(q ** np.arange(1, n_out + 1))
        outer[-1] = self.r_max
        return np.concatenate([core, outer])

    @functools.cached_property
    def faces(self) -> np.ndarray:
        """Control-volume faces, shape (N + 1,): 0, midpoints, r_max."""
        r = self.r
        return np.concatenate([[0.0], 0.5 * (r[1:] + r[:-1]), [r[-1]]])

    @functools.cached_property
    def cell_area(self) -> np.ndarray:
        """Area of each node's control volume, ``pi (f_{i+1}^2 - f_i^2)``, shape (N,)."""
        f = self.faces
        return np.pi * (f[1:] ** 2 - f[:-1] ** 2)

    @functools.cached_property
    def force_weights(self) -> np.ndarray:
        """Weights ``a_j = Int 2 pi r phi_j(r) dr`` of the hat functions, shape (N,).

        ``F = a . p`` is exact for the piecewise-linear pressure that the influence
        matrix also assumes, so force and deflection see the same pressure field.
        """
        r = self.r
        a = np.zeros(self.n)
        dr = np.diff(r)
        # Int over [r_j, r_j+1] of 2 pi r * (linear shape functions): closed form.
        a[:-1] += 2 * np.pi * dr * (2 * r[:-1] + r[1:]) / 6
        a[1:] += 2 * np.pi * dr * (r[:-1] + 2 * r[1:]) / 6
        return a

    @property
    def n_free(self) -> int:
        """Number of nodes whose pressure is unknown (the last is pinned for zero_pressure)."""
        return self.n if self.far_field == "matched" else self.n - 1


def make_grid(
    n: int = 201,
    r_max: float = 10.0,
    r_core: float = 1.5,
    core_fraction: float = 0.6,
    far_field: str = "matched",
) -> RadialGrid:
    """A grid of N nodes to ``r_max``, ``core_fraction`` of the cells uniform in r < r_core.

    Lengths in units of ``sqrt(2 R h00)``. The defaults resolve the paper scene to within
    0.1 nm of a converged run (tests/test_convergence.py).
    """
    n_core = max(1, min(int(n) - 1, int(round(core_fraction * (int(n) - 1)))))
    if r_core >= r_max:
        r_core, n_core = r_max, int(n) - 1
    return RadialGrid(n=int(n), r_max=float(r_max), r_core=float(r_core), n_core=n_core,
                      far_field=far_field)


def _growth_ratio(d: float, n_out: int, length: float) -> float:
    """Solve ``d (q + q^2 + ... + q^n_out) = length`` for q (bisection)."""
    if d * n_out >= length:
        raise ValueError(
            "grid: the outer region is too short for its cells; lower n or core_fraction, "
            "or raise r_max"
        )
    lo, hi = 1.0, 2.0
    while d * np.sum(hi ** np.arange(1, n_out + 1)) < length:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if d * np.sum(mid ** np.arange(1, n_out + 1)) < length:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def layer_grid(n: int, thickness_over_length: float, r_max: float = 10.0,
               r_core: float = 1.5, core_fraction: float = 0.6, spacing: float = 0.5,
               far_field: str = "matched") -> RadialGrid:
    """``make_grid(n, r_max, r_core, ...)``, refined so the core spacing is <= spacing * T.

    ``thickness_over_length`` is T / sqrt(2 R h00) (a concrete number: the grid is static;
    with several runs take the smallest). The layer's response is local on the scale T,
    so where the pressure lives the cells must be smaller than T: at T/2 the thin-layer
    response is within 5e-4 of a converged one (module notes). When ``n`` gives a coarser
    core, the core gets ``ceil(r_core / (spacing T))`` cells and the outer part keeps its
    cell count, so the grid has more than ``n`` nodes (cost of the layer matrix ~ N^2,
    of each solver step ~ N^2 to N^3). The outer cells (r > r_core, where the pressure is
    the smooth Reynolds tail) keep growing geometrically. Films with T >= 2 r_core /
    (core_fraction (n - 1)) (T >= 0.021 L for n = 241) get ``make_grid(n, ...)`` itself.
    """
    t = float(thickness_over_length)
    if not (math.isfinite(t) and t > 0):
        raise ValueError(f"layer_grid: thickness_over_length must be positive, got {t!r}")
    base = make_grid(n=n, r_max=r_max, r_core=r_core, core_fraction=core_fraction,
                     far_field=far_field)
    if base.r_core / base.n_core <= spacing * t:
        return base
    n_core = int(math.ceil(base.r_core / (spacing * t)))
    n_out = base.n - 1 - base.n_core
    return RadialGrid(n=n_core + n_out + 1, r_max=base.r_max, r_core=base.r_core,
                      n_core=n_core, far_field=far_field)


# Grid cores are multiples of this (in units of sqrt(2 R h00)), so that experiments and
# sweeps of similar extent share one grid and with it their compiled programs (the grid
# is static).
_CORE_QUANTUM = 0.25


def covering_grid(n: int, lengths, rims, data_radii=0.0, thickness=None) -> RadialGrid:
    """The grid that covers every run's dimple and data: the one rule of the commands,
    the fit and the sweeps.

    Lengths in m, one entry per run (or lane): ``lengths`` sqrt(2 R h00), ``rims`` the
    expected rim radius ``sqrt(R V t / 2)`` at the run's end, ``data_radii`` the largest
    measured radius. In units of each run's length, the uniform core reaches past 1.2
    rims and 1.1 data radii (at least 1.5), rounded up to a quarter; ``r_max = max(10,
    4 core)``. A bonded layer of ``thickness`` (m) gets ``layer_grid``: core cells of at
    most half the thinnest run's thickness in its units.
    """
    lengths = np.asarray(lengths, dtype=np.float64)
    rims = np.broadcast_to(np.asarray(rims, dtype=np.float64), lengths.shape)
    data = np.broadcast_to(np.asarray(data_radii, dtype=np.float64), lengths.shape)
    core = max(1.5, float(np.max(1.2 * rims / lengths, initial=0.0)),
               float(np.max(1.1 * data / lengths, initial=0.0)))
    core = math.ceil(core / _CORE_QUANTUM - 1e-9) * _CORE_QUANTUM
    r_max = max(10.0, 4.0 * core)
    if thickness is not None:
        thinnest = float(np.min(np.asarray(thickness, dtype=np.float64) / lengths))
        return layer_grid(n, thinnest, r_max=r_max, r_core=core)
    return make_grid(n=n, r_max=r_max, r_core=core)
