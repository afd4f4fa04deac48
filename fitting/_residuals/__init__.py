"""The residual model: the fit's inputs as arrays (``batch``), its parameter vector
(``parameters``), and the compiled programs that solve every run at a parameter vector
and return the weighted residuals and their Jacobian (``model``). Lowest floor of
``fitting``: imports only ``ehdjax``."""
