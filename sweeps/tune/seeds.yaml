# @package _global_
# The tuner from three seeds (its random starts and training robots; for python -m jilc.tune):
#   python -m jilc.tune -m +sweeps=tune/seeds
hydra:
  sweeper:
    params:
      tune.seed: 0,1,2
