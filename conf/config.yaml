# jilc main job: `python -m jilc` runs the paper's experiment (gain sets 1-3 x BEA, CO,
# disturbance on, default robot and estimate) as one batched engine call.
# Override any key on the command line, e.g.
#   python -m jilc sim.dt=1e-4 ilc.eps=0.25 gain_sets=[set1]
# Every key's type and default is set once, in Python (jilc/app/schema.py, from the
# paper's constants and run_ilc's defaults); the groups below hold only the options'
# own values. `python -m jilc --cfg job` prints the composed config, `--help` the groups.
defaults:
  - jilc_schema
  - robot: paper
  - estimate: paper
  - gains: paper
  - algorithm: paper
  - reference: paper
  - disturbance: paper
  - sim: paper
  - ilc: paper
  - output: default
  - grid: none
  - distributed: none
  - override hydra/help: jilc
  - _self_

hydra:
  job:
    name: jilc            # the log file: jilc.log
    chdir: false
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
  callbacks:
    aggregate:
      _target_: jilc.app.sweep.AggregateSweep
