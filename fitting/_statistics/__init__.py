"""What least squares gives and what its numbers are worth: the bounded
Levenberg-Marquardt minimiser (``optimizer``), error bars, bounds and the
likelihood-ratio test (``uncertainty``), each data type's noise and misfit (``noise``),
the misfit test of smooth residual structure (``lack_of_fit``), and the eliminated AFM
baseline's coefficients (``baseline``). numpy (and optax); imports nothing of
``fitting`` above it."""
