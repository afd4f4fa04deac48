"""The choice between nested film models: the likelihood-ratio test of the viscous term
(tau = eta_s / E > 0), whose null value lies on the boundary of the parameter space."""

from __future__ import annotations

from . import uncertainty as unc

# p-value below which the data support tau > 0.
LR_LEVEL = 0.05


def viscous_term_test(loss_elastic: float, loss_viscous: float, sigma2: float) -> dict:
    """The test of tau > 0 from the two fits' corrected chi^2 (residual units^2) and the
    noise variance ``sigma2`` (the same units): statistic, p-value against the boundary
    mixture, the level, and whether the viscous term is supported."""
    stat, p = unc.likelihood_ratio(loss_elastic, loss_viscous, sigma2)
    return {"statistic": stat, "p_value": p, "level": LR_LEVEL,
            "viscous_supported": bool(p < LR_LEVEL),
            "null_distribution": "0.5 chi2_0 + 0.5 chi2_1 (tau = 0 on the boundary)"}
