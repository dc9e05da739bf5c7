# No in-process grid: run gain_sets x algorithms (grid.enabled = false, the default).
