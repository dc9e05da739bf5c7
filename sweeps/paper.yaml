# @package _global_
# The paper's experiment as a multirun, one job per gain set (BEA and CO in each):
#   python -m jilc -m +sweeps=paper
# Jobs land in multirun/DATE/TIME/<job>/; sweep_summary.csv aggregates them.
hydra:
  sweeper:
    params:
      gain_sets: "[set1],[set2],[set3]"
