# The minimum-jerk spline through waypoints (piecewise quintic, C4, at rest at the first and
# last waypoint; docs/model.md#10-references-and-disturbances-from-config):
#   python -m jilc reference=waypoints reference.times=[0,2,4] reference.positions=[[0,0,0],[1,0.5,0],[0,0,0]]
#   python -m jilc reference=waypoints reference.csv=my_waypoints.csv   (columns t, q1..qn; one header line allowed)
# times from 0, strictly increasing, the last <= sim.T (the spline holds its last waypoint
# after it). The defaults (jilc.model.references.PAPER_WAYPOINTS) are q_d of (3.3) at
# t = 0, pi/2, pi, 3 pi/2, 2 pi. Every trial starts at q(0) = q_d(0), q'(0) = q_d'(0) = 0.
kind: waypoints
