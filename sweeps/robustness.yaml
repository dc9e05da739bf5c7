# @package _global_
# Robustness: estimate errors (common mass factor s, rho = |1 - s|) x disturbance scale:
#   python -m jilc -m +sweeps=robustness
hydra:
  sweeper:
    params:
      estimate.mass_scale: 0.5,1.0,1.9282
      disturbance.scale: 0.0,1.0,2.0
