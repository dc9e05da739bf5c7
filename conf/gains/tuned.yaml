# @package _global_
# Gains tuned by `python -m jilc.tune` from set3 for bea, co: 30 Adam steps, 3 starts,
# 4 true robots (link masses x U[0.8, 1.2]), surrogate dt = 0.005, K = 8; verdict of the engine at dt = 0.001
# in tuning.json (docs/tuning.json for the committed set).
#   python -m jilc gains=tuned      runs gain sets set3, tuned x the algorithms
gains:
  sets:
    tuned:
      Kp: [227.9, 288.0, 386.9]
      Kv: [57.99, 73.02, 165.1]
      Lp: [188.9, 263.5, 329.3]
      Lv: [50.47, 56.51, 147.6]
gain_sets: [set3, tuned]
