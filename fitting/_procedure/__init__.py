"""The fit's procedure: what is asked (``settings``), one fit's shared state
(``context``), one model fitted and numerically checked (``checked``), a force curve's
moving cut (``force_cuts``), the result assembled (``summary``, ``result``), the passes
in order (``fit``), and the fitted model at every run (``prediction``)."""
