# @package _global_
# BEA and CO learned step by step on MuJoCo's UR5 (the URDF of example-robot-data compiled by
# MuJoCo, its six arm joints; pip install -e '.[mujoco,robots]'), on the sines of ur5_sines
# inside its joint limits with the paper's gain set 1 on every joint (docs/your-robot.md):
#   python -m jilc.stepwise +experiment=mujoco_ur5
# Each trial runs on MuJoCo (u_k + u_fb applied at every MuJoCo step, its RK4), each update
# through jilc.stepwise; mujoco.json in the run directory holds iterations and wall time.
defaults:
  - override /robot: urdf
  - override /reference: sines
  - override /algorithm: paper
robot:
  tip: wrist_3_link         # the whole arm: shoulder_pan .. wrist_3, n = 6
reference:
  amplitudes: [0.8, 0.5, 0.6, 0.5, 0.6, 0.8]
  frequencies: [1.0, 1.0, 2.0, 1.0, 2.0, 1.0]
  phases: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
  offsets: [0.0, -1.0, 1.2, -1.5, 0.0, 0.0]
estimate:
  mass_scale: [1.3, 0.8, 1.25, 0.85, 1.2, 0.9]
  com_scale: [1.05, 0.95, 1.05, 0.95, 1.05, 0.95]
  inertia_scale: null
gains:
  sets:
    ur5_set1: {Kp: [120, 120, 120, 120, 120, 120], Kv: [60, 60, 60, 60, 60, 60], Lp: [100, 100, 100, 100, 100, 100], Lv: [20, 20, 20, 20, 20, 20]}
gain_sets: [ur5_set1]
sim:
  dt: 0.01                  # the learner's sample step (u_k held over it) [s]
  substeps: 2               # MuJoCo steps per sample: u_fb updated every dt / 2 (200 Hz), MuJoCo's RK4
disturbance:
  scale: 0.0                # MuJoCo's plant has no disturbance
ilc:
  co_margin: null           # the CO box: the URDF's joint limits
  mu: 0.01                  # [rad] the goal on max_j |e_i(t_j)|
  max_iterations: 40
