"""Parameter sweeps: one scene, one parameter replaced by each of several values, compiled once.

``sweep(scene, ts, values, field="velocity")`` builds a batched scene with ``eqx.tree_at``
(the swept leaf gets a leading lane axis, every other parameter is shared), runs the
existing jitted ``_simulate`` on every lane inside one compiled program (``jax.vmap`` or
``jax.lax.map``), and returns the batched ``Solution`` plus the paper's per-lane
observables in a ``SweepResult``. The solver runs with ``throw=False``, so each lane
carries its own status: a lane that reaches the minimum-gap floor (status 1) stops there
and the others run on. New values of the same count never recompile.

With several devices (``len(jax.devices()) > 1``) the lanes are dealt to the devices so
that each gets an even share of the work (``deal_lanes``: sorted by value, dealt in a
snake), and each device runs the same compiled sweep on its own lanes, dispatched
asynchronously, with no communication between devices (each runs its own adaptive
loops). The solutions come back in the lanes' order as global arrays sharded over a 1-D
``jax.sharding.Mesh`` ("lanes", padded to a multiple of the device count with copies of
the last lane, dropped again afterwards). The devices run at once: CPU devices
(``--xla_force_host_platform_device_count``, one per core) too, since the traced program
holds no host callbacks (``callbacks.checks_without_callbacks``); measured, 16 lanes on
2 CPU devices took 7.6x one solve against 15.4x on one (``map`` mode, N = 241,
``benchmarks/bench_sweep.py``). Vmapped lanes on
CPU devices run one device after another (two at once hung); on GPUs not measured (this
project's machine has no GPU).

Why not one partitioned program: XLA's automatic partitioning of the vmapped solve
(``jit`` of sharded inputs) compiles, but its adaptive loops synchronise the devices
through all-reduced loop predicates, and with several CPU devices it deadlocked (16
lanes on 2 devices); ``jax.shard_map`` and ``jax.pmap`` fail inside lineax/equinox
(lineax 0.1.1: "pytree does not match out_structure" under manual sharding). The cost of
the per-device route is one compile per device, each kept in JAX's in-memory cache; on
GPUs the persistent compilation cache (which ``ehdjax`` commands turn on) ignores the
device assignment, so the second and later devices load the first one's executable
(not tested here: this project's machine has no GPU).
"""

from __future__ import annotations

import dataclasses
import functools
import os
from typing import Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._physics.grid import RadialGrid, covering_grid
from .._physics.precision import require_x64
from .._physics.scene import Scene, SceneError
from .callbacks import checks_without_callbacks
from .integrate import Solution, SolverOptions, _check_times, _simulate
from .status import STATUS_MESSAGES

__all__ = ["SweepResult", "sweep", "sweep_grid", "resolve_field", "SWEEP_MODES"]

SWEEP_MODES = ("auto", "vmap", "map")

# Short names of the sweepable parameters. Solid parameters depend on the solid's type.
_DRIVE = {"velocity": "velocity", "stiffness": "stiffness", "initial_gap": "initial_gap",
          "motor_stop": "motor_stop"}
_OTHER = {"viscosity": ("fluid", "viscosity"), "fluid_viscosity": ("fluid", "viscosity"),
          "radius": ("sphere", "radius")}
_SOLID = ("young_modulus", "poisson_ratio", "solid_viscosity", "thickness")

# CSV column (unit suffix, factor from SI) of each parameter, by its last attribute name.
_UNITS = {
    "velocity": ("nm_per_s", 1e9),
    "initial_gap": ("nm", 1e9),
    "motor_stop": ("s", 1.0),
    "stiffness": ("N_per_m", 1.0),
    "young_modulus": ("Pa", 1.0),
    "solid_viscosity": ("Pa_s", 1.0),
    "viscosity": ("Pa_s", 1.0),
    "radius": ("m", 1.0),
    "poisson_ratio": ("", 1.0),
    "thickness": ("um", 1e6),
}

#: CSV columns after the swept parameter's own.
CSV_COLUMNS = ("dimple_time_s", "h_inf_nm", "final_force_N", "status", "t_final_s", "steps")


# --------------------------------------------------------------------------- fields


def resolve_field(scene: Scene, field: str) -> tuple[str, ...]:
    """The attribute path of ``field`` in ``scene``, e.g. ``("drive", "velocity")``.

    ``field`` is a short name (velocity, stiffness, initial_gap, motor_stop, viscosity,
    radius, young_modulus, poisson_ratio, solid_viscosity, thickness) or a dotted path into the
    scene ("drive.velocity", "solid.elastic.young_modulus"). ``young_modulus`` of a
    Kelvin-Voigt film is its elastic branch's. The path must end at a parameter the scene
    has (a motor that never stops has no ``motor_stop`` to sweep: that is structure).
    """
    if not isinstance(field, str) or not field:
        raise SceneError(f"sweep field must be a parameter name such as 'velocity', got {field!r}")
    if "." in field:
        path = tuple(field.split("."))
    elif field in _DRIVE:
        path = ("drive", _DRIVE[field])
    elif field in _OTHER:
        path = _OTHER[field]
    elif field in _SOLID:
        path = _solid_path(scene, field)
    else:
        names = sorted([*_DRIVE, *_OTHER, *_SOLID])
        raise SceneError(f"unknown sweep field {field!r}; use one of {', '.join(names)} "
                         "or a dotted path such as 'drive.velocity'")
    node = scene
    for i, name in enumerate(path):
        if name not in _field_names(node):
            where = ".".join(("scene",) + path[:i])
            raise SceneError(f"sweep field {field!r}: {where} ({type(node).__name__}) has no "
                             f"parameter {name!r}")
        node = getattr(node, name)
    if node is None:
        raise SceneError(f"sweep field {field!r}: scene.{'.'.join(path)} is None (a part the "
                         "scene does not have; give it a value to sweep it)")
    if not (isinstance(node, jax.Array) and node.ndim == 0):
        raise SceneError(f"sweep field {field!r}: scene.{'.'.join(path)} is not a scalar "
                         "parameter")
    return path


def _solid_path(scene: Scene, name: str) -> tuple[str, ...]:
    from .._physics.films import KelvinVoigt

    solid = scene.solid
    kind = type(solid).__name__
    if name == "solid_viscosity":
        if isinstance(solid, KelvinVoigt):
            return ("solid", "solid_viscosity")
        raise SceneError(f"sweep field 'solid_viscosity': the scene's solid is {kind}, which has "
                         "no solid viscosity (use KelvinVoigt(HalfSpace(E, nu), eta_s))")
    path = ("solid", "elastic") if isinstance(solid, KelvinVoigt) else ("solid",)
    elastic = solid.elastic if isinstance(solid, KelvinVoigt) else solid
    if name in _field_names(elastic):
        return path + (name,)
    raise SceneError(f"sweep field {name!r}: the scene's solid is {kind}, which has no {name}")


def _field_names(node) -> tuple[str, ...]:
    """The pytree fields of a module (properties such as KelvinVoigt.young_modulus are not)."""
    if not dataclasses.is_dataclass(node):
        return ()
    return tuple(f.name for f in dataclasses.fields(node))


def _getter(path):
    def get(scene):
        node = scene
        for name in path:
            node = getattr(node, name)
        return node

    return get


def _check_values(values, field: str, path) -> np.ndarray:
    if isinstance(values, jax.core.Tracer):
        raise SceneError("sweep values must be concrete numbers (sweep is not traceable: "
                         "use jax.vmap over ehdjax.simulate inside jit or grad)")
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise SceneError(f"sweep values for {field!r} must be numbers, got {values!r}") from None
    if arr.ndim == 0:
        arr = arr[None]
    if arr.ndim != 1 or arr.size == 0:
        raise SceneError(f"sweep values for {field!r} must be a non-empty 1-D list, got shape "
                         f"{arr.shape}")
    bad = ~np.isfinite(arr)
    name = path[-1]
    if name == "poisson_ratio":
        bad |= (arr < 0) | (arr > 0.5)
        kind = "lie in [0, 0.5]"
    elif name == "motor_stop":
        bad |= arr < 0
        kind = "be finite and >= 0"
    else:
        bad |= arr <= 0
        kind = "be positive and finite"
    if np.any(bad):
        i = int(np.argmax(bad))
        raise SceneError(f"sweep values for {field!r} must {kind}: value #{i + 1} is {arr[i]!r}")
    return arr


# --------------------------------------------------------------------------- grid


def sweep_grid(scene: Scene, t_end: float, n: int = 241) -> RadialGrid:
    """A grid whose uniform core covers every lane's dimple rim at ``t_end``.

    ``scene`` may be batched (any leaf of shape (B,)). Lengths are in units of each lane's
    ``sqrt(2 R h00)``; the rim grows as ``sqrt(R V t / 2)`` (the paper's law) while the
    motor runs. The core is ``max(1.5, 1.2 rim / L)`` rounded up to a multiple of 0.25 (so
    that nearby sweeps share one compiled program), ``r_max = max(10, 4 core)``; for the
    paper scene below about 270 nm/s over 60 s it is ``make_grid(n)``, the default grid.
    A bonded layer gets ``layer_grid`` (cells finer than the thinnest lane's thickness),
    as ``ehdjax simulate`` and the fit do.
    """
    drive = scene.drive
    radius = np.asarray(scene.sphere.radius, dtype=np.float64)
    h00 = np.asarray(drive.initial_gap, dtype=np.float64)
    velocity = np.asarray(drive.velocity, dtype=np.float64)
    t = float(t_end)
    if drive.motor_stop is not None:
        t = np.minimum(t, np.asarray(drive.motor_stop, dtype=np.float64))
    rim = np.sqrt(radius * velocity * np.maximum(t, 0.0) / 2.0)
    length = np.sqrt(2.0 * radius * h00)
    solid = getattr(scene.solid, "elastic", scene.solid)
    thickness = getattr(solid, "thickness", None)  # a bonded layer's
    length, rim = np.broadcast_arrays(length, rim)
    return covering_grid(n, length.ravel(), rim.ravel(), thickness=thickness)


# --------------------------------------------------------------------------- result


@dataclasses.dataclass(frozen=True, eq=False)
class SweepResult:
    """The lanes of a sweep: the batched solution and per-lane observables (SI units).

    Attributes:
        field: the swept parameter as given; ``path`` its attribute path in the scene.
        values: (B,) the swept values, SI.
        scene: the batched scene (the swept leaf has shape (B,), the rest is shared).
        solution: the batched ``Solution``; every array has a leading lane axis (B, ...).
        dimple_time: (B,) s, first time the central curvature turns negative (NaN: none).
        h_inf: (B,) m, central gap once |dh(0)/dt| < 1 % of V (NaN: not reached).
        final_force: (B,) N, force at the last valid save time (NaN: none valid).
        status: (B,) 0 finished, 1 minimum-gap floor, 2 step limit, 3 solver failure.
        t_final: (B,) s, the time each lane's integration reached.
        steps: (B,) solver steps of each lane.
        mode: "vmap" or "map", the mode that ran; ``n_devices`` the devices it ran on.
    """

    field: str
    path: tuple[str, ...]
    values: np.ndarray
    scene: Scene
    solution: Solution
    dimple_time: np.ndarray
    h_inf: np.ndarray
    final_force: np.ndarray
    status: np.ndarray
    t_final: np.ndarray
    steps: np.ndarray
    mode: str
    n_devices: int

    def __len__(self) -> int:
        return int(self.values.size)

    @property
    def finished(self) -> np.ndarray:
        """(B,) bool: the lanes that reached the last save time."""
        return self.status == 0

    @property
    def messages(self) -> list[str]:
        return [STATUS_MESSAGES[int(s)] if s == 0 else
                f"{STATUS_MESSAGES[int(s)]} at t = {float(t):.6g} s"
                for s, t in zip(self.status, self.t_final)]

    def lane(self, i: int) -> Solution:
        """Lane ``i`` as an ordinary one-run ``Solution`` (numpy arrays)."""
        return jax.tree.map(lambda x: np.asarray(x)[i], self.solution)

    def value_column(self) -> tuple[str, np.ndarray]:
        """(CSV name, values in the CSV's unit) of the swept parameter."""
        name = self.path[-1]
        unit, factor = _UNITS.get(name, ("", 1.0))
        return (f"{name}_{unit}" if unit else name), self.values * factor

    def columns(self) -> dict[str, np.ndarray]:
        """The CSV's columns by name: the swept parameter, then ``CSV_COLUMNS``."""
        name, vals = self.value_column()
        return {
            name: vals,
            "dimple_time_s": self.dimple_time,
            "h_inf_nm": self.h_inf * 1e9,
            "final_force_N": self.final_force,
            "status": self.status,
            "t_final_s": self.t_final,
            "steps": self.steps,
        }

    def write_csv(self, path) -> None:
        """One row per lane; NaN where an observable does not exist (no dimple, ...).

        Columns: the swept parameter (velocity in nm/s, gap in nm, others SI, e.g.
        ``velocity_nm_per_s``), ``dimple_time_s, h_inf_nm, final_force_N, status,
        t_final_s, steps``. Written to ``path + ".part"`` first, then renamed.
        """
        cols = self.columns()
        path = os.fspath(path)
        tmp = path + ".part"
        with open(tmp, "w") as fh:
            fh.write(",".join(cols) + "\n")
            for i in range(len(self)):
                cells = []
                for name, col in cols.items():
                    x = col[i]
                    cells.append(str(int(x)) if name in ("status", "steps") else f"{x:.10g}")
                fh.write(",".join(cells) + "\n")
        os.replace(tmp, path)


def _observables(sol: Solution, velocities: np.ndarray):
    from .._physics.observables import dimple_time, long_time_gap

    host = jax.tree.map(np.asarray, sol)
    lanes = host.status.shape[0]
    dimple = np.full(lanes, np.nan)
    h_inf = np.full(lanes, np.nan)
    force = np.full(lanes, np.nan)
    for i in range(lanes):
        one = jax.tree.map(lambda x: x[i], host)
        td = dimple_time(one)
        dimple[i] = np.nan if td is None else td
        hi = long_time_gap(one, float(velocities[i]))
        h_inf[i] = np.nan if hi is None else hi
        valid = np.flatnonzero(one.valid)
        if valid.size:
            force[i] = one.force[valid[-1]]
    return host, dimple, h_inf, force


def _warn_validity(result: "SweepResult") -> None:
    """``simulate``'s small-strain warning, once per sweep, naming the lanes concerned."""
    import warnings

    from .integrate import _film_thickness
    from .._physics.observables import peak_strain
    from .._physics.validity import MAX_STRAIN, ValidityWarning

    thickness = _film_thickness(result.scene)
    # A swept thickness has a lane axis: each lane is checked against its own.
    thick = (None if thickness is None else
             np.broadcast_to(np.asarray(thickness, dtype=np.float64), (len(result),)))
    strain = np.array([peak_strain(result.lane(i), None if thick is None else thick[i])
                       for i in range(len(result))])
    over = np.flatnonzero(strain > MAX_STRAIN)
    if over.size == 0:
        return
    name, shown = result.value_column()
    lanes = ", ".join(f"{shown[i]:.4g}" for i in over)
    w_max = max(float(np.nanmax(np.abs(np.asarray(result.lane(i).w)))) for i in over)
    warnings.warn(
        f"peak film strain beyond the small-strain bound of {100 * MAX_STRAIN:g} % in "
        f"{over.size} of {len(result)} lanes ({name} = {lanes}): up to "
        f"{100 * float(strain[over].max()):.2g} %; what linear elasticity neglects is of "
        f"order strain x deflection, up to {float(strain[over].max()) * w_max * 1e9:.2g} nm",
        ValidityWarning, stacklevel=3,
    )


# --------------------------------------------------------------------------- sweep


def sweep(scene: Scene, ts, values: Sequence[float], field: str = "velocity",
          grid: RadialGrid | None = None, options: SolverOptions = SolverOptions(),
          mode: str = "auto", devices=None) -> SweepResult:
    """Run ``scene`` with ``field`` replaced by each of ``values`` (SI), compiled once.

    Args:
        scene: the base scene; every parameter but the swept one is shared by the lanes.
        ts: save times (s), shared by every lane.
        values: the swept values, SI units (m/s for velocity, Pa, Pa s, N/m, m).
        field: "velocity", "young_modulus", "solid_viscosity", "stiffness",
            "initial_gap", ... or a dotted path ("drive.velocity"); see ``resolve_field``.
        grid: the radial grid; None gives ``sweep_grid(scene, ts[-1])``, whose core covers
            the largest lane's travel (it equals the default grid for most sweeps).
        options: solver options (static: the same for every lane).
        mode: "vmap" (lanes batched in lockstep), "map" (lanes one after another inside
            one compiled ``lax.map``) or "auto".
        devices: devices to shard the lanes over (default ``jax.devices()``); one device
            runs unsharded.

    ``mode="auto"`` is "map" on CPU and "vmap" on GPU/TPU. Measured on this project's
    2-core CPU (``benchmarks/bench_sweep.py``, paper scene, 0-60 s, 121 save times,
    velocities log-spaced 50-400 nm/s, grids ``sweep_grid(..., n)``; medians of 3
    interleaved rounds, compile excluded; ``benchmarks/results/sweep.json``):

    =======================  =======  =======  =======  =========
    grid, lanes               vmap     map      loop     one solve
    =======================  =======  =======  =======  =========
    N = 241, 4 velocities     0.62 s   0.43 s   0.43 s   0.110 s
    N = 241, 16 velocities    2.70 s   1.70 s   1.74 s   0.110 s
    N = 81, 4 velocities      0.065 s  0.054 s  0.058 s  0.014 s
    N = 81, 16 velocities     0.24 s   0.21 s   0.23 s   0.014 s
    =======================  =======  =======  =======  =========

    ("loop": a Python loop of ``simulate``; "one solve": V = 137 nm/s; all on one
    device.) ``lax.map`` was 1.2-1.6x faster than ``vmap``, and level with the loop or
    faster (by 1-11 %).
    Why: the lanes take different numbers of steps (82-122 here) and a vmapped adaptive
    loop runs in lockstep until its slowest lane ends; under vmap every ``lax.cond`` of
    the solver becomes a ``select`` that evaluates both branches; and on a CPU a batched
    dense LU costs the same per lane as unbatched ones (LAPACK runs lane by lane), so
    batching saves only the per-iteration overhead. ``map`` runs each lane's own step sequence, like
    the loop, minus the per-call dispatch. On one device the work is the lanes' total
    step count (16 velocities: 1704 steps, about 16 times the 137 nm/s run's 108), so a
    16-velocity sweep costs about 14-16x one solve; over 2 CPU devices, with the lanes
    dealt by ``deal_lanes``, 7.6x. On an
    accelerator a batched step costs about one lane's step, so there the lockstep waste
    is the cheaper side and "auto" picks "vmap" (not measured: no GPU here).

    Returns:
        a ``SweepResult``; ``result.solution`` is the batched ``Solution``.
    """
    require_x64()
    if mode not in SWEEP_MODES:
        raise ValueError(f"sweep mode must be one of {SWEEP_MODES}, got {mode!r}")
    if not isinstance(scene, Scene):
        raise SceneError(f"sweep needs a Scene, got {type(scene).__name__}")
    path = resolve_field(scene, field)
    vals = _check_values(values, field, path)
    ts = _check_times(ts)
    batched = eqx.tree_at(_getter(path), scene, jnp.asarray(vals))
    if grid is None:
        grid = sweep_grid(batched, float(np.asarray(ts)[-1]))
    devices, mode = _devices_and_mode(devices, mode)
    n_dev = min(len(devices), vals.size)
    static = dict(path=path, grid=grid, options=options, mode=mode)
    sol = _run_lanes(scene, ts, vals, devices[:n_dev], static)
    result = _sweep_result(field, path, vals, batched, sol, mode, n_dev)
    _warn_validity(result)
    return result


def _devices_and_mode(devices, mode: str) -> tuple[list, str]:
    """The devices to run on (default ``jax.devices()``) and the mode "auto" resolves to."""
    devices = list(jax.devices() if devices is None else devices)
    if not devices:
        raise ValueError("sweep: devices must name at least one device")
    if mode == "auto":
        mode = "map" if devices[0].platform == "cpu" else "vmap"
    return devices, mode


def _run_lanes(scene, ts, vals, devices, static) -> Solution:
    """The batched solution of every lane: sharded over ``devices`` if several, finished."""
    with checks_without_callbacks():
        if len(devices) > 1:
            sol = _sharded(scene, ts, vals, devices, static)
        else:
            with jax.default_device(devices[0]):
                sol = _sweep_compiled(scene, ts, jnp.asarray(vals), **static)
        return jax.block_until_ready(sol)


def _sweep_result(field, path, vals, batched, sol, mode, n_dev) -> SweepResult:
    """The ``SweepResult`` of a finished batched solution, with its per-lane observables."""
    velocities = np.broadcast_to(np.asarray(batched.drive.velocity, dtype=np.float64),
                                 (vals.size,))
    host, dimple, h_inf, force = _observables(sol, velocities)
    return SweepResult(
        field=field, path=path, values=vals, scene=batched, solution=sol,
        dimple_time=dimple, h_inf=h_inf, final_force=force,
        status=host.status.astype(np.int64), t_final=host.t_final.astype(np.float64),
        steps=host.num_steps.astype(np.int64), mode=mode, n_devices=n_dev,
    )


def deal_lanes(values: np.ndarray, n_dev: int) -> np.ndarray:
    """Lane indices for each device, shape (n_dev, k): balanced for a monotone cost.

    A lane's cost (its step count) tends to grow or shrink steadily with the swept value
    (16 velocities from 50 to 400 nm/s: 82 to 122 steps), so contiguous blocks would give
    one device the expensive end (771 against 933 steps at N = 241). The lanes are
    therefore sorted by value and dealt in a snake, 0, 1, ..., n-1, n-1, ..., 0, 0, 1, ...
    (850 against 854; ``benchmarks/bench_sweep.py`` records both splits). Devices short
    of k lanes repeat their own last one.
    """
    order = np.argsort(np.asarray(values), kind="stable")
    per = [[] for _ in range(n_dev)]
    for rank, lane in enumerate(order):
        turn, pos = divmod(rank, n_dev)
        per[pos if turn % 2 == 0 else n_dev - 1 - pos].append(int(lane))
    k = max(len(p) for p in per)
    return np.asarray([p + p[-1:] * (k - len(p)) for p in per], dtype=np.int64)


def _sharded(scene, ts, vals, devices, static) -> Solution:
    """The lanes over ``devices``: one program per device on its dealt lanes, the results
    put back in the lanes' order and sharded over a 1-D mesh ("lanes")."""
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    lanes = vals.size
    n_dev = len(devices)
    assign = deal_lanes(vals, n_dev)

    # Dispatched one device after another; JAX's dispatch is asynchronous, so the devices
    # run at once (on CPU too, one core each, since the program holds no host callbacks:
    # see callbacks.checks_without_callbacks). Except vmapped lanes on CPU:
    # two such programs running at once hung (measured, jax 0.10.2), so each waits for
    # the one before it.
    serial = devices[0].platform == "cpu" and static["mode"] == "vmap"
    parts = []
    for device, mine in zip(devices, assign):
        local_scene, local_ts, local_vals = jax.device_put((scene, ts, vals[mine]), device)
        parts.append(_sweep_compiled(local_scene, local_ts, local_vals, **static))
        if serial:
            jax.block_until_ready(parts[-1])

    mesh = Mesh(np.asarray(devices), ("lanes",))
    sharding = NamedSharding(mesh, PartitionSpec("lanes"))
    positions = assign.reshape(-1)
    pad = (-lanes) % n_dev

    def reorder(*xs):  # per-device blocks -> the lanes' order, padded, then sharded
        stacked = np.concatenate([np.asarray(x) for x in xs])
        out = np.empty((lanes,) + stacked.shape[1:], stacked.dtype)
        out[positions] = stacked  # padding repeats a lane: the same values again
        out = np.concatenate([out, np.repeat(out[-1:], pad, axis=0)])
        return jax.device_put(out, sharding)

    sol = jax.tree.map(reorder, *parts)
    return jax.tree.map(lambda x: x[:lanes], sol)


@functools.partial(jax.jit, static_argnames=("path", "grid", "options", "mode"))
def _sweep_compiled(scene, ts, values, *, path, grid, options, mode):
    """All lanes in one program (on one device). Static: field path, grid, options, mode."""
    get = _getter(path)

    def one(value):
        return _simulate(eqx.tree_at(get, scene, value), ts, grid, options)

    if mode == "vmap":
        return jax.vmap(one)(values)
    return jax.lax.map(one, values)
