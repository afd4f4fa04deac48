"""What a fit returns: ``FitResult`` (the headline and both models' fits) and its parts."""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from .._residuals.model import Model
from .._residuals.parameters import Layout
from .._statistics.optimizer import Minimum


@dataclasses.dataclass
class ModelFit:
    """One model fitted (and checked) on its grid; theta in the fit's own units."""

    name: str  # "elastic" or "kelvin-voigt"
    layout: Layout
    fixed: tuple  # (log E, tau or eta_s) of what is not free
    minimum: Minimum  # after the numerical correction, when there was one
    grid_n: int
    lower: np.ndarray
    upper: np.ndarray
    model: Model  # the residual model on grid_n (for bounds)
    # (correction, its estimated error, the probe force's correction), residual units,
    # each like the residuals: the first two added to the grid_n residuals, the third to
    # those without the baseline projected out (``Model.probe_jacobian``).
    correction: tuple | None
    numerical_shift: np.ndarray  # theta units: corrected minus uncorrected optimum
    numerical_error: np.ndarray  # theta units: estimated error of that correction
    numerical_passed: bool | None  # None: not checked
    iterations: int = 0  # over every grid and correction
    # The corrected loss estimated from another model's correction (see _settle_elastic).
    estimated_loss: float | None = None

    @property
    def loss(self) -> float:
        return self.minimum.loss if self.estimated_loss is None else self.estimated_loss


@dataclasses.dataclass
class FitResult:
    """Fitted parameters (SI), their standard errors, and how far to trust them.

    ``valid`` is the one flag to check first: converged and no misfit. ``model`` is the
    headline model; ``fits`` holds both models' chi^2 and parameters; the likelihood
    ratio test says whether tau > 0 is supported.
    """

    model: str
    young_modulus_Pa: float
    young_modulus_stderr_Pa: float
    solid_viscosity_Pa_s: float
    solid_viscosity_stderr_Pa_s: float
    solid_viscosity_upper_95_Pa_s: float | None
    initial_gap_nm: dict
    initial_gap_stderr_nm: dict
    parameter_names: list
    correlation: list
    noise_nm: float | None  # the profiles' (None without profiles): see ``data``
    noise_model_free_nm: float | None
    residual_rms_nm: float | None
    chi2_per_dof: float
    misfit: bool
    fits: dict
    likelihood_ratio: dict
    grid_n: int
    numerical_shift: dict
    numerical_error: dict
    numerical_check_passed: bool | None
    n_points: int
    n_parameters: int
    iterations: int
    converged: bool
    reason: str
    valid: bool
    warnings: list
    identifiability: dict
    loss_history: list
    wall_time_s: float
    timing_s: dict
    settings: dict
    # Per data type ("profiles", "force"): points, the fit's noise, the noise estimated
    # without the model, the residual rms (each in the type's unit: nm, N), misfit.
    data: dict = dataclasses.field(default_factory=dict)
    # Per force curve fitted until the model's gap (``Run.force_until_gap_m``): that gap,
    # the samples fitted of those given, the last one's time and force, where the fitted
    # model reaches the gap, and how many cuts and fits it took (``_ForceCuts.report``).
    force_cuts: dict = dataclasses.field(default_factory=dict)
    # Per AFM run with a baseline: {term: {value, unit, stderr, correlation_with_E,
    # status}} for "offset" (N), "slope" (N/m), "drag" (N s/m) (``fitting._statistics.baseline``).
    baseline: dict = dataclasses.field(default_factory=dict)
    # Per response run: the distance origin (nm; true mean gap = recorded D minus it),
    # and its standard error (0 where given or held).
    distance_offset_nm: dict = dataclasses.field(default_factory=dict)
    distance_offset_stderr_nm: dict = dataclasses.field(default_factory=dict)
    # Per line or image run: its apex in the instrument's frame, [x] or [x, y] (um), and
    # the standard errors (0 for a coordinate the file holds); with apex = "per_frame" a
    # list over its frames of [t_s, x] or [t_s, x, y] (the errors alike, [t_s, se_x, ..]),
    # and the drift fitted to them: {axis: [um/s, standard error]}.
    apex_um: dict = dataclasses.field(default_factory=dict)
    apex_stderr_um: dict = dataclasses.field(default_factory=dict)
    apex_drift_um_per_s: dict = dataclasses.field(default_factory=dict)
    # With ``fit(..., keep_prediction=True)``: {run name: ``RunPrediction``}, the model at
    # the headline optimum, for plots (not part of fit.json).
    prediction: dict | None = dataclasses.field(default=None, repr=False, compare=False)


class RunPrediction(NamedTuple):
    """One run's model (for plots), at its sampling's save times (T,) and profile points
    (P,) (``ehdjax.internal.run_sampling``), SI units."""

    sampling: object
    central_gap: np.ndarray  # (T,) m
    force: np.ndarray  # (T,) N
    valid: np.ndarray  # (T,) whether the solve reached that time
    gaps: np.ndarray  # (P,) m, the model gap at each measured profile point
