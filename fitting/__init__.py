"""Fitting the film's modulus and viscosity to measured gap profiles, through ehdjax."""

from pathlib import Path as _Path

from ehdjax._experiment import Experiment as Experiment
from ehdjax._experiment import ExperimentError as ExperimentError
from ehdjax._experiment import load_experiment as load_experiment

from ._fit import FitResult as FitResult
from ._fit import FitSettings as FitSettings
from ._fit import fit as fit
from ._fit import predict as predict
from ._gauss_newton import levenberg_marquardt as levenberg_marquardt

EXAMPLE = _Path(__file__).parent / "example" / "experiment.toml"
