# The recurring joint-torque disturbance eta of (3.7), times `scale` (default 1, run_ilc's).
# disturbance.scale=2 doubles it; disturbance=off turns it off.
