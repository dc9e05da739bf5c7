# The estimated robot whose inertia matrix is Ahat (the feedback (3.1) and L of (3.2)).
# Same geometry; link masses (and inertias) x mass_scale. A common factor s gives
# rho = |1 - s|: 1.9282 reproduces the paper's rho = 0.9282 (3.5).
radius: 0.02
mass_scale: [1.9282, 1.9282, 1.9282]
