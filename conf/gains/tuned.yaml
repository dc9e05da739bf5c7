# @package _global_
# Gains tuned by `python -m jilc.tune` from set3 for bea, co: 30 Adam steps, 3 starts,
# 4 true robots (link masses x U[0.8, 1.2]), surrogate dt = 0.005, K = 8; verdict of the engine at dt = 0.001
# in tuning.json (docs/tuning.json for the committed set).
#   python -m jilc gains=tuned      runs gain sets set3, tuned x the algorithms
gains:
  sets:
    tuned:
      Kp: [201.2, 313.0, 399.0]
      Kv: [54.13, 95.53, 168.5]
      Lp: [159.2, 275.0, 333.7]
      Lv: [48.99, 73.94, 151.0]
gain_sets: [set3, tuned]
