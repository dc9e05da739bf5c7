# @package _global_
# Sample-step study: the paper's table at dt = 1e-3, 1e-4 and 1e-5 (the paper's step):
#   python -m jilc -m +sweeps=dt_study
hydra:
  sweeper:
    params:
      sim.dt: 1e-3,1e-4,1e-5
output:
  trajectory_every: 0
