# @package _global_
# One calibration per place the disturbance may enter (for python -m jilc.calibrate):
#   python -m jilc.calibrate -m +sweeps=calibrate/placements
hydra:
  sweeper:
    params:
      calibration.space.placements: "[torque],[acceleration],[output]"
