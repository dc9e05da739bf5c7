# @package _global_
# Transient growth (docs/laws.md#transient-growth): gain set 1 with its learning gains
# Lp, Lv x 2.5 under BEA, CO and plain ILC on a coarse grid, with each run's certificate:
#   python -m jilc +experiment=transient
# Plain ILC's error norm grows by more than 10x before it converges; BEA and CO cap it.
defaults:
  - override /algorithm: all
gain_sets: [set1]
gains:
  learning_scale: 2.5
sim:
  dt: 0.01
ilc:
  max_iterations: 40
output:
  certify: true
