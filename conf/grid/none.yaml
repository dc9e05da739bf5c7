# No in-process grid: run gain_sets x algorithms.
enabled: false
