# The paper's gain sets set1 (3.8), set2 (3.11), set3 (3.12), from jilc.engine.gains.PAPER_GAINS.
# Keys gains.sets.<set>.{Kp,Kv,Lp,Lv}: each matrix as its diagonal (a list of n) or an n x n list.
# Your own set, run as gain set `custom` (added to gain_sets when any key is given):
#   python -m jilc gains.custom.Kp=[100,120,130]   (unset keys are set1's)
# gains.feedback_scale and gains.learning_scale (default 1) multiply every set's (Kp, Kv)
# and (Lp, Lv).
