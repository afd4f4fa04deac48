"""The data types of a fit, each counted by its own noise: gap profiles, force curves and
the dynamic response G*.

A fit's residual vector holds every measured profile point and every measured force of
every time-domain run, then the real and imaginary parts of every measured G* point. Each
type is multiplied by a weight (residual units per metre, per newton, per N/m) so that one
unit of residual is the same fraction of each type's noise: the *reference* type (profiles
when there are any, else force, else G*) is in its natural unit (nm, pN, or mN/m), and
every other type is scaled by the ratio of the two noises, each estimated without the
model (``uncertainty``: local cubic fits along r within a profile, along t within a
force curve, along log D within a frequency's G' and G'') unless the user gives it. The fit's one sigma^2 (from the residuals,
or the given noise) then sets every type's noise, and each type is also checked against its
own model-free noise, so a misfit in one type is never hidden by many good points of
another.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from ehdjax.internal import ExperimentError

from . import uncertainty as unc

# Residuals below these are never a misfit (the forward model's own accuracy): 0.1 nm of
# gap; a force the solver resolves to about 1e-4 of the largest measured force.
_MODEL_RESOLUTION_NM = 0.1
_FORCE_RESOLUTION = 1e-4


@dataclasses.dataclass(frozen=True)
class DataType:
    """One kind of measurement in a fit.

    Attributes:
        name: "profiles", "force" or "response".
        unit: the unit it is reported in ("nm", "N", "N_per_m").
        per_si: that unit per SI unit (1e9 nm per m, 1 N per N, 1 N/m per N/m).
        points: measured points of this type.
        noise_model_free: the noise estimated without the model (in ``unit``), or None
            when too few points lie close enough for local fits.
        windows: the local fits it came from.
        noise_given: the noise the user gave (in ``unit``), or None.
        resolution: residual rms (``unit``) below which there is no misfit.
        weight: residual units per SI unit (per m or per N).
    """

    name: str
    unit: str
    per_si: float
    points: int
    noise_model_free: float | None
    windows: int
    noise_given: float | None
    resolution: float
    weight: float = 1.0

    @property
    def noise_for_weight(self) -> float | None:
        return self.noise_given if self.noise_given is not None else self.noise_model_free


class DataSet(NamedTuple):
    """The fit's data types, in residual-column order, and the reference's unit."""

    types: tuple  # of DataType, profiles first
    unit: str  # the residual unit ("nm", "pN" or "mN_per_m")

    def weights(self) -> tuple[float, float]:
        """(per m, per N) for ``fitting._residuals.batch.make_batch``."""
        by_name = {t.name: t.weight for t in self.types}
        return by_name.get("profiles", 1e9), by_name.get("force", 1e12)

    def response_weight(self) -> float:
        """Residual units per N/m of G*."""
        return {t.name: t.weight for t in self.types}.get("response", 1e3)

    def reference(self) -> DataType:
        return self.types[0]

    def given_sigma(self) -> float | None:
        """The reference's given noise in residual units (sets sigma^2), or None."""
        ref = self.reference()
        return None if ref.noise_given is None else ref.noise_given * ref.weight / ref.per_si


def data_set(runs, noise_nm: float | None, force_noise_N: float | None,
             response_runs=(), response_noise: float | None = None) -> DataSet:
    """The data types the runs hold (``response_runs``: the G* runs), their noise and
    weights.

    Raises ``ExperimentError`` when two types must be weighed against each other and
    the noise of one can neither be estimated nor was given.
    """
    types = []
    if any(run.has_profiles for run in runs):
        est = unc.model_free_noise(runs)
        types.append(DataType("profiles", "nm", 1e9, sum(r.t_s.size for r in runs),
                              None if est is None else est[0], 0 if est is None else est[1],
                              noise_nm, _MODEL_RESOLUTION_NM))
    if any(run.has_force for run in runs):
        est = unc.model_free_force_noise(runs)
        largest = max(float(np.max(np.abs(r.force_N))) for r in runs if r.has_force)
        types.append(DataType("force", "N", 1.0, sum(r.force_N.size for r in runs),
                              None if est is None else est[0], 0 if est is None else est[1],
                              force_noise_N, _FORCE_RESOLUTION * largest))
    if response_runs:
        est = unc.model_free_response_noise(response_runs)
        largest = max(float(np.max(np.abs(r.response_G))) for r in response_runs)
        types.append(DataType("response", "N_per_m", 1.0,
                              2 * sum(r.response_G.size for r in response_runs),
                              None if est is None else est[0], 0 if est is None else est[1],
                              response_noise, _FORCE_RESOLUTION * largest))
    ref = types[0]
    ref_unit_per_si = {"profiles": 1e9, "force": 1e12, "response": 1e3}[ref.name]
    weighted = [dataclasses.replace(ref, weight=ref_unit_per_si)]
    for other in types[1:]:
        if ref.noise_for_weight is None or other.noise_for_weight is None:
            missing = ref if ref.noise_for_weight is None else other
            flag = {"profiles": "--noise-nm", "force": "--force-noise-N",
                    "response": "--response-noise-N-per-m"}[missing.name]
            raise ExperimentError(
                f"cannot weigh {other.name} against {ref.name}: the noise of the "
                f"{missing.name} cannot be estimated from these data (too few closely "
                f"spaced points); give it with {flag}")
        if not ref.noise_for_weight > 0 or not other.noise_for_weight > 0:
            raise ExperimentError(
                f"cannot weigh {other.name} against {ref.name}: a noise estimate is 0 "
                "(noise-free data?); give both noises (--noise-nm, --force-noise-N)")
        # One residual unit is the same fraction of either type's noise.
        ratio = (ref.noise_for_weight / ref.per_si) / (other.noise_for_weight / other.per_si)
        weighted.append(dataclasses.replace(other, weight=ref_unit_per_si * ratio))
    units = {"profiles": "nm", "force": "pN", "response": "mN_per_m"}
    return DataSet(tuple(weighted), units[ref.name])


def split(residuals, batch, n_response: int) -> dict:
    """The real (unpadded) residuals of each type, in residual units (or the rows of a
    Jacobian, (n, p), the same way). ``batch`` (None without time-domain runs) holds the
    first entries, then the 2 K of the response."""
    residuals = np.asarray(residuals)
    trailing = residuals.shape[1:]
    n = residuals.shape[0]
    out = {}
    if batch is not None:
        head = residuals[:n - n_response]
        res = head.reshape((np.asarray(batch.h00).shape[0], -1) + trailing)
        p = batch.n_profile_columns
        parts = {"profiles": (res[:, :p], np.asarray(batch.mask)),
                 "force": (res[:, p:], np.asarray(batch.force_mask))}
        out = {name: r[m > 0] for name, (r, m) in parts.items() if m.size and np.any(m > 0)}
    if n_response:
        out["response"] = residuals[n - n_response:]
    return out


def summaries(data: DataSet, residuals, batch, n_response: int, sigma2: float,
              jacobian=None, series=None, structure_is_misfit: bool = True) -> dict:
    """Per type: points, the fit's noise, the model-free noise, the residual rms (each in
    the type's unit), the smooth-structure test of its residuals (with the fit's
    ``jacobian`` and the types' ``series``, ``lack_of_fit.series_of``) and whether either
    says misfit: residuals far above the model-free noise, or structure the model leaves
    (p below ``MISFIT_ALPHA``). ``structure_is_misfit`` False: the test is reported but
    decides nothing (residuals not corrected for the fit grid's error carry that error's
    smooth structure)."""
    from .lack_of_fit import MISFIT_ALPHA, baseline_span, lack_of_fit

    parts = split(residuals, batch, n_response)
    rows = split(jacobian, batch, n_response) if jacobian is not None else {}
    out = {}
    for t in data.types:
        r = parts.get(t.name, np.zeros(0))
        to_unit = t.per_si / t.weight  # residual units -> the type's unit
        rms = float(math.sqrt(np.mean(r**2))) * to_unit if r.size else float("nan")
        test = None
        if series is not None and t.name in series and t.name in rows and r.size:
            span = baseline_span(batch) if t.name == "force" else None
            test = lack_of_fit(r, rows[t.name], *series[t.name], span=span)
        structured = (structure_is_misfit and test is not None
                      and test["p_value"] < MISFIT_ALPHA)
        above = misfit(t, rms)
        entry = {"points": t.points, f"noise_{t.unit}": math.sqrt(sigma2) * to_unit,
                 f"noise_model_free_{t.unit}": t.noise_model_free,
                 f"residual_rms_{t.unit}": rms, "misfit": above or structured,
                 "misfit_above_noise": above, "misfit_structure": structured,
                 "lack_of_fit": test}
        if t.noise_given is not None:
            entry[f"noise_given_{t.unit}"] = t.noise_given
        out[t.name] = entry
    return out


def misfit_reason(name: str, entry: dict, unit: str) -> str:
    """Why a type's entry of ``summaries`` is a misfit, in a line (without "MISFIT")."""
    shown = unit.replace("_per_", "/").replace("_", " ")
    rms, free = entry[f"residual_rms_{unit}"], entry[f"noise_model_free_{unit}"]
    test = entry.get("lack_of_fit")
    if entry.get("misfit_above_noise", True):
        return (f"{name} residual rms {rms:.3g} {shown} is {rms / free:.2g} x the noise "
                f"{free:.3g} {shown} estimated without the model: a local minimum or a "
                "model that does not describe these data")
    return (f"{name} residuals keep structure the model lacks (smooth along each series: "
            f"F = {test['F']:.3g} on {test['k']} and {test['nu']} degrees of freedom, p = "
            f"{test['p_value']:.2g}): a model that does not describe these data (an "
            "unmodelled offset, drag or contact?)")


def misfit(t: DataType, rms: float) -> bool:
    """Residual rms (the type's unit) far above its model-free noise
    (``uncertainty.misfit_ratio``); never when that noise is unknown."""
    if t.noise_model_free is None or not math.isfinite(rms):
        return False
    return rms > unc.misfit_ratio(t.windows) * max(t.noise_model_free, t.resolution)


def chi2_per_point(data: DataSet, residuals, batch, n_response: int) -> float:
    """Mean of (residual / the type's model-free or given noise)^2 over every point;
    NaN when a type's noise is unknown."""
    parts = split(residuals, batch, n_response)
    total, count = 0.0, 0
    for t in data.types:
        r = parts.get(t.name, np.zeros(0))
        noise = t.noise_for_weight
        if noise is None or not noise > 0:
            return float("nan")
        total += float(np.sum((r * t.per_si / t.weight / noise) ** 2))
        count += r.size
    return total / max(count, 1)
