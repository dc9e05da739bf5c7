# The paper's gain sets; each matrix as its diagonal (a list of n) or a full n x n list.
sets:
  set1: {Kp: [120, 120, 120], Kv: [60, 60, 60], Lp: [100, 100, 100], Lv: [20, 20, 20]}  # (3.8)
  set2: {Kp: [150, 150, 150], Kv: [80, 80, 80], Lp: [70, 70, 70], Lv: [15, 15, 15]}      # (3.11)
  set3: {Kp: [100, 120, 130], Kv: [20, 40, 60], Lp: [65, 70, 80], Lv: [15, 20, 45]}      # (3.12)
# Your own set, run as gain set `custom` (added to gain_sets when any key is given):
#   python -m jilc gains.custom.Kp=[100,120,130]   (unset keys default to set1's)
custom: {Kp: null, Kv: null, Lp: null, Lv: null}
# Multipliers on every set's feedback (Kp, Kv) and learning (Lp, Lv) gains.
feedback_scale: 1.0
learning_scale: 1.0
