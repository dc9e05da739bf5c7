# @package _global_
# The model before calibration (jilc.model.calibrated.FIRST_GUESS, the defaults of
# jilc.paper_robot / paper_estimate / run_ilc): uniform cylinders of radius 0.02, every
# estimate mass x 1.9282 (rho = 0.9282), eta of (3.7) a joint torque, CO margin eps:
#   python -m jilc +experiment=first_guess
# (its radius 0.02 is also the calibrated default's, so not restated here)
estimate:
  mass_scale: [1.9282, 1.9282, 1.9282]
  com_scale: 1.0
  inertia_scale: null
disturbance:
  placement: torque
ilc:
  co_margin: null
