# The estimated robot whose inertia matrix is Ahat (the feedback (3.1) and L of (3.2)):
# the robot's geometry, link masses (and inertias) x mass_scale. The defaults are
# jilc.model.robot's DEFAULT_RADIUS and DEFAULT_ESTIMATE_MASS_SCALE (1.9282 per link):
# a common factor s gives rho = |1 - s|, and 1.9282 the paper's rho = 0.9282 (3.5).
# Keys: estimate.radius, estimate.mass_scale (a list of n).
