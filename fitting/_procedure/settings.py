"""What a fit is asked to do: ``FitSettings`` (what is free, where to start, how finely
to solve, when to stop)."""

from __future__ import annotations

import dataclasses
import math


MODELS = ("auto", "elastic", "kelvin-voigt")


@dataclasses.dataclass(frozen=True)
class FitSettings:
    """What is free, where to start, how finely to solve, when to stop.

    Attributes:
        model: "auto" (default: elastic, then Kelvin-Voigt, the headline chosen by a
            likelihood-ratio test), "elastic" or "kelvin-voigt" (forced).
        fit_young_modulus: fit E (else hold it at ``young_modulus_start``).
        solid_viscosity_fixed: Pa s; hold eta_s at this value (implies Kelvin-Voigt).
        fit_initial_gap: fit each run's h00 as a nuisance parameter; None (default)
            frees it for the runs whose file does not give ``initial_gap_nm``.
        young_modulus_start: Pa; None scans 1 kPa..1 GPa for the best elastic fit.
        solid_viscosity_start: Pa s; None starts Kelvin-Voigt at the elastic optimum
            (eta_s = 0).
        noise_nm: the profiles' noise if known (sets chi^2 and the error bars);
            None estimates it from the residuals.
        force_noise_N: the force curves' noise if known, N; None estimates it without
            the model (local fits along t) to weigh force against profiles, and the
            residuals set its scale.
        response_noise_N_per_m: the noise of measured G' and G'' if known, N/m; None
            estimates it likewise (local fits along log D).
        grid_n: radial nodes of the first solver grid (the check may refine it).
        numerical_check: estimate the discretisation's effect on the parameters and
            correct for it (True, default).
        numerical_tolerance: the largest estimated numerical error accepted, in
            standard errors; beyond it the fit continues on a finer grid.
        max_grid_n: the finest grid the check may use.
        max_iterations: each fit stops there, marked not converged.
        step_tolerance: converged when the Gauss-Newton step of every parameter is
            below this fraction of its standard error.
        rtol: the solver's tolerance (rtol = atol) in the fit; the check uses 1/100 of it.
        unroll_stages: the solver's ``SolverOptions.unroll_stages`` (False: a fit runs
            few evaluations, so a short compile matters more).
        viscosity_bound: for an elastic headline, eta_s's 95 % upper bound from the
            profile likelihood (True, default; 10-20 more evaluations); False leaves it
            None (``fit_map``'s default: a map reports eta_s and its error).
    """

    model: str = "auto"
    fit_young_modulus: bool = True
    solid_viscosity_fixed: float | None = None
    fit_initial_gap: bool | None = None
    young_modulus_start: float | None = None
    solid_viscosity_start: float | None = None
    noise_nm: float | None = None
    force_noise_N: float | None = None
    response_noise_N_per_m: float | None = None
    grid_n: int = 81
    numerical_check: bool = True
    numerical_tolerance: float = 0.2
    max_grid_n: int = 1000
    max_iterations: int = 60
    step_tolerance: float = 0.01
    rtol: float = 1e-6
    unroll_stages: bool = False
    viscosity_bound: bool = True

    def __post_init__(self):
        if self.model not in MODELS:
            raise ValueError(f"model must be one of {MODELS}, got {self.model!r}")
        for name in ("young_modulus_start", "noise_nm", "force_noise_N",
                     "response_noise_N_per_m"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a positive number, got {v!r}")
        for name in ("solid_viscosity_start", "solid_viscosity_fixed"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a number >= 0, got {v!r}")
        if self.solid_viscosity_fixed is not None and self.model == "elastic":
            raise ValueError("an elastic film has no solid viscosity to hold fixed")
        if not self.fit_young_modulus and self.young_modulus_start is None:
            raise ValueError("E is held fixed: give its value as young_modulus_start")
        if self.grid_n < 21:
            raise ValueError(f"grid_n must be >= 21, got {self.grid_n}")
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations}")
        if not self.numerical_tolerance > 0:
            raise ValueError("numerical_tolerance must be positive")
