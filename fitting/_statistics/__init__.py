"""What least squares gives and what its numbers are worth: the bounded
Levenberg-Marquardt minimiser (``optimizer``), error bars, bounds and the
likelihood-ratio test (``uncertainty``), each data type's noise and misfit (``noise``),
the misfit test of smooth residual structure (``lack_of_fit``), the eliminated AFM
baseline's coefficients (``baseline``) and the choice between nested film models
(``model_choice``). numpy, scipy's distributions, optax and ``ehdjax.internal``'s
baseline columns; it imports nothing of ``fitting``. Its functions take a fit's state
and models as arguments (the fit's context and ``ModelFit`` of ``_procedure``, read by
their attributes), never by import."""
