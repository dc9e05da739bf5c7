# `python -m jilc --help` (selected in conf/config.yaml: override hydra/help: jilc).
# ${jilc_sweeps:} is filled in by jilc.app.cli from the files of sweeps/.
app_name: jilc
header: |
  jilc: JAX batch experiments for constrained iterative learning control (BEA, CO and
  unconstrained ILC) of the paper's 3-DOF robot arm.
footer: |
  Override any key with KEY=VALUE; `python -m jilc --cfg job` prints the composed config.
  Hydra's own options: python -m jilc --hydra-help
template: |
  ${hydra.help.header}
  == Commands ==
    python -m jilc                      the paper's experiment: gain sets 1-3 x BEA, CO (outputs/DATE/TIME/)
    python -m jilc KEY=VALUE ...        the same with keys changed, e.g. sim.dt=1e-4 gain_sets=[set1]
    python -m jilc grid=kp_lp           an in-process Kp x Lp gain grid, one batch
    python -m jilc -m +sweeps=NAME      a sweep preset, one job each (multirun/DATE/TIME/<n>/, sweep_summary.csv)
    python -m jilc resume=true hydra.run.dir=DIR   continue an interrupted job
    python -m jilc.report DIR           rebuild the tables and figures of a run or multirun directory
    python -m jilc.bench                the performance bench

  == Sweep presets (python -m jilc -m +sweeps=NAME) ==
  ${jilc_sweeps:}

  == Config groups (GROUP=OPTION) ==
  $APP_CONFIG_GROUPS

  == Config (the defaults, with your overrides) ==
  $CONFIG
  ${hydra.help.footer}
