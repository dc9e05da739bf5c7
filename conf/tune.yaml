# `python -m jilc.tune`: per-joint Kp, Kv, Lp, Lv tuned by gradients through K ILC
# iterations of a differentiable trial (jilc/tune/surrogate.py), optax Adam from
# several starts, averaged over a batch of true robots with link masses off by up
# to the tune.mass_range; then the ordinary engine's verdict (sim.*, ilc.*,
# disturbance.*: the paper's eps, box, mu and disturbance) on the nominal robot and
# tune.check.robots other true robots, against the gain_sets below and, with
# grid=kp_lp, the best point of the main job's in-process Kp x Lp grid. Writes
# tuned.yaml (a preset for conf/gains/), tuning.json and tuning.csv. Every key's type
# and default is set once, in Python (jilc/app/tuning/schema.py, jilc/app/schema.py); e.g.
#   python -m jilc.tune tune.steps=20 tune.starts=2
#   python -m jilc.tune grid=kp_lp        (the committed docs/tuning.json)
defaults:
  - jilc_tune_schema
  - robot: paper
  - estimate: paper
  - gains: paper
  - algorithm: paper
  - disturbance: paper
  - sim: paper
  - ilc: paper
  - output: default
  - grid: none
  - _self_

gain_sets: [set3]  # the sets the verdict compares with (the paper's best)

hydra:
  job:
    name: tune
    chdir: false
  run:
    dir: outputs/tune/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/tune/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
