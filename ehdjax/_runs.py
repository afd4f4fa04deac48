"""From an experiment file to scenes, save times and measured points, run by run.

Shared by the ``ehdjax`` commands and the ``fitting`` package, so that a simulated run and
a fitted run are built the same way.
"""

from __future__ import annotations

from ._experiment import Experiment, Run
from ._layer import BondedLayer

# Where runs are solved and compared: numpy only, shared with the commands' fast path.
from ._layout import DEFAULT_RADII as DEFAULT_RADII
from ._layout import DEFAULT_SAVE_COUNT as DEFAULT_SAVE_COUNT
from ._layout import RunSampling as RunSampling
from ._layout import experiment_grid as grid_for
from ._layout import run_sampling as sampling_for
from ._scene import Drive, Fluid, Schedule, Scene, Sphere
from ._solids import AbstractSolid, HalfSpace, KelvinVoigt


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
        drive=_drive(experiment, run, run.initial_gap_m if initial_gap is None else initial_gap),
        solid=solid,
    )


def _drive(experiment: Experiment, run: Run, initial_gap) -> Drive:
    """The run's motor as the file gives it: an approach (with its stop), or a schedule."""
    if run.schedule is None:
        return Drive(experiment.stiffness_N_per_m, run.velocity_m_per_s, initial_gap,
                     run.motor_stop_s)
    return Drive(experiment.stiffness_N_per_m, initial_gap=initial_gap,
                 schedule=Schedule.of(run.schedule))
