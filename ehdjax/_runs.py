"""From an experiment file to scenes, save times and measured points, run by run.

Shared by the ``ehdjax`` commands and the ``fitting`` package, so that a simulated run and
a fitted run are built the same way.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._experiment import Experiment, Run
from ._grid import RadialGrid, make_grid
from ._layer import BondedLayer, layer_grid
from ._scene import Drive, Fluid, Scene, Sphere
from ._solids import AbstractSolid, HalfSpace, KelvinVoigt

# Runs without profiles are saved at this many times and radii.
DEFAULT_SAVE_COUNT = 121
DEFAULT_RADII = 101


def solid_for(experiment: Experiment, young_modulus, solid_viscosity=None) -> AbstractSolid:
    """The film of an experiment: a half-space, or a bonded layer when ``[film]
    thickness_um`` is given; Kelvin-Voigt when eta_s is given."""
    if experiment.thickness_m is not None:
        elastic = BondedLayer(young_modulus, experiment.poisson_ratio, experiment.thickness_m)
    else:
        elastic = HalfSpace(young_modulus, experiment.poisson_ratio)
    if solid_viscosity is None:
        return elastic
    return KelvinVoigt(elastic, solid_viscosity)


def scene_for(experiment: Experiment, run: Run, solid: AbstractSolid, initial_gap=None) -> Scene:
    """The scene of one run (SI units). ``initial_gap`` overrides the run's h00."""
    return Scene(
        fluid=Fluid(experiment.viscosity_Pa_s),
        sphere=Sphere(experiment.radius_m),
        drive=Drive(
            experiment.stiffness_N_per_m,
            run.velocity_m_per_s,
            run.initial_gap_m if initial_gap is None else initial_gap,
            run.motor_stop_s,
        ),
        solid=solid,
    )


@dataclasses.dataclass(frozen=True)
class RunSampling:
    """Where a run is compared with the model.

    ``times`` (T,) distinct save times in s; ``time_index`` (P,) and ``r_m`` (P,) give
    each point; ``h_m`` (P,) the measured gaps (empty for a run without profiles).
    """

    times: np.ndarray
    time_index: np.ndarray
    r_m: np.ndarray
    h_m: np.ndarray


def sampling_for(run: Run, length_scale: float) -> RunSampling:
    """Measured points of a run, or a default (t, r) grid when it has none.

    ``length_scale`` is sqrt(2 R h00) in m: a run without profiles is saved out to twice
    it, where the deformation lives.
    """
    if run.t_s.size:
        times, index = np.unique(run.t_s, return_inverse=True)
        return RunSampling(times, index.astype(np.int64), run.r_m, run.h_m)
    times = np.linspace(0.0, run.t_end_s, DEFAULT_SAVE_COUNT)
    radii = np.linspace(0.0, 2.0 * length_scale, DEFAULT_RADII)
    tt, rr = np.meshgrid(np.arange(times.size), radii, indexing="ij")
    return RunSampling(times, tt.ravel().astype(np.int64), rr.ravel(), np.zeros(0))


def grid_for(experiment: Experiment, runs=None, n: int = 241) -> RadialGrid:
    """Default grid covering every run's measured radii and its dimple.

    Lengths are in units of each run's sqrt(2 R h00); the core (uniform spacing) reaches
    past the largest measured radius and the expected rim ``sqrt(R V t / 2)``.
    """
    runs = experiment.runs if runs is None else runs
    core = 1.5
    for run in runs:
        length = np.sqrt(2.0 * experiment.radius_m * run.initial_gap_m)
        t_end = run.t_end_s if run.motor_stop_s is None else min(run.t_end_s, run.motor_stop_s)
        rim = np.sqrt(experiment.radius_m * run.velocity_m_per_s * max(t_end, 0.0) / 2.0)
        r_data = float(np.max(run.r_m)) if run.r_m.size else 0.0
        core = max(core, 1.2 * rim / length, 1.1 * r_data / length)
    r_max = max(10.0, 4.0 * core)
    if experiment.thickness_m is not None:
        # The spacing must resolve the layer thickness where the pressure is.
        thinnest = min(experiment.thickness_m / np.sqrt(2.0 * experiment.radius_m * run.initial_gap_m)
                       for run in runs)
        return layer_grid(n, thinnest, r_max=r_max, r_core=core)
    return make_grid(n=n, r_max=r_max, r_core=core)
