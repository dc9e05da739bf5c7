# The recurring joint-torque disturbance eta of (3.7), times `scale` (0 turns it off).
scale: 1.0
