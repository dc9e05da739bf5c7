# @package _global_
# Feedback vs learning gains: (Kp, Kv) x feedback_scale and (Lp, Lv) x learning_scale, 3 x 3 jobs
# (each job: the 3 paper gain sets x BEA, CO):
#   python -m jilc -m +sweeps=gain_grid
# (For a dense grid in ONE vmapped job, use `python -m jilc grid=kp_lp`.)
hydra:
  sweeper:
    params:
      gains.feedback_scale: 0.75,1.0,1.25
      gains.learning_scale: 0.75,1.0,1.25
