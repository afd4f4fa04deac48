"""The paper's observables of a ``Solution``, in numpy (SI units): dimple time, rim radius,
long-time gap, cumulative force, peak strain; see each function's docstring."""

from ._physics.observables import (central_curvature, central_gap,  # noqa: F401
                                   cumulative_force, dimple_time, force_vs_gap,
                                   hertz_contact_radius, hertz_cumulative_force,
                                   long_time, long_time_gap, minimum_gap, peak_strain,
                                   rim_growth_prediction, rim_growth_slope, rim_radius)

__all__ = ["central_curvature", "central_gap", "cumulative_force", "dimple_time",
           "force_vs_gap", "hertz_contact_radius", "hertz_cumulative_force", "long_time",
           "long_time_gap", "minimum_gap", "peak_strain", "rim_growth_prediction",
           "rim_growth_slope", "rim_radius"]
