# The paper's desired trajectory q_d of (3.3) (the default): 4 sin t, 2 cos t, 0.8 cos 2t.
# Others: reference=sines (sums of sinusoids) or reference=waypoints (a minimum-jerk spline).
