# @package _global_
# The paper's experiment, spelled out (it is also the default):
#   python -m jilc +experiment=paper
defaults:
  - override /robot: paper
  - override /estimate: paper
  - override /gains: paper
  - override /algorithm: paper
  - override /disturbance: paper
  - override /sim: paper
  - override /ilc: paper
  - override /grid: none
# gain_sets, algorithms and every number: the schema's defaults (jilc/app/schema.py).
