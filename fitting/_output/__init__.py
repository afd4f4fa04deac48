"""A fit's result as a user reads it: the one record of its numbers (``record``: fit.json
and each row of a map), ``report.md`` and the summary line (``report``), and its plots
(``plots``)."""
