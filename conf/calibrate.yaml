# `python -m jilc.calibrate`: which of the paper's unknowns reproduce its results.
# Samples model variants (link radius, the estimate's per-link errors scaled to the
# paper's rho, CO margin, where the disturbance enters; its amplitude is that of (3.7)
# unless calibration.space.scale is widened, a relaxation), runs each variant's six
# paper runs in batches and scores them against the paper's iteration counts and its
# claims 1-6; then refines around the best and re-runs the best at the paper's step.
# `ladder.enabled=true` climbs the parsimony ladder instead (jilc/calibrate/families.py,
# docs/calibration.md). Every key's type and default is set once, in Python
# (jilc/app/calibration/schema.py); e.g.
#   python -m jilc.calibrate calibration.samples=500 calibration.space.placements=[acceleration]
#   python -m jilc.calibrate ladder.enabled=true calibration.samples=128 calibration.refine_best=4 \
#     calibration.refine_per=16 calibration.batch_variants=64 calibration.max_iterations=30
defaults:
  - jilc_calibrate_schema
  - _self_

hydra:
  job:
    name: calibrate
    chdir: false
  run:
    dir: calibration/${now:%Y-%m-%d}/${now:%H-%M-%S}
  sweep:
    dir: calibration-multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${hydra.job.num}
