"""The dynamic response G*(omega, D): the coupled equations linearised about a held gap.

The motor oscillates by a small amplitude about a state held at rest at mean undeformed
central gap D: p = 0, w = 0, h0 = D + r^2/(2R). To first order in the amplitude
(``x0 = D + x_hat e^{i omega t}``, ``p = p_hat e^{i omega t}``, ``w = w_hat e^{i omega
t}``) Reynolds' equation and the film give

    i omega (x_hat + w_hat) = (1 / (12 eta r)) d/dr (r h0^3 dp_hat/dr),
    w_hat = C*(omega) p_hat,

(the h^3 perturbation multiplies the base pressure gradient, which is zero), and

    G*(omega, D) = F_hat / (-x_hat)      (N/m),  F_hat = Int 2 pi r p_hat dr.

The spring drops out: with the motor at ``d = A e^{i omega t}``, ``x_hat = -A + F_hat/k``
and the sphere moves by ``x_hat = -A / (1 + G*/k)``, but the ratio F_hat / (-x_hat) is
a property of fluid and film alone (``ResponseResult.sphere_amplitude`` gives what the
instrument sees for a given k; ``spring_coupled_response`` solves the system with the
spring and is tested to give the same G* for any k).

Discretisation: exactly ``ehdjax.simulate``'s (the Reynolds finite volumes of
``_physics.lubrication`` with the matched far-field Robin condition and its outer force, the
film's influence matrix with its outer tail), linearised, so G* is the small-amplitude
limit of the time-domain solve on the same grid (tested). Each gap is solved in its own
units (``_physics.scales``: gap D, radius sqrt(2 R D), time 1/omega); in them the Reynolds
matrix A (at h0 = 1 + r^2) and the film matrix M are the same for every (omega, D), and
the film enters through one complex scalar ``z = i Omega factor`` (the solid's
``compliance_factor``, times its frequency-independent ``compliance_matrix``; Kelvin-Voigt
``factor = lam / (1 + i omega tau)``). So

    G_hat = -i Omega a . (kappa A - z M)^{-1} 1,

one complex N x N solve per (omega, D). The default route solves all of them at once
from one eigen-decomposition ``A V = M V diag(mu)`` per grid (and per gap where the matrix
depends on the gap, as a bonded layer's does): ``a . (A - zeta M)^{-1} 1 = sum_k c_k /
(mu_k - zeta)``, O(N) per point, exact to round-off against the direct solves
(``method="solve"``, batched with vmap; tested). Traced parameters: E, nu, eta_s, eta,
R, the frequencies and the gaps (the latter two through the similarity of the held state,
``h0 = d + g r^2``; a layer's thickness only with ``method="solve"``).

``approach_velocity=V`` linearises instead about a slow approach through D
(``x0 = D - V t``): the quasi-steady base state (Reynolds pressure of the approach, the
film dimpled by it, self-consistent: ``base_state``) and, to first order in V at
constant sphere amplitude, the perturbation about it, with the h^3 term on the base
pressure gradient and the drift of the base (``_approach_point``). One complex LU per
point; V traced. docs/response.md derives it and checks it against the time domain.

E* is E / (1 - nu^2) throughout (``reduced_modulus``), the plane-strain modulus of the
one deformable surface; docs/response.md compares the E / (2 (1 - nu^2)) convention.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._physics.checks import SceneError
from .._physics.dynamics import force_weights
from .._physics.grid import RadialGrid, make_grid
from .._physics.precision import require_x64
from .._physics.scene import Contact, Scene
from .linearised import (Spectrum, _approach_points, _direct_sum, _point, _point_scales,
                         _rigid_sum, _spectral_sum, reynolds_matrix, spectrum)


class ResponseResult(eqx.Module):
    """G*(omega, D) on a (frequency x gap) grid, SI units.

    Attributes:
        frequencies_Hz: (F,) frequencies f in Hz (omega = 2 pi f).
        gaps_m: (G,) mean undeformed central gaps D in m.
        G: (F, G) complex, G* = F_hat / (-x0_hat) in N/m: real part G' (elastic,
            in phase), imaginary part G'' (dissipative).
        rigid: (F, G) the rigid-wall value ``6 pi eta R^2 omega / D`` of G'' (N/m).
        crossover_distance_m: (F,) D_c = 8 R (eta omega / E*)^(2/3), E* = E/(1 - nu^2)
            (nan for a rigid film); G' = G'' at 0.2674 D_c for a half-space.
        stiffness: the spring's k in N/m, for ``sphere_amplitude`` (None: not given).
        approach_velocity: V in m/s of the slow approach linearised about (None: held
            at rest).
    """

    frequencies_Hz: jax.Array
    gaps_m: jax.Array
    G: jax.Array
    rigid: jax.Array
    crossover_distance_m: jax.Array
    stiffness: jax.Array | None
    approach_velocity: jax.Array | None = None

    @property
    def G_real(self):
        """G' in N/m, (F, G)."""
        return jnp.real(self.G)

    @property
    def G_imag(self):
        """G'' in N/m, (F, G)."""
        return jnp.imag(self.G)

    @property
    def sphere_amplitude(self):
        """x0_hat / A, (F, G) complex: the sphere's motion per unit motor amplitude,
        ``-1 / (1 + G*/k)`` (the motor travel d = A e^{i omega t} approaches); needs
        the spring's ``stiffness`` given to ``response``."""
        if self.stiffness is None:
            raise ValueError("sphere_amplitude needs the spring: response(..., stiffness=k)")
        return -1.0 / (1.0 + self.G / self.stiffness)


def default_response_grid(n: int = 401) -> RadialGrid:
    """Grid for the response, in units of sqrt(2 R D): ``make_grid(n, r_max=200,
    core_fraction=0.5)`` (uniform core r < 1.5, matched far field). Wider than the
    time-domain default (r_max = 10): below D_c the pressure spreads far beyond
    sqrt(2 R D), and at D = 0.01 D_c r_max = 10 moves G'' by 25 % (docs/response.md)."""
    return make_grid(n=n, r_max=200.0, core_fraction=0.5)


def reduced_modulus(solid):
    """E* = E / (1 - nu^2) in Pa of the film's elastic branch (None for a rigid film):
    the plane-strain modulus of the one deformable surface, w_hat = 2 p_hat / (E* k)
    (with two identical deformable walls the compliances add: E / (2 (1 - nu^2)))."""
    elastic = getattr(solid, "elastic", solid)
    if not hasattr(elastic, "young_modulus"):
        return None
    return elastic.young_modulus / (1.0 - elastic.poisson_ratio**2)


def crossover_distance(viscosity, radius, omega, reduced_modulus_Pa):
    """Leroy & Charlaix's D_c = 8 R (eta omega / E*)^(2/3) in m, with this code's
    E* = E/(1 - nu^2) (``reduced_modulus``); with E/(2 (1 - nu^2)) instead, D_c is
    2^(2/3) = 1.587 times larger (docs/response.md)."""
    return 8.0 * radius * (viscosity * omega / reduced_modulus_Pa) ** (2.0 / 3.0)


# --------------------------------------------------------------------------- public


#: The largest grid on which G* comes from the eigen-decomposition of the Reynolds and
#: film matrices: beyond it the eigenbasis loses accuracy (against one complex LU per
#: point, a Kelvin-Voigt half-space at 10 and 160 Hz over 0.1-20 um: 4.4e-7 relative on
#: 401 nodes, 5.7e-6 on 801, 4.6e-4 on 1601, where it also took 28 s against 2.6 s), and
#: larger grids are solved directly.
SPECTRAL_MAX_NODES = 1000


def _matrix_for(scene: Contact, grid: RadialGrid, gap: float):
    """The film's matrix at gap D (concrete), or None (rigid); raises if traced."""
    s = _point_scales(scene, jnp.asarray(1.0), jnp.asarray(gap))
    matrix = scene.solid.compliance_matrix(s, grid)
    if matrix is None or isinstance(matrix, np.ndarray):
        return matrix
    try:
        return np.asarray(matrix)
    except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError,
            TypeError):
        raise NotImplementedError from None


def _depends_on_gap(scene: Contact) -> bool:
    """Whether the film matrix changes with D in the gap's units (a layer: T / L_D)."""
    elastic = getattr(scene.solid, "elastic", scene.solid)
    return hasattr(elastic, "thickness")


class ResponseModel(eqx.Module):
    """G* at K points (f_k, D_k) with the film's matrices factored once (numpy, at
    construction): call it inside a jitted, differentiated residual.

    Build with ``response_model(scene, gaps_m, grid)``; then ``model(scene,
    frequencies_Hz)`` returns complex G* (K,) in N/m for the K pairs (frequencies_Hz[k],
    gaps_m[k]). The scene passed at call time may carry traced E, eta_s, eta (and
    frequencies may be traced); it must have the same film type, Poisson ratio and
    (for a layer) thickness as the one the model was built from.

    Built with ``approach_velocity`` (m/s), the model linearises about the slow approach
    (``response``) by direct solves (no factorisation is kept); the velocity is a traced
    field, and ``model(scene, frequencies_Hz, approach_velocity=V)`` replaces it.
    """

    grid: RadialGrid = eqx.field(static=True)
    gaps_m: jax.Array  # (K,)
    spectrum_index: jax.Array  # (K,) int, into the stacked spectra
    spectra: Spectrum | None  # stacked (S, N_free) or None (rigid, or an approach)
    rigid_sum: float = eqx.field(static=True)
    approach_velocity: jax.Array | None = None  # m/s; None: held at rest
    base_gaps_m: jax.Array | None = None  # (G,) the distinct gaps (approach only)
    base_index: jax.Array | None = None  # (K,) int, into base_gaps_m
    direct: bool = eqx.field(static=True, default=False)  # one LU per point, no spectra

    def __call__(self, scene: Contact, frequencies_Hz, approach_velocity=None):
        omegas = 2.0 * jnp.pi * jnp.asarray(frequencies_Hz, dtype=jnp.float64)
        if self.approach_velocity is None:
            if approach_velocity is not None:
                raise ValueError("this model was built held at rest; build it with "
                                 "response_model(..., approach_velocity=V) to vary V")
        else:
            v = self.approach_velocity if approach_velocity is None else approach_velocity
            return _approach_points(scene, omegas, self.base_index, self.base_gaps_m,
                                    jnp.asarray(v, dtype=jnp.float64), self.grid)
        if self.direct:
            return _direct_points(scene, self.grid, omegas, self.gaps_m)
        idx = self.spectrum_index

        def one(omega, gap, i):
            spec = None if self.spectra is None else jax.tree_util.tree_map(
                lambda x: x[i], self.spectra)
            return _point(scene, self.grid, omega, gap,
                          _spectral_sum(spec, self.rigid_sum), with_matrix=False)

        return jax.vmap(one)(omegas, self.gaps_m, idx)


def _check_velocity(approach_velocity):
    """None, or the velocity as a float64 scalar (traced values pass unchecked)."""
    if approach_velocity is None:
        return None
    v = jnp.asarray(approach_velocity, dtype=jnp.float64)
    if v.ndim != 0:
        raise SceneError(f"approach_velocity must be one number (m/s), got shape {v.shape}")
    try:
        concrete = float(v)
    except (TypeError, jax.errors.ConcretizationTypeError):
        return v
    if not np.isfinite(concrete):
        raise SceneError(
            f"approach_velocity must be finite (m/s), got {approach_velocity!r}")
    return v


def response_model(scene: Contact, gaps_m, grid: RadialGrid | None = None,
                   approach_velocity=None) -> ResponseModel:
    """Factor the film's matrices for the gaps ``gaps_m`` (m, concrete, shape (K,)).

    On a grid of more than ``SPECTRAL_MAX_NODES`` nodes nothing is factored: each call
    solves one complex system per point (the eigenbasis loses accuracy there).

    A half-space (or Kelvin-Voigt half-space, or rigid film) needs one factorisation per
    grid; a bonded layer one per distinct gap (its matrix depends on T / sqrt(2 R D)).
    With ``approach_velocity`` (m/s, approach positive; traced) nothing is factored:
    each call solves the approach's base state per distinct gap and one complex system
    per point (``response``).
    """
    require_x64()
    grid = default_response_grid() if grid is None else grid
    gaps = np.asarray(gaps_m, dtype=np.float64).ravel()
    if gaps.size == 0 or not np.all(np.isfinite(gaps)) or np.any(gaps <= 0):
        raise SceneError(f"gaps must be positive finite numbers (m), got {gaps_m!r}")
    velocity = _check_velocity(approach_velocity)
    if velocity is None and grid.n > SPECTRAL_MAX_NODES:
        return ResponseModel(grid=grid, gaps_m=jnp.asarray(gaps),
                             spectrum_index=jnp.zeros(gaps.size, dtype=jnp.int64),
                             spectra=None, rigid_sum=0.0, direct=True)
    if velocity is not None:
        keys, index = np.unique(gaps, return_inverse=True)
        return ResponseModel(grid=grid, gaps_m=jnp.asarray(gaps),
                             spectrum_index=jnp.zeros(gaps.size, dtype=jnp.int64),
                             spectra=None, rigid_sum=0.0,
                             approach_velocity=velocity, base_gaps_m=jnp.asarray(keys),
                             base_index=jnp.asarray(index.ravel()))
    if _depends_on_gap(scene):
        keys, index = np.unique(gaps, return_inverse=True)
    else:
        keys, index = gaps[:1], np.zeros(gaps.size, dtype=np.int64)
    mats = [_matrix_for(scene, grid, float(k)) for k in keys]
    if mats[0] is None:
        spectra = None
    else:
        specs = [spectrum(grid, m) for m in mats]
        spectra = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *specs)
    return ResponseModel(grid=grid, gaps_m=jnp.asarray(gaps), spectrum_index=jnp.asarray(index),
                         spectra=spectra, rigid_sum=_rigid_sum(grid))


# Bytes of complex matrices the direct route holds at once: points are solved in chunks
# of this over 16 N^2 (at 1601 nodes, 720 points at once asked for 30 GB).
_DIRECT_BYTES = 2**30


def _direct_points(scene: Contact, grid: RadialGrid, omegas, gaps):
    """One complex LU per point: vmapped within chunks, the chunks one after another."""
    sum_of = _direct_sum(grid)
    size = max(1, min(int(omegas.shape[0]), _DIRECT_BYTES // (16 * grid.n**2)))
    count = -(-int(omegas.shape[0]) // size)
    pad = count * size - int(omegas.shape[0])
    om = jnp.concatenate([omegas, jnp.full(pad, omegas[0])]).reshape(count, size)
    dd = jnp.concatenate([gaps, jnp.full(pad, gaps[0])]).reshape(count, size)
    out = jax.lax.map(lambda c: jax.vmap(lambda o, d: _point(scene, grid, o, d, sum_of))(*c),
                      (om, dd))
    return out.reshape(-1)[:omegas.shape[0]]


@functools.partial(jax.jit, static_argnames=("grid",))
def _solve_points(scene: Contact, omegas, gaps, grid: RadialGrid):
    """Direct route: one complex LU per point (``_direct_points``)."""
    return _direct_points(scene, grid, omegas, gaps)


@jax.jit
def _model_points(model: ResponseModel, scene: Contact, frequencies_Hz):
    return model(scene, frequencies_Hz)


def response(contact: Contact, frequencies_Hz, gaps_m, grid: RadialGrid | None = None,
             method: str = "spectral", approach_velocity=None,
             stiffness=None) -> ResponseResult:
    """G*(omega, D) = F_hat / (-x0_hat) of ``scene`` at each mean gap D: held at rest
    there (default), or passing through it in a slow approach.

    Args:
        contact: ``Contact(fluid, sphere, solid)`` (``scene.contact`` of a scene): the
            film any ``AbstractSolid`` with ``compliance_factor`` and
            ``compliance_matrix``: ``Rigid``, ``HalfSpace``, ``BondedLayer``,
            ``KelvinVoigt`` of either. G* does not depend on the spring.
        frequencies_Hz: (F,) frequencies in Hz.
        gaps_m: (G,) mean undeformed central gaps in m.
        grid: radial grid in units of sqrt(2 R D) (default ``default_response_grid()``).
        method: "spectral" (default: one eigen-decomposition per grid, or per gap for a
            layer, then O(N) per point; on grids above ``SPECTRAL_MAX_NODES`` it solves
            directly instead) or "solve" (one complex LU per point, batched; works with
            traced film matrices, e.g. a traced layer thickness).
        approach_velocity: None (default: the state held at rest, p = w = 0), or the
            velocity V in m/s (approach positive, retraction negative; traced) of a slow
            approach through D: G* about its quasi-steady base state (the film dimpled
            by the drainage pressure), to first order in V at constant sphere amplitude,
            including the drift of the base (docs/response.md). Always by direct solves
            (one complex LU per point, six real ones per gap for its base state),
            whatever ``method``.
            nan where the base state has no converged solution (V too fast).

        stiffness: the spring's k in N/m, only for ``ResponseResult.sphere_amplitude``.

    Returns:
        ``ResponseResult`` with G of shape (F, G) in N/m.
    """
    scene = contact
    require_x64()
    grid = default_response_grid() if grid is None else grid
    freqs = np.asarray(frequencies_Hz, dtype=np.float64).ravel()
    gaps = np.asarray(gaps_m, dtype=np.float64).ravel()
    if freqs.size == 0 or not np.all(np.isfinite(freqs)) or np.any(freqs <= 0):
        raise SceneError(f"frequencies must be positive finite numbers (Hz), got "
                         f"{frequencies_Hz!r}")
    if gaps.size == 0 or not np.all(np.isfinite(gaps)) or np.any(gaps <= 0):
        raise SceneError(f"gaps must be positive finite numbers (m), got {gaps_m!r}")
    if method not in ("spectral", "solve"):
        raise ValueError(f"method must be 'spectral' or 'solve', got {method!r}")
    velocity = _check_velocity(approach_velocity)
    ff, dd = np.meshgrid(freqs, gaps, indexing="ij")
    if velocity is not None:
        index = np.broadcast_to(np.arange(gaps.size)[None, :], ff.shape).ravel()
        g = _approach_points(scene, jnp.asarray(2.0 * np.pi * ff.ravel()),
                             jnp.asarray(index), jnp.asarray(gaps), velocity, grid)
    elif method == "spectral" and grid.n > SPECTRAL_MAX_NODES:
        method = "solve"
    elif method == "spectral":
        try:
            model = response_model(scene, dd.ravel(), grid)
        except NotImplementedError:
            method = "solve"
        else:
            g = _model_points(model, scene, jnp.asarray(ff.ravel()))
    if velocity is None and method == "solve":
        g = _solve_points(scene, jnp.asarray(2.0 * np.pi * ff.ravel()),
                          jnp.asarray(dd.ravel()), grid)
    g = jnp.reshape(g, ff.shape)
    eta, big_r = scene.fluid.viscosity, scene.sphere.radius
    omegas = 2.0 * jnp.pi * jnp.asarray(freqs)
    rigid = 6.0 * jnp.pi * eta * big_r**2 * omegas[:, None] / jnp.asarray(gaps)[None, :]
    e_star = reduced_modulus(scene.solid)
    d_c = (jnp.full(freqs.shape, jnp.nan) if e_star is None
           else crossover_distance(eta, big_r, omegas, e_star))
    return ResponseResult(frequencies_Hz=jnp.asarray(freqs), gaps_m=jnp.asarray(gaps), G=g,
                          rigid=rigid, crossover_distance_m=d_c,
                          stiffness=None if stiffness is None else jnp.asarray(stiffness, jnp.float64),
                          approach_velocity=velocity)


def spring_coupled_response(scene: Scene, frequency_Hz: float, gap_m: float,
                            grid: RadialGrid | None = None):
    """What the instrument sees: the motor driven at ``d = e^{i omega t}`` (unit
    amplitude) through the scene's spring, the (N_free + 1) complex system for
    (p_hat, x0_hat) solved directly. Returns (G* = F_hat / (-x0_hat) in N/m, x0_hat per
    unit motor amplitude). For checking that G* does not depend on k."""
    grid = default_response_grid() if grid is None else grid
    omega = 2.0 * np.pi * frequency_Hz
    s = _point_scales(scene, jnp.asarray(omega), jnp.asarray(gap_m))
    m = grid.n_free
    a = jnp.asarray(force_weights(grid))
    c_star = scene.solid.complex_compliance(s, grid, omega * s.time)
    film = jnp.zeros((m, m)) if c_star is None else c_star[:m]
    om = omega * s.time
    sigma = s.force / (scene.drive.stiffness * s.gap)
    amplitude = 1.0 / s.gap  # the unit motor amplitude in units of D
    # rows 0..m-1: A p - i om (x 1 + film p) = 0; row m: x - sigma a.p = -amplitude
    top = jnp.concatenate([jnp.asarray(reynolds_matrix(grid)) - 1j * om * film,
                           -1j * om * jnp.ones((m, 1))], axis=1)
    bottom = jnp.concatenate([-sigma * a[None, :], jnp.ones((1, 1))], axis=1)
    rhs = jnp.concatenate([jnp.zeros(m), -amplitude * jnp.ones(1)]) + 0.0j
    sol = jnp.linalg.solve(jnp.concatenate([top, bottom], axis=0), rhs)
    force_hat, x_hat = jnp.dot(a, sol[:m]), sol[m]
    return force_hat * s.force / (-x_hat * s.gap), x_hat * s.gap
