"""An independent numpy/scipy solver of ehdjax's discretisation (elastic half-space).

It reuses only the *data* of the discretisation from ehdjax (the grid nodes, the
half-space influence matrix, the force weights, the scale formulas) and re-implements the
dynamics and its Jacobian in numpy, then integrates with ``scipy.integrate.solve_ivp``
(BDF or Radau). It is the baseline the benchmarks compare ehdjax against, and a check of
ehdjax's ODE: both integrate the same equations on the same grid, so at tight tolerance
they must agree to round-off of the integrators.

Nondimensional model (Davis, Serayssol & Hinch scales, see ``ehdjax/_physics/scales.py``)::

    gap H = h00 (m), radius L = sqrt(2 R h00) (m), time T = h00 / V (s),
    pressure P = 12 eta L^2 V / H^3 (Pa), force P L^2 (N).

State: the nondimensional pressure p at the N_free free nodes. With the film compliance
``C = lam M`` (``lam = 4 (1 - nu^2) P L / (pi E H)``, M the influence matrix) and the
spring compliance ``sigma = P L^2 / (k H)``::

    h = 1 - t + r^2 + B p,          B = C + sigma 1 a^T        (a: force weights)
    dh/dt = A(h) p                  (Reynolds, conservative finite volumes)
    dp/dt = f(p) = B^{-1} (A(h) p + 1)

and the analytic Jacobian ``J = B^{-1} (A(h) + D(h, p) B)``, ``D = d(A(h) p)/dh``
(tridiagonal in h). A motor that stops at ``t_stop`` (nondimensional) replaces t by
min(t, t_stop) in h and the 1 in dp/dt by 0 after it (``solve_segments`` integrates the
two pieces); the Jacobian is unchanged.

It imports numpy, scipy and ehdjax's numpy-only modules (grid, kernel, experiment
reader), never JAX: a plain numpy/scipy program.
"""

from __future__ import annotations

import dataclasses
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # before numpy: see ehdjax._commands.environment

import numpy as np
from scipy import integrate, linalg

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if _ROOT not in sys.path:
    sys.path.insert(0, _ROOT)

from ehdjax._physics.grid import RadialGrid, make_grid  # noqa: E402
from ehdjax._physics.kernel import influence_matrix  # noqa: E402


def force_weights(grid: RadialGrid) -> np.ndarray:
    """``F = a . p_free`` (as ``ehdjax._physics.dynamics.force_weights``, without importing JAX):
    with the matched far field the outer tail adds ``pi r_max^2 p_N``."""
    a = grid.force_weights.copy()
    if grid.far_field == "matched":
        a[-1] += np.pi * grid.r[-1] ** 2
    return a[: grid.n_free]

#: The paper's thick-film scene (Table S1), SI units.
PAPER = dict(viscosity=0.2, radius=0.0175, stiffness=165.3, velocity=137e-9,
             initial_gap=2.5e-6, young_modulus=1.08e6, poisson_ratio=0.5)


def scales(viscosity, radius, velocity, initial_gap):
    """Scales of ``ehdjax._physics.scales.Scales.of``: (H m, L m, T s, P Pa)."""
    h00 = initial_gap
    big_l = np.sqrt(2.0 * radius * h00)
    return h00, big_l, h00 / velocity, 12.0 * viscosity * big_l**2 * velocity / h00**3


@dataclasses.dataclass
class HalfSpaceProblem:
    """The nondimensional ODE of an elastic half-space scene on one grid.

    Attributes:
        grid: the ehdjax grid (nondimensional radii, units of L).
        gap, radius, time, pressure: the scales H (m), L (m), T (s), P (Pa).
        sigma: nondimensional spring compliance P L^2 / (k H).
        compliance: C, shape (N, N_free): w = C p (nondimensional).
        b_full: shape (N, N_free), ``dh/dp`` at every node (C + sigma 1 a^T).
        b_inv: inverse of the free rows of b_full, shape (N_free, N_free).
        a: force weights, shape (N_free,): F = a . p (nondimensional).
    """

    grid: RadialGrid
    gap: float
    radius: float
    time: float
    pressure: float
    sigma: float
    compliance: np.ndarray
    b_full: np.ndarray
    b_inv: np.ndarray
    a: np.ndarray
    t_stop: float = np.inf

    @staticmethod
    def build(grid: RadialGrid, viscosity, radius, stiffness, velocity, initial_gap,
              young_modulus, poisson_ratio, motor_stop=None) -> "HalfSpaceProblem":
        """SI parameters: eta Pa s, R m, k N/m, V m/s, h00 m, E Pa, nu, motor stop s."""
        big_h, big_l, big_t, big_p = scales(viscosity, radius, velocity, initial_gap)
        lam = 4.0 * (1.0 - poisson_ratio**2) * big_p * big_l / (np.pi * young_modulus * big_h)
        sigma = big_p * big_l**2 / (stiffness * big_h)
        c = lam * np.asarray(influence_matrix(grid))
        a = force_weights(grid)
        b_full = c + sigma * np.outer(np.ones(grid.n), a)
        b_inv = linalg.inv(b_full[: grid.n_free])
        t_stop = np.inf if motor_stop is None else motor_stop / big_t
        return HalfSpaceProblem(grid, big_h, big_l, big_t, big_p, sigma, c, b_full, b_inv, a,
                                t_stop)

    # ------------------------------------------------------------------ geometry
    def _precompute(self):
        g = self.grid
        r = g.r
        self._r2 = r**2
        self._face_coef = 2.0 * np.pi * g.faces[1:-1] / (r[1:] - r[:-1])  # g_i = coef h_f^3
        self._area = g.cell_area
        self._cb_coef = 8.0 * np.pi * r[-1] ** 2 if g.far_field == "matched" else 0.0

    def __post_init__(self):
        self._precompute()

    def h_of(self, t, p):
        """Nondimensional gap h at all N nodes."""
        return 1.0 - min(t, self.t_stop) + self._r2 + self.b_full @ p

    def _full_p(self, p):
        n, m = self.grid.n, self.grid.n_free
        return p if m == n else np.concatenate([p, np.zeros(n - m)])

    # ------------------------------------------------------------------ Reynolds
    def gap_rate(self, h, p):
        """``A(h) p`` (dh/dt at the free nodes), shape (N_free,); h, p of shape (N,)."""
        hf = 0.5 * (h[1:] + h[:-1])
        q = self._face_coef * hf**3 * np.diff(p)           # flux at the N-1 faces
        net = np.zeros(self.grid.n)
        net[:-1] += q
        net[1:] -= q
        net[-1] -= self._cb_coef * h[-1] ** 2 * p[-1]
        return (net / self._area)[: self.grid.n_free]

    def operator_bands(self, h):
        """Bands of A(h) (N x N before truncation to the free nodes): lower, diag, upper."""
        hf = 0.5 * (h[1:] + h[:-1])
        g = self._face_coef * hf**3
        n = self.grid.n
        lower = np.zeros(n)          # lower[i]: coefficient of p_{i-1} in row i
        upper = np.zeros(n)          # upper[i]: coefficient of p_{i+1} in row i
        lower[1:] = g
        upper[:-1] = g
        diag = -(lower + upper)
        diag[-1] -= self._cb_coef * h[-1] ** 2
        return lower / self._area, diag / self._area, upper / self._area

    def gap_rate_dh_bands(self, h, p):
        """Bands of D = d(A(h) p)/dh (N x N): lower, diag, upper."""
        hf = 0.5 * (h[1:] + h[:-1])
        dg = self._face_coef * 1.5 * hf**2 * np.diff(p)  # d q_i / d h_i = d q_i / d h_{i+1}
        n = self.grid.n
        lower = np.zeros(n)
        diag = np.zeros(n)
        upper = np.zeros(n)
        # row i: (q_i - q_{i-1}) / area_i
        upper[:-1] = dg
        diag[:-1] += dg
        diag[1:] -= dg
        lower[1:] = -dg
        diag[-1] -= self._cb_coef * 2.0 * h[-1] * p[-1]
        return lower / self._area, diag / self._area, upper / self._area

    # ------------------------------------------------------------------ ODE
    def rate(self, t, p):
        """dp/dt (nondimensional), shape (N_free,)."""
        pf = self._full_p(p)
        drive = 1.0 if t < self.t_stop else 0.0
        return self.b_inv @ (self.gap_rate(self.h_of(t, p), pf) + drive)

    def jacobian(self, t, p):
        """Analytic ``d rate / dp = B^{-1} (A + D B)``, shape (N_free, N_free)."""
        m = self.grid.n_free
        h = self.h_of(t, p)
        pf = self._full_p(p)
        al, ad, au = self.operator_bands(h)
        dl, dd, du = self.gap_rate_dh_bands(h, pf)
        # D @ B_full, rows restricted to the free nodes (D is tridiagonal, N x N).
        bf = self.b_full
        db = dd[:, None] * bf
        db[1:] += dl[1:, None] * bf[:-1]
        db[:-1] += du[:-1, None] * bf[1:]
        db = db[:m]
        # A restricted to the free nodes (and columns).
        db[np.arange(m), np.arange(m)] += ad[:m]
        db[np.arange(1, m), np.arange(m - 1)] += al[1:m]
        db[np.arange(m - 1), np.arange(1, m)] += au[: m - 1]
        return self.b_inv @ db

    def deflection_and_x0(self, t, p):
        """SI film deflection w at all nodes (m) and undeformed central gap x0 (m)."""
        w = (self.compliance @ p) * self.gap
        x0 = (1.0 - min(t, self.t_stop) + self.sigma * float(self.a @ p)) * self.gap
        return w, x0

    def fields(self, t, p):
        """SI fields of a state: (h at all nodes in m, force in N)."""
        h = self.h_of(t, p) * self.gap
        force = float(self.a @ p) * self.pressure * self.radius**2
        return h, force


def solve_fields(n=201, rtol=1e-6, atol=1e-9, method="BDF", ts=None, grid=None,
                 first_step=None, **params):
    """Integrate from rest and return (h, force, info).

    Args:
        n: grid nodes (``ehdjax.make_grid(n)``) unless ``grid`` is given.
        rtol, atol: solve_ivp tolerances on the nondimensional pressure.
        method: "BDF" or "Radau".
        ts: save times in s (default 0..60 s every 0.5 s).
        **params: SI scene parameters overriding ``PAPER`` (viscosity, radius, stiffness,
            velocity, initial_gap, young_modulus, poisson_ratio).

    Returns:
        h: gap at all nodes, shape (T, N), m.
        force: hydrodynamic (= spring) force, shape (T,), N.
        info: dict with nfev, njev, nlu, nsteps (accepted steps; solve_ivp does not
            count rejected ones), status, message.
    """
    par = dict(PAPER, **params)
    grid = make_grid(n=n) if grid is None else grid
    prob = HalfSpaceProblem.build(grid, **par)
    ts = np.arange(0.0, 60.0 + 1e-9, 0.5) if ts is None else np.asarray(ts, float)
    t_hat = ts / prob.time
    # dense_output only to read the accepted step count (sol.sol.ts); it is cheap.
    sol = integrate.solve_ivp(prob.rate, (0.0, t_hat[-1]), np.zeros(grid.n_free),
                              method=method, t_eval=t_hat, rtol=rtol, atol=atol,
                              jac=prob.jacobian, dense_output=True, first_step=first_step)
    if sol.status != 0:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    hs, fs = zip(*(prob.fields(t, p) for t, p in zip(sol.t, sol.y.T)))
    info = dict(nfev=int(sol.nfev), njev=int(sol.njev), nlu=int(sol.nlu),
                nsteps=len(sol.sol.ts) - 1, status=int(sol.status), message=sol.message)
    return np.array(hs), np.array(fs), info


def solve_segments(prob: HalfSpaceProblem, ts, rtol, atol, method="BDF"):
    """Integrate from rest to ``ts`` (s), restarting at the motor stop (the rate jumps
    there). Returns the states (T, N_free) at ``ts``, or raises on failure."""
    t_hat = np.asarray(ts, float) / prob.time
    ends = [0.0] + ([prob.t_stop] if 0.0 < prob.t_stop < t_hat[-1] else []) + [t_hat[-1]]
    y0, states = np.zeros(prob.grid.n_free), []
    for a, b in zip(ends[:-1], ends[1:]):
        last = b == ends[-1]
        sel = (t_hat >= a) & ((t_hat <= b) if last else (t_hat < b))
        sol = integrate.solve_ivp(prob.rate, (a, b), y0, method=method,
                                  t_eval=np.append(t_hat[sel], b) if not last else t_hat[sel],
                                  rtol=rtol, atol=atol, jac=prob.jacobian)
        if sol.status != 0:
            raise RuntimeError(f"solve_ivp failed: {sol.message}")
        ys = sol.y.T
        if not last:
            y0, ys = ys[-1], ys[:-1]
        states.append(ys)
    return np.concatenate(states)


def solve_baseline(n=201, rtol=1e-6, atol=1e-9, method="BDF", ts=None, **params):
    """Central gap h(0, t) at the save times ``ts`` (s), in m. See ``solve_fields``."""
    h, _, _ = solve_fields(n=n, rtol=rtol, atol=atol, method=method, ts=ts, **params)
    return h[:, 0]


def check_jacobian(n=41, t=20.0, seed=0):
    """Relative difference between the analytic Jacobian and central finite differences."""
    prob = HalfSpaceProblem.build(make_grid(n=n), **PAPER)
    rng = np.random.default_rng(seed)
    p = 0.05 * (1.0 + rng.random(prob.grid.n_free))
    t_hat = t / prob.time
    j = prob.jacobian(t_hat, p)
    eps = 1e-6
    fd = np.empty_like(j)
    for k in range(p.size):
        dp = np.zeros_like(p)
        dp[k] = eps
        fd[:, k] = (prob.rate(t_hat, p + dp) - prob.rate(t_hat, p - dp)) / (2 * eps)
    return float(np.max(np.abs(j - fd)) / np.max(np.abs(fd)))


if __name__ == "__main__":
    print("Jacobian check (rel. max diff vs finite differences):", check_jacobian())
    import time

    t0 = time.perf_counter()
    hc = solve_baseline(rtol=1e-6, atol=1e-9)
    print(f"BDF rtol 1e-6: {time.perf_counter() - t0:.2f} s, h(0, 60 s) = {hc[-1] * 1e9:.4f} nm")
