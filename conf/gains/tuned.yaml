# @package _global_
# Gains tuned by `python -m jilc.tune` from set3 for bea, co: 30 Adam steps, 3 starts,
# 4 true robots (link masses x U[0.8, 1.2]), surrogate dt = 0.005, K = 8; verdict of the engine at dt = 0.001
# in tuning.json (docs/tuning.json for the committed set).
#   python -m jilc gains=tuned      runs gain sets set3, tuned x the algorithms
gains:
  sets:
    tuned:
      Kp: [242.0, 253.9, 386.8]
      Kv: [66.9, 88.86, 203.6]
      Lp: [208.8, 248.6, 341.0]
      Lv: [57.83, 78.6, 186.3]
gain_sets: [set3, tuned]
