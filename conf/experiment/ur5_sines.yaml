# @package _global_
# The UR5's six arm joints (example-robot-data; pip install -e '.[robots]') on a sines
# reference inside its joint limits, BEA vs CO vs ILC (docs/robot.md):
#   python -m jilc +experiment=ur5_sines
defaults:
  - override /robot: urdf
  - override /reference: sines
  - override /disturbance: sines
  - override /algorithm: all
robot:
  tip: wrist_3_link         # the whole arm: shoulder_pan .. wrist_3, n = 6
# q_d,i = offsets_i + a_i sin(w_i t + phi_i) [rad], w in rad/s (T = 2 pi: whole periods)
reference:
  amplitudes: [0.8, 0.5, 0.6, 0.5, 0.6, 0.8]
  frequencies: [1.0, 1.0, 2.0, 1.0, 2.0, 1.0]
  phases: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  offsets: [0.0, -1.0, 1.2, -1.5, 0.0, 0.0]
# The estimate: every link's mass and inertia off by its own factor
estimate:
  mass_scale: [1.3, 0.8, 1.25, 0.85, 1.2, 0.9]
  com_scale: [1.05, 0.95, 1.05, 0.95, 1.05, 0.95]
  inertia_scale: null
# eta_3 of (3.7), 0.5 (1 - cos 2t), on every joint, as an acceleration A(q) eta (at its
# amplitude, the default disturbance.scale)
# The feedback (3.1) and the learning law (3.2) are premultiplied by Ahat(q), so gains are
# per unit inertia: the paper's sets 1 and 2 on all six joints.
gains:
  sets:
    ur5_set1: {Kp: [120, 120, 120, 120, 120, 120], Kv: [60, 60, 60, 60, 60, 60], Lp: [100, 100, 100, 100, 100, 100], Lv: [20, 20, 20, 20, 20, 20]}
    ur5_set2: {Kp: [150, 150, 150, 150, 150, 150], Kv: [80, 80, 80, 80, 80, 80], Lp: [70, 70, 70, 70, 70, 70], Lv: [15, 15, 15, 15, 15, 15]}
gain_sets: [ur5_set1, ur5_set2]
ilc:
  co_margin: null
