"""Many curves: a force map fitted in lanes (``fit_map``), the lanes that gather their
evaluations into one call (``lanes``), the screen for curves with no film to fit
(``screen``), and map.csv, map.json and the heat maps (``output``)."""
