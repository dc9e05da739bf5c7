# jilc main job: `python -m jilc` runs the paper's experiment (gain sets 1-3 x BEA, CO,
# disturbance on, default robot and estimate) as one batched engine call.
# Every number of SPEC is a key below or in a group; override any on the command line,
# e.g. `python -m jilc sim.dt=1e-4 ilc.eps=0.25 gain_sets=[set1]`.
defaults:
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

# Which gain sets (names under `gains.sets`, or `custom` for gains.custom) to run.
gain_sets: [set1, set2, set3]

hydra:
  job:
    chdir: false
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  callbacks:
    aggregate:
      _target_: jilc.app.AggregateSweep

# Continue an interrupted run from its checkpoint.npz (and skip finished jobs of a
# rerun multirun: pass the same hydra.run.dir / hydra.sweep.dir).
resume: false
